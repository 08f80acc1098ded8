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
from meshmark.plugins.watermark import ecc, hosts, keys, spread
from meshmark.plugins.watermark.channel import SuspectSurface, measure_normal_displacement
from meshmark.plugins.watermark.detect import DEFAULT_THRESHOLD, correlation_statistic
from meshmark.plugins.watermark.embed import WatermarkRecord, transform_for_record
from meshmark.plugins.watermark.payload import Payload
from meshmark.plugins.watermark.record import WrongKeyError

__all__ = ["Extraction", "Reading", "extract_marks", "read_suspect", "decode_reading", "null_trial_key", "check_key", "RegistrationRefused"]


#: samples the pose is refitted on when a smoothed host is matched (all of them on smaller meshes)
HOST_FIT_SAMPLES = 12000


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
        The decoder's payload bits, verified or not (-1 where not decoded); see
        :attr:`payload_readable` before trusting them.
    payload : Payload or None
        The payload rebuilt from ``bits_out`` (its text may be garbled when not readable: use
        :attr:`message`, which is None then).
    crc_ok : bool or None
        The CRC verdict; None when the code has no CRC.
    bits_in : (n,) uint8 or None
        The embedded payload when known (pipelines pass it on to compute the BER).
    channel_ber : float or None
        Raw channel bit error rate before decoding (when bits_in is known).
    layers : list of dict
        :func:`decode_layers`: the full payload, then the short layer of a layered record
        (``{"bits", "decoded", "id"}``); see :meth:`layer_summary`.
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
    layers: list = dataclasses.field(default_factory=list)

    @property
    def payload_readable(self) -> bool:
        """Whether the decoded payload is the embedded one: the mark is detected and its CRC holds."""
        return bool(self.decoded and self.detected and self.crc_ok is True and self.payload is not None)

    @property
    def payload_reason(self) -> str:
        """Why the payload is not readable ("" when it is)."""
        if self.payload_readable:
            return ""
        if not self.decoded:
            return f"not decoded: {self.reason}" if self.reason else "not decoded"
        if not self.detected:
            return f"the mark of this key is not detected (p = {self.p_value:.3g} >= threshold {self.threshold:g})"
        if self.crc_ok is False:
            return ("detected, payload unreadable: the decoded payload fails its CRC (too damaged to decode); "
                    "the mark's presence is still proven by the p-value")
        return ("detected, payload unverifiable: this record's code has no CRC (embedded with --ecc none or the "
                "paper embedder), so a garbled payload cannot be told from the real one; raw bits in 'bits'")

    @property
    def message(self) -> str | None:
        """The text message, only when :attr:`payload_readable` (never a garbled text shown as found)."""
        if self.payload_readable and self.payload.kind == "text":
            return self.payload.text
        return None

    def layer_summary(self) -> list:
        """``[{"bits", "decoded"}, ...]``: the full payload (decoded = :attr:`payload_readable`),
        then each short layer (decoded when its CRC holds and its identifier is the record's,
        with ``"id"`` the identifier read, hex, or None)."""
        n = self.layers[0]["bits"] if self.layers else int(self.bits_out.size)
        short = [{"bits": x["bits"], "decoded": bool(x["decoded"] and self.decoded), "id": x.get("id")}
                 for x in self.layers[1:]]
        return [{"bits": n, "decoded": self.payload_readable}, *short]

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
            "payload_readable": self.payload_readable,
            "layers": self.layer_summary(),
            "crc_ok": self.crc_ok,
            "registration": reg,
            "erased_fraction": self.erased_fraction,
            "seconds": self.seconds,
        }
        if self.reason:
            out["reason"] = self.reason
        if not self.payload_readable:
            out["payload_reason"] = self.payload_reason
        if self.bits_in is not None and self.decoded:
            errors = int(np.sum(self.bits_out != self.bits_in.astype(np.int8)))
            out.update(bit_errors=errors, ber=errors / max(1, self.bits_in.size), channel_ber=self.channel_ber)
        return out


def check_key(record: WatermarkRecord, key) -> bool:
    """Does *key* match the record's key check (a salted HMAC; the key itself is never stored)?"""
    return keys.verify_key(record.stretched_key(key), record.salt, record.header["key_check"])


def _refused(record: WatermarkRecord, registration: dict, reason: str, t0: float, bits_in, threshold) -> Extraction:
    n = int(record.header["payload"]["n_bits"])
    return Extraction(False, False, 1.0, 0.0, 0.0, np.full(n, -1, dtype=np.int8), None, None, registration, 1.0,
                      time.perf_counter() - t0, reason, bits_in, None, threshold)


