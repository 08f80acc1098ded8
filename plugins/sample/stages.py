"""Stages: regular sampling of a parameterized mesh on a subdivided sphere, and resampling back."""

from __future__ import annotations

import sys
from typing import Literal

from meshmark.flow import hookimpl, stage
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.sample.sampling import (
    SampledSignal,
    SphericalSampling,
    choose_level,
    resample_mesh,
    sample_surface,
)

MIN_LEVEL = 4


@stage("sample.sphere", "regular")
def sample(
    sphere,
    *,
    level: int | None = None,
    base: Literal["icosahedron", "octahedron", "tetrahedron"] = "icosahedron",
) -> SphericalSampling:
    """Sample a spherically parameterized mesh at the vertices of a subdivided sphere.

    ``sphere`` is the parameterizer's ``SphericalMesh`` (read duck-typed: ``sphere.mesh.V``,
    ``sphere.mesh.F``, ``sphere.S``). ``level`` defaults to the smallest subdivision with at
    least as many samples as the mesh has vertices (at least 4, at most 8).
    """
    mesh = sphere.mesh
    if level is None:  # at least MIN_LEVEL, so a 3-level wavelet transform has bands on tiny meshes
        level = max(choose_level(mesh.V.shape[0], base), MIN_LEVEL)
    return sample_surface(mesh.V, mesh.F, sphere.S, level=level, base=base, name=getattr(mesh, "name", "mesh"))


@stage("sample.resample-mesh", "default")
def resample(signal: SampledSignal) -> Mesh:
    """Move the original mesh's vertices by the sampled signal's displacement (same connectivity)."""
    sampling = signal.sampling
    V = resample_mesh(sampling.V, sampling, signal.values)
    meta = {"resampled": {"base": sampling.base, "level": sampling.level, **dict(signal.meta)}}
    return Mesh(V, sampling.F.copy(), name=sampling.name, meta=meta)


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
