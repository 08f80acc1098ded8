"""Payloads as bit sequences: text, binarized logo images and raw bits.

Bit layouts
-----------
* **Text**: a 16-bit unsigned length prefix (number of UTF-8 *bytes*, MSB-first, at most
  65,535), then the UTF-8 bytes, each MSB-first. ``"A"`` → ``0000000000000001 01000001``.
* **Image**: row-major pixels, ``1`` for bright (gray level above the threshold), ``0`` for dark;
  the shape ``(rows, cols)`` travels separately. At most :data:`MAX_IMAGE_BITS` = 128 × 128 =
  16,384 bits (the paper's logo).
* **Bits**: as given.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from .ecc import as_bits

__all__ = [
    "MAX_IMAGE_BITS",
    "MAX_IMAGE_SIDE",
    "text_to_bits",
    "bits_to_text",
    "image_to_bits",
    "bits_to_image",
    "otsu_threshold",
    "write_png",
    "parse_bits",
    "builtin_logo",
    "Payload",
]

MAX_IMAGE_SIDE = 128
MAX_IMAGE_BITS = MAX_IMAGE_SIDE * MAX_IMAGE_SIDE
MAX_TEXT_BYTES = 0xFFFF
_MAX_SOURCE_PIXELS = 64_000_000  # refuse larger input images (decompression bombs)


def text_to_bits(text: str) -> np.ndarray:
    """UTF-8 text → ``(16 + 8 n_bytes,) uint8`` with a 16-bit byte-count prefix."""
    if not isinstance(text, str):
        raise ValueError(f"text must be a str, got {type(text).__name__}")
    data = text.encode("utf-8")
    if len(data) > MAX_TEXT_BYTES:
        raise ValueError(f"text must be at most {MAX_TEXT_BYTES} UTF-8 bytes, got {len(data)}")
    raw = len(data).to_bytes(2, "big") + data
    return np.unpackbits(np.frombuffer(raw, dtype=np.uint8))


def bits_to_text(bits) -> str:
    """Inverse of :func:`text_to_bits`; undecodable bytes become U+FFFD.

    A length prefix larger than the bits present (e.g. after bit errors) is clamped to the bytes
    available; trailing bits that do not make a whole byte are ignored.
    """
    b = as_bits(bits)
    if b.size < 16:
        raise ValueError(f"a text payload has at least 16 bits (the length prefix), got {b.size}")
    n_bytes = int(np.packbits(b[:16]).view(">u2")[0])
    body = b[16:]
    n_bytes = min(n_bytes, body.size // 8)
    return np.packbits(body[: 8 * n_bytes]).tobytes().decode("utf-8", errors="replace")


def otsu_threshold(gray: np.ndarray) -> int:
    """Otsu's threshold of a ``uint8`` image: pixels ``> t`` are the bright class."""
    g = np.asarray(gray, dtype=np.uint8)
    hist = np.bincount(g.ravel(), minlength=256).astype(np.float64)
    total = hist.sum()
    if total == 0:
        raise ValueError("cannot threshold an empty image")
    levels = np.arange(256, dtype=np.float64)
    w0 = np.cumsum(hist)  # pixels <= t
    w1 = total - w0
    m0 = np.cumsum(hist * levels)
    mean_all = m0[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mean_all * w0 - total * m0) ** 2 / (w0 * w1)
    between[~np.isfinite(between)] = -1.0
    if between.max() <= 0:  # a constant image: one class
        return 127 if g.ravel()[0] >= 128 else 255
    return int(np.argmax(between))


