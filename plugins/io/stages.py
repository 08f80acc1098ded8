"""Pipeline stages of the mesh I/O family: thin wrappers over :mod:`meshmark.plugins.io`."""

from __future__ import annotations

import glob
import sys
from collections.abc import Iterator
from pathlib import Path

from meshmark.flow import Emit, StageContext, hookimpl, stage
from meshmark.plugins.io.common import atomic_write
from meshmark.plugins.io.dispatch import SUPPORTED_EXTENSIONS, read_mesh, write_mesh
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
    """Read meshes from OBJ, PLY, OFF or STL files, one at a time.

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
        stem = f.stem
        key, i = stem, 1
        while key in used:
            i += 1
            key = f"{stem}-{i}"
        used.add(key)
        if f.suffix.lower() == COMPRESSED:
            from meshmark.plugins.compress.mmz import decompress_mesh

            V, F, report = decompress_mesh(f.read_bytes())
            info = {"format": "mmz", "encoding": "meshmark-compressed", "warnings": []}
        else:
            V, F, info = read_mesh(f)
        for w in info["warnings"]:
            context.warn(f"{f.name}: {w}")
        meta = {"format": info["format"], "encoding": info["encoding"]}
        if info["warnings"]:
            meta["read_warnings"] = list(info["warnings"])
        yield Emit(Mesh(V, F, name=stem, path=str(f), meta=meta), key=key)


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
def write(mesh: Mesh, *, path: str = "{name}.ply", binary: bool = True, context: StageContext) -> Mesh:
    """Write the mesh into the run folder and pass it on with ``meta["written"]``.

    ``path`` is a template with ``{name}`` (the mesh name) and ``{key}`` (the lineage key, ``/`` replaced
    by ``_``); its extension picks the format (``.ply``, ``.obj``, ``.off``, ``.stl``). ``binary`` applies
    to PLY and STL (OBJ and OFF are text). Existing files are replaced only with ``--force``; the mesh's
    own input file is never overwritten.
    """
    try:
        name = path.format(name=mesh.name, key=context.key.replace("/", "_"))
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(
            f"node {context.node!r}: path template {path!r} may use only {{name}} and {{key}}: {exc}"
        ) from None
    suffix = Path(name).suffix.lower()
    if suffix not in SUPPORTED_EXTENSIONS + (COMPRESSED,):
        raise ValueError(
            f"node {context.node!r}: expected a path ending in {', '.join(SUPPORTED_EXTENSIONS + (COMPRESSED,))}, "
            f"got {name!r}"
        )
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
    else:
        write_mesh(target, mesh.V, mesh.F, binary=binary if suffix in (".ply", ".stl") else None,
                   force=context.force, protect=protect)
    return mesh.replace(meta={"written": str(target)})


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
