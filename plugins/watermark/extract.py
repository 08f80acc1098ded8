"""Extraction: registered suspect -> closest-point reading -> analysis -> keyed correlation -> bits.

Non-blind, as in the paper: the record holds the reference. The suspect's connectivity is never
used (it is read by closest points at the reference samples), so re-meshed, simplified or
subdivided copies read like the original. Samples with no suspect surface nearby are erasures.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from meshmark.plugins.watermark import ecc, keys, spread
from meshmark.plugins.watermark.channel import measure_normal_displacement, smoothed_hosts
from meshmark.plugins.watermark.detect import DEFAULT_THRESHOLD, correlation_statistic
from meshmark.plugins.watermark.embed import WatermarkRecord, transform_from_description
from meshmark.plugins.watermark.payload import Payload
from meshmark.plugins.watermark.record import WrongKeyError

__all__ = ["Extraction", "Reading", "extract_marks", "read_suspect", "decode_reading", "check_key", "RegistrationRefused"]


class RegistrationRefused(ValueError):
    """The suspect could not be registered to the reference: decoding would give random bits."""


@dataclasses.dataclass(eq=False)
class Extraction:
    """What extraction found.

    Attributes
    ----------
    decoded : bool
        False when extraction refused to decode (registration did not converge).
    detected : bool
        The verdict: the mark of this key is present (``p_value < threshold``).
    p_value, log10_p, z : float
        Detection statistic and its false-alarm probability.
    bits_out : (n,) int8
        Decoded payload bits (-1 where not decoded).
    bits_in : (n,) uint8 or None
        The embedded payload when known (pipelines pass it on to compute the BER).
    channel_ber : float or None
        Raw channel bit error rate before decoding (when bits_in is known).
    """

    decoded: bool
    detected: bool
    p_value: float
    log10_p: float
    z: float
    bits_out: np.ndarray
    payload: Payload | None
    crc_ok: bool | None
    registration: dict
    erased_fraction: float
    seconds: float
    reason: str = ""
    bits_in: np.ndarray | None = None
    channel_ber: float | None = None
    threshold: float = DEFAULT_THRESHOLD

    @property
    def message(self) -> str | None:
        return self.payload.text if self.payload is not None and self.payload.kind == "text" else None

    def bit_string(self) -> str:
        return "".join("1" if b == 1 else "0" if b == 0 else "?" for b in self.bits_out.tolist())

    def summary(self) -> dict:
        """Plain data (the CLI's JSON)."""
        reg = {k: self.registration.get(k) for k in ("kind", "residual_rel", "converged") if k in self.registration}
        out = {
            "decoded": self.decoded,
            "detected": self.detected,
            "p_value": self.p_value,
            "log10_p": self.log10_p,
            "z": self.z,
            "threshold": self.threshold,
            "bits": self.bit_string(),
            "message": self.message,
            "crc_ok": self.crc_ok,
            "registration": reg,
            "erased_fraction": self.erased_fraction,
            "seconds": self.seconds,
        }
        if self.reason:
            out["reason"] = self.reason
        if self.bits_in is not None and self.decoded:
            errors = int(np.sum(self.bits_out != self.bits_in.astype(np.int8)))
            out.update(bit_errors=errors, ber=errors / max(1, self.bits_in.size), channel_ber=self.channel_ber)
        return out


def check_key(record: WatermarkRecord, key) -> bool:
    """Does *key* match the record's key check (a salted HMAC; the key itself is never stored)?"""
    return keys.verify_key(key, record.salt, record.header["key_check"])


def _refused(record: WatermarkRecord, registration: dict, reason: str, t0: float, bits_in, threshold) -> Extraction:
    n = int(record.header["payload"]["n_bits"])
    return Extraction(False, False, 1.0, 0.0, 0.0, np.full(n, -1, dtype=np.int8), None, None, registration, 1.0,
                      time.perf_counter() - t0, reason, bits_in, None, threshold)


@dataclasses.dataclass(eq=False)
class Reading:
    """What a suspect shows at the reference samples, before any key is used.

    ``field`` is the normal displacement per sample against the best-matching host (0 at
    erasures); ``points`` the closest suspect points (for the ``paper`` embedder).
    """

    field: np.ndarray
    valid: np.ndarray
    points: np.ndarray
    host_steps: int
    erased_fraction: float


def read_suspect(V: np.ndarray, F: np.ndarray, record: WatermarkRecord, *, erasure_rel: float = 5e-3,
                 clip_rel: float = 5e-3, host_search: bool = True) -> Reading:
    """Closest-point reading of a registered suspect at the record's samples (key-independent)."""
    h, a = record.header, record.arrays
    diag = float(h["bbox_diagonal"])
    P = record.sample_points()
    normals = np.asarray(a["normals"])
    m, valid, C = measure_normal_displacement(P, normals, V, F, max_distance=erasure_rel * diag)
    valid &= record.sample_contained()
    m[~valid] = 0.0
    host_steps = 0
    if host_search and valid.any():
        Vr, Fr = np.asarray(a["V"]), np.asarray(a["F"])
        corners, bary = Fr[np.asarray(a["sample_face"])], np.asarray(a["sample_bary"])
        best = None
        for k, Vk in smoothed_hosts(Vr, Fr):
            Pk = P if k == 0 else np.einsum("ij,ijk->ik", bary, Vk[corners])
            mk = np.einsum("ij,ij->i", C - Pk, normals)
            energy = float(np.mean(np.clip(mk[valid], -clip_rel * diag, clip_rel * diag) ** 2))
            if best is None or energy < best[0]:
                best = (energy, k, mk)
        _, host_steps, m = best
        m = np.where(valid, m, 0.0)
    np.clip(m, -clip_rel * diag, clip_rel * diag, out=m)
    return Reading(m, valid, C, int(host_steps), float(1.0 - valid.mean()))


def decode_reading(reading: Reading, record: WatermarkRecord, key, *, bits_in=None, transform=None):
    """The keyed part of extraction: correlate, detect, decode. Returns ``(detection, bits, crc_ok, soft)``."""
    h, a = record.header, record.arrays
    if transform is None:
        transform = transform_from_description(h["transform"], h["sampling"]["base"], int(h["sampling"]["level"]))
    code = ecc.code_from_description(h["code"])
    carriers = np.asarray(a["carriers"])
    if h["embedder"] == "spread":
        plan = spread.CarrierPlan(carriers, np.asarray(a["amplitude"]), np.asarray(a["weight"]), h["bands"])
        layout = spread.chip_layout(key, record.salt, plan.size, int(h["n_channel"]), float(h["pilot_fraction"]))
        values = spread.chip_values(transform, plan, reading.field)
        weights = spread.combining_weights(values, plan, spread.band_index(plan))
        pilot = layout.pilot
        det = correlation_statistic(layout.signs[pilot], values[pilot], weights[pilot])
        soft = spread.soft_bits(values, plan, layout, weights)
    elif h["embedder"] == "paper":
        P = record.sample_points()
        ref = transform.analyze(P)
        sus = transform.analyze(np.where(reading.valid[:, None], reading.points, P))
        direction = ref[carriers] / np.maximum(np.linalg.norm(ref[carriers], axis=1, keepdims=True), 1e-300)
        proj = np.einsum("ij,ij->i", sus[carriers] - ref[carriers], direction)
        slot = np.asarray(a["slot"])
        soft = np.bincount(slot, weights=proj * np.asarray(a["weight"]), minlength=code.n_coded)
        expected = bits_in if bits_in is not None else (soft < 0).astype(np.uint8)
        signs = 1.0 - 2.0 * np.asarray(expected)[slot].astype(np.float64)
        det = correlation_statistic(signs, proj, np.asarray(a["weight"]))
    else:
        raise ValueError(f"record names an unknown embedder {h['embedder']!r}")
    bits, crc_ok = code.decode(soft)
    return det, bits, crc_ok, soft, code


def combined_p_value(det, crc_ok: bool | None, crc_width: int) -> tuple[float, float]:
    """The detection p-value: the pilot correlation's, times ``2**-crc_width`` when the CRC holds.

    The pilot chips and the payload chips are disjoint with independent keyed signs, so under the
    null hypothesis (no mark of this key) the pilot statistic and the event "the decoded payload
    passes its CRC" (chance ``2**-crc_width`` for an unmarked reading) are independent; their joint
    probability is the product. (For products below ``2**-crc_width`` the reported value may be
    up to twice optimistic; the default threshold 1e-6 sits there, so its false-alarm rate is
    at most 2e-6.)
    """
    log10_p = float(det.log10_p)
    if crc_ok and crc_width:
        log10_p -= crc_width * math.log10(2.0)
    return float(10.0 ** log10_p) if log10_p > -300 else 0.0, log10_p


def extract_marks(
    V: np.ndarray,
    F: np.ndarray,
    record: WatermarkRecord,
    key,
    *,
    registration: dict | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    erasure_rel: float = 5e-3,
    clip_rel: float = 5e-3,
    verify_key: bool = True,
    bits_in=None,
    host_search: bool = True,
) -> Extraction:
    """Read the mark of *key* from a suspect mesh already registered into the reference frame.

    Parameters
    ----------
    V, F : the registered suspect (any connectivity).
    record : WatermarkRecord
    key : str
    registration : dict, optional
        ``{kind, residual_rel, converged, ...}`` from the registration stage; a suspect whose
        registration did not converge is not decoded.
    threshold : float
        Detection threshold on the p-value.
    erasure_rel : float
        Samples farther than this (× bbox diagonal) from the suspect surface are erasures.
    clip_rel : float
        Readings are clipped to ± this (× diagonal): large local deformations are noise.
    verify_key : bool
        Refuse a key that does not match the record (:class:`WrongKeyError`); the false-alarm
        experiments turn this off to measure the statistic under wrong keys.
    bits_in : array, optional
        The embedded payload, when known, for BER reporting.
    host_search : bool
        Also read the mark against smoothed copies of the reference and keep the one that
        explains the suspect best (least residual energy): smoothing attacks move the surface
        far more than the mark, and a matching host removes that interference. The choice looks
        only at energies, never at the keyed signs, so the p-value stays calibrated.

    Raises
    ------
    WrongKeyError
        When *verify_key* and the key does not match.
    """
    t0 = time.perf_counter()
    registration = dict(registration or {})
    bits_in = None if bits_in is None else np.asarray(bits_in, dtype=np.uint8)
    if verify_key and not check_key(record, key):
        raise WrongKeyError("wrong key: this key does not match the record's key check")
    if registration and not registration.get("converged", True):
        return _refused(record, registration, f"registration did not converge (residual "
                        f"{registration.get('residual_rel', float('nan')):.3g} of the diagonal); refusing to decode",
                        t0, bits_in, threshold)
    reading = read_suspect(V, F, record, erasure_rel=erasure_rel, clip_rel=clip_rel, host_search=host_search)
    det, bits, crc_ok, soft, code = decode_reading(reading, record, key, bits_in=bits_in)
    channel_ber = None
    if bits_in is not None:
        channel_ber = float(np.mean((soft < 0).astype(np.uint8) != code.encode(bits_in)))
    payload = Payload.from_decoded(record.header["payload"], bits)
    registration["host_smoothing_steps"] = reading.host_steps
    p_value, log10_p = combined_p_value(det, crc_ok, int(code.crc_width))
    return Extraction(True, bool(p_value < threshold), p_value, log10_p, float(det.z),
                      bits.astype(np.int8), payload, crc_ok, registration, reading.erased_fraction,
                      time.perf_counter() - t0, "", bits_in, channel_ber, threshold)
