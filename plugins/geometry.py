"""The geometry kernels of meshmark: edges, adjacency, areas, normals, volumes, topology counts, spheres.

Every plugin takes these from here; none writes its own. All functions work on plain arrays,
``V`` / ``X`` / ``S`` of shape ``(n, 3) float64`` and ``F`` of shape ``(m, 3) int64``, are
vectorized (no Python loop over vertices or faces) and never modify their inputs.

libigl has several of these kernels (``igl.doublearea``, ``igl.per_vertex_normals``,
``igl.edges``, ``igl.adjacency_matrix``, ``igl.boundary_loop``). They are used here only where
they give the very same numbers as the code they replace, because the spherical path of the
watermark must stay byte-identical: ``igl.doublearea`` and ``igl.per_vertex_normals`` round
differently in the last bits (and the libigl call pays thread start-up on a busy machine), so
areas and normals are numpy; ``igl.edges`` returns the edges in another order and
``igl.adjacency_matrix`` an integer matrix, so edges and adjacency are numpy too (tests compare
both with libigl). ``igl.boundary_loop`` needs a manifold boundary, so boundary loops are counted
as components of the boundary-edge graph, which works on any mesh.

Areas come under two names, never one with a flag: :func:`triangle_areas` (surface triangles,
unsigned), :func:`spherical_triangle_areas` (solid angles, unsigned) and
:func:`signed_spherical_triangle_areas` (solid angles, negative for a clockwise triangle).
"""

from __future__ import annotations

import hashlib

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

__all__ = [
    "corner_edges",
    "cross_columns",
    "triple_products",
    "triangle_areas",
    "vertex_areas",
    "face_normals",
    "vertex_normals",
    "signed_volume",
    "spherical_triangle_areas",
    "signed_spherical_triangle_areas",
    "unique_edges",
    "uniform_adjacency",
    "adjacency_lists",
    "topology_counts",
    "euler_characteristic",
    "PLATONIC_SOLIDS",
    "platonic_solid",
    "subdivide_on_sphere",
    "icosphere",
    "connectivity_fingerprint",
]

PLATONIC_SOLIDS = ("icosahedron", "octahedron", "tetrahedron")
#: the largest icosphere level built on request (655,362 vertices at level 8, 2.6 M at 9)
MAX_ICOSPHERE_LEVEL = 9


def _faces(F) -> np.ndarray:
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or not (np.issubdtype(F.dtype, np.integer) or F.size == 0):
        raise ValueError(f"F must be an (m, 3) integer array of triangle corners, got shape {F.shape} {F.dtype}")
    return F.astype(np.int64, copy=False)


def _vertex_count(F: np.ndarray, n_vertices) -> int:
    """``n_vertices`` checked against ``F`` (default: ``F.max() + 1``)."""
    top = int(F.max()) + 1 if F.size else 0
    if n_vertices is None:
        return top
    n = int(n_vertices)
    if F.size and (F.min() < 0 or top > n):
        raise ValueError(f"F indexes vertices {int(F.min())}..{top - 1} but n_vertices is {n}: "
                         "pass the length of the vertex array")
    return n


# ---------------------------------------------------------------------------------- per-face vectors
def corner_edges(X: np.ndarray, F: np.ndarray):
    """Corner 0 of every face and the two edge vectors leaving it, as coordinate columns.

    Gathers of 1-D columns are several times faster than gathering rows of an ``(n, 3)`` array
    (horse, 97k faces: 2 ms instead of 5-11 ms for a determinant or an area).

    Parameters
    ----------
    X : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    a, b, c : tuple of three (m,) float64 columns each
        ``a = X[F[:, 0]]``, ``b = X[F[:, 1]] - a``, ``c = X[F[:, 2]] - a``, as ``(x, y, z)``.
    """
    x, y, z = np.ascontiguousarray(np.asarray(X, dtype=float).T)
    i, j, k = np.ascontiguousarray(np.asarray(F).T)
    ax, ay, az = x[i], y[i], z[i]
    return (ax, ay, az), (x[j] - ax, y[j] - ay, z[j] - az), (x[k] - ax, y[k] - ay, z[k] - az)


