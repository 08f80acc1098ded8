"""Any topology, default settings: marked on the spectral domain and read back exactly."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import real_model
from meshmark.plugins import api

from tests.test_domain_spectral import grid, torus

KEY = "domain-test-key"
MESSAGE = "ACME-042"  # 8 characters: a 64-bit text ID


def _roundtrip(V, F, suspect=None):
    marked = api.embed((V, F), key=KEY, message=MESSAGE)
    sV, sF = suspect(marked.mesh.V, marked.mesh.F) if suspect else (marked.mesh.V, marked.mesh.F)
    return marked, api.extract((sV, sF), marked.record, key=KEY)


def two_parts():
    V1, F1 = torus(36, 16)
    V2, F2 = torus(24, 12, R=0.5, r=0.2, offset=(2.2, 0.3, 0.1))
    return np.vstack([V1, V2]), np.vstack([F1, F2 + len(V1)]), len(V1)


def test_torus_is_marked_on_the_spectral_domain_and_read_back():
    V, F = torus(40, 20)
    marked, found = _roundtrip(V, F)
    assert marked.report["domain"] == "spectral" and marked.record.header["domain"] == "spectral"
    assert marked.mesh.V.shape == V.shape and np.array_equal(marked.mesh.F, F)
    assert 0 < marked.report["rms_rel"] < 1e-3
    assert found.detected and found.crc_ok and found.message == MESSAGE


def test_two_parts_read_back_reordered_and_with_a_part_deleted():
    V, F, n1 = two_parts()
    rng = np.random.default_rng(3)

    def reordered(Vm, Fm):  # parts swapped, vertices and faces shuffled
        perm = rng.permutation(len(Vm))
        inverse = np.argsort(perm)
        return Vm[perm], inverse[Fm][rng.permutation(len(Fm))]

    marked, found = _roundtrip(V, F, reordered)
    assert marked.report["carrier_domain"]["parts"] == 2
    assert found.detected and found.message == MESSAGE

    def small_part_deleted(Vm, Fm):
        keep = Fm.max(axis=1) < n1
        return Vm[:n1], Fm[keep]

    found = api.extract(small_part_deleted(marked.mesh.V, marked.mesh.F), marked.record, key=KEY)
    assert found.erased_fraction > 0.2 and found.detected and found.message == MESSAGE


def test_open_surface_with_a_hole_over_200_edges():
    V, F = grid(45)  # one boundary loop of 176 edges ... and a hole cut in the middle
    centre = np.linalg.norm(V[:, :2] - 0.5, axis=1) < 0.3
    F = F[~centre[F].any(axis=1)]
    marked, found = _roundtrip(V, F)
    assert marked.report["domain"] == "spectral"
    assert found.detected and found.message == MESSAGE
    assert np.allclose(marked.mesh.V[centre], V[centre])  # unreferenced vertices do not move


def test_non_manifold_edge_is_carried_as_it_is():
    V, F = torus(40, 20)
    a, b = F[0, 0], F[0, 1]
    tip = len(V)
    V = np.vstack([V, (V[a] + V[b]) / 2 + np.array([0.0, 0.0, 0.3])])
    F = np.vstack([F, [[a, b, tip]]])  # a fin: edge (a, b) now has three faces
    marked, found = _roundtrip(V, F)
    assert marked.report["domain"] == "spectral"
    assert found.detected and found.message == MESSAGE


def test_quad_mesh_read_from_obj(tmp_path):
    V, _ = torus(40, 20)
    i, j = np.meshgrid(np.arange(40), np.arange(20), indexing="ij")
    quads = np.stack([i * 20 + j, ((i + 1) % 40) * 20 + j, ((i + 1) % 40) * 20 + (j + 1) % 20, i * 20 + (j + 1) % 20],
                     -1).reshape(-1, 4)
    path = tmp_path / "quads.obj"
    path.write_text("".join(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in V)
                    + "".join("f " + " ".join(str(k + 1) for k in q) + "\n" for q in quads))
    out = tmp_path / "quads-marked.obj"
    marked = api.embed(path, key=KEY, message=MESSAGE, output=out)
    assert marked.report["domain"] == "spectral" and marked.mesh.n_vertices == len(V)
    found = api.extract(out, out.with_suffix(".mmrec"), key=KEY)
    assert found.detected and found.message == MESSAGE


def test_tiny_mesh_is_refused_cleanly_and_inspect_says_the_same():
    V, F = torus(10, 6)
    with pytest.raises(ValueError, match="too small to carry a mark: 60 vertices, at least 200 needed"):
        api.embed((V, F), key=KEY, message=MESSAGE)
    report = api.inspect((V, F))
    assert not report["ok"] and report["problem"].startswith("too small to carry a mark: 60 vertices")


def test_inspect_predicts_the_capacity_embed_reports():
    V, F = torus(40, 20)
    report = api.inspect((V, F))
    marked = api.embed((V, F), key=KEY, message=MESSAGE)
    assert report["ok"] and report["domain"] == marked.report["domain"] == "spectral"
    assert report["capacity"]["payload_bits"] == marked.report["capacity_bits"]


@pytest.mark.parametrize("name", ["cruiser.obj", "test-torus.ply", "f-16.obj"])
def test_real_files_are_marked_and_read_back_from_the_file(tmp_path, name):
    path = real_model(name)
    out = tmp_path / f"marked-{name}"
    marked = api.embed(path, key=KEY, message=MESSAGE, output=out)
    assert marked.report["domain"] == "spectral"
    found = api.extract(out, out.with_suffix(".mmrec"), key=KEY)
    assert found.detected and found.crc_ok and found.message == MESSAGE


def test_cube_no_bottom_is_refused_not_crashed(tmp_path):
    path = real_model("cube_no_bottom.obj")  # once an IndexError in the parameterizer
    with pytest.raises(ValueError, match="too small to carry a mark: 25 vertices"):
        api.embed(path, key=KEY, message=MESSAGE, output=tmp_path / "c.obj")
    assert not (tmp_path / "c.obj").exists()


def test_domains_pipeline_runs_both_carrier_domains(tmp_path):
    import json
    from pathlib import Path

    from meshmark.flow.execute import run_pipeline

    path = Path(__file__).resolve().parent / "pipelines" / "domains.yaml"
    result, run_dir = run_pipeline(path, out=tmp_path / "run")
    assert result.ok, [f.error for f in result.failures]
    rows = [json.loads(x) for x in next(run_dir.rglob("results.jsonl")).read_text().splitlines()]
    assert len(rows) == 2 and all(r["detected"] and r["bit_errors"] == 0 for r in rows)


def test_sphere_refusal_names_the_domain_setting_the_cli_has():
    V, F, _ = two_parts()
    with pytest.raises(ValueError) as err:
        api.embed((V, F), key=KEY, message=MESSAGE, params={"domain": "sphere"})
    text = str(err.value)
    assert "2 components" in text and "--set domain=auto" in text and "pass keep_largest_component" not in text


def test_inspect_predicts_the_domain_embed_ends_on(tmp_path):
    """alligator: the sphere's map takes it, but the mark does not read back from it; embed moves to
    the spectral domain, and inspect (which once said "sphere, ready") now says the same."""
    from conftest import shared_model

    path = shared_model("bad/alligator.obj")
    report = api.inspect(path)
    marked = api.embed(path, key=KEY, message=MESSAGE, output=tmp_path / "a.obj")  # never beside the input
    assert report["ok"] and report["domain"] == marked.report["domain"]
    assert report["capacity"]["payload_bits"] == marked.report["capacity_bits"]
