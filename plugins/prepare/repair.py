"""Preparation for the spherical domain: a real-world triangle mesh made closed, manifold,
consistently oriented and one piece.

:func:`prepare_mesh` chains the single repairs of :mod:`plugins.prepare.cleanup` and the hole
filling of :mod:`plugins.prepare.holes`, and keeps a map from the INPUT's vertices to the prepared
ones, so results computed on the prepared mesh can be carried back
(:func:`plugins.prepare.lift_to_input`). The names of those modules are re-exported here.

Vertex order: kept input vertices stay in input order (the first occurrence of a merged group stands
for the group); vertices created by :func:`split_pinched_vertices` and :func:`fill_holes` come last.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
from meshmark.plugins.geometry import signed_volume
from meshmark.plugins.mesh import as_mesh_arrays
from meshmark.plugins.prepare.cleanup import (
    boundary_loops,
    drop_degenerate_faces,
    drop_duplicate_faces,
    drop_unreferenced_vertices,
    merge_duplicate_vertices,
    orient_faces,
    raise_non_manifold_edges,
    split_pinched_vertices,
)
from meshmark.plugins.prepare.holes import fill_holes
from meshmark.plugins.prepare.topology import (
    N_EXAMPLES,
    MeshTopologyError,
    edge_table,
    face_components,
    topology_report,
)

__all__ = ["Preparation", "prepare_mesh"]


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
    if len(V) < 4 or len(F) == 0:
        raise MeshTopologyError(
            "too_small", len(F), [],
            f"mesh has {len(V)} vertices and {len(F)} faces: a closed surface needs at least 4 vertices "
            "and 4 faces; check that the file holds triangles ('f' lines)",
        )
    w = _Work(V, F, topology_report(V, F, tolerance=merge_tolerance))
    _merge_and_drop_faces(w, merge_tolerance)
    _components(w, keep_largest_component)
    renumbered = _drop_unreferenced(w)
    _split_pinched(w, split_pinched)
    if orient and (w.changed or not w.before["consistently_oriented"]):
        _orient(w)
    filled = _fill(w, fill_holes_max, orient)
    # flipping every face changes no entry of the report
    if w.changed or renumbered:
        report_after = topology_report(w.V, w.F, tolerance=merge_tolerance)
    else:
        report_after = copy.deepcopy(w.before)
    if not (report_after["closed"] and report_after["manifold"] and report_after["components"] == 1):
        raise MeshTopologyError(
            "repair_failed", 1, [],
            "preparation did not reach a closed, manifold, one-piece mesh (closed="
            f"{report_after['closed']}, manifold={report_after['manifold']}, components="
            f"{report_after['components']}); please report this mesh",
        )
    kept = w.input_index >= 0
    return Preparation(
        V=w.V,
        F=w.F,
        input_index=w.input_index,
        origin=w.origin,
        filled=filled,
        added_vertices=int(len(w.V) - (np.unique(w.input_index[kept]).size if kept.any() else 0)),
        report_before=w.before,
        report_after=report_after,
        repairs=w.repairs,
    )


class _Work:
    """The mesh between the steps of :func:`prepare_mesh`, with its map to the input and the repairs.

    ``changed``: whether a step changed the topology yet (until then, steps whose problem the input's
    report rules out are skipped)."""

    def __init__(self, V: np.ndarray, F: np.ndarray, before: dict):
        self.V, self.F, self.before = V, F, before
        self.n_input = len(V)
        self.input_index = np.arange(len(V), dtype=np.int64)
        self.origin = np.arange(len(V), dtype=np.int64)
        self.changed = False
        self.repairs: list[dict] = []

    def note(self, name: str, count: int, **extra) -> None:
        if count:
            self.repairs.append({"repair": name, "count": int(count), **extra})


def _merge_and_drop_faces(w: _Work, merge_tolerance: float) -> None:
    """Steps 1-2: merge duplicate vertices (order of first occurrences), drop degenerate and duplicate faces."""
    if w.before["duplicate_vertices"]:
        w.V, w.F, w.input_index = merge_duplicate_vertices(w.V, w.F, merge_tolerance)
        w.changed = len(w.V) < w.n_input
    w.origin = np.full(len(w.V), w.n_input, dtype=np.int64)
    np.minimum.at(w.origin, w.input_index, np.arange(w.n_input))
    w.note("merge_duplicate_vertices", w.n_input - len(w.V))
    if w.changed or w.before["degenerate_faces"]:
        w.F, keep = drop_degenerate_faces(w.V, w.F, merge_tolerance)
        w.note("drop_degenerate_faces", (~keep).sum())
        w.changed |= not keep.all()
    if w.changed or w.before["duplicate_faces"]:
        w.F, keep = drop_duplicate_faces(w.F)
        w.note("drop_duplicate_faces", (~keep).sum())
        w.changed |= not keep.all()
    if len(w.F) == 0:
        raise MeshTopologyError("too_small", 0, [], "no face is left after dropping degenerate faces")


def _components(w: _Work, keep_largest: bool) -> None:
    """Step 3: the largest component kept when asked; non-manifold edges and several components raise."""
    if not (w.changed or w.before["components"] > 1 or w.before["non_manifold_edges"]):
        return
    table = edge_table(w.F, len(w.V))
    n_comp, comp = face_components(w.F, table)
    sizes = np.bincount(comp)
    if n_comp > 1 and keep_largest:
        keep = comp == int(np.argmax(sizes))
        w.F = w.F[keep]
        w.note("drop_small_components", n_comp - 1, faces=int((~keep).sum()))
        w.changed = True
        table = edge_table(w.F, len(w.V))
        n_comp, sizes = 1, np.array([len(w.F)])
    many = (f"; the mesh also has {n_comp} components (face counts "
            f"{sorted(sizes.tolist(), reverse=True)[:10]})" if n_comp > 1 else "")
    raise_non_manifold_edges(table, w.origin, many)
    if n_comp > 1:
        order = np.argsort(-sizes, kind="stable")
        where = [w.V[w.F[np.argmax(comp == c), 0]].tolist() for c in order[:N_EXAMPLES]]
        raise MeshTopologyError(
            "components", n_comp, where,
            f"mesh has {n_comp} components (face counts {sizes[order][:10].tolist()}"
            f"{', ...' if n_comp > 10 else ''}; a point of each: {np.round(where, 6).tolist()}): a spherical "
            "map needs one piece: mark it on the spectral domain, which takes every part (the default, "
            f"--set domain=auto), or keep the largest ({sizes.max()} faces) with the Python API's "
            "prepare_mesh(keep_largest_component=True)",
        )


def _drop_unreferenced(w: _Work) -> bool:
    """Step 4: drop unreferenced vertices (input ones and those of dropped faces); True if any went."""
    w.V, w.F, index = drop_unreferenced_vertices(w.V, w.F)
    w.note("drop_unreferenced_vertices", (index < 0).sum())
    w.input_index = _compose(w.input_index, index)
    w.origin = w.origin[index >= 0]
    if len(w.V) < 4:
        raise MeshTopologyError("too_small", len(w.V), [],
                                f"only {len(w.V)} vertices are left after repairs: nothing to watermark")
    return bool((index < 0).any())  # no change of topology, but of the arrays


def _split_pinched(w: _Work, split_pinched: bool) -> None:
    """Step 5: split pinched vertices (or raise when not ``split_pinched``)."""
    if not (w.changed or w.before["non_manifold_vertices"]):
        return
    V2, F2, split_origin = split_pinched_vertices(w.V, w.F)
    n_split = len(V2) - len(w.V)
    if not n_split:
        return
    pinched = np.unique(split_origin[len(w.V):])
    if not split_pinched:
        raise MeshTopologyError(
            "non_manifold_vertex", pinched.size, w.origin[pinched[:N_EXAMPLES]].tolist(),
            f"mesh has {pinched.size} non-manifold (pinched) vertices, e.g. input vertices "
            f"{w.origin[pinched[:N_EXAMPLES]].tolist()}: pass split_pinched=True to split them",
        )
    w.note("split_pinched_vertices", pinched.size, added_vertices=int(n_split))
    w.origin = np.concatenate([w.origin, w.origin[split_origin[len(w.V):]]])
    w.V, w.F = V2, F2
    w.changed = True


def _orient(w: _Work) -> None:
    """Step 6: consistent orientation, errors naming input vertices."""
    try:
        w.F, flipped = orient_faces(w.F)
    except MeshTopologyError as err:  # name input vertices
        raise MeshTopologyError(err.problem, err.count, w.origin[np.asarray(err.where)].tolist(),
                                str(err).replace("e.g. faces", "e.g. working faces")) from None
    w.note("orient_consistently", flipped.sum())
    w.changed |= bool(flipped.any())


def _fill(w: _Work, fill_holes_max: int, orient: bool) -> np.ndarray:
    """Steps 7-8: fill the holes (a longer loop raises ``"open"``), orient outward; the filled faces."""
    if not w.changed and w.before["closed"]:
        loops = []
    else:
        try:
            loops = boundary_loops(w.F, len(w.V))
        except MeshTopologyError:  # only reachable with orient=False on inconsistent faces
            raise MeshTopologyError(
                "open", int(w.before["boundary_loops"]), [],
                "the mesh is open and its faces are not consistently oriented: holes can be filled "
                "only with orient=True",
            ) from None
    large = [lp for lp in loops if len(lp) > fill_holes_max]
    if large:
        lengths = sorted((len(lp) for lp in large), reverse=True)
        where = [int(w.origin[lp[0]]) for lp in sorted(large, key=len, reverse=True)[:N_EXAMPLES]]
        raise MeshTopologyError(
            "open", len(large), where,
            f"mesh is open: {len(large)} boundary loop(s) longer than fill_holes_max={fill_holes_max} "
            f"edges (lengths {lengths[:10]}; a loop passes through input vertices {where}): a spherical "
            "map needs a closed surface: mark it on the spectral domain, which takes open surfaces as they "
            "are (the default, --set domain=auto), or close the opening in a mesh editor (the Python API's "
            f"prepare_mesh(fill_holes_max={lengths[0]}) closes it with a flat patch)",
        )
    filled = np.zeros(len(w.F), dtype=bool)
    if loops:
        n_before = len(w.V)
        w.V, w.F, filled, _ = fill_holes(w.V, w.F, fill_holes_max)
        w.note("fill_holes", len(loops), faces=int(filled.sum()), added_vertices=int(len(w.V) - n_before),
               lengths=sorted((len(lp) for lp in loops), reverse=True)[:20])  # longest 20
        w.origin = np.concatenate([w.origin, np.full(len(w.V) - n_before, -1, dtype=np.int64)])
        w.changed = True
    if orient and signed_volume(w.V, w.F) < 0:  # closed and one piece by now
        w.F = w.F[:, [0, 2, 1]]
        w.note("orient_outward", len(w.F))
    return filled
