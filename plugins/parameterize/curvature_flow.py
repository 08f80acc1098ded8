"""Conformalized mean curvature flow (Kazhdan, Solomon, Ben-Chen 2012).

With the cotangent Laplacian ``L`` of the *input* fixed and the (Voronoi) mass matrix ``M_k`` of
the current surface, each implicit step solves ``(M_k - dt L) V_{k+1} = M_k V_k`` and re-centres /
re-scales to area 4 pi. A genus-0 surface flows to a round sphere; central projection gives a
conformal spherical map (the base embedding of :func:`~.progressive.progressive_sphere` with
``base_method="cmcf"``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from .multiresolution import normalize_surface

__all__ = ["voronoi_mass", "cmcf_flow"]


def voronoi_mass(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Mixed Voronoi vertex areas (Meyer et al. 2003), the diagonal of libigl's
    ``massmatrix(V, F, MASSMATRIX_TYPE_VORONOI)`` (same formula, equal to rounding).

    Vectorized numpy: libigl's call costs 0.2-7 ms on a 600-vertex mesh on a loaded two-core
    machine (its worker threads wait for a core), this one 0.4 ms.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    (n,) float64
        Per-vertex areas, summing to the surface area.
    """
    F = np.asarray(F, dtype=np.int64)
    # l[:, k]: length of the edge opposite corner k
    l0 = np.linalg.norm(V[F[:, 1]] - V[F[:, 2]], axis=1)
    l1 = np.linalg.norm(V[F[:, 2]] - V[F[:, 0]], axis=1)
    l2 = np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):  # degenerate triangles are handled just below
        cosine = np.stack([(l2 ** 2 + l1 ** 2 - l0 ** 2) / (2 * l1 * l2), (l0 ** 2 + l2 ** 2 - l1 ** 2) / (2 * l2 * l0),
                           (l1 ** 2 + l0 ** 2 - l2 ** 2) / (2 * l0 * l1)], axis=1)
        barycentric = cosine * np.stack([l0, l1, l2], axis=1)
        barycentric /= barycentric.sum(axis=1, keepdims=True)
    area = 0.25 * np.sqrt(np.maximum((l0 + l1 - l2) * (l0 - l1 + l2) * (-l0 + l1 + l2) * (l0 + l1 + l2), 0.0))
    degenerate = ~np.isfinite(barycentric).all(axis=1)  # a zero-length edge or a zero-area triangle
    barycentric[degenerate] = 1.0 / 3.0
    cosine[degenerate] = 1.0
    partial = barycentric * area[:, None]
    quads = 0.5 * (partial.sum(axis=1, keepdims=True) - partial)  # corner k: half of the other two
    for k in range(3):  # obtuse triangles: half the area to the obtuse corner, a quarter to the others
        obtuse = cosine[:, k] < 0
        quads[obtuse] = 0.25 * area[obtuse, None]
        quads[obtuse, k] = 0.5 * area[obtuse]
    return np.bincount(F.ravel(), weights=quads.ravel(), minlength=len(V))


def cmcf_flow(V: np.ndarray, F: np.ndarray, *, steps: int = 10, time_step: float = 0.5,
              sphericity_tol: float = 1e-3) -> np.ndarray:
    """Run conformalized mean curvature flow and return the flowed surface (area 4 pi, centred).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    steps : int
        Implicit steps at most.
    time_step : float
        ``dt`` for a surface of area 4 pi (large steps are stable: the scheme is implicit).
    sphericity_tol : float
        Stop early when the relative standard deviation of ``|V - c|`` falls below it.

    Returns
    -------
    (n, 3) float64
    """
    import igl

    X = normalize_surface(V, F)
    L = igl.cotmatrix(X, F)
    for _ in range(steps):
        mass = voronoi_mass(X, F)
        M = sp.diags(mass)
        X = sla.splu((M - time_step * L).tocsc()).solve(mass[:, None] * X)
        X = normalize_surface(X, F)
        r = np.linalg.norm(X, axis=1)
        if r.std() / r.mean() < sphericity_tol:
            break
    return X

