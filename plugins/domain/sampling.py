"""Samples of the spectral domain: surface points of any triangle soup, and their channel maps.

Every carried vertex is a sample (``bary`` one-hot on a face holding it), so the unattacked
read-back is exact and extraction averages the noise of all of them. The eigenbasis lives on the
vertices of small meshes, and on big ones on the cells of a voxel grid (cells split by connected
part, about ``max_samples`` in all), blended smoothly at the vertices (up to two rounds of
neighbour averaging of the cell membership, fewer for small cells).

Parts with fewer than ``MIN_PART_VERTICES`` vertices carry nothing: they are left untouched and
counted in :attr:`SpectralSampling.untouched_parts`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from meshmark.plugins.geometry import face_area_vectors
from scipy.sparse.csgraph import connected_components

from .spectral import SpectralTransform, graph_laplacian, spectral_basis

__all__ = ["SpectralSampling", "spectral_domain", "robust_vertex_normals", "vertex_clusters", "MIN_PART_VERTICES",
           "MAX_SAMPLES", "MAX_BASIS", "MIN_VERTICES", "MeshTooSmall"]

MIN_PART_VERTICES = 8
MAX_SAMPLES = 2500
MAX_BASIS = 768
#: fewer carried vertices than this carry no mark worth the name (the smallest payload, 16 bits
#: with its CRC-16 and code, needs ~ 2 x (16 + 16 + 6) channel bits at 2 chips each, plus pilot)
MIN_VERTICES = 200


class MeshTooSmall(ValueError):
    """A mesh with too few vertices to carry a mark."""


@dataclasses.dataclass(eq=False)
class SpectralSampling:
    """Samples on the prepared mesh and the maps a :class:`Channel` needs.

    Attributes
    ----------
    V, F : the prepared (reference) mesh.
    name : str
    sample_vertex : (N,) int64
        The vertex each sample sits on.
    face, bary : (N,) int64, (N, 3) float64
        A face holding each sample and its barycentric coordinates there (one-hot).
    normals : (N, 3) float64
        Unit normals at the samples.
    to_vertices : (n, N) sparse
        A sample field at every vertex (the sample's own value; zero rows on untouched parts).
    transform : SpectralTransform
    parts, untouched_parts : int
        Connected parts of the prepared mesh, and those too small to carry anything.
    """

    V: np.ndarray
    F: np.ndarray
    name: str
    sample_vertex: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    normals: np.ndarray
    to_vertices: sp.csr_matrix
    transform: SpectralTransform
    parts: int = 1
    untouched_parts: int = 0
    base: str = "spectral"
    level: int = 0
    domain: str = "spectral"
    min_chips: int = 2

    @property
    def n_samples(self) -> int:
        return int(self.sample_vertex.size)

    @property
    def contained(self) -> np.ndarray:
        return np.ones(self.n_samples, dtype=bool)

    @property
    def P(self) -> np.ndarray:
        """Sample points ``(N, 3)``."""
        return self.V[self.sample_vertex]

    def channel(self):
        """The :class:`meshmark.plugins.watermark.channel.Channel` of these samples."""
        from meshmark.plugins.watermark.channel import Channel, vertex_areas

        N, n = self.n_samples, self.V.shape[0]
        to_s = sp.csr_matrix((np.ones(N), (np.arange(N), self.sample_vertex)), shape=(N, n))
        diag = float(np.linalg.norm(self.V.max(0) - self.V.min(0)))
        return Channel(self.to_vertices, to_s, self.normals, vertex_areas(self.V, self.F), diag)

    def record_arrays(self) -> dict:
        """What extraction needs beyond the samples: the basis (float32), blend and sample areas."""
        return self.transform.record_arrays()

    def describe(self) -> dict:
        return {"domain": "spectral", "samples": self.n_samples, "basis": self.transform.n_basis,
                "parts": int(self.parts), "untouched_parts": int(self.untouched_parts)}


def _face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    return face_area_vectors(V, F)


def robust_vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit vertex normals ``(n, 3)`` that survive inconsistent orientation and non-manifold fans.

    Each incident face's area-weighted normal is added with the sign that agrees with the
    vertex's largest incident face, so faces of opposite orientation reinforce instead of
    cancelling; a vertex with no face gets ``+z``.
    """
    n = V.shape[0]
    fn = _face_normals(V, F)
    area = np.linalg.norm(fn, axis=1)
    corner_vertex = F.reshape(-1)
    corner_face = np.repeat(np.arange(F.shape[0]), 3)
    order = np.lexsort((-area[corner_face], corner_vertex))
    first = order[np.r_[True, corner_vertex[order][1:] != corner_vertex[order][:-1]]]
    ref = np.zeros((n, 3))
    ref[corner_vertex[first]] = fn[corner_face[first]]
    contrib = fn[corner_face]
    sign = np.where(np.einsum("ij,ij->i", contrib, ref[corner_vertex]) < 0, -1.0, 1.0)
    out = np.stack([np.bincount(corner_vertex, weights=sign * contrib[:, d], minlength=n) for d in range(3)], axis=1)
    norm = np.linalg.norm(out, axis=1)
    weak = norm < 1e-12 * max(float(area.max(initial=0.0)), 1e-300)
    out[weak] = ref[weak]
    norm = np.linalg.norm(out, axis=1)
    out[norm == 0] = (0.0, 0.0, 1.0)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    A = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    A.setdiag(0.0)
    A.eliminate_zeros()
    return A.tocsr()


def vertex_clusters(V: np.ndarray, part: np.ndarray, carried: np.ndarray, max_clusters: int) -> np.ndarray:
    """Cluster label ``(n,)`` of every vertex (``-1`` where not carried): one per carried vertex
    when they are at most ``max_clusters``, else voxel-grid cells split by part, the cell size
    bisected so that at most ``max_clusters`` cells are occupied."""
    labels = np.full(V.shape[0], -1, dtype=np.int64)
    idx = np.flatnonzero(carried)
    if idx.size <= max_clusters:
        labels[idx] = np.arange(idx.size)
        return labels
    X = V[idx]
    lo, extent = X.min(0), float(np.max(X.max(0) - X.min(0))) or 1.0

    def cells(h: float):
        key = np.column_stack([np.floor((X - lo) / h).astype(np.int64), part[idx]])
        return np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)

    small, large = extent / (4.0 * np.sqrt(max_clusters)), extent  # many cells .. one cell per part
    best = cells(large)
    for _ in range(18):
        mid = np.sqrt(small * large)
        lab = cells(mid)
        if lab.max() + 1 <= max_clusters:
            best, large = lab, mid
        else:
            small = mid
    labels[idx] = best
    return labels


