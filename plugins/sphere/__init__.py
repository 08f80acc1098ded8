"""The subdivided-sphere hierarchy shared by the regular sampling and the spherical wavelets."""

from meshmark.plugins.sphere.hierarchy import (
    BASES,
    MAX_LEVEL,
    STENCIL_COLUMNS,
    SphereHierarchy,
    base_polyhedron,
    locate_in_hierarchy,
    sample_count,
    subdivided_sphere,
    vertex_dual_areas,
)

__all__ = [
    "BASES",
    "MAX_LEVEL",
    "STENCIL_COLUMNS",
    "SphereHierarchy",
    "base_polyhedron",
    "locate_in_hierarchy",
    "sample_count",
    "subdivided_sphere",
    "vertex_dual_areas",
]
