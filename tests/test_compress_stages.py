"""The compress.* stages: thin wrappers, declared params, run-folder writes."""

from __future__ import annotations

import pytest
from meshmark.flow import StageContext
from meshmark.flow.stage import STAGE_ATTR
from meshmark.plugins.compress import stages
from meshmark.plugins.compress.decimate import closed_manifold
from meshmark.plugins.geometry import icosphere
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.prepare.topology import topology_report


@pytest.fixture
def ball():
    V, F = icosphere(3)
    return Mesh(V, F, name="ball")


def test_stage_declarations():
    ids = {spec.id: spec for obj in vars(stages).values() for spec in getattr(obj, STAGE_ATTR, ())}
    assert set(ids) == {"compress.decimate:fast-simplification", "compress.mlff:onnx", "compress.write:mmz",
                        "compress.decode:mmz"}
    assert set(ids["compress.mlff:onnx"].params) == {"face_ratio", "bits", "residual_bits", "model"}
    assert ids["compress.decode:mmz"].source and ids["compress.write:mmz"].wants_context


def test_decimate_stage(ball):
    out = stages.decimate(ball, face_ratio=0.2)
    d = out.meta["decimation"]
    assert out.n_faces == d["faces_after"] and ball.n_faces == 1280  # input untouched
    assert {"edges_before", "edges_collapsed", "edges_removed", "final_edges", "time_s"} <= set(d)
    assert closed_manifold(topology_report(out.V, out.F))


def test_mlff_stage(ball):
    out = stages.mlff(ball, face_ratio=0.3, residual_bits=12)
    c = out.meta["compression"]
    assert out.n_faces == c["decimation"]["faces_after"]
    assert c["ratio_vs_plain_binary"] > 3.3 and c["input_file_bytes"] is None
    assert c["mse_sum"] >= 0 and c["snr_db"] > 40 and out.meta["compressed_bytes"] == c["compressed_bytes"]


def test_write_and_decode_stages(ball, tmp_path):
    ctx = StageContext(node="w", run_dir=tmp_path)
    small = stages.decimate(ball, face_ratio=0.3)
    out = stages.write(small, residual_bits=16, context=ctx)
    path = tmp_path / "ball.mmz"
    assert out.meta["mmz_path"] == str(path) and path.stat().st_size == out.meta["compressed_bytes"]
    with pytest.raises(PermissionError):
        stages.write(small, filename="../escape.mmz", context=ctx)
    (item,) = list(stages.decode(path=str(path), context=ctx))
    mesh = item.value
    assert item.key == "ball" and mesh.n_faces == small.n_faces and mesh.n_vertices == small.n_vertices
    assert mesh.meta["mmz"]["residual_bits"] == 16
