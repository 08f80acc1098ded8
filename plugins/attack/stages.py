"""Stages of the ``attack`` family (thin wrappers over the plain functions of :mod:`meshmark.plugins.attack`).

Each returns a new :class:`~plugins.mesh.Mesh` with the same name and ``meta["attack"] = {"name": ...,
**params}``.
"""

from __future__ import annotations

import sys
from typing import Literal

from meshmark.flow import hookimpl, stage
from meshmark.plugins.attack.codec import draco
from meshmark.plugins.attack.connectivity import crop, reorder, simplify, subdivide
from meshmark.plugins.attack.geometric import random_similarity, rotate, scale, translate
from meshmark.plugins.attack.noise import laplacian_smooth, quantize, uniform_noise
from meshmark.plugins.attack.presets import apply_preset
from meshmark.plugins.attack.remesh import isotropic_remesh
from meshmark.plugins.attack.resurface import marching_cubes_resurface, simulated_scan, taubin_smooth
from meshmark.plugins.mesh import Mesh

PaperAttack = Literal[
    "translate-1",
    "translate-2",
    "rotate-y30",
    "rotate-x30-z60",
    "scale-0.6-2-3",
    "scale-3-0.5-0.2",
    "subdivide-1to4",
    "lossy-compression",
    "subdivide-loop",
]


def _attacked(mesh: Mesh, result, name: str, **params) -> Mesh:
    V, F = result
    return mesh.replace(V=V, F=F, meta={"attack": {"name": name, **params}})


@stage("attack.translate", "default")
def translate_stage(mesh: Mesh, *, offset: list[float]) -> Mesh:
    """Translate by ``offset`` (3 numbers)."""
    return _attacked(mesh, translate(mesh.V, mesh.F, offset), "translate", offset=list(offset))


@stage("attack.rotate", "default")
def rotate_stage(mesh: Mesh, *, angles: list[float]) -> Mesh:
    """Rotate about the origin by ``angles = [x, y, z]`` degrees, about x first, then y, then z."""
    return _attacked(mesh, rotate(mesh.V, mesh.F, angles), "rotate", angles=list(angles))


@stage("attack.scale", "default")
def scale_stage(mesh: Mesh, *, factors: list[float]) -> Mesh:
    """Scale about the origin by one factor or one per axis."""
    return _attacked(mesh, scale(mesh.V, mesh.F, factors), "scale", factors=list(factors))


@stage("attack.similarity", "default")
def similarity_stage(mesh: Mesh, *, seed: int = 0) -> Mesh:
    """Random rotation, uniform scale (0.1..10) and far translation, from ``seed``."""
    return _attacked(mesh, random_similarity(mesh.V, mesh.F, seed), "similarity", seed=seed)


@stage("attack.reorder", "default")
def reorder_stage(mesh: Mesh, *, seed: int = 0) -> Mesh:
    """Random permutation of vertices, faces and (cyclically) the corners of each face."""
    return _attacked(mesh, reorder(mesh.V, mesh.F, seed), "reorder", seed=seed)


@stage("attack.noise", "default")
def noise_stage(mesh: Mesh, *, intensity: float, seed: int = 0) -> Mesh:
    """Uniform noise of amplitude ``intensity`` x mean vertex distance to the centroid."""
    return _attacked(
        mesh, uniform_noise(mesh.V, mesh.F, intensity, seed), "noise", intensity=intensity, seed=seed
    )


@stage("attack.smooth", "default")
def smooth_stage(mesh: Mesh, *, iterations: int, lambda_: float = 0.1) -> Mesh:
    """Uniform Laplacian smoothing, ``iterations`` steps of size ``lambda_``."""
    result = laplacian_smooth(mesh.V, mesh.F, iterations, lambda_)
    return _attacked(mesh, result, "smooth", iterations=iterations, lambda_=lambda_)


@stage("attack.quantize", "default")
def quantize_stage(mesh: Mesh, *, bits: int) -> Mesh:
    """Quantize each coordinate to ``2**bits`` levels of the bounding box (cell centres)."""
    return _attacked(mesh, quantize(mesh.V, mesh.F, bits), "quantize", bits=bits)


