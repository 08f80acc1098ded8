"""Run a pipeline on a Dask cluster (``meshmark run PIPELINE --executor dask``), in the ``distributed`` extra.

The same code as the local executor does the work, split where the data lives:

* on the client (where the run started): the source is pulled lazily (:func:`meshmark.flow.runner.iterate_source`),
  and the sinks (:class:`flow.runner.SinkSet`) receive each item's ``sink_calls`` in source order, then
  ``close()`` once;
* on each worker: one :class:`flow.runner.ItemProcessor` per run, built lazily on the worker's first item and
  kept in a worker-side cache keyed by the run id (stages with costly setup set up once per worker; constant
  nodes computed once per worker), then ``ItemProcessor.process(key, value, source_id)`` per item.

Only plain data travels: the graph and settings (dataclasses) and a picklable *registry factory* that rebuilds
the stage registry on the worker (default :func:`default_registry`: the same plugins, entry points and
environment as :func:`meshmark.flow.plugins.load_plugins`). Each task carries its source value; the result carries the
per-item stats and failures, the values the sinks consume and the outputs named in ``settings.collect``; no
other intermediate leaves the worker.

At most ``max_in_flight`` items (default ``2 * workers``) are submitted and not yet delivered; when the limit is
reached the client waits for the oldest before pulling the next item, and results are delivered in submission
order, so sink outputs, reports and ``items.jsonl`` are the same as with the local executor.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
import traceback
import uuid
import warnings
from collections.abc import Callable, Iterable
from typing import Any

import cloudpickle
from distributed import Client, KilledWorker, LocalCluster
from meshmark.flow.errors import MeshmarkError
from meshmark.flow.graph import Graph
from meshmark.flow.registry import StageRegistry
from meshmark.flow.runner import (
    Failure,
    ItemProcessor,
    NodeStats,
    RunResult,
    RunSettings,
    SinkSet,
    iterate_source,
    key_str,
    single_threaded_kernels,
)

__all__ = ["DaskExecutor", "default_registry"]

_SETUP_MARK = "_meshmark_worker_setup_error"

# Preload script of the local cluster's workers: Ctrl-C reaches the whole process group; the client handles it
# (interrupted run, cluster closed), so the workers must not die of it first with a traceback each.
_IGNORE_SIGINT = """
import signal, threading
if threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGINT, signal.SIG_IGN)
"""


def default_registry() -> StageRegistry:
    """The stage registry of :func:`meshmark.flow.plugins.load_plugins` (rebuilt on each worker)."""
    from meshmark.flow.plugins import load_plugins

    return load_plugins().registry


# -- worker side ------------------------------------------------------------------------------

class _WorkerRun:
    """One run's processor on one worker process."""

    def __init__(self, payload: bytes):
        graph, settings, registry_factory = cloudpickle.loads(payload)
        self.processor = ItemProcessor(graph, registry_factory(), settings)
        self.setup_failures: list[Failure] = []
        self.processor.compute_constants(self.setup_failures)
        self.setup_reported = False
        self.lock = threading.Lock()  # an ItemProcessor is not thread-safe (its stage contexts are shared)


_RUNS: dict[str, _WorkerRun] = {}
_RUNS_LOCK = threading.Lock()


def _worker_run(run_id: str, payload: bytes) -> _WorkerRun:
    with _RUNS_LOCK:
        run = _RUNS.get(run_id)
        if run is None:
            try:
                run = _WorkerRun(payload)
            except Exception as exc:
                setattr(exc, _SETUP_MARK, True)  # the client re-raises it, as the local executor would
                raise
            _RUNS[run_id] = run
        return run


def _process_on_worker(run_id: str, payload: bytes, key, value, source_id):
    """A task: one source item through the worker's cached processor (``key=None``: setup only).

    Returns ``(stats, failures, sink_calls, collected, setup, seconds)``; ``setup`` is
    ``(constant_stats, constant_failures)`` from the first task this worker ran for the run, else None.
    """
    with single_threaded_kernels():
        run = _worker_run(run_id, payload)
    with run.lock:
        setup = None
        if not run.setup_reported:
            run.setup_reported = True
            setup = (run.processor.constant_stats, run.setup_failures)
        if key is None:
            return {}, [], [], {}, setup, 0.0
        t0 = time.perf_counter()
        with single_threaded_kernels():
            stats, failures, sink_calls, collected = run.processor.process(key, value, source_id)
        return stats, failures, sink_calls, collected, setup, time.perf_counter() - t0


