"""Edge-collapse decimation under the paper's "max face ratio", with topology checks.

The paper (section 2.3, Table 2.1) simplifies the mesh by edge collapse until a *max face ratio* of the
faces remain (0.1-0.3), keeping "invariant vertices" fixed. This module does that with
``fast_simplification`` (quadric edge collapse) and checks the result.

What the invariant-vertex rule becomes here (and what it does not do)
--------------------------------------------------------------------
* **Open-boundary vertices are locked.** ``fast_simplification`` >= 0.2 has ``preserve_border=True``, which
  refuses every collapse of an edge that touches a border vertex; a border vertex is therefore never moved
  or removed. We do not trust this blindly: after decimation every input border vertex is looked up (exact
  coordinates) in the output and the count of moved or missing ones is reported as
  ``boundary_vertices_moved`` (0 in every case measured). When an older library without the option is
  installed the collapse is run without it and the post-check reports what moved.
* **The paper's convex-hull "boundary vertices"** (its rule 1 computes a convex hull) cannot be locked:
  the library has no per-vertex lock. We report how many hull vertices survive unmoved
  (``hull_vertices_kept`` of ``hull_vertices``) so the loss is visible, and do not claim more.
* **Rule 3 (edges that do not form a simple triangle)**: the quadric collapser refuses collapses that flip
  or fold faces; on top of that the output is checked (below) and repaired or re-run.

Topology guarantee
------------------
When the input is a closed manifold (every edge in exactly two faces, consistently oriented, every vertex a
single fan) the output must be one too, with the same Euler characteristic. Quadric collapse sometimes leaves
back-to-back duplicate faces; those pairs are removed (with the vertices they orphan), the mesh re-checked,
and when it is still broken the collapse is re-run with other aggressiveness values (7, 5, 3, 9). If none
works :class:`DecimationError` is raised rather than handing on a broken mesh.

Table 2.1 quantities (``report``): ``edges_before`` (the paper's "edges collected"), ``edges_collapsed``
(length of the collapse history), ``edges_removed`` (edges before minus final edges; three per collapse on
a closed surface), ``final_edges``, ``time_s``. The paper's meshes are the shared ones: its "edges collected"
are exactly ours for horse (145,449), bunny (104,288, the Stanford scan) and cow (8,706, ``bad/cow.obj``);
at its face ratios we collapse 33,936 / 27,781 / 2,032 edges (paper: 33,939 / 27,811 / 2,032) and end with
43,623 / 20,945 / 2,609 edges (paper: 43,632 / 20,855 / 2,610), in 0.1-0.5 s instead of 1-15 s.
"""

from __future__ import annotations

import time

import numpy as np
from meshmark.plugins.geometry import unique_edges
from meshmark.plugins.prepare.topology import topology_report

__all__ = [
    "DecimationError",
    "decimate_mesh",
    "closed_manifold",
    "boundary_vertices",
]

_AGGRESSIVENESS = (7.0, 5.0, 3.0, 9.0)


class DecimationError(ValueError):
    """The decimator could not reach a valid result (bad parameters or broken topology)."""


def boundary_vertices(F: np.ndarray) -> np.ndarray:
    """Indices of vertices on an open boundary (on an edge used by exactly one face), ``(k,) int64``."""
    if len(F) == 0:
        return np.zeros(0, np.int64)
    edges, counts = unique_edges(F, return_counts=True)
    return np.unique(edges[counts == 1])


def closed_manifold(report: dict) -> bool:
    """Whether a :func:`~meshmark.plugins.prepare.topology.topology_report` describes a closed,
    consistently oriented 2-manifold without duplicate or degenerate faces (what decimation keeps).

    Parameters
    ----------
    report : dict
        ``topology_report(V, F)``.

    Returns
    -------
    bool
    """
    return bool(report["faces"] > 0 and report["closed"] and report["manifold"]
                and report["consistently_oriented"] and report["duplicate_faces"] == 0
                and report["degenerate_faces"] == 0)


