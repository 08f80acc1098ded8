"""Object File Format (Geomview OFF), text only.

Reading
    An optional ``OFF`` keyword (alone or followed by the counts on the same line), then ``nv nf [ne]``,
    ``nv`` vertex lines ``x y z`` and ``nf`` face lines ``n i1 .. in [colour]``; ``#`` starts a comment
    anywhere; blank lines are skipped. Polygons are fan-triangulated. ``COFF``, ``NOFF``, ``CNOFF``,
    ``STOFF`` (colours, normals, texture coordinates per vertex) are read for positions only, with a
    warning. ``4OFF``, ``nOFF`` (other dimensions) and ``OFF BINARY`` are refused with a clear message.
    Vertex records are one per line; a face record may span several lines (its indices continued on the
    next lines); values after the needed ones on a face record's last line (colours) belong to it.
Writing
    ``OFF``, ``nv nf 0``, vertices with shortest round-trip float repr, ``3 a b c`` faces.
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

__all__ = ["read_off", "write_off", "render_off_document"]

_COMMENT = re.compile(rb"#[^\n]*")
_VARIANTS = {"OFF", "COFF", "NOFF", "CNOFF", "STOFF", "STCOFF", "STNOFF", "STCNOFF"}


def read_off(data: bytes, *, path=None):
    """Parse OFF bytes.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    info : dict
    """
    if not data.strip():
        raise MeshFormatError("expected an OFF file, got an empty file", path=path)
    text = normalize_text(_COMMENT.sub(b"", data), path=path, what="text OFF")
    all_lines = text.split(b"\n")
    keep = [i for i, ln in enumerate(all_lines) if ln]
    if not keep:
        raise MeshFormatError("expected an OFF file, got only comments and blank lines", path=path)
    lines = [all_lines[i] for i in keep]
    line_no = np.asarray(keep, dtype=np.int64) + 1
    warnings = []
    head = lines[0].split(b" ")
    pos = 0
    word = head[0].decode("latin-1")
    if word.upper().endswith("OFF") or word and not (word[0].isdigit() or word[0] in "+-."):
        if word not in _VARIANTS:
            if word.upper().endswith("OFF"):
                raise MeshFormatError(
                    f"expected a 3D OFF variant ({', '.join(sorted(_VARIANTS))}), got {word!r} "
                    "(n-dimensional OFF is not supported)", path=path, line=int(line_no[0]))
            raise MeshFormatError(f"expected the keyword 'OFF' or the counts 'nv nf ne', got {word[:30]!r}",
                                  path=path, line=int(line_no[0]))
        if len(head) > 1 and head[1].upper() == b"BINARY":
            raise MeshFormatError("expected a text OFF file, got 'OFF BINARY' (binary OFF is not supported)",
                                  path=path, line=int(line_no[0]))
        if word != "OFF":
            warnings.append(f"{word}: read vertex positions only (colours/normals/texture ignored)")
        head = head[1:]
        if not head:
            pos = 1
            if len(lines) < 2:
                raise MeshFormatError("expected the counts line 'nv nf ne' after 'OFF', the file ends",
                                      path=path, line=int(line_no[0]))
            head = lines[1].split(b" ")
    counts_line = int(line_no[pos])
    if len(head) < 2:
        raise MeshFormatError(f"expected the counts 'nv nf [ne]', got {b' '.join(head).decode('latin-1')!r}",
                              path=path, line=counts_line)
    try:
        nv, nf = int(head[0]), int(head[1])
    except ValueError:
        raise MeshFormatError(f"expected integer counts 'nv nf [ne]', got {b' '.join(head).decode('latin-1')!r}",
                              path=path, line=counts_line) from None
    if nv < 0 or nf < 0:
        raise MeshFormatError(f"expected non-negative counts, got nv={nv} nf={nf}", path=path, line=counts_line)
    body = lines[pos + 1:]
    body_no = line_no[pos + 1:]
    if not _one_record_per_line(body, nv, nf):
        body, body_no = _group_records(body, body_no, nv, nf)
    if nv + nf > len(body):
        raise MeshFormatError(
            f"truncated OFF: the counts promise {nv} vertex and {nf} face lines, the file has "
            f"{len(body)} (non-comment) lines after the counts",
            path=path,
            line=int(line_no[-1]),
        )
    if nv + nf < len(body):
        warnings.append(f"ignored {len(body) - nv - nf} lines after the last face")
    vno = body_no[:nv]
    fno = body_no[nv:nv + nf]
    V = F = None
    # fast path: 'x y z' and '3 a b c' lines only, parsed by numpy in one go
    if all(ln.count(b" ") == 2 for ln in body[:nv]):
        V = fromstring_numbers(b" ".join(body[:nv]), np.float64, 3 * nv)
    if V is None:
        vtok, vcount, vstart = token_table(body[:nv])
        short = vcount < 3
        if short.any():
            k = int(np.flatnonzero(short)[0])
            raise MeshFormatError(f"expected 'x y z' for vertex {k}, got {int(vcount[k])} value(s)", path=path,
                                  line=int(vno[k]))
        V = parse_numbers(vtok[vstart[:, None] + np.arange(3)], np.float64, path=path,
                          lines=np.repeat(vno, 3).reshape(-1, 3), what="vertex coordinate")
    V = V.reshape(-1, 3)
    if nf and all(ln.count(b" ") == 3 for ln in body[nv:nv + nf]):
        quads = fromstring_numbers(b" ".join(body[nv:nv + nf]), np.int64, 4 * nf)
        if quads is not None and np.all(quads[::4] == 3):
            F = quads.reshape(-1, 4)[:, 1:]
            bad = (F < 0) | (F >= nv)
            if bad.any():
                k = int(np.flatnonzero(bad.any(axis=1))[0])
                raise MeshFormatError(f"expected vertex index in 0..{nv - 1}, got {int(F[k][bad[k]][0])}",
                                      path=path, line=int(fno[k]))
    n_poly = 0
    if F is not None:
        pass
    elif nf:
        ftok, fcount, fstart = token_table(body[nv:nv + nf])
        n = parse_numbers(ftok[fstart], np.int64, path=path, lines=fno, what="face vertex count")
        few = n < 3
        if few.any():
            k = int(np.flatnonzero(few)[0])
            raise MeshFormatError(f"expected a face with at least 3 vertices, got {int(n[k])}", path=path,
                                  line=int(fno[k]))
        short = fcount < n + 1
        if short.any():
            k = int(np.flatnonzero(short)[0])
            raise MeshFormatError(f"expected {int(n[k])} vertex indices, got {int(fcount[k] - 1)}", path=path,
                                  line=int(fno[k]))
        # corner tokens: fstart+1 .. fstart+n (trailing colour values ignored)
        owner = np.repeat(np.arange(nf), n)
        cstart = np.zeros(nf, dtype=np.int64)
        np.cumsum(n[:-1], out=cstart[1:])
        within = np.arange(int(n.sum())) - cstart[owner]
        corner_no = fno[owner]
        corners = parse_numbers(ftok[fstart[owner] + 1 + within], np.int64, path=path, lines=corner_no,
                                what="face vertex index")
        bad = (corners < 0) | (corners >= nv)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise MeshFormatError(f"expected vertex index in 0..{nv - 1}, got {int(corners[k])}", path=path,
                                  line=int(corner_no[k]))
        F = fan_triangulate(corners, n, cstart)
        n_poly = int((n > 3).sum())
        if n_poly:
            warnings.append(f"triangulated {n_poly} polygons")
    else:
        F = np.zeros((0, 3), dtype=np.int64)
    if V.shape[0] and not np.isfinite(V).all():
        k = int(np.flatnonzero(~np.isfinite(V).all(axis=1))[0])
        raise MeshFormatError(f"expected finite coordinates, got {V[k].tolist()}", path=path, line=int(vno[k]))
    face_polygon = (np.repeat(np.arange(nf, dtype=np.int64), n - 2) if n_poly else np.arange(F.shape[0]))
    return V, F, {"format": "off", "encoding": "ascii", "polygons": n_poly, "warnings": warnings,
                  "keyword": word if word in _VARIANTS else "", "_face_polygon": face_polygon,
                  "_state": {"vertex_lines": np.asarray(vno, dtype=np.int64),
                             "keyword": word if word in _VARIANTS else ""}}


def _one_record_per_line(body, nv, nf) -> bool:
    """Whether every face line holds its ``n`` indices (vertex records are always one per line)."""
    if len(body) < nv + nf:
        return False
    for ln in body[nv:nv + nf]:
        head, _, rest = ln.partition(b" ")
        if not head.isdigit() or rest.count(b" ") + 1 < int(head) or not rest:
            return False
    return True


def _group_records(body, body_no, nv, nf):
    """Join lines into records: a vertex record is one line; a face record takes lines until it has its
    count and that many indices (faces spanning several lines). Values after the last needed one on a
    record's last line (colours) stay with the record."""
    records, numbers, i = [], [], 0
    for r in range(nv + nf):
        if i >= len(body):
            break
        start, toks = i, body[i].split(b" ")
        need = 1
        if r >= nv and toks[0].isdigit():
            need = int(toks[0]) + 1
        i += 1
        while len(toks) < need and i < len(body):
            toks += body[i].split(b" ")
            i += 1
        records.append(b" ".join(toks))
        numbers.append(body_no[start])
    records += body[i:]
    numbers = np.concatenate([np.asarray(numbers, dtype=np.int64), np.asarray(body_no[i:], dtype=np.int64)])
    return records, numbers


