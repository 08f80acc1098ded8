"""Repairs that turn a real-world triangle mesh into a closed, manifold, consistently oriented one.

Each repair is a plain function on arrays that can be used (and tested) alone; :func:`prepare_mesh`
chains them and keeps a map from the INPUT's vertices to the prepared ones, so results computed on the
prepared mesh can be carried back (:func:`plugins.prepare.lift_to_input`).

Vertex order: kept input vertices stay in input order (the first occurrence of a merged group stands
for the group); vertices created by :func:`split_pinched_vertices` and :func:`fill_holes` come last.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays, bounding_box_diagonal
from meshmark.plugins.prepare.topology import (
    N_EXAMPLES,
    MeshTopologyError,
    degenerate_face_mask,
    duplicate_face_mask,
    duplicate_vertex_groups,
    edge_table,
    face_components,
    halfedge_ends,
    orientation_classes,
    remember_report,
    topology_report,
    vertex_fans,
)

__all__ = [
    "Preparation",
    "prepare_mesh",
    "merge_duplicate_vertices",
    "drop_unreferenced_vertices",
    "drop_degenerate_faces",
    "drop_duplicate_faces",
    "keep_largest_component",
    "split_pinched_vertices",
    "orient_faces",
    "orient_outward",
    "signed_volume",
    "boundary_loops",
    "fill_holes",
]


# --------------------------------------------------------------------------------------------------
# single repairs


def merge_duplicate_vertices(V, F, tolerance: float = 1e-12, *, boundary_only: bool = True):
    """Merge coincident vertices into the first (lowest-index) one of each group.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    tolerance : float
        Merge distance relative to the bounding-box diagonal (``0``: exact duplicates only).
    boundary_only : bool
        Merge only boundary and unreferenced vertices (seam duplicates of OBJ files, triangle soups).
        Coincident *interior* vertices are two sheets of a closed surface touching each other;
        merging them would pinch the surface or create non-manifold edges, so they stay apart.

    Returns
    -------
    V : (k, 3) float64
        The first occurrences, in input order.
    F : (m, 3) int64
        Faces re-indexed (faces may become degenerate; see :func:`drop_degenerate_faces`).
    index : (n,) int64
        New index of every input vertex (increasing over first occurrences).
    """
    V, F = as_mesh_arrays(V, F)
    n = len(V)
    if boundary_only and len(F):
        table = edge_table(F, n)
        mergeable = np.ones(n, dtype=bool)
        mergeable[F.reshape(-1)] = False
        mergeable[table.edges[table.face_count == 1].reshape(-1)] = True
        rep = np.arange(n, dtype=np.int64)
        idx = np.flatnonzero(mergeable)
        # tolerance relative to the whole mesh's diagonal, not the candidates'
        rep[idx] = idx[duplicate_vertex_groups(V[idx], tolerance, scale=bounding_box_diagonal(V))]
    else:
        rep = duplicate_vertex_groups(V, tolerance)
    keep = rep == np.arange(n)
    new_of_old = np.cumsum(keep) - 1
    index = new_of_old[rep].astype(np.int64)
    return V[keep], index[F], index


def drop_unreferenced_vertices(V, F):
    """Drop vertices no face uses.

    Returns
    -------
    V : (k, 3) float64
    F : (m, 3) int64
    index : (n,) int64
        New index of every input vertex, ``-1`` for dropped ones.
    """
    V, F = as_mesh_arrays(V, F)
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    index = np.where(used, np.cumsum(used) - 1, -1).astype(np.int64)
    return V[used], index[F], index


def drop_degenerate_faces(V, F, tolerance: float = 1e-12):
    """Drop faces with a repeated vertex index or zero area (see :func:`degenerate_face_mask`).

    Returns
    -------
    F : (k, 3) int64
    keep : (m,) bool
    """
    V, F = as_mesh_arrays(V, F)
    keep = ~degenerate_face_mask(V, F, tolerance)
    return F[keep], keep


def drop_duplicate_faces(F):
    """Drop faces whose vertex set repeats an earlier face's (either orientation); keep the first.

    Returns
    -------
    F : (k, 3) int64
    keep : (m,) bool
    """
    F = np.asarray(F, dtype=np.int64)
    keep = ~duplicate_face_mask(F)
    return F[keep], keep


def keep_largest_component(F):
    """Keep the edge-connected component with the most faces (the first one on ties).

    Returns
    -------
    F : (k, 3) int64
    keep : (m,) bool
    """
    F = np.asarray(F, dtype=np.int64)
    count, labels = face_components(F)
    if count <= 1:
        return F, np.ones(len(F), dtype=bool)
    keep = labels == np.argmax(np.bincount(labels))
    return F[keep], keep


def split_pinched_vertices(V, F):
    """Give every fan of a non-manifold (pinched) vertex its own vertex.

    The vertex's first fan (the one holding its lowest corner) keeps the index; the other fans get
    copies appended after the existing vertices, in order of their first corner.

    Returns
    -------
    V : (n + s, 3) float64
    F : (m, 3) int64
    origin : (n + s,) int64
        Original vertex of every output vertex (``arange(n)`` followed by the split ones' sources).
    """
    V, F = as_mesh_arrays(V, F)
    n, m = len(V), len(F)
    if m == 0:
        return V, F, np.arange(n, dtype=np.int64)
    fans = vertex_fans(F, edge_table(F, n))
    corner_vertex = F.reshape(-1)
    fan_vertex = np.empty(fans.max() + 1, dtype=np.int64)
    fan_vertex[fans] = corner_vertex
    # fans are numbered by first corner, so the first fan of each vertex has the lowest label
    first_fan = np.full(n, len(fan_vertex), dtype=np.int64)
    np.minimum.at(first_fan, fan_vertex, np.arange(len(fan_vertex)))
    extra = np.flatnonzero(first_fan[fan_vertex] != np.arange(len(fan_vertex)))
    fan_index = fan_vertex.copy()
    fan_index[extra] = n + np.arange(len(extra))
    origin = np.concatenate([np.arange(n), fan_vertex[extra]]).astype(np.int64)
    return V[origin], fan_index[fans].reshape(-1, 3), origin


def signed_volume(V, F) -> float:
    """Signed volume enclosed by a closed, consistently oriented mesh (positive when outward)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def orient_faces(F):
    """Orient faces consistently within each edge-connected component.

    Equivalent to a BFS over face adjacency that flips faces to agree with their parent, done as
    connected components of the ``(face, flipped?)`` graph; the lowest face of each component keeps
    its orientation.

    Returns
    -------
    F : (m, 3) int64
    flipped : (m,) bool

    Raises
    ------
    MeshTopologyError
        ``"non_orientable"`` when a component admits no consistent orientation (Moebius-like), and
        ``"non_manifold_edge"`` when an edge has more than two faces.
    """
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if m == 0:
        return F, np.zeros(0, dtype=bool)
    table = edge_table(F)
    _raise_non_manifold_edges(table, None)
    keep_label, flip_label = orientation_classes(F, table)
    bad = np.flatnonzero(keep_label == flip_label)
    if bad.size:
        raise MeshTopologyError(
            "non_orientable", 1, F[bad[:N_EXAMPLES]].tolist(),
            f"mesh is not orientable ({bad.size} faces lie on a Moebius-like strip, e.g. faces "
            f"{bad[:N_EXAMPLES].tolist()}): no consistent normals exist; remove the twisted part",
        )
    _, comp = face_components(F, table)
    root = np.full(comp.max() + 1, m, dtype=np.int64)
    np.minimum.at(root, comp, np.arange(m))
    flipped = flip_label == keep_label[root[comp]]
    out = F.copy()
    out[flipped] = out[flipped][:, [0, 2, 1]]
    return out, flipped


def orient_outward(V, F):
    """Flip every closed component whose signed volume is negative (after :func:`orient_faces`).

    Open components are left as they are.

    Returns
    -------
    F : (m, 3) int64
    flipped : (m,) bool
    """
    V, F = as_mesh_arrays(V, F)
    m = len(F)
    if m == 0:
        return F, np.zeros(0, dtype=bool)
    table = edge_table(F, len(V))
    count, comp = face_components(F, table)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    volume = np.bincount(comp, np.einsum("ij,ij->i", a, np.cross(b, c)), minlength=count)
    open_comp = np.zeros(count, dtype=bool)
    open_comp[comp[table.order[table.start[table.face_count == 1]] // 3]] = True
    flip_comp = (volume < 0) & ~open_comp
    flipped = flip_comp[comp]
    out = F.copy()
    out[flipped] = out[flipped][:, [0, 2, 1]]
    return out, flipped


def boundary_loops(F, n_vertices: int | None = None) -> list[np.ndarray]:
    """Ordered boundary loops of a manifold, consistently oriented mesh.

    Each loop lists its vertices in the direction of the faces' own half-edges (``a -> b`` inside
    the face on it), starting at its lowest vertex; loops are ordered by that vertex.

    Raises
    ------
    MeshTopologyError
        ``"non_manifold_vertex"`` when a boundary vertex starts several boundary half-edges
        (split pinched vertices first).
    """
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return []
    n = int(F.max()) + 1 if n_vertices is None else int(n_vertices)
    table = edge_table(F, n)
    boundary_he = table.order[table.start[table.face_count == 1]]
    if boundary_he.size == 0:
        return []
    s, e = halfedge_ends(F)
    start, end = s[boundary_he], e[boundary_he]
    starts_per_vertex = np.bincount(start, minlength=n)
    if (starts_per_vertex > 1).any() or (np.bincount(end, minlength=n) != starts_per_vertex).any():
        where = np.flatnonzero((starts_per_vertex > 1) | (np.bincount(end, minlength=n) != starts_per_vertex))
        raise MeshTopologyError(
            "non_manifold_vertex", where.size, where[:N_EXAMPLES].tolist(),
            f"{where.size} boundary vertices (e.g. {where[:N_EXAMPLES].tolist()}) are pinched or the "
            "faces are not consistently oriented: split pinched vertices and orient faces first",
        )
    succ = np.full(n, -1, dtype=np.int64)
    succ[start] = end
    visited = np.zeros(n, dtype=bool)
    loops = []
    for v0 in np.sort(start):  # Python walk over boundary vertices only
        if visited[v0]:
            continue
        loop = [int(v0)]
        visited[v0] = True
        v = succ[v0]
        while v != v0:
            loop.append(int(v))
            visited[v] = True
            v = succ[v]
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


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


def _recover_rim(pts: np.ndarray, tri: np.ndarray, k: int) -> np.ndarray | None:
    """Force the rim edges ``(i, i + 1 mod k)`` into a counter-clockwise triangulation by edge flips.

    Sloan's edge recovery: edges crossing a missing rim edge are flipped (when their quad is convex,
    otherwise later) until none crosses it. Python loops over the few missing edges only.
    Returns the triangles, or ``None`` when recovery stalls.
    """
    tris = tri.tolist()
    owner = {}
    for ti, t in enumerate(tris):
        for e in range(3):
            owner[(t[e], t[(e + 1) % 3])] = ti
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
            for t in (tris[ti], tris[tj]):
                for e in range(3):
                    owner.pop((t[e], t[(e + 1) % 3]), None)
            tris[ti], tris[tj] = [c, u, d], [d, v, c]
            for t, idx in ((tris[ti], ti), (tris[tj], tj)):
                for e in range(3):
                    owner[(t[e], t[(e + 1) % 3])] = idx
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
    owner = {}
    for ti, t in enumerate(tris):
        for e in range(3):
            owner[(t[e], t[(e + 1) % 3])] = ti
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
        for t in (tris[ti], tris[tj]):
            for e in range(3):
                owner.pop((t[e], t[(e + 1) % 3]), None)
        tris[ti], tris[tj] = [c, u, d], [d, v, c]
        for t, idx in ((tris[ti], ti), (tris[tj], tj)):
            for e in range(3):
                owner[(t[e], t[(e + 1) % 3])] = idx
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
        owner = {}
        for ti, t in enumerate(tris):
            for e in range(3):
                owner[(t[e], t[(e + 1) % 3])] = ti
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
            for t in (tris[ti], tris[tj]):
                for e in range(3):
                    owner.pop((t[e], t[(e + 1) % 3]), None)
            tris[ti] = [c, a, d]
            tris[tj] = [d, b, c]
            for t, idx in ((tris[ti], ti), (tris[tj], tj)):
                for e in range(3):
                    owner[(t[e], t[(e + 1) % 3])] = idx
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


def _fill_one(V: np.ndarray, loop: np.ndarray, existing_edges: set, new_index: int, refine: bool = True):
    """Triangles and new vertices closing one boundary loop.

    New faces run against the loop (``loop[i + 1] -> loop[i]``), in the loop's best-fit plane
    (normal = the loop's vector area). In order of preference:

    1. ``refine`` and the projected polygon is simple: :func:`_refined_patch` (well-shaped
       triangles of about the rim's edge length, new vertices inside) or, when that Delaunay
       triangulation does not respect the rim, ear clipping refined by :func:`_flip_and_split`;
    2. the polygon is star-shaped from its area centroid or from the Chebyshev centre of its kernel:
       a fan around one new vertex there (no new edge between rim vertices, no fold in projection);
    3. ear clipping in the plane, sharpest ear first, never adding a diagonal that already is a mesh
       edge (fold-free when the projected polygon is simple), then Lawson flips.

    Returns ``(triangles, new points (p, 3))``; new vertex ``i`` gets index ``new_index + i``.
    """
    k = len(loop)
    R = loop[::-1]  # orientation of the new faces
    none = np.zeros((0, 3))
    if k == 3:
        return [tuple(int(r) for r in R)], none
    P = V[R]
    center = P.mean(axis=0)
    vector_area = 0.5 * np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0)
    if np.linalg.norm(vector_area) > 0:
        normal = vector_area / np.linalg.norm(vector_area)
    else:
        normal = np.linalg.svd(P - center)[2][2]
    u, w = _plane_frame(P, normal)
    Q = np.stack([(P - center) @ u, (P - center) @ w], axis=1)
    Qn = np.roll(Q, -1, axis=0)
    cr = _cross2(Q, Qn)
    area = 0.5 * cr.sum()
    position = {int(v): i for i, v in enumerate(R)}
    local = set()
    for a, b in existing_edges:
        if a in position and b in position:
            i, j = position[a], position[b]
            local.add((min(i, j), max(i, j)))
    simple = area > 0 and _is_simple_polygon(Q)
    heights = (P - center) @ normal

    def lift(tri, X, z):
        ids = np.concatenate([R, new_index + np.arange(len(X))])
        points = center + X[:, :1] * u + X[:, 1:] * w + z[:, None] * normal
        return [tuple(t) for t in ids[tri].tolist()], points

    if refine and simple:
        patch = _refined_patch(Q, heights, local)
        if patch is not None:
            return lift(*patch)
        tri, X = _flip_and_split(Q, _ear_clip(Q, local), local, refine=True)
        return lift(tri, X, _harmonic_heights(tri, k, k + len(X), heights))
    if area > 0:
        c2 = ((Q + Qn) * cr[:, None]).sum(axis=0) / (6.0 * area)
        fan_area = _cross2(Q - c2, Qn - c2)
        if not np.all(fan_area > 1e-9 * abs(area)):
            c2 = _kernel_center(Q)
            fan_area = _cross2(Q - c2, Qn - c2) if c2 is not None else np.zeros(1)
        if np.all(fan_area > 1e-9 * abs(area)):
            c3 = center + c2[0] * u + c2[1] * w
            tris = [(int(R[i]), int(R[(i + 1) % k]), new_index) for i in range(k)]
            return tris, c3[None]
    tri, _ = _flip_and_split(Q, _ear_clip(Q, local), local, refine=False)
    return [tuple(t) for t in R[tri].tolist()], none


def fill_holes(V, F, max_edges: int = 200, *, refine: bool = True):
    """Close every boundary loop of at most ``max_edges`` edges.

    The mesh must be manifold and consistently oriented (run :func:`split_pinched_vertices` and
    :func:`orient_faces` first). See :func:`_fill_one` for the triangulation of each loop:
    with ``refine`` a loop is closed by well-shaped triangles of about its edge length (new vertices
    inside, heights harmonic in the rim's); without, by a fan around one new vertex or ear clipping.

    Returns
    -------
    V : (n + a, 3) float64
        New vertices appended (loop by loop).
    F : (m + t, 3) int64
        New faces appended.
    filled : (m + t,) bool
        True for the added faces.
    open_loops : list of (k,) int64
        Loops left open because they have more than ``max_edges`` edges.
    """
    V, F = as_mesh_arrays(V, F)
    loops = boundary_loops(F, len(V))
    small = [lp for lp in loops if len(lp) <= max_edges]
    large = [lp for lp in loops if len(lp) > max_edges]
    if not small:
        return V, F, np.zeros(len(F), dtype=bool), large
    table = edge_table(F, len(V))
    # loops are vertex-disjoint (manifold mesh), so only mesh edges joining two vertices of the same
    # loop can clash with a patch; collect them per loop
    loop_of = np.full(len(V), -1, dtype=np.int64)
    for i, lp in enumerate(small):
        loop_of[lp] = i
    a, b = table.edges[:, 0], table.edges[:, 1]
    inside = (loop_of[a] >= 0) & (loop_of[a] == loop_of[b])
    existing: list[set] = [set() for _ in small]
    for x, y in table.edges[inside].tolist():
        existing[loop_of[x]].add((x, y))
    new_V, new_F = [], []
    for i, lp in enumerate(small):
        tris, points = _fill_one(V, lp, existing[i], len(V) + len(new_V), refine)
        new_V.extend(points.tolist())
        new_F.extend(tris)
    V2 = np.vstack([V, np.asarray(new_V, dtype=np.float64).reshape(-1, 3)])
    F2 = np.vstack([F, np.asarray(new_F, dtype=np.int64).reshape(-1, 3)])
    filled = np.zeros(len(F2), dtype=bool)
    filled[len(F):] = True
    return V2, F2, filled, large


# --------------------------------------------------------------------------------------------------
# the whole preparation


@dataclasses.dataclass
class Preparation:
    """The result of :func:`prepare_mesh`.

    Attributes
    ----------
    V : (n_prepared, 3) float64
    F : (m_prepared, 3) int64
    input_index : (n_input,) int64
        Prepared vertex of every input vertex, ``-1`` when dropped (unreferenced, or in a dropped
        component). Increasing over kept vertices; merged duplicates share their group's index.
    origin : (n_prepared,) int64
        Input vertex each prepared vertex stands for (the first of a merged group; the source of a
        split copy), ``-1`` for vertices added by hole filling.
    filled : (m_prepared,) bool
        Faces added by hole filling (they come last).
    added_vertices : int
        Vertices that are no input vertex's image: split copies of pinched vertices, then the vertices
        of hole patches (they come last).
    report_before, report_after : dict
        :func:`plugins.prepare.topology_report` of the input and of the result.
    repairs : list of dict
        What was done, in order, e.g. ``{"repair": "merge_duplicate_vertices", "count": 403}``.
    """

    V: np.ndarray
    F: np.ndarray
    input_index: np.ndarray
    origin: np.ndarray
    filled: np.ndarray
    added_vertices: int
    report_before: dict
    report_after: dict
    repairs: list


def _raise_non_manifold_edges(table, origin, components_note: str = "") -> None:
    bad = np.flatnonzero(table.face_count > 2)
    if not bad.size:
        return
    edges = table.edges[bad[:N_EXAMPLES]]
    if origin is not None:
        edges = origin[edges]
    raise MeshTopologyError(
        "non_manifold_edge", bad.size, edges.tolist(),
        f"mesh has {bad.size} non-manifold edges (shared by more than two faces; up to "
        f"{int(table.face_count.max())}), e.g. between input vertices {edges.tolist()}: this cannot be "
        "repaired without changing the surface; remove the extra faces (internal walls, fins) in a mesh "
        f"editor{components_note}",
    )


def _compose(input_index: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Apply a vertex re-indexing (``-1`` = dropped) to the input map."""
    out = np.full_like(input_index, -1)
    alive = input_index >= 0
    out[alive] = index[input_index[alive]]
    return out


def prepare_mesh(
    V,
    F,
    *,
    merge_tolerance: float = 1e-12,
    fill_holes_max: int = 200,
    split_pinched: bool = True,
    keep_largest_component: bool = False,
    orient: bool = True,
) -> Preparation:
    """Repair a triangle mesh into a closed, manifold, consistently oriented, one-piece mesh.

    Steps, in order (each recorded in ``repairs`` when it changed something):

    1. ``merge_duplicate_vertices``: coincident boundary or unreferenced vertices (OBJ seams, soups;
       ``merge_tolerance`` relative to the bounding-box diagonal) merge into their first occurrence;
       coincident interior vertices stay apart (see :func:`merge_duplicate_vertices`);
    2. ``drop_degenerate_faces`` (repeated index, zero area), ``drop_duplicate_faces`` (same vertex set);
    3. ``drop_small_components`` when ``keep_largest_component``; then non-manifold edges and several
       components raise;
    4. ``drop_unreferenced_vertices``;
    5. ``split_pinched_vertices`` (or raise when ``split_pinched`` is False);
    6. ``orient_consistently`` (when ``orient``);
    7. ``fill_holes``: loops of at most ``fill_holes_max`` edges get a well-shaped patch (new vertices
       appended, see :func:`fill_holes`); a longer loop raises ``"open"``;
    8. ``orient_outward``: all faces flipped when the signed volume is negative.

    Steps whose problem ``report_before`` rules out are skipped while nothing has changed. Genus > 0 is
    reported in ``report_after`` but is not an error here (see
    :func:`plugins.prepare.check_sphere_topology`).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    merge_tolerance : float
    fill_holes_max : int
        Largest boundary loop (in edges) to fill.
    split_pinched : bool
    keep_largest_component : bool
    orient : bool

    Returns
    -------
    Preparation

    Raises
    ------
    MeshTopologyError
        ``"too_small"``, ``"non_manifold_edge"``, ``"components"``, ``"non_manifold_vertex"`` (pinched
        vertices with ``split_pinched=False``), ``"non_orientable"``, ``"open"`` (a loop longer than
        ``fill_holes_max``), ``"repair_failed"``.
    ValueError
        Malformed arrays or parameters.
    """
    V, F = as_mesh_arrays(V, F)
    if not isinstance(fill_holes_max, int | np.integer) or fill_holes_max < 0:
        raise ValueError(f"fill_holes_max must be an int >= 0, got {fill_holes_max!r}")
    if not np.isfinite(merge_tolerance) or merge_tolerance < 0:
        raise ValueError(f"merge_tolerance must be a finite number >= 0, got {merge_tolerance!r}")
    n_input = len(V)
    if n_input < 4 or len(F) == 0:
        raise MeshTopologyError(
            "too_small", len(F), [],
            f"mesh has {n_input} vertices and {len(F)} faces: a closed surface needs at least 4 vertices "
            "and 4 faces; check that the file holds triangles ('f' lines)",
        )
    report_before = topology_report(V, F, tolerance=merge_tolerance)
    repairs: list[dict] = []

    def note(name: str, count: int, **extra) -> None:
        if count:
            repairs.append({"repair": name, "count": int(count), **extra})

    before = report_before
    # steps whose problem the report rules out are skipped while nothing has changed yet
    changed = False

    # vertices: merge duplicates (order of first occurrences)
    V1, F1, input_index = V, F, np.arange(n_input, dtype=np.int64)
    if before["duplicate_vertices"]:
        V1, F1, input_index = merge_duplicate_vertices(V, F, merge_tolerance)
        changed = len(V1) < n_input
    origin = np.full(len(V1), n_input, dtype=np.int64)
    np.minimum.at(origin, input_index, np.arange(n_input))
    note("merge_duplicate_vertices", n_input - len(V1))

    # faces
    if changed or before["degenerate_faces"]:
        F1, keep = drop_degenerate_faces(V1, F1, merge_tolerance)
        note("drop_degenerate_faces", (~keep).sum())
        changed |= not keep.all()
    if changed or before["duplicate_faces"]:
        F1, keep = drop_duplicate_faces(F1)
        note("drop_duplicate_faces", (~keep).sum())
        changed |= not keep.all()
    if len(F1) == 0:
        raise MeshTopologyError("too_small", 0, [], "no face is left after dropping degenerate faces")

    # components and non-manifold edges
    if changed or before["components"] > 1 or before["non_manifold_edges"]:
        table = edge_table(F1, len(V1))
        n_comp, comp = face_components(F1, table)
        sizes = np.bincount(comp)
        if n_comp > 1 and keep_largest_component:
            keep = comp == int(np.argmax(sizes))
            F1 = F1[keep]
            note("drop_small_components", n_comp - 1, faces=int((~keep).sum()))
            changed = True
            table = edge_table(F1, len(V1))
            n_comp, sizes = 1, np.array([len(F1)])
        many = (f"; the mesh also has {n_comp} components (face counts "
                f"{sorted(sizes.tolist(), reverse=True)[:10]})" if n_comp > 1 else "")
        _raise_non_manifold_edges(table, origin, many)
    else:
        n_comp = 1
    if n_comp > 1:
        order = np.argsort(-sizes, kind="stable")
        where = [V1[F1[np.argmax(comp == c), 0]].tolist() for c in order[:N_EXAMPLES]]
        raise MeshTopologyError(
            "components", n_comp, where,
            f"mesh has {n_comp} components (face counts {sizes[order][:10].tolist()}"
            f"{', ...' if n_comp > 10 else ''}; a point of each: {np.round(where, 6).tolist()}): a spherical "
            f"map needs one piece; pass keep_largest_component=True to keep the largest ({sizes.max()} "
            "faces) or split the file and watermark the parts separately",
        )

    # drop unreferenced vertices (input ones and those of dropped faces/components)
    V1, F1, index = drop_unreferenced_vertices(V1, F1)
    note("drop_unreferenced_vertices", (index < 0).sum())
    renumbered = bool((index < 0).any())  # no change of topology, but of the arrays
    input_index = _compose(input_index, index)
    origin = origin[index >= 0]
    if len(V1) < 4:
        raise MeshTopologyError("too_small", len(V1), [],
                                f"only {len(V1)} vertices are left after repairs: nothing to watermark")

    # pinched vertices
    V2, F2, split_origin = V1, F1, np.arange(len(V1))
    if changed or before["non_manifold_vertices"]:
        V2, F2, split_origin = split_pinched_vertices(V1, F1)
    n_split = len(V2) - len(V1)
    if n_split:
        pinched = np.unique(split_origin[len(V1):])
        if not split_pinched:
            raise MeshTopologyError(
                "non_manifold_vertex", pinched.size, origin[pinched[:N_EXAMPLES]].tolist(),
                f"mesh has {pinched.size} non-manifold (pinched) vertices, e.g. input vertices "
                f"{origin[pinched[:N_EXAMPLES]].tolist()}: pass split_pinched=True to split them",
            )
        note("split_pinched_vertices", pinched.size, added_vertices=int(n_split))
        origin = np.concatenate([origin, origin[split_origin[len(V1):]]])
        V1, F1 = V2, F2
        changed = True

    # orientation
    if orient and (changed or not before["consistently_oriented"]):
        try:
            F1, flipped = orient_faces(F1)
        except MeshTopologyError as err:  # name input vertices
            raise MeshTopologyError(err.problem, err.count, origin[np.asarray(err.where)].tolist(),
                                    str(err).replace("e.g. faces", "e.g. working faces")) from None
        note("orient_consistently", flipped.sum())
        changed |= bool(flipped.any())

    # holes
    if not changed and before["closed"]:
        loops = []
    else:
        try:
            loops = boundary_loops(F1, len(V1))
        except MeshTopologyError:  # only reachable with orient=False on inconsistent faces
            raise MeshTopologyError(
                "open", int(before["boundary_loops"]), [],
                "the mesh is open and its faces are not consistently oriented: holes can be filled "
                "only with orient=True",
            ) from None
    large = [lp for lp in loops if len(lp) > fill_holes_max]
    if large:
        lengths = sorted((len(lp) for lp in large), reverse=True)
        where = [int(origin[lp[0]]) for lp in sorted(large, key=len, reverse=True)[:N_EXAMPLES]]
        raise MeshTopologyError(
            "open", len(large), where,
            f"mesh is open: {len(large)} boundary loop(s) longer than fill_holes_max={fill_holes_max} "
            f"edges (lengths {lengths[:10]}; a loop passes through input vertices {where}): a spherical "
            f"map needs a closed surface; pass fill_holes_max >= {lengths[0]} to close it with a flat patch, "
            "or close the opening in a mesh editor",
        )
    filled = np.zeros(len(F1), dtype=bool)
    if loops:
        n_before = len(V1)
        V1, F1, filled, _ = fill_holes(V1, F1, fill_holes_max)
        note("fill_holes", len(loops), faces=int(filled.sum()), added_vertices=int(len(V1) - n_before),
             lengths=sorted((len(lp) for lp in loops), reverse=True)[:20])  # longest 20
        origin = np.concatenate([origin, np.full(len(V1) - n_before, -1, dtype=np.int64)])
        changed = True
    if orient and signed_volume(V1, F1) < 0:  # closed and one piece by now
        F1 = F1[:, [0, 2, 1]]
        note("orient_outward", len(F1))

    # flipping every face changes no entry of the report
    if changed or renumbered:
        report_after = topology_report(V1, F1, tolerance=merge_tolerance)
    else:
        report_after = copy.deepcopy(report_before)
    if not (report_after["closed"] and report_after["manifold"] and report_after["components"] == 1):
        raise MeshTopologyError(
            "repair_failed", 1, [],
            "preparation did not reach a closed, manifold, one-piece mesh (closed="
            f"{report_after['closed']}, manifold={report_after['manifold']}, components="
            f"{report_after['components']}); please report this mesh",
        )
    kept = input_index >= 0
    remember_report(len(V1), F1, report_after)
    return Preparation(
        V=V1,
        F=F1,
        input_index=input_index,
        origin=origin,
        filled=filled,
        added_vertices=int(len(V1) - (np.unique(input_index[kept]).size if kept.any() else 0)),
        report_before=report_before,
        report_after=report_after,
        repairs=repairs,
    )

