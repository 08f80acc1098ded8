"""Wavefront OBJ: ``v`` and ``f`` lines; everything else is ignored or counted.

Reading
    ``v x y z [w] [r g b]`` (extra columns ignored); ``f`` corners ``i``, ``i/t``, ``i/t/n``, ``i//n``, with
    1-based or negative (relative to the vertices defined so far) indices; polygons are fan-triangulated.
    ``vt vn vp g o s usemtl mtllib`` and ``#`` comments (whole-line or trailing) are ignored silently;
    other lines are ignored and counted in the warnings. The common case is parsed with numpy on the whole
    file (no per-vertex loop).
    ``_face_polygon`` maps each triangle to its ``f`` line.
Writing
    ``v`` with Python's shortest round-trip float repr (bit-exact on reading back), ``f`` 1-based.
Writing back (:func:`render_obj_document`)
    The file as read with only the ``x y z`` text of its ``v`` lines changed: every other line and byte
    (``vt``, ``vn``, ``f`` with slashes, polygons, groups, materials, comments, line endings, vertex
    colours after the coordinates) is kept; ``recompute_normals`` also rewrites the ``vn`` values.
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
from meshmark.plugins.io.textpatch import TextLayout, patch_numbers

__all__ = ["read_obj", "write_obj", "render_obj_document"]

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
        ``format``, ``encoding``, ``polygons`` (non-triangles triangulated), ``warnings``, and
        ``_face_polygon`` (the source ``f`` line, 0-based among the ``f`` lines, of each triangle).
    """
    lines = _ObjLines(normalize_text(data, path=path, what="text OBJ"), path)
    warnings = lines.unknown_line_warnings()
    if lines.v_rows.size == 0:
        what = "an empty file" if not lines.text else f"{lines.nlines} lines without any"
        raise MeshFormatError(f"expected vertex ('v x y z') lines, got {what}", path=path)
    V = _read_vertices(lines, path)
    n_poly = 0
    if lines.f_rows.size:
        F, corners = _read_faces(lines, V.shape[0], path)
        n_poly = int((corners > 3).sum())
        face_polygon = np.repeat(np.arange(corners.size, dtype=np.int64), corners - 2)
        if n_poly:
            warnings.append(f"triangulated {n_poly} polygons")
    else:
        F = np.zeros((0, 3), dtype=np.int64)
        face_polygon = np.zeros(0, dtype=np.int64)
        warnings.append("no faces ('f' lines)")
    if not np.isfinite(V).all():
        k = int(np.flatnonzero(~np.isfinite(V).all(axis=1))[0])
        raise MeshFormatError(f"expected finite coordinates, got {V[k].tolist()}", path=path,
                              line=int(lines.v_rows[k]) + 1)
    info = {"format": "obj", "encoding": "ascii", "polygons": n_poly, "warnings": warnings,
            "_face_polygon": face_polygon}
    return V, F, info


class _ObjLines:
    """Normalised OBJ text split into classified lines (vectorised on the first two bytes)."""

    def __init__(self, text: bytes, path):
        if b"#" in text:  # comments, whole-line or trailing ('f 1 2 3 # note')
            text = _COMMENT.sub(b"", text)
            if b" \n" in text or text.endswith(b" "):  # 'f 1 2 3 # note' left a trailing blank
                text = normalize_text(text, path=path)
        self.text, self.path = text, path
        buf = self.buf = np.frombuffer(text, dtype=np.uint8)
        self.is_nl = buf == 10
        nl = np.flatnonzero(self.is_nl)
        self.line_start = np.concatenate([[0], nl + 1])
        self.line_end = np.concatenate([nl, [buf.size]])
        self.nlines = self.line_start.size
        # 'v ' and 'f ' are the hot path
        padded = np.concatenate([buf, np.array([10, 10], dtype=np.uint8)])
        c0, c1 = padded[self.line_start], padded[self.line_start + 1]
        is_v = (c0 == ord("v")) & (c1 == 32)
        is_f = (c0 == ord("f")) & (c1 == 32)
        self.rest = np.flatnonzero(~(is_v | is_f) & (c0 != 10) & (c0 != ord("#"))
                                   & ~((c0 == ord("v")) & ((c1 == ord("t")) | (c1 == ord("n")))))
        self.v_rows, self.f_rows = np.flatnonzero(is_v), np.flatnonzero(is_f)
        # per-line number of spaces (= tokens - 1 after normalisation)
        nonempty = self.line_end > self.line_start
        self.spaces = np.zeros(self.nlines, dtype=np.int64)
        if nonempty.any():
            # each sum runs to the next non-empty line's start: the bytes between are newlines, not spaces
            self.spaces[nonempty] = np.add.reduceat(buf == 32, self.line_start[nonempty], dtype=np.int64)
        self._line_id = None

    def line(self, i) -> bytes:
        return self.text[self.line_start[i]: self.line_end[i]]

    def unknown_line_warnings(self) -> list[str]:
        """Refuse bare 'v'/'f' lines; count lines of unknown kind into a warning."""
        ignored: dict[str, int] = {}
        first_unknown = None
        for i in self.rest:
            key = self.line(i).split(b" ", 1)[0]
            if key in _SILENT:
                continue
            if key == b"f" or key == b"v":  # bare 'f' / 'v' without data
                raise MeshFormatError(f"expected coordinates or corners after {key.decode()!r}, got nothing",
                                      path=self.path, line=int(i) + 1)
            name = key.decode("latin-1")[:20]
            ignored[name] = ignored.get(name, 0) + 1
            if first_unknown is None:
                first_unknown = int(i) + 1
        if not ignored:
            return []
        total = sum(ignored.values())
        kinds = ", ".join(f"{k!r} x{n}" for k, n in sorted(ignored.items()))
        return [f"ignored {total} lines of unknown kind ({kinds}; first at line {first_unknown})"]

    def payload(self, rows, prefix) -> bytes:
        """Bytes of the selected lines without their 2-byte 'v '/'f ' prefix, newline-separated."""
        first, last = int(rows[0]), int(rows[-1])
        if last - first + 1 == rows.size:  # one contiguous block: plain bytes operations
            block = self.text[self.line_start[first] + 2: self.line_end[last]]
            return block.replace(b"\n" + prefix, b"\n")
        if self._line_id is None:
            self._line_id = np.cumsum(self.is_nl, dtype=np.int32) - self.is_nl
        line_id = self._line_id
        mask = np.zeros(self.nlines, dtype=bool)
        mask[rows] = True
        keep = mask[line_id] & (np.arange(self.buf.size, dtype=np.int64) - self.line_start[line_id] >= 2)
        return self.buf[keep].tobytes()


