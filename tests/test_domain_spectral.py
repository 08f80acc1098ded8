"""The spectral carrier domain: basis, transform, samples, normals (plain functions on arrays)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from meshmark.plugins.domain import (
    MIN_VERTICES,
    MeshTooSmall,
    SpectralTransform,
    graph_laplacian,
    robust_vertex_normals,
    spectral_bands,
    spectral_basis,
    spectral_domain,
)


def torus(n_major: int = 40, n_minor: int = 20, R: float = 1.0, r: float = 0.35, offset=(0.0, 0.0, 0.0)):
    """Closed genus-1 triangle mesh of a torus, ``n_major x n_minor`` vertices."""
    u, v = np.meshgrid(np.arange(n_major) * 2 * np.pi / n_major, np.arange(n_minor) * 2 * np.pi / n_minor,
                       indexing="ij")
    V = np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V + np.asarray(offset), F.astype(np.int64)


def grid(n: int = 40, seed: int = 0):
    """Open height field on the unit square (one boundary of 4 (n-1) edges)."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    z = 0.1 * np.sin(3 * x) * np.cos(2 * y) + 0.002 * rng.standard_normal(x.shape)
    V = np.stack([x, y, z], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F.astype(np.int64)


def test_bands_cover_the_basis_doubling():
    bands = spectral_bands(100)
    assert [b.size for b in bands] == [8, 16, 32, 44]  # no sliver: the last band takes the rest
    assert bands[0].kind == "approximation" and all(b.kind == "detail" for b in bands[1:])
    assert bands[0].index.start == 0 and bands[-1].index.stop == 100
    with pytest.raises(ValueError, match="at least 1"):
        spectral_bands(0)


def test_path_graph_eigenvectors_are_cosines():
    n = 30
    L = graph_laplacian(np.column_stack([np.arange(n - 1), np.arange(1, n)]), n)
    lam, phi = spectral_basis(L, np.ones(n), 5)
    k = np.arange(5)
    assert np.allclose(lam, 2 - 2 * np.cos(np.pi * k / n), atol=1e-10)  # closed form of the path graph
    assert np.allclose(phi.T @ phi, np.eye(5), atol=1e-10)
    cosine = np.cos(np.pi * 2 * (np.arange(n) + 0.5) / n)
    assert abs(abs(phi[:, 2] @ cosine) / np.linalg.norm(cosine) - 1) < 1e-8


def test_basis_rejects_bad_mass():
    L = graph_laplacian(np.array([[0, 1], [1, 2]]), 3)
    with pytest.raises(ValueError, match="positive"):
        spectral_basis(L, np.array([1.0, 0.0, 1.0]), 2)


def test_transform_analysis_inverts_synthesis_with_a_blend():
    rng = np.random.default_rng(1)
    C, N, K = 40, 120, 12
    basis = np.linalg.qr(rng.standard_normal((C, K)))[0]
    blend = sp.random(N, C, density=0.05, random_state=2, format="csr") + sp.eye(N, C, format="csr")
    T = SpectralTransform(basis, np.ones(N), blend)
    coeffs = rng.standard_normal((K, 2))
    assert np.allclose(T.analyze(T.synthesize(coeffs)), coeffs, atol=1e-9)
    back = SpectralTransform.from_record_arrays(T.record_arrays())
    assert np.array_equal(back.basis, T.basis) and np.allclose(back.synthesize(coeffs), T.synthesize(coeffs))
    with pytest.raises(ValueError, match="spectral"):
        SpectralTransform(basis, np.ones(N + 1), blend)


def test_robust_normals_ignore_face_orientation():
    V, F = torus()
    flipped = F.copy()
    flipped[::3] = flipped[::3, ::-1]  # a third of the faces the other way round
    a, b = robust_vertex_normals(V, F), robust_vertex_normals(V, flipped)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", a, b)), 1.0, atol=1e-9)
    radial = V - np.column_stack([V[:, :2] / np.linalg.norm(V[:, :2], axis=1, keepdims=True), np.zeros(len(V))])
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.abs(np.einsum("ij,ij->i", a, radial)).min() > 0.98


def test_domain_samples_every_vertex_and_clusters_big_meshes():
    V, F = torus(30, 12)
    small = spectral_domain(V, F, max_samples=5000, max_basis=100)
    assert small.n_samples == len(V) and small.transform.blend is None and small.transform.n_basis == 100
    big = spectral_domain(V, F, max_samples=150, max_basis=100)
    assert big.n_samples == len(V) and 100 < big.transform.basis.shape[0] <= 150
    channel = big.channel()
    field = big.transform.synthesize(np.eye(100)[:, 3])
    assert np.allclose(channel.roundtrip(field), field)  # samples sit on vertices: exact read-back
    assert np.allclose(big.P, V)


def test_tiny_parts_are_left_untouched_and_counted():
    V1, F1 = torus(30, 12)
    V2 = np.array([[3.0, 0, 0], [3.1, 0, 0], [3.0, 0.1, 0]])
    V, F = np.vstack([V1, V2]), np.vstack([F1, np.array([[0, 1, 2]]) + len(V1)])
    s = spectral_domain(V, F, max_basis=50)
    assert s.parts == 2 and s.untouched_parts == 1 and s.n_samples == len(V1)
    assert s.to_vertices[len(V1):].nnz == 0


def test_too_small_mesh_is_refused_with_the_numbers():
    V, F = torus(10, 5)
    with pytest.raises(MeshTooSmall, match=f"50 vertices, at least {MIN_VERTICES} needed"):
        spectral_domain(V, F)
