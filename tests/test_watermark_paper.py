"""The ``paper`` embedder: keyed, calibrated detection (issue 15 item 8) and its bit error rate."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.flow import StageContext
from meshmark.plugins import api
from meshmark.plugins.attack import noise
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.watermark.embed import WatermarkRecord, transform_for_record
from meshmark.plugins.watermark.extract import decode_reading, extract_marks, null_trial_key, read_suspect
from scipy.stats import kstest

KEY = "a long and secret test key 4711"
BITS = "".join(map(str, np.random.default_rng(7).integers(0, 2, 64)))


@pytest.fixture(scope="module")
def shape():
    return api.synthetic_mesh(level=5)


def embed_paper_bits(V, F, bits: str):
    """The paper embedder on (V, F) as the embedders pipeline runs it (CMCF map, Butterfly wavelets)."""
    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.watermark.stages import PayloadSpec, embed_paper
    from meshmark.plugins.wavelet.stages import analyze_butterfly

    ctx = StageContext(node="t")
    prepared = prepare(Mesh(V, F), context=ctx)
    coeffs = analyze_butterfly(sample(sphere_cmcf(prepared.mesh, context=ctx)))
    return embed_paper(coeffs, prepared, PayloadSpec("bits", bits=bits), key=KEY)


@pytest.fixture(scope="module")
def paper_marked(shape):
    return embed_paper_bits(*shape, BITS)


def test_round_trip_reports_ber_and_detects(paper_marked):
    m = paper_marked
    found = extract_marks(m.mesh.V, m.mesh.F, m.record, KEY, bits_in=m.payload.bits)
    s = found.summary()
    assert found.detected and s["ber"] == 0.0 and s["bit_errors"] == 0
    assert "slot" not in m.record.arrays  # no part of the keyed layout is in the record
    noisy = noise.uniform_noise(m.mesh.V, m.mesh.F, 0.0005, seed=3)
    assert extract_marks(*noisy, m.record, KEY, bits_in=m.payload.bits).summary()["ber"] < 0.1


def test_unmarked_mesh_with_noise_is_not_detected(shape, paper_marked):
    """Regression: the paper detector correlated the bits decoded from the measurements with the
    same measurements, so an unmarked mesh plus 0.05 % noise was 'detected' (p = 4e-9 on the bunny)."""
    for seed in range(5):
        V, F = noise.uniform_noise(*shape, 0.0005, seed=seed)
        found = extract_marks(V, F, paper_marked.record, KEY)
        assert not found.detected and found.p_value > 1e-4


def test_wrong_key_on_the_marked_mesh_is_not_detected(paper_marked):
    m = paper_marked
    reading = read_suspect(m.mesh.V, m.mesh.F, m.record)
    right = decode_reading(reading, m.record, KEY)[0]
    wrong = decode_reading(reading, m.record, KEY + "x")[0]
    assert right.log10_p < -6 and wrong.log10_p > -4


def test_null_trials_are_calibrated(shape, paper_marked):
    """1000 null trials: wrong keys on the marked and the unmarked mesh, the right key on noisy
    unmarked copies; no detection at 1e-6 and uniform p-values (Kolmogorov-Smirnov)."""
    m = paper_marked
    transform = transform_for_record(m.record)
    p = []
    readings = [read_suspect(m.mesh.V, m.mesh.F, m.record), read_suspect(*shape, m.record)]
    for r, reading in enumerate(readings):
        p += [decode_reading(reading, m.record, null_trial_key(m.record, f"{r}-{i}"), transform=transform)[0].p_value
              for i in range(490)]
    for seed in range(20):
        reading = read_suspect(*noise.uniform_noise(*shape, 0.0005, seed=100 + seed), m.record, host_search=False)
        p.append(decode_reading(reading, m.record, KEY, transform=transform)[0].p_value)
    p = np.array(p)
    assert p.size == 1000 and np.sum(p < 1e-6) == 0
    ks = kstest(p, "uniform")
    assert ks.statistic < 0.06 and ks.pvalue > 1e-3, ks
    assert 0.0 <= np.mean(p < 0.01) <= 0.03 and 0.02 <= np.mean(p < 0.05) <= 0.09


def test_record_of_the_old_unkeyed_paper_embedder_is_refused(paper_marked):
    m = paper_marked
    header = {k: v for k, v in m.record.header.items() if k != "pilot_fraction"}
    old = WatermarkRecord(header, {**m.record.arrays, "slot": np.zeros(m.record.header["carriers"], dtype="<i8")})
    with pytest.raises(ValueError, match="older paper embedder.*embed the mesh again"):
        extract_marks(m.mesh.V, m.mesh.F, old, KEY)


def test_payload_over_the_data_coefficients_is_refused():
    from meshmark.plugins.watermark.embed import CapacityExceeded

    with pytest.raises(CapacityExceeded, match=r"exceeds the \d+ data coefficients .* keyed pilot"):
        embed_paper_bits(*api.synthetic_mesh(level=2), "0" * 5000)
