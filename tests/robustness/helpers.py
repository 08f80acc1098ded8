"""Shared pieces of the robustness suite: a CLI runner and small constructed meshes (no shared data)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
KEY = "robustness-Key-7f3a9c-do-not-leak-\u00e9\u00df-0123456789"


def cli(*args: str, timeout: float = 300, env: dict | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """Run ``meshmark ARGS`` in a fresh interpreter; returns the completed process (text output)."""
    full_env = dict(os.environ)
    full_env.pop("MESHMARK_DEBUG", None)
    full_env.pop("MESHMARK_KEY", None)
    full_env.update(env or {})
    return subprocess.run([sys.executable, "-m", "meshmark.flow.cli", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=full_env)


def assert_clean_error(proc: subprocess.CompletedProcess, *words: str, code: int | None = None) -> str:
    """A refused input: non-zero exit, no traceback, a message naming the problem (case-insensitive)."""
    err = proc.stderr
    assert proc.returncode != 0, f"exit 0 for an error case; stdout={proc.stdout!r} stderr={err!r}"
    if code is not None:
        assert proc.returncode == code, (proc.returncode, err)
    assert "Traceback" not in err and "Traceback" not in proc.stdout, err
    low = (err + proc.stdout).lower()
    for w in words:
        assert w.lower() in low, f"expected {w!r} in the message, got: {err!r}"
    return err


def obj_bytes(V, F) -> bytes:
    """OBJ text of (V, F) (faces 0-based in, 1-based out; polygons allowed as lists)."""
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in np.asarray(V, float)]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in F]
    return ("\n".join(lines) + "\n").encode()


def sphere(level: int = 3):
    """meshmark's synthetic closed genus-0 shape (642 vertices at level 3)."""
    from meshmark.plugins.io.synthetic import synthetic_shape

    return synthetic_shape(level=level)


def torus(nu: int = 24, nv: int = 12, R: float = 1.0, r: float = 0.4):
    """A closed genus-1 triangle mesh."""
    V, F = [], []
    for i in range(nu):
        for j in range(nv):
            u, w = 2 * math.pi * i / nu, 2 * math.pi * j / nv
            V.append([(R + r * math.cos(w)) * math.cos(u), (R + r * math.cos(w)) * math.sin(u), r * math.sin(w)])
    for i in range(nu):
        for j in range(nv):
            a, b = i * nv + j, ((i + 1) % nu) * nv + j
            c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
            F += [[a, b, c], [a, c, d]]
    return np.array(V), np.array(F, dtype=np.int64)


def grid(n: int = 60):
    """An open flat square of n x n vertices (one boundary loop of 4 (n - 1) edges), slightly bent."""
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    V = np.stack([x.ravel(), y.ravel(), 0.1 * (x ** 2 + y ** 2).ravel()], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F.astype(np.int64)


TETRA_V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
TETRA_F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], dtype=np.int64)


def cli_parallel(*calls: tuple, workers: int = 2, timeout: float = 300) -> list[subprocess.CompletedProcess]:
    """Run several ``meshmark`` commands at once (the machine has 2 cores); results in call order."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(lambda args: cli(*args, timeout=timeout), calls))
