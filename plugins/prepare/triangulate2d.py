"""2-D triangulation of a hole's rim polygon (in its best-fit plane): ear clipping, refined
Delaunay patches with rim recovery, Lawson flips and splits, harmonic heights of new points.

Used by :mod:`plugins.prepare.holes`; all functions work on 2-D points ``(k, 2)``.
"""

from __future__ import annotations

import numpy as np

__all__ = []


def _plane_frame(P: np.ndarray, normal: np.ndarray):
    """Orthonormal ``(u, w)`` with ``u x w = normal``."""
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _is_simple_polygon(Q: np.ndarray) -> bool:
    """Whether the closed 2-D polygon ``Q`` (k, 2) has no self-intersections (vectorized, O(k^2))."""
    k = len(Q)
    A, B = Q, np.roll(Q, -1, axis=0)
    i, j = np.triu_indices(k, 2)
    keep = ~((i == 0) & (j == k - 1))  # neighbours through the wrap-around
    i, j = i[keep], j[keep]
    d1 = _cross2(B[i] - A[i], A[j] - A[i])
    d2 = _cross2(B[i] - A[i], B[j] - A[i])
    d3 = _cross2(B[j] - A[j], A[i] - A[j])
    d4 = _cross2(B[j] - A[j], B[i] - A[j])
    return not np.any((d1 * d2 < 0) & (d3 * d4 < 0))


def _kernel_center(Q: np.ndarray) -> np.ndarray | None:
    """Point of a counter-clockwise polygon's kernel farthest from all edge lines (``None`` if empty).

    The kernel is the set of points that see the whole polygon, i.e. from which a fan does not fold;
    its Chebyshev centre is found by a small linear program.
    """
    from scipy.optimize import linprog

    A, B = Q, np.roll(Q, -1, axis=0)
    edge = B - A
    length = np.linalg.norm(edge, axis=1)
    inward = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / np.maximum(length, 1e-300)[:, None]
    # inward . (x - a) >= t  <=>  -inward . x + t <= -inward . a
    A_ub = np.hstack([-inward, np.ones((len(Q), 1))])
    b_ub = -np.einsum("ij,ij->i", inward, A)
    res = linprog([0.0, 0.0, -1.0], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * 2 + [(None, length.max())],
                  method="highs")
    if res.status != 0 or res.x[2] <= 1e-9 * length.max():
        return None
    return res.x[:2]


def _ear_clip(Q: np.ndarray, forbidden: set) -> list[tuple[int, int, int]]:
    """Ear-clip a counter-clockwise simple 2-D polygon, cutting the sharpest valid ear first.

    ``forbidden`` holds diagonals ``(i, j)``, ``i < j``, that already exist as mesh edges.
    Returns local triangles in counter-clockwise order.
    """
    idx = list(range(len(Q)))
    tris = []
    while len(idx) > 3:
        ids = np.asarray(idx)
        P = Q[ids]
        prev, nxt = np.roll(P, 1, axis=0), np.roll(P, -1, axis=0)
        turn = _cross2(P - prev, nxt - P)
        convex = turn > 1e-14 * np.max(np.abs(P)) ** 2
        cand = np.flatnonzero(convex)
        valid = np.zeros(len(ids), dtype=bool)
        if cand.size:
            a, b, c = prev[cand][:, None], P[cand][:, None], nxt[cand][:, None]
            X = P[None]
            inside = (_cross2(b - a, X - a) > 0) & (_cross2(c - b, X - b) > 0) & (_cross2(a - c, X - c) > 0)
            valid[cand] = ~inside.any(axis=1)
        for t in np.flatnonzero(valid):
            i, j = ids[t - 1], ids[(t + 1) % len(ids)]
            if (min(i, j), max(i, j)) in forbidden:
                valid[t] = False
        e1, e2 = prev - P, nxt - P
        angle = np.arctan2(np.abs(_cross2(e1, e2)), np.einsum("ij,ij->i", e1, e2))
        pick_from = np.flatnonzero(valid) if valid.any() else (cand if cand.size else np.arange(len(ids)))
        t = int(pick_from[np.argmin(angle[pick_from])])
        tris.append((ids[t - 1], ids[t], ids[(t + 1) % len(ids)]))
        del idx[t]
    tris.append(tuple(idx))
    return tris


