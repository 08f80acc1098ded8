"""Registration benchmark: median time and residual of ``meshmark.plugins.register.align`` for each paper attack
and re-meshing case, on stanford-bunny and horse (when ../shared/models is present).

Usage: ``.venv/bin/python benchmarks/bench_register.py [--repeats 3] [--models stanford-bunny horse]``

Prints one row per (model, case): median wall and CPU seconds, kind, residual_rel, converged, decodable
(some pose explains the suspect: the extractor decodes), overlap, candidate poses, and the
recovery error (max distance of aligned vertices to their originals,
relative to the bounding-box diagonal) of the ground-truth motion: the original vertices moved by the
attack's rigid/affine part and mapped back by the recovered matrix.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.plugins.attack import (  # noqa: E402
    PAPER_ATTACK_VARIANTS,
    PAPER_ATTACKS,
    apply_preset,
    crop,
    draco,
    laplacian_smooth,
    quantize,
    random_similarity,
    reorder,
    rotate,
    simplify,
    subdivide,
    uniform_noise,
)
from meshmark.plugins.mesh import bounding_box_diagonal  # noqa: E402
from meshmark.plugins.register import align, apply_transform  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"


def read_obj(path):
    V, F = [], []
    for line in open(path):
        parts = line.split()
        if parts and parts[0] == "v":
            V.append([float(x) for x in parts[1:4]])
        elif parts and parts[0] == "f":
            idx = [int(p.split("/")[0]) - 1 for p in parts[1:]]
            F.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.array(V, dtype=float), np.array(F, dtype=np.int64)


def moved(V, F):
    """A rigid motion plus uniform scale, applied before each re-meshing case."""
    V2, F2 = rotate(V, F, (35, -20, 140))
    return V2 * 2.5 + [5, -7, 3], F2


def cases():
    """name -> (attack(V, F) -> (V', F'), truth(V) -> where the attack's motion sends the original vertices).

    ``truth`` is the ground-truth motion without the re-meshing, so the recovery error measures the
    recovered transform itself (identity for attacks that do not move the mesh)."""
    out = {}
    for name in list(PAPER_ATTACKS) + list(PAPER_ATTACK_VARIANTS):
        fn, kw = {**PAPER_ATTACKS, **PAPER_ATTACK_VARIANTS}[name]
        moves = fn.__name__ in ("translate", "rotate", "scale")
        truth = (
            (lambda V, fn=fn, kw=kw: fn(V, np.zeros((0, 3), np.int64), **kw)[0]) if moves else (lambda V: V)
        )
        out[name] = (lambda V, F, name=name: apply_preset(V, F, name), truth)
    out["similarity-seed0"] = (
        lambda V, F: random_similarity(V, F, 0),
        lambda V: random_similarity(V, np.zeros((0, 3), np.int64), 0)[0],
    )
    truth_moved = lambda V: moved(V, np.zeros((0, 3), np.int64))[0]  # noqa: E731
    out["moved+reorder"] = (lambda V, F: reorder(*moved(V, F), seed=1), truth_moved)
    out["moved+simplify-30%"] = (lambda V, F: simplify(*moved(V, F), 0.3), truth_moved)
    out["moved+crop-10%"] = (lambda V, F: crop(*moved(V, F), 0.1, seed=2), truth_moved)
    out["moved+noise-0.003"] = (lambda V, F: uniform_noise(*moved(V, F), 0.003, seed=2), truth_moved)
    out["moved+sqrt3"] = (lambda V, F: subdivide(*moved(V, F), "sqrt3"), truth_moved)
    out["moved+loop"] = (lambda V, F: subdivide(*moved(V, F), "loop"), truth_moved)
    out["moved+draco-11"] = (lambda V, F: draco(*moved(V, F), 11), truth_moved)
    # past the 2010 strengths (issue 14): partial, heavily smoothed, coarsely quantized suspects
    out["moved+crop-70%"] = (lambda V, F: crop(*moved(V, F), 0.7, seed=2), truth_moved)
    out["moved+smooth-100"] = (lambda V, F: laplacian_smooth(*moved(V, F), 100, 0.1), truth_moved)
    out["moved+quantize-6"] = (lambda V, F: quantize(*moved(V, F), 6), truth_moved)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--models", nargs="+", default=["stanford-bunny", "horse"])
    args = parser.parse_args(argv)
    print(
        f"{'model':15s} {'case':20s} {'wall_s':>7s} {'cpu_s':>7s} {'kind':10s} {'residual':>9s} "
        f"{'conv':5s} {'dec':5s} {'overlap':>7s} {'poses':>5s} {'recovery':>9s} start"
    )
    for model in args.models:
        path = MODELS / f"{model}.obj"
        if not path.exists():
            print(f"{model}: not found at {path}, skipped")
            continue
        V, F = read_obj(path)
        used = np.unique(F)
        diag = bounding_box_diagonal(V[used])
        walls_all = []
        for case, (attack, truth) in cases().items():
            V2, F2 = attack(V, F)
            walls, cpus = [], []
            for _ in range(args.repeats):
                c0 = time.process_time()
                result = align(V2, F2, V, F)
                cpus.append(time.process_time() - c0)
                walls.append(result.seconds)
            walls_all.append(np.median(walls))
            moved_back = apply_transform(truth(V[used]), result.matrix)
            recovery = f"{np.abs(moved_back - V[used]).max() / diag:9.1e}"
            print(
                f"{model:15s} {case:20s} {np.median(walls):7.3f} {np.median(cpus):7.3f} {result.kind:10s} "
                f"{result.residual_rel:9.1e} {str(result.converged):5s} {str(result.decodable):5s} {result.overlap:7.2f} "
                f"{len(result.candidates):5d} {recovery:>9s} {result.start}",
                flush=True,
            )
        print(
            f"{model:15s} {'MEDIAN over cases':20s} {np.median(walls_all):7.3f}   max {np.max(walls_all):.3f}"
        )


if __name__ == "__main__":
    main()
