"""The SMI 2010 benchmark at its own budget: 64 bits at MRMS <= 1e-4 of the diagonal, decoded exactly (issue 14).

    .venv/bin/python benchmarks/bench_smi2010.py [--models spot horse] [--skip crop-50%] [--quick]
        [--mrms 1e-4] [--ecc auto] [--min-gain 0.15] [--bands approximation detail-4] [--embedding matched]
        [--min-chips 8] [--layer-bits 0] [--levels 3] [--wavelet butterfly-lifting]
        [--drop-bands approximation] [--band-power 1] [--band-snr] [--out runs/bench-smi2010.json]

The attacks of Wang, Lavoué, Denis and Baskurt (SMI 2010) at the benchmark's own strengths: noise
0.05/0.1/0.3/0.5 %, Laplacian smoothing 5/10/30/50 steps (lambda 0.1), quantization 11..7 bits,
simplification to 90/70/50/30/10 % of the faces, one Loop and one midpoint subdivision, cropping 10/30/50 %,
Draco (its stage's defaults), element reordering and 3 random similarities. Published blind 64-bit methods
reach BER 0.14-0.45 at these strengths.

Per model: a fixed random 64-bit payload, embedded with the ``target_rms`` that makes the measured MRMS
(``surface_distance_summary(...)["mrms"]``, relative to the diagonal) at most ``--mrms``: one embedding at a
first guess, then one rescaled embedding (the displacement is linear in ``target_rms``). Prints the MRMS,
Hausdorff and MSDM2 surrogate reached, then per attack: bit errors, detection, log10 p, the channel BER, the
registration residual; finally ``exact: X of Y`` (every payload bit right and the CRC holding). Writes JSON to
``runs/bench-smi2010.json``.

With the default embed settings the mark is made by ``api.embed`` (the shipped ``embed`` pipeline). The
embed-side options (``--ecc``, ``--min-gain``, ``--min-chips``, ``--layer-bits``, ``--embedding``: EmbedSettings
fields that pipeline does not expose; ``--bands``, ``--drop-bands``, ``--band-power``: the carrier plan) run the
same stages directly (``mesh.prepare``, ``domain.carrier:auto``,
:func:`meshmark.plugins.watermark.embed.embed_spread`), which with the defaults gives the same bytes as
``api.embed``. ``--band-snr`` adds the diagnostics of :func:`chip_diagnostics` (realized Eb/N0 per payload bit,
per-band chip SNR) and, for noise and quantization, :func:`white_noise_ceiling_db` (what an ideal reading of
the same displacement would reach). The first line printed names the extractor that ran
(:func:`extractor_version`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.flow import StageContext  # noqa: E402
from meshmark.plugins import api  # noqa: E402
from meshmark.plugins.attack import codec, connectivity, geometric, noise  # noqa: E402
from meshmark.plugins.io import read_mesh  # noqa: E402
from meshmark.plugins.mesh import Mesh  # noqa: E402
from meshmark.plugins.metric.distance import surface_distance_summary  # noqa: E402
from meshmark.plugins.metric.perceptual import msdm2  # noqa: E402
from meshmark.plugins.register.stages import align_stage  # noqa: E402
from meshmark.plugins.watermark.extract import extract_marks  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"
DEFAULT_MODELS = ["spot", "cow-libigl", "bunny-libigl", "armadillo-odedstein", "stanford-bunny", "horse"]
KEY = "benchmark key: correct horse battery staple"
N_BITS = 64
PAYLOAD_SEED = 64
#: first guess of target_rms / MRMS (measured: 1.33 on spot, 1.45 on cow-libigl, 1.33 on horse)
RMS_PER_MRMS = 1.35
#: the rescaled embedding aims this far below the budget (the MRMS is sampled, not exactly linear)
MARGIN = 0.97

#: SMI 2010 strengths: the full list, and --quick (the strongest of each family, plus the codecs)
STRENGTHS = {
    "noise": [0.0005, 0.001, 0.003, 0.005],
    "smooth": [5, 10, 30, 50],
    "quantize": [11, 10, 9, 8, 7],
    "simplify": [0.9, 0.7, 0.5, 0.3, 0.1],
    "crop": [0.1, 0.3, 0.5],
    "similarity": [1, 2, 3],
}
QUICK = {"noise": [0.005], "smooth": [50], "quantize": [7], "simplify": [0.1], "crop": [0.5], "similarity": [1]}


def attack_list(quick: bool = False) -> dict:
    """Name -> ``fn(V, F) -> (V', F')`` for every SMI 2010 attack and strength (``quick``: the strongest)."""
    s = QUICK if quick else STRENGTHS
    out = {"reorder": lambda V, F: connectivity.reorder(V, F, seed=1)}
    for x in s["noise"]:
        out[f"noise-{100 * x:g}%"] = lambda V, F, x=x: noise.uniform_noise(V, F, x, seed=1)
    for k in s["smooth"]:
        out[f"smooth-{k}"] = lambda V, F, k=k: noise.laplacian_smooth(V, F, k, 0.1)
    for b in s["quantize"]:
        out[f"quantize-{b}"] = lambda V, F, b=b: noise.quantize(V, F, b)
    for r in s["simplify"]:
        out[f"simplify-{100 * r:g}%"] = lambda V, F, r=r: connectivity.simplify(V, F, r)
    out["subdivide-loop"] = lambda V, F: connectivity.subdivide(V, F, "loop", 1)
    out["subdivide-midpoint"] = lambda V, F: connectivity.subdivide(V, F, "midpoint", 1)
    for c in s["crop"]:
        out[f"crop-{100 * c:g}%"] = lambda V, F, c=c: connectivity.crop(V, F, c, seed=1)
    out["draco"] = lambda V, F: codec.draco(V, F)  # the attack.draco stage's defaults (11 bits)
    for seed in s["similarity"]:
        out[f"similarity-{seed}"] = lambda V, F, seed=seed: geometric.random_similarity(V, F, seed)
    return out


def payload_bits(n_bits: int = N_BITS) -> str:
    """The fixed random payload, as a ``"0101..."`` string."""
    return "".join(map(str, np.random.default_rng(PAYLOAD_SEED).integers(0, 2, n_bits)))


class DirectEmbedder:
    """The embed pipeline's stages run directly, with EmbedSettings fields the pipeline does not expose.

    The carrier domain (preparation, spherical map, sampling, wavelets) is built once per mesh; each
    :meth:`embed` is then only the spread embedding.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, name: str = "mesh", *, wavelet: str = "butterfly-lifting",
                 levels: int = 3):
        from meshmark.plugins.domain.stages import carrier_auto
        from meshmark.plugins.prepare.stages import prepare

        context = StageContext(node="bench-smi2010")
        prepared = prepare(Mesh(V, F, name=name), context=context)
        self.coefficients = carrier_auto(prepared, wavelet=wavelet, levels=levels, context=context)
        self.prepared = getattr(self.coefficients, "prepared", None) or prepared

    def embed(self, bits: str, key: str, settings, bands: list[str] | None = None, *, drop: list[str] = (),
              band_power: float = 1.0):
        """The :class:`~meshmark.plugins.watermark.embed.Marked` mesh of *bits* under *settings*.

        *bands*: the carrier bands by name (``spread.plan_carriers(bands=...)``), else those of
        ``embed.plan_for_payload`` less the *drop* bands (``"finest"``: its finest band). *band_power*:
        chip amplitudes ``gain^p / sqrt(energy)`` per band (``plan_carriers`` uses ``p = 1``; ``p = 0``
        gives every carrier the same vertex energy, moving budget to the many weaker fine-band carriers;
        ``p = 2`` moves it to the coarse bands)."""
        from meshmark.plugins.prepare import lift_to_input
        from meshmark.plugins.watermark import embed as E
        from meshmark.plugins.watermark import spread
        from meshmark.plugins.watermark.channel import Channel
        from meshmark.plugins.watermark.payload import Payload

        sampling, transform = self.coefficients.sampling, self.coefficients.transform
        payload = Payload.from_bits(bits)
        channel = Channel.from_sampling(sampling)
        plan = E.plan_for_payload(transform, channel, settings, payload.n_bits)
        if bands or drop:
            used = [b["name"] for b in plan.bands if b["used"]]
            drop = {used[-1] if name == "finest" else name for name in drop}
            names = list(bands) if bands else [name for name in used if name not in drop]
            plan = spread.plan_carriers(transform, channel, bands=names, gains=plan.bands)
        if band_power != 1.0:
            gain = np.repeat([b["gain"] for b in plan.bands if b["used"]], [b["size"] for b in plan.bands if b["used"]])
            plan = dataclasses.replace(plan, amplitude=plan.amplitude * gain ** (band_power - 1.0))
        disp, record, report = E.embed_spread(sampling, transform, payload, key, settings, planned=(channel, plan))
        lifted = lift_to_input(disp, self.prepared.input_index)
        source = self.prepared.input
        return E.Marked(source.replace(V=source.V + lifted), record, payload, report, lifted)


