"""The eight attacks of the paper (section 4.2) as named presets."""

from __future__ import annotations

from meshmark.plugins.attack.codec import draco
from meshmark.plugins.attack.connectivity import subdivide
from meshmark.plugins.attack.geometric import rotate, scale, translate

__all__ = ["PAPER_ATTACKS", "PAPER_ATTACK_VARIANTS", "apply_preset"]

#: name -> (function, kwargs); apply as ``function(V, F, **kwargs)``.
PAPER_ATTACKS = {
    "translate-1": (translate, {"offset": (20.0, -5.0, -13.0)}),
    "translate-2": (translate, {"offset": (-2.0, 13.0, 5.0)}),
    "rotate-y30": (rotate, {"angles_deg": (0.0, 30.0, 0.0)}),
    "rotate-x30-z60": (rotate, {"angles_deg": (30.0, 0.0, 60.0)}),
    "scale-0.6-2-3": (scale, {"factors": (0.6, 2.0, 3.0)}),
    "scale-3-0.5-0.2": (scale, {"factors": (3.0, 0.5, 0.2)}),
    # "smoothing mesh as noise filtering with regular subdivisions 1:4": the literal reading, midpoint 1:4
    "subdivide-1to4": (subdivide, {"scheme": "midpoint", "iterations": 1}),
    # the paper's [10] compressor is not available; Draco at 11 bits stands in for now
    "lossy-compression": (draco, {"quantization_bits": 11}),
}

#: Other readings of the paper's attacks: Loop subdivision is the "smoothing" reading of attack 7.
PAPER_ATTACK_VARIANTS = {
    "subdivide-loop": (subdivide, {"scheme": "loop", "iterations": 1}),
}


def apply_preset(V, F, name: str):
    """Apply the preset ``name`` (from :data:`PAPER_ATTACKS` or :data:`PAPER_ATTACK_VARIANTS`)."""
    table = {**PAPER_ATTACKS, **PAPER_ATTACK_VARIANTS}
    if name not in table:
        raise ValueError(f"unknown paper attack {name!r}; expected one of {sorted(table)}")
    function, kwargs = table[name]
    return function(V, F, **kwargs)
