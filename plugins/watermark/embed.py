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
    magnitude), ``w = ±1`` the payload bits repeated over the coefficients by a keyed interleaving,
    times keyed signs, plus a keyed pilot share with known bits for a calibrated detection.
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

__all__ = ["WatermarkRecord", "Marked", "EmbedSettings", "embed_spread", "embed_paper", "capacity", "payload_code", "short_layer", "short_id_bits",
           "layer_code", "layer_shortfall", "resolve_layer", "transform_description", "transform_from_description", "transform_for_record", "RECORD_KIND"]

RECORD_KIND = "meshmark-watermark"
#: unless required, the short layer is added only where the payload keeps at least this many times
#: ``min_chips`` chips per coded bit beside it (:func:`resolve_layer`): measured with
#: ``benchmarks/bench_frontier.py`` (256 bits), bunny-libigl's payload (10,242 carriers, 16 chips per coded
#: bit alone) lost its 0 errors after cropping 70 % to a layer on 1/8 or 1/4 of the carriers (35 and 36
#: errors), while the Stanford bunny's and the horse's (40,962 carriers, 51 beside a 3/16 layer) kept
#: 32 of their 33 zero-error rows over two keys
LAYER_PAYLOAD_CHIPS = 3


@dataclasses.dataclass(eq=False)
class WatermarkRecord:
    """Everything extraction needs (never the key): a JSON-able header and numeric arrays.

    Arrays: ``V``, ``F`` (the prepared reference mesh), ``sample_face``, ``sample_bary`` (where
    each sphere sample sits on the reference surface), ``normals`` (unit normals there),
    ``carriers`` / ``amplitude`` / ``weight`` (the carrier plan), ``sample_contained`` (0 for
    samples of a folded map that no triangle contains: erasures; absent in older records), ``filled``
    (1 for the faces preparation added to fill holes; absent when none were).
    """

    header: dict
    arrays: dict
    #: the key check and HMAC still to verify (:func:`record.open_record`), or None once verified / in memory
    pending: object = None

    @property
    def reference(self) -> Mesh:
        """The prepared reference mesh (the registration target)."""
        return Mesh(np.array(self.arrays["V"]), np.array(self.arrays["F"], dtype=np.int64),
                    name=self.header.get("name", "reference"))

    @property
    def salt(self) -> bytes:
        return bytes.fromhex(self.header["salt"])

    def stretched_key(self, key):
        """The key material of this record: *key* stretched with the record's scrypt parameters
        (:func:`keys.stretch_key`, cached per process), or *key* itself for a record written before
        key stretching (``"kdf"`` absent or ``"hkdf-sha256"``)."""
        kdf = self.header.get("kdf", "hkdf-sha256")
        if kdf == "hkdf-sha256":
            return key
        return keys.stretch_key(key, self.salt, keys.ScryptParams.from_description(kdf))

    def sample_contained(self) -> np.ndarray:
        """``(N,) bool``: False for the samples extraction treats as erasures."""
        if "sample_contained" in self.arrays:
            return np.asarray(self.arrays["sample_contained"]).astype(bool)
        return np.ones(np.asarray(self.arrays["sample_face"]).shape[0], dtype=bool)

    def input_faces(self) -> np.ndarray:
        """The reference's faces without those preparation added to fill holes (``filled``, absent in
        older records and in records of meshes without filled holes): the connectivity the marked
        file itself has, which is what an attacker smooths."""
        F = np.asarray(self.arrays["F"], dtype=np.int64)
        if "filled" not in self.arrays:
            return F
        return F[~np.asarray(self.arrays["filled"]).astype(bool)]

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
    #: the short layer (:func:`short_layer`): a keyed ``layer_bits``-bit ID of the payload on its own keyed
    #: ``layer_fraction`` of the carriers, decoded where the full payload is not; 0: none
    layer_bits: int = 32
    #: 3/16 (``benchmarks/bench_frontier.py``, 256 bits, the Stanford bunny and the horse, two keys): the layer
    #: decoded in 9 rows where the payload did not (noise 1 %, 50 Laplacian or Taubin steps, remeshing 2x,
    #: marching cubes 128³, the scan, simplification to 10 %) and the payload kept 32 of its 33 zero-error
    #: rows; with 1/4 the horse's payload lost its 0 after noise 1 % and quantization to 7 bits, with 1/8 the
    #: layer decoded in 1 row only
    layer_fraction: float = 0.1875
    #: False: a mesh that cannot hold the short layer beside the payload is marked without it (the report's
    #: ``short_layer`` says why, :func:`resolve_layer`); True: such a mesh is refused (:class:`CapacityExceeded`)
    layer_required: bool = False
    #: "matched" (the sphere's default: :func:`spread.matched_displacement`, no refinement) or
    #: "synthesis" (the chips synthesized and interpolated onto the vertices, then refined)
    embedding: str = "matched"


