"""The Dask executor on a real local cluster (processes on loopback): same results as the local executor,
bounded streaming, failure isolation, setup once per worker, a real mesh pipeline and the CLI."""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import dask  # noqa: E402
from meshmark.flow import Emit, hookimpl, stage  # noqa: E402
from meshmark.flow.config import load_pipeline  # noqa: E402
from meshmark.flow.dask_executor import DaskExecutor, default_registry  # noqa: E402
from meshmark.flow.errors import MeshmarkError  # noqa: E402
from meshmark.flow.execute import executors  # noqa: E402
from meshmark.flow.plugins import load_plugins  # noqa: E402
from meshmark.flow.progress import NullProgress  # noqa: E402
from meshmark.flow.runner import LocalExecutor, RunSettings  # noqa: E402

from tests.engine import toy  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

# -- test stages (registered on the client and, through dask_registry, on the workers) -------------

_SETUPS: Counter = Counter()
_LIVE = {"done": 0}
PULLS: list[int] = []


@stage("dasktest.setup-count", "default")
class SetupCount:
    """A class stage with a costly setup that counts its instantiations per process."""

    def __init__(self, *, label: str = "", delay: float = 0.2):
        self.label = label
        _SETUPS[(os.getpid(), label)] += 1
        time.sleep(delay)

    def __call__(self, x):
        return {"x": x, "pid": os.getpid(), "setups": _SETUPS[(os.getpid(), self.label)]}


@stage("dasktest.broken-setup", "default")
class BrokenSetup:
    """A class stage whose setup fails."""

    def __init__(self, *, why: str = "no licence"):
        raise ValueError(why)

    def __call__(self, x):
        return x


@stage("dasktest.crash", "default")
def crash(x, *, when: int = 2):
    """Kill the dask worker process on item *when* (only ever inside a dask worker)."""
    if x == when:
        distributed.get_worker()  # raises outside a worker: never kill the test process
        os._exit(13)
    return x


@stage("dasktest.unpicklable", "default")
def unpicklable(x, *, when: int = 1):
    """An output that cannot travel back from a worker on item *when*."""
    return threading.Lock() if x == when else x


@stage("dasktest.counted", "default", source=True)
def counted(*, count: int = 10):
    """Yield 0..count-1, recording how many items were finished when each one was pulled."""
    for i in range(count):
        PULLS.append(_LIVE["done"])
        yield Emit(i, key=f"n{i}")


class _DaskTestPlugin:
    @hookimpl
    def meshmark_register_stages(self, registry):
        registry.add_module(sys.modules[__name__])


_plugin = _DaskTestPlugin()


def dask_registry():
    """Toy stages plus this module's stages (a picklable, module-level registry factory)."""
    return load_plugins(builtins=False, entry_points=False, extra={"toy": toy.plugin, "dasktest": _plugin}).registry


class Recorder(NullProgress):
    """Counts items submitted and not finished; optionally interrupts after *stop_after* items."""

    def __init__(self, stop_after: int | None = None):
        self.in_flight = self.peak = 0
        self.started, self.done = [], []
        self.stop_after = stop_after

    def item_started(self, key):
        self.in_flight += 1
        self.peak = max(self.peak, self.in_flight)
        self.started.append(key)

    def item_done(self, key, status):
        self.in_flight -= 1
        self.done.append((key, status))
        _LIVE["done"] += 1
        if self.stop_after is not None and len(self.done) >= self.stop_after:
            raise KeyboardInterrupt


# -- fixtures and helpers ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def cluster():
    """One real local cluster for the module: 2 worker processes, 1 thread each, on loopback."""
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                     dashboard_address=None, silence_logs=logging.ERROR)
    yield c
    c.close()


@pytest.fixture
def registry():
    toy.Collect.instances.clear()
    return dask_registry()


def run_both(registry, text, executor, **settings):
    """Run *text* with the local executor, then *executor*; returns both results and both sinks' calls."""
    graph = load_pipeline("t.yaml", registry, text=text)
    local = LocalExecutor().run(graph, registry, RunSettings(**settings))
    local_seen = list(toy.Collect.instances[-1].seen) if toy.Collect.instances else None
    remote = executor.run(graph, registry, RunSettings(**settings))
    remote_seen = list(toy.Collect.instances[-1].seen) if toy.Collect.instances else None
    return local, remote, local_seen, remote_seen


def counts(result):
    return [(nid, s.ok, s.failed, s.upstream_failed, s.first_error, s.warnings) for nid, s in result.stats.items()]


def records(result):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in result.items]


def on(cluster, **kw):
    return DaskExecutor(scheduler=cluster.scheduler_address, registry_factory=dask_registry, **kw)


SWEEP = """
nodes:
  src: {stage: toy.numbers, params: {count: 5}}
  k: {stage: toy.constant, params: {value: 5}}
  fan: {stage: toy.fan, inputs: {x: src}, params: {copies: 2}}
  plus: {stage: toy.add, inputs: {x: fan}, sweep: {amount: [100, 200]}, tag: attack=plus}
  pair: {stage: toy.pair, inputs: {a: plus, b: src}}
  withk: {stage: toy.pair, inputs: {a: pair, b: k}}
  out: {stage: toy.collect, inputs: {value: withk}}
"""


# -- construction -----------------------------------------------------------------------------

def test_constructor_validates_and_defaults():
    ex = DaskExecutor()
    assert (ex.scheduler, ex.workers, ex.max_in_flight, ex.registry_factory) == (None, 2, 4, default_registry)
    assert DaskExecutor(workers=3).max_in_flight == 6
    made = executors()["dask"](scheduler="tcp://127.0.0.1:8786", workers=1)
    assert isinstance(made, DaskExecutor) and made.name == "dask" and made.scheduler == "tcp://127.0.0.1:8786"
    with pytest.raises(ValueError, match="workers must be an int >= 1"):
        DaskExecutor(workers=0)
    with pytest.raises(ValueError, match="max_in_flight must be an int >= 1"):
        DaskExecutor(max_in_flight=0)
    with pytest.raises(ValueError, match="tcp://HOST:PORT"):
        DaskExecutor(scheduler="127.0.0.1:8786")
    with pytest.raises(ValueError, match="must be a callable"):
        DaskExecutor(registry_factory="plugins")
    lock = threading.Lock()
    with pytest.raises(ValueError, match="must be picklable"):
        DaskExecutor(registry_factory=lambda: lock)


def test_unreachable_scheduler_is_a_clear_error(registry):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    graph = load_pipeline("t.yaml", registry, text=SWEEP)
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        ex = DaskExecutor(scheduler=f"tcp://127.0.0.1:{port}", registry_factory=dask_registry)
        with pytest.raises(MeshmarkError, match="could not connect to the dask scheduler"):
            ex.run(graph, registry, RunSettings())


# -- same results as local --------------------------------------------------------------------

def test_own_local_cluster_gives_the_local_results(registry):
    """No scheduler: the executor starts (and closes) its own loopback cluster; fan-out, sweep, fan-in."""
    local, remote, local_seen, remote_seen = run_both(registry, SWEEP, DaskExecutor(registry_factory=dask_registry))
    assert remote.exit_code == local.exit_code == 0
    assert len(remote_seen) == 5 * 2 * 2
    assert remote_seen == local_seen  # same values, same (source) order
    assert remote.sink_summaries == local.sink_summaries == {"out": {"count": 20}}
    assert counts(remote) == counts(local)
    assert remote.stats["k"].ok == 1  # the constant counted once, as locally
    assert records(remote) == records(local)


def test_failure_isolation_matches_local(registry, cluster):
    text = """
nodes:
  src: {stage: toy.numbers, params: {count: 4}}
  f: {stage: toy.fail, inputs: {x: src}, params: {when: 2}}
  a: {stage: toy.add, inputs: {x: f}}
  out: {stage: toy.collect, inputs: {value: a}}
"""
    local, remote, local_seen, remote_seen = run_both(registry, text, on(cluster))
    assert remote.exit_code == local.exit_code == 1
    assert remote_seen == local_seen == [("n0", 1.0), ("n1", 2.0), ("n3", 4.0)]
    assert counts(remote) == counts(local)
    assert (remote.stats["f"].failed, remote.stats["a"].upstream_failed, remote.stats["out"].upstream_failed) == (1, 1, 1)
    assert [f.error for f in remote.failures] == [f.error for f in local.failures]
    assert "refusing 2" in remote.failures[0].error and remote.failures[0].key == "n2"
    assert [r["status"] for r in remote.items] == ["ok", "ok", "failed", "ok"]


def test_collect_outputs_equal(registry, cluster):
    text = """
nodes:
  src: {stage: toy.numbers, params: {count: 3}}
  fan: {stage: toy.fan, inputs: {x: src}, params: {copies: 2}}
  plus: {stage: toy.add, inputs: {x: fan}, params: {amount: 0.5}}
"""
    local, remote, _, _ = run_both(registry, text, on(cluster), collect=frozenset({"plus"}))
    assert set(remote.outputs) == {"plus"}  # only what collect asks for comes back
    assert remote.outputs == local.outputs
    assert remote.outputs["plus"]["n2/copy=1"] == 21.5