def embed_settings(args, target_rms: float):
    """The EmbedSettings of the command line's embed options (None: the defaults, run through ``api.embed``)."""
    from meshmark.plugins.watermark.embed import EmbedSettings

    asked = {"ecc": args.ecc, "min_gain": args.min_gain, "embedding": args.embedding, "min_chips": args.min_chips,
             "layer_bits": args.layer_bits}
    asked = {k: v for k, v in asked.items() if v is not None}
    if not asked and not args.bands and not args.drop_bands and args.band_power == 1.0:
        return None
    return EmbedSettings(target_rms=target_rms, **asked)


def embed_at_budget(V, F, name: str, bits: str, args) -> tuple:
    """Embed so the measured MRMS is at most ``args.mrms``: a first guess, then one rescaled embedding."""
    direct = None
    domain = {k: v for k, v in (("wavelet", args.wavelet), ("levels", args.levels)) if v is not None}

    def mark(target_rms):
        nonlocal direct
        settings = embed_settings(args, target_rms)
        if settings is None:
            return api.embed((V, F), key=KEY, bits=bits, target_rms=target_rms, params=domain or None)
        if direct is None:
            direct = DirectEmbedder(V, F, name, **domain)
        return direct.embed(bits, KEY, settings, args.bands, drop=args.drop_bands, band_power=args.band_power)

    target = RMS_PER_MRMS * args.mrms
    marked = mark(target)
    dist = surface_distance_summary(V, F, marked.mesh.V, marked.mesh.F, relative=True)
    if not MARGIN * 0.95 * args.mrms <= dist["mrms"] <= args.mrms:
        target *= MARGIN * args.mrms / dist["mrms"]
        marked = mark(target)
        dist = surface_distance_summary(V, F, marked.mesh.V, marked.mesh.F, relative=True)
    return marked, target, dist


