"""Reading and writing meshes by file extension (every format lives in `formats/`), atomic writes,
and the size-limited read of the small non-mesh inputs (keyframes, landmarks)."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError, MultimorphError
from .formats import FORMATS


def read_limited(path, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of a small input file, refused with a one-line MultimorphError naming path when it
    cannot be read or holds more than max_bytes (checked before reading and after: the file may
    grow in between). what names the file in the messages ("keyframe file")."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise MultimorphError(f"{path}: the {what} has {size} bytes, more than the {max_bytes} allowed")
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise MultimorphError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise MultimorphError(f"{path}: the {what} has more than the {max_bytes} bytes allowed")
    return data


def _format_for(path: Path):
    ext = path.suffix.lower()
    if ext not in FORMATS:
        known = ", ".join(sorted(FORMATS))
        raise MeshFormatError(f"{path}: unknown mesh file extension '{ext or '(none)'}'; use one of {known}")
    return FORMATS[ext]


def read(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh. Returns V (n, 3) float64 and F (m, 3) int64, vertex order as in the file."""
    path = Path(path)
    fmt = _format_for(path)
    if not path.exists():
        raise MeshFormatError(f"{path}: no such file")
    if not path.is_file():
        raise MeshFormatError(f"{path}: not a regular file")
    if path.stat().st_size == 0:
        raise MeshFormatError(f"{path}: the file is empty")
    try:
        V, F = fmt.read(path)
    except MeshFormatError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise MeshFormatError(f"{path}: cannot be read ({exc})") from None
    except (ValueError, IndexError, KeyError, TypeError, OverflowError, MemoryError) as exc:
        raise MeshFormatError(f"{path}: malformed {path.suffix.lower()} file ({exc})") from None
    return validate(V, F, path)


def validate(V, F, name="mesh") -> tuple[np.ndarray, np.ndarray]:
    """Check shapes, finiteness and index range; return V as float64 (n, 3) and F as int64 (m, 3)."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise MeshFormatError(f"{name}: no vertices found")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise MeshFormatError(f"{name}: no triangles found")
    # Reductions first: they allocate nothing, and the masks are built only to explain a failure.
    # (A sum of finite values can overflow to inf; the exact test below then clears it.)
    with np.errstate(over="ignore", invalid="ignore"):
        total = V.sum()
    if not np.isfinite(total):
        bad = ~np.isfinite(V).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise MeshFormatError(
                f"{name}: {int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex {i})"
            )
    if F.min() < 0 or F.max() >= len(V):
        out = (F < 0) | (F >= len(V))
        i = int(np.flatnonzero(out.any(axis=1))[0])
        raise MeshFormatError(
            f"{name}: face {i} refers to vertex {int(F[i][out[i]][0])}, but the mesh has "
            f"{len(V)} vertices (indices 0..{len(V) - 1})"
        )
    return V, F


def _umask() -> int:
    mask = os.umask(0o022)  # the only way to read the umask is to set it
    os.umask(mask)
    return mask


def check_output(path, kind: str = "mesh") -> Path:
    """Raise unless an output can be written at `path` later, so that a command refuses it before
    its work rather than after: kind "mesh" (a mesh file: its folder exists and its extension
    names a format), "file" (its folder exists) or "folder" (no file in its place; it is made
    when written). Returns the folder a file goes into (the path itself for "folder")."""
    path = Path(path)
    if kind == "folder":
        if path.exists() and not path.is_dir():
            raise MeshFormatError(f"{path}: a file is in the way; give a folder for the outputs")
        return path
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise MeshFormatError(f"{path}: the folder {directory} does not exist")
    if path.is_dir():
        raise MeshFormatError(f"{path}: is a folder; give a file name")
    if kind == "mesh":
        _format_for(path)
    return directory


@contextlib.contextmanager
def atomic_open(path):
    """Open `path` for binary writing through a temporary file in the same folder, renamed on success,
    so that no half-written file is ever left behind."""
    path = Path(path)
    directory = check_output(path, "file")
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)  # replacing a file keeps its permissions
    except OSError:
        mode = 0o666 & ~_umask()  # a new file gets the permissions open() would give it
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())  # the data is on disk before the name points at it
        os.chmod(tmp, mode)  # mkstemp creates 0600 files
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def check_normals(normals, F, name="mesh") -> np.ndarray:
    """Corner normals as float64 (m, 3, 3) for faces F (m, 3): one finite vector per face corner,
    normals[f, k] at corner k of face f (multimorph.mesh.normals.corner_normals)."""
    N = np.asarray(normals, dtype=np.float64)
    if N.shape != (len(F), 3, 3):
        raise MeshFormatError(
            f"{name}: normals of shape {N.shape} do not fit the {len(F)} faces; give one per face corner, ({len(F)}, 3, 3)"
        )
    if not np.isfinite(N).all():
        raise MeshFormatError(f"{name}: {int((~np.isfinite(N).all(axis=2)).sum())} corner normals are NaN or infinite")
    return N


def write(path, V, F, normals=None) -> None:
    """Write a triangle mesh in the format its extension names. V (n, 3), F (m, 3); normals
    (m, 3, 3), optional, one per face corner (multimorph.mesh.normals.corner_normals).

    Normals go where the format has a place for them (formats/__init__.py): OBJ and VRML index
    them and keep the vertices as they are; PLY and glTF hold one normal per vertex, so there a
    vertex is split into one copy per distinct normal around it (and unused vertices dropped):
    the file reads back with more vertices, coincident ones along creases (weld them with
    multimorph.mesh.repair, or write without normals, for a mesh to process further). OFF, STL
    and .tri/.par have no place for them and are written without."""
    path = Path(path)
    fmt = _format_for(path)
    V, F = validate(V, F, path)
    if normals is not None:
        normals = check_normals(normals, F, path)
    try:
        with atomic_open(path) as f:
            if normals is None or fmt.normals is None:
                fmt.write(f, V, F)
            else:
                fmt.write(f, V, F, normals=normals)
    except OSError as exc:
        raise MeshFormatError(f"{path}: cannot be written ({exc.strerror or exc})") from None
