"""Preparation for carrier domains that need no parameterization: clean up, carry the rest as is.

:func:`prepare_as_is` keeps several parts, handles, holes of any size and non-manifold edges and
vertices; it only merges coincident boundary vertices (split seams, so the two sides of a seam move
together), drops degenerate and duplicate faces and unreferenced vertices. Faces keep their
orientation (the spectral domain's normals do not need it). Every kept input vertex maps to one
prepared vertex (``input_index``), so the marked mesh is the input with moved positions.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays
from meshmark.plugins.prepare.cleanup import (
    drop_degenerate_faces,
    drop_duplicate_faces,
    drop_unreferenced_vertices,
    merge_duplicate_vertices,
)
from meshmark.plugins.prepare.repair import Preparation, _compose
from meshmark.plugins.prepare.topology import MeshTopologyError, topology_report

__all__ = ["prepare_as_is"]


def prepare_as_is(V, F, *, merge_tolerance: float = 1e-12, report_before: dict | None = None) -> Preparation:
    """Clean a triangle soup without changing its topology class (see the module docstring).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    merge_tolerance : float
        Relative to the bounding-box diagonal, for merging coincident boundary vertices.
    report_before : dict, optional
        :func:`topology_report` of the input when the caller has it.

    Returns
    -------
    Preparation
        ``filled`` all False, ``added_vertices`` 0.

    Raises
    ------
    MeshTopologyError
        ``"too_small"`` when no face is left.
    """
    V, F = as_mesh_arrays(V, F)
    n_input = len(V)
    if len(F) == 0:
        raise MeshTopologyError("too_small", 0, [], f"mesh has {n_input} vertices and no face: nothing to mark; "
                                "check that the file holds faces")
    before = report_before if report_before is not None else topology_report(V, F, tolerance=merge_tolerance)
    repairs: list[dict] = []

    def note(name: str, count: int) -> None:
        if count:
            repairs.append({"repair": name, "count": int(count)})

    V1, F1, input_index = V, F, np.arange(n_input, dtype=np.int64)
    if before["duplicate_vertices"]:
        V1, F1, input_index = merge_duplicate_vertices(V, F, merge_tolerance)
    note("merge_duplicate_vertices", n_input - len(V1))
    F1, keep = drop_degenerate_faces(V1, F1, merge_tolerance)
    note("drop_degenerate_faces", (~keep).sum())
    F1, keep = drop_duplicate_faces(F1)
    note("drop_duplicate_faces", (~keep).sum())
    if len(F1) == 0:
        raise MeshTopologyError("too_small", 0, [], "no face is left after dropping degenerate faces: nothing to mark")
    V1, F1, index = drop_unreferenced_vertices(V1, F1)
    note("drop_unreferenced_vertices", (index < 0).sum())
    input_index = _compose(input_index, index)
    origin = np.full(len(V1), n_input, dtype=np.int64)
    kept = input_index >= 0
    np.minimum.at(origin, input_index[kept], np.flatnonzero(kept))
    return Preparation(V=V1, F=F1, input_index=input_index, origin=origin, filled=np.zeros(len(F1), dtype=bool),
                       added_vertices=0, report_before=before,
                       report_after=topology_report(V1, F1, tolerance=merge_tolerance), repairs=repairs)
