"""Metrics: robustness of the mark (BER, survival rate, detection p-value), geometric distortion
(vertex and surface Hausdorff, MRMS, the paper's geometric error) and fidelity (MSE, SNR, compression
ratio). Plain functions on arrays; :mod:`meshmark.plugins.metric.stages` wraps them as pipeline stages."""

from meshmark.plugins.metric.distance import (
    corresponding_vertices,
    geometric_error,
    hausdorff_distance,
    mrms,
    sample_surface,
    surface_distance_summary,
    surface_distances,
    vertex_displacement,
    vertex_hausdorff,
)
from meshmark.plugins.metric.fidelity import (
    compression_ratio,
    mean_squared_error,
    mse_sum,
    paper_vertex_snr,
    vertex_snr,
)
from meshmark.plugins.metric.perceptual import mean_curvature, msdm2
from meshmark.plugins.metric.robustness import (
    as_bits,
    bit_error_rate,
    bit_errors,
    detection_p_value,
    survival_rate,
)

__all__ = [
    "msdm2",
    "mean_curvature",
    "as_bits",
    "bit_errors",
    "bit_error_rate",
    "survival_rate",
    "detection_p_value",
    "corresponding_vertices",
    "vertex_displacement",
    "vertex_hausdorff",
    "sample_surface",
    "surface_distances",
    "surface_distance_summary",
    "hausdorff_distance",
    "mrms",
    "geometric_error",
    "mse_sum",
    "mean_squared_error",
    "paper_vertex_snr",
    "vertex_snr",
    "compression_ratio",
]
