"""The .mmz file: round trips within the stated error, and clear errors on bad files."""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np
import pytest
from meshmark.plugins.compress import (
    CompressedFileError,
    compress_file,
    compress_mesh,
    decompress_file,
    decompress_mesh,
    load_model,
    mmz,
    read_header,
)
from meshmark.plugins.compress.decimate import closed_manifold
from meshmark.plugins.compress.mmz import (
    MAGIC,
    _unzigzag,
    _varint_decode,
    _varint_encode,
    _zigzag,
    read_mesh_file,
)
from meshmark.plugins.compress.train import synthetic_shapes
from meshmark.plugins.geometry import icosphere
from meshmark.plugins.prepare.topology import topology_report

from .conftest import shared_model


@pytest.fixture(scope="module")
def blob():
    _, V, F = synthetic_shapes(seed=5, n_shapes=1, subdivisions=4)[0]
    return V, F


def test_varint_and_zigzag_round_trip():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.integers(-(2**33), 2**33, 1000), [0, -1, 1, 127, 128, -(2**34)]])
    z = _zigzag(x)
    assert (z >= 0).all() and _zigzag(np.array([0, -1, 1, -2]))[:4].tolist() == [0, 1, 2, 3]
    assert np.array_equal(_unzigzag(_varint_decode(_varint_encode(z), z.size, "t")), x)
    with pytest.raises(CompressedFileError, match="expected 3 values"):
        _varint_decode(_varint_encode(np.array([1, 2], np.uint64)), 3, "t")
    with pytest.raises(CompressedFileError, match="cut off"):
        _varint_decode(b"\x81", 1, "t")


def test_round_trip_without_residual(blob):
    V, F = blob
    data, rep = compress_mesh(V, F, face_ratio=0.3, residual_bits=0)
    V2, F2, info = decompress_mesh(data)
    assert V2.shape == (rep["n_vertices"], 3) and F2.shape == (rep["n_faces"], 3)
    assert closed_manifold(topology_report(V2, F2))
    # stated error: the network's, RMS below 5 % of the bounding-box diagonal of the decimated mesh
    assert rep["errors_vs_decimated"]["rms_rel"] < 0.05
    assert rep["ratio_vs_plain_binary"] > 1 / 0.3  # at least the decimation's own ratio
    assert info["model"]["name"] == "mlff-h3" and info["face_ratio"] == pytest.approx(0.3, abs=1e-3)
    data_again, _ = compress_mesh(V, F, face_ratio=0.3, residual_bits=0)
    assert data_again == data  # deterministic bytes


@pytest.mark.parametrize("residual_bits", [8, 12, 16])
def test_residual_bounds_the_error(blob, residual_bits):
    V, F = blob
    data, rep = compress_mesh(V, F, face_ratio=0.3, bits=8, residual_bits=residual_bits)
    V2, F2, info = decompress_mesh(data)
    half = np.asarray(info["half_extent"])
    bound = 0.5 * 2.0 / 2**residual_bits * half * (1 + 1e-3) + 1e-6 * half  # half a step per axis (+ float32)
    # decoded vertices against the decimated ones, in the file's vertex order
    from meshmark.plugins.compress.decimate import decimate_mesh

    Vd, _, _ = decimate_mesh(V, F, face_ratio=0.3)
    # match by nearest decimated vertex: the file reorders vertices
    from scipy.spatial import cKDTree

    d, idx = cKDTree(Vd).query(V2)
    assert np.unique(idx).size == len(Vd)
    assert (np.abs(V2 - Vd[idx]) <= bound).all()
    assert rep["errors_vs_decimated"]["max"] <= np.linalg.norm(bound)


def test_compression_ratio_grows_with_smaller_face_ratio(blob):
    V, F = blob
    sizes = [len(compress_mesh(V, F, face_ratio=r)[0]) for r in (1.0, 0.3, 0.1)]
    assert sizes[0] > sizes[1] > sizes[2]


def test_other_model_and_model_mismatch(blob):
    V, F = blob
    h4 = load_model(load_model().path.parent / "mlff-h4.json")
    data, rep = compress_mesh(V, F, face_ratio=0.3, model=h4)
    assert rep["model"]["hidden"] == 4
    with pytest.raises(CompressedFileError, match="written with model 'mlff-h4'"):
        decompress_mesh(data)
    V2, _, _ = decompress_mesh(data, model=h4)
    assert V2.shape[0] == rep["n_vertices"]


