"""The paper's compressor (section 2): edge-collapse decimation + a small MLFF network, run with onnxruntime.

* :mod:`meshmark.plugins.compress.decimate` -- quadric edge collapse to the paper's max face ratio, with topology checks.
* :mod:`meshmark.plugins.compress.mlff` -- the shipped ONNX encoder/decoder (onnxruntime only, no torch).
* :mod:`meshmark.plugins.compress.mmz` -- the ``.mmz`` compressed file and ``compress_mesh`` / ``decompress_mesh``.
* :mod:`meshmark.plugins.compress.train` -- training in torch and ONNX export (the ``train`` extra; imported lazily).

Pipeline stages live in :mod:`meshmark.plugins.compress.stages`.
"""

from meshmark.plugins.compress.decimate import DecimationError, closed_manifold, decimate_mesh
from meshmark.plugins.compress.mlff import DEFAULT_MODEL, MLFFModel, ModelError, load_model
from meshmark.plugins.compress.mmz import (
    CompressedFileError,
    compress_file,
    compress_mesh,
    decompress_file,
    decompress_mesh,
    read_header,
    vertex_errors,
)

__all__ = [
    "CompressedFileError",
    "closed_manifold",
    "DecimationError",
    "DEFAULT_MODEL",
    "MLFFModel",
    "ModelError",
    "compress_file",
    "compress_mesh",
    "decimate_mesh",
    "decompress_file",
    "decompress_mesh",
    "load_model",
    "read_header",
    "train_compressor",
    "vertex_errors",
]


def train_compressor(out_dir, **kwargs) -> dict:
    """Train and export the MLFF network (needs torch); see :func:`plugins.compress.train.train_compressor`."""
    from meshmark.plugins.compress.train import train_compressor as _train

    return _train(out_dir, **kwargs)
