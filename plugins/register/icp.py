"""Robust registration of a suspect mesh onto a reference mesh: multi-start PCA / whitening initial
guesses and trimmed point-to-plane ICP (similarity, then affine when needed).

Everything runs in *normalized* frames: each mesh is centred on its area-weighted surface centroid and
scaled by its area-weighted RMS radius, so far translations and scales over many orders of magnitude look
alike; the result is mapped back to the original coordinates at the end. Surface moments are computed in
closed form from the triangles (not from vertices), so the starts do not depend on the suspect's
connectivity or vertex count.

Initial guesses (each scored cheaply on a subsample with a KD-tree):

* ``pca``: principal frames of both surfaces, with all 24 axis permutation / sign choices of determinant
  +1 (48 with mirrors), unit scale in the normalized frames;
* ``whiten``: both surfaces whitened by their covariance (an affine map then becomes a rotation
  between the whitened frames), the rotation taken from the principal frames of the fourth-moment matrix
  ``E[|y|^2 y y^T]`` of the whitened points, again with 24 (48) permutation / sign choices; computed from
  surface moments and from vertex moments (the latter exact when the suspect is an affine image of the
  reference with the same vertices);
* ``random``: 32 rotations drawn from a fixed seed composed with the principal frames (for shapes whose
  principal axes are nearly degenerate).

The best few starts (``n_refine``) get a few iterations each and the best two are carried on, by trimmed
point-to-plane ICP against the reference's vertex normals
(a small point-to-point term keeps the system well conditioned), with a similarity model; if the
similarity residual stays above ``affine_threshold`` and ``allow_affine``, the best affine starts and the
similarity result are refined with an affine model, which wins if it lowers the residual clearly. The
winner is polished on more points with exact closest points on the reference surface (``igl.AABB``).

Guards against the failure modes of an earlier prototype: the scale of every ICP step is clamped to a
band around the start's scale (``SCALE_BAND``) and singular values to ``SINGULAR_BAND``, so a suspect
cannot collapse onto a patch of the reference (one-sided residuals reward that); improper maps
(mirror images) are never generated unless ``allow_mirror``, and are rejected at the end; far-away or
tiny suspects are handled by the normalization. An alignment is *converged* when the residual is below
``CONVERGED_RESIDUAL`` (2e-3 of the reference diagonal), the reverse residual (reference to suspect,
30 % trimmed) below ``CONVERGED_REVERSE_RESIDUAL`` (2e-2), the map valid and the last update small
compared with the residual; otherwise the caller must not trust it.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays
from scipy.spatial import cKDTree

__all__ = [
    "Alignment",
    "align",
    "apply_transform",
    "surface_moments",
    "RegistrationError",
    "CONVERGED_RESIDUAL",
]

#: ``residual_rel`` below which (and with a stable transform) an alignment counts as converged.
CONVERGED_RESIDUAL = 2e-3
#: the reverse (reference -> suspect, trimmed by 30 %) residual must stay below this for convergence.
CONVERGED_REVERSE_RESIDUAL = 2e-2
#: the fit ICP finds from the identity is kept (over a better-scoring other start) when its relative
#: RMS residual is below this and its MSE within ``IDENTITY_MSE_RATIO`` of the best (see ``align``)
IDENTITY_RESIDUAL = 1e-3
IDENTITY_MSE_RATIO = 2.0


class RegistrationError(ValueError):
    """Inputs that cannot be registered (empty, degenerate, bad parameters)."""


@dataclasses.dataclass
class Alignment:
    """Result of :func:`align`.

    Attributes
    ----------
    matrix : (4, 4) float64
        Homogeneous map from suspect coordinates into the reference frame (``apply_transform``).
    kind : str
        ``"rigid"`` (similarity with scale 1 within 1e-4), ``"similarity"`` or ``"affine"``.
    residual_rel : float
        Trimmed (drop the worst ``trim``) RMS distance from the aligned suspect's vertices (a seeded
        subsample of at most ``n_fine``) to the reference surface (exact point-to-triangle distance),
        divided by the reference's bounding-box diagonal.
    converged : bool
        ``residual_rel < converged_residual`` (default ``CONVERGED_RESIDUAL``), the reverse residual below
        ``CONVERGED_REVERSE_RESIDUAL`` and the last ICP update negligible. When False the
        transform must not be trusted (the extractor refuses to decode).
    iterations : int
        ICP iterations spent in total (all refined starts).
    start : str
        Which initial guess won, e.g. ``"pca[+1+2+3]"``, ``"whiten-area[-2+1+3]"``, ``"random-7"``.
    seconds : float
        Wall time of :func:`align`.
    reverse_residual_rel : float
        Trimmed (30 %) RMS distance from reference vertices to the aligned suspect surface, relative to
        the reference diagonal: large when the suspect covers only a small part of the reference.
    scale : float
        Cube root of ``|det|`` of the linear part (the uniform scale for a similarity).
    """

    matrix: np.ndarray
    kind: str
    residual_rel: float
    converged: bool
    iterations: int
    start: str
    seconds: float
    reverse_residual_rel: float = float("nan")
    scale: float = float("nan")


def apply_transform(V, matrix) -> np.ndarray:
    """Apply a homogeneous ``(4, 4)`` affine matrix to points.

    Parameters
    ----------
    V : (n, 3) float64
    matrix : (4, 4) float64
        Last row must be ``(0, 0, 0, 1)``.

    Returns
    -------
    (n, 3) float64
    """
    V = np.asarray(V, dtype=float)
    M = np.asarray(matrix, dtype=float)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"V must be (n, 3), got {V.shape}")
    if M.shape != (4, 4) or not np.isfinite(M).all():
        raise ValueError(f"matrix must be a finite (4, 4) array, got shape {M.shape}")
    if not np.allclose(M[3], [0, 0, 0, 1]):
        raise ValueError(f"matrix must be affine (last row 0 0 0 1), got last row {M[3].tolist()}")
    return V @ M[:3, :3].T + M[:3, 3]


def surface_moments(V: np.ndarray, F: np.ndarray, face_cross: np.ndarray | None = None):
    """Area-weighted centroid ``(3,)``, covariance ``(3, 3)`` and total area of a triangle surface.

    Exact integrals over the triangles: for a triangle ``(a, b, c)`` of area ``A``,
    ``int x dA = A (a + b + c) / 3`` and ``int x x^T dA = A / 12 (a a^T + b b^T + c c^T + s s^T)`` with
    ``s = a + b + c``. Falls back to vertex moments when the total area is zero.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    face_cross : (m, 3) float64, optional
        ``(b - a) x (c - a)`` per face, if already computed.
    """
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    if face_cross is None:
        face_cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(face_cross, axis=1)
    total = float(area.sum())
    if not total > 0:
        used = np.unique(F)
        P = V[used] if len(used) else V
        mu = P.mean(axis=0)
        return mu, np.cov((P - mu).T, bias=True).reshape(3, 3), 0.0
    s = a + b + c
    mu = (area[:, None] * s).sum(axis=0) / (3 * total)
    second = sum((area[:, None] * p).T @ p for p in (a, b, c, s)) / (12 * total)
    C = second - np.outer(mu, mu)
    return mu, 0.5 * (C + C.T), total


def _signed_permutations(allow_mirror: bool) -> list[tuple[str, np.ndarray]]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            P = np.zeros((3, 3))
            P[np.arange(3), perm] = signs
            if np.linalg.det(P) < 0 and not allow_mirror:
                continue
            label = "".join(f"{'+' if s > 0 else '-'}{p + 1}" for p, s in zip(perm, signs))
            out.append((label, P))
    return out


def _proper_frame(C: np.ndarray) -> np.ndarray:
    _, E = np.linalg.eigh(C)
    E = E[:, ::-1].copy()  # major axis first
    if np.linalg.det(E) < 0:
        E[:, 2] = -E[:, 2]
    return E


def _sym_power(C: np.ndarray, power: float) -> np.ndarray:
    w, E = np.linalg.eigh(C)
    w = np.maximum(w, 1e-12 * max(w.max(), 1e-300))
    return (E * w**power) @ E.T


def _fourth_moment_frame(Y: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    r2 = np.einsum("ij,ij->i", Y, Y)
    w = r2 if weights is None else r2 * weights
    M = (Y * w[:, None]).T @ Y / max(float(w.sum()), 1e-300)
    return _proper_frame(M)


def _vertex_normals(V: np.ndarray, F: np.ndarray, face_cross: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals ``(n, 3)`` (zero for unreferenced vertices)."""
    if face_cross is None:
        face_cross = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    corners = F.reshape(-1)
    N = np.stack(
        [np.bincount(corners, np.repeat(face_cross[:, k], 3), minlength=len(V)) for k in range(3)], axis=1
    )
    length = np.linalg.norm(N, axis=1, keepdims=True)
    return N / np.where(length > 0, length, 1.0)


