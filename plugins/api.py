"""meshmark's Python API: embed, extract and inspect on files or (V, F) arrays.

Each function runs the same shipped pipeline as the command line (``pipelines/embed.yaml``,
``extract.yaml``, ``inspect.yaml``); in-memory meshes are fed in place of the pipeline's source.

Example
-------
>>> from meshmark.plugins import api
>>> V, F = api.synthetic_mesh()
>>> marked = api.embed((V, F), key="my secret", message="(c) ACME 2026")
>>> found = api.extract((marked.mesh.V, marked.mesh.F), marked.record, key="my secret")
>>> found.detected, found.message
(True, '(c) ACME 2026')
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from meshmark.flow import Emit
from meshmark.flow.errors import MeshmarkError
from meshmark.flow.execute import run_pipeline
from meshmark.plugins.mesh import Mesh

__all__ = ["embed", "extract", "inspect", "synthetic_mesh", "StageFailed"]


class StageFailed(MeshmarkError):
    """A stage of the pipeline behind an API call raised; the message names the stage and cause."""


def synthetic_mesh(level: int = 5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """meshmark's built-in test shape (closed, genus 0, detail at several scales)."""
    from meshmark.plugins.io.synthetic import synthetic_shape

    return synthetic_shape(level=level, seed=seed)


def _as_source(mesh) -> tuple[dict, list | None]:
    """Pipeline param for a file, or the in-memory item for arrays / a Mesh."""
    if isinstance(mesh, str | os.PathLike):
        return {"path": str(mesh)}, None
    if isinstance(mesh, Mesh):
        return {"path": "memory"}, [Emit(mesh, key=mesh.name)]
    if isinstance(mesh, tuple) and len(mesh) == 2:
        m = Mesh(mesh[0], mesh[1], name="mesh")
        return {"path": "memory"}, [Emit(m, key=m.name)]
    raise ValueError(f"mesh must be a file path, a Mesh or a (V, F) tuple, got {type(mesh).__name__}")


def _run(pipeline: str, params: dict, *, items, collect, out=None, allowed=(), force=False, quiet=True):
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="meshmark-")
        out = Path(tmp.name) / "run"
    try:
        result, run_dir = run_pipeline(pipeline, overrides=params, out=out, collect=collect, source_items=items,
                                       allowed_outputs=tuple(allowed), force=force, quiet=quiet)
        failures = [f for f in result.failures if not f.upstream]
        if failures:
            exc = failures[0].exception
            if isinstance(exc, ValueError | OSError):
                raise exc  # the user's error (wrong key, bad mesh, over capacity ...) as itself
            raise StageFailed(failures[0].error) from exc
        outputs = {n: next(iter(result.outputs.get(n, {}).values()), None) for n in collect}
        return outputs, run_dir
    finally:
        if tmp is not None:
            tmp.cleanup()


def _marked_name(path: Path) -> Path:
    """``bunny.obj`` -> ``bunny-marked.obj``, ``scan.ply.gz`` -> ``scan-marked.ply.gz`` (the input's own format)."""
    name = path.name
    suffixes = "".join(path.suffixes[-2:]) if path.suffix.lower() == ".gz" else path.suffix
    return path.with_name(name[: len(name) - len(suffixes)] + "-marked" + suffixes)


