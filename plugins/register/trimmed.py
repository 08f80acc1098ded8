"""Trimmed point-to-plane ICP in normalized frames: the reference surface (KD-trees, AABB), one ICP run
with a similarity or affine model, and the guards (scale band, singular-value band, proper maps).

Plain functions on arrays; :func:`meshmark.plugins.register.icp.align` drives them.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.geometry import face_area_vectors, face_normals, vertex_normals
from scipy.spatial import cKDTree

__all__ = [
    "SCALE_BAND",
    "SINGULAR_BAND",
    "ReferenceSurface",
    "trimmed_icp",
    "trimmed_mean",
    "clamp_linear",
    "plane_mse",
    "is_valid_map",
    "vertex_normals",
    "face_normals",
]

#: in the normalized frames (both RMS radii are 1) a genuine map keeps its scale within this band; ICP
#: steps are clamped to it so that the suspect cannot collapse onto a patch of the reference.
SCALE_BAND = (1 / 3, 3.0)
#: singular values of an affine map in the normalized frames are kept within this band (no flattening).
SINGULAR_BAND = (0.02, 50.0)


def rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of the rotation vector ``w``."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-15:
        return np.eye(3)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


class ReferenceSurface:
    """The normalized reference: KD-trees on all vertices and on a subsample (with vertex normals), and an
    AABB for exact closest points on the triangles.

    Parameters
    ----------
    X : (n, 3) float64
        Normalized reference vertices (all referenced).
    F : (m, 3) int64
    n_coarse : int
        Vertices in the seeded subsample behind the ``"coarse"`` level.
    """

    def __init__(self, X: np.ndarray, F: np.ndarray, n_coarse: int = 2000):
        import igl

        self.X, self.F = X, F
        self.tree = cKDTree(X)
        cross = face_area_vectors(X, F)  # one cross product for both normals (bit-identical to separate calls)
        self.normals = vertex_normals(X, F, cross)
        sub = np.random.default_rng(0).choice(len(X), min(n_coarse, len(X)), replace=False)
        self.coarse_points, self.coarse_normals = X[sub], self.normals[sub]
        self.coarse_tree = cKDTree(self.coarse_points)
        length = np.linalg.norm(cross, axis=1, keepdims=True)
        self.face_normals = cross / np.where(length > 0, length, 1.0)
        self.aabb = igl.AABB()
        self.aabb.init(X, F)

    def closest(self, Y: np.ndarray, level: str) -> tuple[np.ndarray, np.ndarray]:
        """Closest points and their normals: ``"coarse"`` (vertex subsample), ``"fine"`` (all vertices)
        or ``"exact"`` (points on the triangles, face normals)."""
        if level == "exact":
            _, I, C = self.aabb.squared_distance(self.X, self.F, Y)
            return C, self.face_normals[I]
        if level == "coarse":
            _, I = self.coarse_tree.query(Y)
            return self.coarse_points[I], self.coarse_normals[I]
        _, I = self.tree.query(Y)
        return self.X[I], self.normals[I]

    def surface_sqdist(self, Y: np.ndarray) -> np.ndarray:
        """Squared distances ``(k,)`` from points to the reference triangles."""
        d2, _, _ = self.aabb.squared_distance(self.X, self.F, Y)
        return d2


def trimmed_mean(d2: np.ndarray, trim: float, axis=-1) -> np.ndarray:
    """Mean of the smallest ``1 - trim`` fraction of ``d2`` along ``axis``."""
    n = d2.shape[axis]
    keep = max(1, int(np.ceil((1 - trim) * n)))
    part = np.partition(d2, keep - 1, axis=axis)
    return np.take(part, np.arange(keep), axis=axis).mean(axis=axis)


def _point_terms(model: str, P: np.ndarray, diff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``J^T J`` and ``J^T diff`` of the point-to-point term in closed form (sums over the points, without
    the ``(k, 3, n)`` Jacobian): for the similarity ``J(p) = [-[p]x | I | p]``, for the affine map
    ``J(p) = [I (x) p^T | I]``."""
    k = len(P)
    S1, S2 = P.sum(axis=0), P.T @ P
    if model == "similarity":
        cross_sum = np.array([[0.0, -S1[2], S1[1]], [S1[2], 0.0, -S1[0]], [-S1[1], S1[0], 0.0]])
        A = np.zeros((7, 7))
        A[:3, :3] = np.trace(S2) * np.eye(3) - S2
        A[:3, 3:6], A[3:6, :3] = cross_sum, cross_sum.T
        A[3:6, 3:6] = k * np.eye(3)
        A[3:6, 6] = A[6, 3:6] = S1
        A[6, 6] = np.trace(S2)
        b = np.concatenate([np.cross(P, diff).sum(axis=0), diff.sum(axis=0), [np.einsum("ij,ij->", P, diff)]])
        return A, b
    A = np.zeros((12, 12))
    for a in range(3):
        A[3 * a:3 * a + 3, 3 * a:3 * a + 3] = S2
        A[3 * a:3 * a + 3, 9 + a] = A[9 + a, 3 * a:3 * a + 3] = S1
    A[9:, 9:] = k * np.eye(3)
    return A, np.concatenate([(diff.T @ P).reshape(-1), diff.sum(axis=0)])


