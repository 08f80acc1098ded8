"""Real assets, default settings: which meshes are marked, read back exactly, and after an attack.

For every mesh of ``../shared/models/real/``, ``../shared/models/`` and its ``bad/``: embed an
8-character text ID (64 bits) with default settings, extract it from the marked *file*, and, for
meshes of at least 2,000 vertices, from a copy moved by a random similarity transform (rotation,
translation, scale 0.5..2) plus uniform noise of 0.1 % of the bounding-box diagonal per coordinate.
Prints one row per mesh and the totals against issue 13's goals (95 % / 90 %, 0 crashes, 0 wrong
messages). A *crash* is any exception other than a ``ValueError``/``OSError`` (a refusal); a *wrong
message* is a text shown as found (detected) that is not the one embedded.

With ``--seeds K`` the attack is repeated with K noise seeds per mesh (``seed + i + 1000 t``);
the attack column then shows the trials read back, and the totals the share of all trials (the
failures near the noise floor depend on the seed: one seed is a noisy measure).

Run: ``.venv/bin/python benchmarks/bench_real_assets.py [--only NAME ...] [--no-attack] [--seeds K]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"
MESSAGE = "ACME-042"
KEY = "bench-real-assets"
ATTACK_MIN_VERTICES = 2000
GOAL_MIN_VERTICES = 500


def model_files() -> list[Path]:
    out = []
    for folder in (MODELS / "real", MODELS, MODELS / "bad"):
        if folder.is_dir():
            out += sorted(p for p in folder.iterdir() if p.suffix.lower() in (".obj", ".ply", ".off", ".stl")
                          and not p.stem.endswith("-marked"))  # outputs someone left there
    return out


def random_similarity(V: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    scale = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    return scale * V @ Q.T + rng.uniform(-diag, diag, size=3)


def attacked(V: np.ndarray, rng: np.random.Generator, noise_rel: float = 1e-3) -> np.ndarray:
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    return random_similarity(V + rng.uniform(-noise_rel * diag, noise_rel * diag, size=V.shape), rng)


def _extract(api, suspect, record: Path):
    found = api.extract(suspect, record, key=KEY)
    shown = found.message if found.detected and found.crc_ok is not False else None
    return found, shown


def run_one(path: Path, tmp: Path, attack: bool, seed: int, trials: int = 1) -> dict:
    from meshmark.plugins import api
    from meshmark.plugins.io import read_mesh
    from meshmark.plugins.prepare.topology import topology_report

    V, F, _ = read_mesh(path)
    topo = topology_report(V, F)
    row = {"mesh": path.name, "vertices": len(V), "parts": topo["components"], "genus": topo["genus"],
           "domain": "-", "accepted": False, "exact": False, "attack": None, "crash": "", "wrong": 0, "refusal": ""}
    t0 = time.perf_counter()
    out = tmp / f"{path.stem}-marked{path.suffix}"
    try:
        marked = api.embed(path, key=KEY, message=MESSAGE, output=out, record=out.with_suffix(".mmrec"), force=True)
    except (ValueError, OSError) as exc:
        row.update(refusal=str(exc).splitlines()[0][:110], seconds=time.perf_counter() - t0)
        return row
    except Exception as exc:  # noqa: BLE001 - what the benchmark counts
        row.update(crash=f"{type(exc).__name__}: {exc}"[:110], seconds=time.perf_counter() - t0)
        traceback.print_exc()
        return row
    row.update(accepted=True, domain=marked.report.get("domain", "sphere"))
    try:
        found, shown = _extract(api, out, out.with_suffix(".mmrec"))
        row["exact"] = shown == MESSAGE
        row["wrong"] += int(shown is not None and shown != MESSAGE)
        if attack and len(V) >= ATTACK_MIN_VERTICES:
            Vm, Fm, _ = read_mesh(out)
            row["attack_trials"] = []
            for t in range(trials):
                rng = np.random.default_rng(seed + 1000 * t)
                found, shown = _extract(api, (attacked(Vm, rng), Fm), out.with_suffix(".mmrec"))
                row["attack_trials"].append(shown == MESSAGE)
                row["wrong"] += int(shown is not None and shown != MESSAGE)
            row["attack"] = all(row["attack_trials"])
    except Exception as exc:  # noqa: BLE001
        row["crash"] = f"extract {type(exc).__name__}: {exc}"[:110]
        traceback.print_exc()
    row["seconds"] = time.perf_counter() - t0
    return row


def _ratio(rows, select, ok) -> str:
    chosen = [r for r in rows if select(r)]
    n = sum(1 for r in chosen if ok(r))
    return f"{n} of {len(chosen)} ({100.0 * n / max(len(chosen), 1):.0f} %)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="file names to run (default: all)")
    ap.add_argument("--no-attack", action="store_true")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--seeds", type=int, default=1, help="noise seeds per attacked mesh (default 1)")
    args = ap.parse_args(argv)
    files = [p for p in model_files() if not args.only or p.name in args.only or p.stem in args.only]
    rows = []
    print(f"{'mesh':28s} {'verts':>7s} {'parts':>5s} {'genus':>5s} {'domain':>8s} {'acc':>4s} {'exact':>5s} "
          f"{'attack':>6s} {'sec':>6s}")
    with tempfile.TemporaryDirectory(prefix="bench-real-") as tmp:
        for i, p in enumerate(files):
            r = run_one(p, Path(tmp), not args.no_attack, args.seed + i, args.seeds)
            rows.append(r)
            att = "-" if r["attack"] is None else ("yes" if r["attack"] else "NO")
            if r["attack"] is not None and args.seeds > 1:
                att = f"{sum(r['attack_trials'])}/{args.seeds}"
            print(f"{r['mesh']:28s} {r['vertices']:7d} {r['parts']:5d} {str(r['genus']):>5s} {r['domain']:>8s} "
                  f"{'yes' if r['accepted'] else 'no':>4s} {'yes' if r['exact'] else 'no':>5s} {att:>6s} "
                  f"{r['seconds']:6.1f}  {r['crash'] or r['refusal']}", flush=True)
    big = GOAL_MIN_VERTICES
    print(f"accepted, >= {big} vertices: {_ratio(rows, lambda r: r['vertices'] >= big, lambda r: r['accepted'])}")
    print(f"marked and read back exactly, >= {big} vertices (goal 95 %): "
          f"{_ratio(rows, lambda r: r['vertices'] >= big, lambda r: r['exact'])}")
    if not args.no_attack:
        print(f"read back after similarity + 0.1 % noise, >= {ATTACK_MIN_VERTICES} vertices (goal 90 %): "
              f"{_ratio(rows, lambda r: r['vertices'] >= ATTACK_MIN_VERTICES, lambda r: bool(r['attack']))}")
        if args.seeds > 1:
            trials = [t for r in rows if r["vertices"] >= ATTACK_MIN_VERTICES for t in r.get("attack_trials", [False] * args.seeds)]
            print(f"attack trials read back ({args.seeds} seeds per mesh): {sum(trials)} of {len(trials)} "
                  f"({100.0 * sum(trials) / max(len(trials), 1):.0f} %)")
    print(f"crashes: {sum(1 for r in rows if r['crash'])} (goal 0); wrong messages shown: "
          f"{sum(r['wrong'] for r in rows)} (goal 0)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
