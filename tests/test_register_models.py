"""Registration on the shared real meshes (skipped when ../shared/models is absent)."""

import numpy as np
import pytest
from meshmark.plugins.attack import (
    PAPER_ATTACKS,
    crop,
    random_similarity,
    reorder,
    rotate,
    simplify,
    subdivide,
)
from meshmark.plugins.mesh import bounding_box_diagonal
from meshmark.plugins.register import align, apply_transform

try:
    from tests.conftest import shared_model
except ImportError:  # tests/ not a package
    from conftest import shared_model

pytestmark = pytest.mark.models


def read_obj(path):
    """Tiny OBJ reader: ``v`` lines and (fan-triangulated) ``f`` lines, 1-based or negative indices."""
    V, F = [], []
    for line in open(path):
        parts = line.split()
        if parts and parts[0] == "v":
            V.append([float(x) for x in parts[1:4]])
        elif parts and parts[0] == "f":
            idx = [int(p.split("/")[0]) for p in parts[1:]]
            idx = [i - 1 if i > 0 else len(V) + i for i in idx]
            F.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.array(V, dtype=float), np.array(F, dtype=np.int64)


def recovery_error(result, V_attacked, V):
    return float(np.abs(apply_transform(V_attacked, result.matrix) - V).max() / bounding_box_diagonal(V))


@pytest.fixture(scope="module")
def horse():
    return read_obj(shared_model("horse.obj"))


@pytest.fixture(scope="module")
def stanford_bunny():
    return read_obj(shared_model("stanford-bunny.obj"))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_horse_random_similarities(horse, seed):
    V, F = horse
    V2, F2 = random_similarity(V, F, seed=seed)
    result = align(V2, F2, V, F)
    assert result.converged and result.residual_rel < 1e-4
    assert recovery_error(result, V2, V) < 1e-6


@pytest.mark.parametrize("name", ["scale-3-0.5-0.2", "rotate-x30-z60"])
def test_stanford_bunny_paper_transforms(stanford_bunny, name):
    V, F = stanford_bunny
    fn, kw = PAPER_ATTACKS[name]
    V2, F2 = fn(V, F, **kw)
    result = align(V2, F2, V, F)
    assert result.converged and result.residual_rel < 1e-4
    used = np.unique(F)  # the 1113 unreferenced vertices carry no information
    assert recovery_error(result, V2[used], V[used]) < 1e-6


def test_stanford_bunny_simplified_and_reordered(stanford_bunny):
    V, F = stanford_bunny
    V1, F1 = rotate(V, F, (0, 140, 20))
    V2, F2 = reorder(*simplify(V1, F1, 0.3), seed=1)
    result = align(V2, F2, V, F)
    assert result.converged and result.residual_rel < 5e-4
    used = np.unique(F)
    assert recovery_error(result, V1[used], V[used]) < 5e-3


def test_bunny_cropped_and_subdivided():
    V, F = read_obj(shared_model("bunny-libigl.obj"))
    V1, F1 = rotate(V, F, (80, 0, -30))
    for V2, F2 in (crop(V1, F1, 0.1, seed=3), subdivide(V1, F1, "loop")):
        result = align(V2, F2, V, F)
        assert result.converged
        assert recovery_error(result, V1, V) < 5e-3
