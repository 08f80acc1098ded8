"""Lossy compression attacks: Draco round trip."""

from __future__ import annotations

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = ["draco"]


def draco(V, F, quantization_bits: int = 11, compression_level: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Encode with Google Draco (``DracoPy``) and decode again.

    Draco quantizes positions on the bounding cube to ``quantization_bits`` bits and may re-order
    vertices and faces (and merge duplicate positions), so the result need not correspond index by index.

    Returns
    -------
    V2 : (n', 3) float64
    F2 : (m', 3) int64
    """
    import DracoPy

    V, F = as_mesh_arrays(V, F)
    if int(quantization_bits) != quantization_bits or not 1 <= quantization_bits <= 30:
        raise ValueError(f"quantization_bits must be an integer in 1..30, got {quantization_bits!r}")
    buffer = DracoPy.encode(
        V,
        F.astype(np.uint32),
        quantization_bits=int(quantization_bits),
        compression_level=int(compression_level),
    )
    mesh = DracoPy.decode(buffer)
    V2 = np.asarray(mesh.points, dtype=np.float64).reshape(-1, 3)
    F2 = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    return as_mesh_arrays(V2, F2)
