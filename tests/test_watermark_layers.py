"""Layered payloads (issue 14 item 2): a short keyed ID on its own carriers still decodes where the
full payload does not; extraction reports ``layers: [{bits, decoded}]``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from meshmark.flow import StageContext
from meshmark.flow.execute import run_pipeline
from meshmark.plugins import api
from meshmark.plugins.attack import noise
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.watermark import spread
from meshmark.plugins.watermark.embed import EmbedSettings, short_id_bits, short_layer
from meshmark.plugins.watermark.extract import (
    combined_p_value,
    decode_layers,
    decode_reading,
    extract_marks,
    null_trial_key,
    read_suspect,
)
from meshmark.plugins.watermark.payload import Payload

ROOT = Path(__file__).resolve().parents[1]
KEY = "a long and secret test key 4711"
BITS = "".join(map(str, np.random.default_rng(256).integers(0, 2, 256)))


def embed_layered(V, F, bits: str, layer_bits: int):
    """256 bits on 10,242 carriers with the layer on a quarter of them, required (by default a layer this
    close to the payload's capacity is left out: ``embed.resolve_layer``)."""
    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.watermark import embed as E
    from meshmark.plugins.watermark.stages import PayloadSpec, _embed
    from meshmark.plugins.wavelet.stages import analyze_butterfly_lifting

    ctx = StageContext(node="t")
    prepared = prepare(Mesh(V, F), context=ctx)
    coefficients = analyze_butterfly_lifting(sample(sphere_cmcf(prepared.mesh, context=ctx)))
    settings = E.EmbedSettings(min_chips=0, layer_bits=layer_bits, layer_fraction=0.25, layer_required=True)
    return _embed(E.embed_spread, coefficients, prepared, PayloadSpec("bits", bits=bits), KEY, settings)


@pytest.fixture(scope="module")
def layered():
    return embed_layered(*api.synthetic_mesh(level=5), BITS, 32)


def test_layout_without_a_layer_is_the_single_layer_one():
    """n_layer = 0 must give exactly today's layout (the default embedding stays byte-identical)."""
    salt = bytes(range(16))
    plain = spread.chip_layout("k", salt, 5000, 300, 0.125)
    same = spread.chip_layout("k", salt, 5000, 300, 0.125, n_layer=0, layer_fraction=0.25)
    assert np.array_equal(plain.slot, same.slot) and np.array_equal(plain.signs, same.signs)
    two = spread.chip_layout("k", salt, 5000, 300, 0.125, n_layer=108, layer_fraction=0.25)
    assert two.n_channel == 408 and np.array_equal(two.signs, plain.signs)
    assert np.array_equal(two.pilot, plain.pilot)  # the same pilot: detection does not change
    short = (two.slot >= 300)
    assert short.sum() == 1250 and np.array_equal(np.unique(two.slot[short]), 300 + np.arange(108))
    assert np.array_equal(np.unique(two.slot[(two.slot >= 0) & ~short]), np.arange(300))
    with pytest.raises(ValueError, match="layer_fraction"):
        spread.chip_layout("k", salt, 5000, 300, 0.125, n_layer=108, layer_fraction=1.5)
    with pytest.raises(ValueError, match="short layer's 108 channel bits"):
        spread.chip_layout("k", salt, 500, 30, 0.125, n_layer=108, layer_fraction=0.1)


def test_short_id_is_keyed_and_follows_the_payload():
    a, b = Payload.from_bits("0110"), Payload.from_bits("0111")
    ida = short_id_bits("k", a, 32)
    assert ida.shape == (32,) and set(np.unique(ida)) <= {0, 1}
    assert np.array_equal(ida, short_id_bits("k", a, 32))
    assert not np.array_equal(ida, short_id_bits("k", b, 32)) and not np.array_equal(ida, short_id_bits("j", a, 32))
    assert short_layer(EmbedSettings(layer_bits=0), "k", a, 5000) is None
    with pytest.raises(ValueError, match="layer_bits must be 0"):
        short_layer(EmbedSettings(layer_bits=100), "k", a, 5000)


def test_clean_copy_decodes_both_layers(layered):
    m = layered
    assert m.report["short_id"] == m.record.header["layers"][0]["id"] and len(m.report["short_id"]) == 8
    found = extract_marks(m.mesh.V, m.mesh.F, m.record, KEY, bits_in=m.payload.bits)
    assert found.bit_string() == BITS and found.summary()["ber"] == 0.0
    assert found.summary()["layers"] == [{"bits": 256, "decoded": True},
                                         {"bits": 32, "decoded": True, "id": m.report["short_id"]}]


def test_short_layer_decodes_where_the_payload_does_not(layered):
    m = layered
    results = [extract_marks(*noise.uniform_noise(m.mesh.V, m.mesh.F, 0.006, seed=s), m.record, KEY)
               for s in range(3)]
    graceful = [e for e in results if not e.payload_readable and e.layer_summary()[1]["decoded"]]
    assert graceful, [e.layer_summary() for e in results]
    for e in graceful:
        assert e.detected and e.message is None and e.layer_summary()[1]["id"] == m.report["short_id"]


def test_single_layer_record_reports_one_layer():
    m = api.embed(api.synthetic_mesh(level=4), key=KEY, message="hi")
    found = extract_marks(m.mesh.V, m.mesh.F, m.record, KEY)
    assert "layers" not in m.record.header and found.summary()["layers"] == [{"bits": 32, "decoded": True}]


def test_wrong_keys_never_decode_the_short_layer(layered):
    m = layered
    reading = read_suspect(m.mesh.V, m.mesh.F, m.record)
    p = []
    for i in range(200):
        det, _, crc_ok, soft, code = decode_reading(reading, m.record, null_trial_key(m.record, str(i)))
        layers = decode_layers(soft, m.record, code, crc_ok)
        assert not layers[1]["decoded"]
        p.append(combined_p_value(det, crc_ok, 16, layers)[0])
    p = np.array(p)
    assert np.sum(p < 1e-6) == 0 and 0.01 < np.mean(p < 0.1) < 0.2


def test_layers_pipeline(tmp_path):
    result, _ = run_pipeline(ROOT / "tests/pipelines/layers.yaml", out=tmp_path / "run", collect=("extract",))
    assert result.ok, [f.error for f in result.failures]
    light = next(v for k, v in result.outputs["extract"].items() if "0.002" in k)
    assert [x["decoded"] for x in light.layer_summary()] == [True, True]


def test_cli_reports_the_short_layer(layered, monkeypatch, capsys, tmp_path):
    import argparse
    import json

    from meshmark.plugins import commands

    m = layered
    found = next(e for e in (extract_marks(*noise.uniform_noise(m.mesh.V, m.mesh.F, 0.006, seed=s), m.record, KEY)
                             for s in range(3)) if e.layer_summary()[1]["decoded"] and not e.payload_readable)
    (tmp_path / "s.ply").write_text("x")
    (tmp_path / "r.mmrec").write_text("x")
    monkeypatch.setattr(api, "extract", lambda *a, **k: found)
    for as_json in (False, True):
        args = argparse.Namespace(suspect=str(tmp_path / "s.ply"), record=str(tmp_path / "r.mmrec"), key=KEY,
                                  key_file=None, threshold=1e-6, image_out=None, json=as_json)
        assert commands.cmd_extract(args, None) == 0
        out = capsys.readouterr().out
        if as_json:
            assert json.loads(out)["layers"] == [{"bits": 256, "decoded": False},
                                                 {"bits": 32, "decoded": True, "id": m.report["short_id"]}]
        else:
            assert "payload unreadable" in out and f"{m.report['short_id']} decoded" in out