def render_off_document(data: bytes, V_old: np.ndarray, V_new: np.ndarray, *, F: np.ndarray, state: dict,
                        recompute_normals: bool = False) -> bytes:
    """The OFF file *data* with its vertex coordinates set to ``V_new``; every other byte is kept.

    Comments, blank lines, colours, normals and texture coordinates of the ``COFF``/``NOFF``/``STOFF``
    variants, and face records stay as written. With *recompute_normals*, a ``NOFF`` file's vertex normals
    are recomputed from the new positions.

    Parameters
    ----------
    data : bytes
    V_old, V_new : (n, 3) float64
    F : (m, 3) int64
        The triangles as read.
    state : dict
        ``vertex_lines`` (1-based line of each vertex record) and ``keyword`` from :func:`read_off`.
    """
    layout = TextLayout(data, comment=b"#")
    rows = np.asarray(state["vertex_lines"], dtype=np.int64) - 1
    first = np.searchsorted(layout.token_begin, layout.starts[rows])
    ncol = 6 if recompute_normals and "N" in state.get("keyword", "").replace("OFF", "") else 3
    k = first[:, None] + np.arange(ncol)
    if k.size and k.max() >= layout.token_begin.size:
        raise MeshFormatError("expected every OFF vertex record to hold its coordinates in the kept text")
    begin, end = layout.token_begin[k], layout.token_end[k]
    old, new = V_old, V_new
    if ncol == 6:
        from meshmark.plugins.geometry import vertex_normals

        old = np.hstack([V_old, layout.values(begin[:, 3:], end[:, 3:])])
        new = np.hstack([V_new, vertex_normals(V_new, F)])
    return patch_numbers(data, begin, end, old, new)


def write_off(fh, V: np.ndarray, F: np.ndarray) -> None:
    """Write OFF text to a binary file object."""
    fh.write(f"OFF\n{V.shape[0]} {F.shape[0]} 0\n".encode())
    if V.shape[0]:
        fh.write("\n".join([f"{x!r} {y!r} {z!r}" for x, y, z in V.tolist()]).encode())
        fh.write(b"\n")
    if F.shape[0]:
        fh.write("\n".join([f"3 {a} {b} {c}" for a, b, c in F.tolist()]).encode())
        fh.write(b"\n")
