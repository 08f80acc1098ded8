"""The short layer by default (issue 14, part 2): ``meshmark embed`` adds a keyed 32-bit ID of the payload
on its own carriers whenever the mesh holds it, leaves it out (and says why) when it does not, and the
layer is reported decoded only when its CRC holds and its ID is the record's."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from meshmark.flow import StageContext
from meshmark.plugins import api, commands
from meshmark.plugins.attack import noise
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.watermark import ecc
from meshmark.plugins.watermark import embed as E
from meshmark.plugins.watermark.extract import (
    combined_p_value,
    decode_layers,
    decode_reading,
    extract_marks,
    null_trial_key,
    read_suspect,
)
from meshmark.plugins.watermark.payload import Payload
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
KEY = "a long and secret test key 4711"
BITS = "".join(map(str, np.random.default_rng(256).integers(0, 2, 256)))
MESSAGE = "ACME-042"  # 80 payload bits (length and text)


def coefficients(level: int):
    """The prepared synthetic shape and its sphere carrier domain (what ``domain.carrier:sphere`` hands over)."""
    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.wavelet.stages import analyze_butterfly_lifting

    ctx = StageContext(node="t")
    prepared = prepare(Mesh(*api.synthetic_mesh(level=level)), context=ctx)
    return prepared, analyze_butterfly_lifting(sample(sphere_cmcf(prepared.mesh, context=ctx)))


@pytest.fixture(scope="module")
def marked():
    """256 bits on the synthetic shape's 40,962 carriers through the shipped embed pipeline, defaults."""
    return api.embed(api.synthetic_mesh(level=6), key=KEY, bits=BITS)


@pytest.fixture(scope="module")
def quarter():
    """256 bits beside a layer on a quarter of the carriers, required (by default a payload this close to
    its capacity is marked without the layer): a layer stronger per bit than the payload."""
    from meshmark.plugins.watermark.stages import PayloadSpec, _embed

    prepared, c = coefficients(5)
    settings = E.EmbedSettings(min_chips=0, layer_fraction=0.25, layer_required=True)
    return _embed(E.embed_spread, c, prepared, PayloadSpec("bits", bits=BITS), KEY, settings)


def test_the_default_is_a_32_bit_layer_everywhere_embed_is_set():
    assert E.EmbedSettings().layer_bits == 32 and not E.EmbedSettings().layer_required
    shipped = yaml.safe_load((ROOT / "pipelines" / "embed.yaml").read_text())
    assert shipped["params"]["layer_bits"] == 32
    assert shipped["nodes"]["embed"]["params"]["layer_bits"] == "${layer_bits}"


def test_default_layer_round_trips(marked):
    layer = marked.report["short_layer"]
    assert layer == {"bits": 32, "fraction": 0.1875, "id": marked.record.header["layers"][0]["id"]}
    assert layer["id"] == marked.report["short_id"] and marked.record.header["layers"][0]["fraction"] == 0.1875
    found = api.extract((marked.mesh.V, marked.mesh.F), marked.record, key=KEY)
    assert found.bit_string() == BITS and found.payload_readable
    assert found.summary()["layers"] == [{"bits": 256, "decoded": True}, {"bits": 32, "decoded": True, "id": layer["id"]}]


def test_damaged_payload_with_an_intact_layer_reports_the_layer(quarter):
    results = [extract_marks(*noise.uniform_noise(quarter.mesh.V, quarter.mesh.F, 0.006, seed=s), quarter.record, KEY)
               for s in range(3)]
    graceful = [e for e in results if not e.payload_readable and e.layer_summary()[1]["decoded"]]
    assert graceful, [(e.crc_ok, e.layer_summary()) for e in results]
    for e in graceful:
        s = e.summary()
        assert s["payload_readable"] is False and s["message"] is None and s["layers"][0]["decoded"] is False
        assert s["layers"][1] == {"bits": 32, "decoded": True, "id": quarter.report["short_id"]}
        assert e.detected and "payload unreadable" in s["payload_reason"]


def test_a_wrong_key_never_decodes_the_layer(marked):
    """Another real key (stretched with the record's scrypt), on the unattacked marked mesh."""
    for other in ("another long secret key 0815", KEY + " "):
        found = extract_marks(marked.mesh.V, marked.mesh.F, marked.record, other, verify_key=False)
        assert not found.detected and not found.payload_readable
        assert found.layer_summary()[1]["decoded"] is False


def test_a_layer_whose_crc_holds_but_whose_id_is_not_the_records_is_not_decoded(marked):
    """The layer's check is its CRC *and* the record's ID: a valid codeword of another ID is refused."""
    record = marked.record
    reading = read_suspect(marked.mesh.V, marked.mesh.F, record)
    _, _, crc_ok, soft, code = decode_reading(reading, record, KEY)
    layer = record.header["layers"][0]
    layer_code = ecc.code_from_description(layer["code"])
    other = E.short_id_bits("another long secret key 0815", marked.payload, 32)
    assert np.packbits(other).tobytes().hex() != layer["id"]
    forged = soft.copy()
    forged[code.n_coded:code.n_coded + layer_code.n_coded] = 1.0 - 2.0 * layer_code.encode(other)
    read = decode_layers(forged, record, code, crc_ok)[1]
    assert read["id"] == np.packbits(other).tobytes().hex() and read["decoded"] is False
    assert decode_layers(soft, record, code, crc_ok)[1]["decoded"] is True  # the genuine one


