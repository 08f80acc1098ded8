"""Stanford PLY: ``ascii``, ``binary_little_endian`` and ``binary_big_endian``.

Reading
    The header is parsed into elements and properties (scalar or ``list``). ``vertex`` ``x, y, z`` may have
    any numeric type; other vertex properties are skipped. ``face`` ``vertex_indices`` (or ``vertex_index``)
    may use any count and index types; polygons are fan-triangulated; without a ``face`` element,
    ``tristrips`` ``vertex_indices`` strips (``-1`` restarts a strip) are unrolled into triangles; other
    face properties and other elements are skipped. Data beyond the declared counts is reported in the
    warnings (lines for ASCII, bytes for binary), as the OFF reader does. Binary elements without lists, and list elements whose lists all have the same
    length (all triangles), are read with one numpy structured dtype; only mixed polygon sizes fall back to a
    per-record loop. The file size is checked against what the header promises before anything is
    allocated.
Writing
    ``binary_little_endian`` by default: ``double x, y, z`` and ``list uchar int vertex_indices``
    (``uint`` when there are 2**31 or more vertices); ``ascii`` with shortest round-trip float repr.
    Writing a file back with new positions, everything else kept: :mod:`meshmark.plugins.io.ply_document`.
"""

from __future__ import annotations

import dataclasses
import re
import struct

import numpy as np
from meshmark.plugins.io.common import MeshFormatError, fan_triangulate, fromstring_numbers, parse_numbers

__all__ = ["read_ply", "write_ply", "strip_triangles", "PLY_TYPES"]

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_ENCODINGS = ("ascii", "binary_little_endian", "binary_big_endian")
_FACE_LISTS = ("vertex_indices", "vertex_index")
_MAX_HEADER = 1 << 20


@dataclasses.dataclass
class _Property:
    name: str
    type: str  # numpy code without byte order
    count_type: str | None = None  # set for list properties

    @property
    def is_list(self) -> bool:
        return self.count_type is not None


@dataclasses.dataclass
class _Element:
    name: str
    count: int
    line: int
    properties: list = dataclasses.field(default_factory=list)

    def prop(self, name):
        for p in self.properties:
            if p.name == name:
                return p
        return None


def _parse_header(data: bytes, path):
    if not data:
        raise MeshFormatError("expected a PLY file, got an empty file", path=path)
    if data.split(b"\n", 1)[0].rstrip(b"\r \t") != b"ply":
        raise MeshFormatError(f"expected the magic line 'ply', got {data[:20]!r}", path=path, line=1)
    m = re.search(rb"end_header[ \t]*\r?\n", data[:_MAX_HEADER])
    if m is None:
        m2 = re.search(rb"end_header[ \t]*\r?$", data[:_MAX_HEADER])
        if m2 is None:
            raise MeshFormatError("expected 'end_header' within the first 1 MiB, the header never ends",
                                  path=path)
        m = m2
    try:
        header = data[: m.start()].decode("ascii")
    except UnicodeDecodeError:
        raise MeshFormatError("expected an ASCII PLY header, got non-ASCII bytes", path=path) from None
    encoding = None
    elements: list[_Element] = []
    for lineno, raw in enumerate(header.splitlines(), start=1):
        words = raw.split()
        if not words or lineno == 1 and words == ["ply"]:
            continue
        key = words[0]
        if key in ("comment", "obj_info"):
            continue
        if key == "format":
            if len(words) < 2 or words[1] not in _ENCODINGS:
                raise MeshFormatError(f"expected 'format' one of {', '.join(_ENCODINGS)}, got {raw.strip()!r}",
                                      path=path, line=lineno)
            encoding = words[1]
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise MeshFormatError(f"expected 'element <name> <count>', got {raw.strip()!r}", path=path,
                                      line=lineno)
            elements.append(_Element(words[1], int(words[2]), lineno))
        elif key == "property":
            if not elements:
                raise MeshFormatError("expected 'element' before 'property'", path=path, line=lineno)
            if len(words) == 5 and words[1] == "list":
                ct, it = words[2], words[3]
                if ct not in PLY_TYPES or it not in PLY_TYPES:
                    raise MeshFormatError(f"expected PLY types ({', '.join(PLY_TYPES)}), got {raw.strip()!r}",
                                          path=path, line=lineno)
                if PLY_TYPES[ct][0] == "f":
                    raise MeshFormatError(f"expected an integer list count type, got {ct!r}", path=path,
                                          line=lineno)
                elements[-1].properties.append(_Property(words[4], PLY_TYPES[it], PLY_TYPES[ct]))
            elif len(words) == 3 and words[1] in PLY_TYPES:
                elements[-1].properties.append(_Property(words[2], PLY_TYPES[words[1]]))
            else:
                raise MeshFormatError(
                    f"expected 'property <type> <name>' or 'property list <count type> <type> <name>', "
                    f"got {raw.strip()!r}",
                    path=path,
                    line=lineno,
                )
        else:
            raise MeshFormatError(f"expected a PLY header keyword (format, element, property, comment), "
                                  f"got {key!r}", path=path, line=lineno)
    if encoding is None:
        raise MeshFormatError("expected a 'format' line in the PLY header, found none", path=path)
    header_lines = header.count("\n") + 2
    return encoding, elements, m.end(), header_lines


