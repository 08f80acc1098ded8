"""The geometry kernels: closed forms on the platonic solids and icospheres, libigl cross-checks, validators."""

from __future__ import annotations

import igl
import numpy as np
import pytest
from meshmark.plugins import geometry as g
from meshmark.plugins.sphere import subdivided_sphere

SQRT3 = np.sqrt(3.0)


def _torus(rings: int = 8, sides: int = 6):
    """A closed torus grid (genus 1, Euler characteristic 0)."""
    u, v = np.meshgrid(np.arange(rings), np.arange(sides), indexing="ij")
    theta, phi = 2 * np.pi * u.ravel() / rings, 2 * np.pi * v.ravel() / sides
    V = np.stack([(2 + np.cos(phi)) * np.cos(theta), (2 + np.cos(phi)) * np.sin(theta), np.sin(phi)], axis=1)
    idx = lambda i, j: (i % rings) * sides + (j % sides)  # noqa: E731
    quads = [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)) for i in range(rings) for j in range(sides)]
    F = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))], dtype=np.int64)
    return V, F


# ---------------------------------------------------------------------------------- areas, volumes, normals
def test_tetrahedron_closed_forms(tetrahedron):
    V, F = tetrahedron  # inscribed in the unit sphere: edge sqrt(8/3)
    assert np.allclose(g.triangle_areas(V, F), 2 / SQRT3)
    assert np.allclose(g.vertex_areas(V, F), 2 / SQRT3)  # three faces per vertex, a third of each
    assert g.signed_volume(V, F) == pytest.approx(8 / (9 * SQRT3))
    assert g.signed_volume(V, F[:, ::-1]) == pytest.approx(-8 / (9 * SQRT3))
    assert np.allclose(g.spherical_triangle_areas(V, F), np.pi)
    assert np.allclose(g.signed_spherical_triangle_areas(V, F), np.pi)
    assert np.allclose(g.signed_spherical_triangle_areas(V, F[:, ::-1]), -np.pi)
    assert np.allclose(g.spherical_triangle_areas(V, F[:, ::-1]), np.pi)  # unsigned: either orientation
    assert np.allclose(g.vertex_normals(V, F), V)  # by symmetry, the vertex direction
    assert np.allclose(g.triple_products(V, F), 6 * g.signed_volume(V, F) / 4)


def test_octahedron_closed_forms(octahedron):
    V, F = octahedron
    assert np.allclose(g.triangle_areas(V, F), SQRT3 / 2)
    assert g.signed_volume(V, F) == pytest.approx(4 / 3)
    assert g.signed_volume(V + [5.0, -7.0, 11.0], F) == pytest.approx(4 / 3)  # any position
    assert np.allclose(g.spherical_triangle_areas(V, F), np.pi / 2)
    centres = V[F].mean(axis=1)
    assert np.allclose(g.face_normals(V, F), centres / np.linalg.norm(centres, axis=1, keepdims=True))
    assert np.allclose(g.vertex_normals(V, F), V)


@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_icosphere_areas_volumes_and_counts(level):
    V, F = g.icosphere(level)
    assert V.shape == (10 * 4**level + 2, 3) and F.shape == (20 * 4**level, 3) and F.dtype == np.int64
    assert np.allclose(np.linalg.norm(V, axis=1), 1.0)
    assert g.spherical_triangle_areas(V, F).sum() == pytest.approx(4 * np.pi, rel=1e-12)
    assert g.signed_spherical_triangle_areas(V, F).sum() == pytest.approx(4 * np.pi, rel=1e-12)
    area, volume = g.triangle_areas(V, F).sum(), g.signed_volume(V, F)
    assert 0 < area < 4 * np.pi and 0 < volume < 4 * np.pi / 3  # inscribed polyhedra
    assert (g.triple_products(V, F) > 0).all()  # outward
    counts = g.topology_counts(F, len(V))
    assert counts["edges"] == 30 * 4**level and counts["euler_characteristic"] == 2
    assert counts["boundary_loops"] == 0 and counts["components"] == 1
    assert np.einsum("ij,ij->i", g.vertex_normals(V, F), V).min() > 0.79  # level 0: cos(arctan(0.75))


