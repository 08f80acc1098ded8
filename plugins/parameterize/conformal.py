"""Conformal spherical parameterization: conformalized mean curvature flow on a coarse copy, made
fast and area-corrected by the coarse-to-fine hierarchy of :mod:`.progressive`.

The flow itself is :mod:`.curvature_flow`. Speed: it runs on a decimated copy (about 600
vertices), where each factorization costs milliseconds; with ``area_correction`` (the default)
the conformal base map is then area-corrected and prolonged level by level (ratio 3) to the full
mesh, which is exactly :func:`~.progressive.progressive_sphere` with ``base_method="cmcf"``.
Without it the conformal map is prolonged once (:func:`~.multiresolution.prolong_to_fine`) and
untangled.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.geometry import triangle_areas

from .curvature_flow import cmcf_flow
from .moebius import moebius_center
from .multiresolution import (
    decimate_for_hierarchy,
    normalize_surface,
    outward_faces,
    prolong_to_fine,
    spherical_untangle,
)
from .progressive import progressive_sphere

__all__ = ["conformal_sphere"]


def conformal_sphere(
    V: np.ndarray,
    F: np.ndarray,
    *,
    steps: int = 10,
    time_step: float = 2.0,
    coarse_vertices: int = 600,
    area_correction: bool = True,
    ratio: float = 3.0,
) -> np.ndarray:
    """Spherical map of a genus-0 mesh: CMCF on a coarse copy, Möbius centring, then (default)
    area correction level by level on the way back to the full mesh.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Closed, manifold, genus 0 (not checked here; see
        :func:`~plugins.parameterize.diagnostics.check_sphere_topology`). Inward-oriented
        input is handled (the map then has the same inward orientation).
    steps : int
        CMCF implicit steps at most (on the coarse mesh).
    time_step : float
        CMCF step for area 4 pi.
    coarse_vertices : int
        Size of the coarse copy the flow runs on.
    area_correction : bool
        True: the conformal coarse map is area-corrected by iteratively reweighted spherical Tutte
        relaxation on every level of a hierarchy (ratio ``ratio``) while it is prolonged to the
        full mesh (:func:`~plugins.parameterize.progressive.progressive_sphere` with
        ``base_method="cmcf"``). False: the conformal map itself (one prolongation from the coarse
        copy, then untangling); it shrinks protrusions exponentially.
    ratio : float
        Size ratio of consecutive levels.

    Returns
    -------
    (n, 3) float64
        Unit vectors with no folded triangle (checked by the stages, which report the count).
    """
    V = np.asarray(V, dtype=float)
    F = outward_faces(V, np.asarray(F, dtype=np.int64))
    if area_correction:
        return progressive_sphere(V, F, base_vertices=coarse_vertices, ratio=ratio, base_method="cmcf",
                                  cmcf_steps=steps, cmcf_time_step=time_step)
    Vn = normalize_surface(V, F)
    if len(V) > 1.5 * coarse_vertices:
        Vc, Fc = decimate_for_hierarchy(Vn, F, coarse_vertices)
        Fc = outward_faces(Vc, Fc)
    else:
        Vc, Fc = Vn, F
    X = cmcf_flow(Vc, Fc, steps=steps, time_step=time_step)
    Sc = X / np.linalg.norm(X, axis=1, keepdims=True)
    Sc = moebius_center(Sc, Fc, weights=triangle_areas(Vc, Fc), tol=1e-10)
    Sc = spherical_untangle(Sc, Fc)
    if Vc is Vn:
        return Sc
    S = prolong_to_fine(Vn, Vc, Fc, Sc, F)
    return spherical_untangle(S, F)