def transform_description(transform) -> dict:
    if getattr(transform, "name", "") == "spectral":
        return transform.describe()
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


def transform_for_record(record: WatermarkRecord):
    """The transform a record was embedded with: rebuilt from its description, or (the spectral
    domain) read from the basis the record stores."""
    h = record.header
    if h["transform"].get("kind") == "spectral":
        from meshmark.plugins.domain.spectral import SpectralTransform

        if "spectral_basis" not in record.arrays:
            raise ValueError("record names the spectral domain but holds no 'spectral_basis' array: it is damaged")
        return SpectralTransform.from_record_arrays(record.arrays)
    return transform_from_description(h["transform"], h["sampling"]["base"], int(h["sampling"]["level"]))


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
    smoothing steps from -10 to -42. They are used only when the payload needs the capacity. The plan is
    the payload's alone: a short layer never brings weak bands in (:func:`resolve_layer` leaves it out
    where the payload needs its carriers).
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


def capacity(plan: spread.CarrierPlan, settings: EmbedSettings, *, beside_layer: bool = False) -> dict:
    """Channel bits and payload bits this carrier plan holds at ``settings.min_chips`` chips per bit,
    besides the pilot and, with *beside_layer*, ``settings.layer_bits`` and a plan that holds the short
    layer (:func:`layer_shortfall`), the short layer's carriers. Without *beside_layer*: the largest
    payload the plan takes (the short layer gives way to a payload that needs its carriers,
    :func:`resolve_layer`), what ``embed`` reports as ``capacity_bits`` and ``inspect`` predicts."""
    data_chips = plan.size - max(1, int(round(settings.pilot_fraction * plan.size)))
    if beside_layer and settings.layer_bits and not layer_shortfall(plan.size, settings):
        data_chips -= spread.layer_chips(plan.size, settings.layer_fraction)
    channel_bits = max(0, data_chips) // settings.min_chips
    coded = max(0, channel_bits // 2 - 16 - ecc.TAIL_BITS)
    return {"carriers": plan.size, "channel_bits": int(channel_bits),
            "payload_bits_coded": int(coded), "payload_bits_uncoded": int(channel_bits)}


class CapacityExceeded(ValueError):
    """A payload larger than the mesh can carry at the asked distortion."""


def payload_code(settings: EmbedSettings, n_bits: int, cap: dict, n_vertices: int) -> ecc.Code:
    """The code of an ``n_bits`` payload on a plan of capacity *cap* (:func:`capacity`).

    ``settings.ecc="auto"`` keeps the CRC or refuses: a payload that does not fit with its CRC
    and convolutional code raises :class:`CapacityExceeded` with the asked and available bits
    (never the raw bits silently, whose garbled reading could not be told from the real one).
    With ``settings.force`` the code is kept and spread over fewer chips per bit (at least one).
    """
    kind = settings.ecc
    slots = cap["channel_bits"] if kind in ("auto", "conv+rep") else None
    try:
        return ecc.make_code(kind, n_bits, capacity_chips=cap["channel_bits"] * settings.min_chips,
                             chips_per_bit=settings.min_chips, slots=slots)
    except ecc.CapacityError as exc:
        error = exc
    data_chips = cap["channel_bits"] * settings.min_chips
    if settings.force:
        try:
            return ecc.make_code("conv" if kind == "auto" else kind, n_bits, capacity_chips=data_chips,
                                 chips_per_bit=1, slots=data_chips if kind == "conv+rep" else None)
        except ecc.CapacityError as exc:
            error = exc
    coded = kind != "none"
    asked = 2 * (n_bits + 16 + ecc.TAIL_BITS) if coded else n_bits
    raise CapacityExceeded(
        f"payload of {n_bits} bits exceeds the capacity of this mesh ({n_vertices} vertices): it needs {asked} "
        f"channel bits{' with its CRC-16 and error correction' if coded else ''}, the mesh carries "
        f"{cap['channel_bits']} at {settings.min_chips} chips per bit ({cap['carriers']} carriers), that is "
        f"{cap['payload_bits_coded']} payload bits with error correction or {cap['payload_bits_uncoded']} without; "
        + ("use a shorter payload (--message, --bits), or --ecc none for the raw bits without CRC (then a damaged "
           "payload cannot be told from the real one); in a pipeline the watermark.embed param force=true keeps "
           "the code on fewer chips per bit (less robust)" if coded else "use a shorter payload (--message, --bits)")
        + (f"; even at one chip per bit it does not fit ({error})" if settings.force else "")
    ) from error


def short_id_bits(key, payload: Payload, n_bits: int) -> np.ndarray:
    """The short layer's identifier: ``n_bits`` keyed-hash bits of the payload (MSB-first).

    ``HKDF(key, "short-id", salt = SHA-256(payload bits))``: the same key and payload always give
    the same ID (the embed report and the record show it as hex), and it reveals nothing of the
    payload without the key.
    """
    digest = hashlib.sha256(b"meshmark/short-id/v1\0" + np.packbits(payload.bits).tobytes()
                            + payload.n_bits.to_bytes(4, "big")).digest()
    raw = keys.derive(key, "short-id", (n_bits + 7) // 8, salt=digest)
    return np.unpackbits(np.frombuffer(raw, dtype=np.uint8))[:n_bits]


def layer_code(n_bits: int) -> ecc.Code | None:
    """The short layer's code: its ``n_bits`` (0 for none, else 8 to 64) with a CRC-16 under the rate-1/2,
    K = 7 convolutional code (``2 (n_bits + 22)`` channel bits), or None for ``n_bits`` 0."""
    if isinstance(n_bits, bool) or not isinstance(n_bits, (int, np.integer)) or not (n_bits == 0 or 8 <= n_bits <= 64):
        raise ValueError(f"layer_bits must be 0 (no short layer) or 8 to 64, got {n_bits!r} (meshmark embed --layer-bits N)")
    return ecc.make_code("conv", int(n_bits), crc_width=16) if n_bits else None


def layer_shortfall(n_carriers: int, settings: EmbedSettings) -> str:
    """Why ``n_carriers`` cannot hold the short layer of *settings* ("" when they can, or without a layer).

    The layer's share (``layer_fraction``, :func:`spread.layer_chips`) must give each of its channel
    bits ``settings.min_chips`` chips, as the payload's get.
    """
    code = layer_code(settings.layer_bits)
    if code is None:
        return ""
    per_bit = max(1, int(settings.min_chips))
    available = spread.layer_chips(n_carriers, settings.layer_fraction)
    if available >= per_bit * code.n_coded:
        return ""
    return (f"the short layer ({settings.layer_bits} bits, {code.n_coded} channel bits) needs {per_bit * code.n_coded} "
            f"carriers at {per_bit} chips per bit, layer_fraction {settings.layer_fraction:g} of this mesh's "
            f"{n_carriers} carriers gives {available}")


def _payload_beside_layer(settings: EmbedSettings, plan: spread.CarrierPlan, n_bits: int, n_vertices: int) -> str:
    """Why the payload cannot go beside the short layer on *plan* ("" when it can; :func:`resolve_layer`)."""
    beside = capacity(plan, settings, beside_layer=True)
    try:
        code = payload_code(settings, n_bits, beside, n_vertices)
    except CapacityExceeded:
        return (f"the {n_bits}-bit payload needs the carriers of the short layer ({settings.layer_bits} bits on "
                f"{settings.layer_fraction:g} of {plan.size} carriers; {beside['payload_bits_coded']} payload bits fit "
                "beside it)")
    least = LAYER_PAYLOAD_CHIPS * max(1, settings.min_chips)
    data_chips = (plan.size - max(1, int(round(settings.pilot_fraction * plan.size)))
                  - spread.layer_chips(plan.size, settings.layer_fraction))
    per_bit = data_chips / max(1, code.n_base)
    layer_per_bit = spread.layer_chips(plan.size, settings.layer_fraction) / layer_code(settings.layer_bits).n_coded
    if settings.layer_required:
        return ""
    if per_bit < least:
        return (f"beside the short layer the {n_bits}-bit payload would keep {per_bit:.1f} chips per coded bit of "
                f"this mesh's {plan.size} carriers, under {least}: the layer would cost the payload its margin")
    if layer_per_bit < per_bit:
        return (f"the short layer would get {layer_per_bit:.1f} chips per coded bit, fewer than the {n_bits}-bit "
                f"payload's {per_bit:.1f}: it would not decode where the payload does not")
    return ""


def resolve_layer(settings: EmbedSettings, plan: spread.CarrierPlan, n_bits: int,
                  n_vertices: int) -> tuple[EmbedSettings, str]:
    """The settings to embed an ``n_bits`` payload with on *plan*, and why the short layer was left out ("").

    The short layer is kept when the plan holds it (:func:`layer_shortfall`), the payload's code still
    fits beside it (:func:`payload_code`) and, unless ``settings.layer_required``, the payload keeps at
    least ``LAYER_PAYLOAD_CHIPS × min_chips`` chips per coded bit there (a payload near its capacity
    would lose more than the layer gives) while the layer gets at least as many as the payload (a
    short payload, 80 bits on the horse or the Stanford bunny, decoded after every attack its layer
    survived: such a layer only costs the payload); otherwise it is left out (``layer_bits`` 0, the
    reason returned for the report), or, with ``settings.layer_required``, the mesh is refused.

    Raises
    ------
    CapacityExceeded
        With ``settings.layer_required``, when the short layer does not fit.
    """
    if layer_code(settings.layer_bits) is None:
        return settings, ""
    reason = layer_shortfall(plan.size, settings) or _payload_beside_layer(settings, plan, n_bits, n_vertices)
    if not reason:
        return settings, ""
    if settings.layer_required:
        raise CapacityExceeded(f"{reason} ({n_vertices} vertices); embed without the short layer (--layer-bits 0), "
                               "with a shorter one (--layer-bits 8 to 64) or a shorter payload")
    return dataclasses.replace(settings, layer_bits=0), reason


def short_layer(settings: EmbedSettings, key, payload: Payload, n_carriers: int) -> dict | None:
    """The short layer of a layered payload (``settings.layer_bits`` > 0), else None.

    A ``layer_bits`` identifier (:func:`short_id_bits`) with its CRC-16 under the rate-1/2
    convolutional code (:func:`layer_code`), on its own keyed ``settings.layer_fraction`` of the
    carriers: far fewer bits than the payload over a good share of the chips, so it still decodes
    when the payload does not. Returns ``{"bits", "id", "code"}``.

    Raises
    ------
    CapacityExceeded
        When ``n_carriers`` cannot hold it (:func:`layer_shortfall`).
    """
    code = layer_code(settings.layer_bits)
    if code is None:
        return None
    n = int(settings.layer_bits)
    shortfall = layer_shortfall(n_carriers, settings)
    if shortfall:
        raise CapacityExceeded(f"{shortfall}; embed without the short layer (--layer-bits 0)")
    bits = short_id_bits(key, payload, n)
    return {"bits": bits, "id": np.packbits(bits).tobytes().hex(), "code": code}


def layer_description(layer: dict, settings: EmbedSettings) -> dict:
    """The record's entry of a short layer: what extraction needs to find and check it."""
    return {"kind": "short-id", "n_bits": int(layer["code"].n_payload), "fraction": float(settings.layer_fraction),
            "code": layer["code"].describe(), "id": layer["id"]}


def _sampling_arrays(sampling: SphericalSampling) -> dict:
    return {
        "V": np.ascontiguousarray(sampling.V, dtype="<f8"),
        "F": np.ascontiguousarray(sampling.F, dtype="<i8"),
        "sample_face": np.ascontiguousarray(sampling.face, dtype="<i8"),
        "sample_bary": np.ascontiguousarray(sampling.bary, dtype="<f8"),
        "normals": np.ascontiguousarray(sampling.normals, dtype="<f8"),
        "sample_contained": np.ascontiguousarray(sampling.contained, dtype="u1"),
        **(sampling.record_arrays() if hasattr(sampling, "record_arrays") else {}),
    }


def _base_header(sampling: SphericalSampling, transform, settings: EmbedSettings, payload: Payload, salt: bytes,
                 embedder: str, key) -> dict:
    return {
        "kind": RECORD_KIND,
        "meshmark": flow.__version__,
        "domain": getattr(sampling, "domain", "sphere"),
        "key_check": keys.key_check(key, salt),
        "kdf": key.params.describe() if isinstance(key, keys.StretchedKey) else "hkdf-sha256",
        "embedder": embedder,
        "name": sampling.name,
        "salt": salt.hex(),
        "sampling": {"base": sampling.base, "level": int(sampling.level), "n_samples": int(sampling.n_samples)},
        "transform": transform_description(transform),
        "payload": payload.describe(),
        "target_rms": float(settings.target_rms),
        "bbox_diagonal": bounding_box_diagonal(sampling.V),
    }


def _spread_displacement(sampling, transform, channel: Channel, plan: spread.CarrierPlan, layout: spread.ChipLayout,
                         bits: np.ndarray, settings: EmbedSettings):
    """The unscaled vertex displacement of the channel bits, the plan it is read with, and its kind.

    On the sphere with ``settings.embedding == "matched"`` (the default): the matched embedding
    with its measured weights (:func:`spread.matched_displacement`); on 20 marks of five meshes
    of about 3,000 vertices under 0.1 % noise, 58 of 60 trials read back against 27 of 60 for the
    synthesized, refined chips (it is not refined: with the untempered area weighting, refining
    read back 46 of 60 instead of 58).
    Elsewhere (the spectral domain, ``"synthesis"``): the synthesized chips, refined.
    """
    if settings.embedding not in ("matched", "synthesis"):
        raise ValueError(f"embedding must be 'matched' or 'synthesis', got {settings.embedding!r}")
    if (settings.embedding == "matched" and getattr(sampling, "domain", "sphere") == "sphere"
            and spread.supports_matched(transform, channel)):
        disp = spread.matched_displacement(transform, channel, plan, layout, bits)
        weight = spread.measured_weights(transform, channel, plan, layout, bits, disp)
        return disp, dataclasses.replace(plan, weight=weight), "matched"
    field = spread.synthesize_field(transform, plan, layout, bits)
    if settings.refine:
        field = spread.refine_field(transform, channel, plan, layout, bits, field, iterations=settings.refine)
    return channel.displacement(field), plan, "synthesis"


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
        ``bands`` (gain per band), ``seconds``; ``short_layer``: ``{bits, fraction, id}`` (``id`` hex, also
        as ``short_id``), or ``{bits: 0, reason}`` when the mesh was marked without one
        (:func:`resolve_layer`).
    """
    t0 = time.perf_counter()
    if not settings.target_rms > 0:
        raise ValueError(f"target_rms must be > 0, got {settings.target_rms!r}")
    if planned is None:
        channel = Channel.from_sampling(sampling)
        plan = plan_for_payload(transform, channel, settings, payload.n_bits)
    else:
        channel, plan = planned
    settings, layer_reason = resolve_layer(settings, plan, payload.n_bits, sampling.V.shape[0])
    code = payload_code(settings, payload.n_bits, capacity(plan, settings, beside_layer=True), sampling.V.shape[0])
    cap = capacity(plan, settings)  # the largest payload: the short layer gives way to one that needs its carriers
    salt = mesh_salt(sampling.V, sampling.F)
    key = keys.stretch_key(key, salt)  # scrypt once per (key, salt); every keyed value derives from it
    n_channel = code.n_coded
    layer = short_layer(settings, key, payload, plan.size)
    n_layer = layer["code"].n_coded if layer else 0
    n_free = plan.size - max(1, int(round(settings.pilot_fraction * plan.size)))
    if n_free - (spread.layer_chips(plan.size, settings.layer_fraction) if layer else 0) < n_channel:
        raise CapacityExceeded(f"{n_channel} channel bits need more than the {plan.size} carriers of this mesh")
    layout = spread.chip_layout(key, salt, plan.size, n_channel, settings.pilot_fraction, n_layer=n_layer,
                                layer_fraction=settings.layer_fraction)
    bits = code.encode(payload.bits)
    if layer:
        bits = np.concatenate([bits, layer["code"].encode(layer["bits"])])
    disp, plan, embedding = _spread_displacement(sampling, transform, channel, plan, layout, bits, settings)
    rms = channel.rms(disp)
    scale = settings.target_rms * channel.diagonal / max(rms, 1e-300)
    disp *= scale
    header = _base_header(sampling, transform, settings, payload, salt, "spread", key)
    header.update(code=code.describe(), pilot_fraction=float(settings.pilot_fraction), n_channel=int(n_channel),
                  carriers=int(plan.size), bands=plan.bands, chip_scale=float(scale))
    if layer:
        header["layers"] = [layer_description(layer, settings)]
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
        "embedding": embedding,
        "rms_rel": float(channel.rms(disp) / channel.diagonal),
        "bands": plan.bands,
        "seconds": time.perf_counter() - t0,
    }
    if layer:
        report["short_id"] = layer["id"]
        report["short_layer"] = {"bits": int(settings.layer_bits), "fraction": float(settings.layer_fraction),
                                 "id": layer["id"]}
    else:
        report["short_layer"] = {"bits": 0, "reason": layer_reason or "not asked for (layer_bits 0)"}
    return disp, WatermarkRecord(header, arrays), report


def _paper_F(magnitude: np.ndarray, kind: str, j: int) -> np.ndarray:
    if kind == "approximation":
        s = np.median(magnitude[magnitude > 0]) if np.any(magnitude > 0) else 1.0
        return np.log1p(magnitude / s)
    return np.sqrt(magnitude) / j


def embed_paper(sampling: SphericalSampling, transform, payload: Payload, key, settings: EmbedSettings = EmbedSettings()):
    """The paper's rule (eq. 3.13/3.14) on the geometry coefficients; same outputs as :func:`embed_spread`.

    ``w = s_k b_{j(k)}`` with the keyed signs ``s`` and interleaving ``j`` of
    :func:`meshmark.plugins.watermark.spread.chip_layout`: a keyed pilot share
    (``settings.pilot_fraction``) of the coefficients carries ``b = +1``, the others the payload
    bits. Extraction correlates the pilot with the keyed signs (a calibrated, keyed detection) and
    decodes the bits from the others; the record holds no part of the keyed layout.
    """
    t0 = time.perf_counter()
    channel = Channel.from_sampling(sampling)
    coeffs = transform.analyze(sampling.P)
    salt = mesh_salt(sampling.V, sampling.F)
    key = keys.stretch_key(key, salt)  # scrypt once per (key, salt); every keyed value derives from it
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
    n_pilot = max(1, int(round(settings.pilot_fraction * index.size)))
    if index.size - n_pilot < payload.n_bits:
        raise CapacityExceeded(
            f"payload of {payload.n_bits} bits exceeds the {index.size - n_pilot} data coefficients of this mesh "
            f"({index.size} carriers, {n_pilot} of them the keyed pilot); use a shorter payload (--message, --bits)")
    layout = spread.chip_layout(key, salt, index.size, payload.n_bits, settings.pilot_fraction)
    w = layout.signs * np.where(layout.pilot, 1.0, 1.0 - 2.0 * payload.bits[np.maximum(layout.slot, 0)])
    direction = coeffs[index] / np.maximum(np.linalg.norm(coeffs[index], axis=1, keepdims=True), 1e-300)
    delta = np.zeros_like(coeffs)
    delta[index] = (weight * w)[:, None] * direction
    field_xyz = transform.synthesize(delta)  # displacement of the samples (N, 3)
    disp = channel.to_vertices @ field_xyz
    scale = settings.target_rms * channel.diagonal / max(channel.rms(disp), 1e-300)
    disp *= scale
    header = _base_header(sampling, transform, settings, payload, salt, "paper", key)
    header.update(code={"kind": "none", "n_payload": payload.n_bits, "crc_width": 0, "n_coded": payload.n_bits},
                  g=float(scale), carriers=int(index.size), pilot_fraction=float(settings.pilot_fraction))
    arrays = _sampling_arrays(sampling)
    arrays.update(carriers=index.astype("<i8"), weight=weight.astype("<f8"))
    report = {"embedder": "paper", "payload_bits": payload.n_bits, "capacity_bits": int(index.size),
              "channel_bits": payload.n_bits, "carriers": int(index.size), "code": "none",
              "rms_rel": float(channel.rms(disp) / channel.diagonal), "seconds": time.perf_counter() - t0}
    return disp, WatermarkRecord(header, arrays), report
