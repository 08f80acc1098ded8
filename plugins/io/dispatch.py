"""``read_mesh`` / ``write_mesh``: pick the format from the file extension."""

from __future__ import annotations

import os
from pathlib import Path

from meshmark.plugins.io.common import MeshFormatError, atomic_write, finish_mesh
from meshmark.plugins.io.obj import read_obj, write_obj
from meshmark.plugins.io.off import read_off, write_off
from meshmark.plugins.io.ply import read_ply, write_ply
from meshmark.plugins.io.stl import read_stl, write_stl
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = ["read_mesh", "write_mesh", "SUPPORTED_EXTENSIONS", "format_of"]

_READERS = {".obj": read_obj, ".off": read_off, ".ply": read_ply, ".stl": read_stl}
SUPPORTED_EXTENSIONS = tuple(sorted(_READERS))
_BINARY_CAPABLE = {".ply", ".stl"}


def format_of(path) -> str:
    """The lower-case extension of *path* (``".obj"``...), checked against :data:`SUPPORTED_EXTENSIONS`.

    Raises
    ------
    MeshFormatError
        For any other extension, listing the supported ones.
    """
    ext = Path(path).suffix.lower()
    if ext not in _READERS:
        shown = repr(Path(path).suffix) if Path(path).suffix else "no extension"
        raise MeshFormatError(
            f"expected a mesh file extension among {', '.join(SUPPORTED_EXTENSIONS)} (any case), got {shown}",
            path=path,
        )
    return ext


def read_mesh(path: str | os.PathLike):
    """Read a triangle mesh from an OBJ, PLY, OFF or STL file, chosen by extension (any case).

    Vertex order and connectivity are kept exactly (polygons are fan-triangulated in place, STL corners
    are merged when bit-identical, see :mod:`meshmark.plugins.io.stl`).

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
    p = Path(path)
    if p.is_dir():
        raise FileNotFoundError(f"expected a mesh file, got a directory: {str(p)!r}")
    if not p.exists():
        raise FileNotFoundError(f"mesh file not found: {str(p)!r}")
    ext = format_of(p)
    data = p.read_bytes()
    if not data:
        raise MeshFormatError(f"expected a {ext[1:].upper()} mesh, got an empty file (0 bytes)", path=p)
    try:
        V, F, info = _READERS[ext](data, path=str(p))
    except MeshFormatError:
        raise
    except (ValueError, IndexError, TypeError, OverflowError, UnicodeDecodeError) as exc:
        raise MeshFormatError(f"expected a valid {ext[1:].upper()} file, parsing failed: {exc}", path=p) from exc
    vlines = info.pop("_vertex_lines", None)
    flines = info.pop("_face_lines", None)
    V, F = finish_mesh(V, F, path=str(p), vertex_lines=vlines, face_lines=flines)
    info["vertices"] = int(V.shape[0])
    info["faces"] = int(F.shape[0])
    return V, F, info


def write_mesh(path: str | os.PathLike, V, F, *, binary: bool | None = None, force: bool = False,
               protect=()) -> Path:
    """Write a triangle mesh, format chosen by extension, atomically.

    The data goes to a temporary file in the destination folder which is then renamed into place, so a
    failure never leaves a partial file (nor the temporary one).

    Parameters
    ----------
    path : str or path-like
        ``.obj``, ``.ply``, ``.off`` or ``.stl`` (any case).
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

    def write(fh):
        if ext == ".obj":
            write_obj(fh, V, F)
        elif ext == ".off":
            write_off(fh, V, F)
        elif ext == ".ply":
            write_ply(fh, V, F, binary=use_binary)
        else:
            write_stl(fh, V, F, binary=use_binary)

    return atomic_write(path, write, force=force, protect=protect)
