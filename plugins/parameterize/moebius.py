"""Canonical normalization of a spherical map: Möbius centring and a canonical rotation.

A spherical map is defined only up to the Möbius group of the sphere (rotations and "boosts").
:func:`moebius_center` removes the boosts: it applies the unique (up to rotation) Möbius transform
that puts the weighted centre of mass of the mapped vertices at the origin (Gu et al. 2004,
Kazhdan et al. 2012 "Möbius centring", Baumgartner-style iteration, here solved with Newton's method
on the 3 parameters of the boost). :func:`align_rotation` removes the rotation: it is the orthogonal
Procrustes rotation that best aligns the sphere positions with the centred input positions
(area-weighted), so the output turns with the input and is deterministic.
"""

from __future__ import annotations

import numpy as np

__all__ = ["moebius_center", "moebius_boost", "weighted_centroid", "align_rotation", "vertex_weights_from_faces"]


def moebius_boost(S: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The conformal automorphism of the unit ball mapping the origin to ``a`` (``|a| < 1``),
    restricted to the sphere.

    ``f_a(x) = ((1 - |a|^2) x + 2 (1 + <a, x>) a) / (1 + 2 <a, x> + |a|^2)`` for unit ``x``.

    Parameters
    ----------
    S : (n, 3) float64
        Unit vectors.
    a : (3,) float64
        Boost vector, ``|a| < 1``.

    Returns
    -------
    (n, 3) float64
        Unit vectors.
    """
    a = np.asarray(a, dtype=float)
    aa = float(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    # S @ a written out: a BLAS call here would wake its worker threads on every Newton step
    ax = S[:, 0] * a[0] + S[:, 1] * a[1] + S[:, 2] * a[2]
    out = ((1.0 - aa) * S + (2.0 * (1.0 + ax))[:, None] * a[None, :]) / (1.0 + 2.0 * ax + aa)[:, None]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def vertex_weights_from_faces(F: np.ndarray, n: int, face_weights: np.ndarray) -> np.ndarray:
    """Spread per-face weights to vertices (a third to each corner), shape ``(n,)``."""
    w = np.zeros(n)
    np.add.at(w, F.ravel(), np.repeat(np.asarray(face_weights, float) / 3.0, 3))
    return w


def _weighted_gram(S: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_i w_i S_i S_i^T`` (3, 3), by column products (``(S * w).T @ S`` is a BLAS call, which
    wakes its worker threads: slow on a loaded two-core machine, and this runs every Newton step)."""
    cols = [S[:, k] for k in range(3)]
    weighted = [w * c for c in cols]
    G = np.empty((3, 3))
    for j in range(3):
        for k in range(j, 3):
            G[j, k] = G[k, j] = float((weighted[j] * cols[k]).sum())
    return G


def weighted_centroid(S: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_i w_i S_i / sum_i w_i``, shape ``(3,)``."""
    return (w[:, None] * S).sum(axis=0) / w.sum()


def _resolve_weights(S, F, weights):
    n = len(S)
    if weights is None:
        return vertex_weights_from_faces(F, n, np.ones(len(F)))
    w = np.asarray(weights, dtype=float)
    if w.shape == (len(F),) and len(F) != n:
        return vertex_weights_from_faces(F, n, w)
    if w.shape == (n,):
        return w
    if w.shape == (len(F),):
        return vertex_weights_from_faces(F, n, w)
    raise ValueError(f"weights must be per vertex ({n},) or per face ({len(F)},), got {w.shape}")


def moebius_center(
    S: np.ndarray, F: np.ndarray, *, weights: np.ndarray | None = None, tol: float = 1e-12,
    max_iterations: int = 100,
) -> np.ndarray:
    """Möbius-normalize a spherical map so that its weighted centre of mass is the origin.

    Newton iteration on the boost ``a``: the centroid ``c(a)`` of ``f_a(S)`` has Jacobian
    ``2 sum_i w_i (I - S_i S_i^T) / sum_i w_i`` at ``a = 0``; each step composes the current map
    with ``f_a``, ``a = -J^{-1} c`` (shortened until ``|c|`` decreases). The result is unique up
    to a rotation; the rotation is left as it is (see :func:`align_rotation`). The function is
    idempotent: when ``|c| <= tol`` the input is returned unchanged (renormalized).

    Parameters
    ----------
    S : (n, 3) float64
        Sphere positions (normalized on entry).
    F : (m, 3) int64
        Triangles (used to spread face weights to vertices).
    weights : (m,) or (n,) float64, optional
        Per-face masses (e.g. the surface face areas: the area-weighted centre of mass of the
        surface pushed onto the sphere) or per-vertex masses. Default: uniform per-face weights.
    tol : float
        Stop when ``|c| <= tol``.
    max_iterations : int
        Newton steps at most.

    Returns
    -------
    (n, 3) float64
        Unit vectors with weighted centroid ``|c| <= tol`` (when reachable).
    """
    S = np.asarray(S, dtype=float)
    if S.ndim != 2 or S.shape[1] != 3:
        raise ValueError(f"S must be (n, 3), got {S.shape}")
    norms = np.linalg.norm(S, axis=1, keepdims=True)
    if (norms <= 0).any():
        raise ValueError("S has zero vectors; expected points on the unit sphere")
    S = S / norms
    F = np.asarray(F, dtype=np.int64)
    w = _resolve_weights(S, F, weights)
    if not (w >= 0).all() or w.sum() <= 0:
        raise ValueError("weights must be non-negative with a positive sum")
    c = weighted_centroid(S, w)
    for _ in range(max_iterations):
        cn = float(np.linalg.norm(c))
        if cn <= tol:
            break
        J = 2.0 * (np.eye(3) - _weighted_gram(S, w) / w.sum())
        try:
            a = -np.linalg.solve(J + 1e-14 * np.eye(3), c)
        except np.linalg.LinAlgError:
            a = -c
        na = float(np.linalg.norm(a))
        if na > 0.9:
            a *= 0.9 / na
        for _ in range(40):
            S_new = moebius_boost(S, a)
            c_new = weighted_centroid(S_new, w)
            if np.linalg.norm(c_new) < cn:
                break
            a *= 0.5
        else:
            break
        S, c = S_new, c_new
    return S


def align_rotation(S: np.ndarray, V: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotate the map canonically: the proper rotation ``R`` minimizing
    ``sum_i w_i |R S_i - (V_i - c)|^2`` (Kabsch), ``c`` the weighted centroid of ``V``.

    The sphere then "looks like" the input (its directions follow the shape), and rotating the
    input rotates the output the same way. Shapes with rotational symmetry leave ``R`` ill-defined
    only within that symmetry.

    Returns
    -------
    S_rotated : (n, 3) float64
    R : (3, 3) float64
    """
    w = np.ones(len(S)) if weights is None else np.asarray(weights, float)
    c = weighted_centroid(V, w)
    H = (w[:, None] * (V - c)).T @ S  # sum w D S^T
    U, _, Wt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Wt)) or 1.0
    R = U @ np.diag([1.0, 1.0, d]) @ Wt
    return S @ R.T, R
