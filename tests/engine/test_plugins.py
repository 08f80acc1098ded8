"""Plugin loading: a real third-party package, a broken one, blocking, strictness, duplicates."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from meshmark.flow import hookimpl, stage
from meshmark.flow.errors import PluginError
from meshmark.flow.plugins import load_plugins

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "tests" / "plugins_pkg"


def meshmark(*args, env=None, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "meshmark.flow.cli", *args], capture_output=True, text=True,
        env={**os.environ, **(env or {})}, cwd=cwd or ROOT, timeout=120,
    )


@pytest.fixture(scope="module")
def example_installed():
    try:
        import meshmark_example  # noqa: F401
    except ImportError:
        if os.environ.get("CI"):
            pytest.fail("the example plugin must be installed in CI: pip install -e tests/plugins_pkg/meshmark-example")
        pytest.skip("example plugin not installed (make test installs it)")


@pytest.fixture(scope="module")
def broken_site(tmp_path_factory):
    """The broken plugin package really installed (pip --target) into a folder of its own."""
    target = tmp_path_factory.mktemp("broken-site")
    build = tmp_path_factory.mktemp("broken-src")
    src = build / "meshmark-broken"
    shutil.copytree(PKG / "meshmark-broken", src)
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index",
         "--target", str(target), str(src)], capture_output=True, text=True, timeout=300,
    )
    if proc.returncode != 0:
        pytest.fail(f"could not install the broken test plugin: {proc.stderr[-2000:]}")
    return target


def test_third_party_stage_is_listed(example_installed):
    out = meshmark("stages", "--json")
    assert out.returncode == 0, out.stderr
    stages = {(s["stage"], s["impl"]): s for s in json.loads(out.stdout)}
    spec = stages[("attack.bulge", "example")]
    assert spec["plugin"] == "example"
    assert spec["params"] == [{"name": "amount", "type": "float", "required": False, "default": 0.01}]
    out = meshmark("plugins", "--json")
    plugins = {p["name"]: p for p in json.loads(out.stdout)["plugins"]}
    assert plugins["example"]["distribution"] == "meshmark-example"
    assert plugins["example"]["version"] == "0.2.0"
    assert plugins["example"]["stages"] == ["attack.bulge:example"]


def test_third_party_stage_runs_in_a_pipeline(example_installed, tmp_path):
    pipe = tmp_path / "bulge.yaml"
    pipe.write_text("""
nodes:
  source: {stage: io.synthetic, params: {level: 2}}
  bulge: {stage: attack.bulge, impl: example, inputs: {mesh: source}, params: {amount: 0.5}}
  write: {stage: io.write, inputs: {mesh: bulge}, params: {path: "{name}.obj"}}
""")
    out = meshmark("run", str(pipe), "--out", str(tmp_path / "run"), "--quiet")
    assert out.returncode == 0, out.stderr
    from meshmark.plugins.io import read_mesh
    from meshmark.plugins.io.synthetic import synthetic_shape

    V, F, _ = read_mesh(tmp_path / "run" / "synthetic.obj")
    V0, F0 = synthetic_shape(level=2)
    c = V0.mean(axis=0)
    assert (F == F0).all()
    assert abs(((V - c) / (V0 - c)).mean() - 1.5) < 1e-9


def test_broken_plugin_is_reported_and_skipped(broken_site):
    env = {"PYTHONPATH": os.pathsep.join([str(broken_site), str(ROOT)])}
    out = meshmark("plugins", "--json", env=env)
    assert out.returncode == 0, out.stderr
    assert "plugin 'broken' from meshmark-broken 0.0.1 (entry point broken = meshmark_broken) failed to load" in out.stderr
    assert "meshmark_dependency_that_does_not_exist" in out.stderr
    errors = json.loads(out.stdout)["errors"]
    assert errors[0]["distribution"] == "meshmark-broken" and errors[0]["version"] == "0.0.1"
    # the rest still works
    assert any(p["name"] == "meshmark.io" for p in json.loads(out.stdout)["plugins"])


def test_broken_plugin_is_fatal_when_strict(broken_site):
    env = {"PYTHONPATH": os.pathsep.join([str(broken_site), str(ROOT)]), "MESHMARK_STRICT_PLUGINS": "1"}
    out = meshmark("stages", env=env)
    assert out.returncode != 0
    assert "meshmark-broken 0.0.1" in out.stderr and "Traceback" in out.stderr


def test_disable_plugins_blocks_by_name(broken_site):
    env = {"PYTHONPATH": os.pathsep.join([str(broken_site), str(ROOT)]),
           "MESHMARK_DISABLE_PLUGINS": "broken,meshmark.io"}
    out = meshmark("plugins", "--json", env=env)
    assert out.returncode == 0
    data = json.loads(out.stdout)
    assert data["errors"] == []
    assert "meshmark.io" not in {p["name"] for p in data["plugins"]}


def test_duplicate_stage_names_both_plugins():
    @stage("dup.thing", "default")
    def one(x):
        return x

    @stage("dup.thing", "default")
    def two(x):
        return x

    class A:
        @hookimpl
        def meshmark_register_stages(self, registry):
            registry.add(one)

    class B:
        @hookimpl
        def meshmark_register_stages(self, registry):
            registry.add(two)

    with pytest.raises(PluginError) as info:
        load_plugins(builtins=False, entry_points=False, extra={"alpha": A(), "beta": B()})
    msg = str(info.value)
    assert "'dup.thing' impl 'default' is registered twice" in msg
    assert "'alpha'" in msg and "'beta'" in msg


def test_misspelled_hook_is_an_error():
    class Typo:
        @hookimpl
        def meshmark_register_stage(self, registry):  # missing "s"
            pass

    with pytest.raises(PluginError, match="unknown hook"):
        load_plugins(builtins=False, entry_points=False, extra={"typo": Typo()})


def test_builtin_families_are_plugins():
    ps = load_plugins(entry_points=False)
    assert "meshmark.io" in ps.infos
    assert all(s.plugin.startswith("meshmark.") for s in ps.registry.specs())
