"""Report sinks: ``report.tables`` (tables, figures, ``report.md``), ``report.jsonl`` (JSON lines only),
and ``report.displacement`` (a picture of where the mark moved the surface, as a row pointing to a PNG)."""

from __future__ import annotations

import json
import re
import sys
import time

import numpy as np
from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.report.document import timing_summary, write_report
from meshmark.plugins.report.figures import ber_bar_figure, ber_strength_figure, displacement_figure
from meshmark.plugins.report.layouts import paper_tables
from meshmark.plugins.report.paper import published_comparison
from meshmark.plugins.report.rows import normalize_row, validate_row
from meshmark.plugins.report.tables import write_csv, write_jsonl

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name) or ".." in name:
        raise ValueError(f"name must be a plain file stem (letters, digits, '_', '-', '.'), got {name!r}")
    return name


def _rows_of(item) -> list:
    if isinstance(item, dict):
        return [item]
    if isinstance(item, (list, tuple)):
        for r in item:
            if not isinstance(r, dict):
                raise ValueError(f"a report item must be a dict or a list of dicts, got a list holding {type(r).__name__}")
        return list(item)
    raise ValueError(f"a report item must be a dict or a list of dicts, got {type(item).__name__}")


def _param_text(value) -> str | int | float | bool | None:
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return json.dumps(value, default=str)


