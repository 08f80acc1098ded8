"""Errors in the user's terms: where a bad value is written, the stage's own message first, named exit codes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from meshmark.flow.config import load_pipeline, parse_overrides
from meshmark.flow.errors import ConfigError, ExitCode, MeshmarkError, stage_failure_message
from meshmark.flow.execute import run_pipeline

ROOT = Path(__file__).resolve().parents[2]

PARAMS = """params:
  how: twise
  amount: lots
nodes:
  src: {stage: toy.numbers}
  a:
    stage: toy.add
    impl: "${how}"
    inputs: {x: src}
  b: {stage: toy.add, inputs: {x: src}, params: {amount: "${amount}"}}
"""


def _problems(toys, text, overrides=None):
    with pytest.raises(ConfigError) as info:
        load_pipeline("bad.yaml", toys.registry, text=text, overrides=overrides)
    return [str(p) for p in info.value.problems]


def test_bad_param_value_names_the_line_it_is_written_on_and_the_node_using_it(toys):
    impl, amount = _problems(toys, PARAMS)
    # the value is written on line 2; node 'a' uses it on line 8 (its impl key)
    assert impl.startswith("bad.yaml:2: param 'how', used by node 'a' (line 8) as impl:"), impl
    assert "no impl 'twise'" in impl and "did you mean 'twice'" in impl
    assert amount.startswith("bad.yaml:3: param 'amount', used by node 'b' (line 10)"), amount
    assert "stage toy.add:default takes float, got 'lots'" in amount


def test_a_misspelled_choice_gets_a_did_you_mean(toys):
    (p,) = _problems(toys, """nodes:
  src: {stage: toy.numbers}
  m: {stage: toy.mode, inputs: {x: src}, params: {how: dwn}}
""")
    assert p == ("bad.yaml:3: node 'm': param 'how' of stage toy.mode:default must be one of 'up', 'down', "
                 "got 'dwn' (did you mean 'down'?)"), p


def test_bad_value_from_set_names_the_override_and_the_node(toys):
    found = _problems(toys, PARAMS.replace("amount: lots", "amount: 2"), overrides=parse_overrides(["how=twic"]))
    assert found == [found[0]] and found[0].startswith("--set how: used by node 'a' (bad.yaml:8) as impl:"), found
    assert "did you mean 'twice'" in found[0]


def test_sweep_from_param_is_reported_where_the_values_are_written(toys):
    (p,) = _problems(toys, """params:
  amounts: [1, "x"]
nodes:
  src: {stage: toy.numbers}
  a: {stage: toy.add, inputs: {x: src}, sweep: {amount: "${amounts}"}}
""")
    assert p.startswith("bad.yaml:2: param 'amounts', used by node 'a' (line 5) as its sweep 'amount'"), p
    assert "takes float, got 'x'" in p


def test_stage_message_comes_first_with_node_and_stage_as_context():
    msg = stage_failure_message(ValueError("bunny.obj:12: face index 9000 out of range"), node="source",
                                stage="io.read:default", kind="source")
    assert msg == "bunny.obj:12: face index 9000 out of range (in source 'source', io.read:default)"
    bug = stage_failure_message(KeyError("x"), node="a", stage="toy.add:default", item="n1")
    assert bug == "KeyError: 'x' (in node 'a', toy.add:default, item 'n1')"
    assert "\n" not in stage_failure_message(ValueError("two\nlines"), node="a", stage="s:i")


def test_run_failure_reads_as_the_stage_message(toys, tmp_path):
    p = tmp_path / "f.yaml"
    p.write_text("""nodes:
  src: {stage: toy.numbers, params: {count: 3}}
  f: {stage: toy.fail, inputs: {x: src}, params: {when: 1}}
""")
    result, _ = run_pipeline(p, out=tmp_path / "run", plugins=toys)
    (failure,) = result.failures
    assert failure.error.startswith("refusing 1 (in node 'f', toy.fail:default, item 'n1')"), failure.error
    assert "ValueError" in failure.detail and "inputs: x=1" in failure.detail
    assert failure.exception is not None and result.exit_code == ExitCode.FAILED == 1


def test_exit_codes_keep_the_documented_values():
    assert (ExitCode.OK, ExitCode.NOT_DECODED, ExitCode.BAD_INPUT, ExitCode.INTERNAL) == (0, 1, 2, 3)
    assert ExitCode.FAILED == ExitCode.NOT_DECODED and ExitCode.INTERRUPTED == 130
    assert MeshmarkError.exit_code is ExitCode.BAD_INPUT


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "meshmark.flow.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_unreadable_mesh_reads_as_the_reader_message_on_the_command_line(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9000\n")
    proc = _cli("run", ROOT / "pipelines" / "inspect.yaml", "--set", f"input={bad}", "--out", tmp_path / "run", "-q")
    assert proc.returncode == ExitCode.FAILED, proc.stderr
    line = next(x for x in proc.stderr.splitlines() if x.startswith("error:"))
    assert line.startswith(f"error: {bad}:4:") and "9000" in line, line
    assert line.endswith("(in source 'source', io.read:default, after 0 items)"), line
    assert "MeshFormatError" not in line and "Traceback" not in proc.stderr
    debug = _cli("--debug", "run", ROOT / "pipelines" / "inspect.yaml", "--set", f"input={bad}",
                 "--out", tmp_path / "run2", "-q")
    assert "Traceback" in debug.stderr and "MeshFormatError" in debug.stderr
    embed = _cli("embed", bad, "-o", tmp_path / "o.ply", "--key", "k")
    assert embed.returncode == ExitCode.BAD_INPUT, embed.stderr
    assert embed.stderr.startswith(f"error: {bad}:4:") and "source 'source'" not in embed.stderr, embed.stderr
