"""The .mmrec record: round trip, corruption, tampering, wrong keys, versions, bombs."""

from __future__ import annotations

import hashlib
import hmac
import json
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from meshmark.plugins.watermark import keys
from meshmark.plugins.watermark import record as rec

KEY = "an-unguessable-watermark-key-4711"
FAST = keys.ScryptParams(n=2**10, r=8, p=1)  # cheap stretching for tests that write many records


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
    assert data[:6] == b"MMREC\0" and int.from_bytes(data[6:8], "little") == 2
    hlen = int.from_bytes(data[8:12], "little")
    meta = json.loads(data[12:12 + hlen])
    start = (12 + hlen + 7) // 8 * 8
    assert len(data) == start + meta["data_size"] + 64
    body = data[:-64]
    assert hashlib.sha256(body).digest() == data[-64:-32]
    salt = bytes.fromhex(meta["key_salt"])
    assert meta["kdf"] == {"name": "scrypt", "n": 2**16, "r": 8, "p": 1}
    material = hashlib.scrypt(KEY.encode(), salt=salt, n=2**16, r=8, p=1, maxmem=2**27, dklen=32)
    stretched = keys.StretchedKey(material, salt, keys.DEFAULT_KDF)
    tag = hmac.new(keys.derive(stretched, "record-mac", salt=salt), body, hashlib.sha256).digest()
    assert tag == data[-32:]
    assert meta["key_check"] == keys.key_check(stretched, salt)
    assert meta["key_check"] != keys.key_check(KEY, salt)  # never the raw key's (version-1) check
    v = next(e for e in meta["arrays"] if e["name"] == "V")
    assert v["codec"] == "zlib"
    stored = data[start + v["offset"]: start + v["offset"] + v["nbytes"]]
    planes = np.frombuffer(zlib.decompress(stored), np.uint8).reshape(8, -1).T.copy()
    assert np.array_equal(planes.view("<f8").reshape(v["shape"]), _arrays()["V"])
    info = rec.inspect_record(written)
    assert info["version"] == 2 and info["header"]["levels"] == 3 and info["kdf"]["name"] == "scrypt"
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
    assert oct(path.stat().st_mode & 0o777) == "0o644"


@pytest.mark.parametrize("key", ["bunny", "conv", "text", "levels", b"bunny"])
def test_a_key_equal_to_a_header_word_is_accepted(tmp_path, key):
    # regression (issue 15 item 4): such keys were refused with "the record header contains the key itself"
    path = tmp_path / "w.mmrec"
    rec.write_record(path, HEADER, _arrays(), key, kdf=FAST)
    header, _ = rec.read_record(path, key)
    assert header["name"] == "bunny"
    with pytest.raises(rec.WrongKeyError):
        rec.read_record(path, "bunnY")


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
    with pytest.raises(rec.UnsupportedVersionError, match=r"version 7.*version 2"):
        rec.read_record(path)
    _craft(path, _meta(), version=0)
    with pytest.raises(rec.UnsupportedVersionError, match="version 0"):
        rec.inspect_record(path)


def _version1_bytes(header: dict, arrays: dict, key: str) -> bytes:
    """A record exactly as meshmark wrote them before version 2 (raw arrays, unstretched key)."""
    salt = bytes(range(16))
    table, blobs, offset = [], [], 0
    for name, a in arrays.items():
        a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
        table.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape), "offset": offset,
                      "nbytes": a.nbytes})
        blobs.append(a.tobytes() + b"\0" * (-a.nbytes % 8))
        offset += len(blobs[-1])
    meta = {"format": "meshmark-record", "key_salt": salt.hex(), "key_check": keys.key_check(key, salt),
            "kdf": "hkdf-sha256", "mac": "hmac-sha256", "arrays": table, "data_size": offset, "header": header}
    head = json.dumps(meta, sort_keys=True, separators=(",", ":")).encode()
    body = b"MMREC\0" + (1).to_bytes(2, "little") + len(head).to_bytes(4, "little") + head
    body += b"\0" * (-len(body) % 8) + b"".join(blobs)
    tag = hmac.new(keys.derive(key, "record-mac", salt=salt), body, hashlib.sha256).digest()
    return body + hashlib.sha256(body).digest() + tag