def _read_vertices(lines: _ObjLines, path) -> np.ndarray:
    v_rows = lines.v_rows
    v_line = v_rows + 1
    V = None
    if np.all(lines.spaces[v_rows] == 3):
        V = fromstring_numbers(lines.payload(v_rows, b"v "), np.float64, 3 * v_rows.size)
    if V is not None:
        return V.reshape(-1, 3)
    # extra columns (w, colours) or a bad token: token table, with line numbers for errors
    toks, counts, starts = token_table([lines.line(i) for i in v_rows])
    short = counts < 4
    if short.any():
        k = int(np.flatnonzero(short)[0])
        raise MeshFormatError(
            f"expected 'v x y z', got {counts[k] - 1} coordinate(s): {lines.line(v_rows[k])[:60].decode('latin-1')!r}",
            path=path,
            line=int(v_line[k]),
        )
    cols = starts[:, None] + np.arange(1, 4)
    return parse_numbers(toks[cols], np.float64, path=path, lines=np.repeat(v_line, 3).reshape(-1, 3),
                         what="vertex coordinate")


def _read_faces(lines: _ObjLines, nv: int, path):
    """Triangles (fan-triangulated polygons) and the corner count of each 'f' line."""
    f_rows = lines.f_rows
    f_line = f_rows + 1
    blob = lines.payload(f_rows, b"f ")
    if b"/" in blob:
        bad = re.search(rb"(?:^| )/", blob, re.M)
        if bad:
            k = blob.count(b"\n", 0, bad.start())
            raise MeshFormatError(
                f"expected a vertex index before '/', got {lines.line(f_rows[k])[:60].decode('latin-1')!r}",
                path=path,
                line=int(f_line[k]),
            )
        blob = _SLASH_TAIL.sub(b"", blob)
    corners = lines.spaces[f_rows].astype(np.int64)  # 'f' + n corners -> n spaces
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
    resolved = _resolve_indices(raw, corner_line, lines.v_rows + 1, nv, path)
    cstarts = np.zeros(corners.size, dtype=np.int64)
    np.cumsum(corners[:-1], out=cstarts[1:])
    return fan_triangulate(resolved, corners, cstarts), corners


def _resolve_indices(raw, corner_line, v_line, nv, path):
    """1-based and negative (relative) OBJ indices to 0-based ones, checked against ``nv``."""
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
    bad = (resolved < 0) | (resolved >= nv)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise MeshFormatError(
            f"expected vertex index in 1..{nv} or -1..-(vertices defined so far), got {int(raw[k])} "
            f"(resolves to {int(resolved[k]) + 1})",
            path=path,
            line=int(corner_line[k]),
        )
    return resolved


