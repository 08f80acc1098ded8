"""Perceptual distortion: a multi-scale curvature-statistics metric after MSDM2 (Lavoué 2011).

MSDM2 compares, around every vertex and at several scales, Gaussian-weighted statistics of the curvature
of the distorted surface with those of the reference at the corresponding (closest) points: a luminance-
like term on the means, a contrast-like term on the deviations and a structure-like term on their
covariance, pooled by a Minkowski mean of exponent 3 over the vertices, averaged over the scales, and
made symmetric. It predicts the visibility of a distortion far better than Hausdorff or RMS distances
(roughness hides noise, smooth regions show it).

This module is a documented *surrogate* of MSDM2, written from the paper, with the same structure and
pooling; it differs in the curvature estimator: the magnitude of the discrete mean-curvature normal from
the cotangent Laplacian and the Voronoi mass matrix (``igl.cotmatrix``, ``igl.massmatrix``), integrated
over a ball of radius ``CURVATURE_RADIUS`` of the diagonal, where MSDM2 uses the Cohen-Steiner-Morvan
tensor over a neighbourhood; the values are therefore on a similar 0 (identical) to 1 scale
but not numerically MSDM2's. Plain functions on arrays.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays
from scipy.spatial import cKDTree

__all__ = ["mean_curvature", "local_distortion", "msdm2"]

#: weights of the curvature, contrast and structure terms (MSDM2: 0.4, 0.4, 0.2).
TERM_WEIGHTS = (0.4, 0.4, 0.2)
#: neighbourhood radii relative to the bounding-box diagonal (three scales).
SCALES = (0.005, 0.01, 0.015)
#: radius (× diagonal) of the neighbourhood the curvature is estimated over.
CURVATURE_RADIUS = 0.005


def mean_curvature(V: np.ndarray, F: np.ndarray, radius: float | None = None) -> np.ndarray:
    """Unsigned mean curvature per vertex from the discrete mean-curvature normal ``-L V / 2`` (cotangent
    Laplacian ``L``, an area integral) divided by the Voronoi area ``M``; 0 for vertices without area.

    With ``radius``, the normals and areas are summed over all vertices within that distance first (an
    estimate at that scale, as the curvature tensor over a neighbourhood in MSDM2): far less sensitive to
    noise at the scale of the edges on dense meshes.
    """
    import igl

    L = igl.cotmatrix(V, F)
    M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
    area = np.asarray(M.diagonal()).reshape(-1)
    HN = -0.5 * (L @ V)
    if radius is not None:
        tree = cKDTree(V)
        D = tree.sparse_distance_matrix(tree, radius, output_type="coo_matrix")
        rows, cols = np.r_[D.row, np.arange(len(V))], np.r_[D.col, np.arange(len(V))]
        HN = np.stack([np.bincount(rows, HN[cols, k], minlength=len(V)) for k in range(3)], axis=1)
        area = np.bincount(rows, area[cols], minlength=len(V))
    H = np.linalg.norm(HN, axis=1) / np.where(area > 0, area, 1.0)
    return np.where(area > 0, H, 0.0)


def _interpolated(values: np.ndarray, V: np.ndarray, F: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``values`` (per vertex of ``(V, F)``) at the closest surface points of ``P`` (barycentric)."""
    import igl

    _, face, C = igl.point_mesh_squared_distance(P, V, F)
    a, b, c = V[F[face, 0]], V[F[face, 1]], V[F[face, 2]]
    v0, v1, v2 = b - a, c - a, C - a
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01**2
    den = np.where(np.abs(den) > 0, den, 1.0)
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    w0 = 1 - w1 - w2
    return w0 * values[F[face, 0]] + w1 * values[F[face, 1]] + w2 * values[F[face, 2]]


