"""Pipeline stages of the mesh I/O family: thin wrappers over :mod:`meshmark.plugins.io`."""

from __future__ import annotations

import glob
import sys
from collections.abc import Iterator
from pathlib import Path

from meshmark.flow import Emit, StageContext, hookimpl, stage
from meshmark.flow.templates import format_template
from meshmark.plugins.io.common import MeshFormatError, atomic_write
from meshmark.plugins.io.dispatch import SUPPORTED_EXTENSIONS, write_mesh
from meshmark.plugins.io.document import document_fits, read_document, split_extension, write_document
from meshmark.plugins.io.synthetic import synthetic_shape
from meshmark.plugins.mesh import Mesh

__all__ = ["read_meshes", "synthetic", "write"]


def _expand(paths: list[str], context: StageContext) -> list[Path]:
    """Resolve input paths and glob patterns (sorted matches) into a list of files, in order."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if not paths:
        raise ValueError(f"node {context.node!r}: expected at least one path or glob pattern in 'paths', got []")
    out: list[Path] = []
    seen: set[Path] = set()
    for entry in paths:
        entry = str(entry)
        if glob.has_magic(entry):
            found = sorted(glob.glob(str(context.input_path(entry))))
            where = [str(Path(entry).expanduser().absolute().parent)]
            if not found and not Path(entry).expanduser().is_absolute() and context.pipeline_dir is not None:
                found = sorted(glob.glob(str(Path(context.pipeline_dir) / Path(entry).expanduser())))
                where.append(str(Path(context.pipeline_dir)))
            found = [f for f in found if not Path(f).is_dir()]
            if not found:
                raise FileNotFoundError(
                    f"node {context.node!r}: pattern {entry!r} matched no files (looked in {', '.join(where)})"
                )
            files = [Path(f) for f in found]
        else:
            files = [context.input_path(entry)]
        for f in files:
            resolved = f.resolve()
            if resolved in seen:
                context.warn(f"{f}: listed twice in 'paths', read once")
                continue
            seen.add(resolved)
            out.append(f)
    return out


def _synthetic_level(entry, context: StageContext) -> int | None:
    """``synthetic`` / ``synthetic:LEVEL`` names the built-in shape (unless such a file exists)."""
    text = str(entry)
    name, _, level = text.partition(":")
    if name != "synthetic" or context.input_path(text).exists():
        return None
    if not level:
        return SYNTHETIC_DEFAULT_LEVEL
    if not level.isdigit() or not 1 <= int(level) <= 8:
        raise ValueError(f"node {context.node!r}: {text!r}: the synthetic level must be 1..8")
    return int(level)


SYNTHETIC_DEFAULT_LEVEL = 6
COMPRESSED = ".mmz"  # meshmark's compressed format (plugins.compress.mmz)


@stage("io.read", "default", source=True)
def read_meshes(*, paths: list[str], context: StageContext) -> Iterator[Emit]:
    """Read meshes from OBJ, PLY, OFF, STL, glTF/GLB or 3MF files (gzip or zip too), one at a time.

    Each mesh carries its file whole (``Mesh.document``), so that ``io.write`` can give the same file
    back with only the positions changed.

    The entry ``synthetic`` (or ``synthetic:LEVEL``) is meshmark's built-in test shape (level 6:
    40,962 vertices), so every pipeline runs without external data. ``.mmz`` files (meshmark's
    compressed format) are decoded.

    Each entry of ``paths`` is a file or a glob pattern (matches sorted); relative paths are resolved
    against the pipeline's folder, then the working folder. Each mesh is emitted with key = file stem
    (``bunny``, then ``bunny-2`` for a second file with the same stem). Reader warnings (triangulated
    polygons, ignored lines) go to ``context.warn``.
    """
    if isinstance(paths, str | Path):
        paths = [paths]
    builtin = {i: p for i, p in enumerate(paths) if _synthetic_level(p, context) is not None}
    rest = [p for p in paths if p not in builtin.values()]
    files = _expand(rest, context) if rest or not builtin else []
    for f in files:  # all of them before the first item: a writer downstream never replaces a later input
        context.register_input(f)
    used: set[str] = set()
    for entry in builtin.values():
        level = _synthetic_level(entry, context)
        V, F = synthetic_shape(level=level)
        key, i = "synthetic", 1
        while key in used:  # several built-in shapes (synthetic:4, synthetic:5): distinct lineage keys
            i += 1
            key = f"synthetic-{i}"
        used.add(key)
        yield Emit(Mesh(V, F, name="synthetic", meta={"format": "synthetic", "level": level}), key=key)
    for f in files:
        stem = f.stem if f.suffix.lower() not in (".gz", ".zip") else Path(f.stem).stem
        key, i = stem, 1
        while key in used:
            i += 1
            key = f"{stem}-{i}"
        used.add(key)
        if f.suffix.lower() == COMPRESSED:
            from meshmark.plugins.compress.mmz import decompress_mesh

            V, F, report = decompress_mesh(f.read_bytes())
            info = {"format": "mmz", "encoding": "meshmark-compressed", "warnings": []}
            document = None
        else:
            document = read_document(f)
            V, F, info = document.V, document.F, document.info
        for w in info["warnings"]:
            context.warn(f"{f.name}: {w}")
        meta = {"format": info["format"], "encoding": info["encoding"]}
        if info["warnings"]:
            meta["read_warnings"] = list(info["warnings"])
        yield Emit(Mesh(V, F, name=stem, path=str(f), meta=meta, document=document), key=key)


@stage("io.synthetic", "default", source=True)
def synthetic(*, count: int = 1, level: int = 5, seed: int = 0) -> Iterator[Emit]:
    """Generate synthetic closed genus-0 test shapes: icospheres with lobes, bumps and ripples.

    See :func:`plugins.io.synthetic_shape`. One shape is named ``synthetic``; several are ``synthetic-0``, ``synthetic-1``... with seeds
    ``seed``, ``seed + 1``...
    """
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise ValueError(f"count must be an int >= 1, got {count!r}")
    for i in range(count):
        name = "synthetic" if count == 1 else f"synthetic-{i}"
        V, F = synthetic_shape(level=level, seed=seed + i)
        yield Emit(Mesh(V, F, name=name, meta={"format": "synthetic", "level": level, "seed": seed + i}),
                   key=name)


@stage("io.write", "default")
def write(mesh: Mesh, *, path: str = "{name}.ply", binary: bool = True, keep_file: bool = True,
          recompute_normals: bool = False, context: StageContext) -> Mesh:
    """Write the mesh into the run folder and pass it on with ``meta["written"]``.

    ``path`` is a template with ``{name}`` (the mesh name) and ``{key}`` (the lineage key, ``/`` replaced
    by ``_``); its extension picks the format (``.obj``, ``.off``, ``.ply``, ``.stl``, ``.glb``, ``.gltf``,
    ``.3mf``, ``.mmz``; ``.gz`` after it compresses, ``.zip`` archives). When the mesh was read from a file
    of the same format and only its positions changed (same vertex count and triangles, as ``embed``
    gives), the input's own file is written back with only the positions changed (``keep_file``: UVs,
    normals, colours, materials, groups, polygons, layout and encoding kept; ``binary`` is then ignored);
    ``recompute_normals`` also recomputes its stored normals. Otherwise a plain mesh is written: ``binary``
    applies to PLY and STL (OBJ and OFF are text). Existing files are replaced only with ``--force``; the
    mesh's own input file is never overwritten.
    """
    try:
        name = format_template(path, {"name": mesh.name, "key": context.key.replace("/", "_")}, what="path")
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(
            f"node {context.node!r}: path template {path!r} may use only {{name}} and {{key}}: {exc}"
        ) from None
    suffix = Path(name).suffix.lower()
    if suffix != COMPRESSED:
        try:
            ext, container = split_extension(name)
        except MeshFormatError:
            raise ValueError(
                f"node {context.node!r}: expected a path ending in "
                f"{', '.join(SUPPORTED_EXTENSIONS + (COMPRESSED,))} (optionally + .gz), or .zip, got {name!r}"
            ) from None
    target = context.output_path(name)
    root = Path(context.run_dir).resolve()
    if root == target.parent or root in target.parent.parents:
        target.parent.mkdir(parents=True, exist_ok=True)
    protect = (mesh.path,) if mesh.path else ()
    if suffix == COMPRESSED:
        # the compressed file format: no further decimation, the codes of the shipped MLFF model
        from meshmark.plugins.compress.mmz import compress_mesh

        data, _ = compress_mesh(mesh.V, mesh.F, face_ratio=1.0)
        atomic_write(target, lambda fh: fh.write(data), force=context.force, protect=protect)
        return mesh.replace(meta={"written": str(target)})
    if _write_document(mesh, target, ext or None, container, keep_file, recompute_normals, protect, context):
        return mesh.replace(meta={"written": str(target), "kept_file": True})
    write_mesh(target, mesh.V, mesh.F, binary=binary if ext in (".ply", ".stl") else None,
               force=context.force, protect=protect)
    return mesh.replace(meta={"written": str(target), "kept_file": False})


def _write_document(mesh: Mesh, target: Path, ext, container, keep_file, recompute_normals, protect,
                    context) -> bool:
    """Write the mesh's own file back with its new positions when it fits; False when a plain mesh is due."""
    doc = mesh.document
    if not keep_file or doc is None or (ext or doc.extension) != doc.extension:
        return False
    if not document_fits(doc, mesh.V, mesh.F):
        context.warn(f"{target.name}: the mesh's vertices or triangles differ from its input file "
                     f"({doc.V.shape[0]} vertices, {doc.F.shape[0]} triangles): writing a plain mesh")
        return False
    try:
        write_document(target, doc, mesh.V, recompute_normals=recompute_normals, force=context.force,
                       protect=protect)
    except MeshFormatError as exc:
        context.warn(f"{target.name}: cannot write the input file back ({exc.message}): writing a plain mesh")
        return False
    return True


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
