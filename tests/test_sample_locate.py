"""Point location on spherical meshes: containment, exact radial barycentrics, edge cases, fallback."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.sample import locate_on_sphere, radial_barycentrics
from scipy.spatial import ConvexHull


def _random_sphere_mesh(n, seed):
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(n, 3))
    S /= np.linalg.norm(S, axis=1, keepdims=True)
    F = ConvexHull(S).simplices.astype(np.int64)
    # orient outward
    det = np.einsum("ij,ij->i", S[F[:, 0]], np.cross(S[F[:, 1]], S[F[:, 2]]))
    F[det < 0] = F[det < 0][:, [0, 2, 1]]
    return S, F


def _directions(n, seed):
    Q = np.random.default_rng(seed).normal(size=(n, 3))
    return Q / np.linalg.norm(Q, axis=1, keepdims=True)


def _check_contains(S, F, Q, face, bary, tol=1e-9):
    assert face.dtype == np.int64 and face.shape == (Q.shape[0],)
    assert np.allclose(bary.sum(axis=1), 1.0, atol=1e-12)
    assert bary.min() >= -tol
    P = np.einsum("ij,ijk->ik", bary, S[F[face]])
    assert np.allclose(P / np.linalg.norm(P, axis=1, keepdims=True), Q, atol=1e-12)


def test_random_queries_land_in_their_cone():
    S, F = _random_sphere_mesh(3000, 0)
    Q = _directions(20000, 1)
    diagnostics = {}
    face, bary = locate_on_sphere(S, F, Q, diagnostics=diagnostics)
    assert diagnostics["unlocated"] == 0
    _check_contains(S, F, Q, face, bary)


def test_queries_on_vertices_and_edges():
    S, F = _random_sphere_mesh(500, 2)
    edge_mid = S[F[:, 0]] + S[F[:, 1]]
    Q = np.concatenate([S, edge_mid / np.linalg.norm(edge_mid, axis=1, keepdims=True)])
    diagnostics = {}
    face, bary = locate_on_sphere(S, F, Q, diagnostics=diagnostics)
    assert diagnostics["unlocated"] == 0
    _check_contains(S, F, Q, face, bary)
    # a vertex query has barycentric ~1 at that vertex of the face it got
    corner = F[face[: S.shape[0]]]
    own = bary[: S.shape[0]][corner == np.arange(S.shape[0])[:, None]]
    assert own.shape == (S.shape[0],) and np.allclose(own, 1.0, atol=1e-9)


def test_either_orientation_and_unnormalized_input():
    S, F = _random_sphere_mesh(400, 3)
    Q = _directions(3000, 4)
    face_out, bary_out = locate_on_sphere(S * 3.0, F, Q * 2.0)
    flipped = F[:, [0, 2, 1]]
    face_in, bary_in = locate_on_sphere(S, flipped, Q)
    assert np.array_equal(face_out, face_in)
    assert np.allclose(bary_in, bary_out[:, [0, 2, 1]], atol=1e-12)


def test_radial_barycentrics_match():
    S, F = _random_sphere_mesh(300, 5)
    Q = _directions(500, 6)
    face, bary = locate_on_sphere(S, F, Q)
    assert np.allclose(radial_barycentrics(S, F, face, Q), bary, atol=1e-13)


def test_hole_falls_back_to_clamped_nearest_face():
    S, F = _random_sphere_mesh(600, 7)
    Q = _directions(5000, 8)
    face_full, _ = locate_on_sphere(S, F, Q)
    removed = np.arange(0, F.shape[0], 25)
    keep = np.setdiff1d(np.arange(F.shape[0]), removed)
    in_hole = np.isin(face_full, removed)
    # queries on an edge shared with a kept face are still located
    diagnostics = {}
    face, bary = locate_on_sphere(S, F[keep], Q, diagnostics=diagnostics)
    assert 0 < diagnostics["unlocated"] <= in_hole.sum()
    assert diagnostics["unlocated"] > 0.9 * in_hole.sum()
    assert face.min() >= 0 and face.max() < keep.size
    assert bary.min() >= 0 and np.allclose(bary.sum(axis=1), 1.0)
    ok = ~in_hole
    assert np.array_equal(keep[face[ok]], face_full[ok])


@pytest.mark.parametrize(
    "S, F, Q, message",
    [
        (np.zeros((4, 2)), np.zeros((1, 3), int), np.ones((1, 3)), "S must be"),
        (np.eye(3), np.array([[0, 1, 3]]), np.ones((1, 3)), "F indexes"),
        (np.eye(3), np.array([[0.0, 1, 2]]), np.ones((1, 3)), "F must be"),
        (np.eye(3), np.array([[0, 1, 2]]), np.zeros((1, 3)), "zero vectors"),
        (np.eye(3), np.array([[0, 1, 2]]), np.full((1, 3), np.nan), "NaN"),
    ],
)
def test_invalid_input_raises(S, F, Q, message):
    with pytest.raises(ValueError, match=message):
        locate_on_sphere(S, F, Q)


def test_mixed_orientation_is_still_located():
    S, F = _random_sphere_mesh(800, 9)
    Q = _directions(4000, 10)
    face_ref, bary_ref = locate_on_sphere(S, F, Q)
    flip = np.random.default_rng(11).random(F.shape[0]) < 0.3
    mixed = F.copy()
    mixed[flip] = mixed[flip][:, [0, 2, 1]]
    diagnostics = {}
    face, bary = locate_on_sphere(S, mixed, Q, diagnostics=diagnostics)
    assert diagnostics["unlocated"] == 0
    _check_contains(S, mixed, Q, face, bary)
    interior = bary_ref.min(axis=1) > 1e-6  # away from edges the containing face is unique
    assert np.array_equal(face[interior], face_ref[interior])


@pytest.mark.parametrize(
    "walk, nearest, cap_search",
    [(256, 16, True), (256, 0, False), (1, 16, True), (1, 0, True)],
    ids=["default", "walk-only", "nearest-then-cap-search", "cap-search-only"],
)
def test_skinny_triangles_around_a_dense_cluster(monkeypatch, walk, nearest, cap_search):
    import meshmark.plugins.sample.locate as locate_module

    monkeypatch.setattr(locate_module, "_WALK_STEPS", walk)
    monkeypatch.setattr(locate_module, "_NEAREST_CANDIDATES", nearest)
    monkeypatch.setattr(locate_module, "_CAP_SEARCH", cap_search)
    # long thin triangles fan out of a dense cap: their centroids are far from many queries
    rng = np.random.default_rng(12)
    cap = np.array([0.0, 0.0, 1.0]) + 0.05 * rng.normal(size=(3000, 3)) * np.array([1, 1, 0])
    far = rng.normal(size=(40, 3))
    S = np.concatenate([cap / np.linalg.norm(cap, axis=1, keepdims=True), far / np.linalg.norm(far, axis=1, keepdims=True)])
    F = ConvexHull(S).simplices.astype(np.int64)
    det = np.einsum("ij,ij->i", S[F[:, 0]], np.cross(S[F[:, 1]], S[F[:, 2]]))
    F[det < 0] = F[det < 0][:, [0, 2, 1]]
    Q = np.concatenate([_directions(20000, 13), S[:3000] + 0.02 * rng.normal(size=(3000, 3))])
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    diagnostics = {}
    face, bary = locate_on_sphere(S, F, Q, diagnostics=diagnostics)
    assert diagnostics["unlocated"] == 0
    _check_contains(S, F, Q, face, bary)


def _brute_force_scores(S, F, Q):
    """``(N, m)`` smallest radial barycentric of every query in every face (-inf behind it)."""
    S = S / np.linalg.norm(S, axis=1, keepdims=True)
    A, B, C = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    w = np.stack([Q @ np.cross(B, C).T, Q @ np.cross(C, A).T, Q @ np.cross(A, B).T])  # (3, N, m)
    total = w.sum(axis=0)
    front = total * np.sign(np.einsum("ij,ij->i", A, np.cross(B, C)))[None, :] > 0
    return np.where(front, (w / np.where(total == 0, 1.0, total)).min(axis=0), -np.inf)


def _folded_map(n, seed):
    """Both hemispheres of a random sphere mesh pressed onto one cap around +z (2-to-1, folded
    along the equator): most directions are covered by no face, the cap by two."""
    S, F = _random_sphere_mesh(n, seed)
    T = np.column_stack([S[:, 0], S[:, 1], np.abs(S[:, 2]) + 1.5])
    return T / np.linalg.norm(T, axis=1, keepdims=True), F


def test_folded_map_most_queries_uncontained_is_exact_and_linear():
    from scipy.spatial import cKDTree

    S, F = _folded_map(800, 20)
    Q = _directions(4000, 21)
    scores = _brute_force_scores(S, F, Q)
    contained = (scores >= -1e-9).any(axis=1)
    assert (~contained).sum() > 0.6 * Q.shape[0]  # most queries are covered by no face
    diagnostics = {}
    face, bary = locate_on_sphere(S, F, Q, diagnostics=diagnostics)
    # exactly the uncontained queries are unlocated, every contained one gets a containing face
    assert diagnostics["unlocated"] == (~contained).sum()
    assert diagnostics["exhaustive"]
    _check_contains(S, F, Q[contained], face[contained], bary[contained])
    # the uncontained ones: clamped barycentrics of their face, at least as good as the nearest
    # 16 centroids (always among the candidates)
    out = ~contained
    assert bary[out].min() >= 0 and np.allclose(bary[out].sum(axis=1), 1.0)
    raw = radial_barycentrics(S / np.linalg.norm(S, axis=1, keepdims=True), F, face[out], Q[out])
    clamped = np.clip(raw, 0, None)
    assert np.allclose(bary[out], clamped / clamped.sum(axis=1, keepdims=True))
    got = scores[np.flatnonzero(out), face[out]]
    unit = S / np.linalg.norm(S, axis=1, keepdims=True)
    centroids = unit[F].sum(axis=1)
    _, near = cKDTree(centroids / np.linalg.norm(centroids, axis=1, keepdims=True)).query(Q[out], k=16)
    assert np.all(got >= np.take_along_axis(scores[np.flatnonzero(out)], near, axis=1).max(axis=1))
    behind = ~np.isfinite(got)  # no candidate faces the query: the nearest centroid's face
    assert np.array_equal(face[out][behind], near[behind, 0])
    # not quadratic: walks stop on their cycles, the cap search tests few pairs
    assert diagnostics["walk_steps"] < 256
    assert diagnostics["searched"] == (~contained).sum()
    assert diagnostics["tests"] < 25 * Q.shape[0]  # every face for every query: 1596 per query
    # deterministic, and each answer depends only on its own query
    perm = np.random.default_rng(22).permutation(Q.shape[0])
    face_p, bary_p = locate_on_sphere(S, F, Q[perm])
    assert np.array_equal(face_p, face[perm]) and np.array_equal(bary_p, bary[perm])


def test_cap_search_alone_finds_every_contained_query_of_a_folded_map(monkeypatch):
    import meshmark.plugins.sample.locate as locate_module

    monkeypatch.setattr(locate_module, "_WALK_STEPS", 1)
    monkeypatch.setattr(locate_module, "_NEAREST_CANDIDATES", 0)
    S, F = _folded_map(600, 23)
    Q = _directions(3000, 24)
    contained = (_brute_force_scores(S, F, Q) >= -1e-9).any(axis=1)
    diagnostics = {}
    face, bary = locate_on_sphere(S, F, Q, diagnostics=diagnostics)
    assert diagnostics["unlocated"] == (~contained).sum()
    _check_contains(S, F, Q[contained], face[contained], bary[contained])


def test_search_budget_bounds_the_work(monkeypatch):
    import meshmark.plugins.sample.locate as locate_module

    S, F = _folded_map(600, 25)
    Q = _directions(3000, 26)
    full = {}
    locate_on_sphere(S, F, Q, diagnostics=full)
    assert full["search_pairs"] > 100
    monkeypatch.setattr(locate_module, "_SEARCH_BUDGET", 100)
    cut = {}
    face, bary = locate_on_sphere(S, F, Q, diagnostics=cut)
    assert not cut["exhaustive"] and cut["search_pairs"] <= 100
    assert cut["unlocated"] >= full["unlocated"]
    assert face.min() >= 0 and bary.min() >= 0 and np.allclose(bary.sum(axis=1), 1.0)


@pytest.mark.parametrize("tolerance", [0.0, 1e-9, 1e-3, 0.2])
def test_cap_radius_holds_every_direction_that_passes_the_test(tolerance):
    from meshmark.plugins.sample.locate import _cap_radii

    rng = np.random.default_rng(27)
    n = 3000
    centre = rng.normal(size=(n, 3))
    centre /= np.linalg.norm(centre, axis=1, keepdims=True)
    spread = 10.0 ** rng.uniform(-7, 0.3, size=(n, 1, 1))  # tiny to wider than a hemisphere
    T = centre[:, None, :] + spread * rng.normal(size=(n, 3, 3))
    T /= np.linalg.norm(T, axis=2, keepdims=True)
    A, B, C = T[:, 0], T[:, 1], T[:, 2]
    z = A + B + C
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    radius = _cap_radii(A, B, C, z, tolerance)
    for _ in range(20):  # weights summing to 1, each >= -tolerance, corners included
        w = rng.dirichlet([0.3, 0.3, 0.3], size=n) * (1 + 2 * tolerance) - tolerance
        w[:, 2] = 1.0 - w[:, 0] - w[:, 1]
        ok = w.min(axis=1) >= -tolerance
        q = w[:, :1] * A + w[:, 1:2] * B + w[:, 2:] * C
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        assert np.all(np.linalg.norm(q - z, axis=1)[ok] <= radius[ok])
    corners = np.max([np.linalg.norm(X - z, axis=1) for X in (A, B, C)], axis=0)
    assert np.all(radius >= corners)
    assert np.all(radius[corners < 1e-3] <= corners[corners < 1e-3] * (1 + 10 * tolerance) + 1e-11)