@dataclasses.dataclass(eq=False)
class Reading:
    """What a suspect shows at the reference samples, before any key is used.

    ``field`` is the normal displacement per sample against the best-matching host (0 at
    erasures); ``points`` the closest suspect points (for the ``paper`` embedder); ``host_steps``
    the smoothing steps of that host (:mod:`meshmark.plugins.watermark.hosts`); ``predictors``
    ``(N, q)`` the fields regressed out of each band before correlating (None: nothing to remove).
    """

    field: np.ndarray
    valid: np.ndarray
    points: np.ndarray
    host_steps: int
    erased_fraction: float
    cache: dict = dataclasses.field(default_factory=dict, repr=False)  # key-independent measurements
    predictors: np.ndarray | None = None
    host_family: str = "laplacian"


def read_suspect(V: np.ndarray, F: np.ndarray, record: WatermarkRecord, *, erasure_rel: float = 5e-3,
                 clip_rel: float = 5e-3, host_search: bool = True, pose_model: str = "similarity") -> Reading:
    """Closest-point reading of a registered suspect at the record's samples (key-independent).

    With *host_search*, a suspect a smoothed copy of the reference explains better than the
    reference itself is read again against that copy, after re-fitting its pose (*pose_model*, the
    registration's kind) to it, with the smoothing and pose fields as predictors to regress out
    (:mod:`meshmark.plugins.watermark.hosts`; spread records on the sphere only: the ``paper``
    embedder compares the suspect's points with the reference's, and the spectral domain's carriers
    are the smooth fields the refit and the regression remove; these read against the best
    Laplacian host as it is).
    """
    h, a = record.header, record.arrays
    diag = float(h["bbox_diagonal"])
    clip = clip_rel * diag
    P = record.sample_points()
    normals = np.asarray(a["normals"])
    contained = record.sample_contained()
    m, valid, C = measure_normal_displacement(P, normals, V, F, max_distance=erasure_rel * diag)
    valid &= contained
    m[~valid] = 0.0
    host, predictors = ("laplacian", 0), None
    if host_search and valid.any():
        Vr, Fr = np.asarray(a["V"]), np.asarray(a["F"])
        corners, bary = Fr[np.asarray(a["sample_face"])], np.asarray(a["sample_bary"])
        if h.get("embedder") == "spread" and h.get("domain", "sphere") == "sphere":
            m, valid, C, host, predictors = _read_against_host(V, F, record, m, valid, C, erasure_rel * diag, clip,
                                                               pose_model)
        else:  # the best Laplacian host's residual, no refit: the paper embedder compares points, and on the
            # spectral domain (whose carriers are the smooth fields the refit and the regression would
            # remove) the matched reading lost the alligator after 0.1 % noise (bench_real_assets)
            tried = hosts.search_host(P, normals, C, valid, Vr, record.input_faces(), corners, bary, clip, model=None,
                                      families=("laplacian",))
            host = min(tried)[1:]
            if host[1]:
                Vk = hosts.SmoothingSeries(Vr, record.input_faces()).at(host[1])
                m = np.where(valid, np.einsum("ij,ij->i", C - hosts.on_host(Vk, corners, bary), normals), 0.0)
    np.clip(m, -clip, clip, out=m)
    return Reading(m, valid, C, int(host[1]), float(1.0 - valid.mean()), predictors=predictors, host_family=host[0])


