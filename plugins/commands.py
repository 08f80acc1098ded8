"""The mesh commands of the CLI: ``embed``, ``extract``, ``inspect`` (and the compressor's).

Each is a thin wrapper over :mod:`meshmark.plugins.api`, which runs the shipped pipelines.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from meshmark.flow import hookimpl
from meshmark.flow.config import parse_overrides
from meshmark.flow.errors import ExitCode
from meshmark.flow.files import RunInputs

KEY_HELP = ("the secret key; note that a --key value is visible to other users in the process list (ps): "
            "prefer --key-file FILE or the MESHMARK_KEY environment variable")
KEY_FILE_HELP = ("read the key from this UTF-8 file: its whole content is the key, spaces included, "
                 "except one final newline (\\n or \\r\\n)")


def strip_final_newline(text: str) -> str:
    """*text* without one final ``"\\n"`` or ``"\\r\\n"`` (what an editor or ``echo`` appends); nothing else."""
    if text.endswith("\r\n"):
        return text[:-2]
    if text.endswith("\n"):
        return text[:-1]
    return text


def _key(args) -> str:
    """The key of ``--key``, ``--key-file`` or ``MESHMARK_KEY``, used exactly as given (no whitespace stripped
    but a key file's final newline)."""
    key_file = getattr(args, "key_file", None)
    if key_file and getattr(args, "key", None):
        raise ValueError("give the key once: --key or --key-file, not both")
    if key_file:
        try:
            key = strip_final_newline(Path(key_file).read_bytes().decode("utf-8"))  # no newline translation
        except UnicodeDecodeError:
            raise ValueError(f"--key-file {key_file!r} is not UTF-8 text; write the key as UTF-8") from None
        if not key:
            raise ValueError(f"--key-file {key_file!r} holds an empty key; write the key into it")
    else:
        key = args.key or os.environ.get("MESHMARK_KEY", "")
    if not key:
        raise ValueError("a key is required: --key-file FILE, the MESHMARK_KEY environment variable, or --key KEY")
    return key


def _add_key(p):
    p.add_argument("--key", help=KEY_HELP)
    p.add_argument("--key-file", help=KEY_FILE_HELP)


def cmd_embed(args, plugins) -> int:
    from meshmark.plugins import api

    t0 = time.perf_counter()
    given = [x for x in (args.message, args.image, args.bits) if x]
    if len(given) > 1:
        raise ValueError("give one payload: --message, --image or --bits")
    inp, out = Path(args.input), Path(args.output)
    if not inp.exists():
        raise FileNotFoundError(f"input mesh {str(inp)!r} not found")
    inputs = RunInputs([inp])  # by resolved path and by file identity: links of the input count
    if out in inputs:
        raise ValueError(f"refusing to overwrite the input {str(inp)!r}: choose another -o OUTPUT")
    record = Path(args.record) if args.record else out.with_suffix(".mmrec")
    if record in inputs:
        raise ValueError(f"refusing to overwrite the input {str(inp)!r} with the record: choose another --record")
    # the other checks (extension, folders, existing files without --force) run in api.embed before any work
    params = parse_overrides(args.set)
    if getattr(args, "recompute_normals", False):
        params["recompute_normals"] = True
    if getattr(args, "layer_bits", None) is not None:
        params["layer_bits"] = args.layer_bits
    marked = api.embed(inp, key=_key(args), message=args.message, image=args.image, bits=args.bits, output=out,
                       record=record, target_rms=args.target_rms, ecc=args.ecc, force=args.force, params=params)
    r = marked.report
    summary = {
        "output": str(out), "record": str(record),
        "payload_bits": r["payload_bits"], "capacity_bits": r["capacity_bits"], "code": r.get("code"),
        "domain": r.get("domain"),
        "vertices": r["vertices"], "faces": r["faces"], "rms_rel": r["rms_rel"], "hausdorff_rel": r["hausdorff_rel"],
        "short_layer": r.get("short_layer"), "seconds": time.perf_counter() - t0,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"marked {args.input} -> {out} ({r['payload_bits']} payload bits of {r['capacity_bits']}, "
              f"RMS {r['rms_rel']:.2e} of the diagonal); record: {record}")
        layer = r.get("short_layer") or {}
        if layer.get("bits"):
            print(f"short layer: {layer['bits']}-bit ID {layer['id']} (still read where the payload is too damaged)")
        elif layer.get("reason"):
            print(f"no short layer: {layer['reason']}")
    return ExitCode.OK


def cmd_extract(args, plugins) -> int:
    from meshmark.plugins.watermark.record import prestretch_record_key

    t0 = time.perf_counter()
    if not Path(args.suspect).exists():
        raise FileNotFoundError(f"suspect mesh {args.suspect!r} not found")
    if not Path(args.record).exists():
        raise FileNotFoundError(f"record {args.record!r} not found")
    key = _key(args)
    prestretch_record_key(args.record, key)  # scrypt on the other core while the stages are imported and run
    from meshmark.plugins import api
    from meshmark.plugins.watermark.payload import write_png

    found = api.extract(args.suspect, args.record, key=key, threshold=args.threshold)
    s = found.summary()
    s["seconds"] = time.perf_counter() - t0
    if args.image_out and found.payload is not None and found.payload.kind == "image":
        write_png(args.image_out, found.payload.to_image(), protect=(args.suspect, args.record))
        s["image_out"] = args.image_out
    if args.json:
        print(json.dumps(s))
    elif not found.decoded:
        print(f"not decoded: {found.reason}")
    else:
        verdict = "DETECTED" if found.detected else "not detected"
        print(f"{verdict}: p = {found.p_value:.3g} (log10 p = {found.log10_p:.1f}; threshold {found.threshold:g}); "
              f"registration {s['registration'].get('kind')} residual {s['registration'].get('residual_rel', 0):.2e}")
        if found.payload_readable:
            if found.message is not None:
                print(f"message: {found.message}")
            elif found.payload.kind == "bits":
                print(f"bits: {s['bits']}")
            print("error correction: CRC ok")
        elif found.detected:
            print(found.payload_reason)
        for layer in found.layer_summary()[1:]:
            print(f"short layer ({layer['bits']}-bit ID): " + (f"{layer['id']} decoded, the record's ID"
                                                               if layer["decoded"] else "not decoded"))
        if s.get("image_out"):
            print(f"image written to {s['image_out']}"
                  + ("" if found.payload_readable else " (unverified: some pixels may be wrong)"))
    if not found.decoded:
        print(f"warning: {found.reason}", file=sys.stderr)
        return ExitCode.NOT_DECODED
    return ExitCode.OK


def cmd_inspect(args, plugins) -> int:
    from meshmark.plugins import api

    if not Path(args.mesh).exists():
        raise FileNotFoundError(f"mesh {args.mesh!r} not found")
    report = api.inspect(args.mesh)
    if args.json:
        print(json.dumps(report, default=str))
        return ExitCode.OK
    print(f"{args.mesh}: {report['vertices']} vertices, {report['faces']} faces, {report['components']} component(s), "
          f"{report['holes']} hole(s), genus {report['genus']}, {'manifold' if report['manifold'] else 'NOT manifold'}")
    for r in report.get("repairs", []):
        print(f"  repair: {r['repair']} ({r['count']})")
    if "parameterization" in report:
        p = report["parameterization"]
        print(f"  spherical map ({p['method']}): {p['flipped']} flipped triangles, {100 * p['low_density_area']:.1f} % "
              f"of the area under 1/16 of the mean sample density, {p['seconds']:.2f} s")
        print(f"  sampling level: {report['sampling_level']}")
    if "spectral" in report:
        sd = report["spectral"]
        print(f"  spectral domain: {sd['samples']} samples, {sd['basis']} basis functions, {sd['parts']} part(s)"
              + (f", {sd['untouched_parts']} too small to carry anything (left untouched)" if sd["untouched_parts"] else ""))
    cap = report.get("capacity")
    if cap:
        print(f"  capacity at RMS {cap['target_rms']:g} of the diagonal: {cap['payload_bits']} payload bits "
              f"with error correction, {cap['payload_bits_without_ecc']} without")
    if report.get("warning"):
        print(f"  warning: {report['warning']}")
    if report.get("problem"):
        print(f"  cannot mark: {report['problem']}")
        return ExitCode.FAILED
    print("  ok: ready to mark" if report["ok"] else "  not ready")
    return ExitCode.OK if report["ok"] else ExitCode.FAILED


def cmd_compress(args, plugins) -> int:
    from meshmark.plugins.compress.mmz import compress_file

    if Path(args.output).resolve() == Path(args.input).resolve():
        raise ValueError(f"refusing to overwrite the input {args.input!r}")
    report = compress_file(args.input, args.output, force=args.force, face_ratio=args.face_ratio, bits=args.bits,
                           residual_bits=args.residual_bits)
    if args.json:
        print(json.dumps(report, default=str))
    else:
        print(f"{args.input} -> {args.output}: {report.get('bytes')} bytes, "
              f"ratio {report.get('ratio_vs_input_file', float('nan')):.2f} against the input file")
    return ExitCode.OK


def cmd_decompress(args, plugins) -> int:
    from meshmark.plugins.compress.mmz import decompress_file

    report = decompress_file(args.input, args.output, force=args.force, max_faces=args.max_faces,
                             max_vertices=args.max_vertices)
    if args.json:
        print(json.dumps(report, default=str))
    else:
        print(f"{args.input} -> {args.output}: {report.get('n_vertices')} vertices, {report.get('n_faces')} faces")
    return ExitCode.OK


def cmd_train_compressor(args, plugins) -> int:
    try:
        from meshmark.plugins.compress.train import main
    except ImportError as exc:  # pragma: no cover - depends on the extra
        raise ValueError(f"training needs the 'train' extra: pip install 'meshmark[train]' ({exc})") from exc
    argv = ["--out", args.out, "--seed", str(args.seed), "--epochs", str(args.epochs), "--hidden", *map(str, args.hidden)]
    if args.corpus:
        argv += ["--corpus", *args.corpus]
    return main(argv)


@hookimpl
def meshmark_cli_commands(subparsers):
    p = subparsers.add_parser("compress", help="compress a mesh (edge collapse + MLFF network) into a .mmz file")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--face-ratio", type=float, default=0.3, help="the paper's max face ratio (kept fraction of faces)")
    p.add_argument("--bits", type=int, default=12, help="bits per hidden code")
    p.add_argument("--residual-bits", type=int, default=12, help="bits of the residual correction (0: none)")
    p.add_argument("--force", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_compress)

    p = subparsers.add_parser("decompress", help="decode a .mmz file into a mesh file")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--max-faces", type=int, metavar="N",
                   help="decode at most N faces (default: 64 per byte of the file, at most 4,000,000)")
    p.add_argument("--max-vertices", type=int, metavar="N",
                   help="decode at most N vertices (default: 32 per byte of the file, at most 2,000,000)")
    p.add_argument("--force", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_decompress)

    p = subparsers.add_parser("train-compressor", help="train the MLFF compressor with torch and export it to ONNX")
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "compress" / "models"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int, default=1000)
    p.add_argument("--hidden", type=int, nargs="+", default=[3, 4])
    p.add_argument("--corpus", nargs="*", help="mesh files (default: the synthetic corpus)")
    p.set_defaults(handler=cmd_train_compressor)

    p = subparsers.add_parser("embed", help="embed a keyed watermark into a mesh file")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True,
                   help="the marked mesh (OBJ, PLY, OFF, STL, GLB/glTF, 3MF by extension, + .gz; or .zip); with "
                        "the input's own format it is the input file with only its positions changed")
    _add_key(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--message", help="a text or key to embed")
    g.add_argument("--image", help="a logo image to embed (binarized, at most 128x128)")
    g.add_argument("--bits", help="raw bits, e.g. 010011")
    p.add_argument("--record", help="the record file (default: OUTPUT with suffix .mmrec)")
    p.add_argument("--target-rms", type=float, default=3e-4, help="RMS displacement / bbox diagonal (default 3e-4)")
    p.add_argument("--recompute-normals", action="store_true",
                   help="recompute the file's stored normals from the marked positions (default: keep them)")
    p.add_argument("--ecc", default="auto", choices=["auto", "none", "conv", "conv+rep"])
    p.add_argument("--layer-bits", type=int, default=None, metavar="N",
                   help="bits of the short layer, a keyed ID of the payload that still decodes where the payload "
                        "does not (8 to 64; 0: none; default 32, left out, with the reason in the report, where the mesh "
                        "cannot hold it or it would not help)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="an embed.yaml param")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs (never the input)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_embed)

    p = subparsers.add_parser("extract", help="extract the watermark of a key from a suspect mesh")
    p.add_argument("suspect")
    p.add_argument("--record", required=True)
    _add_key(p)
    p.add_argument("--threshold", type=float, default=1e-6, help="detection threshold on the p-value")
    p.add_argument("--image-out", help="write an extracted image payload as PNG")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_extract)

    p = subparsers.add_parser("inspect", help="will this mesh take a watermark? topology, repairs, map quality")
    p.add_argument("mesh")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_inspect)
