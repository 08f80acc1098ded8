"""Topology of a triangle mesh: edges, fans, components, boundary loops, and a plain-data report.

Everything here works on ``(V, F)`` arrays with numpy and ``scipy.sparse.csgraph``; nothing loops
over vertices or faces in Python. The building blocks (:func:`edge_table`, :func:`face_components`,
:func:`vertex_fans`, :func:`boundary_edge_components`) are shared with :mod:`meshmark.plugins.prepare.repair`.

Definitions used throughout
---------------------------
* An **edge** is an unordered pair of distinct-or-not vertex indices used by at least one face side.
* **Boundary edge**: used by exactly one face. **Non-manifold edge**: used by more than two faces.
* **Components** are *face-connected through shared edges* (two faces touching at a single vertex
  are in different components).
* A **fan** of a vertex is a maximal set of its incident faces that are linked, around the vertex,
  through manifold (two-face) edges. A vertex is **non-manifold** when it has more than one fan or
  lies on a non-manifold edge.
* **Genus** of a component ``c`` is ``(2 - chi_c - b_c) / 2`` with ``chi_c = V_c - E_c + F_c`` over the
  component's own vertices, edges and faces and ``b_c`` its number of boundary loops; it is reported
  only for components that are manifold and orientable (``None`` otherwise). For a closed component
  this is the usual ``chi = 2 - 2g``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from meshmark.plugins.geometry import connectivity_fingerprint, triangle_areas
from meshmark.plugins.mesh import as_mesh_arrays, bounding_box_diagonal
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = [
    "MeshTopologyError",
    "EdgeTable",
    "edge_table",
    "face_components",
    "vertex_fans",
    "orientation_classes",
    "boundary_edge_components",
    "duplicate_vertex_groups",
    "degenerate_face_mask",
    "duplicate_face_mask",
    "topology_report",
    "check_sphere_topology",
    "topology_meta",
    "attached_report",
]

#: how many example indices an error or a report names
N_EXAMPLES = 5


class MeshTopologyError(ValueError):
    """A mesh whose topology does not allow the requested processing.

    Attributes
    ----------
    problem : str
        Short code: ``"too_small"``, ``"genus"``, ``"open"``, ``"components"``,
        ``"non_manifold_edge"``, ``"non_manifold_vertex"``, ``"non_orientable"``, ``"repair_failed"``.
    count : int
        How many of the problem there are (handles, loops, components, edges, ...).
    where : list
        A few vertex indices, edges ``[a, b]`` or positions locating the problem (input indices
        when raised by :func:`plugins.prepare.prepare_mesh`).
    """

    def __init__(self, problem: str, count: int, where, message: str):
        super().__init__(message)
        self.problem = problem
        self.count = int(count)
        self.where = where


@dataclasses.dataclass
class EdgeTable:
    """Half-edges of ``F`` grouped into undirected edges.

    Half-edge ``h = 3 f + k`` goes from ``F[f, k]`` to ``F[f, (k + 1) % 3]``.

    Attributes
    ----------
    edges : (E, 2) int64
        Undirected edges, ``edges[:, 0] <= edges[:, 1]``, sorted.
    edge_of_halfedge : (3m,) int64
        Edge id of each half-edge.
    face_count : (E,) int64
        Number of face sides on each edge.
    order : (3m,) int64
        Half-edges sorted by edge id (stable), so each edge's half-edges are contiguous.
    start : (E,) int64
        Offset of each edge's first half-edge in ``order``.
    """

    edges: np.ndarray
    edge_of_halfedge: np.ndarray
    face_count: np.ndarray
    order: np.ndarray
    start: np.ndarray

    def halfedge_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The two half-edges ``(h1, h2)`` of every edge with exactly two faces."""
        two = np.flatnonzero(self.face_count == 2)
        return self.order[self.start[two]], self.order[self.start[two] + 1]

    def consecutive_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Consecutive half-edges on the same edge (links all faces of an edge in a chain)."""
        a, b = self.order[:-1], self.order[1:]
        same = self.edge_of_halfedge[a] == self.edge_of_halfedge[b]
        return a[same], b[same]


def halfedge_ends(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end vertex of each half-edge ``h = 3 f + k``; both ``(3m,) int64``."""
    return F.reshape(-1), F[:, [1, 2, 0]].reshape(-1)


