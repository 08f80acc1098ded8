"""Preparation chooses the carrier domain: the sphere where it fits, the mesh as it is otherwise."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare import MeshTopologyError, prepare_as_is
from meshmark.plugins.prepare.stages import carried_as_is, choose_preparation, prepare

from tests.test_domain_spectral import grid, torus


def test_closed_genus_zero_goes_to_the_sphere(octahedron):
    V, F = octahedron
    result, domain, refusal = choose_preparation(Mesh(V, F))
    assert domain == "sphere" and refusal == "" and result.report_after["genus"] == 0


@pytest.mark.parametrize("case", ["torus", "two parts", "open grid"])
def test_other_topologies_go_to_the_spectral_domain_as_they_are(case):
    if case == "torus":
        V, F = torus(20, 10)
    elif case == "two parts":
        V1, F1 = torus(20, 10)
        V, F = np.vstack([V1, V1 + 5.0]), np.vstack([F1, F1 + len(V1)])
    else:
        V, F = grid(30)  # one boundary of 116 edges and no hole filling needed
    result, domain, refusal = choose_preparation(Mesh(V, F), fill_holes_max=50)
    assert domain == "spectral" and refusal
    assert np.array_equal(result.V, V) and np.array_equal(result.F, F)  # carried as it is
    assert np.array_equal(result.input_index, np.arange(len(V))) and not result.filled.any()


def test_sphere_only_raises_the_topology_error():
    V1, F1 = torus(20, 10)
    with pytest.raises(MeshTopologyError, match="components"):
        choose_preparation(Mesh(np.vstack([V1, V1 + 5.0]), np.vstack([F1, F1 + len(V1)])), domain="sphere")
    with pytest.raises(ValueError, match="domain must be"):
        choose_preparation(Mesh(V1, F1), domain="plane")


def test_as_is_merges_seams_and_drops_degenerate_faces_keeping_the_map():
    V, F = torus(20, 10)
    V2 = np.vstack([V, V[:1]])  # a split seam: vertex 0 doubled, used by one face
    F2 = np.vstack([F, [[5, 5, 6]]])  # and a degenerate face
    F2[0, 0] = len(V)
    r = prepare_as_is(V2, F2)
    assert len(r.V) == len(V) and r.input_index[len(V)] == 0  # the seam copy moves with vertex 0
    assert [x["repair"] for x in r.repairs] == ["merge_duplicate_vertices", "drop_degenerate_faces"]
    with pytest.raises(MeshTopologyError, match="no face"):
        prepare_as_is(V, np.zeros((0, 3), dtype=np.int64))


def test_spherical_preparation_is_redone_as_it_is_for_the_spectral_domain():
    from meshmark.flow import StageContext

    V, F = grid(12)  # a small open grid: the sphere path fills its hole
    p = prepare(Mesh(V, F, name="g"), context=StageContext(node="prepare"))
    assert p.domain == "sphere" and p.filled.any()
    q = carried_as_is(p)
    assert q.domain == "spectral" and not q.filled.any() and np.array_equal(q.mesh.F, F)
    assert carried_as_is(q) is q
