"""The ``.mmrec`` record: a versioned, self-describing file written beside a marked mesh.

It holds everything extraction needs (reference geometry, sampling, parameters, payload length and
code, as numeric arrays plus a JSON header) and never the key. Only JSON and little-endian numeric
bytes are read back: no pickle, no ``np.load``.

Format, version 2 (written since the scrypt key stretching; version 1 is still read)
-------------------------------------------------------------------------------------
All integers are little-endian. ``align8(x)`` rounds *x* up to a multiple of 8.

======================  ======  ==============================================================
offset                  size    field
======================  ======  ==============================================================
0                       6       magic ``b"MMREC\\0"``
6                       2       format version, uint16 (this module writes 2, reads 1 and 2)
8                       4       header length ``H``, uint32 (at most 4 MiB, JSON nesting <= 32)
12                      H       header: UTF-8 JSON object (ASCII-only, sorted keys, no NaN)
12 + H                  < 8     zero padding up to ``D = align8(12 + H)``
D                       S       data region: each array's *stored* bytes at ``D + offset``
                                (offsets multiples of 8, zero padding between arrays),
                                ``S = data_size`` from the header
D + S                   32      SHA-256 of bytes ``[0, D + S)`` — detects corruption, no key needed
D + S + 32              32      HMAC-SHA256 of bytes ``[0, D + S)`` keyed with
                                ``keys.derive(stretched, "record-mac", salt=key_salt)`` — detects
                                tampering when the key is known
======================  ======  ==============================================================

The file ends exactly at ``D + S + 64``. The header object has the fields

* ``"format"``: ``"meshmark-record"``;
* ``"key_salt"``: 32 hex digits (16 bytes); ``"kdf"``: ``{"name": "scrypt", "n", "r", "p"}``, the
  parameters of :func:`keys.stretch_key` (salt ``key_salt``), whose output ``stretched`` every keyed
  value derives from; ``"key_check"``: 64 hex digits, ``keys.key_check(stretched, salt)``;
  ``"mac"``: ``"hmac-sha256"``;
* ``"arrays"``: list of ``{"name", "dtype", "shape", "codec", "offset", "nbytes"}`` in file order;
  ``dtype`` is one of :data:`DTYPES` (numpy ``dtype.str``) and ``shape`` those of the decoded array;
  ``codec`` one of :data:`record_codecs.CODECS` (lossless ``"zlib"`` unless the writer's *codecs*
  name a quantizer for that array: :data:`WATERMARK_CODECS`); ``nbytes`` the stored size;
* ``"data_size"``: ``S``;
* ``"header"``: the caller's metadata (any JSON object; tuples come back as lists).

Version 1 differs in: ``"kdf": "hkdf-sha256"`` (no stretching: the key check and the MAC derive
from the raw key), no ``codec`` (every array raw, ``nbytes = prod(shape) * itemsize``).

Framing promise for every version: the magic and the uint16 version at offset 6 stay put, and the
file's last 64 bytes are always SHA-256 and HMAC-SHA256 over all bytes before them. A reader
therefore checks the checksum first (any damage → :class:`CorruptRecordError`) and only then the
version (a newer record → :class:`UnsupportedVersionError` naming both versions).

Reading order: size bounds, magic, checksum, version, header JSON (size and depth bounded) and array
table (every array must lie inside the data region, and the decoded sizes, computed from the shapes
with Python integers, must stay under ``max_decoded_bytes`` and 64 times the file size + 16 MiB
before anything is allocated or inflated), then, when a key is given, the key check
(:class:`WrongKeyError`) and the HMAC (:class:`TamperedRecordError`), then the arrays are decoded
(inflating to exactly the announced size). Someone without the key can rewrite a record with a fresh
SHA-256 — only the HMAC tells; an altered ``key_check`` or ``kdf`` shows up as a wrong key.

Arrays come back **read-only** (copy them to modify).

:func:`record_bytes` produces the file's bytes; :func:`write_record` writes them (refusing to replace
an existing file unless ``force=True``). The salt defaults to one derived from the content, so the same
header, arrays and key give a byte-identical file.

What a record reveals (without the key): the reference mesh of the marked model (its prepared
geometry and connectivity, positions exact), the sampling (where each sphere sample sits on it, and
the normals there, quantized), the carrier plan, the embedding parameters, the payload's length and
code (never its content), the salt, the scrypt parameters and a key check. The key check lets
someone holding the record test key guesses offline, at one scrypt (64 MiB, ~0.2 s on this
project's 2-core machine) per guess.
"""

