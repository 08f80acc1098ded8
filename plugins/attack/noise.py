"""Geometry attacks of the benchmark of Wang, Lavoue, Denis and Baskurt (SMI 2010): additive uniform noise,
uniform Laplacian smoothing, coordinate quantization."""

from __future__ import annotations

import numpy as np
from meshmark.plugins.geometry import umbrella_operator
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = ["uniform_noise", "laplacian_smooth", "quantize"]


def uniform_noise(V, F, intensity: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Add independent uniform noise to every coordinate.

    The amplitude is ``a = intensity * mean_i |v_i - c|`` with ``c`` the vertex centroid; each coordinate
    of each vertex gets an independent draw from ``U[-a, a]`` (as in the benchmark's implementation,
    where ``intensity`` is e.g. 0.001, 0.003, 0.005).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    intensity : float
        Non-negative relative amplitude.
    seed : int
    """
    V, F = as_mesh_arrays(V, F)
    if not np.isfinite(intensity) or intensity < 0:
        raise ValueError(f"intensity must be a finite number >= 0, got {intensity!r}")
    if len(V) == 0:
        return V.copy(), F.copy()
    amplitude = intensity * float(np.linalg.norm(V - V.mean(axis=0), axis=1).mean())
    rng = np.random.default_rng(seed)
    return V + rng.uniform(-amplitude, amplitude, size=V.shape), F.copy()


def laplacian_smooth(V, F, iterations: int = 10, lambda_: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Uniform-weight Laplacian smoothing: ``iterations`` times ``V += lambda_ * (mean of neighbours - V)``.

    Vertices with no neighbours stay put.

    Parameters
    ----------
    iterations : int
        Number of explicit steps (>= 0); the benchmark uses 10, 30, 50 with ``lambda_ = 0.1``.
    lambda_ : float
        Step in ``(0, 1]``.
    """
    V, F = as_mesh_arrays(V, F)
    if int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    if not (0 < lambda_ <= 1):
        raise ValueError(f"lambda_ must be in (0, 1], got {lambda_!r}")
    W, has = umbrella_operator(F, len(V))
    out = V.copy()
    for _ in range(int(iterations)):
        step = W @ out - out
        step[~has] = 0.0
        out = out + lambda_ * step
    return out, F.copy()


def quantize(V, F, bits: int) -> tuple[np.ndarray, np.ndarray]:
    """Quantize each coordinate on the bounding box into ``2**bits`` levels.

    Axis ``k`` spans ``[lo_k, hi_k]``; it is cut into ``2**bits`` equal cells and every coordinate is
    replaced by the centre of its cell (``lo + (q + 0.5) * (hi - lo) / 2**bits`` with
    ``q = min(floor((x - lo) / (hi - lo) * 2**bits), 2**bits - 1)``). So each axis holds at most
    ``2**bits`` distinct values, and the error is at most half a cell. A flat axis (``hi == lo``) is
    left unchanged.

    Parameters
    ----------
    bits : int
        In 1..30.
    """
    V, F = as_mesh_arrays(V, F)
    if int(bits) != bits or not 1 <= bits <= 30:
        raise ValueError(f"bits must be an integer in 1..30, got {bits!r}")
    if len(V) == 0:
        return V.copy(), F.copy()
    levels = 2 ** int(bits)
    lo, hi = V.min(axis=0), V.max(axis=0)
    span = hi - lo
    flat = span <= 0
    safe = np.where(flat, 1.0, span)
    q = np.clip(np.floor((V - lo) / safe * levels), 0, levels - 1)
    out = lo + (q + 0.5) * safe / levels
    out[:, flat] = V[:, flat]
    return out, F.copy()
