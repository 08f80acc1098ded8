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