from __future__ import annotations

import hashlib
import hmac
import json
from pathlib import Path

import numpy as np
from meshmark.plugins.safejson import JsonLimitError, loads_bounded

from . import keys as _keys
from . import record_codecs as _codecs

__all__ = [
    "MAGIC",
    "FORMAT_VERSION",
    "MIN_VERSION",
    "DTYPES",
    "RECORD_SUFFIX",
    "WATERMARK_CODECS",
    "RecordError",
    "CorruptRecordError",
    "TamperedRecordError",
    "WrongKeyError",
    "UnsupportedVersionError",
    "record_bytes",
    "write_record",
    "read_record",
    "inspect_record",
]

MAGIC = b"MMREC\0"
FORMAT_VERSION = 2
MIN_VERSION = 1
RECORD_SUFFIX = ".mmrec"
DTYPES = ("|u1", "<u2", "<u4", "<u8", "|i1", "<i2", "<i4", "<i8", "<f4", "<f8", "|b1")
WATERMARK_CODECS = {"sample_bary": "barycentric16", "normals": "octahedral16"}
"""The quantizers of a watermark record's arrays (every other array is stored losslessly, ``"zlib"``)."""
_PREFIX = 12
_TRAILER = 64
_MAX_HEADER = 4 << 20
_MAX_DEPTH = 32
_MAX_NDIM = 32
_EXPANSION = 64
_EXPANSION_SLACK = 16 << 20
DEFAULT_MAX_BYTES = 4 << 30
DEFAULT_MAX_DECODED = 4 << 30


class RecordError(ValueError):
    """Base class of record errors."""


class CorruptRecordError(RecordError):
    """The file is not a readable record: truncated, damaged, or not a record at all."""


class TamperedRecordError(RecordError):
    """The checksum holds but the key's HMAC does not: the record was altered."""


class WrongKeyError(RecordError):
    """The key given is not the one the record was written with."""


class UnsupportedVersionError(RecordError):
    """The record's format version is not one this meshmark reads."""


def _align8(x: int) -> int:
    return (x + 7) & ~7


def _json_default(obj):
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not plain data")


def _dumps(obj) -> bytes:
    try:
        return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                          allow_nan=False, default=_json_default).encode("ascii")
    except (TypeError, ValueError, RecursionError) as exc:
        raise ValueError(f"record header must be plain JSON data (no NaN/Inf, no objects): {exc}") from None


def _prepare_arrays(arrays) -> list[tuple[str, np.ndarray]]:
    if not isinstance(arrays, dict):
        raise ValueError(f"arrays must be a dict of name → array, got {type(arrays).__name__}")
    out = []
    for name, value in arrays.items():
        if not isinstance(name, str) or not name or len(name) > 256 or not name.isprintable():
            raise ValueError(f"array names must be printable non-empty str of ≤ 256 chars, got {name!r}")
        a = np.asarray(value)
        dt = a.dtype
        if dt.kind not in "biuf":
            raise ValueError(f"array {name!r}: only numeric or bool dtypes are stored, got {dt}")
        le = dt.newbyteorder("<")
        if le.str not in DTYPES:
            raise ValueError(f"array {name!r}: dtype {dt} is not one of {', '.join(DTYPES)}")
        if a.ndim > _MAX_NDIM:
            raise ValueError(f"array {name!r}: at most {_MAX_NDIM} dimensions, got {a.ndim}")
        out.append((name, np.ascontiguousarray(a, dtype=le)))
    return out


def _check_codecs(codecs) -> dict:
    codecs = dict(codecs or {})
    for name, codec in codecs.items():
        if codec not in _codecs.CODECS:
            raise ValueError(f"codec of array {name!r} must be one of {', '.join(_codecs.CODECS)}, got {codec!r}")
    return codecs


def _build(header: dict, prepared, salt: bytes, check: str, kdf: _keys.ScryptParams, codecs: dict) -> bytes:
    table, blobs, offset = [], [], 0
    for name, a in prepared:
        blob, codec = _codecs.encode_array(a, codecs.get(name, "zlib"))
        table.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape), "codec": codec,
                      "offset": offset, "nbytes": len(blob)})
        blobs.append(blob)
        offset = _align8(offset + len(blob))
    data_size = offset
    meta = {"format": "meshmark-record", "key_salt": salt.hex(), "key_check": check, "kdf": kdf.describe(),
            "mac": "hmac-sha256", "arrays": table, "data_size": data_size, "header": header}
    head = _dumps(meta)
    if len(head) > _MAX_HEADER:
        raise ValueError(f"record header is {len(head)} bytes; at most {_MAX_HEADER} allowed")
    start = _align8(_PREFIX + len(head))
    body = bytearray(start + data_size)
    body[0:6] = MAGIC
    body[6:8] = FORMAT_VERSION.to_bytes(2, "little")
    body[8:12] = len(head).to_bytes(4, "little")
    body[12:12 + len(head)] = head
    for entry, blob in zip(table, blobs):
        pos = start + entry["offset"]
        body[pos:pos + len(blob)] = blob
    return bytes(body)


