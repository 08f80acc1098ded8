"""topology_report and check_sphere_topology on closed-form meshes built by hand."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.prepare import MeshTopologyError, check_sphere_topology, topology_report
from meshmark.plugins.prepare.topology import edge_table, face_components, unique_rows, vertex_fans

# ---------------------------------------------------------------------------------------------
# meshes built by hand (also used by test_prepare_repair.py)


def tetra():
    V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) / np.sqrt(3)
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], dtype=np.int64)
    return V, F


def octa():
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
                 dtype=np.int64)
    return V, F


def cube():
    """Unit cube, 8 vertices, 12 outward triangles."""
    V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    F = np.array([t for a, b, c, d in quads for t in ([a, b, c], [a, c, d])], dtype=np.int64)
    return V, F


def torus(n: int = 12, m: int = 8, R: float = 2.0, r: float = 0.7):
    """Grid torus: n x m vertices, 2 n m outward triangles, genus 1."""
    u, v = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.arange(m) * 2 * np.pi / m, indexing="ij")
    V = np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], -1)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a = i * m + j
    b = ((i + 1) % n) * m + j
    c = ((i + 1) % n) * m + (j + 1) % m
    d = i * m + (j + 1) % m
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V.reshape(-1, 3), F.astype(np.int64)


def two_tetras_sharing_a_vertex():
    """Pinched vertex 0: two tetrahedra touching at one point."""
    V, F = tetra()
    V2 = np.vstack([V, -V[1:] + 2 * V[0]])  # mirror through vertex 0
    F2 = np.where(F == 0, 0, F + 3)[:, [0, 2, 1]]  # mirrored copy, reoriented outward
    return V2, np.vstack([F, F2])


def two_components():
    V, F = tetra()
    V2, F2 = octa()
    return np.vstack([V, V2 + 5.0]), np.vstack([F, F2 + len(V)])


def three_faces_on_an_edge():
    """Three triangles on edge (0, 1): the smallest non-manifold edge."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]], dtype=float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]], dtype=np.int64)
    return V, F


# ---------------------------------------------------------------------------------------------
# building blocks


def test_edge_table_groups_half_edges(tetrahedron):
    V, F = tetrahedron
    table = edge_table(F)
    assert len(table.edges) == 6 and np.all(table.face_count == 2)
    assert np.all(table.edges[:, 0] < table.edges[:, 1])
    s, e = F.reshape(-1), F[:, [1, 2, 0]].reshape(-1)
    assert np.array_equal(table.edges[table.edge_of_halfedge], np.sort(np.stack([s, e], 1), axis=1))


def test_unique_rows_first_occurrence_and_inverse():
    X = np.array([[1.0, 2, 3], [0, 0, 0], [1, 2, 3], [0, 0, 0], [5, 5, 5]])
    first, inverse = unique_rows(X)
    assert first.tolist() == [0, 1, 4]
    assert inverse.tolist() == [0, 1, 0, 1, 2]


def test_face_components_and_fans_of_pinched_tetras():
    V, F = two_tetras_sharing_a_vertex()
    count, labels = face_components(F)
    assert count == 2 and labels[:4].tolist() == [0] * 4 and labels[4:].tolist() == [1] * 4
    fans = vertex_fans(F)
    fans_of_0 = np.unique(fans[F.reshape(-1) == 0])
    assert fans_of_0.size == 2


# ---------------------------------------------------------------------------------------------
# reports on closed-form meshes


def test_report_tetrahedron_is_a_sphere(tetrahedron):
    r = topology_report(*tetrahedron)
    assert (r["vertices"], r["faces"], r["edges"]) == (4, 4, 6)
    assert r["euler_characteristic"] == 2 and r["genus"] == 0 and r["genus_per_component"] == [0]
    assert r["closed"] and r["manifold"] and r["consistently_oriented"] and r["orientable"]
    assert r["components"] == 1 and r["boundary_loops"] == 0 and r["boundary_loop_lengths"] == []
    assert r["unreferenced_vertices"] == 0 and r["duplicate_vertices"] == 0
    assert r["degenerate_faces"] == 0 and r["duplicate_faces"] == 0
    assert r["non_manifold_edges"] == 0 and r["non_manifold_vertices"] == 0
    check_sphere_topology(r)