def _scalar_dtype(elem: _Element, order: str) -> np.dtype:
    return np.dtype([(f"p{i}", order + p.type) for i, p in enumerate(elem.properties)])


def read_ply(data: bytes, *, path=None):
    """Parse PLY bytes.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    info : dict
        ``format``, ``encoding``, ``polygons``, ``warnings``, ``elements`` (name -> count).
    """
    encoding, elements, body_start, header_lines = _parse_header(data, path)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise MeshFormatError(f"expected a 'vertex' element, the header has {[e.name for e in elements]}",
                              path=path)
    for axis in "xyz":
        p = vertex.prop(axis)
        if p is None:
            raise MeshFormatError(
                f"expected vertex property {axis!r}, got {[q.name for q in vertex.properties]}", path=path,
                line=vertex.line)
        if p.is_list:
            raise MeshFormatError(f"expected a scalar vertex property {axis!r}, got a list", path=path,
                                  line=vertex.line)
    face = next((e for e in elements if e.name == "face"), None)
    if face is None:  # triangle strips instead of faces
        face = next((e for e in elements if e.name == "tristrips"), None)
    face_prop = None
    if face is not None:
        face_prop = next((face.prop(n) for n in _FACE_LISTS if face.prop(n) is not None), None)
        if face_prop is None or not face_prop.is_list:
            raise MeshFormatError(
                f"expected a face list property 'vertex_indices' or 'vertex_index', got "
                f"{[q.name for q in face.properties]}", path=path, line=face.line)
        if face_prop.type[0] == "f":
            raise MeshFormatError("expected integer face vertex indices, got a float type", path=path,
                                  line=face.line)
    warnings = []
    skipped = [e.name for e in elements if e is not vertex and e is not face]
    if skipped:
        warnings.append(f"ignored elements {skipped}")
    extra_v = [p.name for p in vertex.properties if p.name not in ("x", "y", "z")]
    info = {"format": "ply", "encoding": encoding, "elements": {e.name: e.count for e in elements},
            "warnings": warnings}
    if extra_v:
        info["skipped_vertex_properties"] = extra_v
    if encoding == "ascii":
        V, corners, counts, face_lines, vlines, extra = _read_ascii(data, body_start, header_lines, elements,
                                                                    vertex, face, face_prop, path)
        if extra:
            warnings.append(f"ignored {extra} non-empty lines after the last declared element (the header "
                            f"promises {', '.join(f'{e.count} {e.name}' for e in elements)})")
    else:
        order = "<" if encoding == "binary_little_endian" else ">"
        V, corners, counts, extra = _read_binary(data, body_start, elements, vertex, face, face_prop, order, path)
        face_lines = vlines = None
        if extra:
            warnings.append(f"ignored {extra} bytes after the last declared element (the header promises "
                            f"{', '.join(f'{e.count} {e.name}' for e in elements)})")
    if face is not None and face.name == "tristrips":
        F, face_polygon = strip_triangles(corners, counts)
        n_poly, face_lines = 0, None
        warnings.append(f"unrolled {int(counts.size)} triangle strips into {F.shape[0]} triangles")
    else:
        F, n_poly = _faces(corners, counts, path, face_lines)
        face_polygon = np.repeat(np.arange(counts.size, dtype=np.int64), np.maximum(counts - 2, 0))
    if n_poly:
        warnings.append(f"triangulated {n_poly} polygons")
    if face is None:
        warnings.append("no 'face' element")
    info["polygons"] = n_poly
    info["_vertex_lines"] = vlines
    info["_face_lines"] = None if face_lines is None else np.repeat(face_lines, np.maximum(counts - 2, 0))
    info["_face_polygon"] = face_polygon
    return V, F, info


