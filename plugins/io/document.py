"""Files as documents: read a mesh file whole, write the same file back with only the positions changed.

A :class:`MeshDocument` keeps the bytes it was read from (decompressed when the file was gzip or a zip
member) with the mesh meshmark sees: ``V`` in the file's vertex order and ``F`` triangulated (polygons
fan-triangulated, triangle strips unrolled, glTF primitives in world space), plus ``face_polygon``, the
source polygon of each triangle. :func:`render_document` gives the file's bytes with new positions:

- OBJ, ASCII PLY, OFF, ASCII STL: only the coordinate tokens of the vertex records change (a coordinate whose
  value did not change keeps its text; a changed one is the shortest round-trip repr);
- binary PLY and STL: only the position bytes, in their declared type;
- glTF / GLB: the POSITION accessors (and their min/max), back in each primitive's local space;
- 3MF: the ``x y z`` attributes of the ``<vertex>`` elements.

Unchanged positions give the same bytes back. Nothing here imports ``flow``.
"""

from __future__ import annotations

import dataclasses
import gzip
import io
import os
import struct
import xml.etree.ElementTree as ET
import zipfile
import zlib
from pathlib import Path

import numpy as np
from meshmark.plugins.io.common import MeshFormatError

__all__ = [
    "MeshDocument",
    "DOCUMENT_EXTENSIONS",
    "CONTAINER_EXTENSIONS",
    "split_extension",
    "read_document",
    "render_document",
    "write_document",
    "document_fits",
]

DOCUMENT_EXTENSIONS = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf", ".3mf")
CONTAINER_EXTENSIONS = (".gz", ".zip")


@dataclasses.dataclass
class MeshDocument:
    """A mesh file kept whole.

    Attributes
    ----------
    format : str
        ``"obj"``, ``"ply"``, ``"off"``, ``"stl"``, ``"gltf"``, ``"glb"`` or ``"3mf"``.
    data : bytes
        The file's bytes (the decompressed member for gzip / zip files).
    V : (n, 3) float64
        The positions as read (world space for glTF).
    F : (m, 3) int64
        The triangles meshmark sees.
    face_polygon : (m,) int64
        Source polygon (face record, facet, strip or primitive triangle) of each triangle.
    info : dict
        What the reader reported (``format``, ``encoding``, ``warnings``...).
    state : dict
        Format-specific facts the writer needs (plain data and arrays, picklable).
    container : str or None
        ``"gzip"`` or ``"zip"`` when the mesh came compressed.
    member : str or None
        The zip member holding the mesh.
    archive : bytes or None
        The original zip (its other members are written back unchanged).
    """

    format: str
    data: bytes
    V: np.ndarray
    F: np.ndarray
    face_polygon: np.ndarray
    info: dict
    state: dict = dataclasses.field(default_factory=dict)
    container: str | None = None
    member: str | None = None
    archive: bytes | None = None

    @property
    def extension(self) -> str:
        return "." + self.format

    def __repr__(self) -> str:
        return (f"MeshDocument({self.format!r}, {len(self.data)} bytes, V={self.V.shape}, F={self.F.shape}, "
                f"container={self.container!r})")


def split_extension(path) -> tuple[str, str | None]:
    """The mesh extension and the container of *path*: ``a.obj.gz`` -> ``(".obj", "gzip")``.

    A ``.zip`` gives ``("", "zip")``: the member decides.

    Raises
    ------
    MeshFormatError
        For an extension that is not a mesh format, listing the supported ones.
    """
    name = Path(path).name.lower()
    suffixes = Path(name).suffixes
    last = suffixes[-1] if suffixes else ""
    if last == ".zip":
        return "", "zip"
    container = None
    if last == ".gz":
        container = "gzip"
        last = suffixes[-2] if len(suffixes) > 1 else ""
    if last not in DOCUMENT_EXTENSIONS:
        shown = repr(Path(path).suffix) if Path(path).suffix else "no extension"
        raise MeshFormatError(
            f"expected a mesh file extension among {', '.join(DOCUMENT_EXTENSIONS)} (any case), optionally "
            f"gzip-compressed (.obj.gz ...) or a .zip holding one mesh, got {shown}", path=path)
    return last, container


def _reader(ext: str):
    import importlib

    module, name = {".obj": ("obj", "read_obj"), ".off": ("off", "read_off"), ".ply": ("ply", "read_ply"),
                    ".stl": ("stl", "read_stl"), ".glb": ("gltf", "read_gltf"), ".gltf": ("gltf", "read_gltf"),
                    ".3mf": ("threemf", "read_3mf")}[ext]
    return getattr(importlib.import_module(f"meshmark.plugins.io.{module}"), name)


def read_document(path: str | os.PathLike) -> MeshDocument:
    """Read a mesh file (any supported format, gzip or zip) into a :class:`MeshDocument`.

    Raises
    ------
    FileNotFoundError
        When *path* is missing or a directory.
    MeshFormatError
        For an unknown extension or content that does not match the format.
    """
    p = Path(path)
    if p.is_dir():
        raise FileNotFoundError(f"expected a mesh file, got a directory: {str(p)!r}")
    if not p.exists():
        raise FileNotFoundError(f"mesh file not found: {str(p)!r}")
    ext, container = split_extension(p)
    raw = p.read_bytes()
    member = archive = None
    resolve = _folder_resolver(p.parent)
    if container == "gzip":
        try:
            data = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise MeshFormatError(f"expected a gzip-compressed {ext[1:].upper()} file, got: {exc}", path=p) from None
    elif container == "zip":
        data, member, ext, resolve = _zip_member(raw, p)
        archive = raw
    else:
        data = raw
    if not data:
        raise MeshFormatError(f"expected a {ext[1:].upper()} mesh, got an empty file (0 bytes)", path=p)
    doc = parse_document(data, ext, path=str(p), resolve=resolve)
    doc.container, doc.member, doc.archive = container, member, archive
    if container is not None:
        doc.info["container"] = container
    if container == "gzip":
        doc.state["gzip_original"] = raw
    return doc


def parse_document(data: bytes, ext: str, *, path=None, resolve=None) -> MeshDocument:
    """Parse the bytes of a mesh file of extension *ext* (``".obj"``...) into a document."""
    from meshmark.plugins.io.common import finish_mesh

    reader = _reader(ext)
    try:
        if ext in (".glb", ".gltf"):
            V, F, info = reader(data, path=path, resolve=resolve)
        else:
            V, F, info = reader(data, path=path)
    except MeshFormatError:
        raise
    except (ValueError, LookupError, TypeError, AttributeError, OverflowError, struct.error, zlib.error, EOFError,
            zipfile.BadZipFile, NotImplementedError, ET.ParseError) as exc:
        raise MeshFormatError(f"expected a valid {ext[1:].upper()} file, parsing failed: {exc}", path=path) from exc
    vlines = info.pop("_vertex_lines", None)
    flines = info.pop("_face_lines", None)
    face_polygon = info.pop("_face_polygon", None)
    state = info.pop("_state", {})
    V, F = finish_mesh(V, F, path=path, vertex_lines=vlines, face_lines=flines)
    if face_polygon is None:
        face_polygon = np.arange(F.shape[0], dtype=np.int64)
    info["vertices"] = int(V.shape[0])
    info["faces"] = int(F.shape[0])
    return MeshDocument(info["format"] if info["format"] != "gltf" else ext[1:], data, V, F,
                        np.asarray(face_polygon, dtype=np.int64), info, state)


def _folder_resolver(folder: Path):
    def resolve(uri: str) -> bytes:
        target = folder / uri
        if not target.is_file():
            raise MeshFormatError(f"expected the file {uri!r} that the glTF refers to, beside it", path=target)
        return target.read_bytes()

    return resolve


def _zip_member(raw: bytes, path: Path):
    try:
        zf = zipfile.ZipFile(io.BytesIO(raw))
    except zipfile.BadZipFile as exc:
        raise MeshFormatError(f"expected a zip archive, got: {exc}", path=path) from None
    with zf:
        meshes = []
        for info in zf.infolist():
            name = info.filename
            if info.is_dir() or name.startswith("__MACOSX/") or Path(name).name.startswith("."):
                continue
            try:
                ext, inner = split_extension(name)
            except MeshFormatError:
                continue
            if inner is None:
                meshes.append((name, ext))
        if len(meshes) != 1:
            found = ", ".join(n for n, _ in meshes) or "none"
            raise MeshFormatError(
                f"expected a zip holding exactly one mesh file ({', '.join(DOCUMENT_EXTENSIONS)}), found {found}",
                path=path)
        name, ext = meshes[0]
        data = zf.read(name)
        folder = str(Path(name).parent)
        members = {i.filename: zf.read(i.filename) for i in zf.infolist() if not i.is_dir()}

    def resolve(uri: str) -> bytes:
        key = uri if folder in ("", ".") else f"{folder}/{uri}"
        if key not in members:
            raise MeshFormatError(f"expected the member {key!r} that the glTF refers to in the zip", path=path)
        return members[key]

    return data, name, ext, resolve


def document_fits(document: MeshDocument | None, V: np.ndarray, F: np.ndarray) -> bool:
    """Whether positions *V* with triangles *F* are the document's vertices, one to one.

    True when the vertex count is the document's and the triangles are exactly those read (so vertex
    ``i`` of ``V`` is vertex ``i`` of the file): a mesh derived by moving vertices only.
    """
    if document is None:
        return False
    return V.shape == document.V.shape and F.shape == document.F.shape and bool(np.array_equal(F, document.F))