def _to_gray_image(source):
    """A PIL grayscale image from a path or an array (2-D gray, or (h, w, 3|4) colour)."""
    from PIL import Image, UnidentifiedImageError

    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"image file {str(path)!r} does not exist or is not a file")
        try:
            with Image.open(path) as im:
                w, h = im.size
                if w * h > _MAX_SOURCE_PIXELS:
                    raise ValueError(
                        f"image {str(path)!r} is {w}×{h} pixels; at most {_MAX_SOURCE_PIXELS} are accepted")
                im.load()
                if im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info):
                    im = im.convert("RGBA")
                    bg = Image.new("RGBA", im.size, (255, 255, 255, 255))
                    im = Image.alpha_composite(bg, im)
                return im.convert("L")
        except (UnidentifiedImageError, OSError, SyntaxError, Image.DecompressionBombError) as exc:
            raise ValueError(f"cannot read image {str(path)!r}: {exc}") from None
    a = np.asarray(source)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (3, 4)) or a.size == 0:
        raise ValueError(f"image array must be (h, w) or (h, w, 3|4) and non-empty, got shape {a.shape}")
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    elif np.issubdtype(a.dtype, np.floating):
        if not np.all(np.isfinite(a)):
            raise ValueError("image array contains NaN or Inf")
        if a.max() <= 1.0:
            a = a * 255.0
        a = np.clip(np.rint(a), 0, 255).astype(np.uint8)
    elif np.issubdtype(a.dtype, np.integer):
        a = np.clip(a, 0, 255).astype(np.uint8)
    else:
        raise ValueError(f"image array must be numeric or bool, got dtype {a.dtype}")
    im = Image.fromarray(np.ascontiguousarray(a))
    if a.ndim == 3 and a.shape[2] == 4:
        bg = Image.new("RGBA", im.size, (255, 255, 255, 255))
        im = Image.alpha_composite(bg, im)
    return im.convert("L")


def _target_shape(h: int, w: int, size) -> tuple[int, int]:
    if size is None:
        if h * w <= MAX_IMAGE_BITS:
            return h, w
        scale = (MAX_IMAGE_BITS / (h * w)) ** 0.5
        return max(1, int(h * scale)), max(1, int(w * scale))
    if isinstance(size, (int, np.integer)) and not isinstance(size, bool):
        if size < 1:
            raise ValueError(f"size must be ≥ 1, got {size}")
        scale = size / max(h, w)
        shape = max(1, round(h * scale)), max(1, round(w * scale))
    elif isinstance(size, (tuple, list)) and len(size) == 2 and all(
            isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 1 for s in size):
        shape = int(size[0]), int(size[1])
    else:
        raise ValueError(f"size must be None, a positive int or (rows, cols), got {size!r}")
    if shape[0] * shape[1] > MAX_IMAGE_BITS:
        raise ValueError(
            f"image size {shape[0]}×{shape[1]} = {shape[0] * shape[1]} bits exceeds the cap of {MAX_IMAGE_BITS}")
    return shape


def image_to_bits(path_or_array, *, size: int | tuple | None = None, threshold="otsu"):
    """Read and binarize an image.

    Parameters
    ----------
    path_or_array : path or array
        Any image file Pillow reads, or a ``(h, w)`` / ``(h, w, 3|4)`` array (``uint8`` levels,
        floats in [0, 1] or [0, 255], or bool). Transparent areas count as white.
    size : int, (rows, cols) or None
        ``int``: scale so the longer side is *size* (aspect kept); ``(rows, cols)``: exactly that;
        ``None``: keep, shrinking (aspect kept) when over :data:`MAX_IMAGE_BITS`. Shrinking uses
        box filtering of the gray levels before thresholding, enlarging uses nearest neighbour.
    threshold : "otsu" or float
        Otsu's method, or a fraction of full scale in [0, 1]: bit 1 where ``gray / 255 > threshold``.

    Returns
    -------
    bits : (rows * cols,) uint8
        Row-major, 1 = bright.
    shape : (int, int)
        ``(rows, cols)``.
    """
    from PIL import Image

    im = _to_gray_image(path_or_array)
    w, h = im.size
    rows, cols = _target_shape(h, w, size)
    if (rows, cols) != (h, w):
        shrinking = rows * cols < h * w
        im = im.resize((cols, rows), Image.Resampling.BOX if shrinking else Image.Resampling.NEAREST)
    gray = np.asarray(im, dtype=np.uint8)
    if isinstance(threshold, str):
        if threshold != "otsu":
            raise ValueError(f"threshold must be 'otsu' or a float in [0, 1], got {threshold!r}")
        bits = gray > otsu_threshold(gray)
    else:
        if isinstance(threshold, bool) or not isinstance(threshold, (int, float, np.floating, np.integer)) \
                or not 0.0 <= float(threshold) <= 1.0:
            raise ValueError(f"threshold must be 'otsu' or a float in [0, 1], got {threshold!r}")
        bits = gray.astype(np.float64) / 255.0 > float(threshold)
    return bits.astype(np.uint8).ravel(), (rows, cols)


