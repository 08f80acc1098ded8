"""The synthetic closed genus-0 test shape (plugins.io.synthetic)."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.io import icosphere, synthetic_shape


def _edges(F):
    return np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)


@pytest.mark.parametrize("level", [0, 1, 3])
def test_icosphere_counts_and_unit_length(level):
    V, F = icosphere(level)
    assert V.shape == (10 * 4**level + 2, 3) and F.shape == (20 * 4**level, 3)
    np.testing.assert_allclose(np.linalg.norm(V, axis=1), 1.0, rtol=0, atol=1e-15)


def test_level5_sizes():
    V, F = synthetic_shape()
    assert V.shape == (10242, 3) and F.shape == (20480, 3)
    assert V.dtype == np.float64 and F.dtype == np.int64


def test_deterministic_same_bytes_and_seed_matters():
    a = synthetic_shape(level=4, seed=3)
    b = synthetic_shape(level=4, seed=3)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    c = synthetic_shape(level=4, seed=4)
    assert np.array_equal(a[1], c[1]) and not np.allclose(a[0], c[0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_manifold_genus_zero_oriented(seed):
    V, F = synthetic_shape(level=4, seed=seed)
    E, counts = np.unique(_edges(F), axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed: every edge in exactly two faces
    directed = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    assert np.unique(directed, axis=0).shape[0] == directed.shape[0]  # consistently oriented
    assert V.shape[0] - E.shape[0] + F.shape[0] == 2  # Euler characteristic
    assert np.unique(F).size == V.shape[0]  # no unused vertex


@pytest.mark.parametrize("seed", [0, 5])
def test_star_shaped_embedded_and_not_a_sphere(seed):
    V, F = synthetic_shape(level=4, seed=seed)
    r = np.linalg.norm(V, axis=1)
    assert r.min() > 0.9 and r.max() / r.min() > 1.25  # lobes of amplitude 0.3-0.6
    # every triangle faces away from the origin: the radial projection is a bijection onto the sphere,
    # so the surface is embedded (star-shaped); also gives the outward orientation and no degenerate face
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    normal = np.cross(B - A, C - A)
    assert np.all(np.einsum("ij,ij->i", normal, A + B + C) > 0)
    volume = np.einsum("ij,ij->i", A, np.cross(B, C)).sum() / 6
    assert volume > 4 / 3 * np.pi


def test_detail_adds_small_scale_variation():
    smooth, F = synthetic_shape(level=4, seed=1, detail=0.0)
    rough, _ = synthetic_shape(level=4, seed=1, detail=1.0)
    diff = np.linalg.norm(rough, axis=1) - np.linalg.norm(smooth, axis=1)
    assert 0.01 < np.abs(diff).max() < 0.2
    # fine ripples: the uniform Laplacian of the radius (second differences) grows with detail
    E = np.unique(_edges(F), axis=0)
    n = smooth.shape[0]
    degree = np.bincount(E.ravel(), minlength=n)

    def laplacian(V):
        r = np.linalg.norm(V, axis=1)
        total = np.bincount(E[:, 0], r[E[:, 1]], n) + np.bincount(E[:, 1], r[E[:, 0]], n)
        return np.abs(total / degree - r).mean()

    assert laplacian(rough) > 1.5 * laplacian(smooth)


@pytest.mark.parametrize(
    "kwargs,msg",
    [({"level": -1}, "level must be an int in 0..9"), ({"level": 2.0}, "level must be an int"),
     ({"level": True}, "level must be an int"), ({"seed": -1}, "seed must be a non-negative int"),
     ({"detail": -0.5}, "detail must be a float in"), ({"detail": float("nan")}, "detail must be a float in")],
)
def test_validation(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        synthetic_shape(**kwargs)