def _release_on_worker(run_id: str) -> bool:
    """Drop a run's processor from this worker's cache (``client.run`` calls it on every worker)."""
    with _RUNS_LOCK:
        run = _RUNS.pop(run_id, None)
    if run is None:
        return False
    with run.lock:
        run.processor.close()
    return True


# -- client side ------------------------------------------------------------------------------

class DaskExecutor:
    """Runs the graph on a Dask cluster: a local one on loopback, or the scheduler at *scheduler*.

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running scheduler. Default: start a ``distributed.LocalCluster`` on
        127.0.0.1 (processes, one thread each, no dashboard) for the run and close it afterwards.
    workers : int
        Worker processes of the local cluster (ignored with *scheduler*).
    max_in_flight : int, optional
        Source items submitted and not yet delivered, at most (default ``2 * workers``).
    registry_factory : callable, optional
        Picklable zero-argument callable returning the :class:`flow.registry.StageRegistry` to rebuild on each
        worker (a module-level function). Default :func:`default_registry`.

    Notes
    -----
    Workers of an external cluster must see the same plugins (same environment) and the run folder (stages
    that write files, such as ``io.write``, write on the worker). A worker with several threads runs one item
    of a run at a time (its processor is shared); prefer ``--nthreads 1`` and more worker processes.
    """

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int = 2, max_in_flight: int | None = None,
                 registry_factory: Callable[[], StageRegistry] | None = None):
        if scheduler is not None and (not isinstance(scheduler, str) or "://" not in scheduler):
            raise ValueError(f"scheduler must be an address such as 'tcp://HOST:PORT', got {scheduler!r}")
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be an int >= 1, got {workers!r}")
        if max_in_flight is None:
            max_in_flight = 2 * workers
        if not isinstance(max_in_flight, int) or isinstance(max_in_flight, bool) or max_in_flight < 1:
            raise ValueError(f"max_in_flight must be an int >= 1 or None, got {max_in_flight!r}")
        registry_factory = registry_factory or default_registry
        if not callable(registry_factory):
            raise ValueError(f"registry_factory must be a callable returning a StageRegistry, got {registry_factory!r}")
        try:
            cloudpickle.dumps(registry_factory)
        except Exception as exc:  # noqa: BLE001 - any pickling error means the same thing
            raise ValueError(
                f"registry_factory must be picklable (a module-level function), got {registry_factory!r}: "
                f"{type(exc).__name__}: {exc}"
            ) from None
        self.scheduler = scheduler
        self.workers = workers
        self.max_in_flight = max_in_flight
        self.registry_factory = registry_factory

    # -- cluster ----------------------------------------------------------------------------

    def _connect(self):
        if self.scheduler is not None:
            try:
                return Client(self.scheduler, set_as_default=False), None
            except (OSError, TimeoutError) as exc:
                raise MeshmarkError(
                    f"could not connect to the dask scheduler at {self.scheduler!r}: {type(exc).__name__}: {exc}"
                ) from exc
        cluster = LocalCluster(
            n_workers=self.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None, silence_logs=logging.ERROR, preload=[_IGNORE_SIGINT],
        )
        try:
            return Client(cluster, set_as_default=False), cluster
        except BaseException:
            cluster.close()
            raise

    @staticmethod
    def _disconnect(client, cluster, run_id: str) -> None:
        try:
            client.run(_release_on_worker, run_id)
        except Exception:  # noqa: BLE001 - workers may be gone; nothing left to release then
            pass
        finally:
            try:
                client.close()
            finally:
                if cluster is not None:
                    cluster.close()

    # -- run --------------------------------------------------------------------------------

    def run(self, graph: Graph, registry: StageRegistry, settings: RunSettings, *, progress=None,
            on_item=None, source_items: Iterable | None = None) -> RunResult:
        from meshmark.flow.progress import NullProgress

        progress = progress or NullProgress()
        t_start = time.perf_counter()
        stats: dict[str, NodeStats] = {}
        failures: list[Failure] = []
        source_failures: list[Failure] = []  # a source fails after its items: reported after theirs, as locally
        outputs: dict[str, dict[str, Any]] = {}
        items: list[dict] = []
        interrupted = False
        sinks = SinkSet(graph, registry, settings)
        for nid in graph.order:  # same key order in stats as the local executor (constants first)
            if graph.nodes[nid].constant and not graph.nodes[nid].sink:
                stats.setdefault(nid, NodeStats())
        source_id = next((n for n in graph.order if graph.nodes[n].source), None)
        run_id = uuid.uuid4().hex
        state = {"setup": False, "payload": None}

        def payload() -> bytes:
            # pickled at the first submit, after the source has started: it has registered the run's
            # inputs by then (settings.inputs), and workers refuse to write them
            if state["payload"] is None:
                state["payload"] = cloudpickle.dumps((graph, settings, self.registry_factory))
            return state["payload"]

        def deliver(key, future):
            try:
                st, fl, sink_calls, collected, setup, seconds = future.result()
            except Exception as exc:
                if getattr(exc, _SETUP_MARK, False):
                    raise
                st, fl, sink_calls, collected, setup, seconds = {}, [_lost(source_id, key, exc)], [], {}, None, 0.0
            if setup is not None and not state["setup"]:
                state["setup"] = True
                for nid, s in setup[0].items():
                    stats.setdefault(nid, NodeStats()).add(s)
                failures.extend(setup[1])
            if key is None:
                return
            t0 = time.perf_counter()
            sinks.deliver(sink_calls, st, fl)
            for nid, s in st.items():
                stats.setdefault(nid, NodeStats()).add(s)
            failures.extend(fl)
            for nid, vals in collected.items():
                outputs.setdefault(nid, {}).update(vals)
            record = {"item": key_str(key), "status": "failed" if fl else "ok",
                      "seconds": round(seconds + time.perf_counter() - t0, 6), "failures": [f.error for f in fl]}
            items.append(record)
            if on_item:
                on_item(record)
            progress.item_done(key_str(key), record["status"])

        client, cluster = self._connect()
        pending: collections.deque = collections.deque()
        progress.start(graph)
        try:
            try:
                index = 0
                for key, value in iterate_source(graph, registry, settings, stats, source_failures, source_items):
                    progress.item_started(key_str(key))
                    with warnings.catch_warnings():
                        # each value travels once, with its task: dask's advice against large graphs does not apply
                        warnings.filterwarnings("ignore", message="Sending large graph", category=UserWarning)
                        future = client.submit(_process_on_worker, run_id, payload(), key, value, source_id,
                                               key=f"meshmark-{run_id}-{index}", pure=False)
                    pending.append((key, future))
                    index += 1
                    del value
                    while len(pending) >= self.max_in_flight:  # full: the next item is pulled only after this
                        deliver(*pending.popleft())
                if index == 0 and any(graph.nodes[n].constant and not graph.nodes[n].sink for n in graph.order):
                    # no item reached a worker: still evaluate the constants once, as the local executor does
                    pending.append((None, client.submit(_process_on_worker, run_id, payload(), None, None, source_id,
                                                        key=f"meshmark-{run_id}-setup", pure=False)))
                while pending:
                    deliver(*pending.popleft())
            except KeyboardInterrupt:
                interrupted = True
                client.cancel([f for _, f in pending])
                pending.clear()
        finally:
            self._disconnect(client, cluster, run_id)
        failures.extend(source_failures)
        summaries = {} if interrupted else sinks.close(stats, failures)
        progress.finish()
        return RunResult(graph, stats, failures, outputs, summaries, items, time.perf_counter() - t_start, interrupted)


def _lost(source_id: str | None, key, exc: BaseException) -> Failure:
    """The Failure of an item whose task did not come back (its worker died, or the result could not travel)."""
    why = ("the dask worker running it died (out of memory, or a crash in native code?)"
           if isinstance(exc, KilledWorker)
           else "its dask task failed outside the stages (an output that cannot be pickled?)")
    text = str(exc)
    msg = f"item {key_str(key)!r} was lost: {why}: {type(exc).__name__}: {text.splitlines()[0] if text else ''}"
    detail = text + "\n" + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return Failure(source_id or "", key_str(key), msg, detail)
