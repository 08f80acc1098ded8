"""Parse: pipeline YAML text -> plain data that remembers the line of every key.

The loader is YAML's safe loader with four restrictions a pipeline never needs: no tags (no Python
objects, no inclusion), no anchors or aliases (the "billion laughs" document), no duplicate keys,
and no nesting deeper than :data:`MAX_DEPTH` (deeper documents would exhaust Python's recursion
limit in the composer). ``--set`` values go through the same loader.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from meshmark.flow.errors import ConfigError, Problem

__all__ = ["MAX_FILE_BYTES", "MAX_DEPTH", "LineDict", "LineList", "read_pipeline_text", "parse_document",
           "parse_overrides", "plain", "nesting_depth"]

MAX_FILE_BYTES = 1 << 20
MAX_DEPTH = 32  # a pipeline needs six: document, nodes, node, params, a list value, a list in it
_TOO_DEEP = (f"nested deeper than {MAX_DEPTH} levels; a pipeline needs a few (nodes, a node, its params, a list): "
             "flatten the value")


class LineDict(dict):
    """A YAML mapping with ``line`` (its first line) and ``lines`` (the line of every key)."""

    line: int = 0
    lines: dict


class LineList(list):
    """A YAML sequence with ``line``, its first line."""

    line: int = 0


class _Bounded:
    """Composer hooks shared by both loaders: no aliases, bounded nesting."""

    depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "anchors and aliases (*name) are not allowed in pipelines", event.start_mark)
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                event = self.peek_event()
                raise yaml.composer.ComposerError(None, None, _TOO_DEEP, event.start_mark)
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


class _PyLoader(_Bounded, yaml.SafeLoader):
    """The safe loader in pure Python."""


try:  # libyaml's scanner and parser (4x faster on a large file); composing and constructing stay in Python
    from yaml._yaml import CParser
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    CParser = None

if CParser is not None:
    class _CLoader(_Bounded, yaml.composer.Composer, CParser, yaml.constructor.SafeConstructor,
                   yaml.resolver.Resolver):
        """The safe loader on libyaml's events."""

        def __init__(self, stream):
            CParser.__init__(self, stream)
            yaml.composer.Composer.__init__(self)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)

    _Loader = _CLoader
else:  # pragma: no cover
    _Loader = _PyLoader


def _construct_mapping(loader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    out = LineDict()
    out.line = node.start_mark.line + 1
    out.lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, str | int | float | bool) or key is None:
            raise yaml.constructor.ConstructorError(
                None, None, f"mapping keys must be plain scalars, got {key!r}", key_node.start_mark
            )
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {out.lines[key]})", key_node.start_mark
            )
        out[key] = loader.construct_object(value_node, deep=True)
        out.lines[key] = key_node.start_mark.line + 1
    return out


def _construct_sequence(loader, node: yaml.SequenceNode, deep: bool = False):
    out = LineList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    return out


for _cls in {_PyLoader, _Loader}:
    _cls.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
    _cls.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)


def plain(value):
    """*value* without the line-tracking containers (what stages receive)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def nesting_depth(value, limit: int = MAX_DEPTH) -> int:
    """Depth of nested lists and mappings in *value* (a scalar is 0), counted up to ``limit + 1``.

    Iterative, so a value nested a million levels deep (built in Python, not parsed) is measured
    without recursion.
    """
    deepest = 0
    stack = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, list | tuple):
            children = item
        else:
            continue
        deepest = max(deepest, depth + 1)
        if deepest > limit:
            return deepest
        stack.extend((c, depth + 1) for c in children)
    return deepest


def read_pipeline_text(source: str | Path) -> str:
    """The text of a pipeline file, refused when missing, unreadable or over :data:`MAX_FILE_BYTES`."""
    fname = str(source)
    path = Path(source)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError([Problem(fname, None, None, f"pipeline file is larger than {MAX_FILE_BYTES} bytes; "
                                                          "a pipeline is a short YAML file")])
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([Problem(fname, None, None, "no such pipeline file")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError([Problem(fname, None, None, f"cannot read pipeline file: {exc}")]) from None


def _yaml_message(exc: yaml.YAMLError) -> tuple[int | None, str]:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    line = mark.line + 1 if mark is not None else None
    msg = getattr(exc, "problem", None) or str(exc)
    if "maximum nesting depth" in str(exc):  # libyaml's own bound, met before the composer's
        msg = _TOO_DEEP
    elif "could not determine a constructor" in str(exc):
        msg = f"tags are not allowed in pipelines ({msg.strip()}): only plain YAML data"
    elif getattr(exc, "context", None):
        msg = f"{exc.context}: {msg}"
    return line, " ".join(msg.split())


def parse_document(text: str, fname: str) -> Any:
    """Parse pipeline YAML *text* (named *fname* in messages) into line-tracking plain data.

    Raises
    ------
    ConfigError
        Invalid YAML, tags, aliases, duplicate keys, too deep a nesting, with the line.
    """
    if len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
        raise ConfigError([Problem(fname, None, None, f"pipeline text is larger than {MAX_FILE_BYTES} bytes; "
                                                      "a pipeline is a short YAML file")])
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        line, msg = _yaml_message(exc)
        raise ConfigError([Problem(fname, line, None, f"invalid YAML: {msg}")]) from None


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["k=v", ...]`` from ``--set`` into ``{k: value}``, values parsed as YAML scalars/lists."""
    out: dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise ConfigError([Problem("--set", None, None, f"expected name=value, got {item!r}")])
        name, raw = item.split("=", 1)
        name = name.strip()
        try:
            value = yaml.load(raw, Loader=_Loader) if raw.strip() else ""
        except yaml.YAMLError as exc:
            msg = _yaml_message(exc)[1]
            raise ConfigError([Problem("--set", None, None, f"{name}: cannot parse the value: {msg}")]) from None
        if isinstance(value, dict):
            raise ConfigError([Problem("--set", None, None, f"{name}: mappings are not allowed, got {raw!r}")])
        out[name] = plain(value)
    return out