def test_report_octahedron_and_cube():
    for V, F, E in (octa() + (12,), cube() + (18,)):
        r = topology_report(V, F)
        assert r["edges"] == E and r["euler_characteristic"] == 2 and r["genus"] == 0
        assert r["closed"] and r["manifold"] and r["consistently_oriented"]


def test_report_torus_has_genus_one():
    V, F = torus()
    r = topology_report(V, F)
    assert (r["vertices"], r["faces"], r["edges"]) == (96, 192, 288)
    assert r["euler_characteristic"] == 0 and r["genus"] == 1
    assert r["closed"] and r["manifold"] and r["consistently_oriented"]
    with pytest.raises(MeshTopologyError) as err:
        check_sphere_topology(r)
    assert err.value.problem == "genus" and err.value.count == 1
    assert "genus 1" in str(err.value) and "radial" in str(err.value)


def test_report_open_octahedron_one_loop_disk():
    V, F = octa()
    r = topology_report(V, F[1:])
    assert r["boundary_loops"] == 1 and r["boundary_loop_lengths"] == [3]
    assert not r["closed"] and r["manifold"]
    assert r["euler_characteristic"] == 1 and r["genus"] == 0  # a disk: chi = 2 - 2g - b
    with pytest.raises(MeshTopologyError) as err:
        check_sphere_topology(r)
    assert err.value.problem == "open" and "3" in str(err.value)


def test_report_counts_duplicates_unreferenced_degenerate(octahedron):
    V, F = octahedron
    V2 = np.vstack([V, V[0], [[9.0, 9, 9]], V[2] + 1e-15])  # exact dup, unreferenced, near dup
    F2 = np.vstack([F, F[3], F[5][::-1], [[0, 0, 1]]])  # duplicate, reversed duplicate, degenerate
    r = topology_report(V2, F2, tolerance=1e-12)
    assert r["vertices"] == 9 and r["referenced_vertices"] == 6 and r["unreferenced_vertices"] == 3
    assert r["duplicate_vertices"] == 2 and r["duplicate_vertices_exact"] == 1
    assert r["duplicate_faces"] == 2 and r["degenerate_faces"] == 1
    assert topology_report(V2, F2, tolerance=0.0)["duplicate_vertices"] == 1


def test_zero_area_face_is_degenerate():
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], dtype=float)
    F = np.array([[0, 1, 2], [0, 1, 3]], dtype=np.int64)
    assert topology_report(V, F)["degenerate_faces"] == 1


def test_report_flipped_face_is_inconsistent(octahedron):
    V, F = octahedron
    F = F.copy()
    F[2] = F[2][::-1]
    r = topology_report(V, F)
    assert not r["consistently_oriented"] and r["orientable"] and r["closed"] and r["manifold"]


def test_report_pinched_vertex():
    r = topology_report(*two_tetras_sharing_a_vertex())
    assert r["non_manifold_vertices"] == 1 and r["examples"]["non_manifold_vertices"] == [0]
    assert r["non_manifold_edges"] == 0 and not r["manifold"]
    assert r["components"] == 2 and r["component_faces"] == [4, 4]
    assert r["genus_per_component"] == [0, 0] and r["genus"] == 0


def test_report_two_components():
    r = topology_report(*two_components())
    assert r["components"] == 2 and r["component_faces"] == [8, 4]
    assert r["euler_characteristic"] == 4 and r["genus"] == 0
    with pytest.raises(MeshTopologyError) as err:
        check_sphere_topology(r)
    assert err.value.problem == "components" and err.value.count == 2 and "8, 4" in str(err.value)


def test_report_non_manifold_edge():
    r = topology_report(*three_faces_on_an_edge())
    assert r["non_manifold_edges"] == 1 and r["examples"]["non_manifold_edges"] == [[0, 1]]
    assert not r["manifold"] and not r["consistently_oriented"]
    assert r["genus"] is None
    with pytest.raises(MeshTopologyError) as err:
        check_sphere_topology(r)
    assert err.value.problem == "non_manifold_edge" and err.value.where == [[0, 1]]


