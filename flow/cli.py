"""The ``meshmark`` command line: ``run``, ``check``, ``stages``, ``plugins`` and plugin commands.

Mesh commands (``embed``, ``extract``, ``inspect``, ``compress``, ...) are added by plugins
through the ``meshmark_cli_commands`` hook, so they are thin wrappers over shipped pipelines.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

from meshmark.flow import __version__
from meshmark.flow.config import parse_overrides
from meshmark.flow.errors import ConfigError, ExitCode, MeshmarkError
from meshmark.flow.execute import build_graph, executors, run_pipeline

__all__ = ["main", "build_parser"]


def _print_result(result, run_dir, *, quiet: bool, debug: bool = False) -> None:
    if not quiet:
        print(result.summary_table(), file=sys.stderr)
    for nid, st in result.stats.items():
        for w in st.warnings[:5]:
            print(f"warning: {nid}: {w}", file=sys.stderr)
    shown = 0
    for f in result.failures:
        if f.upstream:
            continue
        if shown < 10:
            print(f"error: {f.error}", file=sys.stderr)
            if debug and f.detail:
                print(f.detail.rstrip(), file=sys.stderr)
        shown += 1
    if shown > 10:
        print(f"... and {shown - 10} more failures (see {run_dir / 'manifest.json'})", file=sys.stderr)
    if result.interrupted:
        print(f"interrupted: {len(result.items)} items finished (see {run_dir / 'items.jsonl'})", file=sys.stderr)
    if not quiet:
        print(f"run folder: {run_dir}", file=sys.stderr)


def cmd_run(args, plugins) -> int:
    overrides = parse_overrides(args.set)
    options = {}
    if args.executor == "dask":
        options = {"scheduler": args.scheduler, "workers": args.workers}
    result, run_dir = run_pipeline(
        args.pipeline, overrides=overrides, out=args.out, executor=args.executor, executor_options=options,
        quiet=args.quiet, plugins=plugins, force=args.force, argv=sys.argv[1:],
    )
    _print_result(result, run_dir, quiet=args.quiet, debug=bool(getattr(args, "debug", False)))
    if args.json:
        print(json.dumps({"ok": result.ok, "run_dir": str(run_dir), "items": len(result.items),
                          "failures": [f.error for f in result.failures if not f.upstream]}))
    return result.exit_code


def cmd_check(args, plugins) -> int:
    graph = build_graph(args.pipeline, plugins, parse_overrides(args.set))
    if args.json:
        print(json.dumps(graph.to_dict(), indent=2, default=str))
    else:
        print(graph.render())
        print("ok: the pipeline is valid")
    return ExitCode.OK


def cmd_stages(args, plugins) -> int:
    specs = plugins.registry.specs()
    if args.json:
        print(json.dumps([s.describe() for s in specs], indent=2, default=repr))
        return ExitCode.OK
    current = None
    for s in specs:
        if s.stage != current:
            current = s.stage
            print(f"{s.stage}")
        kind = " (source)" if s.source else " (sink)" if s.is_sink else ""
        print(f"  {s.impl}{kind}  [{s.plugin}]  {s.summary()}")
        if s.inputs:
            print(f"      inputs: {', '.join(s.inputs)}")
        for p in s.params.values():
            default = "required" if p.required else f"default {p.default!r}"
            print(f"      --{p.name}: {p.type_name} ({default})")
    return ExitCode.OK


def cmd_plugins(args, plugins) -> int:
    rows = []
    for name, info in sorted(plugins.infos.items()):
        stages = sorted({f"{s.stage}:{s.impl}" for s in plugins.registry.by_plugin(name)})
        rows.append({"name": name, "distribution": info.distribution, "version": info.version,
                     "builtin": info.builtin, "stages": stages})
    errors = [{"name": e.name, "distribution": e.distribution, "version": e.version,
               "entry_point": e.entry_point, "error": e.error} for e in plugins.errors]
    if args.json:
        print(json.dumps({"plugins": rows, "errors": errors}, indent=2))
        return ExitCode.OK
    for r in rows:
        print(f"{r['name']}  {r['distribution']} {r['version']}  ({len(r['stages'])} stages)")
        for s in r["stages"]:
            print(f"    {s}")
    for e in errors:
        print(f"BROKEN {e['name']}  {e['distribution']} {e['version']}  {e['entry_point']}: {e['error']}")
    return ExitCode.OK


def build_parser(plugins=None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meshmark", description="Robust keyed watermarks for 3D triangle meshes.")
    parser.add_argument("--version", action="version", version=f"meshmark {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("run", help="run a YAML pipeline (a file or a shipped name such as 'paper')")
    p.add_argument("pipeline")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a pipeline param")
    p.add_argument("--out", help="run folder (default runs/<name>-<time>)")
    p.add_argument("--executor", default="local", choices=sorted(executors()))
    p.add_argument("--scheduler", help="dask scheduler address (tcp://HOST:PORT); default: a local cluster")
    p.add_argument("--workers", type=int, default=2, help="workers of the local dask cluster")
    p.add_argument("--force", action="store_true", help="let stages overwrite existing output files")
    p.add_argument("--quiet", "-q", action="store_true")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(handler=cmd_run)

    p = sub.add_parser("check", help="validate a pipeline and print the expanded graph; runs nothing")
    p.add_argument("pipeline")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_check)

    p = sub.add_parser("stages", help="list every stage, its implementations and parameters")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_stages)

    p = sub.add_parser("plugins", help="list installed plugins, their versions and stages")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_plugins)

    if plugins is not None:
        plugins.manager.hook.meshmark_cli_commands(subparsers=sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("MESHMARK_DEBUG")
    from meshmark.flow.plugins import load_plugins

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            plugins = load_plugins()
        except MeshmarkError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.exit_code
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    parser = build_parser(plugins)
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return ExitCode.BAD_INPUT
    try:
        args.debug = bool(getattr(args, "debug", False) or debug)
        return int(args.handler(args, plugins) or ExitCode.OK)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return ExitCode.INTERRUPTED
    except ConfigError as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (MeshmarkError, ValueError, OSError, PermissionError) as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", ExitCode.BAD_INPUT)
    except Exception as exc:  # noqa: BLE001
        if debug:
            raise
        print(f"error: unexpected {type(exc).__name__}: {exc} (rerun with --debug for the traceback)", file=sys.stderr)
        return ExitCode.INTERNAL


def run() -> None:
    """Console entry point: :func:`main`, then a prompt exit.

    Tearing down an interpreter that loaded numpy, scipy and libigl takes 70-150 ms (module
    dictionaries, caches of large arrays), a tenth of a whole ``meshmark embed`` of a mid-size
    mesh. Everything the command wrote is closed by then; what is left is run here explicitly
    -- the ``atexit`` hooks (temporary folders, a Dask cluster's shutdown), logging, the
    standard streams -- and the process ends with ``os._exit``. ``MESHMARK_SLOW_EXIT=1`` keeps
    the ordinary interpreter shutdown.
    """
    code = main()
    if os.environ.get("MESHMARK_SLOW_EXIT"):
        sys.exit(code)
    import atexit
    import logging

    atexit._run_exitfuncs()
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said
            pass
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
