"""The spread embedder's carrier plan: gains, amplitudes and weights (issue 12: no experiment switches)."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.flow import StageContext
from meshmark.plugins import api
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.watermark import spread
from meshmark.plugins.watermark.channel import Channel


@pytest.fixture(scope="module")
def sampled():
    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.wavelet.stages import analyze_butterfly_lifting

    ctx = StageContext(node="t")
    prepared = prepare(Mesh(*api.synthetic_mesh(level=4)), context=ctx)
    coefficients = analyze_butterfly_lifting(sample(sphere_cmcf(prepared.mesh, context=ctx)))
    return coefficients.transform, Channel.from_sampling(coefficients.sampling)


def test_band_gains_measure_only_what_the_plan_uses(sampled):
    """Regression: band_gains also ran the adjoint synthesis for an unused matched-filter gain."""
    transform, channel = sampled
    gains = spread.band_gains(transform, channel)
    assert [g["name"] for g in gains] == [b.name for b in transform.bands]
    for g in gains:
        assert set(g) == {"name", "kind", "level", "size", "gain", "energy"}
        assert 0.0 < g["gain"] <= 1.2 and g["energy"] > 0
    assert not any(hasattr(spread, name) for name in ("ENERGY", "READ", "adjoint_synthesis"))


def test_plan_amplitude_is_gain_over_root_energy(sampled):
    transform, channel = sampled
    gains = spread.band_gains(transform, channel)
    plan = spread.plan_carriers(transform, channel, min_gain=0.05, gains=gains)
    band = spread.band_index(plan)
    used = [g for g in gains if g["gain"] >= 0.05]
    assert plan.size == sum(g["size"] for g in used)
    for j, g in enumerate(used):
        assert np.allclose(plan.amplitude[band == j], g["gain"] / np.sqrt(g["energy"]), rtol=1e-15)
        assert np.all(plan.weight[band == j] == g["gain"])
    with pytest.raises(ValueError, match="no band .* survives.*min_gain"):
        spread.plan_carriers(transform, channel, min_gain=10.0, gains=gains)


def _keyed_layout(plan, n_channel=40, seed=5):
    from meshmark.plugins.watermark import keys

    key = keys.stretch_key("matched-test", b"0123456789abcdef")
    layout = spread.chip_layout(key, b"0123456789abcdef", plan.size, n_channel, 0.125)
    bits = np.random.default_rng(seed).integers(0, 2, n_channel).astype(np.uint8)
    return layout, bits


def _correlation_per_energy(transform, channel, plan, layout, bits, disp):
    """``Σ_k c_k r_k / rms(u)``: what extraction's correlations gain per unit of area-weighted distortion."""
    antipodal = 1.0 - 2.0 * bits
    chips = plan.amplitude * layout.signs * np.where(layout.pilot, 1.0, antipodal[np.maximum(layout.slot, 0)])
    read = spread.chip_values(transform, plan, channel.read_back(disp))
    return float(np.dot(chips, read) / channel.rms(disp))


def test_matched_displacement_beats_synthesis_per_unit_distortion(sampled):
    """The adjoint of the read-out gives the correlations more per unit of area-weighted energy."""
    transform, channel = sampled
    plan = spread.plan_carriers(transform, channel, min_gain=0.15)
    layout, bits = _keyed_layout(plan)
    assert spread.supports_matched(transform, channel)
    matched = spread.matched_displacement(transform, channel, plan, layout, bits)
    synthesized = channel.displacement(spread.synthesize_field(transform, plan, layout, bits))
    assert matched.shape == synthesized.shape == (channel.areas.size, 3)
    gain = (_correlation_per_energy(transform, channel, plan, layout, bits, matched)
            / _correlation_per_energy(transform, channel, plan, layout, bits, synthesized))
    assert gain > 1.2


def test_measured_weights_are_the_bands_read_back_gain(sampled):
    transform, channel = sampled
    plan = spread.plan_carriers(transform, channel, min_gain=0.15)
    layout, bits = _keyed_layout(plan)
    disp = spread.matched_displacement(transform, channel, plan, layout, bits)
    w = spread.measured_weights(transform, channel, plan, layout, bits, disp)
    band = spread.band_index(plan)
    assert w.shape == plan.weight.shape and np.all(w > 0) and w.max() == 1.0
    for j in np.unique(band):
        assert np.ptp(w[band == j]) == 0.0  # one weight per band
    # the unattacked read-back decodes every channel bit with the measured weights
    values = spread.chip_values(transform, plan, channel.read_back(disp))
    matched_plan = spread.CarrierPlan(plan.index, plan.amplitude, w, plan.bands)
    weights = spread.combining_weights(values, matched_plan, band)
    soft = spread.soft_bits(values, matched_plan, layout, weights)
    assert np.array_equal((soft < 0).astype(np.uint8), bits)


def test_matched_embedding_reads_back_better_under_noise(sampled):
    """Regression (issue 13): on the sphere the default embedding is the matched one, and under
    uniform noise its channel bit error rate is below the synthesized, refined chips'."""
    import dataclasses

    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.watermark import embed as E
    from meshmark.plugins.watermark import extract as X
    from meshmark.plugins.watermark.payload import Payload
    from meshmark.plugins.wavelet.stages import analyze_butterfly_lifting

    ctx = StageContext(node="t")
    prepared = prepare(Mesh(*api.synthetic_mesh(level=4)), context=ctx)
    coefficients = analyze_butterfly_lifting(sample(sphere_cmcf(prepared.mesh, context=ctx)))
    sampling, transform = coefficients.sampling, coefficients.transform
    payload = Payload.from_text("ACME-042")
    assert E.EmbedSettings().embedding == "matched"
    ber = {}
    for kind in ("matched", "synthesis"):
        settings = dataclasses.replace(E.EmbedSettings(), embedding=kind)
        disp, record, report = E.embed_spread(sampling, transform, payload, "k", settings)
        assert report["embedding"] == kind
        assert abs(report["rms_rel"] - settings.target_rms) < 1e-9  # the same distortion budget
        Vm = sampling.V + disp
        diag = float(np.linalg.norm(Vm.max(0) - Vm.min(0)))
        errors = []
        for seed in range(3):
            noisy = Vm + np.random.default_rng(seed).uniform(-1e-3 * diag, 1e-3 * diag, size=Vm.shape)
            _, _, _, soft, code = X.decode_reading(X.read_suspect(noisy, sampling.F, record), record, "k")
            errors.append(np.mean((soft[:code.n_coded] < 0) != code.encode(payload.bits).astype(bool)))
        ber[kind] = float(np.mean(errors))
    assert ber["matched"] < 0.85 * ber["synthesis"], ber
    with pytest.raises(ValueError, match="embedding must be"):
        E.embed_spread(sampling, transform, payload, "k", dataclasses.replace(E.EmbedSettings(), embedding="adjoint"))