def test_icosphere_converges_to_the_sphere():
    areas = [g.triangle_areas(*g.icosphere(level)).sum() for level in range(5)]
    volumes = [g.signed_volume(*g.icosphere(level)) for level in range(5)]
    assert np.all(np.diff(areas) > 0) and np.all(np.diff(volumes) > 0)
    assert areas[-1] == pytest.approx(4 * np.pi, rel=2e-3) and volumes[-1] == pytest.approx(4 * np.pi / 3, rel=3e-3)


@pytest.mark.parametrize("base", g.PLATONIC_SOLIDS)
def test_icosphere_is_the_finest_level_of_the_sampling_hierarchy(base):
    h = subdivided_sphere(base, 3)
    V, F = g.icosphere(3, base)
    assert np.array_equal(V, h.vertices) and np.array_equal(F, h.faces[-1])


def test_subdivision_order_and_parents(octahedron):
    V, F = g.platonic_solid("octahedron")
    V2, F2, parents = g.subdivide_on_sphere(V, F)
    assert np.array_equal(parents, g.unique_edges(F))  # one new vertex per edge, lexicographic
    mid = V[parents[:, 0]] + V[parents[:, 1]]
    assert np.allclose(V2[len(V):], mid / np.linalg.norm(mid, axis=1, keepdims=True))
    m = len(F)
    assert np.array_equal(F2[:m, 0], F[:, 0]) and np.array_equal(F2[m:2 * m, 0], F[:, 1])
    assert np.array_equal(F2[2 * m:3 * m, 0], F[:, 2]) and (F2[3 * m:] >= len(V)).all()


def test_areas_and_normals_agree_with_libigl():
    rng = np.random.default_rng(0)
    V, F = g.icosphere(2)
    V = V * (1 + 0.2 * rng.random((len(V), 1)))
    assert np.allclose(g.triangle_areas(V, F), igl.doublearea(V, F) / 2, rtol=1e-12)
    assert np.allclose(g.triangle_areas(V, F), 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]],
                                                                             V[F[:, 2]] - V[F[:, 0]]), axis=1))
    ref = igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)
    assert np.allclose(g.vertex_normals(V, F), ref, atol=1e-12)
    assert np.allclose(g.face_normals(V, F), igl.per_face_normals(V, F, np.zeros(3)), atol=1e-12)


def test_degenerate_faces_and_unused_vertices_get_zero_normals(tetrahedron):
    V, F = tetrahedron
    V = np.vstack([V, [[9.0, 9.0, 9.0]]])  # unreferenced
    F = np.vstack([F, [[0, 0, 1]]])  # a repeated corner: zero area
    assert g.triangle_areas(V, F)[-1] == 0 and not g.face_normals(V, F)[-1].any()
    assert not g.vertex_normals(V, F)[-1].any() and g.vertex_areas(V, F)[-1] == 0
    assert np.isfinite(g.vertex_normals(V, F)).all()


# ----------------------------------------------------------------------------------- edges, adjacency, topology
def test_unique_edges_counts_and_order(tetrahedron):
    _, F = tetrahedron
    edges, counts = g.unique_edges(F, return_counts=True)
    assert edges.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]] and (counts == 2).all()
    open_edges, open_counts = g.unique_edges(F[1:], 4, return_counts=True)
    assert sorted(open_edges[open_counts == 1].tolist()) == [[0, 1], [0, 2], [1, 2]]  # face 0's sides
    V, F = g.icosphere(2)
    reference = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    assert np.array_equal(g.unique_edges(F), reference)
    libigl = np.sort(igl.edges(F), axis=1)
    assert np.array_equal(libigl[np.lexsort(libigl.T[::-1])], reference)  # same edges, libigl's own order
    assert g.unique_edges(np.zeros((0, 3), np.int64)).shape == (0, 2)


