"""Shared pieces of the mesh readers and writers: the error type, text tokenising, fan triangulation,
final validation of what was read, and atomic, overwrite-refusing writes.

Nothing here imports ``flow``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

__all__ = [
    "MeshFormatError",
    "normalize_text",
    "token_table",
    "fan_triangulate",
    "parse_numbers",
    "fromstring_numbers",
    "finish_mesh",
    "atomic_write",
]


class MeshFormatError(ValueError):
    """A mesh file that cannot be read as the format its extension names.

    Parameters
    ----------
    message : str
        What was expected and what came.
    path : str or Path, optional
        The file.
    line : int, optional
        1-based line number in a text file, when known.

    Attributes
    ----------
    path : str or None
    line : int or None
    message : str
        The message without the ``path:line:`` prefix.
    """

    def __init__(self, message: str, *, path: str | os.PathLike | None = None, line: int | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.line = None if line is None else int(line)
        where = self.path or "<mesh>"
        if self.line is not None:
            where += f":{self.line}"
        super().__init__(f"{where}: {message}")

    def __reduce__(self):  # picklable with its keyword arguments
        return (_rebuild_error, (self.message, self.path, self.line))


def _rebuild_error(message, path, line):
    return MeshFormatError(message, path=path, line=line)


_CRLF = re.compile(rb"\r\n?")
_SPACES = re.compile(rb"  +")
_TO_SPACE = bytes.maketrans(b"\t\f\v", b"   ")
_EDGE_BLANKS = re.compile(rb" ?\n ?")


def normalize_text(data: bytes, *, path=None, what: str = "text") -> bytes:
    """Unify line endings and whitespace of a text mesh file.

    Every line ending becomes ``\\n``, every run of blanks a single space, and lines lose leading and
    trailing blanks, so that the number of tokens of a line is its number of spaces plus one. Line
    numbers are preserved.

    Raises
    ------
    MeshFormatError
        When the bytes contain NUL characters (binary data in a text format).
    """
    nul = data.find(b"\x00")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        raise MeshFormatError(
            f"expected a {what} file, found binary data (a NUL byte at offset {nul})", path=path, line=line
        )
    # each rewrite runs only when needed: a clean file is scanned, not copied
    if b"\r" in data:
        data = _CRLF.sub(b"\n", data)
    if b"\t" in data or b"\f" in data or b"\v" in data:
        data = data.translate(_TO_SPACE)
    double, edge = _space_layout(data)
    if double:
        data = _SPACES.sub(b" ", data)
    if edge:
        data = _EDGE_BLANKS.sub(b"\n", data)
    return data.strip(b" ")


def _space_layout(data: bytes) -> tuple[bool, bool]:
    """(a space follows a space, a space touches a line end), found with numpy rather than substring search
    (``b"  " in data`` is slow when spaces are frequent)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    sp = np.flatnonzero(buf == 32)
    if sp.size == 0:
        return False, False
    after = buf[np.minimum(sp + 1, buf.size - 1)]
    before = buf[np.maximum(sp - 1, 0)]
    double = bool(np.any(after[:-1] == 32) if sp[-1] == buf.size - 1 else np.any(after == 32))
    edge = bool(np.any(after == 10) or np.any(before == 10))
    return double, edge


