"""Initial poses for registration: closed-form surface moments, principal frames, and the candidate
linear maps between two normalized surfaces (PCA permutations / signs, seeded random rotations,
whitening + fourth-moment frames), plus the rotational self-symmetries of a reference.

Plain functions on arrays; :func:`meshmark.plugins.register.icp.align` drives them.
"""

from __future__ import annotations

import itertools

import numpy as np
from meshmark.plugins.geometry import random_rotation, triangle_areas

__all__ = [
    "surface_moments",
    "principal_frame",
    "signed_permutations",
    "pca_starts",
    "random_starts",
    "whitening_starts",
    "random_rotation",
    "area_samples",
]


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


def signed_permutations(allow_mirror: bool) -> list[tuple[str, np.ndarray]]:
    """The 24 signed permutation matrices of determinant +1 (48 with ``allow_mirror``), labelled
    ``"+1+2+3"`` style (the identity first)."""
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


def principal_frame(C: np.ndarray) -> np.ndarray:
    """Eigenvectors of a symmetric ``(3, 3)`` matrix as columns, major axis first, determinant +1."""
    _, E = np.linalg.eigh(C)
    E = E[:, ::-1].copy()  # major axis first
    if np.linalg.det(E) < 0:
        E[:, 2] = -E[:, 2]
    return E


def symmetric_power(C: np.ndarray, power: float) -> np.ndarray:
    """``C ** power`` of a symmetric positive semi-definite matrix (eigenvalues floored at 1e-12 max)."""
    w, E = np.linalg.eigh(C)
    w = np.maximum(w, 1e-12 * max(w.max(), 1e-300))
    return (E * w**power) @ E.T


def fourth_moment_frame(Y: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Principal frame of ``E[|y|^2 y y^T]`` (distinguishes axes of whitened point sets)."""
    r2 = np.einsum("ij,ij->i", Y, Y)
    w = r2 if weights is None else r2 * weights
    M = (Y * w[:, None]).T @ Y / max(float(w.sum()), 1e-300)
    return principal_frame(M)


def area_samples(X: np.ndarray, F: np.ndarray, rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """Area-weighted random points on the surface, centred on their mean."""
    a, b, c = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    area = triangle_areas(X, F)
    p = area / area.sum() if area.sum() > 0 else None
    f = rng.choice(len(F), n, p=p)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    P = a[f] + u[:, None] * (b[f] - a[f]) + v[:, None] * (c[f] - a[f])
    return P - P.mean(axis=0)


def pca_starts(E_s: np.ndarray, E_r: np.ndarray, perms) -> list[tuple[str, str, np.ndarray]]:
    """``(label, model, L)`` mapping the suspect's principal frame onto each signed permutation of the
    reference's, at unit scale."""
    return [(f"pca[{label}]", "similarity", E_r @ P @ E_s.T) for label, P in perms]


def random_starts(E_s: np.ndarray, E_r: np.ndarray, count: int, seed: int) -> list[tuple[str, str, np.ndarray]]:
    """``count`` seeded random rotations between the principal frames (nearly degenerate axes)."""
    rng = np.random.default_rng(seed)
    return [(f"random-{i}", "similarity", E_r @ random_rotation(rng) @ E_s.T) for i in range(count)]


def whitening_starts(Xs, Fs, Xr, Fr, C_s, C_r, perms, rng, n_samples: int = 4000):
    """Affine starts: both surfaces whitened by their covariance, the rotation between the whitened frames
    from their fourth-moment frames, with every signed permutation; from area samples (``whiten-area``,
    drawn from ``rng``) and from vertex moments (``whiten-vertex``, exact for an affine image with the same
    vertices). Returns ``(label, "affine", L)`` triples."""
    out = []
    for tag in ("area", "vertex"):
        if tag == "area":
            Cs_, Cr_ = C_s, C_r
            Ps, Pr = area_samples(Xs, Fs, rng, n_samples), area_samples(Xr, Fr, rng, n_samples)
        else:
            Ps, Pr = Xs - Xs.mean(axis=0), Xr - Xr.mean(axis=0)
            Cs_, Cr_ = Ps.T @ Ps / len(Ps), Pr.T @ Pr / len(Pr)
        W_s, W_r_inv = symmetric_power(Cs_, -0.5), symmetric_power(Cr_, 0.5)
        G_s = fourth_moment_frame(Ps @ W_s.T)
        G_r = fourth_moment_frame(Pr @ np.linalg.inv(W_r_inv).T)
        for label, P in perms:
            out.append((f"whiten-{tag}[{label}]", "affine", W_r_inv @ G_r @ P @ G_s.T @ W_s))
    return out
