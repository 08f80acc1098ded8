"""Single repairs of a triangle mesh, each a plain function on arrays usable (and tested) alone.

Duplicate and unreferenced vertices, degenerate and duplicate faces, small components, pinched
vertices, orientation, boundary loops. :func:`plugins.prepare.repair.prepare_mesh` chains them.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays, bounding_box_diagonal
from meshmark.plugins.prepare.topology import (
    N_EXAMPLES,
    MeshTopologyError,
    degenerate_face_mask,
    duplicate_face_mask,
    duplicate_vertex_groups,
    edge_table,
    face_components,
    halfedge_ends,
    orientation_classes,
    vertex_fans,
)

__all__ = [
    "merge_duplicate_vertices",
    "drop_unreferenced_vertices",
    "drop_degenerate_faces",
    "drop_duplicate_faces",
    "keep_largest_component",
    "split_pinched_vertices",
    "orient_faces",
    "orient_outward",
    "boundary_loops",
    "raise_non_manifold_edges",
]


def raise_non_manifold_edges(table, origin, components_note: str = "") -> None:
    bad = np.flatnonzero(table.face_count > 2)
    if not bad.size:
        return
    edges = table.edges[bad[:N_EXAMPLES]]
    if origin is not None:
        edges = origin[edges]
    raise MeshTopologyError(
        "non_manifold_edge", bad.size, edges.tolist(),
        f"mesh has {bad.size} non-manifold edges (shared by more than two faces; up to "
        f"{int(table.face_count.max())}), e.g. between input vertices {edges.tolist()}: this cannot be "
        "repaired without changing the surface, and a spherical map needs a manifold: mark it on the "
        "spectral domain, which takes it as it is (the default, --set domain=auto), or remove the extra "
        f"faces (internal walls, fins) in a mesh editor{components_note}",
    )


def merge_duplicate_vertices(V, F, tolerance: float = 1e-12, *, boundary_only: bool = True):
    """Merge coincident vertices into the first (lowest-index) one of each group.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    tolerance : float
        Merge distance relative to the bounding-box diagonal (``0``: exact duplicates only).
    boundary_only : bool
        Merge only boundary and unreferenced vertices (seam duplicates of OBJ files, triangle soups).
        Coincident *interior* vertices are two sheets of a closed surface touching each other;
        merging them would pinch the surface or create non-manifold edges, so they stay apart.

    Returns
    -------
    V : (k, 3) float64
        The first occurrences, in input order.
    F : (m, 3) int64
        Faces re-indexed (faces may become degenerate; see :func:`drop_degenerate_faces`).
    index : (n,) int64
        New index of every input vertex (increasing over first occurrences).
    """
    V, F = as_mesh_arrays(V, F)
    n = len(V)
    if boundary_only and len(F):
        table = edge_table(F, n)
        mergeable = np.ones(n, dtype=bool)
        mergeable[F.reshape(-1)] = False
        mergeable[table.edges[table.face_count == 1].reshape(-1)] = True
        rep = np.arange(n, dtype=np.int64)
        idx = np.flatnonzero(mergeable)
        # tolerance relative to the whole mesh's diagonal, not the candidates'
        rep[idx] = idx[duplicate_vertex_groups(V[idx], tolerance, scale=bounding_box_diagonal(V))]
    else:
        rep = duplicate_vertex_groups(V, tolerance)
    keep = rep == np.arange(n)
    new_of_old = np.cumsum(keep) - 1
    index = new_of_old[rep].astype(np.int64)
    return V[keep], index[F], index


def drop_unreferenced_vertices(V, F):
    """Drop vertices no face uses.

    Returns
    -------
    V : (k, 3) float64
    F : (m, 3) int64
    index : (n,) int64
        New index of every input vertex, ``-1`` for dropped ones.
    """
    V, F = as_mesh_arrays(V, F)
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    index = np.where(used, np.cumsum(used) - 1, -1).astype(np.int64)
    return V[used], index[F], index


def drop_degenerate_faces(V, F, tolerance: float = 1e-12):
    """Drop faces with a repeated vertex index or zero area (see :func:`degenerate_face_mask`).

    Returns
    -------
    F : (k, 3) int64
    keep : (m,) bool
    """
    V, F = as_mesh_arrays(V, F)
    keep = ~degenerate_face_mask(V, F, tolerance)
    return F[keep], keep


def drop_duplicate_faces(F):
    """Drop faces whose vertex set repeats an earlier face's (either orientation); keep the first.

    Returns
    -------
    F : (k, 3) int64
    keep : (m,) bool
    """
    F = np.asarray(F, dtype=np.int64)
    keep = ~duplicate_face_mask(F)
    return F[keep], keep


def keep_largest_component(F):
    """Keep the edge-connected component with the most faces (the first one on ties).

    Returns
    -------
    F : (k, 3) int64
    keep : (m,) bool
    """
    F = np.asarray(F, dtype=np.int64)
    count, labels = face_components(F)
    if count <= 1:
        return F, np.ones(len(F), dtype=bool)
    keep = labels == np.argmax(np.bincount(labels))
    return F[keep], keep


def split_pinched_vertices(V, F):
    """Give every fan of a non-manifold (pinched) vertex its own vertex.

    The vertex's first fan (the one holding its lowest corner) keeps the index; the other fans get
    copies appended after the existing vertices, in order of their first corner.

    Returns
    -------
    V : (n + s, 3) float64
    F : (m, 3) int64
    origin : (n + s,) int64
        Original vertex of every output vertex (``arange(n)`` followed by the split ones' sources).
    """
    V, F = as_mesh_arrays(V, F)
    n, m = len(V), len(F)
    if m == 0:
        return V, F, np.arange(n, dtype=np.int64)
    fans = vertex_fans(F, edge_table(F, n))
    corner_vertex = F.reshape(-1)
    fan_vertex = np.empty(fans.max() + 1, dtype=np.int64)
    fan_vertex[fans] = corner_vertex
    # fans are numbered by first corner, so the first fan of each vertex has the lowest label
    first_fan = np.full(n, len(fan_vertex), dtype=np.int64)
    np.minimum.at(first_fan, fan_vertex, np.arange(len(fan_vertex)))
    extra = np.flatnonzero(first_fan[fan_vertex] != np.arange(len(fan_vertex)))
    fan_index = fan_vertex.copy()
    fan_index[extra] = n + np.arange(len(extra))
    origin = np.concatenate([np.arange(n), fan_vertex[extra]]).astype(np.int64)
    return V[origin], fan_index[fans].reshape(-1, 3), origin


def orient_faces(F):
    """Orient faces consistently within each edge-connected component.

    Equivalent to a BFS over face adjacency that flips faces to agree with their parent, done as
    connected components of the ``(face, flipped?)`` graph; the lowest face of each component keeps
    its orientation.

    Returns
    -------
    F : (m, 3) int64
    flipped : (m,) bool

    Raises
    ------
    MeshTopologyError
        ``"non_orientable"`` when a component admits no consistent orientation (Moebius-like), and
        ``"non_manifold_edge"`` when an edge has more than two faces.
    """
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if m == 0:
        return F, np.zeros(0, dtype=bool)
    table = edge_table(F)
    raise_non_manifold_edges(table, None)
    keep_label, flip_label = orientation_classes(F, table)
    bad = np.flatnonzero(keep_label == flip_label)
    if bad.size:
        raise MeshTopologyError(
            "non_orientable", 1, F[bad[:N_EXAMPLES]].tolist(),
            f"mesh is not orientable ({bad.size} faces lie on a Moebius-like strip, e.g. faces "
            f"{bad[:N_EXAMPLES].tolist()}): no consistent normals exist; remove the twisted part",
        )
    _, comp = face_components(F, table)
    root = np.full(comp.max() + 1, m, dtype=np.int64)
    np.minimum.at(root, comp, np.arange(m))
    flipped = flip_label == keep_label[root[comp]]
    out = F.copy()
    out[flipped] = out[flipped][:, [0, 2, 1]]
    return out, flipped


def orient_outward(V, F):
    """Flip every closed component whose signed volume is negative (after :func:`orient_faces`).

    Open components are left as they are.

    Returns
    -------
    F : (m, 3) int64
    flipped : (m,) bool
    """
    V, F = as_mesh_arrays(V, F)
    m = len(F)
    if m == 0:
        return F, np.zeros(0, dtype=bool)
    table = edge_table(F, len(V))
    count, comp = face_components(F, table)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    volume = np.bincount(comp, np.einsum("ij,ij->i", a, np.cross(b, c)), minlength=count)
    open_comp = np.zeros(count, dtype=bool)
    open_comp[comp[table.order[table.start[table.face_count == 1]] // 3]] = True
    flip_comp = (volume < 0) & ~open_comp
    flipped = flip_comp[comp]
    out = F.copy()
    out[flipped] = out[flipped][:, [0, 2, 1]]
    return out, flipped


def boundary_loops(F, n_vertices: int | None = None) -> list[np.ndarray]:
    """Ordered boundary loops of a manifold, consistently oriented mesh.

    Each loop lists its vertices in the direction of the faces' own half-edges (``a -> b`` inside
    the face on it), starting at its lowest vertex; loops are ordered by that vertex.

    Raises
    ------
    MeshTopologyError
        ``"non_manifold_vertex"`` when a boundary vertex starts several boundary half-edges
        (split pinched vertices first).
    """
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return []
    n = int(F.max()) + 1 if n_vertices is None else int(n_vertices)
    table = edge_table(F, n)
    boundary_he = table.order[table.start[table.face_count == 1]]
    if boundary_he.size == 0:
        return []
    s, e = halfedge_ends(F)
    start, end = s[boundary_he], e[boundary_he]
    starts_per_vertex = np.bincount(start, minlength=n)
    if (starts_per_vertex > 1).any() or (np.bincount(end, minlength=n) != starts_per_vertex).any():
        where = np.flatnonzero((starts_per_vertex > 1) | (np.bincount(end, minlength=n) != starts_per_vertex))
        raise MeshTopologyError(
            "non_manifold_vertex", where.size, where[:N_EXAMPLES].tolist(),
            f"{where.size} boundary vertices (e.g. {where[:N_EXAMPLES].tolist()}) are pinched or the "
            "faces are not consistently oriented: split pinched vertices and orient faces first",
        )
    succ = np.full(n, -1, dtype=np.int64)
    succ[start] = end
    visited = np.zeros(n, dtype=bool)
    loops = []
    for v0 in np.sort(start):  # Python walk over boundary vertices only
        if visited[v0]:
            continue
        loop = [int(v0)]
        visited[v0] = True
        v = succ[v0]
        while v != v0:
            loop.append(int(v))
            visited[v] = True
            v = succ[v]
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops
