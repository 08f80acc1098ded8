"""Stage ``mesh.inspect``: the report behind ``meshmark inspect`` (the same choices ``embed`` makes)."""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import Literal

from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.domain import stages as D
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare import stages as prep
from meshmark.plugins.prepare.topology import topology_report

MIN_PAYLOAD_BITS = 16


def _topology(mesh: Mesh) -> dict:
    topo = topology_report(mesh.V, mesh.F)
    return {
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


def carrier_capacity(carrier, target_rms: float) -> dict:
    """Payload bits the default embedder carries on these coefficients (what ``embed`` reports as
    ``capacity_bits``), with and without error correction."""
    from meshmark.plugins.watermark.channel import Channel
    from meshmark.plugins.watermark.embed import EmbedSettings, capacity
    from meshmark.plugins.watermark.spread import plan_carriers
    from meshmark.plugins.watermark.stages import domain_min_chips

    settings = EmbedSettings(target_rms=target_rms)
    settings = dataclasses.replace(settings, min_chips=domain_min_chips(carrier.sampling))
    plan = plan_carriers(carrier.transform, Channel.from_sampling(carrier.sampling), min_gain=settings.min_gain)
    cap = capacity(plan, settings)
    return {"payload_bits": cap["payload_bits_coded"], "payload_bits_without_ecc": cap["payload_bits_uncoded"],
            "carriers": cap["carriers"], "target_rms": target_rms}


PROBE_MESSAGE = "PROBE-64"  # an 8-character text ID, the payload users embed most


def _probe(carrier, prepared, target_rms: float) -> str:
    """Why ``embed`` would leave the sphere for the spectral domain ("" when it stays): a 64-bit
    text ID embedded and read back in memory, exactly as ``embed`` does before writing anything
    (the sphere's map can fold the samples so that the mark does not read back)."""
    from meshmark.plugins.watermark import embed as E
    from meshmark.plugins.watermark import stages as WS

    settings = E.EmbedSettings(target_rms=target_rms, min_chips=0)
    try:
        marked = WS._embed(E.embed_spread, carrier, prepared, WS.PayloadSpec("text", text=PROBE_MESSAGE),
                           "meshmark-inspect-probe", settings, verify=True)
    except ValueError:  # too little capacity for the probe: the capacity check above reports it
        return ""
    return str(marked.report.get("fallback", ""))


@stage("mesh.inspect", "default")
def inspect(
    mesh: Mesh,
    *,
    domain: Literal["auto", "sphere", "spectral"] = "auto",
    parameterizer: Literal["cmcf", "progressive", "radial"] = "cmcf",
    fill_holes_max: int = 200,
    target_rms: float = 3e-4,
    context: StageContext,
) -> dict:
    """Topology of the input, the carrier domain ``embed`` chooses (``domain``) and the repairs
    for it, the spherical map's diagnostics (``flipped``, ``low_density_area``, ``seconds``) on the
    spherical domain, the payload capacity at the distortion budget ``target_rms``; problems that
    stop marking are reported under ``problem`` (with the fix to try), not raised — the same
    refusals ``embed`` gives."""
    t0 = time.perf_counter()
    out = _topology(mesh)

    def refuse(exc: Exception, stage_name: str) -> dict:
        out.update(problem=str(exc), stage=stage_name, seconds=time.perf_counter() - t0)
        return out

    try:
        prepared = prep.prepare(mesh, domain=domain, fill_holes_max=fill_holes_max, context=context)
    except ValueError as exc:
        return refuse(exc, "mesh.prepare")
    out["repairs"] = prepared.repairs
    out["prepared"] = {k: prepared.report_after[k] for k in ("vertices", "faces", "genus", "closed", "manifold")}
    impl = {"auto": D.carrier_auto, "sphere": D.carrier_sphere, "spectral": D.carrier_spectral}[domain]
    try:
        carrier = impl(prepared, parameterizer=parameterizer, context=context)
    except ValueError as exc:
        return refuse(exc, "domain.carrier")
    try:
        out["capacity"] = carrier_capacity(carrier, target_rms)
    except ValueError as exc:
        if not (carrier.auto and carrier.domain == "sphere"):
            return refuse(exc, "watermark.embed")
        out["fallback"] = f"spherical domain: {exc}"  # embed moves to the spectral domain too
        try:
            carrier = D.spectral_coefficients(prepared)
            out["capacity"] = carrier_capacity(carrier, target_rms)
        except ValueError as exc2:
            return refuse(exc2, "watermark.embed")
    if carrier.domain == "sphere" and carrier.auto and "fallback" not in out:
        probe = _probe(carrier, prepared, target_rms)
        if probe:  # embed would move to the spectral domain: say so, with that domain's capacity
            out["fallback"] = probe
            try:
                carrier = D.spectral_coefficients(prepared)
                out["capacity"] = carrier_capacity(carrier, target_rms)
            except ValueError as exc:
                return refuse(exc, "watermark.embed")
    out["domain"] = carrier.domain
    if carrier.domain == "sphere":
        d = carrier.diagnostics
        out["parameterization"] = {k: d[k] for k in ("method", "bijective", "flipped", "low_density_area",
                                                     "area_distortion", "seconds") if k in d}
        out["sampling_level"] = int(carrier.sampling.level)
    else:
        out["spectral"] = carrier.sampling.describe()
        if prepared.refusal:
            out["why_not_sphere"] = prepared.refusal
    if out["capacity"]["payload_bits_without_ecc"] < MIN_PAYLOAD_BITS:
        return refuse(ValueError(
            f"too small to carry a watermark: this mesh ({prepared.mesh.n_vertices} vertices) carries "
            f"{out['capacity']['payload_bits_without_ecc']} bits; meshmark needs a mesh that carries at least "
            f"{MIN_PAYLOAD_BITS} (a few hundred vertices)"), "watermark.embed")
    out["ok"] = bool(carrier.domain == "spectral" or carrier.diagnostics.get("bijective", True)
                     or carrier.diagnostics.get("method") == "radial")
    out["seconds"] = time.perf_counter() - t0
    return out


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
