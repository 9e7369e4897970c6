"""Blending a compatible set by weights: weight spaces, blend methods, crease-angle normals."""

from .blend import Blender, BlendResult, blend, blend_command
from .methods import METHODS, RigidBlender, blend_linear, describe, linear_coefficients
from ..mesh.normals import corner_normals, indexed_normals, split_vertices
from .weights import (
    COORDS,
    TETRAHEDRON,
    coefficients,
    mean_value,
    parse_point,
    parse_weights,
    polygon_coordinates,
    polygon_corners,
    project_to_simplex,
    simplex_coordinates,
    simplex_vertices,
    snap_to_polygon,
    tetrahedron_coordinates,
    wachspress,
)

__all__ = [
    "COORDS",
    "METHODS",
    "TETRAHEDRON",
    "BlendResult",
    "Blender",
    "RigidBlender",
    "blend",
    "blend_command",
    "blend_linear",
    "coefficients",
    "corner_normals",
    "describe",
    "indexed_normals",
    "linear_coefficients",
    "mean_value",
    "parse_point",
    "parse_weights",
    "polygon_coordinates",
    "polygon_corners",
    "project_to_simplex",
    "simplex_coordinates",
    "simplex_vertices",
    "snap_to_polygon",
    "split_vertices",
    "tetrahedron_coordinates",
    "wachspress",
]
