"""The attack stages: registered names, returned Mesh, meta, inputs untouched."""

import numpy as np
import pytest
from meshmark.flow.stage import STAGE_ATTR
from meshmark.plugins.attack import stages
from meshmark.plugins.mesh import Mesh


def spec_of(fn):
    (spec,) = getattr(fn, STAGE_ATTR)
    return spec


def test_stage_names_and_params():
    names = {spec_of(getattr(stages, n)).stage for n in dir(stages) if hasattr(getattr(stages, n), STAGE_ATTR)}
    assert names == {
        "attack.translate", "attack.rotate", "attack.scale", "attack.similarity", "attack.reorder",
        "attack.noise", "attack.smooth", "attack.quantize", "attack.simplify", "attack.subdivide",
        "attack.crop", "attack.draco", "attack.paper", "attack.taubin", "attack.remesh", "attack.marching-cubes",
        "attack.scan",
    }
    assert "one of 'loop', 'midpoint', 'sqrt3'" == spec_of(stages.subdivide_stage).params["scheme"].type_name
    assert spec_of(stages.paper_stage).params["name"].type_name.count("'") == 2 * 9


CASES = [
    (stages.translate_stage, {"offset": [20.0, -5.0, -13.0]}),
    (stages.rotate_stage, {"angles": [30.0, 0.0, 60.0]}),
    (stages.scale_stage, {"factors": [0.6, 2.0, 3.0]}),
    (stages.similarity_stage, {"seed": 1}),
    (stages.reorder_stage, {"seed": 1}),
    (stages.noise_stage, {"intensity": 0.003, "seed": 1}),
    (stages.smooth_stage, {"iterations": 3}),
    (stages.quantize_stage, {"bits": 4}),
    (stages.simplify_stage, {"ratio": 0.5}),
    (stages.subdivide_stage, {"scheme": "sqrt3"}),
    (stages.crop_stage, {"fraction": 0.1, "seed": 1}),
    (stages.draco_stage, {"bits": 11}),
    (stages.paper_stage, {"name": "rotate-y30"}),
]


@pytest.mark.parametrize("fn,params", CASES, ids=[f.__name__ for f, _ in CASES])
def test_stage_returns_new_mesh_with_meta(fn, params, octahedron):
    from meshmark.plugins.attack.connectivity import midpoint_subdivide

    V, F = midpoint_subdivide(*octahedron, 2)
    mesh = Mesh(V, F, name="octa", meta={"source": "test"})
    V0, F0 = mesh.V.copy(), mesh.F.copy()
    out = fn(mesh, **params)
    assert isinstance(out, Mesh) and out is not mesh and out.name == "octa"
    assert out.meta["attack"]["name"] == spec_of(fn).stage.split(".")[1]
    for k, v in params.items():
        key = "preset" if fn is stages.paper_stage else k
        assert out.meta["attack"][key] == v
    assert out.meta["source"] == "test" and "attack" not in mesh.meta
    np.testing.assert_array_equal(mesh.V, V0)
    np.testing.assert_array_equal(mesh.F, F0)
    assert out.V.shape != V0.shape or not np.array_equal(out.V, V0) or not np.array_equal(out.F, F0)


@pytest.mark.parametrize("fn,params", CASES, ids=[f.__name__ for f, _ in CASES])
def test_stage_deterministic(fn, params, octahedron):
    from meshmark.plugins.attack.connectivity import midpoint_subdivide

    mesh = Mesh(*midpoint_subdivide(*octahedron, 2), name="octa")
    a, b = fn(mesh, **params), fn(mesh, **params)
    assert a.V.tobytes() == b.V.tobytes() and a.F.tobytes() == b.F.tobytes()
