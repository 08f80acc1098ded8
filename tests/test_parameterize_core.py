"""Spherical parameterization: closed-form cases, Möbius centring, topology checks, diagnostics."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins import geometry
from meshmark.plugins.geometry import signed_spherical_triangle_areas
from meshmark.plugins.parameterize import (
    TopologyError,
    check_sphere_topology,
    conformal_sphere,
    moebius_center,
    parameterization_diagnostics,
    progressive_sphere,
    radial_sphere,
)
from meshmark.plugins.parameterize.diagnostics import count_flipped
from meshmark.plugins.parameterize.moebius import align_rotation, moebius_boost, weighted_centroid


def icosphere(levels: int = 2):
    """Icosahedron refined by 1:4 subdivision with projection to the unit sphere (outward)."""
    return geometry.icosphere(levels)


def torus(n=24, m=12):
    u, v = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    th, ph = 2 * np.pi * u / n, 2 * np.pi * v / m
    V = np.c_[((2 + np.cos(ph)) * np.cos(th)).ravel(), ((2 + np.cos(ph)) * np.sin(th)).ravel(), np.sin(ph).ravel()]
    idx = lambda i, j: (i % n) * m + (j % m)  # noqa: E731
    F = []
    for i in range(n):
        for j in range(m):
            F.append([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)])
            F.append([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)])
    return V, np.array(F, dtype=np.int64)


def test_icosphere_is_outward_and_closed():
    V, F = icosphere(2)
    assert len(V) == 162 and len(F) == 320
    check_sphere_topology(V, F)
    assert count_flipped(V, F) == 0
    assert np.isclose(signed_spherical_triangle_areas(V, F).sum(), 4 * np.pi)


@pytest.mark.parametrize("method", [conformal_sphere, progressive_sphere])
def test_sphere_maps_to_itself(method):
    V, F = icosphere(3)
    S = method(V, F)
    S = moebius_center(S, F, weights=np.ones(len(F)))
    S, _ = align_rotation(S, V)
    assert np.abs(np.linalg.norm(S, axis=1) - 1).max() < 1e-12
    assert np.abs(S - V).max() < 0.05
    d = parameterization_diagnostics(V, F, S)
    assert d["flipped"] == 0 and d["low_density_area"] == 0.0 and d["area_distortion"] < 0.05


def test_moebius_center_leaves_centred_icosphere_unchanged():
    V, F = icosphere(2)
    S = moebius_center(V, F)
    assert np.abs(S - V).max() < 1e-12


def test_moebius_center_is_idempotent_and_centres():
    V, F = icosphere(3)
    rng = np.random.default_rng(0)
    w = rng.uniform(0.5, 2.0, len(F))
    S0 = moebius_boost(V, np.array([0.5, -0.2, 0.3]))
    S1 = moebius_center(S0, F, weights=w)
    from meshmark.plugins.parameterize.moebius import vertex_weights_from_faces

    assert np.linalg.norm(weighted_centroid(S1, vertex_weights_from_faces(F, len(V), w))) < 1e-10
    S2 = moebius_center(S1, F, weights=w)
    assert np.abs(S2 - S1).max() < 1e-10
    assert count_flipped(S1, F) == 0


def test_moebius_center_rejects_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="weights"):
        moebius_center(V, F, weights=np.ones(7))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        moebius_center(V[:, :2], F)


@pytest.mark.parametrize("fixture", ["tetrahedron", "octahedron"])
@pytest.mark.parametrize("method", [conformal_sphere, progressive_sphere])
def test_platonic_solids_map_without_flips(fixture, method, request):
    V, F = request.getfixturevalue(fixture)
    S = method(V, F)
    assert np.allclose(np.linalg.norm(S, axis=1), 1)
    assert parameterization_diagnostics(V, F, S)["flipped"] == 0


def test_diagnostics_closed_form():
    V, F = icosphere(2)
    d = parameterization_diagnostics(V, F, V)
    assert d == pytest.approx({"flipped": 0, "low_density_area": 0.0, "area_distortion": 0.0, "coverage": 1.0},
                              abs=0.02)
    Sflip = V.copy()
    a, b = F[0, 0], F[0, 1]
    Sflip[[a, b]] = Sflip[[b, a]]  # swapping two neighbours folds the triangles between them
    assert parameterization_diagnostics(V, F, Sflip)["flipped"] > 0
    with pytest.raises(ValueError, match="S must be"):
        parameterization_diagnostics(V, F, V[:-1])


def test_topology_check_messages():
    V, F = torus()
    with pytest.raises(TopologyError, match="genus 1"):
        check_sphere_topology(V, F)
    Vi, Fi = icosphere(1)
    with pytest.raises(TopologyError, match="open"):
        check_sphere_topology(Vi, Fi[1:])
    with pytest.raises(TopologyError, match="components"):
        check_sphere_topology(np.vstack([Vi, Vi + 3]), np.vstack([Fi, Fi + len(Vi)]))
    with pytest.raises(TopologyError, match="used by no face"):
        check_sphere_topology(np.vstack([Vi, [[5.0, 5, 5]]]), Fi)
    with pytest.raises(TopologyError, match="same direction"):
        Fb = Fi.copy()
        Fb[0] = Fb[0, ::-1]
        check_sphere_topology(Vi, Fb)


def test_radial_never_raises_on_torus():
    V, F = torus()
    S = radial_sphere(V, F)
    assert S.shape == V.shape and np.allclose(np.linalg.norm(S, axis=1), 1)
    d = parameterization_diagnostics(V, F, S)
    assert d["flipped"] > 0  # a torus cannot map bijectively
    assert 0.0 <= d["coverage"] <= 1.0


def test_progressive_rejects_unknown_methods():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="base_method"):
        progressive_sphere(V, F, base_method="magic")
    with pytest.raises(ValueError, match="area_method"):
        progressive_sphere(V, F, area_method="magic")


def test_inward_oriented_input_is_handled():
    V, F = icosphere(2)
    Fin = F[:, ::-1].copy()
    S = conformal_sphere(V, Fin)
    d = parameterization_diagnostics(V, Fin, S)
    assert d["flipped"] == 0 and d["low_density_area"] == 0.0


def _jittered_icosphere(levels=3, scale=0.01, seed=0):
    V, F = icosphere(levels)
    rng = np.random.default_rng(seed)
    S = V + rng.normal(scale=scale, size=V.shape)
    return V, F, S / np.linalg.norm(S, axis=1, keepdims=True)


def test_mean_value_weights_reproduce_a_valid_map():
    from meshmark.plugins.geometry import uniform_adjacency
    from meshmark.plugins.parameterize.multiresolution import mean_value_weights

    _, F, S = _jittered_icosphere()
    assert count_flipped(S, F) == 0
    W = mean_value_weights(S, F)
    A = uniform_adjacency(F, len(S))
    assert np.array_equal(W.indptr, A.indptr) and np.array_equal(W.indices, A.indices)
    assert (W.data > 0).all() and np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)
    edge = np.median(np.linalg.norm(S[F[:, 0]] - S[F[:, 1]], axis=1))

    def relaxed(M):
        X = (M @ S) / np.asarray(M.sum(axis=1))
        return X / np.linalg.norm(X, axis=1, keepdims=True)

    # one Tutte step with these weights leaves every vertex (nearly) where it is, uniform weights
    # move the jittered vertices by a quarter edge (measured 0.0012 vs 0.28 edges)
    assert np.abs(relaxed(W) - S).max() < 0.01 * edge
    assert np.abs(relaxed(A) - S).max() > 0.1 * edge


def test_half_edge_slots_match_the_generic_path():
    from meshmark.plugins.geometry import uniform_adjacency
    from meshmark.plugins.parameterize.multiresolution import half_edge_slots, mean_value_weights

    _, F, S = _jittered_icosphere(2)
    slots = half_edge_slots(F, len(S))
    A = uniform_adjacency(F, len(S))
    assert slots is not None and abs(slots.adjacency - A).max() == 0
    assert np.array_equal(np.sort(slots.forward), np.arange(3 * len(F)))
    assert np.array_equal(np.sort(slots.backward), np.arange(3 * len(F)))
    assert abs(mean_value_weights(S, F, slots) - mean_value_weights(S, F)).max() < 1e-14
    assert half_edge_slots(F[1:], len(S)) is None  # open: a half-edge without its twin
    assert half_edge_slots(np.vstack([F, F[:1]]), len(S)) is None  # a repeated face


def test_voronoi_mass_matches_libigl():
    import igl
    from meshmark.plugins.parameterize.curvature_flow import voronoi_mass

    V, F = icosphere(3)
    rng = np.random.default_rng(1)
    V = V * np.array([1.0, 0.5, 1.5]) + rng.normal(scale=0.03, size=V.shape)  # obtuse triangles too
    mass = voronoi_mass(V, F)
    assert np.abs(mass - igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()).max() < 1e-14
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
    assert mass.sum() == pytest.approx(area, rel=1e-12) and (mass > 0).all()


def test_mean_value_untangle_repairs_a_fold_locally():
    from meshmark.plugins.parameterize.multiresolution import spherical_untangle

    V, F = icosphere(3)
    S0 = moebius_boost(V, np.array([0.0, 0.0, 0.6]))  # a valid map with a strong density gradient
    v, u = F[0, 0], F[0, 1]
    S = S0.copy()
    S[v] = S0[v] + 2.5 * (S0[u] - S0[v])  # push a vertex across its neighbour
    S[v] /= np.linalg.norm(S[v])
    assert count_flipped(S, F) > 0
    R = spherical_untangle(S, F, mean_value=True)
    assert count_flipped(R, F) == 0
    moved = np.abs(R - S).max(axis=1) > 0
    assert moved[v] and moved.sum() < 30  # the fold and one ring around it (measured 13)
    before = parameterization_diagnostics(V, F, S0)["area_distortion"]
    assert parameterization_diagnostics(V, F, R)["area_distortion"] == pytest.approx(before, abs=0.01)


def test_reweighted_tutte_starts_in_equilibrium_from_mean_value_weights():
    from meshmark.plugins.parameterize import reweighted_tutte
    from meshmark.plugins.parameterize.multiresolution import mean_value_weights

    V, F = icosphere(3)
    S0 = moebius_boost(V, np.array([0.0, 0.0, 0.6]))
    # beta = 0: no reweighting, only the Jacobi sweeps with the start weights
    kept = reweighted_tutte(S0, F, V, outer=3, inner=10, beta=0.0, center=False,
                            initial_weights=mean_value_weights(S0, F))
    uniform = reweighted_tutte(S0, F, V, outer=3, inner=10, beta=0.0, center=False)
    # measured 0.028 vs 0.10: uniform weights pull the boosted map back towards the round one
    assert np.abs(kept - S0).max() < 0.4 * np.abs(uniform - S0).max()
    with pytest.raises(ValueError, match="initial_weights must be"):
        reweighted_tutte(S0, F, V, initial_weights=mean_value_weights(S0[:-2], F[:10]))


def test_cmcf_is_the_progressive_hierarchy_on_a_curvature_flow_base():
    """The cmcf map *is* the coarse-to-fine machinery with a CMCF base embedding (one code path)."""
    V, F = geometry.icosphere(3)
    V = V * (1.0 + 0.3 * V[:, [0]] ** 2)
    S = conformal_sphere(V, F, coarse_vertices=100, steps=4, time_step=2.0)
    T = progressive_sphere(V, F, base_vertices=100, base_method="cmcf", cmcf_steps=4, cmcf_time_step=2.0)
    assert np.array_equal(S, T) and count_flipped(S, F) == 0


def test_voronoi_mass_of_a_degenerate_triangle_is_finite_and_silent():
    import warnings

    from meshmark.plugins.parameterize.curvature_flow import voronoi_mass

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0]], dtype=float)  # vertex 3 repeats vertex 0
    F = np.array([[0, 1, 2], [0, 3, 1]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mass = voronoi_mass(V, F)
    np.testing.assert_allclose(mass, [0.25, 0.125, 0.125, 0.0])
