"""Detection statistics: is the keyed mark present, and how surprising is the score?

The test is a self-normalized signed correlation. With chip signs ``s`` (from the key), per-chip
measurements ``d`` (suspect minus reference, projected as the embedder modulated) and weights
``w``,

.. math::  Z = \\frac{\\sum_i w_i s_i d_i}{\\sqrt{\\sum_i (w_i s_i d_i)^2}} .

Under the null hypothesis — the signs are independent fair ±1 variables, independent of the
measurements, as for an unmarked mesh or a wrong key — ``Z`` given ``d`` is a normalized
Rademacher sum: mean 0, variance 1 and close to N(0, 1) whatever the distribution or
correlation of ``d`` (heavy tails, spatial correlation), as long as no few terms dominate. The
reported one-sided ``p = Φ(-Z)``. Its tail never exceeds Pinelis' bound
``P(Z ≥ z) ≤ (2e³/9) Φ(-z) ≈ 4.46 Φ(-z)`` for any weights, which is returned too as a rigorous
(conservative) false-alarm bound.

The statistic needs signs the measurement does not depend on: pilot chips (known bits), or the
chip signs times known coded bits. Correlating with bits decoded from the same measurements is
biased and must not be fed in.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.special import log_ndtr, ndtr

__all__ = ["DEFAULT_THRESHOLD", "PINELIS_CONSTANT", "Detection", "correlation_statistic", "decide",
           "bit_error_rate"]

DEFAULT_THRESHOLD = 1e-6
PINELIS_CONSTANT = 2.0 * math.e**3 / 9.0
_LN10 = math.log(10.0)


class Detection(NamedTuple):
    """Result of :func:`correlation_statistic`.

    Attributes
    ----------
    z : float
        The self-normalized correlation (0 when there is nothing to correlate).
    p_value : float
        One-sided ``Φ(-z)``; may underflow to 0 for z > 38, see ``log10_p``.
    log10_p : float
        ``log10 Φ(-z)`` computed without underflow.
    log10_p_bound : float
        ``log10 min(1, 4.46 Φ(-z))``: a rigorous upper bound on the null tail.
    n : int
        Number of chips with a non-zero term.
    """

    z: float
    p_value: float
    log10_p: float
    log10_p_bound: float
    n: int


def _vector(x, name: str, n: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if n is not None and a.size != n:
        raise ValueError(f"{name} must have {n} entries like chips_signs, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN/Inf); drop or zero-weight missing chips")
    return a


def correlation_statistic(chips_signs, measurements, weights=None) -> Detection:
    """Self-normalized correlation of keyed signs with measurements, and its p-value.

    Parameters
    ----------
    chips_signs : (n,) float
        The keyed ±1 chip signs (0 to leave a chip out).
    measurements : (n,) float
        Per-chip measurements.
    weights : (n,) float, optional
        Per-chip weights (e.g. the measured round-trip gain); ones by default.

    Returns
    -------
    Detection
        ``(z, p_value, log10_p, log10_p_bound, n)``; ``z = 0``, ``p = 1`` when n = 0 or every
        term is zero.
    """
    s = _vector(chips_signs, "chips_signs")
    d = _vector(measurements, "measurements", s.size)
    w = np.ones_like(s) if weights is None else _vector(weights, "weights", s.size)
    terms = w * s * d
    n = int(np.count_nonzero(terms))
    scale = np.max(np.abs(terms)) if terms.size else 0.0
    if n == 0 or scale == 0.0:
        return Detection(0.0, 1.0, 0.0, 0.0, 0)
    t = terms / scale
    z = float(np.sum(t) / math.sqrt(float(np.sum(t * t))))
    log_p = float(log_ndtr(-z))
    log10_p = log_p / _LN10
    log10_bound = min(0.0, log10_p + math.log10(PINELIS_CONSTANT))
    return Detection(z, float(ndtr(-z)), log10_p, log10_bound, n)


def decide(p_value: float, threshold: float = DEFAULT_THRESHOLD) -> bool:
    """The verdict: ``True`` (mark detected) when ``p_value < threshold``."""
    if not (isinstance(threshold, (int, float, np.floating)) and 0.0 < float(threshold) < 1.0):
        raise ValueError(f"threshold must be a probability in (0, 1), got {threshold!r}")
    p = float(p_value)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p_value must be in [0, 1], got {p_value!r}")
    return p < float(threshold)


def bit_error_rate(reference_bits, decoded_bits) -> float:
    """Fraction of positions where two equally long 0/1 arrays differ (0 for empty arrays)."""
    a = np.asarray(reference_bits)
    b = np.asarray(decoded_bits)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"bit arrays must be 1-D of equal length, got shapes {a.shape} and {b.shape}")
    return float(np.mean(a != b)) if a.size else 0.0
