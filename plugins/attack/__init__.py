"""Attacks on triangle meshes: plain functions ``(V, F, ..., seed) -> (V', F')``, deterministic under a seed.

Modules: :mod:`.geometric` (translate, rotate, scale, random similarity), :mod:`.noise` (uniform noise,
Laplacian smoothing, quantization), :mod:`.connectivity` (re-ordering, simplification, subdivision,
cropping), :mod:`.codec` (Draco round trip), :mod:`.presets` (the paper's eight attacks), :mod:`.remesh` (isotropic
remeshing), :mod:`.resurface` (marching-cubes re-extraction, simulated scan, Taubin smoothing).
"""

from meshmark.plugins.attack.codec import draco
from meshmark.plugins.attack.connectivity import crop, reorder, simplify, subdivide
from meshmark.plugins.attack.geometric import random_similarity, rotate, rotation_matrix, scale, translate
from meshmark.plugins.attack.noise import laplacian_smooth, quantize, uniform_noise
from meshmark.plugins.attack.presets import PAPER_ATTACK_VARIANTS, PAPER_ATTACKS, apply_preset
from meshmark.plugins.attack.remesh import isotropic_remesh, mean_edge_length
from meshmark.plugins.attack.resurface import marching_cubes_resurface, simulated_scan, taubin_smooth

__all__ = [
    "translate",
    "rotate",
    "rotation_matrix",
    "scale",
    "random_similarity",
    "reorder",
    "uniform_noise",
    "laplacian_smooth",
    "quantize",
    "simplify",
    "subdivide",
    "crop",
    "draco",
    "PAPER_ATTACKS",
    "PAPER_ATTACK_VARIANTS",
    "apply_preset",
    "taubin_smooth",
    "isotropic_remesh",
    "mean_edge_length",
    "marching_cubes_resurface",
    "simulated_scan",
]
