"""Recursively subdivided spheres: the regular sampling hierarchy of the spherical wavelets.

A :class:`SphereHierarchy` starts from a platonic base (icosahedron, octahedron or
tetrahedron) inscribed in the unit sphere and splits every triangle 1-to-4 ``level`` times;
each new vertex is the midpoint of its parent edge projected back onto the sphere
(Schröder & Sweldens 1995, "Spherical wavelets", section 2; the paper's section 4.1.1).

Vertices are numbered coarse to fine: the base vertices first, then the vertices new at
level 1, then those new at level 2, ... so that the vertex set of level ``j`` is the prefix
``vertices[:counts[j]]`` and the vertices new at level ``j + 1`` are
``counts[j]:counts[j + 1]``. Within one level the new vertices follow their parent edges
``(v1, v2)`` (``v1 < v2``) in lexicographic order, which makes the numbering depend only on
the base and the level.

For every vertex ``m`` new at level ``j + 1`` the hierarchy keeps its Butterfly stencil on
level ``j`` (columns :data:`STENCIL_COLUMNS`): the parent edge ends ``v1, v2``; ``f1`` (the
third corner of the level-``j`` triangle holding the directed edge ``v1 -> v2``) and ``f2``
(the one holding ``v2 -> v1``); and the four wing vertices, the far corners of the triangles
across the edges ``(v1, f1)``, ``(v1, f2)``, ``(v2, f1)``, ``(v2, f2)`` (``e1 .. e4`` in
that order) -- the 8-point stencil of Dyn, Levin & Gregory's Butterfly scheme as used by
Schröder & Sweldens. On the coarse tetrahedron and octahedron some of these sites coincide;
the weights are then simply added.

Hierarchies depend only on ``(base, level)`` and are cached; their arrays are read-only.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from meshmark.plugins.geometry import (
    PLATONIC_SOLIDS,
    platonic_solid,
    spherical_triangle_areas,
    subdivide_on_sphere,
    vertex_areas,
)

__all__ = [
    "BASES",
    "MAX_LEVEL",
    "STENCIL_COLUMNS",
    "SphereHierarchy",
    "subdivided_sphere",
    "sample_count",
    "base_polyhedron",
    "vertex_dual_areas",
    "locate_in_hierarchy",
]

BASES = PLATONIC_SOLIDS
MAX_LEVEL = 9
STENCIL_COLUMNS = ("v1", "v2", "f1", "f2", "e1", "e2", "e3", "e4")
_BASE_FACES = {"icosahedron": 20, "octahedron": 8, "tetrahedron": 4}


@dataclasses.dataclass(frozen=True, eq=False)
class SphereHierarchy:
    """A subdivided sphere with the faces of every level and the Butterfly stencils.

    Attributes
    ----------
    base : str
        ``"icosahedron"``, ``"octahedron"`` or ``"tetrahedron"``.
    level : int
        Number of 1-to-4 subdivisions of the base.
    vertices : (N, 3) float64
        Unit vectors, coarse to fine (``N = counts[level]``).
    counts : tuple of int
        ``counts[j]`` = number of vertices of level ``j`` (``level + 1`` entries).
    faces : tuple of (m_j, 3) int64
        Outward-oriented triangles of each level ``j = 0 .. level`` (indices < ``counts[j]``).
    stencils : tuple of (counts[j+1] - counts[j], 8) int64
        ``stencils[j][i]`` = level-``j`` vertices ``v1, v2, f1, f2, e1, e2, e3, e4`` of the
        Butterfly stencil of vertex ``counts[j] + i`` (``j = 0 .. level - 1``).
    """

    base: str
    level: int
    vertices: np.ndarray
    counts: tuple
    faces: tuple
    stencils: tuple

    @property
    def key(self) -> tuple[str, int]:
        """``(base, level)``: what the hierarchy depends on (its cache key)."""
        return (self.base, self.level)

    @property
    def n_vertices(self) -> int:
        return int(self.counts[-1])

    def stencil(self, j: int) -> dict[str, np.ndarray]:
        """The Butterfly stencil of the vertices new at level ``j + 1`` as named columns."""
        if not 0 <= j < self.level:
            raise ValueError(f"stencil level must be in 0..{self.level - 1}, got {j}")
        return {name: self.stencils[j][:, i] for i, name in enumerate(STENCIL_COLUMNS)}

    def parents(self, j: int) -> np.ndarray:
        """``(counts[j+1] - counts[j], 2)`` parent edge ends of the vertices new at level ``j+1``."""
        if not 0 <= j < self.level:
            raise ValueError(f"parent level must be in 0..{self.level - 1}, got {j}")
        return self.stencils[j][:, :2]

    def dual_areas(self, j: int | None = None) -> np.ndarray:
        """Barycentric dual areas (a third of the adjacent spherical triangle areas) at level ``j``.

        They sum to ``4 pi``; default: the finest level.
        """
        j = self.level if j is None else int(j)
        if not 0 <= j <= self.level:
            raise ValueError(f"level must be in 0..{self.level}, got {j}")
        return _dual_areas_cached(self.base, self.level, j)

    def __repr__(self) -> str:
        return f"SphereHierarchy({self.base!r}, level={self.level}, N={self.n_vertices})"


def sample_count(base: str, level: int) -> int:
    """Number of vertices of the ``level``-times subdivided ``base``: ``F0 * 4**level / 2 + 2``."""
    _check_base(base)
    return int(_BASE_FACES[base] * 4 ** int(level) // 2 + 2)


def _check_base(base) -> None:
    if base not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {base!r}")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def base_polyhedron(base: str) -> tuple[np.ndarray, np.ndarray]:
    """Unit-sphere vertices and outward faces of a platonic base.

    Returns
    -------
    V : (n0, 3) float64
    F : (m0, 3) int64
    """
    _check_base(base)
    return platonic_solid(base)


def _half_edge_opposite(F: np.ndarray, n: int):
    """Sorted directed-edge keys ``a * n + b`` and the third corner of each such triangle."""
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    keys = np.concatenate([a * n + b, b * n + c, c * n + a])
    opp = np.concatenate([c, a, b])
    order = np.argsort(keys, kind="stable")
    keys, opp = keys[order], opp[order]
    if keys.size > 1 and np.any(keys[1:] == keys[:-1]):
        raise ValueError("subdivision needs a consistently oriented manifold mesh (a directed edge repeats)")
    return keys, opp


def _lookup(keys: np.ndarray, opp: np.ndarray, x: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    q = x * n + y
    pos = np.searchsorted(keys, q)
    pos = np.minimum(pos, keys.size - 1)
    if not np.array_equal(keys[pos], q):
        raise ValueError("subdivision needs a closed mesh (a directed edge has no twin)")
    return opp[pos]


def _subdivide(V: np.ndarray, F: np.ndarray):
    """One 1-to-4 split: new vertices, new faces and the Butterfly stencils of the new vertices."""
    n = V.shape[0]
    V_new, F_new, parents = subdivide_on_sphere(V, F)
    v1, v2 = parents[:, 0], parents[:, 1]
    keys, opp = _half_edge_opposite(F, n)
    f1 = _lookup(keys, opp, v1, v2, n)
    f2 = _lookup(keys, opp, v2, v1, n)
    e1 = _lookup(keys, opp, v1, f1, n)
    e2 = _lookup(keys, opp, f2, v1, n)
    e3 = _lookup(keys, opp, f1, v2, n)
    e4 = _lookup(keys, opp, v2, f2, n)
    stencil = np.stack([v1, v2, f1, f2, e1, e2, e3, e4], axis=1).astype(np.int64)
    return V_new, F_new, stencil


@functools.lru_cache(maxsize=64)
def _build(base: str, level: int) -> SphereHierarchy:
    if level == 0:
        V, F = base_polyhedron(base)
        return SphereHierarchy(base, 0, _readonly(V), (V.shape[0],), (_readonly(F),), ())
    coarse = _build(base, level - 1)
    V, F, stencil = _subdivide(coarse.vertices, coarse.faces[-1])
    return SphereHierarchy(
        base,
        level,
        _readonly(V),
        coarse.counts + (V.shape[0],),
        coarse.faces + (_readonly(F),),
        coarse.stencils + (_readonly(stencil),),
    )


def subdivided_sphere(base: str = "icosahedron", level: int = 5) -> SphereHierarchy:
    """The ``level``-times 1-to-4 subdivided ``base`` on the unit sphere (cached).

    Parameters
    ----------
    base : {"icosahedron", "octahedron", "tetrahedron"}
    level : int
        ``0 .. MAX_LEVEL``; the icosahedron has 12, 42, 162, 642, 2562, 10242, 40962, 163842,
        655362 ... vertices.

    Returns
    -------
    SphereHierarchy

    Raises
    ------
    ValueError
        For an unknown base or a level outside ``0 .. MAX_LEVEL``.
    """
    _check_base(base)
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)):
        raise ValueError(f"level must be an int in 0..{MAX_LEVEL}, got {level!r}")
    if not 0 <= int(level) <= MAX_LEVEL:
        raise ValueError(f"level must be in 0..{MAX_LEVEL}, got {level}")
    return _build(base, int(level))


def vertex_dual_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """A third of the spherical areas of the triangles around each vertex, ``(n,)`` (unit vectors ``V``)."""
    return vertex_areas(V, F, spherical_triangle_areas(V, F))


@functools.lru_cache(maxsize=64)
def _dual_areas_cached(base: str, level: int, j: int) -> np.ndarray:
    h = _build(base, level)
    return _readonly(vertex_dual_areas(h.vertices[: h.counts[j]], h.faces[j]))


def _triple_products(qx, qy, qz, Vx, Vy, Vz, iu, iv, iw):
    """``q . (v x w), q . (w x u), q . (u x v)`` for corner indices ``iu, iv, iw`` (componentwise).

    Two cross products instead of three: with ``p = q x v`` and ``r = q x w``,
    ``q . (v x w) = w . p``, ``q . (w x u) = u . r`` and ``q . (u x v) = -u . p``.
    """
    ux, uy, uz = Vx[iu], Vy[iu], Vz[iu]
    vx, vy, vz = Vx[iv], Vy[iv], Vz[iv]
    wx, wy, wz = Vx[iw], Vy[iw], Vz[iw]
    px, py, pz = qy * vz - qz * vy, qz * vx - qx * vz, qx * vy - qy * vx
    rx, ry, rz = qy * wz - qz * wy, qz * wx - qx * wz, qx * wy - qy * wx
    return wx * px + wy * py + wz * pz, ux * rx + uy * ry + uz * rz, -(ux * px + uy * py + uz * pz)


def locate_in_hierarchy(
    hierarchy: SphereHierarchy, Q: np.ndarray, level: int | None = None, *, tolerance: float = 1e-9
) -> tuple[np.ndarray, np.ndarray, int]:
    """Triangle of ``hierarchy.faces[level]`` whose cone holds each direction, by descent.

    The base face is the one with the nearest centre (the base is a regular polyhedron, so
    its spherical faces are exactly the spherical Voronoi cells of their centres). The four
    children of face ``t`` of level ``j`` (``m_j`` faces) are faces ``t, m_j + t,
    2 m_j + t, 3 m_j + t`` of level ``j + 1`` and tile its spherical triangle exactly (new
    vertices sit on the geodesic edge midpoints), so per level each query tests the three
    inner edges of the centre child (3 triple products, computed componentwise).

    Parameters
    ----------
    hierarchy : SphereHierarchy
    Q : (N, 3) float64
        Unit directions.
    level : int, optional
        Target level (default: the finest).
    tolerance : float
        A final barycentric below ``-tolerance`` counts the query as unlocated.

    Returns
    -------
    face : (N,) int64
    bary : (N, 3) float64
        Radial barycentrics (clamped to ``>= 0`` and renormalized for unlocated queries).
    unlocated : int
    """
    level = hierarchy.level if level is None else int(level)
    if not 0 <= level <= hierarchy.level:
        raise ValueError(f"level must be in 0..{hierarchy.level}, got {level}")
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim != 2 or Q.shape[1] != 3:
        raise ValueError(f"Q must be (N, 3), got {Q.shape}")
    V = hierarchy.vertices
    Vx, Vy, Vz = V[:, 0], V[:, 1], V[:, 2]
    qx, qy, qz = (np.ascontiguousarray(Q[:, i]) for i in range(3))
    centres = V[hierarchy.faces[0]].sum(axis=1)
    face = np.argmax(Q @ (centres / np.linalg.norm(centres, axis=1, keepdims=True)).T, axis=1).astype(np.int64)
    # children of (a, b, c): 0 = (a, mab, mca), 1 = (b, mbc, mab), 2 = (c, mca, mbc),
    # 3 = (mab, mbc, mca). The centre's weight opposite mab / mbc / mca is negative when q is
    # beyond the centre's edge towards corner c / a / b.
    beyond = np.array([2, 0, 1], dtype=np.int64)
    for j in range(level):
        m = hierarchy.faces[j].shape[0]
        centre = hierarchy.faces[j + 1][3 * m:]
        s0, s1, s2 = _triple_products(qx, qy, qz, Vx, Vy, Vz, centre[face, 0], centre[face, 1], centre[face, 2])
        worst = (s1 < s0).astype(np.int64)
        worst_value = np.minimum(s0, s1)
        worst[s2 < worst_value] = 2
        np.minimum(worst_value, s2, out=worst_value)
        child = np.where(worst_value < 0, beyond[worst], 3)
        face += m * child
    corners = hierarchy.faces[level][face]
    w = np.stack(_triple_products(qx, qy, qz, Vx, Vy, Vz, corners[:, 0], corners[:, 1], corners[:, 2]), axis=1)
    total = w.sum(axis=1, keepdims=True)
    # behind the triangle (or degenerate): make every weight very negative
    bary = np.where(total > 0, w / np.where(total > 0, total, 1.0), -np.inf)
    bad = ~(bary.min(axis=1) >= -tolerance)
    unlocated = int(bad.sum())
    if unlocated:
        b = np.clip(np.nan_to_num(bary[bad], nan=0.0, neginf=0.0), 0.0, None)
        sums = b.sum(axis=1, keepdims=True)
        bary[bad] = np.where(sums > 0, b / np.where(sums > 0, sums, 1.0), 1.0 / 3.0)
    return face, bary, unlocated
