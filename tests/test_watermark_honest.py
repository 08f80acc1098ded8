"""Honest answers (issue 13): a payload is shown only when its CRC holds, and ``--ecc auto`` never
drops the CRC."""

from __future__ import annotations

import argparse
import json
import re

import numpy as np
import pytest
from meshmark.plugins import api, commands
from meshmark.plugins.attack import noise
from meshmark.plugins.watermark import ecc
from meshmark.plugins.watermark.embed import CapacityExceeded, EmbedSettings, payload_code
from meshmark.plugins.watermark.extract import extract_marks

KEY = "a long and secret test key 4711"
MESSAGE = "ACME-0001"


@pytest.fixture(scope="module")
def shape():
    return api.synthetic_mesh(level=4)


@pytest.fixture(scope="module")
def marked(shape):
    return api.embed(shape, key=KEY, message=MESSAGE)


@pytest.fixture(scope="module")
def damaged(marked):
    """Readings of noisy copies: (extraction, ...) for noise around the decoding limit."""
    out = []
    for intensity in (0.004, 0.005, 0.006):
        for seed in range(3):
            V, F = noise.uniform_noise(marked.mesh.V, marked.mesh.F, intensity, seed=seed)
            out.append(extract_marks(V, F, marked.record, KEY, bits_in=marked.payload.bits))
    return out


def test_garbled_message_is_never_shown(damaged):
    """Regression: a detected mark whose payload fails its CRC showed the garbled text ('ACME-�>�')."""
    broken = [e for e in damaged if e.detected and e.crc_ok is False]
    assert broken, "no noisy copy is detected with a failing CRC: the test lost its case"
    for e in broken:
        assert e.payload.text != MESSAGE  # the decoder's text is garbled ...
        assert e.message is None and not e.payload_readable  # ... and not shown
        s = e.summary()
        assert s["message"] is None and s["payload_readable"] is False
        assert "payload unreadable" in s["payload_reason"] and "CRC" in s["payload_reason"]
    for e in damaged:
        if e.message is not None:
            assert e.crc_ok is True and e.detected and e.message == MESSAGE


def test_clean_copy_shows_the_message(marked):
    e = extract_marks(marked.mesh.V, marked.mesh.F, marked.record, KEY)
    assert e.payload_readable and e.message == MESSAGE
    s = e.summary()
    assert s["payload_readable"] is True and "payload_reason" not in s


def test_without_crc_the_message_is_unverifiable(shape):
    raw = api.embed(shape, key=KEY, message=MESSAGE, ecc="none")
    e = extract_marks(raw.mesh.V, raw.mesh.F, raw.record, KEY)
    assert e.detected and e.crc_ok is None and e.payload.text == MESSAGE
    assert e.message is None and "no CRC" in e.summary()["payload_reason"]


def _cli_output(monkeypatch, capsys, found, *, as_json: bool, tmp_path):
    (tmp_path / "s.ply").write_text("x")
    (tmp_path / "r.mmrec").write_text("x")
    monkeypatch.setattr(api, "extract", lambda *a, **k: found)
    args = argparse.Namespace(suspect=str(tmp_path / "s.ply"), record=str(tmp_path / "r.mmrec"), key=KEY,
                              key_file=None, threshold=1e-6, image_out=None, json=as_json)
    assert commands.cmd_extract(args, None) == 0
    return capsys.readouterr().out


def test_cli_says_detected_payload_unreadable(damaged, monkeypatch, capsys, tmp_path):
    found = next(e for e in damaged if e.detected and e.crc_ok is False)
    text = _cli_output(monkeypatch, capsys, found, as_json=False, tmp_path=tmp_path)
    assert text.startswith("DETECTED") and "payload unreadable" in text
    assert "message:" not in text and found.payload.text not in text
    data = json.loads(_cli_output(monkeypatch, capsys, found, as_json=True, tmp_path=tmp_path))
    assert data["detected"] is True and data["message"] is None and data["payload_readable"] is False
    assert "CRC" in data["payload_reason"]
    assert data["layers"] == [{"bits": 88, "decoded": False}]  # "ACME-0001": 16 + 9 x 8 bits


def test_cli_shows_a_verified_message(marked, monkeypatch, capsys, tmp_path):
    found = extract_marks(marked.mesh.V, marked.mesh.F, marked.record, KEY)
    text = _cli_output(monkeypatch, capsys, found, as_json=False, tmp_path=tmp_path)
    assert f"message: {MESSAGE}" in text and "CRC ok" in text


def test_auto_ecc_refuses_instead_of_dropping_the_crc(shape):
    """Regression: a payload that fitted only without its CRC was embedded raw ('code': 'none')."""
    bits = "".join(map(str, np.random.default_rng(1).integers(0, 2, 200)))
    with pytest.raises(CapacityExceeded) as info:
        api.embed(shape, key=KEY, bits=bits)
    msg = str(info.value)
    assert "200 bits" in msg and "444 channel bits" in msg and "CRC-16" in msg
    assert re.search(r"carries \d+ at \d+ chips per bit .* \d+ payload bits with error correction", msg)
    assert "--ecc none" in msg


def test_payload_code_keeps_the_crc():
    cap = {"carriers": 2562, "channel_bits": 280, "payload_bits_coded": 118, "payload_bits_uncoded": 280}
    assert payload_code(EmbedSettings(), 100, cap, 2562).crc_width == 16
    with pytest.raises(CapacityExceeded, match="444 channel bits"):
        payload_code(EmbedSettings(), 200, cap, 2562)
    forced = payload_code(EmbedSettings(force=True), 200, cap, 2562)  # fewer chips per bit, same CRC
    assert forced.kind == "conv" and forced.crc_width == 16 and forced.n_coded == 444
    assert payload_code(EmbedSettings(ecc="none"), 200, cap, 2562).kind == "none"  # asked for explicitly
    with pytest.raises(CapacityExceeded, match="even at one chip per bit"):
        payload_code(EmbedSettings(force=True), 2000, cap, 2562)
    with pytest.raises(ecc.CapacityError):
        ecc.make_code("auto", 200, 280 * 8, chips_per_bit=8, slots=280)