@pytest.mark.parametrize("kwargs, match", [
    ({"bits": 3}, "bits"), ({"bits": 17}, "bits"), ({"residual_bits": 4}, "residual_bits"),
    ({"face_ratio": 0.0}, "face_ratio"), ({"face_ratio": 2.0}, "face_ratio"),
])
def test_bad_parameters(blob, kwargs, match):
    V, F = blob
    with pytest.raises(ValueError, match=match):
        compress_mesh(V, F, **kwargs)


def test_bad_arrays():
    with pytest.raises(ValueError, match="at least one face"):
        compress_mesh(np.zeros((3, 3)), np.zeros((0, 3), np.int64))
    with pytest.raises(ValueError, match="outside"):
        compress_mesh(np.zeros((3, 3)), np.array([[0, 1, 5]]))


@pytest.fixture(scope="module")
def small_file():
    V, F = icosphere(3)
    data, _ = compress_mesh(V, F, face_ratio=0.5, residual_bits=10)
    return data


def _reseal(data: bytes, header: dict | None = None, payload: bytes | None = None, version: int = 1) -> bytes:
    """Rebuild a file with a changed header/payload and a CORRECT checksum (a lying but consistent file)."""
    _, _, flags, hlen, plen, _ = struct.unpack_from("<8sHHIQI", data)
    h = data[28:28 + hlen] if header is None else json.dumps(header).encode()
    p = data[28 + hlen:] if payload is None else payload
    crc = zlib.crc32(p, zlib.crc32(h))
    return struct.pack("<8sHHIQI", MAGIC, version, flags, len(h), len(p), crc) + h + p


def test_header_reads(small_file):
    h, payload = read_header(small_file)
    assert h["residual_bits"] == 10 and set(h["sections"]) == {"faces", "codes", "residual"}
    assert small_file[:8] == MAGIC


@pytest.mark.parametrize("cut", [0, 5, 27, 40, -1])
def test_truncated_file(small_file, cut):
    with pytest.raises(CompressedFileError, match="truncated|shorter"):
        decompress_mesh(small_file[:cut] if cut >= 0 else small_file[:-1])


def test_trailing_bytes(small_file):
    with pytest.raises(CompressedFileError, match="trailing data"):
        decompress_mesh(small_file + b"\0")


