"""Schröder & Sweldens (1995) spherical wavelets on a subdivided sphere, by lifting.

One analysis step goes from level ``j + 1`` to level ``j`` of a :class:`SphereHierarchy`.
With ``c = counts[j]`` and the new vertices ``M = counts[j]:counts[j+1]`` of level ``j+1``
(rows in hierarchy order), the signal ``x`` is transformed in place:

1. PREDICT (all schemes): ``gamma_m = lambda_{j+1,m} - sum_k p_{m,k} lambda_{j+1,k}``,
   ``x[M] -= P_j @ x[:c]``.

   * ``linear`` (paper eqs. 3.7/3.8): ``p = 1/2`` on the parent edge ends ``v1, v2``;
   * ``butterfly`` (eqs. 3.10/3.12): ``1/2`` on ``v1, v2``, ``1/8`` on ``f1, f2`` and
     ``-1/16`` on the wings ``e1 .. e4``.

2. UPDATE (the ``-lifting`` schemes only):
   ``lambda_{j,k} = lambda_{j+1,k} + sum_m s_{j,k,m} gamma_{j,m}``, ``x[:c] += U_j @ x[M]``,
   with S&S's weights for one vanishing moment of the primal wavelet
   ``psi_{j,m} = phi_{j+1,m} - s_{j,v1,m} phi_{j,v1} - s_{j,v2,m} phi_{j,v2}``::

       s_{j,v1,m} = I_{j+1,m} / (2 I_{j,v1}),   s_{j,v2,m} = I_{j+1,m} / (2 I_{j,v2}),

   where ``I_{j,k}`` is the integral of the primal scaling function ``phi_{j,k}``. At the
   finest level ``L`` it is the barycentric dual area of vertex ``k`` (a third of its
   adjacent spherical triangle areas; they sum to ``4 pi``); coarser integrals follow the
   refinement relation ``phi_{j,k} = phi_{j+1,k} + sum_m p_{m,k} phi_{j+1,m}``:
   ``I_j = I_{j+1}[:c] + P_j^T I_{j+1}[M]``. With these weights
   ``sum_k I_{L,k} psi_{j,m}(k) = 0`` exactly for every synthesized wavelet (tested), i.e.
   the ``L``-level quadrature of any detail band is zero and the integral of a signal is
   carried by its approximation coefficients alone.

Synthesis undoes the steps in reverse order (``x[:c] -= U_j @ x[M]``, then
``x[M] += P_j @ x[:c]``), always with level-``j`` values: the paper's eq. 3.12 mixes
``lambda_{j+1,f}`` and ``lambda_{j,v}`` (a typo); here the predictor of analysis and
synthesis is the same function of the level-``j`` values, so reconstruction is exact.

Coefficient rows stay in hierarchy order (``K = N``): rows ``[:counts[L - levels]]`` are the
approximation, rows ``counts[j]:counts[j+1]`` the detail band of level ``j``.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp
from meshmark.plugins.sphere.hierarchy import SphereHierarchy, subdivided_sphere
from meshmark.plugins.wavelet.interface import Band, as_signal

__all__ = [
    "SCHEMES",
    "SphericalWavelet",
    "LinearWavelet",
    "LinearLiftingWavelet",
    "ButterflyWavelet",
    "ButterflyLiftingWavelet",
    "spherical_wavelet",
    "scaling_integrals",
]

_BUTTERFLY_WEIGHTS = np.array([1 / 2, 1 / 2, 1 / 8, 1 / 8, -1 / 16, -1 / 16, -1 / 16, -1 / 16])


def _prediction_matrix(hierarchy: SphereHierarchy, j: int, predictor: str) -> sp.csr_matrix:
    stencil = hierarchy.stencils[j]
    n_new, c = stencil.shape[0], hierarchy.counts[j]
    if predictor == "linear":
        cols, weights = stencil[:, :2], np.full(2, 0.5)
    else:
        cols, weights = stencil, _BUTTERFLY_WEIGHTS
    rows = np.repeat(np.arange(n_new), cols.shape[1])
    vals = np.tile(weights, n_new)
    P = sp.csr_matrix((vals, (rows, cols.reshape(-1))), shape=(n_new, c))
    P.sum_duplicates()
    return P


def scaling_integrals(hierarchy: SphereHierarchy, levels: int, predictor: str = "linear") -> list[np.ndarray]:
    """Integrals ``I_j`` of the primal scaling functions, ``j = L - levels .. L``.

    Returns
    -------
    list of (counts[j],) float64
        Indexed by ``j - (L - levels)``; the last one is the finest-level dual area.
    """
    L = hierarchy.level
    integrals = [np.asarray(hierarchy.dual_areas(L), dtype=float)]
    for j in range(L - 1, L - levels - 1, -1):
        c = hierarchy.counts[j]
        I_fine = integrals[0]
        P = _prediction_matrix(hierarchy, j, predictor)
        integrals.insert(0, I_fine[:c] + P.T @ I_fine[c:])
    return integrals


@functools.lru_cache(maxsize=32)
def _operators(predictor: str, lifted: bool, base: str, level: int, levels: int):
    """Per-level ``(j, c, e, P_j, U_j or None)``, finest first."""
    h = subdivided_sphere(base, level)
    integrals = scaling_integrals(h, levels, predictor) if lifted else None
    ops = []
    for j in range(level - 1, level - levels - 1, -1):
        c, e = h.counts[j], h.counts[j + 1]
        P = _prediction_matrix(h, j, predictor)
        U = None
        if lifted:
            I_coarse = integrals[j - (level - levels)]
            I_fine = integrals[j + 1 - (level - levels)]
            v = h.stencils[j][:, :2]
            n_new = e - c
            vals = (I_fine[c:e, None] / (2.0 * I_coarse[v])).reshape(-1)
            U = sp.csr_matrix((vals, (v.reshape(-1), np.repeat(np.arange(n_new), 2))), shape=(c, n_new))
            U.sum_duplicates()
        ops.append((j, c, e, P, U))
    return tuple(ops)


class SphericalWavelet:
    """Base class of the lifted spherical wavelet transforms (see the module docstring).

    Parameters
    ----------
    hierarchy : SphereHierarchy
        The sampling hierarchy; signals have ``hierarchy.n_vertices`` rows in its order.
    levels : int
        Number of analysis steps from the finest level down (``1 .. hierarchy.level``).

    Raises
    ------
    ValueError
        When ``levels`` is not in ``1 .. hierarchy.level``.
    """

    name = "?"
    predictor = "linear"
    lifted = False

    def __init__(self, hierarchy: SphereHierarchy, levels: int = 3):
        if not isinstance(hierarchy, SphereHierarchy):
            raise ValueError(f"hierarchy must be a SphereHierarchy, got {type(hierarchy).__name__}")
        if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)):
            raise ValueError(f"levels must be an int, got {levels!r}")
        if not 1 <= int(levels) <= hierarchy.level:
            raise ValueError(
                f"levels must be in 1..{hierarchy.level} for a level-{hierarchy.level} hierarchy, got {levels}"
            )
        self.base = hierarchy.base
        self.level = hierarchy.level
        self.levels = int(levels)

    # pickled by key: the operators are rebuilt from the cache
    def __getstate__(self):
        return {"base": self.base, "level": self.level, "levels": self.levels}

    def __setstate__(self, state):
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.base!r}, level={self.level}, levels={self.levels})"

    @property
    def hierarchy(self) -> SphereHierarchy:
        return subdivided_sphere(self.base, self.level)

    @property
    def n_samples(self) -> int:
        return self.hierarchy.n_vertices

    @property
    def positions(self) -> np.ndarray:
        """``(N, 3)`` the hierarchy vertex of each coefficient row."""
        return self.hierarchy.vertices

    @property
    def bands(self) -> list[Band]:
        counts = self.hierarchy.counts
        coarsest = self.level - self.levels
        out = [Band("approximation", "approximation", coarsest, slice(0, counts[coarsest]))]
        for j in range(coarsest, self.level):
            out.append(Band(f"detail-{j}", "detail", j, slice(counts[j], counts[j + 1])))
        return out

    def _ops(self):
        return _operators(self.predictor, self.lifted, self.base, self.level, self.levels)

    def analyze(self, signal: np.ndarray) -> np.ndarray:
        """Forward transform.

        Parameters
        ----------
        signal : (N, k) float64
            Values at the hierarchy vertices (``(N,)`` also accepted).

        Returns
        -------
        (N, k) float64
            Coefficients in hierarchy order (same shape as ``signal``).
        """
        X, flat = as_signal(signal, self.n_samples, "signal")
        X = X.copy()
        for _, c, e, P, U in self._ops():
            X[c:e] -= P @ X[:c]
            if U is not None:
                X[:c] += U @ X[c:e]
        return X[:, 0] if flat else X

    def synthesize(self, coefficients: np.ndarray) -> np.ndarray:
        """Inverse transform: ``(N, k)`` coefficients to ``(N, k)`` values."""
        X, flat = as_signal(coefficients, self.n_samples, "coefficients")
        X = X.copy()
        for _, c, e, P, U in reversed(self._ops()):
            if U is not None:
                X[:c] -= U @ X[c:e]
            X[c:e] += P @ X[:c]
        return X[:, 0] if flat else X

    def _step_matrices(self):
        """Per analysis step (finest first): ``(predict, lift)`` as ``(N, N)`` sparse operators."""
        N = self.n_samples
        eye = sp.eye(N, format="csr")
        for _, c, _, P, U in self._ops():
            predict = _embed(P, N, c, 0)
            lift = _embed(U, N, 0, c) if U is not None else None
            yield eye, predict, lift

    def analysis_matrix(self) -> sp.csr_matrix:
        """``(N, N)`` sparse matrix ``A`` with ``analyze(x) == A @ x``."""
        A = sp.eye(self.n_samples, format="csr")
        for eye, predict, lift in self._step_matrices():
            A = (eye - predict) @ A
            if lift is not None:
                A = (eye + lift) @ A
        return A.tocsr()

    def synthesis_matrix(self) -> sp.csr_matrix:
        """``(N, N)`` sparse matrix ``S`` with ``synthesize(c) == S @ c`` (``S = A^-1``)."""
        S = sp.eye(self.n_samples, format="csr")
        for eye, predict, lift in self._step_matrices():
            S = S @ (eye + predict)
            if lift is not None:
                S = S @ (eye - lift)
        return S.tocsr()


def _embed(block: sp.spmatrix, N: int, row0: int, col0: int) -> sp.csr_matrix:
    """``block`` placed at rows ``row0..``, columns ``col0..`` of an ``(N, N)`` zero matrix."""
    coo = block.tocoo()
    return sp.csr_matrix((coo.data, (coo.row + row0, coo.col + col0)), shape=(N, N))


class LinearWavelet(SphericalWavelet):
    """Lazy interpolating linear wavelet: ``gamma_m = lambda_m - (lambda_v1 + lambda_v2) / 2``."""

    name = "linear"
    predictor = "linear"
    lifted = False


class LinearLiftingWavelet(SphericalWavelet):
    """Linear predictor plus S&S's update giving the primal wavelet one vanishing moment."""

    name = "linear-lifting"
    predictor = "linear"
    lifted = True


class ButterflyWavelet(SphericalWavelet):
    """Interpolating Butterfly wavelet (8-point stencil 1/2, 1/8, -1/16)."""

    name = "butterfly"
    predictor = "butterfly"
    lifted = False


class ButterflyLiftingWavelet(SphericalWavelet):
    """Butterfly predictor plus the same vanishing-moment update as ``linear-lifting``."""

    name = "butterfly-lifting"
    predictor = "butterfly"
    lifted = True


SCHEMES = {
    cls.name: cls for cls in (LinearWavelet, LinearLiftingWavelet, ButterflyWavelet, ButterflyLiftingWavelet)
}


def spherical_wavelet(scheme: str, hierarchy: SphereHierarchy, levels: int = 3) -> SphericalWavelet:
    """The transform named ``scheme`` (a key of :data:`SCHEMES`) on ``hierarchy``.

    Raises
    ------
    ValueError
        For an unknown scheme (or invalid ``levels``).
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {sorted(SCHEMES)}, got {scheme!r}")
    return SCHEMES[scheme](hierarchy, levels)
