"""Result rows: lineage parsing, normalization, validation."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.report import normalize_row, normalize_rows, parse_lineage, row_columns, validate_row


def test_parse_lineage():
    assert parse_lineage("bunny/attack=noise/intensity=0.003") == {
        "model": "bunny",
        "attack": "noise",
        "intensity": "0.003",
    }
    assert parse_lineage("bunny/compressed/attack=none") == {"model": "bunny", "step1": "compressed", "attack": "none"}
    assert parse_lineage("horse") == {"model": "horse"}
    assert parse_lineage("") == {}
    assert parse_lineage("cow/attack=smooth/attack=noise") == {"model": "cow", "attack": "smooth", "attack2": "noise"}
    assert parse_lineage("a/b=c=d") == {"model": "a", "b": "c=d"}


def test_parse_lineage_needs_str():
    with pytest.raises(ValueError, match="str"):
        parse_lineage(3)


def test_normalize_row_fills_from_lineage():
    row = normalize_row({"key": "bunny/attack=noise/intensity=0.003", "ber": np.float64(0.01)})
    assert row == {"key": "bunny/attack=noise/intensity=0.003", "ber": 0.01, "model": "bunny", "attack": "noise", "intensity": 0.003, "strength": 0.003}
    assert type(row["ber"]) is float
    kept = normalize_row({"key": "bunny/attack=quantize/bits=8", "model": "other", "strength": "8 bits"})
    assert kept["model"] == "other" and kept["strength"] == "8 bits" and kept["bits"] == 8
    assert normalize_row({"model": "cow"})["attack"] == "none"
    two = normalize_row({"key": "cow/attack=x/a=1/b=2"})
    assert "strength" not in two and two["a"] == 1 and two["b"] == 2


def test_numpy_scalars_become_python():
    row = validate_row({"a": np.int64(3), "b": np.float32(0.5), "c": np.bool_(True), "d": np.array(2.0), "e": None})
    assert row == {"a": 3, "b": 0.5, "c": True, "d": 2.0, "e": None}
    assert type(row["a"]) is int and type(row["c"]) is bool and type(row["d"]) is float


def test_validator_rejects_nested_values():
    with pytest.raises(ValueError, match="'bits_out'"):
        validate_row({"model": "bunny", "bits_out": [0, 1, 1]})
    with pytest.raises(ValueError, match="'extra'"):
        normalize_row({"model": "bunny", "extra": {"a": 1}})
    with pytest.raises(ValueError, match="'v'"):
        validate_row({"v": np.zeros(3)})
    with pytest.raises(ValueError, match="must be a dict"):
        validate_row([("model", "bunny")])
    with pytest.raises(ValueError, match="keys must be str"):
        validate_row({1: 2})


def test_normalize_rows_and_columns():
    rows = normalize_rows([{"zeta": 1, "ber": 0.1, "model": "a"}, {"attack": "x", "alpha": 2}])
    assert row_columns(rows) == ["model", "attack", "ber", "zeta", "alpha"]
    assert normalize_rows({"model": "a"}) == [{"model": "a", "attack": "none"}]
