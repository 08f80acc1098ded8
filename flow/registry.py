"""The stage registry: ``(stage, impl) -> StageSpec``. Plugins add to it; the host validates."""

from __future__ import annotations

import contextlib
import types

from meshmark.flow.errors import RegistryError, did_you_mean
from meshmark.flow.stage import STAGE_ATTR, StageSpec

__all__ = ["StageRegistry"]


class StageRegistry:
    """Every stage implementation known to this run, keyed by ``(stage, impl)``.

    Plugins call :meth:`add` (or :meth:`add_module`) from their ``meshmark_register_stages``
    hook; a second registration of the same ``(stage, impl)`` is an error naming both plugins.
    """

    def __init__(self):
        self._specs: dict[tuple[str, str], StageSpec] = {}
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

    def add_spec(self, spec: StageSpec) -> None:
        key = (spec.stage, spec.impl)
        if key in self._specs:
            other = self._specs[key]
            raise RegistryError(
                f"stage {spec.stage!r} impl {spec.impl!r} is registered twice: by plugin "
                f"{other.plugin!r} ({other.target.__module__}.{other.target.__qualname__}) and by plugin "
                f"{self._plugin!r} ({spec.target.__module__}.{spec.target.__qualname__})"
            )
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
        return sorted({s for s, _ in self._specs})

    def impls(self, stage: str) -> list[str]:
        return sorted(i for s, i in self._specs if s == stage)

    def specs(self) -> list[StageSpec]:
        return [self._specs[k] for k in sorted(self._specs)]

    def by_plugin(self, plugin: str) -> list[StageSpec]:
        return [s for s in self.specs() if s.plugin == plugin]

    def default_impl(self, stage: str) -> str | None:
        """The impl used when a node names none: the only one, or the one called ``default``."""
        impls = self.impls(stage)
        if len(impls) == 1:
            return impls[0]
        return "default" if "default" in impls else None

    def get(self, stage: str, impl: str | None = None) -> StageSpec:
        """Look up one implementation, with a did-you-mean on unknown names."""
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
        spec = self._specs.get((stage, impl))
        if spec is None:
            raise RegistryError(
                f"stage {stage!r} has no impl {impl!r}{did_you_mean(impl, self.impls(stage))}; "
                f"choices: {', '.join(self.impls(stage))}"
            )
        return spec

    def __contains__(self, key) -> bool:
        return key in self._specs

    def __len__(self) -> int:
        return len(self._specs)
