"""Validate: parsed pipeline data -> checked node drafts, with every problem found at once.

Each problem names the file, the line and the node, says what is wrong and, where it can, what to
write instead ("did you mean"). A value that comes from the pipeline's ``params:`` (a node writes
``impl: "${wavelet}"``) is reported at the line where the value is written -- or at the ``--set``
that gave it -- and names the node and line that use it.
"""

from __future__ import annotations

import inspect
import re
import types
import typing
from pathlib import Path
from typing import Any

from meshmark.flow.errors import Problem, RegistryError, did_you_mean
from meshmark.flow.expand import PARAM_REF, NodeDraft, refs_in, substitute
from meshmark.flow.graph import Ref, build_order
from meshmark.flow.parse import MAX_DEPTH, nesting_depth, plain
from meshmark.flow.redact import is_secret_name
from meshmark.flow.registry import StageRegistry
from meshmark.flow.templates import MalformedTemplateError, TemplateError, check_template

__all__ = ["TOP_KEYS", "NODE_KEYS", "check_type", "coerce", "Header", "Validator"]

TOP_KEYS = ("pipeline", "description", "seed", "params", "secrets", "nodes")
NODE_KEYS = ("stage", "impl", "params", "inputs", "sweep", "tag", "description")
NODE_ID = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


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


def coerce(value, annotation):
    """Ints given for float params become floats; lists for tuple params become tuples."""
    if annotation is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        for a in typing.get_args(annotation):
            if check_type(value, a):
                return coerce(value, a)
    if origin is list and isinstance(value, list | tuple):
        (a,) = typing.get_args(annotation) or (Any,)
        return [coerce(v, a) for v in value]
    if origin is tuple and isinstance(value, list | tuple):
        return tuple(value)
    return value


def _suggest(value, annotation) -> str:
    """A did-you-mean among the choices of a ``Literal`` annotation (also inside ``X | None``)."""
    if not isinstance(value, str):
        return ""
    choices = []
    for a in (annotation, *typing.get_args(annotation)):
        if typing.get_origin(a) is typing.Literal:
            choices += [c for c in typing.get_args(a) if isinstance(c, str)]
    return did_you_mean(value, choices) if choices else ""


def _is_path_param(name: str) -> bool:
    return name == "path" or name.endswith("_path")


class Header:
    """The pipeline-level entries: name, description, seed, params (with their lines), secrets."""

    def __init__(self):
        self.name = ""
        self.description = ""
        self.seed = 0
        self.params: dict[str, Any] = {}
        self.param_lines: dict[str, int | None] = {}
        self.overridden: set[str] = set()
        self.secrets: list[str] = []
        self.declared_secrets: list[str] = []


