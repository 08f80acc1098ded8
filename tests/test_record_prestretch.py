"""The key stretch started from a record's header alone, before the stages are imported (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.flow import rundir
from meshmark.plugins.watermark import keys
from meshmark.plugins.watermark import record as rec

FAST = keys.ScryptParams(n=2**10, r=8, p=1)
ARRAYS = {"V": np.arange(12, dtype=np.float64).reshape(4, 3)}


@pytest.fixture
def counted(monkeypatch):
    keys.clear_stretch_cache()
    calls = []
    real = keys._scrypt
    monkeypatch.setattr(keys, "_scrypt", lambda raw, salt, params: calls.append((salt, params)) or real(raw, salt, params))
    return calls


def test_the_header_starts_the_stretch_that_reading_then_uses(tmp_path, counted):
    path = tmp_path / "r.mmrec"
    rec.write_record(path, {"kind": "test"}, ARRAYS, "key one", kdf=FAST)
    counted.clear()
    keys.clear_stretch_cache()
    assert rec.prestretch_record_key(path, "key one")
    salt = bytes.fromhex(rec.inspect_record(path)["key_salt"])
    header, arrays, pending = rec.open_record(path)
    pending.verify("key one")  # waits for the background stretch, never runs its own
    assert counted == [(salt, FAST)]
    with pytest.raises(rec.WrongKeyError):
        pending.verify("another key")


@pytest.mark.parametrize("content", [b"", b"MMREC\0\2\0" + (2**31).to_bytes(4, "little"), b"MMREC\0\2\0\5\0\0\0{bad}",
                                     b"MMREC\0\1\0\2\0\0\0{}", b"not a record at all"])
def test_anything_but_a_readable_header_starts_nothing(tmp_path, counted, content):
    path = tmp_path / "bad.mmrec"
    path.write_bytes(content)
    assert not rec.prestretch_record_key(path, "k")
    assert not rec.prestretch_record_key(tmp_path / "missing.mmrec", "k")
    assert not rec.prestretch_record_key(path, "")
    assert counted == []


def test_versions_are_read_from_the_metadata_field():
    import importlib.metadata as md

    for name in ("numpy", "pluggy", "PyYAML"):
        assert rundir._version(name) == md.version(name)
    assert rundir._version("meshmark-no-such-distribution") is None
