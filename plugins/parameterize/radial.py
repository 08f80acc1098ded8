"""Fallback spherical map for any topology (genus > 0, several components, open surfaces).

NOT bijective: the directions of the vertices of a heavily smoothed copy of the mesh, seen from
its area-weighted centroid. Smoothing (implicit uniform-Laplacian steps, which work on any
connectivity) removes the concavities that make raw central projection fold. Callers must report
its flipped count and coverage honestly (see :func:`~.diagnostics.parameterization_diagnostics`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from meshmark.plugins.geometry import triangle_areas, uniform_adjacency

__all__ = ["radial_sphere"]


def radial_sphere(V: np.ndarray, F: np.ndarray, *, smoothing_steps: int = 3, time_step: float = 5.0) -> np.ndarray:
    """Central projection of a smoothed copy onto the unit sphere; never raises on topology.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Any triangle mesh (unreferenced vertices are projected as they are).
    smoothing_steps : int
        Implicit smoothing steps ``(I + t (D - A)) X' = X`` with the uniform graph Laplacian.
    time_step : float
        ``t`` of those steps (in units of graph edges).

    Returns
    -------
    (n, 3) float64
        Unit vectors (a vertex at the centre gets ``(0, 0, 1)``).
    """
    V = np.asarray(V, dtype=float)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    X = V.copy()
    if len(F) and smoothing_steps > 0:
        A = uniform_adjacency(F, n)
        Lu = sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A
        solve = sla.factorized((sp.identity(n) + time_step * Lu).tocsc())
        for _ in range(smoothing_steps):
            X = np.column_stack([solve(X[:, k]) for k in range(3)])
    if len(F):
        area = triangle_areas(X, F)
        w = area.sum()
        c = (area[:, None] * X[F].mean(axis=1)).sum(axis=0) / w if w > 0 else X.mean(axis=0)
    else:
        c = X.mean(axis=0) if n else np.zeros(3)
    D = X - c
    r = np.linalg.norm(D, axis=1, keepdims=True)
    S = np.where(r > 1e-300, D / np.maximum(r, 1e-300), np.array([0.0, 0.0, 1.0]))
    return S