def _read_against_host(V, F, record: WatermarkRecord, m, valid, C, max_distance: float, clip: float, pose_model: str):
    """Read a suspect against the degraded reference it matches (:mod:`~meshmark.plugins.watermark.hosts`).

    *m*, *valid*, *C*: the plain reading. A coarse search ranks the smoothed hosts on a subset of
    the samples; when one beats the reference, :func:`hosts.match_host` finds the copy that reads
    best in its own refitted pose. A suspect with at least three times the reference's faces is
    also compared with the reference after one Loop subdivision (:func:`hosts.loop_host`; the
    scheme smooths as it refines). The suspect is then read at all the chosen copy's samples in its
    pose. Returns ``(m, valid, C, (family, k), predictors)`` (``predictors`` None: the reference).
    """
    a = record.arrays
    P, normals, contained = record.sample_points(), np.asarray(a["normals"]), record.sample_contained()
    Vr, Fr = np.asarray(a["V"]), np.asarray(a["F"])
    corners, bary = Fr[np.asarray(a["sample_face"])], np.asarray(a["sample_bary"])
    read = np.flatnonzero(valid)
    sub = read[np.linspace(0, read.size - 1, min(read.size, HOST_FIT_SAMPLES)).astype(np.int64)]
    Fs = record.input_faces()  # smoothed as the attacker smooths the marked file: without the hole patches
    tried = hosts.search_host(P[sub], normals[sub], C[sub], valid[sub], Vr, Fs, corners[sub], bary[sub], clip,
                              model=pose_model)
    upsampled = len(F) >= 3 * len(Fs)
    if min(tried)[2] == 0 and not upsampled:
        return m, valid, C, ("laplacian", 0), None
    surface = SuspectSurface(V, F)

    def measure(pose, points, idx=sub):
        mk, ok, Ck = surface.read(points, normals[idx], max_distance, pose)
        ok &= contained[idx]
        mk[~ok] = 0.0  # erasures read nothing
        return mk, ok, Ck

    chosen = None  # (energy, host, samples on it or None, pose)
    if min(tried)[2]:
        series = {family: hosts.SmoothingSeries(Vr, Fs, family) for family in hosts.HOST_FAMILIES}
        host, pose, energy = hosts.match_host(tried, series, corners[sub], bary[sub], normals[sub], measure, clip,
                                              model=pose_model)
        chosen = (energy, host, hosts.on_host(series[host[0]].at(host[1]), corners, bary), pose)
    if upsampled:
        Pl = hosts.loop_host(P, Vr, Fs, max_distance)
        pose, energy = hosts.refine_pose(Pl[sub], normals[sub], lambda M: measure(M, Pl[sub]), clip, model=pose_model)
        plain = float(np.mean(np.clip(m[sub][valid[sub]], -clip, clip) ** 2))
        if energy < (chosen[0] if chosen else plain):
            chosen = (energy, ("loop", 1), Pl, pose)
    if chosen is None:
        return m, valid, C, ("laplacian", 0), None
    _, host, Pk, pose = chosen
    m, valid, C = measure(pose, Pk, slice(None))
    if host[0] == "loop":
        fields = np.einsum("ij,ij->i", Pk - P, normals)[:, None]
        return m, valid, C, host, hosts.host_predictors(P, normals, None, corners, bary, valid, fields=fields)
    return m, valid, C, host, hosts.host_predictors(P, normals, series[host[0]], corners, bary, valid)


def decode_reading(reading: Reading, record: WatermarkRecord, key, *, bits_in=None, transform=None):
    """The keyed part of extraction: correlate, detect, decode.

    Returns ``(detection, bits, crc_ok, soft, code)``. The reading is key-independent, so null
    trials read a suspect once and call this per key. ``bits_in`` is accepted for callers that
    know the payload but never used: a detection fed the expected (or the decoded) bits would
    not be calibrated.
    """
    key = record.stretched_key(key)  # the record's scrypt stretching (cached per process)
    h, a = record.header, record.arrays
    if transform is None:
        transform = transform_for_record(record)
    code = ecc.code_from_description(h["code"])
    carriers = np.asarray(a["carriers"])
    if h["embedder"] == "spread":
        plan = spread.CarrierPlan(carriers, np.asarray(a["amplitude"]), np.asarray(a["weight"]), h["bands"])
        layout = spread.chip_layout(key, record.salt, plan.size, int(h["n_channel"]), float(h["pilot_fraction"]),
                                    **_layer_layout(h))
        cache_key = ("spread", h["salt"], plan.size)
        if cache_key not in reading.cache:  # key-independent: computed once per reading and record
            values = spread.chip_values(transform, plan, reading.field)
            band = spread.band_index(plan)
            if reading.predictors is not None:
                fit = transform.analyze(reading.predictors)[plan.index]
                values = hosts.regress_bands(values, fit, band)
            reading.cache[cache_key] = values, spread.combining_weights(values, plan, band)
        values, weights = reading.cache[cache_key]
        known, expected = _known_chips(layout, h, int(h["n_channel"]))
        det = correlation_statistic(expected[known], values[known], weights[known])
        soft = spread.soft_bits(values, plan, layout, weights)
    elif h["embedder"] == "paper":
        det, soft = _paper_statistics(reading, record, key, transform, code)
    else:
        raise ValueError(f"record names an unknown embedder {h['embedder']!r}")
    bits, crc_ok = code.decode(soft[:code.n_coded])  # the short layer's soft values follow the payload's
    return det, bits, crc_ok, soft, code


