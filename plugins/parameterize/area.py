"""Area correction of a bijective spherical map (conformal maps starve protrusions exponentially).

Two methods:

* :func:`reweighted_tutte` (default, used level by level in the coarse-to-fine hierarchy of
  :mod:`.progressive`): iteratively reweighted spherical Tutte relaxation. Edge weights are
  multiplied by ``exp(-beta * log rho)`` each round (``rho`` = surface share / sphere share of a
  vertex star), so under-sampled regions get soft edges and expand. Weights are carried from level
  to level on the coarse levels; the finer ones start from the mean value weights of the
  prolonged map (``initial_weights``, see :func:`~.progressive.progressive_sphere`). Measured
  (benchmarks/bench_parameterize.py): low-density area 0-0.4 % on spot, cow, bunny, armadillo,
  the filled Stanford bunny and the horse.
* :func:`equalize_area`: a Moser / linearized Monge-Ampere flow, ``Laplace(phi) = log rho`` solved
  on the current sphere mesh, vertices moved along ``grad phi`` with a line search on
  ``sum a log(rho)^2`` and fold-safe step control (``area_method="flow"``). It works on moderate
  distortion (a Möbius-boosted sphere, spot) but stalls on the extreme compression (``log rho`` up
  to 30) of a conformal horse; kept as an option.

Both keep every face's orientation or leave the few folds to
:func:`~.multiresolution.spherical_untangle`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from meshmark.plugins.geometry import triangle_areas, unique_edges

from .diagnostics import orientation_signs

__all__ = ["reweighted_tutte", "equalize_area", "vertex_log_density", "face_log_density"]


def _star_sum(F, n, values):
    return np.bincount(F.ravel(), weights=np.repeat(values, 3), minlength=n)[:n]


def face_log_density(S: np.ndarray, F: np.ndarray, surface_fraction: np.ndarray) -> np.ndarray:
    """``log(surface area fraction / chordal sphere area fraction)`` per face, ``(m,)``."""
    s = triangle_areas(S, F)
    s = s / s.sum()
    return np.log(np.maximum(surface_fraction, 1e-300) / np.maximum(s, 1e-300))


def vertex_log_density(S: np.ndarray, F: np.ndarray, surface_fraction: np.ndarray) -> np.ndarray:
    """Surface-area-weighted mean of :func:`face_log_density` over each vertex star, ``(n,)``."""
    n = len(S)
    lf = face_log_density(S, F, surface_fraction)
    return _star_sum(F, n, surface_fraction * lf) / np.maximum(_star_sum(F, n, surface_fraction), 1e-300)


def _energy(S, F, a):
    return float((a * face_log_density(S, F, a) ** 2).sum())


def _face_gradients(S, F, u):
    """Per-face gradient of the piecewise-linear ``u`` on the chordal triangles, ``(m, 3)``."""
    A, B, C = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    N = np.cross(B - A, C - A)
    dbl = np.linalg.norm(N, axis=1, keepdims=True)
    Nu = N / np.maximum(dbl, 1e-300)
    # grad = sum_i u_i (N x e_i) / (2 area), e_i the edge opposite to vertex i
    g = (u[F[:, 0], None] * np.cross(Nu, C - B) + u[F[:, 1], None] * np.cross(Nu, A - C)
         + u[F[:, 2], None] * np.cross(Nu, B - A))
    return g / np.maximum(dbl, 1e-300)


def _safe_move(S, F, vel, scale, min_det):
    """``normalize(S + scale * vel)``, halving the move of vertices of would-be folded faces."""
    scale = scale.copy()
    was_bad = orientation_signs(S, F) <= min_det
    for _ in range(12):
        S_new = S + scale[:, None] * vel
        S_new /= np.linalg.norm(S_new, axis=1, keepdims=True)
        bad = (orientation_signs(S_new, F) <= min_det) & ~was_bad
        if not bad.any():
            return S_new
        scale[F[bad].ravel()] *= 0.5
    for _ in range(100):
        keep = np.unique(F[bad].ravel())
        S_new[keep] = S[keep]
        bad = (orientation_signs(S_new, F) <= min_det) & ~was_bad
        if not bad.any():
            break
    return S_new


def equalize_area(
    S: np.ndarray,
    F: np.ndarray,
    V: np.ndarray,
    *,
    iterations: int = 30,
    diffusion: float = 0.02,
    max_move: float = 3.0,
    step: float = 0.25,
    tol: float = 0.05,
    min_det: float = 0.0,
    robust_laplacian: bool = True,
) -> np.ndarray:
    """Move a bijective spherical map towards uniform sample density without folding it.

    Parameters
    ----------
    S : (n, 3) float64
        Unit vectors, no folded triangle.
    F : (m, 3) int64
    V : (n, 3) float64
        Surface positions (define the target area of each face).
    iterations : int
        Flow steps at most.
    diffusion : float
        Heat-step time ``t`` on the unit sphere (area 4 pi) smoothing ``log rho``.
    max_move : float
        Largest move of a vertex per step, as a fraction of its shortest incident edge.
    step : float
        Time step of the flow (before the clamps).
    tol : float
        Stop when the area-weighted mean ``|log rho|`` falls below it.
    min_det : float
        Orientation threshold a face must keep.
    robust_laplacian : bool
        Use the intrinsic-Delaunay cotangent Laplacian of the sphere mesh (positive weights even on
        the needle triangles a conformal map produces) for the Poisson solve.

    Returns
    -------
    (n, 3) float64
        Unit vectors; the orientation of every face is preserved.
    """
    import igl

    S = np.array(S, dtype=float, copy=True)
    F = np.asarray(F, dtype=np.int64)
    n = len(S)
    a = triangle_areas(V, F)
    a = a / a.sum()
    ei = np.r_[F[:, 0], F[:, 1], F[:, 2]]
    ej = np.r_[F[:, 1], F[:, 2], F[:, 0]]
    for _ in range(iterations):
        u = vertex_log_density(S, F, a)
        energy0 = _energy(S, F, a)
        if energy0 < tol ** 2:
            break
        K = -(igl.intrinsic_delaunay_cotmatrix(S, F)[0] if robust_laplacian else igl.cotmatrix(S, F))
        M = igl.massmatrix(S, F, igl.MASSMATRIX_TYPE_BARYCENTRIC)
        mass = M.diagonal()
        g_src = u  # linearized Monge-Ampere: log(area expansion) = Laplace(phi) = log(rho)
        g_src = g_src - (mass * g_src).sum() / mass.sum()
        # Poisson: Laplace(phi) = g_src, i.e. (K + eps M) phi = -M g_src; rho v = grad phi
        phi = sla.splu((K + diffusion * M).tocsc()).solve(-(mass * g_src))
        g = _face_gradients(S, F, phi)
        s = triangle_areas(S, F)
        vel = np.zeros((n, 3))
        np.add.at(vel, F.ravel(), np.repeat(s[:, None] * g, 3, axis=0))
        vel = vel / np.maximum(_star_sum(F, n, s), 1e-300)[:, None]
        vel -= (vel * S).sum(axis=1, keepdims=True) * S
        elen = np.linalg.norm(S[ei] - S[ej], axis=1)
        shortest = np.full(n, np.inf)
        np.minimum.at(shortest, ei, elen)
        np.minimum.at(shortest, ej, elen)
        speed = np.linalg.norm(vel, axis=1)
        cap = max_move * shortest / np.maximum(speed, 1e-300)
        best, best_energy = None, energy0
        for trial in (step, step / 2, step / 4, step / 8, step / 16):
            S_new = _safe_move(S, F, vel, np.minimum(trial, cap), min_det)
            energy = _energy(S_new, F, a)
            if energy < best_energy:
                best, best_energy = S_new, energy
            elif best is not None:
                break
        if best is None:
            break
        S = best
    return S


def reweighted_tutte(
    S: np.ndarray,
    F: np.ndarray,
    V: np.ndarray,
    *,
    outer: int = 20,
    inner: int = 30,
    beta: float = 0.5,
    center: bool = True,
    center_every: int = 3,
    vertex_log_weights: np.ndarray | None = None,
    return_weights: bool = False,
    edges: np.ndarray | None = None,
    initial_weights: sp.csr_matrix | None = None,
):
    """Area correction by iteratively reweighted spherical Tutte relaxation (the default).

    A spherical Tutte map (each vertex at the normalized weighted mean of its neighbours)
    contracts regions whose edges are stiff and lets regions with soft edges expand. Each outer
    iteration multiplies every edge weight by ``exp(-beta * u_edge)``, ``u`` the (centred) vertex
    log-density of :func:`vertex_log_density` (positive where the surface is under-sampled), then
    runs ``inner`` damped Jacobi sweeps ``S <- normalize(S / 2 + W S / (2 deg))`` and (every
    ``center_every`` rounds) a Möbius centring with the surface areas as masses. Weights
    accumulate, so the under-sampled protrusions keep expanding until their density matches; the
    transport is global on a coarse level (a few hundred to a few thousand vertices) and local on
    finer ones (few sweeps).
    The result may contain a few folded triangles: run :func:`~.multiresolution.spherical_untangle`.

    Parameters
    ----------
    S : (n, 3) float64
        Unit vectors (a bijective start, e.g. Tutte or conformal).
    F : (m, 3) int64
    V : (n, 3) float64
        Surface positions.
    outer, inner : int
        Reweighting rounds and Jacobi sweeps per round.
    beta : float
        Reweighting rate.
    center : bool
        Möbius-centre the map during the rounds.
    center_every : int
        Centre after every ``center_every``-th round and after the last (one Newton solve per
        round costs as much as the rest of a round on small levels; the drift between two
        centrings is small).
    vertex_log_weights : (n,) float64, optional
        Start weights: an edge starts at ``exp((q_i + q_j) / 2)`` (carried over from a coarser
        level so a finer level does not restart from uniform, compressing, Tutte weights).
    return_weights : bool
        Also return the per-vertex mean log weight ``q`` (to carry over to a finer level).
    edges : (e, 2) int64, optional
        The unique edges of ``F`` as :func:`unique_edges` returns them (computed when omitted;
        pass them to avoid recomputing on every call).
    initial_weights : (n, n) scipy.sparse.csr_matrix, optional
        Start weights per directed edge (``w_ij`` may differ from ``w_ji``), e.g. the
        :func:`~.multiresolution.mean_value_weights` of ``S``: then ``S`` is (nearly) in equilibrium
        at the start, and the rounds only move it where the density is wrong. This is what a
        finer level of a hierarchy needs: the weights carried over from a coarser level
        (``vertex_log_weights``) do not match the finer discretization, so the first sweeps
        pull the prolonged map away from the coarse result and fold it. Overrides
        ``vertex_log_weights`` and ``edges``.

    Returns
    -------
    S : (n, 3) float64
    q : (n,) float64
        Only with ``return_weights``.
    """
    from .moebius import moebius_center, vertex_weights_from_faces

    S = np.array(S, dtype=float, copy=True)
    F = np.asarray(F, dtype=np.int64)
    n = len(S)
    a = triangle_areas(np.asarray(V, dtype=float), F)  # the surface areas (same formula)
    a = a / a.sum()
    if initial_weights is not None:
        W0 = sp.csr_matrix(initial_weights)
        if W0.shape != (n, n):
            raise ValueError(f"initial_weights must be ({n}, {n}), got {W0.shape}")
        indptr, slot_col = W0.indptr, W0.indices
        with np.errstate(divide="ignore"):
            logw = np.log(np.maximum(W0.data, 1e-300))
    else:
        E = unique_edges(F, n) if edges is None else edges
        rows = np.r_[E[:, 0], E[:, 1]]
        cols = np.r_[E[:, 1], E[:, 0]]
        # the sparsity pattern of W is fixed: build the CSR structure once and refill its values
        pattern = sp.csr_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(n, n))
        order = pattern.data.astype(np.int64) - 1  # CSR slot k holds directed edge order[k]
        indptr, slot_col = pattern.indptr, pattern.indices
        if vertex_log_weights is None:
            logw = np.zeros(len(rows))
        else:
            q0 = np.asarray(vertex_log_weights, dtype=float)
            logw = 0.5 * (q0[rows] + q0[cols])[order]
    # one log weight per CSR slot (directed edge): row and column of every slot
    slot_row = np.repeat(np.arange(n), np.diff(indptr))
    a_star = np.maximum(_star_sum(F, n, a), 1e-300)
    flat = F.ravel()
    log_a = np.log(np.maximum(a, 1e-300))
    a_vertex = vertex_weights_from_faces(F, n, a)  # the Möbius masses, spread to vertices once
    # the sweep S <- S / 2 + D^-1 W S / 2 as one CSR matrix J with the diagonal stored too (one
    # product per sweep); ``source[k]`` is the slot of W behind slot k of J, -1 on the diagonal
    nnz = len(slot_row)
    everything = np.arange(n)
    mark = sp.csr_matrix((np.r_[np.arange(1, nnz + 1), -1 - everything].astype(float),
                          (np.r_[slot_row, everything], np.r_[slot_col, everything])), shape=(n, n))
    source = mark.data.astype(np.int64) - 1
    off_diagonal = source >= 0
    source = source[off_diagonal]
    J = sp.csr_matrix((np.where(off_diagonal, 0.0, 0.5), mark.indices, mark.indptr), shape=(n, n))
    for k in range(outer):
        # = vertex_log_density(S, F, a), with the constant star sums of ``a`` computed once
        s = triangle_areas(S, F)
        lf = a * (log_a - np.log(np.maximum(s / s.sum(), 1e-300)))
        u = np.bincount(flat, weights=np.repeat(lf, 3), minlength=n)[:n] / a_star
        u -= u.mean()
        logw -= beta * 0.5 * (u[slot_row] + u[slot_col])
        w = np.exp(logw - logw.max())
        deg = np.bincount(slot_row, weights=w, minlength=n)
        J.data[off_diagonal] = 0.5 * w[source] / deg[slot_row[source]]
        for _ in range(inner):
            S = J @ S
            S /= np.sqrt(np.einsum("ij,ij->i", S, S))[:, None]
        if center and ((k + 1) % max(center_every, 1) == 0 or k == outer - 1):
            S = moebius_center(S, F, weights=a_vertex, tol=1e-9, max_iterations=5)
    if not return_weights:
        return S
    q = np.bincount(slot_row, weights=logw, minlength=n)[:n]
    cnt = np.bincount(slot_row, minlength=n).astype(float)
    return S, q / np.maximum(cnt, 1)
