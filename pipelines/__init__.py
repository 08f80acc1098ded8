"""The YAML pipelines shipped with meshmark (package data), found by name."""

from pathlib import Path

DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Path of the shipped pipeline *name* (``paper`` -> ``pipelines/paper.yaml``)."""
    return DIR / f"{name}.yaml"


def names() -> list[str]:
    """Names of all shipped pipelines."""
    return sorted(p.stem for p in DIR.glob("*.yaml"))