#: attack families whose damage is additive noise on the same vertices (the white-noise ceiling applies)
ADDITIVE = ("noise", "quantize")


def chip_diagnostics(aligned: Mesh, marked) -> dict:
    """What the decoder sees: per-band chip SNR and the realized Eb/N0 of the payload.

    ``band_snr``: ``{band: mean / std}`` of each band's chip values times their expected signs (keyed
    sign and channel bit, +1 on the pilot), from the reading and band regression of
    :func:`~meshmark.plugins.watermark.extract.decode_reading` itself (per chip: a channel bit of ``c``
    chips of SNR ``s`` has SNR ``s sqrt(c)``). ``ebn0_db``: the coded bits' soft values (repeats summed)
    as ``d = mean / std`` of soft value times expected sign, ``Eb/N0 = d² n_coded / (2 n_payload)`` per
    payload bit (the CRC and tail counted as overhead); about 2 dB decodes 64 bits.
    """
    from meshmark.plugins.watermark import spread
    from meshmark.plugins.watermark.extract import decode_reading, read_suspect

    record = marked.record
    h, a = record.header, record.arrays
    reading = read_suspect(aligned.V, aligned.F, record, pose_model=aligned.meta["registration"].get("kind", "similarity"))
    _, _, _, soft, code = decode_reading(reading, record, KEY)
    plan = spread.CarrierPlan(np.asarray(a["carriers"]), np.asarray(a["amplitude"]), np.asarray(a["weight"]), h["bands"])
    values, _ = reading.cache[("spread", h["salt"], plan.size)]
    layers = (h.get("layers") or [{}])[0].get("code")
    layout = spread.chip_layout(record.stretched_key(KEY), record.salt, plan.size, int(code.n_coded), float(h["pilot_fraction"]),
                                **({"n_layer": int(layers["n_coded"]), "layer_fraction": float(h["layers"][0]["fraction"])}
                                   if layers else {}))
    coded = code.encode(marked.payload.bits)
    payload_chip = layout.pilot | (layout.slot < code.n_coded)  # the short layer's chips left out
    slot = np.clip(layout.slot, 0, code.n_coded - 1)
    v = (values * layout.signs * np.where(layout.pilot, 1.0, 1.0 - 2.0 * coded[slot]))[payload_chip]
    band = spread.band_index(plan)[payload_chip]
    names = [b["name"] for b in h["bands"] if b.get("used")]
    snr = {names[b]: round(float(v[band == b].mean() / max(v[band == b].std(), 1e-300)), 3) for b in range(len(names))}
    x = soft[:code.n_coded] * (1.0 - 2.0 * coded)
    if code.kind == "conv+rep":
        x = np.bincount(np.arange(code.n_coded) % code.n_base, weights=x, minlength=code.n_base)
    d = float(x.mean() / max(x.std(), 1e-300))
    ebn0 = max(d, 1e-9) ** 2 * x.size / (2.0 * code.n_payload)
    return {"band_snr": snr, "ebn0_db": round(10.0 * np.log10(ebn0), 2)}


