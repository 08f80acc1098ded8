"""Benchmark of the geometry kernels (``meshmark.plugins.geometry``) against libigl and numpy's row unique.

Run:  .venv/bin/python benchmarks/bench_geometry.py [--repeats 5] [--models spot,stanford-bunny,horse]

Prints one row per (model, kernel): median milliseconds of meshmark's kernel, of the libigl call that
computes the same quantity, their ratio, and whether the two agree bit for bit (``same``) or only to
rounding (``close``). This is why libigl is not used for these kernels: its numbers differ in the
last bits (areas, normals) or come in another order or type (edges, adjacency), and the spherical path
must stay byte-identical. Last, the topology check that decimation runs on every attempt: the one
``topology_report`` (``meshmark.plugins.prepare``) and the index-only ``topology_counts``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import igl
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"


def _median_ms(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times), out


def _agreement(a, b) -> str:
    if hasattr(a, "tocsr"):  # sparse matrices: compare the entries (never densify an (n, n) matrix)
        return "same" if a.shape == b.shape and (a != b).nnz == 0 else "differs"
    a, b = np.asarray(a), np.asarray(b)
    if a.shape == b.shape and np.array_equal(a, b):
        return "same"
    if a.shape == b.shape and np.allclose(a, b, rtol=1e-12, atol=1e-12):
        return "close"
    return "differs" if a.shape == b.shape and np.isfinite(b).all() else "differs (non-finite rows)"


def _cases(V, F):
    from meshmark.plugins import geometry as g

    n = len(V)
    sorted_edges = lambda E: E[np.lexsort(np.sort(E, axis=1).T[::-1])]  # noqa: E731
    return [
        ("triangle_areas", lambda: g.triangle_areas(V, F), lambda: igl.doublearea(V, F) / 2),
        ("vertex_normals", lambda: g.vertex_normals(V, F),
         lambda: igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)),
        ("face_normals", lambda: g.face_normals(V, F), lambda: igl.per_face_normals(V, F, np.zeros(3))),
        ("unique_edges", lambda: g.unique_edges(F, n), lambda: sorted_edges(np.sort(igl.edges(F), axis=1))),
        ("unique_edges/np.unique", lambda: g.unique_edges(F, n),
         lambda: np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)),
        ("uniform_adjacency", lambda: g.uniform_adjacency(F, n), lambda: igl.adjacency_matrix(F).astype(float)),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--models", default="spot,stanford-bunny,horse")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from meshmark.plugins import geometry as g
    from meshmark.plugins.io import read_mesh
    from meshmark.plugins.prepare.topology import topology_report

    print(f"{'model':16} {'kernel':24} {'meshmark ms':>12} {'other ms':>10} {'ratio':>7}  agreement")
    for name in args.models.split(","):
        path = MODELS / f"{name}.obj"
        if not path.exists():
            print(f"{name:16} skipped: {path} is absent")
            continue
        V, F = read_mesh(path)[:2]
        for kernel, ours, theirs in _cases(V, F):
            t_ours, a = _median_ms(ours, args.repeats)
            t_theirs, b = _median_ms(theirs, args.repeats)
            print(f"{name:16} {kernel:24} {t_ours:12.2f} {t_theirs:10.2f} {t_theirs / t_ours:7.2f}  {_agreement(a, b)}")
        t_report, _ = _median_ms(lambda V=V, F=F: topology_report(V, F), args.repeats)
        t_counts, _ = _median_ms(lambda V=V, F=F: g.topology_counts(F, len(V)), args.repeats)
        print(f"{name:16} {'topology_report':24} {t_report:12.2f} {'':>10} {'':>7}  (topology_counts: {t_counts:.2f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
