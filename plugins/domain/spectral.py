"""A spectral carrier basis on any triangle soup: low-frequency eigenvectors of a sample graph.

The spherical path needs one closed genus-0 manifold part. This basis needs nothing of the kind:
the nodes are vertex clusters of the mesh (single vertices on small meshes), joined wherever the
mesh joins them (any connectivity: several parts, handles, holes, non-manifold edges), and the
basis is the first ``K`` generalized eigenvectors of

    L ψ = λ M ψ,     L = D - W  (graph Laplacian of the clusters),  M = diag(samples per cluster),

(``Ψᵀ M Ψ = I``), blended smoothly from the clusters to the samples (``Φ = B Ψ``; ``B = I`` on
small meshes). With ``M`` counting samples, ``Φ`` is (nearly) orthonormal over the samples, so
per-vertex noise spreads evenly over the coefficients (area weights would let a few large CAD
triangles dominate). Analysis is the least-squares fit ``c = (Φᵀ Φ)⁻¹ Φᵀ f``, synthesis
``f = Φ c``; bands group eigenvectors of increasing frequency (8, 16, 32, ... of them), as the
wavelet levels do.

The basis is stored in the record (float32, so embedding and extraction use the very same
numbers): eigenvectors of (nearly) repeated eigenvalues are not unique, and a recomputation on
another machine could rotate them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from meshmark.plugins.wavelet.interface import Band

__all__ = ["SpectralTransform", "spectral_bands", "graph_laplacian", "spectral_basis", "FIRST_BAND"]

FIRST_BAND = 8


def spectral_bands(n_basis: int, first: int = FIRST_BAND) -> list[Band]:
    """Bands of ``first``, ``2 first``, ``4 first`` ... eigenvectors (the last one takes the rest).

    Band 0 (the smoothest eigenvectors) is the ``approximation``; the others are ``detail`` bands
    of level 1, 2, ... (increasing frequency).
    """
    if n_basis < 1:
        raise ValueError(f"a spectral basis needs at least 1 eigenvector, got {n_basis}")
    bands, start, size, level = [], 0, first, 0
    while start < n_basis:
        stop = min(n_basis, start + size)
        if n_basis - stop < size // 2:  # no sliver band at the end
            stop = n_basis
        kind = "approximation" if level == 0 else "detail"
        bands.append(Band(f"spectral-{level}", kind, level, slice(start, stop)))
        start, size, level = stop, 2 * size, level + 1
    return bands


@dataclasses.dataclass(eq=False)
class SpectralTransform:
    """A basis of smooth sample fields ``Φ = B Ψ`` ``(N, K)``, sliced into frequency bands.

    ``Ψ`` ``(C, K)`` are eigenvectors on ``C`` clusters of samples (``C = N`` on small meshes) and
    ``B`` ``(N, C)`` a sparse blend of the clusters at the samples (None: the identity, and then
    ``Ψ`` must be orthonormal in the ``mass`` inner product, as :func:`spectral_basis` returns it).
    Analysis is the weighted least-squares fit ``c = (Φᵀ M Φ)⁻¹ Φᵀ M f`` (``M = diag(mass)``, the
    sample weights), which is ``Ψᵀ M f`` without a blend; synthesis ``Φ c``.

    Attributes
    ----------
    basis : (C, K) float64
        ``Ψ`` (rounded to float32 values, as stored).
    mass : (N,) float64
        Sample weights of the least-squares fit (1 each as :func:`spectral_domain` builds it).
    blend : (N, C) sparse or None
        ``B`` (float32 values, as stored); None for the identity.
    bands : list of Band
    """

    basis: np.ndarray
    mass: np.ndarray
    blend: sp.csr_matrix | None = None
    bands: list = dataclasses.field(default_factory=list)
    name: str = "spectral"

    def __post_init__(self):
        basis = np.asarray(self.basis)
        mass = np.asarray(self.mass, dtype=np.float64)
        n_rows = basis.shape[0] if self.blend is None else self.blend.shape[1]
        if basis.ndim != 2 or basis.shape[0] != n_rows or mass.ndim != 1:
            raise ValueError(f"spectral basis must be (C, K) with a blend (N, C) and mass (N,), got basis "
                             f"{basis.shape}, blend {None if self.blend is None else self.blend.shape}, mass {mass.shape}")
        if mass.shape[0] != (basis.shape[0] if self.blend is None else self.blend.shape[0]):
            raise ValueError(f"spectral mass has {mass.shape[0]} entries for {self.n_samples_of(basis)} samples")
        self.basis = np.asarray(basis, dtype=np.float32).astype(np.float64)
        self.mass = mass
        if self.blend is not None:
            blend = sp.csr_matrix(self.blend)
            blend.data = blend.data.astype(np.float32).astype(np.float64)
            self.blend = blend
        if not self.bands:
            self.bands = spectral_bands(basis.shape[1])
        self._gram = None  # Ψ is orthonormal over the samples without a blend (up to float32 rounding)
        if self.blend is not None:
            gram = self.basis.T @ self._blend_t(self.mass[:, None] * self._blend(self.basis))
            self._gram = scipy.linalg.cho_factor(0.5 * (gram + gram.T), check_finite=False)

    def n_samples_of(self, basis) -> int:
        return int(basis.shape[0] if self.blend is None else self.blend.shape[0])

    def _blend(self, X):
        return X if self.blend is None else self.blend @ X

    def _blend_t(self, X):
        return X if self.blend is None else self.blend.T @ X

    @property
    def levels(self) -> int:
        return len(self.bands)

    @property
    def n_basis(self) -> int:
        return int(self.basis.shape[1])

    @property
    def n_samples(self) -> int:
        return int(self.mass.shape[0])

    def adjoint_synthesis(self, field: np.ndarray) -> np.ndarray:
        """``Φᵀ f``: correlation of a sample field with every basis function."""
        return self.basis.T @ self._blend_t(np.asarray(field, dtype=np.float64))

    def analyze(self, signal: np.ndarray) -> np.ndarray:
        """Coefficients ``(K,)`` or ``(K, j)`` of a sample field ``(N,)`` or ``(N, j)``."""
        X = np.asarray(signal, dtype=np.float64)
        weighted = X * (self.mass if X.ndim == 1 else self.mass[:, None])
        if self._gram is None:
            return self.adjoint_synthesis(weighted)
        return scipy.linalg.cho_solve(self._gram, self.adjoint_synthesis(weighted), check_finite=False)

    def synthesize(self, coefficients: np.ndarray) -> np.ndarray:
        """Sample field ``(N,)`` or ``(N, j)`` of coefficients ``(K,)`` or ``(K, j)``."""
        return self._blend(self.basis @ np.asarray(coefficients, dtype=np.float64))

    def describe(self) -> dict:
        return {"kind": "spectral", "n_basis": self.n_basis, "n_samples": self.n_samples,
                "clusters": int(self.basis.shape[0]), "bands": [b.size for b in self.bands]}

    def record_arrays(self) -> dict:
        """The arrays :meth:`from_record_arrays` rebuilds this transform from."""
        out = {"spectral_basis": np.ascontiguousarray(self.basis, dtype="<f4"),
               "spectral_mass": np.ascontiguousarray(self.mass, dtype="<f8")}
        if self.blend is not None:
            B = self.blend.tocoo()
            out.update(spectral_blend_rows=B.row.astype("<i4"), spectral_blend_cols=B.col.astype("<i4"),
                       spectral_blend_values=B.data.astype("<f4"))
        return out

    @classmethod
    def from_record_arrays(cls, arrays: dict) -> SpectralTransform:
        """The transform a record's ``spectral_*`` arrays describe."""
        basis, mass = np.asarray(arrays["spectral_basis"]), np.asarray(arrays["spectral_mass"])
        blend = None
        if "spectral_blend_rows" in arrays:
            blend = sp.csr_matrix((np.asarray(arrays["spectral_blend_values"], dtype=np.float64),
                                   (np.asarray(arrays["spectral_blend_rows"]), np.asarray(arrays["spectral_blend_cols"]))),
                                  shape=(mass.shape[0], basis.shape[0]))
        return cls(basis, mass, blend)


def graph_laplacian(edges: np.ndarray, n: int, weights: np.ndarray | None = None) -> sp.csr_matrix:
    """Graph Laplacian ``D - W`` ``(n, n)`` of undirected *edges* ``(E, 2)`` (duplicates add up)."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.ones(len(edges)) if weights is None else np.asarray(weights, dtype=np.float64)
    i, j = edges[:, 0], edges[:, 1]
    off = i != j
    i, j, w = i[off], j[off], w[off]
    W = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    W = W.tocsr()
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()


def spectral_basis(laplacian: sp.spmatrix, mass: np.ndarray, n_basis: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n_basis`` smoothest generalized eigenvectors of ``L φ = λ M φ``.

    Dense symmetric eigensolver on ``M^{-1/2} L M^{-1/2}`` (the sample graphs are kept at a few
    thousand nodes); the eigenvectors are returned with ``Φᵀ M Φ = I`` and a deterministic sign
    (largest-magnitude entry positive).

    Returns
    -------
    eigenvalues : (K,) float64
    basis : (N, K) float64
    """
    n = laplacian.shape[0]
    mass = np.asarray(mass, dtype=np.float64)
    if mass.shape != (n,) or not np.all(mass > 0):
        raise ValueError(f"mass must be ({n},) and positive, got shape {mass.shape}")
    k = int(min(max(n_basis, 1), n))
    s = 1.0 / np.sqrt(mass)
    S = (sp.diags(s) @ laplacian @ sp.diags(s)).toarray()
    S = 0.5 * (S + S.T)
    lam, psi = scipy.linalg.eigh(S, subset_by_index=[0, k - 1], driver="evr", check_finite=False)
    phi = psi * s[:, None]
    pivot = np.abs(phi).argmax(axis=0)
    phi *= np.where(phi[pivot, np.arange(k)] < 0, -1.0, 1.0)
    return lam, phi
