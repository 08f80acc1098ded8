"""The paper's own figures (Tables 4.1, 4.2, 4.3), transcribed, and the names of its attacks.

They let a report print the published values beside the measured ones. Attack ids are those of
``attack.paper`` (``plugins/attack``).
"""

from __future__ import annotations

from meshmark.plugins.report.tables import Table

__all__ = [
    "PAPER_ATTACKS",
    "PAPER_MODELS",
    "PAPER_BER_COMPRESSED",
    "PAPER_BER_NORMAL",
    "PAPER_PERFORMANCE",
    "paper_reference_tables",
    "attack_legend",
    "paper_model",
    "published_comparison",
]

PAPER_MODELS = ("angel", "happy", "horse", "cow", "dragon", "bunny")

# id -> the paper's wording (section 4.2)
PAPER_ATTACKS = {
    "lossy-compression": "Lossy compression",
    "translate-1": "Translation (x+20, y-5, z-13)",
    "translate-2": "Translation (x-2, y+13, z+5)",
    "rotate-y30": "Rotation (y 30°)",
    "rotate-x30-z60": "Rotation (x 30° and z 60°)",
    "scale-0.6-2-3": "Scale (x 0.6, y 2, z 3)",
    "scale-3-0.5-0.2": "Scale (x 3, y 0.5, z 0.2)",
    "subdivide-1to4": "Smoothing mesh with regular subdivisions 1:4 (midpoint reading)",
    "subdivide-loop": "Smoothing mesh with regular subdivisions 1:4 (Loop reading)",
}

# Table 4.2: BER of the paper's method (compressed domain); columns PAPER_MODELS
PAPER_BER_COMPRESSED = {
    "lossy-compression": (0.0291, 0.0535, 0.0945, 0.1764, 0.0665, 0.1160),
    "translate-1": (0.0018, 4.2725e-4, 0.0015, 2.4414e-4, 9.4604e-4, 5.4932e-4),
    "translate-2": (0.0011, 4.2705e-4, 0.0035, 2.4454e-4, 9.4613e-4, 5.4902e-4),
    "rotate-y30": (0.0020, 9.7656e-4, 0.0013, 3.0518e-4, 6.7139e-4, 0.0068),
    "rotate-x30-z60": (0.0026, 9.7436e-4, 0.0025, 3.0508e-4, 6.7139e-4, 0.0040),
    "scale-0.6-2-3": (8.2393e-4, 4.5746e-4, 1.5279e-4, 7.0180e-4, 5.1890e-4, 0.0042),
    "scale-3-0.5-0.2": (8.2397e-4, 4.5776e-4, 1.5259e-4, 7.0190e-4, 5.1880e-4, 0.0012),
    "subdivide-1to4": (0.0183, 0.0237, 0.0243, 0.0304, 0.0245, 0.0400),
}

# Table 4.3: BER of the reference method [13] (normal domain)
PAPER_BER_NORMAL = {
    "lossy-compression": (0.4888, 0.3052, 0.4272, 0.3709, 0.2374, 0.5432),
    "translate-1": (0.0012, 0.0014, 9.7656e-4, 6.1035e-4, 0.0024, 0.0015),
    "translate-2": (0.0011, 0.0017, 9.7666e-4, 6.1075e-4, 0.0022, 0.0019),
    "rotate-y30": (0.0025, 5.4932e-4, 0.0031, 0.0018, 0.0043, 8.5449e-4),
    "rotate-x30-z60": (0.0037, 5.4911e-4, 0.0039, 0.0012, 0.0053, 8.5489e-4),
    "scale-0.6-2-3": (0.0018, 0.0061, 0.0055, 0.0049, 0.0221, 0.0171),
    "scale-3-0.5-0.2": (0.0023, 0.0049, 0.0061, 0.0051, 0.0220, 0.0165),
    "subdivide-1to4": (0.1366, 0.1831, 0.3520, 0.2191, 0.3484, 0.4211),
}

# Table 4.1: geometric error and CPU time (s, MATLAB)
PAPER_PERFORMANCE = {
    "Geometric error": (0.0550, 0.0991, 0.1912, 0.2990, 0.02100, 0.0791),
    "Time processing (s)": (468.56, 703.26, 370.83, 94.59, 226.35, 532.92),
}


def _table(name, title, data, corner, note="") -> Table:
    return Table(name, title, list(data), list(PAPER_MODELS), [list(v) for v in data.values()], corner=corner, note=note)


def paper_reference_tables() -> list[Table]:
    """The paper's Tables 4.1, 4.2 and 4.3 as :class:`~plugins.report.tables.Table` objects."""
    return [
        _table("paper_table_4_1", "Paper Table 4.1 — performance (published)", PAPER_PERFORMANCE, "metric / model"),
        _table("paper_table_4_2", "Paper Table 4.2 — BER, compressed domain (published)", PAPER_BER_COMPRESSED, "attack / model"),
        _table("paper_table_4_3", "Paper Table 4.3 — BER, normal domain [13] (published)", PAPER_BER_NORMAL, "attack / model"),
    ]


def attack_legend(attacks) -> str:
    """``"id: paper wording"`` for the paper's attacks among *attacks*, joined with ``"; "`` ('' if none)."""
    return "; ".join(f"{a}: {PAPER_ATTACKS[a]}" for a in dict.fromkeys(attacks) if a in PAPER_ATTACKS)


def paper_model(name) -> str | None:
    """The paper model a run's model name refers to (``"bunny-libigl"`` -> ``"bunny"``), or ``None``."""
    text = str(name).lower()
    return next((m for m in PAPER_MODELS if m in text), None)


def published_comparison(rows, domain: str | None = "compressed") -> Table | None:
    """Measured BER beside the paper's (Table 4.2 for ``"compressed"``, 4.3 for ``"normal"``).

    Only the paper's attacks and the models whose names contain a paper model name are shown;
    rows with no ``domain`` count as the compressed domain. ``None`` when nothing matches.
    """
    published = PAPER_BER_COMPRESSED if domain in ("compressed", None) else PAPER_BER_NORMAL
    from meshmark.plugins.report.tables import pivot_table

    def in_domain(r):
        d = r.get("domain")
        return r.get("ber") is not None and (d == domain or (d is None and domain == "compressed"))

    sel = [r for r in rows if in_domain(r) and str(r.get("attack")) in published and paper_model(r.get("model", "")) and r.get("strength") is None]
    if not sel:
        return None
    attacks, models, m = pivot_table(sel, "attack", "model", "ber")
    columns, matrix = [], [[] for _ in attacks]
    for j, model in enumerate(models):
        k = PAPER_MODELS.index(paper_model(model))
        columns += [f"{model} measured", f"{PAPER_MODELS[k]} paper"]
        for i, a in enumerate(attacks):
            matrix[i] += [m[i][j], published[a][k]]
    table_no = "4.2" if published is PAPER_BER_COMPRESSED else "4.3"
    return Table(
        f"table_{table_no.replace('.', '_')}_vs_paper",
        f"BER measured vs published (paper Table {table_no}, {domain or 'compressed'} domain)",
        attacks,
        columns,
        matrix,
        corner="attack / model",
        note=attack_legend(attacks),
    )
