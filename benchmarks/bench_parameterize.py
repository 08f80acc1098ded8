"""Benchmark of the spherical parameterization: quality and time per shared model, and scaling.

Run:  .venv/bin/python benchmarks/bench_parameterize.py [--repeats 3] [--methods cmcf,progressive]
                                                         [--no-scaling] [--models spot,horse]
                                                         [--orders 3]

Prints one row per (model, method), each model as ``meshmark.plugins.prepare.prepare_mesh`` leaves it (what
the pipelines map): vertices, median seconds of ``repeats`` runs (the stage's own
work: topology check excluded), flipped triangles, low_density_area, area_distortion,
max_density_ratio; with ``--orders k`` also the worst flipped count and the range of
low_density_area over ``k`` seeded face permutations with random corner rotations of the same
surface (the hierarchy, hence the map, depends on the face order; the quality should not); then
time vs vertex count over 1:4-subdivided copies of spot (about 3k..190k vertices) with the log-log
slope. The machine may be shared: medians, not minima.

Measured (prepared meshes, cmcf, low_density_area before -> after the mean value repair and the
fine-level weights of progressive_sphere): spot 0.0000 -> 0.0000, cow 0.0138 -> 0.0041,
bunny 0.0002 -> 0.0000, armadillo 0.0062 -> 0.0003, Stanford bunny 0.0016 -> 0.0000,
horse 0.1055 -> 0.0001 (over face orders: 0.037-0.109 -> 0.0001-0.0002).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.plugins.parameterize import (  # noqa: E402
    conformal_sphere,
    density_statistics,
    parameterization_diagnostics,
    progressive_sphere,
    radial_sphere,
)

MODELS = ROOT.parent / "shared" / "models"
GOOD = ["spot.obj", "cow-libigl.obj", "bunny-libigl.obj", "armadillo-odedstein.obj", "stanford-bunny.obj",
        "horse.obj"]
METHODS = {"cmcf": conformal_sphere, "progressive": progressive_sphere, "radial": radial_sphere}


def read_mesh(path):
    from meshmark.plugins.io import read_mesh as read

    return read(path)[:2]


def filled(V, F):
    """The mesh as meshmark prepares it (unreferenced vertices dropped, holes filled)."""
    from meshmark.plugins.prepare import prepare_mesh

    p = prepare_mesh(V, F)
    return p.V, p.F

def reordered_faces(F, seed):
    """A seeded face permutation of ``F`` with a random rotation of each face's corners (same
    surface, same orientation)."""
    rng = np.random.default_rng(seed)
    G = np.asarray(F)[rng.permutation(len(F))]
    shift = rng.integers(0, 3, len(G))
    return np.ascontiguousarray(np.take_along_axis(G, (np.arange(3) + shift[:, None]) % 3, axis=1))


def timed(fn, V, F, repeats):
    times, S = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        S = fn(V, F)
        times.append(time.perf_counter() - t)
    return float(np.median(times)), S


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default="cmcf,progressive")
    ap.add_argument("--models", default=",".join(m[:-4] for m in GOOD))
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--orders", type=int, default=0, help="also map k other face orders per model")
    args = ap.parse_args(argv)
    methods = args.methods.split(",")
    print(f"{'model':24s} {'vertices':>8s} {'method':>12s} {'seconds':>8s} {'flipped':>7s} "
          f"{'low_dens':>8s} {'distort':>7s} {'max_ratio':>10s}")
    for name in args.models.split(","):
        path = MODELS / f"{name}.obj"
        if not path.exists():
            print(f"{name:24s} (missing)")
            continue
        V, F = filled(*read_mesh(path))  # what the pipelines map (the horse reoriented, holes filled)
        for method in methods:
            sec, S = timed(METHODS[method], V, F, args.repeats)
            d = parameterization_diagnostics(V, F, S)
            x = density_statistics(V, F, S)
            print(f"{name:24s} {len(V):8d} {method:>12s} {sec:8.2f} {d['flipped']:7d} "
                  f"{d['low_density_area']:8.4f} {d['area_distortion']:7.2f} {x['max_density_ratio']:10.3g}",
                  flush=True)
            if args.orders:
                lows, flips = [], []
                for seed in range(args.orders):
                    G = reordered_faces(F, seed)
                    e = parameterization_diagnostics(V, G, METHODS[method](V, G))
                    lows.append(e["low_density_area"])
                    flips.append(e["flipped"])
                print(f"{'':24s} {args.orders:5d} face orders: flipped <= {max(flips)}, "
                      f"low_density_area {min(lows):.4f} .. {max(lows):.4f}", flush=True)
    if args.no_scaling or not (MODELS / "spot.obj").exists():
        return
    import igl

    V, F = read_mesh(MODELS / "spot.obj")
    rng = np.random.default_rng(0)
    print("\nscaling (spot, 1:4 subdivided, tiny seeded jitter)")
    for method in methods:
        ns, ts = [], []
        Vk, Fk = V, F
        for level in range(4):
            if level:
                Vk, Fk = igl.upsample(Vk, Fk)
                Vk = Vk + rng.normal(scale=1e-4, size=Vk.shape)
            if len(Vk) < 5000 and level == 0:
                pass
            sec, S = timed(METHODS[method], Vk, np.asarray(Fk, np.int64), max(1, args.repeats if len(Vk) < 60000 else 1))
            d = parameterization_diagnostics(Vk, Fk, S)
            ns.append(len(Vk))
            ts.append(sec)
            print(f"  {method:>12s} n={len(Vk):7d} seconds={sec:6.2f} flipped={d['flipped']} "
                  f"low_density_area={d['low_density_area']:.3f}", flush=True)
        big = [i for i, n in enumerate(ns) if n >= 5000]
        slope = np.polyfit(np.log([ns[i] for i in big]), np.log([ts[i] for i in big]), 1)[0]
        print(f"  {method:>12s} log-log slope (n >= 5k): {slope:.2f}")


if __name__ == "__main__":
    main()
