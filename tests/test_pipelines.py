"""Every shipped pipeline validates; every built-in stage runs through a YAML pipeline."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from meshmark.flow.config import load_pipeline
from meshmark.flow.execute import run_pipeline
from meshmark.flow.plugins import load_plugins

from meshmark import pipelines

ROOT = Path(__file__).resolve().parents[1]
TEST_PIPELINES = sorted((ROOT / "tests" / "pipelines").glob("*.yaml"))


@pytest.fixture(scope="module")
def plugin_set():
    return load_plugins(entry_points=False)


@pytest.mark.parametrize("name", pipelines.names())
def test_shipped_pipeline_validates(plugin_set, name):
    graph = load_pipeline(pipelines.path(name), plugin_set.registry)
    assert graph.order and graph.nodes


def test_every_builtin_stage_is_exercised_by_a_pipeline(plugin_set):
    used = set()
    for path in [pipelines.path(n) for n in pipelines.names()] + TEST_PIPELINES:
        graph = load_pipeline(path, plugin_set.registry)
        used |= {(n.stage, n.impl) for n in graph.nodes.values()}
    builtin = {(s.stage, s.impl) for s in plugin_set.registry.specs()}
    missing = sorted(builtin - used)
    assert not missing, f"stages no pipeline runs: {missing}"


def _run(path, tmp_path, **overrides):
    result, run_dir = run_pipeline(path, overrides=overrides, out=tmp_path / "run")
    errors = [f.error for f in result.failures if not f.upstream]
    assert result.ok, errors
    return result, run_dir


def _rows(run_dir):
    return [json.loads(line) for line in (run_dir / "results.jsonl").read_text().splitlines()]


def test_transforms_pipeline(tmp_path):
    result, run_dir = _run(ROOT / "tests/pipelines/transforms.yaml", tmp_path)
    rows = _rows(run_dir)
    assert {r["key"].split("t=")[1] for r in rows} == {"linear", "linear-lifting", "butterfly", "butterfly-lifting"}
    for r in rows:  # analysis then synthesis then resampling with no change gives back the mesh
        assert r["vertex_hausdorff_rel"] < 1e-12


def test_embedders_pipeline(tmp_path):
    _, run_dir = _run(ROOT / "tests/pipelines/embedders.yaml", tmp_path)
    rows = {r["embedder"]: r for r in _rows(run_dir)}
    assert rows["paper"]["ber"] == 0.0 and rows["paper"]["detected"]
    assert rows["spread-sh"]["ber"] == 0.0


def test_compress_then_decode_pipelines(tmp_path):
    _, run_dir = _run(ROOT / "tests/pipelines/compress.yaml", tmp_path)
    (row,) = _rows(run_dir)
    assert row["compression_ratio"] > 3.3
    mmz = run_dir / "synthetic.mmz"
    assert mmz.exists()
    (tmp_path / "two").mkdir()
    result, out = run_pipeline(ROOT / "tests/pipelines/decode.yaml", overrides={"path": str(mmz)},
                               out=tmp_path / "two" / "run")
    assert result.ok and (out / "synthetic-decoded.ply").exists()


def test_embed_extract_pipelines_with_alternatives(tmp_path):
    src = tmp_path / "in.ply"
    from meshmark.plugins.io import write_mesh
    from meshmark.plugins.io.synthetic import synthetic_shape

    write_mesh(src, *synthetic_shape(level=4))
    result, run_dir = run_pipeline("embed", overrides={"input": str(src), "key": "k-k-k-k", "message": "hey",
                                                       "parameterizer": "progressive", "wavelet": "linear-lifting"},
                                   out=tmp_path / "e")
    assert result.ok, [f.error for f in result.failures]
    marked, record = run_dir / "in-marked.ply", run_dir / "in.mmrec"
    assert marked.exists() and record.exists()
    result, _ = run_pipeline("extract", overrides={"suspect": str(marked), "record": str(record), "key": "k-k-k-k"},
                             out=tmp_path / "x", collect=("extract",))
    found = next(iter(result.outputs["extract"].values()))
    assert found.detected and found.message == "hey"


def test_inspect_pipeline(tmp_path):
    result, _ = run_pipeline("inspect", overrides={"input": "synthetic:4"}, out=tmp_path / "i", collect=("inspect",))
    report = next(iter(result.outputs["inspect"].values()))
    assert report["ok"] and report["genus"] == 0 and report["parameterization"]["flipped"] == 0
    assert report["capacity"]["payload_bits"] > 0 and report["capacity"]["payload_bits_without_ecc"] > 0


@pytest.mark.slow
def test_paper_pipeline_on_a_small_model(tmp_path):
    result, run_dir = _run("paper", tmp_path, models=["synthetic:4"])
    text = (run_dir / "report.md").read_text()
    assert "Table 4.2" in text and "Table 4.3" in text and "Table 2.1" in text
    rows = [json.loads(x) for x in (run_dir / "report" / "results.jsonl").read_text().splitlines()]
    ber = [r for r in rows if "ber" in r]
    assert len(ber) == 20  # 10 suspects (none, the 8 attacks, our compressor) x 2 domains
    assert {r["domain"] for r in ber} == {"compressed", "normal"}
    assert all(r["detected"] for r in ber)
    assert list((run_dir / "report" / "figures").glob("*.png"))


@pytest.mark.slow
def test_benchmark_pipeline_on_a_small_model(tmp_path):
    # the 2,562-vertex model carries 64 bits with their CRC, not the benchmark's 256 (auto never drops the CRC)
    result, run_dir = _run("benchmark", tmp_path, models=["synthetic:4"], bits="01" * 32, noise=[0.001],
                           smoothing=[5], quantization=[10], simplification=[0.5], cropping=[0.1])
    rows = [json.loads(x) for x in (run_dir / "report" / "results.jsonl").read_text().splitlines()]
    attacks = {r.get("attack") for r in rows if "ber" in r}
    assert {"noise", "smooth", "quantize", "simplify", "crop", "subdivide", "draco", "reorder"} <= attacks
