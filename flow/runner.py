"""Streaming execution of a :class:`flow.graph.Graph`.

The local executor pulls one item at a time from the source and pushes it through the whole
graph before pulling the next, so memory holds one item's intermediates, never the data set.

Lineage keys
    Every value carries a key, a tuple of segments: the source item's name first (``bunny``),
    then ``name=value`` segments added by tags, sweeps and generator stages
    (``bunny/attack=noise/intensity=0.003``). A node with several inputs is called once per
    *compatible* combination of its inputs' keys (no segment name with two values); so the
    attacked mesh meets the reference it came from, never another model's.

Failures
    An exception in a stage is recorded against that node and item; everything downstream of it
    for that item is ``upstream_failed``; the rest of the run goes on. The run's exit code is
    non-zero when anything failed.

The per-item work (:class:`ItemProcessor`) is plain and picklable so other executors (Dask) run
the very same code on workers; sinks always run where the run started.
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import time
import traceback
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from meshmark.flow.errors import ExitCode, is_user_error, stage_failure_message
from meshmark.flow.files import RunInputs, protecting
from meshmark.flow.graph import Graph, Node
from meshmark.flow.registry import StageRegistry
from meshmark.flow.stage import Emit, StageContext, StageSpec

__all__ = [
    "Failure",
    "NodeStats",
    "RunResult",
    "RunSettings",
    "ItemProcessor",
    "LocalExecutor",
    "describe_value",
    "key_str",
]

Key = tuple[str, ...]


def key_str(key: Key) -> str:
    return "/".join(key)


def _split(segment: str) -> tuple[str, str | None]:
    name, eq, value = segment.partition("=")
    return (name, value) if eq else (segment, None)


def merge_keys(a: Key, b: Key) -> Key | None:
    """Union of two lineage keys, or None when they disagree (different items)."""
    if not a:
        return b
    if not b:
        return a
    if a[0] != b[0]:
        return None
    out = list(a)
    seen = dict(_split(s) for s in a[1:])
    for s in b[1:]:
        n, v = _split(s)
        if n in seen:
            if seen[n] != v:
                return None
            continue
        seen[n] = v
        out.append(s)
    return tuple(out)


@dataclasses.dataclass
class Failure:
    """A stage that raised on one item (or could not run because an input had failed)."""

    node: str
    key: str
    error: str
    detail: str = ""
    upstream: bool = False
    exception: BaseException | None = dataclasses.field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        return {"node": self.node, "key": self.key, "error": self.error, "detail": self.detail,
                "upstream": self.upstream}


@dataclasses.dataclass
class NodeStats:
    ok: int = 0
    failed: int = 0
    upstream_failed: int = 0
    seconds: float = 0.0
    first_error: str | None = None
    warnings: list = dataclasses.field(default_factory=list)

    def add(self, other: NodeStats) -> None:
        self.ok += other.ok
        self.failed += other.failed
        self.upstream_failed += other.upstream_failed
        self.seconds += other.seconds
        self.first_error = self.first_error or other.first_error
        for w in other.warnings:
            if w not in self.warnings:
                self.warnings.append(w)


@dataclasses.dataclass
class RunSettings:
    """Where and how a run happens (plain data: shipped to workers)."""

    run_dir: Path = Path(".")
    seed: int = 0
    allowed_outputs: tuple[Path, ...] = ()
    force: bool = False
    pipeline_dir: Path | None = None
    collect: frozenset[str] = frozenset()
    inputs: RunInputs = dataclasses.field(default_factory=RunInputs)  # shared by every stage context of the run


@dataclasses.dataclass
class RunResult:
    """What a run did: per-node statistics, failures, collected outputs, sink summaries."""

    graph: Graph
    stats: dict[str, NodeStats]
    failures: list[Failure]
    outputs: dict[str, dict[str, Any]]
    sink_summaries: dict[str, Any]
    items: list[dict]
    seconds: float
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        return not self.failures and not self.interrupted

    @property
    def exit_code(self) -> int:
        if self.interrupted:
            return ExitCode.INTERRUPTED
        return ExitCode.OK if self.ok else ExitCode.FAILED

    def summary_table(self) -> str:
        rows = [("node", "stage", "ok", "failed", "upstream_failed", "seconds")]
        for nid in self.graph.order:
            s = self.stats.get(nid, NodeStats())
            n = self.graph.nodes[nid]
            rows.append((nid, f"{n.stage}:{n.impl}", str(s.ok), str(s.failed), str(s.upstream_failed), f"{s.seconds:.3f}"))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)


@contextlib.contextmanager
def single_threaded_kernels():
    """Run numerical kernels (BLAS, OpenMP) on one thread while a pipeline runs.

    Multi-threaded BLAS sums in an order that depends on the thread count, so results would differ
    in the last bits between machines, executors (Dask workers run one BLAS thread) and settings;
    pinning one thread makes every run byte-identical. Needs ``threadpoolctl`` (a dependency).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - declared dependency
        yield
        return
    with threadpool_limits(limits=1):
        yield


