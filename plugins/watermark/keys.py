"""Everything secret derives from the user's key through HMAC-SHA256.

The key is never used directly: :func:`derive` runs HKDF-SHA256 (RFC 5869) with a fixed
extraction salt, and the *purpose* string (``"select"``, ``"signs"``, ``"interleave"``,
``"pilot"``, ``"record-mac"``, ...) as the expansion info, so every use gets its own
independent stream. An optional per-record *salt* is mixed into the info too, so the same key on
two meshes gives unrelated selections. Random generators are seeded from the full 256-bit derived
value (``PCG64(SeedSequence(int))``); Python's :func:`hash` and small integer seeds are never
involved.

Stability: a mark written today must be read by later versions, so :func:`keyed_permutation`,
:func:`keyed_signs` and :func:`keyed_uniform` use only the raw 64-bit output of ``PCG64`` seeded by
``SeedSequence`` — streams NumPy keeps stable across releases — and fixed arithmetic on it
(argsort of raw words, top bits). The ``Generator`` from :func:`keyed_rng` is convenient, but NumPy
does not promise that its methods (``permutation``, ``normal``, ...) return the same values in
future releases: do not let stored marks depend on them.

Reserved purposes: ``"key-check"`` (:func:`key_check`) and ``"record-mac"`` (the record's HMAC).

Nothing returned here contains the key: derived bytes, hex check strings and numpy generators
(whose ``repr`` shows only the class name and the *derived* seed).

Security note: a key check (and any HMAC) lets someone holding a record test guesses offline, so
short or dictionary keys can be found by brute force; use long random keys.
"""

from __future__ import annotations

import hashlib
import hmac
import os

import numpy as np

__all__ = [
    "derive",
    "keyed_rng",
    "keyed_permutation",
    "keyed_signs",
    "keyed_uniform",
    "key_check",
    "verify_key",
    "new_salt",
    "SALT_BYTES",
]

SALT_BYTES = 16
_EXTRACT_SALT = b"meshmark/kdf/v1"
_CHECK_LABEL = b"meshmark/key-check/v1"
_SALT_LABEL = b"meshmark/salt/v1"
_MAX_DERIVE = 255 * 32


def _key_bytes(key: str | bytes) -> bytes:
    """The key as bytes (UTF-8 for ``str``); messages never echo it."""
    if isinstance(key, str):
        raw = key.encode("utf-8")
    elif isinstance(key, (bytes, bytearray, memoryview)):
        raw = bytes(key)
    else:
        raise ValueError(f"key must be str or bytes, got {type(key).__name__}")
    if not raw:
        raise ValueError("key must be non-empty, got an empty key")
    return raw


def _check_bytes(value, name: str) -> bytes:
    if not isinstance(value, (bytes, bytearray, memoryview)):
        raise ValueError(f"{name} must be bytes, got {type(value).__name__}")
    return bytes(value)


def hkdf_sha256(ikm: bytes, salt: bytes, info: bytes, nbytes: int) -> bytes:
    """HKDF-SHA256 (RFC 5869): extract with *salt*, expand with *info* to *nbytes* bytes."""
    if not 1 <= nbytes <= _MAX_DERIVE:
        raise ValueError(f"nbytes must be in [1, {_MAX_DERIVE}], got {nbytes}")
    prk = hmac.new(salt, ikm, hashlib.sha256).digest()
    out = bytearray()
    block = b""
    counter = 1
    while len(out) < nbytes:
        block = hmac.new(prk, block + info + bytes([counter]), hashlib.sha256).digest()
        out += block
        counter += 1
    return bytes(out[:nbytes])


def derive(key: str | bytes, purpose: str, nbytes: int = 32, *, salt: bytes = b"") -> bytes:
    """Derive *nbytes* secret bytes for one *purpose* from the key.

    Parameters
    ----------
    key : str or bytes
        The user's key (non-empty; ``str`` is UTF-8 encoded).
    purpose : str
        Domain separator, e.g. ``"select"``, ``"signs"``, ``"interleave"``, ``"pilot"``.
    nbytes : int
        Output length, 1 to 8160.
    salt : bytes, optional
        Per-record salt mixed into the derivation (public).

    Returns
    -------
    bytes
        HKDF-SHA256(key, info = purpose ‖ 0x00 ‖ salt).
    """
    raw = _key_bytes(key)
    if not isinstance(purpose, str) or not purpose:
        raise ValueError(f"purpose must be a non-empty str, got {purpose!r}")
    if isinstance(nbytes, bool) or not isinstance(nbytes, (int, np.integer)):
        raise ValueError(f"nbytes must be an int, got {type(nbytes).__name__}")
    salt = _check_bytes(salt, "salt")
    info = purpose.encode("utf-8") + b"\x00" + salt
    return hkdf_sha256(raw, _EXTRACT_SALT, info, int(nbytes))