def _known_chips(layout, header: dict, n_channel: int):
    """The chips whose values extraction knows, and their expected signs: the pilot (+1) and, in a layered
    record, the short layer's (its codeword is that of the ID the record names). Under the null hypothesis
    the keyed signs are independent of the suspect, so the statistic over both keeps its N(0, 1) law."""
    known, expected = layout.pilot.copy(), layout.signs.copy()
    for layer in header.get("layers") or []:
        layer_code = ecc.code_from_description(layer["code"])
        word = layer_code.encode(np.unpackbits(np.frombuffer(bytes.fromhex(layer["id"]), np.uint8))[:layer_code.n_payload])
        chips = layout.slot >= n_channel
        expected[chips] *= 1.0 - 2.0 * word[layout.slot[chips] - n_channel]
        known |= chips
    return known, expected


def _layer_layout(header: dict) -> dict:
    """``chip_layout`` arguments of the record's short layer (none for a single-layer record)."""
    layers = header.get("layers") or []
    if not layers:
        return {}
    if len(layers) != 1 or layers[0].get("kind") != "short-id":
        raise ValueError(f"record names layers this meshmark does not read: {[x.get('kind') for x in layers]}")
    return {"n_layer": int(layers[0]["code"]["n_coded"]), "layer_fraction": float(layers[0]["fraction"])}


def decode_layers(soft: np.ndarray, record: WatermarkRecord, code, crc_ok: bool | None) -> list:
    """What each layer of the payload gave: ``[{"bits", "decoded"}, ...]``, the full payload first.

    The full payload counts as decoded when its CRC holds (:attr:`Extraction.payload_readable`
    also asks for the detection). A short layer (``layers`` in the record) is decoded when its own
    CRC holds and its identifier is the one the record names (``"id"``, hex); ``"id"`` is the
    identifier read when its CRC holds, else None.
    """
    out = [{"bits": int(code.n_payload), "decoded": crc_ok is True}]
    for layer in record.header.get("layers") or []:
        layer_code = ecc.code_from_description(layer["code"])
        bits, ok = layer_code.decode(soft[code.n_coded:code.n_coded + layer_code.n_coded])
        read = np.packbits(bits).tobytes().hex() if ok else None
        out.append({"bits": int(layer_code.n_payload), "decoded": bool(ok and read == layer["id"]), "id": read,
                    "crc_width": int(layer_code.crc_width)})
    return out


def _paper_statistics(reading: Reading, record: WatermarkRecord, key, transform, code):
    """Detection and soft bits of the ``paper`` embedder: keyed pilot correlation, keyed decoding.

    Each carrier's measurement is the suspect's coefficient minus the reference's, along the
    reference coefficient's direction (the direction the rule moved it). The key gives the pilot
    share, the signs and the interleaving (:func:`spread.chip_layout`); the weights are the rule's
    amplitude ``F(γ)`` over the band's measured RMS (on the synthetic shape this beat ``F`` alone,
    ``F`` over the variance and uniform weights in both detection and bit errors). They use
    |measurements| and band membership only, never the keyed signs, so the pilot statistic keeps
    its null distribution.
    """
    h, a = record.header, record.arrays
    if "pilot_fraction" not in h:
        raise ValueError("this record was written by an older paper embedder whose detection did not use the key "
                         "(its p-value is not calibrated); embed the mesh again to get a keyed record")
    carriers = np.asarray(a["carriers"])
    cache_key = ("paper", h["salt"], carriers.size)
    proj = reading.cache.get(cache_key)
    if proj is None:  # key-independent: computed once per reading and record
        P = record.sample_points()
        ref = transform.analyze(P)[carriers]
        sus = transform.analyze(np.where(reading.valid[:, None], reading.points, P))[carriers]
        direction = ref / np.maximum(np.linalg.norm(ref, axis=1, keepdims=True), 1e-300)
        proj = reading.cache[cache_key] = np.einsum("ij,ij->i", sus - ref, direction)
    layout = spread.chip_layout(key, record.salt, carriers.size, code.n_coded, float(h["pilot_fraction"]))
    starts = np.array([b.index.start for b in transform.bands])
    band_of = np.searchsorted(starts, carriers, side="right") - 1
    sigma2 = np.bincount(band_of, weights=proj**2, minlength=starts.size) / np.maximum(
        np.bincount(band_of, minlength=starts.size), 1)
    weights = np.asarray(a["weight"]) / np.sqrt(sigma2[band_of] + 1e-300)
    pilot = layout.pilot
    det = correlation_statistic(layout.signs[pilot], proj[pilot], weights[pilot])
    y = proj * layout.signs * weights
    soft = np.bincount(layout.slot[~pilot], weights=y[~pilot], minlength=code.n_coded)
    return det, soft


