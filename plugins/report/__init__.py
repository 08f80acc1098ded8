"""Reports: result rows (:mod:`.rows`), tables (:mod:`.tables`), PNG figures (:mod:`.figures`) and the
``report.md`` document (:mod:`.document`). Plain functions; :mod:`meshmark.plugins.report.stages` holds the sinks."""

from meshmark.plugins.report.document import timing_summary, write_report
from meshmark.plugins.report.figures import (
    ber_bar_figure,
    ber_strength_figure,
    displacement_figure,
    strength_families,
)
from meshmark.plugins.report.layouts import (
    ber_tables,
    comparison_table,
    compression_table,
    distortion_tables,
    metric_table,
    paper_tables,
    performance_table,
)
from meshmark.plugins.report.paper import (
    PAPER_ATTACKS,
    attack_legend,
    paper_reference_tables,
    published_comparison,
)
from meshmark.plugins.report.rows import (
    DOMAINS,
    ROW_KEYS,
    is_number,
    normalize_row,
    normalize_rows,
    parse_lineage,
    plain_value,
    row_columns,
    validate_row,
)
from meshmark.plugins.report.tables import (
    Table,
    attack_label,
    format_value,
    markdown_table,
    matrix_markdown,
    pivot_table,
    read_jsonl,
    write_csv,
    write_jsonl,
)

__all__ = [
    "ROW_KEYS",
    "DOMAINS",
    "parse_lineage",
    "plain_value",
    "validate_row",
    "normalize_row",
    "normalize_rows",
    "row_columns",
    "is_number",
    "Table",
    "write_jsonl",
    "read_jsonl",
    "attack_label",
    "pivot_table",
    "format_value",
    "matrix_markdown",
    "markdown_table",
    "write_csv",
    "metric_table",
    "compression_table",
    "performance_table",
    "ber_tables",
    "comparison_table",
    "distortion_tables",
    "paper_tables",
    "PAPER_ATTACKS",
    "attack_legend",
    "paper_reference_tables",
    "published_comparison",
    "ber_bar_figure",
    "ber_strength_figure",
    "strength_families",
    "displacement_figure",
    "write_report",
    "timing_summary",
]