def render_document(document: MeshDocument, V, *, recompute_normals: bool = False,
                    container: str | None = "keep") -> bytes:
    """The document's file with the positions *V* (same vertex order and count as ``document.V``).

    Parameters
    ----------
    document : MeshDocument
    V : (n, 3) float
    recompute_normals : bool
        Also recompute the stored normals from the new positions (default: keep them; the displacement
        is far below what normals show).
    container : {"keep", None, "gzip", "zip"}
        Compression of the output: as read (default), none, gzip, or a zip with the mesh as its member.

    Raises
    ------
    ValueError
        When *V* does not have the document's shape.
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    if V.shape != document.V.shape:
        raise ValueError(f"expected positions of shape {document.V.shape} (the document's vertices), got {V.shape}")
    if not np.isfinite(V).all():
        raise ValueError("expected finite positions, got NaN or infinite coordinates")
    if np.array_equal(V, document.V) and not recompute_normals:
        body = document.data
    else:
        body = _render_body(document, V, recompute_normals)
    if container == "keep":
        container = document.container
    if container == "gzip":
        original = document.state.get("gzip_original")
        if original is not None and body is document.data:
            return original
        return _gzip_like(body, original)
    if container == "zip":
        return _zip_with(document, body)
    return body


def _render_body(doc: MeshDocument, V: np.ndarray, recompute_normals: bool) -> bytes:
    from meshmark.plugins.io import gltf, obj, off, ply_document, stl, threemf

    if doc.format == "obj":
        return obj.render_obj_document(doc.data, doc.V, V, recompute_normals=recompute_normals, F=doc.F,
                                       face_polygon=doc.face_polygon)
    if doc.format == "ply":
        return ply_document.render_ply_document(doc.data, doc.V, V, F=doc.F, recompute_normals=recompute_normals)
    if doc.format == "off":
        return off.render_off_document(doc.data, doc.V, V, F=doc.F, state=doc.state,
                                       recompute_normals=recompute_normals)
    if doc.format == "stl":
        return stl.render_stl_document(doc.data, doc.V, V, doc.F, recompute_normals=recompute_normals)
    if doc.format in ("gltf", "glb"):
        return gltf.render_gltf_document(doc, V, recompute_normals=recompute_normals)
    if doc.format == "3mf":
        return threemf.render_3mf_document(doc.data, doc.state, V)
    raise ValueError(f"no document writer for format {doc.format!r}")  # pragma: no cover


def _gzip_like(body: bytes, original: bytes | None) -> bytes:
    """gzip *body* keeping the original member's name and time stamp when there was one."""
    name, mtime = "", 0
    if original is not None and len(original) >= 10 and original[:2] == b"\x1f\x8b":
        mtime = int.from_bytes(original[4:8], "little")
        if original[3] & 0x08:  # FNAME, after the optional FEXTRA field
            pos = 10
            if original[3] & 0x04:
                pos += 2 + int.from_bytes(original[10:12], "little")
            end = original.find(b"\x00", pos)
            name = original[pos:end].decode("latin-1") if end > 0 else ""
    out = io.BytesIO()
    with gzip.GzipFile(filename=name, mode="wb", fileobj=out, mtime=mtime) as gz:
        gz.write(body)
    return out.getvalue()


def _zip_with(doc: MeshDocument, body: bytes) -> bytes:
    """The original zip with the mesh member replaced (order, names, dates, compression kept)."""
    out = io.BytesIO()
    if doc.archive is None:
        with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(doc.member or f"mesh.{doc.format}", body)
        return out.getvalue()
    with zipfile.ZipFile(io.BytesIO(doc.archive)) as src, zipfile.ZipFile(out, "w") as dst:
        dst.comment = src.comment
        for info in src.infolist():
            content = body if info.filename == doc.member else src.read(info.filename)
            dst.writestr(info, content, compress_type=info.compress_type)
    return out.getvalue()


def write_document(path, document: MeshDocument, V, *, recompute_normals: bool = False, force: bool = False,
                   protect=()) -> Path:
    """Write the document's file with positions *V* to *path*, atomically.

    The output's container follows *path* (``.gz``, ``.zip`` or none); its mesh extension must be the
    document's (``.obj`` for an OBJ document ...).

    Raises
    ------
    ValueError
        When *path* names another mesh format (use :func:`plugins.io.write_mesh` for a plain mesh).
    FileExistsError
        When the file exists and ``force`` is false, or it is in ``protect``.
    """
    from meshmark.plugins.io.common import atomic_write

    ext, container = split_extension(path)
    if container == "zip" and not ext:
        ext = document.extension
    if ext != document.extension:
        raise ValueError(f"expected a {document.extension} path for a {document.format.upper()} document, got "
                         f"{str(path)!r} (write a plain mesh with write_mesh)")
    data = render_document(document, V, recompute_normals=recompute_normals, container=container)
    return atomic_write(path, lambda fh: fh.write(data), force=force, protect=protect)
