"""Errors the engine reports to users: one clear message each, no traceback unless --debug."""

from __future__ import annotations

import difflib


class MeshmarkError(Exception):
    """Base of every error meant for the user (the CLI prints its message and exits non-zero)."""

    exit_code = 2


class RegistryError(MeshmarkError):
    """Unknown or duplicate stage names."""


class PluginError(MeshmarkError):
    """A plugin could not be loaded (fatal only with MESHMARK_STRICT_PLUGINS=1)."""


class ConfigError(MeshmarkError):
    """A pipeline file is invalid. Holds every problem found, each with file, line and node."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__(self.render())

    def render(self) -> str:
        n = len(self.problems)
        head = f"{n} problem{'s' if n != 1 else ''} in pipeline:"
        return "\n".join([head] + [f"  {p}" for p in self.problems])


class Problem:
    """One validation problem: where it is and what is wrong."""

    def __init__(self, file: str, line: int | None, node: str | None, message: str):
        self.file, self.line, self.node, self.message = file, line, node, message

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        node = f" node {self.node!r}:" if self.node else ""
        return f"{where}:{node} {self.message}"

    def __repr__(self) -> str:
        return f"Problem({self})"


def did_you_mean(name: str, choices) -> str:
    """A ' (did you mean X?)' hint, or ''."""
    close = difflib.get_close_matches(str(name), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