def cross_columns(b, c):
    """Cross product ``b x c`` of vectors given as coordinate columns (see :func:`corner_edges`).

    Returns
    -------
    tuple of three (m,) float64
    """
    return b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0]


def triple_products(X: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``det[X_a, X_b, X_c]`` per face: six times the signed volume of the tetrahedron (origin, a, b, c).

    Evaluated as ``X_a . ((X_b - X_a) x (X_c - X_a))`` (equal in exact arithmetic): the edge
    differences keep the sign right for tiny triangles, where ``X_a . (X_b x X_c)`` cancels.

    Parameters
    ----------
    X : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    (m,) float64
        Positive for a triangle seen counter-clockwise from outside (from beyond the origin).
    """
    a, b, c = corner_edges(X, F)
    out = a[0] * (b[1] * c[2] - b[2] * c[1])
    out += a[1] * (b[2] * c[0] - b[0] * c[2])
    out += a[2] * (b[0] * c[1] - b[1] * c[0])
    return out


def triangle_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Areas of the surface triangles (unsigned).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    (m,) float64
        ``|(b - a) x (c - a)| / 2`` (the same bits as ``0.5 * np.linalg.norm(np.cross(...), axis=1)``).
    """
    _, b, c = corner_edges(V, F)
    x, y, z = cross_columns(b, c)
    return 0.5 * np.sqrt(x * x + y * y + z * z)


def vertex_areas(V: np.ndarray, F: np.ndarray, face_areas: np.ndarray | None = None) -> np.ndarray:
    """Barycentric vertex areas: a third of the area of every triangle around each vertex.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    face_areas : (m,) float64, optional
        Per-face areas to distribute instead of :func:`triangle_areas` (for example
        :func:`spherical_triangle_areas` for the dual areas on the sphere).

    Returns
    -------
    (n,) float64
        Sums to the total area; 0 for vertices no face uses.
    """
    F = np.asarray(F)
    third = (triangle_areas(V, F) if face_areas is None else np.asarray(face_areas, dtype=float)) / 3.0
    return np.bincount(F.reshape(-1), weights=np.repeat(third, 3), minlength=len(V))


def face_area_vectors(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(b - a) x (c - a)`` per triangle: the unit normal times twice the area.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    (m, 3) float64
    """
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])



def face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit normals of the triangles (right-hand rule on the corner order).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    (m, 3) float64
        Zero rows for triangles of zero area.
    """
    fn = face_area_vectors(V, F)
    length = np.linalg.norm(fn, axis=1, keepdims=True)
    return fn / np.where(length > 0, length, 1.0)


def vertex_normals(V: np.ndarray, F: np.ndarray, face_cross: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals (the sum of the adjacent triangles' area vectors).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    face_cross : (m, 3) float64, optional
        ``(b - a) x (c - a)`` per face when the caller has it already.

    Returns
    -------
    (n, 3) float64
        Zero rows for vertices without area (unreferenced, or only degenerate triangles).
    """
    F = np.asarray(F)
    if face_cross is None:
        face_cross = face_area_vectors(V, F)
    corners = F.reshape(-1)
    N = np.stack(
        [np.bincount(corners, np.repeat(face_cross[:, k], 3), minlength=len(V)) for k in range(3)], axis=1
    )
    length = np.linalg.norm(N, axis=1, keepdims=True)
    return N / np.where(length > 0, length, 1.0)


def signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    """Signed volume enclosed by a closed, consistently oriented surface.

    Computed about the vertex centroid (``sum det[a - c, b - c, c - c] / 6``), which keeps the
    rounding small for a surface far from the origin; exact for any closed surface.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    float
        Positive for an outward-oriented closed surface, negative for an inward one.
    """
    V = np.asarray(V, dtype=float)
    return float(triple_products(V - V.mean(axis=0), F).sum() / 6.0)


# ------------------------------------------------------------------------------------ sphere areas
def spherical_triangle_areas(S: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unsigned areas (solid angles) of spherical triangles spanned by unit vectors.

    Van Oosterom & Strackee (1983): ``tan(E / 2) = |det[a, b, c]| / (1 + a.b + b.c + c.a)``.

    Parameters
    ----------
    S : (n, 3) float64
        Unit vectors (not renormalized here).
    F : (m, 3) int64

    Returns
    -------
    (m,) float64
        In ``[0, 2 pi]``; a closed, non-overlapping spherical mesh sums to ``4 pi``.
    """
    A, B, C = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    numerator = np.abs(np.einsum("ij,ij->i", A, np.cross(B, C)))
    denominator = 1.0 + np.einsum("ij,ij->i", A, B) + np.einsum("ij,ij->i", B, C) + np.einsum("ij,ij->i", C, A)
    return 2.0 * np.arctan2(numerator, denominator)


def signed_spherical_triangle_areas(S: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Signed areas (solid angles) of the spherical triangles of a map onto the sphere.

    The points are projected to the unit sphere first; the determinant is taken with edge
    differences (``a . ((b - a) x (c - a))``), so the sign of a tiny folded triangle is right.

    Parameters
    ----------
    S : (n, 3) float64
        Points of a spherical map (any nonzero length).
    F : (m, 3) int64

    Returns
    -------
    (m,) float64
        Positive for a triangle counter-clockwise seen from outside, negative for a folded one.
    """
    S = S / np.linalg.norm(S, axis=1, keepdims=True)
    A, B, C = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    det = np.einsum("ij,ij->i", A, np.cross(B - A, C - A))
    den = 1.0 + np.einsum("ij,ij->i", A, B) + np.einsum("ij,ij->i", B, C) + np.einsum("ij,ij->i", C, A)
    return 2.0 * np.arctan2(det, den)


# ------------------------------------------------------------------------------ edges and adjacency
def _edge_keys(F: np.ndarray, n: int) -> np.ndarray:
    a = np.r_[F[:, 0], F[:, 1], F[:, 2]]
    b = np.r_[F[:, 1], F[:, 2], F[:, 0]]
    return np.minimum(a, b) * np.int64(max(n, 1)) + np.maximum(a, b)


def unique_edges(F: np.ndarray, n_vertices: int | None = None, *, return_counts: bool = False):
    """Undirected edges of a triangle list, in lexicographic order.

    Sort-based (one 1-D integer key, sorted once; ``np.unique`` on rows hashes and is several
    times slower on a full mesh). Same edges, same order as ``np.unique(np.sort(edges, 1), axis=0)``.

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int, optional
        Length of the vertex array (default ``F.max() + 1``).
    return_counts : bool
        Also return how many face sides lie on each edge.

    Returns
    -------
    edges : (e, 2) int64
        ``edges[:, 0] <= edges[:, 1]``, sorted by first then second vertex.
    counts : (e,) int64
        Only with ``return_counts``: 1 on a boundary edge, 2 on a manifold one, more when non-manifold.
    """
    F = _faces(F)
    n = _vertex_count(F, n_vertices)
    key = _edge_keys(F, n)
    key.sort()
    first = np.r_[True, key[1:] != key[:-1]] if len(key) else np.zeros(0, dtype=bool)
    unique = key[first]
    n = max(n, 1)
    edges = np.stack([unique // n, unique % n], axis=1)
    if not return_counts:
        return edges
    return edges, np.diff(np.r_[np.flatnonzero(first), len(key)]).astype(np.int64)


def uniform_adjacency(F: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric 0/1 vertex adjacency matrix of the edges of ``F`` (the uniform graph Laplacian's off-diagonal).

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of float64
        ``A[i, j] = 1`` when ``i`` and ``j`` share an edge (``i != j`` for non-degenerate faces).
    """
    F = _faces(F)
    n = _vertex_count(F, n_vertices)
    i = F.ravel()
    j = F[:, [1, 2, 0]].ravel()
    A = sp.coo_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    A.data[:] = 1.0
    return A


def umbrella_operator(F: np.ndarray, n_vertices: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """The uniform (umbrella) averaging operator of Laplacian smoothing: ``(W @ V)[i]`` is the mean of
    vertex ``i``'s neighbours.

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int

    Returns
    -------
    W : (n, n) sparse
        Row-normalized :func:`uniform_adjacency` (zero rows for isolated vertices).
    has_neighbours : (n,) bool
    """
    A = uniform_adjacency(F, n_vertices)
    degree = np.asarray(A.sum(axis=1)).reshape(-1)
    has = degree > 0
    return sp.diags(np.where(has, 1.0 / np.maximum(degree, 1), 0.0)) @ A, has


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation ``(3, 3)`` drawn uniformly from SO(3) (QR of a Gaussian matrix, sign-fixed, det +1)."""
    Q, R = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def adjacency_lists(F: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Neighbours of every vertex in compressed form: ``indices[indptr[v]:indptr[v + 1]]``, sorted.

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int

    Returns
    -------
    indptr : (n + 1,) int64
    indices : (2 e,) int64
        The same neighbours as ``igl.adjacency_list(F)`` (for vertices used by a face).
    """
    A = uniform_adjacency(F, n_vertices)
    A.sort_indices()
    return A.indptr.astype(np.int64), A.indices.astype(np.int64)


# --------------------------------------------------------------------------------- topology counts
def euler_characteristic(F: np.ndarray, n_vertices: int | None = None) -> int:
    """``V - E + F`` over the vertices used by a face (2 for a sphere, 2 - 2g for genus g).

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int, optional

    Returns
    -------
    int
    """
    return topology_counts(F, n_vertices)["euler_characteristic"]


def topology_counts(F: np.ndarray, n_vertices: int | None = None) -> dict:
    """The counts of a triangle mesh's topology, from its indices alone.

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int, optional
        Length of the vertex array (default ``F.max() + 1``); vertices no face uses are counted
        in ``unreferenced_vertices`` and nowhere else.

    Returns
    -------
    dict
        ``vertices`` (used by a face), ``unreferenced_vertices``, ``edges``, ``faces``,
        ``euler_characteristic`` (``vertices - edges + faces``), ``boundary_edges`` (one face),
        ``non_manifold_edges`` (more than two faces), ``boundary_loops`` (components of the
        boundary-edge graph; loops meeting at a pinched vertex count as one) and ``components``
        (vertex-connected pieces).
    """
    F = _faces(F)
    n = _vertex_count(F, n_vertices)
    used = np.zeros(n, dtype=bool)
    used[F.reshape(-1)] = True
    n_used = int(used.sum())
    edges, counts = unique_edges(F, n, return_counts=True)
    components = loops = 0
    if len(F):
        graph = sp.coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        components = int(np.unique(labels[used]).size)
        border = edges[counts == 1]
        if len(border):
            bgraph = sp.coo_matrix((np.ones(len(border), dtype=np.int8), (border[:, 0], border[:, 1])),
                                   shape=(n, n))
            _, blabels = connected_components(bgraph, directed=False)
            loops = int(np.unique(blabels[border[:, 0]]).size)
    return {
        "vertices": n_used,
        "unreferenced_vertices": n - n_used,
        "edges": int(len(edges)),
        "faces": int(len(F)),
        "euler_characteristic": int(n_used - len(edges) + len(F)),
        "boundary_edges": int((counts == 1).sum()),
        "non_manifold_edges": int((counts > 2).sum()),
        "boundary_loops": loops,
        "components": components,
    }


# ------------------------------------------------------------------------------ spheres and solids
def _orient_outward(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    det = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]]))
    F = F.copy()
    flip = det < 0
    F[flip] = F[flip][:, [0, 2, 1]]
    return F


def platonic_solid(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A platonic solid with triangular faces, inscribed in the unit sphere, faces outward.

    Parameters
    ----------
    name : {"icosahedron", "octahedron", "tetrahedron"}

    Returns
    -------
    V : (n0, 3) float64
        Unit vectors (12, 6 or 4).
    F : (m0, 3) int64
        Outward-oriented triangles (20, 8 or 4).
    """
    if name not in PLATONIC_SOLIDS:
        raise ValueError(f"solid must be one of {PLATONIC_SOLIDS}, got {name!r}")
    if name == "tetrahedron":
        V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) / np.sqrt(3)
        F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], dtype=np.int64)
    elif name == "octahedron":
        V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
        F = np.array(
            [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
            dtype=np.int64,
        )
    else:
        p = (1.0 + np.sqrt(5.0)) / 2.0
        V = np.array(
            [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0],
             [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
             [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]],
            dtype=float,
        )
        V = V / np.linalg.norm(V, axis=1, keepdims=True)
        F = np.array(
            [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
             [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
             [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
             [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
            dtype=np.int64,
        )
    return V, _orient_outward(V, F)


def subdivide_on_sphere(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One 1-to-4 split of a spherical mesh, the new vertices projected onto the unit sphere.

    The new vertex of edge ``(v1, v2)`` (``v1 < v2``) is ``normalize(V[v1] + V[v2])``; new vertices
    follow their edges in lexicographic order after the old ones. Child ``k`` of face ``t`` is face
    ``k m + t``: ``(a, m_ab, m_ca)``, ``(b, m_bc, m_ab)``, ``(c, m_ca, m_bc)``, ``(m_ab, m_bc, m_ca)``.

    Parameters
    ----------
    V : (n, 3) float64
        Unit vectors.
    F : (m, 3) int64

    Returns
    -------
    V2 : (n + e, 3) float64
    F2 : (4 m, 3) int64
    parents : (e, 2) int64
        The edge ``(v1, v2)`` each new vertex ``n + i`` splits.
    """
    n, m = V.shape[0], F.shape[0]
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    lo = np.minimum(np.concatenate([a, b, c]), np.concatenate([b, c, a]))
    hi = np.maximum(np.concatenate([a, b, c]), np.concatenate([b, c, a]))
    edge_keys, inverse = np.unique(lo * n + hi, return_inverse=True)
    inverse = inverse.reshape(-1)
    v1, v2 = edge_keys // n, edge_keys % n
    new_ids = n + np.arange(edge_keys.size, dtype=np.int64)
    midpoints = V[v1] + V[v2]
    midpoints = midpoints / np.linalg.norm(midpoints, axis=1, keepdims=True)
    m_ab, m_bc, m_ca = new_ids[inverse[:m]], new_ids[inverse[m:2 * m]], new_ids[inverse[2 * m:]]
    F_new = np.concatenate(
        [
            np.stack([a, m_ab, m_ca], axis=1),
            np.stack([b, m_bc, m_ab], axis=1),
            np.stack([c, m_ca, m_bc], axis=1),
            np.stack([m_ab, m_bc, m_ca], axis=1),
        ]
    )
    parents = np.stack([v1, v2], axis=1).astype(np.int64)
    return np.concatenate([V, midpoints]), F_new.astype(np.int64), parents


def icosphere(level: int, base: str = "icosahedron") -> tuple[np.ndarray, np.ndarray]:
    """The unit sphere by ``level`` 1-to-4 splits of a platonic solid (see :func:`subdivide_on_sphere`).

    The same vertices and faces, in the same order, as the finest level of
    :func:`meshmark.plugins.sphere.subdivided_sphere`.

    Parameters
    ----------
    level : int
        ``0 .. 9``; the icosahedron gives ``10 * 4**level + 2`` vertices and ``20 * 4**level`` faces.
    base : {"icosahedron", "octahedron", "tetrahedron"}

    Returns
    -------
    V : (n, 3) float64
        Unit vectors, coarse to fine (the solid's vertices first).
    F : (m, 3) int64
        Outward-oriented triangles.
    """
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or not 0 <= level <= MAX_ICOSPHERE_LEVEL:
        raise ValueError(f"level must be an int in 0..{MAX_ICOSPHERE_LEVEL}, got {level!r}")
    V, F = platonic_solid(base)
    for _ in range(int(level)):
        V, F, _ = subdivide_on_sphere(V, F)
    return V, F


# ----------------------------------------------------------------------------------- fingerprints
def connectivity_fingerprint(n_vertices: int, F: np.ndarray) -> str:
    """A 128-bit hash of a mesh's connectivity (vertex count and every face index), as hex.

    Lets a stage check that facts attached to a mesh (its topology report) were found for this
    very connectivity: about 1 ms per million faces.

    Parameters
    ----------
    n_vertices : int
    F : (m, 3) int64

    Returns
    -------
    str
        32 hex digits; equal for equal ``(n_vertices, F)``.
    """
    F = np.ascontiguousarray(_faces(F), dtype=np.int64)
    h = hashlib.blake2b(digest_size=16)
    h.update(np.array([int(n_vertices), *F.shape], dtype=np.int64).tobytes())
    h.update(F.data)
    return h.hexdigest()
