"""A whole pipeline on the local and the Dask executor: wall time, ratio, identical results (issue 7).

    .venv/bin/python benchmarks/bench_pipelines.py [--pipeline paper-normal-domain] [--workers 2]
        [--models spot cow-libigl ...]

Runs `meshmark run PIPELINE` over the six good meshes of ../shared/models (default) once per
executor, prints both wall times and local/dask, and checks that the per-item result rows (BER,
detection, errors; timings left out) are identical.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
GOOD = ["spot", "cow-libigl", "bunny-libigl", "armadillo-odedstein", "stanford-bunny", "horse"]


def run(pipeline: str, models: list[Path], executor: str, workers: int, out: Path) -> float:
    cmd = [str(ROOT / ".venv" / "bin" / "meshmark"), "run", pipeline, "--set",
           "models=[" + ", ".join(str(m) for m in models) + "]", "--out", str(out), "-q", "--executor", executor]
    if executor == "dask":
        cmd += ["--workers", str(workers)]
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"{executor} run failed:\n{proc.stderr[-3000:]}")
    return seconds


def rows(out: Path) -> list[dict]:
    path = next(out.rglob("results.jsonl"))
    keep = ("key", "ber", "bit_errors", "detected", "decoded", "crc_ok", "p_value")
    return sorted(({k: r[k] for k in keep if k in r} for r in map(json.loads, path.read_text().splitlines())),
                  key=lambda r: r.get("key", ""))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pipeline", default="paper-normal-domain")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--models", nargs="*", default=GOOD)
    args = ap.parse_args()
    models = [MODELS / f"{m}.obj" for m in args.models]
    with tempfile.TemporaryDirectory() as tmp:
        t_local = run(args.pipeline, models, "local", args.workers, Path(tmp) / "local")
        t_dask = run(args.pipeline, models, "dask", args.workers, Path(tmp) / "dask")
        same = rows(Path(tmp) / "local") == rows(Path(tmp) / "dask")
        n = len(rows(Path(tmp) / "local"))
    print(f"pipeline {args.pipeline}, {len(models)} models, {n} result rows")
    print(f"local          {t_local:7.1f} s")
    print(f"dask x{args.workers}        {t_dask:7.1f} s   (local / dask = {t_local / t_dask:.2f})")
    print(f"identical result rows: {same}")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
