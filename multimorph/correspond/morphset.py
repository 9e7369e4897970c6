"""The compatible set of shapes every later stage works on: names, shared faces F, positions P.

On disk a morph set is a folder with one mesh file per shape, `<name>.<fmt>`, all with the same
faces, and `morphset.json` listing the shapes in order:

    {"format": "multimorph-morphset", "version": 1, "mesh_format": "obj",
     "shapes": [{"name": "a", "file": "a.obj"}, ...], "vertices": n, "faces": m}

A folder of meshes with identical faces and no `morphset.json` (blend shapes exported from a
modelling tool, for instance) is read too, its shapes ordered by file name.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError, MeshTopologyError, MultimorphError

MANIFEST = "morphset.json"
VERSION = 1  # of the manifest
MAX_MANIFEST_BYTES = 16 * 1024 * 1024
REPORT = "report.json"
_NAME = re.compile(r"[^/\\\x00]+")


@dataclass(frozen=True)
class MorphSet:
    """N shapes with one connectivity: names (N,) of str, F (m, 3) int64 shared faces
    (counter-clockwise seen from outside), P (N, n, 3) float64 vertex positions of every shape."""

    names: list
    F: np.ndarray
    P: np.ndarray

    def __post_init__(self):
        names = [str(x) for x in self.names]
        P = np.ascontiguousarray(self.P, dtype=np.float64)
        F = np.ascontiguousarray(self.F, dtype=np.int64)
        if P.ndim != 3 or P.shape[2] != 3 or P.shape[0] == 0 or P.shape[1] == 0:
            raise MultimorphError(f"morph set: positions must be an (N, n, 3) array, got shape {P.shape}")
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise MultimorphError(f"morph set: faces must be an (m, 3) array, got shape {F.shape}")
        if len(names) != len(P):
            raise MultimorphError(f"morph set: {len(names)} names for {len(P)} shapes")
        if len(set(names)) != len(names):
            dup = next(x for x in names if names.count(x) > 1)
            raise MultimorphError(f"morph set: the name '{dup}' is used twice; names must be unique")
        bad = [x for x in names if not _NAME.fullmatch(x) or x in (".", "..")]
        if bad:
            raise MultimorphError(f"morph set: '{bad[0]}' cannot be a shape name (it must be usable as a file name)")
        out = (F < 0) | (F >= P.shape[1])
        if out.any():
            raise MeshTopologyError(
                f"morph set: the faces refer to vertex {int(F[out][0])}, but the shapes have "
                f"{P.shape[1]} vertices (indices 0..{P.shape[1] - 1})"
            )
        if not np.isfinite(P).all():
            raise MultimorphError("morph set: some positions are NaN or infinite")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "F", F)
        object.__setattr__(self, "P", P)

    def __len__(self) -> int:
        return len(self.names)

    def shape(self, key) -> tuple[np.ndarray, np.ndarray]:
        """One shape as (V (n, 3), F (m, 3)), by index or by name."""
        i = self.names.index(key) if isinstance(key, str) else int(key)
        return self.P[i], self.F


def _write_json(path: Path, data) -> None:
    from ..mesh.io import atomic_open

    try:
        with atomic_open(path) as f:
            f.write((json.dumps(data, indent=2) + "\n").encode())
    except OSError as exc:
        raise MeshFormatError(f"{path}: cannot be written ({exc.strerror or exc})") from None


def save_morphset(directory, morphset: MorphSet, fmt: str = "obj", report=None) -> list[Path]:
    """Write every shape as `<directory>/<name>.<fmt>`, then `morphset.json` (and `report.json` if a
    report dict is given). The folder is created if needed. Returns the mesh paths, in order."""
    from ..mesh.formats import FORMATS
    from ..mesh.io import write

    ext = "." + str(fmt).lower().lstrip(".")
    if ext not in FORMATS:
        raise MeshFormatError(f"{fmt}: unknown mesh format; use one of {', '.join(sorted(FORMATS))}")
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MeshFormatError(f"{directory}: the folder cannot be created ({exc.strerror or exc})") from None
    paths = []
    for name, V in zip(morphset.names, morphset.P):
        path = directory / f"{name}{ext}"
        write(path, V, morphset.F)
        paths.append(path)
    manifest = {
        "format": "multimorph-morphset",
        "version": VERSION,
        "mesh_format": ext[1:],
        "shapes": [{"name": n, "file": p.name} for n, p in zip(morphset.names, paths)],
        "vertices": int(morphset.P.shape[1]),
        "faces": int(len(morphset.F)),
    }
    if report is not None:
        _write_json(directory / REPORT, report)
    _write_json(directory / MANIFEST, manifest)
    return paths


def _manifest_files(directory: Path):
    """Names, files and the stated (vertices, faces) (None where not given) of a manifest. A
    folder from elsewhere is refused where it would read files outside itself, read one file for
    many shapes (a small manifest could ask for any amount of memory) or is of a later version."""
    from ..mesh.io import read_limited

    path = directory / MANIFEST
    data = read_limited(path, MAX_MANIFEST_BYTES, "manifest")
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise MeshFormatError(f"{path}: not a morph set manifest ({str(exc)[:80] or 'nested too deeply'})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("shapes"), list):
        raise MeshFormatError(f"{path}: not a morph set manifest (no \"shapes\" list)")
    version = doc.get("version", VERSION)
    if not isinstance(version, int) or isinstance(version, bool) or version > VERSION:
        raise MeshFormatError(f"{path}: manifest version {json.dumps(version)[:20]}; this multimorph reads version "
                              f"{VERSION} and earlier: update multimorph")
    names, files = [], []
    for k, shape in enumerate(doc["shapes"]):
        name = shape.get("name") if isinstance(shape, dict) else None
        file = shape.get("file") if isinstance(shape, dict) else None
        if not isinstance(name, str) or not isinstance(file, str):
            raise MeshFormatError(f"{path}: shape {k} needs a \"name\" and a \"file\", both text")
        if file in ("", ".", "..") or Path(file).name != file or "\\" in file:
            raise MeshFormatError(f"{path}: shape {k}'s file '{file[:80]}' is not a file in the folder; a morph set "
                                  "lists the file names of its own meshes")
        if file in files:
            raise MeshFormatError(f"{path}: shapes {files.index(file)} and {k} are both '{file[:80]}'; each shape "
                                  "needs its own file")
        names.append(name)
        files.append(file)
    if not names:
        raise MeshFormatError(f"{path}: the manifest lists no shapes")
    stated = tuple(doc.get(key) if isinstance(doc.get(key), int) else None for key in ("vertices", "faces"))
    return names, [directory / f for f in files], stated


def _folder_files(directory: Path):
    from ..mesh.formats import FORMATS

    files = sorted(p for p in directory.iterdir() if p.is_file() and p.suffix.lower() in FORMATS)
    if not files:
        raise MeshFormatError(
            f"{directory}: no mesh files and no {MANIFEST}; a morph set folder holds one mesh per shape"
        )
    names = [p.stem for p in files]
    if len(set(names)) != len(names):
        dup = next(x for x in names if names.count(x) > 1)
        raise MeshFormatError(f"{directory}: two files are named '{dup}'; keep one format per shape")
    return names, files


def load_morphset(directory) -> MorphSet:
    """Read a morph set folder written by `save_morphset`, or any folder of meshes that share their
    faces (ordered by file name). Raises MeshTopologyError naming the first file whose faces differ."""
    from ..mesh.io import read

    directory = Path(directory)
    if not directory.is_dir():
        raise MeshFormatError(f"{directory}: no such folder")
    stated = (None, None)
    if (directory / MANIFEST).exists():
        names, files, stated = _manifest_files(directory)
    else:
        names, files = _folder_files(directory)
    P, F0 = [], None
    for path in files:
        V, F = read(path)
        if F0 is None:
            F0, first = F, path
        elif F.shape != F0.shape or len(V) != len(P[0]) or not np.array_equal(F, F0):
            what = (
                f"{len(V)} vertices and {len(F)} faces, {first.name} has {len(P[0])} and {len(F0)}"
                if F.shape != F0.shape or len(V) != len(P[0])
                else f"the same counts as {first.name} but different faces"
            )
            raise MeshTopologyError(
                f"{path}: {what}; all shapes of a morph set must share their faces (remesh them first)"
            )
        P.append(V)
    for what, stated_count, count in zip(("vertices", "faces"), stated, (len(P[0]), len(F0))):
        if stated_count is not None and stated_count != count:
            raise MeshFormatError(f"{directory / MANIFEST}: it says {stated_count} {what}, but {first.name} has "
                                  f"{count}; the folder has changed since it was written")
    return MorphSet(names, F0, np.stack(P))
