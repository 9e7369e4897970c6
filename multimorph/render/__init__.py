"""Headless rendering (OpenGL through EGL) to images, and images to video."""

from ..mesh.normals import corner_normals, face_normals
from .raster import (
    DEFAULT_VIEW,
    Renderer,
    camera,
    parse_color,
    parse_size,
    parse_view,
    render,
    render_file,
    shared_renderer,
    write_png,
)
from .video import VideoWriter, output_kind, render_animation, write_video

__all__ = [
    "DEFAULT_VIEW", "Renderer", "camera", "corner_normals", "face_normals", "parse_color",
    "parse_size", "parse_view", "render", "render_file", "shared_renderer", "write_png", "VideoWriter", "output_kind",
    "render_animation", "write_video",
]
