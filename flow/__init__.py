"""flow: the small streaming DAG engine under meshmark. It knows nothing about meshes."""

from flow.hookspecs import hookimpl
from flow.stage import Emit, Param, StageContext, StageSpec, stage

__all__ = ["stage", "Emit", "Param", "StageContext", "StageSpec", "hookimpl", "__version__"]
__version__ = "0.1.0"
