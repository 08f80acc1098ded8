"""Stages of the watermark family: payload, embed (spread | paper), records, extract."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Literal

import numpy as np
from meshmark.flow import StageContext, hookimpl, stage
from meshmark.flow.files import check_outputs, write_group
from meshmark.flow.templates import format_template
from meshmark.plugins.mesh import Mesh, bounding_box_diagonal
from meshmark.plugins.prepare import Prepared, lift_to_input
from meshmark.plugins.watermark import embed as E
from meshmark.plugins.watermark import keys
from meshmark.plugins.watermark import record as R
from meshmark.plugins.watermark.detect import DEFAULT_THRESHOLD
from meshmark.plugins.watermark.extract import Extraction, extract_marks
from meshmark.plugins.watermark.payload import Payload, builtin_logo

EccKind = Literal["auto", "none", "conv", "conv+rep"]
LOGO_SHARE = 4


@dataclasses.dataclass(frozen=True)
class PayloadSpec:
    """What to embed, as asked; a logo sized to the mesh's capacity is resolved at embedding."""

    kind: str
    text: str | None = None
    image: str | None = None
    bits: str | None = None
    logo_size: int = 0

    def resolve(self, capacity_bits: int) -> Payload:
        if self.kind == "text":
            return Payload.from_text(self.text)
        if self.kind == "bits":
            return Payload.from_bits(self.bits)
        if self.kind == "image":
            return Payload.from_image(self.image, size=self.logo_size or None)
        # sized to a quarter of the capacity: ~32 chips per pixel keep the unattacked BER at zero
        # (at least 16x16 when the capacity allows it at all)
        side = self.logo_size or min(128, max(int(math.isqrt(max(capacity_bits // LOGO_SHARE, 0))),
                                              16 if capacity_bits >= 256 else 0))
        if side < 16:
            raise ValueError(f"this mesh carries {capacity_bits} bits at this distortion: too few for a logo "
                             "(16x16 = 256 bits at least); embed a short message or bits instead, or a finer mesh")
        return Payload("image", (builtin_logo((side, side)) > 127).astype(np.uint8).reshape(-1), (side, side))

    def describe(self) -> dict:
        return {"kind": self.kind, "logo_size": self.logo_size}


@stage("watermark.payload", "default")
def payload(
    *,
    message: str | None = None,
    image: str | None = None,
    bits: str | None = None,
    logo_size: int = 0,
    context: StageContext,
) -> PayloadSpec:
    """The payload: a text/key (``message``), an image file (``image``), raw ``bits``, or — when
    none is given — meshmark's built-in logo, ``logo_size`` pixels square (0: as large as the mesh
    carries, at most 128)."""
    given = [n for n, v in (("message", message), ("image", image), ("bits", bits)) if v not in (None, "")]
    if len(given) > 1:
        raise ValueError(f"give one payload, got {', '.join(given)}")
    if message:
        spec = PayloadSpec("text", text=message)
    elif image:
        path = context.input_path(image)
        if not path.exists():
            raise FileNotFoundError(f"payload image {image!r} not found")
        spec = PayloadSpec("image", image=str(path), logo_size=logo_size)
    elif bits:
        Payload.from_bits(bits)  # validate now
        spec = PayloadSpec("bits", bits=bits)
    else:
        spec = PayloadSpec("logo", logo_size=logo_size)
    return spec


def _settings(target_rms, ecc, pilot_fraction, min_gain, min_chips, force) -> E.EmbedSettings:
    return E.EmbedSettings(target_rms=target_rms, ecc=ecc, pilot_fraction=pilot_fraction, min_gain=min_gain,
                           min_chips=min_chips, force=force)


def _marked(prepared: Prepared, disp: np.ndarray, record: E.WatermarkRecord, pl: Payload, report: dict) -> E.Marked:
    source = prepared.input
    lifted = lift_to_input(disp, prepared.input_index)
    V = source.V + lifted
    diag = bounding_box_diagonal(source.V)
    report = dict(report)
    report.update(vertices=source.n_vertices, faces=source.n_faces,
                  hausdorff_rel=float(np.sqrt((lifted**2).sum(1)).max() / diag) if diag else 0.0)
    mesh = source.replace(V=V, meta={"watermark": {k: v for k, v in report.items() if k != "bands"}})
    return E.Marked(mesh, record, pl, report, lifted)


class EmbedVerificationError(ValueError):
    """The embedder could not read its own mark back from the unattacked marked mesh."""


VERIFY_MAX_P = 1e-3
VERIFY_EXACT_MAX = 200_000


def _read_back(marked: E.Marked, disp: np.ndarray, key: str):
    """The unattacked marked surface read at the record's samples by barycentric interpolation
    (what an exact closest-point reading gives), decoded: for meshes too large for a cheap
    closest-point pass."""
    from meshmark.plugins.watermark.extract import Extraction, Reading, combined_p_value, decode_reading

    rec = marked.record
    a = rec.arrays
    corners = np.asarray(a["F"])[np.asarray(a["sample_face"])]
    bary = np.asarray(a["sample_bary"])
    moved = np.einsum("ij,ijk->ik", bary, disp[corners])
    contained = rec.sample_contained()
    field = np.where(contained, np.einsum("ij,ij->i", moved, np.asarray(a["normals"])), 0.0)
    P = rec.sample_points()
    reading = Reading(field, contained, P + moved, 0, float(1.0 - contained.mean()))
    det, bits, crc_ok, _, code = decode_reading(reading, rec, key, bits_in=marked.payload.bits)
    p_value, log10_p = combined_p_value(det, crc_ok, int(code.crc_width))
    return Extraction(True, bool(p_value < 1e-6), p_value, log10_p, float(det.z), bits.astype(np.int8), None,
                      crc_ok, {}, 0.0, 0.0)


def _verify(marked: E.Marked, key: str, disp: np.ndarray) -> dict:
    """Read the mark back from the marked mesh itself (no attack); refuse a mark that is not there.

    A mesh can take the displacement and still not carry the mark (a non-bijective map folding the
    samples, a mesh far coarser than the sampling): embedding says so instead of returning a
    marked mesh nobody could verify. Refused: p above ``VERIFY_MAX_P``, a failed CRC, or (no error
    correction) more than 10 % wrong bits. A mark weaker than the default detection threshold is
    accepted with ``weak`` set (the stage warns).
    """
    from meshmark.plugins.watermark.extract import extract_marks

    if marked.mesh.n_vertices > VERIFY_EXACT_MAX:
        found = _read_back(marked, disp, key)  # no million closest-point queries on large meshes
    else:
        found = extract_marks(marked.mesh.V, marked.mesh.F, marked.record, key, bits_in=marked.payload.bits,
                              host_search=False)
    errors = int(np.sum(found.bits_out != np.asarray(marked.payload.bits).astype(np.int8)))
    coded = marked.record.header["code"]["kind"] != "none"
    if found.p_value > VERIFY_MAX_P or (coded and not found.crc_ok) or errors > 0.1 * marked.payload.n_bits:
        raise EmbedVerificationError(
            f"the mark does not read back from the marked mesh itself (p = {found.p_value:.2g}, "
            f"{errors} of {marked.payload.n_bits} bits wrong): this mesh cannot carry this payload at "
            f"target_rms {marked.record.header['target_rms']:g}; try a smaller payload, a larger "
            "target_rms, or a bijective parameterizer (nothing was written)"
        )
    return {"p_value": found.p_value, "log10_p": found.log10_p, "bit_errors": errors, "weak": not found.detected}


def domain_min_chips(sampling) -> int:
    """Chips per channel bit a domain needs at least: the sphere's samples outnumber the mesh's
    degrees of freedom (8), the spectral domain's carriers are independent (2)."""
    return int(getattr(sampling, "min_chips", E.EmbedSettings().min_chips))


def _domain_report(sampling) -> dict:
    describe = getattr(sampling, "describe", None)
    return {"carrier_domain": describe()} if callable(describe) else {}


def _embed(embedder, coefficients, prepared, spec: PayloadSpec, key: str, settings: E.EmbedSettings,
           verify: bool = True) -> E.Marked:
    """Embed on the coefficients' domain; a spherical mark chosen by ``domain.carrier:auto`` that
    the mesh cannot carry (no band survives, over capacity, no read-back) goes to the spectral
    domain instead (the report's ``fallback`` says why)."""
    try:
        return _embed_on(embedder, coefficients, prepared, spec, key, settings, verify)
    except Exception as exc:  # noqa: BLE001 - an internal error of the spherical path, too
        if not getattr(coefficients, "auto", False) or getattr(coefficients, "domain", "") != "sphere":
            raise
        from meshmark.plugins.domain.stages import spectral_coefficients

        try:
            marked = _embed_on(embedder, spectral_coefficients(prepared), prepared, spec, key, settings, verify)
        except ValueError:
            if isinstance(exc, E.CapacityExceeded):  # the capacity inspect reported is the sphere's
                raise exc from None
            raise
        marked.report["fallback"] = f"spherical domain: {exc}"
        return marked


def _embed_on(embedder, coefficients, prepared, spec: PayloadSpec, key: str, settings: E.EmbedSettings,
              verify: bool = True) -> E.Marked:
    prepared = getattr(coefficients, "prepared", None) or prepared  # the carrier's own preparation, if any
    sampling, transform = coefficients.sampling, coefficients.transform
    if settings.min_chips == 0:  # the domain's default: 8 on the sphere, 2 on the spectral domain
        settings = dataclasses.replace(settings, min_chips=domain_min_chips(sampling))
    extra = {}
    if spec.kind == "logo":
        from meshmark.plugins.watermark.channel import Channel

        channel = Channel.from_sampling(sampling)
        plan = E.plan_for_payload(transform, channel, settings, 256)  # the smallest logo, 16 x 16
        cap = E.capacity(plan, settings)
        pl = spec.resolve(cap["payload_bits_coded"] if settings.ecc != "none" else cap["payload_bits_uncoded"])
        if embedder is E.embed_spread:
            extra["planned"] = (channel, plan)  # sized with it: do not plan twice
    else:
        pl = spec.resolve(0)
    disp, record, report = embedder(sampling, transform, pl, key, settings, **extra)
    filled = getattr(prepared, "filled", None)
    if filled is not None and len(filled) == len(record.arrays["F"]) and np.any(filled):
        record.arrays["filled"] = np.ascontiguousarray(filled, dtype="u1")  # hole patches: extraction smooths without them
    report = {**report, "domain": getattr(sampling, "domain", "sphere"), **_domain_report(sampling)}
    marked = _marked(prepared, disp, record, pl, report)
    if verify:
        marked.report["verified"] = _verify(marked, key, disp)
    return marked


def _warn_weak(marked: E.Marked, context: StageContext) -> E.Marked:
    v = marked.report.get("verified")
    if v and v["weak"]:
        context.warn(f"{marked.mesh.name}: the mark reads back with p = {v['p_value']:.2g} only, above the default "
                     "detection threshold 1e-06: extraction may not detect it (a larger mesh or target_rms helps)")
    return marked


@dataclasses.dataclass(frozen=True)
class KeyStretch:
    """A key stretch started in the background for one salt (:func:`keys.prestretch`); holds no secret."""

    salt: bytes


@stage("watermark.stretch-key", "scrypt")
def stretch_key(prepared: Prepared, *, key: str) -> KeyStretch:
    """Start stretching the key (scrypt, 64 MiB) for this mesh's salt in a background thread, so that it
    runs beside the carrier domain's work (the spherical map) and ``watermark.embed`` finds it done."""
    salt = E.mesh_salt(prepared.mesh.V, prepared.mesh.F)
    if key:
        keys.prestretch(key, salt)
    return KeyStretch(salt)


@stage("watermark.embed", "spread")
def embed_spread(
    coefficients,
    prepared: Prepared,
    payload: PayloadSpec,
    stretch: KeyStretch | None = None,
    *,
    key: str,
    target_rms: float = 3e-4,
    ecc: EccKind = "auto",
    pilot_fraction: float = 0.125,
    min_gain: float = 0.15,
    min_chips: int = 0,
    force: bool = False,
    verify: bool = True,
    layer_bits: int = 32,
    layer_fraction: float = 0.1875,
    layer_required: bool = False,
    embedding: Literal["matched", "synthesis"] = "matched",
    context: StageContext,
) -> E.Marked:
    """Keyed spread-spectrum mark in the transform's bands, along the surface normals.

    Error-correcting code (CRC-16 + K=7 convolutional code, repeated to fill the capacity),
    keyed interleaving and spreading over the bands whose round-trip gain is at least
    ``min_gain`` (weaker bands, down to 0.05, only when the payload needs their capacity), a keyed
    pilot for detection; strength set so the area-weighted RMS displacement
    is ``target_rms`` × the bounding-box diagonal. Output: the input mesh (its own vertex order
    and connectivity) with moved vertices, and the record extraction needs. With ``verify`` the
    mark is read back from the marked mesh before anything is written, and a mesh that cannot
    carry it is refused. ``min_chips`` 0: the carrier domain's own minimum (8 on the sphere, 2 on
    the spectral domain). ``layer_bits`` > 0 adds a short layer: a keyed ``layer_bits``-bit ID
    of the payload with its own CRC on its own keyed ``layer_fraction`` of the carriers, which
    extraction still decodes when the payload cannot be (0: no layer); a mesh that cannot hold it
    beside the payload is marked without it (the report's ``short_layer`` says why), or refused
    with ``layer_required``. ``stretch`` (optional, from
    ``watermark.stretch-key``) only orders the background key stretch before this stage.
    ``embedding`` (sphere only): ``matched`` moves the vertices along the adjoint of the extractor's own
    read-out; ``synthesis`` interpolates the synthesized sample field onto them (the earlier way).
    """
    settings = dataclasses.replace(_settings(target_rms, ecc, pilot_fraction, min_gain, min_chips, force),
                                   layer_bits=layer_bits, layer_fraction=layer_fraction,
                                   layer_required=layer_required, embedding=embedding)
    return _warn_weak(_embed(E.embed_spread, coefficients, prepared, payload, key, settings, verify), context)


@stage("watermark.embed", "paper")
def embed_paper(
    coefficients,
    prepared: Prepared,
    payload: PayloadSpec,
    *,
    key: str,
    target_rms: float = 3e-4,
) -> E.Marked:
    """The paper's rule (eqs. 3.13-3.14): v' = v + g_j F(v) w on the geometry coefficients.

    F = (1/j) sqrt(|γ|) on detail bands, log on the approximation band, along each coefficient's
    own direction; the payload bits repeated over the coefficients by a keyed interleaving with
    keyed signs, a keyed pilot share (1/8) for a calibrated detection; g set by the target RMS
    distortion.
    """
    return _embed(E.embed_paper, coefficients, prepared, payload, key, E.EmbedSettings(target_rms=target_rms, ecc="none"))


def marked_mesh_suffixes() -> tuple[str, ...]:
    """The endings a marked mesh may be written with (those of ``io.write``)."""
    from meshmark.plugins.io.dispatch import SUPPORTED_EXTENSIONS
    from meshmark.plugins.io.document import CONTAINER_EXTENSIONS
    from meshmark.plugins.io.stages import COMPRESSED

    return (*SUPPORTED_EXTENSIONS, *CONTAINER_EXTENSIONS, COMPRESSED)


def check_pair_outputs(mesh_path, record_path, *, force: bool = False, inputs=()) -> list:
    """Check a marked mesh and its record before anything is written (either may be ``None``).

    The mesh's extension must be one ``io.write`` knows; both folders must exist and be writable;
    neither may be an input (*inputs*, and the running pipeline's) nor, without *force*, exist; they
    must be two files.

    Raises
    ------
    ValueError, FileExistsError, FileNotFoundError, PermissionError
        What :func:`meshmark.flow.files.check_outputs` raises, naming the file.
    """
    return check_outputs([mesh_path, record_path], force=force, inputs=inputs, suffixes={0: marked_mesh_suffixes()})


@stage("watermark.write-record", "default")
def write_record(marked: E.Marked, *, path: str = "{name}.mmrec", key: str, mesh_path: str = "",
                 binary: bool = True, recompute_normals: bool = False, context: StageContext) -> E.Marked:
    """Write the record (``.mmrec``: versioned, checksummed, keyed MAC, never the key) beside the mesh.

    With ``mesh_path`` (a template like ``io.write``'s ``path``; ``binary`` and ``recompute_normals`` as
    there) the marked mesh is
    written too, as a pair: both outputs are checked first (the mesh's extension, folders, inputs of
    the run, existing files without ``--force``), then written and renamed together: both files or
    neither.
    """
    fields = {"name": marked.mesh.name, "key": context.key.replace("/", "_")}
    target = context.output_path(format_template(path, fields, what="path template"))
    if not mesh_path:
        R.write_record(target, marked.record.header, marked.record.arrays, key, force=context.force,
                       salt=marked.record.salt)
        return dataclasses.replace(marked, report={**marked.report, "record": str(target)})
    from meshmark.plugins.io.stages import write as write_mesh

    mesh_target = context.output_path(format_template(mesh_path, fields, what="path template"))
    root = Path(context.run_dir).resolve()
    for t in (mesh_target, target):  # sub-folders of the run folder are the run's to make
        if root == t.parent or root in t.parent.parents:
            t.parent.mkdir(parents=True, exist_ok=True)
    protect = (marked.mesh.path,) if marked.mesh.path else ()
    check_pair_outputs(mesh_target, target, force=context.force, inputs=protect)
    with write_group():
        mesh = write_mesh(marked.mesh, path=mesh_path, binary=binary, recompute_normals=recompute_normals,
                          context=context)
        R.write_record(target, marked.record.header, marked.record.arrays, key, force=context.force,
                       salt=marked.record.salt)
    return dataclasses.replace(marked, mesh=mesh, report={**marked.report, "record": str(target),
                                                          "output": mesh.meta.get("written", str(mesh_target))})


@stage("watermark.read-record", "default")
def read_record(*, path: str, key: str, verify: bool = True, context: StageContext) -> E.WatermarkRecord:
    """Read and verify a record file: its checksum now; its key check and keyed MAC with ``verify`` before
    ``watermark.extract`` reads the mark, the key stretch (scrypt) running meanwhile in the background."""
    p = context.input_path(path)
    header, arrays, pending = R.open_record(p)
    if header.get("kind") != E.RECORD_KIND:
        raise R.RecordError(f"{p} is a meshmark record file but not of a watermark (kind {header.get('kind')!r})")
    if not verify:
        return E.WatermarkRecord(header, dict(arrays))
    pending.prestretch(key)
    return E.WatermarkRecord(header, dict(arrays), pending=pending)


@stage("watermark.extract", "default")
def extract(
    suspect: Mesh,
    record: E.WatermarkRecord,
    expected=None,
    *,
    key: str,
    threshold: float = DEFAULT_THRESHOLD,
    erasure_rel: float = 5e-3,
    verify_key: bool = True,
) -> Extraction:
    """Read the mark from a registered suspect: closest-point resampling at the reference samples,
    analysis, keyed correlation, error correction; a detection p-value against ``threshold``.

    ``expected`` (a marked model or a payload) is optional: when given, the result carries the
    embedded bits so metrics can compute the bit error rate.
    """
    bits_in = None
    if expected is not None:
        pl = getattr(expected, "payload", expected)
        bits_in = np.asarray(pl.bits)
    if record.pending is not None:  # the record's key check and HMAC, now that the stretch had time to run
        record.pending.verify(key)
    reg = suspect.meta.get("registration", {})
    return extract_marks(suspect.V, suspect.F, record, key, registration=reg, threshold=threshold,
                         erasure_rel=erasure_rel, verify_key=verify_key, bits_in=bits_in)


@stage("watermark.row", "default")
def row(extraction: Extraction, *, domain: str = "", context: StageContext) -> dict:
    """One flat result row of an extraction (BER, detection, registration) for reports."""
    s = extraction.summary()
    out = {k: s[k] for k in ("decoded", "detected", "p_value", "log10_p", "z", "crc_ok", "erased_fraction")}
    out["extract_seconds"] = s["seconds"]
    reg = s.get("registration") or {}
    out["registration"] = reg.get("kind", "none")
    out["residual_rel"] = reg.get("residual_rel", 0.0)
    if extraction.bits_in is not None:
        n = extraction.bits_in.size
        errors = int(np.sum(extraction.bits_out != extraction.bits_in.astype(np.int8)))
        out.update(bits=n, bit_errors=errors, ber=errors / max(n, 1))
        if extraction.channel_ber is not None:
            out["channel_ber"] = extraction.channel_ber
    out["key"] = context.key
    if domain:
        out["domain"] = domain
    return {k: v for k, v in out.items() if v is not None}


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
