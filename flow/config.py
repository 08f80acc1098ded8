"""YAML pipeline files -> a validated :class:`flow.graph.Graph`.

A pipeline file::

    pipeline: embed                 # name (defaults to the file stem)
    description: Mark one mesh.
    seed: 0
    params:                         # pipeline-level, overridable with --set name=value
      input: bunny.obj
      strengths: [0.001, 0.003]
    nodes:
      source:  {stage: io.read, params: {paths: ["${input}"]}}
      noise:
        stage: attack.noise
        inputs: {mesh: source}
        tag: attack=noise           # a lineage segment added to every item this node emits
        sweep: {intensity: "${strengths}"}   # one node per value, expanded when the graph is built

A tag may name the node's params in braces (``tag: "attack={name}"``): each swept value then
shows in the tag instead of as a separate ``name=value`` segment.

Everything is checked before anything runs and every problem is reported at once, each with file,
line and node id. The loader is YAML's safe loader: no Python tags, no code, no file inclusion.
"""

from __future__ import annotations

import inspect
import itertools
import re
import types
import typing
from pathlib import Path
from typing import Any

import yaml
from meshmark.flow.errors import ConfigError, Problem, RegistryError, did_you_mean
from meshmark.flow.graph import Graph, Node, Ref, build_order
from meshmark.flow.registry import StageRegistry
from meshmark.flow.stage import StageSpec

__all__ = ["load_pipeline", "parse_overrides", "check_type", "TOP_KEYS", "NODE_KEYS"]

TOP_KEYS = ("pipeline", "description", "seed", "params", "secrets", "nodes")
NODE_KEYS = ("stage", "impl", "params", "inputs", "sweep", "tag", "description")
NODE_ID = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")
PARAM_REF = re.compile(r"\$\{([^}]*)\}")
MAX_FILE_BYTES = 1 << 20


class _LineDict(dict):
    line: int = 0
    lines: dict


class _LineList(list):
    line: int = 0


class _Loader(yaml.SafeLoader):
    """Safe loader that remembers the line of every mapping key and rejects duplicate keys.

    Anchors and aliases are refused: a pipeline needs none, and nested aliases expand
    exponentially (the "billion laughs" document).
    """

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "anchors and aliases (*name) are not allowed in pipelines", event.start_mark)
        return super().compose_node(parent, index)


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    out = _LineDict()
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


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode, deep: bool = False):
    out = _LineList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    return out


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)


def _plain(value):
    """Strip the line-tracking containers (for values handed to stages)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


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
            raise ConfigError([Problem("--set", None, None, f"{name}: cannot parse {raw!r}: {exc}")]) from exc
        if isinstance(value, dict):
            raise ConfigError([Problem("--set", None, None, f"{name}: mappings are not allowed, got {raw!r}")])
        out[name] = _plain(value)
    return out


# -- type checking -------------------------------------------------------------------------

def check_type(value, annotation) -> bool:
    """Does *value* (plain YAML data) fit the annotation of a stage parameter?"""
    if annotation is Any or annotation is inspect.Parameter.empty or annotation is None:
        return True
    if isinstance(annotation, str):
        return True  # unresolved forward reference: accept
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Literal:
        return value in args
    if origin in (typing.Union, types.UnionType):
        return any(check_type(value, a) for a in args)
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if annotation is str:
        return isinstance(value, str)
    if origin in (list, tuple, typing.Sequence) or annotation in (list, tuple):
        if not isinstance(value, list | tuple):
            return False
        if not args:
            return True
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return len(args) == len(value) and all(check_type(v, a) for v, a in zip(value, args))
        return all(check_type(v, args[0]) for v in value)
    if origin is dict or annotation is dict:
        return isinstance(value, dict)
    if isinstance(annotation, type):
        return isinstance(value, annotation)
    return True


def _coerce(value, annotation):
    """Ints given for float params become floats; lists for tuple params become tuples."""
    if annotation is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        for a in typing.get_args(annotation):
            if check_type(value, a):
                return _coerce(value, a)
    if origin is list and isinstance(value, list | tuple):
        (a,) = typing.get_args(annotation) or (Any,)
        return [_coerce(v, a) for v in value]
    if origin is tuple and isinstance(value, list | tuple):
        return tuple(value)
    return value


# -- substitution of ${param} ----------------------------------------------------------------

def _substitute(value, params: dict, on_missing):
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
        return {k: _substitute(v, params, on_missing) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute(v, params, on_missing) for v in value]
    return value


def _refs_in(value) -> set[str]:
    found: set[str] = set()
    if isinstance(value, str):
        found |= {m.group(1).strip() for m in PARAM_REF.finditer(value)}
    elif isinstance(value, dict):
        for v in value.values():
            found |= _refs_in(v)
    elif isinstance(value, list):
        for v in value:
            found |= _refs_in(v)
    return found


class _TagParams(dict):
    """Formats ``{param}`` in a tag with the node's param values (unknown names stay as written)."""

    def __missing__(self, name):
        return "{" + name + "}"

    def __getitem__(self, name):
        return _segment_value(dict.__getitem__(self, name)) if name in self else self.__missing__(name)


