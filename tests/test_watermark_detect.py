"""Detection statistic: closed forms, calibration under the null, power, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from meshmark.plugins.watermark import detect
from scipy.ndimage import uniform_filter1d


def test_closed_form():
    s = np.array([1.0, -1.0, 1.0, 1.0])
    d = np.array([2.0, -2.0, 2.0, 2.0])
    res = detect.correlation_statistic(s, d)
    assert res.z == pytest.approx(8.0 / math.sqrt(16.0))  # = 2
    assert res.p_value == pytest.approx(0.022750131948179195)
    assert res.log10_p == pytest.approx(math.log10(0.022750131948179195))
    assert res.log10_p_bound == pytest.approx(math.log10(0.022750131948179195 * detect.PINELIS_CONSTANT))
    assert res.n == 4
    z, p, *_ = detect.correlation_statistic(s, -d)
    assert z == pytest.approx(-2.0) and p == pytest.approx(1 - 0.022750131948179195)
    w = np.array([1.0, 1.0, 0.0, 0.0])
    assert detect.correlation_statistic(s, d, w).z == pytest.approx(4.0 / math.sqrt(8.0))


def test_scale_invariance():
    rng = np.random.default_rng(0)
    s = rng.choice([-1.0, 1.0], 500)
    d = rng.standard_normal(500) + 0.2 * s
    a = detect.correlation_statistic(s, d)
    b = detect.correlation_statistic(s, 1e-12 * d, np.full(500, 1e9))
    assert a.z == pytest.approx(b.z)


def test_degenerate_inputs_give_p_one():
    for s, d in ((np.zeros(0), np.zeros(0)), (np.ones(5), np.zeros(5)), (np.zeros(5), np.ones(5))):
        res = detect.correlation_statistic(s, d)
        assert (res.z, res.p_value, res.log10_p, res.n) == (0.0, 1.0, 0.0, 0)
    assert not detect.decide(1.0)


def test_tiny_p_values_do_not_underflow():
    n = 20_000
    rng = np.random.default_rng(1)
    s = rng.choice([-1.0, 1.0], n)
    res = detect.correlation_statistic(s, s * 1.0 + 0.1 * rng.standard_normal(n))
    assert res.z > 100
    assert res.p_value == 0.0 or res.p_value < 1e-300
    assert np.isfinite(res.log10_p) and res.log10_p < -1000
    assert detect.decide(res.p_value)


def test_validation():
    with pytest.raises(ValueError, match="1-D"):
        detect.correlation_statistic(np.ones((2, 2)), np.ones((2, 2)))
    with pytest.raises(ValueError, match="3 entries"):
        detect.correlation_statistic(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match="3 entries"):
        detect.correlation_statistic(np.ones(3), np.ones(3), np.ones(2))
    with pytest.raises(ValueError, match="finite"):
        detect.correlation_statistic(np.ones(3), np.array([1.0, np.nan, 1.0]))
    with pytest.raises(ValueError, match="threshold"):
        detect.decide(0.5, 0.0)
    with pytest.raises(ValueError, match="threshold"):
        detect.decide(0.5, 1.5)
    with pytest.raises(ValueError, match="p_value"):
        detect.decide(float("nan"))
    with pytest.raises(ValueError, match="equal length"):
        detect.bit_error_rate([0, 1], [0])


def test_decide_and_threshold():
    assert detect.DEFAULT_THRESHOLD == 1e-6
    assert detect.decide(1e-7) and not detect.decide(1e-6) and not detect.decide(0.3)
    assert detect.decide(0.009, 0.01)


def _null_trials(measurements: np.ndarray, rng) -> np.ndarray:
    """p-values of many independent sign draws against the given measurements, vectorized."""
    trials, n = measurements.shape
    signs = rng.choice([-1.0, 1.0], (trials, n))
    terms = signs * measurements
    z = terms.sum(1) / np.sqrt((terms**2).sum(1))
    ps = np.array([detect.correlation_statistic(signs[i], measurements[i]).p_value for i in range(5)])
    from scipy.special import ndtr

    assert np.allclose(ps, ndtr(-z[:5]))  # the vectorized form is the function's
    return ndtr(-z)


@pytest.mark.parametrize("kind", ["gaussian", "student_t3_correlated", "laplace_heteroscedastic"])
def test_calibration_under_the_null(kind):
    rng = np.random.default_rng({"gaussian": 10, "student_t3_correlated": 21, "laplace_heteroscedastic": 12}[kind])
    trials, n = 2000, 1500
    if kind == "gaussian":
        d = rng.standard_normal((trials, n))
    elif kind == "student_t3_correlated":
        d = uniform_filter1d(rng.standard_t(3, (trials, n)), size=15, axis=1) + 0.5  # biased, correlated
    else:
        scale = np.exp(2.0 * uniform_filter1d(rng.standard_normal((trials, n)), 25, axis=1))
        d = rng.laplace(size=(trials, n)) * scale
    p = _null_trials(d, rng)
    assert 0.005 <= np.mean(p < 0.01) <= 0.02
    assert 0.03 <= np.mean(p < 0.05) <= 0.07
    assert np.sum(p < 1e-6) == 0


def test_wrong_key_signs_against_a_marked_measurement():
    # measurements that carry one key's signs look like noise to another key's signs
    rng = np.random.default_rng(13)
    n = 4000
    true = rng.choice([-1.0, 1.0], n)
    d = 0.2 * true + rng.standard_normal(n)
    wrong = rng.choice([-1.0, 1.0], (2000, n))
    terms = wrong * d
    z = terms.sum(1) / np.sqrt((terms**2).sum(1))
    assert 0.005 <= np.mean(z > 2.326) <= 0.02
    assert np.max(z) < 4.75  # p = 1e-6


def test_power_with_a_planted_signal():
    rng = np.random.default_rng(14)
    n = 2000
    s = rng.choice([-1.0, 1.0], n)
    gain = rng.uniform(0.2, 1.0, n)
    d = 0.4 * gain * s + rng.standard_t(4, n)  # per-chip amplitude SNR ≈ -15 dB
    res = detect.correlation_statistic(s, d, gain)
    assert res.z > 5 and res.p_value < 1e-6 and detect.decide(res.p_value)
    assert res.log10_p_bound >= res.log10_p
    unweighted = detect.correlation_statistic(s, d)
    assert res.z > unweighted.z - 1.0  # weighting by gain does not hurt


def test_bit_error_rate():
    assert detect.bit_error_rate([0, 1, 1, 0], [0, 1, 0, 1]) == 0.5
    assert detect.bit_error_rate([], []) == 0.0