@stage("attack.simplify", "default")
def simplify_stage(mesh: Mesh, *, ratio: float) -> Mesh:
    """Quadric edge-collapse simplification to ``ratio`` of the faces (fast_simplification)."""
    return _attacked(mesh, simplify(mesh.V, mesh.F, ratio), "simplify", ratio=ratio)


@stage("attack.subdivide", "default")
def subdivide_stage(mesh: Mesh, *, scheme: Literal["loop", "midpoint", "sqrt3"], iterations: int = 1) -> Mesh:
    """Loop, midpoint 1:4 or Kobbelt sqrt(3) subdivision."""
    result = subdivide(mesh.V, mesh.F, scheme, iterations)
    return _attacked(mesh, result, "subdivide", scheme=scheme, iterations=iterations)


@stage("attack.crop", "default")
def crop_stage(mesh: Mesh, *, fraction: float, seed: int = 0) -> Mesh:
    """Remove about ``fraction`` of the surface area beyond a plane of seeded direction."""
    return _attacked(mesh, crop(mesh.V, mesh.F, fraction, seed), "crop", fraction=fraction, seed=seed)


@stage("attack.draco", "default")
def draco_stage(mesh: Mesh, *, bits: int = 11) -> Mesh:
    """Round trip through Google Draco with ``bits`` quantization bits."""
    return _attacked(mesh, draco(mesh.V, mesh.F, bits), "draco", bits=bits)


@stage("attack.paper", "default")
def paper_stage(mesh: Mesh, *, name: PaperAttack) -> Mesh:
    """One of the paper's eight attacks (section 4.2) by name, or ``subdivide-loop`` (the smoothing reading
    of attack 7)."""
    return _attacked(mesh, apply_preset(mesh.V, mesh.F, name), "paper", preset=name)


@stage("attack.taubin", "default")
def taubin_stage(mesh: Mesh, *, iterations: int, lambda_: float = 0.5, mu: float = -0.53) -> Mesh:
    """Taubin λ/μ smoothing (non-shrinking low-pass), ``iterations`` pairs of steps."""
    result = taubin_smooth(mesh.V, mesh.F, iterations, lambda_, mu)
    return _attacked(mesh, result, "taubin", iterations=iterations, lambda_=lambda_, mu=mu)


@stage("attack.remesh", "default")
def remesh_stage(mesh: Mesh, *, relative: float = 1.0, iterations: int = 5,
                 implementation: Literal["auto", "numpy", "pymeshlab"] = "auto") -> Mesh:
    """Isotropic remeshing to ``relative`` x the mean edge length (pymeshlab when installed, else numpy)."""
    result = isotropic_remesh(mesh.V, mesh.F, relative=relative, iterations=iterations,
                              implementation=implementation)
    return _attacked(mesh, result, "remesh", relative=relative, iterations=iterations)


@stage("attack.marching-cubes", "default")
def marching_cubes_stage(mesh: Mesh, *, resolution: int = 128,
                         field: Literal["winding-number", "signed-distance"] = "winding-number") -> Mesh:
    """Re-extract the surface by marching cubes from its winding-number grid (``resolution`` cells along
    the longest side): the FuncEvade attack."""
    result = marching_cubes_resurface(mesh.V, mesh.F, resolution, field)
    return _attacked(mesh, result, "marching-cubes", resolution=resolution, field=field)


@stage("attack.scan", "default")
def scan_stage(mesh: Mesh, *, n_points: int = 50000, noise: float = 0.001, resolution: int = 128, seed: int = 0,
               reconstruction: Literal["winding-number", "poisson"] = "winding-number") -> Mesh:
    """A simulated scan: surface samples with depth noise (× diagonal), then a reconstructed surface."""
    result = simulated_scan(mesh.V, mesh.F, n_points, noise, resolution, seed, reconstruction)
    return _attacked(mesh, result, "scan", n_points=n_points, noise=noise, resolution=resolution, seed=seed,
                     reconstruction=reconstruction)


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
