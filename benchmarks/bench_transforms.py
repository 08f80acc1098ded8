"""Median times of the sphere hierarchy, point location, sampling and the spherical transforms.

Usage::

    .venv/bin/python benchmarks/bench_transforms.py [--levels 5 6 7 8] [--repeat 3] [--mesh-vertices 50000] [--cpu]

The mesh is a synthetic star-shaped surface over the convex hull of random unit vectors
(irregular triangles, trivial parameterization ``S = normalize(V - centre)``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from meshmark.plugins.sample import locate_on_sphere, sample_surface  # noqa: E402
from meshmark.plugins.sphere import hierarchy as hierarchy_module  # noqa: E402
from meshmark.plugins.sphere import locate_in_hierarchy, subdivided_sphere  # noqa: E402
from meshmark.plugins.wavelet import SCHEMES, SphericalHarmonics, spherical_wavelet  # noqa: E402
from meshmark.plugins.wavelet.harmonics import default_fit_level  # noqa: E402

CLOCK = time.perf_counter


def median_seconds(fn, repeat):
    times = []
    for _ in range(repeat):
        t = CLOCK()
        fn()
        times.append(CLOCK() - t)
    return statistics.median(times)


def star_mesh(n, seed=0):
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(n, 3))
    S /= np.linalg.norm(S, axis=1, keepdims=True)
    F = ConvexHull(S).simplices.astype(np.int64)
    det = np.einsum("ij,ij->i", S[F[:, 0]], np.cross(S[F[:, 1]], S[F[:, 2]]))
    F[det < 0] = F[det < 0][:, [0, 2, 1]]
    V = S * (1 + 0.3 * S[:, [0]] ** 2 + 0.2 * np.sin(3 * S[:, [1]]))
    return V, F, S


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[5, 6, 7, 8])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--mesh-vertices", type=int, default=50000)
    parser.add_argument("--sh-lmax", type=int, default=32)
    parser.add_argument("--cpu", action="store_true", help="time with process CPU time (shared, loaded machines)")
    args = parser.parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if args.cpu else time.perf_counter

    V, F, S = star_mesh(args.mesh_vertices)
    print(
        f"mesh: {V.shape[0]} vertices, {F.shape[0]} faces (random star-shaped); repeat={args.repeat}; "
        f"clock: {'process CPU time' if args.cpu else 'wall time'}"
    )
    rows = []
    for level in args.levels:
        repeat = args.repeat if level < 8 else max(1, min(args.repeat, 2))

        def build(level=level):
            hierarchy_module._build.cache_clear()
            hierarchy_module._dual_areas_cached.cache_clear()
            subdivided_sphere("icosahedron", level)

        row = {"level": level}
        row["hierarchy build"] = median_seconds(build, repeat)
        h = subdivided_sphere("icosahedron", level)
        row["N"] = h.n_vertices
        row["locate samples"] = median_seconds(lambda h=h: locate_on_sphere(S, F, h.vertices), repeat)
        row["locate vertices"] = median_seconds(lambda h=h: locate_in_hierarchy(h, S), repeat)
        sampling = sample_surface(V, F, S, level=level)
        row["sample_surface"] = median_seconds(lambda level=level: sample_surface(V, F, S, level=level), repeat)
        row["roundtrip_max_rel"] = sampling.diagnostics["roundtrip_max_rel"]
        for scheme in SCHEMES:
            T = spherical_wavelet(scheme, h, 3)
            c = T.analyze(sampling.P)  # warm the operator cache
            row[f"{scheme} analyze"] = median_seconds(lambda T=T, P=sampling.P: T.analyze(P), max(repeat, 5))
            row[f"{scheme} synthesize"] = median_seconds(lambda T=T, c=c: T.synthesize(c), max(repeat, 5))
        rows.append(row)

    print()
    keys = [k for k in rows[0] if k not in ("level", "N", "roundtrip_max_rel")]
    print()
    print(f"{'':30s}" + "".join(f"{'level ' + str(r['level']):>13s}" for r in rows))
    print(f"{'samples N':30s}" + "".join(f"{r['N']:>13d}" for r in rows))
    for k in keys:
        print(f"{k + ' [ms]':30s}" + "".join(f"{1000 * r[k]:>13.1f}" for r in rows))
    print(f"{'roundtrip_max_rel':30s}" + "".join(f"{r['roundtrip_max_rel']:>13.2e}" for r in rows))

    for level in sorted({min(5, max(args.levels)), max(args.levels)}):
        h = subdivided_sphere("icosahedron", level)
        fit = default_fit_level(h.counts, args.sh_lmax)
        t = CLOCK()
        T = SphericalHarmonics(h.vertices, args.sh_lmax, h.dual_areas(fit), fit_rows=h.counts[fit])
        setup = CLOCK() - t
        f = np.random.default_rng(1).normal(size=(h.n_vertices, 3))
        repeat = args.repeat if level <= 6 else 1
        analyze = median_seconds(lambda T=T, f=f: T.analyze(f), repeat)
        c = T.analyze(f)
        synth = median_seconds(lambda T=T, c=c: T.synthesize(c), repeat)
        print(
            f"spherical harmonics l_max={args.sh_lmax} on level {level} (N={h.n_vertices}, fitted on level {fit}, "
            f"{h.counts[fit]} samples): setup {1000 * setup:.0f} ms, analyze {1000 * analyze:.1f} ms, "
            f"synthesize {1000 * synth:.1f} ms"
        )

if __name__ == "__main__":
    main()
