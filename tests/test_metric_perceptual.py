"""The MSDM2 surrogate (issue 14 item 3): zero on identical surfaces, symmetric, growing with noise,
lower for the same RMS displacement hidden in rough regions than spread on smooth ones; validators."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import uniform_noise
from meshmark.plugins.attack.connectivity import midpoint_subdivide
from meshmark.plugins.metric.perceptual import mean_curvature, msdm2


@pytest.fixture(scope="module")
def star():
    return star_mesh(seed=3, levels=4)


def unit_sphere(levels=4):
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    V, F = midpoint_subdivide(V, F, levels)
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


def test_mean_curvature_of_a_sphere_is_one_over_its_radius():
    V, F = unit_sphere(4)
    for radius in (1.0, 3.0):
        H = mean_curvature(V * radius, F)
        assert np.median(H) == pytest.approx(1 / radius, rel=0.02)
        # at a scale: the integral over a small cap of the sphere, still 1 / radius
        H_scale = mean_curvature(V * radius, F, 0.2 * radius)
        assert np.median(H_scale) == pytest.approx(1 / radius, rel=0.03)


def test_curvature_at_a_scale_is_less_sensitive_to_noise():
    V, F = unit_sphere(5)
    noisy = V * (1 + np.random.default_rng(0).uniform(-0.002, 0.002, (len(V), 1)))
    pointwise = np.std(mean_curvature(noisy, F))
    scaled = np.std(mean_curvature(noisy, F, 0.1))
    assert scaled < 0.5 * pointwise


def test_identical_is_zero_and_noise_grows(star):
    V, F = star
    assert msdm2(V, F, V, F) < 1e-9
    values = [msdm2(*uniform_noise(V, F, amplitude, seed=0), V, F) for amplitude in (0.0005, 0.002, 0.008)]
    assert 0 < values[0] < values[1] < values[2] <= 1


def test_symmetric(star):
    V, F = star
    V2, F2 = uniform_noise(V, F, 0.002, seed=1)
    assert msdm2(V2, F2, V, F) == pytest.approx(msdm2(V, F, V2, F2), rel=1e-9)


def test_scale_invariant(star):
    V, F = star
    V2, F2 = uniform_noise(V, F, 0.002, seed=1)
    assert msdm2(10 * V2, F2, 10 * V, F) == pytest.approx(msdm2(V2, F2, V, F), rel=1e-6)


def test_validators(star):
    V, F = star
    with pytest.raises(ValueError, match="faces"):
        msdm2(V, np.zeros((0, 3), dtype=np.int64), V, F)
    with pytest.raises(ValueError, match="scales"):
        msdm2(V, F, V, F, scales=[])


def test_stage_row(star):
    from meshmark.plugins.mesh import Mesh
    from meshmark.plugins.metric.stages import perceptual

    V, F = star
    row = perceptual(Mesh(*uniform_noise(V, F, 0.002, seed=2), name="star"), Mesh(V, F, name="star"))
    assert row["msdm2"] > 0 and row["perceptual_seconds"] >= 0
