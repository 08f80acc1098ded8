"""PNG figures: BER bars, BER against strength, displacement picture."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.report import (
    ber_bar_figure,
    ber_strength_figure,
    displacement_figure,
    strength_families,
)
from meshmark.plugins.report.figures import _closed_and_oriented, _value_scale, view_rotation

PNG = b"\x89PNG\r\n\x1a\n"


def is_png(path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(8) == PNG


def test_ber_bar_figure(tmp_path):
    rows = [
        {"model": "bunny", "attack": "none", "ber": 0.0, "domain": "compressed"},
        {"model": "bunny", "attack": "rotate-1", "ber": 1e-4, "domain": "compressed"},
        {"model": "cow", "attack": "rotate-1", "ber": 0.2, "domain": "normal"},
    ]
    p = ber_bar_figure(rows, tmp_path / "bars.png")
    assert p.exists() and is_png(p)
    assert ber_bar_figure([{"model": "a", "attack": "x"}], tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_value_scale():
    assert _value_scale([0.0, 1e-4, 0.2]) == (True, 1e-5)
    assert _value_scale([0.1, 0.2]) == (False, 0.0)
    assert _value_scale([0.0, 0.0]) == (False, 0.0)


def test_ber_strength_figure(tmp_path):
    rows = [{"model": m, "attack": "noise", "strength": s, "ber": s * 10} for m in ("a", "b") for s in (0.001, 0.003, 0.005)]
    rows += [{"model": "a", "attack": "smooth", "strength": 5, "ber": 0.1}]
    assert strength_families(rows) == {"noise": [0.001, 0.003, 0.005]}
    p = ber_strength_figure(rows, tmp_path / "strength.png")
    assert is_png(p)
    assert ber_strength_figure(rows[-1:], tmp_path / "single.png") is None


def test_displacement_figure(tmp_path, octahedron):
    V, F = octahedron
    p = displacement_figure(V, F, np.arange(6.0), tmp_path / "dv.png", title="octahedron")
    assert is_png(p)
    p = displacement_figure(V, F, np.zeros(8), tmp_path / "df.png", views=((30, 20),))
    assert is_png(p)
    with pytest.raises(ValueError, match="per vertex"):
        displacement_figure(V, F, np.zeros(7), tmp_path / "bad.png")


def test_orientation_check_and_rotation(octahedron, tetrahedron):
    V, F = octahedron
    assert _closed_and_oriented(F, len(V))
    assert _closed_and_oriented(tetrahedron[1], 4)
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    assert not _closed_and_oriented(flipped, len(V))
    assert not _closed_and_oriented(F[:-1], len(V))  # open
    R = view_rotation(37, -15)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
    assert np.allclose(view_rotation(90, 0) @ [1, 0, 0], [0, 0, -1])


def test_ber_bars_leave_sweeps_to_the_strength_figure(tmp_path, monkeypatch):
    import meshmark.plugins.report.figures as figures

    seen = []
    real = figures.pivot_table

    def spy(rows, *a, **k):
        out = real(rows, *a, **k)
        seen.append(out[0])
        return out

    monkeypatch.setattr(figures, "pivot_table", spy)
    rows = [{"model": "a", "attack": "noise", "strength": s, "ber": 0.1} for s in (1, 2)]
    rows.append({"model": "a", "attack": "translate-1", "ber": 0.01})
    figures.ber_bar_figure(rows, tmp_path / "b.png")
    assert seen[-1] == ["translate-1"]
    figures.ber_bar_figure(rows[:2], tmp_path / "c.png")  # nothing else left: the sweep is drawn
    assert seen[-1] == ["noise (1)", "noise (2)"]
