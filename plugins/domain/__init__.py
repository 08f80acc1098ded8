"""Carrier domains: where the watermark's coefficients live.

``sphere``
    The paper's path: spherical parameterization, regular sampling on a subdivided sphere,
    spherical wavelets (:mod:`meshmark.plugins.parameterize`, :mod:`~meshmark.plugins.sample`,
    :mod:`~meshmark.plugins.wavelet`). Needs one closed genus-0 manifold part.
``spectral``
    Any triangle soup (several parts, handles, holes, non-manifold edges): samples on the surface,
    a Laplacian eigenbasis of the sample graph (:mod:`.spectral`, :mod:`.sampling`).

Both hand the same ``Coefficients(transform, values, sampling)`` to the spread embedder, whose
record, detector and decoder are shared; ``auto`` takes the sphere where it fits.
"""

from meshmark.plugins.domain.sampling import (
    MIN_VERTICES,
    MeshTooSmall,
    SpectralSampling,
    robust_vertex_normals,
    spectral_domain,
    vertex_clusters,
)
from meshmark.plugins.domain.spectral import (
    SpectralTransform,
    graph_laplacian,
    spectral_bands,
    spectral_basis,
)

__all__ = ["SpectralSampling", "SpectralTransform", "spectral_domain", "spectral_basis", "spectral_bands",
           "graph_laplacian", "robust_vertex_normals", "vertex_clusters", "MeshTooSmall", "MIN_VERTICES"]
