"""The ``@stage`` decorator and :class:`StageSpec`.

A stage is a plain function (or a class) that the engine calls once per item::

    @stage("wavelet.analyze", "butterfly")
    def butterfly_analyze(signal, *, levels: int = 3):
        ...

* positional parameters are the stage's **inputs** (their names are what a YAML node's
  ``inputs:`` mapping binds);
* keyword-only parameters are its **params**, typed by their annotations and defaulted by
  their defaults (a param without a default is required);
* a keyword-only parameter named ``context`` receives the :class:`StageContext` and is not a
  param.

A class stage does its costly setup once per worker: its ``__init__`` keyword-only arguments
are the params, its ``__call__`` positional arguments the inputs. A class with a ``close()``
method is a *sink*: ``close()`` runs once when the stream has ended (it writes tables, figures).

A stage with no inputs is a *source* when declared ``source=True``: it returns (or yields)
the items of the stream, each optionally wrapped in :class:`Emit` to name its lineage key.
Any other stage may also return a generator; each yielded value becomes one item.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

from meshmark.flow.files import RunInputs

__all__ = ["stage", "StageSpec", "Param", "Emit", "StageContext", "STAGE_ATTR"]

STAGE_ATTR = "__meshmark_stage__"
_MISSING = inspect.Parameter.empty


@dataclasses.dataclass(frozen=True)
class Emit:
    """One item yielded by a source or generator stage.

    Parameters
    ----------
    value : object
        The item itself.
    key : str, optional
        Lineage segment for this item (``"bunny"`` for a source, ``"noise=0.003"`` for a
        generator). Defaults to the item's index in the stream.
    """

    value: Any
    key: str | None = None


@dataclasses.dataclass(frozen=True)
class Param:
    """A typed stage parameter derived from a keyword-only argument."""

    name: str
    annotation: Any
    default: Any = _MISSING

    @property
    def required(self) -> bool:
        return self.default is _MISSING

    @property
    def type_name(self) -> str:
        return type_name(self.annotation)

    def describe(self) -> dict:
        out = {"name": self.name, "type": self.type_name, "required": self.required}
        if not self.required:
            out["default"] = self.default
        return out


@dataclasses.dataclass
class StageSpec:
    """What the registry knows of one ``(stage, impl)`` pair."""

    stage: str
    impl: str
    target: Callable
    inputs: tuple[str, ...]
    optional_inputs: frozenset[str]
    params: dict[str, Param]
    doc: str
    source: bool = False
    is_class: bool = False
    is_sink: bool = False
    wants_context: bool = False
    plugin: str = "?"

    @property
    def family(self) -> str:
        return self.stage.split(".", 1)[0]

    @property
    def id(self) -> str:
        return f"{self.stage}:{self.impl}"

    def summary(self) -> str:
        return self.doc.strip().splitlines()[0] if self.doc.strip() else ""

    def describe(self) -> dict:
        return {
            "stage": self.stage,
            "impl": self.impl,
            "plugin": self.plugin,
            "kind": "source" if self.source else "sink" if self.is_sink else "transform",
            "inputs": list(self.inputs),
            "optional_inputs": sorted(self.optional_inputs),
            "params": [p.describe() for p in self.params.values()],
            "summary": self.summary(),
        }


@dataclasses.dataclass
class StageContext:
    """Run-time facts a stage may ask for by declaring a keyword-only ``context`` argument.

    Attributes
    ----------
    node : str
        Node id in the pipeline.
    key : str
        Lineage key of the current item (``""`` for once-per-run calls such as ``close``).
    run_dir : Path
        The run folder; stages write only below it (see :meth:`output_path`).
    seed : int
        The pipeline's seed.
    allowed_outputs : tuple of Path
        Extra files named on the command line that a stage may write.
    inputs : RunInputs
        The files the run reads (shared by every stage of the run); no stage writes them, even with
        ``--force``. Sources declare theirs with :meth:`register_input`; :meth:`input_path` registers
        the files it resolves.
    """

    node: str
    key: str = ""
    run_dir: Path = Path(".")
    seed: int = 0
    allowed_outputs: tuple[Path, ...] = ()
    force: bool = False
    pipeline_dir: Path | None = None
    messages: list = dataclasses.field(default_factory=list)
    inputs: RunInputs = dataclasses.field(default_factory=RunInputs)

    def output_path(self, name: str | Path) -> Path:
        """Resolve *name* for writing: inside the run folder, or a file named on the command line.

        Raises
        ------
        PermissionError
            When the path would leave the run folder and was not named on the command line.
        """
        p = Path(name)
        allowed = {a.resolve() for a in self.allowed_outputs}
        if p.is_absolute() or p.resolve() in allowed:
            if p.resolve() in allowed:
                return p.resolve()
            raise PermissionError(
                f"node {self.node!r} may not write {str(p)!r}: pipelines write only inside the run "
                f"folder {str(self.run_dir)!r} or to outputs named on the command line"
            )
        target = (self.run_dir / p).resolve()
        root = self.run_dir.resolve()
        if root != target and root not in target.parents:
            raise PermissionError(
                f"node {self.node!r} may not write {str(p)!r}: it leaves the run folder {str(root)!r}"
            )
        if target in self.inputs:
            raise FileExistsError(f"node {self.node!r} may not write {str(p)!r}: it is an input of this run, "
                                  f"never written even with --force")
        return target

    def input_path(self, name: str | Path) -> Path:
        """Resolve a relative input path against the pipeline's folder, then the working folder."""
        p = Path(name).expanduser()
        if not p.is_absolute() and self.pipeline_dir is not None and not p.exists():
            cand = self.pipeline_dir / p
            if cand.exists():
                self.inputs.add(cand)
                return cand
        if p.is_file():
            self.inputs.add(p)
        return p

    def register_input(self, path: str | Path) -> Path:
        """Declare *path* an input of the run: no stage of the run writes it, even with ``--force``.

        A source that reads a list of files registers them all before it emits its first item, so a
        writer downstream of the first item cannot replace the second before it is read.
        """
        self.inputs.add(path)
        return Path(path)

    def warn(self, message: str) -> None:
        """Record a warning; the runner prints it and keeps it in the manifest."""
        self.messages.append(message)


