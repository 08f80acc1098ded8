"""Stage ``mesh.prepare``: repair a mesh for spherical parameterization, keeping a map to the input."""

from __future__ import annotations

import sys

from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare import Prepared, prepare_mesh


@stage("mesh.prepare", "default")
def prepare(
    mesh: Mesh,
    *,
    fill_holes_max: int = 200,
    merge_tolerance: float = 1e-12,
    split_pinched: bool = True,
    keep_largest_component: bool = False,
    context: StageContext,
) -> Prepared:
    """Repair a mesh into a closed, manifold, consistently oriented, one-piece mesh.

    Merges coincident vertices (``merge_tolerance`` relative to the bounding-box diagonal), drops
    unreferenced vertices and degenerate or duplicate faces, splits pinched vertices, orients faces
    outward and fills holes of at most ``fill_holes_max`` edges; raises a ``MeshTopologyError``
    naming the problem for what cannot be repaired (non-manifold edges, several components unless
    ``keep_largest_component``, larger holes). Genus > 0 is reported, not refused.
    """
    result = prepare_mesh(
        mesh.V,
        mesh.F,
        merge_tolerance=merge_tolerance,
        fill_holes_max=fill_holes_max,
        split_pinched=split_pinched,
        keep_largest_component=keep_largest_component,
    )
    if result.repairs:
        done = ", ".join(f"{r['repair']} {r['count']}" for r in result.repairs)
        context.warn(f"{mesh.name}: repaired: {done}")
    if result.report_after.get("genus"):
        context.warn(f"{mesh.name}: prepared mesh has genus {result.report_after['genus']}; "
                     "a bijective spherical map needs genus 0")
    prepared_mesh = mesh.replace(V=result.V, F=result.F, meta={"repairs": result.repairs})
    return Prepared(
        input=mesh,
        mesh=prepared_mesh,
        input_index=result.input_index,
        filled=result.filled,
        report=result.report_before,
        report_after=result.report_after,
        repairs=result.repairs,
    )


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
