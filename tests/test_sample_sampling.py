"""Regular sampling of parameterized meshes, the inverse map and the exact zero-modification path."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from meshmark.plugins.geometry import vertex_normals
from meshmark.plugins.mesh import bounding_box_diagonal
from meshmark.plugins.sample import (
    SampledSignal,
    choose_level,
    resample_mesh,
    sample_surface,
    signal_to_vertices,
)
from meshmark.plugins.sphere import subdivided_sphere
from scipy.spatial import ConvexHull


def _radius(S):
    return 1.0 + 0.3 * S[:, 0] ** 2 + 0.2 * np.sin(3 * S[:, 1]) + 0.1 * S[:, 2]


def _icosphere_star(level=3):
    h = subdivided_sphere("icosahedron", level)
    S = np.array(h.vertices)
    return S * _radius(S)[:, None], np.array(h.faces[level]), S


def _random_star(n, seed):
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(n, 3))
    S /= np.linalg.norm(S, axis=1, keepdims=True)
    F = ConvexHull(S).simplices.astype(np.int64)
    det = np.einsum("ij,ij->i", S[F[:, 0]], np.cross(S[F[:, 1]], S[F[:, 2]]))
    F[det < 0] = F[det < 0][:, [0, 2, 1]]
    centre = np.array([0.5, -2.0, 1.0])
    return S * _radius(S)[:, None] + centre, F, S


def test_samples_coincide_with_the_mesh_vertices_of_an_icosphere():
    V, F, S = _icosphere_star(3)
    s = sample_surface(V, F, S, level=3)
    assert s.level == 3 and s.base == "icosahedron" and s.n_samples == 642
    assert np.allclose(s.P, V, atol=1e-12)  # same hierarchy order
    assert s.diagnostics["unlocated_samples"] == 0 and s.diagnostics["unlocated_vertices"] == 0
    assert s.diagnostics["roundtrip_max_rel"] < 1e-12


def test_convex_unit_mesh_samples_are_ray_hits():
    _, F, S = _random_star(2000, 0)
    s = sample_surface(S, F, S, level=4)
    assert np.allclose(s.P / np.linalg.norm(s.P, axis=1, keepdims=True), s.Q, atol=1e-12)
    assert np.allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    assert np.min(np.einsum("ij,ij->i", s.normals, s.Q)) > 0.95
    assert s.bary.min() >= -1e-9 and np.allclose(s.bary.sum(axis=1), 1.0)


def test_inverse_map_reads_the_sample_directions_back_at_S():
    V, F, S = _random_star(1500, 1)
    s = sample_surface(V, F, S, level=4)
    back = signal_to_vertices(s, s.Q)
    assert np.allclose(back / np.linalg.norm(back, axis=1, keepdims=True), S, atol=1e-12)
    assert np.allclose(signal_to_vertices(s, np.full(s.n_samples, 7.0)), 7.0)
    assert s.vertex_face.shape == (V.shape[0],) and s.vertex_bary.min() >= -1e-9


def test_zero_modification_returns_the_exact_vertices_and_moves_are_exact():
    V, F, S = _random_star(1000, 2)
    s = sample_surface(V, F, S, level=4)
    assert np.array_equal(resample_mesh(V, s, s.P), V)
    shift = np.array([0.1, -0.2, 0.3])
    assert np.allclose(resample_mesh(V, s, s.P + shift), V + shift, atol=1e-14)
    A = np.array([[1.0, 0.1, 0.0], [0.0, 0.9, 0.2], [0.1, 0.0, 1.1]])
    # any affine map of the samples is carried exactly to the vertices
    assert np.allclose(resample_mesh(V, s, s.P @ A.T), V + signal_to_vertices(s, s.P @ A.T - s.P))


def test_roundtrip_error_shrinks_with_level():
    V, F, S = _random_star(3000, 3)
    errors = [sample_surface(V, F, S, level=L).diagnostics for L in (3, 5, 7)]
    maxima = [d["roundtrip_max_rel"] for d in errors]
    rms = [d["roundtrip_rms_rel"] for d in errors]
    assert maxima[2] < maxima[1] < maxima[0]
    assert rms[2] < rms[1] < rms[0] and rms[2] < 2e-3
    V_rt = signal_to_vertices(sample_surface(V, F, S, level=5), sample_surface(V, F, S, level=5).P)
    assert np.isclose(np.linalg.norm(V_rt - V, axis=1).max() / bounding_box_diagonal(V), maxima[1])


def test_default_level_and_other_bases():
    V, F, S = _random_star(700, 4)
    s = sample_surface(V, F, S)
    assert s.level == choose_level(700) == 4  # 642 < 700 <= 2562 samples
    assert s.n_samples == 2562
    for base in ("octahedron", "tetrahedron"):
        s = sample_surface(V, F, S, base=base, level=3)
        assert s.base == base and s.hierarchy.base == base
        assert s.diagnostics["unlocated_samples"] == 0
        assert np.array_equal(resample_mesh(V, s, s.P), V)


def test_choose_level():
    assert choose_level(0) == 0
    assert choose_level(12) == 0
    assert choose_level(13) == 1
    assert choose_level(2562) == 4
    assert choose_level(2563) == 5
    assert choose_level(10**8) == 8
    assert choose_level(7, "octahedron") == 1
    assert choose_level(4, "tetrahedron") == 0
    with pytest.raises(ValueError, match="n_vertices"):
        choose_level(-1)
    with pytest.raises(ValueError, match="base"):
        choose_level(10, "cube")


def test_vertex_normals_of_an_icosphere_point_outward():
    h = subdivided_sphere("icosahedron", 3)
    N = vertex_normals(np.array(h.vertices), np.array(h.faces[3]))
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0)
    assert np.einsum("ij,ij->i", N, h.vertices).min() > 0.999


def test_sampling_pickles_small_and_keeps_working():
    V, F, S = _random_star(800, 5)
    s = sample_surface(V, F, S, level=4)
    t = pickle.loads(pickle.dumps(s))
    assert t.hierarchy is s.hierarchy
    assert np.array_equal(resample_mesh(V, t, t.P), V)
    signal = SampledSignal(s.P, s)
    assert signal.values.shape == (s.n_samples, 3)
    with pytest.raises(ValueError, match="values"):
        SampledSignal(s.P[:-1], s)


def test_invalid_input_raises():
    V, F, S = _random_star(300, 6)
    with pytest.raises(ValueError, match="one direction per vertex"):
        sample_surface(V, F, S[:-1])
    with pytest.raises(ValueError, match="base"):
        sample_surface(V, F, S, base="cube")
    with pytest.raises(ValueError, match="level"):
        sample_surface(V, F, S, level=-1)
    with pytest.raises(ValueError, match="V must be"):
        sample_surface(V[:, :2], F, S)
    s = sample_surface(V, F, S, level=2)
    with pytest.raises(ValueError, match="signal"):
        signal_to_vertices(s, np.zeros((s.n_samples + 1, 3)))
    with pytest.raises(ValueError, match="new_signal"):
        resample_mesh(V, s, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="V must be"):
        resample_mesh(V[:-1], s, s.P)


@pytest.mark.models
def test_real_mesh_with_the_conformal_parameterization():
    from conftest import shared_model

    igl = pytest.importorskip("igl")
    parameterize = pytest.importorskip("meshmark.plugins.parameterize")
    V, F = igl.read_triangle_mesh(str(shared_model("spot.obj")))[:2]
    S = parameterize.conformal_sphere(V, F)
    s = sample_surface(V, F, S, level=6)
    assert s.diagnostics["unlocated_samples"] == 0 and s.diagnostics["unlocated_vertices"] == 0
    assert np.array_equal(resample_mesh(s.V, s, s.P), s.V)
    assert s.diagnostics["roundtrip_rms_rel"] < 0.05
