"""Embedding and extraction end to end: round trip, attacks, wrong key, unmarked, records, payloads."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from meshmark.plugins import api
from meshmark.plugins.attack import codec, connectivity, geometric, noise
from meshmark.plugins.io import read_mesh, write_mesh
from meshmark.plugins.mesh import Mesh
from meshmark.plugins.watermark.embed import CapacityExceeded
from meshmark.plugins.watermark.record import CorruptRecordError, WrongKeyError

ROOT = Path(__file__).resolve().parents[1]
KEY = "a long and secret test key 4711"
BITS = "".join(map(str, np.random.default_rng(7).integers(0, 2, 128)))


@pytest.fixture(scope="module")
def shape():
    return api.synthetic_mesh(level=5)


@pytest.fixture(scope="module")
def marked(shape):
    return api.embed(shape, key=KEY, bits=BITS)


def errors(found, marked) -> int:
    return int(np.sum(found.bits_out != np.asarray(marked.payload.bits).astype(np.int8)))


def test_round_trip_without_attack_is_exact(shape, marked):
    V, F = shape
    assert marked.mesh.V.shape == V.shape and (marked.mesh.F == F).all()  # input order and connectivity kept
    assert 0 < marked.report["rms_rel"] <= 3.0001e-4
    assert marked.report["payload_bits"] == 128 and marked.report["code"] != "none"
    found = api.extract((marked.mesh.V, marked.mesh.F), marked.record, key=KEY)
    assert found.decoded and found.detected and found.p_value < 1e-6
    assert found.crc_ok is True
    assert found.bit_string() == BITS


def test_unmarked_mesh_is_not_detected(shape, marked):
    found = api.extract(shape, marked.record, key=KEY)
    assert not found.detected and found.p_value > 1e-6


def test_wrong_key_is_reported_as_wrong_key(marked):
    with pytest.raises(WrongKeyError, match="wrong key|different key"):
        api.extract((marked.mesh.V, marked.mesh.F), marked.record, key=KEY + "x")


def test_wrong_key_statistic_without_key_check(marked):
    from meshmark.plugins.watermark.extract import extract_marks

    found = extract_marks(marked.mesh.V, marked.mesh.F, marked.record, "another key", verify_key=False)
    assert not found.detected


ATTACKS = {
    "translate": lambda V, F: geometric.translate(V, F, (20.0, -5.0, -13.0)),
    "rotate": lambda V, F: geometric.rotate(V, F, (30.0, 0.0, 60.0)),
    "scale-nonuniform": lambda V, F: geometric.scale(V, F, (0.6, 2.0, 3.0)),
    "similarity": lambda V, F: geometric.random_similarity(V, F, seed=3),
    "reorder": lambda V, F: connectivity.reorder(V, F, seed=1),
    "noise-0.1%": lambda V, F: noise.uniform_noise(V, F, 0.001, seed=1),
    "smooth-5": lambda V, F: noise.laplacian_smooth(V, F, 5),
    "quantize-11": lambda V, F: noise.quantize(V, F, 11),
    "simplify-50%": lambda V, F: connectivity.simplify(V, F, 0.5),
    "loop": lambda V, F: connectivity.subdivide(V, F, "loop"),
    "midpoint": lambda V, F: connectivity.subdivide(V, F, "midpoint"),
    "crop-10%": lambda V, F: connectivity.crop(V, F, 0.1, seed=1),
    "draco-11": lambda V, F: codec.draco(V, F, 11),
}


@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_attack_families_decode_exactly(marked, attack):
    Va, Fa = ATTACKS[attack](marked.mesh.V, marked.mesh.F)
    found = api.extract((Va, Fa), marked.record, key=KEY)
    assert found.decoded and found.detected, found.summary()
    assert errors(found, marked) == 0, found.summary()


def test_registration_failure_refuses_to_decode(marked):
    from meshmark.plugins.io.synthetic import synthetic_shape

    # an unrelated shape (another seed's lobes) cannot be registered: no random bits come back
    V, F = synthetic_shape(level=4, seed=99)
    found = api.extract((V * 5.0, F), marked.record, key=KEY)
    assert not found.detected
    if not found.decoded:
        assert "registration" in found.reason and (found.bits_out == -1).all()


def test_corrupt_record_is_detected(marked, tmp_path):
    from meshmark.plugins.watermark.record import write_record

    path = tmp_path / "r.mmrec"
    write_record(path, marked.record.header, marked.record.arrays, KEY, salt=marked.record.salt)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x40
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptRecordError):
        api.extract((marked.mesh.V, marked.mesh.F), path, key=KEY)


def test_over_capacity_payload_is_refused_with_numbers(shape):
    bits = "01" * 20000
    with pytest.raises(CapacityExceeded) as info:
        api.embed(shape, key=KEY, bits=bits)
    msg = str(info.value)
    assert "40000 bits" in msg and "capacity" in msg and "carries" in msg


def test_image_payload_round_trip(shape, tmp_path, monkeypatch):
    from PIL import Image

    img = np.zeros((20, 20), dtype=np.uint8)
    img[4:16, 6:9] = 255
    img[4:7, 6:15] = 255
    Image.fromarray(img).save(tmp_path / "logo.png")
    from meshmark.plugins.watermark import spread

    calls = []
    original = spread.plan_carriers
    monkeypatch.setattr(spread, "plan_carriers", lambda *a, **k: calls.append(1) or original(*a, **k))
    marked = api.embed(shape, key=KEY, image=str(tmp_path / "logo.png"), ecc="none")
    assert len(calls) == 1  # the plan that sizes the logo is the one embedded with
    found = api.extract((marked.mesh.V, marked.mesh.F), marked.record, key=KEY)
    assert found.payload.kind == "image" and found.payload.shape == (20, 20)
    assert (found.payload.to_image() == img).all()


def test_text_payload_and_determinism(tmp_path):
    V, F = api.synthetic_mesh(level=4)
    src = tmp_path / "shape.ply"
    write_mesh(src, V, F)
    before = src.read_bytes()
    outs = []
    for i in range(2):
        m = api.embed(src, key=KEY, message="(c) ACME", output=tmp_path / f"m{i}.ply", record=tmp_path / f"m{i}.mmrec")
        outs.append(m)
    assert (tmp_path / "m0.ply").read_bytes() == (tmp_path / "m1.ply").read_bytes()
    assert (tmp_path / "m0.mmrec").read_bytes() == (tmp_path / "m1.mmrec").read_bytes()
    assert src.read_bytes() == before  # the input is never modified
    found = api.extract(tmp_path / "m0.ply", tmp_path / "m0.mmrec", key=KEY)
    assert found.message == "(c) ACME"
    for f in tmp_path.iterdir():
        assert KEY.encode() not in f.read_bytes()


def test_paper_embedder_round_trip(shape):
    from meshmark.flow import StageContext
    from meshmark.plugins.parameterize.stages import sphere_cmcf
    from meshmark.plugins.prepare.stages import prepare
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.watermark.stages import PayloadSpec, embed_paper
    from meshmark.plugins.wavelet.stages import analyze_butterfly

    ctx = StageContext(node="t")
    prepared = prepare(Mesh(*shape), context=ctx)
    coeffs = analyze_butterfly(sample(sphere_cmcf(prepared.mesh, context=ctx)))
    marked = embed_paper(coeffs, prepared, PayloadSpec("bits", bits=BITS[:64]), key=KEY)
    found = api.extract((marked.mesh.V, marked.mesh.F), marked.record, key=KEY)
    assert errors(found, marked) == 0 and found.detected


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "meshmark.flow.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300, env={**os.environ, **kw.get("env", {})})


def test_cli_embed_and_extract_json(tmp_path):
    V, F = api.synthetic_mesh(level=4)
    src = tmp_path / "in.obj"
    write_mesh(src, V, F)
    out = _cli("embed", str(src), "-o", str(tmp_path / "out.ply"), "--key", KEY, "--message", "hi", "--json")
    assert out.returncode == 0, out.stderr
    e = json.loads(out.stdout)
    for k in ("payload_bits", "capacity_bits", "vertices", "faces", "rms_rel", "hausdorff_rel", "seconds"):
        assert k in e
    assert e["vertices"] == V.shape[0] and e["faces"] == F.shape[0]
    out = _cli("extract", str(tmp_path / "out.ply"), "--record", str(tmp_path / "out.mmrec"), "--json",
               env={"MESHMARK_KEY": KEY})
    assert out.returncode == 0, out.stderr
    x = json.loads(out.stdout)
    assert x["detected"] is True and x["message"] == "hi" and x["p_value"] < 1e-6
    assert set(x["registration"]) >= {"kind", "residual_rel"} and "bits" in x and "seconds" in x
    # wrong key: a clear message, non-zero exit, the key never printed
    out = _cli("extract", str(tmp_path / "out.ply"), "--record", str(tmp_path / "out.mmrec"), "--key", "nope-nope")
    assert out.returncode != 0 and "key" in out.stderr and "nope-nope" not in out.stderr
    # never overwrite the input
    out = _cli("embed", str(src), "-o", str(src), "--key", KEY)
    assert out.returncode != 0 and "overwrite" in out.stderr


def test_read_back_marked_file_keeps_counts(tmp_path, marked):
    path = tmp_path / "m.ply"
    write_mesh(path, marked.mesh.V, marked.mesh.F)
    V, F, _ = read_mesh(path)
    assert (V == marked.mesh.V).all() and (F == marked.mesh.F).all()


def test_large_mesh_verification_reads_back_by_interpolation(shape, monkeypatch):
    """Above VERIFY_EXACT_MAX vertices embed verifies by barycentric read-back: same verdict."""
    from meshmark.plugins.watermark import stages

    monkeypatch.setattr(stages, "VERIFY_EXACT_MAX", 0)
    marked = api.embed(shape, key=KEY, bits=BITS)
    v = marked.report["verified"]
    assert v["bit_errors"] == 0 and v["log10_p"] < -6 and not v["weak"]


def test_weak_bands_carry_chips_only_when_the_payload_needs_them(shape, monkeypatch):
    """Bands of round-trip gain below min_gain (0.15) stay unused while the strong ones hold the
    payload, and are added (down to 0.05) when it needs their capacity."""
    from meshmark.plugins.watermark import spread

    original = spread.band_gains

    def finest_is_weak(transform, channel):
        gains = original(transform, channel)
        finest = max((b for b in gains if b["kind"] == "detail"), key=lambda b: b["level"])
        finest.update(gain=0.1, mf_gain=0.1)
        return gains

    monkeypatch.setattr(spread, "band_gains", finest_is_weak)

    def used(marked):
        return {b["name"]: b["used"] for b in marked.record.header["bands"]}

    short = api.embed(shape, key=KEY, message="(c) short")
    weak = [n for n, u in used(short).items() if not u]
    assert len(weak) == 1 and weak[0].startswith("detail")
    robust = short.report["capacity"]["payload_bits_coded"]
    assert short.report["verified"]["bit_errors"] == 0
    long_bits = "01" * ((robust + 40) // 2)  # just over what the strong bands hold
    big = api.embed(shape, key=KEY, bits=long_bits)
    assert all(used(big).values()) and big.report["capacity"]["payload_bits_coded"] > robust
    assert big.report["verified"]["bit_errors"] == 0
