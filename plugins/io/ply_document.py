"""Writing a PLY file back with new vertex positions, every other byte kept.

The header (format, comments, ``obj_info``, elements, properties) is kept as it is; so is every element
and property, in its type and order, ASCII or binary of either byte order. Only ``x``, ``y``, ``z`` of the
vertex element change, in their declared type (``float`` or ``double``; integer coordinates are rounded);
with ``recompute_normals`` the ``nx``, ``ny``, ``nz`` vertex properties are recomputed too (area-weighted
normals of the triangles). Unchanged values keep their bytes (ASCII: their text).

Nothing here imports ``flow``.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.geometry import vertex_normals
from meshmark.plugins.io.common import MeshFormatError
from meshmark.plugins.io.ply import _parse_header, _read_list_element, _scalar_dtype
from meshmark.plugins.io.textpatch import TextLayout, patch_numbers

__all__ = ["render_ply_document"]

_NORMALS = ("nx", "ny", "nz")


def render_ply_document(data: bytes, V_old: np.ndarray, V_new: np.ndarray, *, F: np.ndarray,
                        recompute_normals: bool = False) -> bytes:
    """The PLY file *data* with the vertex positions ``V_new`` (see the module notes).

    Parameters
    ----------
    data : bytes
        The file as read.
    V_old, V_new : (n, 3) float64
        The positions read from it and the positions to write.
    F : (m, 3) int64
        The triangles as read (for ``recompute_normals``).

    Raises
    ------
    MeshFormatError
        For a vertex element with list properties before or among its coordinates in a binary file.
    """
    encoding, elements, body_start, _ = _parse_header(data, None)
    vertex = next(e for e in elements if e.name == "vertex")
    names = ["x", "y", "z"]
    old, new = V_old, V_new
    if recompute_normals and all(vertex.prop(n) is not None for n in _NORMALS):
        names += list(_NORMALS)
        old = np.hstack([V_old, _current_normals(data, encoding, elements, vertex, body_start)])
        new = np.hstack([V_new, vertex_normals(V_new, F)])
    if encoding == "ascii":
        return _render_ascii(data, elements, vertex, body_start, names, old, new)
    order = "<" if encoding == "binary_little_endian" else ">"
    out = bytearray(data)
    rec = _binary_vertex_records(out, elements, vertex, body_start, order)
    for j, name in enumerate(names):
        field = f"p{vertex.properties.index(vertex.prop(name))}"
        changed = old[:, j] != new[:, j]
        values = new[changed, j]
        if rec.dtype[field].kind in "iu":
            info = np.iinfo(rec.dtype[field])
            values = np.clip(np.rint(values), info.min, info.max)
        rec[field][changed] = values
    return bytes(out)


def _binary_vertex_records(buf, elements, vertex, body_start, order):
    """A writable structured view of the vertex records of a binary PLY held in *buf*."""
    if any(p.is_list for p in vertex.properties):
        raise MeshFormatError("cannot write back a binary PLY whose vertex element has list properties; write "
                              "another format or a plain PLY (io.write keep_file=false)")
    body = memoryview(buf)[body_start:]
    offset = 0
    for elem in elements:
        if elem is vertex:
            break
        if any(p.is_list for p in elem.properties):
            offset, _ = _read_list_element(body, offset, elem, order, None)
        else:
            offset += elem.count * _scalar_dtype(elem, order).itemsize
    return np.frombuffer(buf, dtype=_scalar_dtype(vertex, order), count=vertex.count, offset=body_start + offset)


def _vertex_rows(layout: TextLayout, elements, vertex, body_start) -> np.ndarray:
    """Line numbers (0-based) of the vertex records of an ASCII PLY: the non-blank lines after the header."""
    body_rows = np.flatnonzero((layout.starts >= body_start) & (layout.tokens_in_line() > 0))
    skip = 0
    for elem in elements:
        if elem is vertex:
            break
        skip += elem.count
    return body_rows[skip: skip + vertex.count]


def _token_columns(vertex, names):
    if any(p.is_list for p in vertex.properties[: max(vertex.properties.index(vertex.prop(n)) for n in names) + 1]):
        raise MeshFormatError("cannot write back an ASCII PLY with vertex list properties before the coordinates; "
                              "write a plain PLY (io.write keep_file=false)")
    return [vertex.properties.index(vertex.prop(n)) for n in names]


def _render_ascii(data, elements, vertex, body_start, names, old, new):
    layout = TextLayout(data)
    rows = _vertex_rows(layout, elements, vertex, body_start)
    begin = np.empty((rows.size, len(names)), dtype=np.int64)
    end = np.empty_like(begin)
    for j, col in enumerate(_token_columns(vertex, names)):
        b, e = layout.spans(rows, col, 1)
        begin[:, j], end[:, j] = b[:, 0], e[:, 0]
    return patch_numbers(data, begin, end, old, new)


def _current_normals(data, encoding, elements, vertex, body_start):
    """The stored ``nx ny nz`` of every vertex, as float64."""
    if encoding == "ascii":
        layout = TextLayout(data)
        rows = _vertex_rows(layout, elements, vertex, body_start)
        cols = _token_columns(vertex, list(_NORMALS))
        spans = [layout.spans(rows, c, 1) for c in cols]
        return np.hstack([layout.values(b, e) for b, e in spans])
    order = "<" if encoding == "binary_little_endian" else ">"
    rec = _binary_vertex_records(bytearray(data), elements, vertex, body_start, order)
    return np.stack([rec[f"p{vertex.properties.index(vertex.prop(n))}"].astype(np.float64) for n in _NORMALS], 1)