def describe_value(value: Any) -> str:
    """Short description of an input for error messages: type and array shapes/dtypes."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return f"ndarray{value.shape} {value.dtype}"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        parts = []
        for f in dataclasses.fields(value)[:6]:
            v = getattr(value, f.name, None)
            if isinstance(v, np.ndarray):
                parts.append(f"{f.name}={v.shape} {v.dtype}")
        return f"{type(value).__name__}({', '.join(parts)})"
    if isinstance(value, dict):
        return f"dict({len(value)} keys)"
    if isinstance(value, list | tuple):
        return f"{type(value).__name__}[{len(value)}]"
    text = repr(value)
    return text if len(text) < 60 else text[:57] + "..."


class _Callable:
    """A node's stage, set up once (class stages are instantiated here)."""

    def __init__(self, node: Node, spec: StageSpec, settings: RunSettings):
        self.node, self.spec = node, spec
        self.context = StageContext(
            node=node.id, run_dir=settings.run_dir, seed=settings.seed,
            allowed_outputs=tuple(settings.allowed_outputs), force=settings.force,
            pipeline_dir=settings.pipeline_dir, inputs=settings.inputs,
        )
        params = dict(node.params)
        if spec.is_class:
            if spec.wants_context:
                params["context"] = self.context
            self.instance = spec.target(**params)
            self.fn = self.instance
            self.params = {}
        else:
            self.instance = None
            self.fn = spec.target
            self.params = params

    def __call__(self, key: Key, kwargs: dict) -> tuple[Any, list[str]]:
        self.context.key = key_str(key)
        self.context.messages = []
        extra = dict(self.params)
        if self.spec.wants_context and not self.spec.is_class:
            extra["context"] = self.context
        with protecting(self.context.inputs):  # every write of the stage refuses the run's inputs
            result = self.fn(**kwargs, **extra)
        if inspect.isgenerator(result):
            result = _protected_generator(result, self.context.inputs)
        return result, self.context.messages

    def close(self):
        self.context.key = ""
        closer = getattr(self.instance, "close", None)
        with protecting(self.context.inputs):
            return closer() if closer else None


def _protected_generator(generator, inputs: RunInputs):
    """A generator stage's items, each computed with the run's inputs protected (as a plain stage's call)."""
    while True:
        with protecting(inputs):
            try:
                item = next(generator)
            except StopIteration:
                return
        yield item


def _select(value, attr: str | None):
    if attr is None:
        return value
    if isinstance(value, dict):
        if attr not in value:
            raise KeyError(f"output has no field {attr!r}; fields: {', '.join(map(str, value))}")
        return value[attr]
    if not hasattr(value, attr):
        raise AttributeError(f"{type(value).__name__} has no attribute {attr!r}")
    return getattr(value, attr)


