"""Watermark robustness, capacity, false alarms and speed on ../shared/models (issue 4's figures).

    .venv/bin/python benchmarks/bench_watermark.py [--models stanford-bunny horse] [--quick] [--layer-bits 32]

Prints, per model: the 256-bit payload's bit errors after each attack (RMS 3e-4 of the diagonal);
channel BER of 1024 raw bits (--ecc none) under the paper's eight attacks; the 16,384-bit logo on
the Loop-subdivided horse; false-alarm trials (wrong keys, unmarked meshes, another model's
record) with the p-value calibration; the whole `meshmark embed` / `extract` commands' times
(median of 3). ``--layer-bits N`` adds a short N-bit layer to the 256-bit payload and reports which
layers decode after each attack. Writes the same as JSON to runs/bench-watermark.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.plugins import api  # noqa: E402
from meshmark.plugins.attack import codec, connectivity, geometric, noise  # noqa: E402
from meshmark.plugins.attack.presets import PAPER_ATTACKS, apply_preset  # noqa: E402
from meshmark.plugins.io import read_mesh  # noqa: E402
from meshmark.plugins.register.icp import align, apply_transform  # noqa: E402
from meshmark.plugins.watermark.extract import decode_reading, null_trial_key, read_suspect  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"
KEY = "benchmark key: correct horse battery staple"

ATTACKS = {
    **{name: (lambda V, F, n=name: apply_preset(V, F, n)) for name in PAPER_ATTACKS},
    "reorder": lambda V, F: connectivity.reorder(V, F, seed=1),
    "draco-11": lambda V, F: codec.draco(V, F, 11),
    "draco-14": lambda V, F: codec.draco(V, F, 14),
    **{f"quantize-{b}": (lambda V, F, b=b: noise.quantize(V, F, b)) for b in (8, 9, 10, 11)},
    "noise-0.1%": lambda V, F: noise.uniform_noise(V, F, 0.001, seed=1),
    "noise-0.3%": lambda V, F: noise.uniform_noise(V, F, 0.003, seed=1),
    "smooth-5": lambda V, F: noise.laplacian_smooth(V, F, 5),
    "smooth-10": lambda V, F: noise.laplacian_smooth(V, F, 10),
    "loop": lambda V, F: connectivity.subdivide(V, F, "loop"),
    "simplify-50%": lambda V, F: connectivity.simplify(V, F, 0.5),
    "crop-10%": lambda V, F: connectivity.crop(V, F, 0.1, seed=1),
    # reported, aimed at
    "smooth-30": lambda V, F: noise.laplacian_smooth(V, F, 30),
    "simplify-30%": lambda V, F: connectivity.simplify(V, F, 0.3),
    "crop-30%": lambda V, F: connectivity.crop(V, F, 0.3, seed=1),
}


def extract(Va, Fa, marked, key=KEY, verify=True):
    """Register + extract through the same function the pipeline stage uses."""
    from meshmark.plugins.watermark.extract import extract_marks

    ref = marked.record.reference
    al = align(Va, Fa, ref.V, ref.F)
    reg = {"kind": al.kind, "residual_rel": al.residual_rel, "converged": al.converged}
    return extract_marks(apply_transform(Va, al.matrix), Fa, marked.record, key, registration=reg,
                         bits_in=marked.payload.bits, verify_key=verify)


def embed_layered(V, F, bits: str, layer_bits: int):
    """The embed pipeline's spherical path (CMCF map, Butterfly lifting wavelets, spread) with a short
    layer of ``layer_bits`` (the watermark.embed param ``layer_bits``, not yet a param of embed.yaml)."""
    from meshmark.flow import StageContext
    from meshmark.plugins.mesh import Mesh
    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.watermark.stages import PayloadSpec, embed_spread
    from meshmark.plugins.wavelet.stages import analyze_butterfly_lifting

    ctx = StageContext(node="bench-watermark")
    prepared = prepare(Mesh(V, F), context=ctx)
    coefficients = analyze_butterfly_lifting(sample(sphere_cmcf(prepared.mesh, context=ctx)), levels=3)
    return embed_spread(coefficients, prepared, PayloadSpec("bits", bits=bits), key=KEY, layer_bits=layer_bits,
                        context=ctx)


def robustness(V, F, nbits=256, ecc="auto", attacks=ATTACKS, layer_bits=0):
    bits = "".join(map(str, np.random.default_rng(nbits).integers(0, 2, nbits)))
    if layer_bits:
        marked = embed_layered(V, F, bits, layer_bits)
    else:
        marked = api.embed((V, F), key=KEY, bits=bits, ecc=ecc)
    out = {"payload_bits": nbits, "code": marked.report["code"], "capacity_bits": marked.report["capacity_bits"],
           "rms_rel": marked.report["rms_rel"], "hausdorff_rel": marked.report["hausdorff_rel"], "attacks": {},
           "layer_bits": layer_bits}
    for name, fn in {"none": lambda V, F: (V, F), **attacks}.items():
        Va, Fa = fn(marked.mesh.V, marked.mesh.F)
        e = extract(Va, Fa, marked)
        s = e.summary()
        out["attacks"][name] = {"bit_errors": s.get("bit_errors"), "channel_ber": s.get("channel_ber"),
                                "detected": s["detected"], "log10_p": round(s["log10_p"], 1),
                                "decoded": s["decoded"], "registration": s["registration"].get("kind"),
                                "layers": [x["decoded"] for x in s["layers"]]}
        print(f"    {name:18s} errors={s.get('bit_errors')}/{nbits} channel_ber={s.get('channel_ber', float('nan')):.4f} "
              f"log10p={s['log10_p']:.1f} reg={s['registration'].get('kind')} "
              f"layers decoded={[int(x['decoded']) for x in s['layers']]}", flush=True)
    return marked, out


def false_alarms(V, F, marked, other, n_keys=500):
    """Wrong keys on the marked mesh and on the unmarked mesh; another model's record
    (benchmarks/bench_null.py has the fuller null trials, for both embedders)."""
    rng = np.random.default_rng(5)
    p = []
    for suspect in ((marked.mesh.V, marked.mesh.F), (V, F)):
        ref = marked.record.reference
        al = align(suspect[0], suspect[1], ref.V, ref.F)
        reading = read_suspect(apply_transform(suspect[0], al.matrix), suspect[1], marked.record)
        # stand-ins for wrong keys, distributed as their scrypt stretch (no scrypt per trial)
        keys = [null_trial_key(marked.record, str(rng.integers(1 << 62))) for _ in range(n_keys)]
        if suspect[0] is V:
            keys[0] = KEY  # the right key on the unmarked mesh
        for k in keys:
            det = decode_reading(reading, marked.record, k)[0]
            p.append(det.p_value)
    cross = []
    if other is not None:
        for mesh in other:
            e = extract(mesh[0], mesh[1], marked)
            cross.append(e.p_value)
            p.append(e.p_value)
    p = np.array(p)
    return {"trials": int(p.size), "detections_at_1e-6": int((p < 1e-6).sum()),
            "fraction_below_0.01": float((p < 0.01).mean()), "fraction_below_0.05": float((p < 0.05).mean()),
            "min_p": float(p.min()), "cross_model_p": cross}


def command_times(path: Path, repeats=3):
    exe = str(ROOT / ".venv" / "bin" / "meshmark")
    emb, ext = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            out = Path(tmp) / f"m{i}.ply"
            t = time.perf_counter()
            subprocess.run([exe, "embed", str(path), "-o", str(out), "--key", KEY, "--message", "(c) meshmark"],
                           check=True, capture_output=True)
            emb.append(time.perf_counter() - t)
            sus = Path(tmp) / f"s{i}.ply"
            from meshmark.plugins.io import write_mesh

            Vm, Fm, _ = read_mesh(out)
            Va, Fa = geometric.scale(Vm, Fm, (0.6, 2.0, 3.0))  # an affine case
            write_mesh(sus, Va, Fa)
            t = time.perf_counter()
            subprocess.run([exe, "extract", str(sus), "--record", str(out.with_suffix(".mmrec")), "--key", KEY],
                           check=True, capture_output=True)
            ext.append(time.perf_counter() - t)
    return {"embed_s": statistics.median(emb), "extract_affine_s": statistics.median(ext)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", nargs="*", default=["stanford-bunny", "horse"])
    ap.add_argument("--quick", action="store_true", help="skip the logo and false-alarm parts")
    ap.add_argument("--layer-bits", type=int, default=0,
                    help="add a short layer of this many bits to the 256-bit payload (skips the raw-bits part)")
    args = ap.parse_args()
    if not MODELS.is_dir():
        sys.exit(f"needs {MODELS}")
    results = {}
    meshes = {m: read_mesh(MODELS / f"{m}.obj")[:2] for m in args.models}
    for name, (V, F) in meshes.items():
        print(f"== {name}: {V.shape[0]} vertices", flush=True)
        r = {}
        print("  256-bit payload, error correction:")
        marked, r["payload_256"] = robustness(V, F, layer_bits=args.layer_bits)
        if not args.layer_bits:
            print("  1024 raw bits (--ecc none), the paper's eight attacks:")
            _, r["raw_1024"] = robustness(V, F, nbits=1024, ecc="none",
                                          attacks={k: ATTACKS[k] for k in PAPER_ATTACKS})
        if not args.quick:
            others = [meshes[o] for o in meshes if o != name]
            r["false_alarms"] = fa = false_alarms(V, F, marked, others)
            print(f"  false alarms: {fa}")
            r["commands"] = ct = command_times(MODELS / f"{name}.obj")
            print(f"  whole commands: {ct}")
        results[name] = r
    if not args.quick and "horse" in meshes:
        V, F = connectivity.subdivide(*meshes["horse"], "loop")
        print(f"== horse after Loop: {V.shape[0]} vertices, 16,384-bit logo (raw bits)")
        logo = (np.random.default_rng(3).random(16384) < 0.5).astype(int)
        bits = "".join(map(str, logo))
        marked = api.embed((V, F), key=KEY, bits=bits, ecc="none", force=True)
        res = {}
        for att, fn in {"none": lambda V, F: (V, F),
                        "rotate-x30-z60": lambda V, F: geometric.rotate(V, F, (30, 0, 60)),
                        "similarity": lambda V, F: geometric.random_similarity(V, F, seed=2)}.items():
            Va, Fa = fn(marked.mesh.V, marked.mesh.F)
            e = extract(Va, Fa, marked)
            ber = e.summary().get("ber")
            res[att] = ber
            print(f"    {att:18s} BER={ber:.5f}")
        results["horse-loop-logo"] = {"vertices": int(V.shape[0]), "capacity_bits": marked.report["capacity_bits"],
                                      "ber": res}
    Path(ROOT / "runs").mkdir(exist_ok=True)
    name = f"bench-watermark-layers-{args.layer_bits}.json" if args.layer_bits else "bench-watermark.json"
    (ROOT / "runs" / name).write_text(json.dumps(results, indent=2, default=str))
    print(f"written runs/{name}")


if __name__ == "__main__":
    main()
