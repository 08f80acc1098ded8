"""meshmark: invisible, robust, keyed watermarks for 3D triangle meshes.

The Python API, on files or ``(V, F)`` arrays (each runs the same shipped pipeline as the CLI)::

    import meshmark
    marked = meshmark.embed("bunny.obj", key="my secret", message="(c) ACME 2026")
    found = meshmark.extract("suspect.stl", marked.record, key="my secret")
    meshmark.inspect("bunny.obj")

The distribution installs this one package; its subpackages live at the top of the repository:
``meshmark.flow`` (the engine, ``flow/``), ``meshmark.plugins`` (the built-in stages, ``plugins/``) and
``meshmark.pipelines`` (the shipped YAML pipelines, ``pipelines/``).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["embed", "extract", "inspect", "synthetic_mesh", "StageFailed", "__version__"]


def __getattr__(name: str):
    # the API imports numpy, scipy and libigl: load it on first use, so ``import meshmark.flow`` stays light
    if name in ("embed", "extract", "inspect", "synthetic_mesh", "StageFailed"):
        from meshmark.plugins import api

        return getattr(api, name)
    raise AttributeError(f"module 'meshmark' has no attribute {name!r}")
