"""Fuzzing every reader and the pipeline loader: only documented errors come out.

Each target gets 10,000 hypothesis cases per run: mutations of small valid files (bit flips,
truncation, insertion, deletion, overwritten spans, numbers in headers replaced by extreme values)
and random inputs. A read that succeeds must return a valid mesh (finite coordinates, indices in range);
a tampered record must never decode silently.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import re
import shutil
import tempfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from meshmark.plugins.io import MeshFormatError, read_mesh, write_mesh

from tests.robustness.helpers import ROOT, TETRA_F, TETRA_V, obj_bytes

pytestmark = [pytest.mark.slow, pytest.mark.fuzz]

# 300 cases per target by default (a developer's `pytest`); `make test` (and so CI) runs these targets again as
# their own job with MESHMARK_FUZZ_EXAMPLES=10000
N = int(os.environ.get("MESHMARK_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=N, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much, HealthCheck.large_base_example])

# ------------------------------------------------------------------------------------- mutations
# Hypothesis draws a seed file and a short byte string that encodes up to 4 mutations (cheaper to
# generate than nested strategies and still shrinkable): bit flips, truncation, insertion of random bytes or
# of format keywords, deletion, overwritten spans, and a number of the file (a header count, an index, a
# coordinate) replaced by an extreme value.
NUMBERS = [b"0", b"-1", b"1", b"3", b"4", b"255", b"256", b"65536", b"2147483647", b"2147483648", b"4294967295",
           b"4294967296", b"9223372036854775807", b"99999999999999999999999", b"-9223372036854775809", b"1e308",
           b"1e999", b"nan", b"inf", b"-0", b"0x10", b"3.5", b""]
TOKENS = [b" ", b"\n", b"\r\n", b"\t", b"#", b"/", b"//", b"-", b".", b"e", b"\x00", b"\xff", b"f", b"v", b"vt",
          b"f 1 2 3\n", b"v 1 2 3\n", b"element", b"property list uchar int x", b"end_header\n", b"OFF", b"solid",
          b"facet normal", b"outer loop", b"vertex", b"endloop", b"{", b"}", b"[", b"]", b":",
          b"!!python/object/apply:os.system", b"&a", b"*a", b"${", b"'", b'"', b"\\", b"\xc3\xa9"]
_DIGITS = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
KINDS = ("flip", "truncate", "insert", "token", "delete", "overwrite", "number")


def mutate(data: bytes, program: bytes) -> bytes:
    """Apply the mutations encoded in *program* (4 bytes an operation, plus its operand bytes)."""
    b = bytearray(data)
    i, done = 0, 0
    while i + 4 <= len(program) and done < 4:
        op, arg = program[i] % len(KINDS), program[i] >> 3
        pos = int.from_bytes(program[i + 1:i + 4], "little")
        extra = program[i + 4:i + 5] or b"\0"
        i += 4
        done += 1
        at = pos % (len(b) + 1)
        kind = KINDS[op]
        if kind == "flip" and b:
            b[pos % len(b)] ^= 1 << (arg % 8)
        elif kind == "truncate":
            del b[at:]
        elif kind in ("insert", "overwrite"):
            payload = program[i:i + arg % 12 + 1] or b"\xff"
            i += len(payload)
            b[at:at + (len(payload) if kind == "overwrite" else 0)] = payload
        elif kind == "token":
            b[at:at] = TOKENS[extra[0] % len(TOKENS)]
            i += 1
        elif kind == "delete":
            del b[at:at + arg + 1]
        elif kind == "number":
            i += 1
            found = list(_DIGITS.finditer(bytes(b)))
            if found:
                m = found[pos % len(found)]
                b[m.start():m.end()] = NUMBERS[extra[0] % len(NUMBERS)]
    return bytes(b)


def inputs(seeds: list[bytes], text_alphabet: str | None = None):
    """Mutated seeds (most cases) and random bytes / text."""
    mutated = st.builds(mutate, st.sampled_from(seeds), st.binary(min_size=4, max_size=40))
    random = [st.binary(max_size=400)]
    if text_alphabet:
        random.append(st.text(alphabet=text_alphabet, max_size=300).map(lambda s: s.encode()))
    return st.one_of(mutated, mutated, mutated, *random)


# ----------------------------------------------------------------------------------------- seeds
OCTA_V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float) * 1.5
OCTA_F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])


def _written(ext: str, V, F, **kw) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"m{ext}"
        write_mesh(p, V, F, **kw)
        return p.read_bytes()


OBJ_SEEDS = [
    obj_bytes(TETRA_V, TETRA_F),
    b"# cube\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nvt 0 0\nvn 0 0 1\n"
    b"f 1/1/1 4/1/1 3/1/1 2/1/1\nf 5//1 6//1 7//1 8//1\nf -8 -7 -3 -4\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8 # end\n",
]
OFF_SEEDS = [
    _written(".off", TETRA_V, TETRA_F),
    b"OFF\n# a cube\n8 6 12\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n4 0 3 2 1\n4 4 5 6 7\n"
    b"4 0 1 5 4\n4 1 2 6 5 255 0 0\n4 2 3 7 6\n4 3 0 4 7\n",
]
PLY_ASCII_SEEDS = [
    _written(".ply", TETRA_V, TETRA_F, binary=False),
    b"ply\nformat ascii 1.0\ncomment c\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
    b"property uchar red\nelement face 2\nproperty list uchar int vertex_indices\nproperty int flags\n"
    b"element edge 1\nproperty int a\nend_header\n0 0 0 1\n1 0 0 2\n1 1 0 3\n0 1 0 4\n0 0 1 5\n"
    b"4 0 1 2 3 7\n3 0 1 4 8\n0\n",
]
PLY_BINARY_SEEDS = [
    _written(".ply", TETRA_V, TETRA_F, binary=True),
    _written(".ply", OCTA_V, OCTA_F, binary=True),
    # big endian, float coordinates, a quad and a triangle (mixed list lengths: the per-record path)
    b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
    b"element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    + np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 1]], ">f4").tobytes()
    + b"\x04" + np.array([0, 1, 2, 3], ">i4").tobytes() + b"\x03" + np.array([0, 1, 3], ">i4").tobytes(),
]
STL_ASCII_SEEDS = [_written(".stl", TETRA_V, TETRA_F, binary=False)]
STL_BINARY_SEEDS = [_written(".stl", TETRA_V, TETRA_F, binary=True), _written(".stl", OCTA_V, OCTA_F)]

_TMP = Path(tempfile.mkdtemp(prefix="meshmark-fuzz-"))
atexit.register(shutil.rmtree, _TMP, ignore_errors=True)


def _check_read(data: bytes, ext: str) -> None:
    path = _TMP / f"case{ext}"
    path.write_bytes(data)
    try:
        V, F, info = read_mesh(path)
    except (MeshFormatError, FileNotFoundError) as exc:
        assert str(exc), "an error without a message"
        return
    assert V.ndim == 2 and V.shape[1] == 3 and V.dtype == np.float64 and V.shape[0] >= 1
    assert F.ndim == 2 and F.shape[1] == 3 and F.dtype == np.int64
    assert np.isfinite(V).all(), "a read returned NaN/Inf coordinates"
    if F.size:
        assert F.min() >= 0 and F.max() < V.shape[0], "a read returned out-of-range indices"
    assert info["vertices"] == V.shape[0] and info["faces"] == F.shape[0]


TEXT = "0123456789 .-+eE\n\r\tvfOFFplyxyz/#"


@FUZZ
@given(inputs(OBJ_SEEDS, TEXT))
def test_fuzz_obj(data):
    _check_read(data, ".obj")


@FUZZ
@given(inputs(PLY_ASCII_SEEDS, TEXT))
def test_fuzz_ply_ascii(data):
    _check_read(data, ".ply")


@FUZZ
@given(inputs(PLY_BINARY_SEEDS))
def test_fuzz_ply_binary(data):
    _check_read(data, ".ply")


@FUZZ
@given(inputs(OFF_SEEDS, TEXT))
def test_fuzz_off(data):
    _check_read(data, ".off")


@FUZZ
@given(inputs(STL_ASCII_SEEDS, TEXT + "solidnmaloptr"))
def test_fuzz_stl_ascii(data):
    _check_read(data, ".stl")


@FUZZ
@given(inputs(STL_BINARY_SEEDS))
def test_fuzz_stl_binary(data):
    _check_read(data, ".stl")


# ---------------------------------------------------------------------------------------- record
REC_KEY = "fuzz-record-key"


def _record_seed() -> bytes:
    from meshmark.plugins.watermark.record import write_record

    rng = np.random.default_rng(0)
    arrays = {"V": rng.normal(size=(6, 3)), "F": OCTA_F.astype(np.int64), "bits": rng.integers(0, 2, 9, dtype=np.uint8),
              "mask": np.array([True, False, True])}
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "r.mmrec"
        write_record(p, {"levels": 3, "name": "fuzz", "nested": {"a": [1, 2.5, None]}}, arrays, REC_KEY)
        return p.read_bytes()


REC_SEED = _record_seed()


def _refix_record(b: bytes) -> bytes:
    """Recompute the SHA-256 so the mutation reaches the parser (only the key's HMAC can tell)."""
    if len(b) < 76:
        return b
    end = len(b) - 64
    return b[:end] + hashlib.sha256(b[:end]).digest() + b[end + 32:]


@FUZZ
@given(inputs([REC_SEED]), st.booleans(), st.booleans())
def test_fuzz_record(data, refix, with_key):
    from meshmark.plugins.watermark.record import RecordError, read_record

    if refix:
        data = _refix_record(data)
    path = _TMP / "case.mmrec"
    path.write_bytes(data)
    try:
        header, arrays = read_record(path, REC_KEY if with_key else None)
    except RecordError as exc:
        assert str(exc)
        return
    if with_key:  # a verified decode is only possible for the genuine bytes
        assert data == REC_SEED, "a modified record passed the key's HMAC"
    else:  # without a key only the SHA-256 frame protects: the structure must still be sound
        assert isinstance(header, dict)
        for a in arrays.values():
            assert isinstance(a, np.ndarray)


# ------------------------------------------------------------------------------------ compressed
def _mmz_seed() -> bytes:
    from meshmark.plugins.compress.mmz import compress_mesh
    from meshmark.plugins.io.synthetic import icosphere

    V, F = icosphere(1)
    data, _ = compress_mesh(V, F, face_ratio=1.0)
    return data


MMZ_SEED = _mmz_seed()


def _refix_mmz(b: bytes) -> bytes:
    if len(b) < 28:
        return b
    return b[:24] + zlib.crc32(b[28:]).to_bytes(4, "little") + b[28:]


@FUZZ
@given(inputs([MMZ_SEED]), st.booleans())
def test_fuzz_mmz(data, refix):
    from meshmark.plugins.compress.mlff import load_model
    from meshmark.plugins.compress.mmz import CompressedFileError, decompress_mesh

    if refix:
        data = _refix_mmz(data)
    try:
        V, F, report = decompress_mesh(data, model=load_model())
    except CompressedFileError as exc:
        assert str(exc)
        return
    assert V.ndim == 2 and V.shape[1] == 3 and np.isfinite(V).all()
    assert F.ndim == 2 and F.shape[1] == 3 and (F.size == 0 or (F.min() >= 0 and F.max() < len(V)))


# ------------------------------------------------------------------------------------------ YAML
YAML_SEEDS = [
    (ROOT / "pipelines" / "inspect.yaml").read_bytes(),
    (ROOT / "pipelines" / "extract.yaml").read_bytes(),
    b"pipeline: fuzz\nsecrets: [key]\nparams:\n  key: k\n  levels: [1, 2]\n  m: [synthetic:2]\nnodes:\n"
    b"  source: {stage: io.read, params: {paths: \"${m}\"}}\n"
    b"  prepare: {stage: mesh.prepare, inputs: {mesh: source}, tag: step=prep}\n"
    b"  sphere: {stage: parameterize.sphere, impl: radial, inputs: {mesh: prepare.mesh}}\n"
    b"  sample: {stage: sample.sphere, inputs: {sphere: sphere}}\n"
    b"  analyze: {stage: wavelet.analyze, impl: linear, inputs: {sampling: sample}, sweep: {levels: \"${levels}\"}}\n"
    b"  payload: {stage: watermark.payload, params: {message: \"${key}\"}}\n",
]


@pytest.fixture(scope="module")
def registry():
    from meshmark.flow.plugins import load_plugins

    return load_plugins().registry


@FUZZ
@given(data=inputs(YAML_SEEDS, "abcdefgknoprstuxyz:{}[]-,&*!|>'\"#${}.\n "))
def test_fuzz_yaml(registry, data):
    from meshmark.flow.config import load_pipeline
    from meshmark.flow.errors import ConfigError
    from meshmark.flow.graph import Graph

    text = data.decode("utf-8", errors="replace")
    try:
        graph = load_pipeline("fuzz.yaml", registry, text=text)
    except ConfigError as exc:
        assert exc.problems and str(exc)
        return
    assert isinstance(graph, Graph) and graph.nodes
