"""Run a pipeline by file or name: the one entry point behind the CLI and the Python API."""

from __future__ import annotations

import sys
from pathlib import Path

from meshmark.flow.config import load_pipeline
from meshmark.flow.errors import MeshmarkError, did_you_mean
from meshmark.flow.graph import Graph
from meshmark.flow.plugins import PluginSet, load_plugins
from meshmark.flow.progress import make_progress
from meshmark.flow.rundir import RunFolder, default_run_dir
from meshmark.flow.runner import LocalExecutor, RunResult, RunSettings

__all__ = ["resolve_pipeline", "build_graph", "run_pipeline", "executors"]


def executors() -> dict:
    """Executor names and factories (the distributed one is imported only when asked for)."""

    def dask_factory(**kw):
        try:
            from meshmark.flow.dask_executor import DaskExecutor
        except ImportError as exc:  # pragma: no cover - depends on the extra
            raise MeshmarkError(
                f"the dask executor needs the 'distributed' extra: pip install 'meshmark[distributed]' ({exc})"
            ) from exc
        return DaskExecutor(**kw)

    return {"local": lambda **kw: LocalExecutor(), "dask": dask_factory}


def resolve_pipeline(name_or_path: str | Path, plugins: PluginSet) -> Path:
    """A pipeline file path, or the shipped/plugin pipeline called *name_or_path*."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise MeshmarkError(f"pipeline file {str(p)!r} not found")
        return p
    found = {}
    for d in plugins.pipeline_dirs():
        for f in sorted(Path(d).glob("*.yaml")):
            found.setdefault(f.stem, f)
    if str(name_or_path) in found:
        return found[str(name_or_path)]
    raise MeshmarkError(
        f"no pipeline named {str(name_or_path)!r}{did_you_mean(name_or_path, found)}; "
        f"shipped pipelines: {', '.join(sorted(found)) or '(none)'}"
    )


def build_graph(pipeline: str | Path, plugins: PluginSet, overrides: dict | None = None) -> Graph:
    return load_pipeline(resolve_pipeline(pipeline, plugins), plugins.registry, overrides=overrides)


def run_pipeline(
    pipeline: str | Path,
    *,
    overrides: dict | None = None,
    out: str | Path | None = None,
    executor: str = "local",
    executor_options: dict | None = None,
    quiet: bool = True,
    collect: tuple[str, ...] = (),
    allowed_outputs: tuple[Path, ...] = (),
    force: bool = False,
    plugins: PluginSet | None = None,
    argv: list[str] | None = None,
    source_items=None,
) -> tuple[RunResult, Path]:
    """Validate and run a pipeline; returns the result and the run folder.

    Parameters
    ----------
    pipeline : str or Path
        A YAML file or the name of a shipped pipeline (``"paper"``).
    overrides : dict, optional
        Pipeline params (``--set``).
    out : path, optional
        Run folder (default ``runs/<name>-<timestamp>``).
    collect : tuple of str
        Node ids whose per-item outputs are kept in ``result.outputs`` (the Python API uses this).
    source_items : iterable, optional
        Items (or :class:`flow.Emit`) fed in place of the source node's output.
    allowed_outputs : tuple of Path
        Files outside the run folder that stages may write (outputs named on the command line).
    """
    plugins = plugins or load_plugins()
    path = resolve_pipeline(pipeline, plugins)
    graph = load_pipeline(path, plugins.registry, overrides=overrides)
    makers = executors()
    if executor not in makers:
        raise MeshmarkError(f"unknown executor {executor!r}{did_you_mean(executor, makers)}; choices: {', '.join(makers)}")
    runner = makers[executor](**(executor_options or {}))
    run_dir = Path(out) if out else default_run_dir(graph.name)
    folder = RunFolder(
        run_dir, graph, executor=executor, argv=argv,
        plugins={n: {"distribution": i.distribution, "version": i.version} for n, i in plugins.infos.items()},
    )
    settings = RunSettings(
        run_dir=run_dir.resolve(), seed=graph.seed, allowed_outputs=tuple(Path(a).resolve() for a in allowed_outputs),
        force=force, pipeline_dir=path.resolve().parent, collect=frozenset(collect),
    )
    progress = make_progress(quiet, sys.stderr)
    kwargs = {"source_items": source_items} if source_items is not None else {}
    result = runner.run(graph, plugins.registry, settings, progress=progress, on_item=folder.item_done, **kwargs)
    for f in result.failures:
        f.error = graph.redacted(f.error)
        f.detail = graph.redacted(f.detail)
    folder.finish(result)
    return result, run_dir