def white_noise_ceiling_db(marked, Va: np.ndarray) -> float:
    """Eb/N0 (dB, per payload bit) an ideal matched filter on the vertices would reach against additive
    attack noise: ``sum_v (u_v . n_v)² / sigma² / (2 n_payload)``, with ``u`` the mark's displacement,
    ``n`` the unmarked vertex normals and ``sigma`` the std of the attack's displacement along them
    (vertices kept, e.g. noise and quantization). For white noise no linear mark of the same
    displacement does better, whatever its carriers: a case far below about 2 dB cannot be decoded at
    this budget by any embed-side change."""
    from meshmark.plugins.geometry import vertex_normals

    V, F = marked.mesh.V, marked.mesh.F
    V0 = V - marked.displacement
    normals = vertex_normals(V0, F)
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    mark = np.einsum("ij,ij->i", marked.displacement, normals)[used]
    attack = np.einsum("ij,ij->i", Va - V, normals)[used]
    ebn0 = float(np.sum(mark**2) / max(float(attack.var()), 1e-300) / (2.0 * marked.payload.n_bits))
    return round(10.0 * np.log10(max(ebn0, 1e-12)), 2)


def extractor_version() -> str:
    """Which extractor ran: the git HEAD and a hash of the extraction modules as they are in the tree."""
    import hashlib
    import subprocess

    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=False).stdout.strip()
    except OSError:
        head = "?"
    digest = hashlib.sha256()
    for name in ("extract.py", "hosts.py", "channel.py", "detect.py"):
        path = ROOT / "plugins" / "watermark" / name
        if path.exists():
            digest.update(path.read_bytes())
    return f"HEAD {head or '?'}, plugins/watermark/{{extract,hosts,channel,detect}}.py sha256 {digest.hexdigest()[:12]}"


