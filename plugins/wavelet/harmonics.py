"""Real spherical harmonics on scattered samples (paper eqs. 3.1-3.3), same interface as the wavelets.

Basis: real orthonormal harmonics (no Condon-Shortley phase -- the ``(-1)^m`` of eq. 3.2
cancels the one in the paper's ``P_l^m``), with ``theta`` the polar angle and ``phi`` the
azimuth of ``P = (cos phi sin theta, sin phi sin theta, cos theta)``::

    Y_{l,0}  = Pbar_l^0(cos theta)
    Y_{l,m}  = sqrt(2) Pbar_l^m(cos theta) cos(m phi)     (m > 0)
    Y_{l,-m} = sqrt(2) Pbar_l^m(cos theta) sin(m phi)     (m > 0)

where ``Pbar_l^m = k_{l,m} P_l^m`` are the normalized associated Legendre functions computed
by the standard stable three-term recurrence in ``l`` (never by factorials). Coefficient row
of ``(l, m)``: ``l*l + l + m``.

Analysis is weighted least squares on the samples,
``c = argmin sum_i w_i |f_i - sum Y(x_i) c|^2 = (Y^T W Y)^{-1} Y^T W f`` (a Cholesky factor of
the ``K x K`` Gram matrix is kept); it is exact for band-limited signals whenever the samples
determine degree ``l_max``. Optionally only a prefix of the samples is fitted (``fit_rows``:
on the coarse-to-fine hierarchy order, a coarser regular sampling). Synthesis is ``Y c``. The design matrix ``Y`` ``(N, K)`` is kept
when it has at most :data:`MAX_STORED` entries, otherwise recomputed in row blocks.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from meshmark.plugins.wavelet.interface import Band, as_signal
from scipy.linalg.blas import dsyrk

__all__ = ["SphericalHarmonics", "real_spherical_harmonics", "harmonic_index", "default_fit_level", "MAX_STORED"]

MAX_STORED = 16_000_000
_BLOCK = 16384


def harmonic_index(l: int, m: int) -> int:
    """Coefficient row of degree ``l``, order ``m`` (``-l <= m <= l``)."""
    return l * l + l + m


def default_fit_level(counts, l_max: int, oversampling: float = 4.0) -> int:
    """Coarsest hierarchy level with ``>= oversampling * (l_max + 1)**2`` samples (else the finest).

    Parameters
    ----------
    counts : sequence of int
        Vertex counts of the hierarchy levels (``SphereHierarchy.counts``).
    """
    need = oversampling * (l_max + 1) ** 2
    for j, count in enumerate(counts):
        if count >= need:
            return j
    return len(counts) - 1


def real_spherical_harmonics(positions: np.ndarray, l_max: int) -> np.ndarray:
    """Real orthonormal spherical harmonics up to degree ``l_max`` at unit vectors.

    Parameters
    ----------
    positions : (N, 3) float64
        Directions (normalized here).
    l_max : int

    Returns
    -------
    (N, (l_max + 1)**2) float64
        Column ``l*l + l + m`` holds ``Y_{l,m}``.
    """
    X = np.asarray(positions, dtype=float)
    X = X / np.linalg.norm(X, axis=1, keepdims=True)
    z = np.clip(X[:, 2], -1.0, 1.0)
    s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.arctan2(X[:, 1], X[:, 0])
    N = X.shape[0]
    Y = np.empty((N, (l_max + 1) ** 2))
    p_mm = np.full(N, 1.0 / np.sqrt(4.0 * np.pi))
    root2 = np.sqrt(2.0)
    for m in range(l_max + 1):
        if m > 0:
            p_mm = np.sqrt((2 * m + 1) / (2.0 * m)) * s * p_mm
        if m == 0:
            cos_m, sin_m = None, None
        else:
            cos_m, sin_m = root2 * np.cos(m * phi), root2 * np.sin(m * phi)
        p_prev, p_cur = None, p_mm
        for l in range(m, l_max + 1):
            if l == m + 1:
                p_prev, p_cur = p_cur, np.sqrt(2 * m + 3.0) * z * p_cur
            elif l > m + 1:
                a = np.sqrt((4.0 * l * l - 1.0) / (l * l - m * m))
                b = np.sqrt(((l - 1.0) ** 2 - m * m) / (4.0 * (l - 1.0) ** 2 - 1.0))
                p_prev, p_cur = p_cur, a * (z * p_cur - b * p_prev)
            if m == 0:
                Y[:, harmonic_index(l, 0)] = p_cur
            else:
                Y[:, harmonic_index(l, m)] = p_cur * cos_m
                Y[:, harmonic_index(l, -m)] = p_cur * sin_m
    return Y


class SphericalHarmonics:
    """Weighted least-squares real spherical harmonic transform of scattered samples.

    Parameters
    ----------
    positions : (N, 3) float64
        Sample directions (normalized here).
    l_max : int
        Highest degree; ``K = (l_max + 1)**2 <= N`` coefficients.
    weights : (n_fit,) float64, optional
        Positive quadrature weights (sample areas) of the fitted samples. Default: the areas
        of their spherical Voronoi cells (``scipy.spatial.SphericalVoronoi``). The stage
        passes the icosphere's barycentric dual areas.
    fit_rows : int, optional
        Fit the coefficients to the first ``n_fit = fit_rows`` samples only (default: all).
        On a coarse-to-fine hierarchy a prefix is a coarser regular sampling: a fine level
        can be analyzed on a coarser one that still determines degree ``l_max`` (cost
        ``n_fit K^2``), while synthesis evaluates at all ``N`` positions.

    Raises
    ------
    ValueError
        For malformed positions, weights or degree, or samples that do not determine the
        harmonics up to ``l_max`` (singular Gram matrix).
    """

    name = "spherical-harmonics"
    positions = None

    def __init__(
        self,
        positions: np.ndarray,
        l_max: int,
        weights: np.ndarray | None = None,
        *,
        fit_rows: int | None = None,
    ):
        X = np.asarray(positions, dtype=float) if np.asarray(positions).dtype != object else None
        if X is None or X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"positions must be (N, 3) float, got {np.shape(positions)}")
        norms = np.linalg.norm(X, axis=1)
        if not np.isfinite(X).all() or np.any(norms == 0):
            raise ValueError("positions must be finite non-zero directions")
        if isinstance(l_max, bool) or not isinstance(l_max, (int, np.integer)) or l_max < 0:
            raise ValueError(f"l_max must be a non-negative int, got {l_max!r}")
        self.l_max = int(l_max)
        self.n_coefficients = (self.l_max + 1) ** 2
        if fit_rows is None:
            fit_rows = X.shape[0]
        if isinstance(fit_rows, bool) or not isinstance(fit_rows, (int, np.integer)) or not 0 < fit_rows <= X.shape[0]:
            raise ValueError(f"fit_rows must be an int in 1..{X.shape[0]}, got {fit_rows!r}")
        self.fit_rows = int(fit_rows)
        if self.fit_rows < self.n_coefficients:
            raise ValueError(
                f"degree {self.l_max} needs at least {self.n_coefficients} samples, got {self.fit_rows}"
            )
        self._X = X / norms[:, None]
        if weights is None:
            from scipy.spatial import SphericalVoronoi

            weights = SphericalVoronoi(self._X[: self.fit_rows]).calculate_areas()
        w = np.asarray(weights, dtype=float)
        if w.shape != (self.fit_rows,) or not np.isfinite(w).all() or np.any(w <= 0):
            raise ValueError(f"weights must be ({self.fit_rows},) positive finite, got shape {w.shape}")
        self.weights = w
        self._setup()

    def _setup(self):
        self._Y = None
        K = self.n_coefficients
        store = self._X.shape[0] * K <= MAX_STORED
        gram = np.zeros((K, K))
        blocks = []
        for rows, Y in self._blocks(stored=False, stop=None if store else self.fit_rows):
            if store:
                blocks.append(Y)
            stop = min(rows.stop, self.fit_rows)
            if rows.start < stop:
                Z = np.sqrt(self.weights[rows.start : stop])[:, None] * Y[: stop - rows.start]
                gram += dsyrk(1.0, Z.T, trans=0, lower=1)  # lower triangle of Z^T Z
        if store:
            self._Y = np.concatenate(blocks) if len(blocks) > 1 else blocks[0]
        try:
            self._factor = sla.cho_factor(gram, lower=True)
        except np.linalg.LinAlgError as exc:
            raise ValueError(
                f"the {self.fit_rows} samples do not determine spherical harmonics up to degree {self.l_max}"
            ) from exc
        d = np.diag(self._factor[0])
        if d.min() <= 1e-7 * d.max():
            raise ValueError(
                f"the {self.fit_rows} samples do not determine spherical harmonics up to degree "
                f"{self.l_max} (Gram matrix nearly singular)"
            )

    def _blocks(self, stored: bool = True, stop: int | None = None):
        N = self._X.shape[0] if stop is None else stop
        if stored and self._Y is not None:
            yield slice(0, N), self._Y[:N]
            return
        for start in range(0, N, _BLOCK):
            rows = slice(start, min(N, start + _BLOCK))
            yield rows, real_spherical_harmonics(self._X[rows], self.l_max)

    def __getstate__(self):
        keep = ("_X", "l_max", "n_coefficients", "weights", "fit_rows")
        return {k: self.__dict__[k] for k in keep}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._setup()

    def __repr__(self) -> str:
        return f"SphericalHarmonics(N={self._X.shape[0]}, l_max={self.l_max}, fit_rows={self.fit_rows})"

    @property
    def sample_positions(self) -> np.ndarray:
        return self._X

    @property
    def bands(self) -> list[Band]:
        """One band per degree ``l`` (``l = 0`` is the approximation)."""
        return [
            Band(f"l={l}", "approximation" if l == 0 else "detail", l, slice(l * l, (l + 1) ** 2))
            for l in range(self.l_max + 1)
        ]

    def analyze(self, signal: np.ndarray) -> np.ndarray:
        """``(N, k)`` samples to ``(K, k)`` coefficients (weighted least squares on the fitted rows)."""
        F, flat = as_signal(signal, self._X.shape[0], "signal")
        rhs = np.zeros((self.n_coefficients, F.shape[1]))
        for rows, Y in self._blocks(stop=self.fit_rows):
            rhs += Y.T @ (self.weights[rows, None] * F[rows])
        C = sla.cho_solve(self._factor, rhs)
        return C[:, 0] if flat else C

    def synthesize(self, coefficients: np.ndarray) -> np.ndarray:
        """``(K, k)`` coefficients to ``(N, k)`` values at the samples."""
        C, flat = as_signal(coefficients, self.n_coefficients, "coefficients")
        out = np.empty((self._X.shape[0], C.shape[1]))
        for rows, Y in self._blocks():
            out[rows] = Y @ C
        return out[:, 0] if flat else out

    def synthesis_matrix(self) -> np.ndarray:
        """Dense ``(N, K)`` design matrix ``Y``."""
        if self._Y is not None:
            return self._Y.copy()
        return real_spherical_harmonics(self._X, self.l_max)

    def analysis_matrix(self) -> np.ndarray:
        """Dense ``(K, N)`` matrix ``(Y^T W Y)^{-1} Y^T W`` (zero columns past ``fit_rows``)."""
        Y = self.synthesis_matrix()[: self.fit_rows]
        A = np.zeros((self.n_coefficients, self._X.shape[0]))
        A[:, : self.fit_rows] = sla.cho_solve(self._factor, Y.T * self.weights[None, :])
        return A
