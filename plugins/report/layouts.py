"""The paper's table layouts, built from result rows with the generic tools of
:mod:`meshmark.plugins.report.tables`: Table 2.1 (compression), Table 4.1 (performance),
Tables 4.2/4.3 (BER per attack per model), the compressed-vs-normal comparison and the
distortion tables."""

from __future__ import annotations

from collections.abc import Callable

from meshmark.plugins.report.rows import DOMAINS, is_number
from meshmark.plugins.report.tables import Label, Table, aggregate, attack_label, label_getter, pivot_table

__all__ = [
    "metric_table",
    "compression_table",
    "performance_table",
    "ber_tables",
    "comparison_table",
    "distortion_tables",
    "paper_tables",
    "COMPRESSION_METRICS",
]


COMPRESSION_METRICS = (
    ("face_ratio", "Max face ratio"),
    ("edges_before", "Edges collected"),
    ("edges_collapsed", "Edges collapsed"),
    ("edges_removed", "No. of edges removed"),
    ("final_edges", "No. of final edges"),
    ("original_bytes", "Original size (bytes)"),
    ("compressed_bytes", "Compressed size (bytes)"),
    ("compression_ratio", "Compression ratio"),
    ("mse_sum", "Mean square error (eq. 2.6, sum of squares)"),
    ("paper_vertex_snr", "Vertex signal to noise ratio (paper's; a mean squared error)"),
    ("vertex_snr_db", "Vertex SNR (dB)"),
    ("hausdorff_rel", "Hausdorff / bbox diagonal"),
    ("mrms_rel", "MRMS / bbox diagonal"),
    ("compression_seconds", "Execution time (s)"),
)


def metric_table(rows, metrics, *, columns: Label = "model", where=None, agg: str = "mean"):
    """A table whose rows are metrics and columns models (Table 2.1 / 4.1 layout).

    Parameters
    ----------
    metrics : sequence of (key, label)
        Row keys to show, in order; a metric no row carries is left out.

    Returns
    -------
    (index_labels, column_labels, matrix)
    """
    rows = [r for r in rows if where is None or where(r)]
    get_j = label_getter(columns)
    column_labels = list(dict.fromkeys(str(get_j(r)) for r in rows if get_j(r) is not None))
    index_labels, matrix = [], []
    for key, label in metrics:
        cells = {}
        for r in rows:
            j, v = get_j(r), r.get(key)
            if j is not None and v is not None:
                cells.setdefault(str(j), []).append(v)
        if not cells:
            continue
        index_labels.append(label)
        matrix.append([aggregate(cells[c], agg) if c in cells else None for c in column_labels])
    return index_labels, [c for c in column_labels], matrix


def compression_table(rows) -> Table | None:
    """Paper Table 2.1: compression metrics (rows) per model (columns), from rows with ``compression_ratio``."""
    rows = [r for r in rows if r.get("compression_ratio") is not None]
    if not rows:
        return None
    i, c, m = metric_table(rows, COMPRESSION_METRICS)
    return Table(
        "table_2_1_compression",
        "Table 2.1 — compression results",
        i,
        c,
        m,
        corner="metric / model",
        note="MSE is eq. (2.6) read as a sum of squared coordinate differences (the paper prints neither the "
        "square nor a mean). The paper's 'vertex signal to noise ratio' is a mean squared vertex error; "
        "'Vertex SNR (dB)' is 10 log10(sum |v - c|^2 / sum |v - v'|^2).",
    )


_TIME_KEYS = ("watermark_seconds", "embed_seconds", "seconds")


def _time_of(row):
    for k in _TIME_KEYS:
        if row.get(k) is not None:
            return row[k]
    return None


def performance_table(rows) -> Table | None:
    """Paper Table 4.1: geometric error and processing time per model.

    Uses the rows of the marked, unattacked models (``attack == "none"``): the geometric error is
    ``geometric_error`` (else ``hausdorff_rel``), the time ``watermark_seconds``, ``embed_seconds`` or
    ``seconds`` (the first present). One pair of rows per domain when several domains are present.
    """
    rows = [r for r in rows if r.get("attack", "none") == "none"]
    enriched = []
    for r in rows:
        g = r.get("geometric_error", r.get("hausdorff_rel"))
        enriched.append({**r, "_geometric_error": g, "_time": _time_of(r)})
    if not any(r["_geometric_error"] is not None or r["_time"] is not None for r in enriched):
        return None
    domains = list(dict.fromkeys(r.get("domain") for r in enriched if r.get("domain") is not None))
    metrics = [("_geometric_error", "Geometric error"), ("_time", "Time processing (s)")]
    columns = list(dict.fromkeys(str(r["model"]) for r in enriched if r.get("model") is not None))
    if len(domains) > 1:
        index_labels, matrix = [], []
        for key, label in metrics:
            for d in domains:
                i, c, m = metric_table(enriched, [(key, f"{label} ({d})")], where=lambda r, d=d: r.get("domain") == d)
                if i:
                    index_labels += i
                    matrix.append([m[0][c.index(col)] if col in c else None for col in columns])
    else:
        index_labels, c, m = metric_table(enriched, metrics)
        matrix = [[row[c.index(col)] if col in c else None for col in columns] for row in m]
    return Table(
        "table_4_1_performance",
        "Table 4.1 — performance of the watermarking",
        index_labels,
        columns,
        matrix,
        corner="metric / model",
        note="Geometric error: symmetric surface Hausdorff distance between the original and the watermarked "
        "model, relative to the bounding-box diagonal (the paper does not define it). Time: wall-clock seconds.",
    )


