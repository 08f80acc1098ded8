"""Embedding: payload -> channel bits -> keyed chips -> normal field -> marked vertices + record.

Plain functions on arrays; :mod:`meshmark.plugins.watermark.stages` wraps them. Two embedders share the
record and the extraction path:

``spread`` (default)
    :mod:`meshmark.plugins.watermark.spread`: CRC + convolutional code, keyed interleaving and spreading
    over the carriers chosen by measured round-trip gain, modulation along the surface normal,
    strength set by a target RMS distortion relative to the bounding-box diagonal.
``paper``
    The paper's rule (eq. 3.13) ``γ' = γ + g_j F(γ) w`` on the geometry coefficients, with
    ``F = (1/j)·sqrt(|γ|)`` on detail bands and ``log(1 + |γ| / s)`` on the approximation band
    (eq. 3.14; ``s`` the band's median magnitude so the log is positive), applied along the
    coefficient vector's own direction (our reading of F on vector coefficients: it scales the
    magnitude), ``w = ±1`` the payload bits repeated over the coefficients by a keyed interleaving.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time

import numpy as np
from meshmark.plugins.mesh import Mesh, bounding_box_diagonal
from meshmark.plugins.sample.sampling import SphericalSampling
from meshmark.plugins.watermark import ecc, keys, spread
from meshmark.plugins.watermark.channel import Channel
from meshmark.plugins.watermark.payload import Payload

from meshmark import flow

__all__ = ["WatermarkRecord", "Marked", "EmbedSettings", "embed_spread", "embed_paper", "capacity",
           "transform_description", "transform_from_description", "RECORD_KIND"]

RECORD_KIND = "meshmark-watermark"


@dataclasses.dataclass(eq=False)
class WatermarkRecord:
    """Everything extraction needs (never the key): a JSON-able header and numeric arrays.

    Arrays: ``V``, ``F`` (the prepared reference mesh), ``sample_face``, ``sample_bary`` (where
    each sphere sample sits on the reference surface), ``normals`` (unit normals there),
    ``carriers`` / ``amplitude`` / ``weight`` (the carrier plan), ``sample_contained`` (0 for
    samples of a folded map that no triangle contains: erasures; absent in older records).
    """

    header: dict
    arrays: dict

    @property
    def reference(self) -> Mesh:
        """The prepared reference mesh (the registration target)."""
        return Mesh(np.array(self.arrays["V"]), np.array(self.arrays["F"], dtype=np.int64),
                    name=self.header.get("name", "reference"))

    @property
    def salt(self) -> bytes:
        return bytes.fromhex(self.header["salt"])

    def sample_contained(self) -> np.ndarray:
        """``(N,) bool``: False for the samples extraction treats as erasures."""
        if "sample_contained" in self.arrays:
            return np.asarray(self.arrays["sample_contained"]).astype(bool)
        return np.ones(np.asarray(self.arrays["sample_face"]).shape[0], dtype=bool)

    def sample_points(self) -> np.ndarray:
        V, F = self.arrays["V"], self.arrays["F"]
        return np.einsum("ij,ijk->ik", self.arrays["sample_bary"], V[F[self.arrays["sample_face"]]])


@dataclasses.dataclass(eq=False)
class Marked:
    """The output of embedding: the marked mesh (input order and connectivity) and its record."""

    mesh: Mesh
    record: WatermarkRecord
    payload: Payload
    report: dict
    displacement: np.ndarray  # (n_input, 3)


@dataclasses.dataclass(frozen=True)
class EmbedSettings:
    target_rms: float = 3.0e-4
    ecc: str = "auto"
    pilot_fraction: float = 0.125
    min_gain: float = 0.15
    min_gain_floor: float = 0.05
    min_chips: int = 8
    refine: int = 6
    force: bool = False


def transform_description(transform) -> dict:
    if getattr(transform, "name", "") == "spherical-harmonics":
        return {"kind": "spherical-harmonics", "l_max": int(transform.l_max)}
    return {"kind": "wavelet", "scheme": transform.name, "levels": int(transform.levels)}


def transform_from_description(desc: dict, base: str, level: int):
    from meshmark.plugins.sphere.hierarchy import subdivided_sphere
    from meshmark.plugins.wavelet import SphericalHarmonics, spherical_wavelet

    H = subdivided_sphere(base, level)
    if desc.get("kind") == "spherical-harmonics":
        return SphericalHarmonics(H.vertices, int(desc["l_max"]), H.dual_areas())
    if desc.get("kind") == "wavelet":
        return spherical_wavelet(desc["scheme"], H, int(desc["levels"]))
    raise ValueError(f"record names an unknown transform {desc!r}")


def mesh_salt(V: np.ndarray, F: np.ndarray) -> bytes:
    """Public per-mesh salt: key-derived layouts differ between meshes, deterministically."""
    h = hashlib.sha256(b"meshmark-salt-v1")
    h.update(np.ascontiguousarray(V, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(F, dtype="<i8").tobytes())
    return h.digest()[:16]


def plan_for_payload(transform, channel: Channel, settings: EmbedSettings, n_bits: int) -> spread.CarrierPlan:
    """The carrier plan for a payload of ``n_bits``: the bands of round-trip gain >= ``min_gain``
    when they hold it (with error correction unless ``ecc="none"``), else down to ``min_gain_floor``.

    Chips on weak bands return little of their energy and dilute what the strong ones get: on the
    horse (48k vertices, 164k samples) the finest band's gain is 0.08, and leaving it out of a
    256-bit mark raised the unattacked detection from log10 p = -62 to -376 and after 30
    smoothing steps from -10 to -42. They are used only when the payload needs the capacity.
    """
    gains = spread.band_gains(transform, channel)
    floor = min(settings.min_gain_floor, settings.min_gain)
    try:
        plan = spread.plan_carriers(transform, channel, min_gain=settings.min_gain, gains=gains)
    except ValueError:
        if floor >= settings.min_gain:
            raise
    else:
        cap = capacity(plan, settings)
        if floor >= settings.min_gain or n_bits <= cap["payload_bits_uncoded" if settings.ecc == "none"
                                                       else "payload_bits_coded"]:
            return plan
    return spread.plan_carriers(transform, channel, min_gain=floor, gains=gains)


def capacity(plan: spread.CarrierPlan, settings: EmbedSettings) -> dict:
    """Channel bits and payload bits this carrier plan holds at ``settings.min_chips`` chips per bit."""
    data_chips = plan.size - max(1, int(round(settings.pilot_fraction * plan.size)))
    channel_bits = data_chips // settings.min_chips
    coded = max(0, channel_bits // 2 - 16 - ecc.TAIL_BITS)
    return {"carriers": plan.size, "channel_bits": int(channel_bits),
            "payload_bits_coded": int(coded), "payload_bits_uncoded": int(channel_bits)}


class CapacityExceeded(ValueError):
    """A payload larger than the mesh can carry at the asked distortion."""


def _sampling_arrays(sampling: SphericalSampling) -> dict:
    return {
        "V": np.ascontiguousarray(sampling.V, dtype="<f8"),
        "F": np.ascontiguousarray(sampling.F, dtype="<i8"),
        "sample_face": np.ascontiguousarray(sampling.face, dtype="<i8"),
        "sample_bary": np.ascontiguousarray(sampling.bary, dtype="<f8"),
        "normals": np.ascontiguousarray(sampling.normals, dtype="<f8"),
        "sample_contained": np.ascontiguousarray(sampling.contained, dtype="u1"),
    }


def _base_header(sampling: SphericalSampling, transform, settings: EmbedSettings, payload: Payload, salt: bytes,
                 embedder: str, key) -> dict:
    return {
        "kind": RECORD_KIND,
        "meshmark": flow.__version__,
        "key_check": keys.key_check(key, salt),
        "embedder": embedder,
        "name": sampling.name,
        "salt": salt.hex(),
        "sampling": {"base": sampling.base, "level": int(sampling.level), "n_samples": int(sampling.n_samples)},
        "transform": transform_description(transform),
        "payload": payload.describe(),
        "target_rms": float(settings.target_rms),
        "bbox_diagonal": bounding_box_diagonal(sampling.V),
    }


def embed_spread(sampling: SphericalSampling, transform, payload: Payload, key, settings: EmbedSettings = EmbedSettings(),
                 *, planned: tuple[Channel, spread.CarrierPlan] | None = None):
    """Spread-spectrum embedding on a sampled, parameterized (prepared) mesh.

    ``planned``: the :class:`Channel` of ``sampling`` and its carrier plan (:func:`plan_for_payload`)
    when the caller already has them (the stage sizes a logo to the capacity first).

    Returns
    -------
    displacement : (n, 3) float
        Displacement of the prepared mesh's vertices.
    record : WatermarkRecord
    report : dict
        ``payload_bits``, ``capacity_bits``, ``channel_bits``, ``carriers``, ``code``, ``rms_rel``,
        ``bands`` (gain per band), ``seconds``.
    """
    t0 = time.perf_counter()
    if not settings.target_rms > 0:
        raise ValueError(f"target_rms must be > 0, got {settings.target_rms!r}")
    if planned is None:
        channel = Channel.from_sampling(sampling)
        plan = plan_for_payload(transform, channel, settings, payload.n_bits)
    else:
        channel, plan = planned
    cap = capacity(plan, settings)
    try:
        code = ecc.make_code(settings.ecc if settings.ecc != "conv+rep" else "conv+rep", payload.n_bits,
                             capacity_chips=cap["channel_bits"] * settings.min_chips, chips_per_bit=settings.min_chips,
                             slots=cap["channel_bits"] if settings.ecc in ("auto", "conv+rep") else None)
    except ecc.CapacityError as exc:
        if not settings.force:
            raise CapacityExceeded(
                f"payload of {payload.n_bits} bits exceeds the capacity of this mesh ({sampling.V.shape[0]} vertices): "
                f"it carries {cap['payload_bits_coded']} "
                f"payload bits with error correction or {cap['payload_bits_uncoded']} without "
                f"({plan.size} carriers, {settings.min_chips} chips per bit); use a smaller payload, "
                f"--ecc none, or force"
            ) from exc
        code = ecc.Code("none", payload.n_bits, 0, payload.n_bits)
    salt = mesh_salt(sampling.V, sampling.F)
    n_channel = code.n_coded
    if plan.size - max(1, int(round(settings.pilot_fraction * plan.size))) < n_channel:
        raise CapacityExceeded(f"{n_channel} channel bits need more than the {plan.size} carriers of this mesh")
    layout = spread.chip_layout(key, salt, plan.size, n_channel, settings.pilot_fraction)
    bits = code.encode(payload.bits)
    field = spread.synthesize_field(transform, plan, layout, bits)
    if settings.refine:
        field = spread.refine_field(transform, channel, plan, layout, bits, field, iterations=settings.refine)
    disp = channel.displacement(field)
    rms = channel.rms(disp)
    scale = settings.target_rms * channel.diagonal / max(rms, 1e-300)
    disp *= scale
    header = _base_header(sampling, transform, settings, payload, salt, "spread", key)
    header.update(code=code.describe(), pilot_fraction=float(settings.pilot_fraction), n_channel=int(n_channel),
                  carriers=int(plan.size), bands=plan.bands, chip_scale=float(scale))
    arrays = _sampling_arrays(sampling)
    arrays.update(carriers=plan.index.astype("<i8"), amplitude=plan.amplitude.astype("<f8"),
                  weight=plan.weight.astype("<f8"))
    report = {
        "embedder": "spread",
        "payload_bits": payload.n_bits,
        "capacity_bits": cap["payload_bits_coded"] if code.kind != "none" else cap["payload_bits_uncoded"],
        "capacity": cap,
        "channel_bits": int(n_channel),
        "carriers": int(plan.size),
        "code": code.kind,
        "rms_rel": float(channel.rms(disp) / channel.diagonal),
        "bands": plan.bands,
        "seconds": time.perf_counter() - t0,
    }
    return disp, WatermarkRecord(header, arrays), report


def _paper_F(magnitude: np.ndarray, kind: str, j: int) -> np.ndarray:
    if kind == "approximation":
        s = np.median(magnitude[magnitude > 0]) if np.any(magnitude > 0) else 1.0
        return np.log1p(magnitude / s)
    return np.sqrt(magnitude) / j


def embed_paper(sampling: SphericalSampling, transform, payload: Payload, key, settings: EmbedSettings = EmbedSettings()):
    """The paper's rule (eq. 3.13/3.14) on the geometry coefficients; same outputs as :func:`embed_spread`."""
    t0 = time.perf_counter()
    channel = Channel.from_sampling(sampling)
    coeffs = transform.analyze(sampling.P)
    salt = mesh_salt(sampling.V, sampling.F)
    bands = [b for b in transform.bands]
    details = sorted({b.level for b in bands if b.kind == "detail"}, reverse=True)
    index, weight = [], []
    for b in bands:
        rows = np.arange(b.index.start, b.index.stop)
        mag = np.linalg.norm(coeffs[rows], axis=1)
        j = 1 + details.index(b.level) if b.kind == "detail" else 1
        index.append(rows)
        weight.append(_paper_F(mag, b.kind, j))
    index = np.concatenate(index)
    weight = np.concatenate(weight)
    keep = weight > 0
    index, weight = index[keep], weight[keep]
    if index.size < payload.n_bits:
        raise CapacityExceeded(f"payload of {payload.n_bits} bits exceeds the {index.size} coefficients")
    slot = np.arange(index.size) % payload.n_bits
    slot = slot[keys.keyed_permutation(key, "interleave", index.size, salt=salt)]
    w = 1.0 - 2.0 * payload.bits[slot].astype(np.float64)
    direction = coeffs[index] / np.maximum(np.linalg.norm(coeffs[index], axis=1, keepdims=True), 1e-300)
    delta = np.zeros_like(coeffs)
    delta[index] = (weight * w)[:, None] * direction
    field_xyz = transform.synthesize(delta)  # displacement of the samples (N, 3)
    disp = channel.to_vertices @ field_xyz
    scale = settings.target_rms * channel.diagonal / max(channel.rms(disp), 1e-300)
    disp *= scale
    header = _base_header(sampling, transform, settings, payload, salt, "paper", key)
    header.update(code={"kind": "none", "n_payload": payload.n_bits, "crc_width": 0, "n_coded": payload.n_bits},
                  g=float(scale), carriers=int(index.size))
    arrays = _sampling_arrays(sampling)
    arrays.update(carriers=index.astype("<i8"), weight=weight.astype("<f8"), slot=slot.astype("<i8"))
    report = {"embedder": "paper", "payload_bits": payload.n_bits, "capacity_bits": int(index.size),
              "channel_bits": payload.n_bits, "carriers": int(index.size), "code": "none",
              "rms_rel": float(channel.rms(disp) / channel.diagonal), "seconds": time.perf_counter() - t0}
    return disp, WatermarkRecord(header, arrays), report
