"""The transform interface shared by the spherical wavelets and the spherical harmonics.

A transform maps a signal sampled at ``N`` points, ``(N, k)``, to ``K`` coefficient rows
``(K, k)`` and back:

* ``name`` -- the scheme (``"linear"``, ``"butterfly"``, ``"spherical-harmonics"`` ...);
* ``analyze(signal) -> coefficients`` and ``synthesize(coefficients) -> signal``;
* ``bands`` -- :class:`Band` objects slicing the coefficient rows;
* ``positions`` -- ``(K, 3)`` unit vectors where each coefficient lives, or ``None``;
* ``analysis_matrix()`` ``(K, N)`` and ``synthesis_matrix()`` ``(N, K)`` linear operators.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Protocol, runtime_checkable

import numpy as np

__all__ = ["Band", "Transform", "as_signal"]


@dataclasses.dataclass(frozen=True)
class Band:
    """A group of coefficient rows.

    Attributes
    ----------
    name : str
        ``"approximation"``, ``"detail-5"``, ``"l=3"`` ...
    kind : {"approximation", "detail"}
    level : int
        Wavelets: the hierarchy level ``j`` whose new vertices carry the band (the
        approximation band: the coarsest level kept). Harmonics: the degree ``l``.
    index : slice
        Rows of the coefficient array.
    """

    name: str
    kind: Literal["approximation", "detail"]
    level: int
    index: slice

    @property
    def size(self) -> int:
        return int(self.index.stop - self.index.start)


@runtime_checkable
class Transform(Protocol):
    name: str
    bands: list
    positions: np.ndarray | None

    def analyze(self, signal: np.ndarray) -> np.ndarray: ...

    def synthesize(self, coefficients: np.ndarray) -> np.ndarray: ...

    def analysis_matrix(self): ...

    def synthesis_matrix(self): ...


def as_signal(values, rows: int, what: str) -> tuple[np.ndarray, bool]:
    """Check a ``(rows, k)`` or ``(rows,)`` float array; returns it 2-D and whether it was 1-D.

    Raises
    ------
    ValueError
        When the shape or the values are not what the transform expects.
    """
    X = np.asarray(values)
    if X.ndim not in (1, 2) or X.shape[0] != rows:
        raise ValueError(f"{what} must be ({rows}, k) or ({rows},), got shape {X.shape}")
    if not (np.issubdtype(X.dtype, np.floating) or np.issubdtype(X.dtype, np.integer)):
        raise ValueError(f"{what} must be real numbers, got dtype {X.dtype}")
    X = np.asarray(X, dtype=np.float64)
    if not np.isfinite(X).all():
        raise ValueError(f"{what} has NaN or infinite values")
    flat = X.ndim == 1
    return (X[:, None] if flat else X), flat
