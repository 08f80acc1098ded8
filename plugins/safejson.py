"""JSON from untrusted files with bounded size and nesting depth.

``json.loads`` recurses once per nesting level, so ``[[[[...]]]]`` in a file header raises
``RecursionError`` (or exhausts the C stack) instead of a clear error. :func:`loads_bounded` measures
the nesting depth first, on the text with its string literals removed (a vectorized bracket count),
and refuses headers that are too large or too deep with a ``ValueError`` naming the limit.
"""

from __future__ import annotations

import json
import re

import numpy as np

__all__ = ["JsonLimitError", "json_depth", "loads_bounded", "MAX_DEPTH"]

MAX_DEPTH = 32
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_OPEN = np.zeros(256, np.int8)
_OPEN[[ord("["), ord("{")]] = 1
_OPEN[[ord("]"), ord("}")]] = -1


class JsonLimitError(ValueError):
    """A JSON text is larger or more deeply nested than allowed, or not JSON."""


def json_depth(data: bytes) -> int:
    """The deepest nesting of arrays and objects in a JSON text (0 for a scalar).

    Parameters
    ----------
    data : bytes
        UTF-8 JSON text; brackets inside string literals are not counted.
    """
    bare = _STRING.sub(b'""', bytes(data))
    if not bare:
        return 0
    steps = _OPEN[np.frombuffer(bare, dtype=np.uint8)]
    return int(max(0, np.cumsum(steps, dtype=np.int64).max()))


def loads_bounded(data: bytes, *, what: str, max_bytes: int, max_depth: int = MAX_DEPTH):
    """Parse UTF-8 JSON *data* of at most *max_bytes* bytes and *max_depth* nesting levels.

    Parameters
    ----------
    data : bytes
    what : str
        Names the text in error messages (e.g. ``"record 'a.mmrec' header"``).
    max_bytes, max_depth : int

    Raises
    ------
    JsonLimitError
        Too large, too deep, not UTF-8, or not JSON (the message says which).
    """
    data = bytes(data)
    if len(data) > max_bytes:
        raise JsonLimitError(f"{what} is {len(data)} bytes of JSON, more than the limit of {max_bytes}")
    depth = json_depth(data)
    if depth > max_depth:
        raise JsonLimitError(f"{what} nests {depth} levels of JSON arrays/objects, more than the limit of {max_depth} "
                             "(a corrupt or hostile file)")
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise JsonLimitError(f"{what} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except (ValueError, RecursionError) as exc:
        raise JsonLimitError(f"{what} is not valid JSON ({type(exc).__name__}: {str(exc)[:80]})") from None