def embed(
    mesh,
    *,
    key: str,
    message: str | None = None,
    image: str | None = None,
    bits: str | None = None,
    output: str | os.PathLike | None = None,
    record: str | os.PathLike | None = None,
    target_rms: float = 3e-4,
    ecc: str = "auto",
    force: bool = False,
    params: dict | None = None,
    out: str | os.PathLike | None = None,
):
    """Embed a keyed watermark.

    Parameters
    ----------
    mesh : path, Mesh or (V, F)
        The mesh to mark.
    key : str
        The secret key (never written anywhere).
    message, image, bits : str, optional
        The payload: a text, an image file, or a ``"0101..."`` string (default: the built-in logo).
    output, record : path, optional
        Where to write the marked mesh and its record (default: not written, for arrays; for a
        file input the output defaults to ``<stem>-marked<its own extension>`` beside it: the same file
        with only the positions changed).
    target_rms : float
        Distortion budget: area-weighted RMS displacement relative to the bbox diagonal.
    ecc : {"auto", "none", "conv", "conv+rep"}
    force : bool
        Overwrite existing outputs.
    params : dict, optional
        Further ``embed.yaml`` params (``parameterizer``, ``wavelet``, ``levels`` ...).

    Returns
    -------
    plugins.watermark.embed.Marked
        ``.mesh`` (the marked mesh, the input's vertex order and faces), ``.record``, ``.report``.
    """
    if not key:
        raise ValueError("a non-empty key is required")
    src, items = _as_source(mesh)
    p = {"key": key, "message": message or "", "image": str(image or ""), "bits": bits or "",
         "target_rms": float(target_rms), "ecc": ecc}
    p.update(params or {})
    allowed = []
    if items is None:
        p["input"] = src["path"]
        output = output or _marked_name(Path(src["path"]))
        record = record or Path(output).with_suffix(".mmrec")
    if output is not None:
        p["output"] = str(Path(output).resolve())
        allowed.append(Path(output))
    if record is not None:
        p["record"] = str(Path(record).resolve())
        allowed.append(Path(record))
    if items is not None:
        p["input"] = "memory"  # the source is fed in memory; outputs default into the run folder
    from meshmark.flow.files import remove_stale_temporaries
    from meshmark.plugins.watermark.stages import check_pair_outputs

    # every output checked before any work: extension, folders, the input, existing files without force
    check_pair_outputs(output, record, force=force, inputs=() if items is not None else (src["path"],))
    for target in (output, record):  # what an earlier embed of the same files left when it was killed
        if target is not None:
            remove_stale_temporaries(Path(target).parent, name=Path(target).name)
    outputs, _ = _run("embed", p, items=items, collect=("record",), out=out, allowed=allowed, force=force)
    return outputs["record"]


def extract(suspect, record, *, key: str, threshold: float = 1e-6, affine: bool = True,
            out: str | os.PathLike | None = None):
    """Extract the watermark of *key* from a suspect mesh.

    Parameters
    ----------
    suspect : path, Mesh or (V, F)
    record : path or WatermarkRecord
        The record written at embedding (or the in-memory ``Marked.record``).
    key : str
    threshold : float
        Detection threshold on the p-value (default 1e-6).

    Returns
    -------
    plugins.watermark.extract.Extraction
        ``.detected``, ``.p_value``, ``.payload``, ``.message``, ``.bit_string()``, ``.summary()``.
    """
    from meshmark.plugins.watermark import record as R
    from meshmark.plugins.watermark.embed import WatermarkRecord

    if not key:
        raise ValueError("a non-empty key is required")
    src, items = _as_source(suspect)
    with tempfile.TemporaryDirectory(prefix="meshmark-rec-") as tmp:
        if isinstance(record, WatermarkRecord):
            path = Path(tmp) / "record.mmrec"
            R.write_record(path, record.header, record.arrays, key, salt=record.salt)
            record = path
        p = {"suspect": src["path"] if items is None else "memory", "record": str(record), "key": key,
             "threshold": float(threshold), "affine": bool(affine)}
        outputs, _ = _run("extract", p, items=items, collect=("extract",), out=out)
    return outputs["extract"]


def inspect(mesh) -> dict:
    """Topology, repairs, parameterization diagnostics and sampling level of a mesh (no marking)."""
    src, items = _as_source(mesh)
    p = {"input": src["path"] if items is None else "memory"}
    outputs, _ = _run("inspect", p, items=items, collect=("inspect",))
    return outputs["inspect"]
