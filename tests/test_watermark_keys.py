"""Key derivation: HKDF vectors, determinism, independence of keys and purposes, key checks."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.watermark import keys


def test_hkdf_matches_rfc5869_test_case_1():
    ikm = bytes.fromhex("0b" * 22)
    salt = bytes.fromhex("000102030405060708090a0b0c")
    info = bytes.fromhex("f0f1f2f3f4f5f6f7f8f9")
    okm = keys.hkdf_sha256(ikm, salt, info, 42)
    assert okm.hex() == (
        "3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf34007208d5b887185865")


def test_hkdf_rfc5869_test_case_3_empty_salt_info():
    okm = keys.hkdf_sha256(bytes.fromhex("0b" * 22), b"", b"", 42)
    assert okm.hex() == (
        "8da4e775a563c18f715f802a063c5a31b8a11f5c5ee1879ec3454e5f3c738d2d9d201395faa4b61a96c8")


def test_derive_is_deterministic_and_sized():
    a = keys.derive("k3y", "select")
    assert a == keys.derive("k3y", "select") and len(a) == 32
    long = keys.derive("k3y", "select", 100)
    assert len(long) == 100 and long[:32] == a  # HKDF-expand prefix property
    assert keys.derive(b"k3y", "select") == a  # str is UTF-8


def test_purposes_salts_and_keys_separate_domains():
    outs = {keys.derive("k", p) for p in ("select", "signs", "interleave", "pilot")}
    outs.add(keys.derive("k", "select", salt=b"\x01" * 16))
    outs.add(keys.derive("l", "select"))
    assert len(outs) == 6


@pytest.mark.parametrize("bad", ["", b""])
def test_empty_key_is_refused(bad):
    with pytest.raises(ValueError, match="non-empty"):
        keys.derive(bad, "select")
    with pytest.raises(ValueError, match="non-empty"):
        keys.keyed_signs(bad, "signs", 4)
    with pytest.raises(ValueError, match="non-empty"):
        keys.key_check(bad, b"salt")


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="str or bytes"):
        keys.derive(1234, "select")
    with pytest.raises(ValueError, match="purpose"):
        keys.derive("k", "")
    with pytest.raises(ValueError, match="nbytes"):
        keys.derive("k", "select", 0)
    with pytest.raises(ValueError, match="nbytes"):
        keys.derive("k", "select", 255 * 32 + 1)
    with pytest.raises(ValueError, match="n must be"):
        keys.keyed_permutation("k", "select", -1)
    with pytest.raises(ValueError, match="salt"):
        keys.key_check("k", "not-bytes")


def test_permutation_and_signs_deterministic_and_valid():
    p = keys.keyed_permutation("secret", "select", 1000)
    assert p.dtype == np.int64 and np.array_equal(np.sort(p), np.arange(1000))
    assert np.array_equal(p, keys.keyed_permutation("secret", "select", 1000))
    s = keys.keyed_signs("secret", "signs", 5000)
    assert s.dtype == np.float64 and set(np.unique(s)) == {-1.0, 1.0}
    assert abs(s.mean()) < 0.06
    assert np.array_equal(s, keys.keyed_signs("secret", "signs", 5000))
    r1 = keys.keyed_rng("secret", "x").random(8)
    assert np.array_equal(r1, keys.keyed_rng("secret", "x").random(8))


def test_keys_one_character_apart_give_unrelated_selections():
    n, k = 100_000, 1000
    a = keys.keyed_permutation("correct horse battery staple", "select", n)[:k]
    b = keys.keyed_permutation("correct horse battery stapla", "select", n)[:k]
    overlap = np.intersect1d(a, b).size
    # hypergeometric: mean k*k/n = 10, sd ≈ 3.1
    assert overlap <= 30
    sa = keys.keyed_signs("correct horse battery staple", "signs", 20_000)
    sb = keys.keyed_signs("correct horse battery stapla", "signs", 20_000)
    agreement = np.mean(sa == sb)
    assert 0.48 < agreement < 0.52  # sd 0.0035
    # the same key with another purpose is unrelated too
    c = keys.keyed_permutation("correct horse battery staple", "interleave", n)[:k]
    assert np.intersect1d(a, c).size <= 30


def test_key_check_verifies_and_rejects():
    salt = keys.new_salt()
    assert len(salt) == keys.SALT_BYTES and salt != keys.new_salt()
    check = keys.key_check("my key", salt)
    assert len(check) == 64 and int(check, 16) >= 0
    assert keys.verify_key("my key", salt, check)
    assert keys.verify_key("my key", salt, check.upper())
    assert not keys.verify_key("my kez", salt, check)
    assert not keys.verify_key("my key", keys.new_salt(), check)
    assert not keys.verify_key("my key", salt, "zz" * 32)
    with pytest.raises(ValueError, match="hex str"):
        keys.verify_key("my key", salt, None)


def test_deterministic_salt_from_material():
    assert keys.new_salt(b"content") == keys.new_salt(b"content")
    assert keys.new_salt(b"content") != keys.new_salt(b"other")
    with pytest.raises(ValueError, match="seed_material"):
        keys.new_salt("text")


def test_key_never_appears_in_reprs():
    key = "Sup3rSecretWatermarkKey!"
    salt = keys.new_salt(b"x")
    outputs = [
        keys.derive(key, "select"),
        keys.derive(key, "select", 200),
        keys.keyed_rng(key, "select"),
        keys.keyed_rng(key, "select").bit_generator,
        keys.keyed_rng(key, "select").bit_generator.seed_seq,
        keys.keyed_rng(key, "select").bit_generator.state,
        keys.keyed_permutation(key, "select", 50),
        keys.keyed_signs(key, "signs", 50),
        keys.key_check(key, salt),
    ]
    for out in outputs:
        text = repr(out) + str(out)
        assert key not in text
        assert key.encode().hex() not in text
    for out in outputs[:2]:
        assert key.encode() not in out
    # error messages do not echo the key either
    with pytest.raises(ValueError) as info:
        keys.derive(key, "")
    assert key not in str(info.value)


def test_golden_values_pin_the_derivation():
    # Stored marks depend on these streams: a change here breaks reading old records.
    key = "meshmark-test-key"
    assert keys.derive(key, "select").hex() == (
        "1461485f163e53d21cdf1bb69e60843d09b1ee8a1a2a392757c29897cac3f78c")
    assert keys.key_check(key, bytes(range(16))) == (
        "40e92d0fa5c93672d4bda750d2d3e5b4ddcbf756ef0c54a26258a1bdd7daab5b")
    assert keys.keyed_permutation(key, "select", 10).tolist() == [2, 0, 3, 4, 7, 9, 1, 5, 8, 6]
    assert keys.keyed_signs(key, "signs", 16).astype(int).tolist() == [
        -1, -1, -1, 1, -1, 1, -1, -1, -1, -1, 1, -1, -1, 1, -1, 1]
    assert np.allclose(keys.keyed_uniform(key, "pilot", 3), [0.32784514561809, 0.05910628655808481,
                                                            0.10967434551265687], rtol=0, atol=1e-15)


def test_keyed_uniform_is_uniform():
    u = keys.keyed_uniform("k", "u", 20_000)
    assert u.dtype == np.float64 and u.min() >= 0.0 and u.max() < 1.0
    counts = np.histogram(u, bins=10, range=(0, 1))[0]
    assert counts.min() > 1800 and counts.max() < 2200
    assert keys.keyed_uniform("k", "u", 0).shape == (0,)
