"""The console entry point ends the process promptly but loses nothing on the way out."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import atexit, sys, tempfile, pathlib
from meshmark.flow import cli
folder = tempfile.TemporaryDirectory(prefix="meshmark-exit-")  # cleaned by its atexit finalizer
print(folder.name, file=sys.stderr)
atexit.register(lambda: print("atexit ran"))
sys.stdout.write("buffered, not flushed\\n")
sys.argv = ["meshmark", *sys.argv[1:]]
cli.run()
"""


def _run(*args: str, env=None):
    return subprocess.run([sys.executable, "-c", SCRIPT, *args], cwd=ROOT, capture_output=True, text=True,
                          env=env, timeout=120)


def test_success_keeps_output_atexit_hooks_and_cleanup():
    proc = _run("stages")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "buffered, not flushed" and lines[-1] == "atexit ran"
    assert any("wavelet.analyze" in line for line in lines)
    folder = Path(proc.stderr.splitlines()[0])
    assert not folder.exists(), "the temporary folder's finalizer did not run"


def test_error_exit_code_is_kept():
    proc = _run("run", "no-such-pipeline")
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "no-such-pipeline" in proc.stderr and proc.stdout.splitlines()[-1] == "atexit ran"


def test_closed_stdout_is_not_an_error():
    proc = subprocess.Popen([sys.executable, "-m", "meshmark.flow.cli", "stages"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # like `meshmark stages | head -0`
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
