"""The .mmrec record: round trip, corruption, tampering, wrong keys, versions, bombs."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from meshmark.plugins.watermark import keys
from meshmark.plugins.watermark import record as rec

KEY = "an-unguessable-watermark-key-4711"


def _arrays():
    rng = np.random.default_rng(0)
    return {
        "V": rng.standard_normal((50, 3)),
        "F": rng.integers(0, 50, (96, 3)),
        "gain": rng.random(17).astype(np.float32),
        "mask": rng.random(9) < 0.5,
        "levels": np.arange(5, dtype=np.uint8),
        "big_endian": np.arange(4, dtype=">i4"),
        "empty": np.zeros((0, 3)),
    }


HEADER = {"payload": {"kind": "text", "n_bits": 64}, "code": {"kind": "conv", "n_payload": 64},
          "levels": 3, "target_rms": 3e-4, "name": "bunny", "shape": (2, 3), "n": np.int64(7)}


@pytest.fixture
def written(tmp_path):
    path = tmp_path / "bunny.mmrec"
    rec.write_record(path, HEADER, _arrays(), KEY)
    return path


def test_round_trip(written):
    header, arrays = rec.read_record(written, KEY)
    assert header == json.loads(json.dumps({**HEADER, "n": 7}))
    src = _arrays()
    assert set(arrays) == set(src)
    for name, a in src.items():
        got = arrays[name]
        assert got.shape == a.shape and np.array_equal(got, a)
        assert got.dtype == a.dtype.newbyteorder("<")
        assert not got.flags.writeable
    assert arrays["V"].flags.c_contiguous and arrays["V"].flags.aligned
    # without a key the content is readable too (checksum verified, HMAC not)
    h2, a2 = rec.read_record(written)
    assert h2 == header and np.array_equal(a2["F"], src["F"])


def test_layout_matches_the_documented_format(written):
    data = written.read_bytes()
    assert data[:6] == b"MMREC\0" and int.from_bytes(data[6:8], "little") == 1
    hlen = int.from_bytes(data[8:12], "little")
    meta = json.loads(data[12:12 + hlen])
    start = (12 + hlen + 7) // 8 * 8
    assert len(data) == start + meta["data_size"] + 64
    body = data[:-64]
    assert hashlib.sha256(body).digest() == data[-64:-32]
    salt = bytes.fromhex(meta["key_salt"])
    import hmac
    tag = hmac.new(keys.derive(KEY, "record-mac", salt=salt), body, hashlib.sha256).digest()
    assert tag == data[-32:]
    assert meta["key_check"] == keys.key_check(KEY, salt)
    v = next(e for e in meta["arrays"] if e["name"] == "V")
    raw = data[start + v["offset"]: start + v["offset"] + v["nbytes"]]
    assert np.array_equal(np.frombuffer(raw, "<f8").reshape(v["shape"]), _arrays()["V"])
    info = rec.inspect_record(written)
    assert info["version"] == 1 and info["header"]["levels"] == 3
    assert {e["name"] for e in info["arrays"]} == set(_arrays())


def test_deterministic_bytes(tmp_path):
    a, b = tmp_path / "a.mmrec", tmp_path / "b.mmrec"
    rec.write_record(a, HEADER, _arrays(), KEY)
    rec.write_record(b, HEADER, _arrays(), KEY)
    assert a.read_bytes() == b.read_bytes()
    c = tmp_path / "c.mmrec"
    rec.write_record(c, {**HEADER, "levels": 4}, _arrays(), KEY)
    assert rec.inspect_record(c)["key_salt"] != rec.inspect_record(a)["key_salt"]


def test_key_never_in_the_file(tmp_path):
    path = tmp_path / "k.mmrec"
    rec.write_record(path, HEADER, _arrays(), KEY)
    data = path.read_bytes()
    for form in (KEY.encode(), KEY.encode("utf-16-le"), KEY.encode().hex().encode(), KEY.upper().encode()):
        assert form not in data
    with pytest.raises(ValueError, match="contains the key"):
        rec.write_record(tmp_path / "bad.mmrec", {"note": KEY}, {}, KEY)
    with pytest.raises(ValueError, match="contains the key") as info:
        rec.write_record(tmp_path / "bad.mmrec", {"args": ["--key", f"x{KEY}y"]}, {}, KEY)
    assert KEY not in str(info.value)
    with pytest.raises(ValueError, match="contains the key"):
        rec.write_record(tmp_path / "bad.mmrec", {"note": KEY}, {}, KEY.encode())
    assert not (tmp_path / "bad.mmrec").exists()
    assert oct(path.stat().st_mode & 0o777) == "0o644"


def test_every_single_byte_change_is_detected(written):
    data = bytearray(written.read_bytes())
    hlen = int.from_bytes(data[8:12], "little")
    n = len(data)
    positions = set(range(0, 40)) | set(range(12 + hlen - 8, 12 + hlen + 16)) | set(range(n - 72, n))
    positions |= set(np.random.default_rng(1).integers(0, n, 200).tolist())
    target = written.with_name("mut.mmrec")
    for pos in sorted(positions):
        for delta in (0x01, 0x80):
            mutated = bytearray(data)
            mutated[pos] ^= delta
            target.write_bytes(bytes(mutated))
            with pytest.raises((rec.CorruptRecordError, rec.TamperedRecordError)):
                rec.read_record(target, KEY)
            if pos < n - 32:  # the HMAC bytes need the key to be checked
                with pytest.raises(rec.CorruptRecordError):
                    rec.inspect_record(target)


def _rewrite(path, mutate):
    """Rewrite a record like an attacker without the key: edit, then recompute the SHA-256."""
    data = bytearray(path.read_bytes())
    body = bytearray(mutate(bytearray(data[:-64])))
    path.write_bytes(bytes(body) + hashlib.sha256(body).digest() + bytes(data[-32:]))


def test_attacker_with_fresh_checksum_is_caught(written):
    def flip_array_byte(body):
        body[-10] ^= 0x40
        return body

    _rewrite(written, flip_array_byte)
    rec.inspect_record(written)  # the checksum alone cannot tell
    with pytest.raises(rec.TamperedRecordError, match="altered"):
        rec.read_record(written, KEY)


def test_attacker_editing_the_header_is_caught(written):
    def edit_header(body):
        hlen = int.from_bytes(body[8:12], "little")
        text = bytes(body[12:12 + hlen]).replace(b'"levels":3', b'"levels":4')
        assert len(text) == hlen
        body[12:12 + hlen] = text
        return body

    _rewrite(written, edit_header)
    assert rec.read_record(written)[0]["levels"] == 4
    with pytest.raises(rec.TamperedRecordError):
        rec.read_record(written, KEY)


def test_wrong_key(written):
    with pytest.raises(rec.WrongKeyError, match="different key") as info:
        rec.read_record(written, KEY[:-1] + "8")
    assert KEY not in str(info.value)
    with pytest.raises(rec.RecordError):
        rec.read_record(written, "x")
    with pytest.raises(ValueError, match="non-empty"):
        rec.read_record(written, "")


def _craft(path, meta: dict, data: bytes = b"", version: int = 1):
    head = json.dumps(meta).encode()
    body = bytearray(b"MMREC\0" + version.to_bytes(2, "little") + len(head).to_bytes(4, "little") + head)
    body += b"\0" * (-len(body) % 8) + data
    path.write_bytes(bytes(body) + hashlib.sha256(body).digest() + b"\0" * 32)


def _meta(**changes):
    meta = {"format": "meshmark-record", "key_salt": "00" * 16, "key_check": "00" * 32,
            "arrays": [], "data_size": 0, "header": {}}
    meta.update(changes)
    return meta


def test_newer_version_is_refused_naming_both(tmp_path):
    path = tmp_path / "future.mmrec"
    _craft(path, _meta(), version=7)
    with pytest.raises(rec.UnsupportedVersionError, match=r"version 7.*version 1"):
        rec.read_record(path)
    _craft(path, _meta(), version=0)
    with pytest.raises(rec.UnsupportedVersionError, match="version 0"):
        rec.inspect_record(path)


def test_older_supported_version_is_read(written, monkeypatch):
    # pretend this meshmark writes version 2 and still reads version 1
    monkeypatch.setattr(rec, "FORMAT_VERSION", 2)
    monkeypatch.setitem(rec._PARSERS, 2, rec._parse_v1)
    header, arrays = rec.read_record(written, KEY)
    assert header["levels"] == 3 and arrays["V"].shape == (50, 3)


def test_truncated_and_foreign_files(written, tmp_path):
    data = written.read_bytes()
    for cut in (0, 5, 11, 75, len(data) // 2, len(data) - 1):
        path = tmp_path / f"cut{cut}.mmrec"
        path.write_bytes(data[:cut])
        with pytest.raises(rec.CorruptRecordError):
            rec.read_record(path, KEY)
    path = tmp_path / "long.mmrec"
    path.write_bytes(data + b"\0")
    with pytest.raises(rec.CorruptRecordError):
        rec.read_record(path)
    path = tmp_path / "mesh.obj.mmrec"
    path.write_bytes(b"v 0 0 0\n" * 40)
    with pytest.raises(rec.CorruptRecordError, match="not a meshmark record"):
        rec.read_record(path)
    with pytest.raises(rec.RecordError, match="does not exist"):
        rec.read_record(tmp_path / "missing.mmrec")


def test_allocation_bomb_header_is_refused_before_allocating(tmp_path):
    path = tmp_path / "bomb.mmrec"
    huge = {"name": "V", "dtype": "<f8", "shape": [10**9, 10**9, 3], "offset": 0, "nbytes": 24 * 10**18}
    _craft(path, _meta(arrays=[huge], data_size=8), b"\0" * 8)
    with pytest.raises(rec.CorruptRecordError, match="claims bytes"):
        rec.read_record(path)
    _craft(path, _meta(arrays=[huge], data_size=24 * 10**18), b"\0" * 8)
    with pytest.raises(rec.CorruptRecordError, match="data bytes"):
        rec.read_record(path)
    lying = dict(huge, nbytes=8)
    _craft(path, _meta(arrays=[lying], data_size=8), b"\0" * 8)
    with pytest.raises(rec.CorruptRecordError, match="needs"):
        rec.read_record(path)
    # an absurd header length
    body = bytearray(b"MMREC\0" + (1).to_bytes(2, "little") + (2**32 - 1).to_bytes(4, "little"))
    path.write_bytes(bytes(body) + hashlib.sha256(body).digest() + b"\0" * 32)
    with pytest.raises(rec.CorruptRecordError, match="header length"):
        rec.read_record(path)


@pytest.mark.parametrize(
    "meta, match",
    [
        (_meta(arrays=[{"name": "x", "dtype": "|O", "shape": [1], "offset": 0, "nbytes": 8}], data_size=8), "dtype"),
        (_meta(arrays=[{"name": "x", "dtype": ">f8", "shape": [1], "offset": 0, "nbytes": 8}], data_size=8), "dtype"),
        (_meta(arrays=[{"name": "x", "dtype": "<f8", "shape": [-1], "offset": 0, "nbytes": 8}], data_size=8), "shape"),
        (_meta(arrays=[{"name": "x", "dtype": "<f8", "shape": [1], "offset": 3, "nbytes": 8}], data_size=8), "claims"),
        (_meta(arrays=[{"name": "x", "dtype": "<f8", "shape": [1], "offset": 0, "nbytes": 8}] * 2, data_size=8), "unique"),
        (_meta(format="other"), "not a meshmark record header"),
        (_meta(key_salt=5), "key_salt"),
        (_meta(key_salt="zz"), "not hex"),
        (_meta(header=[1, 2]), "header"),
    ],
)
def test_malformed_headers(tmp_path, meta, match):
    path = tmp_path / "m.mmrec"
    _craft(path, meta, b"\0" * meta.get("data_size", 0))
    with pytest.raises(rec.CorruptRecordError, match=match):
        rec.read_record(path)


def test_bad_json_header(tmp_path):
    path = tmp_path / "j.mmrec"
    for head in (b"{not json", b"\xff\xfe", b"[" * 100_000 + b"]" * 100_000):
        body = bytearray(b"MMREC\0" + (1).to_bytes(2, "little") + len(head).to_bytes(4, "little") + head)
        body += b"\0" * (-len(body) % 8)
        path.write_bytes(bytes(body) + hashlib.sha256(body).digest() + b"\0" * 32)
        with pytest.raises(rec.CorruptRecordError):
            rec.read_record(path)


def test_write_refuses_overwrite_and_is_atomic(written, tmp_path):
    before = written.read_bytes()
    with pytest.raises(FileExistsError, match="force"):
        rec.write_record(written, {"other": 1}, {}, KEY)
    assert written.read_bytes() == before
    rec.write_record(written, {"other": 1}, {}, KEY, force=True)
    assert rec.read_record(written, KEY)[0] == {"other": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bunny.mmrec"]  # no temp files left


def test_write_validation(tmp_path):
    path = tmp_path / "v.mmrec"
    with pytest.raises(ValueError, match="plain JSON"):
        rec.write_record(path, {"x": float("nan")}, {}, KEY)
    with pytest.raises(ValueError, match="plain JSON"):
        rec.write_record(path, {"x": object()}, {}, KEY)
    with pytest.raises(ValueError, match="must be a dict"):
        rec.write_record(path, [1], {}, KEY)
    with pytest.raises(ValueError, match="numeric"):
        rec.write_record(path, {}, {"s": np.array(["a"])}, KEY)
    with pytest.raises(ValueError, match="numeric"):
        rec.write_record(path, {}, {"o": np.array([{}], dtype=object)}, KEY)
    with pytest.raises(ValueError, match="not one of"):
        rec.write_record(path, {}, {"h": np.zeros(2, np.float16)}, KEY)
    with pytest.raises(ValueError, match="names"):
        rec.write_record(path, {}, {"": np.zeros(2)}, KEY)
    with pytest.raises(ValueError, match="salt"):
        rec.write_record(path, {}, {}, KEY, salt=b"short")
    with pytest.raises(ValueError, match="non-empty"):
        rec.write_record(path, {}, {}, "")
    assert not path.exists()


def test_no_pickle_anywhere():
    import inspect

    source = inspect.getsource(rec)
    assert "pickle" not in source.replace("no pickle", "")
    assert "allow_pickle" not in source and "np.load(" not in source

_SAMPLE = {}


def _sample_bytes(tmp_path_factory) -> bytes:
    if "data" not in _SAMPLE:
        path = tmp_path_factory.mktemp("fuzz") / "s.mmrec"
        rec.write_record(path, {"a": [1, 2], "b": "x"}, {"V": np.arange(12.0).reshape(4, 3)}, KEY)
        _SAMPLE["data"] = path.read_bytes()
    return _SAMPLE["data"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400))
def test_fuzz_arbitrary_bytes_only_raise_record_errors(tmp_path, data):
    path = tmp_path / "f.mmrec"
    path.write_bytes(b"MMREC\0" + data if len(data) % 2 else data)
    with pytest.raises(rec.RecordError):
        rec.read_record(path, KEY)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), min_size=1, max_size=4),
       cut=st.integers(0, 10**6), resign=st.booleans())
def test_fuzz_mutated_records_only_raise_record_errors(tmp_path, tmp_path_factory, edits, cut, resign):
    data = bytearray(_sample_bytes(tmp_path_factory))
    for pos, x in edits:
        data[pos % len(data)] ^= x
    if cut % 3 == 0:
        data = data[: cut % len(data)]
    if resign and len(data) >= 64:  # an attacker fixing up the checksum
        body = bytes(data[:-64])
        data = bytearray(body + hashlib.sha256(body).digest() + bytes(data[-32:]))
    path = tmp_path / "m.mmrec"
    path.write_bytes(bytes(data))
    try:
        header, arrays = rec.read_record(path, KEY)
    except rec.RecordError:
        return
    # only edits that cancel out can pass the HMAC
    assert bytes(data) == _sample_bytes(tmp_path_factory)
