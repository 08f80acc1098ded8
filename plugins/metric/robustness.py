"""Robustness metrics on bit strings: bit error rate (paper eq. 4.2), survival rate (eq. 4.3) and the
detection p-value of a match count.

Bits are given as sequences of ``0``/``1`` (``bool`` is accepted). In an *extracted* sequence the value
``-1`` marks an erased bit (one the extractor could not decode); it always counts as an error.
"""

from __future__ import annotations

import numpy as np
from scipy.special import betainc

__all__ = ["bit_errors", "bit_error_rate", "survival_rate", "detection_p_value", "as_bits"]


def as_bits(bits, *, name: str = "bits", erasures: bool = False) -> np.ndarray:
    """Check and convert a bit sequence to a ``(n,) int8`` array.

    Parameters
    ----------
    bits : (n,) array_like of {0, 1} (or bool); with ``erasures=True`` also -1
        The bits.
    name : str
        Used in error messages.
    erasures : bool
        Whether ``-1`` (an erased bit) is allowed.

    Raises
    ------
    ValueError
        When the input is not one-dimensional or holds other values.
    """
    a = np.asarray(bits)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of bits, got an array of shape {a.shape}")
    if a.dtype == bool:
        return a.astype(np.int8)
    if a.size == 0:
        return a.astype(np.int8)
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"{name} must hold numbers 0/1, got dtype {a.dtype}")
    allowed = (-1, 0, 1) if erasures else (0, 1)
    ok = np.isin(a, allowed)
    if not ok.all():
        bad = a[~ok][:5].tolist()
        raise ValueError(f"{name} must hold only {allowed}, got e.g. {bad}")
    return a.astype(np.int8)


def bit_errors(bits_in, bits_out) -> int:
    """Number of positions where the extracted bits differ from the embedded ones.

    Parameters
    ----------
    bits_in : (n,) array_like of {0, 1}
        Embedded bits.
    bits_out : (n,) array_like of {0, 1, -1}
        Extracted bits; ``-1`` (erased / undecoded) counts as an error.

    Raises
    ------
    ValueError
        When the lengths differ or the values are not bits.
    """
    a = as_bits(bits_in, name="bits_in")
    b = as_bits(bits_out, name="bits_out", erasures=True)
    if a.shape != b.shape:
        raise ValueError(f"bits_in and bits_out must have the same length, got {a.size} and {b.size}")
    return int(np.count_nonzero(a != b))


def bit_error_rate(bits_in, bits_out) -> float:
    """Bit error rate, paper eq. (4.2): ``count(bits_in XOR bits_out) / len(bits_in)``.

    Parameters
    ----------
    bits_in : (n,) array_like of {0, 1}
        Embedded bits.
    bits_out : (n,) array_like of {0, 1, -1}
        Extracted bits; ``-1`` (erased / undecoded) counts as an error.

    Returns
    -------
    float
        In ``[0, 1]``.

    Raises
    ------
    ValueError
        When the lengths differ, the sequences are empty or the values are not bits.
    """
    errors = bit_errors(bits_in, bits_out)
    n = len(np.asarray(bits_in))
    if n == 0:
        raise ValueError("bit_error_rate needs at least one bit, got empty sequences")
    return errors / n


def survival_rate(bits_in, bits_out) -> float:
    """Survival rate, paper eq. (4.3): ``1 - BER``."""
    return 1.0 - bit_error_rate(bits_in, bits_out)


def detection_p_value(bit_errors: int, bits: int) -> float:
    """Probability that an unmarked model matches at least ``bits - bit_errors`` of ``bits`` bits.

    Under the null hypothesis (the suspect carries no mark, or another key's mark) every extracted bit
    agrees with the embedded one independently with probability 1/2, so the number of agreements is
    Binomial(bits, 1/2); the p-value is its upper tail ``P(X >= bits - bit_errors)``. Erased bits are
    counted as errors, which only makes the p-value larger (conservative).

    Raises
    ------
    ValueError
        When ``bits < 1`` or ``bit_errors`` is outside ``0..bits``.
    """
    bits = int(bits)
    bit_errors = int(bit_errors)
    if bits < 1:
        raise ValueError(f"bits must be >= 1, got {bits}")
    if not 0 <= bit_errors <= bits:
        raise ValueError(f"bit_errors must be in 0..{bits}, got {bit_errors}")
    matches = bits - bit_errors
    if matches == 0:
        return 1.0
    # P(X >= k) for X ~ Bin(n, 1/2) is the regularized incomplete beta I_{1/2}(k, n - k + 1).
    return float(betainc(matches, bits - matches + 1, 0.5))