def test_version_1_records_are_still_read(tmp_path):
    path = tmp_path / "v1.mmrec"
    path.write_bytes(_version1_bytes({"levels": 3}, _arrays(), KEY))
    header, arrays = rec.read_record(path, KEY)
    assert header == {"levels": 3}
    for name, a in _arrays().items():
        assert np.array_equal(arrays[name], a)
    assert rec.inspect_record(path)["version"] == 1
    with pytest.raises(rec.WrongKeyError):
        rec.read_record(path, KEY + "x")
    with pytest.raises(rec.WrongKeyError, match="version-1"):
        rec.read_record(path, keys.stretch_key(KEY, bytes(range(16)), FAST))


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


# ----------------------------------------------------------------- version 2: limits, codecs, stretching
def _craft2(path, arrays_table, data: bytes, **changes):
    meta = _meta(kdf={"name": "scrypt", "n": 1024, "r": 8, "p": 1}, arrays=arrays_table,
                 data_size=len(data), **changes)
    _craft(path, meta, data, version=2)


def test_deeply_nested_header_is_a_clear_error(tmp_path):
    # regression (issue 15 item 2): nesting made json.loads recurse; now a depth limit names the problem
    path = tmp_path / "deep.mmrec"
    _craft(path, _meta(header={"x": json.loads("[" * 40 + "]" * 40)}), version=2)
    with pytest.raises(rec.CorruptRecordError, match="nests .* levels"):
        rec.read_record(path)
    with pytest.raises(ValueError, match="nests"):
        rec.write_record(tmp_path / "w.mmrec", {"x": json.loads("[" * 40 + "]" * 40)}, {}, KEY, kdf=FAST)
    rec.write_record(tmp_path / "ok.mmrec", {"x": json.loads("[" * 20 + "]" * 20)}, {}, KEY, kdf=FAST)


def test_decompression_bomb_is_refused_before_inflating(tmp_path):
    blob = zlib.compress(b"\0" * (64 << 20), 9)  # 64 MiB of zeros in ~65 kB
    blob += b"\0" * (-len(blob) % 8)
    entry = {"name": "V", "dtype": "<f8", "shape": [8 << 20], "codec": "zlib", "offset": 0, "nbytes": len(blob)}
    path = tmp_path / "bomb.mmrec"
    _craft2(path, [entry], blob)
    with pytest.raises(rec.CorruptRecordError, match="decompression bomb"):
        rec.read_record(path)
    _craft2(path, [dict(entry, shape=[1000])], blob)  # announces less than the stream holds
    with pytest.raises(rec.CorruptRecordError, match="announces 8000"):
        rec.read_record(path)
    with pytest.raises(rec.CorruptRecordError, match="limit"):  # the explicit cap
        rec.read_record(written_small(tmp_path), max_decoded_bytes=100)


def written_small(tmp_path):
    path = tmp_path / "small.mmrec"
    if not path.exists():
        rec.write_record(path, HEADER, _arrays(), KEY, kdf=FAST)
    return path


@pytest.mark.parametrize("change, match", [
    ({"kdf": {"name": "scrypt", "n": 1000, "r": 8, "p": 1}}, "power of 2"),
    ({"kdf": {"name": "scrypt", "n": 2**22, "r": 8, "p": 1}}, "n must be"),
    ({"kdf": {"name": "scrypt", "n": 2**20, "r": 64, "p": 1}}, "more than"),
    ({"kdf": {"name": "argon", "n": 2, "r": 1, "p": 1}}, "scrypt"),
    ({"kdf": "hkdf-sha256"}, "scrypt"),
])
def test_bad_kdf_parameters_are_refused(tmp_path, change, match):
    path = tmp_path / "kdf.mmrec"
    _craft(path, _meta(**change), version=2)
    with pytest.raises(rec.CorruptRecordError, match=match):
        rec.read_record(path)


def test_unknown_codec_and_garbage_stream(tmp_path):
    path = tmp_path / "c.mmrec"
    entry = {"name": "V", "dtype": "<f8", "shape": [2], "codec": "brotli", "offset": 0, "nbytes": 8}
    _craft2(path, [entry], b"\0" * 8)
    with pytest.raises(rec.CorruptRecordError, match="codec"):
        rec.read_record(path)
    _craft2(path, [dict(entry, codec="zlib")], b"\x78\x9c\xff\xff\xff\xff\xff\xff")
    with pytest.raises(rec.CorruptRecordError, match="inflate"):
        rec.read_record(path)
    _craft2(path, [dict(entry, codec="octahedral16", shape=[2, 2])], b"\0" * 8)
    with pytest.raises(rec.CorruptRecordError, match=r"\(n, 3\)"):
        rec.read_record(path)


