"""Registration of a suspect mesh onto the reference (robust multi-start + trimmed ICP).

Plain functions on arrays (no engine imports): :func:`align` returns an :class:`Alignment`,
:func:`apply_transform` applies its matrix.
"""

from meshmark.plugins.register.icp import (
    CONVERGED_RESIDUAL,
    CONVERGED_REVERSE_RESIDUAL,
    Alignment,
    RegistrationError,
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
    "CONVERGED_RESIDUAL",
    "CONVERGED_REVERSE_RESIDUAL",
]
