"""What the mark survives: the robustness frontier of issue 14 on the shared models.

    .venv/bin/python benchmarks/bench_frontier.py [--models bunny-libigl horse] [--skip marching-cubes-256]
        [--layer-bits 32] [--layer-fraction 0.1875] [--key K] [--json runs/bench-frontier.json]

Embeds a 256-bit payload (``--payload-bits``; default budget, ``ecc auto``) once per model, applies each attack of issue 14's
list, registers (the ``register.align`` stage: candidate poses, overlap, decodable verdict) and extracts,
and prints one row per attack: bit errors, detection, log10 p, whether the short layer decoded (``-`` without
one), the registration's residual, whether it converged / was decodable, and the attack's and the
extraction's seconds. Also the marked mesh's distortion (MRMS, Hausdorff, MSDM2 surrogate).
``--layer-bits`` / ``--layer-fraction`` set the short layer (``EmbedSettings``; 0 bits: none; default:
the embedder's defaults). Writes the same as JSON to runs/bench-frontier.json (or ``--json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.plugins.attack import connectivity, geometric, noise, remesh, resurface  # noqa: E402
from meshmark.plugins.io import read_mesh  # noqa: E402
from meshmark.plugins.mesh import Mesh  # noqa: E402
from meshmark.plugins.metric.distance import surface_distance_summary  # noqa: E402
from meshmark.plugins.metric.perceptual import msdm2  # noqa: E402
from meshmark.plugins.register.stages import align_stage  # noqa: E402
from meshmark.plugins.watermark import embed as E  # noqa: E402
from meshmark.plugins.watermark import stages as WS  # noqa: E402
from meshmark.plugins.watermark.extract import extract_marks  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"
KEY = "benchmark key: correct horse battery staple"


def _combined(V, F):
    V1, F1 = remesh.isotropic_remesh(V, F, relative=1.0)
    V2, F2 = geometric.random_similarity(V1, F1, 5)
    return noise.uniform_noise(V2, F2, 0.002, seed=1)


ATTACKS = {
    "noise-1%": lambda V, F: noise.uniform_noise(V, F, 0.01, seed=1),
    "smooth-50": lambda V, F: noise.laplacian_smooth(V, F, 50, 0.1),
    "smooth-100": lambda V, F: noise.laplacian_smooth(V, F, 100, 0.1),
    "taubin-50": lambda V, F: resurface.taubin_smooth(V, F, 50),
    "quantize-7": lambda V, F: noise.quantize(V, F, 7),
    "quantize-6": lambda V, F: noise.quantize(V, F, 6),
    "simplify-10%": lambda V, F: connectivity.simplify(V, F, 0.1),
    "simplify-5%": lambda V, F: connectivity.simplify(V, F, 0.05),
    "simplify-2%": lambda V, F: connectivity.simplify(V, F, 0.02),
    "crop-50%": lambda V, F: connectivity.crop(V, F, 0.5, seed=1),
    "crop-70%": lambda V, F: connectivity.crop(V, F, 0.7, seed=1),
    "remesh-1x": lambda V, F: remesh.isotropic_remesh(V, F, relative=1.0),
    "remesh-2x": lambda V, F: remesh.isotropic_remesh(V, F, relative=2.0),
    "marching-cubes-256": lambda V, F: resurface.marching_cubes_resurface(V, F, 256),
    "marching-cubes-128": lambda V, F: resurface.marching_cubes_resurface(V, F, 128),
    "scan": lambda V, F: resurface.simulated_scan(V, F, 50000, 0.001, 128, seed=1),
    "remesh+similarity+noise-0.2%": _combined,
}


def run_attack(name, fn, marked, reference, key=KEY):
    t0 = time.perf_counter()
    Va, Fa = fn(marked.mesh.V, marked.mesh.F)
    attack_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    aligned = align_stage(Mesh(Va, Fa, name="suspect"), reference)
    reg = aligned.meta["registration"]
    found = extract_marks(aligned.V, aligned.F, marked.record, key, registration=reg, bits_in=marked.payload.bits)
    s = found.summary()
    short = s["layers"][1]["decoded"] if len(s["layers"]) > 1 else None
    return {"bit_errors": s.get("bit_errors"), "detected": s["detected"], "decoded": s["decoded"],
            "payload_readable": s["payload_readable"], "short_layer": short, "log10_p": round(float(s["log10_p"]), 1), "residual_rel": reg["residual_rel"],
            "converged": reg["converged"], "decodable": reg["decodable"], "overlap": round(reg["overlap"], 2),
            "poses": len(reg["candidates"]), "attack_seconds": round(attack_seconds, 2),
            "extract_seconds": round(time.perf_counter() - t0, 2)}


def embed_model(V, F, bits: str, settings: E.EmbedSettings, key: str = KEY):
    """The embed pipeline's stages (prepare, ``domain.carrier:auto``, ``watermark.embed:spread``) with
    *settings* (the short layer's fraction is not a stage param)."""
    from meshmark.flow import StageContext
    from meshmark.plugins.domain.stages import carrier_auto
    from meshmark.plugins.prepare.stages import prepare

    context = StageContext(node="bench")
    prepared = prepare(Mesh(V, F, name="model"), context=context)
    coefficients = carrier_auto(prepared, context=context)
    return WS._embed(E.embed_spread, coefficients, prepared, WS.PayloadSpec("bits", bits=bits), key, settings)


def _layer_cell(r) -> str:
    return "-" if r["short_layer"] is None else "yes" if r["short_layer"] else "no"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["bunny-libigl", "horse"])
    parser.add_argument("--skip", nargs="*", default=[], help="attack names to skip")
    parser.add_argument("--only", nargs="*", default=None, help="run only these attacks")
    parser.add_argument("--layer-bits", type=int, default=None, help="short layer bits (0: none; default: the embedder's)")
    parser.add_argument("--layer-fraction", type=float, default=None, help="carrier share of the short layer")
    parser.add_argument("--payload-bits", type=int, default=256, help="payload length (random bits, seeded)")
    parser.add_argument("--key", default=KEY, help="the key to mark and read with (another key: another keyed layout)")
    parser.add_argument("--json", default=str(ROOT / "runs" / "bench-frontier.json"), help="where to write the JSON")
    args = parser.parse_args(argv)
    settings = E.EmbedSettings(min_chips=0)
    if args.layer_bits is not None:
        settings = dataclasses.replace(settings, layer_bits=args.layer_bits)
    if args.layer_fraction is not None:
        settings = dataclasses.replace(settings, layer_fraction=args.layer_fraction)
    out = {}
    bits = "".join(map(str, np.random.default_rng(256).integers(0, 2, args.payload_bits)))
    for model in args.models:
        path = MODELS / f"{model}.obj"
        if not path.exists():
            print(f"skip {model}: {path} not found")
            continue
        V, F, _ = read_mesh(path)
        try:
            marked = embed_model(V, F, bits, settings, args.key)
        except ValueError as exc:  # a mesh that cannot carry this payload: say so, go on
            print(f"\n{model}: not marked: {exc}")
            continue
        reference = marked.record.reference
        dist = surface_distance_summary(V, F, marked.mesh.V, marked.mesh.F, relative=True)
        perceptual = msdm2(marked.mesh.V, marked.mesh.F, V, F)
        layer = marked.record.header.get("layers") or [{}]
        print(f"\n{model}: {len(V)} vertices, {args.payload_bits} bits, short layer {layer[0].get('n_bits', 0)} bits on "
              f"{layer[0].get('fraction', 0):g} of {marked.report['carriers']} carriers, MRMS {dist['mrms']:.2e}, Hausdorff {dist['hausdorff']:.2e}, "
              f"MSDM2 surrogate {perceptual:.3f}")
        print(f"{'attack':30s} {'errors':>6s} {'det':>5s} {'log10p':>7s} {'layer':>5s} {'residual':>9s} {'conv':>5s} {'dec':>5s} "
              f"{'overlap':>7s} {'poses':>5s} {'attack s':>8s} {'extract s':>9s}")
        rows = {}
        for name, fn in ATTACKS.items():
            if name in args.skip or (args.only is not None and name not in args.only):
                continue
            r = rows[name] = run_attack(name, fn, marked, reference, args.key)
            print(f"{name:30s} {str(r['bit_errors']):>6s} {str(r['detected']):>5s} {r['log10_p']:7.1f} "
                  f"{_layer_cell(r):>5s} {r['residual_rel']:9.2e} {str(r['converged']):>5s} {str(r['decodable']):>5s} {r['overlap']:7.2f} "
                  f"{r['poses']:5d} {r['attack_seconds']:8.2f} {r['extract_seconds']:9.2f}", flush=True)
        out[model] = {"layer": layer[0], "carriers": marked.report["carriers"], "mrms_rel": dist["mrms"], "hausdorff_rel": dist["hausdorff"], "msdm2": perceptual, "attacks": rows}
    target = Path(args.json)
    target.parent.mkdir(exist_ok=True)
    target.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
