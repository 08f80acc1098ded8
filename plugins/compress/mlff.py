"""The paper's MLFF network at run time: ONNX encoder/decoder pair run with onnxruntime only (no torch).

Network (paper section 2.2): 4 inputs (normalized x, y, z and the max face ratio), one hidden layer of
``k`` (3 or 4) logistic-sigmoid neurons, 3 linear outputs. The *encoder* maps the inputs to the ``k``
hidden activations (the codes that the ``.mmz`` file stores, quantized); the *decoder* maps codes back to
normalized coordinates. Both are ONNX files (``float32``), described by a JSON *model card* that names the
two files, their SHA-256, the hidden size and the training facts (see :mod:`meshmark.plugins.compress.train`).

Normalization (paper section 2.1): each axis is mapped to ``[-1, 1]`` by its bounding-box centre and half
extent (kept in the compressed file's header; an axis of zero extent uses half extent 1).

Loading checks (:func:`load_model`): the card's fields, the files' SHA-256 (catches truncation and swaps),
that onnxruntime can build a session, and that the graphs have the expected inputs and outputs:
encoder ``features [N, 4] -> codes [N, k]``, decoder ``codes [N, k] -> coordinates [N, 3]``, all
``float32`` and rank 2. Any failure raises :class:`ModelError` (a ``ValueError``) saying what was expected.
Sessions are cached per (path, size, mtime): the costly setup happens once per worker process.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from pathlib import Path

import numpy as np

__all__ = [
    "ModelError",
    "MLFFModel",
    "load_model",
    "DEFAULT_MODEL",
    "MODELS_DIR",
    "normalize_vertices",
    "denormalize_vertices",
    "features",
    "ENCODER_INPUT",
    "ENCODER_OUTPUT",
    "DECODER_INPUT",
    "DECODER_OUTPUT",
]

MODELS_DIR = Path(__file__).resolve().parent / "models"
DEFAULT_MODEL = MODELS_DIR / "mlff-h3.json"
ENCODER_INPUT, ENCODER_OUTPUT = "features", "codes"
DECODER_INPUT, DECODER_OUTPUT = "codes", "coordinates"
CARD_FORMAT = "meshmark-mlff"

_CACHE: dict[tuple, MLFFModel] = {}
_LOCK = threading.Lock()


class ModelError(ValueError):
    """A model card or ONNX file is missing, corrupt, or not the 4 -> k -> 3 network the compressor expects."""


def normalize_vertices(V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map each axis to ``[-1, 1]`` by its bounding box.

    Parameters
    ----------
    V : (n, 3) float64

    Returns
    -------
    Vn : (n, 3) float64
    center : (3,) float64
    half_extent : (3,) float64
        Positive (1.0 for an axis of zero extent).
    """
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise ValueError(f"expected (n, 3) vertices with n >= 1, got {V.shape}")
    lo, hi = V.min(axis=0), V.max(axis=0)
    center = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    half = np.where(half > 0, half, 1.0)
    return (V - center) / half, center, half


def denormalize_vertices(Vn: np.ndarray, center, half_extent) -> np.ndarray:
    """Inverse of :func:`normalize_vertices`."""
    return np.asarray(Vn, dtype=np.float64) * np.asarray(half_extent, float) + np.asarray(center, float)


def features(Vn: np.ndarray, face_ratio: float) -> np.ndarray:
    """The network's 4 inputs: normalized x, y, z and the max face ratio, ``(n, 4) float32``."""
    Vn = np.asarray(Vn, dtype=np.float32)
    out = np.empty((Vn.shape[0], 4), np.float32)
    out[:, :3] = Vn
    out[:, 3] = np.float32(face_ratio)
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _value_info(v) -> tuple[str, list, str]:
    return v.name, list(v.shape), v.type


def _check_io(session, role: str, path: Path, in_name: str, in_size: int, out_name: str, out_size: int):
    ins, outs = session.get_inputs(), session.get_outputs()
    if len(ins) != 1 or len(outs) != 1:
        raise ModelError(
            f"{role} ONNX {str(path)!r}: expected 1 input and 1 output, got "
            f"{[i.name for i in ins]} -> {[o.name for o in outs]}"
        )
    for what, v, name, size in (("input", ins[0], in_name, in_size), ("output", outs[0], out_name, out_size)):
        vname, shape, vtype = _value_info(v)
        if vname != name or len(shape) != 2 or shape[1] != size or vtype != "tensor(float)":
            raise ModelError(
                f"{role} ONNX {str(path)!r}: expected {what} {name!r} float32 [N, {size}], "
                f"got {vname!r} {vtype} {shape}"
            )