def write_obj(fh, V: np.ndarray, F: np.ndarray) -> None:
    """Write OBJ text to a binary file object (floats as shortest round-trip repr, faces 1-based)."""
    fh.write(f"# meshmark OBJ: {V.shape[0]} vertices, {F.shape[0]} triangles\n".encode())
    # one %-format over the flat list: half the time of a per-row f-string join
    if V.shape[0]:
        fh.write((("v %r %r %r\n" * V.shape[0]) % tuple(V.ravel().tolist())).encode())
    if F.shape[0]:
        fh.write((("f %d %d %d\n" * F.shape[0]) % tuple((F + 1).ravel().tolist())).encode())


def render_obj_document(data: bytes, V_old: np.ndarray, V_new: np.ndarray, *, recompute_normals: bool = False,
                        F: np.ndarray | None = None, face_polygon: np.ndarray | None = None) -> bytes:
    """The OBJ file *data* with the ``x y z`` text of its ``v`` lines replaced by ``V_new``.

    Every other byte is kept: ``vt``/``vn``/``f`` lines, polygons, groups, materials, comments, line
    endings, blanks and the columns after the coordinates (``w``, vertex colours). A coordinate whose value
    did not change keeps its text; a changed one is written as the shortest round-trip float repr.

    Parameters
    ----------
    data : bytes
        The file as read.
    V_old : (n, 3) float64
        The positions read from it.
    V_new : (n, 3) float64
        The positions to write.
    recompute_normals : bool
        Also rewrite the ``vn`` lines: each normal index gets the area-weighted normal of the polygons whose
        corners use it (hard edges and smoothing groups are kept, since they are encoded by the indices).
    F, face_polygon : (m, 3), (m,) int64, optional
        The triangles as read and their source ``f`` line (needed with ``recompute_normals``).
    """
    layout = TextLayout(data, comment=b"#")
    rows = layout.lines_starting_with(b"v")
    if rows.size != V_old.shape[0]:
        raise MeshFormatError(f"expected {V_old.shape[0]} 'v' lines in the kept OBJ text, found {rows.size}")
    begin, end = layout.spans(rows, 1, 3)
    if not recompute_normals:
        return patch_numbers(data, begin, end, V_old, V_new)
    vn_rows = layout.lines_starting_with(b"vn")
    if vn_rows.size == 0:
        return patch_numbers(data, begin, end, V_old, V_new)
    nb, ne = layout.spans(vn_rows, 1, 3)
    N_old = layout.values(nb, ne)
    N_new = _corner_normals(layout, V_new, F, face_polygon, vn_rows.size, N_old)
    return patch_numbers(data, np.concatenate([begin, nb]), np.concatenate([end, ne]),
                         np.concatenate([V_old, N_old]), np.concatenate([V_new, N_new]))


def _corner_normals(layout, V, F, face_polygon, n_normals, N_old):
    """Area-weighted polygon normals summed per ``vn`` index (the ``n`` of the ``f v/t/n`` corners)."""
    f_rows = layout.lines_starting_with(b"f")
    lo = np.searchsorted(layout.token_begin, layout.starts[f_rows]) + 1
    hi = np.searchsorted(layout.token_begin, layout.ends[f_rows])
    count = hi - lo
    tok = np.concatenate([np.arange(a, b) for a, b in zip(lo.tolist(), hi.tolist())]) if f_rows.size else lo
    corner_normal = np.array([_normal_index(layout.data[b:e]) for b, e in
                              zip(layout.token_begin[tok].tolist(), layout.token_end[tok].tolist())], dtype=np.int64)
    if corner_normal.size == 0 or (corner_normal == 0).all():
        return N_old
    # the normal index of each polygon corner, then of each triangle corner (fan: p0, pj, pj+1)
    cstart = np.cumsum(count) - count
    ntri = count - 2
    first = np.repeat(np.cumsum(ntri) - ntri, ntri)
    j = np.arange(int(ntri.sum())) - first + 1
    base = cstart[np.repeat(np.arange(count.size), ntri)]
    tri_normal = np.stack([corner_normal[base], corner_normal[base + j], corner_normal[base + j + 1]], axis=1)
    n_defined = np.searchsorted(layout.starts[layout.lines_starting_with(b"vn")],
                                layout.starts[f_rows])[np.repeat(np.arange(count.size), ntri)]
    tri_normal = np.where(tri_normal < 0, n_defined[:, None] + tri_normal, tri_normal - 1)
    from meshmark.plugins.geometry import face_area_vectors

    area_normal = face_area_vectors(V, F)
    used = tri_normal >= 0
    acc = np.zeros((n_normals, 3))
    for c in range(3):
        np.add.at(acc, tri_normal[used[:, c], c], area_normal[used[:, c]])
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.where(length > 0, acc / np.where(length > 0, length, 1.0), N_old)


def _normal_index(corner: bytes) -> int:
    """The normal index of an ``f`` corner (``v``, ``v/t``, ``v/t/n``, ``v//n``); 0 when it has none."""
    parts = corner.split(b"/")
    return int(parts[2]) if len(parts) > 2 and parts[2] else 0
