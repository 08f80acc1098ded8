"""Spherical wavelet transforms (Schröder & Sweldens 1995) and spherical harmonics on samplings.

All transforms share the interface of :mod:`meshmark.plugins.wavelet.interface` (``name``,
``analyze``, ``synthesize``, ``bands``, ``positions``, ``analysis_matrix``,
``synthesis_matrix``). :class:`Coefficients` is the item the stages pass on.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from meshmark.plugins.wavelet.harmonics import SphericalHarmonics, harmonic_index, real_spherical_harmonics
from meshmark.plugins.wavelet.interface import Band, Transform
from meshmark.plugins.wavelet.lifting import (
    SCHEMES,
    ButterflyLiftingWavelet,
    ButterflyWavelet,
    LinearLiftingWavelet,
    LinearWavelet,
    SphericalWavelet,
    scaling_integrals,
    spherical_wavelet,
)

__all__ = [
    "Band",
    "Coefficients",
    "Transform",
    "SCHEMES",
    "SphericalWavelet",
    "LinearWavelet",
    "LinearLiftingWavelet",
    "ButterflyWavelet",
    "ButterflyLiftingWavelet",
    "SphericalHarmonics",
    "harmonic_index",
    "real_spherical_harmonics",
    "scaling_integrals",
    "spherical_wavelet",
]


@dataclasses.dataclass(eq=False)
class Coefficients:
    """Transform coefficients of a sampled signal.

    Attributes
    ----------
    transform : Transform
        The transform that produced them (a :class:`SphericalWavelet` pickles by key, the
        harmonics by positions, degree and weights).
    values : (K, k) float64
        Coefficient rows (``k = 3`` for positions), sliced by ``transform.bands``.
    sampling : SphericalSampling
        The sampling the signal lives on.
    """

    transform: Any
    values: np.ndarray
    sampling: Any

    def __post_init__(self):
        values = np.asarray(self.values, dtype=np.float64)
        if values.ndim != 2:
            raise ValueError(f"values must be (K, k), got shape {values.shape}")
        self.values = values

    @property
    def bands(self) -> list[Band]:
        return self.transform.bands

    def band(self, name: str) -> np.ndarray:
        """The rows of the band called ``name`` (a view)."""
        for b in self.bands:
            if b.name == name:
                return self.values[b.index]
        raise KeyError(f"no band {name!r}; bands: {[b.name for b in self.bands]}")

    def replace(self, values: np.ndarray) -> Coefficients:
        """The same transform and sampling with new coefficient values (same shape)."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != self.values.shape:
            raise ValueError(f"values must have shape {self.values.shape}, got {values.shape}")
        return Coefficients(self.transform, values, self.sampling)

    def __repr__(self) -> str:
        return f"Coefficients({self.transform.name!r}, values={self.values.shape})"
