"""The paper's published tables and the measured-vs-published comparison."""

from __future__ import annotations

from meshmark.plugins.report import write_report
from meshmark.plugins.report.paper import (
    PAPER_ATTACKS,
    PAPER_BER_COMPRESSED,
    PAPER_BER_NORMAL,
    PAPER_MODELS,
    attack_legend,
    paper_model,
    paper_reference_tables,
    published_comparison,
)


def test_transcription_shapes():
    for table in (PAPER_BER_COMPRESSED, PAPER_BER_NORMAL):
        assert len(table) == 8 and set(table) <= set(PAPER_ATTACKS)
        assert all(len(v) == len(PAPER_MODELS) and all(0 <= x < 1 for x in v) for v in table.values())
    # the paper's claim holds in its own tables for lossy compression and smoothing on every model
    for a in ("lossy-compression", "subdivide-1to4"):
        assert all(c < n for c, n in zip(PAPER_BER_COMPRESSED[a], PAPER_BER_NORMAL[a]))
    assert [t.name for t in paper_reference_tables()] == ["paper_table_4_1", "paper_table_4_2", "paper_table_4_3"]


def test_paper_model_and_legend():
    assert paper_model("bunny-libigl") == "bunny" and paper_model("stanford-bunny") == "bunny"
    assert paper_model("spot") is None
    assert attack_legend(["noise", "translate-1"]) == "translate-1: Translation (x+20, y-5, z-13)"


def test_published_comparison(tmp_path):
    rows = [
        {"model": "bunny-libigl", "attack": "translate-1", "ber": 0.001, "domain": "compressed"},
        {"model": "bunny-libigl", "attack": "noise", "strength": 0.001, "ber": 0.2, "domain": "compressed"},
        {"model": "spot", "attack": "translate-1", "ber": 0.0, "domain": "compressed"},
        {"model": "bunny-libigl", "attack": "translate-1", "ber": 0.01, "domain": "normal"},
    ]
    t = published_comparison(rows, "compressed")
    assert t.index_labels == ["translate-1"]
    assert t.column_labels == ["bunny-libigl measured", "bunny paper"]
    assert t.matrix == [[0.001, 5.4932e-4]]
    assert published_comparison(rows, "normal").matrix == [[0.01, 0.0015]]
    assert published_comparison(rows[2:3], "compressed") is None
    text = write_report(tmp_path, rows, title="x").read_text()
    assert "BER measured vs published (paper Table 4.2" in text and "5.4932e-04" in text
    assert "Paper Table 4.3" in text