def _shape(shape) -> tuple[int, int]:
    if not (isinstance(shape, (tuple, list)) and len(shape) == 2 and all(
            isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 1 for s in shape)):
        raise ValueError(f"image shape must be (rows, cols) of positive ints, got {shape!r}")
    return int(shape[0]), int(shape[1])


def bits_to_image(bits, shape) -> np.ndarray:
    """``(rows, cols) uint8`` image, 255 where the bit is 1, 0 elsewhere."""
    b = as_bits(bits)
    rows, cols = _shape(shape)
    if b.size != rows * cols:
        raise ValueError(f"image of shape {rows}×{cols} needs {rows * cols} bits, got {b.size}")
    return (b.reshape(rows, cols) * 255).astype(np.uint8)


def write_png(path, array, *, protect=()) -> None:
    """Write a 2-D grayscale image (``uint8`` levels, or bool / 0-1 values) to *path* atomically.

    An existing file is replaced; the files of *protect* (the command's inputs) never are."""
    from PIL import Image

    a = np.asarray(array)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f"image must be a non-empty 2-D array, got shape {a.shape}")
    if a.dtype == bool or (np.issubdtype(a.dtype, np.integer) and a.max() <= 1):
        a = a.astype(np.uint8) * 255
    elif np.issubdtype(a.dtype, np.integer) and a.min() >= 0 and a.max() <= 255:
        a = a.astype(np.uint8)
    else:
        raise ValueError(f"image must hold uint8 levels or 0/1 values, got dtype {a.dtype}")
    from meshmark.flow.files import write_file

    image = Image.fromarray(np.ascontiguousarray(a))
    write_file(Path(path), lambda fh: image.save(fh, format="PNG"), force=True, inputs=tuple(protect))


def parse_bits(text: str) -> np.ndarray:
    """Parse a string of ``0``/``1`` characters (surrounding whitespace ignored)."""
    if not isinstance(text, str):
        raise ValueError(f"bits must be given as a str of 0 and 1, got {type(text).__name__}")
    s = text.strip()
    if not s:
        raise ValueError("bits string is empty; expected characters 0 and 1")
    for i, ch in enumerate(s):
        if ch not in "01":
            raise ValueError(f"bits string may hold only 0 and 1, got {ch!r} at position {i}")
    return (np.frombuffer(s.encode("ascii"), dtype=np.uint8) - ord("0")).astype(np.uint8)


