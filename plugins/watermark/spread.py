"""Keyed spread-spectrum embedding in the bands of a spherical transform (the default embedder).

The mark is a scalar normal-displacement field ``δ = T.synthesize(c)`` on the sphere samples,
where ``c`` is zero except on the *carriers*: coefficients of the bands that survive the trip
onto the mesh's vertices and back (their measured *round-trip gain*). Each carrier ``k`` holds
one chip ``c_k = a_k s_k b_{j(k)}``:

* ``s_k`` keyed ±1 spreading signs, ``j(k)`` a keyed interleaving of the carriers over the
  channel bits (so a cropped region takes a few chips of many bits, never whole bits),
* ``b_j = ±1`` the channel bits (the payload after CRC and convolutional coding), plus a keyed
  *pilot* share of the carriers with ``b = +1`` whose correlation gives the detection
  statistic (its null distribution is known: see :mod:`meshmark.plugins.watermark.detect`),
* ``a_k`` per-band amplitudes giving every carrier the same vertex-domain energy; one global
  factor then sets the area-weighted RMS displacement to the target distortion.

Extraction correlates the analysed measurement with the same keyed layout, weighting each chip
by its band's gain (a matched filter), and hands the soft sums to the Viterbi decoder.

On the sphere the default is the *matched* embedding (:func:`matched_displacement`): instead of
synthesizing the chips and interpolating them onto the vertices, the vertices move along the
adjoint of the extraction's own linear read-out (read back at the samples, then analyse), so
each unit of distortion adds as much as it can to the correlations extraction computes (with a
tempered area weighting: see there). Its per-band gains, measured on the unattacked read-back,
are the plan's weights (:func:`measured_weights`), so the decoder's combining stays matched.
Extraction is unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from meshmark.plugins.watermark import keys
from meshmark.plugins.watermark.channel import Channel

__all__ = ["CarrierPlan", "ChipLayout", "band_gains", "plan_carriers", "chip_layout", "layer_chips", "synthesize_field",
           "soft_bits", "refine_field", "matched_displacement", "measured_weights", "supports_matched"]

GAIN_SEED = 0x6D6D  # gains are not secret: a fixed probe keeps them reproducible


@dataclasses.dataclass
class CarrierPlan:
    """Which coefficients carry chips, with what amplitude and detection weight.

    Attributes
    ----------
    index : (M,) int64
        Coefficient rows of the carriers (band order).
    amplitude : (M,) float
        Relative chip amplitude (equal vertex-domain energy per chip).
    weight : (M,) float
        Matched-filter weight (the band's round-trip gain; for the matched embedding the band's
        measured read-back gain, :func:`measured_weights`).
    bands : list of dict
        ``{name, level, size, gain, used}`` per band of the transform.
    """

    index: np.ndarray
    amplitude: np.ndarray
    weight: np.ndarray
    bands: list

    @property
    def size(self) -> int:
        return int(self.index.size)

    def describe(self) -> list:
        return self.bands


@dataclasses.dataclass
class ChipLayout:
    """The keyed part: spreading signs and the carrier -> channel-bit interleaving."""

    signs: np.ndarray  # (M,) ±1
    slot: np.ndarray  # (M,) channel bit index, -1 for pilot chips
    n_channel: int

    @property
    def pilot(self) -> np.ndarray:
        return self.slot < 0


def band_gains(transform, channel: Channel) -> list[dict]:
    """Round-trip gain and vertex energy of each band, probed with a random ±1 band pattern.

    ``gain = <analyze(roundtrip(synthesize(c))), c> / <c, c>`` on the band: 1 means the band's
    coefficients come back intact after the mesh's vertices carry them; 0 that they are lost.
    """
    bands = list(transform.bands)
    K = sum(b.size for b in bands)
    rng = np.random.default_rng(GAIN_SEED)
    C = np.zeros((K, len(bands)))
    for j, b in enumerate(bands):
        C[b.index, j] = rng.choice((-1.0, 1.0), size=b.size)
    fields = transform.synthesize(C)
    back = np.stack([channel.roundtrip(fields[:, j]) for j in range(len(bands))], axis=1)
    analysed = transform.analyze(back)
    out = []
    for j, b in enumerate(bands):
        c = C[b.index, j]
        gain = float(np.dot(analysed[b.index, j], c) / np.dot(c, c))
        energy = channel.rms(channel.displacement(fields[:, j])) ** 2 / b.size
        out.append({"name": b.name, "kind": b.kind, "level": int(b.level), "size": int(b.size),
                    "gain": gain, "energy": float(energy)})
    return out


def plan_carriers(transform, channel: Channel, *, min_gain: float = 0.05, bands: list[str] | None = None,
                  gains: list[dict] | None = None) -> CarrierPlan:
    """Select the carrier bands (gain >= min_gain, or the named *bands*) and their amplitudes.

    ``gains``: :func:`band_gains` of this transform and channel when the caller has them."""
    info = [dict(b) for b in (band_gains(transform, channel) if gains is None else gains)]
    by_name = {b.name: b for b in transform.bands}
    if bands is not None:
        unknown = [n for n in bands if n not in by_name]
        if unknown:
            raise ValueError(f"unknown band(s) {unknown}; the transform has {list(by_name)}")
    index, amplitude, weight = [], [], []
    for b in info:
        use = (b["name"] in bands) if bands is not None else (b["gain"] >= min_gain)
        use = use and b["energy"] > 0 and b["gain"] > 0
        b["used"] = bool(use)
        if not use:
            continue
        rows = np.arange(by_name[b["name"]].index.start, by_name[b["name"]].index.stop)
        index.append(rows)
        # equal vertex energy per carrier, times the band's gain: bands that return more of
        # their energy get more of the budget
        amplitude.append(np.full(rows.size, (1.0 / np.sqrt(b["energy"])) * b["gain"]))
        weight.append(np.full(rows.size, b["gain"]))
    if not index:
        gains = ", ".join("{}={:.3f}".format(b["name"], b["gain"]) for b in info)
        raise ValueError(
            f"no band of the {transform.name} transform survives the round trip onto this mesh "
            f"(gains: {gains}); use a finer mesh, or lower the watermark.embed param min_gain in a pipeline"
        )
    return CarrierPlan(np.concatenate(index), np.concatenate(amplitude), np.concatenate(weight), info)


def layer_chips(n_carriers: int, layer_fraction: float) -> int:
    """Carriers given to the short layer: ``round(layer_fraction × n_carriers)`` (0 for no layer)."""
    if not 0.0 <= layer_fraction < 1.0:
        raise ValueError(f"layer_fraction must be in [0, 1), got {layer_fraction!r}")
    return int(round(layer_fraction * n_carriers))


def chip_layout(key, salt: bytes, n_carriers: int, n_channel: int, pilot_fraction: float, *,
                n_layer: int = 0, layer_fraction: float = 0.0) -> ChipLayout:
    """Keyed signs and interleaving: a keyed share of carriers is pilot, the rest cycle over bits.

    With a short layer (``n_layer`` channel bits of its own code), a further keyed share of
    ``layer_fraction`` of the carriers, disjoint from the pilot and the payload's, cycles over the
    layer's channel bits, numbered after the payload's (slots ``n_channel .. n_channel + n_layer -
    1``). Without one (``n_layer = 0``) the layout is exactly the single-layer one.
    """
    if not 0.0 < pilot_fraction < 1.0:
        raise ValueError(f"pilot_fraction must be in (0, 1), got {pilot_fraction!r}")
    n_pilot = max(1, int(round(pilot_fraction * n_carriers)))
    n_short = layer_chips(n_carriers, layer_fraction) if n_layer else 0
    if n_layer and n_short < n_layer:
        raise ValueError(f"the short layer's {n_layer} channel bits need at least as many carriers, "
                         f"layer_fraction {layer_fraction:g} of {n_carriers} gives {n_short}")
    if n_carriers - n_pilot - n_short < n_channel:
        raise ValueError(f"{n_carriers} carriers leave {n_carriers - n_pilot - n_short} chips for {n_channel} "
                         "channel bits")
    order = keys.keyed_permutation(key, "interleave", n_carriers, salt=salt)
    slot = np.empty(n_carriers, dtype=np.int64)
    slot[order[:n_pilot]] = -1
    if n_short:
        slot[order[n_pilot:n_pilot + n_short]] = n_channel + np.arange(n_short) % n_layer
    slot[order[n_pilot + n_short:]] = np.arange(n_carriers - n_pilot - n_short) % n_channel
    signs = keys.keyed_signs(key, "signs", n_carriers, salt=salt).astype(np.float64)
    return ChipLayout(signs, slot, int(n_channel + n_layer))


def synthesize_field(transform, plan: CarrierPlan, layout: ChipLayout, channel_bits: np.ndarray) -> np.ndarray:
    """The unscaled normal field ``(N,)`` carrying *channel_bits* (0 -> +1, 1 -> -1)."""
    antipodal = 1.0 - 2.0 * np.asarray(channel_bits, dtype=np.float64)
    ones = np.ones(layout.n_channel)
    return transform.synthesize(_chip_coefficients(transform, plan, layout, antipodal, ones))[:, 0]


def chip_values(transform, plan: CarrierPlan, field: np.ndarray) -> np.ndarray:
    """Carrier values ``(M,)`` of a measured normal field ``(N,)`` (the transform's analysis)."""
    return transform.analyze(np.asarray(field, dtype=np.float64)[:, None])[plan.index, 0]


def combining_weights(values: np.ndarray, plan: CarrierPlan, band_of: np.ndarray) -> np.ndarray:
    """Per-chip weights of maximal-ratio combining: expected chip amplitude over the band's noise.

    The expected amplitude of chip ``k`` is ``gain × amplitude``; the noise variance of each band
    is estimated robustly from the measured values themselves (median of squares), so bands an
    attack has flooded (fine bands after smoothing) count for little. The weights depend only on
    |values| and band membership, never on the keyed signs, so the detection statistic keeps its
    null distribution.
    """
    expected = plan.weight * plan.amplitude
    w = np.zeros_like(expected)
    for b in np.unique(band_of):
        sel = band_of == b
        sigma2 = np.mean(values[sel] ** 2) + 1e-300
        w[sel] = expected[sel] / sigma2
    return w


def band_index(plan: CarrierPlan) -> np.ndarray:
    """Band number (position among the used bands) of each carrier."""
    sizes = [b["size"] for b in plan.bands if b.get("used")]
    return np.repeat(np.arange(len(sizes)), sizes)


def soft_bits(values: np.ndarray, plan: CarrierPlan, layout: ChipLayout, weights: np.ndarray | None = None) -> np.ndarray:
    """Matched-filter soft value per channel bit (positive = bit 0), from carrier values ``(M,)``."""
    w = plan.weight * plan.amplitude if weights is None else weights
    y = values * layout.signs * w
    data = ~layout.pilot
    return np.bincount(layout.slot[data], weights=y[data], minlength=layout.n_channel)


def _chip_coefficients(transform, plan: CarrierPlan, layout: ChipLayout, antipodal: np.ndarray,
                       boost: np.ndarray) -> np.ndarray:
    slot = np.maximum(layout.slot, 0)
    b = np.where(layout.pilot, 1.0, antipodal[slot] * boost[slot])
    K = sum(band.size for band in transform.bands)
    c = np.zeros((K, 1))
    c[plan.index, 0] = plan.amplitude * layout.signs * b
    return c


def refine_field(transform, channel: Channel, plan: CarrierPlan, layout: ChipLayout, channel_bits: np.ndarray,
                 field: np.ndarray, *, iterations: int = 6, margin: float = 0.5) -> np.ndarray:
    """Informed embedding: strengthen the channel bits whose unattacked reading is weak.

    The unattacked round trip (vertices, then back to the samples) is deterministic, so the
    embedder reads its own mark back and gives more amplitude to every bit whose soft value falls
    below ``margin`` × the median (or has the wrong sign), a few rounds. The caller rescales the
    result to the distortion budget, so the total energy stays what was asked.
    """
    antipodal = 1.0 - 2.0 * np.asarray(channel_bits, dtype=np.float64)
    boost = np.ones(layout.n_channel)
    out = field
    for _ in range(iterations):
        values = chip_values(transform, plan, channel.roundtrip(out))
        weights = combining_weights(values, plan, band_index(plan))
        soft = soft_bits(values, plan, layout, weights) * antipodal
        med = np.median(soft)
        if med <= 0:
            break
        weak = soft < margin * med
        if not weak.any():
            break
        boost[weak] *= 1.6
        out = transform.synthesize(_chip_coefficients(transform, plan, layout, antipodal, boost))[:, 0]
    return out


def supports_matched(transform, channel: Channel) -> bool:
    """Whether :func:`matched_displacement` applies: a transform with a linear ``analysis_matrix``
    and a channel that reads the vertices at the samples (``to_samples``)."""
    return callable(getattr(transform, "analysis_matrix", None)) and getattr(channel, "to_samples", None) is not None


def matched_displacement(transform, channel: Channel, plan: CarrierPlan, layout: ChipLayout,
                         channel_bits: np.ndarray) -> np.ndarray:
    """Vertex displacement ``(n, 3)`` (unscaled) along the adjoint of the extraction's read-out.

    Extraction reads chip ``k`` as ``r_k = <a_k, read_back(u)>`` (``a_k`` the analysis row of the
    carrier). With the keyed chip values ``c`` (:func:`synthesize_field`'s), the displacement
    ``u = W^-1 Σ_k c_k ∇_u r_k`` (``W`` the normalized vertex areas of the distortion measure)
    would maximize ``Σ_k c_k r_k`` per unit of area-weighted energy, where synthesizing the chips
    and interpolating them onto the vertices loses what the vertices cannot carry back. ``W^-1``
    moves the smallest vertices far (on spot.obj up to 7.7e-3 of the diagonal against the
    synthesis' 8.7e-4), so the weighting is tempered to ``W^-1/2``: the 99th percentile and the
    plain RMS of the vertex displacements stay within 20 % of the synthesis' (at most 3× at the
    largest), and on five meshes of about 3,000 vertices under 0.1 % noise the channel bit error
    rate falls from 0.22 to 0.13 on the cows (``benchmarks/bench_real_assets.py``), as with ``W^-1``.
    """
    antipodal = 1.0 - 2.0 * np.asarray(channel_bits, dtype=np.float64)
    c = _chip_coefficients(transform, plan, layout, antipodal, np.ones(layout.n_channel))
    z = np.asarray(transform.analysis_matrix().T @ c).reshape(-1)  # adjoint of the analysis
    u = channel.to_samples.T @ (z[:, None] * channel.normals)  # adjoint of read_back
    areas = np.asarray(channel.areas, dtype=np.float64)
    return u / np.sqrt(np.maximum(areas / max(float(areas.mean()), 1e-300), 1e-12))[:, None]


def measured_weights(transform, channel: Channel, plan: CarrierPlan, layout: ChipLayout, channel_bits: np.ndarray,
                     displacement: np.ndarray) -> np.ndarray:
    """Per-carrier matched-filter weights ``(M,)``: each band's mean unattacked chip reading over its amplitude.

    The decoder's expected chip is ``weight × amplitude``; for a displacement that is not the
    synthesis of the chips (:func:`matched_displacement`) the band's round-trip gain is not that
    mean, so it is measured: ``mean_k(r_k s_k b_k) / amplitude`` over the band's carriers (``b``
    the channel bit, +1 on the pilot), normalized to a largest weight of 1 and kept positive.
    """
    antipodal = 1.0 - 2.0 * np.asarray(channel_bits, dtype=np.float64)
    expected_sign = layout.signs * np.where(layout.pilot, 1.0, antipodal[np.maximum(layout.slot, 0)])
    values = chip_values(transform, plan, channel.read_back(displacement)) * expected_sign
    band = band_index(plan)
    mean = np.bincount(band, weights=values) / np.maximum(np.bincount(band), 1)
    w = mean[band] / plan.amplitude
    top = float(w.max()) if w.size and w.max() > 0 else 1.0
    return np.maximum(w / top, 1e-6)
