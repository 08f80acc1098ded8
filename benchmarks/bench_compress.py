"""The paper's Table 2.1 on the shared meshes, next to Google Draco (DracoPy) at 11 and 14 bits.

Run from the project root::

    .venv/bin/python benchmarks/bench_compress.py            # all meshes found in ../shared/models
    .venv/bin/python benchmarks/bench_compress.py --quick    # bunny-libigl only

Per mesh and configuration it prints: max face ratio, the Table 2.1 edge counts (before, collapsed, removed,
final), bytes, compression ratio against the input OBJ file and against a plain binary of float32 vertices +
int32 faces, MSE (paper eq. 2.6 read as a SUM of squared differences, decoded vs decimated vertices), the
paper's "vertex SNR" (its formula is a mean squared vertex distance), a true SNR in dB, the symmetric vertex-to-
surface error against the ORIGINAL mesh (RMS and max, over the bbox diagonal; this includes the decimation)
and the compress / decompress times (medians). Draco gets the same surface error and a per-vertex error
(nearest original vertex); ``draco 11b (decimated mesh)`` is Draco on the same decimated mesh, with the
surface error against the original (what "decimate, then Draco" would give). ``no-net`` is the size the same container would have with the normalized
coordinates quantized directly (12 bits, same delta + LZMA coding) instead of MLFF codes: the honest baseline.
Then: ONNX inference over 100k vertices and the whole compress of the Stanford bunny (medians of 5).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshmark.plugins.compress import compress_mesh, decompress_mesh, load_model  # noqa: E402
from meshmark.plugins.compress.mlff import features, normalize_vertices  # noqa: E402
from meshmark.plugins.compress.mmz import (  # noqa: E402
    _canonical_faces,
    _delta_rows,
    _encode_faces,
    _pack,
    _varint_encode,
    _vertex_order,
    _zigzag,
    read_mesh_file,
)

MODELS = ROOT.parent / "shared" / "models"
# (file, max face ratio as in the paper's Table 2.1 where the paper has the model)
CASES = [
    ("bunny-libigl.obj", 0.2),
    ("stanford-bunny.obj", 0.2),
    ("horse.obj", 0.3),
    ("armadillo-odedstein.obj", 0.3),
    ("bad/cow.obj", 0.3),
]
PAPER = {  # Table 2.1: compression ratio, MSE, "vertex signal to noise ratio"
    "horse.obj": (3.33343, 0.79666, 0.00527),
    "stanford-bunny.obj": (5.05457, 0.79376, 0.01269),
    "bad/cow.obj": (3.33384, 0.76822, 0.18737),
}
CONFIGS = [("mlff 12b (paper)", {"bits": 12, "residual_bits": 0}), ("mlff 12b+res12 (default)", {"bits": 12, "residual_bits": 12}),
           ("mlff 8b+res12", {"bits": 8, "residual_bits": 12})]


def median_time(fn, repeats):
    ts, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def surface_error(V0, F0, V1, F1):
    """Symmetric vertex-to-surface distances (RMS, max) over the bbox diagonal of (V0, F0)."""
    import igl

    used = np.unique(F0)
    P0 = V0[used]
    d01 = igl.point_mesh_squared_distance(P0, V1, F1)[0]
    d10 = igl.point_mesh_squared_distance(V1, V0, F0)[0]
    d = np.sqrt(np.concatenate([d01, d10]))
    diag = float(np.linalg.norm(P0.max(0) - P0.min(0)))
    return float(np.sqrt((d**2).mean()) / diag), float(d.max() / diag)


def no_network_bytes(V2, F2, bits=12):
    n = V2.shape[0]
    order = _vertex_order(F2, n)
    inv = np.empty(n, np.int64)
    inv[order] = np.arange(n)
    R = _canonical_faces(inv[F2])
    Vn, _, _ = normalize_vertices(V2[order])
    Q = np.rint((Vn + 1) / 2 * ((1 << bits) - 1)).astype(np.int64)
    return len(_pack(_encode_faces(R))) + len(_pack(_varint_encode(_zigzag(_delta_rows(Q)).T.ravel())))


def _draco_round_trip(V, F, bits):
    import DracoPy

    mesh = DracoPy.decode(DracoPy.encode(V, F, quantization_bits=bits, compression_level=7))
    return np.asarray(mesh.points, float), np.asarray(mesh.faces, np.int64).reshape(-1, 3)


def draco_row(V, F, bits, file_bytes, plain):
    import DracoPy

    used = np.unique(F)
    t = time.perf_counter()
    buf = DracoPy.encode(V, F, quantization_bits=bits, compression_level=7)
    t_enc = time.perf_counter() - t
    t = time.perf_counter()
    mesh = DracoPy.decode(buf)
    t_dec = time.perf_counter() - t
    P = np.asarray(mesh.points, float)
    Fd = np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(V[used]).query(P)
    diag = float(np.linalg.norm(V[used].max(0) - V[used].min(0)))
    rms, mx = surface_error(V, F, P, Fd)
    return {
        "bytes": len(buf), "r_file": file_bytes / len(buf), "r_plain": plain / len(buf),
        "vertex_msd": float((dist**2).mean()), "vertex_max_rel": float(dist.max() / diag),
        "surf_rms_rel": rms, "surf_max_rel": mx, "t_enc": t_enc, "t_dec": t_dec, "vertices": len(P),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="bunny-libigl only")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    if not MODELS.is_dir():
        print(f"no meshes at {MODELS}: nothing to measure")
        return 0
    model = load_model()
    print(f"model {model.name} sha256 {model.sha256[:16]}  (card: {model.path.name})\n")
    head = ("| mesh | config | ratio | edges before / collapsed / removed / final | bytes | r_file | r_plain "
            "| MSE (sum) | SNR_paper | SNR dB | surf RMS | surf max | t_comp s | t_dec s |")
    print(head)
    print("|" + "---|" * 14)
    extra = []
    for name, ratio in CASES[:1] if args.quick else CASES:
        path = MODELS / name
        if not path.exists():
            continue
        V, F = read_mesh_file(path)
        file_bytes = path.stat().st_size
        plain = 12 * V.shape[0] + 12 * F.shape[0]
        for label, cfg in CONFIGS:
            t_c, (data, rep) = median_time(partial(compress_mesh, V, F, face_ratio=ratio, **cfg), args.repeats)
            t_d, (V2, F2, _) = median_time(partial(decompress_mesh, data), args.repeats)
            d = rep["decimation"]
            e = rep["errors_vs_decimated"]
            rms, mx = surface_error(V, F, V2, F2)
            print(f"| {name} | {label} | {ratio} | {d['edges_before']} / {d['edges_collapsed']} / "
                  f"{d['edges_removed']} / {d['final_edges']} | {len(data)} | {file_bytes / len(data):.1f} "
                  f"| {plain / len(data):.1f} | {e['mse_sum']:.3g} | {e['vertex_snr_paper']:.3g} "
                  f"| {e['snr_db']:.1f} | {rms:.2e} | {mx:.2e} | {t_c:.3f} | {t_d:.3f} |")
        # decimation alone (same decimated mesh as above) and the no-network baseline
        from meshmark.plugins.compress.decimate import decimate_mesh

        Vd, Fd, _ = decimate_mesh(V, F, face_ratio=ratio)
        rms_d, mx_d = surface_error(V, F, Vd, Fd)
        extra.append((name, ratio, rms_d, mx_d, no_network_bytes(Vd, Fd)))
        for bits in (11, 14):
            r = draco_row(V, F, bits, file_bytes, plain)
            print(f"| {name} | draco {bits}b (full mesh, cl 7) | 1.0 | - | {r['bytes']} | {r['r_file']:.1f} "
                  f"| {r['r_plain']:.1f} | - | {r['vertex_msd']:.3g} | - | {r['surf_rms_rel']:.2e} "
                  f"| {r['surf_max_rel']:.2e} | {r['t_enc']:.3f} | {r['t_dec']:.3f} |")
        r = draco_row(Vd, Fd, 11, file_bytes, plain)
        rms_dd, mx_dd = surface_error(V, F, *_draco_round_trip(Vd, Fd, 11))
        print(f"| {name} | draco 11b (decimated mesh) | {ratio} | - | {r['bytes']} | {r['r_file']:.1f} "
              f"| {r['r_plain']:.1f} | - | - | - | {rms_dd:.2e} | {mx_dd:.2e} | {r['t_enc']:.3f} | {r['t_dec']:.3f} |")
        if name in PAPER:
            pr, pm, ps = PAPER[name]
            print(f"| {name} | paper Table 2.1 | {ratio} | - | - | - | {pr} | {pm} | {ps} | - | - | - | - | - |")
    print("\nDecimation alone (surface error vs original) and the no-network baseline (12-bit coordinates):")
    for name, ratio, rms_d, mx_d, nb in extra:
        print(f"  {name} ratio {ratio}: surf RMS {rms_d:.2e}, max {mx_d:.2e}; no-net container {nb} bytes")

    rng = np.random.default_rng(0)
    feats = features(rng.uniform(-1, 1, (100_000, 3)), 0.3)
    model.encode(feats)
    t_enc, codes = median_time(lambda: model.encode(feats), 5)
    t_dec, _ = median_time(lambda: model.decode(codes), 5)
    print(f"\nONNX over 100k vertices: encode {t_enc * 1e3:.1f} ms, decode {t_dec * 1e3:.1f} ms "
          f"(target <= 200 ms together)")
    bunny = MODELS / "stanford-bunny.obj"
    if bunny.exists():
        V, F = read_mesh_file(bunny)
        t_all, _ = median_time(lambda: compress_mesh(V, F, face_ratio=0.2), 5)
        print(f"whole compress of the Stanford bunny (35,947 v, face ratio 0.2): {t_all:.3f} s (target <= 2 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
