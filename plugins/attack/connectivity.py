"""Connectivity attacks: re-ordering, simplification, subdivision (Loop, midpoint 1:4, Kobbelt sqrt(3)),
cropping."""

from __future__ import annotations

import numpy as np
from meshmark.plugins.geometry import triangle_areas as face_areas
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = [
    "reorder",
    "simplify",
    "subdivide",
    "midpoint_subdivide",
    "sqrt3_subdivide",
    "crop",
    "remove_unreferenced",
    "face_areas",
]


def remove_unreferenced(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop vertices no face references and re-index ``F`` (order of the kept vertices is preserved)."""
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    new_index = np.cumsum(used) - 1
    return V[used].copy(), new_index[F].astype(np.int64)


def reorder(V, F, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Randomly permute vertices, faces and the corners of each face (cyclically, keeping orientation).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    seed : int

    Returns
    -------
    V2 : (n, 3) float64
        ``V2[p[i]] == V[i]`` for a random permutation ``p``.
    F2 : (m, 3) int64
        The same triangles (as oriented cycles of positions) in a random order.
    """
    V, F = as_mesh_arrays(V, F)
    rng = np.random.default_rng(seed)
    p = rng.permutation(len(V))  # old index -> new index
    V2 = np.empty_like(V)
    V2[p] = V
    F2 = p[F][rng.permutation(len(F))]
    shift = rng.integers(0, 3, size=len(F2))
    cols = (np.arange(3)[None, :] + shift[:, None]) % 3
    F2 = np.take_along_axis(F2, cols, axis=1)
    return V2, F2.astype(np.int64)


def simplify(V, F, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse simplification (``fast_simplification``) to ``ratio`` of the faces.

    Parameters
    ----------
    ratio : float
        Target fraction of faces to keep, in ``(0, 1]``. The result usually holds ``round(ratio * m)``
        faces within a few faces.
    """
    import fast_simplification

    V, F = as_mesh_arrays(V, F)
    if not (0 < ratio <= 1):
        raise ValueError(f"ratio must be in (0, 1], got {ratio!r}")
    if ratio == 1 or len(F) == 0:
        return V.copy(), F.copy()
    target = max(1, int(round(ratio * len(F))))
    V2, F2 = fast_simplification.simplify(V, F.astype(np.int32), target_count=target)
    V2, F2 = as_mesh_arrays(V2, F2)
    return remove_unreferenced(V2, F2)


def _edges(F: np.ndarray):
    """Unique undirected edges ``(e, 2)`` and, per face corner edge (``F[:, k] -> F[:, k+1]``), its edge id."""
    directed = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)  # (3m, 2): edge k of face f
    key = np.sort(directed, axis=1)
    edges, inverse = np.unique(key, axis=0, return_inverse=True)
    return edges, inverse.reshape(-1).reshape(len(F), 3), directed


def midpoint_subdivide(V, F, iterations: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Regular 1:4 subdivision: a new vertex at each edge midpoint, each triangle split into four.

    The surface is unchanged (the new vertices lie on the old edges); faces x4 per iteration.
    """
    V, F = as_mesh_arrays(V, F)
    for _ in range(int(iterations)):
        edges, face_edge, _ = _edges(F)
        n = len(V)
        V = np.vstack([V, 0.5 * (V[edges[:, 0]] + V[edges[:, 1]])])
        m01, m12, m20 = (n + face_edge[:, k] for k in range(3))
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        F = np.concatenate(
            [np.stack(t, axis=1) for t in ((a, m01, m20), (b, m12, m01), (c, m20, m12), (m01, m12, m20))]
        ).astype(np.int64)
    return V, F


def sqrt3_subdivide(V, F, iterations: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Kobbelt's sqrt(3) subdivision (SIGGRAPH 2000): faces x3 per iteration.

    Each face gets a vertex at its centroid joined to its three corners; every interior original edge
    is flipped (so it joins the two adjacent centroids); every original vertex of valence ``n`` is
    relaxed to ``(1 - a_n) v + a_n * mean(neighbours)`` with ``a_n = (4 - 2 cos(2 pi / n)) / 9``.
    Boundary edges are not flipped and boundary vertices are not moved (a simplification of Kobbelt's
    boundary rule).
    """
    from meshmark.plugins.geometry import uniform_adjacency

    V, F = as_mesh_arrays(V, F)
    for _ in range(int(iterations)):
        n, m = len(V), len(F)
        edges, face_edge, directed = _edges(F)
        # relaxation of the old vertices
        A = uniform_adjacency(F, n)
        valence = np.asarray(A.sum(axis=1)).reshape(-1)
        count = np.bincount(face_edge.reshape(-1), minlength=len(edges))
        boundary_vertex = np.zeros(n, dtype=bool)
        boundary_vertex[edges[count == 1].reshape(-1)] = True
        safe = np.maximum(valence, 1)
        alpha = (4.0 - 2.0 * np.cos(2.0 * np.pi / safe)) / 9.0
        mean_neighbour = (A @ V) / safe[:, None]
        relaxed = (1 - alpha)[:, None] * V + alpha[:, None] * mean_neighbour
        keep = boundary_vertex | (valence == 0)
        relaxed[keep] = V[keep]
        centroids = V[F].mean(axis=1)
        V_new = np.vstack([relaxed, centroids])
        # each corner edge a->b of face f gives the triangle (a, b, c_f); flip interior edge pairs
        a = directed[:, 0]
        b = directed[:, 1]
        face_of = np.repeat(np.arange(m), 3)
        c = n + face_of
        eid = face_edge.reshape(-1)
        order = np.argsort(eid, kind="stable")
        sorted_eid = eid[order]
        first = np.ones(len(order), dtype=bool)
        first[1:] = sorted_eid[1:] != sorted_eid[:-1]
        starts = np.flatnonzero(first)
        sizes = np.diff(np.r_[starts, len(order)])
        tris = []
        # boundary (and non-manifold) corner edges keep their triangle
        single = np.ones(len(order), dtype=bool)
        pair_starts = starts[sizes == 2]
        i1, i2 = order[pair_starts], order[pair_starts + 1]
        single[i1] = False
        single[i2] = False
        s = np.flatnonzero(single)
        tris.append(np.stack([a[s], b[s], c[s]], axis=1))
        # pair: (a, b, c1) and (b, a, c2) -> (a, c2, c1) and (b, c1, c2)
        tris.append(np.stack([a[i1], c[i2], c[i1]], axis=1))
        tris.append(np.stack([b[i1], c[i1], c[i2]], axis=1))
        V, F = V_new, np.concatenate(tris).astype(np.int64)
    return V, F


def subdivide(V, F, scheme: str = "loop", iterations: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Subdivide ``iterations`` times with ``scheme``.

    Parameters
    ----------
    scheme : {"loop", "midpoint", "sqrt3"}
        ``"loop"``: Loop's smoothing scheme (``igl.loop``; unreferenced vertices are dropped first), faces x4; ``"midpoint"``: regular 1:4 split
        without moving anything (:func:`midpoint_subdivide`), faces x4; ``"sqrt3"``: Kobbelt's scheme
        (:func:`sqrt3_subdivide`), faces x3.
    iterations : int
        >= 0.
    """
    V, F = as_mesh_arrays(V, F)
    if int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    if scheme == "loop":
        if iterations == 0:
            return V.copy(), F.copy()
        import igl

        V, F = remove_unreferenced(V, F)  # igl.loop returns NaN for unreferenced vertices
        V2, F2 = igl.loop(V, F, int(iterations))
        return as_mesh_arrays(V2, F2)
    if scheme == "midpoint":
        return midpoint_subdivide(V, F, iterations)
    if scheme == "sqrt3":
        return sqrt3_subdivide(V, F, iterations)
    raise ValueError(f"scheme must be 'loop', 'midpoint' or 'sqrt3', got {scheme!r}")


def crop(V, F, fraction: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Remove about ``fraction`` of the surface area with a plane cut.

    A unit direction ``d`` is drawn from ``seed``; faces are ordered by the height ``d . centroid`` and
    the highest ones are removed until their area reaches ``fraction`` of the total (so the removed
    area is exact up to one face). Unreferenced vertices are removed.

    Parameters
    ----------
    fraction : float
        In ``[0, 1)``.
    """
    V, F = as_mesh_arrays(V, F)
    if not (0 <= fraction < 1):
        raise ValueError(f"fraction must be in [0, 1), got {fraction!r}")
    rng = np.random.default_rng(seed)
    d = rng.standard_normal(3)
    d /= np.linalg.norm(d)
    height = V[F].mean(axis=1) @ d
    area = face_areas(V, F)
    order = np.argsort(-height, kind="stable")
    removed_before = np.cumsum(area[order]) - area[order]  # area of faces strictly higher
    drop = order[removed_before + 0.5 * area[order] < fraction * area.sum()]
    keep = np.ones(len(F), dtype=bool)
    keep[drop] = False
    return remove_unreferenced(V, F[keep])
