"""meshmark.flow.files: the one atomic writer, the inputs a run never writes, group commits, stale temporaries,
and the run folder's recovery after a killed run."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from meshmark.flow import StageContext, files
from meshmark.flow.errors import MeshmarkError
from meshmark.flow.files import (
    RunInputs,
    atomic_open,
    check_output,
    check_outputs,
    protecting,
    remove_stale_temporaries,
    write_file,
    write_files,
    write_group,
)

AS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# ------------------------------------------------------------------------------------------------ single files
def test_writes_bytes_text_and_callables_and_leaves_no_temporary(tmp_path):
    assert write_file(tmp_path / "a.bin", b"\x00\x01") == tmp_path / "a.bin"
    write_file(tmp_path / "b.txt", "é\n")
    write_file(tmp_path / "c.bin", lambda fh: fh.write(b"xyz"))
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "b.txt").read_bytes() == "é\n".encode()
    assert (tmp_path / "c.bin").read_bytes() == b"xyz"
    assert _names(tmp_path) == ["a.bin", "b.txt", "c.bin"]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o644)])
def test_new_files_get_0644_minus_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        write_file(tmp_path / "m.bin", b"1")
        with write_group():
            write_file(tmp_path / "g.bin", b"2")
    finally:
        os.umask(old)
    for name in ("m.bin", "g.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode


def test_existing_target_needs_force(tmp_path):
    p = tmp_path / "o.ply"
    p.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"existing file .*o.ply.* pass --force"):
        write_file(p, b"new")
    assert p.read_bytes() == b"precious"
    write_file(p, b"new", force=True)
    assert p.read_bytes() == b"new"
    assert _names(tmp_path) == ["o.ply"]


def test_missing_folder_and_folder_target_are_refused_naming_them(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist") as info:
        write_file(tmp_path / "nope" / "o.ply", b"x")
    assert "nope" in str(info.value)
    (tmp_path / "d.ply").mkdir()
    with pytest.raises(FileExistsError, match="directory"):
        write_file(tmp_path / "d.ply", b"x", force=True)


def test_a_failing_write_names_the_target_not_its_temporary_and_leaves_nothing(tmp_path, monkeypatch):
    (tmp_path / "old.ply").write_bytes(b"old")

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", broken_fsync)
    for name, force in (("new.ply", False), ("old.ply", True)):
        with pytest.raises(OSError, match="No space left") as info:
            write_file(tmp_path / name, b"data", force=force)
        message = str(info.value)
        assert name in message and ".tmp" not in message, message
    assert (tmp_path / "old.ply").read_bytes() == b"old"
    assert _names(tmp_path) == ["old.ply"]


def test_an_error_raised_by_the_content_callable_passes_through_and_leaves_nothing(tmp_path):
    def write(fh):
        fh.write(b"half")
        raise ValueError("cannot encode")

    with pytest.raises(ValueError, match="cannot encode"):
        write_file(tmp_path / "x.stl", write)
    assert _names(tmp_path) == []


def test_temporary_is_hidden_in_the_target_folder_and_matches_the_stale_pattern(tmp_path, monkeypatch):
    seen = []
    real_replace = os.replace

    def spy(src, dst):
        seen.append((Path(src), Path(dst)))
        return real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", spy)
    write_file(tmp_path / "o.ply", b"x", force=True)
    (tmp, dst), = seen
    assert tmp.parent == dst.parent == tmp_path and tmp.name.startswith(".o.ply.") and files.is_temporary(tmp.name)


# ------------------------------------------------------------------------------------------------ inputs
def test_inputs_are_never_written_by_any_name_even_with_force(tmp_path, monkeypatch):
    src = tmp_path / "in.ply"
    src.write_bytes(b"input")
    inputs = RunInputs([src])
    (tmp_path / "link.ply").symlink_to(src)
    os.link(src, tmp_path / "hard.ply")
    monkeypatch.chdir(tmp_path)
    for alias in (src, Path("in.ply"), tmp_path / "." / "in.ply", tmp_path / "link.ply", tmp_path / "hard.ply"):
        for force in (False, True):
            with pytest.raises(FileExistsError, match="input of this run"):
                write_file(alias, b"overwritten", force=force, inputs=inputs)
    with pytest.raises(FileExistsError, match="input of this run"):
        write_file(src, b"overwritten", force=True, inputs=(str(src),))  # a plain list of paths works too
    assert src.read_bytes() == b"input"
    assert _names(tmp_path) == ["hard.ply", "in.ply", "link.ply"]


def test_active_inputs_protect_writers_that_do_not_pass_them(tmp_path):
    src = tmp_path / "in.ply"
    src.write_bytes(b"input")
    with protecting(RunInputs([src])), pytest.raises(FileExistsError, match="input"):
        write_file(src, b"x", force=True)
    write_file(src, b"x", force=True)  # outside a run nothing is protected
    assert src.read_bytes() == b"x"


def test_run_inputs_pickle_and_iterate(tmp_path):
    import pickle

    (tmp_path / "a").write_bytes(b"")
    inputs = pickle.loads(pickle.dumps(RunInputs([tmp_path / "a", tmp_path / "missing"])))
    assert tmp_path / "a" in inputs and tmp_path / "missing" in inputs and tmp_path / "b" not in inputs
    assert len(inputs) == 2 and list(inputs) == [(tmp_path / "a").resolve(), (tmp_path / "missing").resolve()]
    assert None not in inputs


def test_stage_context_registers_inputs_and_refuses_them_as_outputs(tmp_path):
    (tmp_path / "a.ply").write_bytes(b"a")
    (tmp_path / "b.ply").write_bytes(b"b")
    ctx = StageContext(node="n", run_dir=tmp_path, pipeline_dir=tmp_path)
    ctx.input_path("a.ply")  # resolved against the pipeline folder: registered
    ctx.register_input(tmp_path / "b.ply")
    assert tmp_path / "a.ply" in ctx.inputs and tmp_path / "b.ply" in ctx.inputs
    for name in ("a.ply", "b.ply"):
        with pytest.raises(FileExistsError, match="input of this run"):
            ctx.output_path(name)
    assert ctx.output_path("c.ply") == (tmp_path / "c.ply").resolve()


def test_every_stage_context_of_a_run_shares_the_inputs(tmp_path):
    from meshmark.flow.runner import RunSettings, _Callable

    settings = RunSettings(run_dir=tmp_path)

    class Node:
        id, params = "n", {}

    class Spec:
        is_class, wants_context = False, True

        @staticmethod
        def target(*, context):
            return context

    a, b = _Callable(Node, Spec, settings), _Callable(Node, Spec, settings)
    a.context.register_input(tmp_path / "x.ply")
    assert a.context.inputs is b.context.inputs is settings.inputs and tmp_path / "x.ply" in b.context.inputs


def test_plain_and_generator_stages_run_with_the_inputs_protected(tmp_path):
    from meshmark.flow.runner import RunSettings, _Callable

    src = tmp_path / "in.ply"
    src.write_bytes(b"input")
    settings = RunSettings(run_dir=tmp_path)
    settings.inputs.add(src)

    class Node:
        id, params = "n", {}

    class Plain:
        is_class, wants_context = False, False

        @staticmethod
        def target():
            write_file(src, b"overwritten", force=True)  # a writer that does not pass the inputs

    class Generator(Plain):
        @staticmethod
        def target():
            yield 1
            write_file(src, b"overwritten", force=True)
            yield 2

    with pytest.raises(FileExistsError, match="input"):
        _Callable(Node, Plain, settings)((), {})
    items = _Callable(Node, Generator, settings)((), {})[0]
    assert next(items) == 1
    with pytest.raises(FileExistsError, match="input"):
        next(items)
    assert src.read_bytes() == b"input"


# ------------------------------------------------------------------------------------------------ checks
def test_check_output_refuses_unknown_extension_before_anything(tmp_path):
    with pytest.raises(ValueError, match=r"unknown extension '\.xyz'.*\.ply"):
        check_output(tmp_path / "fresh.xyz", suffixes=(".ply", ".obj.gz"))
    assert check_output(tmp_path / "Fresh.OBJ.GZ", suffixes=(".ply", ".obj.gz")) == tmp_path / "Fresh.OBJ.GZ"
    with pytest.raises(ValueError, match="two outputs"):
        check_outputs([tmp_path / "a.ply", tmp_path / "." / "a.ply"])
    assert check_outputs([None, tmp_path / "a.ply"]) == [tmp_path / "a.ply"]
    assert _names(tmp_path) == []


def test_unwritable_folder_and_read_only_target_are_refused_simulated(tmp_path, monkeypatch):
    """As root chmod does not stop writes, so the permission answer is simulated here."""
    (tmp_path / "ro.ply").write_bytes(b"keep")
    real_access = os.access
    denied = {str(tmp_path / "locked"), str(tmp_path / "ro.ply")}
    (tmp_path / "locked").mkdir()
    monkeypatch.setattr(files.os, "access", lambda p, m: False if str(p) in denied else real_access(p, m))
    with pytest.raises(PermissionError, match="not writable") as info:
        write_file(tmp_path / "locked" / "o.ply", b"x")
    assert "locked" in str(info.value)
    with pytest.raises(PermissionError, match="read-only"):
        write_file(tmp_path / "ro.ply", b"x", force=True)
    assert (tmp_path / "ro.ply").read_bytes() == b"keep"


@pytest.mark.skipif(AS_ROOT, reason="root writes through chmod 0555 (see the simulated test above)")
def test_unwritable_folder_is_refused_for_real(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        with pytest.raises(PermissionError, match="not writable"):
            write_file(locked / "o.ply", b"x")
    finally:
        locked.chmod(0o755)


# ------------------------------------------------------------------------------------------------ groups
def test_write_files_checks_every_target_before_writing_any(tmp_path):
    (tmp_path / "o.mmrec").write_bytes(b"old record")
    with pytest.raises(FileExistsError, match="o.mmrec"):
        write_files([(tmp_path / "o.ply", b"mesh"), (tmp_path / "o.mmrec", b"record")])
    assert _names(tmp_path) == ["o.mmrec"]
    with pytest.raises(ValueError, match="extension"):
        write_files([(tmp_path / "o.xyz", b"mesh"), (tmp_path / "n.mmrec", b"record")], suffixes={0: (".ply",)})
    assert _names(tmp_path) == ["o.mmrec"]


def test_a_group_is_both_files_or_neither(tmp_path):
    def failing(fh):
        fh.write(b"half a record")
        raise OSError(5, "Input/output error")

    with pytest.raises(OSError, match="b.mmrec"):
        write_files([(tmp_path / "a.ply", b"mesh"), (tmp_path / "b.mmrec", failing)])
    assert _names(tmp_path) == []
    with write_group():
        write_file(tmp_path / "a.ply", b"mesh")
        assert not (tmp_path / "a.ply").exists()  # staged: renamed at the end of the block
        write_file(tmp_path / "b.mmrec", b"record")
    assert (tmp_path / "a.ply").read_bytes() == b"mesh" and (tmp_path / "b.mmrec").read_bytes() == b"record"
    with pytest.raises(RuntimeError), write_group():
        write_file(tmp_path / "c.ply", b"mesh")
        raise RuntimeError("the stage failed after its first write")
    assert _names(tmp_path) == ["a.ply", "b.mmrec"]


def test_a_failing_rename_rolls_back_the_files_already_renamed_and_restores_replaced_ones(tmp_path, monkeypatch):
    (tmp_path / "a.ply").write_bytes(b"old mesh")
    real_replace = os.replace

    def replace(src, dst):
        if Path(dst).name == "b.mmrec":
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", replace)
    with pytest.raises(OSError, match="b.mmrec"):
        write_files([(tmp_path / "a.ply", b"new mesh"), (tmp_path / "b.mmrec", b"record")], force=True)
    assert (tmp_path / "a.ply").read_bytes() == b"old mesh"
    assert _names(tmp_path) == ["a.ply"]


def test_a_group_inside_a_group_joins_it(tmp_path):
    with pytest.raises(RuntimeError), write_group():
        write_files([(tmp_path / "a.ply", b"1"), (tmp_path / "a.mmrec", b"2")])
        assert not (tmp_path / "a.ply").exists()  # not committed yet: the outer block decides
        raise RuntimeError("a later output failed")
    assert [p.name for p in tmp_path.iterdir()] == []


def test_a_file_twice_in_one_group_is_refused(tmp_path):
    with pytest.raises(ValueError, match="twice"), write_group():
        write_file(tmp_path / "a.ply", b"1")
        write_file(tmp_path / "a.ply", b"2", force=True)
    assert _names(tmp_path) == []


def test_atomic_open_writes_only_a_finished_block(tmp_path):
    with atomic_open(tmp_path / "t.csv", newline="") as fh:
        fh.write("a,b\r\n1,2\n")
    assert (tmp_path / "t.csv").read_bytes() == b"a,b\r\n1,2\n"
    with pytest.raises(KeyError), atomic_open(tmp_path / "u.md") as fh:
        fh.write("half")
        raise KeyError("x")
    with pytest.raises(ValueError, match="mode"), atomic_open(tmp_path / "v", "a"):
        pass
    assert _names(tmp_path) == ["t.csv"]


# ------------------------------------------------------------------------------------------------ after kill -9
def _temporary(folder: Path, name: str, pid: int, host: str = files.HOST_TAG) -> Path:
    p = folder / f".{name}.mm{host}-{pid}-0123abcd.tmp"
    p.write_bytes(b"half")
    return p


def test_stale_temporaries_of_dead_processes_of_this_host_are_removed(tmp_path):
    sub = tmp_path / "sub"
    sub.mkdir()
    dead = _dead_pid()
    stale = [_temporary(tmp_path, "a.ply", dead), _temporary(sub, "b.mmrec", dead)]
    kept = [_temporary(tmp_path, "c.ply", os.getpid()), _temporary(tmp_path, "d.ply", dead, host="ffffff"),
            tmp_path / ".e.ply.x8k2m1.tmp"]  # a live process, another host, not our pattern
    kept[-1].write_bytes(b"someone else's")
    assert remove_stale_temporaries(tmp_path, name="zzz.ply") == []
    assert remove_stale_temporaries(tmp_path) == [stale[0]]
    assert remove_stale_temporaries(tmp_path, recursive=True) == [stale[1]]
    assert all(p.exists() for p in kept) and not any(p.exists() for p in stale)


def _manifest(folder: Path, status: str, pid: int) -> None:
    (folder / "manifest.json").write_text(json.dumps({"pipeline": "tiny", "status": status, "started": "then",
                                                      "process": {"pid": pid, "host": files.HOST_TAG}}))


def test_next_run_marks_a_killed_run_interrupted_and_removes_its_temporaries(tmp_path):
    from meshmark.flow.rundir import PREVIOUS_MANIFEST, recover_interrupted

    dead = _dead_pid()
    _manifest(tmp_path, "running", dead)
    stale = _temporary(tmp_path, "marked.ply", dead)
    found = recover_interrupted(tmp_path)
    assert not stale.exists()
    assert found == {"stale_temporaries_removed": 1, "status": "interrupted", "pipeline": "tiny", "started": "then",
                     "manifest": PREVIOUS_MANIFEST}
    previous = json.loads((tmp_path / PREVIOUS_MANIFEST).read_text())
    assert previous["status"] == "interrupted" and previous["started"] == "then" and previous["interrupted_found"]


def test_a_finished_run_folder_is_reused_quietly(tmp_path):
    from meshmark.flow.rundir import PREVIOUS_MANIFEST, recover_interrupted

    _manifest(tmp_path, "ok", _dead_pid())
    assert recover_interrupted(tmp_path) is None
    assert recover_interrupted(tmp_path / "new") is None
    assert not (tmp_path / PREVIOUS_MANIFEST).exists()


def test_a_run_folder_in_use_by_a_live_run_is_refused(tmp_path):
    from meshmark.flow.rundir import recover_interrupted

    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        _manifest(tmp_path, "running", live.pid)
        mine = _temporary(tmp_path, "marked.ply", live.pid)
        with pytest.raises(MeshmarkError, match=rf"in use by a run still going \(process {live.pid}.*--out"):
            recover_interrupted(tmp_path)
        assert mine.exists()
    finally:
        live.kill()
        live.wait()
