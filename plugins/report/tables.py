"""Generic tables from result rows: JSON lines, pivots, Markdown and CSV writers and the finished
:class:`Table`. The paper's table layouts built from them are :mod:`meshmark.plugins.report.layouts`."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Callable, Iterable
from pathlib import Path

from meshmark.flow.files import atomic_open, write_file
from meshmark.plugins.report.rows import is_number, row_columns, validate_row

__all__ = [
    "Table",
    "write_jsonl",
    "read_jsonl",
    "attack_label",
    "pivot_table",
    "label_getter",
    "aggregate",
    "format_value",
    "matrix_markdown",
    "markdown_table",
    "write_csv",
]

Label = str | Callable[[dict], object]


# ----------------------------------------------------------------------------------------------- JSON lines
def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_jsonl(rows: Iterable[dict], path) -> Path:
    """Write one JSON object per line (non-finite floats become ``null``); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "w", force=True) as fh:  # the run's own tables: rewritten
        for row in rows:
            row = validate_row(row)
            fh.write(json.dumps({k: _json_safe(v) for k, v in row.items()}, allow_nan=False) + "\n")
    return path


def read_jsonl(path) -> list[dict]:
    """Rows back from :func:`write_jsonl` (blank lines skipped)."""
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


# ----------------------------------------------------------------------------------------------- pivots
def attack_label(row: dict) -> str:
    """``attack`` alone, or ``"attack (strength)"`` when the row has a strength."""
    attack = str(row.get("attack", "none"))
    strength = row.get("strength")
    if strength is None or strength == "":
        return attack
    return f"{attack} ({f'{strength:g}' if is_number(strength) else strength})"


def label_getter(label: Label) -> Callable[[dict], object]:
    """A function of a row: ``label`` itself when callable, else the row's value under that key."""
    if callable(label):
        return label
    return lambda row: row.get(label)


def aggregate(values: list, agg: str):
    """One value of a cell's ``values``: ``mean``, ``max``, ``min``, ``sum`` (over the finite numbers),
    ``first``, ``last`` or ``count``; a lone value (or a non-numeric cell) stands for itself (the last)."""
    if len(values) == 1 and agg != "count":
        return values[0]
    if agg == "count":
        return len(values)
    if agg == "first":
        return values[0]
    if agg == "last":
        return values[-1]
    numeric = [v for v in values if isinstance(v, (int, float))]
    if len(numeric) != len(values):
        return values[-1]
    finite = [float(v) for v in numeric if math.isfinite(v)] or [float(v) for v in numeric]
    if agg == "mean":
        return sum(finite) / len(finite)
    if agg == "max":
        return max(finite)
    if agg == "min":
        return min(finite)
    if agg == "sum":
        return sum(finite)
    raise ValueError(f"agg must be one of mean, max, min, sum, first, last, count; got {agg!r}")


def pivot_table(
    rows: Iterable[dict],
    index: Label = "attack",
    columns: Label = "model",
    value: str = "ber",
    *,
    agg: str = "mean",
    where: Callable[[dict], bool] | None = None,
):
    """Pivot rows into a matrix.

    Parameters
    ----------
    rows : iterable of dict
    index, columns : str or callable
        Row key (or function of the row) giving the row / column label. Rows lacking it are skipped.
    value : str
        Row key of the cell value; rows without it (or with ``None``) are skipped.
    agg : {"mean", "max", "min", "sum", "first", "last", "count"}
        How several rows falling in one cell combine (non-numeric values keep the last).
    where : callable, optional
        Row filter.

    Returns
    -------
    index_labels : list of str
        In order of first appearance.
    column_labels : list of str
        In order of first appearance.
    matrix : list of list
        ``matrix[i][j]`` is the cell value, ``None`` when no row fell in it.
    """
    if agg not in ("mean", "max", "min", "sum", "first", "last", "count"):
        raise ValueError(f"agg must be one of mean, max, min, sum, first, last, count; got {agg!r}")
    get_i, get_j = label_getter(index), label_getter(columns)
    cells: dict[tuple[str, str], list] = {}
    idx: dict[str, None] = {}
    col: dict[str, None] = {}
    for row in rows:
        if where is not None and not where(row):
            continue
        i, j, v = get_i(row), get_j(row), row.get(value)
        if i is None or j is None or v is None:
            continue
        i, j = str(i), str(j)
        idx.setdefault(i, None)
        col.setdefault(j, None)
        cells.setdefault((i, j), []).append(v)
    index_labels, column_labels = list(idx), list(col)
    matrix = [[aggregate(cells[(i, j)], agg) if (i, j) in cells else None for j in column_labels] for i in index_labels]
    return index_labels, column_labels, matrix