def test_lossy_codecs_only_where_they_fit(tmp_path):
    rng = np.random.default_rng(3)
    normals = rng.standard_normal((500, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    bary = rng.random((500, 3))
    bary /= bary.sum(axis=1, keepdims=True)
    arrays = {"normals": normals, "sample_bary": bary, "other": bary.copy()}
    path = tmp_path / "q.mmrec"
    rec.write_record(path, {}, arrays, KEY, kdf=FAST)
    table = {e["name"]: e["codec"] for e in rec.inspect_record(path)["arrays"]}
    assert table == {"normals": "octahedral16", "sample_bary": "barycentric16", "other": "zlib"}
    _, got = rec.read_record(path, KEY)
    assert np.max(np.arccos(np.clip(np.sum(got["normals"] * normals, axis=1), -1, 1))) < 1e-4
    np.testing.assert_allclose(np.linalg.norm(got["normals"], axis=1), 1.0, atol=1e-12)
    assert np.max(np.abs(got["sample_bary"] - bary)) <= 1.0 / 65535 + 1e-12
    np.testing.assert_allclose(got["sample_bary"].sum(axis=1), 1.0, atol=1e-12)
    assert got["sample_bary"].min() >= 0 and np.array_equal(got["other"], bary)
    # data outside a quantizer's domain is kept exactly (never distorted by a lossy codec)
    rec.write_record(path, {}, {"normals": normals * 2, "sample_bary": bary * 3}, KEY, kdf=FAST, force=True)
    _, got = rec.read_record(path, KEY)
    assert np.array_equal(got["normals"], normals * 2) and np.array_equal(got["sample_bary"], bary * 3)
    rec.write_record(path, {}, arrays, KEY, kdf=FAST, codecs=None, force=True)  # everything lossless
    assert np.array_equal(rec.read_record(path, KEY)[1]["normals"], normals)


def test_kdf_parameters_are_stored_and_change_the_key_check(tmp_path):
    a, b = tmp_path / "a.mmrec", tmp_path / "b.mmrec"
    rec.write_record(a, HEADER, _arrays(), KEY, kdf=FAST)
    rec.write_record(b, HEADER, _arrays(), KEY, kdf=keys.ScryptParams(n=2**11, r=8, p=1))
    ia, ib = rec.inspect_record(a), rec.inspect_record(b)
    assert ia["kdf"] == {"name": "scrypt", "n": 1024, "r": 8, "p": 1} and ib["kdf"]["n"] == 2048
    assert ia["key_salt"] == ib["key_salt"] and ia["key_check"] != ib["key_check"]
    assert rec.read_record(b, KEY)[0] == rec.read_record(a, KEY)[0]


@pytest.mark.parametrize("model", ["spot.obj", "bunny-libigl.obj"])
def test_compact_record_is_smaller_than_the_obj_and_reads_the_same_mark(tmp_path, model):
    # regression (issue 15 item 10): a record was 1.3-6x the mesh file (spot: 858 kB against a 182 kB OBJ)
    from conftest import shared_model
    from meshmark.plugins import api
    from meshmark.plugins.watermark.embed import WatermarkRecord
    from meshmark.plugins.watermark.extract import extract_marks

    path = shared_model(model)
    marked = api.embed(path, key=KEY, message="ACME-0001", output=tmp_path / "m.obj", record=tmp_path / "m.mmrec")
    size = (tmp_path / "m.mmrec").stat().st_size
    assert size <= path.stat().st_size, (size, path.stat().st_size)
    stored = WatermarkRecord(*rec.read_record(tmp_path / "m.mmrec", KEY))
    for name in ("V", "F", "sample_face", "carriers", "amplitude", "weight"):  # stored exactly
        assert np.array_equal(stored.arrays[name], marked.record.arrays[name]), name
    V, F = marked.mesh.V, marked.mesh.F
    in_memory = extract_marks(V, F, marked.record, KEY)
    from_file = extract_marks(V, F, stored, KEY)
    assert from_file.detected and from_file.message == "ACME-0001"
    assert np.array_equal(from_file.bits_out, in_memory.bits_out)
    assert abs(from_file.log10_p - in_memory.log10_p) <= 1e-3 * abs(in_memory.log10_p), (
        from_file.log10_p, in_memory.log10_p)
