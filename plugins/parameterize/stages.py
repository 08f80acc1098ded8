"""Stages ``parameterize.sphere:{cmcf, progressive, radial}``."""

from __future__ import annotations

import sys
import time
from typing import Literal

import numpy as np
from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.geometry import triangle_areas
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare.topology import attached_report

from . import SphericalMesh
from .conformal import conformal_sphere
from .diagnostics import check_sphere_topology, density_statistics, parameterization_diagnostics
from .moebius import align_rotation, vertex_weights_from_faces
from .progressive import progressive_sphere
from .radial import radial_sphere


def _canonical(mesh: Mesh, S: np.ndarray) -> np.ndarray:
    """Canonical rotation (area-weighted Procrustes to the input). The Möbius normalization
    (:func:`moebius_center`) is applied by the methods to the conformal / base map, before the
    density-equalizing flow: a boost applied after it would shrink the equalized regions again."""
    area = triangle_areas(mesh.V, mesh.F)
    S, _ = align_rotation(S, mesh.V, vertex_weights_from_faces(mesh.F, len(S), area))
    return S


def _result(mesh, S, method, seconds, bijective_topology):
    d = parameterization_diagnostics(mesh.V, mesh.F, S)
    d.update(density_statistics(mesh.V, mesh.F, S))
    d["seconds"] = seconds
    return SphericalMesh(mesh=mesh, S=S, method=method, diagnostics=d,
                         bijective=bool(bijective_topology and d["flipped"] == 0))


def _is_known_sphere(mesh: Mesh) -> bool:
    """True when the topology report ``mesh.prepare`` attached to this mesh (``meta["topology"]``,
    for this very connectivity) establishes what :func:`check_sphere_topology` checks; without
    one the check computes it. Only connectivity facts are used: a zero ``degenerate_faces``
    implies no repeated corner."""
    r = attached_report(mesh.meta, mesh.n_vertices, mesh.F)
    return bool(r and r["closed"] and r["manifold"] and r["consistently_oriented"] and r["components"] == 1
                and r["genus"] == 0 and r["unreferenced_vertices"] == 0 and r["degenerate_faces"] == 0
                and r["faces"] >= 4)


def _bijective(mesh: Mesh, method: str, context: StageContext, compute) -> SphericalMesh:
    """Topology check, the map, its canonical rotation and diagnostics; warns if any face folded."""
    if not _is_known_sphere(mesh):
        check_sphere_topology(mesh.V, mesh.F)
    t0 = time.perf_counter()
    S = _canonical(mesh, compute())
    out = _result(mesh, S, method, time.perf_counter() - t0, True)
    if out.diagnostics["flipped"]:
        context.warn(f"{method} left {out.diagnostics['flipped']} flipped triangles: the map is not bijective")
    return out


@stage("parameterize.sphere", "cmcf")
def sphere_cmcf(
    mesh: Mesh,
    *,
    steps: int = 10,
    time_step: float = 2.0,
    coarse_vertices: int = 600,
    area_correction: bool = True,
    ratio: float = 3.0,
    context: StageContext,
) -> SphericalMesh:
    """Bijective spherical map: conformalized mean curvature flow on a coarse copy, Möbius centring,
    then area correction (reweighted spherical Tutte) level by level back to the full mesh, with
    untangling. Raises TopologyError unless genus 0."""
    return _bijective(mesh, "cmcf", context, lambda: conformal_sphere(
        mesh.V, mesh.F, steps=steps, time_step=time_step, coarse_vertices=coarse_vertices,
        area_correction=area_correction, ratio=ratio))


@stage("parameterize.sphere", "progressive")
def sphere_progressive(
    mesh: Mesh,
    *,
    base_vertices: int = 600,
    ratio: float = 3.0,
    area_method: Literal["tutte", "flow", "none"] = "tutte",
    context: StageContext,
) -> SphericalMesh:
    """Bijective spherical map by progressive coarse-to-fine embedding (base mesh by spherical
    Tutte relaxation, levels split back by local parameterization). Raises TopologyError unless genus 0."""
    return _bijective(mesh, "progressive", context, lambda: progressive_sphere(
        mesh.V, mesh.F, base_vertices=base_vertices, ratio=ratio, area_method=area_method))


@stage("parameterize.sphere", "radial")
def sphere_radial(
    mesh: Mesh,
    *,
    smoothing_steps: int = 3,
    time_step: float = 5.0,
    context: StageContext,
) -> SphericalMesh:
    """Fallback for any topology: central projection of a smoothed copy (NOT bijective)."""
    t0 = time.perf_counter()
    S = radial_sphere(mesh.V, mesh.F, smoothing_steps=smoothing_steps, time_step=time_step)
    out = _result(mesh, S, "radial", time.perf_counter() - t0, False)
    d = out.diagnostics
    context.warn(
        f"radial spherical map (not bijective): {d['flipped']} flipped triangles, coverage "
        f"{100 * d['coverage']:.1f} % of the surface at >= 1/16 of the mean sample density"
    )
    return out


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