def run_attack(fn, marked, snr: bool = False, additive: bool = False) -> dict:
    """Attack the marked mesh, register it to the record's reference and extract: one table row
    (with *snr*, :func:`chip_diagnostics` too, and for an *additive* attack the
    :func:`white_noise_ceiling_db`)."""
    t0 = time.perf_counter()
    Va, Fa = fn(marked.mesh.V, marked.mesh.F)
    attack_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    aligned = align_stage(Mesh(Va, Fa, name="suspect"), marked.record.reference)
    reg = aligned.meta["registration"]
    found = extract_marks(aligned.V, aligned.F, marked.record, KEY, registration=reg, bits_in=marked.payload.bits)
    s = found.summary()
    return {"bit_errors": s.get("bit_errors"), "detected": s["detected"], "crc_ok": s["crc_ok"],
            "exact": bool(s.get("bit_errors") == 0 and s["payload_readable"]),
            "log10_p": round(float(s["log10_p"]), 1),
            "channel_ber": None if s.get("channel_ber") is None else round(float(s["channel_ber"]), 4),
            "residual_rel": reg["residual_rel"], "poses": len(reg["candidates"]),
            "host_steps": found.registration.get("host_smoothing_steps"),
            "short_layer_decoded": [x["decoded"] for x in s["layers"][1:]] or None,
            "attack_seconds": round(attack_seconds, 2), "extract_seconds": round(time.perf_counter() - t0, 2),
            **(chip_diagnostics(aligned, marked) if snr else {}),
            **({"ceiling_db": white_noise_ceiling_db(marked, Va)} if snr and additive else {})}


def _row_text(name: str, r: dict) -> str:
    ber = "-" if r["channel_ber"] is None else f"{r['channel_ber']:.3f}"
    return (f"{name:20s} {str(r['bit_errors']):>6s} {str(r['detected']):>5s} {str(r['exact']):>5s} "
            f"{r['log10_p']:8.1f} {ber:>7s} {r['residual_rel']:9.2e} {str(r['host_steps']):>5s} "
            f"{r['attack_seconds']:6.2f} {r['extract_seconds']:7.2f}"
            + (f"  short layer {'read' if all(r['short_layer_decoded']) else 'lost'}" if r.get("short_layer_decoded") else "")
            + (f"  Eb/N0 {r['ebn0_db']:5.1f} dB" if "ebn0_db" in r else "")
            + (f" (ceiling {r['ceiling_db']:5.1f})" if "ceiling_db" in r else "")
            + ("".join(f"  {b} {v:.3f}" for b, v in r["band_snr"].items()) if "band_snr" in r else ""))


def _layer_text(report: dict) -> str:
    layer = report.get("short_layer") or {}
    return f"{layer['bits']} bits on {layer['fraction']:g} of the carriers" if layer.get("bits") else "none"


