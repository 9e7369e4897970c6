"""One module per file format. Each has EXTENSIONS, read(path) -> (V, F) and write(fileobj, V, F);
a format that stores normals says how in NORMALS and takes corner normals as
write(fileobj, V, F, normals=(m, 3, 3)):
- "indexed" (OBJ, VRML): distinct normals plus one index per corner, the vertices as they are;
- "per vertex" (PLY, glTF): one normal per vertex, so vertices are split where normals differ.
OFF, STL (which stores its own face normals) and .tri/.par store none."""

from functools import partial
from typing import Callable, NamedTuple

from . import gltf, obj, off, ply, stl, tri, vrml


class Format(NamedTuple):
    read: Callable
    write: Callable
    normals: str | None = None  # how the format stores normals: "indexed", "per vertex" or None


FORMATS = {
    ext: Format(module.read, module.write, getattr(module, "NORMALS", None))
    for module in (obj, off, ply, stl, vrml, tri)
    for ext in module.EXTENSIONS
}
# one module serves both glTF containers; the extension decides which one is written
FORMATS[".gltf"] = Format(gltf.read, partial(gltf.write, binary=False), gltf.NORMALS)
FORMATS[".glb"] = Format(gltf.read, partial(gltf.write, binary=True), gltf.NORMALS)
