"""STL, ASCII and binary.

Detection
    Binary when the size is exactly ``84 + 50 * n`` with ``n`` the little-endian uint32 at byte 80 -- many
    binary files start with the word ``solid`` too, so the prefix decides nothing. Otherwise ASCII when the
    text starts with ``solid``; otherwise an error that names both rules.
Shared vertices
    STL stores three positions per facet and no connectivity. Reading merges **bit-identical** positions
    (same float bits; ``0.0`` and ``-0.0`` stay distinct) into one vertex, numbered in order of first
    appearance (facet after facet, corner after corner). Vertices that no facet uses cannot be stored, so
    a round trip through STL returns ``V[unique corners in order of first use]`` and ``F`` relabelled.
Precision
    Binary STL is float32: a round trip moves each coordinate by at most half a float32 ulp (relative error
    <= 2**-24; the tests use ``rtol=6e-8``). Distinct float64 vertices that round to the same float32
    position merge. ASCII STL written here keeps the float64 shortest repr, so it is exact.
Writing back (:func:`render_stl_document`)
    Each facet's corners get the new positions of their merged vertices; the binary header, facet count,
    stored normals (unless recomputed) and attribute bytes, or the ASCII solid names and layout, are kept.
"""

from __future__ import annotations

import re

import numpy as np
from meshmark.plugins.geometry import face_normals
from meshmark.plugins.io.common import MeshFormatError, fromstring_numbers, normalize_text, parse_numbers
from meshmark.plugins.io.textpatch import TextLayout, patch_numbers

__all__ = ["read_stl", "write_stl", "merge_identical_corners", "is_binary_stl", "render_stl_document"]

_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
_VERTEX = re.compile(rb"^vertex (\S+ \S+ \S+)$", re.M)


def is_binary_stl(data: bytes) -> bool:
    """True when the size matches the binary layout ``84 + 50 * n`` for the count stored at byte 80."""
    if len(data) < 84:
        return False
    n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    return len(data) == 84 + 50 * n


def merge_identical_corners(P: np.ndarray):
    """Merge bit-identical corner positions.

    Parameters
    ----------
    P : (3m, 3) float
        Corner positions, facet after facet.

    Returns
    -------
    V : (n, 3) float64
        Distinct positions in order of first appearance.
    F : (m, 3) int64
        Triangles indexing ``V``.
    """
    P = np.ascontiguousarray(P)
    if P.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    key = P.view(np.dtype((np.void, P.dtype.itemsize * 3))).ravel()
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    V = P[first[order]].astype(np.float64)
    F = rank[inverse.ravel()].reshape(-1, 3).astype(np.int64)
    return V, F


def read_stl(data: bytes, *, path=None):
    """Parse STL bytes (binary or ASCII, see the module notes).

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    info : dict
        ``format``, ``encoding``, ``triangles``, ``merged_corners``, ``warnings``.
    """
    if not data:
        raise MeshFormatError("expected an STL file, got an empty file", path=path)
    if is_binary_stl(data):
        n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        rec = np.frombuffer(data, dtype=_RECORD, count=n, offset=84)
        P = np.ascontiguousarray(rec["corners"]).reshape(-1, 3)
        finite = np.isfinite(P).all(axis=1)
        if not finite.all():
            k = int(np.flatnonzero(~finite)[0]) // 3
            raise MeshFormatError(
                f"expected finite coordinates, facet {k} has NaN or infinite ones "
                f"({int((~finite).sum())} corners) -- is this really a binary STL?", path=path)
        encoding = "binary"
    else:
        looks_ascii = data.lstrip()[:5].lower() == b"solid" and b"\x00" not in data
        if not looks_ascii:
            if len(data) >= 84:
                n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
                raise MeshFormatError(
                    f"expected a binary STL of 84 + 50 * {n} = {84 + 50 * n} bytes (triangle count at byte "
                    f"80) or a text STL starting with 'solid', got {len(data)} bytes of binary data starting "
                    f"with {data[:12]!r} (truncated or not an STL)", path=path)
            raise MeshFormatError(f"expected an STL file (84-byte binary header or 'solid'), got {len(data)} "
                                  f"bytes", path=path)
        P = _read_ascii(data, path)
        encoding = "ascii"
    m = P.shape[0] // 3
    V, F = merge_identical_corners(P)
    info = {"format": "stl", "encoding": encoding, "triangles": m, "merged_corners": 3 * m - V.shape[0],
            "warnings": []}
    return V, F, info


