"""Robust registration of a suspect mesh onto a reference mesh: multi-start PCA / whitening initial
guesses and trimmed point-to-plane ICP (similarity, then affine when needed).

Everything runs in *normalized* frames: each mesh is centred on its area-weighted surface centroid and
scaled by its area-weighted RMS radius, so far translations and scales over many orders of magnitude look
alike; the result is mapped back to the original coordinates at the end. Surface moments are computed in
closed form from the triangles (not from vertices), so the starts do not depend on the suspect's
connectivity or vertex count.

Initial guesses (each scored cheaply on a subsample with a KD-tree):

* ``pca``: principal frames of both surfaces, with all 24 axis permutation / sign choices of determinant
  +1 (48 with mirrors), unit scale in the normalized frames;
* ``whiten``: both surfaces whitened by their covariance (an affine map then becomes a rotation
  between the whitened frames), the rotation taken from the principal frames of the fourth-moment matrix
  ``E[|y|^2 y y^T]`` of the whitened points, again with 24 (48) permutation / sign choices; computed from
  surface moments and from vertex moments (the latter exact when the suspect is an affine image of the
  reference with the same vertices);
* ``random``: 32 rotations drawn from a fixed seed composed with the principal frames (for shapes whose
  principal axes are nearly degenerate).

The best few starts (``n_refine``) get a few iterations each and the best two are carried on, by trimmed
point-to-plane ICP against the reference's vertex normals
(a small point-to-point term keeps the system well conditioned), with a similarity model; if the
similarity residual stays above ``affine_threshold`` and ``allow_affine``, the best affine starts and the
similarity result are refined with an affine model, which wins if it lowers the residual clearly. The
winner is polished on more points with exact closest points on the reference surface (``igl.AABB``).

Guards against the failure modes of an earlier prototype: the scale of every ICP step is clamped to a
band around the start's scale (``SCALE_BAND``) and singular values to ``SINGULAR_BAND``, so a suspect
cannot collapse onto a patch of the reference (one-sided residuals reward that); improper maps
(mirror images) are never generated unless ``allow_mirror``, and are rejected at the end; far-away or
tiny suspects are handled by the normalization. An alignment is *converged* when the residual is below
``CONVERGED_RESIDUAL`` (2e-3 of the reference diagonal), the reverse residual (reference to suspect,
30 % trimmed) below ``CONVERGED_REVERSE_RESIDUAL`` (2e-2) or the estimated overlap (the fraction of the
reference the suspect covers) at least ``min_overlap`` (a cropped, partial suspect), the map valid and the
last update small compared with the residual. Refusal is kept for suspects no pose explains:
``decodable`` needs only a valid map with a residual below ``DECODABLE_RESIDUAL`` (1e-2); between the
two thresholds (heavy smoothing, coarse quantization) geometry cannot tell a right pose from a wrong one,
and the extractor decodes and lets the mark's calibrated statistic judge. Shapes with rotational
self-symmetries (a cube-like part) fit equally well in several poses: ``candidates`` lists them all
(:mod:`.symmetry`) for the extractor to read each and keep the strongest, Bonferroni-corrected.

The alignment runs in stages, each a small function with its knobs in :class:`RegistrationSettings`:
normalized frames (:func:`_normalized_frames`), multi-start search (:func:`_best_start` over
:mod:`.poses`' starts with :class:`_Search`), the identity tie-break (:func:`_prefer_identity`), the
polish (:func:`_polish`, :mod:`.trimmed`), the whole-copy check of a pose covering only part of the
reference (:func:`_prefer_whole_copy`: on a flat surface one-sided residuals reward a copy shrunk onto an
inner patch), and the verdict (residuals, overlap, candidate poses).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from meshmark.plugins.mesh import as_mesh_arrays
from meshmark.plugins.register.poses import (
    pca_starts,
    principal_frame,
    random_starts,
    signed_permutations,
    surface_moments,
    whitening_starts,
)
from meshmark.plugins.register.symmetry import reference_symmetries
from meshmark.plugins.register.trimmed import (
    SCALE_BAND,
    SINGULAR_BAND,
    ReferenceSurface,
    is_valid_map,
    plane_mse,
    trimmed_icp,
    trimmed_mean,
    vertex_normals,
)
from scipy.spatial import cKDTree

__all__ = [
    "Alignment",
    "RegistrationSettings",
    "align",
    "apply_transform",
    "surface_moments",
    "RegistrationError",
    "CONVERGED_RESIDUAL",
    "CONVERGED_REVERSE_RESIDUAL",
    "DECODABLE_RESIDUAL",
    "SCALE_BAND",
    "SINGULAR_BAND",
]

#: ``residual_rel`` below which (and with a stable transform) an alignment counts as converged.
CONVERGED_RESIDUAL = 2e-3
#: the reverse (reference -> suspect, trimmed by 30 %) residual must stay below this for convergence.
CONVERGED_REVERSE_RESIDUAL = 2e-2
#: the fit ICP finds from the identity is kept (over a better-scoring other start) when its relative
#: RMS residual is below this and its MSE within ``IDENTITY_MSE_RATIO`` of the best (see ``align``)
IDENTITY_RESIDUAL = 1e-3
IDENTITY_MSE_RATIO = 2.0
#: ``residual_rel`` below which a pose is good enough to decode (see ``RegistrationSettings``).
DECODABLE_RESIDUAL = 1e-2


class RegistrationError(ValueError):
    """Inputs that cannot be registered (empty, degenerate, bad parameters)."""


@dataclasses.dataclass(frozen=True)
class RegistrationSettings:
    """Every knob of :func:`align` (the parameters of ``align`` plus the constants of its stages).

    Attributes
    ----------
    allow_affine, allow_mirror, trim, max_iterations, seed, n_coarse, n_fine, n_refine, n_score,
    affine_threshold, converged_residual
        As in :func:`align`.
    reference_subsample : int
        Reference vertices behind the coarse KD-tree (``ReferenceSurface``).
    n_random_starts, random_start_seed : int
        Seeded random rotations added to the 24 (48) PCA starts.
    first_pass_iterations : int
        ICP iterations from every one of the ``n_refine`` best starts.
    n_survivors : int
        Starts carried on to the second pass (``max(5, max_iterations // 2)`` iterations).
    start_tolerance : float
        Update size that ends an ICP run on the coarse level.
    affine_gain : float
        The affine fit replaces the similarity one when its MSE is below this fraction of it.
    identity_tie : float
        The fit from the identity is kept when its MSE is within this factor of the best start's.
    identity_residual, identity_mse_ratio : float
        ... or when its relative residual is below ``identity_residual`` and its MSE within
        ``identity_mse_ratio`` of the best (a suspect that was not moved).
    exact_iterations : int
        Polish steps with exact closest points on the triangles (at most).
    exact_settle : float
        They stop early once an update moves the points by less than this fraction of the RMS residual and
        the MSE holds within 0.1 % (``settle`` of :func:`.trimmed.trimmed_icp`).
    exact_point_weight : float
        Point-to-point weight in those steps.
    settled_step, settled_fraction, settled_residual_fraction : float
        The fit is stable when the last update is below ``settled_step + settled_fraction * RMS residual``
        or the residual below ``settled_residual_fraction * converged_residual``.
    reverse_trim : float
        Trim of the reverse (reference to suspect) residual.
    converged_reverse_residual : float
        Reverse residual below which the alignment may count as converged.
    whitening_samples : int
        Area samples per surface for the whitening starts.
    rigid_tolerance : float
        ``|scale - 1|`` below which a similarity is reported as ``"rigid"``.
    decodable_residual : float
        ``residual_rel`` below which (or below ``converged_residual`` if larger) a pose explains the
        suspect well enough to let the mark judge it (``Alignment.decodable``): heavy smoothing or quantization leave 2e-3..6e-3, unrelated shapes
        mostly 8e-3 and more; between, only the mark's calibrated statistic can tell.
    min_overlap : float
        A suspect covering at least this fraction of the reference (``Alignment.overlap``) may converge
        although its reverse residual is large (a partial, cropped suspect).
    symmetric_poses : bool
        Also return the poses given by the reference's rotational self-symmetries
        (``Alignment.candidates``), for the extractor to let the mark choose.
    symmetry_residual : float
        A rotation is a self-symmetry when the rotated reference stays within this (× diagonal, or twice
        the suspect's residual up to ``converged_residual``) of itself.
    whole_copy_overlap : float
        A pose covering less of the reference than this (``Alignment.overlap``) is checked against the
        whole-copy pose (:func:`_prefer_whole_copy`: scale and centroid from the moments), which on a flat
        surface the one-sided residual cannot tell from a copy shrunk onto an inner patch.
    whole_copy_gain : float
        The whole-copy pose replaces it when it covers at least this much more of the reference ...
    whole_copy_tie : float
        ... and its MSE in the suspect's own units (divided by the squared scale) is within this factor.
    """

    allow_affine: bool = True
    allow_mirror: bool = False
    trim: float = 0.1
    max_iterations: int = 40
    seed: int = 0
    n_coarse: int = 600
    n_fine: int = 3000
    n_refine: int = 6
    n_score: int = 256
    affine_threshold: float = 5e-4
    converged_residual: float = CONVERGED_RESIDUAL
    reference_subsample: int = 2000
    n_random_starts: int = 32
    random_start_seed: int = 12345
    first_pass_iterations: int = 6
    n_survivors: int = 2
    start_tolerance: float = 1e-7
    affine_gain: float = 0.64
    identity_tie: float = 1.05
    identity_residual: float = IDENTITY_RESIDUAL
    identity_mse_ratio: float = IDENTITY_MSE_RATIO
    exact_iterations: int = 8
    exact_settle: float = 0.05
    exact_point_weight: float = 0.005
    settled_step: float = 1e-6
    settled_fraction: float = 0.1
    settled_residual_fraction: float = 0.25
    reverse_trim: float = 0.3
    converged_reverse_residual: float = CONVERGED_REVERSE_RESIDUAL
    whitening_samples: int = 4000
    rigid_tolerance: float = 1e-4
    decodable_residual: float = DECODABLE_RESIDUAL
    min_overlap: float = 0.2
    symmetric_poses: bool = True
    symmetry_residual: float = 1e-3
    whole_copy_overlap: float = 0.9
    whole_copy_gain: float = 0.25
    whole_copy_tie: float = 1.5

    def validate(self) -> None:
        """Raise :class:`RegistrationError` naming the first setting out of range."""
        if not 0 <= self.trim < 0.5:
            raise RegistrationError(f"trim must be in [0, 0.5), got {self.trim!r}")
        if not 0 <= self.exact_settle < 1:
            raise RegistrationError(f"exact_settle must be in [0, 1) (0 runs every exact_iterations), "
                                    f"got {self.exact_settle!r}")
        if not self.converged_residual > 0:
            raise RegistrationError(f"converged_residual must be > 0, got {self.converged_residual!r}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise RegistrationError(f"max_iterations must be an integer >= 1, got {self.max_iterations!r}")
        if not self.decodable_residual > 0:
            raise RegistrationError(f"decodable_residual must be > 0, got {self.decodable_residual!r}")
        if not 0 <= self.min_overlap <= 1:
            raise RegistrationError(f"min_overlap must be in [0, 1], got {self.min_overlap!r}")
        if not 0 <= self.whole_copy_overlap <= 1:
            raise RegistrationError(f"whole_copy_overlap must be in [0, 1] (0 turns the whole-copy check off), "
                                    f"got {self.whole_copy_overlap!r}")
        if not self.whole_copy_gain > 0:
            raise RegistrationError(f"whole_copy_gain must be > 0, got {self.whole_copy_gain!r}")
        if not self.whole_copy_tie >= 1:
            raise RegistrationError(f"whole_copy_tie must be >= 1, got {self.whole_copy_tie!r}")


@dataclasses.dataclass
class Alignment:
    """Result of :func:`align`.

    Attributes
    ----------
    matrix : (4, 4) float64
        Homogeneous map from suspect coordinates into the reference frame (``apply_transform``).
    kind : str
        ``"rigid"`` (similarity with scale 1 within 1e-4), ``"similarity"`` or ``"affine"``.
    residual_rel : float
        Trimmed (drop the worst ``trim``) RMS distance from the aligned suspect's vertices (a seeded
        subsample of at most ``n_fine``) to the reference surface (exact point-to-triangle distance),
        divided by the reference's bounding-box diagonal.
    converged : bool
        ``residual_rel < converged_residual`` (default ``CONVERGED_RESIDUAL``), the reverse residual below
        ``CONVERGED_REVERSE_RESIDUAL`` and the last ICP update negligible. When False the
        transform must not be trusted (the extractor refuses to decode).
    iterations : int
        ICP iterations spent in total (all refined starts).
    start : str
        Which initial guess won, e.g. ``"pca[+1+2+3]"``, ``"whiten-area[-2+1+3]"``, ``"random-7"``.
    seconds : float
        Wall time of :func:`align`.
    reverse_residual_rel : float
        Trimmed (30 %) RMS distance from reference vertices to the aligned suspect surface, relative to
        the reference diagonal: large when the suspect covers only a small part of the reference.
    scale : float
        Cube root of ``|det|`` of the linear part (the uniform scale for a similarity).
    decodable : bool
        A valid map with ``residual_rel`` below ``decodable_residual``: some pose explains the suspect,
        so the extractor decodes (even when not ``converged``) and the mark's statistic judges it.
    overlap : float
        Estimated fraction of the reference covered by the aligned suspect (1 for a whole copy, about
        0.3 when 70 % was cropped away).
    candidates : list of (4, 4) float64
        Poses to try, ``matrix`` first, then ``matrix`` composed with each rotational self-symmetry of
        the reference (a cube-like shape fits equally well in all of them; only the mark can tell).
    candidate_residuals : list of float
        Relative residual of each candidate pose (coarse point-to-plane).
    """

    matrix: np.ndarray
    kind: str
    residual_rel: float
    converged: bool
    iterations: int
    start: str
    seconds: float
    reverse_residual_rel: float = float("nan")
    scale: float = float("nan")
    decodable: bool = False
    overlap: float = float("nan")
    candidates: list = dataclasses.field(default_factory=list)
    candidate_residuals: list = dataclasses.field(default_factory=list)


def apply_transform(V, matrix) -> np.ndarray:
    """Apply a homogeneous ``(4, 4)`` affine matrix to points.

    Parameters
    ----------
    V : (n, 3) float64
    matrix : (4, 4) float64
        Last row must be ``(0, 0, 0, 1)``.

    Returns
    -------
    (n, 3) float64
    """
    V = np.asarray(V, dtype=float)
    M = np.asarray(matrix, dtype=float)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"V must be (n, 3), got {V.shape}")
    if M.shape != (4, 4) or not np.isfinite(M).all():
        raise ValueError(f"matrix must be a finite (4, 4) array, got shape {M.shape}")
    if not np.allclose(M[3], [0, 0, 0, 1]):
        raise ValueError(f"matrix must be affine (last row 0 0 0 1), got last row {M[3].tolist()}")
    return V @ M[:3, :3].T + M[:3, 3]


def _compact(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    index = np.cumsum(used) - 1
    return V[used], index[F]


@dataclasses.dataclass
class _Frames:
    """Both meshes in their normalized frames (area centroid at 0, RMS radius 1) and the maps back."""

    Xs: np.ndarray
    Fs: np.ndarray
    Xr: np.ndarray
    Fr: np.ndarray
    mu_s: np.ndarray
    r_s: float
    mu_r: np.ndarray
    r_r: float
    C_s: np.ndarray
    C_r: np.ndarray
    cross_s: np.ndarray
    diag: float
    target: ReferenceSurface
    area_s: float = float("nan")


def _normalized_frames(V_suspect, F_suspect, V_ref, F_ref, settings: RegistrationSettings) -> _Frames:
    Vs, Fs = as_mesh_arrays(V_suspect, F_suspect)
    Vr, Fr = as_mesh_arrays(V_ref, F_ref)
    if len(Fs) == 0 or len(Fr) == 0:
        raise RegistrationError(f"both meshes need faces, got {len(Fs)} (suspect) and {len(Fr)} (reference)")
    settings.validate()
    Vs, Fs = _compact(Vs, Fs)
    Vr, Fr = _compact(Vr, Fr)
    cross_s = np.cross(Vs[Fs[:, 1]] - Vs[Fs[:, 0]], Vs[Fs[:, 2]] - Vs[Fs[:, 0]])
    mu_s, C_s, area_s = surface_moments(Vs, Fs, cross_s)
    mu_r, C_r, _ = surface_moments(Vr, Fr)
    r_s, r_r = float(np.sqrt(np.trace(C_s))), float(np.sqrt(np.trace(C_r)))
    if not (r_s > 0 and r_r > 0):
        raise RegistrationError(f"degenerate mesh (RMS radius suspect {r_s}, reference {r_r})")
    Xs, Xr = (Vs - mu_s) / r_s, (Vr - mu_r) / r_r
    diag = float(np.linalg.norm(Xr.max(axis=0) - Xr.min(axis=0)))
    target = ReferenceSurface(Xr, Fr, settings.reference_subsample)
    return _Frames(Xs, Fs, Xr, Fr, mu_s, r_s, mu_r, r_r, C_s / r_s**2, C_r / r_r**2, cross_s, diag, target,
                   area_s / r_s**2)


class _Search:
    """Multi-start refinement of candidate poses on the coarse suspect subsample."""

    def __init__(self, frames: _Frames, coarse: np.ndarray, settings: RegistrationSettings):
        self.frames, self.coarse, self.settings = frames, coarse, settings
        self.scoring_points = coarse[: min(settings.n_score, len(coarse))]
        self.iterations = 0
        #: the best-scoring similarity start (unit scale, centroids together): a whole-copy guess
        self.best_start = None

    def score(self, candidates) -> np.ndarray:
        """Trimmed nearest-vertex MSE of every ``(label, model, L)`` start (one batched KD-tree query)."""
        Ls = np.stack([L for _, _, L in candidates])
        Y = np.einsum("kij,nj->kni", Ls, self.scoring_points)
        d, _ = self.frames.target.coarse_tree.query(Y.reshape(-1, 3))
        return trimmed_mean((d**2).reshape(len(candidates), -1), self.settings.trim, axis=1)

    def _run(self, L0, t0, model, iterations, g0):
        s = self.settings
        L, t, mse, its, _ = trimmed_icp(self.coarse, self.frames.target, L0, t0, model=model, trim=s.trim,
                                        iterations=iterations, level="coarse", tol=s.start_tolerance,
                                        scale_anchor=g0)
        self.iterations += its
        return L, t, mse

    def refine(self, candidates, model: str, extra=()):
        """Best ``(label, L, t, plane MSE, scale anchor)`` after two ICP passes, or None if all are invalid.

        Pass 1: ``first_pass_iterations`` from every start; pass 2: ``max(5, max_iterations // 2)`` more
        for the ``n_survivors`` best."""
        s = self.settings
        survivors = []
        for label, L0, t0 in [(label, L0, np.zeros(3)) for label, _, L0 in candidates] + list(extra):
            g0 = float(abs(np.linalg.det(L0)) ** (1 / 3))
            L, t, mse = self._run(L0, t0, model, s.first_pass_iterations, g0)
            survivors.append((mse, label, L, t, g0))
        survivors.sort(key=lambda item: item[0])
        best = None
        for _, label, L0, t0, g0 in survivors[: s.n_survivors]:
            L, t, _ = self._run(L0, t0, model, max(5, s.max_iterations // 2), g0)
            if not is_valid_map(L, s.allow_mirror, g0):
                continue
            mse = plane_mse(self.coarse, self.frames.target, L, t, s.trim)
            if best is None or mse < best[3]:
                best = (label, L, t, mse, g0)
        return best


def _best_start(search: _Search, rng: np.random.Generator):
    """Similarity starts (PCA permutations, random rotations), then, when the similarity residual stays
    above ``affine_threshold``, whitening starts with an affine model. Returns ``(model, chosen)``."""
    s, fr = search.settings, search.frames
    perms = signed_permutations(s.allow_mirror)
    E_s, E_r = principal_frame(fr.C_s), principal_frame(fr.C_r)
    starts = pca_starts(E_s, E_r, perms) + random_starts(E_s, E_r, s.n_random_starts, s.random_start_seed)
    sim_scores = search.score(starts)
    search.best_start = starts[int(np.argmin(sim_scores))]
    sim_best = search.refine([starts[i] for i in np.argsort(sim_scores)[: s.n_refine]], "similarity")
    chosen_model, chosen = "similarity", sim_best
    sim_rel = np.sqrt(sim_best[3]) / fr.diag if sim_best is not None else np.inf
    if s.allow_affine and sim_rel > s.affine_threshold:
        aff = whitening_starts(fr.Xs, fr.Fs, fr.Xr, fr.Fr, fr.C_s, fr.C_r, perms, rng, s.whitening_samples)
        aff_scores = search.score(aff)
        extra = [(sim_best[0] + "+affine", sim_best[1], sim_best[2])] if sim_best is not None else []
        aff_best = search.refine([aff[i] for i in np.argsort(aff_scores)[: s.n_refine]], "affine", extra)
        if aff_best is not None and (sim_best is None or aff_best[3] < s.affine_gain * sim_best[3]):
            chosen_model, chosen = "affine", aff_best
    if chosen is None:  # every refinement was rejected: keep the best-scoring start, flagged later
        i = int(np.argmin(sim_scores))
        chosen = (starts[i][0], starts[i][2], np.zeros(3), float(sim_scores[i]), 1.0)
    return chosen_model, chosen


def _prefer_identity(search: _Search, chosen_model: str, chosen):
    """The identity (the suspect was not moved) is tried too, and preferred on a tie.

    On shapes with a continuous symmetry (a torus, a body of revolution) every rotation about the axis
    fits equally well, and only the identity keeps the mark's samples where they were. Near the noise
    floor (a residual the size of a watermark or a light attack) the other poses of a symmetric shape fit
    only by fitting the mark's own displacement -- by 5 to 25 % on a marked torus -- while a genuine
    motion leaves the identity's fit far above ``identity_residual`` or far worse than the moved pose's
    (twice the mark's misfit at the least)."""
    s, fr = search.settings, search.frames
    L_id = (fr.r_s / fr.r_r) * np.eye(3)
    t_id = (fr.mu_s - fr.mu_r) / fr.r_r
    L_i, t_i, mse_i = search._run(L_id, t_id, "similarity", max(5, s.max_iterations // 2), 1.0)
    if is_valid_map(L_i, s.allow_mirror, 1.0):
        mse_i = plane_mse(search.coarse, fr.target, L_i, t_i, s.trim)
        quiet = np.sqrt(mse_i) / fr.diag < s.identity_residual and mse_i <= s.identity_mse_ratio * chosen[3]
        if mse_i <= s.identity_tie * chosen[3] + 1e-18 or quiet:
            return "similarity", ("identity", L_i, t_i, mse_i, 1.0)
    return chosen_model, chosen


def _polish(fine, target, L, t, model, g0, settings: RegistrationSettings):
    """KD-tree point-to-plane ICP on the fine subsample, then a few steps with exact closest points.
    Returns ``(L, t, trimmed MSE, iterations, last step)``."""
    s = settings
    L, t, _, its_fine, _ = trimmed_icp(fine, target, L, t, model=model, trim=s.trim,
                                       iterations=int(s.max_iterations), level="fine", scale_anchor=g0)
    L, t, mse, its, last_step = trimmed_icp(fine, target, L, t, model=model, trim=s.trim,
                                            iterations=s.exact_iterations, level="exact",
                                            point_weight=s.exact_point_weight, scale_anchor=g0,
                                            settle=s.exact_settle)
    return L, t, mse, its_fine + its, last_step


def _reverse_residual(fr: _Frames, L, t, n: int, rng, trim: float, rms: float) -> tuple[float, float]:
    """Reference vertices onto the aligned suspect (point-to-plane at the nearest suspect vertex).

    Returns the trimmed RMS (relative to the diagonal; large when the suspect covers only part of the
    reference) and the overlap: the fraction of those reference points within ``3 rms + 1e-3 diag`` of
    the suspect's tangent plane and within twice the suspect's typical edge length (that of an equilateral
    triangle of its mean face area, plus ``3 rms``) of one of its vertices."""
    Ys = fr.Xs @ L.T + t
    suspect_tree = cKDTree(Ys)
    # normals transform with the cofactor of L (for an area-weighted sum this is exact up to weights)
    suspect_normals = vertex_normals(fr.Xs, fr.Fs, fr.cross_s) @ np.linalg.inv(L)
    suspect_normals /= np.maximum(np.linalg.norm(suspect_normals, axis=1, keepdims=True), 1e-300)
    sub_r = fr.Xr[rng.choice(len(fr.Xr), min(n, len(fr.Xr)), replace=False)]
    distance, J = suspect_tree.query(sub_r)
    d_rev = np.einsum("ij,ij->i", sub_r - Ys[J], suspect_normals[J])
    reverse = float(np.sqrt(trimmed_mean(d_rev**2, trim)) / fr.diag)
    # edge of an equilateral triangle of the suspect's mean face area, mapped by L's scale
    edge_length = float(np.sqrt(4 / np.sqrt(3) * fr.area_s / len(fr.Fs)) * abs(np.linalg.det(L)) ** (1 / 3))
    covered = (np.abs(d_rev) < 3 * rms + 1e-3 * fr.diag) & (distance < 2 * edge_length + 3 * rms)
    return reverse, float(covered.mean())


def _prefer_whole_copy(fr: _Frames, search: _Search, fine, model: str, pose, rng_state):
    """The whole-copy pose, tried when the chosen one covers only part of the reference.

    One-sided residuals reward shrinking: on a flat surface (a planar open sheet) every similarity that
    keeps the suspect inside the reference's outline fits, and the residual -- the mark's and the noise's
    displacement off the plane -- shrinks with the scale, so a copy shrunk onto an inner patch (about
    half size, covering a third of the reference) beats the true pose. A whole copy has the reference's
    moments in the normalized frames: scale ``g0`` and the area centroids together. Two such poses get a
    short coarse run: the chosen rotation rescaled, and the best-scoring similarity start. Those whose
    MSE in the suspect's own units (divided by the squared scale) stays within ``whole_copy_tie`` of the
    chosen pose's are polished; the best wins when it still does and covers clearly more of the
    reference (``whole_copy_gain``). A genuinely cropped suspect fits far worse rescaled and is
    declined after the coarse run, at little cost.

    ``pose`` is ``(label, L, t, mse, polish iterations, last step, g0, reverse, overlap)``; returns it
    or the whole-copy one, its iterations added (``rng_state`` reproduces the reverse-residual subsample
    of the chosen pose)."""
    s = search.settings
    label, L, t, mse, _, _, g0, _, overlap = pose
    if not overlap < s.whole_copy_overlap:
        return pose
    guesses = [(g0 / _scale_of(L)) * L] + ([g0 * search.best_start[2]] if search.best_start is not None else [])
    # a short coarse run from each guess, compared with the chosen pose on the same points, decides
    # whether a polish is worth it
    coarse = []
    for L0 in guesses:
        L_c, t_c, _, its_c, _ = trimmed_icp(search.coarse, fr.target, L0, np.zeros(3), model=model, trim=s.trim,
                                            iterations=max(5, s.max_iterations // 2), level="coarse",
                                            tol=s.start_tolerance, scale_anchor=g0)
        if is_valid_map(L_c, s.allow_mirror, g0):
            coarse.append((plane_mse(search.coarse, fr.target, L_c, t_c, s.trim) / _scale_of(L_c) ** 2, L_c, t_c,
                           its_c))
    chosen_fair = plane_mse(search.coarse, fr.target, L, t, s.trim) / _scale_of(L) ** 2
    best = None
    for _, L_c, t_c, its_c in (c for c in coarse if c[0] <= s.whole_copy_tie * chosen_fair):
        L_w, t_w, mse_w, its_w, last_w = _polish(fine, fr.target, L_c, t_c, model, g0, s)
        fair = mse_w / _scale_of(L_w) ** 2
        if is_valid_map(L_w, s.allow_mirror, g0) and (best is None or fair < best[0]):
            best = (fair, L_w, t_w, mse_w, its_c + its_w, last_w)
    if best is None or best[0] > s.whole_copy_tie * mse / _scale_of(L) ** 2:
        return pose
    _, L_w, t_w, mse_w, its_w, last_w = best
    rng = np.random.default_rng()
    rng.bit_generator.state = rng_state
    reverse_w, overlap_w = _reverse_residual(fr, L_w, t_w, len(fine), rng, s.reverse_trim, np.sqrt(mse_w))
    if overlap_w < overlap + s.whole_copy_gain:
        return pose
    return (label + "+whole-copy", L_w, t_w, mse_w, pose[4] + its_w, last_w, g0, reverse_w, overlap_w)


def _scale_of(L: np.ndarray) -> float:
    """Cube root of ``|det L|``."""
    return float(abs(np.linalg.det(L)) ** (1 / 3))


def _symmetric_candidates(fr: _Frames, search: _Search, L, t, residual_rel: float, symmetric: bool):
    """``(L, t, residual)`` (coarse point-to-plane, relative) for the chosen pose and, when ``symmetric``,
    its compositions with the reference's self-symmetries."""
    s = search.settings
    poses = [(L, t, float(np.sqrt(plane_mse(search.coarse, fr.target, L, t, s.trim)) / fr.diag))]
    if not (symmetric and s.symmetric_poses):
        return poses
    threshold = max(s.symmetry_residual, min(2 * residual_rel, s.converged_residual))
    for S, _ in reference_symmetries(fr.target, fr.C_r, fr.diag, residual=threshold, trim=s.trim):
        L_k, t_k = S @ L, S @ t
        poses.append((L_k, t_k, float(np.sqrt(plane_mse(search.coarse, fr.target, L_k, t_k, s.trim)) / fr.diag)))
    return poses


def _original_matrix(fr: _Frames, L, t) -> np.ndarray:
    """Back to original coordinates: ``x_r = mu_r + r_r (L (x - mu_s) / r_s + t)``."""
    A = (fr.r_r / fr.r_s) * L
    b = fr.mu_r + fr.r_r * t - A @ fr.mu_s
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = A, b
    return matrix


def align(
    V_suspect,
    F_suspect,
    V_ref,
    F_ref,
    *,
    allow_affine: bool = True,
    allow_mirror: bool = False,
    trim: float = 0.1,
    max_iterations: int = 40,
    seed: int = 0,
    n_coarse: int = 600,
    n_fine: int = 3000,
    n_refine: int = 6,
    n_score: int = 256,
    affine_threshold: float = 5e-4,
    converged_residual: float = CONVERGED_RESIDUAL,
    settings: RegistrationSettings | None = None,
) -> Alignment:
    """Find the affine map that brings the suspect mesh into the reference's frame.

    Parameters
    ----------
    V_suspect : (n, 3) float64
    F_suspect : (m, 3) int64
    V_ref : (n', 3) float64
    F_ref : (m', 3) int64
    allow_affine : bool
        Try an affine model when the similarity residual stays above ``affine_threshold``.
    allow_mirror : bool
        Allow improper maps (negative determinant). Off by default: near-symmetric shapes would
        otherwise register onto their mirror image.
    trim : float
        Fraction in ``[0, 0.5)`` of the worst correspondences ignored at each ICP step (cropped parts,
        outliers) and in the residual.
    max_iterations : int
        ICP iterations of the final polish on ``n_fine`` points (then up to 8 more with exact closest
        points). Starts are refined in two passes on ``n_coarse`` points: 6 iterations from each of the
        ``n_refine`` best starts, then ``max_iterations // 2`` more for the best two.
    seed : int
        Seeds the point subsamples (results are deterministic).
    n_coarse, n_fine : int
        Suspect points used to refine the starts / for the final polish.
    n_score : int
        Suspect points used to score every start (one nearest-neighbour query each).
    n_refine : int
        Number of best starts refined by ICP per model.
    affine_threshold : float
        Relative (to the reference diagonal) RMS residual of the best similarity above which the affine
        model is tried.
    converged_residual : float
        ``residual_rel`` below which the alignment may count as converged (default
        ``CONVERGED_RESIDUAL`` = 2e-3). Heavy smoothing (30+ Laplacian steps) or simplification to 5 %
        leave residuals of 2e-3..4e-3 with a roughly right alignment; loosen it for those.
    settings : RegistrationSettings, optional
        All settings at once (the keyword arguments above are then ignored).

    Returns
    -------
    Alignment

    Raises
    ------
    RegistrationError
        Empty or degenerate meshes, or parameters out of range.
    """
    started = time.perf_counter()
    if settings is None:
        settings = RegistrationSettings(
            allow_affine=allow_affine, allow_mirror=allow_mirror, trim=trim, max_iterations=max_iterations,
            seed=seed, n_coarse=n_coarse, n_fine=n_fine, n_refine=n_refine, n_score=n_score,
            affine_threshold=affine_threshold, converged_residual=converged_residual)
    s = settings
    fr = _normalized_frames(V_suspect, F_suspect, V_ref, F_ref, s)
    rng = np.random.default_rng(s.seed)
    coarse = fr.Xs[rng.choice(len(fr.Xs), min(s.n_coarse, len(fr.Xs)), replace=False)]
    fine = fr.Xs[rng.choice(len(fr.Xs), min(s.n_fine, len(fr.Xs)), replace=False)]

    search = _Search(fr, coarse, s)
    model, chosen = _best_start(search, rng)
    model, chosen = _prefer_identity(search, model, chosen)
    label, L, t, _, g0 = chosen
    L, t, mse, its, last_step = _polish(fine, fr.target, L, t, model, g0, s)
    rng_state = rng.bit_generator.state
    reverse_rel, overlap = _reverse_residual(fr, L, t, len(fine), rng, s.reverse_trim, np.sqrt(mse))
    pose = (label, L, t, mse, its, last_step, g0, reverse_rel, overlap)
    label, L, t, mse, its, last_step, g0, reverse_rel, overlap = _prefer_whole_copy(
        fr, search, fine, model, pose, rng_state)
    iterations = search.iterations + its

    residual_rel = float(np.sqrt(mse) / fr.diag)
    # a fit still creeping by more than a tenth of its residual is not settled, unless the residual is
    # already far below the threshold (dense suspects such as Loop-subdivided copies creep slowly)
    stable = (last_step < s.settled_step + s.settled_fraction * np.sqrt(mse)
              or residual_rel < s.settled_residual_fraction * s.converged_residual)
    matrix = _original_matrix(fr, L, t)
    scale_value = float(abs(np.linalg.det(matrix[:3, :3])) ** (1 / 3))
    if model == "similarity":
        kind = "rigid" if abs(scale_value - 1) <= s.rigid_tolerance else "similarity"
    else:
        kind = "affine"
    valid = is_valid_map(L, s.allow_mirror, g0)
    covers = reverse_rel < s.converged_reverse_residual or overlap >= s.min_overlap
    converged = bool(valid and residual_rel < s.converged_residual and covers and stable)
    decodable = bool(valid and residual_rel < max(s.decodable_residual, s.converged_residual))
    poses = _symmetric_candidates(fr, search, L, t, residual_rel, symmetric=decodable)
    return Alignment(matrix=matrix, kind=kind, residual_rel=residual_rel, converged=converged,
                     iterations=int(iterations), start=label, seconds=time.perf_counter() - started,
                     reverse_residual_rel=reverse_rel, scale=scale_value, decodable=decodable, overlap=overlap,
                     candidates=[matrix] + [_original_matrix(fr, L_k, t_k) for L_k, t_k, _ in poses[1:]],
                     candidate_residuals=[r for _, _, r in poses])
