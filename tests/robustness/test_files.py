"""Files: inputs are never modified or overwritten, outputs are atomic, an interrupted run leaves a
run folder of complete files that says what finished."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from meshmark.flow import StageContext, files
from meshmark.plugins.io import read_mesh, write_mesh

from tests.robustness.helpers import KEY, ROOT, assert_clean_error, cli, sphere


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.fixture
def source(tmp_path) -> Path:
    p = tmp_path / "in.ply"
    V, F = sphere(3)
    write_mesh(p, V, F)
    return p


def _no_temporaries(folder: Path) -> None:
    left = [p for p in folder.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".")]
    assert not left, f"temporary files left behind: {left}"


def test_embed_output_equal_to_input_is_refused(source, tmp_path):
    before = _digest(source)
    for out in (source, tmp_path / "." / source.name, Path(os.path.relpath(source, ROOT))):
        assert_clean_error(cli("embed", source, "-o", out, "--key", KEY, "--message", "hi", "--force"),
                           "refusing to overwrite the input", code=2)
    assert_clean_error(cli("embed", source, "-o", tmp_path / "o.ply", "--record", source, "--key", KEY,
                           "--message", "hi", "--force"), "refusing to overwrite the input", code=2)
    link = tmp_path / "link.ply"
    link.symlink_to(source)
    assert_clean_error(cli("embed", source, "-o", link, "--key", KEY, "--message", "hi", "--force"),
                       "refusing", code=2)
    assert _digest(source) == before
    _no_temporaries(tmp_path)


def test_embed_over_a_hard_link_of_the_input_is_refused_even_with_force(source, tmp_path):
    before = _digest(source)
    alias = tmp_path / "alias.ply"
    os.link(source, alias)
    proc = cli("embed", source, "-o", alias, "--key", KEY, "--message", "hi", "--force")
    assert_clean_error(proc, "input", code=2)
    assert _digest(source) == before


def test_embed_never_overwrites_an_existing_output_without_force(source, tmp_path):
    out = tmp_path / "o.ply"
    out.write_bytes(b"precious")
    assert_clean_error(cli("embed", source, "-o", out, "--key", KEY, "--message", "hi"), "exist", code=2)
    assert out.read_bytes() == b"precious"
    _no_temporaries(tmp_path)


def test_refused_embed_leaves_no_record_behind(source, tmp_path):
    out = tmp_path / "o.ply"
    out.write_bytes(b"precious")
    assert cli("embed", source, "-o", out, "--key", KEY, "--message", "hi").returncode == 2
    assert not (tmp_path / "o.mmrec").exists()


def test_io_write_never_overwrites_the_mesh_input(source, tmp_path):
    from meshmark.flow import StageContext
    from meshmark.plugins.io.stages import write
    from meshmark.plugins.mesh import Mesh

    V, F, _ = read_mesh(source)
    mesh = Mesh(V + 1.0, F, name="in", path=str(source))
    before = _digest(source)
    ctx = StageContext(node="write", run_dir=tmp_path, force=True)
    with pytest.raises(FileExistsError, match="input of this run"):
        write(mesh, path="{name}.ply", context=ctx)
    assert _digest(source) == before
    _no_temporaries(tmp_path)
    # and never outside the run folder, even when asked
    with pytest.raises(PermissionError, match="run folder"):
        write(mesh, path=str(tmp_path.parent / "elsewhere.ply"), context=ctx)


def test_pipeline_writing_an_existing_file_needs_force(source, tmp_path):
    out = tmp_path / "run"
    args = ("run", "embed", "--set", f"key={KEY}", "--set", f"input={source}", "--set", "message=hi", "--out", out)
    assert cli(*args).returncode == 0
    marked = out / "in-marked.ply"
    first = _digest(marked)
    again = cli(*args)
    assert_clean_error(again, "exists", "force")
    assert _digest(marked) == first
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"
    assert cli(*args, "--force").returncode == 0
    _no_temporaries(out)


def test_failed_writes_leave_no_partial_or_temporary_file(tmp_path):
    from meshmark.plugins.compress.mmz import compress_file
    from meshmark.plugins.watermark.record import write_record

    V, F = sphere(2)
    with pytest.raises(ValueError, match="float32"):
        write_mesh(tmp_path / "huge.stl", V * 1e39, F)  # fails while writing
    assert not (tmp_path / "huge.stl").exists()
    with pytest.raises(ValueError):
        write_record(tmp_path / "r.mmrec", {"x": float("nan")}, {"a": np.zeros(3)}, KEY)
    with pytest.raises(ValueError):
        write_record(tmp_path / "r.mmrec", {}, {"a": np.array(["text"])}, KEY)
    (tmp_path / "bad.obj").write_bytes(b"v 0 0 0\n")
    with pytest.raises(ValueError):
        compress_file(tmp_path / "bad.obj", tmp_path / "bad.mmz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.obj"]


def test_failed_embed_leaves_nothing(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert_clean_error(cli("embed", bad, "-o", out_dir / "o.ply", "--key", KEY, "--message", "hi"), code=2)
    assert list(out_dir.iterdir()) == []


def _check_complete(folder: Path) -> list[str]:
    """Every file in the run folder parses completely; returns their names."""
    names = []
    for p in sorted(folder.rglob("*")):
        if p.is_dir():
            continue
        names.append(str(p.relative_to(folder)))
        if p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".jsonl":
            for line in p.read_text().splitlines():
                json.loads(line)
        elif p.suffix in (".yaml", ".yml"):
            yaml.safe_load(p.read_text())
        elif p.suffix in (".ply", ".obj", ".off", ".stl"):
            read_mesh(p)
        elif p.suffix == ".mmrec":
            from meshmark.plugins.watermark.record import read_record

            read_record(p)
        elif p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.read_bytes()[-8:-4] == b"IEND"
    return names


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["local", "dask"])
def test_interrupted_run_leaves_complete_files_and_says_what_finished(tmp_path, executor):
    if executor == "dask":
        pytest.importorskip("distributed")
    out = tmp_path / "run"
    extra = ["--executor", "dask", "--workers", "2"] if executor == "dask" else []
    proc = subprocess.Popen([sys.executable, "-m", "meshmark.flow.cli", "run", "paper", "--set", "models=[synthetic:5]",
                             "--out", str(out), *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + 60
        while not (out / "manifest.json").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        # in the middle of the item (a local cluster first takes a few seconds to start its workers)
        time.sleep(2.0 if executor == "local" else 8.0)
        assert proc.poll() is None, "the run finished before it could be interrupted; use a larger model"
        workers = _descendants(proc.pid)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode in (130, 1, 2) and proc.returncode != 0, (proc.returncode, stderr[-2000:])
    assert "Traceback" not in stderr, stderr[-3000:]
    names = _check_complete(out)
    assert "manifest.json" in names and "items.jsonl" in names
    assert not [n for n in names if n.endswith(".tmp") or Path(n).name.startswith(".")], names
    manifest = json.loads((out / "manifest.json").read_text())
    finished = [json.loads(x) for x in (out / "items.jsonl").read_text().splitlines()]
    assert manifest["status"] == "interrupted", manifest["status"]
    assert manifest["items"] == len(finished)
    assert "report.md" not in names, "a report was written for an interrupted run"
    if executor == "dask":  # the local cluster's worker processes went with it
        assert workers, "no worker processes seen: the run did not use a local cluster"
        deadline = time.monotonic() + 15
        while _alive(workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _alive(workers), _alive(workers)


def _default_sigint() -> None:
    """In the child, before exec: SIGINT back to its default. A test run started in the background
    of a non-interactive shell inherits SIGINT ignored, and Python then never raises
    KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _descendants(pid: int) -> set[int]:
    """All processes below ``pid`` (a local cluster's nannies and workers)."""
    parent = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent[int(stat.parent.name)] = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


