"""Mesh I/O: OBJ, PLY (ASCII / binary), OFF, STL (ASCII / binary), glTF 2.0 (.gltf / .glb) and 3MF readers
and writers (gzip and zip too), documents that write a file back with only its positions changed, and a
synthetic closed genus-0 test shape. Plain functions on arrays; the pipeline stages live in ``plugins/io/stages.py``.
"""

from meshmark.plugins.io.common import MeshFormatError
from meshmark.plugins.io.dispatch import SUPPORTED_EXTENSIONS, read_mesh, write_mesh
from meshmark.plugins.io.document import MeshDocument, read_document, render_document, write_document
from meshmark.plugins.io.synthetic import icosphere, synthetic_shape

__all__ = ["read_mesh", "write_mesh", "MeshFormatError", "SUPPORTED_EXTENSIONS", "synthetic_shape", "icosphere",
           "MeshDocument", "read_document", "render_document", "write_document"]
