"""Records and keys: tampering is detected, versions are checked, a wrong key is named, the key never
leaks, and the key derivation behaves like a keyed hash."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from meshmark.plugins.io import write_mesh
from meshmark.plugins.watermark import record as R

from tests.robustness.helpers import KEY, assert_clean_error, cli, sphere

# pieces of the key a leak could show (whole, a prefix, the distinctive middle)
LEAKS = [KEY.encode(), KEY[:20].encode(), b"7f3a9c-do-not-leak"]


@pytest.fixture(scope="module")
def marked():
    from meshmark.plugins import api

    V, F = sphere(3)
    return api.embed((V, F), key=KEY, message="hi")


@pytest.fixture(scope="module")
def record_file(marked, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("record") / "r.mmrec"
    R.write_record(path, marked.record.header, marked.record.arrays, KEY, salt=marked.record.salt)
    return path


@pytest.fixture(scope="module")
def marked_files(marked, record_file) -> tuple[Path, Path]:
    mesh = record_file.parent / "marked.ply"
    if not mesh.exists():
        write_mesh(mesh, marked.mesh.V, marked.mesh.F)
    return mesh, record_file


def _regions(data: bytes) -> dict[str, tuple[int, int]]:
    hlen = int.from_bytes(data[8:12], "little")
    start = (12 + hlen + 7) & ~7
    return {"prefix": (0, 12), "header": (12, 12 + hlen), "data": (start, len(data) - 64),
            "sha256": (len(data) - 64, len(data) - 32), "hmac": (len(data) - 32, len(data))}


def _positions(data: bytes, n: int = 200) -> list[int]:
    rng = np.random.default_rng(0)
    out = list(range(12))  # every byte of magic, version, header length
    for lo, hi in _regions(data).values():
        out += (lo + rng.choice(hi - lo, size=min(hi - lo, n // 4), replace=False)).tolist()
    return sorted(set(out))


def test_record_round_trip(record_file, marked):
    header, arrays = R.read_record(record_file, KEY)
    assert header == json.loads(json.dumps(marked.record.header))
    np.testing.assert_array_equal(arrays["V"], marked.record.arrays["V"])


@pytest.mark.parametrize("refix_checksum", [False, True], ids=["plain", "checksum-recomputed"])
def test_any_changed_byte_is_detected(record_file, tmp_path, refix_checksum):
    data = record_file.read_bytes()
    hmac_lo = len(data) - 32
    positions = _positions(data)
    assert len(positions) >= 150
    rng = np.random.default_rng(1)
    for pos in positions:
        if refix_checksum and hmac_lo - 32 <= pos < hmac_lo:
            continue  # recomputing the checksum would undo the change itself
        b = bytearray(data)
        b[pos] ^= int(rng.integers(1, 256))
        if refix_checksum:  # an attacker without the key can recompute the SHA-256, never the HMAC
            end = len(b) - 64
            b[end:end + 32] = hashlib.sha256(bytes(b[:end])).digest()
        p = tmp_path / "t.mmrec"
        p.write_bytes(bytes(b))
        with pytest.raises(R.RecordError) as info:
            R.read_record(p, KEY)
        assert str(info.value)
        if not refix_checksum and pos < hmac_lo:
            assert isinstance(info.value, R.CorruptRecordError), (pos, info.value)
            with pytest.raises(R.CorruptRecordError):  # the checksum needs no key
                R.read_record(p)


def test_truncated_or_extended_record_is_refused(record_file, tmp_path):
    data = record_file.read_bytes()
    for variant in (data[:-1], data[: len(data) // 2], data[:70], data + b"\0", b""):
        p = tmp_path / "t.mmrec"
        p.write_bytes(variant)
        with pytest.raises(R.CorruptRecordError):
            R.read_record(p, KEY)


def _with_version(data: bytes, version: int) -> bytes:
    b = bytearray(data)
    b[6:8] = version.to_bytes(2, "little")
    end = len(b) - 64
    b[end:end + 32] = hashlib.sha256(bytes(b[:end])).digest()
    return bytes(b)


def test_newer_version_is_refused_clearly(record_file, marked_files, tmp_path):
    p = tmp_path / "newer.mmrec"
    p.write_bytes(_with_version(record_file.read_bytes(), R.FORMAT_VERSION + 1))
    with pytest.raises(R.UnsupportedVersionError, match=rf"version {R.FORMAT_VERSION + 1}.*newer.*upgrade"):
        R.read_record(p, KEY)
    proc = cli("extract", marked_files[0], "--record", p, "--key", KEY)
    assert_clean_error(proc, "version", "newer", code=2)


def test_version_zero_is_refused(record_file, tmp_path):
    p = tmp_path / "old.mmrec"
    p.write_bytes(_with_version(record_file.read_bytes(), 0))
    with pytest.raises(R.UnsupportedVersionError, match="version 0"):
        R.read_record(p)


def test_wrong_key_is_reported_as_a_wrong_key(marked_files):
    mesh, rec = marked_files
    wrong = KEY[:-1] + ("x" if KEY[-1] != "x" else "y")
    proc = cli("extract", mesh, "--record", rec, "--key", wrong)
    err = assert_clean_error(proc, "key", code=2)
    for leak in LEAKS:
        assert leak.decode() not in err + proc.stdout
    with pytest.raises(R.WrongKeyError):
        R.read_record(rec, wrong)


def test_right_key_extracts(marked_files):
    mesh, rec = marked_files
    proc = cli("extract", mesh, "--record", rec, "--key", KEY)
    assert proc.returncode == 0, proc.stderr
    assert "DETECTED" in proc.stdout and "message: hi" in proc.stdout


def _assert_no_key(text_or_bytes, where: str) -> None:
    data = text_or_bytes.encode() if isinstance(text_or_bytes, str) else text_or_bytes
    for leak in LEAKS:
        assert leak not in data, f"the key shows in {where}"


@pytest.mark.slow
def test_key_never_written_nor_printed(tmp_path, marked_files):
    V, F = sphere(3)
    src = tmp_path / "in.obj"
    write_mesh(src, V, F)
    procs = []
    # embed through the CLI: marked mesh and record
    procs.append(cli("embed", src, "-o", tmp_path / "m.ply", "--key", KEY, "--message", "hi"))
    assert procs[-1].returncode == 0, procs[-1].stderr
    procs.append(cli("extract", tmp_path / "m.ply", "--record", tmp_path / "m.mmrec", "--key", KEY, "--json"))
    assert procs[-1].returncode == 0, procs[-1].stderr
    # key through the environment and a key file
    (tmp_path / "key.txt").write_text(KEY + "\n", encoding="utf-8")
    procs.append(cli("extract", tmp_path / "m.ply", "--record", tmp_path / "m.mmrec", "--key-file", tmp_path / "key.txt"))
    assert procs[-1].returncode == 0
    procs.append(cli("extract", tmp_path / "m.ply", "--record", tmp_path / "m.mmrec", env={"MESHMARK_KEY": KEY}))
    assert procs[-1].returncode == 0
    # a run folder
    out = tmp_path / "run"
    procs.append(cli("run", "embed", "--set", f"key={KEY}", "--set", f"input={src}", "--set", "message=hi",
                     "--out", out))
    assert procs[-1].returncode == 0, procs[-1].stderr
    # error paths: wrong key, unreadable mesh, failing run, bad --set, missing record, corrupt record
    procs.append(cli("extract", tmp_path / "m.ply", "--record", tmp_path / "m.mmrec", "--key", KEY + "!"))
    (tmp_path / "bad.obj").write_bytes(b"v 1 2\n")
    procs.append(cli("embed", tmp_path / "bad.obj", "-o", tmp_path / "x.ply", "--key", KEY, "--message", "hi"))
    procs.append(cli("run", "embed", "--set", f"key={KEY}", "--set", f"input={tmp_path / 'bad.obj'}",
                     "--set", "message=hi", "--out", tmp_path / "run-failed"))
    procs.append(cli("run", "embed", "--set", f"key={KEY}", "--set", "nope=1", "--out", tmp_path / "run-cfg"))
    procs.append(cli("run", "embed", "--set", f"key={KEY}", "--set", f"levels={KEY}", "--out", tmp_path / "run-type"))
    procs.append(cli("extract", tmp_path / "m.ply", "--record", tmp_path / "nothing.mmrec", "--key", KEY))
    (tmp_path / "c.mmrec").write_bytes(b"MMREC\0" + b"\1" * 100)
    procs.append(cli("extract", tmp_path / "m.ply", "--record", tmp_path / "c.mmrec", "--key", KEY))
    procs.append(cli("embed", src, "-o", tmp_path / "m.ply", "--key", KEY, "--message", "hi"))  # exists
    for p in procs[5:]:
        assert p.returncode != 0 and "Traceback" not in p.stderr, p.args
    for p in procs:
        _assert_no_key(p.stdout, f"stdout of {p.args[3:6]}")
        _assert_no_key(p.stderr, f"stderr of {p.args[3:6]}")
    files = [f for f in tmp_path.rglob("*") if f.is_file() and f.name != "key.txt"]
    assert any(f.name == "manifest.json" for f in files) and any(f.suffix == ".mmrec" for f in files)
    for f in files:
        _assert_no_key(f.read_bytes(), str(f))
    manifest = json.loads((out / "manifest.json").read_text())
    assert "key=***" in manifest["argv"], manifest["argv"]


# ----------------------------------------------------------------------------- keyed derivation
def _one_char_apart() -> tuple[str, str]:
    return KEY, KEY[:10] + chr(ord(KEY[10]) + 1) + KEY[11:]


def test_keys_one_character_apart_give_unrelated_layouts(marked):
    from meshmark.plugins.watermark.spread import chip_layout

    salt = marked.record.salt
    M, n = 20_000, 64
    k1, k2 = _one_char_apart()
    a = chip_layout(k1, salt, M, n, 0.125)
    b = chip_layout(k2, salt, M, n, 0.125)
    same = chip_layout(k1, salt, M, n, 0.125)
    np.testing.assert_array_equal(a.signs, same.signs)  # deterministic
    np.testing.assert_array_equal(a.slot, same.slot)
    sign_agreement = float(np.mean(a.signs == b.signs))
    assert abs(sign_agreement - 0.5) < 4 * 0.5 / np.sqrt(M), sign_agreement
    both = (a.slot >= 0) & (b.slot >= 0)
    slot_agreement = float(np.mean(a.slot[both] == b.slot[both]))
    sd = np.sqrt((1 / n) * (1 - 1 / n) / both.sum())
    assert abs(slot_agreement - 1 / n) < 5 * sd, slot_agreement
    pilots_shared = float(np.mean((a.slot < 0) & (b.slot < 0)))
    assert abs(pilots_shared - 0.125 ** 2) < 0.01, pilots_shared
    # the salt matters too: the same key with another salt is another layout
    c = chip_layout(k1, bytes(16), M, n, 0.125)
    assert abs(float(np.mean(a.signs == c.signs)) - 0.5) < 4 * 0.5 / np.sqrt(M)


def test_key_check_differs_for_close_keys(marked):
    from meshmark.plugins.watermark import keys

    k1, k2 = _one_char_apart()
    salt = marked.record.salt
    c1, c2 = keys.key_check(k1, salt), keys.key_check(k2, salt)
    assert c1 != c2 and len(c1) == len(c2) == 64
    assert keys.verify_key(k1, salt, c1) and not keys.verify_key(k2, salt, c1)
    bits1 = np.unpackbits(np.frombuffer(bytes.fromhex(c1), np.uint8))
    bits2 = np.unpackbits(np.frombuffer(bytes.fromhex(c2), np.uint8))
    assert 80 < int((bits1 != bits2).sum()) < 176  # avalanche: about half of 256 bits


# ------------------------------------------------------------------- issue 15: keys refused, key files, work factor
@pytest.mark.parametrize("key", ["spot", "butterfly-lifting", "spread", "icosahedron"])
def test_key_equal_to_a_record_word_is_accepted(tmp_path, key):
    # regression (issue 15 item 4): "--key spot" on spot.obj was refused with
    # "the record header contains the key itself"; a key is never stored, so any key is valid
    from meshmark.plugins import api

    V, F = sphere(3)
    src = tmp_path / "spot.obj"
    write_mesh(src, V, F)
    marked = api.embed(src, key=key, message="hi", output=tmp_path / "m.ply", record=tmp_path / "m.mmrec")
    assert marked.record.header["name"] == "spot"
    header, _ = R.read_record(tmp_path / "m.mmrec", key)
    found = api.extract(tmp_path / "m.ply", tmp_path / "m.mmrec", key=key)
    assert found.detected and found.message == "hi"
    data = (tmp_path / "m.mmrec").read_bytes()
    assert data.count(key.encode()) == header_words(header).count(key)  # present only as the header's own words


def header_words(header) -> list[str]:
    return [w for w in json.dumps(header).replace('"', " ").replace(",", " ").replace(":", " ").split()]


def _key_args(**kw):
    import argparse

    return argparse.Namespace(**{"key": None, "key_file": None, **kw})


@pytest.mark.parametrize("content, key", [
    ("  a key with spaces\t ", "  a key with spaces\t "),
    ("  a key with spaces\t \n", "  a key with spaces\t "),
    ("key\r\n", "key"),
    ("key\n\n", "key\n"),
    ("key\r", "key\r"),
    (" \u00e9\u00df ", " \u00e9\u00df "),
])
def test_key_file_strips_only_one_final_newline(tmp_path, content, key):
    # regression (issue 15 item 9): --key-file stripped all surrounding whitespace
    from meshmark.plugins.commands import _key

    path = tmp_path / "key.txt"
    path.write_bytes(content.encode("utf-8"))
    assert _key(_key_args(key_file=str(path))) == key


def test_key_and_key_file_together_are_refused(tmp_path, monkeypatch):
    from meshmark.plugins.commands import _key

    path = tmp_path / "key.txt"
    path.write_text("k", encoding="utf-8")
    with pytest.raises(ValueError, match="--key or --key-file, not both"):
        _key(_key_args(key="k", key_file=str(path)))
    path.write_bytes(b"\n")
    with pytest.raises(ValueError, match="empty key"):
        _key(_key_args(key_file=str(path)))
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(ValueError, match="not UTF-8"):
        _key(_key_args(key_file=str(path)))
    monkeypatch.setenv("MESHMARK_KEY", " env key ")
    assert _key(_key_args()) == " env key "  # the environment variable is used as given


def test_key_with_spaces_through_a_file_matches_the_same_key_on_the_command_line(tmp_path, marked_files):
    mesh, _ = marked_files
    V, F = sphere(3)
    src = tmp_path / "in.obj"
    write_mesh(src, V, F)
    (tmp_path / "key.txt").write_text("  spaced key \n", encoding="utf-8")
    proc = cli("embed", src, "-o", tmp_path / "m.ply", "--key-file", tmp_path / "key.txt", "--message", "hi")
    assert proc.returncode == 0, proc.stderr
    proc = cli("extract", tmp_path / "m.ply", "--record", tmp_path / "m.mmrec", "--key", "  spaced key ")
    assert proc.returncode == 0 and "DETECTED" in proc.stdout, proc.stderr
    proc = cli("extract", tmp_path / "m.ply", "--record", tmp_path / "m.mmrec", "--key", "spaced key")
    assert_clean_error(proc, "key", code=2)
    proc = cli("extract", mesh, "--record", tmp_path / "m.mmrec", "--key", "x", "--key-file", tmp_path / "key.txt")
    assert_clean_error(proc, "not both", code=2)


def test_help_warns_that_key_shows_in_the_process_list():
    proc = cli("embed", "--help")
    text = " ".join(proc.stdout.split())
    assert "process list" in text and "--key-file" in text and "MESHMARK_KEY" in text


def test_record_needs_one_scrypt_per_guess(marked, record_file):
    # regression (issue 15 item 7): the key check was three HMACs of the raw key (50,000 guesses/s)
    from meshmark.plugins.watermark import keys

    info = R.inspect_record(record_file)
    kdf = keys.ScryptParams.from_description(info["kdf"])
    assert kdf.memory_bytes >= 64 << 20 and kdf.n >= 2**16
    salt = bytes.fromhex(info["key_salt"])
    assert info["key_check"] != keys.key_check(KEY, salt)  # the raw key no longer tests a guess
    raw = hashlib.scrypt(KEY.encode(), salt=salt, n=kdf.n, r=kdf.r, p=kdf.p, maxmem=2**28, dklen=32)
    assert info["key_check"] == keys.key_check(keys.StretchedKey(raw, salt, kdf), salt)
    # the chips derive from the stretched key as well: the raw key's layout reads nothing
    h = marked.record.header
    assert h["kdf"] == info["kdf"] and h["key_check"] == keys.key_check(keys.StretchedKey(raw, salt, kdf), salt)


def test_one_stretch_per_embed_and_per_extract(monkeypatch):
    from meshmark.plugins import api
    from meshmark.plugins.watermark import keys

    calls = []
    real = keys.hashlib.scrypt
    monkeypatch.setattr(keys.hashlib, "scrypt", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    keys.clear_stretch_cache()
    V, F = sphere(3)
    marked = api.embed((V, F), key="cache test key", message="hi")
    assert len(calls) == 1
    found = api.extract((marked.mesh.V, marked.mesh.F), marked.record, key="cache test key")
    assert found.detected and len(calls) == 1  # write + read + key check + chips: the cached stretch
    keys.clear_stretch_cache()
    api.extract((marked.mesh.V, marked.mesh.F), marked.record, key="cache test key")
    assert len(calls) == 2


def test_stretched_key_never_pickled_nor_shown(marked):
    import pickle

    from meshmark.plugins.watermark import keys

    sk = keys.stretch_key(KEY, marked.record.salt)
    assert KEY not in repr(sk) and sk._material.hex() not in repr(sk)
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(sk)


def test_version_1_watermark_record_still_extracts(tmp_path, monkeypatch):
    # records written before the key stretching (format 1, chips from the raw key) are still read
    from meshmark.plugins import api
    from meshmark.plugins.watermark import embed as E

    from tests.test_watermark_record import _version1_bytes

    V, F = sphere(3)
    with monkeypatch.context() as m:
        m.setattr(E.keys, "stretch_key", lambda key, salt, *a: key)  # what embedding did before
        marked = api.embed((V, F), key=KEY, message="old")
    assert marked.record.header["kdf"] == "hkdf-sha256"
    path = tmp_path / "old.mmrec"
    path.write_bytes(_version1_bytes(marked.record.header, marked.record.arrays, KEY))
    assert R.inspect_record(path)["version"] == 1
    found = api.extract((marked.mesh.V, marked.mesh.F), path, key=KEY)
    assert found.detected and found.message == "old"
    with pytest.raises(R.WrongKeyError):
        api.extract((marked.mesh.V, marked.mesh.F), path, key=KEY + "x")
