"""Metric stages: each returns one flat result row (a ``dict`` of plain scalars)."""

from __future__ import annotations

import sys
import time

from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.metric.distance import surface_distance_summary, vertex_hausdorff
from meshmark.plugins.metric.fidelity import compression_ratio, mse_sum, paper_vertex_snr, vertex_snr
from meshmark.plugins.metric.perceptual import msdm2
from meshmark.plugins.metric.robustness import as_bits, bit_errors, detection_p_value


def as_mesh(obj, name: str) -> Mesh:
    """The mesh an input carries: a :class:`Mesh` itself, or any object with a ``mesh`` attribute holding one.

    Raises
    ------
    ValueError
        When *obj* has neither ``V``/``F`` nor ``mesh``.
    """
    if hasattr(obj, "V") and hasattr(obj, "F"):
        return obj if isinstance(obj, Mesh) else Mesh(obj.V, obj.F, name=getattr(obj, "name", "mesh"))
    inner = getattr(obj, "mesh", None)
    if inner is not None and hasattr(inner, "V") and hasattr(inner, "F"):
        return as_mesh(inner, name)
    raise ValueError(f"input {name!r} must be a Mesh (or carry one as .mesh), got {type(obj).__name__}")


def _row_base(mesh: Mesh, context: StageContext | None) -> dict:
    row = {"model": mesh.name}
    if context is not None and context.key:
        row["key"] = context.key
    return row


@stage("metric.distortion", "surface")
def distortion(marked: Mesh, reference: Mesh, *, samples: int = 20000, context: StageContext | None = None) -> dict:
    """Geometric distortion of *marked* against *reference*, relative to the reference's bbox diagonal.

    Row keys: ``hausdorff_rel`` (symmetric surface Hausdorff, which is also the paper's
    ``geometric_error``), ``mrms_rel`` (larger one-way RMS surface distance), ``vertex_hausdorff_rel``
    (paper eq. 4.1, only when the vertex counts match), ``distortion_seconds``.
    """
    t0 = time.perf_counter()
    marked, reference = as_mesh(marked, "marked"), as_mesh(reference, "reference")
    seed = context.seed if context is not None else 0
    s = surface_distance_summary(reference.V, reference.F, marked.V, marked.F, samples=samples, seed=seed, relative=True)
    row = _row_base(reference, context)
    row.update(hausdorff_rel=s["hausdorff"], mrms_rel=s["mrms"], geometric_error=s["hausdorff"])
    if marked.n_vertices == reference.n_vertices:
        row["vertex_hausdorff_rel"] = vertex_hausdorff(reference.V, marked.V, relative=True)
    row["distortion_seconds"] = time.perf_counter() - t0
    return row


@stage("metric.perceptual", "msdm2")
def perceptual(marked: Mesh, reference: Mesh, *, max_centers: int = 4000, context: StageContext | None = None) -> dict:
    """Perceptual distortion of *marked* against *reference*: the MSDM2 surrogate of
    :mod:`meshmark.plugins.metric.perceptual` (multi-scale curvature statistics, 0 = identical).

    Row keys: ``msdm2``, ``perceptual_seconds``.
    """
    t0 = time.perf_counter()
    marked, reference = as_mesh(marked, "marked"), as_mesh(reference, "reference")
    seed = context.seed if context is not None else 0
    row = _row_base(reference, context)
    row["msdm2"] = msdm2(marked.V, marked.F, reference.V, reference.F, max_centers=max_centers, seed=seed)
    row["perceptual_seconds"] = time.perf_counter() - t0
    return row


def _raw_bytes(mesh) -> int:
    # float32 coordinates and int32 indices: the size of the bare geometry in a binary mesh format
    return int(mesh.V.shape[0] * 3 * 4 + mesh.F.shape[0] * 3 * 4)


def _size(obj, keys) -> int | None:
    meta = getattr(obj, "meta", None) or {}
    for k in keys:
        value = meta.get(k, getattr(obj, k, None))
        if value is not None:
            return int(value)
    return None


# facts the compressor (compress.mlff) leaves in meta["compression"], under the row keys of Table 2.1
_COMPRESSOR_FACTS = {
    "face_ratio": "face_ratio",
    "mse_sum": "mse_sum",
    "vertex_snr_paper": "paper_vertex_snr",
    "snr_db": "vertex_snr_db",
    "time_s": "compression_seconds",
}
_DECIMATION_FACTS = ("edges_before", "edges_collapsed", "edges_removed", "final_edges")


def _scalar(value) -> bool:
    return isinstance(value, (int, float, str, bool))


