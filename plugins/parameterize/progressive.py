"""Second bijective method: a progressive (coarse-to-fine) spherical embedding.

In the spirit of the paper's progressive-mesh scheme (Praun & Hoppe 2003 as used in section 3.1.2):
the mesh is simplified level by level (each level about ``ratio`` times smaller, batches of edge
collapses instead of single ones) down to a small base mesh; the base mesh is placed on the sphere
by centric projection followed by spherical Tutte relaxation (uniform averaging and re-projection
with Möbius centring, then local untangling; when that stalls folded, by curvature flow of the
small base mesh); each finer level is then "split back": its vertices
are placed by their local parameterization over the coarser level (closest point, barycentric
coordinates in the coarse face, mapped by the coarse spherical triangle), folded triangles are
relaxed locally, and the density-equalizing flow runs on the levels small enough to be cheap.
On the full mesh the prolonged map with its few scattered folds repaired by scale-preserving
relaxation (``length_power=2`` of :func:`~.conformal.spherical_untangle`) is a second candidate;
the one with fewer folds, then less low-density area, is returned (horse: 9.2 % -> 3.7 %).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .area import equalize_area, reweighted_tutte
from .conformal import (
    _barycentric_sphere,
    _closest_point_barycentric,
    cmcf_flow,
    decimate_for_hierarchy,
    normalize_surface,
    outward_faces,
    spherical_untangle,
    surface_face_areas,
    uniform_adjacency,
)
from .diagnostics import LOW_DENSITY_THRESHOLD, count_flipped, face_densities, orientation_signs
from .moebius import moebius_center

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
             adjacency=None):
    """Area correction of one level followed by untangling; returns ``(S, q)`` with ``q`` the
    per-vertex log weights of the reweighted Tutte map (None for the other methods).
    ``adjacency``: :func:`~.conformal.uniform_adjacency` of ``F`` (built once per level)."""
    if adjacency is None:
        adjacency = uniform_adjacency(F, len(S))
    if area_method == "tutte" and outer > 0:
        # the unique edges (i < j, lexicographic) from the upper triangle of the adjacency
        upper = sp.triu(adjacency, k=1).tocoo()
        edges = np.stack([upper.row, upper.col], axis=1).astype(np.int64)
        edges = edges[np.lexsort((edges[:, 1], edges[:, 0]))]
        with np.errstate(invalid="ignore", divide="ignore"):
            S_new, q_new = reweighted_tutte(S, F, V, outer=outer, inner=inner, vertex_log_weights=q,
                                            return_weights=True, edges=edges)
        if np.isfinite(S_new).all():  # degenerate tiny meshes (a tetrahedron) keep their map
            S, q = S_new, q_new
    elif area_method == "flow" and area_iterations and len(S) <= area_max_vertices:
        S, q = equalize_area(S, F, V, iterations=area_iterations), None
    return spherical_untangle(S, F, vertex_log_weights=q, adjacency=adjacency), q


#: meshes above this many vertices get ``LARGE_MESH_FINEST_OUTER`` reweighting rounds on the full mesh
LARGE_MESH = 200_000
LARGE_MESH_FINEST_OUTER = 3


def _quality_key(V, F, S):
    """Sort key of a candidate map: folded faces first, then the low-density surface fraction."""
    density, frac = face_densities(V, F, S)
    return count_flipped(S, F), float(frac[density < LOW_DENSITY_THRESHOLD].sum())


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
    level_outer: int = 6,
    level_inner: int = 5,
    cmcf_steps: int = 10,
    cmcf_time_step: float = 2.0,
    finest_length_power: float = 2.0,
    finest_outer: int | None = None,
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
        The same on each finer level (local corrections).
    cmcf_steps, cmcf_time_step : int, float
        Curvature flow of the base mesh (``base_method="cmcf"`` or the Tutte fallback).
    base_method : {"tutte", "cmcf"}
        How the base mesh is embedded ("tutte": spherical Tutte relaxation, curvature flow only if
        that stalls folded; "cmcf": conformalized mean curvature flow + Möbius centring).
    finest_length_power : float
        On the full mesh, also try the prolonged map with its folds repaired by
        :func:`~.conformal.spherical_untangle` with this ``length_power`` (no local area
        correction) and keep it when it has fewer folded faces or, as many, less low-density area
        (:func:`_quality_key`). ``0`` disables the candidate.
    finest_outer : int, optional
        Reweighting rounds on the full mesh (default ``level_outer``): the coarser levels have
        already done the global transport, the full mesh only needs local corrections.

    Returns
    -------
    (n, 3) float64
        Unit vectors, no folded triangle.
    """
    V = np.asarray(V, dtype=float)
    F = outward_faces(V, np.asarray(F, dtype=np.int64))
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
    if base_method not in ("tutte", "cmcf"):
        raise ValueError(f"base_method must be 'tutte' or 'cmcf', got {base_method!r}")
    if area_method not in ("tutte", "flow", "none"):
        raise ValueError(f"area_method must be 'tutte', 'flow' or 'none', got {area_method!r}")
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
    S = moebius_center(S, Fb, weights=surface_face_areas(Vb, Fb), tol=1e-10)
    S = spherical_untangle(S, Fb)
    S, q = _correct(S, Fb, Vb, area_method, base_outer, base_inner, area_iterations, area_max_vertices)
    for (Vf, Ff), (Vc, Fc) in zip(levels[-2::-1], levels[:0:-1]):
        T, B = _closest_point_barycentric(Vf, Vc, Fc)  # = prolong_to_fine, sharing the query with q
        S_fine = _barycentric_sphere(T, B, S)
        q = None if q is None else (B * q[T]).sum(axis=1)
        Af = uniform_adjacency(Ff, len(Vf))
        S = spherical_untangle(S_fine, Ff, max_fraction=0.05, adjacency=Af)
        finest = finest_outer
        if finest is None and len(Vf) > LARGE_MESH:
            finest = LARGE_MESH_FINEST_OUTER  # the coarse levels did the work; 3 rounds keep < 5 % there
        outer = level_outer if (finest is None or Vf is not levels[0][0]) else finest
        S, q = _correct(S, Ff, Vf, area_method, outer, level_inner, area_iterations, area_max_vertices, q,
                        adjacency=Af)
        if Vf is levels[0][0] and finest_length_power:
            # Second candidate on the full mesh: keep the prolonged map (it inherits the coarse area
            # correction) and repair its scattered folds with scale-preserving relaxation only. On
            # meshes with extreme compression (the horse's legs) the local correction above folds
            # hundreds of triangles and untangling them spreads the starved regions; there this
            # candidate is much better, elsewhere the corrected map is kept.
            key_corrected = _quality_key(Vf, Ff, S)
            if key_corrected > (0, 0.0):  # (0, 0.0) cannot be beaten: skip the candidate
                S_kept = spherical_untangle(S_fine, Ff, rings=0, max_fraction=0.05,
                                            length_power=finest_length_power, adjacency=Af)
                if _quality_key(Vf, Ff, S_kept) < key_corrected:
                    S = S_kept
    return S
