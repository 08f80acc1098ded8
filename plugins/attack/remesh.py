"""Isotropic remeshing to a target edge length: a new, near-regular connectivity on the same surface.

Two implementations: pymeshlab's ``meshing_isotropic_explicit_remeshing`` (Botsch-Kobbelt split / collapse
/ flip / relax, when pymeshlab is installed) and a numpy/libigl one that needs nothing more: 1:4 midpoint
subdivision until the edges are shorter than the target, quadric edge collapse (fast_simplification) to
the face count of an equilateral mesh of that edge length, then tangential Laplacian relaxation with
projection onto the input surface (``igl.AABB``). Plain functions ``(V, F, ...) -> (V', F')``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.sparse as sp
from meshmark.plugins.attack.connectivity import midpoint_subdivide, simplify
from meshmark.plugins.geometry import uniform_adjacency, unique_edges, vertex_normals
from meshmark.plugins.mesh import as_mesh_arrays

__all__ = ["mean_edge_length", "isotropic_remesh", "tangential_relaxation"]


def mean_edge_length(V: np.ndarray, F: np.ndarray) -> float:
    """Mean length of the (unique) edges of a triangle mesh."""
    E = unique_edges(F, len(V))
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean())


def tangential_relaxation(V, F, V_surface, F_surface, iterations: int = 5, step: float = 0.5):
    """Move each vertex toward the centroid of its neighbours within its tangent plane, then project it back
    onto the surface ``(V_surface, F_surface)``; evens out the triangles without changing the shape.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        The mesh to relax.
    V_surface, F_surface
        The surface it must stay on.
    iterations : int
    step : float
        Fraction of the tangential move taken per iteration, in ``(0, 1]``.
    """
    import igl

    if not 0 < step <= 1:
        raise ValueError(f"step must be in (0, 1], got {step!r}")
    A = uniform_adjacency(F, len(V))
    degree = np.asarray(A.sum(axis=1)).reshape(-1)
    W = sp.diags(1.0 / np.maximum(degree, 1)) @ A
    edges, count = unique_edges(F, len(V), return_counts=True)
    boundary = np.zeros(len(V), dtype=bool)
    boundary[edges[count == 1].reshape(-1)] = True
    tree = igl.AABB()
    tree.init(V_surface, F_surface)
    out = V.copy()
    for _ in range(int(iterations)):
        N = vertex_normals(out, F)
        move = W @ out - out
        move -= np.einsum("ij,ij->i", move, N)[:, None] * N
        move[boundary | (degree == 0)] = 0.0
        _, _, out = tree.squared_distance(V_surface, F_surface, out + step * move)
    return out


def isotropic_remesh(
    V, F, target_edge_length: float | None = None, *, relative: float = 1.0, iterations: int = 5,
    implementation: Literal["auto", "numpy", "pymeshlab"] = "auto",
):
    """Remesh to near-equilateral triangles of a target edge length.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    target_edge_length : float, optional
        Absolute target; default ``relative`` times the input's mean edge length.
    relative : float
        Target as a multiple of the mean edge length (1 and 2 in the benchmark) when no absolute one.
    iterations : int
        Remeshing (pymeshlab) or relaxation (numpy) iterations.
    implementation : {"auto", "numpy", "pymeshlab"}
        ``auto`` uses pymeshlab when it is installed, numpy otherwise.
    """
    V, F = as_mesh_arrays(V, F)
    if len(F) == 0:
        raise ValueError("the mesh has no faces; nothing to remesh")
    if target_edge_length is None:
        if not relative > 0:
            raise ValueError(f"relative must be > 0, got {relative!r}")
        target_edge_length = relative * mean_edge_length(V, F)
    if not target_edge_length > 0:
        raise ValueError(f"target_edge_length must be > 0, got {target_edge_length!r}")
    if implementation not in ("auto", "numpy", "pymeshlab"):
        raise ValueError(f"implementation must be 'auto', 'numpy' or 'pymeshlab', got {implementation!r}")
    if implementation in ("auto", "pymeshlab"):
        try:
            import pymeshlab
        except ImportError as error:
            if implementation == "pymeshlab":
                raise ValueError("implementation='pymeshlab' needs pymeshlab: pip install pymeshlab "
                                 "(or use implementation='numpy', which needs nothing more)") from error
        else:
            return _pymeshlab_remesh(pymeshlab, V, F, float(target_edge_length), int(iterations))
    return _numpy_remesh(V, F, float(target_edge_length), int(iterations))


def _pymeshlab_remesh(pymeshlab, V, F, target: float, iterations: int):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=V, face_matrix=F))
    ms.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(target), iterations=iterations)
    m = ms.current_mesh()
    return np.asarray(m.vertex_matrix(), dtype=float), np.asarray(m.face_matrix(), dtype=np.int64)


def _numpy_remesh(V, F, target: float, iterations: int):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())
    faces_wanted = max(8, int(round(area / (np.sqrt(3) / 4 * target**2))))
    V1, F1 = V, F
    while mean_edge_length(V1, F1) > 0.7 * target and len(F1) < 4 * faces_wanted:
        V1, F1 = midpoint_subdivide(V1, F1, 1)
    if len(F1) > faces_wanted:
        V1, F1 = simplify(V1, F1, faces_wanted / len(F1))
    return tangential_relaxation(V1, F1, V, F, iterations), F1
