"""Similarity and affine attacks: translation, rotation, scaling, random similarity.

All transforms act about the coordinate origin (as the paper's attacks do: "translation (x+20, y-5, z-13)",
"rotation (x 30 degrees and z 60 degrees)", "scale (x 0.6, y 2, z 3)"); connectivity is returned unchanged
(a copy).
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.geometry import random_rotation
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = ["translate", "rotate", "scale", "random_similarity", "rotation_matrix", "random_rotation"]


def _vector3(value, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 3 finite numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"{what} must be 3 finite numbers, got {value!r}")
    return arr


def translate(V, F, offset) -> tuple[np.ndarray, np.ndarray]:
    """Translate every vertex by ``offset``.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    offset : (3,) float
        Added to every vertex, e.g. ``(20, -5, -13)`` for the paper's "x+20, y-5, z-13".

    Returns
    -------
    V2 : (n, 3) float64
    F2 : (m, 3) int64
    """
    V, F = as_mesh_arrays(V, F)
    return V + _vector3(offset, "offset"), F.copy()


def rotation_matrix(angles_deg) -> np.ndarray:
    """Rotation by ``angles_deg = (x, y, z)`` degrees about the fixed x, then y, then z axis.

    The result is ``Rz @ Ry @ Rx`` (extrinsic x-y-z order): a point is first rotated about the x axis,
    then about the (fixed) y axis, then about the (fixed) z axis. Positive angles are counter-clockwise
    looking down the axis towards the origin (right-hand rule). The paper's "x 30 degrees and z 60
    degrees" is ``(30, 0, 60)``.

    Returns
    -------
    R : (3, 3) float64
        Proper rotation (``det R = 1``).
    """
    ax, ay, az = np.deg2rad(_vector3(angles_deg, "angles_deg"))
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rotate(V, F, angles_deg=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Rotate about the origin by ``angles_deg = (x, y, z)`` degrees, x first, then y, then z.

    See :func:`rotation_matrix` for the convention. ``(0, 30, 0)`` is the paper's "rotation (y 30
    degrees)", ``(30, 0, 60)`` its "rotation (x 30 degrees and z 60 degrees)".
    """
    V, F = as_mesh_arrays(V, F)
    return V @ rotation_matrix(angles_deg).T, F.copy()


def scale(V, F, factors) -> tuple[np.ndarray, np.ndarray]:
    """Scale about the origin, uniformly (one number) or per axis (three numbers).

    Parameters
    ----------
    factors : float or (3,) float
        Non-zero finite factors; negative factors mirror.
    """
    V, F = as_mesh_arrays(V, F)
    try:
        arr = np.asarray(factors, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"factors must be one or three finite non-zero numbers, got {factors!r}") from None
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or not np.isfinite(arr).all() or np.any(arr == 0):
        raise ValueError(f"factors must be one or three finite non-zero numbers, got {factors!r}")
    return V * arr, F.copy()


def random_similarity(V, F, seed: int = 0, *, max_log10_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Random rotation (uniform on SO(3)), uniform scale and translation, deterministic under ``seed``.

    The scale is ``10**u`` with ``u`` uniform in ``[-max_log10_scale, max_log10_scale]``; the translation
    is Gaussian with standard deviation 10 bounding-box diagonals (so the mesh usually lands far away).
    Applied as ``x -> s R x + t``.
    """
    V, F = as_mesh_arrays(V, F)
    rng = np.random.default_rng(seed)
    R = random_rotation(rng)
    s = 10.0 ** rng.uniform(-max_log10_scale, max_log10_scale)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if len(V) else 1.0
    t = rng.standard_normal(3) * 10.0 * diag
    return s * (V @ R.T) + t, F.copy()
