"""Each repair alone on small hand-made meshes, then prepare_mesh, lift_to_input and the stage."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare import (
    MeshTopologyError,
    Prepared,
    boundary_loops,
    drop_degenerate_faces,
    drop_duplicate_faces,
    drop_unreferenced_vertices,
    fill_holes,
    keep_largest_component,
    lift_to_input,
    merge_duplicate_vertices,
    orient_faces,
    orient_outward,
    prepare_mesh,
    signed_volume,
    split_pinched_vertices,
    topology_report,
)

from tests.test_prepare_topology import (
    cube,
    octa,
    tetra,
    three_faces_on_an_edge,
    torus,
    two_components,
    two_tetras_sharing_a_vertex,
)


def seam_octahedron():
    """Octahedron whose vertex 0 is duplicated (index 6) along a seam: faces 4..7 use the copy."""
    V, F = octa()
    V = np.vstack([V, V[0]])
    F = F.copy()
    F[4:][F[4:] == 0] = 6
    return V, F


def face_normals(V, F):
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


# ---------------------------------------------------------------------------------------------
# single repairs


def test_merge_duplicate_vertices_closes_a_seam():
    V, F = seam_octahedron()
    assert not topology_report(V, F)["closed"]
    V2, F2, index = merge_duplicate_vertices(V, F)
    assert len(V2) == 6 and index.tolist() == [0, 1, 2, 3, 4, 5, 0]
    assert np.array_equal(V2, V[:6])
    r = topology_report(V2, F2)
    assert r["closed"] and r["manifold"] and r["genus"] == 0


def test_merge_keeps_first_occurrence_order_and_tolerance():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 1e-9], [0, 0, 1]], dtype=float)
    F = np.array([[0, 1, 2], [3, 4, 2]], dtype=np.int64)  # all boundary vertices
    _, _, index = merge_duplicate_vertices(V, F, tolerance=1e-12)
    assert index.tolist() == [0, 1, 2, 3, 4]
    V2, F2, index = merge_duplicate_vertices(V, F, tolerance=1e-6)
    assert index.tolist() == [0, 1, 2, 1, 3] and np.array_equal(V2, V[[0, 1, 2, 4]])
    assert F2.tolist() == [[0, 1, 2], [1, 3, 2]]
    with pytest.raises(ValueError, match="tolerance"):
        merge_duplicate_vertices(V, F, tolerance=-1.0)


def test_merge_leaves_coincident_interior_vertices_apart():
    # two closed tetrahedra touching at a point, each with its own copy of the point: merging would pinch
    V, F = two_tetras_sharing_a_vertex()
    V = np.vstack([V, V[0]])
    F = F.copy()
    F[4:][F[4:] == 0] = 7
    _, _, index = merge_duplicate_vertices(V, F)
    assert index[7] == 7
    _, _, index = merge_duplicate_vertices(V, F, boundary_only=False)
    assert index[7] == 0


def test_drop_unreferenced_vertices():
    V, F = octa()
    V = np.insert(V, 2, [[7.0, 7, 7]], axis=0)  # unreferenced vertex at index 2
    F = np.where(F >= 2, F + 1, F)
    V2, F2, index = drop_unreferenced_vertices(V, F)
    assert index.tolist() == [0, 1, -1, 2, 3, 4, 5]
    assert np.array_equal(V2, octa()[0]) and np.array_equal(F2, octa()[1])


def test_drop_degenerate_and_duplicate_faces():
    V, F = octa()
    F2 = np.vstack([F, [[0, 0, 2]], F[1], F[2][::-1]])
    F3, keep = drop_degenerate_faces(V, F2)
    assert keep.tolist() == [True] * 8 + [False, True, True] and len(F3) == 10
    F4, keep = drop_duplicate_faces(F3)
    assert keep.tolist() == [True] * 8 + [False, False] and np.array_equal(F4, F)


def test_orient_faces_fixes_one_flipped_face():
    V, F = octa()
    bad = F.copy()
    bad[3] = bad[3][[0, 2, 1]]
    F2, flipped = orient_faces(bad)
    assert flipped.tolist() == [False, False, False, True, False, False, False, False]
    assert np.array_equal(F2, F) and topology_report(V, F2)["consistently_oriented"]


def test_orient_faces_keeps_the_first_face_and_outward_flips_inside_out():
    V, F = cube()
    inside_out = F[:, [0, 2, 1]]
    F2, flipped = orient_faces(inside_out)
    assert not flipped.any() and signed_volume(V, F2) == pytest.approx(-1.0)
    F3, flipped = orient_outward(V, F2)
    assert flipped.all() and signed_volume(V, F3) == pytest.approx(1.0)
    F4, flipped = orient_outward(V, F3)
    assert not flipped.any()


def test_orient_faces_refuses_non_manifold_edge():
    with pytest.raises(MeshTopologyError) as err:
        orient_faces(three_faces_on_an_edge()[1])
    assert err.value.problem == "non_manifold_edge"


def test_split_pinched_vertex_gives_one_vertex_per_fan():
    V, F = two_tetras_sharing_a_vertex()
    V2, F2, origin = split_pinched_vertices(V, F)
    assert len(V2) == 8 and origin.tolist() == [0, 1, 2, 3, 4, 5, 6, 0]
    assert np.array_equal(V2[7], V[0])
    assert np.array_equal(F2[:4], F[:4])  # first fan keeps the index
    assert (F2[4:] == 7).sum() == 3 and not (F2[4:] == 0).any()
    r = topology_report(V2, F2)
    assert r["manifold"] and r["non_manifold_vertices"] == 0 and r["components"] == 2


def test_split_leaves_manifold_mesh_alone(octahedron):
    V, F = octahedron
    V2, F2, origin = split_pinched_vertices(V, F)
    assert np.array_equal(V2, V) and np.array_equal(F2, F) and origin.tolist() == list(range(6))


def test_keep_largest_component():
    V, F = two_components()
    F2, keep = keep_largest_component(F)
    assert keep.tolist() == [False] * 4 + [True] * 8 and len(F2) == 8


def test_boundary_loop_follows_face_orientation():
    V, F = octa()
    loops = boundary_loops(F[1:])
    assert len(loops) == 1 and loops[0].tolist() == [0, 4, 2]  # against the removed face (0, 2, 4)


def test_fill_octahedron_minus_one_face():
    V, F = octa()
    V2, F2, filled, open_loops = fill_holes(V, F[1:], max_edges=3)
    assert open_loops == [] and len(V2) == 6 and filled.tolist() == [False] * 7 + [True]
    assert np.array_equal(np.sort(F2[-1]), [0, 2, 4])
    r = topology_report(V2, F2)
    assert r["closed"] and r["manifold"] and r["consistently_oriented"] and r["genus"] == 0
    _, _, _, open_loops = fill_holes(V, F[1:], max_edges=2)
    assert [lp.tolist() for lp in open_loops] == [[0, 4, 2]]


def wavy_hole(k: int = 40, star: bool = True):
    """A closed-ish surface: a hemisphere-like cap of triangles around a hole of k edges in the plane z=0.

    The hole's rim is a circle (star-shaped) or a deep crescent (not star-shaped from any point).
    """
    t = np.arange(k) * 2 * np.pi / k
    if star:
        rim = np.stack([np.cos(t) * (1 + 0.2 * np.cos(5 * t)), np.sin(t), 0.05 * np.sin(3 * t)], 1)
    else:  # a C shape: outer arc then inner arc back
        h = k // 2
        a = np.linspace(0.3, 2 * np.pi - 0.3, h)
        rim = np.concatenate([np.stack([np.cos(a), np.sin(a), 0 * a], 1),
                              np.stack([0.6 * np.cos(a[::-1]), 0.6 * np.sin(a[::-1]), 0 * a], 1)])
        k = len(rim)
    outer = rim * [1.3, 1.3, 1] + [0, 0, -0.5]
    apex = np.array([[0.0, 0.0, -1.5]])
    V = np.vstack([rim, outer, apex])
    F = []
    for i in range(k):
        j = (i + 1) % k
        F += [[i, k + i, k + j], [i, k + j, j], [k + i, 2 * k, k + j]]
    return V, np.array(F, dtype=np.int64)


def min_angles(V, F):
    """Smallest angle (degrees) of each triangle."""
    P = V[F]
    out = []
    for i in range(3):
        u, v = P[:, (i + 1) % 3] - P[:, i], P[:, (i + 2) % 3] - P[:, i]
        cos = np.einsum("ij,ij->i", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        out.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.min(out, axis=0)


@pytest.mark.parametrize("refine", [True, False])
@pytest.mark.parametrize("star", [True, False])
def test_fill_holes_does_not_fold(star, refine):
    V, F = wavy_hole(star=star)
    r0 = topology_report(V, F)
    assert r0["boundary_loops"] == 1 and r0["genus"] == 0 and r0["boundary_loop_lengths"] == [40]
    V2, F2, filled, open_loops = fill_holes(V, F, max_edges=200, refine=refine)
    r = topology_report(V2, F2)
    assert r["closed"] and r["manifold"] and r["consistently_oriented"] and r["genus"] == 0
    assert not open_loops and filled[len(F):].all() and not filled[: len(F)].any()
    assert np.array_equal(V2[: len(V)], V) and np.array_equal(F2[: len(F)], F)
    # the rim lies near z = 0 and the patch must face +z everywhere (no fold)
    n = face_normals(V2, F2[filled])
    assert np.all(n[:, 2] > 0)
    # projected areas add up to the hole's: no overlap
    rim = V[boundary_loops(F)[0]][:, :2]
    hole_area = 0.5 * abs(np.sum(rim[:, 0] * np.roll(rim[:, 1], -1) - np.roll(rim[:, 0], -1) * rim[:, 1]))
    assert np.sum(n[:, 2]) / 2 == pytest.approx(hole_area, rel=1e-9)
    added = len(V2) - len(V)
    angles = min_angles(V2, F2[filled])
    if refine:  # well-shaped triangles of about the rim's edge length
        assert added >= (50 if star else 1) and np.median(angles) > 30 and angles.min() > 15
    else:
        assert added == (1 if star else 0)


# ---------------------------------------------------------------------------------------------
# prepare_mesh


def test_prepare_clean_mesh_is_identity(octahedron):
    V, F = octahedron
    p = prepare_mesh(V, F)
    assert np.array_equal(p.V, V) and np.array_equal(p.F, F)
    assert p.input_index.tolist() == list(range(6)) and p.origin.tolist() == list(range(6))
    assert p.repairs == [] and p.added_vertices == 0 and not p.filled.any()
    assert p.report_before["genus"] == 0 and p.report_after["closed"]


def test_prepare_repairs_everything_at_once():
    V, F = seam_octahedron()  # seam duplicate at 6
    V = np.vstack([V, [[5.0, 5, 5]]])  # unreferenced vertex 7
    F = np.vstack([F, [[1, 1, 2]], F[0]])  # degenerate and duplicate face
    F[5] = F[5][::-1]  # one flipped face
    F = np.delete(F, 2, axis=0)  # a hole
    p = prepare_mesh(V, F)
    names = [r["repair"] for r in p.repairs]
    assert names == ["merge_duplicate_vertices", "drop_degenerate_faces", "drop_duplicate_faces",
                     "drop_unreferenced_vertices", "orient_consistently", "fill_holes"]
    assert {r["repair"]: r["count"] for r in p.repairs}["merge_duplicate_vertices"] == 1
    assert p.input_index.tolist() == [0, 1, 2, 3, 4, 5, 0, -1]
    r = p.report_after
    assert r["closed"] and r["manifold"] and r["consistently_oriented"] and r["genus"] == 0
    assert r["components"] == 1 and len(p.V) == 6 and len(p.F) == 8 and p.filled.sum() == 1
    assert signed_volume(p.V, p.F) > 0


def test_prepare_pinched_vertex_is_split_then_components_refused():
    V, F = two_tetras_sharing_a_vertex()
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, F)
    assert err.value.problem == "components" and err.value.count == 2
    assert "keep_largest_component=True" in str(err.value)


def test_prepare_pinched_vertex_in_one_component():
    # a torus pinched to a point: vertices of one meridian ring merged into vertex 0 (one component)
    V, F = torus(12, 8)
    ring = np.arange(8)  # ring i = 0, all j
    F = np.where(np.isin(F, ring), 0, F)
    F = F[~((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2]))]
    r0 = topology_report(V, F)
    assert r0["non_manifold_vertices"] == 1 and r0["components"] == 1
    p = prepare_mesh(V, F)
    assert {r["repair"]: r["count"] for r in p.repairs}["split_pinched_vertices"] == 1
    assert p.added_vertices == 1 and p.origin[-1] == 0
    assert p.report_after["manifold"] and p.report_after["genus"] == 0  # the handle was cut
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, F, split_pinched=False)
    assert err.value.problem == "non_manifold_vertex" and err.value.where == [0]


def test_prepare_keep_largest_component():
    V, F = two_components()
    p = prepare_mesh(V, F, keep_largest_component=True)
    assert p.input_index.tolist() == [-1] * 4 + list(range(6))
    assert np.array_equal(p.V, V[4:])
    assert {"repair": "drop_small_components", "count": 1, "faces": 4} in p.repairs


def test_prepare_refuses_non_manifold_edge():
    V, F = three_faces_on_an_edge()
    V = np.vstack([V, [[3.0, 3, 3]]])
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, F)
    e = err.value
    assert e.problem == "non_manifold_edge" and e.count == 1 and e.where == [[0, 1]]
    assert "non-manifold" in str(e) and "[[0, 1]]" in str(e)


def test_prepare_open_beyond_fill_limit():
    V, F = wavy_hole(40)
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, F, fill_holes_max=39)
    assert err.value.problem == "open" and "40" in str(err.value) and "fill_holes_max" in str(err.value)
    p = prepare_mesh(V, F, fill_holes_max=40)
    assert p.report_after["closed"]


def test_prepare_genus_is_reported_not_refused():
    p = prepare_mesh(*torus())
    assert p.report_after["genus"] == 1 and p.repairs == []


def test_prepare_too_small_and_bad_parameters():
    V, F = tetra()
    for args in ((V[:3], F[:1]), (V, F[:0])):
        with pytest.raises(MeshTopologyError) as err:
            prepare_mesh(*args)
        assert err.value.problem == "too_small" and "at least 4" in str(err.value)
    with pytest.raises(MeshTopologyError) as err:  # only 3 vertices referenced
        prepare_mesh(np.vstack([V, V + 3]), F[:1])
    assert err.value.problem == "too_small"
    with pytest.raises(ValueError, match="fill_holes_max"):
        prepare_mesh(V, F, fill_holes_max=-1)
    with pytest.raises(ValueError, match="merge_tolerance"):
        prepare_mesh(V, F, merge_tolerance=float("nan"))


def test_prepare_does_not_mutate_inputs():
    V, F = seam_octahedron()
    V0, F0 = V.copy(), F.copy()
    prepare_mesh(V, F)
    assert np.array_equal(V, V0) and np.array_equal(F, F0)


# ---------------------------------------------------------------------------------------------
# lift_to_input and the stage


def test_lift_to_input():
    index = np.array([0, 1, -1, 0, 2])
    values = np.arange(6.0).reshape(3, 2)
    out = lift_to_input(values, index, fill=-9.0)
    assert out.tolist() == [[0, 1], [2, 3], [-9, -9], [0, 1], [4, 5]]
    assert lift_to_input(np.array([1.0, 2, 3]), index).tolist() == [1, 2, 0, 1, 3]
    with pytest.raises(ValueError, match="input_index refers"):
        lift_to_input(values, np.array([0, 3]))
    with pytest.raises(ValueError, match="input_index must be"):
        lift_to_input(values, np.array([0.0, 1.0]))


def test_lift_round_trip_on_prepared_mesh():
    V, F = seam_octahedron()
    V = np.vstack([V, [[5.0, 5, 5]]])
    p = prepare_mesh(V, F)
    moved = lift_to_input(p.V + 0.25, p.input_index, fill=np.nan)
    kept = p.input_index >= 0
    assert np.allclose(moved[kept], V[kept] + 0.25) and np.isnan(moved[~kept]).all()


def test_stage_prepare_wraps_prepare_mesh():
    from meshmark.flow import StageContext
    from meshmark.flow.stage import STAGE_ATTR
    from meshmark.plugins.prepare.stages import prepare

    (spec,) = getattr(prepare, STAGE_ATTR)
    assert spec.id == "mesh.prepare:default" and spec.inputs == ("mesh",) and spec.wants_context
    assert set(spec.params) == {"domain", "fill_holes_max", "merge_tolerance", "split_pinched", "keep_largest_component"}
    V, F = seam_octahedron()
    mesh = Mesh(V, F, name="seam")
    context = StageContext(node="prepare")
    out = prepare(mesh, context=context)
    assert isinstance(out, Prepared) and out.input is mesh and out.mesh.name == "seam"
    assert out.mesh.n_vertices == 6 and out.input_index.tolist() == [0, 1, 2, 3, 4, 5, 0]
    assert out.report["closed"] is False and out.report_after["closed"] is True
    assert out.mesh.meta["repairs"] == out.repairs and out.repairs[0]["repair"] == "merge_duplicate_vertices"
    assert any("merge_duplicate_vertices" in m for m in context.messages)
    assert np.array_equal(mesh.V, V)  # input untouched
    import pickle

    back = pickle.loads(pickle.dumps(out))  # a distributed executor ships it
    assert np.array_equal(back.input_index, out.input_index) and back.repairs == out.repairs


def test_stage_is_registered_by_the_engine():
    from meshmark.flow.plugins import load_plugins

    plugins = load_plugins(entry_points=False)
    spec = plugins.registry.get("mesh.prepare", "default")
    assert spec.params["fill_holes_max"].default == 200 and spec.params["merge_tolerance"].default == 1e-12
    assert not [e for e in plugins.errors if "prepare" in str(e)]


def test_flip_and_split_keeps_a_valid_triangulation():
    from meshmark.plugins.prepare.triangulate2d import _ear_clip, _flip_and_split

    rng = np.random.default_rng(3)
    k = 30
    t = np.sort(rng.uniform(0, 2 * np.pi, k))
    Q = np.stack([np.cos(t), np.sin(t)], 1) * rng.uniform(0.6, 1.0, k)[:, None]  # star, CCW
    area = 0.5 * np.sum(Q[:, 0] * np.roll(Q[:, 1], -1) - np.roll(Q[:, 0], -1) * Q[:, 1])
    ear = np.asarray(_ear_clip(Q, set()))
    for refine in (False, True):
        tri, X = _flip_and_split(Q, ear.tolist(), set(), refine)
        P = np.vstack([Q, X])
        a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
        signed = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
        assert np.all(signed > 0) and 0.5 * signed.sum() == pytest.approx(area, rel=1e-12)
        half = {(int(x), int(y)) for f in tri for x, y in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
        assert len(half) == 3 * len(tri)  # every half-edge once: a manifold patch
        assert all((i, (i + 1) % k) in half for i in range(k))  # the rim is kept
        assert (len(X) > 0) == refine
    # after the flips every interior edge is locally Delaunay (opposite vertex outside the circumcircle)
    tri, _ = _flip_and_split(Q, ear.tolist(), set(), False)
    owner = {(int(f[e]), int(f[(e + 1) % 3])): f for f in tri for e in range(3)}
    checked = 0
    for (a, b), f in owner.items():
        if (b, a) in owner:
            c = next(v for v in f if v not in (a, b))
            d = next(v for v in owner[(b, a)] if v not in (a, b))
            M = np.array([[*(Q[v] - Q[d]), np.sum((Q[v] - Q[d]) ** 2)] for v in (a, b, c)])
            assert np.linalg.det(M) <= 1e-12
            checked += 1
    assert checked == 2 * (k - 3)
    V0 = np.hstack([Q, np.zeros((k, 1))])
    assert min_angles(V0, tri).min() >= min_angles(V0, ear).min() - 1e-9


def test_prepare_triangle_soup_becomes_the_octahedron(octahedron):
    V, F = octahedron
    soup_V, soup_F = V[F.reshape(-1)], np.arange(24).reshape(8, 3)
    p = prepare_mesh(soup_V, soup_F)
    assert len(p.V) == 6 and p.report_after["closed"] and p.report_after["genus"] == 0
    assert {"repair": "merge_duplicate_vertices", "count": 18} in p.repairs
    assert np.array_equal(p.V[p.input_index], soup_V)  # every input vertex lands on its position
    kept_first = np.unique(p.input_index, return_index=True)[1]
    assert np.all(np.diff(kept_first) > 0)  # prepared order = order of first occurrence


def test_prepare_refuses_moebius_strip():
    k = 8
    t = np.arange(k) * 2 * np.pi / k
    V = np.concatenate([np.stack([np.cos(t), np.sin(t), -0.2 * np.ones(k)], 1),
                        np.stack([np.cos(t), np.sin(t), 0.2 * np.ones(k)], 1)])
    F = []
    for i in range(k):
        a, b, c, d = i, i + 1, i + k, i + k + 1
        if i == k - 1:
            b, d = k, 0
        F += [[a, b, d], [a, d, c]]
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, np.array(F))
    assert err.value.problem == "non_orientable" and "orientable" in str(err.value)


def test_refined_patch_recovers_rim_edges_delaunay_misses():
    from meshmark.plugins.prepare.triangulate2d import _refined_patch
    from scipy.spatial import Delaunay

    # a U with a narrow slit: the long inner wall (0.95, 0.5)-(0.95, 3) of the left arm is not Delaunay
    wall = [[1.05, y] for y in np.linspace(3, 0.5, 11)]
    Q = np.array([[0, 0], [2, 0], [2, 3], *wall, [0.95, 0.5], [0.95, 3], [0, 3]], dtype=float)
    k = len(Q)
    plain = {tuple(sorted((int(f[i]), int(f[(i + 1) % 3])))) for f in Delaunay(Q).simplices for i in range(3)}
    assert (14, 15) not in plain  # the precondition this test is about
    tri, X, z = _refined_patch(Q, np.zeros(k), set())
    P = np.vstack([Q, X])
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    signed = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    area = 0.5 * np.sum(Q[:, 0] * np.roll(Q[:, 1], -1) - np.roll(Q[:, 0], -1) * Q[:, 1])
    assert np.all(signed > 0) and 0.5 * signed.sum() == pytest.approx(area, rel=1e-9)
    half = {(int(f[i]), int(f[(i + 1) % 3])) for f in tri for i in range(3)}
    assert len(half) == 3 * len(tri) and all((i, (i + 1) % k) in half for i in range(k))
    assert np.allclose(z, 0)


def test_prepare_without_orient_still_fills_consistent_holes():
    V, F = octa()
    p = prepare_mesh(V, F[1:], orient=False)
    assert p.report_after["closed"] and p.filled.sum() == 1
    bad = F[1:].copy()
    bad[0] = bad[0][::-1]
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, bad, orient=False)
    assert err.value.problem == "open" and "orient=True" in str(err.value)
    p = prepare_mesh(V, bad)  # with orientation it is repaired
    assert p.report_after["closed"] and p.report_after["consistently_oriented"]
