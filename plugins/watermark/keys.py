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

Work factor: a record holds a public salt, a key check and an HMAC, so someone holding it can test key
guesses offline. Records written since format version 2 therefore never derive from the raw key: the
key is first stretched ONCE per (key, salt) with the memory-hard scrypt (:func:`stretch_key`,
:data:`DEFAULT_KDF`: n = 2**16, r = 8, p = 1, 64 MiB and about 0.2 s per guess on a 2-core machine;
the parameters are stored in the record), and every keyed quantity (chips, permutations, key checks,
the record MAC) derives from the :class:`StretchedKey` through HKDF as above. The stretched key is
cached within the process (:func:`stretch_key`), so one command pays for one stretch, and
:func:`prestretch` starts it in a background thread (scrypt releases the GIL) as soon as the salt is
known, so that it runs beside the spherical map or the registration instead of after them. A raw
``str``/``bytes`` key passed to :func:`derive` gives the unstretched derivation of version-1 records
(still read). Short or dictionary keys remain guessable at a few guesses per second per core: use long
random keys.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import hmac
import os
import threading
from collections import OrderedDict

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
    "ScryptParams",
    "DEFAULT_KDF",
    "StretchedKey",
    "stretch_key",
    "prestretch",
    "clear_stretch_cache",
    "trial_key",
]

SALT_BYTES = 16
_EXTRACT_SALT = b"meshmark/kdf/v1"
_CHECK_LABEL = b"meshmark/key-check/v1"
_SALT_LABEL = b"meshmark/salt/v1"
_MAX_DERIVE = 255 * 32
_STRETCHED_SALT = b"meshmark/kdf/v2/scrypt"
_MAX_SCRYPT_MEMORY = 512 << 20  # hashlib.scrypt's maxmem must stay below 2**31
_CACHE_SIZE = 32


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


@dataclasses.dataclass(frozen=True)
class ScryptParams:
    """scrypt cost parameters (RFC 7914): CPU/memory cost ``n`` (a power of 2), block size ``r``,
    parallelism ``p``. Memory per guess is ``128 * n * r`` bytes (64 MiB for the defaults)."""

    n: int = 1 << 16
    r: int = 8
    p: int = 1

    def __post_init__(self):
        for name, value, hi in (("n", self.n, 1 << 20), ("r", self.r, 64), ("p", self.p, 16)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= hi:
                raise ValueError(f"scrypt {name} must be an integer in 1..{hi}, got {value!r:.40}")
        if self.n < 2 or self.n & (self.n - 1):
            raise ValueError(f"scrypt n must be a power of 2 >= 2, got {self.n}")
        if self.memory_bytes > _MAX_SCRYPT_MEMORY:
            raise ValueError(f"scrypt needs 128*n*r = {self.memory_bytes} bytes, more than the "
                             f"{_MAX_SCRYPT_MEMORY} allowed; lower n or r")

    @property
    def memory_bytes(self) -> int:
        return 128 * int(self.n) * int(self.r)

    def describe(self) -> dict:
        """The JSON description stored in a record: ``{"name": "scrypt", "n", "r", "p"}``."""
        return {"name": "scrypt", "n": int(self.n), "r": int(self.r), "p": int(self.p)}

    @classmethod
    def from_description(cls, desc) -> ScryptParams:
        """Parse :meth:`describe`'s output; ``ValueError`` naming what is wrong."""
        if not isinstance(desc, dict) or desc.get("name") != "scrypt" or set(desc) != {"name", "n", "r", "p"}:
            raise ValueError(f"key derivation must be {{'name': 'scrypt', 'n', 'r', 'p'}}, got {desc!r:.120}")
        return cls(desc["n"], desc["r"], desc["p"])


DEFAULT_KDF = ScryptParams()


class StretchedKey:
    """The key after scrypt for one salt: what every keyed quantity of a version-2 record derives from.

    Made by :func:`stretch_key`. Its ``repr`` shows the parameters and the salt, never the material;
    it cannot be pickled (so it is never shipped or written by accident).
    """

    __slots__ = ("_material", "salt", "params")

    def __init__(self, material: bytes, salt: bytes, params: ScryptParams):
        self._material = bytes(material)
        self.salt = bytes(salt)
        self.params = params

    def __repr__(self) -> str:
        return f"StretchedKey(scrypt n={self.params.n} r={self.params.r} p={self.params.p}, salt={self.salt.hex()})"

    def __reduce__(self):
        raise TypeError("a StretchedKey is secret and cannot be pickled; pass the key and stretch it again")


_cache: OrderedDict = OrderedDict()
_pending: dict = {}
_cache_lock = threading.Lock()


def stretch_key(key: str | bytes | StretchedKey, salt: bytes, params: ScryptParams = DEFAULT_KDF) -> StretchedKey:
    """Stretch *key* with scrypt for *salt* (once per process: the result is cached).

    Parameters
    ----------
    key : str, bytes or StretchedKey
        The user's key; a :class:`StretchedKey` of the same salt and parameters is returned as is.
    salt : bytes
        The record's public salt (16 bytes for records; any non-empty bytes).
    params : ScryptParams

    Returns
    -------
    StretchedKey
        32 bytes of scrypt output, with *salt* and *params*.
    """
    salt = _check_bytes(salt, "salt")
    if not salt:
        raise ValueError("salt must be non-empty bytes to stretch a key")
    if not isinstance(params, ScryptParams):
        raise ValueError(f"params must be a ScryptParams, got {type(params).__name__}")
    if isinstance(key, StretchedKey):
        if key.salt != salt or key.params != params:
            raise ValueError(f"{key!r} was stretched for another salt or parameters than {params} and salt {salt.hex()}")
        return key
    raw = _key_bytes(key)
    slot = _slot(raw, salt, params)
    with _cache_lock:
        hit = _cache.get(slot)
        if hit is not None:
            _cache.move_to_end(slot)
            return StretchedKey(hit, salt, params)
        pending = _pending.pop(slot, None)
    material = pending.result() if pending is not None else _scrypt(raw, salt, params)
    _remember(slot, material)
    return StretchedKey(material, salt, params)


def _slot(raw: bytes, salt: bytes, params: ScryptParams) -> tuple:
    return hashlib.sha256(raw).digest(), salt, params  # the raw key itself is never kept


def _scrypt(raw: bytes, salt: bytes, params: ScryptParams) -> bytes:
    n, r, p = int(params.n), int(params.r), int(params.p)
    return hashlib.scrypt(raw, salt=salt, n=n, r=r, p=p, dklen=32,
                          maxmem=params.memory_bytes + 128 * r * p + (16 << 20))


def _remember(slot: tuple, material: bytes) -> None:
    with _cache_lock:
        _cache[slot] = material
        _cache.move_to_end(slot)
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)


