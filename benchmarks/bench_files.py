"""The one atomic writer (meshmark.flow.files) against a plain ``open().write()``.

    .venv/bin/python benchmarks/bench_files.py [--repeats 21] [--sizes 1000 300000 4000000]

For each size: a plain write (``open(path, "wb").write``, no fsync), :func:`write_file` (hidden
temporary, fsync, rename, folder fsync) replacing an existing file, and :func:`write_files` of a
pair (mesh + record sized files, checked first, renamed together). Prints medians in milliseconds
and the writer's cost over the plain write; the figure that matters is the cost next to a whole
``meshmark embed`` (about 1-2 s), not the ratio. The machine may be shared: medians are the figures to quote.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.flow.files import write_file, write_files  # noqa: E402


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1_000, 300_000, 4_000_000])
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-files-", dir=os.environ.get("BENCH_DIR")) as tmp:
        folder = Path(tmp)
        print(f"folder: {folder} ({args.repeats} repeats; medians in ms)")
        print(f"{'bytes':>10}  {'plain':>8}  {'write_file':>10}  {'pair':>8}  {'extra':>8}")
        for size in args.sizes:
            data = os.urandom(size)
            target = folder / "m.ply"

            def plain(data=data, target=target):
                with open(target, "wb") as fh:
                    fh.write(data)

            plain_ms = _median_ms(plain, args.repeats)
            one_ms = _median_ms(lambda data=data, target=target: write_file(target, data, force=True), args.repeats)
            pair = [(folder / "p.ply", data), (folder / "p.mmrec", data[: max(1, size // 2)])]
            pair_ms = _median_ms(lambda pair=pair: write_files(pair, force=True), args.repeats)
            print(f"{size:>10}  {plain_ms:8.3f}  {one_ms:10.3f}  {pair_ms:8.3f}  {one_ms - plain_ms:+8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
