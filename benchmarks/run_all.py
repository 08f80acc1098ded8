"""Run every benchmark in this folder, one fresh process each, and print what each prints.

``python benchmarks/run_all.py`` (what ``make bench`` runs) takes the quick settings below, a few minutes in
all on a 2-core machine; ``--full`` runs each benchmark with its own defaults (the settings behind README's
figures, much longer); ``--only NAME ...`` picks some (``--only watermark commands``).

Figures of speed belong here, never in the tests: the machines are shared and noisy, so every benchmark prints
medians (and ratios where there is something to compare with).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: Quick arguments per benchmark (``bench_<name>.py``); a benchmark not listed runs with its defaults.
QUICK: dict[str, list[str]] = {
    "commands": ["--repeats", "3"],
    "compress": ["--quick", "--repeats", "1"],
    "executors": ["--count", "4", "--repeats", "1"],
    "parameterize": ["--repeats", "1", "--models", "spot,bunny-libigl"],
    "pipelines": ["--models", "spot", "bunny-libigl"],
    "register": ["--repeats", "1", "--models", "bunny-libigl"],
    "scale": ["--repeats", "1", "--max-level", "6", "--no-models"],
    "transforms": ["--levels", "5", "6", "--repeat", "1"],
    "watermark": ["--quick", "--models", "bunny-libigl"],
}


def benchmarks() -> list[str]:
    """Names of the benchmarks in this folder (``bench_<name>.py``)."""
    return sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="each benchmark with its own (long) defaults")
    ap.add_argument("--only", nargs="+", metavar="NAME", help=f"some of: {', '.join(benchmarks())}")
    args = ap.parse_args(argv)
    names = benchmarks()
    if args.only:
        unknown = sorted(set(args.only) - set(names))
        if unknown:
            ap.error(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(names)}")
        names = [n for n in names if n in args.only]
    failed = []
    for name in names:
        cmd = [sys.executable, str(HERE / f"bench_{name}.py"), *([] if args.full else QUICK.get(name, []))]
        print(f"\n=== {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        code = subprocess.call(cmd)
        print(f"=== {name}: exit {code}, {time.perf_counter() - t0:.1f} s", flush=True)
        if code:
            failed.append(name)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
        return 1
    print(f"\nall {len(names)} benchmarks ran")
    return 0


if __name__ == "__main__":
    sys.exit(main())
