"""Degraded hosts: read the mark against the reference as the attack left it, not as it was.

Extraction is non-blind: it reads ``m_k = <c_k - p_k, n_k>``, the suspect's closest points ``c_k``
against the reference samples ``p_k``. A smoothing attack moves the surface far more than the mark
does (50 uniform Laplacian steps shrink the horse's legs by about 1e-3 of the diagonal, against a
mark of 3e-4), and that shrinkage is the host's, not the mark's. The extractor holds the reference,
so it can degrade it the same way and subtract the degraded host instead:

1. :func:`search_host` smooths the reference ``k`` steps of each family (:data:`HOST_FAMILIES`:
   uniform Laplacian, Taubin λ|μ) for a growing list of ``k`` and ranks the copies by how near
   their samples are to the suspect, after the small pose change that fits each best (a coarse,
   linearized look on a subset of the samples);
2. :func:`match_host` walks from the best of them along its family, refitting the suspect's pose
   to each copy (:func:`refine_pose`, point-to-plane, the registration's own model) and reading it
   again: registration had fitted the shrunk suspect to the unshrunk reference, so its pose is off
   by about the shrinkage, and the right copy shows only in its own pose;
3. the suspect is read from the chosen copy's samples, and :func:`host_predictors` gives the fields
   the remaining difference is likely made of — the family's smoothing displacement at several
   scales and the twelve first-order pose errors — which :func:`regress_bands` removes from each
   band's carrier values by least squares.

A suspect with at least three times the reference's faces is also compared with the reference after
one Loop subdivision (:func:`loop_host`): Loop's rule smooths what it refines. At the SMI 2010 budget
(64 bits, MRMS about 1e-4, ``python benchmarks/bench_smi2010.py``), spot, the cow and bunny-libigl lost
12 to 18 bits to one Loop step before host matching; they now decode exactly (spot log10 p -13 against
the best smoothed copy, -35 against the subdivided one).

Nothing here uses the key, and the regression removes a few fixed directions per band (21 of
hundreds to thousands of carriers), so the keyed signs stay independent of the cleaned values under
the null hypothesis and the detection keeps its calibration (``tests/test_watermark_hosts.py``).
Measured (``python benchmarks/bench_frontier.py``, README "Past the 2010 benchmark"): on the horse
(256 bits) 50 Laplacian steps went from 8 bit errors to 0, 100 steps from a lost mark to 0 errors,
50 Taubin steps from 3 to 0; on spot and the cow (about 3,000 vertices, 64 bits), which lost the
mark after 30 steps, 50 Laplacian or Taubin steps now decode exactly.
"""

from __future__ import annotations

import numpy as np
from meshmark.plugins.geometry import umbrella_operator
from meshmark.plugins.register.trimmed import rodrigues

__all__ = ["HOST_SMOOTHING_STEPS", "PREDICTOR_STEPS", "HOST_FAMILIES", "SmoothingSeries", "smoothed_hosts",
           "search_host", "match_host", "refine_pose", "loop_host", "host_predictors", "regress_bands"]

#: smoothing steps the host search tries, in order, per family
HOST_SMOOTHING_STEPS = (0, 1, 2, 3, 5, 7, 10, 14, 20, 25, 30, 40, 50, 60, 70, 85, 100, 120, 140, 170, 200)
#: smoothing steps of the reference whose displacements are regressed out of a smoothed suspect
PREDICTOR_STEPS = (1, 2, 4, 8, 16, 32, 64, 128, 256)
#: the smoothing families a host is degraded with: uniform Laplacian steps (λ = 0.1), and Taubin's
#: λ|μ pairs (λ = 0.5, μ = -0.53), the two an attacker reaches for first
HOST_FAMILIES = {"laplacian": (0.1,), "taubin": (0.5, -0.53)}


