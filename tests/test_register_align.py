"""Registration: recovers the paper's transforms, far translations, extreme scales, re-ordering and
re-meshing; refuses mirrors (unless allowed) and unrelated shapes; validators."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import (
    PAPER_ATTACKS,
    crop,
    random_similarity,
    reorder,
    rotate,
    scale,
    simplify,
    subdivide,
)
from meshmark.plugins.mesh import Mesh, bounding_box_diagonal
from meshmark.plugins.register import Alignment, RegistrationError, align, apply_transform


def mirror_symmetric_mesh(asymmetry=0.05, levels=4):
    """Bumps placed symmetrically about the plane x = 0, plus one small bump that breaks the symmetry."""
    from meshmark.plugins.attack.connectivity import midpoint_subdivide

    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    V, F = midpoint_subdivide(V, F, levels)
    U = V / np.linalg.norm(V, axis=1, keepdims=True)
    d = np.array([[0.6, 0.5, 0.3], [0.2, -0.7, 0.4], [0.0, 0.3, -0.9], [0.0, 1.0, 0.2]])
    d = np.vstack([d, d * [-1, 1, 1]])
    amp = np.array([0.5, 0.3, 0.4, 0.25] * 2)
    d = np.vstack([d, [0.5, -0.2, -0.6]])
    amp = np.r_[amp, asymmetry]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1 + (amp[None, :] * np.exp(-((U @ d.T - 1) ** 2) / 0.08)).sum(axis=1)
    return U * r[:, None], F


def torus(n_major=48, n_minor=24, R=1.0, r=0.35):
    u, v = np.meshgrid(np.arange(n_major) * 2 * np.pi / n_major, np.arange(n_minor) * 2 * np.pi / n_minor, indexing="ij")
    V = np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F


@pytest.fixture(scope="module")
def star():
    return star_mesh(seed=1, levels=4)


def recovery_error(result, V_attacked, V):
    """Max distance between the aligned attacked vertices and their originals, relative to the diagonal."""
    return float(np.abs(apply_transform(V_attacked, result.matrix) - V).max() / bounding_box_diagonal(V))


@pytest.mark.parametrize("name", [n for n in PAPER_ATTACKS if n not in ("subdivide-1to4", "lossy-compression")])
def test_recovers_paper_transforms(star, name):
    V, F = star
    fn, kw = PAPER_ATTACKS[name]
    V2, F2 = fn(V, F, **kw)
    result = align(V2, F2, V, F)
    assert isinstance(result, Alignment)
    assert result.converged and result.residual_rel < 1e-4
    assert recovery_error(result, V2, V) < 1e-6
    assert result.kind == ("affine" if name.startswith("scale") else "rigid")
    assert np.linalg.det(result.matrix[:3, :3]) > 0


def test_recovers_composed_rotation_and_anisotropic_scale(star):
    V, F = star
    V2, F2 = rotate(*scale(*rotate(V, F, (20, 50, 10)), (3, 0.5, 0.2)), (0, 0, 45))
    result = align(V2, F2, V, F)
    assert result.converged and result.kind == "affine" and recovery_error(result, V2, V) < 1e-6


def test_affine_not_used_when_forbidden(star):
    V, F = star
    V2, F2 = scale(V, F, (0.6, 2, 3))
    result = align(V2, F2, V, F, allow_affine=False)
    assert result.kind != "affine" and not result.converged


@pytest.mark.parametrize("offset", [(20, 0, 0), (1e4, -3e4, 2e4)])
def test_far_translation_does_not_collapse_scale(star, offset):
    V, F = star
    V2 = rotate(V, F, (0, 0, 120))[0] + np.asarray(offset, float)
    result = align(V2, F, V, F)
    assert result.converged and recovery_error(result, V2, V) < 1e-6
    assert result.scale == pytest.approx(1.0, abs=1e-8)


@pytest.mark.parametrize("factor", [1e-3, 1e3])
def test_extreme_uniform_scales(star, factor):
    V, F = star
    V2, F2 = rotate(*scale(V, F, factor), (10, -40, 75))
    result = align(V2, F2, V, F)
    assert result.converged and result.residual_rel < 1e-4
    assert result.kind == "similarity" and result.scale == pytest.approx(1 / factor, rel=1e-8)
    assert recovery_error(result, V2, V) < 1e-6


def test_reordered_random_similarity(star):
    V, F = star
    V1, F1 = random_similarity(V, F, seed=3)
    V2, F2 = reorder(V1, F1, seed=9)
    result = align(V2, F2, V, F)
    assert result.converged and result.residual_rel < 1e-4
    # vertex i of the similarity went to some slot of the re-ordered mesh: compare as sets
    from scipy.spatial import cKDTree

    d, _ = cKDTree(V).query(apply_transform(V2, result.matrix))
    assert d.max() < 1e-6 * bounding_box_diagonal(V)


@pytest.mark.parametrize(
    "remesh",
    [
        lambda V, F: subdivide(V, F, "midpoint"),
        lambda V, F: subdivide(V, F, "loop"),
        lambda V, F: subdivide(V, F, "sqrt3"),
        lambda V, F: simplify(V, F, 0.3),
        lambda V, F: crop(V, F, 0.1, seed=2),
    ],
    ids=["midpoint", "loop", "sqrt3", "simplify30", "crop10"],
)
def test_remeshed_suspect_after_motion(star, remesh):
    V, F = star
    V_moved, F_moved = rotate(V, F, (35, -20, 140))
    V_moved = V_moved * 2.5 + [5, -7, 3]
    V2, F2 = remesh(V_moved, F_moved)
    result = align(V2, F2, V, F)
    assert result.converged, result
    # the motion is recovered: the original vertices, moved and mapped back, land on themselves
    R = result.matrix
    back = apply_transform(V_moved, R)
    assert np.abs(back - V).max() / bounding_box_diagonal(V) < 2e-2
    assert np.linalg.det(R[:3, :3]) > 0


def test_midpoint_subdivision_is_exact(star):
    V, F = star
    V2, F2 = subdivide(*rotate(V, F, (0, 30, 0)), "midpoint")
    result = align(V2, F2, V, F)
    assert result.residual_rel < 1e-4 and recovery_error(result, V2[: len(V)], V) < 1e-6


def test_no_mirror_image_on_near_symmetric_shape():
    V, F = mirror_symmetric_mesh()
    for angles in [(0, 0, 0), (30, 0, 60), (0, 180, 0), (120, -45, 10)]:
        V2, F2 = rotate(V, F, angles)
        result = align(V2, F2, V, F)
        assert np.linalg.det(result.matrix[:3, :3]) > 0
        assert result.converged and recovery_error(result, V2, V) < 1e-6, angles


def test_mirror_recovered_only_when_allowed():
    V, F = star_mesh(seed=4, levels=4)
    V2, F2 = rotate(*scale(V, F, (-1, 1, 1)), (10, 20, 30))
    F2 = F2[:, ::-1].copy()
    allowed = align(V2, F2, V, F, allow_mirror=True)
    assert allowed.converged and np.linalg.det(allowed.matrix[:3, :3]) < 0
    assert recovery_error(allowed, V2, V) < 1e-6
    refused = align(V2, F2, V, F, allow_mirror=False)
    assert np.linalg.det(refused.matrix[:3, :3]) > 0
    assert not refused.converged


def test_unrelated_shape_not_converged(star):
    V, F = star
    Vt, Ft = torus()
    result = align(Vt, Ft, V, F)
    assert not result.converged
    assert result.residual_rel > 5e-3


def test_deterministic(star):
    V, F = star
    V2, F2 = random_similarity(V, F, seed=11)
    a, b = align(V2, F2, V, F, seed=3), align(V2, F2, V, F, seed=3)
    assert a.matrix.tobytes() == b.matrix.tobytes() and a.start == b.start


def test_apply_transform_identity_and_translation(octahedron):
    V, _ = octahedron
    M = np.eye(4)
    M[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(apply_transform(V, M), V + [1, 2, 3])


@pytest.mark.parametrize("bad", [np.eye(3), np.ones((4, 4)), np.full((4, 4), np.nan)])
def test_apply_transform_rejects_bad_matrix(octahedron, bad):
    with pytest.raises(ValueError, match="matrix"):
        apply_transform(octahedron[0], bad)


def test_apply_transform_rejects_bad_points():
    with pytest.raises(ValueError, match="V must be"):
        apply_transform(np.zeros((3, 2)), np.eye(4))


@pytest.mark.parametrize(
    "kw,match", [({"trim": 0.6}, "trim"), ({"trim": -0.1}, "trim"), ({"max_iterations": 0}, "max_iterations")]
)
def test_align_rejects_bad_params(octahedron, kw, match):
    V, F = octahedron
    with pytest.raises(RegistrationError, match=match):
        align(V, F, V, F, **kw)


def test_align_rejects_meshes_without_faces(octahedron):
    V, F = octahedron
    with pytest.raises(RegistrationError, match="faces"):
        align(V, np.zeros((0, 3), dtype=np.int64), V, F)
    assert issubclass(RegistrationError, ValueError)


def test_align_stage_meta_and_geometry(star):
    from meshmark.flow.stage import STAGE_ATTR
    from meshmark.plugins.register.stages import align_stage

    (spec,) = getattr(align_stage, STAGE_ATTR)
    assert spec.id == "register.align:icp" and spec.inputs == ("suspect", "reference")
    V, F = star
    reference = Mesh(V, F, name="star")
    suspect = Mesh(*rotate(V, F, (0, 30, 0)), name="star", meta={"attack": {"name": "rotate"}})
    V0 = suspect.V.copy()
    out = align_stage(suspect, reference)
    info = out.meta["registration"]
    assert set(info) >= {"kind", "residual_rel", "converged", "matrix", "seconds"}
    assert info["converged"] is True and info["kind"] == "rigid"
    assert isinstance(info["matrix"], list) and np.asarray(info["matrix"]).shape == (4, 4)
    np.testing.assert_allclose(out.V, V, atol=1e-9)
    np.testing.assert_array_equal(out.F, suspect.F)
    np.testing.assert_array_equal(suspect.V, V0)
    assert out.meta["attack"] == {"name": "rotate"} and "registration" not in suspect.meta


def test_converged_residual_threshold_is_a_parameter(star):
    from meshmark.plugins.attack import laplacian_smooth

    V, F = star
    V1, F1 = rotate(V, F, (0, 30, 0))
    V2, F2 = laplacian_smooth(V1, F1, 30, 0.1)
    strict = align(V2, F2, V, F)
    loose = align(V2, F2, V, F, converged_residual=10 * max(strict.residual_rel, 1e-3))
    assert not strict.converged and strict.residual_rel > 2e-3
    assert loose.converged
    np.testing.assert_allclose(loose.matrix, strict.matrix)
    with pytest.raises(RegistrationError, match="converged_residual"):
        align(V, F, V, F, converged_residual=0.0)


def test_align_stage_warns_when_not_converged(star):
    from meshmark.flow import StageContext
    from meshmark.plugins.register.stages import align_stage

    V, F = star
    context = StageContext(node="register")
    out = align_stage(Mesh(*torus(), name="torus"), Mesh(V, F, name="star"), context=context)
    assert out.meta["registration"]["converged"] is False
    assert len(context.messages) == 1 and "did not converge" in context.messages[0]
