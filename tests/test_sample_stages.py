"""The sample.* stages on a duck-typed SphericalMesh: sampling and resampling back."""

from __future__ import annotations

import types

import numpy as np
from meshmark.flow.stage import STAGE_ATTR
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.sample import SampledSignal, SphericalSampling
from meshmark.plugins.sample import stages as sample_stages
from meshmark.plugins.sphere import subdivided_sphere


def _sphere_mesh():
    h = subdivided_sphere("icosahedron", 3)
    S = np.array(h.vertices)
    rng = np.random.default_rng(0)
    S = S + rng.normal(scale=0.01, size=S.shape)  # a perturbed, still valid, parameterization
    S /= np.linalg.norm(S, axis=1, keepdims=True)
    V = S * (1 + 0.2 * S[:, [0]] ** 2) + 5.0
    mesh = Mesh(V, np.array(h.faces[3]), name="blob")
    return types.SimpleNamespace(mesh=mesh, S=S, method="test", diagnostics={}, bijective=True)


def test_stage_registration():
    specs = {s.id: s for obj in vars(sample_stages).values() for s in getattr(obj, STAGE_ATTR, ())}
    assert set(specs) == {"sample.sphere:regular", "sample.resample-mesh:default"}
    assert specs["sample.sphere:regular"].inputs == ("sphere",)
    assert set(specs["sample.sphere:regular"].params) == {"level", "base"}


def test_sample_then_resample_unmodified_is_exact():
    sphere = _sphere_mesh()
    sampling = sample_stages.sample(sphere, level=4)
    assert isinstance(sampling, SphericalSampling) and sampling.name == "blob"
    assert sampling.diagnostics["unlocated_samples"] == 0
    mesh = sample_stages.resample(SampledSignal(sampling.P, sampling))
    assert isinstance(mesh, Mesh) and mesh.name == "blob"
    assert np.array_equal(mesh.V, sphere.mesh.V) and np.array_equal(mesh.F, sphere.mesh.F)
    assert mesh.meta["resampled"]["level"] == 4
    # inputs are not mutated
    assert mesh.F is not sphere.mesh.F


def test_default_level_and_base_param():
    sphere = _sphere_mesh()
    sampling = sample_stages.sample(sphere, base="octahedron")
    assert sampling.base == "octahedron" and sampling.level == 4  # 258 < 642 <= 1026
