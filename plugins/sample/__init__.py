"""Regular sampling of a spherically parameterized mesh on a subdivided sphere, and the way back."""

from meshmark.plugins.sample.locate import locate_on_sphere, radial_barycentrics
from meshmark.plugins.sample.sampling import (
    DEFAULT_MAX_LEVEL,
    SampledSignal,
    SphericalSampling,
    choose_level,
    resample_mesh,
    sample_surface,
    signal_to_vertices,
)

__all__ = [
    "DEFAULT_MAX_LEVEL",
    "SampledSignal",
    "SphericalSampling",
    "choose_level",
    "locate_on_sphere",
    "radial_barycentrics",
    "resample_mesh",
    "sample_surface",
    "signal_to_vertices",
]