def _drop_back_to_back(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove every face whose vertex set occurs more than once, and the vertices left unreferenced."""
    srt = np.sort(F, axis=1)
    _, inverse, counts = np.unique(srt, axis=0, return_inverse=True, return_counts=True)
    keep = counts[inverse.ravel()] == 1
    dropped = int((~keep).sum())
    F = F[keep]
    return (*_compact(V, F), dropped)


def _compact(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.zeros(V.shape[0], bool)
    used[F.ravel()] = True
    remap = np.cumsum(used) - 1
    return V[used], remap[F].astype(np.int64)


def _rows_present(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """For each row of ``A`` whether it occurs exactly (bitwise) among the rows of ``B``."""
    if A.shape[0] == 0:
        return np.zeros(0, bool)
    a = np.ascontiguousarray(A, dtype=np.float64).view(np.dtype((np.void, 24))).ravel()
    b = np.ascontiguousarray(B, dtype=np.float64).view(np.dtype((np.void, 24))).ravel()
    return np.isin(a, b)


def _hull_vertices(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull, QhullError

    used = np.unique(F)
    if used.size < 4:
        return used
    try:
        hull = ConvexHull(V[used])
    except (QhullError, ValueError):
        return np.zeros(0, np.int64)
    return used[hull.vertices]


def decimate_mesh(
    V: np.ndarray,
    F: np.ndarray,
    *,
    face_ratio: float | None = 0.3,
    target_faces: int | None = None,
    aggressiveness: float | None = None,
    preserve_boundary: bool = True,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Simplify by quadric edge collapse to ``face_ratio`` of the faces (or to ``target_faces``).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    face_ratio : float, optional
        The paper's max face ratio: fraction of the faces kept, in (0, 1]. Ignored when ``target_faces``
        is given.
    target_faces : int, optional
        Number of faces to reach instead (>= 4, <= m).
    aggressiveness : float, optional
        ``fast_simplification``'s ``agg``; default tries 7, then 5, 3, 9 until the topology checks pass.
    preserve_boundary : bool
        Lock open-boundary vertices (the paper's invariant vertices; see the module docstring).

    Returns
    -------
    V2 : (n2, 3) float64
    F2 : (m2, 3) int64
    report : dict
        Table 2.1 quantities and the topology checks (see the module docstring).

    Raises
    ------
    DecimationError
        Bad target, or a closed-manifold input that no retry could keep closed-manifold.
    """
    import fast_simplification

    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    m = F.shape[0]
    if m < 4:
        raise DecimationError(f"decimation needs at least 4 faces, got {m}")
    if target_faces is None:
        if face_ratio is None or not (0.0 < float(face_ratio) <= 1.0):
            raise DecimationError(f"face_ratio must be in (0, 1], got {face_ratio!r}")
        target = int(round(float(face_ratio) * m))
    else:
        target = int(target_faces)
        if not (4 <= target <= m):
            raise DecimationError(f"target_faces must be in 4..{m} (the input's face count), got {target_faces}")
    target = max(target, 4)

    t0 = time.perf_counter()
    before = topology_report(V, F)
    border = boundary_vertices(F)
    hull = _hull_vertices(V, F)
    tries = (aggressiveness,) if aggressiveness is not None else _AGGRESSIVENESS
    attempts = []
    result = None
    for agg in tries:
        if target >= m:
            V2, F2 = _compact(V, F)
            collapses = np.zeros((0, 2), np.int64)
        else:
            kwargs = {"target_count": target, "agg": float(agg), "return_collapses": True}
            if preserve_boundary:
                kwargs["preserve_border"] = True
            try:
                V2, F2, collapses = fast_simplification.simplify(V, F, **kwargs)
            except TypeError:  # library without preserve_border: the post-check reports what moved
                kwargs.pop("preserve_border", None)
                V2, F2, collapses = fast_simplification.simplify(V, F, **kwargs)
            V2 = np.ascontiguousarray(V2, dtype=np.float64)
            F2 = np.ascontiguousarray(F2, dtype=np.int64)
            V2, F2 = _compact(V2, F2)
        dropped = 0
        after = topology_report(V2, F2)
        if after["duplicate_faces"]:
            V2, F2, dropped = _drop_back_to_back(V2, F2)
            after = topology_report(V2, F2)
        ok = (not closed_manifold(before)) or (
            closed_manifold(after) and after["euler_characteristic"] == before["euler_characteristic"]
        )
        attempts.append({"aggressiveness": agg, "ok": ok, "dropped_back_to_back_faces": dropped})
        result = (V2, F2, collapses, after, dropped, agg)
        if ok:
            break
    else:
        raise DecimationError(
            f"decimation to {target} faces broke the closed manifold for every aggressiveness tried "
            f"{[a['aggressiveness'] for a in attempts]}: the last result has {after['boundary_loops']} boundary "
            f"loops, {after['non_manifold_edges']} non-manifold edges, {after['non_manifold_vertices']} non-manifold "
            f"vertices, {after['duplicate_faces']} duplicate and {after['degenerate_faces']} degenerate faces and Euler "
            f"characteristic {after['euler_characteristic']} (input: {before['euler_characteristic']}); "
            "decimate less (a larger face_ratio) or pass another aggressiveness"
        )
    V2, F2, collapses, after, dropped, agg = result
    elapsed = time.perf_counter() - t0

    moved = int((~_rows_present(V[border], V2)).sum()) if border.size else 0
    hull_kept = int(_rows_present(V[hull], V2).sum()) if hull.size else 0
    report = {
        "face_ratio": float(face_ratio) if target_faces is None else float(target) / m,
        "target_faces": target,
        "faces_before": m,
        "faces_after": int(F2.shape[0]),
        "vertices_before": int(V.shape[0]),
        "vertices_after": int(V2.shape[0]),
        "edges_before": before["edges"],
        "edges_collapsed": int(collapses.shape[0]),
        "edges_removed": int(before["edges"] - after["edges"]),
        "final_edges": after["edges"],
        "time_s": elapsed,
        "aggressiveness": float(agg),
        "attempts": attempts,
        "dropped_back_to_back_faces": dropped,
        "input_closed_manifold": closed_manifold(before),
        "closed_manifold": closed_manifold(after),
        "euler_before": before["euler_characteristic"],
        "euler_after": after["euler_characteristic"],
        "boundary_vertices": int(border.size),
        "boundary_vertices_moved": moved,
        "hull_vertices": int(hull.size),
        "hull_vertices_kept": hull_kept,
    }
    return V2, F2, report
