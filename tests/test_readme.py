"""README.md's examples work exactly as written."""

from __future__ import annotations

import re
import tomllib
import types
from pathlib import Path

import numpy as np
from meshmark.flow.plugins import load_plugins
from meshmark.plugins.mesh import Mesh

ROOT = Path(__file__).resolve().parents[1]


def _section(title: str) -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index(f"## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def _blocks(section: str, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", section, flags=re.S)


def test_plugin_example_registers_and_runs_as_written():
    section = _section("Writing a plugin")
    (code,) = _blocks(section, "python")
    module = types.ModuleType("readme_plugin")
    exec(compile(code, "README.md", "exec"), module.__dict__)
    plugins = load_plugins(entry_points=False, extra={"readme-example": module})
    spec = plugins.registry.get("attack.bulge", "example")
    assert spec.plugin == "readme-example"
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    out = spec.target(Mesh(V, F, name="t"), amount=0.5)
    c = V.mean(axis=0)
    np.testing.assert_allclose(out.V, c + (V - c) * 1.5)


def test_plugin_example_declares_the_entry_point_group():
    (toml,) = _blocks(_section("Writing a plugin"), "toml")
    table = tomllib.loads(toml)
    assert table["project"]["entry-points"]["meshmark.plugins"] == {"example": "meshmark_example"}


def test_python_api_example_names_real_functions():
    import meshmark

    (code,) = _blocks(_section("Python"), "python")
    for name in re.findall(r"meshmark\.(\w+)\(", code):
        assert callable(getattr(meshmark, name)), name
