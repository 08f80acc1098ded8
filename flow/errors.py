"""Errors the engine reports to users: one clear message each, no traceback unless --debug."""

from __future__ import annotations

import difflib
import enum

__all__ = ["ExitCode", "MeshmarkError", "RegistryError", "PluginError", "ConfigError", "Problem", "did_you_mean",
           "is_user_error", "stage_failure_message"]


class ExitCode(enum.IntEnum):
    """The exit status of every ``meshmark`` command (the values the README documents).

    ``FAILED`` (1): the command ran and reports a negative outcome -- a run with failed items,
    ``extract`` that refused to decode (``NOT_DECODED``, the same value), ``inspect`` of a mesh that
    cannot be marked. ``BAD_INPUT`` (2): refused before or while reading what the user gave (a
    pipeline, a mesh, a record, a key, an option). ``INTERNAL`` (3): a bug -- an unexpected
    exception; ``--debug`` shows its traceback.
    """

    OK = 0
    FAILED = 1
    NOT_DECODED = 1
    BAD_INPUT = 2
    INTERNAL = 3
    INTERRUPTED = 130


class MeshmarkError(Exception):
    """Base of every error meant for the user (the CLI prints its message and exits non-zero)."""

    exit_code = ExitCode.BAD_INPUT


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


def is_user_error(exc: BaseException) -> bool:
    """Is *exc* a refusal meant for the user (its message says what is wrong), rather than a bug?"""
    return isinstance(exc, MeshmarkError | ValueError | OSError)


def stage_failure_message(exc: BaseException, *, node: str, stage: str, item: str | None = None,
                          kind: str = "node") -> str:
    """One line in the user's terms: the stage's own message first, the node and stage as context.

    ``ValueError("bunny.obj:12: face index 9000 out of range")`` raised by node ``source``
    (``io.read:default``) reads ``bunny.obj:12: face index 9000 out of range (in source 'source',
    io.read:default)``. Errors that are not refusals (a bug in a stage) keep their type name
    (``KeyError: 'x'``).
    """
    text = " ".join(str(exc).split())
    if not is_user_error(exc) or not text:
        text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    where = f"{kind} {node!r}, {stage}" + (f", item {item!r}" if item else "")
    return f"{text} (in {where})"