def type_name(annotation: Any) -> str:
    if annotation is _MISSING or annotation is Any:
        return "any"
    if isinstance(annotation, str):
        return annotation
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in typing.get_args(annotation))
    if origin is not None:
        args = ", ".join(type_name(a) for a in typing.get_args(annotation))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if annotation is type(None):
        return "null"
    return getattr(annotation, "__name__", str(annotation))


def _signature_parts(fn: Callable, *, skip_self: bool):
    sig = inspect.signature(fn)
    hints = typing.get_type_hints(fn) if not isinstance(fn, type) else {}
    inputs: list[str] = []
    optional: set[str] = set()
    params: dict[str, Param] = {}
    wants_context = False
    for i, (name, p) in enumerate(sig.parameters.items()):
        if skip_self and i == 0:
            continue
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD):
            inputs.append(name)
            if p.default is not _MISSING:
                optional.add(name)
        elif p.kind is p.KEYWORD_ONLY:
            if name == "context":
                wants_context = True
                continue
            params[name] = Param(name, hints.get(name, p.annotation), p.default)
        elif p.kind is p.VAR_POSITIONAL:
            raise TypeError(f"stage {fn.__qualname__}: *args inputs are not supported")
    return tuple(inputs), frozenset(optional), params, wants_context


def stage(name: str, impl: str = "default", *, source: bool = False, doc: str | None = None):
    """Mark a function or class as the implementation *impl* of stage *name*.

    Parameters
    ----------
    name : str
        ``family.name``, e.g. ``"wavelet.analyze"``.
    impl : str
        Implementation name, e.g. ``"butterfly"``; YAML picks it per node.
    source : bool
        The stage starts a stream (takes no inputs, yields items).
    doc : str, optional
        One-paragraph description; defaults to the docstring.
    """
    if "." not in name or not all(part for part in name.split(".", 1)):
        raise ValueError(f"stage name must be 'family.name', got {name!r}")

    def decorate(target):
        is_class = isinstance(target, type)
        if is_class:
            init_inputs, _, params, ctx_init = _signature_parts(target.__init__, skip_self=True)
            if init_inputs:
                raise TypeError(f"stage class {target.__qualname__}: __init__ takes keyword-only params only")
            inputs, optional, _, ctx_call = _signature_parts(target.__call__, skip_self=True)
            if ctx_call:
                raise TypeError(f"stage class {target.__qualname__}: take 'context' in __init__, not __call__")
            # type hints of __init__ are needed for params
            hints = typing.get_type_hints(target.__init__)
            params = {k: Param(k, hints.get(k, v.annotation), v.default) for k, v in params.items()}
            wants_context = ctx_init
            is_sink = callable(getattr(target, "close", None))
        else:
            inputs, optional, params, wants_context = _signature_parts(target, skip_self=False)
            is_sink = False
        if source and inputs:
            raise TypeError(f"source stage {name}:{impl} must take no inputs, got {inputs}")
        spec = StageSpec(
            stage=name,
            impl=impl,
            target=target,
            inputs=inputs,
            optional_inputs=optional,
            params=params,
            doc=inspect.cleandoc(doc or target.__doc__ or ""),
            source=source,
            is_class=is_class,
            is_sink=is_sink,
            wants_context=wants_context,
        )
        specs = list(getattr(target, STAGE_ATTR, ()))
        specs.append(spec)
        setattr(target, STAGE_ATTR, tuple(specs))
        return target

    return decorate
