"""Training the MLFF network in torch (skipped cleanly without the 'train' extra)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from meshmark.plugins.compress.train import synthetic_shapes, train_compressor


def test_synthetic_corpus_is_deterministic_and_closed():
    from meshmark.plugins.compress.decimate import closed_manifold
    from meshmark.plugins.prepare.topology import topology_report

    a = synthetic_shapes(seed=1, n_shapes=4, subdivisions=2)
    b = synthetic_shapes(seed=1, n_shapes=4, subdivisions=2)
    c = synthetic_shapes(seed=2, n_shapes=4, subdivisions=2)
    assert [s[0] for s in a] == ["bumps-0", "superellipsoid-1", "twist-2", "bend-3"]
    assert all(np.array_equal(x[1], y[1]) for x, y in zip(a, b))
    assert not np.allclose(a[0][1], c[0][1])
    for _, V, F in a:
        assert closed_manifold(topology_report(V, F))


@pytest.mark.parametrize("kwargs, match", [({"epochs": 0}, "epochs"), ({"epochs": 1001}, "epochs"),
                                           ({"hidden": 2}, "hidden"), ({"corpus": "web"}, "corpus"),
                                           ({"corpus": []}, "empty")])
def test_bad_training_arguments(tmp_path, kwargs, match):
    if "corpus" in kwargs:
        pytest.importorskip("torch", reason="torch not installed (the 'train' extra)")
    with pytest.raises(ValueError, match=match):
        train_compressor(tmp_path, **kwargs)


def test_tiny_training_is_deterministic_and_exports_matching_onnx(tmp_path):
    torch = pytest.importorskip("torch", reason="torch not installed (the 'train' extra)")
    from meshmark.plugins.compress.mlff import load_model

    kw = {"epochs": 30, "n_shapes": 4, "subdivisions": 2, "seed": 7}
    card = train_compressor(tmp_path / "a", **kw)
    again = train_compressor(tmp_path / "b", export=False, **kw)  # same seed, same weights (bit for bit)
    assert card["weights"] == again["weights"] and again["sha256"] == {}
    assert not (tmp_path / "b").exists()
    t = card["training"]
    assert t["epochs_run"] <= 30 and t["train_mse"] < t["history"][0]["train_mse"]
    assert t["validation_samples"] > 0 and t["corpus"]["kind"] == "synthetic"
    assert json.loads((tmp_path / "a" / "mlff-h3.json").read_text())["sha256"] == card["sha256"]

    m = load_model(tmp_path / "a" / "mlff-h3.json")
    w = {k: torch.tensor(v, dtype=torch.float64) for k, v in card["weights"].items()}
    x = np.random.default_rng(0).uniform(-1, 1, (1000, 4))
    with torch.no_grad():
        h = torch.sigmoid(torch.from_numpy(x) @ w["W1"].T + w["b1"])
        y = h @ w["W2"].T + w["b2"]
    assert np.abs(m.encode(x) - h.numpy()).max() < 1e-5
    assert np.abs(m.decode(h.numpy()) - y.numpy()).max() < 1e-5


def test_training_on_mesh_files(tmp_path, octahedron):
    pytest.importorskip("torch", reason="torch not installed (the 'train' extra)")
    from meshmark.plugins.geometry import icosphere

    V, F = icosphere(2)
    path = tmp_path / "ball.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    card = train_compressor(tmp_path / "out", corpus=[path], epochs=5, hidden=4)
    assert card["hidden"] == 4 and card["training"]["corpus"] == {"kind": "files", "files": ["ball.obj"]}
