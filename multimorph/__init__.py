"""multimorph: blend many 3D triangle meshes of different connectivity into one, by weights."""

from . import samples
from .correspond.compatible import make_compatible
from .correspond.morphset import MorphSet, load_morphset, save_morphset
from .errors import MeshFormatError, MeshTopologyError, MultimorphError
from .mesh.check import inspect, require_sphere_topology
from .mesh.io import read, write
from .mesh.repair import repair
from .sphere import embed

__all__ = [
    "MultimorphError",
    "MeshFormatError",
    "MeshTopologyError",
    "read",
    "write",
    "inspect",
    "require_sphere_topology",
    "repair",
    "samples",
    "embed",
    "make_compatible",
    "MorphSet",
    "load_morphset",
    "save_morphset",
]
