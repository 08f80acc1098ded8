"""The stage registry: ``(stage, impl) -> StageSpec``. Plugins add to it; the host validates.

A plugin may also *declare* stages by name (:meth:`StageRegistry.add_lazy`, what the built-in families
do through :data:`meshmark.plugins.BUILTIN_STAGES`): the names are listed and validated at once, and the
module that defines them is imported the first time one of its specs is needed, as pluggy-based tools
import a plugin's implementations on first use. A command that needs four stages then imports four
families, not all of them.
"""

from __future__ import annotations

import contextlib
import importlib
import traceback
import types
import warnings

from meshmark.flow.errors import PluginError, RegistryError, did_you_mean
from meshmark.flow.stage import STAGE_ATTR, StageSpec

__all__ = ["StageRegistry", "LazyFamily"]


class LazyFamily:
    """A plugin module whose stages are declared by name and imported on first use.

    Parameters
    ----------
    plugin : str
        The plugin's name (``"meshmark.io"``).
    module : str
        The module implementing ``meshmark_register_stages`` (``"meshmark.plugins.io.stages"``).
    stage_ids : tuple of str
        ``"stage:impl"`` of every stage the module registers.
    """

    def __init__(self, plugin: str, module: str, stage_ids):
        self.plugin, self.module = plugin, module
        self.keys = tuple(_split_id(i, plugin) for i in stage_ids)

    def __repr__(self) -> str:
        return f"LazyFamily({self.plugin!r}, {self.module!r}, {len(self.keys)} stages)"

    def load_into(self, registry: StageRegistry) -> None:
        """Import the module and let its hook register the real specs in place of the names."""
        try:
            module = importlib.import_module(self.module)
        except Exception as exc:  # noqa: BLE001 - reported with what failed and where
            raise PluginError(f"built-in plugin {self.plugin!r} ({self.module}) failed to import: {exc!r}\n"
                              f"{traceback.format_exc()}") from exc
        with registry.plugin_scope(self.plugin):
            module.meshmark_register_stages(registry=registry)


def _split_id(stage_id: str, plugin: str) -> tuple[str, str]:
    stage, sep, impl = stage_id.rpartition(":")
    if not sep or not stage or not impl:
        raise RegistryError(f"plugin {plugin!r} declares stage {stage_id!r}; write it as 'stage:impl'")
    return stage, impl