def test_source_items_replace_the_source(registry, cluster):
    graph = load_pipeline("t.yaml", registry, text="""
nodes:
  src: {stage: toy.numbers}
  a: {stage: toy.add, inputs: {x: src}, params: {amount: 2}}
""")
    settings = RunSettings(collect=frozenset({"a"}))
    items = [Emit(np.arange(3.0), key="five"), 7]
    local = LocalExecutor().run(graph, registry, settings, source_items=items)
    remote = on(cluster).run(graph, registry, settings, source_items=iter(items))
    assert list(remote.outputs["a"]) == ["five", "item1"] and remote.outputs["a"]["item1"] == 9
    np.testing.assert_array_equal(remote.outputs["a"]["five"], local.outputs["a"]["five"])


def test_constants_evaluated_even_without_items(registry, cluster):
    local, remote, _, _ = run_both(registry, SWEEP.replace("count: 5", "count: 0"), on(cluster))
    assert remote.items == local.items == []
    assert remote.stats["k"].ok == local.stats["k"].ok == 1
    assert counts(remote) == counts(local) and remote.sink_summaries == local.sink_summaries


def test_result_that_cannot_travel_fails_only_that_item(registry, cluster):
    graph = load_pipeline("t.yaml", registry, text="""
nodes:
  src: {stage: toy.numbers, params: {count: 3}}
  u: {stage: dasktest.unpicklable, inputs: {x: src}, params: {when: 1}}
""")
    result = on(cluster).run(graph, registry, RunSettings(collect=frozenset({"u"})))
    assert result.exit_code == 1
    assert [r["status"] for r in result.items] == ["ok", "failed", "ok"]
    assert len(result.failures) == 1 and result.failures[0].key == "n1"
    error = result.failures[0].error
    assert "was lost" in error and "cannot be pickled" in error and "\n" not in error
    assert result.outputs["u"] == {"n0": 0, "n2": 2}


def test_bounded_in_flight_and_lazy_source(registry, cluster):
    text = """
nodes:
  src: {stage: dasktest.counted, params: {count: 200}}
  a: {stage: toy.add, inputs: {x: src}}
"""
    graph = load_pipeline("t.yaml", registry, text=text)
    PULLS.clear()
    _LIVE["done"] = 0
    progress = Recorder()
    result = on(cluster, max_in_flight=3).run(graph, registry, RunSettings(collect=frozenset({"a"})), progress=progress)
    assert result.exit_code == 0 and len(result.items) == 200
    assert progress.peak == 3  # never more than max_in_flight submitted and unfinished
    # the source is pulled lazily: item i is pulled only once item i - 2 has finished (3 in flight with it)
    assert len(PULLS) == 200 and all(done >= i - 2 for i, done in enumerate(PULLS))
    assert sum(done == i - 2 for i, done in enumerate(PULLS)) > 100  # and the limit is actually used
    assert [r["item"] for r in result.items] == [f"n{i}" for i in range(200)]  # delivered in source order
    assert [k for k, _ in progress.done] == progress.started
    assert result.outputs["a"] == {f"n{i}": i + 1.0 for i in range(200)}


def test_class_stage_set_up_once_per_worker(registry, cluster):
    label = f"run-{time.time_ns()}"
    text = f"""
nodes:
  src: {{stage: toy.numbers, params: {{count: 12}}}}
  count: {{stage: dasktest.setup-count, inputs: {{x: src}}, params: {{label: "{label}"}}}}
"""
    graph = load_pipeline("t.yaml", registry, text=text)
    result = on(cluster).run(graph, registry, RunSettings(collect=frozenset({"count"})))
    assert result.exit_code == 0
    out = result.outputs["count"]
    assert sorted(v["x"] for v in out.values()) == list(range(12))
    assert all(v["setups"] == 1 for v in out.values())  # one instance per worker process, reused
    with distributed.Client(cluster, set_as_default=False) as client:
        worker_pids = set(client.run(os.getpid).values())
    pids = {v["pid"] for v in out.values()}
    assert pids <= worker_pids and os.getpid() not in pids and 1 <= len(pids) <= 2
    assert _SETUPS[(os.getpid(), label)] == 0  # nothing was set up on the client


def test_setup_error_raises_like_local(registry, cluster):
    text = """
nodes:
  src: {stage: toy.numbers, params: {count: 2}}
  b: {stage: dasktest.broken-setup, inputs: {x: src}}
"""
    graph = load_pipeline("t.yaml", registry, text=text)
    with pytest.raises(ValueError, match="no licence"):
        LocalExecutor().run(graph, registry, RunSettings())
    with pytest.raises(ValueError, match="no licence"):
        on(cluster).run(graph, registry, RunSettings())


