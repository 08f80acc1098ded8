"""The ``.mmz`` compressed mesh: decimation + MLFF codes + compact connectivity, and its file format.

Compression (:func:`compress_mesh`)
-----------------------------------
1. Decimate to the max face ratio (:mod:`meshmark.plugins.compress.decimate`; ``face_ratio=1`` keeps every face,
   dropping only unreferenced vertices).
2. Normalize each axis to [-1, 1] (centre and half extent go to the header).
3. Reorder vertices by reverse Cuthill-McKee on the vertex graph (locality for the delta codes below).
4. Encode ``(x, y, z, face_ratio)`` with the MLFF encoder to ``k`` sigmoid codes per vertex; quantize
   each code uniformly to ``bits`` bits over its own [min, max] on this mesh (the range goes to the header,
   so the network's code scale does not waste levels).
5. Residual (``residual_bits > 0``, default 12; 0 is the paper's pure network output): the decoder's output from the *quantized* codes is the
   prediction; the difference to the true normalized position is rounded to a step of
   ``2 / 2**residual_bits`` (so ``residual_bits`` is the final precision per axis over [-1, 1]) and stored.
   Without it the error is the network's (RMS ~3 % of the half extent for the shipped model, see
   :mod:`meshmark.plugins.compress.train`); with it the error is bounded by half a step per axis.

Honest accounting: a 4 -> 3 bottleneck over normalized coordinates is a smooth, lossy change of variables;
by itself it saves 1 of 4 inputs. The compression ratio comes from the decimation (~1/face_ratio), the code
quantization (3 x 12 bits instead of 3 x 32) and the connectivity coding; the residual buys back accuracy.
Measured (``benchmarks/bench_compress.py``, shipped ``mlff-h3``; horse at face ratio 0.3, 14,543 vertices,
29,082 faces): faces 46.3 kB (12.7 bits/face); without residual the error is the network's (RMS 1.6 %,
max 6.5 % of the bbox diagonal) whether the codes have 8 bits (73.0 kB) or 12 (94.9 kB); with
``residual_bits=12`` RMS 7e-5, max 1.2e-4 of the diagonal at 101.7 kB (6-bit codes), 105.2 kB (8),
124.3 kB (12). The same container holding 12-bit quantized coordinates instead of codes would be 93.3 kB at
~7e-5: the network does not pay for itself; it is here because the paper's method is.

File layout, version 1 (all integers little-endian)
----------------------------------------------------
======  =======  =====================================================================================
offset  size     field
======  =======  =====================================================================================
0       8        magic ``\\x89MMZ\\r\\n\\x1a\\n``
8       2        format version (uint16) = 1
10      2        flags (uint16) = 0
12      4        header length ``H`` (uint32, <= 1 MiB)
16      8        payload length ``P`` (uint64); the file is exactly ``28 + H + P`` bytes
24      4        CRC-32 (zlib) of header bytes followed by payload bytes
28      H        header: UTF-8 JSON object (below)
28+H    P        payload: the sections, each an LZMA2 raw stream (``lzma.FORMAT_RAW``, preset 6, 1 MiB dictionary)
======  =======  =====================================================================================

Header fields: ``n_vertices``, ``n_faces``, ``center`` [3], ``half_extent`` [3], ``face_ratio``,
``model`` {``name``, ``sha256``, ``hidden``}, ``code_bits``, ``code_min`` [k], ``code_max`` [k],
``residual_bits``, ``sections`` {name: {``offset``, ``length``, ``raw_length``}} with sections
``faces``, ``codes`` and (when ``residual_bits > 0``) ``residual``; plus informative ``source``
(input counts) and ``decimation`` (Table 2.1 quantities).

Section contents (after LZMA2): unsigned LEB128 varints.
* ``faces``: faces relabelled in the new vertex order, each rotated so its smallest index ``a`` comes first
  (orientation kept), sorted by (a, b, c); then for every face ``a - a_prev`` (>= 0), ``b - a``, ``c - a``
  (both > 0), stored as three planes: all ``a`` deltas, then all ``b - a``, then all ``c - a``.
* ``codes``: for each code in turn (``k`` planes), per vertex in the new order, the quantized integer
  minus the previous vertex's, zigzag.
* ``residual``: for each axis in turn (3 planes), per vertex, the residual integer minus the previous
  vertex's, zigzag.

Reading checks the magic, version, lengths, CRC, the header (at most 1 MiB of JSON nested at most 32
levels; types; finite numbers in range: codes in [0, 1], centre and half extent below 1e290), that sections
lie inside the payload, that each section's ``raw_length`` is possible for the counts (between one and five
bytes per varint), and that the counts stay under the caps (:func:`inflation_caps`: at most
``64 faces`` and ``32 vertices`` per byte of the file, and 4 M faces and 2 M vertices in all, unless
``max_faces``/``max_vertices`` — ``meshmark decompress --max-faces N --max-vertices N`` — raise them) — all
from the header, before anything is allocated or inflated; then that every stream inflates to exactly its
declared ``raw_length`` (never more is inflated), that varint streams hold exactly the expected number of
values, that face indices are in range and the decoded vertices finite. Any failure raises
:class:`CompressedFileError` (a ``ValueError``).
"""

