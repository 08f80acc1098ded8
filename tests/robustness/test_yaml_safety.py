"""YAML safety: no Python tags, no alias bombs, no inclusion, no code, no writes outside the run folder."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from meshmark.flow.config import MAX_FILE_BYTES, load_pipeline, parse_overrides
from meshmark.flow.errors import ConfigError

from tests.robustness.helpers import ROOT, assert_clean_error, cli

MINIMAL = """pipeline: safe
nodes:
  source: {stage: io.read, params: {paths: ["synthetic:2"]}}
  prepare: {stage: mesh.prepare, inputs: {mesh: source}}
"""


@pytest.fixture(scope="module")
def registry():
    from meshmark.flow.plugins import load_plugins

    return load_plugins().registry


def _problems(registry, text: str, name: str = "p.yaml") -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_pipeline(name, registry, text=text)
    return info.value


def test_minimal_pipeline_loads(registry):
    graph = load_pipeline("p.yaml", registry, text=MINIMAL)
    assert set(graph.nodes) == {"source", "prepare"}


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system", "!!python/name:os.system",
                                 "!!python/object/new:subprocess.Popen", "!!python/module:os", "!include"])
def test_python_and_custom_tags_are_rejected_with_file_and_line(registry, tag, tmp_path):
    marker = tmp_path / "pwned"
    text = MINIMAL + f"description: {tag} [\"touch {marker}\"]\n"
    err = _problems(registry, text, "evil.yaml")
    line = text.count("\n")  # the tag is on the last line
    assert f"evil.yaml:{line}:" in str(err) and "tags are not allowed" in str(err), str(err)
    assert not marker.exists()
    path = tmp_path / "evil.yaml"
    path.write_text(text)
    assert_clean_error(cli("check", path), f"evil.yaml:{line}", "tags are not allowed", code=2)
    assert not marker.exists()


def test_tags_in_set_overrides_are_rejected(tmp_path):
    marker = tmp_path / "pwned"
    with pytest.raises(ConfigError, match="--set"):
        parse_overrides([f'key=!!python/object/apply:os.system ["touch {marker}"]'])
    assert not marker.exists()


def _bomb(levels: int = 9, width: int = 10) -> str:
    lines = ['  l0: &l0 "lol"']
    for i in range(1, levels + 1):
        refs = ", ".join([f"*l{i - 1}"] * width)
        lines.append(f"  l{i}: &l{i} [{refs}]")
    return "\n".join(lines)


def _bomb_texts() -> dict[str, str]:
    bomb = _bomb()
    head = "pipeline: safe\n"
    return {
        "params": MINIMAL.replace(head, head + "params:\n" + bomb + "\n  lol: *l9\n"),
        "description": MINIMAL.replace(head, head + "description:\n" + bomb + "\n"),
        "node": (MINIMAL.replace(head, head + "params:\n" + bomb + "\n")
                 + "  write: {stage: io.write, inputs: {mesh: prepare.mesh}, params: {path: *l9}}\n"),
    }


def test_alias_bomb_is_rejected_or_bounded(tmp_path):
    """10**9 'lol's by reference: the loader must refuse or stay small, never expand them."""
    for where, text in _bomb_texts().items():
        path = tmp_path / f"bomb-{where}.yaml"
        path.write_text(text)
        try:
            proc = cli("check", path, timeout=10)
        except subprocess.TimeoutExpired:
            pytest.fail(f"an alias bomb in {where} kept `meshmark check` busy for 10 s")
        assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr
        assert len(proc.stdout) + len(proc.stderr) < 200_000, "the aliases were expanded into the output"


def test_moderate_alias_fan_out_is_bounded(registry):
    """10**5 references are refused at once: pipelines take no anchors or aliases."""
    text = MINIMAL.replace("pipeline: safe\n", "pipeline: safe\nparams:\n" + _bomb(5, 10) + "\n  lol: *l5\n")
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="aliases"):
        load_pipeline("bomb.yaml", registry, text=text)
    assert time.perf_counter() - t0 < 2.0


def test_no_file_inclusion(registry, tmp_path):
    secret = tmp_path / "secret.yaml"
    secret.write_text("nodes: {}\n")
    for text in (MINIMAL + f"include: {secret}\n", MINIMAL + f"imports: [{secret}]\n",
                 MINIMAL + f"<<: {{include: {secret}}}\n"):
        err = _problems(registry, text)
        assert "unknown key" in str(err), str(err)
    err = _problems(registry, MINIMAL.replace("{stage: mesh.prepare,", "{include: x.yaml, stage: mesh.prepare,"))
    assert "unknown key 'include'" in str(err)


@pytest.mark.parametrize("stage,impl", [("os.system", None), ("subprocess.run", None), ("antigravity", None),
                                        ("meshmark.plugins.io.stages", None), ("mesh.prepare", "os:system"),
                                        ("mesh.prepare", "meshmark.plugins.prepare.stages:prepare"),
                                        ("builtins.eval", None)])
def test_a_pipeline_cannot_name_a_python_module(registry, stage, impl):
    before = set(sys.modules)
    node = f"{{stage: {stage}" + (f", impl: '{impl}'" if impl else "") + ", inputs: {mesh: source}}"
    text = MINIMAL + f"  evil: {node}\n"
    err = _problems(registry, text)
    assert "evil" in str(err) and ("unknown stage" in str(err).lower() or "impl" in str(err).lower()), str(err)
    assert not {"antigravity", "this"} & (set(sys.modules) - before)


def _run_pipeline_file(tmp_path: Path, write_path: str) -> subprocess.CompletedProcess:
    text = MINIMAL + f"  write: {{stage: io.write, inputs: {{mesh: prepare.mesh}}, params: {{path: '{write_path}'}}}}\n"
    p = tmp_path / "w.yaml"
    p.write_text(text)
    return cli("run", p, "--out", tmp_path / "run")


def test_absolute_write_path_is_refused_naming_the_run_folder(tmp_path):
    target = tmp_path / "outside" / "x.ply"
    target.parent.mkdir()
    proc = _run_pipeline_file(tmp_path, str(target))
    err = assert_clean_error(proc, "may not write", "run folder")
    assert str(tmp_path / "run") in err
    assert not target.exists()
    proc = _run_pipeline_file(tmp_path / "outside", "/tmp/x.ply")
    assert_clean_error(proc, "run folder")


@pytest.mark.parametrize("rel", ["../escape.ply", "sub/../../escape.ply", "{name}/../../escape.ply"])
def test_relative_escape_is_refused(tmp_path, rel):
    proc = _run_pipeline_file(tmp_path, rel)
    err = assert_clean_error(proc, "leaves the run folder")
    assert str((tmp_path / "run").resolve()) in err
    assert not (tmp_path / "escape.ply").exists()


def test_pipeline_file_over_one_mebibyte_is_refused(registry, tmp_path):
    p = tmp_path / "big.yaml"
    p.write_text(MINIMAL + "# " + "x" * (MAX_FILE_BYTES + 10) + "\n")
    assert MAX_FILE_BYTES == 1 << 20
    with pytest.raises(ConfigError, match="larger than"):
        load_pipeline(p, registry)
    assert_clean_error(cli("check", p), "larger than", code=2)
    assert_clean_error(cli("run", p, "--out", tmp_path / "run"), "larger than", code=2)
    assert not (tmp_path / "run").exists()


def test_shipped_pipelines_are_plain_data():
    for p in sorted((ROOT / "pipelines").glob("*.yaml")):
        text = p.read_text()
        assert "!!" not in text and "&" not in text.replace("&&", ""), p.name


# -- nesting depth and the size of the expanded graph (issue 15, item 2) ----------------------

def _nested_flow(depth: int) -> str:
    return "[" * depth + "1" + "]" * depth


@pytest.mark.parametrize("where", ["param", "node param", "description", "block mapping"])
def test_deep_nesting_is_refused_with_the_line_not_a_recursion_error(registry, where):
    deep = _nested_flow(20_000)  # 40 KB, far past Python's recursion limit in the composer
    text = {
        "param": MINIMAL.replace("pipeline: safe\n", f"pipeline: safe\nparams:\n  deep: {deep}\n"),
        "node param": MINIMAL + f"  write: {{stage: io.write, inputs: {{mesh: prepare.mesh}}, params: {{path: {deep}}}}}\n",
        "description": MINIMAL + f"description: {deep}\n",
        "block mapping": MINIMAL + "description:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 400)) + "  " * 400 + "x: 1\n",
    }[where]
    t0 = time.perf_counter()
    err = _problems(registry, text, "deep.yaml")
    assert time.perf_counter() - t0 < 5.0
    assert len(err.problems) == 1 and "nested deeper than 32 levels" in str(err), str(err)
    assert err.problems[0].line is not None and str(err).startswith("1 problem in pipeline:\n  deep.yaml:")


def test_deep_nesting_in_set_overrides_is_refused(registry, tmp_path):
    with pytest.raises(ConfigError, match="nested deeper than 32 levels") as info:
        parse_overrides([f"models={_nested_flow(50_000)}"])
    assert "--set" in str(info.value)
    deep: list = [1]
    for _ in range(100_000):  # built in Python (the API's params), never parsed
        deep = [deep]
    text = MINIMAL.replace("pipeline: safe\n", "pipeline: safe\nparams:\n  models: [synthetic:2]\n").replace(
        '["synthetic:2"]', '"${models}"')
    with pytest.raises(ConfigError, match="nested deeper than 32 levels"):
        load_pipeline("p.yaml", registry, text=text, overrides={"models": deep})
    p = tmp_path / "p.yaml"
    p.write_text(text)
    assert_clean_error(cli("check", p, "--set", f"models={_nested_flow(50_000)}"), "nested deeper", code=2)


def _sweep_text(*counts: int) -> str:
    nodes = MINIMAL
    prev = "prepare.mesh"
    for i, count in enumerate(counts):
        values = ", ".join(str(j) for j in range(count))
        nodes += (f"  noise{i}: {{stage: attack.noise, inputs: {{mesh: {prev}}}, "
                  f"sweep: {{seed: [{values}]}}, params: {{intensity: 0.001}}}}\n")
        prev = f"noise{i}"
    return nodes


def test_a_small_file_sweeping_a_million_values_is_refused_fast(registry, tmp_path):
    text = (MINIMAL + "  noise: {stage: attack.noise, inputs: {mesh: prepare.mesh}, sweep: {"
            + "intensity: [" + ", ".join(f"0.{j:03d}" for j in range(1000)) + "], "
            + "seed: [" + ", ".join(str(j) for j in range(1000)) + "]}}\n")
    assert len(text) < 12_500
    t0 = time.perf_counter()
    err = _problems(registry, text, "sweep.yaml")
    assert time.perf_counter() - t0 < 2.0
    msg = str(err)
    assert "1,000,002 nodes" in msg and "node 'noise'" in msg and "1000 'intensity' x 1000 'seed'" in msg, msg
    assert "at most 10,000 nodes" in msg and "--set" in msg
    p = tmp_path / "sweep.yaml"
    p.write_text(text)
    t0 = time.perf_counter()
    assert_clean_error(cli("check", p), "at most 10,000 nodes", code=2)
    assert time.perf_counter() - t0 < 20.0


def test_chained_sweeps_are_bounded_by_their_input_references(registry):
    load_pipeline("ok.yaml", registry, text=_sweep_text(50, 50))  # 100 nodes, 2,550 references: fine
    err = _problems(registry, _sweep_text(500, 500), "chain.yaml")  # 1,002 nodes but 250,501 references
    assert "250,501 input references" in str(err) and "node 'noise1'" in str(err), str(err)


# -- templates (issue 15, item 11) -------------------------------------------------------------

@pytest.mark.parametrize("template", ["{name.__class__}.ply", "{name[0]}.ply", "{name.__class__.__init__}.ply",
                                      "{}.ply", "{name:{key}}.ply"])
def test_path_templates_refuse_attribute_and_index_access(registry, tmp_path, template):
    text = MINIMAL + f"  write: {{stage: io.write, inputs: {{mesh: prepare.mesh}}, params: {{path: '{template}'}}}}\n"
    err = _problems(registry, text, "t.yaml")
    assert "t.yaml:5: node 'write':" in str(err) and "path template" in str(err), str(err)
    proc = _run_pipeline_file(tmp_path, template)
    assert_clean_error(proc, "path template", code=2)
    assert not list((tmp_path / "run").glob("*.ply")) if (tmp_path / "run").exists() else True


def test_path_template_is_refused_by_the_stage_itself(tmp_path):
    from meshmark.flow import StageContext
    from meshmark.plugins.io.stages import write
    from meshmark.plugins.mesh import Mesh

    from tests.robustness.helpers import sphere

    V, F = sphere(1)
    context = StageContext(node="write", run_dir=tmp_path)
    with pytest.raises(ValueError, match="attribute or index access"):
        write(Mesh(V, F, name="m"), path="{name.__class__.__init__.__globals__}.ply", context=context)
    assert write(Mesh(V, F, name="m"), path="{name}-{key}.ply", context=context).meta["written"].endswith("m-.ply")


def test_tags_refuse_attribute_access(registry):
    text = MINIMAL + ("  noise: {stage: attack.noise, inputs: {mesh: prepare.mesh}, sweep: {seed: [1, 2]}, "
                      "params: {intensity: 0.001}, tag: 'n={seed.__class__}'}\n")
    err = _problems(registry, text, "tag.yaml")
    assert "tag.yaml:5: node 'noise': tag" in str(err) and "attribute or index access" in str(err), str(err)
    graph = load_pipeline("tag.yaml", registry, text=text.replace("{seed.__class__}", "{seed}"))
    assert [n.segments for n in graph.nodes.values() if n.base == "noise"] == [("n=1",), ("n=2",)]
