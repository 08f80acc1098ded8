"""Similarity / affine attacks: closed-form cases, conventions, invariants, determinism, validators."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import (
    PAPER_ATTACKS,
    random_similarity,
    rotate,
    rotation_matrix,
    scale,
    translate,
)


def edge_lengths(V, F):
    return np.linalg.norm(V[F] - V[np.roll(F, -1, axis=1)], axis=2).reshape(-1)


def test_translate_adds_offset(tetrahedron):
    V, F = tetrahedron
    V2, F2 = translate(V, F, (20, -5, -13))
    np.testing.assert_allclose(V2 - V, np.tile([20, -5, -13], (len(V), 1)))
    assert np.array_equal(F2, F) and F2 is not F


def test_rotation_convention_x_then_y_then_z():
    # 90 degrees about x maps y to z (right-hand rule)
    np.testing.assert_allclose(rotation_matrix((90, 0, 0)) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rotation_matrix((0, 90, 0)) @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rotation_matrix((0, 0, 90)) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # the paper's "x 30 and z 60": x first, then z, about the fixed axes
    R = rotation_matrix((30, 0, 60))
    np.testing.assert_allclose(R, rotation_matrix((0, 0, 60)) @ rotation_matrix((30, 0, 0)), atol=1e-12)
    assert not np.allclose(R, rotation_matrix((30, 0, 0)) @ rotation_matrix((0, 0, 60)))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_rotate_keeps_edge_lengths():
    V, F = star_mesh()
    V2, _ = rotate(V, F, (30, 0, 60))
    np.testing.assert_allclose(edge_lengths(V2, F), edge_lengths(V, F), rtol=1e-12)


def test_scale_uniform_and_per_axis(octahedron):
    V, F = octahedron
    np.testing.assert_allclose(scale(V, F, 2.5)[0], 2.5 * V)
    np.testing.assert_allclose(scale(V, F, (0.6, 2, 3))[0], V * [0.6, 2, 3])


def test_random_similarity_keeps_edge_length_ratios_and_is_deterministic():
    V, F = star_mesh()
    V2, F2 = random_similarity(V, F, seed=7)
    ratio = edge_lengths(V2, F) / edge_lengths(V, F)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-10)
    assert not np.isclose(ratio[0], 1.0)
    V3, _ = random_similarity(V, F, seed=7)
    assert V2.tobytes() == V3.tobytes()
    assert not np.allclose(random_similarity(V, F, seed=8)[0], V2)
    # a proper map: orientation (signed volume) keeps its sign
    def volume(V):
        return np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6

    assert volume(V2) * volume(V) > 0


def test_paper_presets_geometric():
    V, F = star_mesh()
    fn, kw = PAPER_ATTACKS["translate-1"]
    np.testing.assert_allclose(fn(V, F, **kw)[0] - V, np.tile([20, -5, -13], (len(V), 1)))
    fn, kw = PAPER_ATTACKS["translate-2"]
    np.testing.assert_allclose(fn(V, F, **kw)[0] - V, np.tile([-2, 13, 5], (len(V), 1)))
    fn, kw = PAPER_ATTACKS["scale-3-0.5-0.2"]
    np.testing.assert_allclose(fn(V, F, **kw)[0], V * [3, 0.5, 0.2])
    fn, kw = PAPER_ATTACKS["rotate-y30"]
    np.testing.assert_allclose(fn(V, F, **kw)[0][:, 1], V[:, 1])  # y is the axis


@pytest.mark.parametrize("bad", [(1, 2), (1, np.nan, 0), "x"])
def test_translate_rejects_bad_offset(tetrahedron, bad):
    with pytest.raises(ValueError, match="offset"):
        translate(*tetrahedron, bad)


@pytest.mark.parametrize("bad", [0, (1, 0, 2), (1, 2)])
def test_scale_rejects_bad_factors(tetrahedron, bad):
    with pytest.raises(ValueError, match="factors"):
        scale(*tetrahedron, bad)


def test_rotate_rejects_bad_angles(tetrahedron):
    with pytest.raises(ValueError, match="angles_deg"):
        rotate(*tetrahedron, (30, 60))


def test_attack_rejects_bad_arrays():
    with pytest.raises(ValueError, match="V must be"):
        translate(np.zeros((4, 2)), np.zeros((1, 3), dtype=np.int64), (0, 0, 0))
