"""CRC, convolutional code and soft Viterbi, and the Code abstraction."""

from __future__ import annotations

import time

import numpy as np
import pytest
from meshmark.plugins.watermark import ecc


def _bytes_bits(data: bytes) -> np.ndarray:
    return np.unpackbits(np.frombuffer(data, dtype=np.uint8))


def test_crc_check_values():
    bits = _bytes_bits(b"123456789")
    assert ecc.crc16(bits) == 0x29B1
    assert ecc.crc32(bits) == 0xFC891918
    assert ecc.crc16(np.zeros(0, np.uint8)) == 0xFFFF


def test_append_and_check_crc_detect_any_single_error():
    rng = np.random.default_rng(1)
    bits = rng.integers(0, 2, 77).astype(np.uint8)  # not a whole number of bytes
    for width in (16, 32):
        coded = ecc.append_crc(bits, width)
        assert coded.size == 77 + width and np.array_equal(coded[:77], bits)
        assert ecc.check_crc(coded, width)
        for i in range(coded.size):
            bad = coded.copy()
            bad[i] ^= 1
            assert not ecc.check_crc(bad, width)


def test_crc_validation():
    with pytest.raises(ValueError, match="16 or 32"):
        ecc.append_crc([0, 1], 8)
    with pytest.raises(ValueError, match="at least 16"):
        ecc.check_crc([0, 1, 1], 16)
    with pytest.raises(ValueError, match="only 0 and 1.*position 2"):
        ecc.crc16([0, 1, 2])
    with pytest.raises(ValueError, match="1-D"):
        ecc.crc16(np.zeros((2, 2)))


def test_conv_encode_closed_form():
    # a single 1 followed by zeros gives the generators' impulse responses
    coded = ecc.conv_encode([1])
    assert coded.size == 2 * (1 + 6)
    g0 = [(0o133 >> (6 - k)) & 1 for k in range(7)]
    g1 = [(0o171 >> (6 - k)) & 1 for k in range(7)]
    assert coded[0::2].tolist() == g0 and coded[1::2].tolist() == g1
    assert ecc.conv_encode([0, 0, 0]).sum() == 0
    # linearity over GF(2)
    rng = np.random.default_rng(2)
    a, b = rng.integers(0, 2, (2, 50))
    assert np.array_equal(ecc.conv_encode(a ^ b), ecc.conv_encode(a) ^ ecc.conv_encode(b))


def _llr(coded):
    return 1.0 - 2.0 * coded.astype(np.float64)


def test_viterbi_round_trip_without_noise():
    rng = np.random.default_rng(3)
    for n in (0, 1, 7, 256):
        bits = rng.integers(0, 2, n).astype(np.uint8)
        assert np.array_equal(ecc.viterbi_decode(_llr(ecc.conv_encode(bits)), n), bits)


def test_viterbi_corrects_hard_errors_at_5_percent():
    rng = np.random.default_rng(4)
    bits = rng.integers(0, 2, 256).astype(np.uint8)
    coded = ecc.conv_encode(bits)
    for trial in range(5):
        flips = rng.random(coded.size) < 0.05
        received = coded ^ flips
        decoded = ecc.viterbi_decode(_llr(received), 256)
        assert flips.sum() > 10
        assert np.array_equal(decoded, bits), trial


def test_viterbi_soft_awgn_moderate_snr():
    rng = np.random.default_rng(5)
    bits = rng.integers(0, 2, 256).astype(np.uint8)
    x = _llr(ecc.conv_encode(bits))
    sigma = 0.7  # Eb/N0 ≈ 4.1 dB at rate 1/2; raw BER ≈ 7.7 %
    for _ in range(5):
        y = x + sigma * rng.standard_normal(x.size)
        assert np.mean((y < 0) != (x < 0)) > 0.05
        assert np.array_equal(ecc.viterbi_decode(y, 256), bits)


def test_viterbi_erasures():
    rng = np.random.default_rng(6)
    bits = rng.integers(0, 2, 256).astype(np.uint8)
    y = _llr(ecc.conv_encode(bits))
    y[rng.random(y.size) < 0.3] = 0.0  # 30 % erased
    assert np.array_equal(ecc.viterbi_decode(y, 256), bits)
    # a burst of erasures shorter than the free distance's span is bridged too
    y = _llr(ecc.conv_encode(bits))
    y[100:106] = 0.0
    assert np.array_equal(ecc.viterbi_decode(y, 256), bits)


def test_viterbi_validation():
    with pytest.raises(ValueError, match="shape"):
        ecc.viterbi_decode(np.zeros(10), 10)
    with pytest.raises(ValueError, match="finite"):
        ecc.viterbi_decode(np.full(14, np.nan), 1)
    with pytest.raises(ValueError, match="n_bits"):
        ecc.viterbi_decode(np.zeros(12), -1)


def test_viterbi_16k_bits_is_fast():
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2, 16_384).astype(np.uint8)
    y = _llr(ecc.conv_encode(bits)) + 0.5 * rng.standard_normal(2 * (16_384 + 6))
    t0 = time.perf_counter()
    decoded = ecc.viterbi_decode(y, 16_384)
    elapsed = time.perf_counter() - t0
    assert np.array_equal(decoded, bits)
    assert elapsed < 5.0  # sanity guard only; figures live in benchmarks


