"""The hook specifications of meshmark: one marker pair for the whole project.

A plugin (built-in or third-party) is a module or object with ``@hookimpl`` functions. It is
found through the entry-point group ``meshmark.plugins``.
"""

from __future__ import annotations

import pluggy

PROJECT = "meshmark"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def meshmark_register_stages(registry) -> None:
    """Called once when the registry is built, to add this plugin's stages.

    :param registry: the :class:`flow.registry.StageRegistry`; call ``registry.add(fn_or_class)``
        for each object decorated with ``@flow.stage`` (or ``registry.add_module(module)``).
    """


@hookspec
def meshmark_pipeline_dirs() -> list:
    """Called when a pipeline is looked up by name, to add folders of YAML pipelines.

    :return: a list of folders (``str`` or ``pathlib.Path``) holding ``NAME.yaml`` files.
    """


@hookspec
def meshmark_cli_commands(subparsers) -> None:
    """Called when the command line is built, to add sub-commands.

    :param subparsers: the ``argparse`` sub-parsers object; add parsers with
        ``subparsers.add_parser(...)`` and ``set_defaults(handler=fn)`` where
        ``fn(args, plugins) -> int`` returns the exit code.
    """
