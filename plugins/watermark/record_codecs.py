"""How a record stores its arrays (format version 2): lossless compression, and two quantizers.

Every codec turns an array into bytes and back; what is stored (and covered by the record's SHA-256
and HMAC) is the encoded bytes. Decoding inflates to exactly the size the array table announces
(``prod(shape) * itemsize``, checked against the reader's limits before anything is inflated).

``"raw"``
    The array's little-endian C-order bytes.
``"zlib"`` (lossless)
    The bytes split into planes (all first bytes, then all second bytes, ...: floats and small
    integers compress far better) and deflated (zlib level 1: within 1 % of level 6 on records, 1.6x faster).
``"barycentric16"`` (lossy, rows of 3 summing to 1)
    The 2nd and 3rd coordinates quantized to 16 bits (step 1/65535, their sum kept <= 1), the 1st
    rebuilt as ``1 - b1 - b2``; then ``"zlib"``. Each coordinate moves by at most 1/65535 (the
    sample point by at most 2/65535 of its triangle's longest edge).
``"octahedral16"`` (lossy, unit vectors)
    The octahedral map of the unit sphere onto a square, 16 bits per axis, then ``"zlib"``; the
    angular error is below 1e-4 rad (6.4e-5 measured over 100,000 random vectors); decoded vectors are unit length.

:func:`encode_array` falls back to ``"zlib"`` when an array does not fit a lossy codec's domain
(rows not summing to 1, vectors not of unit length), so a lossy codec never distorts other data.
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["CODECS", "LOSSY_CODECS", "encode_array", "decode_array", "CodecError"]

CODECS = ("raw", "zlib", "barycentric16", "octahedral16")
LOSSY_CODECS = ("barycentric16", "octahedral16")
_LEVELS = 65535
_ZLIB_LEVEL = 1


class CodecError(ValueError):
    """Stored bytes that do not decode to the announced array."""


def _planes(a: np.ndarray) -> bytes:
    a = np.ascontiguousarray(a)
    if a.dtype.itemsize == 1:
        return a.tobytes()
    return np.ascontiguousarray(a.view(np.uint8).reshape(-1, a.dtype.itemsize).T).tobytes()


def _unplanes(raw: bytes, dtype: np.dtype, shape: tuple) -> np.ndarray:
    b = np.frombuffer(raw, dtype=np.uint8)
    if dtype.itemsize > 1:
        b = np.ascontiguousarray(b.reshape(dtype.itemsize, -1).T)
    return b.view(dtype).reshape(shape)


def _deflate(a: np.ndarray) -> bytes:
    return zlib.compress(_planes(a), _ZLIB_LEVEL)


def _inflate(blob, nbytes: int) -> bytes:
    d = zlib.decompressobj()
    try:
        out = d.decompress(bytes(blob), nbytes + 1)  # never more than the announced size (+1 to see a lie)
    except zlib.error as exc:
        raise CodecError(f"stored bytes do not inflate ({exc})") from None
    if len(out) != nbytes or not d.eof or d.unused_data:
        raise CodecError(f"stored bytes inflate to {len(out)}{'+' if len(out) > nbytes else ''} bytes "
                         f"({'complete' if d.eof else 'cut off'}), the table announces {nbytes}")
    return out


def _is_barycentric(a: np.ndarray) -> bool:
    return (a.ndim == 2 and a.shape[1] == 3 and a.dtype.kind == "f" and bool(np.all(np.isfinite(a)))
            and bool(np.all(a >= -1e-9)) and bool(np.all(np.abs(a.sum(axis=1) - 1.0) <= 1e-9)))


def _is_unit(a: np.ndarray) -> bool:
    return (a.ndim == 2 and a.shape[1] == 3 and a.dtype.kind == "f" and bool(np.all(np.isfinite(a)))
            and bool(np.all(np.abs(np.linalg.norm(a, axis=1) - 1.0) <= 1e-6)))


def _barycentric_encode(b: np.ndarray) -> np.ndarray:
    q1 = np.rint(np.clip(b[:, 1], 0.0, 1.0) * _LEVELS).astype(np.int64)
    q2 = np.minimum(np.rint(np.clip(b[:, 2], 0.0, 1.0) * _LEVELS).astype(np.int64), _LEVELS - q1)
    return np.stack([q1, q2], axis=1).astype("<u2")


def _barycentric_decode(q: np.ndarray) -> np.ndarray:
    q = q.astype(np.float64) / _LEVELS
    return np.stack([1.0 - q[:, 0] - q[:, 1], q[:, 0], q[:, 1]], axis=1)


def _sign(x: np.ndarray) -> np.ndarray:
    return np.where(x >= 0.0, 1.0, -1.0)


def _octahedral_encode(n: np.ndarray) -> np.ndarray:
    p = n[:, :2] / np.abs(n).sum(axis=1, keepdims=True)
    folded = (1.0 - np.abs(p[:, ::-1])) * _sign(p)
    p = np.where((n[:, 2] < 0.0)[:, None], folded, p)
    return np.rint((np.clip(p, -1.0, 1.0) + 1.0) * (_LEVELS / 2.0)).astype("<u2")


def _octahedral_decode(q: np.ndarray) -> np.ndarray:
    p = q.astype(np.float64) * (2.0 / _LEVELS) - 1.0
    z = 1.0 - np.abs(p).sum(axis=1)
    t = np.maximum(-z, 0.0)[:, None]
    xy = p - _sign(p) * t
    v = np.concatenate([xy, z[:, None]], axis=1)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def encode_array(a: np.ndarray, codec: str) -> tuple[bytes, str]:
    """Encode a little-endian C-order array.

    Parameters
    ----------
    a : ndarray
    codec : str
        One of :data:`CODECS`.

    Returns
    -------
    data : bytes
        What the record stores.
    codec : str
        The codec used: *codec*, or ``"zlib"`` when *a* is outside a lossy codec's domain.
    """
    if codec not in CODECS:
        raise ValueError(f"array codec must be one of {', '.join(CODECS)}, got {codec!r}")
    if codec == "barycentric16" and _is_barycentric(a):
        return _deflate(_barycentric_encode(a)), codec
    if codec == "octahedral16" and _is_unit(a):
        return _deflate(_octahedral_encode(a)), codec
    if codec == "raw":
        return np.ascontiguousarray(a).tobytes(), codec
    return _deflate(a), "zlib"


def decode_array(blob, codec: str, dtype: np.dtype, shape: tuple) -> np.ndarray:
    """Decode stored bytes into an array of *dtype* and *shape* (as announced by the array table).

    Raises
    ------
    CodecError
        Unknown codec, a codec that does not fit the dtype or shape, or bytes that do not decode to
        exactly the announced size.
    """
    count = int(np.prod(shape, dtype=object))
    if codec == "raw":
        if len(blob) != count * dtype.itemsize:
            raise CodecError(f"holds {len(blob)} raw bytes, its shape needs {count * dtype.itemsize}")
        return np.frombuffer(blob, dtype=dtype).reshape(shape)
    if codec == "zlib":
        return _unplanes(_inflate(blob, count * dtype.itemsize), dtype, shape)
    if codec in LOSSY_CODECS:
        if dtype != np.dtype("<f8") or len(shape) != 2 or shape[1] != 3:
            raise CodecError(f"codec {codec!r} stores (n, 3) <f8 arrays, the table says {dtype.str} {list(shape)}")
        q = _unplanes(_inflate(blob, shape[0] * 4), np.dtype("<u2"), (shape[0], 2))
        if codec == "barycentric16":
            if np.any(q.astype(np.int64).sum(axis=1) > _LEVELS):
                raise CodecError("barycentric coordinates sum to more than 1")
            return _barycentric_decode(q)
        return _octahedral_decode(q)
    raise CodecError(f"unknown array codec {codec!r:.40}; this meshmark knows {', '.join(CODECS)}")
