"""Stages of the ``register`` family (thin wrappers over :mod:`meshmark.plugins.register.icp`)."""

from __future__ import annotations

import sys

from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.register.icp import align, apply_transform


@stage("register.align", "icp")
def align_stage(
    suspect: Mesh,
    reference: Mesh,
    *,
    allow_affine: bool = True,
    allow_mirror: bool = False,
    trim: float = 0.1,
    converged_residual: float = 2e-3,
    context: StageContext | None = None,
) -> Mesh:
    """Bring the suspect mesh into the reference's frame (multi-start PCA/whitening + trimmed ICP).

    Returns the suspect with transformed vertices (faces unchanged) and
    ``meta["registration"] = {kind, residual_rel, reverse_residual_rel, converged, matrix, seconds, start,
    iterations, decodable, overlap, candidates, candidate_residuals}`` (``candidates``: the poses to try,
    ``matrix`` first, then its compositions with the reference's self-symmetries); warns (through the
    context) when the alignment did not converge, saying whether the extractor will still decode.
    """
    result = align(
        suspect.V,
        suspect.F,
        reference.V,
        reference.F,
        allow_affine=allow_affine,
        allow_mirror=allow_mirror,
        trim=trim,
        converged_residual=converged_residual,
    )
    info = {
        "kind": result.kind,
        "residual_rel": float(result.residual_rel),
        "reverse_residual_rel": float(result.reverse_residual_rel),
        "converged": bool(result.converged),
        "matrix": result.matrix.tolist(),
        "seconds": float(result.seconds),
        "start": result.start,
        "iterations": int(result.iterations),
        "decodable": bool(result.decodable),
        "overlap": float(result.overlap),
        "candidates": [m.tolist() for m in result.candidates],
        "candidate_residuals": [float(r) for r in result.candidate_residuals],
    }
    if not result.converged and context is not None:
        context.warn(
            f"registration of {suspect.name!r} did not converge (residual_rel {result.residual_rel:.2e}, "
            f"reverse {result.reverse_residual_rel:.2e}, overlap {result.overlap:.2f}, threshold "
            f"{converged_residual:.1e}); "
            + ("decoding anyway: the mark's statistic judges the pose" if result.decodable else
               "no pose explains the suspect")
        )
    return suspect.replace(
        V=apply_transform(suspect.V, result.matrix), F=suspect.F.copy(), meta={"registration": info}
    )


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
