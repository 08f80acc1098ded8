"""Offline guessing cost of a record, the stretch's share of a command, and record sizes (issue 15, items 7, 10).

    .venv/bin/python benchmarks/bench_keys.py [--guesses 5] [--records] [--models spot horse ...]

Prints:

* guesses per second an attacker holding a record gets on one core: a version-2 record (scrypt with its
  stored parameters, then the key check) against a version-1 record (HKDF + HMAC of the raw key), and the
  memory one guess needs (peak RSS of a fresh process doing one stretch, minus that of an idle one);
* the time of one stretch (what one ``embed`` or ``extract`` command pays once: the stretched key is cached)
  and of a second, cached one;
* with ``--records``: per model of ../shared/models, the input OBJ, a record stored raw (format 1's size) and
  the compact record (format 2), from one in-memory embed each, and the time to encode and decode it.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
KEY = "benchmark key: correct horse battery staple"

from meshmark.plugins.watermark import keys  # noqa: E402
from meshmark.plugins.watermark import record as R  # noqa: E402

_PEAK = """
import hashlib, sys
n, r, p = map(int, sys.argv[2:5])
if sys.argv[1] == "stretch":
    hashlib.scrypt(b"guess", salt=bytes(16), n=n, r=r, p=p, maxmem=2**30, dklen=32)
"""


def _stretch_memory_mib() -> float | None:
    """Peak RSS of a fresh interpreter doing one scrypt with the default parameters, minus an idle one's.

    Measured by ``/usr/bin/time`` (a child forked from this big process would inherit its peak RSS);
    None without it.
    """
    if not Path("/usr/bin/time").exists():
        return None
    kdf = keys.DEFAULT_KDF
    peaks = {}
    for mode in ("idle", "stretch"):
        out = subprocess.run(["/usr/bin/time", "-f", "%M", sys.executable, "-c", _PEAK, mode, str(kdf.n), str(kdf.r),
                              str(kdf.p)], capture_output=True, text=True, check=True)
        peaks[mode] = int(out.stderr.strip().splitlines()[-1])
    return (peaks["stretch"] - peaks["idle"]) / 1024


def guessing(n_guesses: int) -> dict:
    """Guesses per second against a version-2 and a version-1 key check, and memory per guess."""
    salt = bytes(range(16))
    target = keys.key_check(keys.stretch_key(KEY, salt), salt)
    times = []
    for i in range(n_guesses):  # what an attacker does per guess: stretch, then check
        t = time.perf_counter()
        keys.clear_stretch_cache()
        guess = keys.stretch_key(f"guess {i}", salt)
        assert keys.key_check(guess, salt) != target
        times.append(time.perf_counter() - t)
    legacy_target = keys.key_check(KEY, salt)
    n_legacy = 20_000
    t = time.perf_counter()
    for i in range(n_legacy):
        keys.verify_key(f"guess {i}", salt, legacy_target)
    legacy = (time.perf_counter() - t) / n_legacy
    memory = _stretch_memory_mib()
    return {"v2_seconds_per_guess": statistics.median(times), "v2_guesses_per_second": 1 / statistics.median(times),
            "v1_guesses_per_second": 1 / legacy, "memory_per_guess_mib": memory,
            "kdf": keys.DEFAULT_KDF.describe()}


def stretch_share() -> dict:
    keys.clear_stretch_cache()
    t = time.perf_counter()
    keys.stretch_key(KEY, bytes(16))
    first = time.perf_counter() - t
    t = time.perf_counter()
    keys.stretch_key(KEY, bytes(16))
    return {"first_stretch_s": first, "cached_stretch_s": time.perf_counter() - t}


def record_sizes(models: list[str]) -> list[dict]:
    from meshmark.plugins import api

    rows = []
    for m in models:
        path = MODELS / f"{m}.obj"
        if not path.exists():
            print(f"  {m}: not found in {MODELS}, skipped")
            continue
        with tempfile.TemporaryDirectory() as d:  # never beside the shared model
            marked = api.embed(path, key=KEY, message="ACME-0001", output=Path(d) / path.name,
                               record=Path(d) / f"{m}.mmrec")
        header, arrays = marked.record.header, marked.record.arrays
        salt = marked.record.salt
        raw = R.record_bytes(header, arrays, KEY, salt=salt, codecs={name: "raw" for name in arrays})
        t = time.perf_counter()
        compact = R.record_bytes(header, arrays, KEY, salt=salt)
        encode = time.perf_counter() - t
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "r.mmrec"
            p.write_bytes(compact)
            t = time.perf_counter()
            R.read_record(p, KEY)
            decode = time.perf_counter() - t
        rows.append({"model": m, "obj_bytes": path.stat().st_size, "raw_bytes": len(raw), "compact_bytes": len(compact),
                     "encode_s": encode, "decode_s": decode})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--guesses", type=int, default=5)
    ap.add_argument("--records", action="store_true", help="also embed the shared models and compare record sizes")
    ap.add_argument("--models", nargs="+", default=["spot", "cow-libigl", "bunny-libigl", "armadillo-odedstein",
                                                     "stanford-bunny", "horse"])
    args = ap.parse_args(argv)
    g = guessing(args.guesses)
    print(f"offline guessing, one core, scrypt {g['kdf']}:")
    print(f"  version-2 record: {g['v2_seconds_per_guess'] * 1e3:.0f} ms per guess = {g['v2_guesses_per_second']:.1f} "
          f"guesses/s, {g['memory_per_guess_mib'] or float('nan'):.0f} MiB per guess (peak RSS; "
          f"128*n*r = {keys.DEFAULT_KDF.memory_bytes >> 20} MiB)")
    print(f"  version-1 record (raw key, HKDF + HMAC): {g['v1_guesses_per_second']:,.0f} guesses/s "
          f"({g['v1_guesses_per_second'] / g['v2_guesses_per_second']:,.0f}x more)")
    s = stretch_share()
    print(f"one command's stretch: {s['first_stretch_s'] * 1e3:.0f} ms, cached afterwards: "
          f"{s['cached_stretch_s'] * 1e6:.0f} us")
    if args.records:
        print(f"{'model':<22}{'OBJ':>12}{'raw record':>13}{'compact':>12}{'vs OBJ':>8}{'encode':>9}{'decode':>9}")
        for r in record_sizes(args.models):
            print(f"{r['model']:<22}{r['obj_bytes']:>12,}{r['raw_bytes']:>13,}{r['compact_bytes']:>12,}"
                  f"{r['compact_bytes'] / r['obj_bytes']:>8.2f}{r['encode_s']:>8.2f}s{r['decode_s']:>8.2f}s")
    return 0


if __name__ == "__main__":
    np.seterr(all="raise")
    raise SystemExit(main())
