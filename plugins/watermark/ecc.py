"""Error-correcting code for the payload: CRC, a rate-1/2 convolutional code and soft Viterbi.

Conventions
-----------
* Bits are ``uint8`` arrays of 0/1, most significant bit first where bits form numbers.
* Soft values (log-likelihood ratios, LLR) are **positive for bit 0** and negative for bit 1
  (``llr = log P(0) / P(1)``); a BPSK channel sending ``+1`` for 0 and ``-1`` for 1 gives
  ``llr ∝ received``. ``0`` is an erasure (no information).
* CRC-16 is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor;
  ``"123456789"`` → 0x29B1). CRC-32 is CRC-32/BZIP2 (poly 0x04C11DB7, init and final xor
  0xFFFFFFFF, no reflection; ``"123456789"`` → 0xFC891918). Both run MSB-first over any
  number of bits, so a payload need not be a whole number of bytes.
* Convolutional code: constraint length 7, generators 133 and 171 (octal), zero-terminated with
  6 tail bits, outputs interleaved ``c0[0], c1[0], c0[1], c1[1], ...``: ``n`` bits give
  ``2 (n + 6)`` coded bits. The shift register holds the newest input in its most significant bit
  (bit 6); generator bit ``6 - k`` taps the input delayed by ``k``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

__all__ = [
    "crc16",
    "crc32",
    "append_crc",
    "check_crc",
    "conv_encode",
    "viterbi_decode",
    "Code",
    "make_code",
    "code_from_description",
    "CapacityError",
    "CONSTRAINT_LENGTH",
    "GENERATORS",
    "TAIL_BITS",
]

CONSTRAINT_LENGTH = 7
GENERATORS = (0o133, 0o171)
TAIL_BITS = CONSTRAINT_LENGTH - 1
_N_STATES = 1 << TAIL_BITS
_CRC = {16: (0x1021, 0xFFFF, 0x0000), 32: (0x04C11DB7, 0xFFFFFFFF, 0xFFFFFFFF)}


class CapacityError(ValueError):
    """The payload does not fit: ``asked`` channel slots needed, ``available`` given."""

    def __init__(self, message: str, asked: int, available: int):
        super().__init__(message)
        self.asked = asked
        self.available = available


def as_bits(bits, name: str = "bits") -> np.ndarray:
    """Validate a 1-D array of 0/1 values and return it as ``uint8``."""
    a = np.asarray(bits)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of 0/1, got shape {a.shape}")
    if a.dtype == bool:
        return a.astype(np.uint8)
    if a.size and not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be numeric 0/1, got dtype {a.dtype}")
    if a.size and not np.all((a == 0) | (a == 1)):
        bad = int(np.flatnonzero((a != 0) & (a != 1))[0])
        raise ValueError(f"{name} must contain only 0 and 1, got {a[bad]!r} at position {bad}")
    return a.astype(np.uint8)


def _crc(bits, width: int) -> int:
    if width not in _CRC:
        raise ValueError(f"CRC width must be 16 or 32, got {width!r}")
    poly, reg, xorout = _CRC[width]
    top = 1 << (width - 1)
    mask = (1 << width) - 1
    for b in as_bits(bits).tolist():
        feedback = bool(reg & top) ^ bool(b)
        reg = (reg << 1) & mask
        if feedback:
            reg ^= poly
    return reg ^ xorout


def crc16(bits) -> int:
    """CRC-16/CCITT-FALSE of a 0/1 bit array (MSB-first)."""
    return _crc(bits, 16)


def crc32(bits) -> int:
    """CRC-32/BZIP2 of a 0/1 bit array (MSB-first)."""
    return _crc(bits, 32)


def _int_to_bits(value: int, width: int) -> np.ndarray:
    return np.array([(value >> (width - 1 - i)) & 1 for i in range(width)], dtype=np.uint8)


def append_crc(bits, width: int = 16) -> np.ndarray:
    """``bits`` followed by its *width*-bit CRC (MSB-first); ``(n + width,) uint8``."""
    b = as_bits(bits)
    return np.concatenate([b, _int_to_bits(_crc(b, width), width)])


def check_crc(bits, width: int = 16) -> bool:
    """Whether the last *width* bits are the CRC of the bits before them."""
    b = as_bits(bits)
    if width not in _CRC:
        raise ValueError(f"CRC width must be 16 or 32, got {width!r}")
    if b.size < width:
        raise ValueError(f"need at least {width} bits to check a CRC-{width}, got {b.size}")
    body, tail = b[:-width], b[-width:]
    return bool(np.array_equal(_int_to_bits(_crc(body, width), width), tail))


def _taps(g: int) -> np.ndarray:
    return np.array([(g >> (TAIL_BITS - k)) & 1 for k in range(CONSTRAINT_LENGTH)], dtype=np.int64)


def conv_encode(bits) -> np.ndarray:
    """Rate-1/2, K = 7, (133, 171) convolutional code, zero-terminated.

    Parameters
    ----------
    bits : (n,) 0/1
        Information bits.

    Returns
    -------
    (2 (n + 6),) uint8
        Coded bits, the two generator outputs interleaved.
    """
    u = np.concatenate([as_bits(bits).astype(np.int64), np.zeros(TAIL_BITS, np.int64)])
    out = np.empty(2 * u.size, dtype=np.uint8)
    for j, g in enumerate(GENERATORS):
        out[j::2] = (np.convolve(u, _taps(g))[: u.size] & 1).astype(np.uint8)
    return out


def _parity(x: np.ndarray) -> np.ndarray:
    x = x.copy()
    p = np.zeros_like(x)
    while np.any(x):
        p ^= x & 1
        x >>= 1
    return p


def _trellis():
    """Predecessors and branch signs of every next state.

    State ``s`` holds the last 6 inputs, newest in bit 5. From state ``s`` with input ``u`` the
    register is ``(u << 6) | s`` and the next state ``register >> 1``. For next state ``t`` the
    predecessors are ``((t & 31) << 1) | b`` for ``b`` in {0, 1}, all with input ``t >> 5``.
    """
    t = np.arange(_N_STATES)
    pred = ((t & 31) << 1)[:, None] | np.arange(2)[None, :]  # (64, 2)
    u = (t >> 5)[:, None]
    reg = (u << 6) | pred
    signs = np.stack([1 - 2 * _parity(reg & g) for g in GENERATORS], axis=-1).astype(np.float64)
    return pred, signs  # signs: (64, 2 preds, 2 outputs), +1 where the output bit is 0


_PRED, _SIGNS = _trellis()


def viterbi_decode(llr, n_bits: int) -> np.ndarray:
    """Soft-decision Viterbi decoding of :func:`conv_encode` output.

    Parameters
    ----------
    llr : (2 (n_bits + 6),) float
        Soft values, positive for bit 0, 0 for erasures; only ratios matter.
    n_bits : int
        Number of information bits.

    Returns
    -------
    (n_bits,) uint8
        Maximum-likelihood information bits (ties resolved towards 0).
    """
    if isinstance(n_bits, bool) or not isinstance(n_bits, (int, np.integer)) or n_bits < 0:
        raise ValueError(f"n_bits must be a non-negative int, got {n_bits!r}")
    n_bits = int(n_bits)
    steps = n_bits + TAIL_BITS
    x = np.asarray(llr, dtype=np.float64)
    if x.shape != (2 * steps,):
        raise ValueError(f"llr must have shape ({2 * steps},) for {n_bits} bits, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("llr must be finite (use 0 for erasures)")
    scale = np.max(np.abs(x)) if x.size else 0.0
    if scale > 0:
        x = x / scale
    pairs = x.reshape(steps, 2)
    # branch metrics for every step, next state and predecessor: (steps, 64, 2)
    metrics = pairs[:, None, None, 0] * _SIGNS[None, :, :, 0] + pairs[:, None, None, 1] * _SIGNS[None, :, :, 1]
    decisions = np.empty((steps, _N_STATES), dtype=bool)
    path = np.full(_N_STATES, -np.inf)
    path[0] = 0.0
    pred = _PRED
    for t in range(steps):
        cand = path[pred] + metrics[t]
        choose = cand[:, 1] > cand[:, 0]
        decisions[t] = choose
        path = np.where(choose, cand[:, 1], cand[:, 0])
        if t & 255 == 255:
            path -= path.max()
    # trace back from the zero state (the code is terminated)
    bits = np.empty(steps, dtype=np.uint8)
    state = 0
    dec = decisions.tolist()
    for t in range(steps - 1, -1, -1):
        bits[t] = state >> 5
        state = ((state & 31) << 1) | int(dec[t][state])
    return bits[:n_bits]


@dataclasses.dataclass(frozen=True)
class Code:
    """A payload code: optional CRC, optional convolutional code, optional cyclic repetition.

    Attributes
    ----------
    kind : {"none", "conv", "conv+rep"}
        ``"none"``: the raw payload bits, no CRC. ``"conv"``: CRC then the convolutional code.
        ``"conv+rep"``: as ``"conv"``, then the coded bits repeated cyclically to ``n_coded`` slots
        (slot ``i`` carries coded bit ``i mod n_base``); decoding sums the soft values of repeats.
    n_payload : int
        Payload bits.
    crc_width : int
        0, 16 or 32 (always 0 for ``"none"``).
    n_coded : int
        Channel bits produced by :meth:`encode`.
    """

    kind: str
    n_payload: int
    crc_width: int = 0
    n_coded: int = 0

    @property
    def n_base(self) -> int:
        """Coded bits before repetition."""
        if self.kind == "none":
            return self.n_payload
        return 2 * (self.n_payload + self.crc_width + TAIL_BITS)

    def encode(self, payload_bits) -> np.ndarray:
        """Channel bits for *payload_bits*; ``(n_coded,) uint8``."""
        b = as_bits(payload_bits, "payload_bits")
        if b.size != self.n_payload:
            raise ValueError(f"this code takes {self.n_payload} payload bits, got {b.size}")
        if self.kind == "none":
            return b.copy()
        if self.crc_width:
            b = append_crc(b, self.crc_width)
        coded = conv_encode(b)
        if self.kind == "conv+rep":
            coded = coded[np.arange(self.n_coded) % coded.size]
        return coded

    def decode(self, soft) -> tuple[np.ndarray, bool | None]:
        """Payload bits and CRC verdict from channel soft values (positive for 0, 0 = erasure).

        Returns
        -------
        bits : (n_payload,) uint8
        crc_ok : bool or None
            ``None`` when the code has no CRC.
        """
        x = np.asarray(soft, dtype=np.float64)
        if x.shape != (self.n_coded,):
            raise ValueError(f"soft values must have shape ({self.n_coded},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("soft values must be finite (use 0 for erasures)")
        if self.kind == "none":
            return (x < 0).astype(np.uint8), None
        if self.kind == "conv+rep":
            x = np.bincount(np.arange(self.n_coded) % self.n_base, weights=x, minlength=self.n_base)
        decoded = viterbi_decode(x, self.n_payload + self.crc_width)
        if not self.crc_width:
            return decoded, None
        return decoded[: self.n_payload], check_crc(decoded, self.crc_width)

    def describe(self) -> dict:
        """Plain data to store in a record; :func:`code_from_description` rebuilds the code."""
        out = {"kind": self.kind, "n_payload": self.n_payload, "crc_width": self.crc_width,
               "n_coded": self.n_coded}
        if self.kind != "none":
            out.update(constraint_length=CONSTRAINT_LENGTH, generators_octal=[int(oct(g)[2:]) for g in GENERATORS],
                       terminated=True, llr_sign="positive=0")
        return out


def _nonneg_int(value, name: str, *, allow_none: bool = False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative int, got {value!r}")
    return int(value)


def make_code(
    kind: Literal["auto", "none", "conv", "conv+rep"],
    n_payload: int,
    capacity_chips: int | None = None,
    *,
    chips_per_bit: int = 1,
    slots: int | None = None,
    crc_width: int = 16,
) -> Code:
    """Choose a code for *n_payload* bits.

    Parameters
    ----------
    kind : {"auto", "none", "conv", "conv+rep"}
        ``"auto"``: CRC + convolutional code when ``capacity_chips`` holds at least
        ``chips_per_bit`` chips for each coded bit (or when no capacity is given), repeated to
        *slots* when *slots* is given; never the raw bits (that would drop the CRC, and a garbled
        payload could not be told from the real one): :class:`CapacityError` instead.
    n_payload : int
        Payload bits (≥ 1).
    capacity_chips : int, optional
        Chips (coefficients) available; the chosen code must need at most this many.
    chips_per_bit : int
        Minimum chips per channel bit that the embedder needs (for the capacity test).
    slots : int, optional
        Channel slots available. ``"conv+rep"`` fills exactly this many by cyclic repetition
        (default ``capacity_chips // chips_per_bit``); ``"none"`` and ``"conv"`` use their own
        ``n_coded`` and only check that it fits; ``"auto"`` picks ``"conv+rep"`` when the slots
        exceed the convolutional code's length.
    crc_width : int
        0, 16 or 32 for the coded kinds.

    Raises
    ------
    CapacityError
        When the chosen code needs more chips (or slots) than available; ``asked`` and
        ``available`` give the numbers (chips, or slots when the slots are the bound).
    """
    if kind not in ("auto", "none", "conv", "conv+rep"):
        raise ValueError(f"code kind must be one of 'auto', 'none', 'conv', 'conv+rep', got {kind!r}")
    n_payload = _nonneg_int(n_payload, "n_payload")
    if n_payload < 1:
        raise ValueError("n_payload must be at least 1, got 0")
    capacity = _nonneg_int(capacity_chips, "capacity_chips", allow_none=True)
    cpb = _nonneg_int(chips_per_bit, "chips_per_bit")
    if cpb < 1:
        raise ValueError("chips_per_bit must be at least 1, got 0")
    slots = _nonneg_int(slots, "slots", allow_none=True)
    if crc_width not in (0, 16, 32):
        raise ValueError(f"crc_width must be 0, 16 or 32, got {crc_width!r}")
    conv_bits = 2 * (n_payload + crc_width + TAIL_BITS)

    def fits(n_channel: int) -> bool:
        return capacity is None or n_channel * cpb <= capacity

    if kind == "auto":
        if not fits(conv_bits):
            raise CapacityError(
                f"payload of {n_payload} bits needs {conv_bits} channel bits with its CRC-{crc_width} and "
                f"convolutional code ({conv_bits * cpb} chips at {cpb} per bit), only {capacity} chips available",
                conv_bits * cpb, capacity)
        if slots is not None and slots < conv_bits:
            raise CapacityError(
                f"payload of {n_payload} bits needs {conv_bits} slots with its CRC-{crc_width} and "
                f"convolutional code, got {slots}", conv_bits, slots)
        kind = "conv+rep" if slots is not None and slots > conv_bits else "conv"
    if kind in ("none", "conv") and slots is not None:
        need = n_payload if kind == "none" else conv_bits
        if slots < need:
            raise CapacityError(
                f"code {kind!r} needs {need} slots for {n_payload} payload bits, got {slots}", need, slots)
    if kind == "none":
        n_channel = n_payload
        code = Code("none", n_payload, 0, n_payload)
    elif kind == "conv":
        n_channel = conv_bits
        code = Code("conv", n_payload, crc_width, conv_bits)
    else:
        if slots is None:
            if capacity is None:
                raise ValueError("code 'conv+rep' needs slots or capacity_chips to know how far to repeat")
            slots = capacity // cpb
        if slots < conv_bits:
            raise CapacityError(
                f"code 'conv+rep' needs at least {conv_bits} slots for {n_payload} payload bits, got {slots}",
                conv_bits, slots)
        n_channel = slots
        code = Code("conv+rep", n_payload, crc_width, slots)
    if not fits(n_channel):
        raise CapacityError(
            f"payload of {n_payload} bits needs {n_channel * cpb} chips with code {code.kind!r} "
            f"({n_channel} channel bits × {cpb} chips), only {capacity} available",
            n_channel * cpb, capacity)
    return code


def code_from_description(description: dict) -> Code:
    """Rebuild a :class:`Code` from :meth:`Code.describe` output (e.g. read from a record)."""
    if not isinstance(description, dict):
        raise ValueError(f"code description must be a dict, got {type(description).__name__}")
    try:
        kind = description["kind"]
        n_payload = _nonneg_int(description["n_payload"], "n_payload")
        crc_width = _nonneg_int(description.get("crc_width", 0), "crc_width")
        n_coded = _nonneg_int(description["n_coded"], "n_coded")
    except KeyError as exc:
        raise ValueError(f"code description lacks field {exc.args[0]!r}") from None
    if kind == "none":
        code = make_code("none", n_payload)
    elif kind == "conv":
        code = make_code("conv", n_payload, crc_width=crc_width)
    elif kind == "conv+rep":
        code = make_code("conv+rep", n_payload, slots=n_coded, crc_width=crc_width)
    else:
        raise ValueError(f"unknown code kind {kind!r} in description")
    if code.n_coded != n_coded:
        raise ValueError(f"code description says n_coded={n_coded}, the code gives {code.n_coded}")
    return code
