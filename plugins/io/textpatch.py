"""Locating and rewriting number tokens in a text mesh file, leaving every other byte as it was.

The text-format documents (OBJ, ASCII PLY, OFF, ASCII STL) keep the bytes they read; writing new
positions replaces the coordinate tokens of the vertex records and nothing else (line endings, blanks,
comments, trailing columns stay). Lines end at ``\\n``, ``\\r\\n`` or a lone ``\\r``; tokens are runs of
bytes other than blanks (space, tab, form feed, vertical tab) and line ends. Vectorised with numpy.

Nothing here imports ``flow``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TextLayout", "line_bounds", "patch_numbers", "format_number"]

_IS_BLANK = np.zeros(256, dtype=bool)
_IS_BLANK[[32, 9, 11, 12, 10, 13]] = True  # blanks and line ends: what separates tokens


def line_bounds(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Start and (exclusive) end of each line's content, line endings excluded.

    Parameters
    ----------
    data : bytes

    Returns
    -------
    starts, ends : (k,) int64
        ``data[starts[i]:ends[i]]`` is line ``i`` (0-based) without its line ending.
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    n = buf.size
    lf = np.flatnonzero(buf == 10)
    cr = np.flatnonzero(buf == 13)
    lone_cr = cr[(cr + 1 >= n) | (buf[np.minimum(cr + 1, n - 1)] != 10)] if cr.size else cr
    crlf = lf[(lf > 0) & (buf[np.maximum(lf - 1, 0)] == 13)]
    plain_lf = np.setdiff1d(lf, crlf, assume_unique=True)
    ends = np.sort(np.concatenate([plain_lf, crlf - 1, lone_cr]))
    next_start = np.sort(np.concatenate([lf, lone_cr])) + 1
    starts = np.concatenate([[0], next_start]).astype(np.int64)
    ends = np.concatenate([ends, [n]]).astype(np.int64)
    if starts[-1] == n and n > 0:  # the file ends with a line ending: no empty last line
        starts, ends = starts[:-1], ends[:-1]
    return starts, ends


class TextLayout:
    """Tokens of a text file: where each line's tokens begin and end.

    Parameters
    ----------
    data : bytes
    comment : bytes, optional
        A byte starting a comment that runs to the end of the line (``b"#"``); tokens stop there.

    Attributes
    ----------
    starts, ends : (k,) int64
        Line content bounds (``ends`` cut at the comment).
    token_begin, token_end : (t,) int64
        Byte bounds of every token, in file order.
    """

    def __init__(self, data: bytes, *, comment: bytes | None = None):
        self.data = data
        buf = np.frombuffer(data, dtype=np.uint8)
        self.buf = buf
        self.starts, self.ends = line_bounds(data)
        blank = _IS_BLANK[buf]
        if comment is not None and comment in data:
            hashes = np.flatnonzero(buf == comment[0])
            k = np.searchsorted(hashes, self.starts)
            first = hashes[np.minimum(k, hashes.size - 1)]
            inside = (k < hashes.size) & (first < self.ends)
            self.ends = np.where(inside, first, self.ends)
            blank[hashes] = True  # a comment ends the token before it
        nonblank = ~blank
        prev_blank = np.concatenate([[True], blank[:-1]])
        next_blank = np.concatenate([blank[1:], [True]])
        self.token_begin = np.flatnonzero(nonblank & prev_blank).astype(np.int64)
        self.token_end = np.flatnonzero(nonblank & next_blank).astype(np.int64) + 1

    @property
    def n_lines(self) -> int:
        return int(self.starts.size)

    def first_token(self) -> np.ndarray:
        """Index (into ``token_begin``) of each line's first token, ``-1`` for lines without one."""
        k = np.searchsorted(self.token_begin, self.starts)
        ok = k < self.token_begin.size
        ok[ok] = self.token_begin[k[ok]] < self.ends[ok]
        return np.where(ok, k, -1)

    def tokens_in_line(self) -> np.ndarray:
        """Number of tokens of each line (before any comment)."""
        lo = np.searchsorted(self.token_begin, self.starts)
        hi = np.searchsorted(self.token_begin, self.ends)
        return (hi - lo).astype(np.int64)

    def lines_starting_with(self, word: bytes) -> np.ndarray:
        """Rows (0-based line numbers) whose first token is exactly ``word``."""
        k = self.first_token()
        has = k >= 0
        rows = np.flatnonzero(has)
        kk = k[rows]
        size = self.token_end[kk] - self.token_begin[kk]
        keep = size == len(word)
        for i, byte in enumerate(word):
            keep &= self.buf[np.minimum(self.token_begin[kk] + i, self.buf.size - 1)] == byte
        return rows[keep]

    def spans(self, rows: np.ndarray, first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Byte bounds of tokens ``first .. first+count-1`` (0-based within the line) of the given lines.

        Raises
        ------
        ValueError
            When a line has fewer tokens.
        """
        rows = np.asarray(rows, dtype=np.int64)
        k = np.searchsorted(self.token_begin, self.starts[rows])[:, None] + first + np.arange(count)
        inside = k < self.token_begin.size
        inside[inside] = self.token_begin[k[inside]] < self.ends[rows][:, None].repeat(count, 1)[inside]
        if not inside.all():
            r = int(rows[np.flatnonzero(~inside.all(axis=1))[0]])
            raise ValueError(f"line {r + 1} has fewer than {first + count} tokens")
        return self.token_begin[k], self.token_end[k]

    def values(self, begin: np.ndarray, end: np.ndarray) -> np.ndarray:
        """The tokens between ``begin`` and ``end`` parsed as float64 (same shape)."""
        flat = [self.data[b:e] for b, e in zip(begin.ravel().tolist(), end.ravel().tolist())]
        return np.array(flat, dtype=bytes).astype(np.float64).reshape(begin.shape)


def format_number(x: float) -> bytes:
    """Python's shortest round-trip repr: reading it back gives the same float64."""
    return repr(float(x)).encode("ascii")


def patch_numbers(data: bytes, begin: np.ndarray, end: np.ndarray, old: np.ndarray, new: np.ndarray) -> bytes:
    """Replace the number tokens whose value changed; every other byte is kept.

    Parameters
    ----------
    data : bytes
    begin, end : (n, k) int64
        Byte bounds of the tokens (non-overlapping).
    old : (n, k) float64
        Their values as read.
    new : (n, k) float64
        The values to write; a token equal to its old value keeps its text.

    Returns
    -------
    bytes
    """
    changed = np.asarray(old, dtype=np.float64) != np.asarray(new, dtype=np.float64)
    if not changed.any():
        return data
    b = begin[changed]
    e = end[changed]
    order = np.argsort(b, kind="stable")
    b, e = b[order].tolist(), e[order].tolist()
    values = np.asarray(new, dtype=np.float64)[changed][order].tolist()
    texts = (("%r " * len(values)) % tuple(values)).encode("ascii").split(b" ")[:-1]  # one format call
    gaps_from = [0, *e]
    gaps_to = [*b, len(data)]
    pieces = [None] * (2 * len(b) + 1)
    pieces[0::2] = [data[lo:hi] for lo, hi in zip(gaps_from, gaps_to)]
    pieces[1::2] = texts
    return b"".join(pieces)
