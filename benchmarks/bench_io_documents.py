"""Reading a mesh file as a document and writing it back with new positions: medians over a few runs.

Run: ``.venv/bin/python benchmarks/bench_io_documents.py [files...]`` (default: a few shared models).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np
from meshmark.plugins.io import read_document, render_document

DEFAULT = ["../shared/models/bunny-libigl.obj", "../shared/models/horse.obj", "../shared/models/real/boat.obj",
           "../shared/models/real/test-torus.ply"]


def _median(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(paths):
    for p in map(Path, paths):
        if not p.exists():
            print(f"{p}: missing, skipped")
            continue
        doc = read_document(p)
        V = doc.V + 1e-4 * np.random.default_rng(0).standard_normal(doc.V.shape)
        read = _median(lambda p=p: read_document(p))
        write = _median(lambda doc=doc, V=V: render_document(doc, V))
        print(f"{p.name:28s} {doc.V.shape[0]:7d} vertices  read {read * 1e3:7.1f} ms  write back {write * 1e3:7.1f} ms")


if __name__ == "__main__":
    main(sys.argv[1:] or DEFAULT)
