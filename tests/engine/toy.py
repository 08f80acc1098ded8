"""Toy stages (no meshes) for engine tests."""

from __future__ import annotations

from typing import Literal

from meshmark.flow import Emit, StageContext, hookimpl, stage


@stage("toy.numbers", "default", source=True)
def numbers(*, count: int = 3, prefix: str = "n"):
    """Yield 0..count-1, one item at a time."""
    for i in range(count):
        yield Emit(i, key=f"{prefix}{i}")


@stage("toy.add", "default")
def add(x, *, amount: float = 1.0):
    """x + amount."""
    return x + amount


@stage("toy.add", "twice")
def add_twice(x, *, amount: float = 1.0):
    """x + 2 amount."""
    return x + 2 * amount


@stage("toy.pair", "default")
def pair(a, b):
    """(a, b)."""
    return (a, b)


@stage("toy.fail", "default")
def fail(x, *, when: int = 1):
    """Raise when x == when."""
    if x == when:
        raise ValueError(f"refusing {x}")
    return x


@stage("toy.fan", "default")
def fan(x, *, copies: int = 2):
    """Yield x*10 + i for i < copies."""
    for i in range(copies):
        yield Emit(x * 10 + i, key=f"copy={i}")


@stage("toy.constant", "default")
def constant(*, value: int = 7):
    """A value computed once per run."""
    return value


@stage("toy.mode", "default")
def mode(x, *, how: Literal["up", "down"] = "up", scale: list[float] | None = None):
    """Typed params for validation tests."""
    return x


@stage("toy.collect", "default")
class Collect:
    """Sink: remembers every (key, value)."""

    instances: list = []

    def __init__(self, *, label: str = "c", context: StageContext):
        self.context = context
        self.seen = []
        Collect.instances.append(self)

    def __call__(self, value):
        self.seen.append((self.context.key, value))

    def close(self):
        return {"count": len(self.seen)}


class ToyPlugin:
    @hookimpl
    def meshmark_register_stages(self, registry):
        import sys

        registry.add_module(sys.modules[__name__])


plugin = ToyPlugin()


def toy_registry():
    """A registry with only the toy stages (a picklable factory for executors that rebuild it on workers)."""
    from meshmark.flow.plugins import load_plugins

    return load_plugins(builtins=False, entry_points=False, extra={"toy": plugin}).registry