from __future__ import annotations

import json
import lzma
import struct
import time
import zlib
from pathlib import Path

import numpy as np
from meshmark.plugins.compress.decimate import decimate_mesh
from meshmark.plugins.compress.mlff import (
    MLFFModel,
    denormalize_vertices,
    features,
    load_model,
    normalize_vertices,
)
from meshmark.plugins.geometry import unique_edges
from meshmark.plugins.mesh import as_mesh_arrays
from meshmark.plugins.safejson import JsonLimitError, loads_bounded

__all__ = [
    "CompressedFileError",
    "InflationLimitError",
    "inflation_caps",
    "DEFAULT_MAX_FACES",
    "DEFAULT_MAX_VERTICES",
    "MAGIC",
    "VERSION",
    "compress_mesh",
    "decompress_mesh",
    "compress_file",
    "decompress_file",
    "read_header",
    "read_mesh_file",
    "write_mesh_file",
    "vertex_errors",
]

MAGIC = b"\x89MMZ\r\n\x1a\n"
VERSION = 1
_PREFIX = struct.Struct("<8sHHIQI")
_MAX_HEADER = 1 << 20
_MAX_COUNT = (1 << 31) - 1
_FILTERS = [{"id": lzma.FILTER_LZMA2, "preset": 6, "dict_size": 1 << 20}]
_MAX_DEPTH = 32
_MAX_MAGNITUDE = 1e290
DEFAULT_MAX_FACES = 4_000_000
DEFAULT_MAX_VERTICES = 2_000_000
FACES_PER_BYTE = 64
VERTICES_PER_BYTE = 32


class CompressedFileError(ValueError):
    """A ``.mmz`` file is truncated, corrupt, of another version, or needs a model that is not loaded."""


class InflationLimitError(CompressedFileError):
    """A ``.mmz`` header announces more vertices or faces than the caps allow (a possible decompression bomb)."""


def inflation_caps(file_bytes: int, *, max_faces: int | None = None, max_vertices: int | None = None) -> dict:
    """The most faces and vertices a ``.mmz`` file of *file_bytes* bytes may decode to.

    Parameters
    ----------
    file_bytes : int
        Size of the whole file.
    max_faces, max_vertices : int, optional
        Explicit caps (the override for files known to be safe); when not given the cap is the smaller of
        :data:`FACES_PER_BYTE` (:data:`VERTICES_PER_BYTE`) per byte of the file and :data:`DEFAULT_MAX_FACES`
        (:data:`DEFAULT_MAX_VERTICES`). The compressor writes 0.3 faces per byte on the horse; 64 per byte
        keeps a 9 kB file under 600 k faces (not the 20 M, 3.4 GB to decode, such a file can announce).

    Returns ``{"faces": int, "vertices": int}``.
    """
    caps = {}
    for name, given, per_byte, default in (("faces", max_faces, FACES_PER_BYTE, DEFAULT_MAX_FACES),
                                           ("vertices", max_vertices, VERTICES_PER_BYTE, DEFAULT_MAX_VERTICES)):
        if given is None:
            caps[name] = min(default, per_byte * int(file_bytes))
        elif isinstance(given, bool) or not isinstance(given, (int, np.integer)) or given < 1:
            raise ValueError(f"max_{name} must be a positive integer, got {given!r}")
        else:
            caps[name] = int(given)
    return caps


# ------------------------------------------------------------------------------------------ varints
def _zigzag(x: np.ndarray) -> np.ndarray:
    x = x.astype(np.int64)
    return ((x << 1) ^ (x >> 63)).astype(np.uint64)


