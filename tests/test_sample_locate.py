"""Point location on spherical meshes: containment, exact radial barycentrics, edge cases, fallback."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from plugins.sample import locate_on_sphere, radial_barycentrics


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
    "walk, schedule, budget",
    [(256, (16, 64, 256, 1024), 200_000_000), (256, (), 0), (1, (16,), 200_000_000), (1, (), 200_000_000)],
    ids=["default", "walk-only", "kd-then-brute-force", "brute-force-only"],
)
def test_skinny_triangles_around_a_dense_cluster(monkeypatch, walk, schedule, budget):
    import plugins.sample.locate as locate_module

    monkeypatch.setattr(locate_module, "_WALK_STEPS", walk)
    monkeypatch.setattr(locate_module, "_K_SCHEDULE", schedule)
    monkeypatch.setattr(locate_module, "_BRUTE_FORCE_BUDGET", budget)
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
