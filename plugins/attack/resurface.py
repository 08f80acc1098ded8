"""Attacks that rebuild the surface: marching-cubes re-extraction from a winding-number (or signed-distance)
grid (the "FuncEvade" attack of Zhu et al.), a simulated scan (surface sampling with noise, then surface
reconstruction), and Taubin's non-shrinking λ/μ smoothing.

Plain functions ``(V, F, ...) -> (V', F')``, deterministic under a seed.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from meshmark.plugins.geometry import signed_volume, triangle_areas, umbrella_operator
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = ["taubin_smooth", "grid_shape", "grid_nodes", "narrow_band_distance", "marching_cubes_resurface", "simulated_scan", "surface_samples"]


def taubin_smooth(V, F, iterations: int = 10, lambda_: float = 0.5, mu: float = -0.53):
    """Taubin λ/μ smoothing (1995): each iteration a shrinking step ``λ`` then an inflating step ``μ`` of the
    uniform Laplacian, a low-pass filter that keeps the volume.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    iterations : int
        Number of λ/μ pairs (>= 0).
    lambda_ : float
        Shrinking step in ``(0, 1]``.
    mu : float
        Inflating step, negative with ``|mu| > lambda_`` (the pass band ends at ``1/lambda_ + 1/mu``).
    """
    V, F = as_mesh_arrays(V, F)
    if int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    if not 0 < lambda_ <= 1:
        raise ValueError(f"lambda_ must be in (0, 1], got {lambda_!r}")
    if not (mu < 0 and -mu > lambda_):
        raise ValueError(f"mu must be negative with |mu| > lambda_ ({lambda_}), got {mu!r}")
    W, has = umbrella_operator(F, len(V))
    out = V.copy()
    for _ in range(int(iterations)):
        for step in (lambda_, mu):
            delta = W @ out - out
            delta[~has] = 0.0
            out = out + step * delta
    return out, F.copy()


def grid_shape(lo: np.ndarray, hi: np.ndarray, resolution: int, pad: int = 2):
    """A regular grid over the box ``[lo, hi]``: ``resolution`` cells along its longest side and ``pad`` more
    cells on each side. Returns ``(origin (3,), node counts (nx, ny, nz), cell size)``."""
    if int(resolution) != resolution or resolution < 8:
        raise ValueError(f"resolution must be an integer >= 8, got {resolution!r}")
    h = float((hi - lo).max()) / resolution
    if not h > 0:
        raise ValueError("the mesh has a zero-size bounding box; nothing to re-extract")
    counts = np.ceil((hi - lo) / h).astype(int) + 2 * pad + 1
    return lo - pad * h, tuple(int(c) for c in counts), h


def grid_nodes(origin: np.ndarray, counts, h: float, step: int = 1) -> np.ndarray:
    """Nodes ``(kz, ky, kx, 3)`` of every ``step``-th grid index along each axis (x fastest in memory)."""
    axes = [origin[i] + h * np.arange(0, counts[i], step) for i in range(3)]
    Z, Y, X = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return np.stack([X, Y, Z], axis=-1)


def narrow_band_distance(signed_distance, origin, counts, h: float, band: float, levels: int = 3):
    """Distance and inside flags at every grid node, exact within ``band`` cells of the surface.

    Coarse to fine: the signed distance is evaluated on every ``2**levels``-th node, then at each finer
    level only where the coarser parent node is not provably farther than ``band`` cells (a node within
    ``sqrt(3) * step`` of its parent is on the same side, at least that much closer); elsewhere a lower
    bound and the parent's side are kept. So a grid of ``r**3`` nodes costs about ``r**2`` queries.

    Parameters
    ----------
    signed_distance : callable
        ``(k, 3) points -> (k,)`` signed distances, negative inside.
    origin, counts, h
        The grid (:func:`grid_shape`).
    band : float
        Cells from the surface within which distances are exact.
    levels : int
        Coarsening levels.

    Returns
    -------
    distance : (nz, ny, nx) float64
        Exact where ``<= band * h``, a lower bound above ``band * h`` elsewhere.
    inside : (nz, ny, nx) bool
    """
    step = 2**levels
    P = grid_nodes(origin, counts, h, step)
    S = signed_distance(P.reshape(-1, 3)).reshape(P.shape[:3])
    distance, inside = np.abs(S), S < 0
    while step > 1:
        step //= 2
        P = grid_nodes(origin, counts, h, step)
        parent = np.ix_(*(np.arange(k) // 2 for k in P.shape[:3]))
        reach = np.sqrt(3.0) * step * h
        far = distance[parent] > reach + band * h
        distance, inside = np.where(far, distance[parent] - reach, 0.0), inside[parent].copy()
        S = signed_distance(P[~far])
        distance[~far], inside[~far] = np.abs(S), S < 0
    return distance, inside


def _mesh_field(V, F, origin, counts, h, field: str, band: float):
    """Winding number (or signed distance, positive inside) at the grid nodes, exact within ``band`` cells
    of the surface. Farther away a closed surface's winding number is 0 or 1: it is taken from the side
    given by the pseudonormal signed distance (an AABB query, much cheaper than the winding number)."""
    import igl

    def signed(Q):
        return igl.signed_distance(Q, V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]

    distance, inside = narrow_band_distance(signed, origin, counts, h, band)
    if field == "signed-distance":
        return np.clip(np.where(inside, distance, -distance), -band * h, band * h).ravel(), 0.0
    values = inside.astype(float)
    near = distance <= band * h
    values[near] = igl.fast_winding_number(V, F, grid_nodes(origin, counts, h)[near])
    return values.ravel(), 0.5


def _oriented_faces(V2: np.ndarray, F2: np.ndarray) -> np.ndarray:
    """Faces with outward normals (signed volume >= 0): the fields below take inside as positive, and an
    inward-oriented input (negative volume, as ``horse.obj``) would otherwise flip their sign."""
    return F2[:, ::-1].copy() if len(F2) and signed_volume(V2, F2) < 0 else F2


def _extract(values, origin, counts, h, iso):
    import igl

    nodes = grid_nodes(origin, counts, h).reshape(-1, 3)
    V2, F2, _ = igl.marching_cubes(np.ascontiguousarray(values, dtype=float), nodes, *counts, iso)
    F2 = np.asarray(F2, dtype=np.int64)
    if len(F2) == 0:
        raise ValueError("marching cubes found no surface: raise the resolution")
    used = np.zeros(len(V2), dtype=bool)
    used[F2.reshape(-1)] = True
    index = np.cumsum(used) - 1
    V2, F2 = np.asarray(V2, dtype=float)[used], index[F2]
    return V2, _oriented_faces(V2, F2)


def marching_cubes_resurface(
    V, F, resolution: int = 128, field: Literal["winding-number", "signed-distance"] = "winding-number",
    band: float = 1.5,
):
    """Re-extract the surface by marching cubes from its winding-number field on a regular grid.

    The output has a new connectivity (about ``2 * (surface area / cell area)`` triangles) and its vertices
    lie on grid edges: the geometry is resampled at the grid's resolution, which erases detail below the
    cell size.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    resolution : int
        Cells along the longest side of the bounding box (128, 256).
    field : {"winding-number", "signed-distance"}
        ``winding-number`` (``igl.fast_winding_number``, iso-value 0.5: the attack of Zhu et al.) or the
        pseudonormal signed distance (iso-value 0, a smoother re-extraction).
    band : float
        Cells around the surface where the field is evaluated exactly.
    """
    V, F = as_mesh_arrays(V, F)
    if not band >= 1:
        raise ValueError(f"band must be >= 1 cell, got {band!r}")
    if field not in ("winding-number", "signed-distance"):
        raise ValueError(f"field must be 'winding-number' or 'signed-distance', got {field!r}")
    F = _oriented_faces(V, F)
    origin, counts, h = grid_shape(V.min(axis=0), V.max(axis=0), resolution)
    values, iso = _mesh_field(V, F, origin, counts, h, field, band)
    return _extract(values, origin, counts, h, iso)


def surface_samples(V, F, n: int, rng: np.random.Generator):
    """``n`` area-uniform random points on the surface with their face normals ``((n, 3), (n, 3))``."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    if not area.sum() > 0:
        raise ValueError("the mesh has zero surface area; nothing to sample")
    f = rng.choice(len(F), n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    P = a[f] + u[:, None] * (b[f] - a[f]) + v[:, None] * (c[f] - a[f])
    N = cross[f] / np.maximum(np.linalg.norm(cross[f], axis=1, keepdims=True), 1e-300)
    return P, N


def simulated_scan(
    V, F, n_points: int = 50000, noise: float = 0.001, resolution: int = 128, seed: int = 0,
    reconstruction: Literal["winding-number", "poisson"] = "winding-number",
):
    """A simulated 3D scan: seeded area-uniform surface samples, Gaussian noise along the normal, then a new
    surface from the oriented points.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    n_points : int
        Scanned points.
    noise : float
        Standard deviation of the depth noise, relative to the bounding-box diagonal.
    resolution : int
        Grid cells along the longest side for the reconstruction.
    seed : int
    reconstruction : {"winding-number", "poisson"}
        ``winding-number``: marching cubes (iso 0.5) of the point cloud's winding number
        (``igl.fast_winding_number`` on oriented points with per-point areas); ``poisson``: screened
        Poisson reconstruction (Kazhdan and Hoppe 2013) by pymeshlab, at octree depth
        ``log2(resolution)``.
    """
    V, F = as_mesh_arrays(V, F)
    if int(n_points) != n_points or n_points < 100:
        raise ValueError(f"n_points must be an integer >= 100, got {n_points!r}")
    if not noise >= 0:
        raise ValueError(f"noise must be >= 0, got {noise!r}")
    F = _oriented_faces(V, F)
    rng = np.random.default_rng(seed)
    P, N = surface_samples(V, F, int(n_points), rng)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    P = P + N * rng.normal(0.0, noise * diag, size=(len(P), 1))
    if reconstruction == "poisson":
        return _poisson(P, N, resolution)
    if reconstruction != "winding-number":
        raise ValueError(f"reconstruction must be 'winding-number' or 'poisson', got {reconstruction!r}")
    return _point_cloud_surface(P, N, V, F, resolution)


def _point_cloud_surface(P, N, V, F, resolution: int, band: float = 2.5):
    """Marching cubes (iso 0.5) of the oriented point cloud's winding number, exact within ``band`` cells
    of the points; farther, the side is that of the nearest point's normal."""
    import igl
    from scipy.spatial import cKDTree

    area = np.full(len(P), triangle_areas(V, F).sum() / len(P))
    tree = cKDTree(P)

    def signed(Q):
        d, i = tree.query(Q)
        return np.where(np.einsum("ij,ij->i", Q - P[i], N[i]) < 0, -d, d)

    origin, counts, h = grid_shape(P.min(axis=0), P.max(axis=0), resolution)
    distance, inside = narrow_band_distance(signed, origin, counts, h, band)
    values = inside.astype(float)
    near = distance <= band * h
    values[near] = igl.fast_winding_number(P, N, area, grid_nodes(origin, counts, h)[near])
    return _extract(values.ravel(), origin, counts, h, 0.5)


def _poisson(P: np.ndarray, N: np.ndarray, resolution: int):
    try:
        import pymeshlab
    except ImportError as error:
        raise ValueError("reconstruction='poisson' needs pymeshlab: pip install pymeshlab "
                         "(or use reconstruction='winding-number', which needs nothing more)") from error
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=P, v_normals_matrix=N))
    ms.generate_surface_reconstruction_screened_poisson(depth=int(np.ceil(np.log2(resolution))), preclean=True)
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), dtype=float), np.asarray(m.face_matrix(), dtype=np.int64)
