"""Spherical parameterization on the shared real meshes (skipped when /work/shared/models is absent)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import shared_model  # noqa: E402
from meshmark.flow import StageContext  # noqa: E402
from meshmark.plugins.mesh import Mesh  # noqa: E402
from meshmark.plugins.parameterize import SphericalMesh, TopologyError  # noqa: E402
from meshmark.plugins.parameterize.stages import sphere_cmcf, sphere_progressive, sphere_radial  # noqa: E402


def read_mesh(path):
    from meshmark.plugins.io import read_mesh as read

    return read(path)[:2]


def filled(V, F):
    """The mesh as meshmark prepares it (unreferenced vertices dropped, holes filled)."""
    from meshmark.plugins.prepare import prepare_mesh

    p = prepare_mesh(V, F)
    return p.V, p.F

def ctx():
    return StageContext(node="parameterize")


@pytest.mark.parametrize("name", ["spot.obj", "cow-libigl.obj", "bunny-libigl.obj"])
def test_small_models_bijective(name):
    V, F = read_mesh(shared_model(name))
    out = sphere_cmcf(Mesh(V, F, name=name), context=ctx())
    assert isinstance(out, SphericalMesh)
    d = out.diagnostics
    assert d["flipped"] == 0 and out.bijective
    assert set(["flipped", "low_density_area", "area_distortion", "coverage"]) <= set(d)
    assert np.allclose(np.linalg.norm(out.S, axis=1), 1)
    assert d["coverage"] > 0.95  # measured 0.986 (cow) .. 1.0 (spot)
    assert d["low_density_area"] == pytest.approx(1 - d["coverage"])


def test_progressive_small_model():
    V, F = read_mesh(shared_model("spot.obj"))
    out = sphere_progressive(Mesh(V, F, name="spot"), context=ctx())
    assert out.diagnostics["flipped"] == 0 and out.method == "progressive"
    assert out.diagnostics["low_density_area"] < 0.05


def test_area_correction_beats_conformal():
    from meshmark.plugins.parameterize import conformal_sphere, parameterization_diagnostics

    V, F = read_mesh(shared_model("spot.obj"))
    conformal = parameterization_diagnostics(V, F, conformal_sphere(V, F, area_correction=False))
    corrected = parameterization_diagnostics(V, F, conformal_sphere(V, F))
    assert conformal["flipped"] == 0 and corrected["flipped"] == 0
    assert conformal["low_density_area"] > 0.2  # the conformal map starves the legs and ears
    assert corrected["low_density_area"] < 0.05
    assert corrected["area_distortion"] < 0.5 * conformal["area_distortion"]


def test_stage_output_does_not_mutate_input():
    V, F = read_mesh(shared_model("bunny-libigl.obj"))
    mesh = Mesh(V, F)
    V0 = mesh.V.copy()
    out = sphere_cmcf(mesh, context=ctx())
    assert np.array_equal(mesh.V, V0) and out.mesh is mesh and out.S.shape == V.shape


def test_cmcf_is_deterministic():
    V, F = read_mesh(shared_model("bunny-libigl.obj"))
    a = sphere_cmcf(Mesh(V, F), context=ctx()).S
    b = sphere_cmcf(Mesh(V, F), context=ctx()).S
    assert np.array_equal(a, b)


@pytest.mark.parametrize("stage_fn", [sphere_cmcf, sphere_progressive])
def test_genus_one_raises(stage_fn):
    V, F = read_mesh(shared_model("bad/rocker-arm.obj"))
    with pytest.raises(TopologyError, match="genus"):
        stage_fn(Mesh(V, F), context=ctx())


def test_radial_on_genus_one_reports():
    V, F = read_mesh(shared_model("bad/rocker-arm.obj"))
    c = ctx()
    out = sphere_radial(Mesh(V, F), context=c)
    assert not out.bijective and out.method == "radial"
    assert isinstance(out.diagnostics["flipped"], int)
    assert c.messages and "coverage" in c.messages[0]


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, max_low_density",
    # measured: armadillo 0.0003, filled stanford bunny 0.0000, horse 0.0001 (before the mean value
    # repair and the fine-level weights of progressive_sphere: 0.006, 0.0016, 0.037 as read and
    # 0.105 as prepared)
    [("armadillo-odedstein.obj", 0.005), ("stanford-bunny.obj", 0.005), ("horse.obj", 0.005)],
)
def test_large_models_bijective(name, max_low_density):
    V, F = read_mesh(shared_model(name))
    if name == "stanford-bunny.obj":
        V, F = filled(V, F)
    out = sphere_cmcf(Mesh(V, F), context=ctx())
    assert out.diagnostics["flipped"] == 0
    assert out.diagnostics["low_density_area"] < max_low_density



def test_scale_preserving_untangle_keeps_density():
    """``length_power=2`` repairs the scattered folds of a prolonged map without spreading its
    compressed regions (uniform local Tutte relaxation does)."""
    from meshmark.plugins.parameterize import conformal_sphere, parameterization_diagnostics
    from meshmark.plugins.parameterize.multiresolution import (
        decimate_for_hierarchy,
        normalize_surface,
        outward_faces,
        prolong_to_fine,
        spherical_untangle,
    )

    V, F = read_mesh(shared_model("bunny-libigl.obj"))
    F = outward_faces(V, F)
    Vn = normalize_surface(V, F)
    Vc, Fc = decimate_for_hierarchy(Vn, F, 1000)
    Fc = outward_faces(Vc, Fc)
    S = prolong_to_fine(Vn, Vc, Fc, conformal_sphere(Vc, Fc), F)
    start = parameterization_diagnostics(V, F, S)
    assert start["flipped"] > 0  # measured 39 folded faces, low-density area 0.004
    kept = parameterization_diagnostics(V, F, spherical_untangle(S, F, rings=0, length_power=2.0))
    uniform = parameterization_diagnostics(V, F, spherical_untangle(S, F))
    mean_value = parameterization_diagnostics(V, F, spherical_untangle(S, F, mean_value=True))
    assert kept["flipped"] == 0 and uniform["flipped"] == 0 and mean_value["flipped"] == 0
    # measured: kept 0.022, uniform 0.084, mean value 0.0007 (the start 0.0043 counts the folded
    # faces as empty); area distortion 0.40, 0.71, 0.23 (start 0.32)
    assert kept["low_density_area"] < 0.04
    assert kept["low_density_area"] < 0.5 * uniform["low_density_area"]
    assert kept["area_distortion"] < uniform["area_distortion"]
    assert mean_value["low_density_area"] < min(0.005, 0.25 * kept["low_density_area"])
    assert mean_value["area_distortion"] < min(kept["area_distortion"], start["area_distortion"])


def _face_order_variants(F, seed=0):
    """The same surface under other face orders: rotated corners, and a seeded face permutation
    with random corner rotations."""
    rng = np.random.default_rng(seed)
    G = F[rng.permutation(len(F))]
    shift = rng.integers(0, 3, len(G))
    return {
        "rotated": np.ascontiguousarray(np.roll(F, 1, axis=1)),
        "permuted": np.ascontiguousarray(np.take_along_axis(G, (np.arange(3) + shift[:, None]) % 3, axis=1)),
    }


@pytest.mark.slow
def test_horse_quality_does_not_depend_on_face_order():
    """The horse's thin legs are where a spherical map starves; which of its triangles fold during
    prolongation depends on the decimation, hence on the face order. Measured low-density area
    before the fix: 0.105 as prepared, 0.037 as read, 0.059-0.109 for other orders; now
    0.0001-0.0002 for all."""
    from meshmark.plugins.parameterize import conformal_sphere, parameterization_diagnostics

    V_read, F_read = read_mesh(shared_model("horse.obj"))  # inward oriented
    V, F = filled(V_read, F_read)  # as every pipeline maps it: reoriented, F_read[:, [0, 2, 1]]
    variants = {"prepared": (V, F), "as read": (V_read, F_read)}
    variants.update({name: (V, G) for name, G in _face_order_variants(F).items()})
    results = {}
    for name, (X, G) in variants.items():
        results[name] = parameterization_diagnostics(X, G, conformal_sphere(X, G))
    for name, d in results.items():
        assert d["flipped"] == 0, name
        assert d["low_density_area"] < 0.001, (name, d)  # measured 0.00007 .. 0.0002
        assert d["area_distortion"] < 0.3, (name, d)  # measured 0.15 .. 0.19