class ItemProcessor:
    """Runs one source item through every non-source, non-sink node of a graph.

    Built once per worker (stages with costly setup are set up here, once); :meth:`process`
    is called per item and returns the calls the sinks still have to receive.
    """

    def __init__(self, graph: Graph, registry: StageRegistry, settings: RunSettings):
        self.graph = graph
        self.settings = settings
        self.callables: dict[str, _Callable] = {}
        for nid in graph.order:
            node = graph.nodes[nid]
            if node.source or node.sink:
                continue
            self.callables[nid] = _Callable(node, registry.get(node.stage, node.impl), settings)
        self.constants: dict[str, dict[Key, Any]] = {}
        self.constant_stats: dict[str, NodeStats] = {}

    def compute_constants(self, failures: list[Failure]) -> None:
        for nid in self.graph.order:
            if self.graph.nodes[nid].constant and nid in self.callables:
                stats = self.constant_stats.setdefault(nid, NodeStats())
                self.constants[nid] = self._run_node(nid, [((), {})], stats, failures)

    def _run_node(self, nid: str, calls, stats: NodeStats, failures: list[Failure]) -> dict[Key, Any]:
        node = self.graph.nodes[nid]
        fn = self.callables[nid]
        out: dict[Key, Any] = {}
        for key, kwargs in calls:
            failed = next((v for v in kwargs.values() if isinstance(v, Failure)), None)
            okey = key + node.segments
            if failed is not None:
                stats.upstream_failed += 1
                out[okey] = Failure(nid, key_str(okey), f"upstream {failed.node!r} failed", upstream=True)
                continue
            t0 = time.perf_counter()
            try:
                result, messages = fn(key, kwargs)
                if inspect.isgenerator(result):
                    for i, item in enumerate(result):
                        seg = item.key if isinstance(item, Emit) and item.key is not None else str(i)
                        seg = seg if "=" in seg else f"{node.base}={seg}"
                        value = item.value if isinstance(item, Emit) else item
                        out[okey + (seg,)] = value
                else:
                    out[okey] = result
                stats.ok += 1
                for m in messages:
                    if m not in stats.warnings:
                        stats.warnings.append(m)
            except Exception as exc:  # noqa: BLE001 - a failure on one item is data
                inputs = ", ".join(f"{k}={describe_value(v)}" for k, v in kwargs.items())
                stage_id = f"{node.stage}:{node.impl}" + ("" if is_user_error(exc) else f" from {node.plugin}")
                msg = stage_failure_message(exc, node=nid, stage=stage_id, item=key_str(okey) if okey else None)
                detail = (f"inputs: {inputs}\n" if inputs else "") + traceback.format_exc()
                stats.failed += 1
                stats.first_error = stats.first_error or msg
                failures.append(Failure(nid, key_str(okey), msg, detail, exception=exc))
                out[okey] = failures[-1]
            finally:
                stats.seconds += time.perf_counter() - t0
        return out

    def bind(self, node: Node, results: dict[str, dict[Key, Any]]) -> list[tuple[Key, dict]]:
        """Every compatible combination of a node's inputs, with the merged lineage key."""
        combos: list[tuple[Key, dict]] = [((), {})]
        for iname, refs in node.inputs.items():
            candidates = []
            for ref in refs:
                for k, v in results.get(ref.node, {}).items():
                    if ref.attr is not None and not isinstance(v, Failure):
                        try:
                            v = _select(v, ref.attr)
                        except (KeyError, AttributeError) as exc:
                            v = Failure(ref.node, key_str(k), f"input {iname!r} of node {node.id!r}: {exc}")
                    candidates.append((k, v))
            new = []
            for key, kwargs in combos:
                for k, v in candidates:
                    merged = merge_keys(key, k)
                    if merged is not None:
                        new.append((merged, {**kwargs, iname: v}))
            combos = new
        return combos

    def process(self, key: Key, value: Any, source_id: str, on_node=None) -> tuple[dict[str, NodeStats], list[Failure], list, dict]:
        """Push one source item through the graph.

        Returns
        -------
        stats, failures, sink_calls, collected
            ``sink_calls`` is a list of ``(sink_node, key, kwargs)`` for the caller to deliver.
        """
        results: dict[str, dict[Key, Any]] = dict(self.constants)
        results[source_id] = {key: value}
        stats: dict[str, NodeStats] = {}
        failures: list[Failure] = []
        sink_calls = []
        collected: dict[str, dict[str, Any]] = {}
        for nid in self.graph.order:
            node = self.graph.nodes[nid]
            if node.source or node.constant:
                continue
            calls = self.bind(node, results)
            if node.sink:
                sink_calls.extend((nid, k, kw) for k, kw in calls)
                continue
            st = stats.setdefault(nid, NodeStats())
            if on_node is not None:
                on_node(nid)
            results[nid] = self._run_node(nid, calls, st, failures)
            if nid in self.settings.collect:
                collected[nid] = {key_str(k): v for k, v in results[nid].items() if not isinstance(v, Failure)}
        return stats, failures, sink_calls, collected

    def close(self) -> None:
        for c in self.callables.values():
            if c.instance is not None and hasattr(c.instance, "close") and not c.spec.is_sink:
                c.close()


class SinkSet:
    """The sink nodes of a run, set up once where the run started."""

    def __init__(self, graph: Graph, registry: StageRegistry, settings: RunSettings):
        self.graph = graph
        self.callables = {
            nid: _Callable(graph.nodes[nid], registry.get(graph.nodes[nid].stage, graph.nodes[nid].impl), settings)
            for nid in graph.order
            if graph.nodes[nid].sink
        }

    def deliver(self, calls, stats: dict[str, NodeStats], failures: list[Failure]) -> None:
        for nid, key, kwargs in calls:
            st = stats.setdefault(nid, NodeStats())
            failed = next((v for v in kwargs.values() if isinstance(v, Failure)), None)
            if failed is not None:
                st.upstream_failed += 1
                continue
            t0 = time.perf_counter()
            try:
                _, messages = self.callables[nid](key, kwargs)
                st.ok += 1
                st.warnings.extend(m for m in messages if m not in st.warnings)
            except Exception as exc:  # noqa: BLE001
                node = self.graph.nodes[nid]
                msg = stage_failure_message(exc, node=nid, stage=f"{node.stage}:{node.impl}", item=key_str(key),
                                            kind="sink")
                st.failed += 1
                st.first_error = st.first_error or msg
                failures.append(Failure(nid, key_str(key), msg, traceback.format_exc(), exception=exc))
            finally:
                st.seconds += time.perf_counter() - t0

    def close(self, stats: dict[str, NodeStats], failures: list[Failure]) -> dict[str, Any]:
        summaries = {}
        for nid, c in self.callables.items():
            st = stats.setdefault(nid, NodeStats())
            t0 = time.perf_counter()
            try:
                summaries[nid] = c.close()
            except Exception as exc:  # noqa: BLE001
                node = self.graph.nodes[nid]
                msg = stage_failure_message(exc, node=nid, stage=f"{node.stage}:{node.impl}, at the end of the run",
                                            kind="sink")
                st.failed += 1
                st.first_error = st.first_error or msg
                failures.append(Failure(nid, "", msg, traceback.format_exc(), exception=exc))
            finally:
                st.seconds += time.perf_counter() - t0
        return summaries