@stage("metric.compression", "default")
def compression(original: Mesh, compressed: Mesh, *, samples: int = 20000, context: StageContext | None = None) -> dict:
    """Compression figures of the paper's Table 2.1 for *compressed* (the decoded mesh) against *original*.

    Sizes: ``original_bytes`` from the original's ``meta``, else the compressed mesh's ``meta``
    (``compress.mlff`` records both), else the bare binary geometry (12 bytes per vertex and per face);
    ``compressed_bytes`` from the compressed mesh's ``meta`` (or attribute), else its bare geometry.
    Row keys: ``original_bytes``, ``compressed_bytes``, ``compression_ratio``, ``hausdorff_rel``, ``mrms_rel``
    (decoded vs original surface) and, when the vertices correspond, ``mse_sum`` (eq. 2.6),
    ``paper_vertex_snr`` (section 2.4) and ``vertex_snr_db``. When they do not (a decimating compressor),
    those three, ``face_ratio``, ``compression_seconds`` and the decimation counts (``edges_before``,
    ``edges_collapsed``, ``edges_removed``, ``final_edges``) are taken from ``meta["compression"]`` when the
    compressor recorded them (its errors are against the decimated vertices).
    """
    t0 = time.perf_counter()
    original, compressed_mesh = as_mesh(original, "original"), as_mesh(compressed, "compressed")
    original_bytes = (
        _size(original, ("original_bytes", "file_bytes"))
        or _size(compressed_mesh, ("original_bytes",))
        or _raw_bytes(original)
    )
    compressed_bytes = (
        _size(compressed, ("compressed_bytes",)) or _size(compressed_mesh, ("compressed_bytes",)) or _raw_bytes(compressed_mesh)
    )
    row = _row_base(original, context)
    row.update(
        original_bytes=original_bytes,
        compressed_bytes=compressed_bytes,
        compression_ratio=compression_ratio(original_bytes, compressed_bytes),
        original_vertices=original.n_vertices,
        compressed_vertices=compressed_mesh.n_vertices,
    )
    facts = compressed_mesh.meta.get("compression") if isinstance(compressed_mesh.meta, dict) else None
    if isinstance(facts, dict):
        for src, dst in _COMPRESSOR_FACTS.items():
            if _scalar(facts.get(src)):
                row[dst] = facts[src]
        decimation = facts.get("decimation")
        if isinstance(decimation, dict):
            for k in _DECIMATION_FACTS:
                if _scalar(decimation.get(k)):
                    row[k] = decimation[k]
    seed = context.seed if context is not None else 0
    s = surface_distance_summary(
        original.V, original.F, compressed_mesh.V, compressed_mesh.F, samples=samples, seed=seed, relative=True
    )
    row.update(hausdorff_rel=s["hausdorff"], mrms_rel=s["mrms"])
    if compressed_mesh.n_vertices == original.n_vertices:
        row.update(
            mse_sum=mse_sum(original.V, compressed_mesh.V),
            paper_vertex_snr=paper_vertex_snr(original.V, compressed_mesh.V),
            vertex_snr_db=vertex_snr(original.V, compressed_mesh.V),
        )
    row["compression_metric_seconds"] = time.perf_counter() - t0
    return row


@stage("metric.ber", "default")
def ber(extraction, *, alpha: float = 1e-3) -> dict:
    """BER row from any object (or dict) carrying ``bits_in`` and ``bits_out`` (``-1`` = erased bit).

    Row keys: ``ber`` (eq. 4.2), ``survival_rate`` (eq. 4.3), ``bit_errors``, ``bits``, ``erased``,
    ``p_value`` (binomial tail of the match count) and ``detected`` (``p_value < alpha``).
    """
    if isinstance(extraction, dict):
        get = extraction.get
    else:

        def get(name):
            return getattr(extraction, name, None)

    bits_in, bits_out = get("bits_in"), get("bits_out")
    if bits_in is None or bits_out is None:
        raise ValueError(f"metric.ber needs an item with bits_in and bits_out, got {type(extraction).__name__}")
    errors = bit_errors(bits_in, bits_out)
    n = len(as_bits(bits_in, name="bits_in"))
    if n == 0:
        raise ValueError("metric.ber needs at least one embedded bit, got none")
    p = detection_p_value(errors, n)
    return {
        "ber": errors / n,
        "survival_rate": 1.0 - errors / n,
        "bit_errors": errors,
        "bits": n,
        "erased": int((as_bits(bits_out, name="bits_out", erasures=True) < 0).sum()),
        "p_value": p,
        "detected": bool(p < alpha),
    }


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
