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
from meshmark.plugins.geometry import (
    signed_spherical_triangle_areas,
    topology_counts,
    triangle_areas,
    triple_products,
)
from scipy.sparse.csgraph import connected_components

__all__ = [
    "TopologyError",
    "check_sphere_topology",
    "mesh_topology",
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
    counts = topology_counts(F, n)
    degenerate = int(((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])).sum())
    heads = F.ravel()
    tails = F[:, [1, 2, 0]].ravel()
    dkey = heads * n + tails
    inconsistent = int((_run_counts(dkey) > 1).sum())
    nonmanifold_vertices = 0
    if m and counts["boundary_edges"] == 0 and counts["non_manifold_edges"] == 0 and inconsistent == 0:
        nonmanifold_vertices = _extra_fans(F, heads, tails, dkey, n, counts["vertices"])
    components, euler = counts["components"], counts["euler_characteristic"]
    return {
        "unreferenced": counts["unreferenced_vertices"],
        "degenerate_faces": degenerate,
        "boundary_edges": counts["boundary_edges"],
        "nonmanifold_edges": counts["non_manifold_edges"],
        "inconsistent_edges": inconsistent,
        "nonmanifold_vertices": nonmanifold_vertices,
        "components": components,
        "euler": euler,
        "genus": (2 * components - euler) / 2 if components else 0.0,
    }


def _extra_fans(F, heads, tails, dkey, n: int, n_used: int) -> int:
    """Fans beyond one per used vertex of a closed, consistently oriented, edge-manifold mesh
    (half-edge keys ``dkey = heads * n + tails``)."""
    m = len(F)
    # vertex fans: corner (f, k) at vertex v = F[f, k]; the next corner around v is in the face across
    # the half-edge v -> F[f, k+1]'s twin, i.e. the face holding half-edge F[f, k+1] -> v.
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
    return int(n_fans - n_used)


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


def orientation_signs(S: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``det[S_a, S_b, S_c]`` per face, shape ``(m,)`` (positive for an outward-oriented map).

    :func:`meshmark.plugins.geometry.triple_products` of the map: evaluated with edge
    differences, so the sign stays right for tiny triangles.
    """
    return triple_products(S, F)


def _majority_sign(det: np.ndarray) -> float:
    return 1.0 if (det > 0).sum() >= (det < 0).sum() else -1.0


def count_flipped(S: np.ndarray, F: np.ndarray) -> int:
    """Faces whose orientation disagrees with the majority orientation (degenerate ones count)."""
    det = orientation_signs(S, F)
    return int((det * _majority_sign(det) <= 0).sum())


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
    area = triangle_areas(np.asarray(V, float), F)
    frac = area / max(area.sum(), 1e-300)
    E = signed_spherical_triangle_areas(np.asarray(S, float), F)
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
