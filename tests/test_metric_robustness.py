"""BER (eq. 4.2), survival rate (eq. 4.3), detection p-value and the metric.ber stage."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from meshmark.plugins.metric import bit_error_rate, bit_errors, detection_p_value, survival_rate
from meshmark.plugins.metric.stages import ber
from scipy.stats import binom


def test_ber_known_arrays():
    a = [1, 0, 1, 1, 0, 0, 1, 0]
    b = [1, 1, 1, 0, 0, 0, 1, 0]
    assert bit_errors(a, b) == 2
    assert bit_error_rate(a, b) == 0.25
    assert survival_rate(a, b) == 0.75
    assert bit_error_rate(a, a) == 0.0
    assert bit_error_rate(a, 1 - np.array(a)) == 1.0


def test_ber_accepts_bools_and_counts_erasures_as_errors():
    a = np.array([True, False, True, False])
    b = np.array([1, -1, -1, 0])
    assert bit_errors(a, b) == 2
    assert bit_error_rate(a, b) == 0.5


def test_ber_length_mismatch_raises():
    with pytest.raises(ValueError, match="same length"):
        bit_error_rate([0, 1, 1], [0, 1])


def test_ber_rejects_non_bits_and_empty():
    with pytest.raises(ValueError, match="bits_in"):
        bit_error_rate([0, 2, 1], [0, 1, 1])
    with pytest.raises(ValueError, match="bits_in"):
        bit_error_rate([0, -1, 1], [0, 1, 1])  # erasures only in the extracted bits
    with pytest.raises(ValueError, match="bits_out"):
        bit_error_rate([0, 1], [0, 0.5])
    with pytest.raises(ValueError, match="1-D"):
        bit_error_rate([[0, 1]], [[0, 1]])
    with pytest.raises(ValueError, match="at least one bit"):
        bit_error_rate([], [])


def test_random_bits_ber_near_half():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 2, 20000)
    b = rng.integers(0, 2, 20000)
    assert abs(bit_error_rate(a, b) - 0.5) < 0.02


def test_detection_p_value_closed_form():
    assert detection_p_value(0, 4) == pytest.approx(1 / 16)
    assert detection_p_value(4, 4) == 1.0
    assert detection_p_value(1, 4) == pytest.approx(5 / 16)
    for n, e in [(64, 10), (256, 100), (1000, 480)]:
        assert detection_p_value(e, n) == pytest.approx(binom.sf(n - e - 1, n, 0.5), rel=1e-9)


def test_detection_p_value_validates():
    with pytest.raises(ValueError, match="bits must be"):
        detection_p_value(0, 0)
    with pytest.raises(ValueError, match="bit_errors"):
        detection_p_value(5, 4)


def test_ber_stage_duck_typed_and_dict():
    item = SimpleNamespace(bits_in=np.array([1, 0, 1, 1] * 16), bits_out=np.array([1, 0, 1, -1] * 16))
    row = ber(item)
    assert row["bits"] == 64 and row["bit_errors"] == 16 and row["erased"] == 16
    assert row["ber"] == 0.25 and row["survival_rate"] == 0.75
    assert row["detected"] is True and 0 < row["p_value"] < 1e-3
    row2 = ber({"bits_in": [1, 0], "bits_out": [0, 1]})
    assert row2["ber"] == 1.0 and row2["detected"] is False
    assert all(isinstance(v, (int, float, bool)) for v in row.values())


def test_ber_stage_needs_bits():
    with pytest.raises(ValueError, match="bits_in and bits_out"):
        ber(SimpleNamespace(bits_in=[1, 0]))
