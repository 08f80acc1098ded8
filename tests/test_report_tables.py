"""Pivots, Markdown, CSV, JSON lines and the paper's table layouts."""

from __future__ import annotations

import math

import pytest
from meshmark.plugins.report import (
    format_value,
    markdown_table,
    paper_tables,
    pivot_table,
    read_jsonl,
    write_csv,
    write_jsonl,
)

ROWS = [
    {"model": "bunny", "attack": "none", "ber": 0.0},
    {"model": "bunny", "attack": "noise", "ber": 0.25},
    {"model": "horse", "attack": "noise", "ber": 0.125},
    {"model": "horse", "attack": "noise", "ber": 0.375},
    {"model": "horse", "attack": "smooth", "ber": 0.5, "seconds": 2},
]


def test_pivot_table():
    i, c, m = pivot_table(ROWS)
    assert i == ["none", "noise", "smooth"]
    assert c == ["bunny", "horse"]
    assert m == [[0.0, None], [0.25, 0.25], [None, 0.5]]
    _, _, m = pivot_table(ROWS, agg="max")
    assert m[1] == [0.25, 0.375]
    _, _, m = pivot_table(ROWS, agg="count")
    assert m == [[1, None], [1, 2], [None, 1]]
    i, c, m = pivot_table(ROWS, "model", "attack", "seconds")
    assert (i, c, m) == (["horse"], ["smooth"], [[2]])
    with pytest.raises(ValueError, match="agg"):
        pivot_table(ROWS, agg="median")


def test_markdown_table_exact():
    text = markdown_table(ROWS)
    assert text == (
        "| attack / model | bunny | horse |\n"
        "|---|---:|---:|\n"
        "| none | 0 | - |\n"
        "| noise | 0.25 | 0.25 |\n"
        "| smooth | - | 0.5 |\n"
    )


def test_csv_exact(tmp_path):
    p = write_csv(ROWS, tmp_path / "pivot.csv", index="attack", columns="model", value="ber")
    assert p.read_text() == "attack / model,bunny,horse\nnone,0.0,\nnoise,0.25,0.25\nsmooth,,0.5\n"
    p = write_csv(ROWS[:2] + ROWS[4:], tmp_path / "flat.csv")
    assert p.read_text() == (
        "model,attack,ber,seconds\nbunny,none,0.0,\nbunny,noise,0.25,\nhorse,smooth,0.5,2\n"
    )
    with pytest.raises(ValueError, match="index, columns and value"):
        write_csv(ROWS, tmp_path / "bad.csv", index="attack")


def test_jsonl_round_trip(tmp_path):
    rows = [{"model": "a", "ber": 0.5, "ok": True}, {"model": "b", "snr": math.inf, "x": math.nan, "n": None}]
    p = write_jsonl(rows, tmp_path / "r.jsonl")
    lines = p.read_text().splitlines()
    assert lines[0] == '{"model": "a", "ber": 0.5, "ok": true}'
    assert lines[1] == '{"model": "b", "snr": null, "x": null, "n": null}'
    assert read_jsonl(p)[0] == rows[0]
    with pytest.raises(ValueError, match="'bad'"):
        write_jsonl([{"bad": [1]}], tmp_path / "bad.jsonl")


def test_format_value():
    assert format_value(None) == "-"
    assert format_value(0.0) == "0"
    assert format_value(0.0018) == "0.0018"
    assert format_value(4.2725e-4) == "4.2725e-04"
    assert format_value(468.56) == "468.56"
    assert format_value(3.33304) == "3.333"
    assert format_value(7) == "7"
    assert format_value(True) == "yes"
    assert format_value(math.nan) == "-"
    assert format_value(math.inf) == "inf"
    assert format_value("a|b") == "a|b"


def test_paper_tables_follow_the_fields():
    assert [t.name for t in paper_tables(ROWS)] == ["table_ber"]  # no unattacked row with error or time
    rows = [
        {"model": m, "attack": a, "domain": d, "ber": b}
        for m in ("bunny", "cow")
        for a, (bc, bn) in {"none": (0.0, 0.0), "rotate-1": (0.001, 0.003), "smooth-loop": (0.02, 0.01)}.items()
        for d, b in (("compressed", bc), ("normal", bn))
    ]
    rows.append({"model": "bunny", "attack": "none", "compression_ratio": 3.5, "mse_sum": 0.7})
    tables = {t.name: t for t in paper_tables(rows)}
    assert list(tables) == ["table_2_1_compression", "table_4_2_ber_compressed", "table_4_3_ber_normal", "table_ber_comparison"]
    t = tables["table_2_1_compression"]
    assert t.index_labels == ["Compression ratio", "Mean square error (eq. 2.6, sum of squares)"]
    assert t.column_labels == ["bunny"] and t.matrix == [[3.5], [0.7]]
    t = tables["table_4_3_ber_normal"]
    assert t.index_labels == ["none", "rotate-1", "smooth-loop"] and t.matrix[1] == [0.003, 0.003]
    cmp = tables["table_ber_comparison"]
    assert cmp.column_labels == ["bunny: compressed", "bunny: normal", "cow: compressed", "cow: normal"]
    assert cmp.matrix[2] == [0.02, 0.01, 0.02, 0.01]
    assert cmp.counts == {"compressed": 2, "normal": 2, "equal": 2}


def test_performance_table_and_strength_labels():
    rows = [
        {"model": "bunny", "attack": "none", "geometric_error": 0.01, "embed_seconds": 4.0, "seconds": 9.0},
        {"model": "horse", "attack": "none", "hausdorff_rel": 0.02, "seconds": 5.0},
        {"model": "horse", "attack": "noise", "strength": 0.0005, "ber": 0.1, "hausdorff_rel": 0.9},
    ]
    tables = {t.name: t for t in paper_tables(rows)}
    perf = tables["table_4_1_performance"]
    assert perf.index_labels == ["Geometric error", "Time processing (s)"]
    assert perf.matrix == [[0.01, 0.02], [4.0, 5.0]]
    assert tables["table_ber"].index_labels == ["noise (0.0005)"]


def test_distortion_tables():
    rows = [
        {"model": "a", "attack": "none", "hausdorff_rel": 0.001},
        {"model": "a", "attack": "noise", "strength": 0.001, "hausdorff_rel": 0.01, "mrms_rel": 0.002, "domain": "normal"},
        {"model": "a", "attack": "noise", "strength": 0.001, "hausdorff_rel": 0.02, "domain": "compressed"},
    ]
    tables = {t.name: t for t in paper_tables(rows)}
    h = tables["table_hausdorff"]
    assert h.index_labels == ["noise (0.001)"] and h.column_labels == ["a: normal", "a: compressed"]
    assert h.matrix == [[0.01, 0.02]]
    assert tables["table_mrms"].column_labels == ["a"]