class Validator:
    """Checks one parsed pipeline; :attr:`problems` collects everything found."""

    def __init__(self, fname: str, registry: StageRegistry):
        self.fname, self.registry = fname, registry
        self.problems: list[Problem] = []
        self.header = Header()
        self.used: set[str] = set()
        self.unknown_refs: list[tuple[int | None, str, str]] = []

    def problem(self, line, node, message) -> None:
        self.problems.append(Problem(self.fname, line, node, message))

    def value_problem(self, line, node: str, raw, used_as: str, message: str, short: str | None = None) -> None:
        """A problem with a value; when it came from a pipeline param, report it where that is written.

        *short* is the message without the node's own wording (``used_as`` already says where it goes).
        """
        refs = [r for r in refs_in(raw) if r in self.header.params]
        if not refs:
            self.problem(line, node, message)
            return
        message = short or message
        name = refs[0]
        if name in self.header.overridden:
            self.problems.append(Problem(f"--set {name}", None, None,
                                         f"used by node {node!r} ({self.fname}:{line}) as {used_as}: {message}"))
        else:
            self.problems.append(Problem(self.fname, self.header.param_lines.get(name), None,
                                         f"param {name!r}, used by node {node!r} (line {line}) as {used_as}: {message}"))

    # -- the top level ---------------------------------------------------------------------

    def read_header(self, doc: dict, overrides: dict | None) -> Header:
        h, lines = self.header, getattr(doc, "lines", {})
        for key in doc:
            if key not in TOP_KEYS:
                self.problem(lines.get(key), None,
                             f"unknown key {key!r}{did_you_mean(key, TOP_KEYS)}; allowed: {', '.join(TOP_KEYS)}")
        name = doc.get("pipeline") or Path(self.fname).stem
        if not isinstance(name, str):
            self.problem(lines.get("pipeline"), None, f"pipeline (the name) must be a string, got {type(name).__name__}")
            name = Path(self.fname).stem
        h.name = name
        h.description = doc.get("description") or ""
        if not isinstance(h.description, str):
            self.problem(lines.get("description"), None, "description must be a string")
            h.description = ""
        secrets = doc.get("secrets") or []
        if not isinstance(secrets, list) or not all(isinstance(x, str) for x in secrets):
            self.problem(lines.get("secrets"), None, "secrets must be a list of param names, e.g. secrets: [key]")
            secrets = []
        h.declared_secrets = list(secrets)
        seed = doc.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool):
            self.problem(lines.get("seed"), None, f"seed must be an integer, got {seed!r}")
            seed = 0
        h.seed = seed
        self._read_params(doc.get("params") or {}, lines, overrides or {})
        h.secrets = h.declared_secrets + [p for p in h.params if is_secret_name(p) and p not in h.declared_secrets]
        return h

    def _read_params(self, params, lines: dict, overrides: dict) -> None:
        h = self.header
        if not isinstance(params, dict):
            self.problem(lines.get("params"), None, "params must be a mapping of name: value")
            params = {}
        h.param_lines = dict(getattr(params, "lines", {}))
        h.params = {k: plain(v) for k, v in params.items()}
        for key, value in overrides.items():
            if key not in h.params:
                self.problem(None, None, f"--set {key}: the pipeline has no param {key!r}{did_you_mean(key, h.params)}; "
                                         f"params: {', '.join(map(str, h.params)) or '(none)'}")
                continue
            if nesting_depth(value) > MAX_DEPTH:
                self.problem(None, None, f"--set {key}: the value is nested deeper than {MAX_DEPTH} levels; "
                                         "give a flat value or list")
                continue
            h.params[key] = value
            h.overridden.add(key)

    # -- one node ---------------------------------------------------------------------------

    def missing(self, node_id: str, line):
        return lambda name: self.unknown_refs.append((line, node_id, name))

    def resolve(self, node_id, spec_doc, line) -> NodeDraft | None:
        """The node's stage and impl, and its unknown keys."""
        node_id = str(node_id)
        if not NODE_ID.match(node_id):
            self.problem(line, node_id, "node ids are letters, digits, '_' and '-', starting with a letter or '_'")
        if not isinstance(spec_doc, dict):
            self.problem(line, node_id, "a node is a mapping with at least 'stage' (e.g. {stage: mesh.prepare})")
            return None
        klines = getattr(spec_doc, "lines", {})
        for key in spec_doc:
            if key not in NODE_KEYS:
                self.problem(klines.get(key, line), node_id,
                             f"unknown key {key!r}{did_you_mean(key, NODE_KEYS)}; allowed: {', '.join(NODE_KEYS)}")
        stage_name = spec_doc.get("stage")
        if not isinstance(stage_name, str):
            self.problem(line, node_id, "missing 'stage' (e.g. stage: wavelet.analyze)")
            return None
        raw_impl = spec_doc.get("impl")
        impl = raw_impl
        if isinstance(impl, str) and PARAM_REF.search(impl):
            impl = substitute(impl, self.header.params, self.missing(node_id, line))
            self.used.update(refs_in(raw_impl))
        impl_line = klines.get("impl", line)
        if impl is not None and not isinstance(impl, str):
            self.value_problem(impl_line, node_id, raw_impl, "impl", f"impl must be a string, got {impl!r}")
            return None
        try:
            spec = self.registry.get(stage_name, impl)
        except RegistryError as exc:
            if impl and stage_name in self.registry.stages():
                self.value_problem(impl_line, node_id, raw_impl, "impl", str(exc))
            else:
                self.problem(klines.get("stage", line), node_id, str(exc))
            return None
        for key in ("params", "sweep", "tag"):
            self.used.update(refs_in(spec_doc.get(key)))
        return NodeDraft(id=node_id, line=line, spec=spec)

    def node_params(self, d: NodeDraft, doc: dict, klines: dict) -> None:
        spec, line = d.spec, d.line
        raw_params = doc.get("params") or {}
        if not isinstance(raw_params, dict):
            self.problem(klines.get("params", line), d.id, "params must be a mapping of name: value")
            raw_params = {}
        plines = getattr(raw_params, "lines", {})
        secrets = set(self.header.secrets)
        d.secret_params = tuple(p for p, raw in raw_params.items() if secrets & set(refs_in(raw)))
        sweeping = set(doc.get("sweep") or {}) if isinstance(doc.get("sweep"), dict) else set()
        for pname, raw in raw_params.items():
            pl = plines.get(pname, line)
            if pname not in spec.params:
                self.problem(pl, d.id, f"stage {spec.id} has no param {pname!r}{did_you_mean(pname, spec.params)}; "
                                       f"params: {', '.join(spec.params) or '(none)'}")
                continue
            value = substitute(plain(raw), self.header.params, self.missing(d.id, pl))
            ann = spec.params[pname].annotation
            if not check_type(value, ann):
                wanted = f"{spec.params[pname].type_name}, got {value!r}{_suggest(value, ann)}"
                self.value_problem(pl, d.id, raw, f"its param {pname!r}",
                                   f"param {pname!r} of stage {spec.id} must be {wanted}",
                                   short=f"stage {spec.id} takes {wanted}")
                continue
            if _is_path_param(pname) and isinstance(value, str):
                try:
                    check_template(value, what=f"path template of param {pname!r}")
                except MalformedTemplateError:
                    pass  # an input path with a lone brace; a writing stage refuses it as a template
                except TemplateError as exc:
                    self.value_problem(pl, d.id, raw, f"its param {pname!r}", str(exc))
                    continue
            d.params[pname] = coerce(value, ann)
        for pname, p in spec.params.items():
            if p.required and pname not in raw_params and pname not in sweeping:
                self.problem(klines.get("params", line), d.id,
                             f"missing required param {pname!r} ({p.type_name}) of stage {spec.id}: add it under params:")

    def node_sweeps(self, d: NodeDraft, doc: dict, klines: dict) -> None:
        spec, line = d.spec, d.line
        sweep = doc.get("sweep") or {}
        if not isinstance(sweep, dict):
            self.problem(klines.get("sweep", line), d.id, "sweep must be a mapping of param: [values]")
            return
        slines = getattr(sweep, "lines", {})
        for pname, raw in sweep.items():
            sl = slines.get(pname, line)
            if pname not in spec.params:
                self.problem(sl, d.id, f"cannot sweep {pname!r}: stage {spec.id} has no such param"
                                       f"{did_you_mean(pname, spec.params)}")
                continue
            if isinstance(doc.get("params"), dict) and pname in doc["params"]:
                self.problem(sl, d.id, f"param {pname!r} is both set and swept: keep one")
            values = substitute(plain(raw), self.header.params, self.missing(d.id, sl))
            if not isinstance(values, list) or not values:
                self.value_problem(sl, d.id, raw, f"its sweep {pname!r}",
                                   f"sweep {pname!r} needs a non-empty list of values, got {values!r}")
                continue
            ann = spec.params[pname].annotation
            bad = [v for v in values if not check_type(v, ann)]
            if bad:
                self.value_problem(sl, d.id, raw, f"its sweep {pname!r}",
                                   f"sweep {pname!r} of stage {spec.id} takes {spec.params[pname].type_name}, "
                                   f"got {bad[0]!r}")
                continue
            d.sweeps[pname] = [coerce(v, ann) for v in values]

    def node_tag(self, d: NodeDraft, doc: dict, klines: dict) -> None:
        raw = doc.get("tag")
        if raw is None:
            return
        tl = klines.get("tag", d.line)
        tag = substitute(raw, self.header.params, self.missing(d.id, tl))
        if not isinstance(tag, str) or "/" in tag or not tag:
            self.value_problem(tl, d.id, raw, "its tag", f"tag must be a non-empty string without '/', got {tag!r}")
            return
        try:
            check_template(tag, what="tag")
        except TemplateError as exc:
            self.value_problem(tl, d.id, raw, "its tag", str(exc))
            return
        d.tag = tag

    def node_inputs(self, d: NodeDraft, doc: dict, klines: dict, node_ids) -> None:
        spec, line = d.spec, d.line
        raw_inputs = doc.get("inputs") or {}
        if not isinstance(raw_inputs, dict):
            self.problem(klines.get("inputs", line), d.id,
                         "inputs must be a mapping of input: node (or node.attr, or a list)")
            raw_inputs = {}
        ilines = getattr(raw_inputs, "lines", {})
        for iname, ref in raw_inputs.items():
            il = ilines.get(iname, line)
            if iname not in spec.inputs:
                self.problem(il, d.id, f"stage {spec.id} has no input {iname!r}{did_you_mean(iname, spec.inputs)}; "
                                       f"inputs: {', '.join(spec.inputs) or '(none: it is a source)'}")
                continue
            parsed = [r for r in map(lambda r: self._ref(d.id, iname, il, r, node_ids),
                                     ref if isinstance(ref, list) else [ref]) if r is not None]
            if parsed:
                d.inputs[iname] = parsed
        for iname in spec.inputs:
            if iname not in raw_inputs and iname not in spec.optional_inputs:
                self.problem(klines.get("inputs", line), d.id,
                             f"missing input {iname!r} of stage {spec.id}: add it under inputs:")

    def _ref(self, node_id: str, iname: str, line, ref, node_ids) -> Ref | None:
        if not isinstance(ref, str) or not ref:
            self.problem(line, node_id, f"input {iname!r} must name a node (or node.attr), got {ref!r}")
            return None
        target, _, attr = ref.partition(".")
        if target not in node_ids:
            self.problem(line, node_id, f"input {iname!r} refers to unknown node {target!r}"
                                        f"{did_you_mean(target, list(node_ids))}")
            return None
        if target == node_id:
            self.problem(line, node_id, f"input {iname!r} refers to the node itself (cycle: {node_id} -> {node_id})")
            return None
        return Ref(target, attr or None)

    # -- the whole graph --------------------------------------------------------------------

    def validate_nodes(self, nodes_doc: dict) -> dict[str, NodeDraft]:
        nlines = getattr(nodes_doc, "lines", {})
        drafts: dict[str, NodeDraft] = {}
        docs = {}
        for node_id, spec_doc in nodes_doc.items():
            d = self.resolve(node_id, spec_doc, nlines.get(node_id))
            if d is not None:
                drafts[d.id], docs[d.id] = d, spec_doc
        node_ids = [str(n) for n in nodes_doc]
        for node_id, d in drafts.items():
            doc = docs[node_id]
            klines = getattr(doc, "lines", {})
            self.node_params(d, doc, klines)
            self.node_sweeps(d, doc, klines)
            self.node_tag(d, doc, klines)
            self.node_inputs(d, doc, klines, node_ids)
        return drafts

    def final_checks(self, drafts: dict[str, NodeDraft], doc_lines: dict) -> None:
        h = self.header
        for line, node_id, name in self.unknown_refs:
            self.problem(line, node_id, f"unknown pipeline param ${{{name}}}{did_you_mean(name, h.params)}; "
                                        f"params: {', '.join(map(str, h.params)) or '(none)'}")
        for sname in h.declared_secrets:
            if sname not in h.params:
                self.problem(doc_lines.get("secrets"), None, f"secret {sname!r} is not a param{did_you_mean(sname, h.params)}")
        for pname in h.params:
            if pname not in self.used:
                self.problem(h.param_lines.get(pname), None, f"param {pname!r} is not used by any node: remove it")
        sources = [n for n, d in drafts.items() if d.spec.source]
        if len(sources) > 1:
            self.problem(drafts[sources[1]].line, sources[1],
                         f"a pipeline has one source stage; found {len(sources)}: {', '.join(sources)}")
        deps = {n: {r.node for refs in d.inputs.values() for r in refs} for n, d in drafts.items()}
        cycle = build_order(deps)[1]
        if cycle:
            self.problem(drafts[cycle[0]].line, cycle[0], f"cycle: {' -> '.join(cycle)}")
