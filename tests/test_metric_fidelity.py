"""MSE (eq. 2.6 as a sum of squares), the paper's vertex "SNR", a proper SNR in dB, compression ratio."""

from __future__ import annotations

import math

import numpy as np
import pytest
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.metric import (
    compression_ratio,
    mean_squared_error,
    mse_sum,
    paper_vertex_snr,
    vertex_snr,
)
from meshmark.plugins.metric.stages import compression


def test_mse_and_snr_known(octahedron):
    V, _ = octahedron
    V2 = V + [0.1, 0.0, 0.0]
    assert mse_sum(V, V2) == pytest.approx(0.06)
    assert mean_squared_error(V, V2) == pytest.approx(0.01)
    assert paper_vertex_snr(V, V2) == pytest.approx(0.01)
    assert vertex_snr(V, V2) == pytest.approx(20.0)  # 10 log10(6 / 0.06)
    assert vertex_snr(V, V) == math.inf
    assert mse_sum(V, V) == 0.0


def test_mse_is_a_sum_of_squares_not_of_differences(octahedron):
    V, _ = octahedron
    V2 = V.copy()
    V2[0, 0] += 0.2
    V2[1, 0] -= 0.2  # signed differences cancel; squares do not
    assert mse_sum(V, V2) == pytest.approx(0.08)


def test_fidelity_validators(octahedron):
    V, _ = octahedron
    with pytest.raises(ValueError, match="same count"):
        mse_sum(V, V[:4])
    with pytest.raises(ValueError, match="spread"):
        vertex_snr(np.ones((4, 3)), np.zeros((4, 3)))


def test_compression_ratio():
    assert compression_ratio(1000, 250) == 4.0
    assert compression_ratio(3.0, 2) == 1.5
    with pytest.raises(ValueError, match="compressed_bytes"):
        compression_ratio(1000, 0)
    with pytest.raises(ValueError, match="original_bytes"):
        compression_ratio(True, 10)
    with pytest.raises(ValueError, match="original_bytes"):
        compression_ratio("1000", 10)


def test_compression_stage(octahedron):
    V, F = octahedron
    original = Mesh(V, F, name="octa", meta={"original_bytes": 1200})
    decompressed = Mesh(V * 1.01, F, name="octa", meta={"compressed_bytes": 300})
    row = compression(original, decompressed, samples=500)
    assert row["compression_ratio"] == 4.0
    assert row["mse_sum"] == pytest.approx(6 * 0.01**2)
    assert row["vertex_snr_db"] == pytest.approx(40.0)
    assert row["hausdorff_rel"] > 0
    fewer = Mesh(V[:5], np.array([[0, 2, 4], [2, 1, 4]]), name="octa")
    row = compression(Mesh(V, F, name="octa"), fewer, samples=200)
    assert "mse_sum" not in row and row["compression_ratio"] == pytest.approx((6 * 12 + 8 * 12) / (5 * 12 + 2 * 12))


def test_compression_stage_takes_the_compressors_facts(octahedron):
    V, F = octahedron
    decoded = Mesh(
        V[:5],
        np.array([[0, 2, 4], [2, 1, 4]]),
        name="octa",
        meta={
            "original_bytes": 2000,
            "compressed_bytes": 500,
            "compression": {"mse_sum": 0.5, "vertex_snr_paper": 0.1, "snr_db": 30.0, "time_s": 1.5, "face_ratio": 0.3,
                            "decimation": {"edges_collapsed": 7, "final_edges": 5, "bad": [1]}},
        },
    )
    row = compression(Mesh(V, F, name="octa"), decoded, samples=100)
    assert row["compression_ratio"] == 4.0
    assert (row["mse_sum"], row["paper_vertex_snr"], row["vertex_snr_db"]) == (0.5, 0.1, 30.0)
    assert row["compression_seconds"] == 1.5 and row["face_ratio"] == 0.3
    assert row["edges_collapsed"] == 7 and row["final_edges"] == 5 and "bad" not in row


def test_compression_stage_rejects_non_meshes(octahedron):
    V, F = octahedron
    with pytest.raises(ValueError, match="'compressed'"):
        compression(Mesh(V, F), {"V": V})
