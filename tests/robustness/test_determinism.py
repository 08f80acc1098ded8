"""Determinism: the same input, key and parameters give byte-identical marked meshes and records across
runs, processes, BLAS/OpenMP thread counts and executors."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from meshmark.plugins.io import write_mesh

from tests.robustness.helpers import KEY, ROOT, cli, sphere


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("det") / "shape.obj"
    V, F = sphere(3)
    write_mesh(p, V, F)
    return p


def _cli_embed(source: Path, out_dir: Path, env=None) -> tuple[bytes, bytes]:
    out_dir.mkdir(parents=True, exist_ok=True)
    proc = cli("embed", source, "-o", out_dir / "m.ply", "--key", KEY, "--message", "hi", env=env)
    assert proc.returncode == 0, proc.stderr
    return (out_dir / "m.ply").read_bytes(), (out_dir / "m.mmrec").read_bytes()


def test_same_process_twice_is_byte_identical(source, tmp_path):
    from meshmark.plugins import api

    outs = []
    for i in range(2):
        d = tmp_path / str(i)
        d.mkdir()
        api.embed(source, key=KEY, message="hi", output=d / "m.ply", record=d / "m.mmrec")
        outs.append(((d / "m.ply").read_bytes(), (d / "m.mmrec").read_bytes()))
    assert outs[0][0] == outs[1][0], "marked meshes differ between two runs"
    assert outs[0][1] == outs[1][1], "records differ between two runs"


def test_two_processes_and_thread_counts_are_byte_identical(source, tmp_path):
    one = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    two = {"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
    a = _cli_embed(source, tmp_path / "a", env=one)
    b = _cli_embed(source, tmp_path / "b", env=one)
    c = _cli_embed(source, tmp_path / "c", env=two)
    assert a == b, "two processes with the same settings differ"
    assert a[0] == c[0], "the marked mesh depends on the thread count"
    assert a[1] == c[1], "the record depends on the thread count"


def test_api_and_cli_agree(source, tmp_path):
    from meshmark.plugins import api

    api.embed(source, key=KEY, message="hi", output=tmp_path / "api.ply", record=tmp_path / "api.mmrec")
    mesh, rec = _cli_embed(source, tmp_path / "cli")
    assert (tmp_path / "api.ply").read_bytes() == mesh
    assert (tmp_path / "api.mmrec").read_bytes() == rec


def _run_embed(source: Path, out: Path, *extra: str) -> dict[str, bytes]:
    proc = cli("run", "embed", "--set", f"key={KEY}", "--set", f"input={source}", "--set", "message=hi",
               "--out", out, *extra, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return {p.name: p.read_bytes() for p in out.iterdir() if p.suffix in (".ply", ".mmrec")}


@pytest.mark.slow
def test_local_and_dask_executors_are_byte_identical(source, tmp_path):
    if importlib.util.find_spec("distributed") is None:
        pytest.skip("dask.distributed is not installed (extra 'distributed')")
    if not (ROOT / "flow" / "dask_executor.py").exists():
        pytest.skip("flow/dask_executor.py is not there yet")
    local = _run_embed(source, tmp_path / "local")
    dask = _run_embed(source, tmp_path / "dask", "--executor", "dask", "--workers", "2")
    assert set(local) == {"shape-marked.ply", "shape.mmrec"}, sorted(local)
    assert local == dask, "the dask executor's outputs differ from the local executor's"
    assert json.loads((tmp_path / "dask" / "manifest.json").read_text())["executor"] == "dask"
