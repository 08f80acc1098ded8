"""Stage ``mesh.inspect``: the report behind ``meshmark inspect``."""

from __future__ import annotations

import sys
import time
from typing import Literal

from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.parameterize import stages as P
from meshmark.plugins.prepare import stages as prep
from meshmark.plugins.prepare.topology import topology_report
from meshmark.plugins.sample.sampling import choose_level
from meshmark.plugins.sample.stages import MIN_LEVEL

MIN_PAYLOAD_BITS = 16


@stage("mesh.inspect", "default")
def inspect(
    mesh: Mesh,
    *,
    parameterizer: Literal["cmcf", "progressive", "radial"] = "cmcf",
    fill_holes_max: int = 200,
    target_rms: float = 3e-4,
    context: StageContext,
) -> dict:
    """Topology of the input, the repairs preparation makes, the spherical map's diagnostics
    (``flipped``, ``low_density_area``, ``seconds``), the sampling level and the payload capacity
    at the distortion budget ``target_rms``; problems that stop marking are reported under
    ``problem`` (with the fix to try), not raised."""
    t0 = time.perf_counter()
    topo = topology_report(mesh.V, mesh.F)
    out = {
        "name": mesh.name,
        "vertices": topo["vertices"],
        "faces": topo["faces"],
        "components": topo["components"],
        "holes": topo["boundary_loops"],
        "hole_sizes": topo["boundary_loop_lengths"],
        "genus": topo["genus"],
        "manifold": topo["manifold"],
        "closed": topo["closed"],
        "unreferenced_vertices": topo["unreferenced_vertices"],
        "duplicate_vertices": topo["duplicate_vertices"],
        "non_manifold_edges": topo["non_manifold_edges"],
        "non_manifold_vertices": topo["non_manifold_vertices"],
        "repairs": [],
        "ok": False,
    }
    try:
        prepared = prep.prepare(mesh, fill_holes_max=fill_holes_max, context=context)
    except ValueError as exc:
        out.update(problem=str(exc), stage="mesh.prepare", seconds=time.perf_counter() - t0)
        return out
    out["repairs"] = prepared.repairs
    out["prepared"] = {k: prepared.report_after[k] for k in ("vertices", "faces", "genus", "closed", "manifold")}
    method = parameterizer
    if prepared.report_after.get("genus"):
        out["warning"] = (f"genus {prepared.report_after['genus']}: no bijective spherical map exists; "
                          "falling back to the 'radial' parameterizer (not bijective)")
        method = "radial"
    fn = {"cmcf": P.sphere_cmcf, "progressive": P.sphere_progressive, "radial": P.sphere_radial}[method]
    try:
        sphere = fn(prepared.mesh, context=context)
    except ValueError as exc:
        out.update(problem=str(exc), stage="parameterize.sphere", seconds=time.perf_counter() - t0)
        return out
    d = sphere.diagnostics
    out["parameterization"] = {"method": method, "bijective": sphere.bijective, "flipped": int(d["flipped"]),
                               "low_density_area": float(d["low_density_area"]),
                               "area_distortion": float(d["area_distortion"]), "seconds": float(d["seconds"])}
    out["sampling_level"] = max(choose_level(prepared.mesh.n_vertices), MIN_LEVEL)
    try:
        out["capacity"] = _capacity(sphere, target_rms)
    except ValueError as exc:
        out.update(problem=str(exc), stage="watermark.embed", seconds=time.perf_counter() - t0)
        return out
    if out["capacity"]["payload_bits_without_ecc"] < MIN_PAYLOAD_BITS:
        out.update(problem=f"too small to carry a watermark: this mesh ({prepared.mesh.n_vertices} vertices) carries "
                           f"{out['capacity']['payload_bits_without_ecc']} bits; meshmark needs a mesh that carries "
                           f"at least {MIN_PAYLOAD_BITS} (a few hundred vertices)",
                   stage="watermark.embed", seconds=time.perf_counter() - t0)
        return out
    out["ok"] = bool(sphere.bijective or method == "radial")
    out["seconds"] = time.perf_counter() - t0
    return out


def _capacity(sphere, target_rms: float) -> dict:
    """Payload bits the default embedder carries on this mesh (with and without error correction)."""
    from meshmark.plugins.sample.sampling import sample_surface
    from meshmark.plugins.watermark.channel import Channel
    from meshmark.plugins.watermark.embed import EmbedSettings, capacity
    from meshmark.plugins.watermark.spread import plan_carriers
    from meshmark.plugins.wavelet import spherical_wavelet

    level = max(choose_level(sphere.mesh.V.shape[0]), MIN_LEVEL)
    sampling = sample_surface(sphere.mesh.V, sphere.mesh.F, sphere.S, level=level, name=sphere.mesh.name)
    transform = spherical_wavelet("butterfly-lifting", sampling.hierarchy, 3)
    settings = EmbedSettings(target_rms=target_rms)
    cap = capacity(plan_carriers(transform, Channel.from_sampling(sampling), min_gain=settings.min_gain), settings)
    return {"payload_bits": cap["payload_bits_coded"], "payload_bits_without_ecc": cap["payload_bits_uncoded"],
            "carriers": cap["carriers"], "target_rms": target_rms}


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