def local_distortion(points: np.ndarray, curvature: np.ndarray, reference_curvature: np.ndarray,
                     centers: np.ndarray, radius: float) -> np.ndarray:
    """MSDM2's local distortion at ``centers`` for one scale.

    Parameters
    ----------
    points : (n, 3) float64
        Vertices of the distorted surface.
    curvature, reference_curvature : (n,) float64
        Curvature of the distorted surface at ``points`` and of the reference at their closest points.
    centers : (k,) int64
        Indices of the vertices where the distortion is evaluated.
    radius : float
        Neighbourhood radius; Gaussian weights of standard deviation ``radius / 2``, truncated at it.

    Returns
    -------
    (k,) float64
        ``(a L^3 + b C^3 + c S^3) ** (1/3)`` with the weights ``TERM_WEIGHTS``.
    """
    tree = cKDTree(points)
    D = cKDTree(points[centers]).sparse_distance_matrix(tree, radius, output_type="coo_matrix")
    rows, cols = D.row, D.col
    sigma = radius / 2.0
    w = np.exp(-(D.data**2) / (2 * sigma**2))
    w = np.r_[w, np.ones(len(centers))]  # the centre itself (distance 0 is not stored)
    rows = np.r_[rows, np.arange(len(centers))]
    cols = np.r_[cols, centers]
    total = np.bincount(rows, w, minlength=len(centers))

    def mean(x):
        return np.bincount(rows, w * x[cols], minlength=len(centers)) / total

    mx, my = mean(curvature), mean(reference_curvature)
    dx, dy = curvature[cols] - mx[rows], reference_curvature[cols] - my[rows]
    sx = np.sqrt(np.bincount(rows, w * dx**2, minlength=len(centers)) / total)
    sy = np.sqrt(np.bincount(rows, w * dy**2, minlength=len(centers)) / total)
    sxy = np.bincount(rows, w * dx * dy, minlength=len(centers)) / total
    tiny = 1e-12 * max(float(np.abs(curvature).max(initial=0.0)), float(np.abs(reference_curvature).max(initial=0.0)), 1e-300)
    L = np.abs(mx - my) / np.maximum(np.maximum(mx, my), tiny)
    C = np.abs(sx - sy) / np.maximum(np.maximum(sx, sy), tiny)
    S = np.abs(sx * sy - sxy) / np.maximum(sx * sy, tiny)
    a, b, c = TERM_WEIGHTS
    return np.cbrt(a * L**3 + b * C**3 + c * np.minimum(S, 1.0) ** 3)


def _one_way(Vd, Fd, Vr, Fr, scales, diag, max_centers, seed):
    Hd, Hr = (mean_curvature(X, T, CURVATURE_RADIUS * diag) for X, T in ((Vd, Fd), (Vr, Fr)))
    Hr_at = _interpolated(Hr, Vr, Fr, Vd)
    rng = np.random.default_rng(seed)
    centers = np.arange(len(Vd)) if len(Vd) <= max_centers else np.sort(rng.choice(len(Vd), max_centers, replace=False))
    per_scale = [np.mean(local_distortion(Vd, Hd, Hr_at, centers, s * diag) ** 3) ** (1 / 3) for s in scales]
    return float(np.mean(per_scale))


def msdm2(V_distorted, F_distorted, V_reference, F_reference, *, scales=SCALES, max_centers: int = 4000,
          seed: int = 0) -> float:
    """Symmetric multi-scale curvature-statistics distortion (MSDM2 surrogate, see the module docstring).

    Parameters
    ----------
    V_distorted, F_distorted : the distorted (e.g. marked) mesh.
    V_reference, F_reference : the reference mesh.
    scales : sequence of float
        Neighbourhood radii relative to the mean bounding-box diagonal of the two meshes.
    max_centers : int
        At most this many (seeded) vertices per mesh where the local distortion is evaluated.
    seed : int

    Returns
    -------
    float
        0 for identical surfaces, growing towards 1 with visible distortion.
    """
    Vd, Fd = as_mesh_arrays(V_distorted, F_distorted)
    Vr, Fr = as_mesh_arrays(V_reference, F_reference)
    if len(Fd) == 0 or len(Fr) == 0:
        raise ValueError(f"both meshes need faces, got {len(Fd)} (distorted) and {len(Fr)} (reference)")
    scales = [float(s) for s in scales]
    if not scales or min(scales) <= 0:
        raise ValueError(f"scales must be a non-empty list of positive radii (× diagonal), got {scales!r}")
    diag = 0.5 * sum(float(np.linalg.norm(X.max(axis=0) - X.min(axis=0))) for X in (Vd, Vr))
    forward = _one_way(Vd, Fd, Vr, Fr, scales, diag, max_centers, seed)
    backward = _one_way(Vr, Fr, Vd, Fd, scales, diag, max_centers, seed)
    return 0.5 * (forward + backward)