def run_facts(run_dir) -> dict:
    """What the engine has already written into the run folder when the sinks close.

    ``manifest.json`` gives the pipeline name, start time, executor and the pipeline's (redacted)
    params; ``items.jsonl`` the per-item wall times. Missing or unreadable files give empty parts.

    Returns
    -------
    dict
        ``{"params": {label: value}, "timings": {label: seconds}}``.
    """
    from pathlib import Path

    run_dir = Path(run_dir)
    params: dict = {}
    timings: dict = {}
    try:
        manifest = json.loads((run_dir / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        manifest = {}
    if isinstance(manifest, dict):
        for k in ("pipeline", "started", "executor"):
            if manifest.get(k) is not None:
                params[k] = _param_text(manifest[k])
        for k, v in (manifest.get("params") or {}).items() if isinstance(manifest.get("params"), dict) else ():
            params[f"param {k}"] = _param_text(v)
    seconds = []
    try:
        with open(run_dir / "items.jsonl", encoding="utf-8") as fh:
            for line in fh:
                try:
                    rec = json.loads(line)
                except ValueError:
                    continue
                if isinstance(rec, dict) and isinstance(rec.get("seconds"), (int, float)):
                    seconds.append(float(rec["seconds"]))
    except OSError:
        pass
    if seconds:
        timings["items (total)"] = sum(seconds)
        timings[f"item (median of {len(seconds)})"] = float(np.median(seconds))
        timings["item (max)"] = max(seconds)
    return {"params": params, "timings": timings}


@stage("report.tables", "markdown")
class Report:
    """Collect result rows and write the run's report: tables, PNG figures and ``<name>.md``.

    On close it writes ``<name>.md`` plus ``<name>/``: ``results.jsonl``, ``results.csv``, ``tables/*.csv|md`` (paper Tables 2.1, 4.1, 4.2, 4.3 and the domain comparison, when the rows have the
    fields) and ``figures/*.png`` (BER per attack per model, BER against strength, and any ``figure`` a row
    points to)."""

    def __init__(
        self,
        *,
        title: str = "meshmark report",
        name: str = "report",
        figures: bool = True,
        context: StageContext,
    ):
        self.title = title
        self.name = _check_name(name)
        self.figures = bool(figures)
        self.context = context
        self.rows: list[dict] = []
        self._t0 = time.perf_counter()

    def __call__(self, row: dict) -> None:
        for r in _rows_of(row):
            if "key" not in r and self.context.key:
                r = {**r, "key": self.context.key}
            self.rows.append(normalize_row(r))

    def close(self) -> dict:
        ctx = self.context
        t0 = time.perf_counter()
        rows = self.rows
        folder = ctx.output_path(self.name)
        report_path = ctx.output_path(f"{self.name}.md")
        files = [write_jsonl(rows, folder / "results.jsonl"), write_csv(rows, folder / "results.csv")]
        tables = paper_tables(rows)
        published = [t for t in (published_comparison(rows, d) for d in ("compressed", "normal")) if t is not None]
        for t in tables + published:
            files += [t.write_csv(folder / "tables" / f"{t.name}.csv"), t.write_markdown(folder / "tables" / f"{t.name}.md")]
        figures = []
        if self.figures and rows:
            p = ber_bar_figure(rows, folder / "figures" / "ber_per_attack.png")
            if p is not None:
                figures.append((p, "BER per attack per model (cf. the paper's Figures 12-13)"))
            p = ber_strength_figure(rows, folder / "figures" / "ber_vs_strength.png")
            if p is not None:
                figures.append((p, "BER against attack strength, per benchmark family"))
        for r in rows:
            for k, v in r.items():
                if (k == "figure" or k.endswith("_figure")) and isinstance(v, str) and v:
                    p = ctx.output_path(v)
                    if p.exists() and all(p != f for f, _ in figures):
                        figures.append((p, f"{k.replace('_', ' ')}: {r.get('key') or r.get('model', '')}"))
        facts = run_facts(ctx.run_dir)
        params = {"title": self.title, "node": ctx.node, "seed": ctx.seed, "run folder": str(ctx.run_dir)}
        params.update(facts["params"])
        timings = {**facts["timings"], **timing_summary(rows)}
        timings["report (writing)"] = time.perf_counter() - t0
        path = write_report(
            report_path.parent,
            rows,
            title=self.title,
            params=params,
            timings=timings,
            figures=figures,
            tables=tables,
            files=files,
            name=self.name,
        )
        return {
            "rows": len(rows),
            "report": str(path),
            "tables": [t.name for t in tables],
            "figures": [str(f) for f, _ in figures],
        }


@stage("report.jsonl", "default")
class JsonLines:
    """Append each result row (or list of rows) to ``<name>.jsonl`` in the run folder as it arrives."""

    def __init__(self, *, name: str = "results", context: StageContext):
        self.name = _check_name(name)
        self.context = context
        self.count = 0
        self._started = False

    def _path(self):
        return self.context.output_path(f"{self.name}.jsonl")

    def __call__(self, row: dict) -> None:
        rows = [validate_row(r) for r in _rows_of(row)]
        if self.context.key:
            rows = [r if "key" in r else {**r, "key": self.context.key} for r in rows]
        path = self._path()
        path.parent.mkdir(parents=True, exist_ok=True)
        mode = "a" if self._started else "w"
        with open(path, mode, encoding="utf-8") as fh:
            for r in rows:
                safe = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()}
                fh.write(json.dumps(safe, allow_nan=False) + "\n")
        self._started = True
        self.count += len(rows)

    def close(self) -> dict:
        path = self._path()
        if not self._started:
            write_jsonl([], path)
        return {"rows": self.count, "path": str(path)}


def _safe_stem(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "mesh"


@stage("report.displacement", "default")
def displacement(marked: Mesh, reference: Mesh, *, context: StageContext) -> dict:
    """Draw *reference* coloured by how far the mark moved each vertex; return a row whose ``figure`` is the PNG.

    Per-vertex ``||v'_i - v_i||`` when the vertex counts match, else the distance of each reference vertex to
    the marked surface. The ``report.tables`` sink embeds the figure in ``report.md``.
    """
    import igl
    from meshmark.plugins.metric.stages import as_mesh

    marked, reference = as_mesh(marked, "marked"), as_mesh(reference, "reference")
    if marked.n_vertices == reference.n_vertices:
        d = np.linalg.norm(marked.V - reference.V, axis=1)
    else:
        d = np.sqrt(np.maximum(igl.point_mesh_squared_distance(reference.V, marked.V, marked.F)[0], 0.0))
    stem = _safe_stem(context.key or reference.name)
    rel = f"figures/displacement_{stem}.png"
    displacement_figure(reference.V, reference.F, d, context.output_path(rel), title=f"{reference.name}: watermark displacement")
    row = {"model": reference.name, "figure": rel, "max_displacement": float(d.max()) if d.size else 0.0}
    if context.key:
        row["key"] = context.key
    return row


@stage("report.row", "merge")
def merge_rows(
    first: dict,
    second: dict | None = None,
    third: dict | None = None,
    fourth: dict | None = None,
    *,
    domain: str = "",
    context: StageContext | None = None,
) -> dict:
    """Merge up to four result rows of one item into one row (later inputs win on shared keys).

    The item's lineage key is added as ``key`` and ``domain`` (``"compressed"`` or ``"normal"``) when given;
    the result is validated (plain scalars only) and filled from the key (:func:`~plugins.report.rows.normalize_row`).
    """
    row: dict = {}
    for part in (first, second, third, fourth):
        if part is None:
            continue
        for r in _rows_of(part):
            row.update(validate_row(r))
    if context is not None and context.key:
        row["key"] = context.key
    if domain:
        row["domain"] = domain
    return normalize_row(row)


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