def _alive(pids: set[int]) -> list[int]:
    """The ones still running (zombies count as gone)."""
    alive = []
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(p)
    return alive


def test_record_write_failing_midway_leaves_nothing(tmp_path, monkeypatch):
    import meshmark.flow.files as files
    import meshmark.plugins.watermark.record as R

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="No space"):
        R.write_record(tmp_path / "r.mmrec", {"a": 1}, {"x": np.arange(5)}, KEY)
    assert list(tmp_path.iterdir()) == []


def test_mesh_write_failing_midway_leaves_nothing(tmp_path):
    from meshmark.plugins.io.common import atomic_write

    def write(fh):
        fh.write(b"half of it")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        atomic_write(tmp_path / "m.ply", write)
    (tmp_path / "old.ply").write_bytes(b"old")
    with pytest.raises(OSError):
        atomic_write(tmp_path / "old.ply", write, force=True)
    assert (tmp_path / "old.ply").read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.ply"]


def test_two_builtin_shapes_do_not_collide(tmp_path):
    """Two `synthetic:LEVEL` entries are two items with distinct lineage keys (and files)."""
    p = tmp_path / "two.yaml"
    p.write_text("pipeline: two\nnodes:\n"
                 "  source: {stage: io.read, params: {paths: ['synthetic:2', 'synthetic:3']}}\n"
                 "  write: {stage: io.write, inputs: {mesh: source}, params: {path: '{key}.ply'}}\n")
    proc = cli("run", p, "--out", tmp_path / "run")
    assert proc.returncode == 0, proc.stderr
    items = [json.loads(x)["item"] for x in (tmp_path / "run" / "items.jsonl").read_text().splitlines()]
    assert len(set(items)) == 2, items
    sizes = sorted(len(read_mesh(f)[0]) for f in (tmp_path / "run").glob("*.ply"))
    assert sizes == [162, 642]