def edge_table(F: np.ndarray, n_vertices: int | None = None) -> EdgeTable:
    """Group the half-edges of ``F`` into undirected edges.

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int, optional
        Number of vertices (defaults to ``F.max() + 1``).
    """
    F = np.asarray(F, dtype=np.int64)
    n = int(F.max()) + 1 if n_vertices is None and F.size else int(n_vertices or 0)
    s, e = halfedge_ends(F)
    n = max(n, 1)
    key = np.minimum(s, e) * n + np.maximum(s, e)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    new = np.ones(len(key), dtype=bool)
    new[1:] = sorted_key[1:] != sorted_key[:-1]
    start = np.flatnonzero(new).astype(np.int64)
    inverse = np.empty(len(key), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    uniq = sorted_key[start]
    counts = np.diff(np.append(start, len(key)))
    edges = np.stack([uniq // n, uniq % n], axis=1).astype(np.int64)
    return EdgeTable(edges, inverse, counts.astype(np.int64), order, start)


def unique_rows(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Groups of identical rows of a 2-D array (faster than ``np.unique(axis=0)``).

    Small non-negative integer rows are packed into one int64 key; otherwise rows are sorted by
    their first column and only the rows tied there are sorted by all columns.

    Returns
    -------
    first : (k,) int64
        Lowest row index of each group, increasing.
    inverse : (len(X),) int64
        Group of each row (groups numbered by first row).
    """
    X = np.asarray(X)
    n = len(X)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    bits = 63 // max(X.shape[1], 1)
    if np.issubdtype(X.dtype, np.integer) and X.min() >= 0 and X.max() < 2 ** bits:
        key = np.zeros(n, dtype=np.int64)
        for j in range(X.shape[1]):
            key = (key << bits) | X[:, j].astype(np.int64)
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        new = np.ones(n, dtype=bool)
        new[1:] = sorted_key[1:] != sorted_key[:-1]
    else:
        order = np.argsort(X[:, 0], kind="stable")
        c0 = X[order, 0]
        eq = c0[1:] == c0[:-1]
        tied = np.zeros(n, dtype=bool)
        tied[1:] |= eq
        tied[:-1] |= eq
        if tied.any():  # tied rows form whole runs; re-sort them by all columns (stable)
            at = np.flatnonzero(tied)
            sub = order[at]
            order[at] = sub[np.lexsort(X[sub].T[::-1])]
        Xs = X[order]
        new = np.ones(n, dtype=bool)
        new[1:] = np.any(Xs[1:] != Xs[:-1], axis=1)
    group_sorted = np.cumsum(new) - 1
    first_sorted = order[new]  # stable sorts: the first of a run is its lowest index
    rank = np.empty(len(first_sorted), dtype=np.int64)
    rank[np.argsort(first_sorted, kind="stable")] = np.arange(len(first_sorted))
    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = rank[group_sorted]
    return np.sort(first_sorted).astype(np.int64), inverse


def face_components(F: np.ndarray, table: EdgeTable | None = None) -> tuple[int, np.ndarray]:
    """Components of faces connected through shared edges.

    Returns
    -------
    count : int
    labels : (m,) int64
        Component of each face, numbered by first face (component 0 holds face 0).
    """
    m = len(F)
    if m == 0:
        return 0, np.zeros(0, dtype=np.int64)
    table = table or edge_table(F)
    a, b = table.consecutive_pairs()
    graph = sp.coo_matrix((np.ones(len(a), dtype=np.int8), (a // 3, b // 3)), shape=(m, m))
    count, labels = connected_components(graph, directed=False)
    return int(count), _renumber_by_first(labels.astype(np.int64))


def _renumber_by_first(labels: np.ndarray) -> np.ndarray:
    """Renumber labels so they appear in increasing order of first occurrence."""
    if labels.size == 0:
        return labels
    first = np.full(labels.max() + 1, labels.size, dtype=np.int64)
    np.minimum.at(first, labels, np.arange(labels.size))
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[labels]


def vertex_fans(F: np.ndarray, table: EdgeTable | None = None) -> np.ndarray:
    """Fan label of every corner: corners of one vertex linked through manifold edges share a label.

    Parameters
    ----------
    F : (m, 3) int64
    table : EdgeTable, optional

    Returns
    -------
    labels : (3m,) int64
        Fan id of corner ``3 f + k`` (the corner of vertex ``F[f, k]``); ids are global and numbered
        in order of first corner, so a vertex's first fan is the one holding its lowest corner.
    """
    m = len(F)
    table = table or edge_table(F)
    h1, h2 = table.halfedge_pairs()
    s, _ = halfedge_ends(F)
    # corner of a half-edge's start vertex is h itself; of its end vertex, the next corner in the face
    e1 = 3 * (h1 // 3) + (h1 % 3 + 1) % 3
    e2 = 3 * (h2 // 3) + (h2 % 3 + 1) % 3
    opposite = s[h1] != s[h2]  # consistently oriented pair: h1 = a->b, h2 = b->a
    a = np.concatenate([h1, e1])
    b = np.concatenate([np.where(opposite, e2, h2), np.where(opposite, h2, e2)])
    graph = sp.coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(3 * m, 3 * m))
    _, labels = connected_components(graph, directed=False)
    return _renumber_by_first(labels.astype(np.int64))


def orientation_classes(F: np.ndarray, table: EdgeTable | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Orientation classes of faces through manifold edges (the vectorized form of a BFS orientation).

    Builds the graph on ``2 m`` nodes ``(face, flipped?)`` in which two faces sharing a two-face edge
    are linked so that their orientations agree; a connected component is a consistent choice.

    Returns
    -------
    keep_label : (m,) int64
        Class of face ``f`` as it is.
    flip_label : (m,) int64
        Class of face ``f`` flipped. ``keep_label == flip_label`` marks a non-orientable part.
    """
    m = len(F)
    table = table or edge_table(F)
    h1, h2 = table.halfedge_pairs()
    s, _ = halfedge_ends(F)
    same = (s[h1] == s[h2]).astype(np.int64)  # same direction: one of the two must flip
    f1, f2 = h1 // 3, h2 // 3
    a = np.concatenate([f1, f1 + m])
    b = np.concatenate([f2 + same * m, f2 + (1 - same) * m])
    graph = sp.coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(2 * m, 2 * m))
    _, labels = connected_components(graph, directed=False)
    return labels[:m].astype(np.int64), labels[m:].astype(np.int64)


def boundary_edge_components(
    table: EdgeTable, n_vertices: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boundary edges grouped into loops (components of the boundary-edge graph).

    Returns
    -------
    boundary : (b,) int64
        Ids of boundary edges (one face).
    loop_of_edge : (b,) int64
        Loop of each boundary edge, numbered by first boundary edge.
    lengths : (L,) int64
        Number of edges of each loop. Where a vertex touches several loops (a pinched boundary
        vertex) those loops count as one here.
    """
    boundary = np.flatnonzero(table.face_count == 1)
    if boundary.size == 0:
        return boundary, np.zeros(0, np.int64), np.zeros(0, np.int64)
    ends = table.edges[boundary]
    graph = sp.coo_matrix((np.ones(len(ends), dtype=np.int8), (ends[:, 0], ends[:, 1])),
                          shape=(n_vertices, n_vertices))
    _, vlabels = connected_components(graph, directed=False)
    loop = _renumber_by_first(vlabels[ends[:, 0]].astype(np.int64))
    return boundary, loop, np.bincount(loop).astype(np.int64)


def duplicate_vertex_groups(V: np.ndarray, tolerance: float = 1e-12, *, scale: float | None = None) -> np.ndarray:
    """Representative (lowest index) of each vertex's group of coincident vertices.

    Parameters
    ----------
    V : (n, 3) float64
    tolerance : float
        Merge distance relative to the bounding-box diagonal; ``0`` merges exact duplicates only.
        Exact duplicates are always merged; near ones are chained (single linkage).
    scale : float, optional
        Length the tolerance is relative to (default: the bounding-box diagonal of ``V``).

    Returns
    -------
    representative : (n,) int64
        ``representative[i] <= i``; ``representative[i] == i`` for the first occurrence.
    """
    return _duplicate_groups(V, tolerance, scale)[0]


def _duplicate_groups(V, tolerance, scale=None) -> tuple[np.ndarray, int]:
    """:func:`duplicate_vertex_groups` and the number of distinct exact positions."""
    V = np.asarray(V, dtype=np.float64)
    n = len(V)
    if n == 0:
        return np.zeros(0, dtype=np.int64), 0
    if tolerance < 0 or not np.isfinite(tolerance):
        raise ValueError(f"merge tolerance must be a finite number >= 0, got {tolerance!r}")
    first, inv = unique_rows(V + 0.0)  # + 0.0 turns -0.0 into 0.0
    rep = first[inv]
    radius = tolerance * (bounding_box_diagonal(V) if scale is None else scale) if tolerance > 0 else 0.0
    if radius > 0 and len(first) > 1:
        # two points within ``radius`` differ by at most ``radius`` in x, so in x order every gap
        # between them is <= radius: only points with such a gap to a neighbour can pair up
        U = V[first]
        order = np.argsort(U[:, 0])
        close = np.diff(U[order, 0]) <= radius * (1 + 1e-9)  # a superset: the tree decides
        near = np.zeros(len(U), dtype=bool)
        near[order[1:][close]] = True
        near[order[:-1][close]] = True
        cand = np.flatnonzero(near)
        pairs = cKDTree(U[cand]).query_pairs(radius, output_type="ndarray") if len(cand) > 1 else []
        if len(pairs):
            pairs = cand[pairs]
            k = len(first)
            graph = sp.coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
            _, lab = connected_components(graph, directed=False)
            low = np.full(lab.max() + 1, n, dtype=np.int64)
            np.minimum.at(low, lab, first)
            rep = low[lab][inv]
    return rep, len(first)


def degenerate_face_mask(V: np.ndarray, F: np.ndarray, tolerance: float = 1e-12) -> np.ndarray:
    """Faces with a repeated vertex index or (numerically) zero area.

    Zero area means ``|(b - a) x (c - a)| <= (tolerance * diagonal) ** 2``, or below the float64 rounding
    error of that cross product (``16 eps |b - a| |c - a|``): corners that are collinear up to rounding (a
    face on an edge's float midpoint) have a tiny non-zero computed area.

    Returns
    -------
    mask : (m,) bool
    """
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    twice_area = 2.0 * triangle_areas(V, F)
    rounding = 16 * np.finfo(np.float64).eps * np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - a, axis=1)
    return repeated | (twice_area <= np.maximum((tolerance * bounding_box_diagonal(V)) ** 2, rounding))


def duplicate_face_mask(F: np.ndarray) -> np.ndarray:
    """Faces whose vertex set equals that of an earlier face (either orientation).

    Returns
    -------
    mask : (m,) bool
        True for every repeat after the first occurrence.
    """
    if len(F) == 0:
        return np.zeros(0, dtype=bool)
    first, _ = unique_rows(np.sort(F, axis=1))
    mask = np.ones(len(F), dtype=bool)
    mask[first] = False
    return mask


def topology_report(V, F, *, tolerance: float = 1e-12) -> dict:
    """Plain-data facts on the topology of a triangle mesh, computed on its indices as given.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    tolerance : float
        Coincidence distance for ``duplicate_vertices`` and zero area for ``degenerate_faces``,
        relative to the bounding-box diagonal.

    Returns
    -------
    dict
        ``vertices``, ``faces``, ``referenced_vertices``, ``unreferenced_vertices``,
        ``duplicate_vertices`` (vertices coinciding, within the tolerance, with a lower-index one),
        ``duplicate_vertices_exact`` (bit-identical positions), ``degenerate_faces``,
        ``duplicate_faces``, ``components`` and ``component_faces`` (face counts, largest first),
        ``boundary_loops`` (count) and ``boundary_loop_lengths`` (edges per loop, longest first),
        ``edges``, ``euler_characteristic`` (over referenced vertices: ``V_ref - E + F``),
        ``genus`` (sum of the per-component genera, ``None`` when any component has none; for one
        closed component it is the usual ``g`` of ``chi = 2 - 2g``), ``genus_per_component``
        (in component order, ``None`` for a non-manifold or non-orientable component),
        ``non_manifold_edges``, ``non_manifold_vertices``, ``consistently_oriented``, ``orientable``,
        ``closed``, ``manifold``, ``bbox_diagonal`` and ``examples`` (a few indices of each problem).
    """
    V, F = as_mesh_arrays(V, F)
    n, m = len(V), len(F)
    diag = bounding_box_diagonal(V)
    referenced = np.zeros(n, dtype=bool)
    referenced[F.reshape(-1)] = True
    rep, n_exact = _duplicate_groups(V, tolerance, diag)
    exact = n - n_exact
    report = {
        "vertices": n,
        "faces": m,
        "referenced_vertices": int(referenced.sum()),
        "unreferenced_vertices": int(n - referenced.sum()),
        "duplicate_vertices": int((rep != np.arange(n)).sum()),
        "duplicate_vertices_exact": exact,
        "degenerate_faces": int(degenerate_face_mask(V, F, tolerance).sum()) if m else 0,
        "duplicate_faces": 0,  # below: skipped when the edge table rules duplicates out
        "bbox_diagonal": diag,
    }
    if m == 0:
        report.update(components=0, component_faces=[], boundary_loops=0, boundary_loop_lengths=[],
                      edges=0, euler_characteristic=int(referenced.sum()), genus=None,
                      genus_per_component=[], non_manifold_edges=0, non_manifold_vertices=0,
                      consistently_oriented=True, orientable=True, closed=False, manifold=True,
                      examples={})
        return report

    table = edge_table(F, n)
    count = table.face_count
    n_comp, comp = face_components(F, table)
    s, e = halfedge_ends(F)

    # non-manifold edges and vertices
    nm_edges = np.flatnonzero(count > 2)
    fans = vertex_fans(F, table)
    corner_vertex = F.reshape(-1)
    corner_comp = np.repeat(comp, 3)
    fan_vertex = np.empty(fans.max() + 1, dtype=np.int64)
    fan_vertex[fans] = corner_vertex  # every corner of a fan has the fan's vertex
    fan_comp = np.empty_like(fan_vertex)
    fan_comp[fans] = corner_comp
    fans_per_vertex = np.bincount(fan_vertex, minlength=n)
    nm_vertex = fans_per_vertex > 1
    nm_vertex[table.edges[nm_edges].reshape(-1)] = True

    # orientation: every two-face edge traversed in opposite directions
    h1, h2 = table.halfedge_pairs()
    consistent = bool(np.all(s[h1] != s[h2])) and nm_edges.size == 0
    if consistent:
        # every manifold edge already agrees: each component is oriented as it is
        non_orientable_face = np.zeros(m, dtype=bool)
    else:
        keep_label, flip_label = orientation_classes(F, table)
        non_orientable_face = keep_label == flip_label

    # boundary loops
    boundary, loop_of_edge, loop_lengths = boundary_edge_components(table, n)

    # per-component Euler characteristic and genus
    comp_of_edge = comp[table.order[table.start] // 3]
    vc, fans_in_comp = np.unique(fan_vertex * n_comp + fan_comp, return_counts=True)
    V_c = np.bincount(vc % n_comp, minlength=n_comp)
    E_c = np.bincount(comp_of_edge, minlength=n_comp)
    F_c = np.bincount(comp, minlength=n_comp)
    # two faces on the same three vertices share all three edges; with at most two faces per edge
    # nothing else touches them, so they form a two-face component: without such components (and
    # with no edge of more than two faces) there is no duplicate face and no need to search
    if nm_edges.size or (F_c == 2).any():
        report["duplicate_faces"] = int(duplicate_face_mask(F).sum())
    b_c = np.zeros(n_comp, dtype=np.int64)
    if boundary.size:
        loop_comp = np.zeros(len(loop_lengths), dtype=np.int64)
        loop_comp[loop_of_edge] = comp_of_edge[boundary]
        b_c = np.bincount(loop_comp, minlength=n_comp)
    # a component is non-manifold when one of its vertices has several fans inside it
    bad_c = np.zeros(n_comp, dtype=bool)
    bad_c[(vc % n_comp)[fans_in_comp > 1]] = True
    bad_c[comp_of_edge[nm_edges]] = True
    bad_c[comp[non_orientable_face]] = True
    chi_c = V_c - E_c + F_c
    twice_genus = 2 - chi_c - b_c
    genus_c = [None if (bad or tg % 2 or tg < 0) else int(tg // 2) for bad, tg in zip(bad_c, twice_genus)]
    genus = None if any(g is None for g in genus_c) else int(sum(genus_c))

    closed = boundary.size == 0
    examples = {
        "non_manifold_edges": table.edges[nm_edges[:N_EXAMPLES]].tolist(),
        "non_manifold_vertices": np.flatnonzero(nm_vertex)[:N_EXAMPLES].tolist(),
        "boundary_loop_vertices": [
            int(table.edges[boundary[np.argmax(loop_of_edge == i)], 0])
            for i in np.argsort(-loop_lengths, kind="stable")[:N_EXAMPLES]
        ],
        "unreferenced_vertices": np.flatnonzero(~referenced)[:N_EXAMPLES].tolist(),
    }
    report.update(
        components=n_comp,
        component_faces=sorted(F_c.tolist(), reverse=True),
        boundary_loops=int(len(loop_lengths)),
        boundary_loop_lengths=sorted(loop_lengths.tolist(), reverse=True),
        edges=int(len(table.edges)),
        euler_characteristic=int(referenced.sum() - len(table.edges) + m),
        genus=genus,
        genus_per_component=genus_c,
        non_manifold_edges=int(nm_edges.size),
        non_manifold_vertices=int(nm_vertex.sum()),
        consistently_oriented=consistent,
        orientable=bool(not non_orientable_face.any()),
        closed=bool(closed),
        manifold=bool(nm_edges.size == 0 and not nm_vertex.any()),
        examples=examples,
    )
    return report


def check_sphere_topology(report: dict) -> None:
    """Raise unless a :func:`topology_report` describes a closed, manifold, genus-0, one-piece mesh.

    This is what a bijective spherical parameterization needs; a fallback parameterizer skips it.

    Raises
    ------
    MeshTopologyError
        ``problem`` is ``"too_small"``, ``"components"``, ``"non_manifold_edge"``,
        ``"non_manifold_vertex"``, ``"open"``, ``"non_orientable"`` or ``"genus"``.
    """
    ex = report.get("examples", {})
    fix = "run stage mesh.prepare first or use parameterize impl 'radial' (non-bijective fallback)"
    if report["referenced_vertices"] < 4 or report["faces"] == 0:
        raise MeshTopologyError(
            "too_small", report["faces"], [],
            f"mesh has {report['referenced_vertices']} referenced vertices and {report['faces']} faces: "
            "a closed surface needs at least 4 vertices and 4 faces",
        )
    if report["components"] > 1:
        raise MeshTopologyError(
            "components", report["components"], report["component_faces"][:N_EXAMPLES],
            f"mesh has {report['components']} components (face counts {report['component_faces'][:10]}): "
            "a spherical map needs one piece; prepare with keep_largest_component=True or split the file",
        )
    if report["non_manifold_edges"]:
        raise MeshTopologyError(
            "non_manifold_edge", report["non_manifold_edges"], ex.get("non_manifold_edges", []),
            f"mesh has {report['non_manifold_edges']} non-manifold edges (more than two faces), e.g. "
            f"{ex.get('non_manifold_edges', [])}: remove the extra faces in a mesh editor",
        )
    if report["non_manifold_vertices"]:
        raise MeshTopologyError(
            "non_manifold_vertex", report["non_manifold_vertices"], ex.get("non_manifold_vertices", []),
            f"mesh has {report['non_manifold_vertices']} non-manifold (pinched) vertices, e.g. "
            f"{ex.get('non_manifold_vertices', [])}: {fix} (it splits them)",
        )
    if not report["closed"]:
        raise MeshTopologyError(
            "open", report["boundary_loops"], ex.get("boundary_loop_vertices", []),
            f"mesh is open: {report['boundary_loops']} boundary loops of "
            f"{report['boundary_loop_lengths'][:10]} edges (a loop starts at vertices "
            f"{ex.get('boundary_loop_vertices', [])}): {fix} with fill_holes_max >= "
            f"{max(report['boundary_loop_lengths'])}",
        )
    if not report.get("orientable", True):
        raise MeshTopologyError("non_orientable", 1, [],
                                "mesh is not orientable (Moebius-like): no consistent normals exist")
    genus = report["genus"]
    if genus is None or genus > 0:
        handles = "unknown" if genus is None else f"{genus} ({'one handle' if genus == 1 else f'{genus} handles'})"
        raise MeshTopologyError(
            "genus", -1 if genus is None else genus, [],
            f"mesh has genus {handles}: a bijective spherical map does not exist; use parameterize impl "
            "'radial' (non-bijective fallback) or close the handle in a mesh editor",
        )


def topology_meta(n_vertices: int, F: np.ndarray, report: dict) -> dict:
    """What ``mesh.prepare`` attaches to the prepared mesh as ``meta["topology"]``.

    The report travels with the mesh through the graph; the connectivity fingerprint lets a
    later stage (the spherical parameterizer's topology check) use it only for this very
    connectivity, since stages copy ``meta`` onto meshes whose faces they change.

    Parameters
    ----------
    n_vertices : int
    F : (m, 3) int64
        The connectivity ``report`` describes.
    report : dict
        Its :func:`topology_report`.

    Returns
    -------
    dict
        ``{"connectivity": <32 hex digits>, "report": report}`` (plain data).
    """
    return {"connectivity": connectivity_fingerprint(n_vertices, F), "report": report}


def attached_report(meta: dict, n_vertices: int, F: np.ndarray) -> dict | None:
    """The topology report :func:`topology_meta` attached to a mesh, if it describes ``(n_vertices, F)``.

    Parameters
    ----------
    meta : dict
        A mesh's ``meta``.
    n_vertices : int
    F : (m, 3) int64

    Returns
    -------
    dict or None
        None when no report is attached or it was found for another connectivity (then the
        caller computes what it needs).
    """
    entry = meta.get("topology") if isinstance(meta, dict) else None
    if not isinstance(entry, dict) or "report" not in entry:
        return None
    if entry.get("connectivity") != connectivity_fingerprint(n_vertices, F):
        return None
    return entry["report"]