class SmoothingSeries:
    """The reference smoothed ``k`` steps of one family (:data:`HOST_FAMILIES`), kept for the ``k`` asked.

    One step is ``V += t (mean of neighbours - V)`` for each factor ``t`` of the family, in turn
    (isolated vertices stay put); a new ``k`` continues from the nearest kept one below it.
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, family: str = "laplacian", operator=None):
        self.family = family
        self.factors = HOST_FAMILIES[family]
        self.W, self.has = umbrella_operator(F, V.shape[0]) if operator is None else operator
        self.kept = {0: np.array(V, dtype=np.float64)}

    def step(self, Vk: np.ndarray, count: int) -> np.ndarray:
        for _ in range(count):
            for t in self.factors:
                delta = self.W @ Vk - Vk
                delta[~self.has] = 0.0
                Vk = Vk + t * delta
        return Vk

    def at(self, k: int) -> np.ndarray:
        if k not in self.kept:
            base = max(j for j in self.kept if j <= k)
            self.kept[k] = self.step(self.kept[base], k - base)
        return self.kept[k]


def smoothed_hosts(V: np.ndarray, F: np.ndarray, steps=HOST_SMOOTHING_STEPS, family: str = "laplacian",
                   operator=None):
    """Yield ``(k, V_k)`` for each ``k`` of *steps* (ascending), keeping only the last copy
    (*operator*: the mesh's :func:`~meshmark.plugins.geometry.umbrella_operator`, when the caller has it)."""
    series = SmoothingSeries(V, F, family, operator)
    Vk, done = series.kept[0], 0
    for k in sorted(steps):
        Vk, done = series.step(Vk, k - done), k
        yield k, Vk


def on_host(Vk: np.ndarray, corners: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """The samples ``(N, 3)`` on a copy ``Vk`` of the reference (``corners``, ``bary``: where they sit)."""
    return np.einsum("ij,ijk->ik", bary, Vk[corners])


def _pose_jacobian(model: str, X: np.ndarray, N: np.ndarray) -> np.ndarray:
    """Columns of ``<n, δ(x)>`` for a small pose change ``δ`` of *model* at points ``X`` (centred)."""
    rotation = np.cross(X, N)  # <n, w x x> = <w, x x n>
    if model == "rigid":
        return np.concatenate([rotation, N], axis=1)
    if model == "similarity":
        return np.concatenate([rotation, np.einsum("ij,ij->i", N, X)[:, None], N], axis=1)
    return np.concatenate([(N[:, :, None] * X[:, None, :]).reshape(len(X), 9), N], axis=1)


def _pose_step(model: str, x: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """The 4×4 pose of the step *x* of *model* about the centre *c0*."""
    if model == "rigid":
        A, t = rodrigues(x[:3]), x[3:6]
    elif model == "similarity":
        A, t = (1.0 + x[3]) * rodrigues(x[:3]), x[4:7]
    else:
        A, t = np.eye(3) + x[:9].reshape(3, 3), x[9:12]
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = A, t + c0 - A @ c0
    return M


def _model(name: str) -> str:
    return name if name in ("rigid", "similarity") else "affine"


def _fit(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Least-squares ``x`` of ``J x = -r`` (normal equations; the columns are few)."""
    return np.linalg.lstsq(J.T @ J, -(J.T @ r), rcond=None)[0]


def search_host(P: np.ndarray, normals: np.ndarray, C: np.ndarray, valid: np.ndarray, V: np.ndarray, F: np.ndarray,
                corners: np.ndarray, bary: np.ndarray, clip: float, *, model: str = "similarity",
                steps=HOST_SMOOTHING_STEPS, families=tuple(HOST_FAMILIES), patience: int = 3
                ) -> list[tuple[float, str, int]]:
    """How well each smoothed reference explains the suspect, up to a small pose error (a coarse, cheap look).

    Parameters
    ----------
    P, normals : (N, 3)
        Reference samples (any subset of them) and their unit normals.
    C : (N, 3)
        The suspect's closest points to ``P``; ``valid`` (N,) bool marks the samples read.
    V, F : the reference mesh; ``corners`` (N, 3) and ``bary`` (N, 3) place each sample on it.
    clip : float
        Residuals are clipped to ± this before their energy is taken (outliers do not choose).
    model : str or None
        The registration's model: each host's residual ``<C - p_k, n>`` is taken after the small
        pose change of this model that fits the suspect to it best (linearized, point-to-plane);
        None compares the residuals as they are.
    patience : int
        A family's search stops once this many steps in a row did no better than its best (the
        energy is unimodal in ``k`` in practice; an unattacked suspect stops after ``k = 3``).

    Returns
    -------
    list of (energy, family, k)
        Mean clipped squared residual per host tried, family by family in the order tried (the
        unsmoothed reference once, as ``(energy, families[0], 0)``).
    """
    P, normals, C, corners, bary = P[valid], normals[valid], C[valid], corners[valid], bary[valid]
    J = None if model is None else _pose_jacobian(_model(model), C - C.mean(axis=0), normals)
    operator = umbrella_operator(F, V.shape[0])
    tried = []
    for family in families:
        worse, best = 0, np.inf
        for k, Vk in smoothed_hosts(V, F, steps if family == families[0] else [x for x in steps if x], family, operator):
            r = np.einsum("ij,ij->i", C - (P if k == 0 else on_host(Vk, corners, bary)), normals)
            use = np.abs(r) < clip
            if J is not None and use.sum() > 4 * J.shape[1]:
                r = r + J @ _fit(J[use], r[use])
            energy = float(np.mean(np.clip(r, -clip, clip) ** 2))
            worse = 0 if energy < best else worse + 1
            best = min(best, energy)
            tried.append((energy, family if k else families[0], int(k)))
            if worse >= patience:
                break
    return tried


def refine_pose(points: np.ndarray, normals: np.ndarray, measure, clip: float, *, model: str = "similarity",
                pose: np.ndarray | None = None, iterations: int = 8, tolerance: float = 0.01
                ) -> tuple[np.ndarray, float]:
    """The pose ``(4, 4)`` that best fits the suspect to the host *points*, and the fit reached.

    Point-to-plane Gauss–Newton steps of the registration's *model* (``rigid``, ``similarity``,
    anything else affine) on the points whose residual is under *clip*, from *pose* (identity by
    default); ``measure(pose)`` is the reading ``(m, valid, C)`` of the suspect moved by ``pose``
    at *points* (:meth:`meshmark.plugins.watermark.channel.SuspectSurface.read`). A step that does
    not lower the clipped residual energy is not taken; the steps stop after *iterations*, or once
    one lowers it by less than *tolerance* of what is left.

    Returns
    -------
    pose : (4, 4)
    energy : float
        Mean clipped squared residual there (over the valid points).
    """
    model = _model(model)

    def energy_of(m, valid):
        return float(np.mean(np.clip(m[valid], -clip, clip) ** 2)) if valid.any() else np.inf

    M = np.eye(4) if pose is None else np.array(pose, dtype=np.float64)
    m, valid, C = measure(M)
    last = energy_of(m, valid)
    for _ in range(iterations):
        use = valid & (np.abs(m) < clip)
        if use.sum() < 24:
            break
        c0 = points[use].mean(axis=0)
        trial = _pose_step(model, _fit(_pose_jacobian(model, C[use] - c0, normals[use]), m[use]), c0) @ M
        m2, valid2, C2 = measure(trial)
        energy = energy_of(m2, valid2)
        if not energy < last:
            break
        M, m, valid, C, last, gain = trial, m2, valid2, C2, energy, last - energy
        if gain < tolerance * energy:
            break
    return M, last


def match_host(tried: list[tuple[float, str, int]], series: dict, corners: np.ndarray, bary: np.ndarray,
               normals: np.ndarray, measure, clip: float, *, model: str = "similarity",
               pose: np.ndarray | None = None, steps=HOST_SMOOTHING_STEPS) -> tuple[tuple[str, int], np.ndarray, float]:
    """The smoothed reference the suspect matches, judged by reading it again in its own pose (a fine look).

    Starting from the best host of :func:`search_host`, copies of its family (``series[family]``,
    a :class:`SmoothingSeries`) are read at their samples (``corners``, ``bary``, ``normals``: a
    subset of the samples is enough) after :func:`refine_pose` fits the suspect to each (from
    *pose*), walking along *steps* while a neighbour reads better. ``measure(pose, points)`` is
    the reading ``(m, valid, C)`` of the suspect moved by ``pose`` at *points*.

    Returns
    -------
    host : (family, k)
    pose : (4, 4)
        The suspect's pose refitted to the chosen copy.
    energy : float
        Its clipped residual energy at the samples given.
    """
    _, family, start = min(tried)
    grid = sorted(set(steps) | {start})
    fine = {}

    def look(i):
        if i not in fine:
            targets = on_host(series[family].at(grid[i]), corners, bary)
            fine[i] = refine_pose(targets, normals, lambda M: measure(M, targets), clip, model=model, pose=pose)
        return fine[i][1]

    i = grid.index(start)
    while True:
        j = min((j for j in (i - 1, i, i + 1) if 0 <= j < len(grid)), key=look)
        if j == i:
            break
        i = j
    refitted, energy = fine[i]
    return (family, int(grid[i])), refitted, float(energy)


def host_predictors(P: np.ndarray, normals: np.ndarray, series: SmoothingSeries | None, corners: np.ndarray,
                    bary: np.ndarray, valid: np.ndarray, *, steps=PREDICTOR_STEPS, fields=None) -> np.ndarray:
    """Fields ``(N, 12 + q)`` a degraded suspect's reading is likely made of, besides the mark.

    The twelve first-order affine pose errors ``<n, A (p - p̄) + t>``, then either the normal
    displacement ``<p_k - p, n>`` of the reference smoothed ``k`` steps of the *series*' family for
    each ``k`` of *steps*, or the given *fields* ``(N, q)``; 0 where ``valid`` is False (as the
    reading is).
    """
    X = P - P.mean(axis=0)
    cols = [normals[:, i:i + 1] * X for i in range(3)] + [normals]
    if fields is not None:
        cols.append(np.asarray(fields, dtype=np.float64).reshape(P.shape[0], -1))
    for k in (sorted(steps) if series is not None else ()):
        cols.append(np.einsum("ij,ij->i", on_host(series.at(k), corners, bary) - P, normals)[:, None])
    out = np.concatenate(cols, axis=1)
    out[~valid] = 0.0
    return out


def loop_host(P: np.ndarray, V: np.ndarray, F: np.ndarray, max_distance: float) -> np.ndarray:
    """The samples ``(N, 3)`` moved onto the reference after one Loop subdivision (closest points; a
    sample with none within *max_distance* stays): a Loop-subdivided suspect is read against it.
    Loop's vertex rule smooths the surface it refines, by up to about 1e-3 of the diagonal on a
    mesh of 3,000 vertices, several times the mark."""
    import igl
    from meshmark.plugins.attack.connectivity import subdivide

    Vl, Fl = subdivide(V, F, "loop", 1)
    sqr, _, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P), Vl, Fl)
    return np.where((np.asarray(sqr) <= max_distance**2)[:, None], np.asarray(C, dtype=np.float64), P)


def regress_bands(values: np.ndarray, predictors: np.ndarray, band: np.ndarray) -> np.ndarray:
    """*values* ``(M,)`` minus their least-squares fit by the *predictors*' ``(M, q)`` carrier values, band by band.

    A band with fewer than ``4 q`` carriers is left as it is (the fit would take too much of the mark).
    """
    out = np.array(values, dtype=np.float64)
    q = predictors.shape[1]
    for b in np.unique(band):
        sel = band == b
        if sel.sum() < 4 * q:
            continue
        G = predictors[sel]
        scale = np.linalg.norm(G, axis=0)
        keep = scale > 0
        if not keep.any():
            continue
        G = G[:, keep] / scale[keep]
        out[sel] -= G @ np.linalg.lstsq(G.T @ G, G.T @ out[sel], rcond=None)[0]
    return out
