"""Second bijective method: a progressive (coarse-to-fine) spherical embedding.

In the spirit of the paper's progressive-mesh scheme (Praun & Hoppe 2003 as used in section 3.1.2):
the mesh is simplified level by level (each level about ``ratio`` times smaller, batches of edge
collapses instead of single ones) down to a small base mesh; the base mesh is placed on the sphere
by centric projection followed by spherical Tutte relaxation (uniform averaging and re-projection
with Möbius centring, then local untangling; when that stalls folded, by curvature flow of the
small base mesh) and area-corrected; each finer level is then "split back": its vertices are
placed by their local parameterization over the coarser level (closest point, barycentric
coordinates in the coarse face, mapped by the coarse spherical triangle), the few hundred
triangles that fold are repaired with mean value weights (:func:`~.multiresolution.spherical_untangle`
``mean_value=True``, which keeps the local density of the map), and the area correction goes on:

* up to ``coarse_max_vertices`` (3000) vertices with the reweighted Tutte weights carried over from
  the coarser level, 30 rounds (the global transport, cheap there);
* on the larger levels 6 rounds starting from the mean value weights of the prolonged map, which
  is then an equilibrium, so the rounds only correct the density it inherits.

Why (horse, 48k vertices, as ``mesh.prepare`` orients it): the carried weights do not match a finer
discretization, so a few local sweeps on the fine levels folded 500-900 triangles, and the
uniform / reweighted Tutte untangling (whose relaxed regions grew to 7000 vertices) spread the
thin, anisotropic legs into slivers: 0.7 % low-density area on the 16k level became 1.7 %, 1.9 %
on the prolonged full mesh became 10.5 %. Which folds appear depends on the decimation, hence on
the face order: 3.7-10.9 % over corner rotations and face permutations of the same surface. Now
0.01-0.02 % for all of them (see tests/test_parameterize_models.py).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from meshmark.plugins.geometry import triangle_areas, uniform_adjacency

from .area import equalize_area, reweighted_tutte
from .curvature_flow import cmcf_flow
from .diagnostics import count_flipped, orientation_signs
from .moebius import moebius_center
from .multiresolution import (
    barycentric_sphere,
    closest_point_barycentric,
    decimate_for_hierarchy,
    half_edge_slots,
    mean_value_weights,
    normalize_surface,
    outward_faces,
    spherical_untangle,
)

__all__ = ["progressive_sphere", "spherical_tutte"]


def spherical_tutte(V: np.ndarray, F: np.ndarray, *, iterations: int = 300) -> np.ndarray:
    """Spherical Tutte embedding: centric projection, then uniform averaging + projection +
    Möbius centring (uniform weights), then local untangling.

    Parameters
    ----------
    V : (n, 3) float64
        Centred surface (outward oriented).
    F : (m, 3) int64
    iterations : int

    Returns
    -------
    (n, 3) float64
    """
    S = V / np.maximum(np.linalg.norm(V, axis=1, keepdims=True), 1e-300)
    A = uniform_adjacency(F, len(V))
    deg = np.asarray(A.sum(axis=1)).ravel()
    for k in range(iterations):
        S = 0.5 * S + 0.5 * (A @ S) / deg[:, None]
        S /= np.linalg.norm(S, axis=1, keepdims=True)
        if k % 20 == 19:
            S = moebius_center(S, F, tol=1e-6, max_iterations=5)
    if (orientation_signs(S, F) > 0).sum() < len(F) / 2:
        S = S * np.array([1.0, 1.0, -1.0])  # mirror to agree with the input orientation
    return spherical_untangle(S, F)


def _correct(S, F, V, area_method, outer, inner, area_iterations, area_max_vertices, q=None,
             adjacency=None, start_from_map=False, slots=None):
    """Area correction of one level followed by untangling; returns ``(S, q)`` with ``q`` the
    per-vertex log weights of the reweighted Tutte map (None for the other methods).

    ``adjacency``: :func:`~meshmark.plugins.geometry.uniform_adjacency` of ``F`` (built once per level);
    ``slots``: its :func:`~.multiresolution.half_edge_slots` (or None). ``start_from_map``: start the
    reweighting from the mean value weights of ``S`` instead of the carried weights ``q``. The
    folds are repaired with the mean value weights of the corrected map, which keep its density
    (relaxing with the weights ``q`` spreads the compressed regions again)."""
    if slots is not None:
        adjacency = slots.adjacency
    if adjacency is None:
        adjacency = uniform_adjacency(F, len(S))
    if area_method == "tutte" and outer > 0:
        if start_from_map:
            edges, initial = None, mean_value_weights(S, F, slots)
        else:
            # the unique edges (i < j, lexicographic) from the upper triangle of the adjacency
            upper = sp.triu(adjacency, k=1).tocoo()
            edges = np.stack([upper.row, upper.col], axis=1).astype(np.int64)
            edges = edges[np.lexsort((edges[:, 1], edges[:, 0]))]
            initial = None
        with np.errstate(invalid="ignore", divide="ignore"):
            S_new, q_new = reweighted_tutte(S, F, V, outer=outer, inner=inner, vertex_log_weights=q,
                                            return_weights=True, edges=edges, initial_weights=initial)
        if np.isfinite(S_new).all():  # degenerate tiny meshes (a tetrahedron) keep their map
            S, q = S_new, q_new
    elif area_method == "flow" and area_iterations and len(S) <= area_max_vertices:
        S, q = equalize_area(S, F, V, iterations=area_iterations), None
    return spherical_untangle(S, F, mean_value=True, adjacency=adjacency, slots=slots), q


def progressive_sphere(
    V: np.ndarray,
    F: np.ndarray,
    *,
    base_vertices: int = 600,
    ratio: float = 3.0,
    area_iterations: int = 20,
    area_max_vertices: int = 5000,
    base_method: str = "tutte",
    area_method: str = "tutte",
    base_outer: int = 20,
    base_inner: int = 30,
    level_outer: int = 30,
    level_inner: int = 5,
    coarse_max_vertices: int = 3000,
    fine_outer: int = 6,
    fine_inner: int = 5,
    cmcf_steps: int = 10,
    cmcf_time_step: float = 2.0,
) -> np.ndarray:
    """Bijective spherical map by progressive coarse-to-fine embedding.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Closed, manifold, genus 0 (not checked here).
    base_vertices : int
        Size of the base mesh embedded directly.
    ratio : float
        Size ratio between consecutive levels.
    area_iterations : int
        Moser-flow iterations per level (``area_method="flow"``, levels up to
        ``area_max_vertices`` vertices).
    area_max_vertices : int
    area_method : {"tutte", "flow", "none"}
        Area correction: iteratively reweighted spherical Tutte (:func:`.area.reweighted_tutte`,
        default), the Moser / linearized Monge-Ampere flow (:func:`.area.equalize_area`) or none.
    base_outer, base_inner : int
        Reweighting rounds and Jacobi sweeps per round on the base mesh.
    level_outer, level_inner : int
        The same on each finer level up to ``coarse_max_vertices`` vertices, starting from the
        weights of the coarser level (the global transport: cheap, so many rounds).
    coarse_max_vertices : int
        Size of the largest level that carries the reweighting weights over from the coarser one.
    fine_outer, fine_inner : int
        Rounds and sweeps on the larger levels, starting from the
        :func:`~.multiresolution.mean_value_weights` of the prolonged map, which is then an equilibrium:
        the rounds only correct the density it inherits (the carried weights do not match a finer
        discretization; there a few local sweeps fold hundreds of triangles and untangling them
        lost 5-10 % of the horse's surface to low density). ``fine_outer=0``: prolong and repair
        only.
    cmcf_steps, cmcf_time_step : int, float
        Curvature flow of the base mesh (``base_method="cmcf"`` or the Tutte fallback).
    base_method : {"tutte", "cmcf"}
        How the base mesh is embedded ("tutte": spherical Tutte relaxation, curvature flow only if
        that stalls folded; "cmcf": conformalized mean curvature flow + Möbius centring).

    Returns
    -------
    (n, 3) float64
        Unit vectors, no folded triangle.
    """
    V = np.asarray(V, dtype=float)
    F = outward_faces(V, np.asarray(F, dtype=np.int64))
    if base_method not in ("tutte", "cmcf"):
        raise ValueError(f"base_method must be 'tutte' or 'cmcf', got {base_method!r}")
    if area_method not in ("tutte", "flow", "none"):
        raise ValueError(f"area_method must be 'tutte', 'flow' or 'none', got {area_method!r}")
    Vn = normalize_surface(V, F)
    levels = [(Vn, F)]
    while len(levels[-1][0]) > ratio * base_vertices:
        Vl, Fl = levels[-1]
        Vc, Fc = decimate_for_hierarchy(Vl, Fl, int(len(Vl) / ratio))
        if len(Vc) >= len(Vl):
            break
        levels.append((Vc, outward_faces(Vc, Fc)))
    if len(levels[-1][0]) > 1.5 * base_vertices:
        Vc, Fc = decimate_for_hierarchy(*levels[-1], base_vertices)
        if len(Vc) < len(levels[-1][0]):
            levels.append((Vc, outward_faces(Vc, Fc)))
    Vb, Fb = levels[-1]
    S = spherical_tutte(Vb, Fb) if base_method == "tutte" else None
    if S is None or count_flipped(S, Fb):
        # Tutte relaxation on the sphere can stall in a folded state: embed the (small) base mesh
        # by curvature flow instead, which does not fold in practice.
        X = cmcf_flow(Vb, Fb, steps=cmcf_steps, time_step=cmcf_time_step)
        S_flow = X / np.linalg.norm(X, axis=1, keepdims=True)
        if np.isfinite(S_flow).all():
            S = spherical_untangle(S_flow, Fb)
        if S is None or not np.isfinite(S).all():
            S = spherical_tutte(Vb, Fb)  # tiny meshes (tetrahedron) where the flow degenerates
    S = moebius_center(S, Fb, weights=triangle_areas(Vb, Fb), tol=1e-10)
    S = spherical_untangle(S, Fb)
    S, q = _correct(S, Fb, Vb, area_method, base_outer, base_inner, area_iterations, area_max_vertices)
    for (Vf, Ff), (Vc, Fc) in zip(levels[-2::-1], levels[:0:-1]):
        carried = len(Vf) <= coarse_max_vertices and q is not None
        T, B = closest_point_barycentric(Vf, Vc, Fc)  # = prolong_to_fine, sharing the query with q
        S = barycentric_sphere(T, B, S)
        q = (B * q[T]).sum(axis=1) if carried else None
        slots = half_edge_slots(Ff, len(Vf))  # adjacency + where mean value weights go
        Af = uniform_adjacency(Ff, len(Vf)) if slots is None else slots.adjacency
        S = spherical_untangle(S, Ff, mean_value=True, slots=slots, adjacency=Af)
        fine = area_method == "tutte" and not carried
        S, q = _correct(S, Ff, Vf, area_method, fine_outer if fine else level_outer,
                        fine_inner if fine else level_inner, area_iterations, area_max_vertices, q,
                        adjacency=Af, start_from_map=fine, slots=slots)
    return S