def _normal_equations(model: str, P: np.ndarray, N: np.ndarray, diff: np.ndarray, point_weight: float):
    """The damped Gauss-Newton system ``A x = b`` of one point-to-plane step (plus a small point term)."""
    n_par = 7 if model == "similarity" else 12
    r_plane = np.einsum("ij,ij->i", N, diff)
    if model == "similarity":
        # delta(y) = w x p + tau + sigma p
        J_plane = np.hstack([np.cross(P, N), N, np.einsum("ij,ij->i", N, P)[:, None]])
    else:
        # delta(y) = D p + tau, D row-major
        J_plane = np.hstack([(N[:, :, None] * P[:, None, :]).reshape(len(P), 9), N])
    A_point, b_point = _point_terms(model, P, diff)
    A = J_plane.T @ J_plane + point_weight * A_point
    b = -(J_plane.T @ r_plane) - point_weight * b_point
    A += 1e-12 * np.trace(A) / n_par * np.eye(n_par)
    return A, b


def _step_map(model: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear part and translation of one solved step (scale step clamped to ``exp(+-1)``)."""
    if model == "similarity":
        R = rodrigues(x[:3])
        s = float(np.exp(np.clip(x[6], -1.0, 1.0)))
        return s * R, x[3:6]
    return np.eye(3) + x[:9].reshape(3, 3), x[9:]


def trimmed_icp(
    X: np.ndarray,
    target: ReferenceSurface,
    L: np.ndarray,
    t: np.ndarray,
    *,
    model: str,
    trim: float,
    iterations: int,
    level: str,
    point_weight: float = 0.05,
    tol: float = 1e-10,
    scale_anchor: float | None = None,
    stall: float = 1e-6,
    settle: float = 0.0,
):
    """Trimmed point-to-plane ICP from ``x -> L x + t``.

    Parameters
    ----------
    X : (k, 3) float64
        Normalized suspect points.
    target : ReferenceSurface
    L : (3, 3) float64
    t : (3,) float64
        Start map.
    model : {"similarity", "affine"}
    trim : float
        Fraction of the worst correspondences dropped at every step and in the returned residual.
    iterations : int
    level : {"coarse", "fine", "exact"}
        Closest-point level of :meth:`ReferenceSurface.closest`.
    point_weight : float
        Weight of the point-to-point term (keeps the system well conditioned).
    tol : float
        Stop when the update falls below it.
    scale_anchor : float, optional
        Scale the band ``SCALE_BAND`` is centred on (default: the start's).
    stall : float
        Stop when the trimmed MSE changed by less than this (relative) and the update is below 1e-6.
    settle : float
        Also stop when the last update moved the points by less than this fraction of the RMS residual and
        the trimmed MSE changed by less than 0.1 % (0: never): exact closest points settle the MSE in one
        or two steps, after which updates wander by a few per cent of the residual as points enter and
        leave the trimmed set.

    Returns
    -------
    tuple
        ``(L, t, trimmed MSE, iterations done, last step size)``.
    """
    L, t = L.copy(), t.copy()
    g0 = float(abs(np.linalg.det(L)) ** (1 / 3)) if scale_anchor is None else scale_anchor
    last_step = np.inf
    previous_mse = np.inf
    done = 0
    n_par = 7 if model == "similarity" else 12
    for it in range(iterations):
        Y = X @ L.T + t
        Q, N = target.closest(Y, level)
        diff = Y - Q
        d2 = np.einsum("ij,ij->i", diff, diff)
        keep = max(n_par + 1, int(np.ceil((1 - trim) * len(Y))))
        idx = np.argpartition(d2, keep - 1)[:keep] if keep < len(Y) else np.arange(len(Y))
        Y, N, diff = Y[idx], N[idx], diff[idx]
        mse_now = float(d2[idx].mean())
        change = abs(previous_mse - mse_now)
        if last_step < 1e-6 and change <= stall * previous_mse:
            break
        if last_step < settle * np.sqrt(mse_now) and change <= 1e-3 * previous_mse:
            break
        previous_mse = mse_now
        c = Y.mean(axis=0)
        A, b = _normal_equations(model, Y - c, N, diff, point_weight)
        M, tau = _step_map(model, np.linalg.solve(A, b))
        L_new = clamp_linear(M @ L, g0)
        M = L_new @ np.linalg.inv(L)
        L = L_new
        t = M @ (t - c) + c + tau
        done = it + 1
        last_step = float(np.abs(M - np.eye(3)).max() + np.abs(tau).max())
        if last_step < tol:
            break
    Y = X @ L.T + t
    if level == "exact":
        d2 = target.surface_sqdist(Y)
    else:
        Q, _ = target.closest(Y, level)
        d2 = np.einsum("ij,ij->i", Y - Q, Y - Q)
    return L, t, float(trimmed_mean(d2, trim)), done, last_step


def clamp_linear(L: np.ndarray, g0: float = 1.0) -> np.ndarray:
    """Clamp the singular values of ``L`` to ``SINGULAR_BAND`` and its scale to ``g0 * SCALE_BAND``."""
    U, sv, Wt = np.linalg.svd(L)
    sv = np.clip(sv, *SINGULAR_BAND)
    g = float(np.prod(sv) ** (1 / 3))
    sv = sv * np.clip(g, g0 * SCALE_BAND[0], g0 * SCALE_BAND[1]) / g
    return (U * sv) @ Wt


def plane_mse(X: np.ndarray, target: ReferenceSurface, L: np.ndarray, t: np.ndarray, trim: float) -> float:
    """Trimmed mean squared point-to-plane distance to the nearest reference vertex (all vertices)."""
    Y = X @ L.T + t
    Q, N = target.closest(Y, "fine")
    d = np.einsum("ij,ij->i", Y - Q, N)
    return float(trimmed_mean(d**2, trim))


def is_valid_map(L: np.ndarray, allow_mirror: bool, g0: float = 1.0) -> bool:
    """Is ``L`` a map a genuine suspect can have: proper (unless mirrors are allowed), scale strictly inside
    ``g0 * SCALE_BAND`` and no singular value at the flattening bound?"""
    det = np.linalg.det(L)
    if not np.isfinite(det) or (det <= 0 and not allow_mirror):
        return False
    sv = np.linalg.svd(L, compute_uv=False)
    # in normalized frames a genuine map keeps the RMS radius within a broad band
    lo, hi = SCALE_BAND
    return g0 * lo * 1.001 < abs(det) ** (1 / 3) < g0 * hi * 0.999 and sv.min() > SINGULAR_BAND[0] * 1.001
