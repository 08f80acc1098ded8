"""The coarse-to-fine machinery shared by the bijective spherical maps (:mod:`.progressive`,
:mod:`.conformal`): orientation and normalization of the input, decimation into a hierarchy
that keeps the sphere topology, prolongation of a coarse map to the finer level, and spherical
untangling of the few triangles that fold.

Fine vertices are placed through their closest point on the coarser surface (barycentric
coordinates in the coarse face, mapped by the coarse spherical triangle) and the triangles that
fold are repaired by local spherical Tutte relaxation with mean value weights
(:func:`mean_value_weights`: the relaxed region keeps its density). Decimation uses
fast_simplification when its output keeps the sphere topology (checked), else libigl's
``igl.decimate``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from meshmark.plugins.geometry import corner_edges, cross_columns, signed_volume, uniform_adjacency

from .diagnostics import mesh_topology, orientation_signs

__all__ = [
    "outward_faces",
    "normalize_surface",
    "HalfEdgeSlots",
    "half_edge_slots",
    "mean_value_weights",
    "spherical_untangle",
    "decimate_for_hierarchy",
    "closest_point_barycentric",
    "barycentric_sphere",
    "prolong_to_fine",
]


def outward_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``F`` itself when the surface is outward oriented, else ``F`` with every triangle reversed
    (so the internal algorithms can assume ``det[S_a, S_b, S_c] > 0``)."""
    return F if signed_volume(V, F) >= 0 else np.ascontiguousarray(F[:, ::-1])