def _content_digest(header_bytes: bytes, prepared) -> bytes:
    h = hashlib.sha256(b"meshmark-record-content\0" + header_bytes)
    for name, a in prepared:
        h.update(_dumps([name, a.dtype.str, list(a.shape)]))
        h.update(a.tobytes())
    return h.digest()


def record_bytes(header: dict, arrays: dict, key, *, salt: bytes | None = None,
                 codecs: dict | None = WATERMARK_CODECS, kdf: _keys.ScryptParams = _keys.DEFAULT_KDF) -> bytes:
    """The bytes of a record file (format version 2); :func:`write_record` writes them.

    Parameters
    ----------
    header : dict
        Plain JSON-able metadata (numpy scalars and tuples are converted; nesting at most 32 levels).
    arrays : dict of str → array
        Numeric arrays; stored little-endian, C order, dtypes from :data:`DTYPES`.
    key : str, bytes or keys.StretchedKey
        The watermark key, stretched with scrypt for the record's salt (cached per process); only a
        salted check value and an HMAC derived from the stretched key are stored.
    salt : bytes, optional
        16-byte public salt; by default derived from the content (deterministic files).
    codecs : dict of str → str, optional
        Codec per array name (:data:`record_codecs.CODECS`); arrays not named are stored with
        ``"zlib"`` (lossless). Default :data:`WATERMARK_CODECS`.
    kdf : keys.ScryptParams
        The stretching cost stored in the record (default :data:`keys.DEFAULT_KDF`).

    Raises
    ------
    ValueError
        On a non-JSON header, an unsupported dtype, a bad salt, codec or key.
    """
    if not isinstance(key, _keys.StretchedKey):
        _keys._key_bytes(key)
    if not isinstance(header, dict):
        raise ValueError(f"record header must be a dict, got {type(header).__name__}")
    header_bytes = _dumps(header)
    header = loads_bounded(header_bytes, what="record header", max_bytes=_MAX_HEADER, max_depth=_MAX_DEPTH - 2)
    prepared = _prepare_arrays(arrays)
    codecs = _check_codecs(codecs)
    if salt is None:
        salt = _keys.new_salt(_content_digest(header_bytes, prepared))
    elif not isinstance(salt, (bytes, bytearray)) or len(salt) != _keys.SALT_BYTES:
        raise ValueError(f"salt must be {_keys.SALT_BYTES} bytes, got {salt!r:.40}")
    salt = bytes(salt)
    stretched = _keys.stretch_key(key, salt, kdf)
    body = _build(header, prepared, salt, _keys.key_check(stretched, salt), kdf, codecs)
    tag = hmac.new(_keys.derive(stretched, "record-mac", salt=salt), body, hashlib.sha256).digest()
    return body + hashlib.sha256(body).digest() + tag


def write_record(path, header: dict, arrays: dict, key, *, force: bool = False, salt: bytes | None = None,
                 codecs: dict | None = WATERMARK_CODECS, kdf: _keys.ScryptParams = _keys.DEFAULT_KDF) -> None:
    """Write a record file atomically (the bytes of :func:`record_bytes`; same parameters).

    Raises
    ------
    FileExistsError
        When *path* exists and *force* is false.
    ValueError
        As :func:`record_bytes`.
    """
    data = record_bytes(header, arrays, key, salt=salt, codecs=codecs, kdf=kdf)
    _write_file(Path(path), data, force)


def _write_file(path: Path, data: bytes, force: bool) -> None:
    """Through meshmark's one atomic writer: hidden temporary file, fsync, rename; never a run's input."""
    from meshmark.flow.files import write_file

    write_file(path, data, force=force)


