"""Key stretching (issue 15 item 7): scrypt parameters, the per-process cache, stretched-key derivation."""

from __future__ import annotations

import hashlib

import pytest
from meshmark.plugins.watermark import keys

SALT = bytes(range(16))
FAST = keys.ScryptParams(n=2**10, r=8, p=1)


def test_stretch_is_scrypt_of_the_key_and_salt():
    sk = keys.stretch_key("my key", SALT, FAST)
    assert sk._material == hashlib.scrypt(b"my key", salt=SALT, n=1024, r=8, p=1, dklen=32)
    assert sk.salt == SALT and sk.params == FAST
    assert keys.stretch_key(b"my key", SALT, FAST)._material == sk._material  # str is UTF-8


def test_default_parameters_cost_64_mib():
    assert keys.DEFAULT_KDF.describe() == {"name": "scrypt", "n": 65536, "r": 8, "p": 1}
    assert keys.DEFAULT_KDF.memory_bytes == 64 << 20


def test_salt_key_and_parameters_all_change_the_stretch():
    base = keys.stretch_key("k", SALT, FAST)._material
    assert keys.stretch_key("l", SALT, FAST)._material != base
    assert keys.stretch_key("k", bytes(16), FAST)._material != base
    assert keys.stretch_key("k", SALT, keys.ScryptParams(n=2**11, r=8, p=1))._material != base


def test_stretched_derivation_is_separate_from_the_raw_one():
    sk = keys.stretch_key("k", SALT, FAST)
    assert keys.derive(sk, "signs", salt=SALT) != keys.derive("k", "signs", salt=SALT)
    assert keys.key_check(sk, SALT) != keys.key_check("k", SALT)
    assert keys.verify_key(sk, SALT, keys.key_check(sk, SALT))
    assert not keys.verify_key(keys.stretch_key("l", SALT, FAST), SALT, keys.key_check(sk, SALT))
    # the stretched key's own material is not the derivation's output either
    assert keys.derive(sk, "signs", salt=SALT) != sk._material


def test_cache_computes_once_per_key_salt_and_parameters(monkeypatch):
    calls = []
    real = keys.hashlib.scrypt
    monkeypatch.setattr(keys.hashlib, "scrypt", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    keys.clear_stretch_cache()
    a = keys.stretch_key("cache key", SALT, FAST)
    b = keys.stretch_key("cache key", SALT, FAST)
    assert a._material == b._material and len(calls) == 1
    keys.stretch_key("cache key", bytes(16), FAST)
    keys.stretch_key("other key", SALT, FAST)
    assert len(calls) == 3
    assert all(b"cache key" not in slot[0] for slot in keys._cache)  # the cache holds digests, never the key
    keys.clear_stretch_cache()
    keys.stretch_key("cache key", SALT, FAST)
    assert len(calls) == 4


def test_a_stretched_key_passes_through_only_for_its_own_salt_and_parameters():
    sk = keys.stretch_key("k", SALT, FAST)
    assert keys.stretch_key(sk, SALT, FAST) is sk
    with pytest.raises(ValueError, match="another salt or parameters"):
        keys.stretch_key(sk, bytes(16), FAST)
    with pytest.raises(ValueError, match="another salt or parameters"):
        keys.stretch_key(sk, SALT, keys.DEFAULT_KDF)


@pytest.mark.parametrize("n, r, p, match", [
    (1000, 8, 1, "power of 2"), (1, 8, 1, "power of 2"), (2**21, 1, 1, "n must be"), (2**10, 0, 1, "r must be"),
    (2**10, 8, 17, "p must be"), (2**20, 8, 1, "more than"), (2.0**10, 8, 1, "n must be"), (True, 8, 1, "n must be"),
])
def test_bad_parameters_are_refused(n, r, p, match):
    with pytest.raises(ValueError, match=match):
        keys.ScryptParams(n, r, p)


@pytest.mark.parametrize("desc", [None, "scrypt", {"name": "scrypt", "n": 1024, "r": 8},
                                  {"name": "scrypt", "n": 1024, "r": 8, "p": 1, "x": 0},
                                  {"name": "argon2id", "n": 1024, "r": 8, "p": 1}])
def test_bad_descriptions_are_refused(desc):
    with pytest.raises(ValueError, match="scrypt"):
        keys.ScryptParams.from_description(desc)
    assert keys.ScryptParams.from_description(FAST.describe()) == FAST


def test_bad_stretch_arguments():
    with pytest.raises(ValueError, match="non-empty"):
        keys.stretch_key("", SALT, FAST)
    with pytest.raises(ValueError, match="salt must be non-empty"):
        keys.stretch_key("k", b"", FAST)
    with pytest.raises(ValueError, match="salt must be bytes"):
        keys.stretch_key("k", "salt", FAST)
    with pytest.raises(ValueError, match="ScryptParams"):
        keys.stretch_key("k", SALT, {"n": 1024})


def test_trial_keys_are_distinct_and_cheap(monkeypatch):
    monkeypatch.setattr(keys.hashlib, "scrypt", lambda *a, **kw: pytest.fail("a trial key must not run scrypt"))
    a, b = keys.trial_key("1", SALT), keys.trial_key("2", SALT)
    assert a._material != b._material and a.params == keys.DEFAULT_KDF
    assert keys.stretch_key(a, SALT) is a


def test_prestretch_runs_once_in_the_background_and_stretch_key_waits_for_it(monkeypatch):
    keys.clear_stretch_cache()
    calls = []
    real = keys._scrypt

    def counted(raw, salt, params):
        calls.append(salt)
        return real(raw, salt, params)

    monkeypatch.setattr(keys, "_scrypt", counted)
    salt = b"prestretch-salt1"
    keys.prestretch("k", salt, FAST)
    keys.prestretch("k", salt, FAST)  # already under way: not started twice
    stretched = keys.stretch_key("k", salt, FAST)
    assert len(calls) == 1
    assert stretched._material == hashlib.scrypt(b"k", salt=salt, n=FAST.n, r=FAST.r, p=FAST.p, dklen=32)
    keys.stretch_key("k", salt, FAST)
    assert len(calls) == 1


def test_prestretch_errors_surface_in_stretch_key(monkeypatch):
    keys.clear_stretch_cache()

    def broken(raw, salt, params):
        raise MemoryError("scrypt out of memory")

    monkeypatch.setattr(keys, "_scrypt", broken)
    keys.prestretch("k", b"prestretch-salt2", FAST)
    with pytest.raises(MemoryError, match="out of memory"):
        keys.stretch_key("k", b"prestretch-salt2", FAST)


def test_embed_pipeline_stretches_the_key_once(monkeypatch, tmp_path):
    from meshmark.plugins import api

    keys.clear_stretch_cache()
    calls = []
    real = keys._scrypt
    monkeypatch.setattr(keys, "_scrypt", lambda raw, salt, params: calls.append(salt) or real(raw, salt, params))
    V, F = api.synthetic_mesh(level=4)
    marked = api.embed((V, F), key="one stretch", bits="01" * 16)
    assert calls == [marked.record.salt]
