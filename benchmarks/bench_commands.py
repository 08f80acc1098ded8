"""Whole `meshmark embed` / `meshmark extract` commands, as a user runs them (issue 7).

    .venv/bin/python benchmarks/bench_commands.py [--repeats 9] [--models stanford-bunny horse]
        [--format ply]

Each repeat is a fresh process: `meshmark embed MODEL -o marked.FORMAT --key K --message M`, then
`meshmark extract` on the marked mesh rotated, translated and non-uniformly scaled (the affine
case, so registration is included). Prints, per model and command, the median and the minimum
wall time over the repeats and how much of it is the pipeline itself (the `--json` "seconds")
versus interpreter start-up and imports; then the paper's Table 4.1 time and the ratio.

Bytecode of the project is compiled first (`compileall`): an environment with
PYTHONDONTWRITEBYTECODE set would otherwise recompile every module on every start, which a
normal installation does not do. The machine may be shared: medians are the figures to quote.
"""

from __future__ import annotations

import argparse
import compileall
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
MODELS = ROOT.parent / "shared" / "models"
PAPER_TABLE_4_1 = {"stanford-bunny": 532.92, "horse": 370.83, "cow-libigl": 94.59}  # seconds
KEY = "bench-commands-key"


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds of one command and the pipeline seconds it reports with --json."""
    t = time.perf_counter()
    proc = subprocess.run(cmd + ["--json"], capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stderr[-2000:]}")
    return wall, float(json.loads(proc.stdout.strip().splitlines()[-1]).get("seconds", float("nan")))


def affine_copy(src: Path, dst: Path) -> None:
    from meshmark.plugins.io import read_mesh, write_mesh

    V, F, _ = read_mesh(src)
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    write_mesh(dst, (V * [0.6, 2.0, 3.0]) @ R.T + [0.3, -1.0, 2.0], F)


def row(name: str, runs: list[tuple[float, float]], paper: float | None) -> str:
    wall = [w for w, _ in runs]
    pipe = [p for _, p in runs]
    med = statistics.median(wall)
    text = (f"{name:28s} median {med:6.2f} s   min {min(wall):6.2f} s   pipeline {statistics.median(pipe):5.2f} s"
            f"   start-up {med - statistics.median(pipe):4.2f} s")
    if paper:
        text += f"   paper {paper:7.1f} s ({paper / med:5.0f}x)"
    return text


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--models", nargs="*", default=["stanford-bunny"])
    ap.add_argument("--format", default="ply", choices=["ply", "obj", "off", "stl"])
    args = ap.parse_args(argv)
    if not MODELS.is_dir():
        sys.exit(f"needs {MODELS}")
    compileall.compile_dir(ROOT / "flow", quiet=1)
    compileall.compile_dir(ROOT / "plugins", quiet=1)
    exe = str(ROOT / ".venv" / "bin" / "meshmark")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for model in args.models:
            src = MODELS / f"{model}.obj"
            emb, ext = [], []
            for i in range(args.repeats):
                out = tmp / f"{model}-{i}.{args.format}"
                emb.append(timed([exe, "embed", str(src), "-o", str(out), "--key", KEY,
                                  "--message", "(c) meshmark", "--force"]))
                sus = tmp / f"{model}-{i}-affine.ply"
                affine_copy(out, sus)
                ext.append(timed([exe, "extract", str(sus), "--record", str(out.with_suffix(".mmrec")),
                                  "--key", KEY]))
            paper = PAPER_TABLE_4_1.get(model)
            print(row(f"{model} embed ({args.format})", emb, paper))
            print(row(f"{model} extract (affine)", ext, None), flush=True)
            results[model] = {"embed_s": [w for w, _ in emb], "extract_s": [w for w, _ in ext]}
    out = ROOT / "runs" / "bench-commands.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
