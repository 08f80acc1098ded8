"""Registration of flat open surfaces: a suspect that was not moved stays where it is, a moved one is not
shrunk onto an inner patch of the reference (the whole-copy check, ``RegistrationSettings.whole_copy_*``),
and a genuinely cropped suspect keeps its pose.

On a planar sheet every similarity that keeps the suspect inside the reference's outline fits, and the
one-sided residual -- the mark's (or the noise's) displacement off the plane -- shrinks with the scale, so
before the check the multi-start kept a copy shrunk to about half size (alligator.obj: 65 % erasures when
extracting the unmoved marked file)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_model
from meshmark.plugins import api
from meshmark.plugins.io import read_mesh
from meshmark.plugins.mesh import bounding_box_diagonal
from meshmark.plugins.register import RegistrationError, RegistrationSettings, align, apply_transform

KEY = "open-surface-key"
MESSAGE = "ACME-042"


def tapered_sheet(nx: int = 120, ny: int = 30):
    """A planar open sheet in z = 0, wide at one end and narrow at the other with a bump on its outline
    (no symmetry), triangulated on a regular grid."""
    x, y = np.meshgrid(np.linspace(0, 4, nx), np.linspace(-0.5, 0.5, ny), indexing="ij")
    V = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    index = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = (index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(),
                  index[:-1, 1:].ravel())
    F = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    half_width = 0.1 + 0.4 * (1 - V[:, 0] / 4) ** 1.5 + 0.08 * np.exp(-(((V[:, 0] - 1.2) / 0.2) ** 2))
    F = F[(np.abs(V[:, 1]) <= half_width + 1e-9)[F].all(axis=1)]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def off_plane_mark(V: np.ndarray, rng: np.random.Generator, rms_rel: float = 3e-4, frequency: float = 12.0):
    """``V`` displaced along z by a smooth random field of RMS ``rms_rel`` of the diagonal (a mark)."""
    diag = bounding_box_diagonal(V)
    P = (V[:, :2] - V[:, :2].mean(axis=0)) / diag
    field = np.sin(P @ (frequency * rng.normal(size=(6, 2))).T + rng.uniform(0, 2 * np.pi, 6)).sum(axis=1)
    out = V.copy()
    out[:, 2] += rms_rel * diag * field / field.std()
    return out


def random_motion(V: np.ndarray, rng: np.random.Generator, scale: float):
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    return scale * V @ Q.T + rng.uniform(-5, 5, size=3)


@pytest.fixture(scope="module")
def alligator():
    V, F, _ = read_mesh(shared_model("bad/alligator.obj"))
    return np.asarray(V, dtype=float), np.asarray(F, dtype=np.int64)


def test_unmoved_marked_alligator_stays_in_place(alligator):
    V, F = alligator
    marked = off_plane_mark(V, np.random.default_rng(0))
    found = align(marked, F, V, F)
    moved_by = np.linalg.norm(apply_transform(marked, found.matrix) - marked, axis=1).max()
    assert moved_by < 2e-3 * bounding_box_diagonal(V)  # was 0.24: shrunk to 0.56 onto the body
    assert abs(found.scale - 1) < 2e-3
    assert found.overlap > 0.95 and found.converged


def test_alligator_marked_file_is_read_back_unmoved(alligator, tmp_path):
    out = tmp_path / "alligator-marked.obj"
    marked = api.embed(shared_model("bad/alligator.obj"), key=KEY, message=MESSAGE, output=out,
                       record=out.with_suffix(".mmrec"))
    assert marked.report["domain"] == "spectral"
    found = api.extract(out, out.with_suffix(".mmrec"), key=KEY)
    assert found.erased_fraction < 0.01  # was 0.65
    assert found.detected and found.crc_ok and found.message == MESSAGE


def test_moved_noisy_sheet_is_not_shrunk_onto_a_patch():
    V, F = tapered_sheet()
    rng = np.random.default_rng(1)
    diag = bounding_box_diagonal(V)
    noisy = off_plane_mark(V, rng, frequency=3.0) + rng.uniform(-1e-3 * diag, 1e-3 * diag, size=V.shape)
    suspect = random_motion(noisy, rng, 1.7)
    found = align(suspect, F, V, F)
    recovery = np.linalg.norm(apply_transform(suspect, found.matrix) - noisy, axis=1).max() / diag
    assert recovery < 1e-2  # was 0.75 (scale 0.38 of the truth)
    assert abs(found.scale * 1.7 - 1) < 2e-2
    assert found.overlap > 0.95 and found.decodable


@pytest.mark.parametrize("kept", [0.5, 0.7])
def test_cropped_flat_suspect_keeps_its_pose(alligator, kept):
    V, F = alligator
    cut = V[:, 0].min() + kept * np.ptp(V[:, 0])
    F_crop = F[(V[F][:, :, 0] < cut).all(axis=1)]
    found = align(V, F_crop, V, F)  # the check runs (overlap < whole_copy_overlap) and must decline
    assert found.overlap < RegistrationSettings().whole_copy_overlap
    used = np.unique(F_crop)
    assert np.abs(apply_transform(V[used], found.matrix) - V[used]).max() < 1e-6 * bounding_box_diagonal(V)
    assert "whole-copy" not in found.start


@pytest.mark.parametrize("name, value", [("whole_copy_tie", 0.5), ("whole_copy_overlap", 1.5),
                                         ("whole_copy_gain", 0.0)])
def test_whole_copy_settings_out_of_range_are_refused(name, value):
    V, F = tapered_sheet(20, 8)
    with pytest.raises(RegistrationError, match=name):
        align(V, F, V, F, settings=RegistrationSettings(**{name: value}))