def _load(path, max_bytes: int) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"record {str(path)!r} does not exist or is not a file")
    size = path.stat().st_size
    if size < _PREFIX + _TRAILER:
        raise CorruptRecordError(
            f"record {str(path)!r} is truncated: {size} bytes, a record has at least {_PREFIX + _TRAILER}")
    if size > max_bytes:
        raise RecordError(f"record {str(path)!r} is {size} bytes, more than the limit of {max_bytes}")
    buf = np.empty(size, dtype=np.uint8)
    with open(path, "rb") as fh:
        got = fh.readinto(memoryview(buf))
        if got != size or fh.read(1):
            raise CorruptRecordError(f"record {str(path)!r} changed size while being read")
    return buf


def _verify_frame(buf: np.ndarray, name: str) -> int:
    mv = memoryview(buf)
    if bytes(mv[:6]) != MAGIC:
        raise CorruptRecordError(f"{name} is not a meshmark record (bad magic bytes)")
    end = buf.size - _TRAILER
    if not hmac.compare_digest(hashlib.sha256(mv[:end]).digest(), bytes(mv[end:end + 32])):
        raise CorruptRecordError(f"{name} is corrupt: its SHA-256 checksum does not match (damaged or truncated)")
    version = int.from_bytes(bytes(mv[6:8]), "little")
    if version > FORMAT_VERSION:
        raise UnsupportedVersionError(
            f"{name} has record format version {version}, newer than this meshmark reads "
            f"(version {FORMAT_VERSION}); upgrade meshmark to read it")
    if version < MIN_VERSION or version not in _PARSERS:
        raise UnsupportedVersionError(
            f"{name} has record format version {version}; this meshmark reads versions "
            f"{MIN_VERSION} to {FORMAT_VERSION}")
    return version


