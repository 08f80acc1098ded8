"""Regular sampling of a spherically parameterized mesh on a subdivided sphere, and back.

Forward (paper section 4.1.1): the vertices ``Q`` of a subdivided sphere (see
:mod:`meshmark.plugins.sphere.hierarchy`) are located in the spherical mesh ``(S, F)`` of the
parameterization; each sample takes the surface point ``P`` and normal interpolated with the
barycentrics of its containing triangle.

Inverse: every mesh vertex ``i`` is located in the finest triangles of the sample mesh at its
spherical position ``S_i``; a sampled signal is read back at the vertices by barycentric
interpolation there (:func:`signal_to_vertices`). A modified signal moves the mesh's own
vertices by the interpolated *displacement* (:func:`resample_mesh`), so the mesh keeps its
connectivity and an unmodified signal returns the input vertices exactly.

The paper's precision measure (eq. 4.1), ``d(M, M') = max_i ||v'_i - v_i||``, is recorded for
the unmodified geometric round trip ``v'_i = signal_to_vertices(sampling, P)_i`` in
``diagnostics`` (``roundtrip_max_rel``, ``roundtrip_rms_rel``: relative to the bounding-box
diagonal): it tells how well the sampling level represents the mesh.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from meshmark.plugins.geometry import vertex_normals
from meshmark.plugins.mesh import as_mesh_arrays, bounding_box_diagonal
from meshmark.plugins.sample.locate import _unit_rows, locate_on_sphere
from meshmark.plugins.sphere.hierarchy import (
    BASES,
    MAX_LEVEL,
    SphereHierarchy,
    locate_in_hierarchy,
    sample_count,
    subdivided_sphere,
)

__all__ = [
    "DEFAULT_MAX_LEVEL",
    "SphericalSampling",
    "SampledSignal",
    "choose_level",
    "sample_surface",
    "signal_to_vertices",
    "resample_mesh",
]

DEFAULT_MAX_LEVEL = 8


@dataclasses.dataclass(eq=False)
class SphericalSampling:
    """A mesh sampled at the vertices of a subdivided sphere.

    Attributes
    ----------
    level : int
        Subdivision level of the sampling hierarchy.
    base : str
        Base polyhedron of the hierarchy.
    Q : (N, 3) float64
        Sample directions (the hierarchy vertices, coarse-to-fine order).
    face : (N,) int64
        Mesh triangle (row of ``F``) holding each sample in the parameterization.
    bary : (N, 3) float64
        Barycentrics of each sample in that triangle.
    P : (N, 3) float64
        Surface points of the samples.
    normals : (N, 3) float64
        Unit surface normals at the samples (interpolated area-weighted vertex normals).
    vertex_face : (n,) int64
        For each mesh vertex, the finest sample-mesh triangle (row of
        ``hierarchy.faces[level]``) holding its spherical position ``S_i``.
    vertex_bary : (n, 3) float64
        Its barycentrics there.
    contained : (N,) bool
        False for samples whose direction no spherical triangle contains (a folded,
        non-bijective map: the directions through a torus's hole). Such a sample sits on the
        best candidate triangle, but what the surface shows there belongs to another
        direction: the watermark treats it as an erasure.
    V : (n, 3) float64
        The original mesh vertices.
    F : (m, 3) int64
        The original mesh triangles.
    S : (n, 3) float64
        The parameterization (unit vectors).
    name : str
        The mesh's name.
    diagnostics : dict
        ``seconds``, ``unlocated_samples``, ``unlocated_vertices``, ``roundtrip_max_rel``,
        ``roundtrip_rms_rel``, ``roundtrip_max``, ``bbox_diagonal``, ``n_samples``.
    """

    level: int
    base: str
    Q: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    P: np.ndarray
    normals: np.ndarray
    vertex_face: np.ndarray
    vertex_bary: np.ndarray
    V: np.ndarray
    F: np.ndarray
    S: np.ndarray
    name: str = "mesh"
    diagnostics: dict = dataclasses.field(default_factory=dict)
    contained: np.ndarray | None = None

    def __post_init__(self):
        if self.contained is None:
            self.contained = np.ones(self.Q.shape[0], dtype=bool)

    @property
    def hierarchy_key(self) -> tuple[str, int]:
        return (self.base, self.level)

    @property
    def hierarchy(self) -> SphereHierarchy:
        """The (cached) sampling hierarchy; only its key is stored."""
        return subdivided_sphere(self.base, self.level)

    @property
    def n_samples(self) -> int:
        return int(self.Q.shape[0])

    def __repr__(self) -> str:
        return f"SphericalSampling({self.name!r}, {self.base}, level={self.level}, N={self.n_samples}, n={self.V.shape[0]})"


@dataclasses.dataclass(eq=False)
class SampledSignal:
    """Values at the samples of a :class:`SphericalSampling`.

    Attributes
    ----------
    values : (N, k) float64
    sampling : SphericalSampling
    meta : dict
        Where it came from (transform name, ...).
    """

    values: np.ndarray
    sampling: SphericalSampling
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        values = np.asarray(self.values, dtype=np.float64)
        if values.ndim != 2 or values.shape[0] != self.sampling.n_samples:
            raise ValueError(
                f"values must be ({self.sampling.n_samples}, k) for this sampling, got {values.shape}"
            )
        self.values = values


def choose_level(n_vertices: int, base: str = "icosahedron", *, max_level: int = DEFAULT_MAX_LEVEL) -> int:
    """Default sampling level: the smallest with at least as many samples as mesh vertices.

    Capped at ``max_level`` (8: 655,362 icosahedron samples).

    Raises
    ------
    ValueError
        For a negative vertex count or an unknown base.
    """
    if base not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {base!r}")
    if isinstance(n_vertices, bool) or not isinstance(n_vertices, (int, np.integer)) or n_vertices < 0:
        raise ValueError(f"n_vertices must be a non-negative int, got {n_vertices!r}")
    for level in range(max_level + 1):
        if sample_count(base, level) >= n_vertices:
            return level
    return int(max_level)


def _interpolate(values: np.ndarray, corners: np.ndarray, bary: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ijk->ik", bary, values[corners])


def sample_surface(
    V: np.ndarray,
    F: np.ndarray,
    S: np.ndarray,
    *,
    level: int | None = None,
    base: str = "icosahedron",
    name: str = "mesh",
) -> SphericalSampling:
    """Sample a spherically parameterized mesh at the vertices of a subdivided sphere.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    S : (n, 3) float64
        Spherical parameterization, one unit vector per vertex (normalized here).
    level : int, optional
        Subdivision level; default :func:`choose_level` ``(n, base)``.
    base : {"icosahedron", "octahedron", "tetrahedron"}
    name : str
        Carried to the resampled mesh.

    Returns
    -------
    SphericalSampling

    Raises
    ------
    ValueError
        For malformed arrays, ``S`` not matching ``V``, an unknown base or a bad level.
    """
    t0 = time.perf_counter()
    V, F = as_mesh_arrays(V, F)
    if F.shape[0] == 0:
        raise ValueError("F must have at least one triangle")
    S = _unit_rows(S, "S")
    if S.shape[0] != V.shape[0]:
        raise ValueError(f"S must have one direction per vertex: {V.shape[0]} rows expected, got {S.shape[0]}")
    if base not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {base!r}")
    if level is None:
        level = choose_level(V.shape[0], base)
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or not 0 <= level <= MAX_LEVEL:
        raise ValueError(f"level must be None or an int in 0..{MAX_LEVEL}, got {level!r}")
    level = int(level)
    hierarchy = subdivided_sphere(base, level)
    Q = hierarchy.vertices
    t1 = time.perf_counter()
    d_samples: dict = {}
    face, bary = locate_on_sphere(S, F, Q, diagnostics=d_samples)
    contained = np.ones(Q.shape[0], dtype=bool)
    contained[d_samples["unlocated_index"]] = False
    t2 = time.perf_counter()
    P = _interpolate(V, F[face], bary)
    Nv = vertex_normals(V, F)
    normals = _interpolate(Nv, F[face], bary)
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    weak = lengths[:, 0] < 1e-12
    if np.any(weak):
        tri = V[F[face[weak]]]
        normals[weak] = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        lengths[weak] = np.linalg.norm(normals[weak], axis=1, keepdims=True)
    normals = normals / np.where(lengths > 0, lengths, 1.0)
    t3 = time.perf_counter()
    fine_faces = hierarchy.faces[level]
    vertex_face, vertex_bary, unlocated_vertices = locate_in_hierarchy(hierarchy, S)
    t4 = time.perf_counter()
    V_roundtrip = _interpolate(P, fine_faces[vertex_face], vertex_bary)
    error = np.linalg.norm(V_roundtrip - V, axis=1)
    diagonal = bounding_box_diagonal(V)
    scale = diagonal if diagonal > 0 else 1.0
    diagnostics = {
        "n_samples": int(Q.shape[0]),
        "unlocated_samples": int(d_samples["unlocated"]),
        "unlocated_vertices": int(unlocated_vertices),
        "roundtrip_max": float(error.max()),
        "roundtrip_max_rel": float(error.max() / scale),
        "roundtrip_rms_rel": float(np.sqrt(np.mean(error**2)) / scale),
        "bbox_diagonal": float(diagonal),
        "seconds": {
            "hierarchy": t1 - t0,
            "locate_samples": t2 - t1,
            "interpolate": t3 - t2,
            "locate_vertices": t4 - t3,
            "total": time.perf_counter() - t0,
        },
    }
    return SphericalSampling(
        level=level,
        base=base,
        Q=Q,
        face=face,
        bary=bary,
        P=P,
        normals=normals,
        vertex_face=vertex_face,
        vertex_bary=vertex_bary,
        V=V,
        F=F,
        S=S,
        name=str(name),
        diagnostics=diagnostics,
        contained=contained,
    )


def signal_to_vertices(sampling: SphericalSampling, signal: np.ndarray) -> np.ndarray:
    """Read a sampled signal back at the mesh vertices (barycentric on the finest sample mesh).

    Parameters
    ----------
    sampling : SphericalSampling
    signal : (N, k) float64
        Values at the samples (``(N,)`` also accepted).

    Returns
    -------
    (n, k) float64
        (or ``(n,)`` for a 1-D signal)

    Raises
    ------
    ValueError
        When the signal does not have one row per sample.
    """
    X = np.asarray(signal, dtype=np.float64)
    if X.ndim not in (1, 2) or X.shape[0] != sampling.n_samples:
        raise ValueError(f"signal must be ({sampling.n_samples}, k) for this sampling, got {X.shape}")
    corners = sampling.hierarchy.faces[sampling.level][sampling.vertex_face]
    if X.ndim == 1:
        return np.einsum("ij,ij->i", sampling.vertex_bary, X[corners])
    return _interpolate(X, corners, sampling.vertex_bary)


def resample_mesh(V: np.ndarray, sampling: SphericalSampling, new_signal: np.ndarray) -> np.ndarray:
    """Move the mesh vertices by a modified sampled geometry, keeping the connectivity.

    ``V' = V + signal_to_vertices(sampling, new_signal - sampling.P)``: an unmodified signal
    (``new_signal == sampling.P``) returns ``V`` exactly.

    Parameters
    ----------
    V : (n, 3) float64
        The vertices to move (normally ``sampling.V``).
    sampling : SphericalSampling
    new_signal : (N, 3) float64
        Modified surface points at the samples.

    Returns
    -------
    (n, 3) float64

    Raises
    ------
    ValueError
        When ``V`` or ``new_signal`` do not match the sampling.
    """
    V = np.asarray(V, dtype=np.float64)
    if V.shape != sampling.V.shape:
        raise ValueError(f"V must be {sampling.V.shape} like the sampled mesh, got {V.shape}")
    new_signal = np.asarray(new_signal, dtype=np.float64)
    if new_signal.shape != sampling.P.shape:
        raise ValueError(f"new_signal must be {sampling.P.shape} like sampling.P, got {new_signal.shape}")
    return V + signal_to_vertices(sampling, new_signal - sampling.P)
