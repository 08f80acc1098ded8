"""Topology check for bijective spherical maps and quality measures of a spherical map.

Density measure (the one every number in the reports uses): per face ``f``::

    density_f = (spherical_area_f / 4 pi) / (surface_area_f / total_surface_area)

so the area-weighted mean density of a bijective map is exactly 1.  ``low_density_area`` is the
fraction of the *surface* area whose density is below 1/16; such regions receive (almost) no
samples of the regular sphere grid and so in effect carry no watermark.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

__all__ = [
    "TopologyError",
    "check_sphere_topology",
    "mesh_topology",
    "spherical_triangle_areas",
    "orientation_signs",
    "count_flipped",
    "face_densities",
    "parameterization_diagnostics",
    "density_statistics",
    "LOW_DENSITY_THRESHOLD",
]

LOW_DENSITY_THRESHOLD = 1.0 / 16.0


class TopologyError(ValueError):
    """The mesh is not a closed, manifold, oriented, single-component genus-0 surface."""


def _run_counts(key: np.ndarray) -> np.ndarray:
    """Multiplicity of each distinct value of an integer array (= ``np.unique(key,
    return_counts=True)[1]``, by one sort instead of hashing)."""
    if not len(key):
        return np.zeros(0, dtype=np.int64)
    k = np.sort(key)
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    return np.diff(np.r_[starts, len(k)])


def mesh_topology(V: np.ndarray, F: np.ndarray) -> dict:
    """Topological facts of a triangle mesh, computed with vectorized numpy/scipy.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions (only the count is used).
    F : (m, 3) int64
        Triangles.

    Returns
    -------
    dict
        ``unreferenced`` (vertices used by no face), ``degenerate_faces`` (a repeated corner),
        ``boundary_edges``, ``nonmanifold_edges`` (used by more than two faces),
        ``inconsistent_edges`` (two faces traverse the edge in the same direction),
        ``nonmanifold_vertices`` (fan made of several cycles), ``components``, ``euler`` (V - E + F
        over referenced vertices) and ``genus`` (``(2 - euler) / 2`` per component, only meaningful
        when closed and manifold).
    """
    n = int(len(V))
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    n_used = int(used.sum())
    degenerate = int(((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])).sum())
    heads = F.ravel()
    tails = F[:, [1, 2, 0]].ravel()
    und = np.sort(np.stack([heads, tails], 1), axis=1)
    key = und[:, 0] * n + und[:, 1]
    counts = _run_counts(key)
    n_edges = len(counts)
    boundary = int((counts == 1).sum())
    nonmanifold_edges = int((counts > 2).sum())
    dkey = heads * n + tails
    dcounts = _run_counts(dkey)
    inconsistent = int((dcounts > 1).sum())
    # vertex fans: corner (f, k) at vertex v = F[f, k]; the next corner around v is in the face across
    # the half-edge v -> F[f, k+1]'s twin, i.e. the face holding half-edge F[f, k+1] -> v.
    nonmanifold_vertices = 0
    if m and boundary == 0 and nonmanifold_edges == 0 and inconsistent == 0:
        order = np.argsort(dkey)
        sorted_keys = dkey[order]
        twin_key = tails * n + heads
        pos = np.searchsorted(sorted_keys, twin_key)
        pos = np.clip(pos, 0, len(sorted_keys) - 1)
        twin = order[pos]  # half-edge index = 3 f + k, from F[f,k] to F[f,k+1]
        # half-edge h = (v -> w) in face f, corner of v is h itself. Its twin (w -> v) lies in face g
        # as half-edge 3 g + j with F[g, j] = w; the corner of v in g is 3 g + (j + 1) % 3.
        g, j = np.divmod(twin, 3)
        nxt = 3 * g + (j + 1) % 3
        graph = sp.coo_matrix((np.ones(3 * m), (np.arange(3 * m), nxt)), shape=(3 * m, 3 * m))
        n_fans, _ = connected_components(graph, directed=True, connection="weak")
        nonmanifold_vertices = int(n_fans - n_used)
    if m:
        adj = sp.coo_matrix((np.ones(len(heads)), (heads, tails)), shape=(n, n))
        n_comp, labels = connected_components(adj, directed=False)
        components = int((np.bincount(labels[used]) > 0).sum())
    else:
        components = 0
    euler = int(n_used - n_edges + m)
    genus = (2 * components - euler) / 2 if components else 0.0
    return {
        "unreferenced": n - n_used,
        "degenerate_faces": degenerate,
        "boundary_edges": boundary,
        "nonmanifold_edges": nonmanifold_edges,
        "inconsistent_edges": inconsistent,
        "nonmanifold_vertices": nonmanifold_vertices,
        "components": components,
        "euler": euler,
        "genus": genus,
    }


def check_sphere_topology(V: np.ndarray, F: np.ndarray) -> dict:
    """Raise :class:`TopologyError` unless (V, F) is a closed, manifold, consistently oriented,
    single-component surface of Euler characteristic 2 (a topological sphere).

    Returns
    -------
    dict
        The facts of :func:`mesh_topology` when the check passes.
    """
    t = mesh_topology(V, F)
    fallback = "; use impl 'radial' (not bijective) or repair the mesh first (prepare step)"
    if len(F) < 4:
        raise TopologyError(f"a closed surface needs at least 4 triangles, got {len(F)}")
    problems = []
    if t["unreferenced"]:
        problems.append(f"{t['unreferenced']} vertices are used by no face")
    if t["degenerate_faces"]:
        problems.append(f"{t['degenerate_faces']} faces repeat a corner")
    if t["boundary_edges"]:
        problems.append(f"the surface is open ({t['boundary_edges']} boundary edges)")
    if t["nonmanifold_edges"]:
        problems.append(f"{t['nonmanifold_edges']} edges are shared by more than two faces")
    if t["inconsistent_edges"]:
        problems.append(f"{t['inconsistent_edges']} edges are traversed twice in the same direction "
                        "(inconsistent orientation or duplicate faces)")
    if t["nonmanifold_vertices"]:
        problems.append(f"{t['nonmanifold_vertices']} extra fans at non-manifold (pinched) vertices")
    if t["components"] != 1:
        problems.append(f"the mesh has {t['components']} connected components, expected 1")
    if problems:
        raise TopologyError("mesh is not a topological sphere: " + "; ".join(problems) + fallback)
    if t["euler"] != 2:
        g = int(round(t["genus"]))
        handles = "one handle" if g == 1 else f"{g} handles"
        raise TopologyError(
            f"mesh has genus {g} ({handles}; Euler characteristic {t['euler']}, expected 2): a bijective "
            f"spherical map does not exist" + fallback
        )
    return t


def corner_edges(X: np.ndarray, F: np.ndarray):
    """Corner 0 of every face and the two edge vectors leaving it, as coordinate columns:
    ``(ax, ay, az), (bx, by, bz), (cx, cy, cz)`` with ``b = X[F[:, 1]] - X[F[:, 0]]`` and
    ``c = X[F[:, 2]] - X[F[:, 0]]``, each ``(m,)``.

    Gathers of 1-D columns are several times faster than gathering rows of an ``(n, 3)`` array
    (horse, 97k faces: 2 ms instead of 5-11 ms for a determinant or an area), and these run tens
    of times per level."""
    x, y, z = np.ascontiguousarray(np.asarray(X, dtype=float).T)
    i, j, k = np.ascontiguousarray(np.asarray(F).T)
    ax, ay, az = x[i], y[i], z[i]
    return (ax, ay, az), (x[j] - ax, y[j] - ay, z[j] - az), (x[k] - ax, y[k] - ay, z[k] - az)


def cross_columns(b, c):
    """Cross product of two vectors given as coordinate columns (see :func:`corner_edges`)."""
    return b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0]


def orientation_signs(S: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``det[S_a, S_b, S_c]`` per face, shape ``(m,)`` (positive for an outward-oriented map).

    Evaluated as ``S_a . ((S_b - S_a) x (S_c - S_a))`` (equal in exact arithmetic): the edge
    differences keep the sign right for tiny triangles, where ``S_a . (S_b x S_c)`` cancels.
    """
    a, b, c = corner_edges(S, F)
    # the cross product written out (np.cross allocates several temporaries per call; this is
    # called tens of times per level on the full mesh)
    out = a[0] * (b[1] * c[2] - b[2] * c[1])
    out += a[1] * (b[2] * c[0] - b[0] * c[2])
    out += a[2] * (b[0] * c[1] - b[1] * c[0])
    return out