def _face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    length = np.linalg.norm(fn, axis=1, keepdims=True)
    return fn / np.where(length > 0, length, 1.0)


def _compact(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    index = np.cumsum(used) - 1
    return V[used], index[F]


def _rodrigues(w: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(w))
    if theta < 1e-15:
        return np.eye(3)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


class _Target:
    """The normalized reference: KD-trees on all vertices and on a subsample (with vertex normals), and an
    AABB for exact closest points on the triangles."""

    def __init__(self, X: np.ndarray, F: np.ndarray, n_coarse: int = 2000):
        import igl

        self.X, self.F = X, F
        self.tree = cKDTree(X)
        self.normals = _vertex_normals(X, F)
        sub = np.random.default_rng(0).choice(len(X), min(n_coarse, len(X)), replace=False)
        self.coarse_points, self.coarse_normals = X[sub], self.normals[sub]
        self.coarse_tree = cKDTree(self.coarse_points)
        self.face_normals = _face_normals(X, F)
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
        d2, _, _ = self.aabb.squared_distance(self.X, self.F, Y)
        return d2


def _trimmed_mean(d2: np.ndarray, trim: float, axis=-1) -> np.ndarray:
    n = d2.shape[axis]
    keep = max(1, int(np.ceil((1 - trim) * n)))
    part = np.partition(d2, keep - 1, axis=axis)
    return np.take(part, np.arange(keep), axis=axis).mean(axis=axis)


def _icp(
    X: np.ndarray,
    target: _Target,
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
):
    """Trimmed point-to-plane ICP from ``x -> L x + t``; returns (L, t, trimmed MSE, iterations, last step).

    Stops after ``iterations``, when the update is below ``tol``, or when the trimmed MSE of the
    correspondences changed by less than ``stall`` (relative) and the update is below ``1e-6``."""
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
        if last_step < 1e-6 and abs(previous_mse - mse_now) <= stall * previous_mse:
            break
        previous_mse = mse_now
        c = Y.mean(axis=0)
        P = Y - c
        r_plane = np.einsum("ij,ij->i", N, diff)
        k = len(Y)
        if model == "similarity":
            # delta(y) = w x p + tau + sigma p
            J_plane = np.hstack([np.cross(P, N), N, np.einsum("ij,ij->i", N, P)[:, None]])
            J_point = np.zeros((k, 3, 7))
            J_point[:, 0, 1], J_point[:, 0, 2] = P[:, 2], -P[:, 1]
            J_point[:, 1, 0], J_point[:, 1, 2] = -P[:, 2], P[:, 0]
            J_point[:, 2, 0], J_point[:, 2, 1] = P[:, 1], -P[:, 0]
            J_point[:, :, 3:6] = np.eye(3)
            J_point[:, :, 6] = P
        else:
            # delta(y) = D p + tau, D row-major
            J_plane = np.hstack([(N[:, :, None] * P[:, None, :]).reshape(k, 9), N])
            J_point = np.zeros((k, 3, 12))
            for a in range(3):
                J_point[:, a, 3 * a : 3 * a + 3] = P
                J_point[:, a, 9 + a] = 1.0
        J_point = J_point.reshape(3 * k, n_par)
        A = J_plane.T @ J_plane + point_weight * (J_point.T @ J_point)
        b = -(J_plane.T @ r_plane) - point_weight * (J_point.T @ diff.reshape(-1))
        A += 1e-12 * np.trace(A) / n_par * np.eye(n_par)
        x = np.linalg.solve(A, b)
        if model == "similarity":
            R = _rodrigues(x[:3])
            s = float(np.exp(np.clip(x[6], -1.0, 1.0)))
            M = s * R
            tau = x[3:6]
        else:
            M = np.eye(3) + x[:9].reshape(3, 3)
            tau = x[9:]
        L_new = _clamp_linear(M @ L, g0)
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
    return L, t, float(_trimmed_mean(d2, trim)), done, last_step


#: in the normalized frames (both RMS radii are 1) a genuine map keeps its scale within this band; ICP
#: steps are clamped to it so that the suspect cannot collapse onto a patch of the reference.
SCALE_BAND = (1 / 3, 3.0)
#: singular values of an affine map in the normalized frames are kept within this band (no flattening).
SINGULAR_BAND = (0.02, 50.0)


def _clamp_linear(L: np.ndarray, g0: float = 1.0) -> np.ndarray:
    """Clamp the singular values of ``L`` to ``SINGULAR_BAND`` and its scale to ``g0 * SCALE_BAND``."""
    U, sv, Wt = np.linalg.svd(L)
    sv = np.clip(sv, *SINGULAR_BAND)
    g = float(np.prod(sv) ** (1 / 3))
    sv = sv * np.clip(g, g0 * SCALE_BAND[0], g0 * SCALE_BAND[1]) / g
    return (U * sv) @ Wt


def _plane_mse(X: np.ndarray, target: _Target, L: np.ndarray, t: np.ndarray, trim: float) -> float:
    """Trimmed mean squared point-to-plane distance to the nearest reference vertex (all vertices)."""
    Y = X @ L.T + t
    Q, N = target.closest(Y, "fine")
    d = np.einsum("ij,ij->i", Y - Q, N)
    return float(_trimmed_mean(d**2, trim))


def _valid(L: np.ndarray, allow_mirror: bool, g0: float = 1.0) -> bool:
    det = np.linalg.det(L)
    if not np.isfinite(det) or (det <= 0 and not allow_mirror):
        return False
    sv = np.linalg.svd(L, compute_uv=False)
    # in normalized frames a genuine map keeps the RMS radius within a broad band
    lo, hi = SCALE_BAND
    return g0 * lo * 1.001 < abs(det) ** (1 / 3) < g0 * hi * 0.999 and sv.min() > SINGULAR_BAND[0] * 1.001


def align(
    V_suspect,
    F_suspect,
    V_ref,
    F_ref,
    *,
    allow_affine: bool = True,
    allow_mirror: bool = False,
    trim: float = 0.1,
    max_iterations: int = 40,
    seed: int = 0,
    n_coarse: int = 600,
    n_fine: int = 3000,
    n_refine: int = 6,
    n_score: int = 256,
    affine_threshold: float = 5e-4,
    converged_residual: float = CONVERGED_RESIDUAL,
) -> Alignment:
    """Find the affine map that brings the suspect mesh into the reference's frame.

    Parameters
    ----------
    V_suspect : (n, 3) float64
    F_suspect : (m, 3) int64
    V_ref : (n', 3) float64
    F_ref : (m', 3) int64
    allow_affine : bool
        Try an affine model when the similarity residual stays above ``affine_threshold``.
    allow_mirror : bool
        Allow improper maps (negative determinant). Off by default: near-symmetric shapes would
        otherwise register onto their mirror image.
    trim : float
        Fraction in ``[0, 0.5)`` of the worst correspondences ignored at each ICP step (cropped parts,
        outliers) and in the residual.
    max_iterations : int
        ICP iterations of the final polish on ``n_fine`` points (then up to 8 more with exact closest
        points). Starts are refined in two passes on ``n_coarse`` points: 6 iterations from each of the
        ``n_refine`` best starts, then ``max_iterations // 2`` more for the best two.
    seed : int
        Seeds the point subsamples (results are deterministic).
    n_coarse, n_fine : int
        Suspect points used to refine the starts / for the final polish.
    n_score : int
        Suspect points used to score every start (one nearest-neighbour query each).
    n_refine : int
        Number of best starts refined by ICP per model.
    affine_threshold : float
        Relative (to the reference diagonal) RMS residual of the best similarity above which the affine
        model is tried.
    converged_residual : float
        ``residual_rel`` below which the alignment may count as converged (default
        ``CONVERGED_RESIDUAL`` = 2e-3). Heavy smoothing (30+ Laplacian steps) or simplification to 5 %
        leave residuals of 2e-3..4e-3 with a roughly right alignment; loosen it for those.

    Returns
    -------
    Alignment

    Raises
    ------
    RegistrationError
        Empty or degenerate meshes, or parameters out of range.
    """
    t0 = time.perf_counter()
    Vs, Fs = as_mesh_arrays(V_suspect, F_suspect)
    Vr, Fr = as_mesh_arrays(V_ref, F_ref)
    if len(Fs) == 0 or len(Fr) == 0:
        raise RegistrationError(f"both meshes need faces, got {len(Fs)} (suspect) and {len(Fr)} (reference)")
    if not 0 <= trim < 0.5:
        raise RegistrationError(f"trim must be in [0, 0.5), got {trim!r}")
    if not converged_residual > 0:
        raise RegistrationError(f"converged_residual must be > 0, got {converged_residual!r}")
    if int(max_iterations) != max_iterations or max_iterations < 1:
        raise RegistrationError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    Vs, Fs = _compact(Vs, Fs)
    Vr, Fr = _compact(Vr, Fr)

    cross_s = np.cross(Vs[Fs[:, 1]] - Vs[Fs[:, 0]], Vs[Fs[:, 2]] - Vs[Fs[:, 0]])
    mu_s, C_s, _ = surface_moments(Vs, Fs, cross_s)
    mu_r, C_r, _ = surface_moments(Vr, Fr)
    r_s, r_r = float(np.sqrt(np.trace(C_s))), float(np.sqrt(np.trace(C_r)))
    if not (r_s > 0 and r_r > 0):
        raise RegistrationError(f"degenerate mesh (RMS radius suspect {r_s}, reference {r_r})")
    Xs, Xr = (Vs - mu_s) / r_s, (Vr - mu_r) / r_r
    C_s, C_r = C_s / r_s**2, C_r / r_r**2
    diag = float(np.linalg.norm(Xr.max(axis=0) - Xr.min(axis=0)))
    target = _Target(Xr, Fr)

    rng = np.random.default_rng(seed)
    coarse = Xs[rng.choice(len(Xs), min(n_coarse, len(Xs)), replace=False)]
    fine = Xs[rng.choice(len(Xs), min(n_fine, len(Xs)), replace=False)]

    perms = _signed_permutations(allow_mirror)
    E_s, E_r = _proper_frame(C_s), _proper_frame(C_r)
    starts: list[tuple[str, str, np.ndarray]] = []  # (label, family, L)
    for label, P in perms:
        starts.append((f"pca[{label}]", "similarity", E_r @ P @ E_s.T))
    rot_rng = np.random.default_rng(12345)
    from_random = [(f"random-{i}", "similarity", E_r @ _random_rotation(rot_rng) @ E_s.T) for i in range(32)]
    starts += from_random

    def affine_starts():
        """Whitening starts (built only when the affine model is tried)."""
        out = []
        for tag in ("area", "vertex"):
            if tag == "area":
                Cs_, Cr_ = C_s, C_r
                Ps, Pr = _area_samples(Xs, Fs, rng), _area_samples(Xr, Fr, rng)
            else:
                Ps, Pr = Xs - Xs.mean(axis=0), Xr - Xr.mean(axis=0)
                Cs_, Cr_ = Ps.T @ Ps / len(Ps), Pr.T @ Pr / len(Pr)
            W_s, W_r_inv = _sym_power(Cs_, -0.5), _sym_power(Cr_, 0.5)
            G_s = _fourth_moment_frame(Ps @ W_s.T)
            G_r = _fourth_moment_frame(Pr @ np.linalg.inv(W_r_inv).T)
            for label, P in perms:
                out.append((f"whiten-{tag}[{label}]", "affine", W_r_inv @ G_r @ P @ G_s.T @ W_s))
        return out

    # cheap scoring of the starts on a small subsample (one batched KD-tree query per family)
    scoring_points = coarse[: min(n_score, len(coarse))]

    def score(candidates):
        Ls = np.stack([L for _, _, L in candidates])
        Y = np.einsum("kij,nj->kni", Ls, scoring_points)
        d, _ = target.coarse_tree.query(Y.reshape(-1, 3))
        return _trimmed_mean((d**2).reshape(len(candidates), -1), trim, axis=1)

    total_iterations = 0

    def refine(candidates, model, extra=()):
        nonlocal total_iterations
        best = None
        # pass 1: a few iterations from every start; pass 2: continue the best two
        survivors = []
        for label, L0, t0_ in [(label, L0, np.zeros(3)) for label, _, L0 in candidates] + list(extra):
            g0 = float(abs(np.linalg.det(L0)) ** (1 / 3))
            L, t, mse, its, _ = _icp(
                coarse,
                target,
                L0,
                t0_,
                model=model,
                trim=trim,
                iterations=6,
                level="coarse",
                tol=1e-7,
                scale_anchor=g0,
            )
            total_iterations += its
            survivors.append((mse, label, L, t, g0))
        survivors.sort(key=lambda item: item[0])
        for _, label, L0, t0_, g0 in survivors[:2]:
            L, t, mse, its, _ = _icp(
                coarse,
                target,
                L0,
                t0_,
                model=model,
                trim=trim,
                iterations=max(5, max_iterations // 2),
                level="coarse",
                tol=1e-7,
                scale_anchor=g0,
            )
            total_iterations += its
            if not _valid(L, allow_mirror, g0):
                continue
            mse = _plane_mse(coarse, target, L, t, trim)
            if best is None or mse < best[3]:
                best = (label, L, t, mse, g0)
        return best

    sim_scores = score(starts)
    sim_best = refine([starts[i] for i in np.argsort(sim_scores)[:n_refine]], "similarity")
    chosen_model, chosen = "similarity", sim_best
    sim_rel = np.sqrt(sim_best[3]) / diag if sim_best is not None else np.inf
    if allow_affine and sim_rel > affine_threshold:
        aff = affine_starts()
        aff_scores = score(aff)
        extra = [(sim_best[0] + "+affine", sim_best[1], sim_best[2])] if sim_best is not None else []
        aff_best = refine([aff[i] for i in np.argsort(aff_scores)[:n_refine]], "affine", extra)
        if aff_best is not None and (sim_best is None or aff_best[3] < 0.64 * sim_best[3]):
            chosen_model, chosen = "affine", aff_best
    if chosen is None:  # every refinement was rejected: keep the best-scoring start, flagged below
        i = int(np.argmin(sim_scores))
        chosen = (starts[i][0], starts[i][2], np.zeros(3), float(sim_scores[i]), 1.0)

    # the identity (the suspect was not moved) is tried too, and preferred on a tie: on shapes with
    # a continuous symmetry (a torus, a body of revolution) every rotation about the axis fits
    # equally well, and only the identity keeps the mark's samples where they were
    L_id = (r_s / r_r) * np.eye(3)
    t_id = (mu_s - mu_r) / r_r
    L_i, t_i, mse_i, its, _ = _icp(coarse, target, L_id, t_id, model="similarity", trim=trim,
                                   iterations=max(5, max_iterations // 2), level="coarse", tol=1e-7, scale_anchor=1.0)
    total_iterations += its
    # Near the noise floor (a residual the size of a watermark or a light attack) the other poses of
    # a symmetric shape fit only by fitting the mark's own displacement -- by 5 to 25 % on a marked
    # torus -- while a genuine motion leaves the identity's fit far above IDENTITY_RESIDUAL or far
    # worse than the moved pose's (twice the mark's misfit at the least).
    if _valid(L_i, allow_mirror, 1.0):
        mse_i = _plane_mse(coarse, target, L_i, t_i, trim)
        quiet = np.sqrt(mse_i) / diag < IDENTITY_RESIDUAL and mse_i <= IDENTITY_MSE_RATIO * chosen[3]
        if mse_i <= 1.05 * chosen[3] + 1e-18 or quiet:
            chosen_model, chosen = "similarity", ("identity", L_i, t_i, mse_i, 1.0)

    label, L, t, _, g0 = chosen
    # final polish on more points: KD-tree point-to-plane, then a few steps with exact closest points
    L, t, _, its, _ = _icp(
        fine,
        target,
        L,
        t,
        model=chosen_model,
        trim=trim,
        iterations=int(max_iterations),
        level="fine",
        scale_anchor=g0,
    )
    total_iterations += its
    L, t, mse, its, last_step = _icp(
        fine,
        target,
        L,
        t,
        model=chosen_model,
        trim=trim,
        iterations=8,
        level="exact",
        point_weight=0.005,
        scale_anchor=g0,
    )
    total_iterations += its
    valid = _valid(L, allow_mirror, g0)
    residual_rel = float(np.sqrt(mse) / diag)
    # a fit still creeping by more than a tenth of its residual is not settled, unless the residual is
    # already far below the threshold (dense suspects such as Loop-subdivided copies creep slowly)
    stable = last_step < 1e-6 + 0.1 * np.sqrt(mse) or residual_rel < 0.25 * converged_residual

    # reverse check: reference vertices onto the aligned suspect (point-to-plane at the nearest suspect
    # vertex), trimmed by 30 %: large when the suspect covers only part of the reference
    Ys = Xs @ L.T + t
    suspect_tree = cKDTree(Ys)
    # normals transform with the cofactor of L (for an area-weighted sum this is exact up to weights)
    suspect_normals = _vertex_normals(Xs, Fs, cross_s) @ np.linalg.inv(L)
    suspect_normals /= np.maximum(np.linalg.norm(suspect_normals, axis=1, keepdims=True), 1e-300)
    sub_r = Xr[rng.choice(len(Xr), min(len(fine), len(Xr)), replace=False)]
    _, J = suspect_tree.query(sub_r)
    d_rev = np.einsum("ij,ij->i", sub_r - Ys[J], suspect_normals[J])
    reverse_rel = float(np.sqrt(_trimmed_mean(d_rev**2, 0.3)) / diag)

    # back to original coordinates: x_r = mu_r + r_r (L (x - mu_s) / r_s + t)
    A = (r_r / r_s) * L
    b = mu_r + r_r * t - A @ mu_s
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = A, b
    scale_value = float(abs(np.linalg.det(A)) ** (1 / 3))
    if chosen_model == "similarity":
        kind = "rigid" if abs(scale_value - 1) <= 1e-4 else "similarity"
    else:
        kind = "affine"
    converged = bool(
        valid and residual_rel < converged_residual and reverse_rel < CONVERGED_REVERSE_RESIDUAL and stable
    )
    return Alignment(
        matrix=matrix,
        kind=kind,
        residual_rel=residual_rel,
        converged=converged,
        iterations=int(total_iterations),
        start=label,
        seconds=time.perf_counter() - t0,
        reverse_residual_rel=reverse_rel,
        scale=scale_value,
    )


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def _area_samples(X: np.ndarray, F: np.ndarray, rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """Area-weighted random points on the surface, centred on their mean."""
    a, b, c = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    p = area / area.sum() if area.sum() > 0 else None
    f = rng.choice(len(F), n, p=p)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    P = a[f] + u[:, None] * (b[f] - a[f]) + v[:, None] * (c[f] - a[f])
    return P - P.mean(axis=0)
