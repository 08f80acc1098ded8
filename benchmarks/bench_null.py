"""False alarms: null trials of the detector, per embedder (spread, paper) and model.

    .venv/bin/python benchmarks/bench_null.py [--models bunny-libigl armadillo-odedstein] [--trials 1000] [--embedders spread paper]

For each embedder and model: mark the model, then run null trials, none of which carries the
mark of the key tried:

* wrong keys on the marked mesh (registered as a suspect would be),
* wrong keys on the unmarked mesh,
* the right key on the unmarked mesh plus 0.05 % uniform noise (a fresh noise draw per trial),
* the right key on the unmarked mesh smoothed 10 to 60 Laplacian or Taubin steps (a fresh count per
  trial): the reading is then taken against the smoothed reference it matches, with the smoothing
  and pose fields regressed out (``plugins/watermark/hosts.py``),
* wrong keys on the marked mesh smoothed 50 Laplacian steps (the same host-matched reading),
* the right key and wrong keys on another model registered to this model's record.

The spread embedder carries the text "ACME-0001" (CRC-16 and convolutional code), the paper
embedder 64 raw bits.

A suspect is registered and read once (the reading is key-independent: ``read_suspect``) and only
the key varies (``decode_reading``); wrong keys are ``null_trial_key`` stand-ins, distributed as the
scrypt stretch of unknown keys without one scrypt each. Printed per case: detections at p < 1e-6,
the fractions of p below 0.01 and 0.05 (calibrated: 0.01 and 0.05), the smallest p, and the
Kolmogorov-Smirnov distance of the p-values from uniform with its p-value. Writes the same as
JSON to runs/bench-null.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import kstest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.flow import StageContext  # noqa: E402
from meshmark.plugins.attack import noise, resurface  # noqa: E402
from meshmark.plugins.io import read_mesh  # noqa: E402
from meshmark.plugins.mesh import Mesh  # noqa: E402
from meshmark.plugins.register.icp import align, apply_transform  # noqa: E402
from meshmark.plugins.watermark.embed import transform_for_record  # noqa: E402
from meshmark.plugins.watermark.extract import (  # noqa: E402
    combined_p_value,
    decode_reading,
    null_trial_key,
    read_suspect,
)

MODELS = ROOT.parent / "shared" / "models"
KEY = "null-trial benchmark key: correct horse battery staple"
MESSAGE = "ACME-0001"


def embed(V, F, embedder: str):
    """Mark (V, F) with the default pipeline's stages (CMCF map, Butterfly lifting wavelets)."""
    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.watermark import stages as W
    from meshmark.plugins.wavelet.stages import analyze_butterfly_lifting

    ctx = StageContext(node="bench-null")
    prepared = prepare(Mesh(V, F), context=ctx)
    coefficients = analyze_butterfly_lifting(sample(sphere_cmcf(prepared.mesh, context=ctx)), levels=3)
    if embedder == "paper":  # the paper's rule has no error correction: 64 raw bits, as its logo experiment
        bits = "".join(map(str, np.random.default_rng(64).integers(0, 2, 64)))
        return W.embed_paper(coefficients, prepared, W.PayloadSpec("bits", bits=bits), key=KEY)
    return W.embed_spread(coefficients, prepared, W.PayloadSpec("text", text=MESSAGE), key=KEY, context=ctx)


def registered_reading(V, F, record, **kw):
    ref = record.reference
    al = align(V, F, ref.V, ref.F)
    return read_suspect(apply_transform(V, al.matrix), F, record, **kw)


def p_value(reading, record, key, transform) -> float:
    det, _, crc_ok, _, code = decode_reading(reading, record, key, transform=transform)
    return combined_p_value(det, crc_ok, int(code.crc_width))[0]