def spherical_triangle_areas(S: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Signed areas (solid angles) of the spherical triangles, shape ``(m,)``.

    Van Oosterom-Strackee: ``tan(E / 2) = det[a, b, c] / (1 + a.b + b.c + c.a)`` for unit vectors.
    """
    S = S / np.linalg.norm(S, axis=1, keepdims=True)
    A, B, C = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    det = np.einsum("ij,ij->i", A, np.cross(B - A, C - A))
    den = 1.0 + np.einsum("ij,ij->i", A, B) + np.einsum("ij,ij->i", B, C) + np.einsum("ij,ij->i", C, A)
    return 2.0 * np.arctan2(det, den)


def _majority_sign(det: np.ndarray) -> float:
    return 1.0 if (det > 0).sum() >= (det < 0).sum() else -1.0


def count_flipped(S: np.ndarray, F: np.ndarray) -> int:
    """Faces whose orientation disagrees with the majority orientation (degenerate ones count)."""
    det = orientation_signs(S, F)
    return int((det * _majority_sign(det) <= 0).sum())


def _surface_areas(V, F):
    _, b, c = corner_edges(V, F)
    x, y, z = cross_columns(b, c)
    return 0.5 * np.sqrt(x * x + y * y + z * z)


def face_densities(V: np.ndarray, F: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-face sample density and surface-area fraction.

    Returns
    -------
    density : (m,) float64
        ``(spherical area / 4 pi) / (surface area / total area)``; faces with the minority
        orientation get density 0.
    area_fraction : (m,) float64
        Surface area of each face over the total.
    """
    area = _surface_areas(np.asarray(V, float), F)
    frac = area / max(area.sum(), 1e-300)
    E = spherical_triangle_areas(np.asarray(S, float), F)
    E = np.maximum(E * _majority_sign(E), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        density = np.where(frac > 0, (E / (4 * np.pi)) / np.maximum(frac, 1e-300), 1.0)
    return density, frac


def parameterization_diagnostics(V: np.ndarray, F: np.ndarray, S: np.ndarray) -> dict:
    """Quality of a spherical map S of the mesh (V, F).

    Parameters
    ----------
    V : (n, 3) float64
        Surface positions.
    F : (m, 3) int64
        Triangles.
    S : (n, 3) float64
        Sphere positions (unit vectors).

    Returns
    -------
    dict
        ``flipped`` (int, faces against the majority orientation), ``low_density_area`` (fraction of
        the surface area with density below 1/16), ``area_distortion`` (area-weighted mean of
        ``|log density|``, densities clipped at 1e-12) and ``coverage`` (``1 - low_density_area``).
    """
    F = np.asarray(F, dtype=np.int64)
    S = np.asarray(S, dtype=float)
    if S.shape != (len(V), 3):
        raise ValueError(f"S must be (n, 3) = ({len(V)}, 3), got {S.shape}")
    density, frac = face_densities(V, F, S)
    low = float(frac[density < LOW_DENSITY_THRESHOLD].sum())
    distortion = float((frac * np.abs(np.log(np.maximum(density, 1e-12)))).sum())
    return {
        "flipped": count_flipped(S, F),
        "low_density_area": low,
        "area_distortion": distortion,
        "coverage": 1.0 - low,
    }


def density_statistics(V: np.ndarray, F: np.ndarray, S: np.ndarray) -> dict:
    """Extra density figures: ``max_density_ratio`` (max / min density over faces of positive area,
    after discarding the 0.1 % most extreme surface area on each side) and density quantiles."""
    density, frac = face_densities(V, F, S)
    ok = (frac > 0) & (density > 0)
    d, w = density[ok], frac[ok]
    order = np.argsort(d)
    cw = np.cumsum(w[order]) / w.sum()

    def q(p):
        return float(d[order][min(np.searchsorted(cw, p), len(d) - 1)])

    return {
        "max_density_ratio": q(0.999) / max(q(0.001), 1e-300),
        "density_q01": q(0.01),
        "density_median": q(0.5),
        "density_q99": q(0.99),
    }
