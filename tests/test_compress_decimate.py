"""Decimation under the max face ratio: Table 2.1 quantities, closed manifolds stay closed, borders stay put."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.compress.decimate import (
    DecimationError,
    _drop_back_to_back,
    boundary_vertices,
    closed_manifold,
    decimate_mesh,
)
from meshmark.plugins.compress.train import synthetic_shapes
from meshmark.plugins.geometry import icosphere, topology_counts
from meshmark.plugins.prepare.topology import topology_report

from .conftest import shared_model


def _read_obj(path):
    V, F = [], []
    for line in open(path):
        if line.startswith("v "):
            V.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            F.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    return np.array(V), np.array(F, dtype=np.int64)


def test_closed_manifold_closed_forms(tetrahedron, octahedron):
    for V, F in (tetrahedron, octahedron):
        rep = topology_report(V, F)
        assert closed_manifold(rep)
        assert rep["euler_characteristic"] == 2
        assert rep["edges"] == 3 * len(F) // 2


def test_closed_manifold_detects_defects(octahedron):
    V, F = octahedron
    open_rep = topology_report(V, F[1:])
    assert not closed_manifold(open_rep) and open_rep["boundary_loop_lengths"] == [3]
    dup = topology_report(V, np.vstack([F, F[:1]]))
    assert dup["duplicate_faces"] == 1 and dup["non_manifold_edges"] == 3 and not closed_manifold(dup)
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    assert not topology_report(V, flipped)["consistently_oriented"]
    assert not closed_manifold(topology_report(V, flipped))
    # two octahedra glued at one vertex: every edge fine, one pinched vertex
    F2 = np.where(F == 0, 0, F + 5)
    V2 = np.vstack([V, V[1:] + [3.0, 0, 0]])
    pinched = topology_report(V2, np.vstack([F, F2]))
    assert pinched["non_manifold_edges"] == 0 and pinched["non_manifold_vertices"] == 1
    assert not closed_manifold(pinched)
    degenerate = V.copy()
    degenerate[F[0, 2]] = (V[F[0, 0]] + V[F[0, 1]]) / 2  # face 0 collapses onto its first edge
    assert not closed_manifold(topology_report(degenerate, F))
    assert not closed_manifold(topology_report(V, F[:0]))


def test_boundary_vertices(octahedron):
    V, F = octahedron
    assert boundary_vertices(F).size == 0
    assert np.array_equal(boundary_vertices(F[1:]), np.sort(F[0]))
    assert boundary_vertices(F[:0]).size == 0


def test_drop_back_to_back_pair_restores_manifold(octahedron):
    V, F = octahedron
    bad = np.vstack([F, F[:1, ::-1]])  # a back-to-back copy of face 0
    V2, F2, dropped = _drop_back_to_back(V, bad)
    assert dropped == 2
    rep = topology_report(V2, F2)
    assert rep["duplicate_faces"] == 0 and rep["boundary_loop_lengths"] == [3]


@pytest.mark.parametrize("ratio", [0.1, 0.2, 0.3])
def test_closed_sphere_stays_closed_with_table_quantities(ratio):
    V, F = icosphere(4)
    V2, F2, rep = decimate_mesh(V, F, face_ratio=ratio)
    after = topology_report(V2, F2)
    assert closed_manifold(after) and after["euler_characteristic"] == 2
    assert rep["closed_manifold"] and rep["input_closed_manifold"]
    assert abs(len(F2) - round(ratio * len(F))) <= 4
    assert rep["edges_before"] == 3 * len(F) // 2
    assert rep["final_edges"] == after["edges"] == 3 * len(F2) // 2
    assert rep["edges_removed"] == rep["edges_before"] - rep["final_edges"]
    if rep["dropped_back_to_back_faces"] == 0:
        assert rep["edges_removed"] == 3 * rep["edges_collapsed"]
    assert rep["time_s"] > 0


def test_synthetic_shapes_stay_closed():
    for _, V, F in synthetic_shapes(seed=3, n_shapes=4, subdivisions=3):
        V2, F2, rep = decimate_mesh(V, F, face_ratio=0.2)
        assert closed_manifold(topology_report(V2, F2)), rep


def test_open_boundary_vertices_are_locked():
    V, F = icosphere(3)
    keep = V[F].mean(axis=1)[:, 2] < 0.3  # cut off a cap: one boundary loop
    F = F[keep]
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(used.size)
    V, F = V[used], remap[F]
    before = topology_counts(F, len(V))
    assert before["boundary_edges"] > 0
    V2, F2, rep = decimate_mesh(V, F, face_ratio=0.3)
    assert rep["boundary_vertices"] > 0 and rep["boundary_vertices_moved"] == 0
    after = topology_counts(F2, len(V2))
    assert after["boundary_edges"] == before["boundary_edges"]  # the loop is kept edge for edge
    assert after["non_manifold_edges"] == 0


def test_target_faces_and_full_ratio(octahedron):
    V, F = icosphere(3)
    _, F2, rep = decimate_mesh(V, F, target_faces=200)
    assert abs(len(F2) - 200) <= 4 and rep["target_faces"] == 200
    V3, F3, rep3 = decimate_mesh(V, F, face_ratio=1.0)
    assert len(F3) == len(F) and rep3["edges_collapsed"] == 0


@pytest.mark.parametrize("kwargs", [{"face_ratio": 0.0}, {"face_ratio": 1.5}, {"face_ratio": None},
                                    {"target_faces": 3}, {"target_faces": 10**6}])
def test_bad_targets_raise(kwargs):
    V, F = icosphere(2)
    with pytest.raises(DecimationError, match="face_ratio|target_faces"):
        decimate_mesh(V, F, **kwargs)


def test_too_few_faces_raise(tetrahedron):
    V, F = tetrahedron
    with pytest.raises(DecimationError, match="at least 4 faces"):
        decimate_mesh(V, F[:3], face_ratio=0.5)


def test_bunny_libigl_stays_closed():
    V, F = _read_obj(shared_model("bunny-libigl.obj"))
    V2, F2, rep = decimate_mesh(V, F, face_ratio=0.2)
    assert rep["closed_manifold"] and topology_report(V2, F2)["euler_characteristic"] == 2
    assert rep["edges_before"] == 10449


def test_stanford_bunny_holes_kept():
    V, F = _read_obj(shared_model("stanford-bunny.obj"))
    V2, F2, rep = decimate_mesh(V, F, face_ratio=0.3)
    assert rep["boundary_vertices"] == 223 and rep["boundary_vertices_moved"] == 0
    assert rep["edges_before"] == 104288  # the paper's Table 2.1 "edges collected" for its bunny
    assert topology_counts(F2, len(V2))["boundary_edges"] == 223


def _fake_simplify(broken_for):
    """A stand-in for fast_simplification.simplify that breaks the manifold for some aggressiveness values."""
    import fast_simplification

    real = fast_simplification.simplify
    calls = []

    def fake(points, triangles, **kw):
        calls.append(kw["agg"])
        V2, F2, C = real(points, triangles, **kw)
        if kw["agg"] in broken_for:
            F2 = np.vstack([F2, F2[:1, [0, 2, 1]], F2[1:2]])  # a non-manifold fin: not repairable by dropping pairs
            F2 = np.vstack([F2, [[F2[5, 0], F2[9, 1], F2[13, 2]]]])
        return V2, F2, C

    return fake, calls


def test_broken_result_is_retried_with_other_aggressiveness(monkeypatch):
    import fast_simplification

    fake, calls = _fake_simplify(broken_for={7.0})
    monkeypatch.setattr(fast_simplification, "simplify", fake)
    V, F = icosphere(3)
    V2, F2, rep = decimate_mesh(V, F, face_ratio=0.3)
    assert calls == [7.0, 5.0] and rep["aggressiveness"] == 5.0
    assert [a["ok"] for a in rep["attempts"]] == [False, True]
    assert closed_manifold(topology_report(V2, F2))


def test_unfixable_result_raises(monkeypatch):
    import fast_simplification

    fake, calls = _fake_simplify(broken_for={7.0, 5.0, 3.0, 9.0})
    monkeypatch.setattr(fast_simplification, "simplify", fake)
    V, F = icosphere(3)
    with pytest.raises(DecimationError, match="broke the closed manifold"):
        decimate_mesh(V, F, face_ratio=0.3)
    assert calls == [7.0, 5.0, 3.0, 9.0]
