"""Registration that fails only when the pose is wrong: symmetric references give candidate poses and the
mark chooses (issue 13), partial and heavily attacked suspects are decoded rather than refused (issue 14),
the settings dataclass and its validators (issue 12)."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import crop, laplacian_smooth, quantize, rotate, translate
from meshmark.plugins.attack.connectivity import midpoint_subdivide
from meshmark.plugins.mesh import bounding_box_diagonal
from meshmark.plugins.register import RegistrationError, RegistrationSettings, align, apply_transform
from meshmark.plugins.register.icp import _normalized_frames
from meshmark.plugins.register.symmetry import reference_symmetries, rotation_angle
from test_register_align import torus


def rounded_cube(levels=4, exponent=6):
    """A superellipsoid |x|^6 + |y|^6 + |z|^6 = 1 on a subdivided octahedron: the 24 rotations of the cube
    map it (vertices included) onto itself."""
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    V, F = midpoint_subdivide(V, F, levels)
    U = V / np.linalg.norm(V, axis=1, keepdims=True)
    return U * ((np.abs(U) ** exponent).sum(axis=1) ** (-1 / exponent))[:, None], F


@pytest.fixture(scope="module")
def cube():
    return rounded_cube()


@pytest.fixture(scope="module")
def star():
    return star_mesh(seed=1, levels=4)


def symmetries_of(V, F):
    fr = _normalized_frames(V, F, V, F, RegistrationSettings())
    return fr, reference_symmetries(fr.target, fr.C_r, fr.diag, residual=1e-3)


def test_cube_has_the_23_rotations_of_the_octahedral_group(cube):
    fr, found = symmetries_of(*cube)
    assert len(found) == 23
    angles = sorted(round(np.degrees(rotation_angle(R))) for R, _ in found)
    # 6 quarter turns, 3 + 6 half turns (faces, edges), 8 third turns (vertices)
    assert angles == [90] * 6 + [120] * 8 + [180] * 9
    for R, residual in found:
        assert residual < 1e-10 and np.linalg.det(R) == pytest.approx(1.0)
        d2 = fr.target.surface_sqdist(fr.Xr @ R.T)
        assert np.sqrt(d2.max()) < 1e-9 * fr.diag


def test_asymmetric_shape_has_no_symmetry(star):
    assert symmetries_of(*star)[1] == []


def test_candidates_hold_the_true_pose_of_a_rotated_cube(cube):
    V, F = cube
    V2, F2 = translate(*rotate(V, F, (0, 0, 90)), (0.3, -0.2, 0.1))
    result = align(V2, F2, V, F)
    assert len(result.candidates) == 24 and len(result.candidate_residuals) == 24
    np.testing.assert_array_equal(result.candidates[0], result.matrix)
    errors = [np.abs(apply_transform(V2, M) - V).max() / bounding_box_diagonal(V) for M in result.candidates]
    assert min(errors) < 1e-6
    assert max(result.candidate_residuals) < 1e-6


def test_asymmetric_shape_has_one_candidate(star):
    V, F = star
    result = align(*rotate(V, F, (10, 20, 30)), V, F)
    assert len(result.candidates) == 1
    off = align(*rotate(V, F, (10, 20, 30)), V, F, settings=RegistrationSettings(symmetric_poses=False))
    np.testing.assert_array_equal(off.matrix, result.matrix)


def test_cropped_70_percent_converges_with_its_overlap():
    from conftest import shared_model
    from meshmark.plugins.io import read_mesh

    V, F, _ = read_mesh(shared_model("bunny-libigl.obj"))
    V2, F2 = crop(*rotate(V, F, (0, 40, 0)), 0.7, seed=0)
    result = align(V2, F2, V, F)
    # the pose is exact, only the reverse residual (reference onto the 30 % left) is large
    assert result.residual_rel < 1e-4 and result.reverse_residual_rel > 2e-2
    assert 0.2 <= result.overlap <= 0.5
    assert result.converged and result.decodable
    whole = align(*rotate(V, F, (0, 40, 0)), V, F)
    assert whole.overlap > 0.95


@pytest.mark.parametrize("attack", [lambda V, F: laplacian_smooth(V, F, 100, 0.1), lambda V, F: quantize(V, F, 5)],
                         ids=["smooth100", "quantize5"])
def test_heavy_attacks_are_decodable_though_not_converged(star, attack):
    V, F = star
    result = align(*attack(V, F), V, F)
    assert 2e-3 < result.residual_rel < 1e-2
    assert not result.converged and result.decodable


def test_unrelated_shape_is_not_decodable(star):
    V, F = star
    result = align(*torus(), V, F)
    assert not result.decodable and not result.converged


@pytest.mark.parametrize(
    "kw,match",
    [({"decodable_residual": 0.0}, "decodable_residual"), ({"min_overlap": 1.5}, "min_overlap"),
     ({"trim": 0.5}, "trim")],
)
def test_settings_validators(octahedron, kw, match):
    V, F = octahedron
    with pytest.raises(RegistrationError, match=match):
        align(V, F, V, F, settings=RegistrationSettings(**kw))


def test_keyword_arguments_and_settings_agree(star):
    V, F = star
    V2, F2 = rotate(V, F, (5, -30, 70))
    a = align(V2, F2, V, F, trim=0.2, seed=4)
    b = align(V2, F2, V, F, settings=RegistrationSettings(trim=0.2, seed=4))
    assert a.matrix.tobytes() == b.matrix.tobytes() and a.start == b.start


@pytest.fixture(scope="module")
def marked_cube(cube):
    import meshmark

    return meshmark.embed(cube, key="cube-key", message="AB")


def test_extraction_lets_the_mark_choose_the_pose_of_a_symmetric_shape(cube, marked_cube):
    from meshmark.plugins.mesh import Mesh
    from meshmark.plugins.register.stages import align_stage
    from meshmark.plugins.watermark.extract import extract_marks

    marked = marked_cube
    V2, F2 = translate(*rotate(marked.mesh.V, marked.mesh.F, (0, 0, 90)), (0.3, 0.0, 0.0))
    reference = Mesh(*cube, name="cube")
    aligned = align_stage(Mesh(V2, F2, name="cube"), reference)
    reg = aligned.meta["registration"]
    assert {"decodable", "overlap", "candidates", "candidate_residuals"} <= set(reg)
    k = len(reg["candidates"])
    assert k == 24
    found = extract_marks(aligned.V, aligned.F, marked.record, "cube-key", registration=reg)
    assert found.detected and found.message == "AB"
    assert found.registration["poses_tried"] == k
    # the same reading in its best pose alone: the reported p-value is k times larger (Bonferroni)
    pose = np.asarray(reg["candidates"][found.registration["pose"]]) @ np.linalg.inv(np.asarray(reg["matrix"]))
    single = extract_marks(apply_transform(aligned.V, pose), aligned.F, marked.record, "cube-key",
                           registration={**reg, "candidates": []})
    assert found.log10_p == pytest.approx(single.log10_p + np.log10(k))
    # the geometric pose alone is a wrong, symmetric one: the mark is not found there
    if found.registration["pose"] != 0:
        first = extract_marks(aligned.V, aligned.F, marked.record, "cube-key", registration={**reg, "candidates": []})
        assert not first.detected


@pytest.mark.parametrize(
    "registration,decoded",
    [({"converged": False, "decodable": True, "residual_rel": 4e-3}, True),
     ({"converged": False, "decodable": False, "residual_rel": 3e-2}, False),
     ({"converged": False, "residual_rel": 3e-3}, False),  # a registration without the verdict: as before
     ({"converged": True, "residual_rel": 1e-4}, True)],
    ids=["decodable", "unexplained", "legacy-refused", "converged"],
)
def test_extractor_refuses_only_what_no_pose_explains(marked_cube, registration, decoded):
    from meshmark.plugins.watermark.extract import extract_marks

    marked = marked_cube
    found = extract_marks(marked.mesh.V, marked.mesh.F, marked.record, "cube-key", registration=registration)
    assert found.decoded is decoded
    if decoded:
        assert found.detected
    else:
        assert "registration did not converge" in found.reason and not found.detected
