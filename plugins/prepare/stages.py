"""Stage ``mesh.prepare``: repair a mesh for its carrier domain, keeping a map to the input."""

from __future__ import annotations

import sys
from typing import Literal

from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare import Prepared, prepare_as_is, prepare_mesh
from meshmark.plugins.prepare.topology import MeshTopologyError, topology_meta

Domain = Literal["auto", "sphere", "spectral"]


def _spherical(mesh: Mesh, fill_holes_max, merge_tolerance, split_pinched, keep_largest_component):
    return prepare_mesh(mesh.V, mesh.F, merge_tolerance=merge_tolerance, fill_holes_max=fill_holes_max,
                        split_pinched=split_pinched, keep_largest_component=keep_largest_component)


def choose_preparation(mesh: Mesh, *, domain: Domain = "auto", fill_holes_max: int = 200,
                       merge_tolerance: float = 1e-12, split_pinched: bool = True,
                       keep_largest_component: bool = False):
    """``(Preparation, domain, refusal)``: the spherical repairs when they reach one closed genus-0
    manifold part (``domain="auto"`` or ``"sphere"``), else the mesh carried as it is for the
    spectral domain (``"auto"`` or ``"spectral"``); ``refusal`` says why the sphere did not fit."""
    if domain not in ("auto", "sphere", "spectral"):
        raise ValueError(f"domain must be 'auto', 'sphere' or 'spectral', got {domain!r}")
    refusal = ""
    if domain in ("auto", "sphere"):
        try:
            result = _spherical(mesh, fill_holes_max, merge_tolerance, split_pinched, keep_largest_component)
        except MeshTopologyError as exc:
            if domain == "sphere" or exc.problem == "too_small":
                raise
            refusal = str(exc)
        else:
            genus = result.report_after.get("genus")
            if domain == "sphere" or not genus:
                return result, "sphere", ""
            refusal = f"the prepared mesh has genus {genus}: a bijective spherical map needs genus 0"
    return prepare_as_is(mesh.V, mesh.F, merge_tolerance=merge_tolerance), "spectral", refusal


def carried_as_is(prepared: Prepared, merge_tolerance: float = 1e-12) -> Prepared:
    """*prepared* itself when it is for the spectral domain, else its input prepared anew as it is
    (no hole patches, no split vertices: the spectral domain must not mark faces the input lacks)."""
    if prepared.domain == "spectral":
        return prepared
    mesh = prepared.input
    result = prepare_as_is(mesh.V, mesh.F, merge_tolerance=merge_tolerance)
    return Prepared(input=mesh, mesh=mesh.replace(V=result.V, F=result.F, meta={"repairs": result.repairs,
                                                                                 "domain": "spectral"}),
                    input_index=result.input_index, filled=result.filled, report=result.report_before,
                    report_after=result.report_after, repairs=result.repairs, domain="spectral",
                    refusal="the spherical path could not carry the mark")


@stage("mesh.prepare", "default")
def prepare(
    mesh: Mesh,
    *,
    domain: Domain = "auto",
    fill_holes_max: int = 200,
    merge_tolerance: float = 1e-12,
    split_pinched: bool = True,
    keep_largest_component: bool = False,
    context: StageContext,
) -> Prepared:
    """Repair a mesh for its carrier domain (``domain``: ``auto`` chooses).

    The spherical domain needs a closed, manifold, consistently oriented, one-piece genus-0 mesh:
    coincident vertices merge (``merge_tolerance`` relative to the bounding-box diagonal),
    unreferenced vertices and degenerate or duplicate faces go, pinched vertices split, faces are
    oriented outward and holes of at most ``fill_holes_max`` edges filled. When that does not reach
    one closed genus-0 part (several parts, handles, larger holes, non-manifold edges), ``auto``
    carries the mesh as it is for the spectral domain (coincident boundary vertices merged,
    degenerate faces dropped; no topology refused); ``sphere`` raises a ``MeshTopologyError``
    naming the problem instead.
    """
    result, chosen, refusal = choose_preparation(
        mesh, domain=domain, fill_holes_max=fill_holes_max, merge_tolerance=merge_tolerance,
        split_pinched=split_pinched, keep_largest_component=keep_largest_component)
    if result.repairs:
        done = ", ".join(f"{r['repair']} {r['count']}" for r in result.repairs)
        context.warn(f"{mesh.name}: repaired: {done}")
    if chosen == "sphere" and result.report_after.get("genus"):
        context.warn(f"{mesh.name}: prepared mesh has genus {result.report_after['genus']}; "
                     "a bijective spherical map needs genus 0")
    topology = topology_meta(len(result.V), result.F, result.report_after)
    prepared_mesh = mesh.replace(V=result.V, F=result.F,
                                 meta={"repairs": result.repairs, "domain": chosen, "topology": topology})
    return Prepared(
        input=mesh,
        mesh=prepared_mesh,
        input_index=result.input_index,
        filled=result.filled,
        report=result.report_before,
        report_after=result.report_after,
        repairs=result.repairs,
        domain=chosen,
        refusal=refusal,
    )


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