# ------------------------------------------------------------------------- outputs checked first, pairs, inputs
def _only(folder: Path, *names: str) -> None:
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)


def test_embed_refuses_an_unknown_extension_before_writing_the_record(source, tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    proc = cli("embed", source, "-o", out_dir / "fresh.xyz", "--key", KEY, "--message", "hi")
    assert_clean_error(proc, "fresh.xyz", ".ply", code=2)
    _only(out_dir)


def test_embed_refuses_a_missing_output_folder_before_writing_anything(source, tmp_path):
    proc = cli("embed", source, "-o", tmp_path / "missing" / "o.ply", "--key", KEY, "--message", "hi")
    assert_clean_error(proc, "missing", "does not exist", code=2)
    from meshmark.plugins import api

    with pytest.raises(FileNotFoundError, match="does not exist"):
        api.embed(source, key=KEY, message="hi", output=tmp_path / "o.ply", record=tmp_path / "missing" / "o.mmrec")
    _only(tmp_path, "in.ply")
    with pytest.raises(ValueError, match="two outputs"):
        api.embed(source, key=KEY, message="hi", output=tmp_path / "o.ply", record=tmp_path / "o.ply")
    _only(tmp_path, "in.ply")


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes through file modes; tests/test_files_writer.py simulates the read-only case")
def test_embed_refuses_a_read_only_target_before_writing_the_record(source, tmp_path):
    out = tmp_path / "o.ply"
    out.write_bytes(b"precious")
    out.chmod(0o444)
    assert_clean_error(cli("embed", source, "-o", out, "--key", KEY, "--message", "hi", "--force"), "read-only", code=2)
    assert out.read_bytes() == b"precious" and not (tmp_path / "o.mmrec").exists()


@pytest.fixture(scope="module")
def marked_sphere():
    from meshmark.plugins import api

    return api.embed(sphere(3), key=KEY, message="hi")


def test_mesh_and_record_are_written_as_a_pair_both_or_neither(marked_sphere, tmp_path):
    from meshmark.plugins.watermark.stages import write_record

    ctx = StageContext(node="record", run_dir=tmp_path)
    broken = dataclasses.replace(marked_sphere, mesh=marked_sphere.mesh.replace(V=marked_sphere.mesh.V * 1e39))
    with pytest.raises(ValueError, match="float32"):  # the STL writer fails half-way: no record either
        write_record(broken, path="r.mmrec", mesh_path="m.stl", key=KEY, context=ctx)
    _only(tmp_path)
    (tmp_path / "r.mmrec").write_bytes(b"old")
    with pytest.raises(FileExistsError, match="r.mmrec"):  # the record may not be replaced: no mesh either
        write_record(marked_sphere, path="r.mmrec", mesh_path="m.ply", key=KEY, context=ctx)
    _only(tmp_path, "r.mmrec")
    with pytest.raises(ValueError, match="unknown extension"):
        write_record(marked_sphere, path="s.mmrec", mesh_path="m.xyz", key=KEY, context=ctx)
    _only(tmp_path, "r.mmrec")
    out = write_record(marked_sphere, path="s.mmrec", mesh_path="sub/m.ply", key=KEY, context=ctx)
    assert out.report["record"] == str(tmp_path / "s.mmrec") and out.report["output"] == str(tmp_path / "sub" / "m.ply")
    assert np.array_equal(read_mesh(tmp_path / "sub" / "m.ply")[0], marked_sphere.mesh.V)
    _no_temporaries(tmp_path)


def _pipeline(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.yaml"
    p.write_text(text)
    return p


def _run(pipeline: Path, out: Path, *, force: bool = False) -> list[str]:
    """Run in this process; the errors of the failed stages."""
    from meshmark.flow.execute import run_pipeline

    result, _ = run_pipeline(pipeline, out=out, force=force)
    return [f.error for f in result.failures if not f.upstream]


@pytest.mark.parametrize("executor", ["local", pytest.param("dask", marks=pytest.mark.slow)])
def test_io_write_never_overwrites_a_later_input_of_the_run_even_with_force(tmp_path, executor):
    if executor == "dask":
        pytest.importorskip("distributed")
    run = tmp_path / "run"
    run.mkdir()
    for name, level in (("a", 2), ("b", 1)):  # different meshes: item a writing b.ply would change it
        write_mesh(run / f"{name}.ply", *sphere(level))
    before = _digest(run / "b.ply")
    p = _pipeline(tmp_path, "pipeline: two\nnodes:\n"
                            f"  source: {{stage: io.read, params: {{paths: ['{run}/a.ply', '{run}/b.ply']}}}}\n"
                            "  write: {stage: io.write, inputs: {mesh: source}, params: {path: 'b.ply'}}\n")
    if executor == "dask":  # workers know the inputs the source registered
        assert_clean_error(cli("run", p, "--out", run, "--force", "--executor", "dask", "--workers", "1"),
                           "input of this run")
    else:
        errors = _run(p, run, force=True)
        assert len(errors) == 2 and all("input of this run" in e for e in errors), errors
    assert _digest(run / "b.ply") == before
    _no_temporaries(run)


def test_compress_write_obeys_force_and_never_replaces_its_input(tmp_path):
    from meshmark.plugins.compress.mmz import compress_mesh

    run = tmp_path / "run"
    run.mkdir()
    V, F = sphere(2)
    (run / "in.mmz").write_bytes(compress_mesh(V, F, face_ratio=1.0)[0])
    before = _digest(run / "in.mmz")
    p = _pipeline(tmp_path, "pipeline: c\nnodes:\n"
                            f"  source: {{stage: io.read, params: {{paths: ['{run}/in.mmz']}}}}\n"
                            "  write: {stage: compress.write, inputs: {mesh: source}}\n")
    for force in (False, True):
        errors = _run(p, run, force=force)
        assert len(errors) == 1 and "input of this run" in errors[0], errors
        assert _digest(run / "in.mmz") == before
    q = _pipeline(tmp_path, "pipeline: c\nnodes:\n"
                            "  source: {stage: io.synthetic, params: {level: 2}}\n"
                            "  write: {stage: compress.write, inputs: {mesh: source}}\n")
    (run / "synthetic.mmz").write_bytes(b"old")
    errors = _run(q, run)
    assert len(errors) == 1 and "exists" in errors[0] and "--force" in errors[0], errors
    assert (run / "synthetic.mmz").read_bytes() == b"old"
    assert _run(q, run, force=True) == []
    assert (run / "synthetic.mmz").read_bytes()[:4] != b"old"
    _no_temporaries(run)


def test_compress_and_decompress_files_get_the_common_mode_and_spare_their_input(source, tmp_path):
    old = os.umask(0o022)
    try:
        out = tmp_path / "o.mmz"
        assert cli("compress", source, "-o", out).returncode == 0
        assert (out.stat().st_mode & 0o777) == 0o644
        from meshmark.plugins.compress.mmz import compress_file, decompress_file

        before, original = _digest(out), _digest(source)
        with pytest.raises(FileExistsError, match="input"):
            decompress_file(out, out, force=True)
        with pytest.raises(FileExistsError, match="input"):
            compress_file(source, source, force=True)
        assert _digest(out) == before and _digest(source) == original
        decompress_file(out, tmp_path / "back.ply")
        assert (tmp_path / "back.ply").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(old)


def test_a_killed_run_is_marked_interrupted_by_the_next_run_in_its_folder(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "meshmark.flow.cli", "run", "embed", "--set", "input=synthetic:6",
                             "--set", f"key={KEY}", "--out", str(out), "-q"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not (out / "manifest.json").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be killed"
        # a temporary file as the writer leaves it when killed between writing and renaming
        stale = out / f".synthetic-marked.ply.mm{files.HOST_TAG}-{proc.pid}-0123abcd.tmp"
        stale.write_bytes(b"half")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert json.loads((out / "manifest.json").read_text())["status"] == "running"
    p = _pipeline(tmp_path, "pipeline: tiny\nnodes:\n  source: {stage: io.synthetic, params: {level: 2}}\n"
                            "  write: {stage: io.write, inputs: {mesh: source}}\n")
    assert cli("run", p, "--out", out).returncode == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "ok"
    assert manifest["previous_run"]["status"] == "interrupted" and manifest["previous_run"]["pipeline"] == "embed"
    assert manifest["previous_run"]["stale_temporaries_removed"] >= 1
    assert json.loads((out / "previous-manifest.json").read_text())["status"] == "interrupted"
    assert not stale.exists()


def test_embed_removes_the_temporaries_a_killed_embed_left_beside_its_outputs(source, tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    stale = out_dir / f".o.mmrec.mm{files.HOST_TAG}-{dead.pid}-0123abcd.tmp"
    other = out_dir / f".other.ply.mm{files.HOST_TAG}-{dead.pid}-0123abcd.tmp"  # not one of this embed's outputs
    for p in (stale, other):
        p.write_bytes(b"half")
    assert cli("embed", source, "-o", out_dir / "o.ply", "--key", KEY, "--message", "hi").returncode == 0
    _only(out_dir, "o.ply", "o.mmrec", other.name)
