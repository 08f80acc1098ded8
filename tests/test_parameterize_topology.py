"""The topology report travels from mesh.prepare to the spherical parameterizer through the graph.

``mesh.prepare`` attaches its report of the prepared mesh as ``meta["topology"]``; the
parameterizer reads it from its input and checks the topology itself when the report is absent
or describes another connectivity. No module-level cache is left.
"""

from __future__ import annotations

import pickle

import pytest
from meshmark.flow import StageContext
from meshmark.plugins.geometry import icosphere
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.parameterize import TopologyError
from meshmark.plugins.parameterize import stages as parameterize_stages
from meshmark.plugins.prepare import topology
from meshmark.plugins.prepare.stages import prepare
from meshmark.plugins.prepare.topology import attached_report, topology_meta, topology_report


@pytest.fixture
def ball():
    V, F = icosphere(2)
    return Mesh(V * [1.0, 1.3, 0.8], F, name="ball")


@pytest.fixture
def counted_checks(monkeypatch):
    """Count the parameterizer's own topology checks (it runs one when no valid report is attached)."""
    calls = []
    real = parameterize_stages.check_sphere_topology

    def counting(V, F):
        calls.append(len(F))
        return real(V, F)

    monkeypatch.setattr(parameterize_stages, "check_sphere_topology", counting)
    return calls


def test_prepare_attaches_its_report_to_the_prepared_mesh(ball):
    holed = Mesh(ball.V, ball.F[1:], name="holed")  # one hole: the attached report is the repaired mesh's
    out = prepare(holed, context=StageContext(node="prepare"))
    entry = out.mesh.meta["topology"]
    assert entry["report"] == out.report_after and entry["report"]["closed"] and entry["report"]["genus"] == 0
    assert attached_report(out.mesh.meta, out.mesh.n_vertices, out.mesh.F) == out.report_after
    assert "topology" not in holed.meta  # the input is not modified
    pickle.loads(pickle.dumps(out.mesh))  # plain data: a distributed executor ships it


def test_attached_report_only_for_that_connectivity(ball):
    report = topology_report(ball.V, ball.F)
    meta = {"topology": topology_meta(ball.n_vertices, ball.F, report)}
    assert attached_report(meta, ball.n_vertices, ball.F.copy()) is report  # by content, not identity
    G = ball.F.copy()
    G[0] = G[0, [1, 0, 2]]
    assert attached_report(meta, ball.n_vertices, G) is None
    assert attached_report(meta, ball.n_vertices + 1, ball.F) is None
    assert attached_report({}, ball.n_vertices, ball.F) is None
    assert attached_report({"topology": "stale"}, ball.n_vertices, ball.F) is None


def test_no_module_level_cache_is_left():
    assert not hasattr(topology, "remember_report") and not hasattr(topology, "recall_report")
    assert not hasattr(topology, "_REPORTS")


def test_parameterizer_reads_the_report_from_its_input(ball, counted_checks):
    ctx = StageContext(node="sphere")
    prepared = prepare(ball, context=StageContext(node="prepare"))
    out = parameterize_stages.sphere_progressive(prepared.mesh, context=ctx)
    assert out.bijective and counted_checks == []  # the attached report answered
    parameterize_stages.sphere_progressive(ball, context=ctx)  # nothing attached: computed here
    assert counted_checks == [ball.n_faces]


def test_report_of_another_connectivity_is_not_trusted(ball, counted_checks):
    prepared = prepare(ball, context=StageContext(node="prepare"))
    # a later stage that changes the faces but keeps meta: the attached report no longer applies
    opened = prepared.mesh.replace(F=prepared.mesh.F[1:])
    with pytest.raises(TopologyError, match="open"):
        parameterize_stages.sphere_progressive(opened, context=StageContext(node="sphere"))
    assert counted_checks == [ball.n_faces - 1]


def test_attached_report_that_does_not_say_sphere_is_checked_again(counted_checks):
    V, F = icosphere(1)
    open_report = topology_report(V, F[1:])  # attached under F's fingerprint, but it says "open"
    mesh = Mesh(V, F, meta={"topology": topology_meta(len(V), F, open_report)})
    out = parameterize_stages.sphere_progressive(mesh, context=StageContext(node="sphere"))
    assert counted_checks == [len(F)] and out.bijective
