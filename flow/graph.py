"""The static graph a pipeline expands to: plain data, inspectable, serializable."""

from __future__ import annotations

import dataclasses
import graphlib

from meshmark.flow.redact import MASK, redact_data

__all__ = ["Ref", "Node", "Graph", "build_order"]


@dataclasses.dataclass(frozen=True)
class Ref:
    """An input reference: the output of *node*, or its attribute *attr* (``prepare.mesh``)."""

    node: str
    attr: str | None = None

    def __str__(self) -> str:
        return self.node + (f".{self.attr}" if self.attr else "")


@dataclasses.dataclass
class Node:
    """One node of the expanded graph (a swept node becomes one Node per value)."""

    id: str
    base: str
    stage: str
    impl: str
    params: dict
    inputs: dict[str, list[Ref]]
    segments: tuple[str, ...] = ()
    line: int | None = None
    source: bool = False
    sink: bool = False
    plugin: str = "?"
    secret_params: tuple[str, ...] = ()  # params filled from a secret pipeline param (redacted when written)

    @property
    def constant(self) -> bool:
        """A node with no inputs that is not the source: evaluated once per run."""
        return not self.inputs and not self.source

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "stage": self.stage,
            "impl": self.impl,
            "plugin": self.plugin,
            "params": self.params,
            "inputs": {k: [str(r) for r in v] for k, v in self.inputs.items()},
            "segments": list(self.segments),
            "kind": "source" if self.source else "sink" if self.sink else "constant" if self.constant else "transform",
        }


@dataclasses.dataclass
class Graph:
    """A validated pipeline: nodes in topological order."""

    name: str
    description: str
    file: str
    seed: int
    params: dict
    nodes: dict[str, Node]
    order: list[str]
    secrets: tuple[str, ...] = ()

    @property
    def secret_values(self) -> list[str]:
        """The values of secret params (never written to the run folder)."""
        return [str(self.params[n]) for n in self.secrets if self.params.get(n) not in (None, "")]

    def redacted(self, value):
        """Free text or plain data with every whole-token occurrence of a secret value replaced by ``***``.

        For messages and tracebacks; structured fields are redacted by place
        (:meth:`redacted_params`, :meth:`redacted_node_params`), see :mod:`meshmark.flow.redact`.
        """
        return redact_data(value, self.secret_values)

    def redacted_params(self) -> dict:
        """The pipeline params with the values of secret ones replaced by ``***``."""
        return {k: (MASK if k in self.secrets and v not in (None, "") else v) for k, v in self.params.items()}

    def redacted_node_params(self, node: Node) -> dict:
        """A node's params with those filled from a secret param replaced by ``***``."""
        return {k: (MASK if k in node.secret_params else v) for k, v in node.params.items()}

    def to_dict(self) -> dict:
        nodes = []
        for n in self.order:
            d = self.nodes[n].to_dict()
            d["params"] = self.redacted_node_params(self.nodes[n])
            nodes.append(d)
        return {
            "pipeline": self.name,
            "description": self.description,
            "file": self.file,
            "seed": self.seed,
            "params": self.redacted_params(),
            "secrets": list(self.secrets),
            "nodes": nodes,
        }

    def downstream(self, node_id: str) -> set[str]:
        """Every node that depends (transitively) on *node_id*."""
        out: set[str] = set()
        frontier = [node_id]
        while frontier:
            cur = frontier.pop()
            for n in self.nodes.values():
                if n.id not in out and any(r.node == cur for refs in n.inputs.values() for r in refs):
                    out.add(n.id)
                    frontier.append(n.id)
        return out

    def render(self) -> str:
        """A human-readable listing of the expanded graph (``meshmark check``)."""
        lines = [f"pipeline {self.name!r} ({len(self.nodes)} nodes after expansion) from {self.file}"]
        if self.params:
            lines.append("params: " + ", ".join(f"{k}={v!r}" for k, v in self.redacted_params().items()))
        for nid in self.order:
            n = self.nodes[nid]
            ins = "; ".join(f"{k} <- {', '.join(str(r) for r in v)}" for k, v in n.inputs.items())
            kind = "source" if n.source else "sink" if n.sink else ""
            ps = ", ".join(f"{k}={v!r}" for k, v in self.redacted_node_params(n).items())
            seg = f" +[{'/'.join(n.segments)}]" if n.segments else ""
            lines.append(f"  {nid}: {n.stage}:{n.impl}{' (' + kind + ')' if kind else ''}{seg}")
            if ins:
                lines.append(f"      inputs  {ins}")
            if ps:
                lines.append(f"      params  {ps}")
        return "\n".join(lines)


def build_order(deps: dict[str, set[str]]) -> tuple[list[str], list[str] | None]:
    """Topological order of *deps* (node -> prerequisites) in a stable order, or the cycle found.

    Returns
    -------
    order : list of str
        Nodes, prerequisites first (ties broken by declaration order).
    cycle : list of str or None
        ``[a, b, ..., a]`` when the graph has a cycle.
    """
    ts = graphlib.TopologicalSorter()
    position = {n: i for i, n in enumerate(deps)}
    for node, pre in deps.items():
        ts.add(node, *sorted(p for p in pre if p in deps))
    try:
        ts.prepare()
    except graphlib.CycleError as exc:
        cycle = list(exc.args[1])
        # graphlib reports the cycle with the repeated node last, edges reversed: a -> b means b needs a
        return [], list(reversed(cycle))
    order = []
    while ts.is_active():
        ready = sorted(ts.get_ready(), key=lambda n: position.get(n, 0))
        order.extend(ready)
        ts.done(*ready)
    return order, None
