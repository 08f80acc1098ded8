"""Re-ordering, simplification, subdivision, cropping: invariants, counts, determinism, validators."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import crop, reorder, simplify, subdivide
from meshmark.plugins.attack.connectivity import face_areas, remove_unreferenced


def oriented_faces(V, F):
    """Faces as oriented cycles of coordinate triples (canonical rotation: smallest corner first)."""
    T = [tuple(map(tuple, V[f])) for f in F]
    out = set()
    for t in T:
        k = min(range(3), key=lambda i: t[i])
        out.add(t[k:] + t[:k])
    return out


def signed_volume(V, F):
    return np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6


def test_reorder_keeps_vertex_multiset_and_oriented_face_set():
    V, F = star_mesh(levels=2)
    V2, F2 = reorder(V, F, seed=4)
    assert sorted(map(tuple, V2)) == sorted(map(tuple, V))
    assert oriented_faces(V2, F2) == oriented_faces(V, F)
    assert not np.array_equal(V2, V) and not np.array_equal(np.sort(F2, axis=1), np.sort(F, axis=1))
    # corners were rotated in some faces, never reflected
    assert signed_volume(V2, F2) == pytest.approx(signed_volume(V, F))


def test_reorder_deterministic():
    V, F = star_mesh(levels=2)
    a, b = reorder(V, F, seed=1), reorder(V, F, seed=1)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    assert reorder(V, F, seed=2)[1].tobytes() != a[1].tobytes()


@pytest.mark.parametrize("ratio", [0.3, 0.5, 0.8])
def test_simplify_hits_face_count(ratio):
    V, F = star_mesh(levels=4)
    V2, F2 = simplify(V, F, ratio)
    assert abs(len(F2) - ratio * len(F)) <= 0.05 * ratio * len(F)
    assert F2.dtype == np.int64 and V2.dtype == np.float64
    assert np.unique(F2).size == len(V2)  # no unreferenced vertices


@pytest.mark.parametrize("ratio", [0.0, 1.5])
def test_simplify_rejects_bad_ratio(octahedron, ratio):
    with pytest.raises(ValueError, match="ratio"):
        simplify(*octahedron, ratio)


@pytest.mark.parametrize("scheme,factor", [("loop", 4), ("midpoint", 4), ("sqrt3", 3)])
def test_subdivision_face_counts(scheme, factor):
    V, F = star_mesh(levels=2)
    _, F1 = subdivide(V, F, scheme)
    _, F2 = subdivide(V, F, scheme, iterations=2)
    assert len(F1) == factor * len(F)
    assert len(F2) == factor**2 * len(F)


def test_midpoint_keeps_surface_and_old_vertices(octahedron):
    V, F = octahedron
    V2, F2 = subdivide(V, F, "midpoint")
    np.testing.assert_array_equal(V2[: len(V)], V)
    assert len(V2) == len(V) + 12  # one vertex per edge
    assert face_areas(V2, F2).sum() == pytest.approx(face_areas(V, F).sum())
    assert signed_volume(V2, F2) == pytest.approx(signed_volume(V, F))


@pytest.mark.parametrize("scheme", ["loop", "sqrt3"])
def test_smoothing_subdivisions_keep_closed_orientable_mesh(scheme, octahedron):
    V, F = octahedron
    V2, F2 = subdivide(V, F, scheme)
    # every directed edge appears once and its reverse once: closed, consistently oriented
    directed = np.stack([F2, np.roll(F2, -1, axis=1)], axis=2).reshape(-1, 2)
    assert len({tuple(e) for e in directed}) == len(directed)
    assert {tuple(e) for e in directed} == {(b, a) for a, b in directed}
    assert signed_volume(V2, F2) > 0
    # smoothing: shrinks the convex octahedron
    assert signed_volume(V2, F2) < signed_volume(V, F)


def test_sqrt3_on_open_mesh_counts():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    F = np.array([[0, 1, 2], [1, 3, 2]])
    V2, F2 = subdivide(V, F, "sqrt3")
    assert len(F2) == 6 and len(V2) == 6
    np.testing.assert_allclose(face_areas(V2, F2).sum(), 1.0)


def test_subdivide_rejects_unknown_scheme(octahedron):
    with pytest.raises(ValueError, match="scheme"):
        subdivide(*octahedron, "butterfly")


@pytest.mark.parametrize("fraction", [0.1, 0.3])
def test_crop_removes_asked_area(fraction):
    V, F = star_mesh(levels=4)
    V2, F2 = crop(V, F, fraction, seed=5)
    removed = 1 - face_areas(V2, F2).sum() / face_areas(V, F).sum()
    assert abs(removed - fraction) < 0.02
    assert np.unique(F2).size == len(V2)
    assert set(map(tuple, V2)) <= set(map(tuple, V))


def test_crop_deterministic_and_direction_depends_on_seed():
    V, F = star_mesh(levels=3)
    a, b, c = crop(V, F, 0.2, seed=1), crop(V, F, 0.2, seed=1), crop(V, F, 0.2, seed=2)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("fraction", [-0.1, 1.0])
def test_crop_rejects_bad_fraction(octahedron, fraction):
    with pytest.raises(ValueError, match="fraction"):
        crop(*octahedron, fraction)


def test_remove_unreferenced_reindexes(tetrahedron):
    V, F = tetrahedron
    V = np.vstack([[9.0, 9, 9], V])
    V2, F2 = remove_unreferenced(V, F + 1)
    np.testing.assert_array_equal(V2, V[1:])
    np.testing.assert_array_equal(F2, F)