def builtin_logo(size: tuple[int, int] = (64, 64)) -> np.ndarray:
    """meshmark's own logo: the letters "MM" in a frame, drawn with shapes (no fonts).

    Parameters
    ----------
    size : (rows, cols)
        At least 16 × 16 and at most :data:`MAX_IMAGE_BITS` pixels.

    Returns
    -------
    (rows, cols) uint8
        0 (dark ink) / 255 (bright background); deterministic.
    """
    from PIL import Image, ImageDraw

    rows, cols = _shape(size)
    if rows < 16 or cols < 16 or rows * cols > MAX_IMAGE_BITS:
        raise ValueError(f"logo size must be at least 16×16 and at most {MAX_IMAGE_BITS} pixels, got {rows}×{cols}")
    im = Image.new("L", (cols, rows), 255)
    d = ImageDraw.Draw(im)
    sx, sy = cols / 64.0, rows / 64.0
    d.rectangle([0, 0, cols - 1, rows - 1], outline=0, width=max(1, round(3 * min(sx, sy))))
    stroke = 5.0

    def letter(x0: float):
        # an "M" between x0 and x0 + 24, y 14 .. 50, in 64-unit coordinates
        polys = [
            [(x0, 50), (x0, 14), (x0 + stroke, 14), (x0 + stroke, 50)],
            [(x0 + 24 - stroke, 50), (x0 + 24 - stroke, 14), (x0 + 24, 14), (x0 + 24, 50)],
            [(x0, 14), (x0 + stroke, 14), (x0 + 12 + stroke / 2, 36), (x0 + 12 - stroke / 2, 36)],
            [(x0 + 24 - stroke, 14), (x0 + 24, 14), (x0 + 12 + stroke / 2, 36), (x0 + 12 - stroke / 2, 36)],
        ]
        for p in polys:
            d.polygon([(x * sx, y * sy) for x, y in p], fill=0)

    letter(7.0)
    letter(33.0)
    return np.asarray(im, dtype=np.uint8).copy()


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.uint8, copy=True)
    a.flags.writeable = False
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Payload:
    """What a watermark carries.

    Attributes
    ----------
    kind : {"text", "image", "bits"}
    bits : (n,) uint8
        The payload bits (read-only).
    shape : (int, int) or None
        ``(rows, cols)`` for images.
    text : str or None
        The message for text payloads.
    """

    kind: str
    bits: np.ndarray
    shape: tuple[int, int] | None = None
    text: str | None = None

    def __post_init__(self):
        if self.kind not in ("text", "image", "bits"):
            raise ValueError(f"payload kind must be 'text', 'image' or 'bits', got {self.kind!r}")
        b = as_bits(self.bits, "payload bits")
        if b.size == 0:
            raise ValueError("payload must have at least one bit")
        object.__setattr__(self, "bits", _readonly(b))
        if self.kind == "image":
            shape = _shape(self.shape)
            if shape[0] * shape[1] != b.size:
                raise ValueError(f"image payload of shape {shape} needs {shape[0] * shape[1]} bits, got {b.size}")
            object.__setattr__(self, "shape", shape)

    @property
    def n_bits(self) -> int:
        return int(self.bits.size)

    @classmethod
    def from_text(cls, text: str) -> Payload:
        return cls("text", text_to_bits(text), None, text)

    @classmethod
    def from_image(cls, path_or_array, *, size: int | tuple | None = None, threshold="otsu") -> Payload:
        bits, shape = image_to_bits(path_or_array, size=size, threshold=threshold)
        return cls("image", bits, shape)

    @classmethod
    def from_bits(cls, bits) -> Payload:
        """From a ``"0101..."`` string or a 0/1 array."""
        return cls("bits", parse_bits(bits) if isinstance(bits, str) else as_bits(bits))

    @classmethod
    def from_decoded(cls, description: dict, bits) -> Payload:
        """Rebuild an extracted payload from :meth:`describe` output and the decoded bits."""
        if not isinstance(description, dict) or "kind" not in description:
            raise ValueError("payload description must be a dict with a 'kind'")
        kind = description["kind"]
        b = as_bits(bits)
        n = description.get("n_bits", b.size)
        if n != b.size:
            raise ValueError(f"payload description says {n} bits, got {b.size}")
        if kind == "text":
            return cls("text", b, None, bits_to_text(b))
        if kind == "image":
            return cls("image", b, tuple(description.get("shape") or ()))
        return cls(kind, b)

    def to_image(self) -> np.ndarray:
        """The image payload as ``(rows, cols) uint8`` 0/255."""
        if self.kind != "image":
            raise ValueError(f"payload of kind {self.kind!r} is not an image")
        return bits_to_image(self.bits, self.shape)

    def bit_string(self) -> str:
        return "".join("1" if b else "0" for b in self.bits.tolist())

    def describe(self) -> dict:
        """Plain data for a record: kind, bit count, image shape. Never the content or a key."""
        out = {"kind": self.kind, "n_bits": self.n_bits}
        if self.kind == "image":
            out["shape"] = list(self.shape)
        return out