# ----------------------------------------------------------------------------------------------- formatting
def format_value(value) -> str:
    """Cell text in the paper's style: ``0.0018``, ``4.2725e-04``, ``468.56``; ``-`` for missing."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        a = abs(value)
        if a == 0:
            return "0"
        if a < 1e-3 or a >= 1e5:
            return f"{value:.4e}"
        if a < 1:
            return f"{value:.4g}"
        return f"{value:.5g}"
    return str(value)


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def matrix_markdown(index_labels, column_labels, matrix, *, corner: str = "", fmt=format_value) -> str:
    """A Markdown table (numbers right-aligned) from a pivot's three parts; ends with a newline."""
    lines = ["| " + " | ".join(_cell(c) for c in [corner, *column_labels]) + " |"]
    lines.append("|" + "|".join(["---"] + ["---:"] * len(column_labels)) + "|")
    for label, values in zip(index_labels, matrix):
        lines.append("| " + " | ".join([_cell(label)] + [_cell(fmt(v)) for v in values]) + " |")
    return "\n".join(lines) + "\n"


def _label_name(label: Label) -> str:
    return label if isinstance(label, str) else getattr(label, "__name__", "label")


def markdown_table(
    rows: Iterable[dict],
    index: Label = "attack",
    columns: Label = "model",
    value: str = "ber",
    *,
    agg: str = "mean",
    where: Callable[[dict], bool] | None = None,
    corner: str | None = None,
    fmt=format_value,
) -> str:
    """:func:`pivot_table` as Markdown; the corner cell defaults to ``"<index> / <columns>"``."""
    i, c, m = pivot_table(rows, index, columns, value, agg=agg, where=where)
    if corner is None:
        corner = f"{_label_name(index)} / {_label_name(columns)}"
    return matrix_markdown(i, c, m, corner=corner, fmt=fmt)


def _csv_value(value):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return value


def write_csv(
    rows: Iterable[dict],
    path,
    *,
    index: Label | None = None,
    columns: Label | None = None,
    value: str | None = None,
    agg: str = "mean",
    where: Callable[[dict], bool] | None = None,
    corner: str | None = None,
) -> Path:
    """Write rows as CSV: the flat rows (all keys, common ones first) or, given ``index``, ``columns`` and
    ``value``, their pivot. Missing values are empty cells. Returns the path."""
    rows = list(rows)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pivot = (index, columns, value)
    with atomic_open(path, "w", newline="", force=True) as fh:
        w = csv.writer(fh, lineterminator="\n")
        if any(p is not None for p in pivot):
            if any(p is None for p in pivot):
                raise ValueError("write_csv pivots need all of index, columns and value, got " + repr(pivot))
            i, c, m = pivot_table(rows, index, columns, value, agg=agg, where=where)
            corner = f"{_label_name(index)} / {_label_name(columns)}" if corner is None else corner
            w.writerow([corner, *c])
            for label, values in zip(i, m):
                w.writerow([label, *(_csv_value(v) for v in values)])
        else:
            keys = row_columns(rows)
            w.writerow(keys)
            for r in rows:
                w.writerow([_csv_value(r.get(k)) for k in keys])
    return path


# ----------------------------------------------------------------------------------------------- finished tables
@dataclasses.dataclass
class Table:
    """A finished table: what the report prints and the sink writes as ``<name>.csv`` / ``<name>.md``."""

    name: str
    title: str
    index_labels: list
    column_labels: list
    matrix: list
    corner: str = ""
    note: str = ""
    counts: dict = dataclasses.field(default_factory=dict)

    def markdown(self) -> str:
        return matrix_markdown(self.index_labels, self.column_labels, self.matrix, corner=self.corner)

    def write_csv(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "w", newline="", force=True) as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow([self.corner, *self.column_labels])
            for label, values in zip(self.index_labels, self.matrix):
                w.writerow([label, *(_csv_value(v) for v in values)])
        return path

    def write_markdown(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = f"## {self.title}\n\n{self.markdown()}"
        if self.note:
            text += f"\n{self.note}\n"
        write_file(path, text, force=True)
        return path
