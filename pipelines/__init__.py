"""The YAML pipelines shipped with meshmark (package data), found by name.

This module is also the built-in plugin ``meshmark.pipelines``: it adds its folder to the pipeline search
path through the ``meshmark_pipeline_dirs`` hook.
"""

from pathlib import Path

from meshmark.flow.hookspecs import hookimpl

DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Path of the shipped pipeline *name* (``paper`` -> ``pipelines/paper.yaml``)."""
    return DIR / f"{name}.yaml"


def names() -> list[str]:
    """Names of all shipped pipelines."""
    return sorted(p.stem for p in DIR.glob("*.yaml"))


@hookimpl
def meshmark_pipeline_dirs() -> list[Path]:
    """The folder of the shipped pipelines."""
    return [DIR]