def test_uniform_adjacency_and_lists(tetrahedron):
    _, F = tetrahedron
    A = g.uniform_adjacency(F, 5)  # vertex 4 unused: an empty row
    assert A.shape == (5, 5) and A.dtype == np.float64
    assert np.array_equal(A.toarray()[:4, :4], np.ones((4, 4)) - np.eye(4)) and A[4].nnz == 0
    V, F = g.icosphere(2)
    A = g.uniform_adjacency(F, len(V))
    assert (A != igl.adjacency_matrix(F).astype(float)).nnz == 0
    indptr, indices = g.adjacency_lists(F, len(V))
    assert [indices[indptr[v]:indptr[v + 1]].tolist() for v in range(len(V))] == \
        [sorted(n) for n in igl.adjacency_list(F)]
    assert np.diff(indptr).min() == 5 and np.diff(indptr).max() == 6  # icosphere valences


def test_topology_counts_closed_open_pieces_and_handles(tetrahedron):
    V, F = tetrahedron
    t = g.topology_counts(F)
    assert (t["vertices"], t["edges"], t["faces"], t["euler_characteristic"]) == (4, 6, 4, 2)
    assert t["boundary_loops"] == 0 and t["components"] == 1 and t["unreferenced_vertices"] == 0
    opened = g.topology_counts(F[1:], 4)
    assert opened["boundary_loops"] == 1 and opened["boundary_edges"] == 3 and opened["euler_characteristic"] == 1
    two = g.topology_counts(np.vstack([F, F + 4]), 9)
    assert two["components"] == 2 and two["euler_characteristic"] == 4 and two["unreferenced_vertices"] == 1
    Vt, Ft = _torus()
    assert g.euler_characteristic(Ft, len(Vt)) == 0 and g.topology_counts(Ft)["boundary_loops"] == 0
    band = Ft[: 2 * 6 * 3]  # three rings of the torus: an open tube with two boundary loops
    tube = g.topology_counts(band, len(Vt))
    assert tube["boundary_loops"] == 2 and tube["components"] == 1 and tube["euler_characteristic"] == 0
    nonmanifold = g.topology_counts(np.vstack([F, [[0, 1, 4]]]), 5)
    assert nonmanifold["non_manifold_edges"] == 1 and nonmanifold["boundary_edges"] == 2
    empty = g.topology_counts(np.zeros((0, 3), np.int64), 3)
    assert empty["components"] == 0 and empty["unreferenced_vertices"] == 3 and empty["euler_characteristic"] == 0


@pytest.mark.parametrize("name", g.PLATONIC_SOLIDS)
def test_platonic_solids_are_unit_and_outward(name):
    V, F = g.platonic_solid(name)
    assert np.allclose(np.linalg.norm(V, axis=1), 1.0) and (g.triple_products(V, F) > 0).all()
    assert g.euler_characteristic(F) == 2
    assert g.spherical_triangle_areas(V, F).sum() == pytest.approx(4 * np.pi)


def test_connectivity_fingerprint(tetrahedron):
    _, F = tetrahedron
    fp = g.connectivity_fingerprint(4, F)
    assert len(fp) == 32 and int(fp, 16) >= 0
    assert g.connectivity_fingerprint(4, F.copy()) == fp and g.connectivity_fingerprint(4, F.astype(np.int32)) == fp
    assert g.connectivity_fingerprint(5, F) != fp
    assert g.connectivity_fingerprint(4, F[:, [1, 2, 0]]) != fp
    assert g.connectivity_fingerprint(4, F[:3]) != fp


# ----------------------------------------------------------------------------------------------- validators
def test_faces_must_be_an_m_by_3_integer_array():
    with pytest.raises(ValueError, match=r"F must be an \(m, 3\) integer array"):
        g.unique_edges(np.zeros((4, 2), dtype=np.int64))
    with pytest.raises(ValueError, match=r"F must be an \(m, 3\) integer array"):
        g.topology_counts(np.zeros((4, 3)))


def test_vertex_count_must_cover_the_face_indices(tetrahedron):
    _, F = tetrahedron
    with pytest.raises(ValueError, match="n_vertices is 3: pass the length of the vertex array"):
        g.uniform_adjacency(F, 3)
    with pytest.raises(ValueError, match="F indexes vertices -1"):
        g.unique_edges(F - 1, 4)


def test_unknown_solid_and_bad_levels_are_refused():
    with pytest.raises(ValueError, match="solid must be one of"):
        g.platonic_solid("cube")
    for level in (-1, 10, 2.0, True):
        with pytest.raises(ValueError, match="level must be an int in 0..9"):
            g.icosphere(level)
