"""Wavefront OBJ: ``v`` and ``f`` lines; everything else is ignored or counted.

Reading
    ``v x y z [w] [r g b]`` (extra columns ignored); ``f`` corners ``i``, ``i/t``, ``i/t/n``, ``i//n``, with
    1-based or negative (relative to the vertices defined so far) indices; polygons are fan-triangulated.
    ``vt vn vp g o s usemtl mtllib`` and ``#`` comments (whole-line or trailing) are ignored silently;
    other lines are ignored and counted in the warnings. The common case is parsed with numpy on the whole
    file (no per-vertex loop).
Writing
    ``v`` with Python's shortest round-trip float repr (bit-exact on reading back), ``f`` 1-based.
"""

from __future__ import annotations

import re

import numpy as np
from meshmark.plugins.io.common import (
    MeshFormatError,
    fan_triangulate,
    fromstring_numbers,
    normalize_text,
    parse_numbers,
    token_table,
)

__all__ = ["read_obj", "write_obj"]

_SILENT = {b"vt", b"vn", b"vp", b"g", b"o", b"s", b"usemtl", b"mtllib", b"#"}
_SLASH_TAIL = re.compile(rb"/[^ \n]*")
_COMMENT = re.compile(rb"#[^\n]*")


def read_obj(data: bytes, *, path=None):
    """Parse OBJ bytes.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    info : dict
        ``format``, ``encoding``, ``polygons`` (non-triangles triangulated), ``warnings``.
    """
    text = normalize_text(data, path=path, what="text OBJ")
    if b"#" in text:  # comments, whole-line or trailing ('f 1 2 3 # note')
        text = _COMMENT.sub(b"", text)
        if b" \n" in text or text.endswith(b" "):  # 'f 1 2 3 # note' left a trailing blank
            text = normalize_text(text, path=path)
    buf = np.frombuffer(text, dtype=np.uint8)
    is_nl = buf == 10
    nl = np.flatnonzero(is_nl)
    line_start = np.concatenate([[0], nl + 1])
    line_end = np.concatenate([nl, [buf.size]])
    nlines = line_start.size
    # classify by the first two bytes, vectorised: 'v ' and 'f ' are the hot path
    padded = np.concatenate([buf, np.array([10, 10], dtype=np.uint8)])
    c0, c1 = padded[line_start], padded[line_start + 1]
    is_v = (c0 == ord("v")) & (c1 == 32)
    is_f = (c0 == ord("f")) & (c1 == 32)
    rest = np.flatnonzero(~(is_v | is_f) & (c0 != 10) & (c0 != ord("#"))
                          & ~((c0 == ord("v")) & ((c1 == ord("t")) | (c1 == ord("n")))))

    def line(i):
        return text[line_start[i]: line_end[i]]

    ignored: dict[str, int] = {}
    first_unknown = None
    for i in rest:
        key = line(i).split(b" ", 1)[0]
        if key in _SILENT:
            continue
        if key == b"f" or key == b"v":  # bare 'f' / 'v' without data
            raise MeshFormatError(f"expected coordinates or corners after {key.decode()!r}, got nothing",
                                  path=path, line=int(i) + 1)
        name = key.decode("latin-1")[:20]
        ignored[name] = ignored.get(name, 0) + 1
        if first_unknown is None:
            first_unknown = int(i) + 1
    warnings = []
    if ignored:
        total = sum(ignored.values())
        kinds = ", ".join(f"{k!r} x{n}" for k, n in sorted(ignored.items()))
        warnings.append(f"ignored {total} lines of unknown kind ({kinds}; first at line {first_unknown})")

    v_rows = np.flatnonzero(is_v)
    f_rows = np.flatnonzero(is_f)
    v_line = v_rows + 1
    f_line = f_rows + 1
    if v_rows.size == 0:
        what = "an empty file" if not text else f"{nlines} lines without any"
        raise MeshFormatError(f"expected vertex ('v x y z') lines, got {what}", path=path)

    # per-line number of spaces (= tokens - 1 after normalisation)
    nonempty = line_end > line_start
    spaces = np.zeros(nlines, dtype=np.int64)
    if nonempty.any():
        # each sum runs to the next non-empty line's start: the bytes between are newlines, not spaces
        spaces[nonempty] = np.add.reduceat(buf == 32, line_start[nonempty], dtype=np.int64)
    line_id = None

    def payload(rows, prefix):
        """Bytes of the selected lines without their 2-byte 'v '/'f ' prefix, newline-separated."""
        nonlocal line_id
        first, last = int(rows[0]), int(rows[-1])
        if last - first + 1 == rows.size:  # one contiguous block: plain bytes operations
            block = text[line_start[first] + 2: line_end[last]]
            return block.replace(b"\n" + prefix, b"\n")
        if line_id is None:
            line_id = np.cumsum(is_nl, dtype=np.int32) - is_nl
        mask = np.zeros(nlines, dtype=bool)
        mask[rows] = True
        keep = mask[line_id] & (np.arange(buf.size, dtype=np.int64) - line_start[line_id] >= 2)
        return buf[keep].tobytes()

    # vertices
    V = None
    if np.all(spaces[v_rows] == 3):
        V = fromstring_numbers(payload(v_rows, b"v "), np.float64, 3 * v_rows.size)
    if V is not None:
        V = V.reshape(-1, 3)
    else:  # extra columns (w, colours) or a bad token: token table, with line numbers for errors
        toks, counts, starts = token_table([line(i) for i in v_rows])
        short = counts < 4
        if short.any():
            k = int(np.flatnonzero(short)[0])
            raise MeshFormatError(
                f"expected 'v x y z', got {counts[k] - 1} coordinate(s): {line(v_rows[k])[:60].decode('latin-1')!r}",
                path=path,
                line=int(v_line[k]),
            )
        cols = starts[:, None] + np.arange(1, 4)
        V = parse_numbers(toks[cols], np.float64, path=path, lines=np.repeat(v_line, 3).reshape(-1, 3),
                          what="vertex coordinate")

    # faces
    n_poly = 0
    if f_rows.size:
        blob = payload(f_rows, b"f ")
        if b"/" in blob:
            bad = re.search(rb"(?:^| )/", blob, re.M)
            if bad:
                k = blob.count(b"\n", 0, bad.start())
                raise MeshFormatError(
                    f"expected a vertex index before '/', got {line(f_rows[k])[:60].decode('latin-1')!r}",
                    path=path,
                    line=int(f_line[k]),
                )
            blob = _SLASH_TAIL.sub(b"", blob)
        corners = spaces[f_rows].astype(np.int64)  # 'f' + n corners -> n spaces
        few = corners < 3
        if few.any():
            k = int(np.flatnonzero(few)[0])
            raise MeshFormatError(
                f"expected a face with at least 3 vertices, got {int(corners[k])}", path=path, line=int(f_line[k])
            )
        corner_line = np.repeat(f_line, corners)
        raw = fromstring_numbers(blob, np.int64, int(corners.sum()))
        if raw is None:
            toks = np.array(blob.split())
            if toks.size != corners.sum():  # pragma: no cover - normalisation keeps one token per space
                raise MeshFormatError("could not split the face lines into vertex indices", path=path)
            raw = parse_numbers(toks, np.int64, path=path, lines=corner_line, what="face vertex index")
        zero = raw == 0
        if zero.any():
            k = int(np.flatnonzero(zero)[0])
            raise MeshFormatError("expected a 1-based or negative vertex index, got 0", path=path,
                                  line=int(corner_line[k]))
        if (raw < 0).any():
            # relative index: -1 is the last vertex defined before this line
            defined = np.searchsorted(v_line, corner_line)
            resolved = np.where(raw > 0, raw - 1, defined + raw)
        else:
            resolved = raw - 1
        nv = V.shape[0]
        bad = (resolved < 0) | (resolved >= nv)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise MeshFormatError(
                f"expected vertex index in 1..{nv} or -1..-(vertices defined so far), got {int(raw[k])} "
                f"(resolves to {int(resolved[k]) + 1})",
                path=path,
                line=int(corner_line[k]),
            )
        cstarts = np.zeros(corners.size, dtype=np.int64)
        np.cumsum(corners[:-1], out=cstarts[1:])
        F = fan_triangulate(resolved, corners, cstarts)
        n_poly = int((corners > 3).sum())
        if n_poly:
            warnings.append(f"triangulated {n_poly} polygons")
    else:
        F = np.zeros((0, 3), dtype=np.int64)
        warnings.append("no faces ('f' lines)")
    if not np.isfinite(V).all():
        k = int(np.flatnonzero(~np.isfinite(V).all(axis=1))[0])
        raise MeshFormatError(f"expected finite coordinates, got {V[k].tolist()}", path=path, line=int(v_line[k]))
    info = {"format": "obj", "encoding": "ascii", "polygons": n_poly, "warnings": warnings}
    return V, F, info


def write_obj(fh, V: np.ndarray, F: np.ndarray) -> None:
    """Write OBJ text to a binary file object (floats as shortest round-trip repr, faces 1-based)."""
    fh.write(f"# meshmark OBJ: {V.shape[0]} vertices, {F.shape[0]} triangles\n".encode())
    # one %-format over the flat list: half the time of a per-row f-string join
    if V.shape[0]:
        fh.write((("v %r %r %r\n" * V.shape[0]) % tuple(V.ravel().tolist())).encode())
    if F.shape[0]:
        fh.write((("f %d %d %d\n" * F.shape[0]) % tuple((F + 1).ravel().tolist())).encode())
