"""Schröder-Sweldens spherical wavelets: exact inverse, matrices, closed-form details, moments."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from meshmark.plugins.sphere import BASES, subdivided_sphere
from meshmark.plugins.wavelet import SCHEMES, scaling_integrals, spherical_wavelet

LIFTED = ["linear-lifting", "butterfly-lifting"]


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("base", BASES)
@pytest.mark.parametrize("scheme", sorted(SCHEMES))
def test_perfect_reconstruction(base, scheme):
    rng = np.random.default_rng(0)
    h = subdivided_sphere(base, 5)
    for levels in (1, 3, 5):
        T = spherical_wavelet(scheme, h, levels)
        x = rng.normal(size=(h.n_vertices, 3)) * 10 + 3
        c = T.analyze(x)
        assert c.shape == x.shape
        assert _relative(T.synthesize(c), x) < 1e-12
        assert not np.allclose(c, x)  # the transform did something


@pytest.mark.parametrize("base", BASES)
@pytest.mark.parametrize("scheme", sorted(SCHEMES))
def test_matrices_are_inverse_and_match_the_fast_path(base, scheme):
    rng = np.random.default_rng(1)
    h = subdivided_sphere(base, 3)
    T = spherical_wavelet(scheme, h, 3)
    A, S = T.analysis_matrix(), T.synthesis_matrix()
    N = h.n_vertices
    assert A.shape == S.shape == (N, N)
    assert np.abs((S @ A).toarray() - np.eye(N)).max() < 1e-12
    assert np.abs((A @ S).toarray() - np.eye(N)).max() < 1e-12
    x = rng.normal(size=(N, 3))
    assert np.allclose(A @ x, T.analyze(x), atol=1e-13)
    assert np.allclose(S @ x, T.synthesize(x), atol=1e-13)


def test_zero_modification_and_one_dimensional_signals():
    h = subdivided_sphere("icosahedron", 4)
    x = np.random.default_rng(2).normal(size=h.n_vertices)
    for scheme in SCHEMES:
        T = spherical_wavelet(scheme, h, 3)
        c = T.analyze(x)
        assert c.shape == x.shape
        assert _relative(T.synthesize(c), x) < 1e-13
        zero = np.zeros_like(x)
        assert np.array_equal(T.analyze(zero), zero) and np.array_equal(T.synthesize(zero), zero)


@pytest.mark.parametrize("base", BASES)
@pytest.mark.parametrize("scheme", sorted(SCHEMES))
def test_constant_signal_has_no_details(base, scheme):
    h = subdivided_sphere(base, 4)
    T = spherical_wavelet(scheme, h, 3)
    c = T.analyze(np.full((h.n_vertices, 3), 2.5))
    for band in T.bands:
        if band.kind == "detail":
            assert np.abs(c[band.index]).max() < 1e-13
        else:
            assert np.allclose(c[band.index], 2.5, atol=1e-13)


@pytest.mark.parametrize("base", BASES)
def test_linear_details_of_a_linear_function_on_the_sphere(base):
    # f(x) = a . x at m = normalize(v1 + v2): gamma_m = f(m) (1 - |v1 + v2| / 2) exactly,
    # i.e. the midpoint rule misses a linear function by 1 - cos(half the edge angle).
    h = subdivided_sphere(base, 5)
    a = np.array([0.3, -1.2, 0.7])
    T = spherical_wavelet("linear", h, 4)
    c = T.analyze(h.vertices @ a)
    for band in T.bands[1:]:
        j = band.level
        v1, v2 = h.parents(j).T
        m = h.vertices[band.index]
        expected = (m @ a) * (1 - np.linalg.norm(h.vertices[v1] + h.vertices[v2], axis=1) / 2)
        assert np.allclose(c[band.index], expected, atol=1e-15)
        assert np.abs(expected).max() > 1e-5  # not trivially zero on the sphere


def _unprojected(h):
    """Positions of plain midpoint subdivision of the flat base polyhedron (no projection)."""
    U = np.array(h.vertices, copy=True)
    for j in range(h.level):
        v1, v2 = h.parents(j).T
        U[h.counts[j] : h.counts[j + 1]] = (U[v1] + U[v2]) / 2
    return U


@pytest.mark.parametrize("base", BASES)
def test_flat_data_linear_reproduces_affine_functions(base):
    h = subdivided_sphere(base, 4)
    U = _unprojected(h)
    signal = U @ np.array([[1.0, 2.0], [-0.5, 0.0], [0.25, 3.0]]) + np.array([4.0, -1.0])
    for scheme in ("linear", "linear-lifting"):
        T = spherical_wavelet(scheme, h, 4)
        c = T.analyze(signal)
        assert np.abs(c[h.counts[0] :]).max() < 1e-13


def test_flat_data_butterfly_reproduces_affine_functions_inside_base_faces():
    h = subdivided_sphere("icosahedron", 4)
    U = _unprojected(h)
    base_V = h.vertices[:12]
    base_tri = base_V[h.faces[0]]
    normals = np.cross(base_tri[:, 1] - base_tri[:, 0], base_tri[:, 2] - base_tri[:, 0])
    offsets = np.einsum("ij,ij->i", normals, base_tri[:, 0])
    on_plane = np.abs(U @ normals.T - offsets) < 1e-12  # (N, 20): vertex lies in base face t
    T = spherical_wavelet("butterfly", h, 4)
    c = T.analyze(U)
    inside_total = 0
    for j in range(4):
        stencil = np.concatenate([np.arange(h.counts[j], h.counts[j + 1])[:, None], h.stencils[j]], axis=1)
        inside = np.all(on_plane[stencil], axis=1).any(axis=1)
        details = np.linalg.norm(c[h.counts[j] : h.counts[j + 1]], axis=1)
        assert np.abs(details[inside]).max(initial=0.0) < 1e-13
        if j == 3:
            assert inside.mean() > 0.4
        if j >= 1:
            assert details[~inside].max() > 1e-4  # across base edges the data is not flat
        inside_total += inside.sum()
    assert inside_total > 0


def test_details_of_a_smooth_signal_decay():
    # Linear: O(h^2), about 4x per level. Butterfly is smaller on the coarse levels but, on
    # the geodesic hierarchy, its largest details decay only about 2x per level: the sample
    # distribution is only piecewise smooth (projected midpoints of projected midpoints),
    # which the 8-point stencil, unlike the 2-point one, sees.
    h = subdivided_sphere("icosahedron", 6)
    X = h.vertices
    f = np.exp(X[:, 0]) * np.sin(2 * X[:, 1]) + X[:, 2] ** 2
    size = {}
    for scheme in ("linear", "butterfly"):
        T = spherical_wavelet(scheme, h, 4)
        c = T.analyze(f)
        size[scheme] = np.array([np.abs(c[b.index]).max() for b in T.bands[1:]])
        assert np.all(np.diff(size[scheme]) < 0)
    assert np.all(size["linear"][1:] / size["linear"][:-1] < 0.3)
    assert np.all(size["butterfly"][1:] / size["butterfly"][:-1] < 0.6)
    assert size["butterfly"][0] < 0.5 * size["linear"][0]


@pytest.mark.parametrize("scheme", LIFTED)
def test_lifted_wavelets_have_a_vanishing_moment(scheme):
    h = subdivided_sphere("octahedron", 4)
    levels = 3
    T = spherical_wavelet(scheme, h, levels)
    predictor = "butterfly" if scheme.startswith("butterfly") else "linear"
    integrals = scaling_integrals(h, levels, predictor)
    I_fine, I_coarse = integrals[-1], integrals[0]
    assert np.isclose(I_fine.sum(), 4 * np.pi) and np.isclose(I_coarse.sum(), 4 * np.pi)
    S = T.synthesis_matrix().toarray()
    moments = I_fine @ S  # integral of each synthesized basis function
    coarse = h.counts[h.level - levels]
    assert np.abs(moments[coarse:]).max() < 1e-13
    assert np.allclose(moments[:coarse], I_coarse, rtol=1e-12)
    # the integral of any signal is carried by the approximation coefficients alone
    x = np.random.default_rng(4).normal(size=h.n_vertices)
    assert np.isclose(I_fine @ x, I_coarse @ T.analyze(x)[:coarse], rtol=1e-12)


@pytest.mark.parametrize("scheme", ["linear", "butterfly"])
def test_unlifted_wavelets_have_no_vanishing_moment(scheme):
    h = subdivided_sphere("octahedron", 4)
    T = spherical_wavelet(scheme, h, 3)
    moments = h.dual_areas() @ T.synthesis_matrix().toarray()
    assert np.abs(moments[h.counts[1] :]).max() > 1e-3


def test_bands_and_positions():
    h = subdivided_sphere("icosahedron", 5)
    T = spherical_wavelet("butterfly", h, 3)
    bands = T.bands
    assert [b.kind for b in bands] == ["approximation", "detail", "detail", "detail"]
    assert [b.level for b in bands] == [2, 2, 3, 4]
    assert bands[0].index == slice(0, 162)
    assert [(b.index.start, b.index.stop) for b in bands[1:]] == [(162, 642), (642, 2562), (2562, 10242)]
    assert sum(b.size for b in bands) == h.n_vertices
    assert np.array_equal(T.positions, h.vertices)
    assert T.name == "butterfly"


def test_transforms_pickle_by_key():
    h = subdivided_sphere("icosahedron", 5)
    x = np.random.default_rng(5).normal(size=(h.n_vertices, 3))
    for scheme in SCHEMES:
        T = spherical_wavelet(scheme, h, 3)
        T.analyze(x)
        blob = pickle.dumps(T)
        assert len(blob) < 1000
        assert np.array_equal(pickle.loads(blob).analyze(x), T.analyze(x))


def test_invalid_arguments_raise():
    h = subdivided_sphere("tetrahedron", 2)
    with pytest.raises(ValueError, match="scheme"):
        spherical_wavelet("haar", h, 1)
    with pytest.raises(ValueError, match="levels"):
        spherical_wavelet("linear", h, 3)
    with pytest.raises(ValueError, match="levels"):
        spherical_wavelet("linear", h, 0)
    with pytest.raises(ValueError, match="hierarchy"):
        SCHEMES["linear"]("icosahedron", 1)
    T = spherical_wavelet("butterfly", h, 2)
    with pytest.raises(ValueError, match="signal"):
        T.analyze(np.zeros((h.n_vertices + 1, 3)))
    with pytest.raises(ValueError, match="NaN"):
        T.analyze(np.full((h.n_vertices, 3), np.nan))
    with pytest.raises(ValueError, match="coefficients"):
        T.synthesize(np.zeros((3, h.n_vertices, 1)))