def test_interrupt_matches_local(registry, cluster):
    text = """
nodes:
  src: {stage: toy.numbers, params: {count: 10}}
  a: {stage: toy.add, inputs: {x: src}}
  out: {stage: toy.collect, inputs: {value: a}}
"""
    graph = load_pipeline("t.yaml", registry, text=text)
    local = LocalExecutor().run(graph, registry, RunSettings(), progress=Recorder(stop_after=3))
    remote = on(cluster).run(graph, registry, RunSettings(), progress=Recorder(stop_after=3))
    assert remote.interrupted and local.interrupted and remote.exit_code == 130
    assert records(remote) == records(local) and len(remote.items) == 3
    assert remote.sink_summaries == local.sink_summaries == {}


def test_on_item_records(registry, cluster):
    graph = load_pipeline("t.yaml", registry, text=SWEEP)
    seen = []
    result = on(cluster).run(graph, registry, RunSettings(), on_item=seen.append)
    assert seen == result.items and [r["item"] for r in seen] == [f"n{i}" for i in range(5)]
    assert all(set(r) == {"item", "status", "seconds", "failures"} and r["seconds"] >= 0 for r in seen)


@pytest.mark.slow
def test_killed_worker_fails_only_that_item(registry, cluster):
    text = """
nodes:
  src: {stage: toy.numbers, params: {count: 4}}
  c: {stage: dasktest.crash, inputs: {x: src}, params: {when: 2}}
  out: {stage: toy.collect, inputs: {value: c}}
"""
    graph = load_pipeline("t.yaml", registry, text=text)
    result = on(cluster, max_in_flight=1).run(graph, registry, RunSettings())
    assert result.exit_code == 1 and not result.interrupted
    assert [r["status"] for r in result.items] == ["ok", "ok", "failed", "ok"]
    assert len(result.failures) == 1
    lost = result.failures[0]
    assert lost.key == "n2" and lost.node == "src" and "KilledWorker" in lost.error and "died" in lost.error
    assert toy.Collect.instances[-1].seen == [("n0", 0), ("n1", 1), ("n3", 3)]
    assert result.sink_summaries == {"out": {"count": 3}}


# -- a real mesh pipeline, and the command line ---------------------------------------------------

@pytest.mark.slow
def test_mesh_pipeline_same_coefficients(cluster):
    text = """
nodes:
  source: {stage: io.synthetic, params: {count: 2, level: 3}}
  prepare: {stage: mesh.prepare, inputs: {mesh: source}}
  sphere: {stage: parameterize.sphere, impl: cmcf, inputs: {mesh: prepare.mesh}}
  sample: {stage: sample.sphere, inputs: {sphere: sphere}}
  analyze: {stage: wavelet.analyze, impl: butterfly-lifting, inputs: {sampling: sample}}
"""
    registry = default_registry()
    graph = load_pipeline("t.yaml", registry, text=text)
    settings = RunSettings(collect=frozenset({"analyze"}))
    local = LocalExecutor().run(graph, registry, settings)
    remote = DaskExecutor(scheduler=cluster.scheduler_address).run(graph, registry, settings)
    assert remote.exit_code == local.exit_code == 0
    assert sorted(remote.outputs["analyze"]) == ["synthetic-0", "synthetic-1"]
    for key, coefficients in local.outputs["analyze"].items():
        other = remote.outputs["analyze"][key]
        assert other.values.shape == coefficients.values.shape and other.values.shape[1] == 3
        np.testing.assert_array_equal(other.values, coefficients.values)
    assert counts(remote) == counts(local)


CLI_PIPELINE = """
pipeline: dask-cli
nodes:
  source: {stage: io.synthetic, params: {count: 2, level: 2}}
  noise: {stage: attack.noise, inputs: {mesh: source}, sweep: {intensity: [0.001, 0.01]}, params: {seed: 3}}
  write: {stage: io.write, inputs: {mesh: noise}, params: {path: "{key}.ply"}}
"""


@pytest.mark.slow
def test_cli_dask_writes_the_same_bytes_as_local(tmp_path):
    pipe = tmp_path / "p.yaml"
    pipe.write_text(CLI_PIPELINE)
    outs = {}
    for executor in ("local", "dask"):
        out = tmp_path / executor
        args = [sys.executable, "-m", "meshmark.flow.cli", "run", str(pipe), "--executor", executor, "--out", str(out), "-q"]
        if executor == "dask":
            args += ["--workers", "2"]
        proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        outs[executor] = {p.name: p.read_bytes() for p in sorted(out.glob("*.ply"))}
    assert len(outs["local"]) == 4 and outs["dask"] == outs["local"]
    assert '"executor": "dask"' in (tmp_path / "dask" / "manifest.json").read_text()