def null_trial_key(record: WatermarkRecord, label: str):
    """A random wrong key for *record*, for false-alarm experiments only (no work factor).

    For a record with key stretching this is :func:`keys.trial_key` (distributed as the stretch of
    an unknown key, without one scrypt per trial); for an older record the label itself.
    """
    kdf = record.header.get("kdf", "hkdf-sha256")
    if kdf == "hkdf-sha256":
        return f"null trial {label}"
    return keys.trial_key(label, record.salt, keys.ScryptParams.from_description(kdf))


def combined_p_value(det, crc_ok: bool | None, crc_width: int, layers: list | None = None) -> tuple[float, float]:
    """The detection p-value: the known chips' correlation's, times ``2**-crc_width`` when the payload's CRC holds.

    The known chips (the pilot and, in a layered record, the short layer's, whose codeword the
    record's ID gives: :func:`_known_chips`) and the payload chips are disjoint with independent
    keyed signs, so under the null hypothesis (no mark of this key) the statistic and the event
    "the decoded payload passes its CRC" (chance ``2**-crc_width`` for an unmarked reading) are
    independent; their joint probability is the product. A short layer's own CRC is not counted
    again: its chips are already in the statistic (*layers* is accepted for callers that pass
    :func:`decode_layers`' list). (For products below ``2**-crc_width`` the reported value may be
    up to twice optimistic; the default threshold 1e-6 sits there, so its false-alarm rate is at
    most 2e-6.)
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
        ``{kind, residual_rel, converged, decodable, candidates, ...}`` from the registration stage; a
        suspect no pose explains (``decodable`` False; ``converged`` when absent) is not decoded. With
        several ``candidates`` (poses of a symmetric reference) each is read, the strongest detection
        kept and its p-value multiplied by their number.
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
        explains the suspect best (least residual energy), re-fitting the pose to it and
        regressing the smoothing and pose fields out (:func:`read_suspect`): smoothing attacks
        move the surface far more than the mark, and a matching host removes that interference.
        The choices look only at the reading, never at the keyed signs, so the p-value stays
        calibrated.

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
    if registration and not registration.get("decodable", registration.get("converged", True)):
        return _refused(record, registration, f"registration did not converge: no pose explains the suspect "
                        f"(residual {registration.get('residual_rel', float('nan')):.3g} of the diagonal); "
                        "refusing to decode", t0, bits_in, threshold)
    poses = registration.pop("candidates", None) or []
    if len(poses) > 1:  # symmetric reference: read every candidate pose, keep the strongest, p x k (Bonferroni)
        inverse = np.linalg.inv(np.asarray(registration["matrix"], dtype=float))
        tried = []
        for k, pose in enumerate(poses):
            A = np.asarray(pose, dtype=float) @ inverse
            tried.append(extract_marks(V @ A[:3, :3].T + A[:3, 3], F, record, key, registration={**registration, "pose": k},
                                       threshold=threshold, erasure_rel=erasure_rel, clip_rel=clip_rel,
                                       verify_key=False, bits_in=bits_in, host_search=host_search))
        best = min(tried, key=lambda found: found.log10_p)
        best.log10_p = min(0.0, best.log10_p + math.log10(len(poses)))
        best.p_value = float(10.0**best.log10_p) if best.log10_p > -300 else 0.0
        best.detected = bool(best.p_value < threshold)
        best.registration["poses_tried"] = len(poses)
        best.seconds = time.perf_counter() - t0
        return best
    reading = read_suspect(V, F, record, erasure_rel=erasure_rel, clip_rel=clip_rel, host_search=host_search,
                           pose_model=str(registration.get("kind", "similarity")))
    det, bits, crc_ok, soft, code = decode_reading(reading, record, key, bits_in=bits_in)
    channel_ber = None
    if bits_in is not None:
        channel_ber = float(np.mean((soft[:code.n_coded] < 0).astype(np.uint8) != code.encode(bits_in)))
    payload = Payload.from_decoded(record.header["payload"], bits)
    registration["host_smoothing_steps"] = reading.host_steps
    registration["host_smoothing"] = reading.host_family
    layers = decode_layers(soft, record, code, crc_ok)
    p_value, log10_p = combined_p_value(det, crc_ok, int(code.crc_width), layers)
    return Extraction(True, bool(p_value < threshold), p_value, log10_p, float(det.z),
                      bits.astype(np.int8), payload, crc_ok, registration, reading.erased_fraction,
                      time.perf_counter() - t0, "", bits_in, channel_ber, threshold, layers)