def prestretch(key: str | bytes, salt: bytes, params: ScryptParams = DEFAULT_KDF) -> None:
    """Start :func:`stretch_key` for *key* and *salt* in a background thread and return at once.

    ``hashlib.scrypt`` releases the GIL, so the stretch runs on another core while the caller goes on (the
    embed pipeline maps the mesh to the sphere meanwhile); the next :func:`stretch_key` of the same key and
    salt waits for it instead of starting its own. Errors surface there. A key already stretched (or being
    stretched) is not stretched again.
    """
    salt = _check_bytes(salt, "salt")
    if not salt or not isinstance(params, ScryptParams):
        raise ValueError("prestretch needs non-empty salt bytes and ScryptParams")
    raw = _key_bytes(key)
    slot = _slot(raw, salt, params)
    with _cache_lock:
        if slot in _cache or slot in _pending:
            return
        future: concurrent.futures.Future = concurrent.futures.Future()
        _pending[slot] = future

    def work():
        try:
            future.set_result(_scrypt(raw, salt, params))
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting stretch_key
            future.set_exception(exc)

    threading.Thread(target=work, name="meshmark-scrypt", daemon=True).start()


def trial_key(label: str | bytes, salt: bytes, params: ScryptParams = DEFAULT_KDF) -> StretchedKey:
    """A stand-in for the stretch of an unknown key, for null trials and false-alarm experiments only.

    scrypt's output is indistinguishable from uniform bytes, so ``SHA-256(label)`` taken as the
    stretched material gives layouts distributed exactly as those of random wrong keys, without
    paying one scrypt per trial. Never use it for a user's key: it has no work factor.
    """
    if isinstance(label, str):
        label = label.encode("utf-8")
    material = hashlib.sha256(b"meshmark/trial-key/v1\0" + _check_bytes(label, "label")).digest()
    return StretchedKey(material, _check_bytes(salt, "salt"), params)


def clear_stretch_cache() -> None:
    """Forget every stretched key of this process (benchmarks, long-lived services)."""
    with _cache_lock:
        _cache.clear()
        _pending.clear()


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


def derive(key: str | bytes | StretchedKey, purpose: str, nbytes: int = 32, *, salt: bytes = b"") -> bytes:
    """Derive *nbytes* secret bytes for one *purpose* from the key.

    Parameters
    ----------
    key : str, bytes or StretchedKey
        The stretched key (:func:`stretch_key`; version-2 records), or the user's raw key (non-empty;
        ``str`` is UTF-8 encoded; the unstretched derivation of version-1 records).
    purpose : str
        Domain separator, e.g. ``"select"``, ``"signs"``, ``"interleave"``, ``"pilot"``.
    nbytes : int
        Output length, 1 to 8160.
    salt : bytes, optional
        Per-record salt mixed into the derivation (public).

    Returns
    -------
    bytes
        HKDF-SHA256(key, info = purpose ‖ 0x00 ‖ salt), with its own extraction salt for a
        stretched key.
    """
    if isinstance(key, StretchedKey):
        raw, extract_salt = key._material, _STRETCHED_SALT
    else:
        raw, extract_salt = _key_bytes(key), _EXTRACT_SALT
    if not isinstance(purpose, str) or not purpose:
        raise ValueError(f"purpose must be a non-empty str, got {purpose!r}")
    if isinstance(nbytes, bool) or not isinstance(nbytes, (int, np.integer)):
        raise ValueError(f"nbytes must be an int, got {type(nbytes).__name__}")
    salt = _check_bytes(salt, "salt")
    info = purpose.encode("utf-8") + b"\x00" + salt
    return hkdf_sha256(raw, extract_salt, info, int(nbytes))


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
