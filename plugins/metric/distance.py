"""Geometric distortion: the paper's vertex Hausdorff distance (eq. 4.1), symmetric surface Hausdorff,
MRMS and the paper's "geometric error" (Table 4.1).

Surface distances are point-to-triangle distances, exact, computed by libigl
(``igl.point_mesh_squared_distance``, an AABB tree) from points sampled on one surface to the other.
In every function taking two meshes, **A is the reference** (the original model): ``relative=True``
divides by the diagonal of A's bounding box.
"""

from __future__ import annotations

import igl
import numpy as np
from meshmark.plugins.geometry import triangle_areas
from meshmark.plugins.mesh import as_mesh_arrays, bounding_box_diagonal
from scipy.spatial import cKDTree

__all__ = [
    "corresponding_vertices",
    "vertex_displacement",
    "vertex_hausdorff",
    "sample_surface",
    "surface_distances",
    "surface_distance_summary",
    "hausdorff_distance",
    "mrms",
    "geometric_error",
]


def corresponding_vertices(V, V2) -> tuple[np.ndarray, np.ndarray]:
    """Check two ``(n, 3)`` vertex arrays that correspond row by row; return them as float64.

    Raises
    ------
    ValueError
        When a shape is not (n, 3) or the counts differ.
    """
    V = np.asarray(V, dtype=np.float64)
    V2 = np.asarray(V2, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or V2.ndim != 2 or V2.shape[1] != 3:
        raise ValueError(f"vertex arrays must be (n, 3), got {V.shape} and {V2.shape}")
    if V.shape[0] != V2.shape[0]:
        raise ValueError(
            f"vertex metrics need corresponding vertices (the same count), got {V.shape[0]} and {V2.shape[0]}"
        )
    return V, V2


def vertex_displacement(V, V2) -> np.ndarray:
    """Per-vertex displacement length ``||v'_i - v_i||``.

    Parameters
    ----------
    V, V2 : (n, 3) float
        Corresponding vertex positions (same connectivity).

    Returns
    -------
    (n,) float64

    Raises
    ------
    ValueError
        When the shapes are not (n, 3) or the counts differ.
    """
    V, V2 = corresponding_vertices(V, V2)
    return np.sqrt(np.einsum("ij,ij->i", V2 - V, V2 - V))


def vertex_hausdorff(V, V2, *, relative: bool = False) -> float:
    """Paper eq. (4.1): ``d(M, M') = max_i ||v'_i - v_i||`` over corresponding vertices.

    This is not a Hausdorff distance between surfaces (the paper borrows the name); it needs the
    same vertex count and order. See :func:`hausdorff_distance` for the surface version.

    Parameters
    ----------
    V, V2 : (n, 3) float
        Reference and modified vertex positions.
    relative : bool
        Divide by the bounding-box diagonal of ``V``.

    Raises
    ------
    ValueError
        When the counts differ.
    """
    d = vertex_displacement(V, V2)
    value = float(d.max()) if d.size else 0.0
    return value / _diagonal(V) if relative else value


def _diagonal(V) -> float:
    diag = bounding_box_diagonal(V)
    if diag <= 0:
        raise ValueError("relative distances need a reference with a non-degenerate bounding box (diagonal 0)")
    return diag


def sample_surface(V, F, samples: int, *, seed: int = 0) -> np.ndarray:
    """Area-weighted uniform random points on a triangle mesh.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    samples : int
        Number of points (>= 0).
    seed : int
        Seed of ``np.random.default_rng``.

    Returns
    -------
    (samples, 3) float64
        Faces are drawn with probability proportional to their area (uniformly when the total area
        is zero), then a uniform barycentric point in the face.
    """
    V, F = as_mesh_arrays(V, F)
    samples = int(samples)
    if samples < 0:
        raise ValueError(f"samples must be >= 0, got {samples}")
    if samples == 0 or F.shape[0] == 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = triangle_areas(V, F)
    total = area.sum()
    if total > 0:
        cdf = np.cumsum(area)
        face = np.searchsorted(cdf, rng.random(samples) * cdf[-1], side="right")
        face = np.minimum(face, F.shape[0] - 1)
    else:
        face = rng.integers(0, F.shape[0], samples)
    u = rng.random(samples)
    v = rng.random(samples)
    flip = u + v > 1.0
    u[flip] = 1.0 - u[flip]
    v[flip] = 1.0 - v[flip]
    A, B, C = a[face], b[face], c[face]
    return A + u[:, None] * (B - A) + v[:, None] * (C - A)


def _referenced(V, F) -> np.ndarray:
    return V[np.unique(F)]  # vertices referenced by a face (unreferenced ones are not on the surface)


def _tree(V, F):
    tree = igl.AABB()
    tree.init(V, F)
    return tree


def _distance(tree, V, F, P) -> np.ndarray:
    if P.shape[0] == 0:
        return np.zeros(0)
    return np.sqrt(np.maximum(tree.squared_distance(V, F, P)[0], 0.0))


def _checked_pair(Va, Fa, Vb, Fb):
    Va, Fa = as_mesh_arrays(Va, Fa)
    Vb, Fb = as_mesh_arrays(Vb, Fb)
    if Fa.shape[0] == 0 or Fb.shape[0] == 0:
        raise ValueError(f"surface distances need triangles on both meshes, got {Fa.shape[0]} and {Fb.shape[0]} faces")
    return Va, Fa, Vb, Fb


def surface_distances(Va, Fa, Vb, Fb, *, samples: int = 20000, seed: int = 0, relative: bool = False):
    """One-way surface distances in both directions.

    Points on each surface (``samples`` area-weighted random points, then every vertex referenced by a
    face) are measured against the other surface with exact point-to-triangle distances.

    Parameters
    ----------
    Va : (na, 3) float
    Fa : (ma, 3) int
        Surface A, the reference.
    Vb : (nb, 3) float
    Fb : (mb, 3) int
        Surface B.
    samples : int
        Random points per surface.
    seed : int
        Sampling seed, the same for both surfaces (so swapping A and B swaps the results exactly).
    relative : bool
        Divide by the bounding-box diagonal of A.

    Returns
    -------
    d_ab : (samples + ka,) float64
        Distance from each point of A to surface B: first the ``samples`` random points, then the
        ``ka`` referenced vertices of A.
    d_ba : (samples + kb,) float64
        Same from B to A.

    Raises
    ------
    ValueError
        When a mesh has no faces or its arrays are malformed.
    """
    Va, Fa, Vb, Fb = _checked_pair(Va, Fa, Vb, Fb)
    Pa = np.vstack([sample_surface(Va, Fa, samples, seed=seed), _referenced(Va, Fa)])
    Pb = np.vstack([sample_surface(Vb, Fb, samples, seed=seed), _referenced(Vb, Fb)])
    d_ab = _distance(_tree(Vb, Fb), Vb, Fb, Pa)
    d_ba = _distance(_tree(Va, Fa), Va, Fa, Pb)
    if relative:
        diag = _diagonal(Va)
        d_ab, d_ba = d_ab / diag, d_ba / diag
    return d_ab, d_ba


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d * d))) if d.size else 0.0


