"""Mesh preparation: topology report, repairs, and the map back to the input's vertices.

Later stages map the mesh bijectively onto the unit sphere, which needs a closed, manifold, consistently
oriented, genus-0, one-piece mesh. :func:`prepare_mesh` repairs what can be repaired without changing
the surface (duplicate vertices, unreferenced vertices, degenerate and duplicate faces, orientation,
pinched vertices, small holes) and raises :class:`MeshTopologyError` for the rest. The watermarked
output keeps the INPUT's vertex order and count: :func:`lift_to_input` carries per-vertex values
computed on the prepared mesh back through ``input_index``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from meshmark.plugins.geometry import signed_volume
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare.carry import prepare_as_is  # noqa: E402  (after repair: it imports it)
from meshmark.plugins.prepare.cleanup import (
    boundary_loops,
    drop_degenerate_faces,
    drop_duplicate_faces,
    drop_unreferenced_vertices,
    keep_largest_component,
    merge_duplicate_vertices,
    orient_faces,
    orient_outward,
    split_pinched_vertices,
)
from meshmark.plugins.prepare.holes import fill_holes
from meshmark.plugins.prepare.repair import Preparation, prepare_mesh
from meshmark.plugins.prepare.topology import MeshTopologyError, check_sphere_topology, topology_report

__all__ = [
    "Prepared",
    "Preparation",
    "MeshTopologyError",
    "topology_report",
    "check_sphere_topology",
    "prepare_mesh",
    "prepare_as_is",
    "lift_to_input",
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


@dataclasses.dataclass
class Prepared:
    """What stage ``mesh.prepare`` hands on.

    Attributes
    ----------
    input : Mesh
        The mesh as it came (not modified).
    mesh : Mesh
        The prepared mesh (same name; ``meta["repairs"]`` lists the repairs).
    input_index : (n_input,) int64
        Prepared vertex of every input vertex, ``-1`` when dropped.
    filled : (m_prepared,) bool
        Faces added by hole filling.
    report : dict
        Topology report of the input.
    report_after : dict
        Topology report of the prepared mesh.
    repairs : list of dict
        The repairs done, in order.
    domain : {"sphere", "spectral"}
        The carrier domain this preparation is for: ``"sphere"`` (one closed genus-0 manifold
        part, spherical parameterization) or ``"spectral"`` (any topology, carried as it is).
    refusal : str
        Why the spherical preparation did not fit (empty on the spherical domain).
    """

    input: Mesh
    mesh: Mesh
    input_index: np.ndarray
    filled: np.ndarray
    report: dict
    report_after: dict
    repairs: list
    domain: str = "sphere"
    refusal: str = ""


def lift_to_input(prepared_values, input_index, fill: float = 0.0) -> np.ndarray:
    """Carry per-vertex values of the prepared mesh back to the input's vertices.

    Merged duplicates all receive their group's value; dropped (unreferenced) input vertices receive
    ``fill``. Values of vertices added by splitting or hole filling are not carried back.

    Parameters
    ----------
    prepared_values : (n_prepared, k) or (n_prepared,) array
        E.g. displacements.
    input_index : (n_input,) int64
        From :class:`Prepared` / :class:`Preparation`.
    fill : float
        Value for dropped input vertices.

    Returns
    -------
    (n_input, k) or (n_input,) array
        Same dtype as ``prepared_values`` (float when ``fill`` needs it).

    Raises
    ------
    ValueError
        When ``input_index`` is not 1-D integer or points outside ``prepared_values``.
    """
    values = np.asarray(prepared_values)
    index = np.asarray(input_index)
    if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer):
        raise ValueError(f"input_index must be (n_input,) int, got {index.shape} {index.dtype}")
    if values.ndim not in (1, 2):
        raise ValueError(f"prepared_values must be (n_prepared,) or (n_prepared, k), got {values.shape}")
    if index.size and (index.max() >= len(values) or index.min() < -1):
        raise ValueError(
            f"input_index refers to prepared vertices {int(index.min())}..{int(index.max())} but "
            f"prepared_values has {len(values)} rows (and -1 is the only allowed negative)"
        )
    dtype = np.result_type(values.dtype, np.asarray(fill).dtype)
    out = np.full((len(index),) + values.shape[1:], fill, dtype=dtype)
    kept = index >= 0
    out[kept] = values[index[kept]]
    return out