def test_corrupt_byte_fails_checksum(small_file):
    bad = bytearray(small_file)
    bad[len(bad) // 2] ^= 0x40
    with pytest.raises(CompressedFileError, match="checksum mismatch"):
        decompress_mesh(bytes(bad))


def test_wrong_magic_and_version(small_file):
    with pytest.raises(CompressedFileError, match="magic"):
        decompress_mesh(b"PK\x03\x04" + small_file[4:])
    with pytest.raises(CompressedFileError, match="unsupported .mmz version 2"):
        decompress_mesh(_reseal(small_file, version=2))
    with pytest.raises(TypeError, match="bytes"):
        decompress_mesh("not bytes")


def test_lying_header_counts_do_not_allocate(small_file):
    h, _ = read_header(small_file)
    liar = dict(h, n_faces=2**31 - 1)
    with pytest.raises(CompressedFileError, match="raw_length .* impossible"):
        decompress_mesh(_reseal(small_file, header=liar))
    raw = dict(h, sections={k: dict(v) for k, v in h["sections"].items()})
    raw["sections"]["codes"]["raw_length"] = 10**12
    with pytest.raises(CompressedFileError, match="raw_length|inflates"):
        decompress_mesh(_reseal(small_file, header=raw))
    past = dict(h, sections={k: dict(v) for k, v in h["sections"].items()})
    past["sections"]["faces"]["length"] += 10**6
    with pytest.raises(CompressedFileError, match="section 'faces' field 'length'"):
        decompress_mesh(_reseal(small_file, header=past))
    past["sections"]["faces"]["length"] = h["sections"]["faces"]["length"]
    past["sections"]["faces"]["offset"] = h["sections"]["residual"]["offset"] + 1
    with pytest.raises(CompressedFileError, match="past the"):
        decompress_mesh(_reseal(small_file, header=past))


@pytest.mark.parametrize("field, value, match", [
    ("n_vertices", -1, "n_vertices"), ("code_bits", 40, "code_bits"), ("half_extent", [1, 0, 1], "half_extent"),
    ("center", [1, 2], "center"), ("face_ratio", 0, "face_ratio"), ("model", "x", "model"),
    ("sections", {}, "sections"), ("format", "zip", "format"),
])
def test_bad_header_fields(small_file, field, value, match):
    h, _ = read_header(small_file)
    with pytest.raises(CompressedFileError, match=match):
        decompress_mesh(_reseal(small_file, header=dict(h, **{field: value})))


def test_garbage_section_fails_to_inflate(small_file):
    h, payload = read_header(small_file)
    s = h["sections"]["faces"]
    junk = payload[: s["offset"]] + bytes(s["length"]) + payload[s["offset"] + s["length"]:]
    with pytest.raises(CompressedFileError, match="faces"):
        decompress_mesh(_reseal(small_file, payload=junk))


def test_files_round_trip(tmp_path):
    V, F = icosphere(3)
    src = tmp_path / "ball.obj"
    src.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    rep = compress_file(src, tmp_path / "ball.mmz", face_ratio=0.3, residual_bits=12)
    assert rep["ratio_vs_input_file"] > 5
    with pytest.raises(FileExistsError):
        compress_file(src, tmp_path / "ball.mmz")
    out = decompress_file(tmp_path / "ball.mmz", tmp_path / "back.obj")
    V2, F2 = read_mesh_file(tmp_path / "back.obj")
    assert len(F2) == out["n_faces"] and closed_manifold(topology_report(V2, F2))


def test_bunny_round_trip_and_ratio():
    V, F = read_mesh_file(shared_model("bunny-libigl.obj"))
    data, rep = compress_mesh(V, F, face_ratio=0.2, bits=8, residual_bits=12)
    V2, F2, _ = decompress_mesh(data)
    assert closed_manifold(topology_report(V2, F2))
    assert rep["ratio_vs_plain_binary"] > 5.3  # the paper's best ratio
    assert rep["errors_vs_decimated"]["max_rel"] < 2e-4


# ------------------------------------------------------------------ issue 15: bombs, nesting, header numbers
def _bomb(n_faces: int) -> bytes:
    """A consistent, correctly checksummed file of a few kB whose faces section inflates to *n_faces* faces
    (the same triangle again and again: LZMA packs it to almost nothing)."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    data, _ = compress_mesh(V, F, face_ratio=1.0)
    h, payload = read_header(data)
    sections = {name: payload[s["offset"]:s["offset"] + s["length"]] for name, s in h["sections"].items()}
    raw = mmz._varint_encode(np.concatenate([np.zeros(n_faces, np.uint64), np.ones(n_faces, np.uint64),
                                             np.full(n_faces, 2, np.uint64)]))
    sections["faces"] = mmz._pack(raw)
    table, offset = {}, 0
    for name, blob in sections.items():
        raw_length = len(raw) if name == "faces" else h["sections"][name]["raw_length"]
        table[name] = {"offset": offset, "length": len(blob), "raw_length": raw_length}
        offset += len(blob)
    return _reseal(data, header=dict(h, n_faces=n_faces, sections=table), payload=b"".join(sections.values()))


@pytest.fixture(scope="module")
def bomb():
    return _bomb(1_000_000)


def test_decompression_bomb_is_refused_from_its_header(bomb):
    # regression (issue 15 item 1): a 9 kB file decoded to 20 M faces (3.4 GB); this one announces 1 M faces
    import tracemalloc

    assert len(bomb) < 4000
    tracemalloc.start()
    try:
        with pytest.raises(mmz.InflationLimitError, match=r"1000000 faces.*--max-faces N.*max_faces=N"):
            decompress_mesh(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2 << 20, peak  # refused from the header: nothing inflated or allocated
    V, F, _ = decompress_mesh(bomb, max_faces=1_000_000)  # the override for a trusted file
    assert F.shape == (1_000_000, 3) and V.shape == (4, 3)
    with pytest.raises(mmz.InflationLimitError, match="the cap given"):
        decompress_mesh(bomb, max_faces=999_999)
    with pytest.raises(mmz.InflationLimitError, match="vertices"):
        decompress_mesh(bomb, max_faces=10**6, max_vertices=3)
    with pytest.raises(ValueError, match="max_faces must be a positive integer"):
        decompress_mesh(bomb, max_faces=0)


def test_caps_scale_with_the_file_and_stop_at_the_absolute_limit():
    assert mmz.inflation_caps(9000) == {"faces": 64 * 9000, "vertices": 32 * 9000}
    assert mmz.inflation_caps(10**9) == {"faces": mmz.DEFAULT_MAX_FACES, "vertices": mmz.DEFAULT_MAX_VERTICES}
    assert mmz.inflation_caps(10, max_faces=5, max_vertices=7) == {"faces": 5, "vertices": 7}


def test_legitimate_files_are_under_the_caps():
    V, F = read_mesh_file(shared_model("horse.obj"))
    for ratio in (0.3, 1.0):
        data, rep = compress_mesh(V, F, face_ratio=ratio)
        caps = mmz.inflation_caps(len(data))
        assert rep["n_faces"] <= caps["faces"] / 20 and rep["n_vertices"] <= caps["vertices"] / 20


def test_cli_refuses_the_bomb_and_writes_nothing(bomb, tmp_path):
    from tests.robustness.helpers import assert_clean_error, cli

    path = tmp_path / "bomb.mmz"
    path.write_bytes(bomb)
    proc = cli("decompress", path, "-o", tmp_path / "out.ply")
    assert_clean_error(proc, "--max-faces", code=2)
    assert not (tmp_path / "out.ply").exists()
    proc = cli("decompress", path, "-o", tmp_path / "out.ply", "--max-faces", "1000000")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out.ply").exists()


def test_lying_raw_length_is_refused_before_inflating(small_file):
    # a corrupt file of the bomb's kind was refused only after inflating 3.5 GB
    h, _ = read_header(small_file)
    raw = dict(h, sections={k: dict(v) for k, v in h["sections"].items()})
    raw["sections"]["faces"]["raw_length"] = 3_000_000_000
    with pytest.raises(CompressedFileError, match="raw_length 3000000000 is impossible"):
        read_header(_reseal(small_file, header=raw))


def test_deeply_nested_header_is_a_clear_error(small_file):
    # regression (issue 15 item 2): nested JSON gave "unexpected RecursionError" and exit 3
    h, _ = read_header(small_file)
    deep = json.dumps(h)[:-1] + ',"x":' + "[" * 100_000 + "]" * 100_000 + "}"
    data = _reseal(small_file)
    _, _, flags, hlen, plen, _ = struct.unpack_from("<8sHHIQI", data)
    head, payload = deep.encode(), data[28 + hlen:]
    crc = zlib.crc32(payload, zlib.crc32(head))
    bad = struct.pack("<8sHHIQI", MAGIC, 1, flags, len(head), len(payload), crc) + head + payload
    with pytest.raises(CompressedFileError, match="nests 100001 levels"):
        decompress_mesh(bad)


@pytest.mark.parametrize("field, value", [
    ("code_max", "huge"), ("code_min", "negative"), ("center", [1e308, 0, 0]), ("half_extent", [1, 1e300, 1]),
    ("code_max", "nan"),
])
def test_header_numbers_out_of_range_are_refused_without_warnings(small_file, field, value):
    # regression (issue 15 item 11): code_max = 1e308 decoded to NaN/Inf vertices after a RuntimeWarning
    import warnings

    h, _ = read_header(small_file)
    k = h["model"]["hidden"]
    if isinstance(value, str):
        value = {"huge": [1e308] * k, "negative": [-0.5] * k, "nan": [float("nan")] * k}[value]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(CompressedFileError, match=f"{field}.*expected finite numbers in"):
            decompress_mesh(_reseal(small_file, header=dict(h, **{field: value})))


def test_inverted_code_range_is_refused(small_file):
    h, _ = read_header(small_file)
    with pytest.raises(CompressedFileError, match="code_min <= code_max"):
        decompress_mesh(_reseal(small_file, header=dict(h, code_min=h["code_max"], code_max=h["code_min"])))


def test_no_fallback_reader_left():
    # issue 12: the dead OBJ/OFF fallback reader is gone; files are read by meshmark.plugins.io
    assert not hasattr(mmz, "_local_read")


def test_decode_stage_takes_the_caps(bomb, tmp_path):
    from meshmark.flow import StageContext
    from meshmark.plugins.compress import stages

    path = tmp_path / "bomb.mmz"
    path.write_bytes(bomb)
    ctx = StageContext(node="d", run_dir=tmp_path)
    with pytest.raises(mmz.InflationLimitError, match="--max-faces"):
        list(stages.decode(path=str(path), context=ctx))
    (item,) = list(stages.decode(path=str(path), max_faces=1_000_000, context=ctx))
    assert item.value.F.shape == (1_000_000, 3)
