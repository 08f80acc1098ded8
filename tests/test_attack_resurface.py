"""Attacks that rebuild the surface: Taubin smoothing, marching-cubes re-extraction, simulated scan,
isotropic remeshing (issue 14 item 4)."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import (
    isotropic_remesh,
    laplacian_smooth,
    marching_cubes_resurface,
    mean_edge_length,
    simulated_scan,
    taubin_smooth,
)
from meshmark.plugins.attack.connectivity import midpoint_subdivide
from meshmark.plugins.attack.resurface import grid_nodes, grid_shape, narrow_band_distance
from meshmark.plugins.geometry import signed_volume, unique_edges
from meshmark.plugins.mesh import Mesh


@pytest.fixture(scope="module")
def sphere():
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    V, F = midpoint_subdivide(V, F, 4)
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


def closed(F, n):
    _, counts = unique_edges(F, n, return_counts=True)
    return bool(np.all(counts == 2))


def test_taubin_keeps_volume_where_laplacian_shrinks(sphere):
    V, F = sphere
    v0 = signed_volume(V, F)
    taubin = signed_volume(*taubin_smooth(V, F, 20))
    laplacian = signed_volume(*laplacian_smooth(V, F, 40, 0.5))
    assert abs(taubin / v0 - 1) < 0.02 and laplacian / v0 < 0.9


def test_taubin_removes_noise_and_leaves_a_plane(sphere):
    V, F = sphere
    rng = np.random.default_rng(0)
    noisy = V + rng.normal(0, 0.01, V.shape)
    out, F2 = taubin_smooth(noisy, F, 10)
    np.testing.assert_array_equal(F2, F)
    assert np.std(np.linalg.norm(out, axis=1)) < 0.5 * np.std(np.linalg.norm(noisy, axis=1))
    x, y = np.meshgrid(np.arange(6.0), np.arange(6.0))
    P = np.stack([x.ravel(), y.ravel(), np.zeros(36)], axis=1)
    i = (np.arange(5)[:, None] * 6 + np.arange(5)[None, :]).ravel()
    Fp = np.concatenate([np.stack([i, i + 1, i + 7], 1), np.stack([i, i + 7, i + 6], 1)])
    assert np.abs(taubin_smooth(P, Fp, 5)[0][:, 2]).max() == 0.0


@pytest.mark.parametrize("kw,match", [({"mu": 0.3}, "mu"), ({"mu": -0.4}, "mu"), ({"lambda_": 0.0}, "lambda_"),
                                      ({"iterations": -1}, "iterations")])
def test_taubin_validators(sphere, kw, match):
    with pytest.raises(ValueError, match=match):
        taubin_smooth(*sphere, **kw)


def test_narrow_band_distance_is_exact_near_the_surface(sphere):
    import igl

    V, F = sphere
    origin, counts, h = grid_shape(V.min(axis=0), V.max(axis=0), 24)

    def signed(Q):
        return igl.signed_distance(Q, V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]

    distance, inside = narrow_band_distance(signed, origin, counts, h, band=1.5, levels=2)
    S = signed(grid_nodes(origin, counts, h).reshape(-1, 3)).reshape(distance.shape)
    np.testing.assert_array_equal(inside, S < 0)
    near = np.abs(S) <= 1.5 * h
    np.testing.assert_allclose(distance[near], np.abs(S)[near], atol=1e-12)
    assert np.all(distance[~near] <= np.abs(S)[~near] + 1e-12) and np.all(distance[~near] > 1.5 * h)


@pytest.mark.parametrize("field", ["winding-number", "signed-distance"])
def test_marching_cubes_gives_a_closed_outward_sphere(sphere, field):
    V, F = sphere
    V2, F2 = marching_cubes_resurface(V, F, 32, field)
    h = 2.0 / 32
    r = np.linalg.norm(V2, axis=1)
    assert np.abs(r - 1).max() < (0.6 if field == "winding-number" else 0.3) * h
    assert closed(F2, len(V2)) and len(V2) != len(V)
    assert signed_volume(V2, F2) == pytest.approx(4 / 3 * np.pi, rel=0.05)


@pytest.mark.parametrize("field", ["winding-number", "signed-distance"])
def test_inward_oriented_input_gives_the_same_surface(sphere, field):
    # an inward-oriented mesh (negative volume, as horse.obj) must not flip the field's inside
    V, F = sphere
    V1, F1 = marching_cubes_resurface(V, F, 24, field)
    V2, F2 = marching_cubes_resurface(V, F[:, ::-1].copy(), 24, field)
    np.testing.assert_allclose(V2, V1, atol=1e-12)
    assert np.abs(np.linalg.norm(V2, axis=1) - 1).max() < 2.0 / 24


def test_scan_of_inward_oriented_input(sphere):
    V, F = sphere
    V2, F2 = simulated_scan(V, F[:, ::-1].copy(), n_points=3000, noise=0.0, resolution=24, seed=1)
    assert signed_volume(V2, F2) == pytest.approx(4 / 3 * np.pi, rel=0.15)


def test_marching_cubes_validators(sphere):
    with pytest.raises(ValueError, match="resolution"):
        marching_cubes_resurface(*sphere, 4)
    with pytest.raises(ValueError, match="field"):
        marching_cubes_resurface(*sphere, 16, "density")


def test_simulated_scan_rebuilds_the_surface(sphere):
    V, F = sphere
    V2, F2 = simulated_scan(V, F, n_points=4000, noise=0.0, resolution=32, seed=1)
    r = np.linalg.norm(V2, axis=1)
    assert np.median(np.abs(r - 1)) < 2.0 / 32 and signed_volume(V2, F2) == pytest.approx(4 / 3 * np.pi, rel=0.1)
    again = simulated_scan(V, F, n_points=4000, noise=0.0, resolution=32, seed=1)
    np.testing.assert_array_equal(again[0], V2)
    with pytest.raises(ValueError, match="n_points"):
        simulated_scan(V, F, n_points=10)
    with pytest.raises(ValueError, match="reconstruction"):
        simulated_scan(V, F, n_points=200, resolution=16, reconstruction="ball-pivot")


@pytest.mark.parametrize("relative", [1.0, 2.0])
def test_numpy_remesh_reaches_the_target_edge_on_the_surface(relative):
    import igl

    V, F = star_mesh(seed=2, levels=4)
    V2, F2 = isotropic_remesh(V, F, relative=relative, implementation="numpy")
    assert mean_edge_length(V2, F2) == pytest.approx(relative * mean_edge_length(V, F), rel=0.2)
    d2, _, _ = igl.point_mesh_squared_distance(V2, V, F)
    assert np.sqrt(d2.max()) < 1e-9 and closed(F2, len(V2))


def test_pymeshlab_remesh_when_installed():
    pytest.importorskip("pymeshlab")
    V, F = star_mesh(seed=2, levels=4)
    V2, F2 = isotropic_remesh(V, F, relative=1.5, implementation="pymeshlab")
    assert mean_edge_length(V2, F2) == pytest.approx(1.5 * mean_edge_length(V, F), rel=0.3)


def test_remesh_validators():
    V, F = star_mesh(seed=2, levels=2)
    for kw, match in [({"relative": 0.0}, "relative"), ({"target_edge_length": -1.0}, "target_edge_length"),
                      ({"implementation": "cgal"}, "implementation")]:
        with pytest.raises(ValueError, match=match):
            isotropic_remesh(V, F, **kw)


def test_stages_tag_their_attack(sphere):
    from meshmark.plugins.attack.stages import marching_cubes_stage, remesh_stage, scan_stage, taubin_stage

    mesh = Mesh(*sphere, name="sphere")
    for fn, kw, name in [(taubin_stage, {"iterations": 2}, "taubin"), (remesh_stage, {"implementation": "numpy"}, "remesh"),
                         (marching_cubes_stage, {"resolution": 16}, "marching-cubes"),
                         (scan_stage, {"n_points": 500, "resolution": 16}, "scan")]:
        out = fn(mesh, **kw)
        assert out.meta["attack"]["name"] == name and out.name == "sphere" and len(out.F) > 0