def _int(value, what: str, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise CorruptRecordError(f"{name}: {what} must be a non-negative integer, got {value!r:.60}")
    return value


def _header_json(buf: np.ndarray, name: str) -> tuple[dict, int]:
    mv = memoryview(buf)
    end = buf.size - _TRAILER
    hlen = int.from_bytes(bytes(mv[8:12]), "little")
    if hlen > _MAX_HEADER or _PREFIX + hlen > end:
        raise CorruptRecordError(
            f"{name}: header length {hlen} does not fit in the {buf.size}-byte file (at most {_MAX_HEADER})")
    try:
        meta = loads_bounded(bytes(mv[_PREFIX:_PREFIX + hlen]), what=f"{name} header", max_bytes=_MAX_HEADER,
                             max_depth=_MAX_DEPTH)
    except JsonLimitError as exc:
        raise CorruptRecordError(str(exc)) from None
    if not isinstance(meta, dict) or meta.get("format") != "meshmark-record":
        raise CorruptRecordError(f"{name}: header is not a meshmark record header")
    for field, kind in (("key_salt", str), ("key_check", str), ("arrays", list), ("header", dict)):
        if not isinstance(meta.get(field), kind):
            raise CorruptRecordError(f"{name}: header field {field!r} missing or not a {kind.__name__}")
    try:
        meta["_salt"] = bytes.fromhex(meta["key_salt"])
    except ValueError:
        raise CorruptRecordError(f"{name}: key_salt is not hex") from None
    return meta, hlen


def _array_entry(entry, version: int, data_size: int, seen: set, name: str) -> int:
    """Check one array table entry; returns the decoded array's size in bytes."""
    if not isinstance(entry, dict):
        raise CorruptRecordError(f"{name}: array table entries must be objects")
    aname = entry.get("name")
    if not isinstance(aname, str) or not aname or aname in seen:
        raise CorruptRecordError(f"{name}: array names must be unique non-empty strings, got {aname!r:.60}")
    seen.add(aname)
    dtype = entry.get("dtype")
    if dtype not in DTYPES:
        raise CorruptRecordError(f"{name}: array {aname!r} has dtype {dtype!r:.20}, not one of {', '.join(DTYPES)}")
    shape = entry.get("shape")
    if not isinstance(shape, list) or len(shape) > _MAX_NDIM:
        raise CorruptRecordError(f"{name}: array {aname!r} shape must be a list of ≤ {_MAX_NDIM} sizes")
    count = 1
    for s in shape:
        count *= _int(s, f"array {aname!r} shape entry", name)
    decoded = count * np.dtype(dtype).itemsize
    offset = _int(entry.get("offset"), f"array {aname!r} offset", name)
    nbytes = _int(entry.get("nbytes"), f"array {aname!r} nbytes", name)
    if version == 1:
        entry["codec"] = "raw"
    elif entry.get("codec") not in _codecs.CODECS:
        raise CorruptRecordError(f"{name}: array {aname!r} has codec {entry.get('codec')!r:.30}, not one of "
                                 f"{', '.join(_codecs.CODECS)}")
    if entry["codec"] == "raw" and nbytes != decoded:
        raise CorruptRecordError(
            f"{name}: array {aname!r} of shape {shape} and dtype {dtype} needs {decoded} bytes, the table says {nbytes}")
    if offset % 8 or offset + nbytes > data_size:
        raise CorruptRecordError(
            f"{name}: array {aname!r} claims bytes [{offset}, {offset + nbytes}) of a {data_size}-byte data region")
    return decoded


def _parse(buf: np.ndarray, name: str, version: int, max_decoded: int) -> dict:
    meta, hlen = _header_json(buf, name)
    if version >= 2:
        try:
            meta["_kdf"] = _keys.ScryptParams.from_description(meta.get("kdf"))
        except ValueError as exc:
            raise CorruptRecordError(f"{name}: {exc}") from None
    start = _align8(_PREFIX + hlen)
    end = buf.size - _TRAILER
    data_size = _int(meta.get("data_size"), "data_size", name)
    if start + data_size != end:
        raise CorruptRecordError(
            f"{name}: header announces {data_size} data bytes at offset {start}, the file holds {end - start}")
    seen: set = set()
    decoded = sum(_array_entry(e, version, data_size, seen, name) for e in meta["arrays"])
    limit = min(int(max_decoded), _EXPANSION * buf.size + _EXPANSION_SLACK)
    if decoded > limit:
        raise CorruptRecordError(
            f"{name}: its arrays would take {decoded} bytes once decoded, more than the limit of {limit} "
            f"(64 x the {buf.size}-byte file + 16 MiB, at most max_decoded_bytes={int(max_decoded)}); "
            "refusing a decompression bomb")
    meta["_start"] = start
    return meta


_PARSERS = {1: _parse, 2: _parse}


def _open(path, max_bytes: int, max_decoded: int = DEFAULT_MAX_DECODED):
    name = f"record {str(path)!r}"
    buf = _load(path, max_bytes)
    version = _verify_frame(buf, name)
    meta = _PARSERS[version](buf, name, version, max_decoded)
    return buf, version, meta, name


def _verify_key(buf: np.ndarray, meta: dict, version: int, key, name: str) -> None:
    salt = meta["_salt"]
    if version == 1:
        if isinstance(key, _keys.StretchedKey):
            raise WrongKeyError(f"{name} is a version-1 record (no key stretching): pass the key itself")
        material = key
    else:
        try:
            material = _keys.stretch_key(key, salt, meta["_kdf"])
        except ValueError as exc:
            if isinstance(key, _keys.StretchedKey):
                raise WrongKeyError(f"{name}: {exc}") from None
            raise
    if not _keys.verify_key(material, salt, meta["key_check"]):
        raise WrongKeyError(f"{name} was written with a different key (the key check does not match)")
    end = buf.size - _TRAILER
    mv = memoryview(buf)
    tag = hmac.new(_keys.derive(material, "record-mac", salt=salt), mv[:end], hashlib.sha256).digest()
    if not hmac.compare_digest(tag, bytes(mv[end + 32:])):
        raise TamperedRecordError(
            f"{name} has been altered: its checksum is consistent but the key's HMAC does not match")


def read_record(path, key=None, *, max_bytes: int = DEFAULT_MAX_BYTES,
                max_decoded_bytes: int = DEFAULT_MAX_DECODED):
    """Read and verify a record (format version 1 or 2).

    Parameters
    ----------
    path : path
    key : str, bytes or keys.StretchedKey, optional
        When given, the key check and the HMAC are verified too (a version-2 record stretches the
        key with its stored scrypt parameters, once per process and salt).
    max_bytes : int
        Refuse larger files.
    max_decoded_bytes : int
        Refuse records whose arrays would take more once decoded (also capped at 64 times the file
        size + 16 MiB).

    Returns
    -------
    header : dict
        The caller's metadata as written (JSON types).
    arrays : dict of str → ndarray
        Read-only arrays (views into the loaded file for raw arrays).

    Raises
    ------
    CorruptRecordError, UnsupportedVersionError, WrongKeyError, TamperedRecordError
        See the module documentation; all derive from :class:`RecordError` (a ``ValueError``).
    """
    buf, version, meta, name = _open(path, max_bytes, max_decoded_bytes)
    if key is not None:
        _verify_key(buf, meta, version, key, name)
    return meta["header"], _decode_arrays(buf, meta, name)


def _decode_arrays(buf: np.ndarray, meta: dict, name: str) -> dict:
    buf.flags.writeable = False
    start = meta["_start"]
    arrays = {}
    for entry in meta["arrays"]:
        lo = start + entry["offset"]
        raw = buf[lo:lo + entry["nbytes"]]
        dtype = np.dtype(entry["dtype"])
        if entry["codec"] == "raw":
            arrays[entry["name"]] = raw.view(dtype).reshape(entry["shape"])
            continue
        try:
            a = _codecs.decode_array(raw.data, entry["codec"], dtype, tuple(entry["shape"]))
        except _codecs.CodecError as exc:
            raise CorruptRecordError(f"{name}: array {entry['name']!r} {exc}") from None
        a.flags.writeable = False
        arrays[entry["name"]] = a
    return arrays


class PendingVerification:
    """The key check and HMAC of a record opened before its key is verified (:func:`open_record`).

    It keeps the bytes that were read, so what is verified later is exactly what was decoded.
    """

    def __init__(self, buf: np.ndarray, meta: dict, version: int, name: str):
        self._buf, self._meta, self._version, self._name = buf, meta, version, name

    def prestretch(self, key) -> None:
        """Start the record's key stretch in the background (:func:`keys.prestretch`)."""
        if self._version >= 2 and key and not isinstance(key, _keys.StretchedKey):
            _keys.prestretch(key, self._meta["_salt"], self._meta["_kdf"])

    def verify(self, key) -> None:
        """Raise :class:`WrongKeyError` or :class:`TamperedRecordError` unless *key* wrote this record."""
        _verify_key(self._buf, self._meta, self._version, key, self._name)


def open_record(path, *, max_bytes: int = DEFAULT_MAX_BYTES, max_decoded_bytes: int = DEFAULT_MAX_DECODED):
    """Read a record and check its SHA-256 now, its key check and HMAC later.

    Extraction opens the record, starts the key stretch (:meth:`PendingVerification.prestretch`) and
    registers the suspect meanwhile; it verifies the key (:meth:`PendingVerification.verify`) before it reads
    the mark. Returns ``(header, arrays, pending)``; raises as :func:`read_record` does without a key.
    """
    buf, version, meta, name = _open(path, max_bytes, max_decoded_bytes)
    return meta["header"], _decode_arrays(buf, meta, name), PendingVerification(buf, meta, version, name)


def prestretch_record_key(path, key) -> bool:
    """Start the key stretch of the record at *path* in the background, from its header alone.

    Reads only the first ``12 + H`` bytes (magic, version, header) and nothing is verified: the salt and
    scrypt parameters merely choose what to compute early (``meshmark extract`` calls this before it imports
    scipy, libigl and the stage families, so the stretch runs beside those imports and the registration).
    :func:`open_record` and :meth:`PendingVerification.verify` later check everything and use the result
    only when the verified header names the same salt and parameters. Returns whether a stretch was started; any problem
    (missing file, version 1, damaged header) returns False and is reported by the full read.
    """
    if not key or isinstance(key, _keys.StretchedKey):
        return False
    try:
        with open(path, "rb") as fh:
            prefix = fh.read(_PREFIX)
            hlen = int.from_bytes(prefix[8:12], "little")
            if len(prefix) < _PREFIX or prefix[:6] != MAGIC or prefix[6:8] == b"\1\0" or hlen > _MAX_HEADER:
                return False
            meta = loads_bounded(fh.read(hlen), what="record header", max_bytes=_MAX_HEADER, max_depth=_MAX_DEPTH)
        _keys.prestretch(key, bytes.fromhex(meta["key_salt"]), _keys.ScryptParams.from_description(meta["kdf"]))
    except (OSError, ValueError, TypeError, KeyError, JsonLimitError):
        return False
    return True


def inspect_record(path, *, max_bytes: int = DEFAULT_MAX_BYTES) -> dict:
    """The record's metadata without the key (checksum and structure verified, HMAC not).

    Returns
    -------
    dict
        ``version``, ``file_size``, ``data_size``, ``key_salt``, ``key_check``, ``kdf``, ``mac``,
        ``arrays`` (the table) and ``header`` (the caller's metadata).
    """
    buf, version, meta, _ = _open(path, max_bytes)
    return {"version": version, "file_size": int(buf.size), "data_size": meta["data_size"],
            "key_salt": meta["key_salt"], "key_check": meta["key_check"],
            "kdf": meta.get("kdf"), "mac": meta.get("mac"),
            "arrays": [dict(e) for e in meta["arrays"]], "header": meta["header"]}