def _read_ascii(data, path):
    text = normalize_text(data, path=path, what="text STL")
    rows = _VERTEX.findall(text)
    loops = text.count(b"\nouter loop") + text.startswith(b"outer loop")
    nvert = len(rows)
    if nvert == 0:
        raise MeshFormatError("expected 'vertex x y z' lines in an ASCII STL, found none", path=path)
    n_vertex_words = len(re.findall(rb"^vertex\b", text, re.M))
    if n_vertex_words != nvert:
        bad = next(m for m in re.finditer(rb"^vertex\b[^\n]*", text, re.M) if not _VERTEX.fullmatch(m.group()))
        raise MeshFormatError(f"expected 'vertex x y z', got {bad.group()[:60].decode('latin-1')!r}", path=path,
                              line=text.count(b"\n", 0, bad.start()) + 1)
    if nvert != 3 * loops:
        raise MeshFormatError(
            f"expected 3 vertices per 'outer loop' (triangles only), got {nvert} vertices in {loops} loops",
            path=path)
    P = fromstring_numbers(b" ".join(rows), np.float64, 3 * nvert)
    if P is None or not np.isfinite(P).all():  # slow path, to name the line
        found = list(_VERTEX.finditer(text))
        starts = np.fromiter((m.start() for m in found), dtype=np.int64, count=nvert)
        nl = np.flatnonzero(np.frombuffer(text, dtype=np.uint8) == 10)
        lines = np.searchsorted(nl, starts) + 1
        tok = np.array([m.group(1).split(b" ") for m in found])
        P = parse_numbers(tok, np.float64, path=path, lines=np.repeat(lines, 3).reshape(-1, 3),
                          what="vertex coordinate")
        finite = np.isfinite(P).all(axis=1)
        if not finite.all():
            k = int(np.flatnonzero(~finite)[0])
            raise MeshFormatError(f"expected finite coordinates, got {P[k].tolist()}", path=path,
                                  line=int(lines[k]))
    return P.reshape(-1, 3)


def write_stl(fh, V: np.ndarray, F: np.ndarray, *, binary: bool = True) -> None:
    """Write STL: binary float32 (default) or ASCII (vertices as float64 shortest repr, normals to 9 digits)."""
    m = F.shape[0]
    if binary:
        with np.errstate(over="ignore"):  # out-of-range values become inf and are refused just below
            V32 = V.astype(np.float32)
        if not np.isfinite(V32).all():
            raise ValueError("V has coordinates beyond the float32 range of binary STL (|x| > 3.4e38)")
        rec = np.zeros(m, dtype=_RECORD)
        rec["corners"] = V32[F]
        rec["normal"] = face_normals(V32.astype(np.float64), F)
        head = b"binary STL written by meshmark".ljust(80, b" ")
        fh.write(head)
        fh.write(np.array([m], dtype="<u4").tobytes())
        fh.write(rec.tobytes())
        return
    rows = np.hstack([face_normals(V, F), V[F].reshape(m, 9)]).tolist()
    facet = ("facet normal {:.9g} {:.9g} {:.9g}\nouter loop\nvertex {!r} {!r} {!r}\nvertex {!r} {!r} {!r}\n"
             "vertex {!r} {!r} {!r}\nendloop\nendfacet").format
    out = ["solid meshmark", *[facet(*r) for r in rows], "endsolid meshmark\n"]
    fh.write("\n".join(out).encode())


def render_stl_document(data: bytes, V_old: np.ndarray, V_new: np.ndarray, F: np.ndarray, *,
                        recompute_normals: bool = False) -> bytes:
    """The STL file *data* with each facet's corners moved to the new positions of their merged vertices.

    Binary: the 80-byte header, the facet count, each facet's normal (unless *recompute_normals*) and its
    2 attribute bytes are kept; corners are written as float32. ASCII: only the ``vertex`` coordinate text
    changes (and the ``facet normal`` text of moved facets with *recompute_normals*); the solid names,
    blanks and line endings stay. Corners whose position did not change keep their bytes.

    Parameters
    ----------
    data : bytes
    V_old, V_new : (n, 3) float64
        The merged vertices as read, and their new positions.
    F : (m, 3) int64
        The facets as read (facet ``k`` is record ``k``).
    """
    old = V_old[F]
    new = V_new[F]
    if is_binary_stl(data):
        out = bytearray(data)
        rec = np.frombuffer(out, dtype=_RECORD, count=F.shape[0], offset=84)
        with np.errstate(over="ignore"):
            new32 = new.astype(np.float32)
        if not np.isfinite(new32).all():
            raise ValueError("new positions exceed the float32 range of binary STL (|x| > 3.4e38)")
        changed = old != new
        corners = rec["corners"]
        corners[changed] = new32[changed]
        if recompute_normals:
            moved = changed.any(axis=(1, 2))
            P = corners[moved].astype(np.float64)
            rec["normal"][moved] = face_normals(P.reshape(-1, 3), np.arange(3 * P.shape[0]).reshape(-1, 3))
        return bytes(out)
    layout = TextLayout(data)
    rows = layout.lines_starting_with(b"vertex")
    begin, end = layout.spans(rows, 1, 3)
    if rows.size != 3 * F.shape[0]:
        raise MeshFormatError(f"expected {3 * F.shape[0]} 'vertex' lines in the kept STL text, found {rows.size}")
    begin_all, end_all = [begin], [end]
    old_all, new_all = [old.reshape(-1, 3)], [new.reshape(-1, 3)]
    if recompute_normals:
        facets = layout.lines_starting_with(b"facet")
        nb, ne = layout.spans(facets, 2, 3)
        N_old = layout.values(nb, ne)
        moved = (old != new).any(axis=(1, 2))
        N_new = N_old.copy()
        N_new[moved] = face_normals(V_new, F[moved])
        begin_all.append(nb)
        end_all.append(ne)
        old_all.append(N_old)
        new_all.append(N_new)
    return patch_numbers(data, np.concatenate(begin_all), np.concatenate(end_all), np.concatenate(old_all),
                         np.concatenate(new_all))
