"""Result rows: the flat records every pipeline produces per item, and their normalization.

A *row* is a ``dict`` from ``str`` to a plain scalar (``str``, ``int``, ``float``, ``bool`` or ``None``).
Common keys (all optional; anything else may be added):

========================  =====================================================================
``model``                 model name (first segment of the lineage key)
``attack``                attack id: ``"none"``, ``"translate-1"``, ``"noise"``, ...
``strength``              attack strength (number or string), for sweeps
``key``                   lineage key, e.g. ``"bunny/attack=noise/intensity=0.003"``
``domain``                ``"compressed"`` or ``"normal"`` (the paper's two watermarking domains)
``ber``                   bit error rate (paper eq. 4.2)
``bit_errors``, ``bits``  error count and payload length
``detected``, ``p_value`` detection decision and its p-value
``hausdorff_rel``         symmetric surface Hausdorff / bbox diagonal
``mrms_rel``              MRMS / bbox diagonal
``seconds``               wall time of the item (other ``*_seconds`` keys: per-stage times)
========================  =====================================================================
"""

from __future__ import annotations

import math
import numbers

import numpy as np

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
]

ROW_KEYS = (
    "model",
    "attack",
    "strength",
    "key",
    "domain",
    "ber",
    "bit_errors",
    "bits",
    "detected",
    "p_value",
    "hausdorff_rel",
    "mrms_rel",
    "seconds",
)
DOMAINS = ("compressed", "normal")


def parse_lineage(key: str) -> dict:
    """Split a lineage key into named parts.

    The first segment is the model; ``name=value`` segments give ``name``; any other segment at
    position ``i`` (0-based, ``i >= 1``) gives ``"step<i>"``. A name already taken gets the position
    appended (``attack`` then ``attack2``). Values stay strings.

    Examples
    --------
    >>> parse_lineage("bunny/attack=noise/intensity=0.003")
    {'model': 'bunny', 'attack': 'noise', 'intensity': '0.003'}
    >>> parse_lineage("bunny/compressed/attack=none")
    {'model': 'bunny', 'step1': 'compressed', 'attack': 'none'}
    """
    if not isinstance(key, str):
        raise ValueError(f"a lineage key must be a str, got {type(key).__name__}")
    out: dict[str, str] = {}
    if not key:
        return out
    for i, segment in enumerate(key.split("/")):
        if "=" in segment:
            name, value = segment.split("=", 1)
            name = name.strip() or f"step{i}"
        elif i == 0:
            name, value = "model", segment
        else:
            name, value = f"step{i}", segment
        if name in out:
            name = f"{name}{i}"
        out[name] = value
    return out


def plain_value(key: str, value):
    """Convert *value* to a plain scalar (numpy scalars and 0-d arrays become Python numbers).

    Raises
    ------
    ValueError
        Naming *key*, when the value is a container, an array with more than one element or an object.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    raise ValueError(
        f"row value for {key!r} must be a plain scalar (str, int, float, bool or None), "
        f"got {type(value).__name__}: {str(value)[:60]}"
    )


def validate_row(row) -> dict:
    """Check that *row* is a flat ``dict`` of plain scalars with ``str`` keys; return a converted copy.

    Raises
    ------
    ValueError
        When *row* is not a dict, a key is not a ``str`` or a value is not a scalar (the message names the key).
    """
    if not isinstance(row, dict):
        raise ValueError(f"a result row must be a dict, got {type(row).__name__}")
    out = {}
    for k, v in row.items():
        if not isinstance(k, str):
            raise ValueError(f"row keys must be str, got {k!r} ({type(k).__name__})")
        out[k] = plain_value(k, v)
    return out


def _number_or_text(text: str):
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


def normalize_row(row) -> dict:
    """Validate a row and fill the common keys that its lineage ``key`` implies.

    From ``parse_lineage(row["key"])``: ``model`` and ``attack`` when absent; the other named parts
    when absent (numbers parsed); ``strength`` when absent and exactly one part besides model, attack
    and ``step<i>`` parts is present (``bunny/attack=noise/intensity=0.003`` gives ``strength=0.003``). (``domain`` is never a strength)
    ``attack`` defaults to ``"none"``. Values already in the row always win.
    """
    out = validate_row(row)
    key = out.get("key")
    if isinstance(key, str) and key:
        parts = parse_lineage(key)
        extra = [n for n in parts if n not in ("model", "attack", "domain") and not n.startswith("step")]
        for name, value in parts.items():
            if name not in out:
                out[name] = value if name in ("model", "attack") or name.startswith("step") else _number_or_text(value)
        if "strength" not in out and len(extra) == 1:
            out["strength"] = _number_or_text(parts[extra[0]])
    out.setdefault("attack", "none")
    return out


def normalize_rows(rows) -> list[dict]:
    """:func:`normalize_row` over a row or an iterable of rows (a ``dict`` counts as one row)."""
    if isinstance(rows, dict):
        rows = [rows]
    return [normalize_row(r) for r in rows]


def row_columns(rows) -> list[str]:
    """All keys in *rows*: the common ones (:data:`ROW_KEYS`) first in their order, then the rest by first appearance."""
    seen: dict[str, None] = {}
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    return [k for k in ROW_KEYS if k in seen] + [k for k in seen if k not in ROW_KEYS]


def is_number(value) -> bool:
    """True for int/float (not bool) values that are finite."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
