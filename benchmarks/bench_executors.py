"""Executor benchmark: one pipeline over several synthetic meshes, local executor vs Dask (local cluster).

Usage: ``.venv/bin/python benchmarks/bench_executors.py [--count 6] [--level 4] [--workers 2] [--repeats 3]``

The pipeline is ``io.synthetic`` (``count`` shapes of subdivision ``level``) -> ``mesh.prepare`` ->
``parameterize.sphere`` (cmcf) -> ``sample.sphere`` -> ``wavelet.analyze`` (butterfly-lifting), with the
coefficients collected. Three timings, each the median wall time of whole ``run`` calls:

* ``local``: :class:`flow.runner.LocalExecutor` in this process;
* ``dask warm``: :class:`flow.dask_executor.DaskExecutor` on an already running loopback cluster of
  ``workers`` processes (per-run setup on the workers included, cluster start-up excluded);
* ``dask cold``: ``DaskExecutor(workers=...)`` starting and closing its own cluster, as
  ``meshmark run --executor dask`` does (``--cold-repeats`` runs).

Prints the medians, the ratios local / dask (> 1: dask faster) and whether the coefficients are identical.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.flow.config import load_pipeline  # noqa: E402
from meshmark.flow.dask_executor import DaskExecutor  # noqa: E402
from meshmark.flow.plugins import load_plugins  # noqa: E402
from meshmark.flow.runner import LocalExecutor, RunSettings  # noqa: E402

PIPELINE = """
pipeline: bench-executors
nodes:
  source: {{stage: io.synthetic, params: {{count: {count}, level: {level}}}}}
  prepare: {{stage: mesh.prepare, inputs: {{mesh: source}}}}
  sphere: {{stage: parameterize.sphere, impl: cmcf, inputs: {{mesh: prepare.mesh}}}}
  sample: {{stage: sample.sphere, inputs: {{sphere: sphere}}}}
  analyze: {{stage: wavelet.analyze, impl: butterfly-lifting, inputs: {{sampling: sample}}}}
"""


def timed(executor, graph, registry, settings):
    t0 = time.perf_counter()
    result = executor.run(graph, registry, settings)
    seconds = time.perf_counter() - t0
    if result.exit_code != 0:
        raise SystemExit(f"{executor.name} run failed: {[f.error for f in result.failures][:3]}")
    return seconds, result


def same(a, b) -> bool:
    oa, ob = a.outputs["analyze"], b.outputs["analyze"]
    return sorted(oa) == sorted(ob) and all(np.array_equal(oa[k].values, ob[k].values) for k in oa)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=6, help="synthetic meshes (items)")
    parser.add_argument("--level", type=int, default=4, help="icosphere level of the synthetic meshes")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cold-repeats", type=int, default=1)
    args = parser.parse_args(argv)

    from distributed import LocalCluster

    registry = load_plugins().registry
    graph = load_pipeline("bench.yaml", registry, text=PIPELINE.format(count=args.count, level=args.level))
    settings = RunSettings(collect=frozenset({"analyze"}))

    local_times, local_result = [], None
    for _ in range(args.repeats):
        s, local_result = timed(LocalExecutor(), graph, registry, settings)
        local_times.append(s)
    vertices = sorted({c.sampling.V.shape[0] for c in local_result.outputs["analyze"].values()})

    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.ERROR)
    try:
        warm = DaskExecutor(scheduler=cluster.scheduler_address, workers=args.workers)
        timed(warm, graph, registry, settings)  # first contact: worker-side imports of the plugins
        warm_times, checks = [], []
        for _ in range(args.repeats):
            s, r = timed(warm, graph, registry, settings)
            warm_times.append(s)
            checks.append(same(local_result, r))
    finally:
        cluster.close()

    cold_times = []
    for _ in range(args.cold_repeats):
        s, r = timed(DaskExecutor(workers=args.workers), graph, registry, settings)
        cold_times.append(s)
        checks.append(same(local_result, r))

    stage_seconds = {nid: round(st.seconds / max(st.ok, 1), 3) for nid, st in local_result.stats.items()}
    print(f"pipeline: io.synthetic x{args.count} (level {args.level}) -> prepare -> cmcf -> sample -> "
          f"butterfly-lifting; {args.workers} workers; {os.cpu_count()} cores; load {os.getloadavg()[0]:.1f}")
    print(f"mesh vertices: {vertices}")
    print(f"local per-item stage seconds: {stage_seconds}")
    rows = [("executor", "runs", "median s", "min s", "local / this")]
    med_local = statistics.median(local_times)
    for name, times in (("local", local_times), ("dask warm", warm_times), ("dask cold", cold_times)):
        med = statistics.median(times)
        rows.append((name, str(len(times)), f"{med:.2f}", f"{min(times):.2f}", f"{med_local / med:.2f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))
    print(f"coefficients identical to local: {all(checks)} ({len(checks)} dask runs)")
    return 0 if all(checks) else 1


if __name__ == "__main__":
    sys.exit(main())
