"""Reading a smoothed suspect against the smoothed reference it matches (plugins/watermark/hosts.py)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_model, star_mesh
from meshmark.plugins import api
from meshmark.plugins.attack import noise, resurface
from meshmark.plugins.geometry import face_normals
from meshmark.plugins.io import read_mesh
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.register.stages import align_stage
from meshmark.plugins.register.trimmed import rodrigues
from meshmark.plugins.watermark import hosts
from meshmark.plugins.watermark.channel import SuspectSurface, measure_normal_displacement
from meshmark.plugins.watermark.extract import decode_reading, extract_marks, null_trial_key, read_suspect
from scipy.stats import kstest


@pytest.fixture(scope="module")
def star():
    V, F = star_mesh(seed=3, levels=4)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    P = V[F].mean(axis=1)  # one sample per face, at its centroid
    return V, F, P, face_normals(V, F), F, np.full((len(F), 3), 1.0 / 3.0), diag


def _moved(V, angle=0.01, scale=1.012, shift=(0.003, -0.002, 0.001)):
    c = V.mean(axis=0)
    return (V - c) @ (scale * rodrigues(np.array([angle, -0.5 * angle, 0.3 * angle]))).T + c + np.array(shift)


def _search_and_match(star, suspect):
    V, F, P, N, corners, bary, diag = star
    clip = 5e-3 * diag
    _, valid, C = measure_normal_displacement(P, N, suspect, F, max_distance=clip)
    tried = hosts.search_host(P, N, C, valid, V, F, corners, bary, clip)
    surface = SuspectSurface(suspect, F)
    series = {family: hosts.SmoothingSeries(V, F, family) for family in hosts.HOST_FAMILIES}
    return tried, hosts.match_host(tried, series, corners, bary, N, lambda M, T: surface.read(T, N, clip, M), clip)


def _moved_by(pose, V):
    return V @ pose[:3, :3].T + pose[:3, 3]


def test_hosts_are_the_attacks_own_smoothing(star):
    V, F = star[0], star[1]
    assert np.array_equal(dict(hosts.smoothed_hosts(V, F, (7,)))[7], noise.laplacian_smooth(V, F, 7, 0.1)[0])
    assert np.array_equal(dict(hosts.smoothed_hosts(V, F, (7,), "taubin"))[7], resurface.taubin_smooth(V, F, 7)[0])


@pytest.mark.parametrize("family,steps", [("laplacian", 30), ("taubin", 20)])
def test_match_finds_the_smoothing_despite_the_registration_error(star, family, steps):
    V, F, diag = star[0], star[1], star[-1]
    smoothed = dict(hosts.smoothed_hosts(V, F, (steps,), family))[steps]
    suspect = _moved(smoothed)
    tried, (host, pose, energy) = _search_and_match(star, suspect)
    assert host == (family, steps)
    # the refitted pose is the smoothed copy's own: what is left is far below the mark's 3e-4 of the diagonal
    assert np.sqrt(energy) < 1e-5 * diag
    assert np.abs(_moved_by(pose, suspect) - smoothed).max() < 1e-4 * diag


def test_an_unsmoothed_suspect_keeps_the_reference_and_stops_early(star):
    tried, _ = _search_and_match(star, star[0] + 0.0)
    assert min(tried)[2] == 0
    assert len(tried) <= 4 + len(hosts.HOST_SMOOTHING_STEPS) - 1  # patience: a few laplacian steps, taubin likewise
    assert [k for _, f, k in tried if f == "laplacian"] == [0, 1, 2, 3]


def test_refine_pose_undoes_a_small_similarity(star):
    V, F, P, N, _, _, diag = star
    clip = 5e-3 * diag
    moved = _moved(V)
    surface = SuspectSurface(moved, F)
    pose, energy = hosts.refine_pose(P, N, lambda M: surface.read(P, N, clip, M), clip, model="similarity")
    assert np.sqrt(energy) < 1e-6 * diag
    assert np.abs(_moved_by(pose, moved) - V).max() < 1e-5 * diag


def test_posed_reading_equals_reading_the_moved_mesh(star):
    V, F, P, N, _, _, diag = star
    pose = np.eye(4)
    pose[:3, :3] = 1.01 * rodrigues(np.array([0.02, 0.01, -0.03]))
    pose[:3, 3] = [0.01, 0.0, -0.02]
    posed = SuspectSurface(V, F).read(P, N, 5e-3 * diag, pose)
    moved = measure_normal_displacement(P, N, _moved_by(pose, V), F, max_distance=5e-3 * diag)
    for a, b in zip(posed, moved):
        assert np.allclose(a, b, atol=1e-12 * diag)


def test_regress_bands_removes_only_the_predictors_span():
    rng = np.random.default_rng(0)
    band = np.repeat([0, 1, 2], [400, 300, 10])
    G = rng.standard_normal((band.size, 3))
    mark = rng.choice([-1.0, 1.0], band.size)
    values = mark + G @ np.array([50.0, -20.0, 5.0])
    out = hosts.regress_bands(values, G, band)
    for b in (0, 1):
        sel = band == b
        assert np.abs(G[sel].T @ out[sel]).max() < 1e-8 * np.abs(values[sel]).max() * sel.sum()
        assert np.corrcoef(out[sel], mark[sel])[0, 1] > 0.99  # the mark stays
    assert np.array_equal(out[band == 2], values[band == 2])  # 10 carriers < 4 x 3 predictors: left as they are


@pytest.fixture(scope="module")
def spot_marked():
    V, F, _ = read_mesh(shared_model("spot.obj"))
    bits = "".join(map(str, np.random.default_rng(64).integers(0, 2, 64)))
    return api.embed((V, F), key="hosts key", bits=bits)


@pytest.mark.models
@pytest.mark.slow
@pytest.mark.parametrize("attack", ["laplacian-50", "taubin-50"])
def test_smoothed_small_mesh_decodes_exactly(spot_marked, attack):
    """Before the degraded-host reading, spot (2,930 vertices) lost a 64-bit mark after 30 Laplacian steps."""
    m = spot_marked
    smooth = noise.laplacian_smooth if attack.startswith("laplacian") else resurface.taubin_smooth
    Va, Fa = smooth(m.mesh.V, m.mesh.F, 50)
    aligned = align_stage(Mesh(Va, Fa, name="suspect"), m.record.reference)
    found = extract_marks(aligned.V, aligned.F, m.record, "hosts key", registration=aligned.meta["registration"],
                          bits_in=m.payload.bits)
    assert found.payload_readable
    assert found.summary()["bit_errors"] == 0
    assert found.registration["host_smoothing"] == attack.split("-")[0]
    assert found.registration["host_smoothing_steps"] >= 30


@pytest.mark.models
@pytest.mark.slow
def test_wrong_keys_on_a_host_matched_reading_stay_calibrated(spot_marked):
    m = spot_marked
    Va, Fa = noise.laplacian_smooth(m.mesh.V, m.mesh.F, 50)
    aligned = align_stage(Mesh(Va, Fa, name="suspect"), m.record.reference)
    reading = read_suspect(aligned.V, aligned.F, m.record, pose_model=aligned.meta["registration"]["kind"])
    assert reading.predictors is not None and reading.host_steps > 0
    p = [decode_reading(reading, m.record, null_trial_key(m.record, f"hosts-{i}"))[0].p_value for i in range(300)]
    assert min(p) > 1e-4
    assert kstest(p, "uniform").pvalue > 1e-3


@pytest.mark.models
@pytest.mark.slow
def test_loop_subdivided_suspect_reads_against_the_subdivided_reference():
    """At the SMI 2010 budget (MRMS about 1e-4), one Loop subdivision of spot read at log10 p -13 against the
    best smoothed host (and lost 13 of 64 bits before host matching); against the subdivided reference -35."""
    from meshmark.plugins.attack.connectivity import subdivide

    V, F, _ = read_mesh(shared_model("spot.obj"))
    bits = "".join(map(str, np.random.default_rng(64).integers(0, 2, 64)))
    m = api.embed((V, F), key="hosts key", bits=bits, target_rms=1.35e-4)
    Va, Fa = subdivide(m.mesh.V, m.mesh.F, "loop", 1)
    aligned = align_stage(Mesh(Va, Fa, name="suspect"), m.record.reference)
    found = extract_marks(aligned.V, aligned.F, m.record, "hosts key", registration=aligned.meta["registration"],
                          bits_in=m.payload.bits)
    assert found.registration["host_smoothing"] == "loop"
    assert found.payload_readable and found.summary()["bit_errors"] == 0
    assert found.log10_p < -25


@pytest.mark.models
def test_host_matched_reading_reads_nothing_at_erased_samples(spot_marked):
    m = spot_marked
    arrays = dict(m.record.arrays)
    contained = np.ones(len(arrays["sample_face"]), dtype="u1")
    contained[::7] = 0  # as a folded map leaves them
    arrays["sample_contained"] = contained
    record = type(m.record)(m.record.header, arrays)
    Va, Fa = noise.laplacian_smooth(m.mesh.V, m.mesh.F, 50)
    aligned = align_stage(Mesh(Va, Fa, name="suspect"), record.reference)
    reading = read_suspect(aligned.V, aligned.F, record, pose_model=aligned.meta["registration"]["kind"])
    assert reading.host_steps > 0
    assert not reading.valid[::7].any()
    assert np.all(reading.field[~reading.valid] == 0.0)


@pytest.mark.models
def test_spectral_records_read_against_the_plain_host():
    """The spectral domain's carriers are the smooth fields the refit and the regression would remove: with
    them the alligator lost its ID after similarity + 0.1 % noise in 3 of 3 trials (bench_real_assets)."""
    from conftest import real_model

    V, F, _ = read_mesh(real_model("torus.obj"))
    m = api.embed((V, F), key="hosts key", message="ACME-042")
    assert m.record.header["domain"] == "spectral"
    Va, Fa = noise.laplacian_smooth(m.mesh.V, m.mesh.F, 20)
    aligned = align_stage(Mesh(Va, Fa, name="suspect"), m.record.reference)
    reading = read_suspect(aligned.V, aligned.F, m.record, pose_model=aligned.meta["registration"]["kind"])
    assert reading.predictors is None and reading.host_family == "laplacian"