def _points_in_polygon(X: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Crossing-number test of points ``X`` (p, 2) against the closed polygon ``Q`` (k, 2)."""
    A, B = Q[None], np.roll(Q, -1, axis=0)[None]
    x, y = X[:, None, 0], X[:, None, 1]
    straddle = (A[..., 1] > y) != (B[..., 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross_x = A[..., 0] + (y - A[..., 1]) * (B[..., 0] - A[..., 0]) / (B[..., 1] - A[..., 1])
    return (straddle & (x < cross_x)).sum(axis=1) % 2 == 1


def _distance_to_polygon(X: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Distance of points ``X`` (p, 2) to the edges of the closed polygon ``Q`` (k, 2)."""
    A, D = Q, np.roll(Q, -1, axis=0) - Q
    t = np.einsum("pkd,kd->pk", X[:, None] - A[None], D) / np.maximum(np.einsum("kd,kd->k", D, D), 1e-300)
    nearest = A[None] + np.clip(t, 0, 1)[..., None] * D[None]
    return np.linalg.norm(X[:, None] - nearest, axis=2).min(axis=1)


def _edge_owner(tris: list) -> dict:
    """``{(u, v): triangle}`` for every directed edge of the triangles (list of ``[a, b, c]``)."""
    return {(t[e], t[(e + 1) % 3]): ti for ti, t in enumerate(tris) for e in range(3)}


def _replace_pair(tris: list, owner: dict, ti: int, tj: int, new_i: list, new_j: list) -> None:
    """Replace triangles ``ti``, ``tj`` (an edge flip) and keep *owner* (:func:`_edge_owner`) in step."""
    for t in (tris[ti], tris[tj]):
        for e in range(3):
            owner.pop((t[e], t[(e + 1) % 3]), None)
    tris[ti], tris[tj] = new_i, new_j
    for t, idx in ((new_i, ti), (new_j, tj)):
        for e in range(3):
            owner[(t[e], t[(e + 1) % 3])] = idx


def _recover_rim(pts: np.ndarray, tri: np.ndarray, k: int) -> np.ndarray | None:
    """Force the rim edges ``(i, i + 1 mod k)`` into a counter-clockwise triangulation by edge flips.

    Sloan's edge recovery: edges crossing a missing rim edge are flipped (when their quad is convex,
    otherwise later) until none crosses it. Python loops over the few missing edges only.
    Returns the triangles, or ``None`` when recovery stalls.
    """
    tris = tri.tolist()
    owner = _edge_owner(tris)
    missing = [(i, (i + 1) % k) for i in range(k)
               if (i, (i + 1) % k) not in owner and ((i + 1) % k, i) not in owner]
    if not missing:
        return tri

    def crosses(u, v, a, b) -> bool:
        if len({u, v, a, b}) < 4:
            return False
        pu, pv, pa, pb = pts[u], pts[v], pts[a], pts[b]
        d1, d2 = _cross2(pb - pa, pu - pa), _cross2(pb - pa, pv - pa)
        d3, d4 = _cross2(pv - pu, pa - pu), _cross2(pv - pu, pb - pu)
        return d1 * d2 < 0 and d3 * d4 < 0

    for a, b in missing:
        E = np.array([key for key in owner if key[0] < key[1] or key[::-1] not in owner])
        pa, pb = pts[a], pts[b]
        pu, pv = pts[E[:, 0]], pts[E[:, 1]]
        d1, d2 = _cross2(pb - pa, pu - pa), _cross2(pb - pa, pv - pa)
        d3, d4 = _cross2(pv - pu, pa - pu), _cross2(pv - pu, pb - pu)
        hit = (d1 * d2 < 0) & (d3 * d4 < 0) & (E[:, 0] != a) & (E[:, 1] != a) & (E[:, 0] != b) & (E[:, 1] != b)
        queue = [tuple(e) for e in E[hit].tolist()]
        budget = 20 * len(queue) + 20
        while queue:
            budget -= 1
            if budget < 0:
                return None
            u, v = queue.pop(0)
            if (u, v) not in owner or (v, u) not in owner:
                return None  # a crossing edge on the hull cannot be flipped
            ti, tj = owner[(u, v)], owner[(v, u)]
            c = next(x for x in tris[ti] if x != u and x != v)
            d = next(x for x in tris[tj] if x != u and x != v)
            pc, pd = pts[c], pts[d]
            if _cross2(pts[u] - pc, pd - pc) <= 0 or _cross2(pts[v] - pd, pc - pd) <= 0:
                queue.append((u, v))  # not convex yet: try again after other flips
                continue
            _replace_pair(tris, owner, ti, tj, [c, u, d], [d, v, c])
            if crosses(c, d, a, b):
                queue.append((min(c, d), max(c, d)) if (min(c, d), max(c, d)) in owner else (c, d))
        if (a, b) not in owner and (b, a) not in owner:
            return None
    return np.asarray(tris, dtype=np.int64)


def _refined_patch(Q: np.ndarray, heights: np.ndarray, forbidden: set):
    """Well-shaped triangulation of a simple counter-clockwise polygon with interior points.

    Interior points on a hexagonal lattice of the mean edge length, kept away from the rim, are
    Delaunay-triangulated together with the rim; the result is accepted only when it covers the
    polygon exactly (every rim edge once, right orientation, total area, no chord that already is a
    mesh edge). Heights of the interior points (along the plane normal) are harmonic in the rim's.

    Returns ``(triangles (t, 3) local indices, interior points (p, 2), interior heights (p,))`` or
    ``None`` when the check fails.
    """
    from scipy.spatial import Delaunay

    k = len(Q)
    h = np.linalg.norm(np.roll(Q, -1, axis=0) - Q, axis=1).mean()
    lo, hi = Q.min(axis=0), Q.max(axis=0)
    rows = np.arange(lo[1], hi[1] + h, h * np.sqrt(3) / 2)
    cols = np.arange(lo[0], hi[0] + h, h)
    gx, gy = np.meshgrid(cols, rows)
    gx = gx + (np.arange(len(rows)) % 2)[:, None] * h / 2
    X = np.stack([gx.ravel(), gy.ravel()], axis=1)
    if len(X):
        X = X[_points_in_polygon(X, Q)]
    if len(X):
        X = X[_distance_to_polygon(X, Q) > 0.7 * h]
    pts = np.vstack([Q, X])
    try:
        tri = Delaunay(pts).simplices.astype(np.int64)
    except Exception:  # qhull refuses degenerate input
        return None
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    signed = _cross2(b - a, c - a)
    tri = np.where((signed < 0)[:, None], tri[:, [0, 2, 1]], tri)
    tri = tri[np.abs(signed) > 1e-12 * h * h]
    tri = _recover_rim(pts, tri, k)  # rim edges the Delaunay triangulation missed
    if tri is None:
        return None
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    signed = _cross2(b - a, c - a)
    keep = _points_in_polygon((a + b + c) / 3, Q)
    tri = tri[keep]
    area = 0.5 * np.abs(signed[keep]).sum()
    polygon_area = 0.5 * _cross2(Q, np.roll(Q, -1, axis=0)).sum()
    if abs(area - polygon_area) > 1e-9 * polygon_area:
        return None
    half = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    rim = np.stack([np.arange(k), (np.arange(k) + 1) % k], axis=1)
    key = half[:, 0] * len(pts) + half[:, 1]
    if np.unique(key).size != len(key) or not np.isin(rim[:, 0] * len(pts) + rim[:, 1], key).all():
        return None
    chords = half[(half[:, 0] < k) & (half[:, 1] < k) & (half[:, 0] < half[:, 1])]
    bad = [(i, j) for i, j in chords.tolist() if (i, j) in forbidden and (j - i) % k not in (1, k - 1)]
    if bad:  # a chord that already is a mesh edge would make it non-manifold: flip it away
        tri = _flip_away(pts, tri, bad, forbidden, k)
        if tri is None:
            return None
    return tri, X, _harmonic_heights(tri, k, len(pts), heights)


def _flip_away(pts: np.ndarray, tri: np.ndarray, edges: list, forbidden: set, k: int) -> np.ndarray | None:
    """Flip each interior edge of ``edges`` to the other diagonal of its quad (``None`` if impossible)."""
    tris = tri.tolist()
    owner = _edge_owner(tris)
    for u, v in edges:
        if (u, v) not in owner or (v, u) not in owner:
            return None
        ti, tj = owner[(u, v)], owner[(v, u)]
        c = next(x for x in tris[ti] if x != u and x != v)
        d = next(x for x in tris[tj] if x != u and x != v)
        pc, pd = pts[c], pts[d]
        if _cross2(pts[u] - pc, pd - pc) <= 0 or _cross2(pts[v] - pd, pc - pd) <= 0:
            return None
        if (c, d) in owner or (d, c) in owner or (c < k and d < k and (min(c, d), max(c, d)) in forbidden):
            return None
        _replace_pair(tris, owner, ti, tj, [c, u, d], [d, v, c])
    return np.asarray(tris, dtype=np.int64)


def _incircle(a, b, c, d) -> float:
    """Positive when ``d`` lies inside the circumcircle of the counter-clockwise triangle ``abc``."""
    ax, ay = float(a[0] - d[0]), float(a[1] - d[1])
    bx, by = float(b[0] - d[0]), float(b[1] - d[1])
    cx, cy = float(c[0] - d[0]), float(c[1] - d[1])
    return ((ax * ax + ay * ay) * (bx * cy - cx * by) - (bx * bx + by * by) * (ax * cy - cx * ay)
            + (cx * cx + cy * cy) * (ax * by - bx * ay))


def _flip_and_split(Q: np.ndarray, tris: list, forbidden: set, refine: bool):
    """Improve a triangulation of the polygon ``Q`` in place of its rim: Lawson flips to the
    constrained Delaunay triangulation (rim edges and existing mesh edges are never created or
    removed), and with ``refine`` centroid insertion into triangles much larger than the rim's edges
    (in the spirit of Liepa 2003) until none is left. Python loops over the patch only (small).

    Returns ``(triangles (t, 3) local indices, interior points (p, 2))``.
    """
    k = len(Q)
    pts = [tuple(q) for q in Q]
    tris = [list(t) for t in tris]
    h = float(np.linalg.norm(np.roll(Q, -1, axis=0) - Q, axis=1).mean())

    def flips() -> None:
        owner = _edge_owner(tris)
        stack = [key for key in owner if key[0] < key[1]]
        budget = 50 * len(tris) + 100
        while stack and budget:
            budget -= 1
            a, b = stack.pop()
            if (a, b) not in owner or (b, a) not in owner:
                continue
            ti, tj = owner[(a, b)], owner[(b, a)]
            c = next(v for v in tris[ti] if v != a and v != b)
            d = next(v for v in tris[tj] if v != a and v != b)
            if c < k and d < k and ((min(c, d), max(c, d)) in forbidden or abs(c - d) in (1, k - 1)):
                continue
            if (c, d) in owner or (d, c) in owner:
                continue
            pa, pb, pc, pd = (np.asarray(pts[v]) for v in (a, b, c, d))
            if _incircle(pa, pb, pc, pd) <= 1e-12 * h ** 4:
                continue
            # the quad a-d-b-c must be strictly convex for both new triangles to stay positive
            if _cross2(pa - pc, pd - pc) <= 0 or _cross2(pb - pd, pc - pd) <= 0:
                continue
            _replace_pair(tris, owner, ti, tj, [c, a, d], [d, b, c])
            stack.extend([(min(a, c), max(a, c)), (min(a, d), max(a, d)),
                          (min(b, c), max(b, c)), (min(b, d), max(b, d))])

    flips()
    while refine:
        split = False
        for ti in range(len(tris)):
            t = tris[ti]
            P3 = np.asarray([pts[v] for v in t])
            g = P3.mean(axis=0)
            if np.min(np.linalg.norm(P3 - g, axis=1)) > 0.75 * h:
                pts.append(tuple(g))
                n = len(pts) - 1
                a, b, c = t
                tris[ti] = [a, b, n]
                tris.extend([[b, c, n], [c, a, n]])
                split = True
        if not split:
            break
        flips()
    return np.asarray(tris, dtype=np.int64), np.asarray(pts[k:], dtype=np.float64).reshape(-1, 2)


def _harmonic_heights(tris: np.ndarray, k: int, n: int, heights: np.ndarray) -> np.ndarray:
    """Heights of the ``n - k`` interior points of a patch, harmonic (uniform weights) in the rim's."""
    if n == k:
        return np.zeros(0)
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    half = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    W = sp.coo_matrix((np.ones(len(half)), (half[:, 0], half[:, 1])), shape=(n, n)).tocsr()
    W = ((W + W.T) > 0).astype(float)
    L = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    inner = np.arange(k, n)
    rhs = -(L[inner][:, :k] @ heights)
    return np.atleast_1d(spsolve(L[inner][:, inner].tocsc(), rhs))
