"""Spherical parameterization of genus-0 meshes (and a non-bijective fallback for the rest).

Public functions (plain numpy, never importing ``flow``):

* :func:`conformal_sphere` - CMCF on a ~600-vertex copy + Möbius centring, then area correction
  (reweighted spherical Tutte) level by level while prolonging to the full mesh, with untangling
  (stage ``parameterize.sphere:cmcf``);
* :func:`progressive_sphere` - the same coarse-to-fine machinery with a spherical-Tutte base
  embedding (stage ``parameterize.sphere:progressive``);
* :func:`radial_sphere` - fallback for any topology, not bijective (``parameterize.sphere:radial``);
* :func:`moebius_center`, :func:`align_rotation` - canonical normalization;
* :func:`reweighted_tutte`, :func:`equalize_area` - area correction;
* :func:`parameterization_diagnostics`, :func:`check_sphere_topology`, :class:`TopologyError`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from meshmark.plugins.mesh import Mesh

from .area import equalize_area, reweighted_tutte
from .conformal import conformal_sphere
from .diagnostics import (
    TopologyError,
    check_sphere_topology,
    count_flipped,
    density_statistics,
    mesh_topology,
    parameterization_diagnostics,
)
from .moebius import align_rotation, moebius_center
from .progressive import progressive_sphere
from .radial import radial_sphere

__all__ = [
    "SphericalMesh",
    "conformal_sphere",
    "progressive_sphere",
    "radial_sphere",
    "moebius_center",
    "align_rotation",
    "equalize_area",
    "reweighted_tutte",
    "parameterization_diagnostics",
    "density_statistics",
    "check_sphere_topology",
    "mesh_topology",
    "count_flipped",
    "TopologyError",
]


@dataclasses.dataclass
class SphericalMesh:
    """A mesh with one point of the unit sphere per vertex.

    Attributes
    ----------
    mesh : Mesh
        The input mesh (not modified).
    S : (n, 3) float64
        Unit vectors, one per vertex of ``mesh``.
    method : str
        ``"cmcf"``, ``"progressive"`` or ``"radial"``.
    diagnostics : dict
        :func:`parameterization_diagnostics` plus ``seconds`` and ``max_density_ratio``.
    bijective : bool
        True when the map is a bijection (no flipped triangle on a sphere-topology mesh).
    """

    mesh: Mesh
    S: np.ndarray
    method: str
    diagnostics: dict
    bijective: bool
