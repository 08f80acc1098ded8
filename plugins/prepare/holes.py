"""Hole filling: each boundary loop closed by a well-shaped patch (new vertices appended)."""

from __future__ import annotations

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays
from meshmark.plugins.prepare.cleanup import boundary_loops
from meshmark.plugins.prepare.topology import edge_table
from meshmark.plugins.prepare.triangulate2d import (
    _cross2,
    _ear_clip,
    _flip_and_split,
    _harmonic_heights,
    _is_simple_polygon,
    _kernel_center,
    _plane_frame,
    _refined_patch,
)

__all__ = ["fill_holes"]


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
