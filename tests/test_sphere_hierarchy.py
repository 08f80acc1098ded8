"""The subdivided-sphere hierarchy: counts, prefix order, geometry, Butterfly stencils, location."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.geometry import spherical_triangle_areas
from meshmark.plugins.sample.locate import locate_on_sphere
from meshmark.plugins.sphere import (
    BASES,
    MAX_LEVEL,
    base_polyhedron,
    locate_in_hierarchy,
    sample_count,
    subdivided_sphere,
    vertex_dual_areas,
)

EXPECTED_COUNTS = {
    "icosahedron": [12, 42, 162, 642, 2562, 10242, 40962, 163842],
    "octahedron": [6, 18, 66, 258, 1026, 4098],
    "tetrahedron": [4, 10, 34, 130, 514, 2050],
}


def _cyclic_faces(F):
    """Set of faces as tuples rotated so the smallest index comes first (orientation kept)."""
    out = set()
    for a, b, c in F.tolist():
        r = min((a, b, c), (b, c, a), (c, a, b))
        out.add(r)
    return out


def _has_oriented(faces, a, b, c):
    return min((a, b, c), (b, c, a), (c, a, b)) in faces


@pytest.mark.parametrize("base", BASES)
def test_counts_match_closed_form(base):
    levels = len(EXPECTED_COUNTS[base]) - 1
    h = subdivided_sphere(base, levels)
    assert list(h.counts) == EXPECTED_COUNTS[base]
    assert [sample_count(base, j) for j in range(levels + 1)] == EXPECTED_COUNTS[base]
    assert h.vertices.shape == (h.counts[-1], 3)
    assert [f.shape[0] for f in h.faces] == [len(base_polyhedron(base)[1]) * 4**j for j in range(levels + 1)]


@pytest.mark.parametrize("base", BASES)
def test_levels_are_prefixes(base):
    fine = subdivided_sphere(base, 4)
    for j in range(5):
        coarse = subdivided_sphere(base, j)
        assert np.array_equal(fine.vertices[: fine.counts[j]], coarse.vertices)
        assert np.array_equal(fine.faces[j], coarse.faces[j])
        assert fine.faces[j].max() < fine.counts[j]
    for j in range(4):
        assert np.array_equal(fine.stencils[j], subdivided_sphere(base, j + 1).stencils[j])


@pytest.mark.parametrize("base", BASES)
def test_closed_outward_manifold_on_unit_sphere(base):
    h = subdivided_sphere(base, 3)
    assert np.allclose(np.linalg.norm(h.vertices, axis=1), 1.0, atol=1e-15)
    for j, F in enumerate(h.faces):
        V = h.vertices[: h.counts[j]]
        n = V.shape[0]
        edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        _, multiplicity = np.unique(edges[:, 0] * n + edges[:, 1], return_counts=True)
        assert np.all(multiplicity == 2)
        assert n - multiplicity.size + F.shape[0] == 2  # Euler characteristic of the sphere
        det = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]]))
        assert np.all(det > 0)
        assert np.isclose(spherical_triangle_areas(V, F).sum(), 4 * np.pi, rtol=1e-12)


@pytest.mark.parametrize("base", BASES)
def test_new_vertices_are_projected_midpoints(base):
    h = subdivided_sphere(base, 3)
    for j in range(3):
        v1, v2 = h.parents(j).T
        mid = h.vertices[v1] + h.vertices[v2]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        assert np.allclose(h.vertices[h.counts[j] : h.counts[j + 1]], mid, atol=1e-15)
        assert np.all(v1 < v2)
        keys = v1 * h.counts[j] + v2
        assert np.all(np.diff(keys) > 0)  # lexicographic parent-edge order, no repeats


@pytest.mark.parametrize("base", BASES)
def test_butterfly_stencil_is_made_of_the_right_triangles(base):
    h = subdivided_sphere(base, 3)
    for j in range(3):
        faces = _cyclic_faces(h.faces[j])
        st = h.stencil(j)
        for i in range(0, len(st["v1"]), max(1, len(st["v1"]) // 60)):
            v1, v2, f1, f2, e1, e2, e3, e4 = (int(st[k][i]) for k in ("v1", "v2", "f1", "f2", "e1", "e2", "e3", "e4"))
            assert _has_oriented(faces, v1, v2, f1)
            assert _has_oriented(faces, v2, v1, f2)
            assert _has_oriented(faces, v1, f1, e1)  # across (v1, f1)
            assert _has_oriented(faces, f2, v1, e2)  # across (v1, f2)
            assert _has_oriented(faces, f1, v2, e3)  # across (v2, f1)
            assert _has_oriented(faces, v2, f2, e4)  # across (v2, f2)


def test_icosahedron_stencil_by_hand_and_distinct():
    h = subdivided_sphere("icosahedron", 3)
    # edge (0, 1): faces (0,1,7) and (0,5,1); wings across (0,7): (0,7,10); (0,5): (0,11,5);
    # (1,7): (7,1,8); (1,5): (1,5,9)
    assert h.stencils[0][0].tolist() == [0, 1, 7, 5, 10, 11, 8, 9]
    for j in range(3):
        st = np.sort(h.stencils[j], axis=1)
        assert np.all(np.diff(st, axis=1) > 0)  # 8 distinct sites everywhere on the icosahedron


def test_cache_and_read_only():
    a = subdivided_sphere("octahedron", 3)
    assert subdivided_sphere("octahedron", 3) is a
    with pytest.raises(ValueError):
        a.vertices[0, 0] = 2.0
    with pytest.raises(ValueError):
        a.faces[1][0, 0] = 0


def test_dual_areas_sum_to_sphere():
    h = subdivided_sphere("icosahedron", 4)
    for j in (0, 2, 4):
        areas = h.dual_areas(j)
        assert areas.shape == (h.counts[j],)
        assert np.isclose(areas.sum(), 4 * np.pi, rtol=1e-12)
        assert np.all(areas > 0)
    assert np.allclose(h.dual_areas(0), 4 * np.pi / 12)
    V, F = base_polyhedron("tetrahedron")
    assert np.allclose(vertex_dual_areas(V, F), np.pi)


@pytest.mark.parametrize(
    "base, level", [("cube", 2), ("icosahedron", -1), ("icosahedron", MAX_LEVEL + 1), ("icosahedron", 1.5)]
)
def test_invalid_arguments_raise(base, level):
    with pytest.raises(ValueError):
        subdivided_sphere(base, level)


def test_stencil_level_out_of_range_raises():
    h = subdivided_sphere("tetrahedron", 2)
    with pytest.raises(ValueError):
        h.stencil(2)
    with pytest.raises(ValueError):
        h.parents(-1)
    with pytest.raises(ValueError):
        h.dual_areas(3)


@pytest.mark.parametrize("base", BASES)
def test_locate_in_hierarchy_matches_brute_force(base):
    rng = np.random.default_rng(3)
    Q = rng.normal(size=(4000, 3))
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    h = subdivided_sphere(base, 4)
    face, bary, unlocated = locate_in_hierarchy(h, Q)
    ref_face, _ = locate_on_sphere(h.vertices, h.faces[4], Q)
    assert unlocated == 0
    assert np.array_equal(face, ref_face)
    assert bary.min() >= -1e-12 and np.allclose(bary.sum(axis=1), 1.0)
    P = np.einsum("ij,ijk->ik", bary, h.vertices[h.faces[4][face]])
    assert np.allclose(P / np.linalg.norm(P, axis=1, keepdims=True), Q, atol=1e-13)
    # coarser target level and queries exactly on vertices and edge midpoints
    face2, _, unlocated2 = locate_in_hierarchy(h, h.vertices, level=2)
    assert unlocated2 == 0 and face2.max() < h.faces[2].shape[0]
    with pytest.raises(ValueError):
        locate_in_hierarchy(h, Q, level=5)


@pytest.mark.parametrize("base", BASES)
def test_locate_in_hierarchy_on_and_next_to_base_edges(base):
    # the base face is picked as the nearest face centre: exact for the regular bases, and
    # queries on (or a rounding error away from) base edges and vertices still get a face
    # that holds them, at every target level
    h = subdivided_sphere(base, 5)
    V0, F0 = base_polyhedron(base)
    t = np.linspace(0.0, 1.0, 41)[:, None, None]
    a, b = V0[F0[:, 0]], V0[F0[:, 1]]
    on_edges = (1 - t) * a[None] + t * b[None]
    Q = np.concatenate([on_edges.reshape(-1, 3), V0])
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    rng = np.random.default_rng(4)
    Q = np.concatenate([Q, Q + 1e-13 * rng.normal(size=Q.shape)])
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    for level in (0, 1, 3, 5):
        face, bary, unlocated = locate_in_hierarchy(h, Q, level=level)
        assert unlocated == 0
        assert bary.min() >= -1e-9 and np.allclose(bary.sum(axis=1), 1.0)
        P = np.einsum("ij,ijk->ik", bary, h.vertices[h.faces[level][face]])
        assert np.allclose(P / np.linalg.norm(P, axis=1, keepdims=True), Q, atol=1e-12)


def test_locate_in_hierarchy_rejects_bad_queries():
    h = subdivided_sphere("icosahedron", 2)
    with pytest.raises(ValueError, match="Q must be"):
        locate_in_hierarchy(h, np.ones((4, 2)))
    with pytest.raises(ValueError, match="level must be"):
        locate_in_hierarchy(h, np.ones((4, 3)), level=-1)
