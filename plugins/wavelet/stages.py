"""Stages: spherical wavelet analysis / synthesis and the spherical harmonic transform."""

from __future__ import annotations

import sys

from meshmark.flow import hookimpl, stage
from meshmark.plugins.sample.sampling import SampledSignal, SphericalSampling
from meshmark.plugins.wavelet import Coefficients, SphericalHarmonics, spherical_wavelet
from meshmark.plugins.wavelet.harmonics import default_fit_level


def _analyze(sampling: SphericalSampling, scheme: str, levels: int) -> Coefficients:
    transform = spherical_wavelet(scheme, sampling.hierarchy, levels)
    return Coefficients(transform, transform.analyze(sampling.P), sampling)


@stage("wavelet.analyze", "linear")
def analyze_linear(sampling: SphericalSampling, *, levels: int = 3) -> Coefficients:
    """Lazy linear interpolating spherical wavelet analysis of the sampled surface points."""
    return _analyze(sampling, "linear", levels)


@stage("wavelet.analyze", "linear-lifting")
def analyze_linear_lifting(sampling: SphericalSampling, *, levels: int = 3) -> Coefficients:
    """Linear spherical wavelet with the vanishing-moment lifting update (Schröder & Sweldens)."""
    return _analyze(sampling, "linear-lifting", levels)


@stage("wavelet.analyze", "butterfly")
def analyze_butterfly(sampling: SphericalSampling, *, levels: int = 3) -> Coefficients:
    """Interpolating Butterfly spherical wavelet analysis (8-point stencil)."""
    return _analyze(sampling, "butterfly", levels)


@stage("wavelet.analyze", "butterfly-lifting")
def analyze_butterfly_lifting(sampling: SphericalSampling, *, levels: int = 3) -> Coefficients:
    """Butterfly spherical wavelet with the vanishing-moment lifting update."""
    return _analyze(sampling, "butterfly-lifting", levels)


@stage("wavelet.synthesize", "default")
def synthesize(coefficients: Coefficients) -> SampledSignal:
    """Inverse transform of (possibly modified) coefficients back to the samples."""
    values = coefficients.transform.synthesize(coefficients.values)
    return SampledSignal(values, coefficients.sampling, {"transform": coefficients.transform.name})


@stage("transform.spherical-harmonics", "default")
def sh(sampling: SphericalSampling, *, l_max: int = 32, fit_level: int | None = None) -> Coefficients:
    """Real spherical harmonic coefficients of the sampled surface (weighted least squares).

    The fit uses the samples of hierarchy level ``fit_level`` (a prefix of the samples) with
    their dual-area weights; default: the coarsest level with at least 4 (l_max + 1)^2
    samples (level 5 for l_max = 32), which keeps the fit cheap on fine samplings.
    Synthesis evaluates the harmonics at all samples.
    """
    hierarchy = sampling.hierarchy
    if fit_level is None:
        fit_level = min(default_fit_level(hierarchy.counts, l_max), sampling.level)
    if isinstance(fit_level, bool) or not isinstance(fit_level, int) or not 0 <= fit_level <= sampling.level:
        raise ValueError(f"fit_level must be None or an int in 0..{sampling.level}, got {fit_level!r}")
    transform = SphericalHarmonics(
        sampling.Q, l_max, hierarchy.dual_areas(fit_level), fit_rows=hierarchy.counts[fit_level]
    )
    return Coefficients(transform, transform.analyze(sampling.P), sampling)


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
