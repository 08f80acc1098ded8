"""Registration of a suspect mesh onto the reference (robust multi-start + trimmed ICP).

Plain functions on arrays (no engine imports): :func:`align` returns an :class:`Alignment`,
:func:`apply_transform` applies its matrix; :class:`RegistrationSettings` holds every knob.
Modules: :mod:`.icp` (the alignment and its stages), :mod:`.poses` (surface moments, initial poses),
:mod:`.trimmed` (trimmed point-to-plane ICP and its guards).
"""

from meshmark.plugins.register.icp import (
    CONVERGED_RESIDUAL,
    CONVERGED_REVERSE_RESIDUAL,
    Alignment,
    RegistrationError,
    RegistrationSettings,
    align,
    apply_transform,
    surface_moments,
)

__all__ = [
    "Alignment",
    "align",
    "apply_transform",
    "surface_moments",
    "RegistrationError",
    "RegistrationSettings",
    "CONVERGED_RESIDUAL",
    "CONVERGED_REVERSE_RESIDUAL",
]