def keyed_rng(key: str | bytes, purpose: str, *, salt: bytes = b"") -> np.random.Generator:
    """A numpy generator seeded from the full 256 bits of ``derive(key, purpose)``."""
    seed = int.from_bytes(derive(key, purpose, 32, salt=salt), "big")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))


def _count(n, name: str = "n") -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"{name} must be a non-negative int, got {n!r}")
    return int(n)


def _raw_words(key: str | bytes, purpose: str, n: int, salt: bytes) -> np.ndarray:
    """*n* raw uint64 words of the keyed PCG64 stream (stable across NumPy releases)."""
    seed = int.from_bytes(derive(key, purpose, 32, salt=salt), "big")
    words = np.random.PCG64(np.random.SeedSequence(seed)).random_raw(n)
    return np.asarray(words, dtype=np.uint64).reshape(n)


def keyed_permutation(key: str | bytes, purpose: str, n: int, *, salt: bytes = b"") -> np.ndarray:
    """A keyed permutation of ``range(n)`` (stable argsort of raw PCG64 words).

    Returns
    -------
    (n,) int64
        Take ``[:k]`` for a keyed selection of *k* out of *n* indices.
    """
    n = _count(n)
    return np.argsort(_raw_words(key, purpose, n, salt), kind="stable").astype(np.int64)


def keyed_signs(key: str | bytes, purpose: str, n: int, *, salt: bytes = b"") -> np.ndarray:
    """Keyed independent fair ±1 signs (the top bit of each raw PCG64 word).

    Returns
    -------
    (n,) float64
        Values in {-1.0, +1.0}.
    """
    n = _count(n)
    top = (_raw_words(key, purpose, n, salt) >> np.uint64(63)).astype(np.float64)
    return 1.0 - 2.0 * top


def keyed_uniform(key: str | bytes, purpose: str, n: int, *, salt: bytes = b"") -> np.ndarray:
    """Keyed independent uniform numbers in [0, 1) (53 top bits of each raw PCG64 word).

    Returns
    -------
    (n,) float64
    """
    n = _count(n)
    return (_raw_words(key, purpose, n, salt) >> np.uint64(11)).astype(np.float64) * (2.0**-53)


def new_salt(seed_material: bytes | None = None) -> bytes:
    """A 16-byte public salt.

    Parameters
    ----------
    seed_material : bytes, optional
        When given, the salt is ``SHA-256(label ‖ seed_material)[:16]`` so that the same content gives
        the same salt (byte-identical records across runs); pass a digest of the record's content.
        When omitted, 16 bytes from :func:`os.urandom`.
    """
    if seed_material is None:
        return os.urandom(SALT_BYTES)
    material = _check_bytes(seed_material, "seed_material")
    return hashlib.sha256(_SALT_LABEL + material).digest()[:SALT_BYTES]


def key_check(key: str | bytes, salt: bytes) -> str:
    """Public check value telling a right key from a wrong one.

    Returns
    -------
    str
        64 hex digits: HMAC-SHA256 with the key-derived ``"key-check"`` key over a fixed label and
        the salt. It reveals nothing about the key beyond allowing offline guess testing.
    """
    salt = _check_bytes(salt, "salt")
    mac_key = derive(key, "key-check", 32, salt=salt)
    return hmac.new(mac_key, _CHECK_LABEL + salt, hashlib.sha256).hexdigest()


def verify_key(key: str | bytes, salt: bytes, check: str) -> bool:
    """Whether *key* matches the stored *check* (constant-time comparison)."""
    if not isinstance(check, str):
        raise ValueError(f"check must be a hex str, got {type(check).__name__}")
    expected = key_check(key, salt)
    return hmac.compare_digest(expected.encode("ascii"), check.strip().lower().encode("ascii", "replace"))
