"""``report.md``: one Markdown document tying a run's tables, figures, parameters and timings together."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from meshmark.flow.files import write_file
from meshmark.plugins.report.layouts import paper_tables
from meshmark.plugins.report.paper import attack_legend, paper_reference_tables, published_comparison
from meshmark.plugins.report.rows import is_number
from meshmark.plugins.report.tables import Table, format_value

__all__ = ["write_report", "timing_summary"]


def timing_summary(rows) -> dict:
    """Per-model total and mean of every ``seconds`` / ``*_seconds`` key in *rows*: ``{label: seconds}``."""
    acc: dict[str, list[float]] = {}
    for r in rows:
        for k, v in r.items():
            if (k == "seconds" or k.endswith("_seconds")) and is_number(v):
                acc.setdefault(f"{r.get('model', '?')} {k}", []).append(float(v))
    out = {}
    for label, vals in acc.items():
        out[f"{label} (total)"] = sum(vals)
        if len(vals) > 1:
            out[f"{label} (mean of {len(vals)})"] = sum(vals) / len(vals)
    return out


def _kv_table(mapping: dict, key: str, value: str) -> str:
    lines = [f"| {key} | {value} |", "|---|---|"]
    for k, v in mapping.items():
        text = format_value(v) if isinstance(v, (int, float, bool)) or v is None else str(v)
        lines.append(f"| {str(k).replace('|', '/')} | {text.replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def _figure_entries(figures) -> list[tuple[Path, str]]:
    out = []
    for f in figures or ():
        if isinstance(f, (tuple, list)):
            path, caption = Path(f[0]), str(f[1])
        else:
            path, caption = Path(f), Path(f).stem.replace("_", " ")
        out.append((path, caption))
    return out


def write_report(
    run_dir,
    rows: Iterable[dict],
    *,
    title: str = "meshmark report",
    params: dict | None = None,
    timings: dict | None = None,
    figures: list | None = None,
    extra_sections=None,
    tables: list[Table] | None = None,
    files: list | None = None,
    name: str = "report",
) -> Path:
    """Write ``<run_dir>/<name>.md`` and return its path.

    Parameters
    ----------
    run_dir : path-like
        Folder of the run; links to figures and files are made relative to it.
    rows : iterable of dict
        The normalized result rows.
    title : str
    params : dict, optional
        The run's parameters (printed as a table).
    timings : dict, optional
        ``{label: seconds}``; defaults to :func:`timing_summary` of the rows.
    figures : list of path or (path, caption), optional
        PNGs to embed, in order.
    extra_sections : dict or list of (heading, markdown), optional
        Appended as ``## heading`` sections.
    tables : list of Table, optional
        Defaults to :func:`~meshmark.plugins.report.layouts.paper_tables` of the rows.
    files : list of path, optional
        Other outputs to list (JSON lines, CSV).
    """
    run_dir = Path(run_dir)
    rows = list(rows)
    tables = paper_tables(rows) if tables is None else tables
    timings = timing_summary(rows) if timings is None else timings
    models = list(dict.fromkeys(str(r["model"]) for r in rows if r.get("model") is not None))
    attacks = list(dict.fromkeys(str(r["attack"]) for r in rows if r.get("attack") is not None))
    domains = list(dict.fromkeys(str(r["domain"]) for r in rows if r.get("domain") is not None))

    def rel(p) -> str:
        p = Path(p)
        try:
            return Path(os.path.relpath(p.resolve(), run_dir.resolve())).as_posix()
        except ValueError:
            return p.as_posix()

    out = [f"# {title}", ""]
    out += [
        f"{len(rows)} result row{'' if len(rows) == 1 else 's'}; models: {', '.join(models) or '-'}; "
        f"attacks: {', '.join(attacks) or '-'}" + (f"; domains: {', '.join(domains)}." if domains else "."),
        "",
    ]
    if params:
        out += ["## Parameters", "", _kv_table(params, "parameter", "value")]
    comparison = next((t for t in tables if t.name == "table_ber_comparison"), None)
    if comparison is not None and comparison.counts:
        c = comparison.counts
        verdict = (
            "the compressed domain is more robust"
            if c["compressed"] > c["normal"]
            else "the normal domain is more robust"
            if c["normal"] > c["compressed"]
            else "neither domain is more robust"
        )
        out += [
            "## The paper's claim",
            "",
            "The paper states that watermarking in the compressed domain is more robust than in the normal domain. "
            f"Measured here: {comparison.note} On these rows, {verdict}.",
            "",
        ]
    if tables:
        out += ["## Tables", ""]
        for t in tables:
            out += [f"### {t.title}", "", t.markdown()]
            if t.note:
                out += [t.note, ""]
    legend = attack_legend(attacks)
    if legend:
        out += [f"Attacks of the paper (section 4.2): {legend}.", ""]
    published = [t for t in (published_comparison(rows, "compressed"), published_comparison(rows, "normal")) if t]
    if legend and any(r.get("ber") is not None for r in rows):
        out += ["## Beside the paper's published values", ""]
        if not published:
            out += ["No model name matches one of the paper's models (angel, happy, horse, cow, dragon, bunny).", ""]
        for t in published:
            out += [f"### {t.title}", "", t.markdown()]
        out += [
            "<details><summary>The paper's Tables 4.1-4.3 as published</summary>",
            "",
        ]
        for t in paper_reference_tables():
            out += [f"#### {t.title}", "", t.markdown()]
        out += ["</details>", ""]
    entries = _figure_entries(figures)
    if entries:
        out += ["## Figures", ""]
        for path, caption in entries:
            out += [f"![{caption}]({rel(path)})", "", f"*{caption}*", ""]
    if timings:
        out += ["## Timings", "", _kv_table(timings, "what", "seconds")]
    if isinstance(extra_sections, dict):
        extra_sections = list(extra_sections.items())
    for heading, body in extra_sections or ():
        out += [f"## {heading}", "", str(body).rstrip(), ""]
    if files:
        out += ["## Files", ""] + [f"- [{rel(f)}]({rel(f)})" for f in files] + [""]
    path = run_dir / f"{name}.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_file(path, "\n".join(out).rstrip() + "\n", force=True)  # the run's own report: rewritten
    return path