def _blend(A: sp.csr_matrix, P0: sp.csr_matrix, carried: np.ndarray, rounds: int = 2) -> sp.csr_matrix:
    """Cluster membership ``P0`` ``(n, C)`` averaged ``rounds`` times over vertex neighbourhoods,
    rows summing to 1 on carried vertices: a smooth blend of cluster values at the vertices."""
    if rounds == 0:
        return sp.csr_matrix(P0)
    S = A + sp.diags(carried.astype(np.float64))
    S = sp.diags(1.0 / np.maximum(np.asarray(S.sum(axis=1)).ravel(), 1e-300)) @ S
    B = P0
    for _ in range(rounds):
        B = S @ B
    rows = np.asarray(B.sum(axis=1)).ravel()
    B = sp.diags(np.where(carried, 1.0 / np.maximum(rows, 1e-300), 0.0)) @ B
    B = sp.csr_matrix(B)
    B.data[B.data < 1e-4] = 0.0  # negligible tails of the averaging
    B.eliminate_zeros()
    return sp.csr_matrix(sp.diags(1.0 / np.maximum(np.asarray(B.sum(axis=1)).ravel(), 1e-300)) @ B)


def spectral_domain(V: np.ndarray, F: np.ndarray, *, name: str = "mesh", max_samples: int = MAX_SAMPLES,
                    max_basis: int = MAX_BASIS) -> SpectralSampling:
    """Build the spectral carrier domain of a prepared mesh (any topology).

    The samples are all carried vertices; the eigenbasis lives on at most ``max_samples`` vertex
    clusters (every vertex its own cluster on small meshes) and reaches the samples through a
    smooth blend of the clusters.

    Raises
    ------
    MeshTooSmall
        When fewer than :data:`MIN_VERTICES` vertices lie on parts that can carry a mark.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = V.shape[0]
    A = _adjacency(F, n)
    n_parts, part = connected_components(A, directed=False)
    referenced = np.zeros(n, dtype=bool)
    referenced[F.reshape(-1)] = True
    part_size = np.bincount(part[referenced], minlength=n_parts)
    carried = referenced & (part_size[part] >= MIN_PART_VERTICES)
    untouched = int(np.count_nonzero((part_size > 0) & (part_size < MIN_PART_VERTICES)))
    if carried.sum() < MIN_VERTICES:
        raise MeshTooSmall(
            f"too small to carry a mark: {int(carried.sum())} vertices, at least {MIN_VERTICES} needed "
            f"(on parts of at least {MIN_PART_VERTICES} vertices); mark a finer version of this mesh "
            "(subdivide it in a mesh editor)")
    labels = vertex_clusters(V, part, carried, max_samples)
    n_clusters = int(labels.max()) + 1
    samples = np.flatnonzero(carried)
    P0 = sp.csr_matrix((np.ones(samples.size), (samples, labels[samples])), shape=(n, n_clusters))
    blend = None
    if n_clusters < samples.size:
        # blend no wider than the clusters: averaging small clusters over two rings of neighbours
        # would wash out the finest eigenvectors (an ill-conditioned fit that amplifies noise)
        per_cluster = samples.size / n_clusters
        blend = _blend(A, P0, carried, rounds=0 if per_cluster < 2 else 1 if per_cluster < 6 else 2)[samples]
    C = (P0.T @ A @ P0).tocoo()
    edges = np.column_stack([C.row, C.col])
    edges = edges[edges[:, 0] < edges[:, 1]]
    # the mass of a cluster is its number of samples, so that the blended basis is close to
    # orthonormal over the samples: every sample reads the same (per-vertex) noise, and area
    # weights would let a few large triangles of a CAD mesh dominate the least-squares fit
    cluster_mass = np.bincount(labels[samples], minlength=n_clusters).astype(np.float64)
    _, basis = spectral_basis(graph_laplacian(edges, n_clusters), cluster_mass, min(max_basis, n_clusters))
    transform = SpectralTransform(basis, np.ones(samples.size), blend)
    corner_vertex = F.reshape(-1)
    where = np.full(n, -1, dtype=np.int64)
    first = np.unique(corner_vertex, return_index=True)
    where[first[0]] = first[1]
    face, corner = where[samples] // 3, where[samples] % 3
    bary = np.zeros((samples.size, 3))
    bary[np.arange(samples.size), corner] = 1.0
    normals = robust_vertex_normals(V, F)[samples]
    to_v = sp.csr_matrix((np.ones(samples.size), (samples, np.arange(samples.size))), shape=(n, samples.size))
    return SpectralSampling(V, F, name, samples, face, bary, normals, to_v, transform,
                            parts=int(np.count_nonzero(part_size)), untouched_parts=untouched)
