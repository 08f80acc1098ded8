"""The run folder: the resolved pipeline, a manifest (versions, params, timings) and item log."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata as md
import json
import os
import platform
import tempfile
from pathlib import Path

import yaml

DEPENDENCIES = ("numpy", "scipy", "libigl", "fast-simplification", "onnxruntime", "pluggy", "PyYAML",
                "matplotlib", "pillow", "torch", "dask", "distributed", "DracoPy")


def versions() -> dict[str, str]:
    out = {"meshmark": _version("meshmark"), "python": platform.python_version()}
    for name in DEPENDENCIES:
        v = _version(name)
        if v:
            out[name] = v
    return out


def _version(name: str) -> str | None:
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None


def default_run_dir(name: str, root: Path = Path("runs")) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{name}-{stamp}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = Path(f"{base}-{i}")
    return path


def atomic_write_text(path: Path, text: str) -> None:
    """Write *text* to *path* through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; run folders are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


class RunFolder:
    """Creates and fills a run folder: ``pipeline.yaml``, ``manifest.json``, ``items.jsonl``."""

    def __init__(self, path: Path, graph, *, plugins: dict, executor: str, argv: list[str] | None = None):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.graph = graph
        self.started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        self.manifest = {
            "pipeline": graph.name,
            "file": graph.file,
            "status": "running",
            "started": self.started,
            "executor": executor,
            "argv": graph.redacted(list(argv or [])),
            "params": graph.redacted(graph.params),
            "seed": graph.seed,
            "versions": versions(),
            "plugins": plugins,
        }
        atomic_write_text(self.path / "pipeline.yaml", yaml.safe_dump(_jsonable(graph.to_dict()), sort_keys=False))
        self._write_manifest()
        self._items = open(self.path / "items.jsonl", "a", encoding="utf-8")  # noqa: SIM115

    def _write_manifest(self):
        atomic_write_text(self.path / "manifest.json", json.dumps(_jsonable(self.manifest), indent=2) + "\n")

    def item_done(self, record: dict) -> None:
        self._items.write(json.dumps(self.graph.redacted(_jsonable(record))) + "\n")
        self._items.flush()

    def finish(self, result) -> None:
        self._items.close()
        self.manifest.update(
            status="interrupted" if result.interrupted else ("ok" if result.ok else "failed"),
            finished=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            seconds=round(result.seconds, 3),
            items=len(result.items),
            items_failed=sum(1 for i in result.items if i["status"] != "ok"),
            nodes={
                nid: {"ok": s.ok, "failed": s.failed, "upstream_failed": s.upstream_failed,
                      "seconds": round(s.seconds, 6), "first_error": s.first_error, "warnings": s.warnings}
                for nid, s in result.stats.items()
            },
            failures=[{"node": f.node, "item": f.key, "error": f.error} for f in result.failures[:200]],
            sinks=result.sink_summaries,
        )
        self.manifest = self.graph.redacted(_jsonable(self.manifest))
        self._write_manifest()


def _jsonable(value):
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist() if value.size <= 64 else f"ndarray{value.shape}"
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return repr(value)
