"""The run folder: the resolved pipeline, a manifest (versions, params, timings) and item log."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata as md
import json
import os
import platform
import re
from pathlib import Path

import yaml
from meshmark.flow.errors import MeshmarkError
from meshmark.flow.files import HOST_TAG, process_alive, remove_stale_temporaries, write_file
from meshmark.flow.redact import redact_argv

DEPENDENCIES = ("numpy", "scipy", "libigl", "fast-simplification", "onnxruntime", "pluggy", "PyYAML",
                "matplotlib", "pillow", "torch", "dask", "distributed", "DracoPy")


def versions() -> dict[str, str]:
    out = {"meshmark": _version("meshmark"), "python": platform.python_version()}
    for name in DEPENDENCIES:
        v = _version(name)
        if v:
            out[name] = v
    return out


_VERSION_FIELD = re.compile(r"^Version:[ \t]*(\S+)", re.MULTILINE)


def _version(name: str) -> str | None:
    """The installed version of distribution *name*, or None.

    Read from the ``Version:`` field of its metadata file: ``importlib.metadata.version`` parses the whole
    file as an e-mail message first (long descriptions included), 55 ms for these thirteen, a tenth of a
    whole ``meshmark extract``. The header fields precede the description, so the first match is the field.
    """
    try:
        dist = md.distribution(name)
    except md.PackageNotFoundError:
        return None
    found = _VERSION_FIELD.search(dist.read_text("METADATA") or dist.read_text("PKG-INFO") or "")
    return found.group(1) if found else dist.version


def default_run_dir(name: str, root: Path = Path("runs")) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{name}-{stamp}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = Path(f"{base}-{i}")
    return path


def atomic_write_text(path: Path, text: str) -> None:
    """Write *text* to *path* atomically; the run folder's own files (manifest, pipeline) are always replaced."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_file(path, text, force=True)


PREVIOUS_MANIFEST = "previous-manifest.json"


def recover_interrupted(path: Path) -> dict | None:
    """Clean up after an earlier run of the folder *path* that was killed (``kill -9``, power loss).

    Its stale temporary files are removed, and a manifest it left at ``"running"`` is marked
    ``"interrupted"`` and kept as ``previous-manifest.json``.

    Returns
    -------
    dict or None
        What was found (``status``, ``started``, ``stale_temporaries_removed``), or None when nothing was.

    Raises
    ------
    MeshmarkError
        The manifest says ``"running"`` and its process is still running: two runs would mix their files.
    """
    path = Path(path)
    try:
        old = json.loads((path / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        old = None
    running = isinstance(old, dict) and old.get("status") == "running"
    proc = old.get("process") if running and isinstance(old.get("process"), dict) else {}
    pid = proc.get("pid")
    if (running and proc.get("host") == HOST_TAG and isinstance(pid, int) and pid != os.getpid()
            and process_alive(pid)):
        raise MeshmarkError(f"run folder {str(path)!r} is in use by a run still going (process {pid}, started "
                            f"{old.get('started')}); choose another --out")
    removed = remove_stale_temporaries(path, recursive=True)
    if not running and not removed:
        return None
    found = {"stale_temporaries_removed": len(removed)}
    if running:
        old["status"] = "interrupted"
        old["interrupted_found"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        atomic_write_text(path / PREVIOUS_MANIFEST, json.dumps(old, indent=2) + "\n")
        found.update(status="interrupted", pipeline=old.get("pipeline"), started=old.get("started"),
                     manifest=PREVIOUS_MANIFEST)
    return found


class RunFolder:
    """Creates and fills a run folder: ``pipeline.yaml``, ``manifest.json``, ``items.jsonl``."""

    def __init__(self, path: Path, graph, *, plugins: dict, executor: str, argv: list[str] | None = None):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        previous = recover_interrupted(self.path)
        self.graph = graph
        self.started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        self.manifest = {
            "pipeline": graph.name,
            "file": graph.file,
            "status": "running",
            "started": self.started,
            "executor": executor,
            "argv": redact_argv(argv or [], graph.secrets),  # secrets by place: --key V, --set key=V
            "params": graph.redacted_params(),
            "seed": graph.seed,
            "versions": versions(),
            "plugins": plugins,
            "process": {"pid": os.getpid(), "host": HOST_TAG},
        }
        if previous:
            self.manifest["previous_run"] = previous
        atomic_write_text(self.path / "pipeline.yaml", yaml.safe_dump(_jsonable(graph.to_dict()), sort_keys=False))
        self._write_manifest()
        self._items = open(self.path / "items.jsonl", "a", encoding="utf-8")  # noqa: SIM115

    def _write_manifest(self):
        atomic_write_text(self.path / "manifest.json", json.dumps(_jsonable(self.manifest), indent=2) + "\n")

    def item_done(self, record: dict) -> None:
        record = _jsonable(record)
        if "failures" in record:  # free text: secrets redacted by whole token; the other fields carry none
            record["failures"] = self.graph.redacted(record["failures"])
        self._items.write(json.dumps(record) + "\n")
        self._items.flush()

    def finish(self, result) -> None:
        self._items.close()
        text = self.graph.redacted  # free text (errors, warnings, summaries): secrets redacted by whole token
        self.manifest.update(
            status="interrupted" if result.interrupted else ("ok" if result.ok else "failed"),
            finished=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            seconds=round(result.seconds, 3),
            items=len(result.items),
            items_failed=sum(1 for i in result.items if i["status"] != "ok"),
            nodes={
                nid: {"ok": s.ok, "failed": s.failed, "upstream_failed": s.upstream_failed,
                      "seconds": round(s.seconds, 6), "first_error": text(s.first_error),
                      "warnings": text(_jsonable(s.warnings))}
                for nid, s in result.stats.items()
            },
            failures=[{"node": f.node, "item": f.key, "error": text(f.error)} for f in result.failures[:200]],
            sinks=text(_jsonable(result.sink_summaries)),
        )
        self.manifest = _jsonable(self.manifest)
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
