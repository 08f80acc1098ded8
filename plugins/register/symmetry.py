"""Rotational self-symmetries of a reference surface, for reading symmetric shapes in every pose.

A cube-like or rotationally symmetric reference fits a suspect equally well in several poses; geometry
cannot tell them apart, only the watermark can. :func:`reference_symmetries` finds the rotations ``S``
about the reference's area centroid with ``S(reference) ~ reference``: starts from the principal frame's
signed permutations (and seeded random rotations when principal moments are nearly equal, since the
frame is then arbitrary), a cheap nearest-vertex score, and a short ICP of the reference onto itself
for the starts that score within noise. Plain functions on arrays.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.register.poses import principal_frame, random_rotation, signed_permutations
from meshmark.plugins.register.trimmed import ReferenceSurface, trimmed_icp, trimmed_mean

__all__ = ["reference_symmetries", "rotation_angle"]


def rotation_angle(R: np.ndarray) -> float:
    """Angle in radians of the rotation ``R`` (3, 3)."""
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))


def _nearly_equal_moments(C: np.ndarray, gap: float) -> bool:
    w = np.sort(np.linalg.eigvalsh(C))
    return bool(np.any(np.diff(w) <= gap * max(float(w[-1]), 1e-300)))


def reference_symmetries(
    target: ReferenceSurface,
    C: np.ndarray,
    diag: float,
    *,
    residual: float,
    trim: float = 0.1,
    moment_gap: float = 0.05,
    n_random: int = 32,
    seed: int = 12345,
    n_points: int = 400,
    score_factor: float = 4.0,
    score_cutoff: float = 0.02,
    max_refined: int = 6,
    iterations: int = 10,
    distinct_angle: float = 0.05,
    max_symmetries: int = 23,
) -> list[tuple[np.ndarray, float]]:
    """Non-identity rotations mapping the normalized reference onto itself.

    Parameters
    ----------
    target : ReferenceSurface
        The reference in its normalized frame (area centroid at the origin).
    C : (3, 3) float64
        Its normalized surface covariance.
    diag : float
        Its bounding-box diagonal (residuals are relative to it).
    residual : float
        A rotation is a symmetry when the trimmed RMS distance of the rotated reference points to the
        reference surface is below ``residual * diag``.
    trim : float
        Trim of the residual (the worst correspondences ignored).
    moment_gap : float
        Principal moments closer than this (relative to the largest) make the principal frame arbitrary:
        ``n_random`` seeded random rotations (``seed``) are tried as well.
    n_points : int
        Reference points (every k-th coarse vertex) used to score and refine.
    score_factor : float
        Frame starts whose trimmed RMS point-to-plane distance (at the nearest reference vertex) is below
        ``score_factor * residual * diag`` are refined, and the ``max_refined`` best random starts.
    score_cutoff : float
        Points farther than this (× ``diag``) from every reference vertex count as this far in the score.
    iterations : int
        ICP iterations per refined start.
    distinct_angle : float
        Rotations closer than this angle (radians) to the identity or to a symmetry already found are
        the same pose.
    max_symmetries : int
        At most this many symmetries are returned (products of the ones found fill the group up to it;
        23 is the octahedral group of a cube without the identity).

    Returns
    -------
    list of ((3, 3) float64, float)
        Each symmetry rotation and its relative residual, best first.
    """
    E = principal_frame(C)
    frame = [E @ P @ E.T for _, P in signed_permutations(False)[1:]]
    extra = []
    if _nearly_equal_moments(C, moment_gap):
        rng = np.random.default_rng(seed)
        extra = [random_rotation(rng) for _ in range(n_random)]
    points = target.coarse_points[:: max(1, len(target.coarse_points) // n_points)]
    Ls = np.stack(frame + extra)
    Y = np.einsum("kij,nj->kni", Ls, points).reshape(-1, 3)
    # far points end the KD-tree search early (a rotated asymmetric shape is far from itself) and count
    # as ``cutoff``; near ones count by their point-to-plane distance at the nearest vertex
    cutoff = score_cutoff * diag
    dist, index = target.tree.query(Y, distance_upper_bound=cutoff)
    near = np.isfinite(dist)
    d_plane = np.full(len(Y), cutoff)
    d_plane[near] = np.einsum("ij,ij->i", Y[near] - target.X[index[near]], target.normals[index[near]])
    scores = np.sqrt(trimmed_mean((d_plane**2).reshape(len(Ls), -1), trim, axis=1)) / diag
    # frame starts are refined when they already fit; random starts (the frame is arbitrary) the best ones
    order = [i for i in range(len(frame)) if scores[i] < score_factor * residual]
    order += [len(frame) + int(i) for i in np.argsort(scores[len(frame):])[:max_refined]]
    found: list[tuple[np.ndarray, float]] = []
    for i in order:
        L, t, _, _, _ = trimmed_icp(points, target, Ls[i], np.zeros(3), model="similarity", trim=trim,
                                    iterations=iterations, level="fine", tol=1e-9, scale_anchor=1.0)
        U, _, Wt = np.linalg.svd(L)
        R = U @ Wt
        rel = float(np.sqrt(trimmed_mean(target.surface_sqdist(points @ R.T), trim)) / diag)
        if rel >= residual or np.linalg.det(R) <= 0 or rotation_angle(R) < distinct_angle:
            continue
        if np.linalg.norm(t) > residual * diag * 10:  # a symmetry keeps the area centroid fixed
            continue
        if any(rotation_angle(R @ S.T) < distinct_angle for S, _ in found):
            continue
        found.append((R, rel))
    found = _group_closure(found, target, points, diag, residual, trim, distinct_angle, max_symmetries)
    found.sort(key=lambda item: item[1])
    return found


def _group_closure(found, target, points, diag, residual, trim, distinct_angle, max_symmetries):
    """Add the products of the symmetries found (a symmetry group is closed under composition), each
    checked against the surface, until nothing new appears or ``max_symmetries`` are known."""
    frontier = list(found)
    while frontier and len(found) < max_symmetries:
        new = []
        for (A, _), (B, _) in ((a, b) for a in frontier for b in found):
            R = A @ B
            if rotation_angle(R) < distinct_angle:
                continue
            if any(rotation_angle(R @ S.T) < distinct_angle for S, _ in found + new):
                continue
            rel = float(np.sqrt(trimmed_mean(target.surface_sqdist(points @ R.T), trim)) / diag)
            if rel < residual:
                new.append((R, rel))
            if len(found) + len(new) >= max_symmetries:
                break
        found = found + new
        frontier = new
    return found[:max_symmetries]
