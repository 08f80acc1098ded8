"""``python -m meshmark``: the command line."""

from meshmark.flow.cli import run

run()