def redact(text: str, secret_values) -> str:
    """Replace every occurrence of a secret value in *text* by ``***``."""
    for v in secret_values:
        if v:
            text = text.replace(v, "***")
    return text


def _segment_value(v) -> str:
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list | tuple):
        return ",".join(_segment_value(x) for x in v)
    return str(v)


# -- the loader ---------------------------------------------------------------------------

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
    problems: list[Problem] = []

    def problem(line, node, message):
        problems.append(Problem(fname, line, node, message))

    if text is None:
        path = Path(source)
        try:
            if path.stat().st_size > MAX_FILE_BYTES:
                raise ConfigError([Problem(fname, None, None, f"pipeline file is larger than {MAX_FILE_BYTES} bytes")])
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError([Problem(fname, None, None, "no such pipeline file")]) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError([Problem(fname, None, None, f"cannot read pipeline file: {exc}")]) from None
    try:
        doc = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        line = mark.line + 1 if mark is not None else None
        msg = getattr(exc, "problem", None) or str(exc)
        if "could not determine a constructor" in str(exc):
            msg = f"tags are not allowed in pipelines ({msg.strip()}): only plain YAML data"
        elif getattr(exc, "context", None):
            msg = f"{exc.context}: {msg}"
        raise ConfigError([Problem(fname, line, None, f"invalid YAML: {msg}")]) from None
    if not isinstance(doc, dict):
        raise ConfigError([Problem(fname, 1, None, f"a pipeline is a mapping with keys {', '.join(TOP_KEYS)}; got {type(doc).__name__}")])
    lines = getattr(doc, "lines", {})

    for key in doc:
        if key not in TOP_KEYS:
            problem(lines.get(key), None, f"unknown key {key!r}{did_you_mean(key, TOP_KEYS)}; allowed: {', '.join(TOP_KEYS)}")

    name = doc.get("pipeline") or Path(fname).stem
    if not isinstance(name, str):
        problem(lines.get("pipeline"), None, f"pipeline (the name) must be a string, got {type(name).__name__}")
        name = Path(fname).stem
    if not isinstance(doc.get("description") or "", str):
        problem(lines.get("description"), None, "description must be a string")
    secrets = doc.get("secrets") or []
    if not isinstance(secrets, list) or not all(isinstance(x, str) for x in secrets):
        problem(lines.get("secrets"), None, "secrets must be a list of param names")
        secrets = []
    seed = doc.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        problem(lines.get("seed"), None, f"seed must be an integer, got {seed!r}")
        seed = 0

    # pipeline params and --set overrides
    params = doc.get("params") or {}
    if not isinstance(params, dict):
        problem(lines.get("params"), None, "params must be a mapping of name: value")
        params = {}
    pline = getattr(params, "lines", {})
    params = {k: _plain(v) for k, v in params.items()}
    for key, value in (overrides or {}).items():
        if key not in params:
            problem(None, None, f"--set {key}: the pipeline has no param {key!r}{did_you_mean(key, params)}; "
                                f"params: {', '.join(params) or '(none)'}")
            continue
        params[key] = value

    nodes_doc = doc.get("nodes")
    if not isinstance(nodes_doc, dict) or not nodes_doc:
        problem(lines.get("nodes", 1), None, "a pipeline needs a 'nodes' mapping of node id -> {stage, ...}")
        raise ConfigError(problems)
    nlines = getattr(nodes_doc, "lines", {})

    used_params: set[str] = set()
    unknown_refs: list[tuple[int, str, str]] = []
    bases: dict[str, dict] = {}
    for node_id, spec_doc in nodes_doc.items():
        line = nlines.get(node_id)
        node_id = str(node_id)
        if not NODE_ID.match(node_id):
            problem(line, node_id, "node ids are letters, digits, '_' and '-', starting with a letter or '_'")
        if not isinstance(spec_doc, dict):
            problem(line, node_id, "a node is a mapping with at least 'stage'")
            continue
        klines = getattr(spec_doc, "lines", {})
        for key in spec_doc:
            if key not in NODE_KEYS:
                problem(klines.get(key, line), node_id,
                        f"unknown key {key!r}{did_you_mean(key, NODE_KEYS)}; allowed: {', '.join(NODE_KEYS)}")
        stage_name = spec_doc.get("stage")
        if not isinstance(stage_name, str):
            problem(line, node_id, "missing 'stage' (e.g. stage: wavelet.analyze)")
            continue
        impl = spec_doc.get("impl")
        if isinstance(impl, str) and PARAM_REF.search(impl):
            impl = _substitute(impl, params, lambda name, _n=node_id, _l=line: unknown_refs.append((_l, _n, name)))
            used_params.update(_refs_in(spec_doc.get("impl")))
        if impl is not None and not isinstance(impl, str):
            problem(klines.get("impl", line), node_id, f"impl must be a string, got {impl!r}")
            continue
        try:
            spec = registry.get(stage_name, impl)
        except RegistryError as exc:
            problem(klines.get("impl" if impl and stage_name in registry.stages() else "stage", line), node_id, str(exc))
            continue
        used_params |= _refs_in(spec_doc.get("params")) | _refs_in(spec_doc.get("sweep")) | _refs_in(spec_doc.get("tag"))
        bases[node_id] = {"doc": spec_doc, "spec": spec, "line": line, "klines": klines}

    # params, inputs and sweeps of each node
    for node_id, b in bases.items():
        spec: StageSpec = b["spec"]
        d, line, klines = b["doc"], b["line"], b["klines"]

        def missing(name, _node=node_id, _line=line):
            unknown_refs.append((_line, _node, name))

        raw_params = d.get("params") or {}
        if not isinstance(raw_params, dict):
            problem(klines.get("params", line), node_id, "params must be a mapping")
            raw_params = {}
        plines = getattr(raw_params, "lines", {})
        values = {}
        for pname, pvalue in raw_params.items():
            pl = plines.get(pname, line)
            if pname not in spec.params:
                problem(pl, node_id, f"stage {spec.id} has no param {pname!r}{did_you_mean(pname, spec.params)}; "
                                     f"params: {', '.join(spec.params) or '(none)'}")
                continue
            values[pname] = (_substitute(_plain(pvalue), params, missing), pl)
        sweep = d.get("sweep") or {}
        if not isinstance(sweep, dict):
            problem(klines.get("sweep", line), node_id, "sweep must be a mapping of param: [values]")
            sweep = {}
        slines = getattr(sweep, "lines", {})
        sweep_values = {}
        for pname, pvals in sweep.items():
            sl = slines.get(pname, line)
            if pname not in spec.params:
                problem(sl, node_id, f"cannot sweep {pname!r}: stage {spec.id} has no such param"
                                     f"{did_you_mean(pname, spec.params)}")
                continue
            if pname in values:
                problem(sl, node_id, f"param {pname!r} is both set and swept")
            pvals = _substitute(_plain(pvals), params, missing)
            if not isinstance(pvals, list) or not pvals:
                problem(sl, node_id, f"sweep {pname!r} needs a non-empty list of values, got {pvals!r}")
                continue
            sweep_values[pname] = (pvals, sl)
        for pname, p in spec.params.items():
            if p.required and pname not in values and pname not in sweep_values:
                problem(klines.get("params", line), node_id, f"missing required param {pname!r} ({p.type_name}) of stage {spec.id}")
        checked = {}
        for pname, (v, pl) in values.items():
            ann = spec.params[pname].annotation
            if not check_type(v, ann):
                problem(pl, node_id, f"param {pname!r} of stage {spec.id} must be {spec.params[pname].type_name}, got {v!r}")
            else:
                checked[pname] = _coerce(v, ann)
        sweeps = {}
        for pname, (vals, sl) in sweep_values.items():
            ann = spec.params[pname].annotation
            bad = [v for v in vals if not check_type(v, ann)]
            if bad:
                problem(sl, node_id, f"sweep {pname!r} of stage {spec.id} takes {spec.params[pname].type_name}, got {bad[0]!r}")
            else:
                sweeps[pname] = [_coerce(v, ann) for v in vals]
        b["params"], b["sweeps"] = checked, sweeps

        tag = d.get("tag")
        if tag is not None:
            tag = _substitute(tag, params, missing)
            if not isinstance(tag, str) or "/" in tag or not tag:
                problem(klines.get("tag", line), node_id, f"tag must be a non-empty string without '/', got {tag!r}")
                tag = None
        b["tag"] = tag

        raw_inputs = d.get("inputs") or {}
        if not isinstance(raw_inputs, dict):
            problem(klines.get("inputs", line), node_id, "inputs must be a mapping of input: node (or node.attr, or a list)")
            raw_inputs = {}
        ilines = getattr(raw_inputs, "lines", {})
        inputs: dict[str, list[Ref]] = {}
        for iname, ref in raw_inputs.items():
            il = ilines.get(iname, line)
            if iname not in spec.inputs:
                problem(il, node_id, f"stage {spec.id} has no input {iname!r}{did_you_mean(iname, spec.inputs)}; "
                                     f"inputs: {', '.join(spec.inputs) or '(none: it is a source)'}")
                continue
            refs = ref if isinstance(ref, list) else [ref]
            parsed = []
            for r in refs:
                if not isinstance(r, str) or not r:
                    problem(il, node_id, f"input {iname!r} must name a node (or node.attr), got {r!r}")
                    continue
                target, _, attr = r.partition(".")
                if target not in nodes_doc:
                    problem(il, node_id, f"input {iname!r} refers to unknown node {target!r}"
                                         f"{did_you_mean(target, list(nodes_doc))}")
                    continue
                if target == node_id:
                    problem(il, node_id, f"input {iname!r} refers to the node itself (cycle: {node_id} -> {node_id})")
                    continue
                parsed.append(Ref(target, attr or None))
            if parsed:
                inputs[iname] = parsed
        for iname in spec.inputs:
            if iname not in raw_inputs and iname not in spec.optional_inputs:
                problem(klines.get("inputs", line), node_id, f"missing input {iname!r} of stage {spec.id}")
        b["inputs"] = inputs

    for line, node_id, name in unknown_refs:
        problem(line, node_id, f"unknown pipeline param ${{{name}}}{did_you_mean(name, params)}; "
                               f"params: {', '.join(params) or '(none)'}")
    for sname in secrets:
        if sname not in params:
            problem(lines.get("secrets"), None, f"secret {sname!r} is not a param{did_you_mean(sname, params)}")
    for pname in params:
        if pname not in used_params:
            problem(pline.get(pname), None, f"param {pname!r} is not used by any node")

    sources = [n for n, b in bases.items() if b["spec"].source]
    if len(sources) > 1:
        problem(bases[sources[1]]["line"], sources[1], f"a pipeline has one source stage; found {len(sources)}: {', '.join(sources)}")

    # cycles (on the unexpanded graph)
    deps = {n: {r.node for refs in b.get("inputs", {}).values() for r in refs} for n, b in bases.items()}
    cycle = build_order(deps)[1]
    if cycle:
        problem(bases[cycle[0]]["line"], cycle[0], f"cycle: {' -> '.join(cycle)}")

    if problems:
        secret_values = [str(params[n]) for n in secrets if n in params and params[n] not in (None, "")]
        for p in problems:
            p.message = redact(p.message, secret_values)
        raise ConfigError(problems)

    # expand sweeps
    expansions: dict[str, list[str]] = {}
    nodes: dict[str, Node] = {}
    for node_id, b in bases.items():
        spec = b["spec"]
        names = list(b["sweeps"])
        combos = list(itertools.product(*(b["sweeps"][n] for n in names))) if names else [()]
        expansions[node_id] = []
        for combo in combos:
            swept = dict(zip(names, combo))
            tag, in_tag = b["tag"], set()
            if tag and "{" in tag:
                in_tag = {n for n in names if "{" + n + "}" in tag}
                tag = tag.format_map(_TagParams({**b["params"], **swept}))
            segs = ([tag] if tag else []) + [f"{n}={_segment_value(v)}" for n, v in swept.items() if n not in in_tag]
            nid = node_id if not names else f"{node_id}[{','.join(f'{n}={_segment_value(v)}' for n, v in swept.items())}]"
            nodes[nid] = Node(
                id=nid, base=node_id, stage=spec.stage, impl=spec.impl,
                params={**b["params"], **swept}, inputs={}, segments=tuple(segs), line=b["line"],
                source=spec.source, sink=spec.is_sink, plugin=spec.plugin,
            )
            expansions[node_id].append(nid)
    for node_id, b in bases.items():
        for nid in expansions[node_id]:
            nodes[nid].inputs = {
                iname: [Ref(e, r.attr) for r in refs for e in expansions[r.node]] for iname, refs in b["inputs"].items()
            }
    order, _ = build_order({n: {r.node for refs in node.inputs.values() for r in refs} for n, node in nodes.items()})
    return Graph(
        name=str(name), description=doc.get("description") or "", file=fname, seed=int(seed),
        params=params, nodes=nodes, order=order, secrets=tuple(secrets),
    )