def normalize_surface(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Centre (area-weighted) and scale ``V`` to total area ``4 pi``; a copy."""
    a, b, c = corner_edges(V, F)
    x, y, z = cross_columns(b, c)
    A = 0.5 * np.sqrt(x * x + y * y + z * z)
    # area-weighted face centroids a + (b + c) / 3
    centre = np.array([(A * (a[k] + (b[k] + c[k]) / 3.0)).sum() for k in range(3)]) / A.sum()
    return (V - centre) * np.sqrt(4 * np.pi / A.sum())



class HalfEdgeSlots(NamedTuple):
    """Where the half-edges of a closed, consistently oriented manifold mesh sit in the CSR
    storage of its :func:`~meshmark.plugins.geometry.uniform_adjacency` (built once per mesh by :func:`half_edge_slots`, so
    per-edge weights are written straight into the CSR arrays, without a COO sort).

    Half-edge ``h = k * m + f`` runs from ``F[f, k]`` to ``F[f, (k + 1) % 3]``."""

    adjacency: sp.csr_matrix
    #: (3m,) CSR slot of the entry (head -> tail) of every half-edge
    forward: np.ndarray
    #: (3m,) CSR slot of the reverse entry (tail -> head)
    backward: np.ndarray
    #: (nnz,) row of every CSR slot
    row: np.ndarray


def half_edge_slots(F: np.ndarray, n: int) -> HalfEdgeSlots | None:
    """The :class:`HalfEdgeSlots` of ``F``, or None when some edge is not shared by exactly two
    oppositely oriented faces (open, non-manifold or inconsistently oriented meshes)."""
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    head = F.T.ravel()
    tail = F[:, [1, 2, 0]].T.ravel()
    index = np.arange(1, 3 * m + 1, dtype=float)  # 1-based: an explicit 0 would be dropped
    H = sp.csr_matrix((index, (head, tail)), shape=(n, n))
    if H.nnz != 3 * m:
        return None  # a repeated half-edge
    R = sp.csr_matrix((index, (tail, head)), shape=(n, n))
    if not (np.array_equal(H.indptr, R.indptr) and np.array_equal(H.indices, R.indices)):
        return None  # a half-edge without its twin
    slots = np.arange(3 * m)
    forward = np.empty(3 * m, dtype=np.int64)
    forward[H.data.astype(np.int64) - 1] = slots
    backward = np.empty(3 * m, dtype=np.int64)
    backward[R.data.astype(np.int64) - 1] = slots
    adjacency = sp.csr_matrix((np.ones(3 * m), H.indices, H.indptr), shape=(n, n))
    row = np.repeat(np.arange(n), np.diff(H.indptr))
    return HalfEdgeSlots(adjacency, forward, backward, row)


def mean_value_weights(S: np.ndarray, F: np.ndarray, slots: HalfEdgeSlots | None = None) -> sp.csr_matrix:
    """Row-normalized mean value weights of the (chordal) vertex stars of a spherical map.

    ``w_ij = (tan(a_ij / 2) + tan(b_ij / 2)) / |S_j - S_i|``, ``a_ij`` and ``b_ij`` the angles at
    ``i`` of the two faces sharing the edge ``ij`` (Floater 2003), each row divided by its sum. For
    a vertex whose star is not folded, ``S_i`` is then (up to the small offset of the chords from
    the tangent plane) the weighted mean of its neighbours whatever the shape of the star: a Tutte
    solve with these weights reproduces the map where it is valid, so relaxing a region keeps its
    local scale and anisotropy (uniform or length-based weights do not, and starve the compressed
    regions of an area-corrected map). All weights are positive, even in folded stars.

    Parameters
    ----------
    S : (n, 3) float64
        Unit vectors.
    F : (m, 3) int64
    slots : HalfEdgeSlots, optional
        :func:`half_edge_slots` of ``F`` (faster when the weights of several maps of the same
        mesh are needed).

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Non-symmetric, rows sum to 1, the sparsity pattern of :func:`~meshmark.plugins.geometry.uniform_adjacency`.
    """
    n = len(S)
    F = np.asarray(F, dtype=np.int64)
    _, b, c = corner_edges(S, F)
    # edge k runs from corner k to corner k + 1, as coordinate columns
    edge = [b, tuple(cj - bj for bj, cj in zip(b, c)), tuple(-cj for cj in c)]

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    length = [np.sqrt(dot(e, e)) for e in edge]
    half_tan = []
    for k in range(3):  # the angle at corner k lies between edge k and the reversed edge k - 1
        cosine = -dot(edge[k], edge[k - 1]) / np.maximum(length[k] * length[k - 1], 1e-300)
        cosine = np.clip(cosine, -1.0, 1.0)
        half_tan.append(np.sqrt((1.0 - cosine) / np.maximum(1.0 + cosine, 1e-12)))  # tan(angle / 2)
    # half-edge (corner k -> corner k + 1) gives its entry the angle at corner k, the reverse entry
    # the angle at corner k + 1
    inv = [1.0 / np.maximum(x, 1e-300) for x in length]
    forward = np.concatenate([half_tan[k] * inv[k] for k in range(3)])
    backward = np.concatenate([half_tan[(k + 1) % 3] * inv[k] for k in range(3)])
    if slots is not None:
        A = slots.adjacency
        data = np.empty(A.nnz)
        data[slots.forward] = forward
        data[slots.backward] += backward  # every slot is the reverse of exactly one half-edge
        total = np.bincount(slots.row, weights=data, minlength=n)
        data /= np.maximum(total[slots.row], 1e-300)
        return sp.csr_matrix((data, A.indices, A.indptr), shape=(n, n))
    head = F.T.ravel()
    tail = F[:, [1, 2, 0]].T.ravel()
    W = sp.csr_matrix((np.r_[forward, backward], (np.r_[head, tail], np.r_[tail, head])), shape=(n, n))
    total = np.asarray(W.sum(axis=1)).ravel()
    W.data /= np.maximum(np.repeat(total, np.diff(W.indptr)), 1e-300)
    return W


#: rounds without fewer folds after which ``spherical_untangle(mean_value=True)`` switches to uniform weights
_STALL = 6


def spherical_untangle(S: np.ndarray, F: np.ndarray, *, rings: int = 1, max_rounds: int = 60,
                       min_det: float = 0.0, max_fraction: float = 0.5,
                       vertex_log_weights: np.ndarray | None = None,
                       length_power: float = 0.0,
                       mean_value: bool = False,
                       adjacency: sp.csr_matrix | None = None,
                       slots: HalfEdgeSlots | None = None) -> np.ndarray:
    """Remove folded triangles of a spherical map by local Tutte relaxation.

    Each round frees the vertices of the folded faces and ``rings + round // 3`` rings around them and
    solves the uniform (Tutte) Laplace equation for them with the other vertices fixed, in 3D, then
    projects back to the sphere. Regions grow until no face is folded.

    Parameters
    ----------
    S : (n, 3) float64
        Unit vectors.
    F : (m, 3) int64
    rings : int
        Initial ring count around the folded faces.
    max_rounds : int
    min_det : float
        Faces with ``det[S_a, S_b, S_c] <= min_det`` count as folded.
    max_fraction : float
        Give up (return the current map) when the region would exceed this fraction of vertices.
    vertex_log_weights : (n,) float64, optional
        Edge weights ``exp((q_i + q_j) / 2)`` instead of uniform ones (the weights of an
        area-corrected Tutte map, so relaxation does not undo the area correction).
    length_power : float
        Also multiply each edge weight by ``|S_i - S_j| ** -length_power``, lengths taken from the
        input map. ``2`` makes the relaxed region keep the local scale of the input (compressed
        regions stay compressed instead of being spread evenly), so repairing the scattered folds
        of a prolonged map does not lose its area correction.
    mean_value : bool
        Use the :func:`mean_value_weights` of the input map instead (the other two weight options
        are then ignored): the relaxed region reproduces the input wherever its stars are valid, so
        only the folds and their immediate surroundings move and the local density is kept (horse,
        prolonged map with 328 folds: low-density area 1.9 % -> 1.8 %; uniform 16 %, length_power=2
        6.8 %); what :func:`~.progressive.progressive_sphere` uses. A fold inside a folded
        neighbourhood is a fixed point of these weights: when six rounds bring no fewer folds,
        the remaining ones are relaxed with uniform weights (a 194k-vertex horse: 32 folds left
        otherwise).
    adjacency : (n, n) scipy.sparse.csr_matrix, optional
        :func:`~meshmark.plugins.geometry.uniform_adjacency` of ``F`` when the caller already has it (not modified).
    slots : HalfEdgeSlots, optional
        :func:`half_edge_slots` of ``F`` when the caller has it (its adjacency is then used and
        the mean value weights are filled in place of its CSR storage).

    Returns
    -------
    (n, 3) float64
        The relaxed map, or the input when relaxation would leave more folded faces.
    """
    S = np.array(S, dtype=float, copy=True)
    S_start = S.copy()
    det = orientation_signs(S, F)
    bad = det <= min_det
    n_start = int(bad.sum())
    n = len(S)
    A = grow = None
    touched = None
    best_count, best_round, ring_start = n_start + 1, 0, 0  # fewest folds so far and when
    for r in range(max_rounds):
        if r:
            # only faces with a freed corner moved: re-evaluate those (same formula, same bits)
            det[touched] = orientation_signs(S, F[touched])
            bad = det <= min_det
        if not bad.any():
            return S  # nothing folded (any more): cannot be worse than the input
        if int(bad.sum()) < best_count:
            best_count, best_round = int(bad.sum()), r
        if mean_value and A is not None and A is not grow and r - best_round >= _STALL:
            # mean value weights reproduce a fold whose whole neighbourhood is folded (a fixed
            # point): finish the few folds left with uniform weights, from one ring again
            A, ring_start = grow, r
        if A is None:
            if slots is not None:
                adjacency = slots.adjacency
            A = uniform_adjacency(F, n) if adjacency is None else adjacency
            grow = A  # ring growth always on the plain adjacency
            if mean_value:
                A = mean_value_weights(S_start, F, slots)
            elif length_power or vertex_log_weights is not None:
                # reweight in place of the CSR pattern (no COO round trip and re-sort)
                A = A.tocsr()
                row = np.repeat(np.arange(n), np.diff(A.indptr))
                col = A.indices
                logw = np.zeros(len(col))
                if length_power:
                    length = np.linalg.norm(S_start[row] - S_start[col], axis=1)
                    logw -= length_power * np.log(np.maximum(length, 1e-12))
                if vertex_log_weights is not None:
                    q = np.asarray(vertex_log_weights, dtype=float)
                    logw += 0.5 * (q[row] + q[col])
                shift = logw.max() if length_power else q.max()
                A = sp.csr_matrix((np.exp(logw - shift), col, A.indptr), shape=(n, n))
        free = np.zeros(n, dtype=bool)
        free[F[bad].ravel()] = True
        for _ in range(rings + (r - ring_start) // 3):
            free = free | (grow @ free.astype(float) > 0)
        if free.sum() > max_fraction * n:
            break  # a global problem: local relaxation cannot fix it (the caller decides)
        fi = np.flatnonzero(free)
        Afi = A[fi]
        deg = np.asarray(Afi.sum(axis=1)).ravel()
        Aff = Afi[:, fi]
        K = (sp.diags(deg) - Aff).tocsc()
        # A[fi][:, fixed] @ S[fixed] = A[fi] @ S - A[fi][:, fi] @ S[fi], without slicing the fixed columns
        X = sla.splu(K).solve(np.asarray(Afi @ S - Aff @ S[fi]))
        nx = np.linalg.norm(X, axis=1, keepdims=True)
        if not np.isfinite(X).all() or (nx < 1e-12).any():
            break
        S[fi] = X / nx
        touched = free[F[:, 0]] | free[F[:, 1]] | free[F[:, 2]]
    else:
        bad = orientation_signs(S, F) <= min_det  # after the last round (a break leaves S as checked)
    if bad.sum() > n_start:
        return S_start  # never hand back a worse map
    return S


def decimate_for_hierarchy(V: np.ndarray, F: np.ndarray, target_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """A coarse copy with about ``target_vertices`` vertices and the same (sphere) topology.

    Tries ``fast_simplification`` (fast) and checks the result; falls back to libigl's
    topology-preserving ``igl.decimate`` when the fast one broke the topology.
    """
    import igl

    n = len(V)
    if target_vertices >= n:
        return V.copy(), F.copy()
    try:
        import fast_simplification
    except ImportError:  # pragma: no cover - listed dependency
        fast_simplification = None
    for agg in (7.0, 3.0, 1.0) if fast_simplification is not None else ():
        Vc, Fc = fast_simplification.simplify(V, F, 1.0 - target_vertices / n, agg=agg)
        Vc, Fc = np.asarray(Vc, float), np.asarray(Fc, np.int64)
        used = np.flatnonzero(np.bincount(Fc.ravel(), minlength=len(Vc)))  # = np.unique(Fc), no hashing
        if len(used) < len(Vc):
            remap = -np.ones(len(Vc), dtype=np.int64)
            remap[used] = np.arange(len(used))
            Vc, Fc = Vc[used], remap[Fc]
        t = mesh_topology(Vc, Fc)
        if (t["boundary_edges"] == 0 and t["nonmanifold_edges"] == 0 and t["inconsistent_edges"] == 0
                and t["nonmanifold_vertices"] == 0 and t["components"] == 1 and t["euler"] == 2
                and t["degenerate_faces"] == 0):
            return Vc, Fc
    out = igl.decimate(V, F, 2 * target_vertices)
    Vc, Fc = np.asarray(out[0], float), np.asarray(out[1], np.int64)
    return Vc, Fc


def closest_point_barycentric(V, Vc, Fc):
    """Closest point of each fine vertex on the coarse surface, as a coarse face and barycentric
    coordinates in it (clipped to the triangle, NaN of degenerate faces replaced by thirds).

    Returns
    -------
    T : (n, 3) int64
        Corners of the coarse face holding each closest point.
    B : (n, 3) float64
        Barycentric coordinates (rows sum to 1).
    """
    import igl

    _, face, P = igl.point_mesh_squared_distance(V, Vc, Fc)
    T = Fc[np.asarray(face, dtype=np.int64)]
    B = igl.barycentric_coordinates(P, Vc[T[:, 0]], Vc[T[:, 1]], Vc[T[:, 2]])
    B = np.clip(np.nan_to_num(B, nan=1.0 / 3.0), 0.0, 1.0)
    B /= B.sum(axis=1, keepdims=True)
    return T, B


def barycentric_sphere(T, B, Sc):
    """Unit vectors of the points with barycentric coordinates ``B`` in the spherical triangles ``T``."""
    S = np.einsum("ij,ijk->ik", B, Sc[T])
    return S / np.linalg.norm(S, axis=1, keepdims=True)


def prolong_to_fine(V: np.ndarray, Vc: np.ndarray, Fc: np.ndarray, Sc: np.ndarray,
                    F: np.ndarray | None = None, *, anchored: bool = False) -> np.ndarray:
    """Place fine vertices on the sphere through their closest point on the coarse surface.

    Parameters
    ----------
    V : (n, 3) float64
        Fine positions (same frame as ``Vc``).
    Vc : (k, 3) float64
    Fc : (l, 3) int64
    Sc : (k, 3) float64
        Coarse spherical map.
    F : (m, 3) int64, optional
        Fine faces (needed when ``anchored``).
    anchored : bool
        Refine the closest-point placement by an anchored Tutte solve (see the code comment).

    Returns
    -------
    (n, 3) float64
        Unit vectors.
    """
    S = barycentric_sphere(*closest_point_barycentric(V, Vc, Fc), Sc)
    if not anchored:
        return S
    # anchored Tutte refinement: the fine vertex nearest to each coarse vertex takes that coarse
    # vertex's sphere position; all others solve the uniform Laplace equation (conjugate gradients
    # started from the closest-point placement). With one anchor every few vertices the solve is
    # local and inherits the coarse density, and it removes the folds closest-point projection
    # makes in concave or thin parts.
    from scipy.spatial import cKDTree

    if F is None:
        raise ValueError("anchored prolongation needs the fine faces F")
    _, nearest = cKDTree(V).query(Vc)
    anchor, first = np.unique(nearest, return_index=True)
    n = len(V)
    fixed = np.zeros(n, dtype=bool)
    fixed[anchor] = True
    S[anchor] = Sc[first]
    A = uniform_adjacency(F, n)
    fi, bi = np.flatnonzero(~fixed), np.flatnonzero(fixed)
    Afree = A[fi]
    deg = np.asarray(Afree.sum(axis=1)).ravel()
    K = (sp.diags(deg) - Afree[:, fi]).tocsr()
    rhs = np.asarray(Afree[:, bi] @ S[bi])
    precond = sp.diags(1.0 / deg)
    X = np.empty((len(fi), 3))
    for k in range(3):
        X[:, k], _ = sla.cg(K, rhs[:, k], x0=S[fi, k], rtol=1e-8, maxiter=200, M=precond)
    S[fi] = X
    return S / np.linalg.norm(S, axis=1, keepdims=True)