def iterate_source(graph: Graph, registry: StageRegistry, settings: RunSettings, stats: dict, failures: list,
                   items: Iterable | None = None):
    """Yield ``(key, value)`` from the graph's source node (or from *items*), one at a time.

    *items* replaces the source node's output (the Python API feeds in-memory meshes this way,
    through the very same graph).
    """
    sources = [n for n in graph.order if graph.nodes[n].source]
    if not sources:
        yield ("run",), None
        return
    sid = sources[0]
    node = graph.nodes[sid]
    st = stats.setdefault(sid, NodeStats())
    t0 = time.perf_counter()
    index = 0
    try:
        if items is None:
            fn = _Callable(node, registry.get(node.stage, node.impl), settings)
            produced = fn((), {})[0]
        else:
            produced = items
        iterator: Iterable = produced if isinstance(produced, Iterable) and not isinstance(produced, str | bytes | dict) else [produced]
        for item in iterator:
            value = item.value if isinstance(item, Emit) else item
            name = item.key if isinstance(item, Emit) and item.key is not None else f"item{index}"
            st.ok += 1
            st.seconds += time.perf_counter() - t0
            yield (str(name),) + node.segments, value
            index += 1
            t0 = time.perf_counter()
        st.seconds += time.perf_counter() - t0
    except Exception as exc:  # noqa: BLE001
        msg = stage_failure_message(exc, node=sid, stage=f"{node.stage}:{node.impl}, after {index} items",
                                    kind="source")
        st.failed += 1
        st.first_error = st.first_error or msg
        failures.append(Failure(sid, f"#{index}", msg, traceback.format_exc(), exception=exc))


class LocalExecutor:
    """Runs the graph in this process, one source item at a time."""

    name = "local"

    def run(self, graph: Graph, registry: StageRegistry, settings: RunSettings, *, progress=None,
            on_item=None, source_items: Iterable | None = None) -> RunResult:
        with single_threaded_kernels():
            return self._run(graph, registry, settings, progress=progress, on_item=on_item,
                             source_items=source_items)

    def _run(self, graph, registry, settings, *, progress, on_item, source_items) -> RunResult:
        from meshmark.flow.progress import NullProgress

        progress = progress or NullProgress()
        t_start = time.perf_counter()
        stats: dict[str, NodeStats] = {}
        failures: list[Failure] = []
        outputs: dict[str, dict[str, Any]] = {}
        items: list[dict] = []
        interrupted = False
        sinks = SinkSet(graph, registry, settings)
        processor = ItemProcessor(graph, registry, settings)
        processor.compute_constants(failures)
        for nid, st in processor.constant_stats.items():
            stats.setdefault(nid, NodeStats()).add(st)
        source_id = next((n for n in graph.order if graph.nodes[n].source), None)
        progress.start(graph)
        try:
            for key, value in iterate_source(graph, registry, settings, stats, failures, source_items):
                progress.item_started(key_str(key))
                t0 = time.perf_counter()
                item = key_str(key)
                st, fl, sink_calls, collected = processor.process(
                    key, value, source_id, on_node=lambda nid, item=item: progress.node_started(item, nid))
                sinks.deliver(sink_calls, st, fl)
                for nid, s in st.items():
                    stats.setdefault(nid, NodeStats()).add(s)
                failures.extend(fl)
                for nid, vals in collected.items():
                    outputs.setdefault(nid, {}).update(vals)
                record = {"item": key_str(key), "status": "failed" if fl else "ok",
                          "seconds": round(time.perf_counter() - t0, 6), "failures": [f.error for f in fl]}
                items.append(record)
                if on_item:
                    on_item(record)
                progress.item_done(key_str(key), record["status"])
                del value, collected, sink_calls
        except KeyboardInterrupt:
            interrupted = True
        finally:
            processor.close()
        summaries = {} if interrupted else sinks.close(stats, failures)
        progress.finish()
        return RunResult(graph, stats, failures, outputs, summaries, items, time.perf_counter() - t_start, interrupted)