def strip_triangles(corners: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unroll PLY triangle strips (``tristrips`` lists, ``-1`` restarts a strip) into triangles.

    Triangle ``k`` of a strip is ``(s_k, s_k+1, s_k+2)`` for even ``k`` and ``(s_k+1, s_k, s_k+2)`` for odd
    ``k`` (alternate winding). Degenerate triangles (a repeated vertex, used to stitch strips) are dropped.

    Parameters
    ----------
    corners : (t,) int64
        All list entries, list after list.
    counts : (k,) int64
        Length of each list.

    Returns
    -------
    F : (m, 3) int64
    strip : (m,) int64
        The list (PLY record) each triangle came from.
    """
    corners = np.asarray(corners, dtype=np.int64)
    record = np.repeat(np.arange(counts.size, dtype=np.int64), counts)
    # a new strip starts at each record and after each -1; a strip's position restarts there
    boundary = np.ones(corners.size, dtype=bool)
    if corners.size:
        boundary[1:] = (record[1:] != record[:-1]) | (corners[:-1] < 0)
    strip_id = np.cumsum(boundary) - 1
    first = np.flatnonzero(boundary)
    pos = np.arange(corners.size) - first[strip_id]
    a = np.arange(max(corners.size - 2, 0))
    ok = (strip_id[a] == strip_id[a + 2]) & (corners[a] >= 0) & (corners[a + 1] >= 0) & (corners[a + 2] >= 0)
    a = a[ok]
    odd = pos[a] % 2 == 1
    F = np.stack([np.where(odd, corners[a + 1], corners[a]), np.where(odd, corners[a], corners[a + 1]),
                  corners[a + 2]], axis=1)
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    return F[keep], record[a][keep]


def _faces(corners, counts, path, face_lines):
    if counts is None or counts.size == 0:
        return np.zeros((0, 3), dtype=np.int64), 0
    few = counts < 3
    if few.any():
        k = int(np.flatnonzero(few)[0])
        raise MeshFormatError(f"expected a face with at least 3 vertices, face {k} has {int(counts[k])}",
                              path=path, line=None if face_lines is None else int(face_lines[k]))
    starts = np.zeros(counts.size, dtype=np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    F = fan_triangulate(corners, counts, starts)
    return F, int((counts > 3).sum())


# ---------------------------------------------------------------- binary


def _min_record_size(elem: _Element) -> int:
    return sum(np.dtype(p.count_type if p.is_list else p.type).itemsize for p in elem.properties)


def _read_binary(data, start, elements, vertex, face, face_prop, order, path):
    total = len(data) - start
    need = sum(e.count * _min_record_size(e) for e in elements)
    if need > total:
        promised = ", ".join(f"{e.count} {e.name}" for e in elements)
        raise MeshFormatError(
            f"truncated binary PLY: the header promises {promised} (at least {need} bytes after the header), "
            f"the file has {total}",
            path=path,
        )
    buf = memoryview(data)[start:]
    offset = 0
    V = corners = counts = None
    for elem in elements:
        if not any(p.is_list for p in elem.properties):  # (a face element always has its list)
            dt = _scalar_dtype(elem, order)
            if elem is vertex:
                rec = np.frombuffer(buf, dtype=dt, count=elem.count, offset=offset)
                names = [f"p{elem.properties.index(elem.prop(a))}" for a in "xyz"]
                V = np.stack([rec[n].astype(np.float64) for n in names], axis=1)
            offset += elem.count * dt.itemsize
            continue
        offset, cols = _read_list_element(buf, offset, elem, order, path,
                                          want=face_prop.name if elem is face else None)
        if elem is face:
            corners, counts = cols
        elif elem is vertex:  # vertex with list properties: positions are scalar columns
            V = np.stack([cols[a].astype(np.float64) for a in "xyz"], axis=1)
    if face is None:
        corners, counts = np.zeros(0, np.int64), np.zeros(0, np.int64)
    return V, corners, counts, total - offset


def _read_list_element(buf, offset, elem, order, path, want=None):
    """Read an element that has list properties. Returns (new offset, columns).

    For the face element, columns = (flat corner indices int64, counts int64); for other elements a dict of
    scalar columns (vertex) or None.
    """
    n = elem.count
    if n == 0:
        return offset, (np.zeros(0, np.int64), np.zeros(0, np.int64)) if want else {}
    # fast path: every list has the length of the first record's lists
    fixed = []
    pos = offset
    try:
        for p in elem.properties:
            if p.is_list:
                c = int(np.frombuffer(buf, dtype=order + p.count_type, count=1, offset=pos)[0])
                fixed.append((p, c))
                pos += np.dtype(p.count_type).itemsize + c * np.dtype(p.type).itemsize
            else:
                fixed.append((p, None))
                pos += np.dtype(p.type).itemsize
    except ValueError:
        raise MeshFormatError(f"truncated binary PLY inside element {elem.name!r}", path=path) from None
    if pos > len(buf):  # the first record already overruns the file: let the loop report where
        return _read_list_loop(buf, offset, elem, order, path, want)
    fields = []
    for i, (p, c) in enumerate(fixed):
        if c is None:
            fields.append((f"p{i}", order + p.type))
        else:
            fields.append((f"n{i}", order + p.count_type))
            fields.append((f"p{i}", order + p.type, (c,)))
    dt = np.dtype(fields)
    if offset + n * dt.itemsize <= len(buf):
        rec = np.frombuffer(buf, dtype=dt, count=n, offset=offset)
        if all(c is None or np.all(rec[f"n{i}"] == c) for i, (p, c) in enumerate(fixed)):
            return offset + n * dt.itemsize, _columns(rec, elem, fixed, want)
    return _read_list_loop(buf, offset, elem, order, path, want)


def _columns(rec, elem, fixed, want):
    if want is not None:
        i = next(i for i, (p, _c) in enumerate(fixed) if p.name == want)
        c = fixed[i][1]
        corners = rec[f"p{i}"].astype(np.int64).reshape(-1)
        return corners, np.full(rec.shape[0], c, dtype=np.int64)
    return {p.name: rec[f"p{i}"] for i, (p, c) in enumerate(fixed) if c is None}


def _read_list_loop(buf, offset, elem, order, path, want):
    """Fallback for lists of varying length (mixed polygon sizes).

    A Python loop only walks the record offsets (one ``struct.unpack_from`` per list); the values are
    then gathered with numpy.
    """
    n = elem.count
    size = len(buf)
    plan = []  # (name, struct code of the count or None, item dtype)
    for p in elem.properties:
        item = np.dtype(order + p.type)
        if p.is_list:
            ct = np.dtype(order + p.count_type)
            plan.append((p.name, struct.Struct(order + ct.char), item))
        else:
            plan.append((p.name, None, item))
    starts = {name: np.empty(n, dtype=np.int64) for name, _c, _i in plan}
    counts = {name: np.empty(n, dtype=np.int64) for name, c, _i in plan if c is not None}
    pos = offset
    for r in range(n):
        for name, ct, item in plan:
            if ct is None:
                starts[name][r] = pos
                pos += item.itemsize
                continue
            if pos + ct.size > size:
                raise _truncated(elem, r, path)
            c = ct.unpack_from(buf, pos)[0]
            if c < 0:
                raise MeshFormatError(f"expected a non-negative list length in {elem.name} {r}, got {c}",
                                      path=path)
            pos += ct.size
            starts[name][r] = pos
            counts[name][r] = c
            pos += c * item.itemsize
        if pos > size:
            raise _truncated(elem, r, path)
    raw = np.frombuffer(buf, dtype=np.uint8)

    def gather(first, item):
        at = first[:, None] + np.arange(item.itemsize)
        return np.ascontiguousarray(raw[at]).view(item).reshape(-1)

    if want is not None:
        item = next(i for name, _c, i in plan if name == want)
        c = counts[want]
        total = int(c.sum())
        cstart = np.cumsum(c) - c
        within = np.arange(total) - np.repeat(cstart, c)
        first = np.repeat(starts[want], c) + within * item.itemsize
        return pos, (gather(first, item).astype(np.int64), c)
    return pos, {name: gather(starts[name], item) for name, ct, item in plan if ct is None}


def _truncated(elem, r, path):
    return MeshFormatError(
        f"truncated binary PLY: the header promises {elem.count} {elem.name} records, the file ends inside "
        f"{elem.name} record {r}",
        path=path,
    )


# ---------------------------------------------------------------- ascii


def _read_ascii(data, start, header_lines, elements, vertex, face, face_prop, path):
    body = data[start:]
    if b"\x00" in body:
        raise MeshFormatError("expected ASCII PLY data, found binary bytes (NUL) after the header", path=path)
    lines = body.split(b"\n")
    # one record per line is what every writer does; blank lines are skipped
    if _has_blank_line(body.rstrip(b" \t\r\n")):
        rec_lines = [i for i, ln in enumerate(lines) if ln.strip()]
    else:
        rec_lines = range(len(lines) if lines[-1].strip() else len(lines) - 1)
    need = sum(e.count for e in elements)
    if need > len(rec_lines):
        promised = ", ".join(f"{e.count} {e.name}" for e in elements)
        raise MeshFormatError(
            f"truncated ASCII PLY: the header promises {promised} ({need} records, one per line), "
            f"the file has {len(rec_lines)} non-empty lines after the header",
            path=path,
        )
    row = 0
    V = corners = counts = face_lines = vlines = None
    for elem in elements:
        idx = rec_lines[row: row + elem.count]
        row += elem.count
        if elem is not vertex and elem is not face:
            continue
        line_no = np.asarray(idx, dtype=np.int64) + header_lines
        fast = _ascii_fast(lines, idx, elem, face_prop if elem is face else None)
        if fast is not None:
            if elem is vertex:
                vlines, V = line_no, fast
            else:
                face_lines, (corners, counts) = line_no, fast
            continue
        recs = [lines[i].split() for i in idx]
        if elem is vertex:
            vlines = line_no
            V = _ascii_vertices(recs, elem, line_no, path)
        else:
            face_lines = line_no
            corners, counts = _ascii_faces(recs, elem, face_prop, line_no, path)
    if face is None:
        corners, counts = np.zeros(0, np.int64), np.zeros(0, np.int64)
    extra = sum(1 for i in rec_lines[need:] if lines[i].strip())
    return V, corners, counts, face_lines, vlines, extra


def _has_blank_line(text: bytes) -> bool:
    """Whether a line is empty or blank (cheap substring tests first; the regex only when they hint)."""
    if text.startswith((b"\n", b"\r\n", b" ", b"\t")):
        return re.search(rb"(?:^|\n)[ \t\r]*\n", text) is not None
    buf = np.frombuffer(text, dtype=np.uint8)
    nl = np.flatnonzero(buf[:-1] == 10)  # text does not end with a newline (stripped)
    nxt = buf[nl + 1]
    if np.any(nxt == 10) or np.any((nxt == 13) & (buf[np.minimum(nl + 2, buf.size - 1)] == 10)):
        return True
    if np.any((nxt == 32) | (nxt == 9)):
        return re.search(rb"(?:^|\n)[ \t\r]*\n", text) is not None
    return False


def _ascii_fast(lines, idx, elem, face_prop):
    """Whole-block numpy parse of a list-free vertex element or an all-triangle face element, else None."""
    n = len(idx)
    if n == 0:
        return None
    if isinstance(idx, range):
        block = b"\n".join(lines[idx.start: idx.stop])
    else:
        block = b"\n".join([lines[i] for i in idx])
    if face_prop is None:
        if any(p.is_list for p in elem.properties):
            return None
        ncol = len(elem.properties)
        vals = fromstring_numbers(block, np.float64, n * ncol)
        if vals is None:
            return None
        cols = [elem.properties.index(elem.prop(a)) for a in "xyz"]
        return np.ascontiguousarray(vals.reshape(n, ncol)[:, cols])
    if len(elem.properties) != 1:
        return None
    vals = fromstring_numbers(block, np.int64, n * 4)
    if vals is None:
        return None
    vals = vals.reshape(n, 4)
    if not np.all(vals[:, 0] == 3):
        return None
    return np.ascontiguousarray(vals[:, 1:]).reshape(-1), np.full(n, 3, dtype=np.int64)


def _ascii_vertices(recs, elem, line_no, path):
    ncol = len(elem.properties)
    if not any(p.is_list for p in elem.properties):
        lengths = np.fromiter(map(len, recs), dtype=np.int64, count=len(recs))
        bad = lengths != ncol
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise MeshFormatError(f"expected {ncol} values for vertex {k}, got {int(lengths[k])}", path=path,
                                  line=int(line_no[k]))
        cols = [elem.properties.index(elem.prop(a)) for a in "xyz"]
        tok = np.array(recs, dtype=bytes).reshape(len(recs), ncol)[:, cols] if recs else np.zeros((0, 3), "S1")
        return parse_numbers(tok, np.float64, path=path, lines=np.repeat(line_no, 3).reshape(-1, 3),
                             what="vertex coordinate")
    out = np.empty((len(recs), 3))
    for k, toks in enumerate(recs):
        vals = _walk_record(toks, elem, path, int(line_no[k]))
        out[k] = [float(vals[a]) for a in "xyz"]
    return out


def _walk_record(toks, elem, path, line):
    vals, pos = {}, 0
    try:
        for p in elem.properties:
            if p.is_list:
                c = int(toks[pos])
                if c < 0:
                    raise ValueError
                if pos + 1 + c > len(toks):
                    raise IndexError
                vals[p.name] = toks[pos + 1: pos + 1 + c]
                pos += 1 + c
            else:
                vals[p.name] = toks[pos]
                pos += 1
    except IndexError:
        raise MeshFormatError(f"expected more values in this {elem.name} record ({len(toks)} found)",
                              path=path, line=line) from None
    except ValueError:
        raise MeshFormatError(f"expected a list length, got {toks[pos][:20]!r}", path=path, line=line) from None
    return vals


def _ascii_faces(recs, elem, face_prop, line_no, path):
    m = len(recs)
    if m == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if len(elem.properties) == 1:
        lengths = np.fromiter(map(len, recs), dtype=np.int64, count=m)
        flat = np.array([t for r in recs for t in r]) if lengths.sum() else np.zeros(0, "S1")
        starts = np.zeros(m, dtype=np.int64)
        np.cumsum(lengths[:-1], out=starts[1:])
        empty = lengths == 0
        if empty.any():
            k = int(np.flatnonzero(empty)[0])
            raise MeshFormatError("expected a face list length, got an empty record", path=path,
                                  line=int(line_no[k]))
        counts = parse_numbers(flat[starts], np.int64, path=path, lines=line_no, what="face list length")
        bad = lengths != counts + 1
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise MeshFormatError(
                f"expected {int(counts[k])} vertex indices after the list length, got {int(lengths[k] - 1)}",
                path=path, line=int(line_no[k]))
        keep = np.ones(flat.size, dtype=bool)
        keep[starts] = False
        corners = parse_numbers(flat[keep], np.int64, path=path, lines=np.repeat(line_no, counts),
                                what="face vertex index")
    else:
        lists = [_walk_record(r, elem, path, int(line_no[k]))[face_prop.name] for k, r in enumerate(recs)]
        counts = np.fromiter(map(len, lists), dtype=np.int64, count=m)
        flat = np.array([t for r in lists for t in r]) if counts.sum() else np.zeros(0, "S1")
        corners = parse_numbers(flat, np.int64, path=path, lines=np.repeat(line_no, counts),
                                what="face vertex index")
    return corners, counts


# ---------------------------------------------------------------- writing


def write_ply(fh, V: np.ndarray, F: np.ndarray, *, binary: bool = True) -> None:
    """Write PLY to a binary file object: binary little-endian (default) or ASCII."""
    n, m = V.shape[0], F.shape[0]
    itype = "int" if n < 2**31 else "uint"
    encoding = "binary_little_endian" if binary else "ascii"
    header = (
        f"ply\nformat {encoding} 1.0\ncomment written by meshmark\n"
        f"element vertex {n}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {m}\nproperty list uchar {itype} vertex_indices\nend_header\n"
    )
    fh.write(header.encode("ascii"))
    if binary:
        fh.write(np.ascontiguousarray(V, dtype="<f8").tobytes())
        rec = np.empty(m, dtype=[("n", "u1"), ("i", "<i4" if itype == "int" else "<u4", (3,))])
        rec["n"] = 3
        rec["i"] = F
        fh.write(rec.tobytes())
    else:
        if n:
            fh.write("\n".join([f"{x!r} {y!r} {z!r}" for x, y, z in V.tolist()]).encode())
            fh.write(b"\n")
        if m:
            fh.write("\n".join([f"3 {a} {b} {c}" for a, b, c in F.tolist()]).encode())
            fh.write(b"\n")
