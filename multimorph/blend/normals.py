"""Crease-angle normals of a blended mesh: they live in multimorph.mesh.normals (the renderer and
the glTF exporter use them too); these names stay importable from multimorph.blend."""

from ..mesh.normals import WEIGHTINGS, corner_normals, indexed_normals, split_vertices

__all__ = ["WEIGHTINGS", "corner_normals", "indexed_normals", "split_vertices"]
