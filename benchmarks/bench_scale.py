"""Per-stage time and peak memory of embed and extract from 2.5k to ~1M vertices (issue 7).

    .venv/bin/python benchmarks/bench_scale.py [--repeats 3] [--max-level 8] [--no-models] [--big]

Each case runs in its own process (so peak memory is that case's): the shipped `embed` pipeline
on the mesh, then `extract` on the marked mesh rotated and non-uniformly scaled (the affine
case). Prints a table of per-stage medians, whole-run medians and peak RSS, the fitted log-log
slope of time against vertex count, and the paper's Table 4.1 times beside ours; writes
runs/bench-scale.json and runs/bench-scale.png.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
PAPER_TABLE_4_1 = {"horse": 370.83, "cow": 94.59, "bunny": 532.92}  # seconds, the paper's watermarking time

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
from pathlib import Path
from meshmark.flow.execute import run_pipeline
from meshmark.plugins.io import read_mesh, write_mesh
from meshmark.plugins.attack import geometric
src, tmp = Path({src!r}), Path({tmp!r})
t0 = time.perf_counter()
res, run = run_pipeline("embed", overrides={{"input": str(src), "key": "bench-scale-key", "message": "(c) bench",
                        "output": str(tmp / "marked.ply"), "record": str(tmp / "marked.mmrec")}},
                        out=tmp / "e", allowed_outputs=(tmp / "marked.ply", tmp / "marked.mmrec"), force=True)
t_embed = time.perf_counter() - t0
assert res.ok, [f.error for f in res.failures]
V, F, _ = read_mesh(tmp / "marked.ply")
Va, Fa = geometric.scale(*geometric.rotate(V, F, (30, 0, 60)), (0.6, 2.0, 3.0))
write_mesh(tmp / "suspect.ply", Va, Fa, force=True)
t0 = time.perf_counter()
res2, _ = run_pipeline("extract", overrides={{"suspect": str(tmp / "suspect.ply"), "record": str(tmp / "marked.mmrec"),
                       "key": "bench-scale-key"}}, out=tmp / "x", collect=("extract",))
t_extract = time.perf_counter() - t0
found = next(iter(res2.outputs["extract"].values()))
print(json.dumps({{
    "vertices": int(V.shape[0]), "embed_s": t_embed, "extract_s": t_extract,
    "embed_stages": {{n: s.seconds for n, s in res.stats.items()}},
    "extract_stages": {{n: s.seconds for n, s in res2.stats.items()}},
    "detected": found.detected, "message": found.message,
    "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
}}))
"""


def run_case(src: Path) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        code = CHILD.format(root=str(ROOT), src=str(src), tmp=tmp)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1800)
        if out.returncode != 0:
            raise RuntimeError(out.stderr[-3000:])
        return json.loads(out.stdout.strip().splitlines()[-1])


def make_inputs(args, folder: Path) -> list[tuple[str, Path]]:
    sys.path.insert(0, str(ROOT))
    from meshmark.plugins.attack.connectivity import subdivide
    from meshmark.plugins.io import read_mesh, write_mesh
    from meshmark.plugins.io.synthetic import synthetic_shape

    cases = []
    for level in range(4, args.max_level + 1):
        p = folder / f"synthetic-{level}.ply"
        write_mesh(p, *synthetic_shape(level=level))
        cases.append((f"synthetic level {level}", p))
    if MODELS.is_dir() and not args.no_models:
        for name in ("spot", "bunny-libigl", "armadillo-odedstein", "stanford-bunny", "horse"):
            cases.append((name, MODELS / f"{name}.obj"))
        if args.big:
            V, F, _ = read_mesh(MODELS / "armadillo-odedstein.obj")
            V, F = subdivide(V, F, "loop", iterations=3)
            p = folder / "armadillo-loop3.ply"
            write_mesh(p, V, F)
            cases.append(("armadillo after 3 Loop steps", p))
    return cases


def fit_slope(xs, ys) -> float:
    lx = [math.log(x) for x in xs]
    ly = [math.log(y) for y in ys]
    mx, my = statistics.fmean(lx), statistics.fmean(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-level", type=int, default=8)
    ap.add_argument("--no-models", action="store_true")
    ap.add_argument("--big", action="store_true", help="add the ~930k-vertex Loop-subdivided armadillo")
    args = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as folder:
        for label, src in make_inputs(args, Path(folder)):
            runs = [run_case(src) for _ in range(args.repeats)]
            r = {"case": label, "vertices": runs[0]["vertices"],
                 "embed_s": statistics.median(x["embed_s"] for x in runs),
                 "extract_s": statistics.median(x["extract_s"] for x in runs),
                 "peak_rss_mib": max(x["peak_rss_mib"] for x in runs),
                 "detected": all(x["detected"] for x in runs),
                 "embed_stages": {k: statistics.median(x["embed_stages"][k] for x in runs) for k in runs[0]["embed_stages"]},
                 "extract_stages": {k: statistics.median(x["extract_stages"][k] for x in runs)
                                    for k in runs[0]["extract_stages"]}}
            results.append(r)
            stages = ", ".join(f"{k} {v:.2f}" for k, v in r["embed_stages"].items() if v >= 0.01)
            print(f"{label:32s} n={r['vertices']:>8d}  embed {r['embed_s']:6.2f} s  extract {r['extract_s']:6.2f} s  "
                  f"peak {r['peak_rss_mib']:7.0f} MiB  detected={r['detected']}\n    embed stages: {stages}", flush=True)
    synth = [r for r in results if r["case"].startswith("synthetic")]
    slopes = {}
    if len(synth) >= 3:
        for what in ("embed_s", "extract_s"):
            slopes[what] = fit_slope([r["vertices"] for r in synth], [r[what] for r in synth])
        print(f"log-log slope of time against vertices (synthetic): embed {slopes['embed_s']:.3f}, "
              f"extract {slopes['extract_s']:.3f}")
    print("\nthe paper's Table 4.1 (watermarking time, s) beside ours (embed + extract, s):")
    for r in results:
        for name, t in PAPER_TABLE_4_1.items():
            if r["case"] == name or (name == "bunny" and r["case"] == "stanford-bunny"):
                ours = r["embed_s"] + r["extract_s"]
                print(f"  {name:8s} paper {t:8.2f}   ours {ours:6.2f}   ({t / ours:.0f}x)")
    (ROOT / "runs").mkdir(exist_ok=True)
    (ROOT / "runs" / "bench-scale.json").write_text(json.dumps({"results": results, "slopes": slopes}, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for what in ("embed_s", "extract_s"):
            ax.loglog([r["vertices"] for r in results], [r[what] for r in results], "o", label=what.replace("_s", ""))
            if synth:
                ax.loglog([r["vertices"] for r in synth], [r[what] for r in synth], "-", alpha=0.5)
        ax.set_xlabel("vertices")
        ax.set_ylabel("seconds (median)")
        ax.set_title("meshmark embed / extract time; slopes " + ", ".join(f"{k[:-2]} {v:.2f}" for k, v in slopes.items()))
        ax.legend()
        fig.tight_layout()
        fig.savefig(ROOT / "runs" / "bench-scale.png", dpi=120)
    except Exception as exc:  # noqa: BLE001 - the figure is optional
        print(f"(no figure: {exc})")
    print("written runs/bench-scale.json, runs/bench-scale.png")


if __name__ == "__main__":
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    main()
