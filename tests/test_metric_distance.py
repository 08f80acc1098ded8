"""Vertex and surface Hausdorff, MRMS, geometric error, and the metric.distortion stage."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.mesh import Mesh, bounding_box_diagonal
from meshmark.plugins.metric import (
    geometric_error,
    hausdorff_distance,
    mrms,
    sample_surface,
    surface_distance_summary,
    surface_distances,
    vertex_displacement,
    vertex_hausdorff,
)
from meshmark.plugins.metric.stages import distortion


def sphere(levels: int = 3):
    """Octahedron split 1:4 *levels* times and projected on the unit sphere (closed, outward)."""
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    for _ in range(levels):
        E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(E, axis=0, return_inverse=True)
        mid = len(V) + inv.reshape(3, -1).T  # (m, 3): midpoints of edges 01, 12, 20
        V = np.vstack([V, (V[uniq[:, 0]] + V[uniq[:, 1]]) / 2])
        a, b, c = F.T
        m01, m12, m20 = mid.T
        F = np.concatenate([np.c_[a, m01, m20], np.c_[m01, b, m12], np.c_[m20, m12, c], np.c_[m01, m12, m20]])
        V /= np.linalg.norm(V, axis=1, keepdims=True)
    return V, F.astype(np.int64)


def test_vertex_hausdorff_known(octahedron):
    V, _ = octahedron
    V2 = V.copy()
    V2[3] += [0.0, 0.3, 0.4]
    V2[1] += [0.1, 0.0, 0.0]
    assert vertex_hausdorff(V, V2) == pytest.approx(0.5)
    assert vertex_hausdorff(V, V2, relative=True) == pytest.approx(0.5 / (2 * np.sqrt(3)))
    assert vertex_displacement(V, V2).tolist() == pytest.approx([0, 0.1, 0, 0.5, 0, 0])


def test_vertex_metrics_need_same_count(octahedron):
    V, _ = octahedron
    with pytest.raises(ValueError, match="same count"):
        vertex_hausdorff(V, V[:5])
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        vertex_hausdorff(V, V[:, :2])


def test_hausdorff_of_mesh_with_itself_is_zero(tetrahedron):
    V, F = sphere(2)
    assert hausdorff_distance(V, F, V, F, samples=2000) == pytest.approx(0, abs=1e-12)
    assert mrms(V, F, V, F, samples=2000) == pytest.approx(0, abs=1e-12)
    Vt, Ft = tetrahedron
    assert hausdorff_distance(Vt, Ft, Vt, Ft) == pytest.approx(0, abs=1e-12)


def test_hausdorff_of_translated_copy_is_translation_length(octahedron):
    V, F = octahedron
    t = 0.05
    V2 = V + [t, 0, 0]
    assert hausdorff_distance(V, F, V2, F, samples=5000) == pytest.approx(t, rel=1e-9)
    assert vertex_hausdorff(V, V2) == pytest.approx(t)
    rel = hausdorff_distance(V, F, V2, F, samples=5000, relative=True)
    assert rel == pytest.approx(t / bounding_box_diagonal(V), rel=1e-9)
    assert geometric_error(V, F, V2, F, samples=5000) == rel
    # a general translation never gives a larger surface distance than its length
    Vs, Fs = sphere(2)
    shift = np.array([0.03, -0.02, 0.01])
    h = hausdorff_distance(Vs, Fs, Vs + shift, Fs, samples=3000)
    assert 0.5 * np.linalg.norm(shift) < h <= np.linalg.norm(shift) + 1e-12


def test_mrms_symmetric_and_bounded():
    V, F = sphere(3)
    rng = np.random.default_rng(1)
    V2 = V + rng.normal(scale=1e-3, size=V.shape)
    a = mrms(V, F, V2, F, samples=3000, seed=4)
    b = mrms(V2, F, V, F, samples=3000, seed=4)
    assert a == b
    assert 0 < a < hausdorff_distance(V, F, V2, F, samples=3000, seed=4)
    s = surface_distance_summary(V, F, V2, F, samples=3000, seed=4)
    assert s["mrms"] == max(s["rms_ab"], s["rms_ba"]) == a
    assert s["hausdorff"] == max(s["max_ab"], s["max_ba"])


def test_summary_max_equals_full_distances():
    V, F = sphere(3)
    rng = np.random.default_rng(2)
    V2 = V + rng.normal(scale=2e-3, size=V.shape)
    V2[7] *= 1.05  # one spike, a vertex is the farthest point
    d_ab, d_ba = surface_distances(V, F, V2, F, samples=1000, seed=3)
    s = surface_distance_summary(V, F, V2, F, samples=1000, seed=3)
    assert s["max_ab"] == d_ab.max() and s["max_ba"] == d_ba.max()
    assert s["rms_ab"] == pytest.approx(np.sqrt(np.mean(d_ab[:1000] ** 2)))
    assert d_ab.shape == (1000 + len(V),) and d_ba.shape == (1000 + len(V2),)
    assert s["hausdorff"] == pytest.approx(0.05, rel=0.2)


def test_unreferenced_vertices_are_ignored(octahedron):
    V, F = octahedron
    V2 = np.vstack([V, [[10.0, 10.0, 10.0]]])  # not part of any face
    d_ab, d_ba = surface_distances(V, F, V2, F, samples=100)
    assert d_ba.shape == (100 + 6,)
    assert hausdorff_distance(V, F, V2, F, samples=100) == pytest.approx(0, abs=1e-12)


def test_sample_surface_is_area_weighted_and_on_surface():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0], [0, 3, 0]], dtype=float)
    F = np.array([[0, 1, 2], [0, 3, 4]])  # areas 0.5 and 4.5 (the second contains the first)
    Vb = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [10, 0, 0], [10, 1, 0], [11, 0, 0]], dtype=float)
    Fb = np.array([[0, 1, 2], [3, 5, 4]])  # two disjoint faces of area 0.5
    P = sample_surface(Vb, Fb, 20000, seed=0)
    assert abs((P[:, 0] < 5).mean() - 0.5) < 0.02
    P = sample_surface(V, F, 4000, seed=0)
    assert np.all(P[:, 2] == 0) and np.all(P[:, :2] >= 0) and np.all(P[:, 0] + P[:, 1] <= 3 + 1e-12)
    assert np.array_equal(P, sample_surface(V, F, 4000, seed=0))


def test_surface_validators(octahedron):
    V, F = octahedron
    with pytest.raises(ValueError, match="triangles"):
        surface_distances(V, F, V, np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="samples"):
        sample_surface(V, F, -1)
    flat = np.zeros((3, 3))
    with pytest.raises(ValueError, match="diagonal"):
        hausdorff_distance(flat, np.array([[0, 1, 2]]), V, F, relative=True)


def test_distortion_stage_row():
    V, F = sphere(2)
    ref = Mesh(V, F, name="ball")
    marked = ref.replace(V=V + [0.02, 0, 0])
    row = distortion(marked, ref, samples=2000)
    diag = bounding_box_diagonal(V)
    assert row["model"] == "ball"
    assert row["vertex_hausdorff_rel"] == pytest.approx(0.02 / diag)
    assert 0 < row["hausdorff_rel"] <= 0.02 / diag + 1e-12
    assert 0 < row["mrms_rel"] < row["hausdorff_rel"]
    assert row["geometric_error"] == row["hausdorff_rel"]
    coarse = Mesh(*sphere(1), name="ball")
    assert "vertex_hausdorff_rel" not in distortion(coarse, ref, samples=500)
