"""Uniform noise, Laplacian smoothing and quantization: bounds, invariants, determinism, validators."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import laplacian_smooth, quantize, uniform_noise
from meshmark.plugins.geometry import uniform_adjacency


def mean_uniform_laplacian(V, F):
    A = uniform_adjacency(F, len(V))
    degree = np.asarray(A.sum(axis=1)).reshape(-1)
    return float(np.linalg.norm(A @ V / degree[:, None] - V, axis=1).mean())


def test_noise_amplitude_bounded_by_intensity_times_mean_distance():
    V, F = star_mesh()
    intensity = 0.005
    a = intensity * np.linalg.norm(V - V.mean(axis=0), axis=1).mean()
    V2, F2 = uniform_noise(V, F, intensity, seed=3)
    delta = V2 - V
    assert np.abs(delta).max() <= a
    assert np.abs(delta).max() > 0.9 * a  # it really uses the whole range
    assert abs(delta.mean()) < 0.05 * a
    assert np.array_equal(F2, F)


def test_noise_deterministic_under_seed():
    V, F = star_mesh()
    assert uniform_noise(V, F, 0.003, seed=1)[0].tobytes() == uniform_noise(V, F, 0.003, seed=1)[0].tobytes()
    assert uniform_noise(V, F, 0.003, seed=1)[0].tobytes() != uniform_noise(V, F, 0.003, seed=2)[0].tobytes()


def test_noise_zero_intensity_is_identity(octahedron):
    V, F = octahedron
    np.testing.assert_array_equal(uniform_noise(V, F, 0.0)[0], V)


def test_noise_rejects_negative_intensity(octahedron):
    with pytest.raises(ValueError, match="intensity"):
        uniform_noise(*octahedron, -0.1)


def test_smoothing_reduces_laplacian_and_matches_one_step_formula():
    V, F = uniform_noise(*star_mesh(), 0.01, seed=0)
    before = mean_uniform_laplacian(V, F)
    V10, _ = laplacian_smooth(V, F, 10)
    V30, _ = laplacian_smooth(V, F, 30)
    assert mean_uniform_laplacian(V10, F) < 0.85 * before
    assert mean_uniform_laplacian(V30, F) < mean_uniform_laplacian(V10, F)
    # one step is V + lambda (mean of neighbours - V)
    A = uniform_adjacency(F, len(V))
    mean_nb = A @ V / np.asarray(A.sum(axis=1))
    np.testing.assert_allclose(laplacian_smooth(V, F, 1, 0.1)[0], V + 0.1 * (mean_nb - V), atol=1e-14)


def test_smoothing_leaves_isolated_vertices(tetrahedron):
    V, F = tetrahedron
    V = np.vstack([V, [5.0, 5.0, 5.0]])
    out, _ = laplacian_smooth(V, F, 3)
    np.testing.assert_array_equal(out[-1], [5.0, 5.0, 5.0])


@pytest.mark.parametrize("kw", [{"iterations": -1}, {"iterations": 1.5}, {"iterations": 1, "lambda_": 0.0}])
def test_smoothing_rejects_bad_params(octahedron, kw):
    with pytest.raises(ValueError):
        laplacian_smooth(*octahedron, **kw)


@pytest.mark.parametrize("bits", [2, 5, 8])
def test_quantization_levels_and_error(bits):
    V, F = star_mesh()
    V2, F2 = quantize(V, F, bits)
    span = V.max(axis=0) - V.min(axis=0)
    for k in range(3):
        assert len(np.unique(V2[:, k])) <= 2**bits
    assert np.all(np.abs(V2 - V) <= 0.5 * span / 2**bits + 1e-12)
    assert np.array_equal(F2, F)


def test_quantization_is_idempotent_enough_and_flat_axes_kept():
    V = np.array([[0, 0, 1.0], [1, 0, 1.0], [0, 1, 1.0]])
    F = np.array([[0, 1, 2]])
    V2, _ = quantize(V, F, 1)
    np.testing.assert_allclose(V2[:, 2], 1.0)
    np.testing.assert_allclose(V2[:, 0], [0.25, 0.75, 0.25])


@pytest.mark.parametrize("bits", [0, 31, 2.5])
def test_quantization_rejects_bad_bits(octahedron, bits):
    with pytest.raises(ValueError, match="bits"):
        quantize(*octahedron, bits)