def test_a_mesh_too_small_for_the_layer_is_marked_without_it_or_refused_when_required():
    _, c = coefficients(4)  # 2,562 carriers: 3/16 hold 480 chips, the layer needs 108 x 8
    payload = Payload.from_text(MESSAGE)
    settings = E.EmbedSettings()
    disp, record, report = E.embed_spread(c.sampling, c.transform, payload, KEY, settings)
    assert report["short_layer"]["bits"] == 0 and "layers" not in record.header and "short_id" not in report
    assert "needs 864 carriers at 8 chips per bit" in report["short_layer"]["reason"]
    assert "2562 carriers gives 480" in report["short_layer"]["reason"]
    plain, _, _ = E.embed_spread(c.sampling, c.transform, payload, KEY, dataclasses.replace(settings, layer_bits=0))
    assert np.array_equal(disp, plain)  # left out means exactly the single-layer mark
    with pytest.raises(E.CapacityExceeded, match=r"short layer \(32 bits.*--layer-bits 0"):
        E.embed_spread(c.sampling, c.transform, payload, KEY, dataclasses.replace(settings, layer_required=True))


def test_the_layer_never_takes_the_payloads_carriers_or_margin():
    """10,242 carriers: 538 payload bits alone, 418 beside the layer. 500 bits are embedded alone; 256 fit
    beside it but would keep 12.7 chips per coded bit (under 3 x 8), so they too go alone unless the
    layer is required."""
    _, c = coefficients(5)
    for n, why in ((500, "needs the carriers of the short layer"), (256, "would keep 12.7 chips per coded bit")):
        bits = Payload.from_bits("".join(map(str, np.random.default_rng(n).integers(0, 2, n))))
        disp, record, report = E.embed_spread(c.sampling, c.transform, bits, KEY, E.EmbedSettings())
        assert report["short_layer"]["bits"] == 0 and why in report["short_layer"]["reason"], report["short_layer"]
        assert report["capacity_bits"] == 538 and "layers" not in record.header
        required = E.EmbedSettings(layer_required=True)
        if n == 500:
            with pytest.raises(E.CapacityExceeded, match="short layer.*--layer-bits 0"):
                E.embed_spread(c.sampling, c.transform, bits, KEY, required)
        else:  # required: the margin rule gives way
            _, record, report = E.embed_spread(c.sampling, c.transform, bits, KEY, required)
            assert report["short_layer"]["bits"] == 32 and record.header["layers"][0]["n_bits"] == 32


def test_layer_bits_out_of_range_names_the_flag():
    with pytest.raises(ValueError, match=r"8 to 64, got 100 \(meshmark embed --layer-bits N\)"):
        E.layer_code(100)
    with pytest.raises(ValueError, match="layer_bits must be 0"):
        E.layer_code(True)


def test_cli_embed_has_layer_bits(tmp_path, capsys):
    from meshmark.plugins.io import write_mesh

    source = tmp_path / "shape.ply"
    write_mesh(source, *api.synthetic_mesh(level=6))
    parser = argparse.ArgumentParser()
    commands.meshmark_cli_commands(parser.add_subparsers())
    cases = ((["--bits", BITS], 32, ""), (["--bits", BITS, "--layer-bits", "0"], 0, "not asked for"),
             (["--message", MESSAGE], 0, "fewer than the 80-bit payload's"))  # a short payload: no layer
    for i, (extra, bits, why) in enumerate(cases):
        out = tmp_path / f"marked{i}.ply"
        args = parser.parse_args(["embed", str(source), "-o", str(out), "--key", KEY, "--json", *extra])
        assert commands.cmd_embed(args, None) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["short_layer"]["bits"] == bits and why in summary["short_layer"].get("reason", ""), summary
        found = api.extract(out, out.with_suffix(".mmrec"), key=KEY)
        assert found.payload_readable and len(found.summary()["layers"]) == (2 if bits else 1)


def test_null_keys_on_the_default_layer_stay_calibrated(marked):
    """200 random wrong keys on the marked mesh: the layer never decodes, no p-value under 1e-6, and the
    p-values are uniform (the layer's CRC is multiplied in only when it and the record's ID hold)."""
    reading = read_suspect(marked.mesh.V, marked.mesh.F, marked.record)
    p = []
    for i in range(200):
        det, _, crc_ok, soft, code = decode_reading(reading, marked.record, null_trial_key(marked.record, f"n{i}"))
        layers = decode_layers(soft, marked.record, code, crc_ok)
        assert len(layers) == 2 and not layers[1]["decoded"]
        p.append(combined_p_value(det, crc_ok, int(code.crc_width), layers)[0])
    p = np.array(p)
    assert np.sum(p < 1e-6) == 0 and stats.kstest(p, "uniform").pvalue > 1e-3


def test_inspect_predicts_the_capacity_with_and_without_the_layer(marked):
    """The reported capacity is the largest payload (the layer gives way to one that needs its carriers):
    the same whether this payload got the layer (256 bits) or not (80 bits), and what inspect says."""
    report = api.inspect(api.synthetic_mesh(level=6))
    short = api.embed(api.synthetic_mesh(level=6), key=KEY, message=MESSAGE)
    assert marked.report["short_layer"]["bits"] == 32 and short.report["short_layer"]["bits"] == 0
    assert report["capacity"]["payload_bits"] == marked.report["capacity_bits"] == short.report["capacity_bits"]
