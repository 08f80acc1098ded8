"""Point location on a spherical triangle mesh: which triangle's cone holds each direction."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["locate_on_sphere", "radial_barycentrics"]

_K_SCHEDULE = (16, 64, 256, 1024)
_WALK_STEPS = 256
_BRUTE_FORCE_BUDGET = 200_000_000  # query x face tests allowed for the last few queries
_BRUTE_FORCE_CHUNK = 20_000_000


def _face_neighbours(F: np.ndarray, n: int) -> np.ndarray:
    """``(m, 3)``: the face across the edge opposite corner ``i`` of each face (-1 if none).

    Twins are found as the reversed directed edge (consistently oriented meshes); faces of
    a non-manifold or inconsistently oriented region just get -1 there.
    """
    m = F.shape[0]
    src = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])  # edge opposite corner 0, 1, 2
    dst = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    # fast path (closed, manifold, consistently oriented: every undirected edge appears exactly
    # twice, once in each direction): one sort of the undirected keys pairs the twins
    und = np.minimum(src, dst) * n + np.maximum(src, dst)
    order = np.argsort(und)
    su = und[order]
    if su.size % 2 == 0 and su.size:
        first, second = order[0::2], order[1::2]
        if ((su[0::2] == su[1::2]).all() and (su[2::2] != su[1:-1:2]).all()
                and (src[first] == dst[second]).all()):
            result = np.empty(su.size, dtype=np.int64)
            owner = np.tile(np.arange(m), 3)
            result[first] = owner[second]
            result[second] = owner[first]
            return result.reshape(3, m).T
    keys = src * n + dst
    owner = np.tile(np.arange(m), 3)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    twin = dst * n + src
    pos = np.minimum(np.searchsorted(sorted_keys, twin), keys.size - 1)
    found = sorted_keys[pos] == twin
    result = np.where(found, owner[order[pos]], -1)
    return result.reshape(3, m).T


def _unit_rows(X: np.ndarray, what: str) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2 or X.shape[1] != 3 or not (np.issubdtype(X.dtype, np.floating) or np.issubdtype(X.dtype, np.integer)):
        raise ValueError(f"{what} must be (n, 3) float, got {X.shape} {X.dtype}")
    X = np.asarray(X, dtype=np.float64)
    if not np.isfinite(X).all():
        raise ValueError(f"{what} has NaN or infinite values")
    norms = np.linalg.norm(X, axis=1)
    if np.any(norms == 0):
        raise ValueError(f"{what} has {int((norms == 0).sum())} zero vectors (expected directions)")
    return X / norms[:, None]


def radial_barycentrics(S: np.ndarray, F: np.ndarray, face: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Barycentrics of the hit of the ray ``t q`` on the flat triangle ``S[F[face]]``, ``(N, 3)``.

    ``w = (q . (b x c), q . (c x a), q . (a x b)) / q . ((b - a) x (c - a))``: they sum to 1
    and ``normalize(w @ [a, b, c]) == q`` whenever the ray meets the triangle's plane.
    """
    tri = S[F[face]]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    w = np.stack(
        [np.einsum("ij,ij->i", Q, np.cross(b, c)),
         np.einsum("ij,ij->i", Q, np.cross(c, a)),
         np.einsum("ij,ij->i", Q, np.cross(a, b))],
        axis=1,
    )
    total = w.sum(axis=1, keepdims=True)
    return w / np.where(total == 0, 1.0, total)


