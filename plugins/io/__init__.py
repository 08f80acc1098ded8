"""Mesh I/O: OBJ, PLY (ASCII / binary), OFF and STL (ASCII / binary) readers and writers, and a synthetic
closed genus-0 test shape. Plain functions on arrays; the pipeline stages live in ``plugins/io/stages.py``.
"""

from meshmark.plugins.io.common import MeshFormatError
from meshmark.plugins.io.dispatch import SUPPORTED_EXTENSIONS, read_mesh, write_mesh
from meshmark.plugins.io.synthetic import icosphere, synthetic_shape

__all__ = ["read_mesh", "write_mesh", "MeshFormatError", "SUPPORTED_EXTENSIONS", "synthetic_shape", "icosphere"]