def _one_way(V, F, samples, seed, Vt, Ft) -> tuple[float, float, float]:
    """(max, rms, mean) of the distance from surface (V, F) to (Vt, Ft).

    RMS and mean are area integrals: they are estimated on the area-weighted random points only (the
    vertices over-weight finely meshed regions), or on the vertices when ``samples == 0``. The maximum
    is over all points, computed exactly but without querying vertices that cannot raise it: the
    distance from a vertex to its nearest referenced target vertex bounds its surface distance from above.
    """
    tree = _tree(Vt, Ft)
    d_s = _distance(tree, Vt, Ft, sample_surface(V, F, samples, seed=seed))
    P = _referenced(V, F)
    if d_s.size:
        upper = cKDTree(_referenced(Vt, Ft)).query(P)[0]
        P = P[upper > d_s.max()]
    d_v = _distance(tree, Vt, Ft, P)
    area = d_s if d_s.size else d_v
    top = max(float(d_s.max()) if d_s.size else 0.0, float(d_v.max()) if d_v.size else 0.0)
    return top, _rms(area), float(area.mean()) if area.size else 0.0


def surface_distance_summary(Va, Fa, Vb, Fb, *, samples: int = 20000, seed: int = 0, relative: bool = False) -> dict:
    """Hausdorff, MRMS and the one-way figures of A and B (same points and values as :func:`surface_distances`).

    Returns
    -------
    dict
        ``hausdorff``, ``mrms``, ``max_ab``, ``max_ba``, ``rms_ab``, ``rms_ba``, ``mean_ab``, ``mean_ba``
        (floats; relative to A's diagonal when ``relative``). The maxima equal those of
        :func:`surface_distances`; vertices that provably cannot raise them are not queried.
    """
    Va, Fa, Vb, Fb = _checked_pair(Va, Fa, Vb, Fb)
    samples = int(samples)
    max_ab, rms_ab, mean_ab = _one_way(Va, Fa, samples, seed, Vb, Fb)
    max_ba, rms_ba, mean_ba = _one_way(Vb, Fb, samples, seed, Va, Fa)
    out = {
        "max_ab": max_ab,
        "max_ba": max_ba,
        "rms_ab": rms_ab,
        "rms_ba": rms_ba,
        "mean_ab": mean_ab,
        "mean_ba": mean_ba,
    }
    if relative:
        diag = _diagonal(Va)
        out = {k: v / diag for k, v in out.items()}
    out["hausdorff"] = max(out["max_ab"], out["max_ba"])
    out["mrms"] = max(out["rms_ab"], out["rms_ba"])
    return out


def hausdorff_distance(Va, Fa, Vb, Fb, *, samples: int = 20000, seed: int = 0, relative: bool = False) -> float:
    """Symmetric surface Hausdorff distance: ``max(max d_ab, max d_ba)``, estimated on the sampled points.

    See :func:`surface_distances` for the parameters. The estimate is a lower bound of the true value
    that converges as ``samples`` grows; it is exact when the farthest points are vertices.
    """
    return surface_distance_summary(Va, Fa, Vb, Fb, samples=samples, seed=seed, relative=relative)["hausdorff"]


def mrms(Va, Fa, Vb, Fb, *, samples: int = 20000, seed: int = 0, relative: bool = False) -> float:
    """Maximum root mean square surface distance: the larger of the two one-way RMS distances.

    Each one-way RMS is estimated on the area-weighted random points (Monte-Carlo estimate of
    ``sqrt(1/|A| ∫_A d(p, B)^2 dp)``). With ``samples=0`` it falls back to the vertices.
    """
    return surface_distance_summary(Va, Fa, Vb, Fb, samples=samples, seed=seed, relative=relative)["mrms"]


def geometric_error(Va, Fa, Vb, Fb, *, samples: int = 20000, seed: int = 0) -> float:
    """The paper's Table 4.1 "geometric error", as meshmark defines it.

    The paper reports a "geometric error" per model but never defines it (section 4.1.1 only says the
    Hausdorff distance "is used to quantify the maximum geometric error"). meshmark takes it to be the
    symmetric surface Hausdorff distance between the reference A and the watermarked B, relative to the
    bounding-box diagonal of A: ``hausdorff_distance(..., relative=True)``.
    """
    return hausdorff_distance(Va, Fa, Vb, Fb, samples=samples, seed=seed, relative=True)
