"""Built-in families declared by stage name and imported on first use (issue 14: extraction start-up)."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import types

import pytest
from meshmark.flow import hookimpl, stage
from meshmark.flow.errors import PluginError, RegistryError
from meshmark.flow.plugins import load_plugins
from meshmark.flow.registry import LazyFamily, StageRegistry
from meshmark.plugins import BUILTIN_STAGES, DEFAULT_PLUGINS


def _python(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_every_declared_family_registers_exactly_its_declaration():
    modules = dict(DEFAULT_PLUGINS)
    for name, declared in BUILTIN_STAGES.items():
        registry = StageRegistry()
        with registry.plugin_scope(name):
            importlib.import_module(modules[name]).meshmark_register_stages(registry=registry)
        assert sorted(f"{s.stage}:{s.impl}" for s in registry.specs()) == sorted(declared), name


def test_every_stages_module_is_declared():
    # a family left out of BUILTIN_STAGES would still load eagerly; keep them all declared
    stage_modules = {n for n, m in DEFAULT_PLUGINS if m.endswith(".stages")}
    assert stage_modules == set(BUILTIN_STAGES)


def test_loading_plugins_imports_no_family():
    got = _python(
        "import json, sys\n"
        "from meshmark.flow.plugins import load_plugins\n"
        "p = load_plugins(entry_points=False)\n"
        "print(json.dumps({'numpy': 'numpy' in sys.modules, 'stages': p.registry.stages(),\n"
        "  'families': sorted(m for m in sys.modules if m.startswith('meshmark.plugins.') and m.endswith('.stages'))}))")
    assert not got["numpy"] and got["families"] == []
    assert "register.align" in got["stages"] and "attack.noise" in got["stages"]


def test_the_extract_pipeline_imports_only_its_families():
    got = _python(
        "import json, sys\n"
        "from meshmark.flow.execute import build_graph\n"
        "from meshmark.flow.plugins import load_plugins\n"
        "build_graph('extract', load_plugins(entry_points=False), {})\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('meshmark.plugins.') and m.endswith('.stages'))))")
    assert got == ["meshmark.plugins.io.stages", "meshmark.plugins.register.stages", "meshmark.plugins.watermark.stages"]


def test_specs_are_those_of_an_eager_load():
    lazy = load_plugins(entry_points=False).registry
    spec = lazy.get("register.align", "icp")
    assert spec.plugin == "meshmark.register" and "allow_affine" in spec.params
    assert len(lazy) == sum(len(v) for v in BUILTIN_STAGES.values()) and len(lazy.specs()) == len(lazy)
    assert lazy.impls("wavelet.analyze") == ["butterfly", "butterfly-lifting", "linear", "linear-lifting"]


def test_a_third_party_plugin_cannot_take_a_declared_name():
    @stage("io.read", "default")
    def rival(*, paths: list[str]):
        return paths

    class Rival:
        @hookimpl
        def meshmark_register_stages(self, registry):
            registry.add(rival)

    with pytest.raises(PluginError) as info:
        load_plugins(entry_points=False, extra={"rival": Rival()})
    assert "'io.read' impl 'default' is registered twice" in str(info.value)
    assert "'meshmark.io'" in str(info.value) and "'rival'" in str(info.value)


@pytest.fixture
def fake_family(monkeypatch):
    module = types.ModuleType("meshmark_fake_family")

    @stage("fake.one", "default")
    def one(x):
        return x

    one.__module__ = module.__name__
    module.one = one

    def meshmark_register_stages(registry):
        registry.add_module(module)

    module.meshmark_register_stages = meshmark_register_stages
    monkeypatch.setitem(sys.modules, module.__name__, module)
    return module


def test_a_stale_declaration_is_warned_about_and_tolerated(fake_family):
    registry = StageRegistry()
    with registry.plugin_scope("fake"):
        registry.add_lazy(LazyFamily("fake", fake_family.__name__, ("fake.one:default", "fake.two:default")))
    assert registry.stages() == ["fake.one", "fake.two"]
    with pytest.warns(RuntimeWarning, match="and not fake.two:default: correct the declaration"):
        assert registry.get("fake.one").plugin == "fake"
    assert registry.stages() == ["fake.one"]


def test_an_undeclared_stage_is_found_all_the_same(fake_family):
    registry = StageRegistry()
    registry.add_lazy(LazyFamily("fake", fake_family.__name__, ("fake.other:default",)))
    assert "fake.one" not in registry.stages()
    with pytest.warns(RuntimeWarning, match="registers fake.one:default that meshmark.plugins.BUILTIN_STAGES"):
        assert registry.get("fake.one").stage == "fake.one"  # an unknown name imports the declared families first
    with pytest.raises(RegistryError, match="unknown stage 'fake.none'"):
        registry.get("fake.none")


def test_a_family_that_fails_to_import_says_which():
    registry = StageRegistry()
    registry.add_lazy(LazyFamily("ghost", "meshmark_no_such_module_here", ("ghost.stage:default",)))
    with pytest.raises(PluginError, match="built-in plugin 'ghost' .meshmark_no_such_module_here. failed to import"):
        registry.get("ghost.stage")


def test_a_declaration_must_name_stage_and_impl():
    with pytest.raises(RegistryError, match="write it as 'stage:impl'"):
        LazyFamily("bad", "x", ("io.read",))
