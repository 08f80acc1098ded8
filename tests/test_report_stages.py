"""The report sinks, run directly, and write_report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from meshmark.flow import StageContext
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.report import write_report
from meshmark.plugins.report.stages import JsonLines, Report, displacement

PNG = b"\x89PNG\r\n\x1a\n"
MODELS = ("bunny", "horse")
ATTACKS = ("translate-1", "rotate-2", "smooth-loop")


def paper_rows():
    rng = np.random.default_rng(0)
    rows = []
    for d in ("compressed", "normal"):
        for m in MODELS:
            rows.append({"key": f"{m}/attack=none", "domain": d, "ber": 0.0, "hausdorff_rel": 1e-3, "seconds": 2.5})
            for a in ATTACKS:
                rows.append({"key": f"{m}/attack={a}", "domain": d, "ber": np.float64(rng.random() * 0.1), "bits": np.int64(512)})
            for s in (0.001, 0.003):
                rows.append({"key": f"{m}/attack=noise/intensity={s}", "domain": d, "ber": s * 30})
    return rows


def test_report_sink_writes_everything(tmp_path):
    ctx = StageContext(node="report", run_dir=tmp_path)
    sink = Report(title="paper run", context=ctx)
    rows = paper_rows()
    sink(rows[:3])  # a list of rows is one item too
    for r in rows[3:]:
        sink(r)
    summary = sink.close()
    assert summary["rows"] == len(rows)
    assert set(summary["tables"]) == {"table_4_1_performance", "table_4_2_ber_compressed", "table_4_3_ber_normal", "table_ber_comparison"}
    report = tmp_path / "report.md"
    text = report.read_text()
    assert text.startswith("# paper run\n")
    for name in (*MODELS, *ATTACKS, "noise (0.003)", "Table 4.2", "Table 4.3", "compressed domain has the lower BER"):
        assert name in text
    lines = (tmp_path / "report" / "results.jsonl").read_text().splitlines()
    assert len(lines) == len(rows)
    first = json.loads(lines[1])
    assert first["model"] == "bunny" and first["attack"] == "translate-1" and first["bits"] == 512
    for t in summary["tables"]:
        assert (tmp_path / "report" / "tables" / f"{t}.csv").stat().st_size > 0
        assert "|---|" in (tmp_path / "report" / "tables" / f"{t}.md").read_text()
    pngs = sorted((tmp_path / "report" / "figures").glob("*.png"))
    assert [p.name for p in pngs] == ["ber_per_attack.png", "ber_vs_strength.png"]
    for p in pngs:
        assert p.read_bytes()[:8] == PNG
        assert f"](report/figures/{p.name})" in text


def test_report_sink_validates(tmp_path):
    sink = Report(context=StageContext(node="r", run_dir=tmp_path), figures=False)
    with pytest.raises(ValueError, match="'bits_out'"):
        sink({"model": "bunny", "bits_out": [1, 0]})
    with pytest.raises(ValueError, match="dict or a list of dicts"):
        sink("bunny")
    with pytest.raises(ValueError, match="name"):
        Report(name="../escape", context=StageContext(node="r", run_dir=tmp_path))
    summary = sink.close()  # no rows: still a report
    assert summary["rows"] == 0 and (tmp_path / "report.md").exists() and summary["figures"] == []


def test_jsonl_sink(tmp_path):
    sink = JsonLines(context=StageContext(node="j", run_dir=tmp_path))
    sink({"model": "a", "ber": np.float32(0.5)})
    sink([{"model": "b"}, {"model": "c"}])
    assert sink.close() == {"rows": 3, "path": str((tmp_path / "results.jsonl").resolve())}
    assert [json.loads(line)["model"] for line in (tmp_path / "results.jsonl").read_text().splitlines()] == ["a", "b", "c"]
    with pytest.raises(ValueError, match="'x'"):
        sink({"x": [1]})


def test_displacement_stage_feeds_the_report(tmp_path, octahedron):
    V, F = octahedron
    ctx = StageContext(node="disp", key="octa/attack=none", run_dir=tmp_path)
    ref = Mesh(V, F, name="octa")
    row = displacement(ref.replace(V=V * 1.01), ref, context=ctx)
    assert row["figure"] == "figures/displacement_octa_attack_none.png"
    assert row["max_displacement"] == pytest.approx(0.01)
    assert (tmp_path / row["figure"]).read_bytes()[:8] == PNG
    sink = Report(context=StageContext(node="report", run_dir=tmp_path), figures=False)
    sink(row)
    sink.close()
    assert "](figures/displacement_octa_attack_none.png)" in (tmp_path / "report.md").read_text()


def test_write_report_sections(tmp_path):
    p = write_report(
        tmp_path,
        [{"model": "cow", "attack": "none", "ber": 0.0}],
        title="t",
        params={"levels": 3, "wavelet": "butterfly"},
        timings={"embed": 1.5},
        figures=[],
        extra_sections={"Notes": "all good"},
    )
    text = p.read_text()
    assert p == tmp_path / "report.md"
    assert "| levels | 3 |" in text and "| wavelet | butterfly |" in text and "| embed | 1.5 |" in text
    assert "## Notes\n\nall good" in text and "| none | 0 |" in text


def test_report_reads_run_facts_and_item_keys(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"pipeline": "paper", "params": {"levels": 3, "models": ["a", "b"]}}))
    (tmp_path / "items.jsonl").write_text('{"item": "a", "seconds": 2.0}\n{"item": "b", "seconds": 4.0}\n')
    ctx = StageContext(node="report", run_dir=tmp_path)
    sink = Report(context=ctx, figures=False)
    ctx.key = "cow/attack=noise/intensity=0.001"  # the engine sets the item's key before each call
    sink({"ber": 0.1})
    sink.close()
    text = (tmp_path / "report.md").read_text()
    assert "| pipeline | paper |" in text and "| param levels | 3 |" in text and '| param models | ["a", "b"] |' in text
    assert "| items (total) | 6 |" in text
    assert "noise (0.001)" in text and "cow" in text


def test_merge_rows_stage():
    from meshmark.plugins.report.stages import merge_rows

    ctx = StageContext(node="row", key="bunny/attack=noise/intensity=0.003")
    row = merge_rows({"ber": 0.1, "model": "x"}, {"hausdorff_rel": np.float64(0.01), "model": "bunny"}, domain="normal", context=ctx)
    assert row == {
        "ber": 0.1,
        "model": "bunny",
        "hausdorff_rel": 0.01,
        "key": "bunny/attack=noise/intensity=0.003",
        "domain": "normal",
        "attack": "noise",
        "intensity": 0.003,
        "strength": 0.003,
    }
    with pytest.raises(ValueError, match="'bits'"):
        merge_rows({"bits": [1, 0]})