def token_table(lines: list[bytes]):
    """Split normalised, non-empty lines into one flat token array.

    Parameters
    ----------
    lines : list of bytes
        Lines as produced by :func:`normalize_text` (single spaces, no blanks at either end), none empty.

    Returns
    -------
    tokens : (t,) bytes array
        All tokens, line after line.
    counts : (k,) int64
        Number of tokens of each line.
    starts : (k,) int64
        Index in ``tokens`` of each line's first token.
    """
    if not lines:
        return np.zeros(0, dtype="S1"), np.zeros(0, np.int64), np.zeros(0, np.int64)
    blob = b"\n".join(lines)
    buf = np.frombuffer(blob, dtype=np.uint8)
    line_id = np.cumsum(buf == 10)
    counts = np.bincount(line_id[buf == 32], minlength=len(lines)).astype(np.int64) + 1
    tokens = np.array(blob.split())
    starts = np.zeros(len(lines), dtype=np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    return tokens, counts, starts


def parse_numbers(tokens: np.ndarray, dtype, *, path=None, lines=None, token_line=None, what="number"):
    """Convert a bytes token array to numbers, reporting the first bad token with its line.

    Parameters
    ----------
    tokens : (...) bytes array
    dtype : numpy dtype
        ``float64`` or ``int64``.
    lines : (...) int array, optional
        Line number of each token (same shape), for the error message.
    token_line : callable, optional
        ``token_line(flat_index) -> line`` when ``lines`` is not given.
    """
    try:
        return tokens.astype(dtype)
    except (ValueError, OverflowError):
        pass
    flat = tokens.ravel()
    conv = float if np.dtype(dtype).kind == "f" else _int64
    for i, tok in enumerate(flat):
        try:
            conv(tok)
        except (ValueError, OverflowError):
            line = None
            if lines is not None:
                line = int(np.asarray(lines).ravel()[i])
            elif token_line is not None:
                line = token_line(i)
            shown = tok.decode("latin-1")[:40]
            kind = "a number" if conv is float else "a 64-bit integer"
            raise MeshFormatError(f"expected {kind} ({what}), got {shown!r}", path=path, line=line) from None
    raise MeshFormatError(f"could not convert the {what} values", path=path)  # pragma: no cover


def fromstring_numbers(blob: bytes, dtype, expected: int):
    """Parse whitespace-separated numbers with numpy's C text parser.

    Returns
    -------
    (expected,) array or None
        None when a token is not a number of that type or the count differs (the caller then takes a
        slower path that names the bad token and its line).
    """
    try:
        out = np.fromstring(blob, dtype=dtype, sep=" ")
    except ValueError:
        return None
    if out.size != expected:
        return None
    if out.dtype.kind in "iu" and out.size:
        info = np.iinfo(out.dtype)
        if out.max() == info.max or out.min() == info.min:  # numpy saturates on overflow: re-check
            return None
    return out


def _int64(token: bytes) -> int:
    value = int(token)
    if not -(2**63) <= value < 2**63:
        raise OverflowError(token)
    return value


def fan_triangulate(indices: np.ndarray, counts: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons stored as a flat index array.

    Parameters
    ----------
    indices : (t,) int64
        Corner indices of all polygons.
    counts : (k,) int64
        Number of corners of each polygon (all >= 3).
    starts : (k,) int64
        Offset of each polygon's first corner in ``indices``.

    Returns
    -------
    F : (sum(counts - 2), 3) int64
        Triangles ``(p0, p_j, p_j+1)`` for ``j = 1 .. n-2``, polygon after polygon.
    """
    counts = np.asarray(counts, dtype=np.int64)
    if counts.size and np.all(counts == 3):
        return np.ascontiguousarray(indices[starts[:, None] + np.arange(3)])
    ntri = counts - 2
    total = int(ntri.sum())
    owner = np.repeat(np.arange(counts.size), ntri)
    first = np.repeat(np.cumsum(ntri) - ntri, ntri)
    j = np.arange(total) - first + 1
    base = starts[owner]
    return np.stack([indices[base], indices[base + j], indices[base + j + 1]], axis=1).astype(np.int64)


def finish_mesh(V, F, *, path=None, vertex_lines=None, face_lines=None, what_vertex="vertex", what_face="face"):
    """Check what a reader produced: finite coordinates, indices inside ``0 .. n-1``.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    vertex_lines, face_lines : (n,), (m,) int, optional
        Line number (text formats) of each vertex and each triangle, for the error message.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    """
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.ascontiguousarray(F, dtype=np.int64).reshape(-1, 3)
    if V.shape[0] == 0:
        raise MeshFormatError("expected at least one vertex, the file defines none", path=path)
    finite = np.isfinite(V).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        line = None if vertex_lines is None else int(vertex_lines[k])
        raise MeshFormatError(
            f"expected finite coordinates, {what_vertex} {k} is {V[k].tolist()} "
            f"({int((~finite).sum())} vertices with NaN or infinite coordinates)",
            path=path,
            line=line,
        )
    if F.size:
        bad = (F < 0) | (F >= V.shape[0])
        if bad.any():
            r = int(np.flatnonzero(bad.any(axis=1))[0])
            value = int(F[r][bad[r]][0])
            line = None if face_lines is None else int(face_lines[r])
            raise MeshFormatError(
                f"expected vertex indices in 0..{V.shape[0] - 1} (0-based), {what_face} {r} refers to "
                f"vertex {value}",
                path=path,
                line=line,
            )
    return V, F


def atomic_write(path, write, *, force: bool = False, protect=()) -> Path:
    """Write a file atomically, through meshmark's one writer (:func:`meshmark.flow.files.write_file`).

    Parameters
    ----------
    path : str or Path
        Destination; its folder must exist.
    write : callable
        ``write(binary_file_object)`` producing the content.
    force : bool
        Allow replacing an existing file.
    protect : iterable of str or Path
        Files that are never overwritten, even with ``force=True`` (the inputs of a run; the running
        pipeline's registered inputs are refused as well).

    Returns
    -------
    Path
        The written path.

    Raises
    ------
    FileExistsError
        When ``path`` exists and ``force`` is false, or when it is one of ``protect``.
    FileNotFoundError
        When the destination folder does not exist.
    """
    from meshmark.flow.files import write_file

    return write_file(path, write, force=force, inputs=tuple(protect))
