"""The watermark channel: from a normal-displacement field on the samples to the mesh and back.

Embedding writes a scalar field ``δ`` on the ``N`` samples of the sphere; each sample ``k`` is
pushed by ``δ_k n_k`` along the surface normal there, and the mesh's own vertices follow by
barycentric interpolation on the sample mesh (:func:`plugins.sample.signal_to_vertices`), so the
mesh keeps its connectivity.

Extraction measures, for each reference sample point ``p_k``, the closest point ``c_k`` of the
(registered) suspect surface and reads ``m_k = <c_k - p_k, n_k>``; a sample whose closest point
is farther than ``max_distance`` is an erasure (cropped away). This never looks at the suspect's
connectivity, so it survives re-meshing.

:func:`roundtrip_operator` is the linear map ``δ -> m`` for the unattacked marked mesh
(``interpolate to the vertices, then read back at the samples``): the embedder uses it to measure
how much of each wavelet band survives the trip onto the mesh's vertices (its *gain*).
"""

from __future__ import annotations

import dataclasses

import igl
import numpy as np
import scipy.sparse as sp
from meshmark.plugins.geometry import vertex_areas
from meshmark.plugins.sample.sampling import SphericalSampling

__all__ = ["Channel", "measure_normal_displacement", "SuspectSurface", "vertex_areas"]


def _interpolation_matrix(corners: np.ndarray, bary: np.ndarray, n_columns: int) -> sp.csr_matrix:
    rows = np.repeat(np.arange(corners.shape[0]), 3)
    return sp.csr_matrix((bary.reshape(-1), (rows, corners.reshape(-1))), shape=(corners.shape[0], n_columns))


@dataclasses.dataclass(eq=False)
class Channel:
    """Linear maps between the sample field and the mesh vertices of one sampling.

    Attributes
    ----------
    to_vertices : (n, N) sparse
        Barycentric interpolation of a sample field at the vertices' spherical positions.
    to_samples : (N, n) sparse
        Barycentric interpolation of a vertex field at the samples' mesh positions.
    normals : (N, 3)
        Unit surface normals at the samples.
    areas : (n,)
        Vertex areas (for area-weighted RMS distortion).
    """

    to_vertices: sp.csr_matrix
    to_samples: sp.csr_matrix
    normals: np.ndarray
    areas: np.ndarray
    diagonal: float

    @classmethod
    def from_sampling(cls, sampling: SphericalSampling) -> Channel:
        if hasattr(sampling, "channel"):  # a carrier domain with its own maps (plugins.domain)
            return sampling.channel()
        H = sampling.hierarchy
        fine = np.asarray(H.faces[sampling.level], dtype=np.int64)
        to_v = _interpolation_matrix(fine[sampling.vertex_face], sampling.vertex_bary, sampling.n_samples)
        to_s = _interpolation_matrix(sampling.F[sampling.face], sampling.bary, sampling.V.shape[0])
        # samples no triangle contains are erasures: they read nothing
        to_s = sp.diags(np.asarray(sampling.contained, dtype=np.float64)) @ to_s
        diag = float(np.linalg.norm(sampling.V.max(0) - sampling.V.min(0)))
        return cls(to_v, to_s, sampling.normals, vertex_areas(sampling.V, sampling.F), diag)

    def displacement(self, field: np.ndarray) -> np.ndarray:
        """Vertex displacements ``(n, 3)`` for a normal field ``(N,)`` (or ``(N, j)`` stacked)."""
        field = np.asarray(field, dtype=np.float64)
        if field.ndim == 1:
            return self.to_vertices @ (field[:, None] * self.normals)
        return np.stack([self.to_vertices @ (field[:, j, None] * self.normals) for j in range(field.shape[1])], axis=1)

    def read_back(self, displacement: np.ndarray) -> np.ndarray:
        """The normal field the samples see when the mesh moves by ``displacement (n, 3)``."""
        return np.einsum("ij,ij->i", self.to_samples @ displacement, self.normals)

    def roundtrip(self, field: np.ndarray) -> np.ndarray:
        """``field -> vertices -> samples``: what an unattacked extraction measures."""
        return self.read_back(self.displacement(field))

    def rms(self, displacement: np.ndarray) -> float:
        """Area-weighted RMS length of a vertex displacement, absolute units."""
        sq = np.einsum("ij,ij->i", displacement, displacement)
        return float(np.sqrt(np.sum(self.areas * sq) / max(np.sum(self.areas), 1e-300)))


def measure_normal_displacement(
    P: np.ndarray, normals: np.ndarray, V: np.ndarray, F: np.ndarray, *, max_distance: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest-point reading of a suspect surface at the reference samples.

    Parameters
    ----------
    P : (N, 3) float
        Reference sample points.
    normals : (N, 3) float
        Reference unit normals there.
    V, F : suspect mesh, already registered into the reference frame.
    max_distance : float
        Samples whose closest suspect point is farther than this are erasures.

    Returns
    -------
    m : (N,) float
        Normal displacement ``<c_k - p_k, n_k>`` (0 at erasures).
    valid : (N,) bool
        False at erasures.
    C : (N, 3) float
        The closest points.
    """
    sqr, _, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(V),
                                                np.ascontiguousarray(F, dtype=np.int64))
    C = np.asarray(C, dtype=np.float64)
    valid = np.sqrt(np.maximum(sqr, 0.0)) <= max_distance
    m = np.einsum("ij,ij->i", C - P, normals)
    m[~valid] = 0.0
    return m, valid, C


class SuspectSurface:
    """A suspect mesh with one AABB tree, read at points under small pose changes without rebuilding it.

    ``read(points, normals, max_distance, pose)`` is :func:`measure_normal_displacement` for the
    suspect moved by the 4×4 *pose*: the points are taken back by its inverse, their closest
    points found in the tree, and these moved forward. For a similarity this is exact; for the
    near-identity affine corrections of :mod:`meshmark.plugins.watermark.hosts` the closest points
    differ from the moved mesh's in the second order of the shear.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray):
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.F = np.ascontiguousarray(F, dtype=np.int64)
        self.tree = igl.AABB()
        self.tree.init(self.V, self.F)

    def read(self, points: np.ndarray, normals: np.ndarray, max_distance: float,
             pose: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(m, valid, C)`` as :func:`measure_normal_displacement` returns them."""
        points = np.asarray(points, dtype=np.float64)
        if pose is None:
            q = points
        else:
            inverse = np.linalg.inv(pose)
            q = points @ inverse[:3, :3].T + inverse[:3, 3]
        _, _, C = self.tree.squared_distance(self.V, self.F, np.ascontiguousarray(q))
        C = np.asarray(C, dtype=np.float64)
        if pose is not None:
            C = C @ pose[:3, :3].T + pose[:3, 3]
        d = C - points
        valid = np.einsum("ij,ij->i", d, d) <= max_distance**2
        m = np.einsum("ij,ij->i", d, normals)
        m[~valid] = 0.0
        return m, valid, C
