"""YAML pipeline files -> a validated :class:`meshmark.flow.graph.Graph`.

A pipeline file::

    pipeline: embed                 # name (defaults to the file stem)
    description: Mark one mesh.
    seed: 0
    params:                         # pipeline-level, overridable with --set name=value
      input: bunny.obj
      strengths: [0.001, 0.003]
    secrets: [key]                  # params never written to the run folder (key, *_key: always)
    nodes:
      source:  {stage: io.read, params: {paths: ["${input}"]}}
      noise:
        stage: attack.noise
        inputs: {mesh: source}
        tag: attack=noise           # a lineage segment added to every item this node emits
        sweep: {intensity: "${strengths}"}   # one node per value, expanded when the graph is built

A tag may name the node's params in braces (``tag: "attack={name}"``): each swept value then
shows in the tag instead of as a separate ``name=value`` segment.

Loading runs in three steps, each in its own module: :mod:`~meshmark.flow.parse` (YAML's safe
loader, lines kept, no tags, aliases or deep nesting), :mod:`~meshmark.flow.validate` (every
problem at once, each with file, line and node) and :mod:`~meshmark.flow.expand` (``${param}``
substitution, sweeps unrolled, the expanded graph's size bounded).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from meshmark.flow.errors import ConfigError, Problem
from meshmark.flow.expand import expand, size_problem
from meshmark.flow.graph import Graph
from meshmark.flow.parse import MAX_DEPTH, MAX_FILE_BYTES, parse_document, parse_overrides, read_pipeline_text
from meshmark.flow.redact import redact_text
from meshmark.flow.registry import StageRegistry
from meshmark.flow.validate import NODE_KEYS, TOP_KEYS, Validator, check_type

__all__ = ["load_pipeline", "parse_overrides", "check_type", "redact", "TOP_KEYS", "NODE_KEYS", "MAX_FILE_BYTES",
           "MAX_DEPTH"]


def redact(text: str, secret_values) -> str:
    """*text* with every whole-token occurrence of a secret value replaced by ``***``."""
    return redact_text(text, secret_values)


def _refuse(validator: Validator) -> ConfigError:
    h = validator.header
    values = [str(h.params[n]) for n in h.secrets if h.params.get(n) not in (None, "")]
    for p in validator.problems:
        p.message = redact_text(p.message, values)
    return ConfigError(validator.problems)


def load_pipeline(
    source: str | Path,
    registry: StageRegistry,
    *,
    overrides: dict[str, Any] | None = None,
    text: str | None = None,
) -> Graph:
    """Load, validate and expand a pipeline file.

    Parameters
    ----------
    source : str or Path
        The pipeline file (used for messages when *text* is given).
    registry : StageRegistry
        Stages to resolve ``stage``/``impl`` against.
    overrides : dict, optional
        Pipeline ``params`` given on the command line.
    text : str, optional
        The YAML text itself (default: read *source*).

    Raises
    ------
    ConfigError
        With every problem found, each with file, line and node id.
    """
    fname = str(source)
    doc = parse_document(read_pipeline_text(source) if text is None else text, fname)
    if not isinstance(doc, dict):
        raise ConfigError([Problem(fname, 1, None, f"a pipeline is a mapping with keys {', '.join(TOP_KEYS)}; "
                                                   f"got {type(doc).__name__}")])
    v = Validator(fname, registry)
    lines = getattr(doc, "lines", {})
    header = v.read_header(doc, overrides)
    nodes_doc = doc.get("nodes")
    if not isinstance(nodes_doc, dict) or not nodes_doc:
        v.problem(lines.get("nodes", 1), None, "a pipeline needs a 'nodes' mapping of node id -> {stage, ...}")
        raise _refuse(v)
    drafts = v.validate_nodes(nodes_doc)
    v.final_checks(drafts, lines)
    if not v.problems:
        too_big = size_problem(drafts)
        if too_big:
            node, message = too_big
            v.problem(drafts[node].line, node, message)
    if v.problems:
        raise _refuse(v)
    return expand(drafts, name=str(header.name), description=header.description, file=fname, seed=int(header.seed),
                  params=header.params, secrets=tuple(header.secrets))