def _unzigzag(z: np.ndarray) -> np.ndarray:
    z = z.astype(np.uint64)
    return ((z >> np.uint64(1)).astype(np.int64)) ^ (-(z & np.uint64(1)).astype(np.int64))


def _varint_encode(values: np.ndarray) -> bytes:
    v = np.asarray(values, dtype=np.uint64).ravel()
    if v.size and int(v.max()) >= 1 << 35:
        raise ValueError("varint value out of range (>= 2**35)")
    nbytes = np.ones(v.size, np.int64)
    for shift in (7, 14, 21, 28):
        nbytes += v >= np.uint64(1 << shift)
    total = int(nbytes.sum())
    owner = np.repeat(np.arange(v.size), nbytes)
    starts = np.cumsum(nbytes) - nbytes
    pos = np.arange(total) - starts[owner]
    out = ((v[owner] >> (7 * pos).astype(np.uint64)) & np.uint64(0x7F)).astype(np.uint8)
    out[pos < nbytes[owner] - 1] |= 0x80
    return out.tobytes()


def _varint_decode(data: bytes, count: int, what: str) -> np.ndarray:
    b = np.frombuffer(data, dtype=np.uint8)
    if b.size == 0:
        if count:
            raise CompressedFileError(f"{what}: expected {count} values, the stream is empty")
        return np.zeros(0, np.uint64)
    cont = (b & 0x80) != 0
    if cont[-1]:
        raise CompressedFileError(f"{what}: the last varint is cut off")
    ends = np.flatnonzero(~cont)
    if ends.size != count:
        raise CompressedFileError(f"{what}: expected {count} values, the stream holds {ends.size}")
    vid = np.zeros(b.size, np.int64)
    vid[ends[:-1] + 1] = 1
    vid = np.cumsum(vid)
    starts = np.concatenate([[0], ends[:-1] + 1])
    pos = np.arange(b.size) - starts[vid]
    if pos.max() > 4:
        raise CompressedFileError(f"{what}: a varint is longer than 5 bytes")
    weights = (b & 0x7F).astype(np.float64) * np.exp2(7.0 * pos)
    return np.bincount(vid, weights=weights, minlength=count).astype(np.uint64)


def _pack(raw: bytes) -> bytes:
    return lzma.compress(raw, format=lzma.FORMAT_RAW, filters=_FILTERS)


def _unpack(blob: bytes, raw_length: int, what: str) -> bytes:
    dec = lzma.LZMADecompressor(format=lzma.FORMAT_RAW, filters=_FILTERS)
    try:
        out = dec.decompress(blob, max_length=raw_length + 1)
    except lzma.LZMAError as exc:
        raise CompressedFileError(f"section {what!r} does not inflate: {exc}") from exc
    if len(out) != raw_length:
        raise CompressedFileError(f"section {what!r}: declared {raw_length} raw bytes, inflates to {len(out)}")
    return out