def test_report_moebius_strip_is_not_orientable():
    k = 8  # triangulated band with a half twist
    t = np.arange(k) * 2 * np.pi / k
    V = np.concatenate([np.stack([np.cos(t), np.sin(t), -0.2 * np.ones(k)], 1),
                        np.stack([np.cos(t), np.sin(t), 0.2 * np.ones(k)], 1)])
    F = []
    for i in range(k):
        a, b, c, d = i, i + 1, i + k, i + k + 1
        if i == k - 1:
            b, d = k, 0  # the twist: bottom joins top
        F += [[a, b, d], [a, d, c]]
    r = topology_report(V, np.array(F))
    assert not r["orientable"] and not r["consistently_oriented"] and r["genus"] is None
    assert r["boundary_loops"] == 1 and r["boundary_loop_lengths"] == [2 * k]


def test_check_sphere_topology_too_small_and_non_manifold_vertex():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    with pytest.raises(MeshTopologyError) as err:
        check_sphere_topology(topology_report(V, np.array([[0, 1, 2]])))
    assert err.value.problem == "too_small"
    V, F = two_tetras_sharing_a_vertex()
    r = topology_report(V, F)
    r["components"] = 1  # pretend: exercise the next check
    with pytest.raises(MeshTopologyError) as err:
        check_sphere_topology(r)
    assert err.value.problem == "non_manifold_vertex" and err.value.where == [0]


def test_report_empty_faces_and_validation():
    r = topology_report(np.zeros((4, 3)), np.zeros((0, 3), dtype=np.int64))
    assert r["faces"] == 0 and r["unreferenced_vertices"] == 4 and not r["closed"]
    with pytest.raises(ValueError, match="F indexes vertices outside"):
        topology_report(np.zeros((3, 3)), np.array([[0, 1, 5]]))
    with pytest.raises(ValueError, match=r"V must be \(n, 3\)"):
        topology_report(np.zeros((3, 2)), np.array([[0, 1, 2]]))


def test_report_is_plain_data(tetrahedron):
    import json

    json.dumps(topology_report(*tetrahedron))


@pytest.mark.parametrize("seed", range(4))
def test_near_duplicate_groups_match_brute_force(seed):
    """The x-gap prefilter before the k-d tree loses no pair: same groups as all-pairs distances
    (clusters, chains a little under the radius apart, and many points sharing one x)."""
    from meshmark.plugins.prepare.topology import duplicate_vertex_groups
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(seed)
    base = rng.random((60, 3))
    base[:20, 0] = 0.5  # a plane of equal x: the prefilter keeps all of them, the tree decides
    r = 1e-3 * np.linalg.norm(base.max(0) - base.min(0))
    near = base[rng.integers(0, 60, 40)] + rng.normal(0, 0.4 * r, (40, 3))
    chain = base[0] + np.outer(np.arange(1, 6), [0.9 * r, 0, 0])  # single linkage along x
    V = np.vstack([base, near, chain, base[:5]])  # and exact duplicates
    rep = duplicate_vertex_groups(V, 1e-3)
    d = np.linalg.norm(V[:, None] - V[None], axis=2)
    _, lab = connected_components(d <= r, directed=False)
    expected = np.array([np.flatnonzero(lab == lab[i]).min() for i in range(len(V))])
    assert np.array_equal(rep, expected)
    assert (rep != np.arange(len(V))).sum() >= 30  # the case is not trivial


@pytest.mark.parametrize("seed", range(12))
def test_report_shortcuts_agree_with_the_direct_computations(seed):
    """The report skips the duplicate-face search and the orientation classes when the edge table
    proves them empty; on random edits of closed meshes (duplicated, flipped, extra, dropped
    faces) its answers equal the direct computations."""
    from meshmark.plugins.prepare.topology import duplicate_face_mask, orientation_classes

    rng = np.random.default_rng(seed)
    V, F = (octa, cube, tetra)[seed % 3]()
    F = F.copy()
    edits = rng.integers(0, 4, size=rng.integers(0, 4))
    for e in edits:
        f = F[rng.integers(len(F))]
        if e == 0:
            F = np.vstack([F, f[::-1] if rng.random() < 0.5 else f])  # a duplicate
        elif e == 1:
            k = rng.integers(len(F))
            F[k] = F[k, ::-1]  # a flipped face
        elif e == 2:
            F = np.vstack([F, rng.choice(len(V), 3, replace=False)])  # an extra face
        else:
            F = np.delete(F, rng.integers(len(F)), axis=0)  # a hole
    r = topology_report(V, F)
    assert r["duplicate_faces"] == int(duplicate_face_mask(F).sum())
    keep, flip = orientation_classes(F)
    assert r["orientable"] == bool(not (keep == flip).any())
