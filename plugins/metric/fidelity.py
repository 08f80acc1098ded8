"""Vertex-wise fidelity of a compressed or watermarked mesh: the paper's MSE (eq. 2.6), its "vertex
signal to noise ratio" (section 2.4, Table 2.1), a proper SNR in decibels, and the compression ratio.

Reading of the paper:

* Eq. (2.6) writes ``MSE = Σ_i Σ_j [X_ij - X'_ij]``: no square and no mean, so as printed the signed
  differences would cancel. :func:`mse_sum` reads it as the **sum of squared differences** over all
  vertices and coordinates (still no mean, as the paper's formula has no ``1/N``).
* The paper's "Signal to Noise Ratio" is ``1/N Σ_i [(X'-X)² + (Y'-Y)² + (Z'-Z)²]``: a mean squared
  vertex error, not a ratio of signal to noise. :func:`paper_vertex_snr` computes exactly that
  quantity (lower is better); :func:`vertex_snr` is a real SNR in dB (higher is better).
"""

from __future__ import annotations

import math

import numpy as np
from meshmark.plugins.metric.distance import corresponding_vertices

__all__ = ["mse_sum", "mean_squared_error", "paper_vertex_snr", "vertex_snr", "compression_ratio"]


def mse_sum(V, V2) -> float:
    """Paper eq. (2.6) read as a sum of squared differences: ``Σ_i Σ_j (X_ij - X'_ij)²``.

    The paper's formula omits the square (and has no mean); see the module notes.

    Parameters
    ----------
    V, V2 : (n, 3) float
        Original and modified vertices, corresponding row by row.

    Raises
    ------
    ValueError
        When the counts differ.
    """
    V, V2 = corresponding_vertices(V, V2)
    d = V2 - V
    return float(np.einsum("ij,ij->", d, d))


def mean_squared_error(V, V2) -> float:
    """Mean over vertices of the squared displacement, ``1/N Σ_i ||v'_i - v_i||²``."""
    V, V2 = corresponding_vertices(V, V2)
    if V.shape[0] == 0:
        raise ValueError("mean_squared_error needs at least one vertex, got 0")
    return mse_sum(V, V2) / V.shape[0]


def paper_vertex_snr(V, V2) -> float:
    """The paper's "vertex signal to noise ratio" (section 2.4): ``1/N Σ_i ||v'_i - v_i||²``.

    Despite its name this is a mean squared vertex error (it is :func:`mean_squared_error`); it is kept
    under the paper's name so tables can be compared with Table 2.1. Prefer :func:`vertex_snr`.
    """
    return mean_squared_error(V, V2)


def vertex_snr(V, V2) -> float:
    """Signal to noise ratio of the vertex positions, in decibels.

    ``10 log10( Σ_i ||v_i - c||² / Σ_i ||v_i - v'_i||² )`` with ``c`` the centroid of the original
    vertices ``V``: the signal is the shape's spread about its centre, the noise the displacement.

    Returns
    -------
    float
        ``inf`` when the meshes are identical.

    Raises
    ------
    ValueError
        When the counts differ or ``V`` has no spread.
    """
    V, V2 = corresponding_vertices(V, V2)
    if V.shape[0] == 0:
        raise ValueError("vertex_snr needs at least one vertex, got 0")
    c = V.mean(axis=0)
    signal = float(np.einsum("ij,ij->", V - c, V - c))
    if signal <= 0:
        raise ValueError("vertex_snr needs a reference with spread (all vertices coincide)")
    noise = mse_sum(V, V2)
    if noise == 0:
        return math.inf
    return 10.0 * math.log10(signal / noise)


def compression_ratio(original_bytes, compressed_bytes) -> float:
    """``size of original / size of compressed`` (paper section 2.4).

    Raises
    ------
    ValueError
        When a size is not a positive number.
    """
    for name, value in (("original_bytes", original_bytes), ("compressed_bytes", compressed_bytes)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name} must be a number of bytes, got {type(value).__name__}")
        if not value > 0 or not math.isfinite(value):
            raise ValueError(f"{name} must be positive and finite, got {value}")
    return float(original_bytes) / float(compressed_bytes)