def null_trials(marked, V, F, other, n_trials: int, rng) -> dict:
    """p-values of *n_trials* null trials against *marked*'s record, by kind."""
    record = marked.record
    transform = transform_for_record(record)
    n_noise = max(10, n_trials // 50)
    n_other = max(10, n_trials // 10) if other is not None else 0
    n_smoothed = max(10, n_trials // 10)
    n_wrong = (n_trials - 2 * n_noise - n_other - n_smoothed) // 2
    wrong = iter(range(10**9))
    cases = {}
    for name, (Vs, Fs) in (("wrong key, marked", (marked.mesh.V, marked.mesh.F)), ("wrong key, unmarked", (V, F))):
        reading = registered_reading(Vs, Fs, record)
        cases[name] = [p_value(reading, record, null_trial_key(record, str(next(wrong))), transform)
                       for _ in range(n_wrong)]
    cases["right key, unmarked + 0.05 % noise"] = [
        p_value(registered_reading(*noise.uniform_noise(V, F, 5e-4, seed=int(rng.integers(1 << 31))), record),
                record, KEY, transform) for _ in range(n_noise)]
    smooth = (noise.laplacian_smooth, resurface.taubin_smooth)
    cases["right key, unmarked smoothed 10-60 steps"] = [
        p_value(registered_reading(*smooth[i % 2](V, F, int(rng.integers(10, 61))), record), record, KEY, transform)
        for i in range(n_noise)]
    reading = registered_reading(*noise.laplacian_smooth(marked.mesh.V, marked.mesh.F, 50), record)
    cases["wrong key, marked smoothed 50 steps"] = [
        p_value(reading, record, null_trial_key(record, str(next(wrong))), transform) for _ in range(n_smoothed)]
    if other is not None:
        reading = registered_reading(*other, record)
        cases["other model's mesh"] = [p_value(reading, record, KEY, transform)] + [
            p_value(reading, record, null_trial_key(record, str(next(wrong))), transform) for _ in range(n_other - 1)]
    rest = n_trials - sum(len(v) for v in cases.values())
    if rest > 0:
        reading = registered_reading(marked.mesh.V, marked.mesh.F, record)
        cases["wrong key, marked"] += [p_value(reading, record, null_trial_key(record, str(next(wrong))), transform)
                                       for _ in range(rest)]
    return cases


def summarize(p) -> dict:
    p = np.asarray(p, dtype=np.float64)
    ks = kstest(p, "uniform")
    return {"trials": int(p.size), "detections_at_1e-6": int(np.sum(p < 1e-6)),
            "fraction_below_0.01": float(np.mean(p < 0.01)), "fraction_below_0.05": float(np.mean(p < 0.05)),
            "min_p": float(p.min()), "ks_statistic": float(ks.statistic), "ks_p_value": float(ks.pvalue)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="*", default=["bunny-libigl", "armadillo-odedstein"])
    ap.add_argument("--embedders", nargs="*", default=["spread", "paper"], choices=["spread", "paper"])
    ap.add_argument("--trials", type=int, default=1000, help="null trials per embedder and model")
    args = ap.parse_args()
    if not MODELS.is_dir():
        sys.exit(f"needs {MODELS}")
    if len(args.models) < 2:
        sys.exit("give at least two models (the other model's mesh is one kind of null trial)")
    meshes = {m: read_mesh(MODELS / f"{m}.obj")[:2] for m in args.models}
    rng = np.random.default_rng(2026)
    results = {}
    for embedder in args.embedders:
        pooled = []
        for i, (name, (V, F)) in enumerate(meshes.items()):
            t0 = time.perf_counter()
            marked = embed(V, F, embedder)
            other = meshes[args.models[(i + 1) % len(args.models)]]
            cases = null_trials(marked, V, F, other, args.trials, rng)
            p = [x for v in cases.values() for x in v]
            pooled += p
            row = {"all": summarize(p), **{k: summarize(v) for k, v in cases.items()},
                   "seconds": time.perf_counter() - t0}
            results[f"{embedder}/{name}"] = row
            a = row["all"]
            print(f"{embedder:6s} {name:16s} trials={a['trials']} detections@1e-6={a['detections_at_1e-6']} "
                  f"p<0.01: {a['fraction_below_0.01']:.3f} p<0.05: {a['fraction_below_0.05']:.3f} "
                  f"min p={a['min_p']:.2g} KS D={a['ks_statistic']:.4f} (p={a['ks_p_value']:.2f}) "
                  f"{row['seconds']:.1f} s", flush=True)
            for k, v in cases.items():
                s = summarize(v)
                print(f"    {k:36s} n={s['trials']:4d} p<0.05: {s['fraction_below_0.05']:.3f} min p={s['min_p']:.2g}")
        results[f"{embedder}/all"] = a = summarize(pooled)
        print(f"{embedder:6s} {'all models':16s} trials={a['trials']} detections@1e-6={a['detections_at_1e-6']} "
              f"p<0.01: {a['fraction_below_0.01']:.3f} p<0.05: {a['fraction_below_0.05']:.3f} "
              f"KS D={a['ks_statistic']:.4f} (p={a['ks_p_value']:.2f})", flush=True)
    (ROOT / "runs").mkdir(exist_ok=True)
    (ROOT / "runs" / "bench-null.json").write_text(json.dumps(results, indent=2))
    print("written runs/bench-null.json")


if __name__ == "__main__":
    main()
