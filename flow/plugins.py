"""Build the plugin manager: built-in plugins first, then entry points, each load guarded.

* Built-in plugins are listed explicitly, as pytest lists its ``default_plugins``:
  :data:`meshmark.plugins.DEFAULT_PLUGINS` names each one (``meshmark.<family>``) and its module, and each
  module implements the same ``meshmark_register_stages`` hook as a third-party plugin does. A built-in
  family named in :data:`meshmark.plugins.BUILTIN_STAGES` is declared by its stage names and imported the
  first time one of its stages is needed (:class:`meshmark.flow.registry.LazyFamily`), so a command pays
  only for the families it runs (``meshmark extract`` imports three of the thirteen stage families).
* Third-party packages declare ``[project.entry-points."meshmark.plugins"] name = "module"``.
* ``MESHMARK_DISABLE_PLUGINS=name,...`` blocks plugins (built-in or not) by name.
* A broken entry point is reported by distribution, version and entry point with its traceback
  kept, then skipped; ``MESHMARK_STRICT_PLUGINS=1`` makes it fatal.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata as md
import os
import traceback
import warnings

import pluggy
from meshmark.flow import hookspecs
from meshmark.flow.errors import PluginError
from meshmark.flow.registry import LazyFamily, StageRegistry

ENTRY_POINT_GROUP = "meshmark.plugins"

__all__ = ["PluginLoadError", "PluginSet", "load_plugins", "ENTRY_POINT_GROUP"]


@dataclasses.dataclass
class PluginLoadError:
    """A plugin that could not be loaded, and why."""

    name: str
    distribution: str
    version: str
    entry_point: str
    error: str
    traceback: str

    def __str__(self) -> str:
        return (
            f"plugin {self.name!r} from {self.distribution} {self.version} "
            f"(entry point {self.entry_point}) failed to load: {self.error}"
        )


@dataclasses.dataclass
class PluginInfo:
    name: str
    distribution: str
    version: str
    builtin: bool


@dataclasses.dataclass
class PluginSet:
    """The loaded plugins and the registry they filled."""

    manager: pluggy.PluginManager
    registry: StageRegistry
    infos: dict[str, PluginInfo]
    errors: list[PluginLoadError]

    def pipeline_dirs(self) -> list:
        dirs = []
        for group in self.manager.hook.meshmark_pipeline_dirs():
            dirs.extend(group or [])
        return dirs


def _blocked() -> set[str]:
    raw = os.environ.get("MESHMARK_DISABLE_PLUGINS", "")
    return {p.strip() for p in raw.split(",") if p.strip()}


def _strict() -> bool:
    return os.environ.get("MESHMARK_STRICT_PLUGINS", "") not in ("", "0", "false", "no")


def default_plugins() -> tuple[tuple[str, str], ...]:
    """The built-in plugins, ``(name, module)`` in registration order."""
    from meshmark.plugins import DEFAULT_PLUGINS

    return DEFAULT_PLUGINS


def builtin_stages() -> dict[str, tuple[str, ...]]:
    """``{plugin name: ("stage:impl", ...)}`` of the built-in families declared by name (imported on first use)."""
    from meshmark import plugins

    return dict(getattr(plugins, "BUILTIN_STAGES", {}))


class _DeclaredFamily:
    """The pluggy plugin standing for a built-in family until one of its stages is needed."""

    def __init__(self, family: LazyFamily):
        self.family = family
        self.__name__ = family.module

    @hookspecs.hookimpl
    def meshmark_register_stages(self, registry) -> None:
        registry.add_lazy(self.family)


def _meshmark_version() -> str:
    from meshmark import flow
    return flow.__version__


def load_plugins(*, entry_points: bool = True, builtins: bool = True, extra: dict | None = None) -> PluginSet:
    """Create a fresh plugin manager and stage registry.

    Parameters
    ----------
    entry_points : bool
        Load third-party plugins from the ``meshmark.plugins`` entry-point group.
    builtins : bool
        Register the built-in stage families.
    extra : dict, optional
        ``{name: plugin_object}`` registered directly (tests use this).
    """
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    blocked = _blocked()
    for name in blocked:
        pm.set_blocked(name)
    infos: dict[str, PluginInfo] = {}
    errors: list[PluginLoadError] = []
    version = _meshmark_version()

    def report(err: PluginLoadError):
        if _strict():
            raise PluginError(f"{err}\n{err.traceback}")
        warnings.warn(str(err), RuntimeWarning, stacklevel=3)
        errors.append(err)

    if builtins:
        declared = builtin_stages()
        for name, modname in default_plugins():
            if name in blocked:
                continue
            if name in declared:
                pm.register(_DeclaredFamily(LazyFamily(name, modname, declared[name])), name=name)
                infos[name] = PluginInfo(name, "meshmark", version, True)
                continue
            try:
                module = importlib.import_module(modname)
            except Exception as exc:  # noqa: BLE001 - reported, never swallowed silently
                report(PluginLoadError(name, "meshmark", version, modname, repr(exc), traceback.format_exc()))
                continue
            pm.register(module, name=name)
            infos[name] = PluginInfo(name, "meshmark", version, True)

    if entry_points:
        for ep in md.entry_points(group=ENTRY_POINT_GROUP):
            dist = getattr(ep, "dist", None)
            dname = dist.metadata["Name"] if dist is not None else "?"
            dversion = dist.version if dist is not None else "?"
            if ep.name in blocked or pm.is_blocked(ep.name):
                continue
            try:
                obj = ep.load()
                pm.register(obj, name=ep.name)
            except Exception as exc:  # noqa: BLE001
                report(PluginLoadError(ep.name, dname, dversion, f"{ep.name} = {ep.value}", repr(exc),
                                       traceback.format_exc()))
                continue
            infos[ep.name] = PluginInfo(ep.name, dname, dversion, False)

    for name, obj in (extra or {}).items():
        if name in blocked:
            continue
        pm.register(obj, name=name)
        infos[name] = PluginInfo(name, getattr(obj, "__name__", type(obj).__name__), "?", False)

    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"a plugin implements an unknown hook: {exc}") from exc

    registry = StageRegistry()
    for impl in pm.hook.meshmark_register_stages.get_hookimpls():
        with registry.plugin_scope(impl.plugin_name):
            try:
                impl.function(registry=registry)
            except PluginError:
                raise
            except Exception as exc:  # noqa: BLE001
                info = infos.get(impl.plugin_name)
                err = PluginLoadError(
                    impl.plugin_name, info.distribution if info else "?", info.version if info else "?",
                    "meshmark_register_stages", repr(exc), traceback.format_exc(),
                )
                if "registered twice" in str(exc):
                    raise PluginError(str(exc)) from exc
                report(err)
    return PluginSet(pm, registry, infos, errors)


