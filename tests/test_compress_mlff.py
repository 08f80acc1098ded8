"""The shipped MLFF model at run time: onnxruntime only, load-time checks, agreement with torch."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from meshmark.plugins.compress.mlff import (
    DEFAULT_MODEL,
    ModelError,
    denormalize_vertices,
    features,
    load_model,
    normalize_vertices,
)

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_model_loads_with_expected_io():
    m = load_model()
    assert m.name == "mlff-h3" and m.hidden == 3
    assert load_model() is m  # cached per path
    assert load_model(DEFAULT_MODEL.parent / "mlff-h4.json").hidden == 4
    card = json.loads(DEFAULT_MODEL.read_text())
    assert card["training"]["max_epochs"] <= 1000 and card["training"]["seed"] == 0
    assert card["training"]["corpus"]["kind"] == "synthetic"


def test_encode_decode_shapes_and_ranges():
    m = load_model()
    rng = np.random.default_rng(0)
    Vn = rng.uniform(-1, 1, (500, 3))
    codes = m.encode(features(Vn, 0.3))
    assert codes.shape == (500, 3) and codes.dtype == np.float64
    assert (codes > 0).all() and (codes < 1).all()  # logistic sigmoid codes
    out = m.decode(codes)
    assert out.shape == (500, 3)
    rms = np.sqrt(((out - Vn) ** 2).mean())
    assert rms < 0.08, rms  # the network's own error (normalized units), see the model card
    assert m.encode(np.zeros((0, 4))).shape == (0, 3)
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        m.encode(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\(n, 3\) codes"):
        m.decode(np.zeros((3, 4)))


def test_normalization_round_trip():
    rng = np.random.default_rng(1)
    V = rng.normal(size=(50, 3)) * [1, 5, 0.1] + 7
    V[:, 2] = 3.0  # a flat axis gets half extent 1
    Vn, c, h = normalize_vertices(V)
    assert np.allclose(Vn[:, :2].min(0), -1) and np.allclose(Vn[:, :2].max(0), 1)
    assert h[2] == 1.0
    assert np.allclose(denormalize_vertices(Vn, c, h), V)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        normalize_vertices(np.zeros((0, 3)))


def _copy_model(tmp_path: Path) -> Path:
    for f in DEFAULT_MODEL.parent.glob("mlff-h3*"):
        shutil.copy(f, tmp_path / f.name)
    return tmp_path / DEFAULT_MODEL.name


def _rewrite_card(card_path: Path, **changes):
    card = json.loads(card_path.read_text())
    card.update(changes)
    card_path.write_text(json.dumps(card))


def test_truncated_onnx_is_caught_by_checksum(tmp_path):
    card = _copy_model(tmp_path)
    enc = tmp_path / "mlff-h3.encoder.onnx"
    enc.write_bytes(enc.read_bytes()[:100])
    with pytest.raises(ModelError, match="SHA-256 .* does not match"):
        load_model(card)


def test_truncated_onnx_with_matching_checksum_is_unloadable(tmp_path):
    card = _copy_model(tmp_path)
    enc = tmp_path / "mlff-h3.encoder.onnx"
    enc.write_bytes(enc.read_bytes()[:100])
    sha = json.loads(card.read_text())["sha256"]
    sha["encoder"] = hashlib.sha256(enc.read_bytes()).hexdigest()
    _rewrite_card(card, sha256=sha)
    with pytest.raises(ModelError, match="not a loadable ONNX model"):
        load_model(card)


def test_wrong_network_shape_is_refused(tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    card = _copy_model(tmp_path)
    # an "encoder" that takes 5 inputs instead of 4
    W = helper.make_tensor("W", TensorProto.FLOAT, [5, 3], np.zeros(15, np.float32))
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["features", "W"], ["h"]), helper.make_node("Sigmoid", ["h"], ["codes"])],
        "wrong",
        [helper.make_tensor_value_info("features", TensorProto.FLOAT, ["N", 5])],
        [helper.make_tensor_value_info("codes", TensorProto.FLOAT, ["N", 3])],
        [W],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 8
    enc = tmp_path / "mlff-h3.encoder.onnx"
    onnx.save(model, enc)
    sha = json.loads(card.read_text())["sha256"]
    sha["encoder"] = hashlib.sha256(enc.read_bytes()).hexdigest()
    _rewrite_card(card, sha256=sha)
    with pytest.raises(ModelError, match=r"expected input 'features' float32 \[N, 4\]"):
        load_model(card)


def test_swapped_encoder_and_decoder_are_refused(tmp_path):
    card = _copy_model(tmp_path)
    sha = json.loads(card.read_text())["sha256"]
    _rewrite_card(card, encoder="mlff-h3.decoder.onnx", decoder="mlff-h3.encoder.onnx",
                  sha256={"encoder": sha["decoder"], "decoder": sha["encoder"]})
    with pytest.raises(ModelError, match="expected"):
        load_model(card)


def test_bad_cards(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ModelError, match="not readable JSON"):
        load_model(tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ModelError, match="format"):
        load_model(tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text(json.dumps({"format": "meshmark-mlff", "name": "x"}))
    with pytest.raises(ModelError, match="field 'hidden'"):
        load_model(tmp_path / "bad.json")
    with pytest.raises(ModelError, match="expected one model card"):
        load_model(DEFAULT_MODEL.parent)  # two cards ship there
    one = tmp_path / "one"
    one.mkdir()
    _copy_model(one)
    assert load_model(one).name == "mlff-h3"  # a folder with exactly one card


def test_onnx_matches_torch_model_from_card():
    torch = pytest.importorskip("torch", reason="torch not installed (the 'train' extra)")
    for card_path in sorted(DEFAULT_MODEL.parent.glob("*.json")):
        card = json.loads(card_path.read_text())
        w = {k: torch.tensor(v, dtype=torch.float64) for k, v in card["weights"].items()}
        rng = np.random.default_rng(2)
        x = np.hstack([rng.uniform(-1, 1, (2000, 3)), rng.choice([0.1, 0.2, 0.3, 1.0], (2000, 1))])
        with torch.no_grad():
            h = torch.sigmoid(torch.from_numpy(x) @ w["W1"].T + w["b1"])
            y = h @ w["W2"].T + w["b2"]
        m = load_model(card_path)
        codes = m.encode(x)
        assert np.abs(codes - h.numpy()).max() < 1e-5
        assert np.abs(m.decode(h.numpy()) - y.numpy()).max() < 1e-5


def test_runtime_path_needs_no_torch():
    code = (
        "import sys\n"
        "import numpy as np\n"
        "import meshmark.plugins.compress.mlff\n"
        "from meshmark.plugins.compress import compress_mesh, decompress_mesh\n"
        "from meshmark.plugins.geometry import icosphere\n"
        "V, F = icosphere(3)\n"
        "data, rep = compress_mesh(V, F, face_ratio=0.3, residual_bits=12)\n"
        "V2, F2, _ = decompress_mesh(data)\n"
        "assert len(F2) == rep['n_faces']\n"
        "print('torch' in sys.modules, 'onnxruntime' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]
