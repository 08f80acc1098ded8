"""Real spherical harmonics: basis values, orthonormality, exact band-limited reconstruction."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import scipy.special
from meshmark.plugins.sphere import subdivided_sphere
from meshmark.plugins.wavelet import SphericalHarmonics, harmonic_index, real_spherical_harmonics
from meshmark.plugins.wavelet.harmonics import default_fit_level


def _random_directions(n, seed):
    X = np.random.default_rng(seed).normal(size=(n, 3))
    return X / np.linalg.norm(X, axis=1, keepdims=True)


def test_closed_form_low_degrees():
    X = _random_directions(100, 0)
    x, y, z = X.T
    Y = real_spherical_harmonics(X, 2)
    c0 = np.sqrt(1 / (4 * np.pi))
    c1 = np.sqrt(3 / (4 * np.pi))
    assert np.allclose(Y[:, harmonic_index(0, 0)], c0)
    assert np.allclose(Y[:, harmonic_index(1, -1)], c1 * y)
    assert np.allclose(Y[:, harmonic_index(1, 0)], c1 * z)
    assert np.allclose(Y[:, harmonic_index(1, 1)], c1 * x)
    assert np.allclose(Y[:, harmonic_index(2, 0)], np.sqrt(5 / (16 * np.pi)) * (3 * z**2 - 1))
    assert np.allclose(Y[:, harmonic_index(2, -2)], np.sqrt(15 / (4 * np.pi)) * x * y)


@pytest.mark.skipif(not hasattr(scipy.special, "sph_harm_y"), reason="scipy without sph_harm_y")
def test_matches_scipy_complex_harmonics():
    X = _random_directions(200, 1)
    theta, phi = np.arccos(X[:, 2]), np.arctan2(X[:, 1], X[:, 0])
    l_max = 12
    Y = real_spherical_harmonics(X, l_max)
    for l in range(l_max + 1):
        for m in range(-l, l + 1):
            ref = scipy.special.sph_harm_y(l, abs(m), theta, phi)  # with Condon-Shortley phase
            if m == 0:
                expected = ref.real
            elif m > 0:
                expected = np.sqrt(2) * (-1) ** m * ref.real
            else:
                expected = np.sqrt(2) * (-1) ** m * ref.imag
            assert np.allclose(Y[:, harmonic_index(l, m)], expected, atol=1e-12), (l, m)


def test_orthonormal_under_exact_quadrature():
    # Gauss-Legendre in cos(theta) x uniform in phi integrates degree <= 2n - 1 exactly
    n = 20
    nodes, gauss = np.polynomial.legendre.leggauss(n)
    phi = np.arange(2 * n) * np.pi / n
    z, p = np.meshgrid(nodes, phi, indexing="ij")
    s = np.sqrt(1 - z**2)
    X = np.stack([s * np.cos(p), s * np.sin(p), z], axis=-1).reshape(-1, 3)
    w = np.repeat(gauss, 2 * n) * (np.pi / n)
    Y = real_spherical_harmonics(X, 15)
    assert np.abs(Y.T @ (w[:, None] * Y) - np.eye(Y.shape[1])).max() < 1e-12


@pytest.mark.parametrize("weights", ["dual", "voronoi", "random"])
def test_band_limited_signal_reconstructs(weights):
    h = subdivided_sphere("icosahedron", 3)
    l_max = 12
    if weights == "dual":
        T = SphericalHarmonics(h.vertices, l_max, h.dual_areas())
    elif weights == "voronoi":
        T = SphericalHarmonics(h.vertices, l_max)
    else:
        T = SphericalHarmonics(h.vertices, l_max, np.random.default_rng(2).uniform(0.5, 2, h.n_vertices))
    rng = np.random.default_rng(3)
    coefficients = rng.normal(size=(T.n_coefficients, 3))
    signal = real_spherical_harmonics(h.vertices, l_max) @ coefficients
    assert np.abs(T.analyze(signal) - coefficients).max() < 1e-10
    assert np.abs(T.synthesize(T.analyze(signal)) - signal).max() < 1e-10
    A, S = T.analysis_matrix(), T.synthesis_matrix()
    assert A.shape == (T.n_coefficients, h.n_vertices) and S.shape == (h.n_vertices, T.n_coefficients)
    assert np.abs(A @ S - np.eye(T.n_coefficients)).max() < 1e-10


def test_scattered_samples_and_rotation_invariant_band_energy():
    X = _random_directions(600, 4)
    l_max = 8
    T = SphericalHarmonics(X, l_max)
    c = np.random.default_rng(5).normal(size=T.n_coefficients)
    angle = 0.7
    R = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    rotated = real_spherical_harmonics(X @ R.T, l_max) @ c  # f(R x): still band-limited
    c_rot = T.analyze(rotated)
    for band in T.bands:
        assert np.isclose(np.sum(c_rot[band.index] ** 2), np.sum(c[band.index] ** 2), rtol=1e-9)
    assert not np.allclose(c_rot, c)


def test_non_band_limited_signal_is_a_least_squares_fit():
    h = subdivided_sphere("icosahedron", 4)
    T = SphericalHarmonics(h.vertices, 6, h.dual_areas())
    f = np.exp(h.vertices[:, 0])
    residual = f - T.synthesize(T.analyze(f))
    Y = T.synthesis_matrix()
    assert np.abs(Y.T @ (h.dual_areas() * residual)).max() < 1e-12  # W-orthogonal to the span
    assert np.abs(residual).max() < 1e-4  # exp is smooth: degree 6 is already close


def test_bands_by_degree_and_pickle():
    h = subdivided_sphere("icosahedron", 2)
    T = SphericalHarmonics(h.vertices, 5, h.dual_areas())
    assert T.positions is None and T.name == "spherical-harmonics"
    assert [b.level for b in T.bands] == list(range(6))
    assert [b.size for b in T.bands] == [2 * l + 1 for l in range(6)]
    assert T.bands[0].kind == "approximation" and {b.kind for b in T.bands[1:]} == {"detail"}
    f = np.random.default_rng(6).normal(size=(h.n_vertices, 3))
    assert np.allclose(pickle.loads(pickle.dumps(T)).analyze(f), T.analyze(f), atol=1e-13)


def test_fit_on_a_coarser_prefix_is_exact_for_band_limited_signals():
    h = subdivided_sphere("icosahedron", 4)
    l_max = 10
    T = SphericalHarmonics(h.vertices, l_max, h.dual_areas(3), fit_rows=h.counts[3])
    c = np.random.default_rng(7).normal(size=(T.n_coefficients, 2))
    signal = real_spherical_harmonics(h.vertices, l_max) @ c
    noisy = signal.copy()
    noisy[h.counts[3] :] += 1.0  # rows past the fitted prefix are ignored by the analysis
    assert np.abs(T.analyze(noisy) - c).max() < 1e-10
    assert np.abs(T.synthesize(c) - signal).max() < 1e-12
    A = T.analysis_matrix()
    assert A.shape == (T.n_coefficients, h.n_vertices) and np.all(A[:, h.counts[3] :] == 0)
    assert default_fit_level(h.counts, l_max) == 3  # 4 * 121 = 484 <= 642
    assert default_fit_level(h.counts, 40) == 4  # not enough anywhere: the finest


def test_invalid_arguments_raise():
    h = subdivided_sphere("icosahedron", 1)
    with pytest.raises(ValueError, match="samples"):
        SphericalHarmonics(h.vertices, 8)  # 81 coefficients, 42 samples
    with pytest.raises(ValueError, match="l_max"):
        SphericalHarmonics(h.vertices, -1)
    with pytest.raises(ValueError, match="positions"):
        SphericalHarmonics(h.vertices[:, :2], 2)
    with pytest.raises(ValueError, match="weights"):
        SphericalHarmonics(h.vertices, 2, -np.ones(h.n_vertices))
    with pytest.raises(ValueError, match="determine"):
        # all samples on one great circle cannot see degree-1 harmonics across it
        t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
        SphericalHarmonics(np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1), 2, np.ones(50))
    with pytest.raises(ValueError, match="fit_rows"):
        SphericalHarmonics(h.vertices, 2, fit_rows=h.n_vertices + 1)
    with pytest.raises(ValueError, match="weights"):
        SphericalHarmonics(h.vertices, 2, h.dual_areas(), fit_rows=12)
    T = SphericalHarmonics(h.vertices, 2, h.dual_areas())
    with pytest.raises(ValueError, match="signal"):
        T.analyze(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="coefficients"):
        T.synthesize(np.zeros((h.n_vertices, 3)))
