"""flow: the small streaming DAG engine under meshmark. It knows nothing about meshes."""

from meshmark.flow.hookspecs import hookimpl
from meshmark.flow.stage import Emit, Param, StageContext, StageSpec, stage

__all__ = ["stage", "Emit", "Param", "StageContext", "StageSpec", "hookimpl", "__version__"]
from meshmark import __version__
