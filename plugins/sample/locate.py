"""Point location on a spherical triangle mesh: which triangle's cone holds each direction."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from scipy.spatial import cKDTree

__all__ = ["locate_on_sphere", "radial_barycentrics"]

_WALK_STEPS = 256
_NEAREST_CANDIDATES = 16  # nearest centroids tested for what the walk does not place
_CAP_SEARCH = True  # the exhaustive bounding-cap search (switched off by tests of the other stages alone)
_SEARCH_BUDGET = 20_000_000  # query x face tests the bounding-cap search may spend
_TEST_CHUNK = 1_000_000  # query x face pairs tested at once
_SMALLEST_CLASS = -30  # caps with chord radius below 2**-30 share one size class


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


def _twin_finder(F: np.ndarray, n: int):
    """``across(f, i)``: the face across the edge opposite corner ``i`` of faces ``f`` (-1 if none).

    A sparse ``(n, n)`` matrix of directed edges -> owning face (built by counting sort,
    O(m)) answers only the look-ups the walk needs; when a directed edge repeats
    (non-manifold or inconsistently oriented meshes) the full :func:`_face_neighbours`
    table is used instead.
    """
    m = F.shape[0]
    src = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])  # edge opposite corner 0, 1, 2
    dst = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    owner = sparse.csr_array((np.tile(np.arange(1, m + 1, dtype=np.int64), 3), (src, dst)), shape=(n, n))
    if owner.nnz != 3 * m:  # a directed edge repeats: summed owners would be wrong
        table = _face_neighbours(F, n)
        return lambda f, i: table[f, i]
    nxt, prv = np.array([1, 2, 0]), np.array([2, 0, 1])

    def across(f, i):
        return np.asarray(owner[F[f, prv[i]], F[f, nxt[i]]], dtype=np.int64).reshape(-1) - 1

    return across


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


def _cap_radii(A: np.ndarray, B: np.ndarray, C: np.ndarray, centres: np.ndarray, tolerance: float) -> np.ndarray:
    """Chord radius around each centre outside which no direction can pass a face's test.

    A direction ``q`` passes the test of face ``(a, b, c)`` when ``q = s (alpha a + beta b +
    gamma c)`` with ``s > 0``, ``alpha + beta + gamma = 1`` and every weight ``>= -tau``. With
    ``r`` the largest chord from the (unit) centre ``z`` to a corner (``a . z >= 1 - r**2/2``
    ...) and ``N <= 2 tau`` the sum of the negative weights: ``q . z >= 1 - (1 + N) r**2 / 2``
    and ``|q| <= 1 + 2 N (1 + N) r**2`` (corners are at most ``2 r`` apart), so the chord
    from ``q / |q|`` to ``z`` is at most ``r sqrt((1 + 2 tau) (1 + 8 tau))`` -- as long as
    ``(1 + 2 tau) r**2 / 2 < 1``; larger faces get radius 3 (the whole sphere). 1e-12 is
    added for rounding.
    """
    r2 = np.maximum.reduce([((X - centres) ** 2).sum(axis=1) for X in (A, B, C)])
    tau = max(float(tolerance), 0.0)
    radius = np.sqrt(r2 * (1.0 + 2.0 * tau) * (1.0 + 8.0 * tau)) + 1e-12
    return np.where((1.0 + 2.0 * tau) * r2 / 2.0 < 1.0 - 1e-9, radius, 3.0)


def _cap_search(Q, centroids, radius, usable, score_pairs):
    """Best face per query among all faces whose cap (``centroids``, chord ``radius``) holds it.

    Faces are grouped by radius in powers of two (below ``2**_SMALLEST_CLASS`` together); per
    group one ``cKDTree`` pair search (``count_neighbors`` first, so a group that would exceed
    the remaining budget is skipped, and large groups are split to bound memory) lists the
    (query, face) pairs within the group's largest radius, which are filtered by each face's
    own radius and scored with ``score_pairs(query_rows, faces)``. Groups go smallest first.

    Returns
    -------
    face : (P,) int64
        Best face per query (``m`` when no face's cap holds it); ties: the lower face index.
    score : (P,) float64
    pairs : int
        Pairs scored.
    exhaustive : bool
        False when a group was skipped for the budget.
    """
    m = centroids.shape[0]
    win_face = np.full(Q.shape[0], m, dtype=np.int64)
    win_score = np.full(Q.shape[0], -np.inf)
    usable = np.flatnonzero(usable)
    size_class = np.clip(np.floor(np.log2(radius[usable])).astype(np.int64), _SMALLEST_CLASS, None)
    query_tree = cKDTree(Q)
    budget, pairs, exhaustive = int(_SEARCH_BUDGET), 0, True
    for cls in np.unique(size_class):
        members = usable[size_class == cls]
        reach = float(radius[members].max())
        count = int(query_tree.count_neighbors(cKDTree(centroids[members]), reach))
        if count == 0:
            continue
        if count > budget:
            exhaustive = False
            continue
        budget -= count
        for group in np.array_split(members, -(-count // _TEST_CHUNK)):
            found = query_tree.sparse_distance_matrix(cKDTree(centroids[group]), reach, output_type="ndarray")
            fi = group[found["j"]]
            inside = found["v"] <= radius[fi]
            qi, fi = found["i"][inside], fi[inside]
            if qi.size == 0:
                continue
            pairs += int(qi.size)
            score = score_pairs(qi, fi)
            order = np.lexsort((fi, -score, qi))  # per query: largest score, then lowest face
            first = order[np.r_[True, qi[order][1:] != qi[order][:-1]]]
            qi, fi, score = qi[first], fi[first], score[first]
            better = (score > win_score[qi]) | ((score == win_score[qi]) & (fi < win_face[qi]))
            win_face[qi[better]], win_score[qi[better]] = fi[better], score[better]
    return win_face, win_score, pairs, exhaustive


class _Candidates:
    """The state of one location: per face its three edge-plane normals, orientation and
    normalized centroid; per query its placed face (``-1`` while pending), barycentrics and the
    best candidate tested so far (score: the smallest barycentric, ``-inf`` when behind)."""

    def __init__(self, S: np.ndarray, F: np.ndarray, Q: np.ndarray, tolerance: float):
        N, m = Q.shape[0], F.shape[0]
        # componentwise (no (m, 3) temporaries): normals[f] = (b x c, c x a, a x b) of face f
        Sx, Sy, Sz = S[:, 0], S[:, 1], S[:, 2]
        ax, ay, az = Sx[F[:, 0]], Sy[F[:, 0]], Sz[F[:, 0]]
        bx, by, bz = Sx[F[:, 1]], Sy[F[:, 1]], Sz[F[:, 1]]
        cx, cy, cz = Sx[F[:, 2]], Sy[F[:, 2]], Sz[F[:, 2]]
        normals = np.empty((m, 9))
        for col, (ux, uy, uz, vx, vy, vz) in enumerate(
            [(bx, by, bz, cx, cy, cz), (cx, cy, cz, ax, ay, az), (ax, ay, az, bx, by, bz)]
        ):
            normals[:, 3 * col] = uy * vz - uz * vy
            normals[:, 3 * col + 1] = uz * vx - ux * vz
            normals[:, 3 * col + 2] = ux * vy - uy * vx
        self.normals = normals
        self.orientation = np.sign(ax * normals[:, 0] + ay * normals[:, 1] + az * normals[:, 2])
        centroids = np.stack([ax + bx + cx, ay + by + cy, az + bz + cz], axis=1)
        lengths = np.linalg.norm(centroids, axis=1, keepdims=True)
        centroids /= np.where(lengths == 0, 1.0, lengths)
        self.centroids = centroids
        self.tree = cKDTree(centroids, balanced_tree=False, compact_nodes=False)
        self.Q = Q
        self.Qx, self.Qy, self.Qz = (np.ascontiguousarray(Q[:, i]) for i in range(3))
        self.tolerance = tolerance
        self.face = np.full(N, -1, dtype=np.int64)
        self.bary = np.zeros((N, 3))
        self.best_face = np.zeros(N, dtype=np.int64)
        self.best_score = np.full(N, -np.inf)
        self.tests = 0

    def scores(self, rows: np.ndarray, f: np.ndarray):
        """Barycentrics of Q[rows] in faces f and their score (smallest one, -inf if behind)."""
        n = self.normals[f]
        qx, qy, qz = self.Qx[rows], self.Qy[rows], self.Qz[rows]
        w0 = qx * n[:, 0] + qy * n[:, 1] + qz * n[:, 2]
        w1 = qx * n[:, 3] + qy * n[:, 4] + qz * n[:, 5]
        w2 = qx * n[:, 6] + qy * n[:, 7] + qz * n[:, 8]
        total = w0 + w1 + w2
        front = total * self.orientation[f] > 0
        total[total == 0] = 1.0
        b = np.stack([w0 / total, w1 / total, w2 / total], axis=1)
        smallest = np.minimum(np.minimum(b[:, 0], b[:, 1]), b[:, 2])
        return b, np.where(front, smallest, -np.inf), front

    def record(self, rows: np.ndarray, f: np.ndarray, b: np.ndarray, score: np.ndarray) -> np.ndarray:
        """Keep strictly better candidates; place the rows whose better score passes (hits)."""
        better = score > self.best_score[rows]
        self.best_score[rows[better]] = score[better]
        self.best_face[rows[better]] = f[better]
        hit = better & (score >= -self.tolerance)
        self.face[rows[hit]] = f[hit]
        self.bary[rows[hit]] = b[hit]
        return hit


def _walk(found: _Candidates, F: np.ndarray, n_vertices: int) -> tuple[np.ndarray, int]:
    """Stage 1: from the nearest centroid's face, walk across the edge opposite the most negative
    barycentric. Returns the queries left unplaced (increasing) and the steps of the longest walk."""
    N = found.Q.shape[0]
    _, current = found.tree.query(found.Q, k=1)
    current = np.asarray(current, dtype=np.int64).reshape(N)
    found.best_face[:] = current  # fallback when no candidate even faces the query
    pending = np.arange(N)
    across = None
    walked = 0
    stopped = []  # queries whose walk ended unplaced
    checkpoint, power, since = current, 1, 0  # Brent: compare with the face at the last power of 2
    while pending.size:
        b, score, front = found.scores(pending, current)
        found.tests += pending.size
        hit = found.record(pending, current, b, score)
        walked += 1
        go_on = ~hit & front
        if walked >= _WALK_STEPS or not go_on.any():
            stopped.append(pending[~hit])
            break
        if across is None:
            across = _twin_finder(F, n_vertices)
        step = across(current, np.argmin(b, axis=1))
        go_on &= (step >= 0) & (step != checkpoint)
        stopped.append(pending[~hit & ~go_on])
        pending, current, checkpoint = pending[go_on], step[go_on], checkpoint[go_on]
        since += 1
        if since == power:
            checkpoint, power, since = current, 2 * power, 0
    return (np.sort(np.concatenate(stopped)) if stopped else np.empty(0, dtype=np.int64)), walked


def _nearest_candidates(found: _Candidates, pending: np.ndarray) -> np.ndarray:
    """Stage 2: test the ``_NEAREST_CANDIDATES`` nearest centroids of what the walk did not place
    (all at once, in chunks); returns the queries still unplaced."""
    k = min(int(_NEAREST_CANDIDATES), found.centroids.shape[0])
    if not pending.size or k <= 0:
        return pending
    still = []
    for start in range(0, pending.size, max(1, _TEST_CHUNK // k)):
        chunk = pending[start:start + max(1, _TEST_CHUNK // k)]
        _, cand = found.tree.query(found.Q[chunk], k=k)
        cand = np.asarray(cand, dtype=np.int64).reshape(chunk.size, k)
        b, score, _ = found.scores(np.repeat(chunk, k), cand.reshape(-1))
        found.tests += chunk.size * k
        pick = np.argmax(score.reshape(chunk.size, k), axis=1)  # first (nearest) of the best
        take = np.arange(chunk.size) * k + pick
        hit = found.record(chunk, cand[np.arange(chunk.size), pick], b[take], score[take])
        still.append(chunk[~hit])
    return np.concatenate(still)


def _search_caps(found: _Candidates, S: np.ndarray, F: np.ndarray, pending: np.ndarray):
    """Stage 3: the exhaustive search over every face whose bounding cap holds a pending query.

    Returns
    -------
    pending : (P,) int64
        Queries no face contains (among those the budget let it test).
    pairs : int
    exhaustive : bool
    """
    if not pending.size or not _CAP_SEARCH:
        return pending, 0, True
    m = F.shape[0]
    radius = _cap_radii(S[F[:, 0]], S[F[:, 1]], S[F[:, 2]], found.centroids, found.tolerance)
    win_face, win_score, pairs, exhaustive = _cap_search(
        found.Q[pending], found.centroids, radius, found.orientation != 0,
        lambda qi, fi: found.scores(pending[qi], fi)[1],
    )
    found.tests += pairs
    hits = np.flatnonzero(win_face < m)
    b, score, _ = found.scores(pending[hits], win_face[hits])
    found.tests += hits.size
    found.record(pending[hits], win_face[hits], b, score)
    return pending[found.face[pending] < 0], pairs, exhaustive


def _fall_back(found: _Candidates, S: np.ndarray, F: np.ndarray, pending: np.ndarray) -> None:
    """Uncontained queries: the best candidate tested, barycentrics clamped to ``>= 0`` and renormalized."""
    if not pending.size:
        return
    f = found.best_face[pending]
    b = radial_barycentrics(S, F, f, found.Q[pending])
    b = np.clip(np.nan_to_num(b, nan=1.0 / 3.0), 0.0, None)
    sums = b.sum(axis=1, keepdims=True)
    b = np.where(sums > 0, b / np.where(sums > 0, sums, 1.0), 1.0 / 3.0)
    found.face[pending] = f
    found.bary[pending] = b


def locate_on_sphere(
    S: np.ndarray,
    F: np.ndarray,
    Q: np.ndarray,
    *,
    tolerance: float = 1e-9,
    diagnostics: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """For each direction, the spherical triangle whose cone from the origin contains it.

    A face contains ``q`` when ``q`` is in front of it and its radial barycentrics are all
    ``>= -tolerance`` (points on edges and vertices are found by either neighbour). Three
    stages, each only for the queries the previous ones did not place:

    1. start at the face with the nearest (normalized) centroid (``cKDTree``) and walk,
       vectorized, across the edge opposite the most negative barycentric, at most 256
       steps. A walk also stops when it leaves the mesh (boundary, back-facing face) or
       comes back to a face it visited before (Brent's cycle detection). The next face
       depends only on the query and the current face, so a walk that repeats a face
       loops forever without a hit; stopping it loses nothing. On folded maps most walks
       end like this after 2 or 3 steps.
    2. test the 16 nearest centroids (cheap, and it gives nearby best candidates).
    3. exhaustive bounding-cap search. Each face gets a cap around its normalized
       centroid (chord radius from :func:`_cap_radii`, padded for ``tolerance``), and it
       is proven that no direction outside the cap passes that face's test. The faces
       are grouped by radius in powers of two; per group one ``cKDTree`` pair search
       lists every (query, face) pair with the query inside the face's cap, and all
       those pairs are tested.

    Rule for stopping: a query is declared uncontained only after stage 3 tested every face
    that can contain it. The answer is exact on bijective and on folded maps alike, so
    nothing depends on guessing from the fraction of unplaced queries whether the map
    is folded. A bijective map with a few hard queries (skinny triangles around a dense
    cluster) gets the same containing faces a brute-force pass would find. Stage 3 costs
    one test per pair. That is the pending queries times the mean number of caps holding
    a point (about the area-weighted ratio of cap area to triangle area, times the fold
    multiplicity), not ``queries x faces``: uncovered directions of a folded map lie in
    almost no cap. Only maps whose faces are huge get close to quadratic, so the search is
    bounded. Size groups go smallest first, and a group whose pairs would exceed the
    remaining budget (2e7 tests) is skipped; ``diagnostics["exhaustive"]`` is then
    ``False``.

    Uncontained queries get the candidate with the largest smallest barycentric among
    the faces they tested (the walk's faces, the 16 nearest centroids and every face
    whose cap holds them), clamped to ``>= 0`` and renormalized. If none of them faces the
    query, they get the nearest centroid's face. They are counted as ``unlocated``. Results
    are deterministic and depend on each query alone: ties go to the earlier stage, then
    (stage 3) to the lower face index.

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
        Filled with ``unlocated`` (int), ``unlocated_index`` (those queries, increasing),
        ``walk_steps`` (steps of the longest walk),
        ``tests`` (query x face containment tests, all stages), ``searched`` (queries
        that reached stage 3), ``search_pairs`` (pairs tested there) and ``exhaustive``
        (``False`` when the budget cut stage 3 short, so some ``unlocated`` queries may
        be contained after all).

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
    found = _Candidates(S, F, Q, tolerance)
    pending, walked = _walk(found, F, S.shape[0])
    pending = _nearest_candidates(found, pending)
    searched = int(pending.size)
    pending, search_pairs, exhaustive = _search_caps(found, S, F, pending)
    _fall_back(found, S, F, pending)
    if diagnostics is not None:
        diagnostics["unlocated"] = int(pending.size)
        diagnostics["unlocated_index"] = pending.astype(np.int64)  # which queries, increasing
        diagnostics["walk_steps"] = int(walked)
        diagnostics["tests"] = int(found.tests)
        diagnostics["searched"] = searched
        diagnostics["search_pairs"] = search_pairs
        diagnostics["exhaustive"] = bool(exhaustive)
    return found.face, found.bary
