"""Payloads: text, images, bit strings, the built-in logo."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.watermark import payload as pl
from PIL import Image


def test_text_layout_closed_form():
    bits = pl.text_to_bits("A")
    assert bits.dtype == np.uint8
    assert "".join(map(str, bits)) == "0000000000000001" + "01000001"
    assert pl.text_to_bits("").tolist() == [0] * 16


@pytest.mark.parametrize("text", ["", "hello", "héllo wörld — ✓ 水印 🐇", "x" * 1000])
def test_text_round_trip(text):
    bits = pl.text_to_bits(text)
    assert bits.size == 16 + 8 * len(text.encode("utf-8"))
    assert pl.bits_to_text(bits) == text


def test_bits_to_text_tolerates_errors():
    bits = pl.text_to_bits("hello")
    bits[16] ^= 1  # 'h' → 0xe8: not valid UTF-8 alone
    out = pl.bits_to_text(bits)
    assert out.endswith("ello") and "\ufffd" in out
    long = pl.text_to_bits("hi")
    long[0] = 1  # length prefix now far too large: clamped
    assert pl.bits_to_text(long) == "hi"
    with pytest.raises(ValueError, match="at least 16 bits"):
        pl.bits_to_text([0, 1, 0])


def test_text_validation():
    with pytest.raises(ValueError, match="str"):
        pl.text_to_bits(b"bytes")
    with pytest.raises(ValueError, match="65535"):
        pl.text_to_bits("x" * 70_000)


def _pattern(rows=40, cols=56):
    rng = np.random.default_rng(0)
    return np.where(rng.random((rows, cols)) < 0.4, 30, 220).astype(np.uint8)


@pytest.mark.parametrize("fmt", ["png", "bmp", "gif"])
def test_image_file_round_trip(tmp_path, fmt):
    gray = _pattern()
    path = tmp_path / f"logo.{fmt}"
    Image.fromarray(gray).save(path)
    bits, shape = pl.image_to_bits(path)
    assert shape == (40, 56) and bits.shape == (40 * 56,) and bits.dtype == np.uint8
    expected = (gray > 127).astype(np.uint8)
    assert np.array_equal(bits.reshape(shape), expected)
    image = pl.bits_to_image(bits, shape)
    assert image.dtype == np.uint8 and np.array_equal(image, expected * 255)
    out = tmp_path / "out.png"
    pl.write_png(out, image)
    assert np.array_equal(np.asarray(Image.open(out)), image)
    assert np.array_equal(pl.image_to_bits(out)[0], bits)


def test_colour_and_transparent_images(tmp_path):
    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[:, 15:] = (250, 240, 230)
    Image.fromarray(rgb).save(tmp_path / "c.jpg", quality=95)
    bits, shape = pl.image_to_bits(tmp_path / "c.jpg")
    img = bits.reshape(shape)
    assert img[:, :14].sum() == 0 and img[:, 16:].all()
    rgba = np.zeros((10, 10, 4), np.uint8)
    rgba[:, :5, 3] = 255  # opaque black left half, transparent right half → white
    bits, shape = pl.image_to_bits(rgba)
    assert bits.reshape(shape)[:, :5].sum() == 0 and bits.reshape(shape)[:, 5:].all()


def test_otsu_closed_form():
    gray = np.array([[10] * 6 + [200] * 4], np.uint8)
    t = pl.otsu_threshold(gray)
    assert 10 <= t < 200
    bits, _ = pl.image_to_bits(gray)
    assert bits.tolist() == [0] * 6 + [1] * 4
    assert pl.image_to_bits(np.full((4, 4), 255, np.uint8))[0].all()
    assert not pl.image_to_bits(np.zeros((4, 4), np.uint8))[0].any()


def test_fixed_threshold_and_array_kinds():
    ramp = np.tile(np.arange(256, dtype=np.uint8), (2, 1))
    bits, _ = pl.image_to_bits(ramp, threshold=0.5)
    assert bits.reshape(2, 256)[0].tolist() == [0] * 128 + [1] * 128
    assert pl.image_to_bits(np.eye(4, dtype=bool))[0].reshape(4, 4).tolist() == np.eye(4).tolist()
    assert pl.image_to_bits(np.eye(4) * 0.9)[0].sum() == 4
    with pytest.raises(ValueError, match="threshold"):
        pl.image_to_bits(ramp, threshold=2.0)
    with pytest.raises(ValueError, match="threshold"):
        pl.image_to_bits(ramp, threshold="mean")


def test_oversize_image_is_resized_to_the_cap(tmp_path):
    gray = np.zeros((300, 600), np.uint8)
    gray[:, 300:] = 255
    Image.fromarray(gray).save(tmp_path / "big.png")
    bits, shape = pl.image_to_bits(tmp_path / "big.png")
    assert shape[0] * shape[1] <= pl.MAX_IMAGE_BITS
    assert shape == (90, 181)  # aspect kept: sqrt(16384 / 180000) scale
    img = bits.reshape(shape)
    assert img[:, :85].sum() == 0 and img[:, 95:].all()
    assert pl.image_to_bits(tmp_path / "big.png", size=64)[1] == (32, 64)
    assert pl.image_to_bits(tmp_path / "big.png", size=(128, 128))[1] == (128, 128)
    with pytest.raises(ValueError, match="exceeds the cap"):
        pl.image_to_bits(tmp_path / "big.png", size=(200, 200))
    small = pl.image_to_bits(np.eye(8, dtype=bool), size=16)  # enlarging: nearest
    assert small[1] == (16, 16) and small[0].reshape(16, 16)[::2, ::2].tolist() == np.eye(8).tolist()


def test_image_input_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        pl.image_to_bits(tmp_path / "missing.png")
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"\x89PNG not really an image")
    with pytest.raises(ValueError, match="cannot read image"):
        pl.image_to_bits(garbage)
    with pytest.raises(ValueError, match="shape"):
        pl.image_to_bits(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="NaN"):
        pl.image_to_bits(np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match="size"):
        pl.image_to_bits(np.zeros((4, 4)), size=0)
    with pytest.raises(ValueError, match="needs 6 bits"):
        pl.bits_to_image([0, 1], (2, 3))
    with pytest.raises(ValueError, match="shape"):
        pl.bits_to_image([0, 1], (2, -1))
    with pytest.raises(ValueError, match="2-D"):
        pl.write_png(tmp_path / "x.png", np.zeros(3, np.uint8))


@pytest.mark.parametrize(
    "text, char, pos",
    [("0102", "'2'", 3), ("01 10", "' '", 2), ("abc", "'a'", 0), ("0011x", "'x'", 4)],
)
def test_parse_bits_errors_name_character_and_position(text, char, pos):
    with pytest.raises(ValueError) as info:
        pl.parse_bits(text)
    assert char in str(info.value) and f"position {pos}" in str(info.value)


def test_parse_bits():
    assert pl.parse_bits(" 0110\n").tolist() == [0, 1, 1, 0]
    assert pl.parse_bits("1").dtype == np.uint8
    for bad in ("", "   "):
        with pytest.raises(ValueError, match="empty"):
            pl.parse_bits(bad)
    with pytest.raises(ValueError, match="str"):
        pl.parse_bits([0, 1])


def test_builtin_logo():
    logo = pl.builtin_logo()
    assert logo.shape == (64, 64) and logo.dtype == np.uint8
    assert set(np.unique(logo)) == {0, 255}
    assert 0.2 < np.mean(logo == 0) < 0.7
    assert np.array_equal(logo, pl.builtin_logo())
    assert pl.builtin_logo((128, 128)).shape == (128, 128)
    assert (logo[0] == 0).all() and (logo[-1] == 0).all()  # the frame
    # a logo round-trips through the payload
    p = pl.Payload.from_image(logo)
    assert p.shape == (64, 64) and np.array_equal(p.to_image(), logo)
    with pytest.raises(ValueError, match="logo size"):
        pl.builtin_logo((8, 8))


def test_payload_dataclass():
    t = pl.Payload.from_text("héllo")
    assert t.kind == "text" and t.text == "héllo" and t.n_bits == 16 + 48
    assert t.describe() == {"kind": "text", "n_bits": 64}
    assert pl.Payload.from_decoded(t.describe(), t.bits).text == "héllo"
    b = pl.Payload.from_bits("10110")
    assert b.kind == "bits" and b.bit_string() == "10110"
    assert pl.Payload.from_bits(np.array([True, False])).bits.tolist() == [1, 0]
    with pytest.raises(ValueError):
        b.bits[0] = 0  # read-only
    img = pl.Payload.from_image(np.eye(5, dtype=bool))
    assert img.describe() == {"kind": "image", "n_bits": 25, "shape": [5, 5]}
    back = pl.Payload.from_decoded(img.describe(), img.bits)
    assert back.shape == (5, 5) and np.array_equal(back.to_image(), img.to_image())
    with pytest.raises(ValueError, match="not an image"):
        t.to_image()
    with pytest.raises(ValueError, match="kind"):
        pl.Payload("audio", np.ones(3))
    with pytest.raises(ValueError, match="at least one bit"):
        pl.Payload("bits", np.zeros(0))
    with pytest.raises(ValueError, match="needs 6 bits"):
        pl.Payload("image", np.ones(5), (2, 3))
    with pytest.raises(ValueError, match="says 10 bits"):
        pl.Payload.from_decoded({"kind": "bits", "n_bits": 10}, np.ones(3))
    text = str(t.describe()) + repr(b.describe())
    assert "héllo" not in text