class StageRegistry:
    """Every stage implementation known to this run, keyed by ``(stage, impl)``.

    Plugins call :meth:`add` (or :meth:`add_module`) from their ``meshmark_register_stages``
    hook; a second registration of the same ``(stage, impl)`` is an error naming both plugins.
    """

    def __init__(self):
        self._specs: dict[tuple[str, str], StageSpec] = {}
        self._lazy: dict[tuple[str, str], LazyFamily] = {}  # declared, module not imported yet
        self._loading: LazyFamily | None = None
        self._undeclared: list[str] = []  # stages the family being imported registers without declaring them
        self._plugin = "?"

    @contextlib.contextmanager
    def plugin_scope(self, name: str):
        """Attribute the registrations made inside the block to plugin *name*."""
        previous, self._plugin = self._plugin, name
        try:
            yield self
        finally:
            self._plugin = previous

    def add(self, obj) -> None:
        """Register every ``@stage`` declaration carried by *obj* (function or class)."""
        specs = getattr(obj, STAGE_ATTR, None)
        if not specs:
            raise RegistryError(f"{obj!r} is not decorated with @flow.stage")
        for spec in specs:
            self.add_spec(spec)

    def add_lazy(self, family: LazyFamily) -> None:
        """Declare the stages of *family* by name; its module is imported when one of them is needed."""
        for stage, impl in family.keys:
            self._check_free(stage, impl, f"{family.module} (declared)")
        for key in family.keys:
            self._lazy[key] = family

    def _check_free(self, stage: str, impl: str, where: str) -> None:
        key = (stage, impl)
        if key in self._lazy and self._lazy[key] is not self._loading:
            family = self._lazy[key]
            other = f"{family.plugin!r} ({family.module})"
        elif key in self._specs:
            spec = self._specs[key]
            other = f"{spec.plugin!r} ({spec.target.__module__}.{spec.target.__qualname__})"
        else:
            return
        raise RegistryError(f"stage {stage!r} impl {impl!r} is registered twice: by plugin {other} and by plugin "
                            f"{self._plugin!r} ({where})")

    def _materialize(self, family: LazyFamily) -> None:
        """Import a declared family. It should register exactly the stages it declared; a difference (a stage
        added or removed without updating :data:`meshmark.plugins.BUILTIN_STAGES`) is warned about and
        tolerated: undeclared stages are registered, missing ones forgotten (``tests/engine/test_plugins_lazy.py``
        keeps the declaration exact)."""
        if self._loading is not None:
            raise RegistryError(f"plugin {self._loading.plugin!r} needs stages of {family.plugin!r} while it "
                                "registers its own; register stages without looking them up")
        self._loading, self._undeclared = family, []
        try:
            family.load_into(self)
        finally:
            self._loading = None
        missing = [f"{s}:{i}" for (s, i), f in self._lazy.items() if f is family]
        for key in [k for k, f in self._lazy.items() if f is family]:
            del self._lazy[key]
        if missing or self._undeclared:
            warnings.warn(f"plugin {family.plugin!r} ({family.module}) registers "
                          f"{', '.join(self._undeclared) or 'no undeclared stage'} that meshmark.plugins.BUILTIN_STAGES "
                          f"does not declare, and not {', '.join(missing) or 'every declared stage'}: correct the "
                          "declaration (until then such stages are found only once the family is imported)",
                          RuntimeWarning, stacklevel=4)

    def _materialize_all(self, plugin: str | None = None) -> None:
        for family in {id(f): f for f in self._lazy.values() if plugin in (None, f.plugin)}.values():
            self._materialize(family)

    def add_spec(self, spec: StageSpec) -> None:
        key = (spec.stage, spec.impl)
        self._check_free(spec.stage, spec.impl, f"{spec.target.__module__}.{spec.target.__qualname__}")
        if self._loading is not None:
            if self._lazy.get(key) is self._loading:
                del self._lazy[key]
            else:
                self._undeclared.append(f"{spec.stage}:{spec.impl}")
        # each registry gets its own copy so that plugin attribution never leaks between registries
        copy = StageSpec(**{**spec.__dict__, "plugin": self._plugin})
        self._specs[key] = copy

    def add_module(self, module: types.ModuleType) -> int:
        """Register every ``@stage`` object defined in *module*; returns how many were added."""
        n = 0
        for value in list(vars(module).values()):
            specs = getattr(value, STAGE_ATTR, None)
            if specs and getattr(value, "__module__", None) == module.__name__:
                for spec in specs:
                    self.add_spec(spec)
                    n += 1
        return n

    # -- lookup -----------------------------------------------------------------------------

    def stages(self) -> list[str]:
        return sorted({s for s, _ in self._specs} | {s for s, _ in self._lazy})

    def impls(self, stage: str) -> list[str]:
        return sorted([i for s, i in self._specs if s == stage] + [i for s, i in self._lazy if s == stage])

    def specs(self) -> list[StageSpec]:
        """Every spec (imports every declared family)."""
        self._materialize_all()
        return [self._specs[k] for k in sorted(self._specs)]

    def by_plugin(self, plugin: str) -> list[StageSpec]:
        self._materialize_all(plugin)
        return [self._specs[k] for k in sorted(self._specs) if self._specs[k].plugin == plugin]

    def default_impl(self, stage: str) -> str | None:
        """The impl used when a node names none: the only one, or the one called ``default``."""
        impls = self.impls(stage)
        if len(impls) == 1:
            return impls[0]
        return "default" if "default" in impls else None

    def get(self, stage: str, impl: str | None = None) -> StageSpec:
        """Look up one implementation, with a did-you-mean on unknown names (refused only after every declared
        family was imported: a stage its family does not declare is found too)."""
        known = stage in self.stages() and (impl is None or impl in self.impls(stage))
        if not known and self._lazy:
            self._materialize_all()
        if stage not in self.stages():
            raise RegistryError(
                f"unknown stage {stage!r}{did_you_mean(stage, self.stages())}; "
                f"known stages: {', '.join(self.stages()) or '(none)'}"
            )
        if impl is None:
            impl = self.default_impl(stage)
            if impl is None:
                raise RegistryError(
                    f"stage {stage!r} has several implementations; pick one with 'impl:': "
                    f"{', '.join(self.impls(stage))}"
                )
        if (stage, impl) in self._lazy:
            self._materialize(self._lazy[(stage, impl)])
        spec = self._specs.get((stage, impl))
        if spec is None:
            raise RegistryError(
                f"stage {stage!r} has no impl {impl!r}{did_you_mean(impl, self.impls(stage))}; "
                f"choices: {', '.join(self.impls(stage))}"
            )
        return spec

    def __contains__(self, key) -> bool:
        return key in self._specs or key in self._lazy

    def __len__(self) -> int:
        return len(self._specs) + len(self._lazy)
