"""Expand: ``${param}`` substitution, and validated nodes -> the static :class:`Graph` (sweeps unrolled).

A swept node becomes one node per combination of its swept values, and a node reading a swept node
reads every one of its copies; the expanded graph's size is known before anything is built, and a
pipeline that would expand past :data:`MAX_NODES` nodes or :data:`MAX_EDGES` input references is
refused (a 12 KB file sweeping three params over a hundred values each means a million nodes).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re

from meshmark.flow.graph import Graph, Node, Ref, build_order
from meshmark.flow.templates import format_template

__all__ = ["PARAM_REF", "MAX_NODES", "MAX_EDGES", "substitute", "refs_in", "segment_value", "NodeDraft",
           "expanded_size", "expand"]

PARAM_REF = re.compile(r"\$\{([^}]*)\}")
MAX_NODES = 10_000
MAX_EDGES = 200_000


def substitute(value, params: dict, on_missing):
    """*value* with ``${name}`` replaced from *params*; a string that is one reference takes the value itself.

    ``on_missing(name)`` is called for every unknown name (the reference is then left as written,
    or None for a whole-string reference).
    """
    if isinstance(value, str):
        whole = PARAM_REF.fullmatch(value.strip())
        if whole:
            name = whole.group(1).strip()
            if name not in params:
                on_missing(name)
                return None
            return params[name]

        def repl(m):
            name = m.group(1).strip()
            if name not in params:
                on_missing(name)
                return m.group(0)
            return str(params[name])

        return PARAM_REF.sub(repl, value)
    if isinstance(value, dict):
        return {k: substitute(v, params, on_missing) for k, v in value.items()}
    if isinstance(value, list):
        return [substitute(v, params, on_missing) for v in value]
    return value


def refs_in(value) -> list[str]:
    """The ``${name}`` references in *value* (strings, lists, mappings), in order, without repeats."""
    found: dict[str, None] = {}
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, str):
            found.update((m.group(1).strip(), None) for m in PARAM_REF.finditer(item))
        elif isinstance(item, dict):
            stack.extend(reversed(list(item.values())))
        elif isinstance(item, list | tuple):
            stack.extend(reversed(item))
    return list(found)


def segment_value(v) -> str:
    """A param value as it shows in a lineage segment (``intensity=0.003``)."""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list | tuple):
        return ",".join(segment_value(x) for x in v)
    return str(v)


@dataclasses.dataclass
class NodeDraft:
    """A node as validation leaves it: stage resolved, params typed, sweeps and inputs checked."""

    id: str
    line: int | None
    spec: object  # StageSpec
    params: dict = dataclasses.field(default_factory=dict)
    sweeps: dict = dataclasses.field(default_factory=dict)
    tag: str | None = None
    inputs: dict = dataclasses.field(default_factory=dict)
    secret_params: tuple[str, ...] = ()

    @property
    def copies(self) -> int:
        """How many nodes this one expands to (the product of its sweeps' lengths)."""
        return math.prod(len(v) for v in self.sweeps.values())


def expanded_size(drafts: dict[str, NodeDraft]) -> tuple[int, int, str | None]:
    """Nodes and input references of the expanded graph, and the node adding the most, without expanding."""
    copies = {n: d.copies for n, d in drafts.items()}
    nodes = sum(copies.values())
    edges, worst, worst_size = 0, None, -1
    for n, d in drafts.items():
        size = copies[n] * (1 + sum(copies.get(r.node, 1) for refs in d.inputs.values() for r in refs))
        edges += size - copies[n]
        if size > worst_size:
            worst, worst_size = n, size
    return nodes, edges, worst


def size_problem(drafts: dict[str, NodeDraft]) -> tuple[str, str] | None:
    """``(node, message)`` when the expanded graph would be too large, else None."""
    nodes, edges, worst = expanded_size(drafts)
    if nodes <= MAX_NODES and edges <= MAX_EDGES:
        return None
    d = drafts[worst]
    sweeps = " x ".join(f"{len(v)} {name!r}" for name, v in d.sweeps.items()) or "no sweep"
    what = f"{nodes:,} nodes" if nodes > MAX_NODES else f"{edges:,} input references"
    limit = f"{MAX_NODES:,} nodes" if nodes > MAX_NODES else f"{MAX_EDGES:,} input references"
    return worst, (f"the sweeps expand the pipeline to {what} (node {worst!r}: {sweeps} value(s) = {d.copies:,} "
                   f"copies); a pipeline expands to at most {limit}: sweep fewer values (--set a shorter list) "
                   "or split the sweep over several runs")


def _node_copies(d: NodeDraft) -> list[Node]:
    spec = d.spec
    names = list(d.sweeps)
    combos = itertools.product(*(d.sweeps[n] for n in names)) if names else [()]
    out = []
    for combo in combos:
        swept = dict(zip(names, combo))
        tag, in_tag = d.tag, set()
        if tag and "{" in tag:
            in_tag = {n for n in names if "{" + n + "}" in tag}
            values = {k: segment_value(v) for k, v in {**d.params, **swept}.items()}
            tag = format_template(tag, values, what="tag", keep_unknown=True)
        segs = ([tag] if tag else []) + [f"{n}={segment_value(v)}" for n, v in swept.items() if n not in in_tag]
        nid = d.id if not names else f"{d.id}[{','.join(f'{n}={segment_value(v)}' for n, v in swept.items())}]"
        out.append(Node(
            id=nid, base=d.id, stage=spec.stage, impl=spec.impl, params={**d.params, **swept}, inputs={},
            segments=tuple(segs), line=d.line, source=spec.source, sink=spec.is_sink, plugin=spec.plugin,
            secret_params=d.secret_params,
        ))
    return out


def expand(drafts: dict[str, NodeDraft], *, name: str, description: str, file: str, seed: int, params: dict,
           secrets: tuple[str, ...]) -> Graph:
    """The expanded graph of validated *drafts* (the caller has checked :func:`size_problem`)."""
    expansions: dict[str, list[str]] = {}
    nodes: dict[str, Node] = {}
    for node_id, d in drafts.items():
        copies = _node_copies(d)
        expansions[node_id] = [n.id for n in copies]
        nodes.update((n.id, n) for n in copies)
    for node_id, d in drafts.items():
        for nid in expansions[node_id]:
            nodes[nid].inputs = {
                iname: [Ref(e, r.attr) for r in refs for e in expansions[r.node]] for iname, refs in d.inputs.items()
            }
    order, _ = build_order({n: {r.node for refs in node.inputs.values() for r in refs} for n, node in nodes.items()})
    return Graph(name=name, description=description, file=file, seed=seed, params=params, nodes=nodes, order=order,
                 secrets=secrets)
