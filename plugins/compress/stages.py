"""Compression stages (paper section 2): thin wrappers over :mod:`meshmark.plugins.compress`."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from meshmark.flow import Emit, StageContext, hookimpl, stage
from meshmark.flow.files import check_output, write_file
from meshmark.plugins.compress.decimate import decimate_mesh
from meshmark.plugins.compress.mmz import compress_mesh, decompress_mesh
from meshmark.plugins.mesh import Mesh


@stage("compress.decimate", "fast-simplification")
def decimate(mesh: Mesh, *, face_ratio: float = 0.3, target_faces: int | None = None) -> Mesh:
    """Quadric edge collapse to the paper's max face ratio (or a face count), open-boundary vertices locked.

    ``meta["decimation"]`` holds the Table 2.1 quantities (``edges_before``, ``edges_collapsed``,
    ``edges_removed``, ``final_edges``, ``time_s``) and the topology checks.
    """
    V, F, report = decimate_mesh(mesh.V, mesh.F, face_ratio=face_ratio, target_faces=target_faces)
    return mesh.replace(V=V, F=F, meta={"decimation": report})


def _input_bytes(mesh: Mesh) -> int | None:
    if mesh.path and os.path.isfile(mesh.path):
        return os.path.getsize(mesh.path)
    return None


@stage("compress.mlff", "onnx")
def mlff(mesh: Mesh, *, face_ratio: float = 0.3, bits: int = 12, residual_bits: int = 12,
         model: str | None = None) -> Mesh:
    """Compress with decimation + the MLFF network and decode again: what the compressed model looks like.

    ``residual_bits=0`` gives the paper's pure network output (RMS error ~1.6 % of the bbox diagonal with
    the shipped model); the default 12 adds a quantized residual (error <= 2**-12 of the half extent per axis).

    ``meta["compression"]``: ``compressed_bytes``, ``ratio_vs_plain_binary`` (float32 V + int32 F of the
    input), ``ratio_vs_input_file`` (when ``mesh.path`` is a file), ``mse_sum`` (paper eq. 2.6 read as a SUM
    of squared differences), ``vertex_snr_paper`` (its section 2.4 formula, a mean squared vertex distance),
    ``snr_db``, ``rms_rel``, ``max_rel`` (errors of the decoded against the decimated vertices), the
    decimation report and times. ``meta["original_bytes"]`` / ``meta["compressed_bytes"]`` feed
    ``metric.compression``.
    """
    t0 = time.perf_counter()
    data, report = compress_mesh(mesh.V, mesh.F, face_ratio=face_ratio, bits=bits, residual_bits=residual_bits,
                                 model=model)
    V, F, _ = decompress_mesh(data, model=model)
    original = _input_bytes(mesh)
    facts = {
        "compressed_bytes": len(data),
        "plain_binary_bytes": report["plain_binary_bytes"],
        "ratio_vs_plain_binary": report["ratio_vs_plain_binary"],
        "input_file_bytes": original,
        "ratio_vs_input_file": original / len(data) if original else None,
        "face_ratio": report["face_ratio"],
        "code_bits": bits,
        "residual_bits": residual_bits,
        "model": report["model"],
        "decimation": report["decimation"],
        **report["errors_vs_decimated"],
        "section_bytes": report["section_bytes"],
        "time_s": time.perf_counter() - t0,
    }
    return mesh.replace(V=V, F=F, meta={
        "compression": facts,
        "original_bytes": original or report["plain_binary_bytes"],
        "compressed_bytes": len(data),
    })


@stage("compress.write", "mmz")
def write(mesh: Mesh, *, filename: str | None = None, face_ratio: float = 1.0, bits: int = 12,
          residual_bits: int = 12, model: str | None = None, context: StageContext) -> Mesh:
    """Write the mesh as a ``.mmz`` file in the run folder (default ``<name>.mmz``; no further decimation).

    Returns the mesh unchanged with ``meta["mmz_path"]`` and ``meta["compressed_bytes"]``. An existing file
    is replaced only with ``--force``; an input of the run (the mesh's own file, any file a source read) never.
    """
    path = context.output_path(filename or f"{mesh.name}.mmz")
    path.parent.mkdir(parents=True, exist_ok=True)
    protect = (mesh.path,) if mesh.path else ()
    check_output(path, force=context.force, inputs=protect)  # before the work
    data, report = compress_mesh(mesh.V, mesh.F, face_ratio=face_ratio, bits=bits, residual_bits=residual_bits,
                                 model=model)
    write_file(path, data, force=context.force, inputs=protect)
    return mesh.replace(meta={"mmz_path": str(path), "compressed_bytes": len(data)})


@stage("compress.decode", "mmz", source=True)
def decode(*, path: str, model: str | None = None, max_faces: int | None = None, max_vertices: int | None = None,
           context: StageContext):
    """Read a ``.mmz`` file as the start of a pipeline (one mesh, key = file stem).

    ``max_faces`` / ``max_vertices`` raise the caps on what the file may decode to (by default 64 faces and
    32 vertices per byte of the file, at most 4 M faces and 2 M vertices: no decompression bomb).
    """
    p = context.input_path(path)
    V, F, report = decompress_mesh(Path(p).read_bytes(), model=model, max_faces=max_faces, max_vertices=max_vertices)
    name = Path(p).stem
    yield Emit(Mesh(V, F, name=name, path=str(p), meta={"mmz": {k: report[k] for k in
                                                              ("n_vertices", "n_faces", "face_ratio", "model",
                                                               "code_bits", "residual_bits", "bytes")}}),
               key=name)


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
