"""topology_report and prepare_mesh on the real meshes of ../shared/models (skipped when absent)."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.prepare import MeshTopologyError, check_sphere_topology, prepare_mesh, topology_report
from meshmark.plugins.prepare.topology import face_components

from tests.conftest import shared_model

pytestmark = pytest.mark.models


def read_obj(path):
    """Tiny OBJ reader: ``v`` and triangular ``f`` lines only (the I/O family is written elsewhere)."""
    V, F = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                V.append(line.split()[1:4])
            elif line.startswith("f "):
                F.append([int(t.split("/")[0]) - 1 for t in line.split()[1:4]])
    return np.array(V, dtype=float), np.array(F, dtype=np.int64)


_cache: dict = {}


def load(name):
    path = shared_model(name)
    if name not in _cache:
        _cache[name] = read_obj(path)
    return _cache[name]


def test_stanford_bunny_holes_and_unreferenced():
    V, F = load("stanford-bunny.obj")
    r = topology_report(V, F)
    assert (r["vertices"], r["faces"]) == (35947, 69451)
    assert r["unreferenced_vertices"] == 1113
    assert r["boundary_loops"] == 5 and r["boundary_loop_lengths"] == [80, 42, 40, 39, 22]
    assert r["components"] == 1 and r["manifold"] and not r["closed"] and r["genus"] == 0


def test_stanford_bunny_prepared():
    V, F = load("stanford-bunny.obj")
    p = prepare_mesh(V, F)
    a = p.report_after
    assert a["closed"] and a["manifold"] and a["genus"] == 0 and a["components"] == 1
    assert a["consistently_oriented"] and a["unreferenced_vertices"] == 0
    check_sphere_topology(a)
    assert p.input_index.shape == (35947,) and p.input_index.dtype == np.int64
    assert (p.input_index == -1).sum() == 1113
    kept = p.input_index[p.input_index >= 0]
    assert np.all(np.diff(kept) > 0) and kept[0] == 0  # input order kept
    n_kept = 35947 - 1113
    assert np.array_equal(p.V[:n_kept], V[p.input_index >= 0])  # positions untouched
    assert len(p.V) == n_kept + p.added_vertices and np.all(p.origin[n_kept:] == -1)
    assert np.array_equal(p.F[~p.filled][:, [0]].shape, (69451, 1))
    fill = {r["repair"]: r for r in p.repairs}["fill_holes"]
    assert fill["count"] == 5 and fill["lengths"] == [80, 42, 40, 39, 22]
    # no patch folds: each patch's faces all face the way of the patch's mean normal
    n = np.cross(p.V[p.F[:, 1]] - p.V[p.F[:, 0]], p.V[p.F[:, 2]] - p.V[p.F[:, 0]])
    count, patch = face_components(p.F[p.filled])
    assert count == 5
    for c in range(count):
        normals = n[p.filled][patch == c]
        assert np.all(normals @ normals.sum(axis=0) > 0)


def test_rocker_arm_genus_one():
    V, F = load("bad/rocker-arm.obj")
    p = prepare_mesh(V, F)
    assert p.report_after["genus"] == 1 and p.report_before["genus"] == 1
    with pytest.raises(MeshTopologyError) as err:
        check_sphere_topology(p.report_after)
    assert err.value.problem == "genus" and "genus 1" in str(err.value)


def test_cow_pinched_vertex_is_split():
    V, F = load("bad/cow.obj")
    r = topology_report(V, F)
    assert r["non_manifold_vertices"] == 1 and not r["manifold"]
    p = prepare_mesh(V, F)
    assert {x["repair"]: x["count"] for x in p.repairs}["split_pinched_vertices"] == 1
    assert p.added_vertices == 1 and len(p.V) == len(V) + 1
    a = p.report_after
    assert a["manifold"] and a["closed"] and a["genus"] == 0 and a["components"] == 1
    check_sphere_topology(a)


def test_alligator_open_loop_too_large():
    V, F = load("bad/alligator.obj")
    assert topology_report(V, F)["boundary_loop_lengths"] == [433]
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, F)
    assert err.value.problem == "open" and err.value.count == 1
    assert "433" in str(err.value) and "fill_holes_max" in str(err.value)
    p = prepare_mesh(V, F, fill_holes_max=433)  # the documented way out: a patch over the opening
    assert p.report_after["closed"] and p.report_after["manifold"] and p.report_after["genus"] == 0
    n = np.cross(p.V[p.F[:, 1]] - p.V[p.F[:, 0]], p.V[p.F[:, 2]] - p.V[p.F[:, 0]])[p.filled]
    assert np.all(n @ n.sum(axis=0) > 0)


def test_teapot_components():
    V, F = load("bad/teapot.obj")
    r = topology_report(V, F)
    assert r["duplicate_vertices"] == 403 and r["non_manifold_vertices"] == 38
    assert r["boundary_loops"] == 10
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, F)
    assert err.value.problem == "components" and err.value.count == 4
    assert "keep_largest_component" in str(err.value)
    p = prepare_mesh(V, F, keep_largest_component=True)
    assert p.report_after["closed"] and p.report_after["manifold"] and p.report_after["components"] == 1


def test_suzanne_non_manifold_edge():
    V, F = load("bad/suzanne.obj")
    r = topology_report(V, F)
    assert r["components"] == 3 and r["non_manifold_edges"] == 1 and not r["consistently_oriented"]
    with pytest.raises(MeshTopologyError) as err:
        prepare_mesh(V, F)
    assert err.value.problem == "non_manifold_edge" and err.value.count == 1
    assert "3 components" in str(err.value)


@pytest.mark.parametrize("name", ["horse.obj", "cow-libigl.obj", "spot.obj"])
def test_good_meshes_keep_their_vertices(name):
    V, F = load(name)
    p = prepare_mesh(V, F)
    assert np.array_equal(p.input_index, np.arange(len(V))) and np.array_equal(p.V, V)
    assert p.report_after["closed"] and p.report_after["genus"] == 0 and p.added_vertices == 0
    assert set(r["repair"] for r in p.repairs) <= {"orient_outward"}