def ber_tables(rows) -> list[Table]:
    """Paper Tables 4.2 (compressed domain) and 4.3 (normal domain): BER per attack (rows) per model (columns).

    Rows without a ``domain`` form one further table, ``table_ber``.
    """
    rows = [r for r in rows if r.get("ber") is not None]
    out = []
    spec = {
        "compressed": ("table_4_2_ber_compressed", "Table 4.2 — BER per attack, compressed domain"),
        "normal": ("table_4_3_ber_normal", "Table 4.3 — BER per attack, normal domain"),
    }
    domains = list(dict.fromkeys(r.get("domain") for r in rows))
    for d in domains:
        name, title = spec.get(d, (f"table_ber_{d}" if d else "table_ber", f"BER per attack{f', {d} domain' if d else ''}"))
        i, c, m = pivot_table(rows, attack_label, "model", "ber", where=lambda r, d=d: r.get("domain") == d)
        if i:
            out.append(Table(name, title, i, c, m, corner="attack / model"))
    order = {"compressed": 0, "normal": 1}
    out.sort(key=lambda t: order.get(t.name.split("_")[-1], 2))
    return out


def comparison_table(rows) -> Table | None:
    """BER of the compressed vs the normal domain, side by side (attack × model), when both are present.

    The note counts the (attack, model) pairs where each domain has the lower BER.
    """
    rows = [r for r in rows if r.get("ber") is not None and r.get("domain") in DOMAINS]
    if {r["domain"] for r in rows} != set(DOMAINS):
        return None
    i, c, m = pivot_table(rows, attack_label, lambda r: (r.get("model"), r["domain"]) if r.get("model") else None, "ber")
    # c holds str((model, domain)); rebuild in model order, compressed first
    cells = {(a, col): m[ia][ic] for ia, a in enumerate(i) for ic, col in enumerate(c)}
    models = list(dict.fromkeys(str(r["model"]) for r in rows if r.get("model") is not None))
    columns, matrix = [], []
    for mod in models:
        for d in DOMAINS:
            columns.append(f"{mod}: {d}")
    better = {"compressed": 0, "normal": 0, "equal": 0}
    for a in i:
        line = []
        for mod in models:
            pair = [cells.get((a, str((mod, d)))) for d in DOMAINS]
            line += pair
            if all(is_number(v) for v in pair):
                better["equal" if pair[0] == pair[1] else "compressed" if pair[0] < pair[1] else "normal"] += 1
        matrix.append(line)
    n = sum(better.values())
    note = (
        f"Over {n} (attack, model) pairs measured in both domains, the compressed domain has the lower BER in "
        f"{better['compressed']}, the normal domain in {better['normal']}, and they tie in {better['equal']}."
    )
    return Table(
        "table_ber_comparison",
        "BER, compressed vs normal domain",
        i,
        columns,
        matrix,
        corner="attack / model: domain",
        note=note,
        counts=better,
    )


def _model_domain(rows) -> Callable[[dict], object]:
    """Column label: the model, with its domain when the rows span several domains."""
    several = len({r.get("domain") for r in rows}) > 1

    def label(row):
        if row.get("model") is None:
            return None
        return f"{row['model']}: {row['domain']}" if several and row.get("domain") else row["model"]

    return label


def distortion_tables(rows) -> list[Table]:
    """Hausdorff and MRMS (relative to the bbox diagonal) per attack per model, from attacked rows that carry them."""
    out = []
    for key, name, title in (
        ("hausdorff_rel", "table_hausdorff", "Surface Hausdorff distance / bbox diagonal, per attack"),
        ("mrms_rel", "table_mrms", "MRMS / bbox diagonal, per attack"),
    ):
        sel = [r for r in rows if r.get(key) is not None and r.get("attack", "none") != "none"]
        if not sel:
            continue
        i, c, m = pivot_table(sel, attack_label, _model_domain(sel), key)
        out.append(Table(name, title, i, c, m, corner="attack / model"))
    return out


def paper_tables(rows) -> list[Table]:
    """Every paper-style table the rows have the fields for, in the paper's order, then the distortion tables."""
    rows = list(rows)
    out = [compression_table(rows), performance_table(rows), *ber_tables(rows), comparison_table(rows), *distortion_tables(rows)]
    return [t for t in out if t is not None]
