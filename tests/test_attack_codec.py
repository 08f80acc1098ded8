"""Draco round trip and the paper's presets."""

import numpy as np
import pytest
from conftest import star_mesh
from meshmark.plugins.attack import PAPER_ATTACK_VARIANTS, PAPER_ATTACKS, apply_preset, draco

pytest.importorskip("DracoPy")


def test_draco_round_trip_types_counts_and_error():
    V, F = star_mesh(levels=3)
    bits = 11
    V2, F2 = draco(V, F, bits)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    assert len(F2) == len(F) and len(V2) == len(V)
    # Draco may reorder: compare as nearest-neighbour sets; error <= one step of the bounding cube grid
    from scipy.spatial import cKDTree

    step = (V.max(axis=0) - V.min(axis=0)).max() / (2**bits - 1)
    d, _ = cKDTree(V).query(V2)
    assert d.max() <= np.sqrt(3) * step
    assert d.max() > 0  # it is lossy


def test_draco_fewer_bits_more_error():
    V, F = star_mesh(levels=3)
    from scipy.spatial import cKDTree

    tree = cKDTree(V)
    err = [tree.query(draco(V, F, b)[0])[0].max() for b in (6, 10, 14)]
    assert err[0] > err[1] > err[2]


def test_draco_rejects_bad_bits(octahedron):
    with pytest.raises(ValueError, match="quantization_bits"):
        draco(*octahedron, 0)


def test_paper_attacks_are_the_eight():
    assert list(PAPER_ATTACKS) == [
        "translate-1",
        "translate-2",
        "rotate-y30",
        "rotate-x30-z60",
        "scale-0.6-2-3",
        "scale-3-0.5-0.2",
        "subdivide-1to4",
        "lossy-compression",
    ]
    assert "subdivide-loop" in PAPER_ATTACK_VARIANTS


@pytest.mark.parametrize("name", list(PAPER_ATTACKS) + list(PAPER_ATTACK_VARIANTS))
def test_every_preset_runs_and_changes_the_mesh(name):
    V, F = star_mesh(levels=2)
    V2, F2 = apply_preset(V, F, name)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    assert V2.shape != V.shape or not np.allclose(V2, V)
    if name.startswith("subdivide"):
        assert len(F2) == 4 * len(F)


def test_unknown_preset_rejected(octahedron):
    with pytest.raises(ValueError, match="unknown paper attack"):
        apply_preset(*octahedron, "rotate-z90")
