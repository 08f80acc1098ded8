"""The mesh item that flows between stages, and validation of (V, F) arrays at the boundary."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Mesh", "as_mesh_arrays", "bounding_box_diagonal"]


@dataclasses.dataclass
class Mesh:
    """A triangle mesh as it travels through a pipeline.

    Attributes
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangle corner indices into ``V``.
    name : str
        Short name (the file stem for meshes read from disk); the first segment of lineage keys.
    path : str or None
        Where it was read from, if anywhere.
    meta : dict
        Free-form facts gathered on the way (format, repairs, ...). Plain data only.
    document : plugins.io.document.MeshDocument or None
        The file this mesh was read from, kept whole (attributes, polygons, layout) so that ``io.write``
        can write the same file back with only the positions changed; carried by :meth:`replace`.
    """

    V: np.ndarray
    F: np.ndarray
    name: str = "mesh"
    path: str | None = None
    meta: dict = dataclasses.field(default_factory=dict)
    document: object | None = dataclasses.field(default=None, repr=False, compare=False)

    def __post_init__(self):
        self.V, self.F = as_mesh_arrays(self.V, self.F)

    @property
    def n_vertices(self) -> int:
        return int(self.V.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.F.shape[0])

    def replace(self, **changes) -> Mesh:
        """A copy with some fields changed (stages never mutate their inputs)."""
        meta = dict(self.meta)
        meta.update(changes.pop("meta", {}))
        return dataclasses.replace(self, meta=meta, **changes)

    def __repr__(self) -> str:
        return f"Mesh({self.name!r}, V={self.V.shape}, F={self.F.shape})"


def as_mesh_arrays(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Check and convert (V, F) to ``(n, 3) float64`` and ``(m, 3) int64``.

    Raises
    ------
    ValueError
        With what was expected and what came.
    """
    V = np.asarray(V)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or not (np.issubdtype(V.dtype, np.floating) or np.issubdtype(V.dtype, np.integer)):
        raise ValueError(f"V must be (n, 3) float, got {V.shape} {V.dtype}")
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        if F.size == 0 and F.ndim == 2 and F.shape[1] == 3:
            F = F.astype(np.int64)
        else:
            raise ValueError(f"F must be (m, 3) int, got {F.shape} {F.dtype}")
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if not np.isfinite(V).all():
        bad = int((~np.isfinite(V)).any(axis=1).sum())
        raise ValueError(f"V has {bad} vertices with NaN or infinite coordinates")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise ValueError(
            f"F indexes vertices outside 0..{V.shape[0] - 1} (min {int(F.min())}, max {int(F.max())})"
        )
    return V, F


def bounding_box_diagonal(V: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box of ``V``."""
    V = np.asarray(V, dtype=float)
    if V.size == 0:
        return 0.0
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