def locate_on_sphere(
    S: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
    *,
    tolerance: float = 1e-9,
    diagnostics: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """For each direction, the spherical triangle whose cone from the origin contains it.

    Each query starts at the face with the nearest (normalized) centroid (``cKDTree``) and
    walks, vectorized, at most 256 steps across the edge opposite its most negative
    barycentric. Queries the walk does not place test their ``k`` nearest centroids, ``k``
    growing 16, 64, 256, 1024, and the last few (at most 2e8 query-face tests) every face. A face contains ``q`` when ``q`` is in front of it and its
    radial barycentrics are all ``>= -tolerance`` (points on edges and vertices are found by
    either neighbour).
    Queries no candidate contains (folded or degenerate parameterizations) get the candidate
    with the largest smallest barycentric, clamped to ``>= 0`` and renormalized; they are
    counted as ``unlocated``.

    Parameters
    ----------
    S : (n, 3) float64
        Spherical mesh vertices (normalized here).
    F : (m, 3) int64
        Its triangles (either orientation, per face).
    Q : (N, 3) float64
        Query directions (normalized here).
    tolerance : float
        Slack on the barycentrics.
    diagnostics : dict, optional
        Filled with ``unlocated`` (int), ``walk_steps`` and ``max_candidates`` (largest
        ``k`` used by the fallback search, 1 if none was needed).

    Returns
    -------
    face : (N,) int64
    bary : (N, 3) float64
        Rows sum to 1; exact barycentrics of the ray hit on the flat triangle.

    Raises
    ------
    ValueError
        For malformed arrays.
    """
    S = _unit_rows(S, "S")
    Q = _unit_rows(Q, "Q")
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer) or F.shape[0] == 0:
        raise ValueError(f"F must be (m, 3) int with m > 0, got {F.shape} {F.dtype}")
    F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= S.shape[0]:
        raise ValueError(f"F indexes vertices outside 0..{S.shape[0] - 1}")
    A, B, C = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    BC, CA, AB = np.cross(B, C), np.cross(C, A), np.cross(A, B)
    orientation = np.sign(np.einsum("ij,ij->i", A, BC))
    centroids = A + B + C
    lengths = np.linalg.norm(centroids, axis=1, keepdims=True)
    centroids = centroids / np.where(lengths == 0, 1.0, lengths)
    tree = cKDTree(centroids, balanced_tree=False, compact_nodes=False)

    N, m = Q.shape[0], F.shape[0]
    face = np.full(N, -1, dtype=np.int64)
    bary = np.zeros((N, 3))
    best_face = np.zeros(N, dtype=np.int64)
    best_score = np.full(N, -np.inf)

    def test(pending, f):
        """Barycentrics of Q[pending] in faces f; records hits and the best candidates."""
        q = Q[pending]
        w = np.stack(
            [np.einsum("ij,ij->i", q, BC[f]), np.einsum("ij,ij->i", q, CA[f]), np.einsum("ij,ij->i", q, AB[f])],
            axis=1,
        )
        total = w.sum(axis=1)
        front = total * orientation[f] > 0
        b = w / np.where(total == 0, 1.0, total)[:, None]
        score = np.where(front, b.min(axis=1), -np.inf)
        better = score > best_score[pending]
        best_score[pending[better]] = score[better]
        best_face[pending[better]] = f[better]
        hit = score >= -tolerance
        face[pending[hit]] = f[hit]
        bary[pending[hit]] = b[hit]
        return hit, b, front

    # 1. nearest centroid, then walk across the edge opposite the most negative barycentric
    neighbours = _face_neighbours(F, S.shape[0])
    _, current = tree.query(Q, k=1)
    current = np.asarray(current, dtype=np.int64).reshape(N)
    best_face[:] = current  # fallback when no candidate even faces the query
    pending = np.arange(N)
    walked = 0
    for _ in range(_WALK_STEPS):
        if pending.size == 0:
            break
        hit, b, front = test(pending, current)
        walked += 1
        step = neighbours[current, np.argmin(b, axis=1)]
        go_on = ~hit & front & (step >= 0)
        pending, current = pending[go_on], step[go_on]
    pending = np.flatnonzero(face < 0)

    # 2. what the walk did not place: k nearest centroids, k growing
    used_k = 1
    for k in _K_SCHEDULE:
        if pending.size == 0:
            break
        k = min(k, m)
        used_k = k
        _, cand = tree.query(Q[pending], k=k)
        cand = np.asarray(cand, dtype=np.int64).reshape(pending.size, k)
        for col in range(k):
            if pending.size == 0:
                break
            hit, _, _ = test(pending, cand[:, col])
            keep = ~hit
            pending, cand = pending[keep], cand[keep]
        if k == m:
            break

    # 3. the very few left (skinny triangles next to dense clusters): test every face
    if pending.size and pending.size * m <= _BRUTE_FORCE_BUDGET:
        rows = max(1, _BRUTE_FORCE_CHUNK // m)
        still = []
        for start in range(0, pending.size, rows):
            chunk = pending[start : start + rows]
            q = Q[chunk]
            w0, w1, w2 = q @ BC.T, q @ CA.T, q @ AB.T  # (chunk, m)
            total = w0 + w1 + w2
            front = total * orientation[None, :] > 0
            smallest = np.minimum(np.minimum(w0, w1), w2) / np.where(total == 0, 1.0, total)
            best = np.argmax(np.where(front, smallest, -np.inf), axis=1)
            hit, _, _ = test(chunk, best)
            still.append(chunk[~hit])
        pending = np.concatenate(still)
    unlocated = int(pending.size)
    if unlocated:
        f = best_face[pending]
        b = radial_barycentrics(S, F, f, Q[pending])
        b = np.clip(np.nan_to_num(b, nan=1.0 / 3.0), 0.0, None)
        sums = b.sum(axis=1, keepdims=True)
        b = np.where(sums > 0, b / np.where(sums > 0, sums, 1.0), 1.0 / 3.0)
        face[pending] = f
        bary[pending] = b
    if diagnostics is not None:
        diagnostics["unlocated"] = unlocated
        diagnostics["max_candidates"] = int(used_k)
        diagnostics["walk_steps"] = int(walked)
    return face, bary