# ------------------------------------------------------------------------------------- connectivity
def _vertex_order(F: np.ndarray, n: int) -> np.ndarray:
    """Reverse Cuthill-McKee order of the vertex graph (new index -> old index)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(e.shape[0], np.int8), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    A = (A + A.T).tocsr()
    return np.asarray(reverse_cuthill_mckee(A, symmetric_mode=True), dtype=np.int64)


def _canonical_faces(F: np.ndarray) -> np.ndarray:
    """Rotate each face to put its smallest index first (orientation kept) and sort the faces."""
    k = np.argmin(F, axis=1)
    idx = (k[:, None] + np.arange(3)[None, :]) % 3
    R = np.take_along_axis(F, idx, axis=1)
    order = np.lexsort((R[:, 2], R[:, 1], R[:, 0]))
    return R[order]


def _encode_faces(R: np.ndarray) -> bytes:
    da = np.diff(R[:, 0], prepend=0)
    return _varint_encode(np.concatenate([da, R[:, 1] - R[:, 0], R[:, 2] - R[:, 0]]))


def _decode_faces(raw: bytes, n_faces: int, n_vertices: int) -> np.ndarray:
    vals = _varint_decode(raw, 3 * n_faces, "faces").astype(np.int64).reshape(3, n_faces).T
    a = np.cumsum(vals[:, 0])
    F = np.stack([a, a + vals[:, 1], a + vals[:, 2]], axis=1)
    if F.size and (F.max() >= n_vertices or (vals[:, 1:] == 0).any()):
        raise CompressedFileError(
            f"faces: indices must be distinct and in 0..{n_vertices - 1}, got max {int(F.max())}"
        )
    return F


def _delta_rows(Q: np.ndarray) -> np.ndarray:
    return np.diff(Q.astype(np.int64), axis=0, prepend=np.zeros((1, Q.shape[1]), np.int64))


# ---------------------------------------------------------------------------------------- metrics
def vertex_errors(V_ref: np.ndarray, V: np.ndarray) -> dict:
    """Per-vertex error figures between corresponding vertex arrays (paper section 2.4).

    Returns
    -------
    dict
        ``mse_sum``: the paper's eq. 2.6 read as the SUM of squared coordinate differences;
        ``vertex_snr_paper``: its "vertex signal to noise ratio" formula, which is the MEAN squared
        vertex distance ``(1/N) sum |X' - X|^2`` (an error, not a ratio); ``snr_db``: a true SNR,
        ``10 log10(sum |X - mean X|^2 / sum |X' - X|^2)``; ``rms``, ``max``: vertex distances; ``rms_rel``,
        ``max_rel``: the same over the bounding-box diagonal.
    """
    V_ref = np.asarray(V_ref, float)
    V = np.asarray(V, float)
    if V_ref.shape != V.shape:
        raise ValueError(f"vertex arrays must correspond, got {V_ref.shape} and {V.shape}")
    d2 = ((V - V_ref) ** 2).sum(axis=1)
    diag = float(np.linalg.norm(V_ref.max(0) - V_ref.min(0))) or 1.0
    signal = float(((V_ref - V_ref.mean(0)) ** 2).sum())
    noise = float(d2.sum())
    return {
        "mse_sum": noise,
        "vertex_snr_paper": float(d2.mean()),
        "snr_db": float(10 * np.log10(signal / noise)) if noise > 0 else float("inf"),
        "rms": float(np.sqrt(d2.mean())),
        "max": float(np.sqrt(d2.max())),
        "rms_rel": float(np.sqrt(d2.mean())) / diag,
        "max_rel": float(np.sqrt(d2.max())) / diag,
    }


# -------------------------------------------------------------------------------------- compression
def _resolve_model(model) -> MLFFModel:
    if isinstance(model, MLFFModel):
        return model
    return load_model(model)


def compress_mesh(
    V: np.ndarray,
    F: np.ndarray,
    *,
    face_ratio: float = 0.3,
    target_faces: int | None = None,
    bits: int = 12,
    residual_bits: int = 12,
    model: MLFFModel | str | Path | None = None,
) -> tuple[bytes, dict]:
    """Compress a triangle mesh to ``.mmz`` bytes.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    face_ratio : float
        Max face ratio in (0, 1] (fraction of faces kept; 1 = no decimation).
    target_faces : int, optional
        Face count to reach instead of ``face_ratio``.
    bits : int
        Bits per quantized hidden code, 4..16.
    residual_bits : int
        0 (no residual: the paper's pure MLFF output), or 6..24: final precision per axis over the normalized
        [-1, 1] range. Default 12 (see the module docstring for the measured trade-off).
    model : MLFFModel, str, Path or None
        Model card (default: the shipped model).

    Returns
    -------
    data : bytes
    report : dict
        Counts, section sizes, the decimation report (Table 2.1 quantities), the errors of the decoded
        vertices against the decimated ones (:func:`vertex_errors`; the file stores the vertices in its own
        order, see :func:`decompress_mesh`) and times.

    Raises
    ------
    ValueError
        Bad arrays or parameters (:class:`~plugins.compress.decimate.DecimationError` for the decimation).
    """
    t0 = time.perf_counter()
    V, F = as_mesh_arrays(V, F)
    if F.shape[0] == 0:
        raise ValueError("expected a mesh with at least one face, got 0 faces")
    if not (4 <= int(bits) <= 16):
        raise ValueError(f"bits must be in 4..16, got {bits}")
    if int(residual_bits) != 0 and not (6 <= int(residual_bits) <= 24):
        raise ValueError(f"residual_bits must be 0 or in 6..24, got {residual_bits}")
    if not (0.0 < float(face_ratio) <= 1.0):
        raise ValueError(f"face_ratio must be in (0, 1], got {face_ratio!r}")
    bits, residual_bits = int(bits), int(residual_bits)
    mdl = _resolve_model(model)
    times = {}

    t = time.perf_counter()
    if target_faces is None and float(face_ratio) >= 1.0:
        used = np.zeros(V.shape[0], bool)
        used[F.ravel()] = True
        remap = np.cumsum(used) - 1
        V2, F2 = V[used], remap[F]
        n_edges = int(unique_edges(F2).shape[0])
        decimation = {"face_ratio": 1.0, "faces_after": int(F.shape[0]), "edges_before": n_edges,
                      "edges_collapsed": 0, "edges_removed": 0, "final_edges": n_edges, "time_s": 0.0}
    else:
        V2, F2, decimation = decimate_mesh(V, F, face_ratio=face_ratio, target_faces=target_faces)
    ratio_in = float(decimation["face_ratio"])
    times["decimate_s"] = time.perf_counter() - t

    t = time.perf_counter()
    n = V2.shape[0]
    order = _vertex_order(F2, n)
    inverse = np.empty(n, np.int64)
    inverse[order] = np.arange(n)
    R = _canonical_faces(inverse[F2])
    V_sorted = V2[order]
    faces_raw = _encode_faces(R)
    times["connectivity_s"] = time.perf_counter() - t

    t = time.perf_counter()
    Vn, center, half = normalize_vertices(V_sorted)
    codes = mdl.encode(features(Vn, ratio_in))
    cmin, cmax = codes.min(axis=0), codes.max(axis=0)
    span = np.where(cmax > cmin, cmax - cmin, 1.0)
    levels = (1 << bits) - 1
    Q = np.clip(np.rint((codes - cmin) / span * levels), 0, levels).astype(np.int64)
    codes_raw = _varint_encode(_zigzag(_delta_rows(Q)).T.ravel())
    pred = mdl.decode(cmin + Q / levels * span)
    sections = {"faces": faces_raw, "codes": codes_raw}
    decoded_n = pred
    if residual_bits:
        step = 2.0 / (1 << residual_bits)
        Rq = np.rint((Vn - pred) / step).astype(np.int64)
        sections["residual"] = _varint_encode(_zigzag(_delta_rows(Rq)).T.ravel())
        decoded_n = pred + Rq * step
    times["network_s"] = time.perf_counter() - t

    t = time.perf_counter()
    packed = {k: _pack(v) for k, v in sections.items()}
    offset = 0
    table = {}
    for k, blob in packed.items():
        table[k] = {"offset": offset, "length": len(blob), "raw_length": len(sections[k])}
        offset += len(blob)
    header = {
        "format": "mmz",
        "n_vertices": int(n),
        "n_faces": int(R.shape[0]),
        "center": [float(c) for c in center],
        "half_extent": [float(h) for h in half],
        "face_ratio": ratio_in,
        "model": {"name": mdl.name, "sha256": mdl.sha256, "hidden": int(mdl.hidden)},
        "code_bits": bits,
        "code_min": [float(c) for c in cmin],
        "code_max": [float(c) for c in cmax],
        "residual_bits": residual_bits,
        "sections": table,
        "source": {"n_vertices": int(V.shape[0]), "n_faces": int(F.shape[0])},
        "decimation": {k: decimation[k] for k in ("edges_before", "edges_collapsed", "edges_removed", "final_edges")
                       if k in decimation},
    }
    header_bytes = json.dumps(header, separators=(",", ":"), sort_keys=True).encode("utf-8")
    payload = b"".join(packed.values())
    crc = zlib.crc32(payload, zlib.crc32(header_bytes))
    data = _PREFIX.pack(MAGIC, VERSION, 0, len(header_bytes), len(payload), crc) + header_bytes + payload
    times["pack_s"] = time.perf_counter() - t
    times["total_s"] = time.perf_counter() - t0

    decoded = denormalize_vertices(decoded_n, center, half)
    report = {
        "bytes": len(data),
        "header_bytes": len(header_bytes),
        "section_bytes": {k: len(v) for k, v in packed.items()},
        "bits_per_vertex": 8.0 * len(data) / max(n, 1),
        "plain_binary_bytes": 12 * int(V.shape[0]) + 12 * int(F.shape[0]),
        "ratio_vs_plain_binary": (12 * V.shape[0] + 12 * F.shape[0]) / len(data),
        "n_vertices": int(n),
        "n_faces": int(R.shape[0]),
        "source_vertices": int(V.shape[0]),
        "source_faces": int(F.shape[0]),
        "face_ratio": ratio_in,
        "code_bits": bits,
        "residual_bits": residual_bits,
        "model": header["model"],
        "decimation": decimation,
        "errors_vs_decimated": vertex_errors(V_sorted, decoded),
        "times": times,
    }
    return data, report


def _fail(msg: str):
    raise CompressedFileError(msg)


def _check_floats(h: dict, key: str, length: int, lo: float = -_MAX_MAGNITUDE, hi: float = _MAX_MAGNITUDE) -> list:
    v = h.get(key)
    if (not isinstance(v, list) or len(v) != length
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        _fail(f"header field {key!r}: expected a list of {length} numbers, got {v!r:.200}")
    if not all(lo <= float(x) <= hi for x in v):  # False for NaN too
        _fail(f"header field {key!r}: expected finite numbers in [{lo:g}, {hi:g}], got {v!r:.200} (corrupt file)")
    return [float(x) for x in v]


def _check_raw_length(name: str, raw_length: int, count: int) -> None:
    """A varint stream of *count* values holds between *count* and 5 * *count* bytes."""
    if not count <= raw_length <= 5 * count:
        _fail(f"section {name!r}: raw_length {raw_length} is impossible for {count} varints "
              f"(between {count} and {5 * count} bytes; corrupt file)")


def _check_caps(h: dict, file_bytes: int, max_faces: int | None, max_vertices: int | None) -> None:
    caps = inflation_caps(file_bytes, max_faces=max_faces, max_vertices=max_vertices)
    for name, flag in (("faces", "--max-faces"), ("vertices", "--max-vertices")):
        n = h[f"n_{name}"]
        if n > caps[name]:
            given = max_faces if name == "faces" else max_vertices
            why = (f"the cap given ({given})" if given is not None else
                   f"the cap for a {file_bytes}-byte file (min({FACES_PER_BYTE if name == 'faces' else VERTICES_PER_BYTE}"
                   f" per byte, {DEFAULT_MAX_FACES if name == 'faces' else DEFAULT_MAX_VERTICES}))")
            raise InflationLimitError(
                f"the file announces {n} {name}, more than {why} = {caps[name]}: a corrupt file or a decompression "
                f"bomb; if you trust it, raise the cap ({flag} N on the command line, max_{name}=N in Python)")


def _check_int(h: dict, key: str, lo: int, hi: int, where: str = "header") -> int:
    v = h.get(key)
    if not isinstance(v, int) or isinstance(v, bool) or not (lo <= v <= hi):
        _fail(f"{where} field {key!r}: expected an integer in {lo}..{hi}, got {v!r}")
    return v


def read_header(data: bytes) -> tuple[dict, bytes]:
    """Check the fixed prefix, CRC and header of ``.mmz`` bytes (not the inflation caps: see
    :func:`decompress_mesh`).

    Returns
    -------
    header : dict
    payload : bytes

    Raises
    ------
    CompressedFileError
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < _PREFIX.size:
        _fail(f"not a .mmz file: {len(data)} bytes, shorter than the {_PREFIX.size}-byte prefix (truncated?)")
    magic, version, flags, hlen, plen, crc = _PREFIX.unpack_from(data)
    if magic != MAGIC:
        _fail(f"not a .mmz file: magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        _fail(f"unsupported .mmz version {version}: this build reads version {VERSION}")
    if flags != 0:
        _fail(f"unsupported .mmz flags {flags:#06x}: expected 0")
    if hlen > _MAX_HEADER:
        _fail(f"header length {hlen} exceeds the {_MAX_HEADER}-byte limit (corrupt file)")
    expected = _PREFIX.size + hlen + plen
    if len(data) != expected:
        _fail(f"file is {len(data)} bytes, its prefix declares {expected} ({'truncated' if len(data) < expected else 'trailing data'})")
    header_bytes = data[_PREFIX.size:_PREFIX.size + hlen]
    payload = data[_PREFIX.size + hlen:]
    got = zlib.crc32(payload, zlib.crc32(header_bytes))
    if got != crc:
        _fail(f"checksum mismatch: CRC-32 {got:08x}, the file records {crc:08x} (corrupt file)")
    try:
        h = loads_bounded(header_bytes, what="the .mmz header", max_bytes=_MAX_HEADER, max_depth=_MAX_DEPTH)
    except JsonLimitError as exc:
        raise CompressedFileError(str(exc)) from None
    if not isinstance(h, dict) or h.get("format") != "mmz":
        _fail("header: expected a JSON object with format 'mmz'")
    _check_int(h, "n_vertices", 3, _MAX_COUNT)
    _check_int(h, "n_faces", 1, _MAX_COUNT)
    _check_int(h, "code_bits", 4, 16)
    rb = _check_int(h, "residual_bits", 0, 24)
    _check_floats(h, "center", 3)
    half = _check_floats(h, "half_extent", 3)
    if min(half) <= 0:
        _fail(f"header field 'half_extent': expected positive numbers, got {half}")
    m = h.get("model")
    if not isinstance(m, dict) or not isinstance(m.get("sha256"), str) or not isinstance(m.get("hidden"), int):
        _fail(f"header field 'model': expected {{name, sha256, hidden}}, got {m!r}")
    k = _check_int(m, "hidden", 1, 16, "header 'model'")
    cmin = _check_floats(h, "code_min", k, 0.0, 1.0)  # sigmoid codes
    cmax = _check_floats(h, "code_max", k, 0.0, 1.0)
    if any(a > b for a, b in zip(cmin, cmax)):
        _fail(f"header fields 'code_min' {cmin} and 'code_max' {cmax}: expected code_min <= code_max (corrupt file)")
    if not isinstance(h.get("face_ratio"), (int, float)) or not (0 < h["face_ratio"] <= 1):
        _fail(f"header field 'face_ratio': expected a number in (0, 1], got {h.get('face_ratio')!r}")
    sections = h.get("sections")
    needed = ["faces", "codes"] + (["residual"] if rb else [])
    if not isinstance(sections, dict) or sorted(sections) != sorted(needed):
        _fail(f"header field 'sections': expected {needed}, got {sorted(sections) if isinstance(sections, dict) else sections!r}")
    counts = {"faces": 3 * h["n_faces"], "codes": k * h["n_vertices"], "residual": 3 * h["n_vertices"]}
    for name in needed:
        s = sections[name]
        if not isinstance(s, dict):
            _fail(f"section {name!r}: expected {{offset, length, raw_length}}, got {s!r:.200}")
        where = f"section {name!r}"
        off = _check_int(s, "offset", 0, plen, where)
        length = _check_int(s, "length", 0, plen, where)
        _check_raw_length(name, _check_int(s, "raw_length", 0, 5 * 3 * _MAX_COUNT, where), counts[name])
        if off + length > plen:
            _fail(f"section {name!r} ends at {off + length}, past the {plen}-byte payload")
    return h, payload


def decompress_mesh(data: bytes, *, model: MLFFModel | str | Path | None = None, max_faces: int | None = None,
                    max_vertices: int | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Decode ``.mmz`` bytes.

    Parameters
    ----------
    data : bytes
    model : MLFFModel, str, Path or None
        The model the file was written with (default: the shipped model); its SHA-256 must match the header.
    max_faces, max_vertices : int, optional
        Raise (or lower) the caps on what the file may decode to (:func:`inflation_caps`); checked from the
        header before anything is allocated or inflated.

    Returns
    -------
    V : (n, 3) float64
        Decoded vertices, in the file's vertex order (reverse Cuthill-McKee of the decimated mesh).
    F : (m, 3) int64
    report : dict
        The header and the decoding time.

    Raises
    ------
    CompressedFileError
        Truncated, corrupt or wrong-version data, or a model other than the one the file names
        (:class:`InflationLimitError` when the counts exceed the caps).
    """
    t0 = time.perf_counter()
    h, payload = read_header(data)
    _check_caps(h, len(data), max_faces, max_vertices)
    mdl = _resolve_model(model)
    if mdl.sha256 != h["model"]["sha256"]:
        _fail(
            f"file was written with model {h['model'].get('name')!r} (sha256 {h['model']['sha256'][:16]}...), "
            f"the loaded model is {mdl.name!r} ({mdl.sha256[:16]}...): pass model= the matching card"
        )
    n, m, k = h["n_vertices"], h["n_faces"], h["model"]["hidden"]
    raw = {}
    for name, s in h["sections"].items():
        raw[name] = _unpack(payload[s["offset"]:s["offset"] + s["length"]], s["raw_length"], name)
    F = _decode_faces(raw["faces"], m, n)
    Q = np.cumsum(_unzigzag(_varint_decode(raw["codes"], n * k, "codes")).reshape(k, n).T, axis=0)
    levels = (1 << h["code_bits"]) - 1
    if Q.min() < 0 or Q.max() > levels:
        _fail(f"codes: quantized values must be in 0..{levels}, got {int(Q.min())}..{int(Q.max())}")
    cmin = np.asarray(h["code_min"], float)
    cmax = np.asarray(h["code_max"], float)
    span = np.where(cmax > cmin, cmax - cmin, 1.0)
    Vn = mdl.decode(cmin + Q / levels * span)
    if h["residual_bits"]:
        Rq = np.cumsum(_unzigzag(_varint_decode(raw["residual"], n * 3, "residual")).reshape(3, n).T, axis=0)
        Vn = Vn + Rq * (2.0 / (1 << h["residual_bits"]))
    with np.errstate(over="ignore", invalid="ignore"):
        V = denormalize_vertices(Vn, h["center"], h["half_extent"])
    if not np.isfinite(V).all():
        _fail("decoded vertices are not finite (corrupt codes or residual)")
    report = dict(h)
    report["bytes"] = len(data)
    report["decode_time_s"] = time.perf_counter() - t0
    return V, F, report


# ------------------------------------------------------------------------------------------- files
def read_mesh_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file with :func:`meshmark.plugins.io.read_mesh` (any format it reads; imported here because
    :mod:`meshmark.plugins.io` reads ``.mmz`` files through this module)."""
    from meshmark.plugins.io import read_mesh

    V, F, _ = read_mesh(Path(path))
    return V, F


def write_mesh_file(path: str | Path, V: np.ndarray, F: np.ndarray, *, force: bool = False, protect=()) -> Path:
    """Write a mesh with :func:`plugins.io.write_mesh` when present, else a local OBJ writer.

    *protect*: files never written, even with *force* (the input of the command)."""
    path = Path(path)
    try:
        from meshmark.plugins.io import write_mesh
    except ImportError:
        if path.suffix.lower() != ".obj":
            raise ValueError(f"the local writer writes .obj only, got {path.suffix!r}") from None
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(V, float)]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(F, np.int64)]
        _atomic_bytes(path, ("\n".join(lines) + "\n").encode(), force=force, protect=protect)
        return path
    return write_mesh(path, V, F, force=force, protect=protect)


def _atomic_bytes(path: Path, data: bytes, *, force: bool, protect=()) -> None:
    """Through meshmark's one atomic writer (mode 0644 minus the umask, never one of *protect*)."""
    from meshmark.flow.files import write_file

    write_file(path, data, force=force, inputs=tuple(protect))


def compress_file(in_path: str | Path, out_path: str | Path, *, force: bool = False, **options) -> dict:
    """Read a mesh file, compress it (options as :func:`compress_mesh`), write ``out_path`` atomically.

    Returns the :func:`compress_mesh` report plus ``input_bytes`` and ``ratio_vs_input_file``.
    """
    from meshmark.flow.files import check_output

    in_path, out_path = Path(in_path), Path(out_path)
    check_output(out_path, force=force, inputs=(in_path,))  # before the work: never the input, even with force
    V, F = read_mesh_file(in_path)
    data, report = compress_mesh(V, F, **options)
    _atomic_bytes(out_path, data, force=force, protect=(in_path,))
    report["input_bytes"] = in_path.stat().st_size
    report["ratio_vs_input_file"] = report["input_bytes"] / len(data)
    report["output"] = str(out_path)
    return report


def decompress_file(in_path: str | Path, out_path: str | Path, *, force: bool = False,
                    model: MLFFModel | str | Path | None = None, max_faces: int | None = None,
                    max_vertices: int | None = None) -> dict:
    """Decode a ``.mmz`` file (caps as :func:`decompress_mesh`) and write the mesh (format by extension).
    Returns the decode report."""
    from meshmark.flow.files import check_output

    in_path, out_path = Path(in_path), Path(out_path)
    check_output(out_path, force=force, inputs=(in_path,))  # before the work: never the input, even with force
    V, F, report = decompress_mesh(in_path.read_bytes(), model=model, max_faces=max_faces, max_vertices=max_vertices)
    write_mesh_file(out_path, V, F, force=force, protect=(in_path,))
    report["output"] = str(out_path)
    return report
