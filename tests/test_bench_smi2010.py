"""benchmarks/bench_smi2010.py: the SMI 2010 attack list runs, and the budget search keeps the MRMS under budget."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from meshmark.plugins import api
from meshmark.plugins.metric.distance import surface_distance_summary

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_smi2010", ROOT / "benchmarks" / "bench_smi2010.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def small_mesh():
    return api.synthetic_mesh(level=3)  # 642 vertices


def test_attack_list_is_the_smi2010_list(bench):
    names = list(bench.attack_list())
    assert len(names) == 28
    for expected in ("reorder", "noise-0.05%", "noise-0.5%", "smooth-5", "smooth-50", "quantize-11", "quantize-7",
                     "simplify-90%", "simplify-10%", "subdivide-loop", "subdivide-midpoint", "crop-10%", "crop-50%",
                     "draco", "similarity-1", "similarity-3"):
        assert expected in names
    quick = list(bench.attack_list(quick=True))
    assert set(quick) < set(names)
    assert {"noise-0.5%", "smooth-50", "quantize-7", "simplify-10%", "crop-50%"} <= set(quick)


def test_every_attack_runs_on_a_small_mesh(bench, small_mesh):
    V, F = small_mesh
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    for name, fn in bench.attack_list().items():
        Va, Fa = fn(V, F)
        assert Va.ndim == 2 and Va.shape[1] == 3 and Fa.shape[1] == 3 and np.isfinite(Va).all(), name
        assert Fa.min() >= 0 and Fa.max() < len(Va), name
        if name.startswith(("noise", "smooth", "quantize")):
            assert Fa.shape == F.shape and not np.array_equal(Va, V), name
        if name.startswith("simplify"):
            ratio = float(name.split("-")[1].rstrip("%")) / 100
            assert abs(len(Fa) / len(F) - ratio) < 0.1, name
        if name.startswith("subdivide"):
            assert len(Fa) == 4 * len(F), name
        if name.startswith("crop"):
            assert len(Fa) < len(F), name
        if name.startswith("similarity"):
            moved = float(np.linalg.norm(Va.max(0) - Va.min(0)))
            assert not np.isclose(moved, diag), name  # a scale, not only a rotation


@pytest.fixture(scope="module")
def marked_at_budget(bench):
    V, F = bench.api.synthetic_mesh(level=4)  # 2,562 vertices: room for 64 coded bits at 8 chips each
    args = bench.parse_args(["--mrms", "1e-4"])
    marked, target, dist = bench.embed_at_budget(V, F, "synthetic", bench.payload_bits(), args)
    return V, F, marked, dist


def test_embedding_at_budget_stays_under_it_and_reads_back(bench, marked_at_budget):
    V, F, marked, dist = marked_at_budget
    assert dist["mrms"] <= 1e-4
    assert dist["mrms"] >= 0.9 * bench.MARGIN * 1e-4  # used, not wasted
    again = surface_distance_summary(V, F, marked.mesh.V, marked.mesh.F, relative=True)
    assert again["mrms"] == pytest.approx(dist["mrms"])
    row = bench.run_attack(bench.attack_list()["reorder"], marked)
    assert row["exact"] and row["bit_errors"] == 0 and row["detected"]


def test_diagnostics_fall_with_the_attack_and_stay_under_the_ceiling(bench, marked_at_budget):
    _, _, marked, _ = marked_at_budget
    clean = bench.run_attack(bench.attack_list()["reorder"], marked, snr=True)
    noisy = bench.run_attack(bench.attack_list()["noise-0.5%"], marked, snr=True, additive=True)
    used = {b["name"] for b in marked.record.header["bands"] if b.get("used")}
    assert set(clean["band_snr"]) == set(noisy["band_snr"]) == used
    assert clean["ebn0_db"] > noisy["ebn0_db"] + 6
    assert min(clean["band_snr"].values()) > max(noisy["band_snr"].values())
    # no reading beats the ideal matched filter on the vertices (1 dB: the estimate's own spread)
    assert noisy["ebn0_db"] < noisy["ceiling_db"] + 1.0


def test_white_noise_ceiling_matches_its_closed_form(bench):
    from types import SimpleNamespace

    from meshmark.plugins.geometry import vertex_normals

    V, F = bench.api.synthetic_mesh(level=3)
    n = vertex_normals(V, F)
    rng = np.random.default_rng(3)
    u = 1e-3 * rng.standard_normal(len(V))
    marked = SimpleNamespace(mesh=SimpleNamespace(V=V + u[:, None] * n, F=F), displacement=u[:, None] * n,
                             payload=SimpleNamespace(n_bits=64))
    sigma = 2e-3
    attacked = marked.mesh.V + sigma * rng.standard_normal(V.shape)
    expected = 10 * np.log10(np.sum(u**2) / sigma**2 / 128)
    assert bench.white_noise_ceiling_db(marked, attacked) == pytest.approx(expected, abs=0.3)


def test_direct_embedder_gives_the_api_bytes(bench):
    from meshmark.plugins.watermark.embed import EmbedSettings

    V, F = bench.api.synthetic_mesh(level=4)
    bits = bench.payload_bits()
    by_api = bench.api.embed((V, F), key=bench.KEY, bits=bits, target_rms=1.3e-4)
    direct = bench.DirectEmbedder(V, F).embed(bits, bench.KEY, EmbedSettings(target_rms=1.3e-4))
    assert np.array_equal(by_api.mesh.V, direct.mesh.V)
    assert np.array_equal(np.asarray(by_api.record.arrays["amplitude"]), np.asarray(direct.record.arrays["amplitude"]))


def test_embed_options_choose_the_direct_path(bench):
    assert bench.embed_settings(bench.parse_args([]), 1e-4) is None
    settings = bench.embed_settings(bench.parse_args(["--min-gain", "0.5", "--ecc", "conv"]), 2e-4)
    assert settings.min_gain == 0.5 and settings.ecc == "conv" and settings.target_rms == 2e-4


def test_budget_out_of_range_is_refused(bench):
    with pytest.raises(SystemExit):
        bench.parse_args(["--mrms", "0"])
