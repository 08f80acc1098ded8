"""A deterministic, closed, genus-0 test shape with detail at several scales.

The shape is an icosphere (1:4 subdivision of the icosahedron, new vertices projected on the unit sphere)
displaced radially, ``x = r(u) u``, by a positive radius function

``r(u) = 1 + lobes(u) + detail * (bumps(u) + ripples(u))``

* lobes: 4-6 smooth bumps ``a exp(k (u.c - 1))`` of amplitude 0.3-0.6 (limbs, ears),
* bumps: 12 medium bumps of amplitude 0.03-0.07,
* ripples: three fine sinusoidal ripples (wavelength ~ 0.2 rad) of total amplitude <= 0.018.

Since ``r > 0`` everywhere the surface is star-shaped around the origin: the radial map is a
homeomorphism of the sphere, so the mesh is closed, embedded for these smooth radii and of genus 0, and
keeps the icosphere's outward orientation.
"""

from __future__ import annotations

import numpy as np

__all__ = ["synthetic_shape", "icosphere"]

_T = (1.0 + 5.0**0.5) / 2.0
_ICO_V = np.array(
    [[-1, _T, 0], [1, _T, 0], [-1, -_T, 0], [1, -_T, 0], [0, -1, _T], [0, 1, _T],
     [0, -1, -_T], [0, 1, -_T], [_T, 0, -1], [_T, 0, 1], [-_T, 0, -1], [-_T, 0, 1]],
    dtype=np.float64,
)
_ICO_F = np.array(
    [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
     [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
     [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
    dtype=np.int64,
)


def icosphere(level: int):
    """Unit icosphere by ``level`` 1:4 subdivisions of the icosahedron.

    Parameters
    ----------
    level : int
        Number of subdivisions, ``>= 0``.

    Returns
    -------
    V : (10 * 4**level + 2, 3) float64
        Unit vectors; the 12 icosahedron vertices come first, then each level's edge midpoints.
    F : (20 * 4**level, 3) int64
        Outward-oriented triangles.
    """
    if not isinstance(level, (int, np.integer)) or isinstance(level, bool) or not 0 <= level <= 9:
        raise ValueError(f"level must be an int in 0..9, got {level!r}")
    V = _ICO_V / np.linalg.norm(_ICO_V, axis=1, keepdims=True)
    F = _ICO_F.copy()
    for _ in range(int(level)):
        n = V.shape[0]
        half = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        edges, inverse = np.unique(np.sort(half, axis=1), axis=0, return_inverse=True)
        mid = V[edges[:, 0]] + V[edges[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        V = np.vstack([V, mid])
        e = inverse.reshape(-1, 3) + n  # midpoints of (a,b), (b,c), (c,a)
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        ab, bc, ca = e[:, 0], e[:, 1], e[:, 2]
        F = np.stack(
            [np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1), np.stack([ca, bc, c], 1),
             np.stack([ab, bc, ca], 1)],
            axis=1,
        ).reshape(-1, 3)
    return V, np.ascontiguousarray(F, dtype=np.int64)


def _directions(rng, k):
    d = rng.normal(size=(k, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def synthetic_shape(*, level: int = 5, seed: int = 0, detail: float = 1.0):
    """A closed, genus-0, star-shaped test mesh with large lobes, medium bumps and fine ripples.

    Parameters
    ----------
    level : int
        Icosphere subdivision level (``5`` gives 10242 vertices, 20480 triangles).
    seed : int
        Seed of the lobe, bump and ripple layout; the same seed gives the same bytes.
    detail : float
        Scale of the medium bumps and fine ripples, in ``[0, 10]`` (``0``: lobes only).

    Returns
    -------
    V : (10 * 4**level + 2, 3) float64
    F : (20 * 4**level, 3) int64
        Outward-oriented triangles (positive enclosed volume).
    """
    detail = float(detail)
    if not 0.0 <= detail <= 10.0:
        raise ValueError(f"detail must be a float in [0, 10], got {detail!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    U, F = icosphere(level)
    rng = np.random.default_rng(int(seed))
    n_lobes = int(rng.integers(4, 7))
    lobe_dir = _directions(rng, n_lobes)
    lobe_amp = rng.uniform(0.3, 0.6, n_lobes)
    lobe_sharp = rng.uniform(12.0, 30.0, n_lobes)
    bump_dir = _directions(rng, 12)
    bump_amp = rng.uniform(0.03, 0.07, 12)
    bump_sharp = rng.uniform(25.0, 60.0, 12)
    ripple_dir = _directions(rng, 3)
    ripple_freq = rng.uniform(25.0, 40.0, 3)
    ripple_phase = rng.uniform(0.0, 2 * np.pi, 3)

    r = 1.0 + (lobe_amp * np.exp(lobe_sharp * (U @ lobe_dir.T - 1.0))).sum(axis=1)
    bumps = (bump_amp * np.exp(bump_sharp * (U @ bump_dir.T - 1.0))).sum(axis=1)
    ripples = 0.006 * np.sin(ripple_freq * (U @ ripple_dir.T) + ripple_phase).sum(axis=1)
    r += detail * (bumps + ripples)
    return U * r[:, None], F
