"""The ``.mmrec`` record: a versioned, self-describing file written beside a marked mesh.

It holds everything extraction needs (reference geometry, sampling, parameters, payload length and
code, as numeric arrays plus a JSON header) and never the key. Only JSON and raw little-endian
numeric bytes are read back: no pickle, no ``np.load``.

Format, version 1
-----------------
All integers are little-endian. ``align8(x)`` rounds *x* up to a multiple of 8.

======================  ======  ==============================================================
offset                  size    field
======================  ======  ==============================================================
0                       6       magic ``b"MMREC\\0"``
6                       2       format version, uint16 (this module writes 1, reads 1)
8                       4       header length ``H``, uint32 (at most 64 MiB)
12                      H       header: UTF-8 JSON object (ASCII-only, sorted keys, no NaN)
12 + H                  < 8     zero padding up to ``D = align8(12 + H)``
D                       S       data region: each array's raw C-order bytes at ``D + offset``
                                (offsets multiples of 8, zero padding between arrays),
                                ``S = data_size`` from the header
D + S                   32      SHA-256 of bytes ``[0, D + S)`` — detects corruption, no key needed
D + S + 32              32      HMAC-SHA256 of bytes ``[0, D + S)`` keyed with
                                ``keys.derive(key, "record-mac", salt=key_salt)`` — detects
                                tampering when the key is known
======================  ======  ==============================================================

The file ends exactly at ``D + S + 64``. The header object has the fields

* ``"format"``: ``"meshmark-record"``;
* ``"key_salt"``: 32 hex digits (16 bytes); ``"key_check"``: 64 hex digits,
  ``keys.key_check(key, salt)``; ``"kdf"``: ``"hkdf-sha256"``; ``"mac"``: ``"hmac-sha256"``;
* ``"arrays"``: list of ``{"name", "dtype", "shape", "offset", "nbytes"}`` in file order; ``dtype`` is
  one of :data:`DTYPES` (numpy ``dtype.str``), ``nbytes = prod(shape) * itemsize``;
* ``"data_size"``: ``S``;
* ``"header"``: the caller's metadata (any JSON object; tuples come back as lists).

Framing promise for every version: the magic and the uint16 version at offset 6 stay put, and the
file's last 64 bytes are always SHA-256 and HMAC-SHA256 over all bytes before them. A reader
therefore checks the checksum first (any damage → :class:`CorruptRecordError`) and only then the
version (a newer record → :class:`UnsupportedVersionError` naming both versions).

Reading order: size bounds, magic, checksum, version, header JSON and array table (every array
must lie inside the data region and its ``nbytes`` must match its shape, checked with Python
integers before anything is allocated), then, when a key is given, the key check
(:class:`WrongKeyError`) and the HMAC (:class:`TamperedRecordError`). Someone without the key can
rewrite a record with a fresh SHA-256 — only the HMAC tells; an altered ``key_check`` shows up as a
wrong key.

Arrays come back as **read-only** views into one buffer holding the file (copy them to modify).

Writing is atomic (temporary file in the same folder, then rename) and refuses to replace an
existing file unless ``force=True``. The salt defaults to one derived from the content, so the same
header, arrays and key give a byte-identical file.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from . import keys as _keys

__all__ = [
    "MAGIC",
    "FORMAT_VERSION",
    "MIN_VERSION",
    "DTYPES",
    "RECORD_SUFFIX",
    "RecordError",
    "CorruptRecordError",
    "TamperedRecordError",
    "WrongKeyError",
    "UnsupportedVersionError",
    "write_record",
    "read_record",
    "inspect_record",
]

MAGIC = b"MMREC\0"
FORMAT_VERSION = 1
MIN_VERSION = 1
RECORD_SUFFIX = ".mmrec"
DTYPES = ("|u1", "<u2", "<u4", "<u8", "|i1", "<i2", "<i4", "<i8", "<f4", "<f8", "|b1")
_PREFIX = 12
_TRAILER = 64
_MAX_HEADER = 64 << 20
_MAX_NDIM = 32
DEFAULT_MAX_BYTES = 4 << 30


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
    except (TypeError, ValueError) as exc:
        raise ValueError(f"record header must be plain JSON data (no NaN/Inf, no objects): {exc}") from None


def _contains_key(obj, key_text: str | None, key_bytes: bytes) -> bool:
    if isinstance(obj, dict):
        return any(_contains_key(k, key_text, key_bytes) or _contains_key(v, key_text, key_bytes)
                   for k, v in obj.items())
    if isinstance(obj, (list, tuple)):
        return any(_contains_key(v, key_text, key_bytes) for v in obj)
    if isinstance(obj, str) and key_text is not None:
        return obj == key_text or (len(key_text) >= 8 and key_text in obj)
    if isinstance(obj, bytes):
        return obj == key_bytes
    return False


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


def _build(header: dict, prepared, salt: bytes, check: str) -> tuple[bytes, int]:
    table, offset = [], 0
    for name, a in prepared:
        table.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape), "offset": offset,
                      "nbytes": int(a.nbytes)})
        offset = _align8(offset + int(a.nbytes))
    data_size = offset
    meta = {"format": "meshmark-record", "key_salt": salt.hex(), "key_check": check, "kdf": "hkdf-sha256",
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
    for entry, (_, a) in zip(table, prepared):
        pos = start + entry["offset"]
        body[pos:pos + entry["nbytes"]] = a.tobytes()
    return bytes(body), start


def _content_digest(header_bytes: bytes, prepared) -> bytes:
    h = hashlib.sha256(b"meshmark-record-content\0" + header_bytes)
    for name, a in prepared:
        h.update(_dumps([name, a.dtype.str, list(a.shape)]))
        h.update(a.tobytes())
    return h.digest()


def write_record(path, header: dict, arrays: dict, key: str | bytes, *, force: bool = False,
                 salt: bytes | None = None) -> None:
    """Write a record file atomically.

    Parameters
    ----------
    path : path
        Destination (conventionally ending in ``.mmrec``).
    header : dict
        Plain JSON-able metadata (numpy scalars and tuples are converted).
    arrays : dict of str → array
        Numeric arrays; stored little-endian, C order, dtypes from :data:`DTYPES`.
    key : str or bytes
        The watermark key; only a salted check value and an HMAC derived from it are stored.
    force : bool
        Replace an existing file.
    salt : bytes, optional
        16-byte public salt; by default derived from the content (deterministic files).

    Raises
    ------
    FileExistsError
        When *path* exists and *force* is false.
    ValueError
        On a non-JSON header, an unsupported dtype, or a header holding the key itself.
    """
    key_bytes = _keys._key_bytes(key)
    try:
        key_text = key if isinstance(key, str) else key_bytes.decode("utf-8")
    except UnicodeDecodeError:
        key_text = None
    if not isinstance(header, dict):
        raise ValueError(f"record header must be a dict, got {type(header).__name__}")
    header_bytes = _dumps(header)
    header = json.loads(header_bytes)
    if _contains_key(header, key_text, key_bytes):
        raise ValueError("the record header contains the key itself; records never store the key")
    prepared = _prepare_arrays(arrays)
    if salt is None:
        salt = _keys.new_salt(_content_digest(header_bytes, prepared))
    elif not isinstance(salt, (bytes, bytearray)) or len(salt) != _keys.SALT_BYTES:
        raise ValueError(f"salt must be {_keys.SALT_BYTES} bytes, got {salt!r:.40}")
    salt = bytes(salt)
    body, _ = _build(header, prepared, salt, _keys.key_check(key, salt))
    digest = hashlib.sha256(body).digest()
    tag = hmac.new(_keys.derive(key, "record-mac", salt=salt), body, hashlib.sha256).digest()

    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"record {str(path)!r} exists; pass force=True to replace it")
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(body)
            fh.write(digest)
            fh.write(tag)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files
        if force:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)  # atomic and never clobbers
            except FileExistsError:
                raise FileExistsError(f"record {str(path)!r} exists; pass force=True to replace it") from None
            except OSError:  # no hard links on this file system
                if path.exists():
                    raise FileExistsError(f"record {str(path)!r} exists; pass force=True to replace it") from None
                os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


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


def _parse_v1(buf: np.ndarray, name: str) -> dict:
    mv = memoryview(buf)
    end = buf.size - _TRAILER
    hlen = int.from_bytes(bytes(mv[8:12]), "little")
    if hlen > _MAX_HEADER or _PREFIX + hlen > end:
        raise CorruptRecordError(f"{name}: header length {hlen} does not fit in the {buf.size}-byte file")
    try:
        meta = json.loads(bytes(mv[_PREFIX:_PREFIX + hlen]).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise CorruptRecordError(f"{name}: header is not valid UTF-8 JSON ({type(exc).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != "meshmark-record":
        raise CorruptRecordError(f"{name}: header is not a meshmark record header")
    for field, kind in (("key_salt", str), ("key_check", str), ("arrays", list), ("header", dict)):
        if not isinstance(meta.get(field), kind):
            raise CorruptRecordError(f"{name}: header field {field!r} missing or not a {kind.__name__}")
    try:
        salt = bytes.fromhex(meta["key_salt"])
    except ValueError:
        raise CorruptRecordError(f"{name}: key_salt is not hex") from None
    meta["_salt"] = salt
    start = _align8(_PREFIX + hlen)
    data_size = _int(meta.get("data_size"), "data_size", name)
    if start + data_size != end:
        raise CorruptRecordError(
            f"{name}: header announces {data_size} data bytes at offset {start}, the file holds {end - start}")
    seen = set()
    for entry in meta["arrays"]:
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
        offset = _int(entry.get("offset"), f"array {aname!r} offset", name)
        nbytes = _int(entry.get("nbytes"), f"array {aname!r} nbytes", name)
        if nbytes != count * np.dtype(dtype).itemsize:
            raise CorruptRecordError(
                f"{name}: array {aname!r} of shape {shape} and dtype {dtype} needs "
                f"{count * np.dtype(dtype).itemsize} bytes, the table says {nbytes}")
        if offset % 8 or offset + nbytes > data_size:
            raise CorruptRecordError(
                f"{name}: array {aname!r} claims bytes [{offset}, {offset + nbytes}) of a {data_size}-byte data region")
    meta["_start"] = start
    return meta


_PARSERS = {1: _parse_v1}


def _open(path, max_bytes: int):
    name = f"record {str(path)!r}"
    buf = _load(path, max_bytes)
    version = _verify_frame(buf, name)
    meta = _PARSERS[version](buf, name)
    return buf, version, meta, name


def read_record(path, key: str | bytes | None = None, *, max_bytes: int = DEFAULT_MAX_BYTES):
    """Read and verify a record.

    Parameters
    ----------
    path : path
    key : str or bytes, optional
        When given, the key check and the HMAC are verified too.
    max_bytes : int
        Refuse larger files.

    Returns
    -------
    header : dict
        The caller's metadata as written (JSON types).
    arrays : dict of str → ndarray
        Read-only views into the loaded file.

    Raises
    ------
    CorruptRecordError, UnsupportedVersionError, WrongKeyError, TamperedRecordError
        See the module documentation; all derive from :class:`RecordError` (a ``ValueError``).
    """
    buf, _, meta, name = _open(path, max_bytes)
    if key is not None:
        salt = meta["_salt"]
        if not _keys.verify_key(key, salt, meta["key_check"]):
            raise WrongKeyError(f"{name} was written with a different key (the key check does not match)")
        end = buf.size - _TRAILER
        mv = memoryview(buf)
        tag = hmac.new(_keys.derive(key, "record-mac", salt=salt), mv[:end], hashlib.sha256).digest()
        if not hmac.compare_digest(tag, bytes(mv[end + 32:])):
            raise TamperedRecordError(
                f"{name} has been altered: its checksum is consistent but the key's HMAC does not match")
    buf.flags.writeable = False
    start = meta["_start"]
    arrays = {}
    for entry in meta["arrays"]:
        lo = start + entry["offset"]
        raw = buf[lo:lo + entry["nbytes"]]
        arrays[entry["name"]] = raw.view(np.dtype(entry["dtype"])).reshape(entry["shape"])
    return meta["header"], arrays


def inspect_record(path, *, max_bytes: int = DEFAULT_MAX_BYTES) -> dict:
    """The record's metadata without the key (checksum and structure verified, HMAC not).

    Returns
    -------
    dict
        ``version``, ``file_size``, ``data_size``, ``key_salt``, ``key_check``, ``arrays`` (the table)
        and ``header`` (the caller's metadata).
    """
    buf, version, meta, _ = _open(path, max_bytes)
    return {"version": version, "file_size": int(buf.size), "data_size": meta["data_size"],
            "key_salt": meta["key_salt"], "key_check": meta["key_check"],
            "kdf": meta.get("kdf"), "mac": meta.get("mac"),
            "arrays": [dict(e) for e in meta["arrays"]], "header": meta["header"]}