@dataclasses.dataclass(eq=False)
class MLFFModel:
    """A loaded encoder/decoder pair (use :func:`load_model`).

    Attributes
    ----------
    name : str
        Model id from the card (``"mlff-h3"``).
    hidden : int
        Number of hidden neurons ``k`` (the code length per vertex).
    sha256 : str
        SHA-256 over the encoder then decoder ONNX bytes: what a ``.mmz`` header records.
    card : dict
        The model card (training facts included).
    path : Path or None
        The card's path.
    """

    name: str
    hidden: int
    sha256: str
    card: dict = dataclasses.field(repr=False)
    path: Path | None = None
    _encoder: object = dataclasses.field(repr=False, default=None)
    _decoder: object = dataclasses.field(repr=False, default=None)

    @classmethod
    def from_files(cls, encoder: str | Path, decoder: str | Path, *, name: str = "custom", card: dict | None = None,
                   path: Path | None = None) -> MLFFModel:
        """Build sessions for an encoder/decoder ONNX pair and check their inputs and outputs."""
        import onnxruntime as ort

        encoder, decoder = Path(encoder), Path(decoder)
        sessions = []
        for role, p in (("encoder", encoder), ("decoder", decoder)):
            if not p.is_file():
                raise ModelError(f"{role} ONNX file not found: {str(p)!r}")
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = 1
            opts.inter_op_num_threads = 1
            opts.log_severity_level = 3
            try:
                sessions.append(ort.InferenceSession(str(p), sess_options=opts, providers=["CPUExecutionProvider"]))
            except Exception as exc:  # onnxruntime raises its own exception types for bad protobufs
                raise ModelError(f"{role} {str(p)!r} is not a loadable ONNX model: {exc}") from exc
        enc, dec = sessions
        out_shape = enc.get_outputs()[0].shape if len(enc.get_outputs()) == 1 else [None, None]
        k = out_shape[1] if len(out_shape) == 2 else None
        if not isinstance(k, int) or not (1 <= k <= 16):
            raise ModelError(f"encoder {str(encoder)!r}: expected output codes [N, k] with a fixed k, got {out_shape}")
        _check_io(enc, "encoder", encoder, ENCODER_INPUT, 4, ENCODER_OUTPUT, k)
        _check_io(dec, "decoder", decoder, DECODER_INPUT, k, DECODER_OUTPUT, 3)
        digest = hashlib.sha256(encoder.read_bytes() + decoder.read_bytes()).hexdigest()
        if card is not None and int(card.get("hidden", k)) != k:
            raise ModelError(f"model card says hidden={card.get('hidden')}, the encoder outputs {k} codes")
        return cls(name=name, hidden=k, sha256=digest, card=card or {}, path=path, _encoder=enc, _decoder=dec)

    def encode(self, feats: np.ndarray) -> np.ndarray:
        """Hidden codes of ``(n, 4)`` features, ``(n, k) float64`` in (0, 1)."""
        feats = np.ascontiguousarray(feats, dtype=np.float32)
        if feats.ndim != 2 or feats.shape[1] != 4:
            raise ValueError(f"expected (n, 4) features, got {feats.shape}")
        if feats.shape[0] == 0:
            return np.zeros((0, self.hidden))
        return self._encoder.run(None, {ENCODER_INPUT: feats})[0].astype(np.float64)

    def decode(self, codes: np.ndarray) -> np.ndarray:
        """Normalized coordinates of ``(n, k)`` codes, ``(n, 3) float64``."""
        codes = np.ascontiguousarray(codes, dtype=np.float32)
        if codes.ndim != 2 or codes.shape[1] != self.hidden:
            raise ValueError(f"expected (n, {self.hidden}) codes, got {codes.shape}")
        if codes.shape[0] == 0:
            return np.zeros((0, 3))
        return self._decoder.run(None, {DECODER_INPUT: codes})[0].astype(np.float64)


def _read_card(path: Path) -> dict:
    try:
        card = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"model card {str(path)!r} is not readable JSON: {exc}") from exc
    if not isinstance(card, dict) or card.get("format") != CARD_FORMAT:
        raise ModelError(f"model card {str(path)!r}: expected a JSON object with format {CARD_FORMAT!r}")
    for key, typ in (("name", str), ("hidden", int), ("encoder", str), ("decoder", str), ("sha256", dict)):
        if not isinstance(card.get(key), typ):
            raise ModelError(f"model card {str(path)!r}: expected field {key!r} of type {typ.__name__}")
    return card


def load_model(path: str | Path | None = None) -> MLFFModel:
    """Load (once per process) the MLFF encoder/decoder described by a model card.

    Parameters
    ----------
    path : str or Path, optional
        A model card (``.json``) or a folder holding exactly one; default the shipped
        ``plugins/compress/models/mlff-h3.json``.

    Returns
    -------
    MLFFModel

    Raises
    ------
    ModelError
        Missing card or files, checksum mismatch, unloadable ONNX, or inputs/outputs other than
        ``features [N, 4] -> codes [N, k]`` and ``codes [N, k] -> coordinates [N, 3]``.
    """
    p = Path(path) if path is not None else DEFAULT_MODEL
    if p.is_dir():
        cards = sorted(p.glob("*.json"))
        if len(cards) != 1:
            raise ModelError(f"expected one model card (*.json) in {str(p)!r}, found {len(cards)}")
        p = cards[0]
    if not p.is_file():
        raise ModelError(f"model card not found: {str(p)!r}")
    p = p.resolve()
    stat = p.stat()
    card = _read_card(p)
    files = {role: (p.parent / card[role]) for role in ("encoder", "decoder")}
    key = (str(p), stat.st_size, stat.st_mtime_ns) + tuple(
        (f.stat().st_size, f.stat().st_mtime_ns) if f.is_file() else (-1, -1) for f in files.values()
    )
    with _LOCK:
        cached = _CACHE.get(key)
    if cached is not None:
        return cached
    for role, f in files.items():
        if not f.is_file():
            raise ModelError(f"model card {str(p)!r}: {role} file {str(f)!r} not found")
        want = card["sha256"].get(role)
        got = _sha256(f)
        if want != got:
            raise ModelError(
                f"{role} {str(f)!r}: SHA-256 {got[:16]}... does not match the card's {str(want)[:16]}... "
                "(truncated, corrupt or replaced file)"
            )
    model = MLFFModel.from_files(files["encoder"], files["decoder"], name=card["name"], card=card, path=p)
    with _LOCK:
        _CACHE[key] = model
    return model