@pytest.mark.parametrize("kind", ["none", "conv", "conv+rep"])
def test_code_round_trip(kind):
    rng = np.random.default_rng(8)
    code = ecc.make_code(kind, 256, slots=1500 if kind == "conv+rep" else None)
    bits = rng.integers(0, 2, 256).astype(np.uint8)
    coded = code.encode(bits)
    assert coded.shape == (code.n_coded,) and coded.dtype == np.uint8
    decoded, ok = code.decode(_llr(coded))
    assert np.array_equal(decoded, bits)
    assert ok is (None if kind == "none" else True)
    rebuilt = ecc.code_from_description(code.describe())
    assert rebuilt == code


def test_code_sizes():
    assert ecc.make_code("none", 100).n_coded == 100
    assert ecc.make_code("conv", 100).n_coded == 2 * (100 + 16 + 6)
    assert ecc.make_code("conv", 100, crc_width=32).n_coded == 2 * (100 + 32 + 6)
    assert ecc.make_code("conv+rep", 100, slots=1000).n_coded == 1000


def test_code_crc_flags_a_wrong_decode():
    rng = np.random.default_rng(9)
    code = ecc.make_code("conv", 64)
    bits = rng.integers(0, 2, 64).astype(np.uint8)
    noise = rng.standard_normal(code.n_coded) * 3.0  # hopeless channel
    decoded, ok = code.decode(_llr(code.encode(bits)) + noise)
    assert not np.array_equal(decoded, bits) and ok is False
    _, ok = code.decode(rng.standard_normal(code.n_coded))  # pure noise
    assert ok is False


def test_repetition_combines_soft_values():
    rng = np.random.default_rng(10)
    code = ecc.make_code("conv+rep", 256, slots=4 * 2 * (256 + 16 + 6))
    bits = rng.integers(0, 2, 256).astype(np.uint8)
    x = _llr(code.encode(bits))
    y = x + 1.3 * rng.standard_normal(x.size)  # too noisy without the 4 repeats
    decoded, ok = code.decode(y)
    assert ok and np.array_equal(decoded, bits)
    plain = ecc.make_code("conv", 256)
    _, ok_plain = plain.decode(y[: plain.n_coded])
    assert ok_plain is False


def test_auto_choice_and_capacity():
    assert ecc.make_code("auto", 256).kind == "conv"
    assert ecc.make_code("auto", 256, 10_000).kind == "conv"
    assert ecc.make_code("auto", 256, 10_000, slots=2000).kind == "conv+rep"
    assert ecc.make_code("auto", 256, 11_120, chips_per_bit=20).kind == "conv"
    small = ecc.make_code("auto", 256, 600)
    assert small.kind == "conv" and small.crc_width == 16
    with pytest.raises(ecc.CapacityError):
        ecc.make_code("conv+rep", 256, slots=100)
    assert ecc.make_code("auto", 256, slots=556).kind == "conv"
    assert ecc.make_code("none", 256, slots=300).n_coded == 256
    with pytest.raises(ecc.CapacityError, match="needs 556 slots"):
        ecc.make_code("conv", 256, slots=555)
    with pytest.raises(ecc.CapacityError) as info:
        ecc.make_code("none", 256, 200)
    assert (info.value.asked, info.value.available) == (256, 200)


@pytest.mark.parametrize("args, kwargs, asked, available", [
    # 556 coded bits x 20 chips = 11,120 > 10,000 (the raw 256 x 20 = 5,120 would fit: not taken)
    ((256, 10_000), {"chips_per_bit": 20}, 11_120, 10_000),
    ((256, 400), {}, 556, 400),
    ((256, 200), {}, 556, 200),
    ((256,), {"slots": 555}, 556, 555),
    ((256,), {"slots": 255}, 556, 255),
])
def test_auto_never_drops_the_crc(args, kwargs, asked, available):
    """Regression (issue 13): 'auto' fell back to the raw bits, without CRC, when the capacity was short."""
    with pytest.raises(ecc.CapacityError) as info:
        ecc.make_code("auto", *args, **kwargs)
    assert (info.value.asked, info.value.available) == (asked, available)
    msg = str(info.value)
    assert "CRC-16" in msg and "256 bits" in msg and str(available) in msg


def test_code_validation():
    with pytest.raises(ValueError, match="kind"):
        ecc.make_code("turbo", 10)
    with pytest.raises(ValueError, match="at least 1"):
        ecc.make_code("conv", 0)
    with pytest.raises(ValueError, match="crc_width"):
        ecc.make_code("conv", 10, crc_width=8)
    with pytest.raises(ValueError, match="slots"):
        ecc.make_code("conv+rep", 10)
    code = ecc.make_code("conv", 10)
    with pytest.raises(ValueError, match="10 payload bits"):
        code.encode([0, 1])
    with pytest.raises(ValueError, match="shape"):
        code.decode(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        code.decode(np.full(code.n_coded, np.inf))
    with pytest.raises(ValueError, match="n_coded"):
        ecc.code_from_description({**code.describe(), "n_coded": 5})
    with pytest.raises(ValueError, match="lacks field"):
        ecc.code_from_description({"kind": "conv"})
    with pytest.raises(ValueError, match="unknown code kind"):
        ecc.code_from_description({"kind": "x", "n_payload": 1, "n_coded": 1})
