"""``read_mesh`` / ``write_mesh``: pick the format from the file extension."""

from __future__ import annotations

import gzip
import io
import os
import zipfile
from pathlib import Path

from meshmark.plugins.io.common import atomic_write
from meshmark.plugins.io.document import DOCUMENT_EXTENSIONS, read_document, split_extension
from meshmark.plugins.io.obj import write_obj
from meshmark.plugins.io.off import write_off
from meshmark.plugins.io.ply import write_ply
from meshmark.plugins.io.stl import write_stl
from meshmark.plugins.io.threemf import write_3mf
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = ["read_mesh", "write_mesh", "SUPPORTED_EXTENSIONS", "format_of"]


SUPPORTED_EXTENSIONS = DOCUMENT_EXTENSIONS
_BINARY_CAPABLE = {".ply", ".stl", ".glb", ".3mf"}


def format_of(path) -> str:
    """The lower-case mesh extension of *path* (``".obj"``..., ``".obj"`` for ``a.obj.gz``).

    Raises
    ------
    MeshFormatError
        For any other extension, listing the supported ones.
    """
    ext, container = split_extension(path)
    if container == "zip" and not ext:
        inner = Path(Path(path).stem).suffix.lower()
        ext = inner if inner in DOCUMENT_EXTENSIONS else ".ply"
    return ext


def read_mesh(path: str | os.PathLike):
    """Read a triangle mesh from an OBJ, PLY, OFF, STL, glTF/GLB or 3MF file (gzip or zip too), by extension.

    Vertex order and connectivity are kept exactly (polygons are fan-triangulated in place, STL corners
    are merged when bit-identical, see :mod:`meshmark.plugins.io.stl`). :func:`plugins.io.read_document`
    also keeps the whole file, to write it back with new positions.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, 0-based.
    info : dict
        ``format`` (``"obj"``...), ``encoding`` (``"ascii"``, ``"binary_little_endian"``, ``"binary"``...),
        ``vertices``, ``faces``, ``warnings`` (list of str, e.g. ``"triangulated 12 polygons"``) and
        format-specific facts.

    Raises
    ------
    FileNotFoundError
        When *path* is missing or is a directory.
    MeshFormatError
        (a ``ValueError``) for an unknown extension or content that does not match the format; it carries
        ``path`` and, for text formats when known, ``line``.
    """
    doc = read_document(path)
    return doc.V, doc.F, doc.info


def write_mesh(path: str | os.PathLike, V, F, *, binary: bool | None = None, force: bool = False,
               protect=()) -> Path:
    """Write a triangle mesh, format chosen by extension, atomically.

    The data goes to a temporary file in the destination folder which is then renamed into place, so a
    failure never leaves a partial file (nor the temporary one).

    Parameters
    ----------
    path : str or path-like
        ``.obj``, ``.ply``, ``.off``, ``.stl``, ``.glb``, ``.gltf`` or ``.3mf`` (any case), optionally
        ``.gz`` (gzip) or ``.zip`` (an archive holding the mesh).
    V : (n, 3) float
    F : (m, 3) int
    binary : bool or None
        PLY and STL: binary (default, ``None`` or ``True``) or ASCII (``False``). OBJ and OFF are text only:
        ``True`` is refused.
    force : bool
        Replace an existing file.
    protect : iterable of path
        Files never overwritten, even with ``force`` (pass the inputs of a run).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    FileExistsError
        When the file exists and ``force`` is false, or it is in ``protect``.
    ValueError
        Bad ``V``/``F`` (see :func:`plugins.mesh.as_mesh_arrays`) or ``binary=True`` for a text format.
    MeshFormatError
        Unknown extension.
    """
    ext = format_of(path)
    V, F = as_mesh_arrays(V, F)
    if binary and ext not in _BINARY_CAPABLE:
        raise ValueError(f"{ext[1:].upper()} is a text format: expected binary=None or False, got True")
    use_binary = True if binary is None else bool(binary)

    container = split_extension(path)[1]

    def body(fh):
        if ext == ".obj":
            write_obj(fh, V, F)
        elif ext == ".off":
            write_off(fh, V, F)
        elif ext == ".ply":
            write_ply(fh, V, F, binary=use_binary)
        elif ext == ".stl":
            write_stl(fh, V, F, binary=use_binary)
        elif ext in (".glb", ".gltf"):
            from meshmark.plugins.io.gltf import write_gltf

            write_gltf(fh, V, F, binary=ext == ".glb")
        else:
            write_3mf(fh, V, F)

    def write(fh):
        if container is None:
            body(fh)
            return
        buf = io.BytesIO()
        body(buf)
        if container == "gzip":
            fh.write(gzip.compress(buf.getvalue(), mtime=0))
            return
        member = Path(path).stem if Path(Path(path).stem).suffix.lower() == ext else Path(path).stem + ext
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(member, buf.getvalue())

    return atomic_write(path, write, force=force, protect=protect)