def run_model(model: str, attacks: dict, args) -> dict | None:
    """Embed one model at the budget and run every attack on it; prints its table."""
    path = MODELS / f"{model}.obj"
    if not path.exists():
        print(f"skip {model}: {path} not found")
        return None
    V, F, _ = read_mesh(path)
    t0 = time.perf_counter()
    try:
        marked, target, dist = embed_at_budget(V, F, model, payload_bits(), args)
    except ValueError as exc:  # over capacity with these embed options (e.g. --bands too few for 64 bits)
        print(f"skip {model}: {exc}")
        return None
    perceptual = msdm2(marked.mesh.V, marked.mesh.F, V, F)
    rep = marked.report
    print(f"\n{model}: {len(V)} vertices, {N_BITS} bits, target_rms {target:.3e} -> MRMS {dist['mrms']:.3e}, "
          f"Hausdorff {dist['hausdorff']:.2e}, MSDM2 surrogate {perceptual:.4f}; code {rep['code']}, "
          f"{rep['channel_bits']} channel bits on {rep['carriers']} carriers, embedding {rep.get('embedding')}, "
          f"bands {[b['name'] for b in rep['bands'] if b.get('used')]}, short layer {_layer_text(rep)} "
          f"({time.perf_counter() - t0:.1f} s)")
    print(f"{'attack':20s} {'errors':>6s} {'det':>5s} {'exact':>5s} {'log10p':>8s} {'chanBER':>7s} "
          f"{'residual':>9s} {'host':>5s} {'att s':>6s} {'ext s':>7s}")
    rows = {}
    for name, fn in attacks.items():
        rows[name] = run_attack(fn, marked, args.band_snr, name.startswith(ADDITIVE))
        print(_row_text(name, rows[name]), flush=True)
    exact = sum(r["exact"] for r in rows.values())
    print(f"{model}: exact {exact} of {len(rows)}")
    return {"vertices": len(V), "target_rms": target, "mrms_rel": dist["mrms"], "hausdorff_rel": dist["hausdorff"],
            "msdm2": perceptual, "code": rep["code"], "channel_bits": rep["channel_bits"], "carriers": rep["carriers"],
            "embedding": rep.get("embedding"), "bands": [b["name"] for b in rep["bands"] if b.get("used")],
            "short_layer": rep.get("short_layer"),
            "attacks": rows}


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=DEFAULT_MODELS)
    parser.add_argument("--skip", nargs="*", default=[], help="attack names to skip (e.g. crop-50%%)")
    parser.add_argument("--quick", action="store_true", help="only the strongest strength of each attack")
    parser.add_argument("--mrms", type=float, default=1e-4, help="MRMS budget relative to the diagonal")
    parser.add_argument("--ecc", choices=["auto", "none", "conv", "conv+rep"], default=None)
    parser.add_argument("--min-gain", type=float, default=None, help="EmbedSettings.min_gain (band-gain rule)")
    parser.add_argument("--bands", nargs="+", default=None, help="carrier bands by name (plan_carriers bands=)")
    parser.add_argument("--wavelet", choices=["linear", "linear-lifting", "butterfly", "butterfly-lifting"], default=None,
                        help="the embed pipeline's wavelet param (default butterfly-lifting)")
    parser.add_argument("--levels", type=int, default=None, help="the embed pipeline's levels param (default 3)")
    parser.add_argument("--layer-bits", type=int, default=None, help="EmbedSettings.layer_bits (0: no short layer)")
    parser.add_argument("--drop-bands", nargs="+", default=[], help="bands left out of the default plan ('finest': its finest)")
    parser.add_argument("--band-power", type=float, default=1.0, help="chip amplitude gain^p / sqrt(energy)")
    parser.add_argument("--embedding", choices=["matched", "synthesis"], default=None)
    parser.add_argument("--min-chips", type=int, default=None, help="EmbedSettings.min_chips (chips per bit)")
    parser.add_argument("--band-snr", action="store_true", help="also print the realized Eb/N0, each band's chip SNR and (noise, quantization) the white-noise ceiling")
    parser.add_argument("--out", default=str(ROOT / "runs" / "bench-smi2010.json"))
    args = parser.parse_args(argv)
    if not 0 < args.mrms < 0.1:
        parser.error(f"--mrms must be in (0, 0.1) of the diagonal, got {args.mrms}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    attacks = {k: v for k, v in attack_list(args.quick).items() if k not in args.skip}
    out = {"settings": {k: v for k, v in vars(args).items() if k not in ("models", "out")}, "models": {}}
    version = extractor_version()
    print(f"extractor: {version}")
    out["extractor"] = version
    t0 = time.perf_counter()
    for model in args.models:
        result = run_model(model, attacks, args)
        if result is not None:
            out["models"][model] = result
    rows = [r for m in out["models"].values() for r in m["attacks"].values()]
    exact = sum(r["exact"] for r in rows)
    print(f"\nexact: {exact} of {len(rows)} (budget MRMS <= {args.mrms:g}, {N_BITS} bits; "
          f"{time.perf_counter() - t0:.0f} s)")
    out["exact"], out["cases"] = exact, len(rows)
    target = Path(args.out)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
