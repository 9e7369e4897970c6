"""The web app's session: shapes, their order, the front end's settings and the last compatible set,
kept in a data folder so that it survives a page reload and a server restart.

The folder holds::

    session.json          {"version": 1, "shapes": [...], "ui": {...}, "compatible": {...}|null,
                           "correspondence": {...}|null}   (written atomically)
    shapes/<id><ext>      the bytes of an uploaded mesh; id is uuid4 hex, ext a known mesh extension
    compatible/           the last compatible set, as `save_morphset` writes it, with report.json
    tmp/                  uploads and downloads being made (emptied at start)

An uploaded file's name is only ever a display name: files are stored under their id. Samples are
stored as their name and resolution and rebuilt by `multimorph.samples.make`.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import re
import shutil
import sys
import threading
import time
import uuid
from pathlib import Path

from ..correspond.morphset import load_morphset, save_morphset
from ..errors import MultimorphError
from ..mesh.check import inspect, require_sphere_topology
from ..mesh.formats import FORMATS
from ..mesh.io import atomic_open, read
from ..samples import SHAPES
from ..samples import make as make_sample

SESSION = "session.json"
PROJECT_VERSION = 1
COMPATIBLE_FORMAT = "ply"  # binary with double coordinates: exact and quick to read back
DEFAULT_RESOLUTION = 32
_ID = re.compile(r"[0-9a-f]{32}")
_NAME_BYTES = 100  # display names become file names in compatible/; stay far below 255 bytes


def log(message) -> None:
    """One line on stderr (exceptions are logged this way, never sent to the client)."""
    print(f"multimorph server: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


class NotFound(MultimorphError):
    """An id that is not in the session (answered with 404)."""


class Conflict(MultimorphError):
    """The request cannot be served in the session's present state (answered with 409)."""


def clean_name(text) -> str:
    """A display name that is also a safe file name: the part after the last slash or backslash,
    without control characters (NUL included) and outer dots and spaces, at most 100 bytes."""
    name = re.split(r"[/\\]", str(text))[-1]
    name = "".join(ch for ch in name if ch.isprintable()).strip().strip(".").strip()
    while len(name.encode("utf-8")) > _NAME_BYTES:
        name = name[:-1]
    return name or "shape"


def split_file_name(file_name) -> tuple[str, str]:
    """(display name, lower-case extension) of an uploaded file name (see `clean_name`)."""
    base = re.split(r"[/\\]", str(file_name))[-1]
    base = "".join(ch for ch in base if ch.isprintable())
    dot = base.rfind(".")
    stem, ext = (base[:dot], base[dot:].lower()) if dot > 0 else (base, "")
    return clean_name(stem), ext


def check_extension(file_name, ext) -> None:
    if ext not in FORMATS or ext == ".par":
        known = ", ".join(sorted(e for e in FORMATS if e != ".par"))
        raise MultimorphError(f"{file_name}: unknown mesh file extension '{ext or '(none)'}'; use one of {known}")


def _unique(stem, taken) -> str:
    folded = {t.casefold() for t in taken}
    name, k = stem, 2
    while name.casefold() in folded:
        name, k = f"{stem}-{k}", k + 1
    return name


def _check_mesh(V, F, label) -> dict:
    """Shape figures of a mesh, or the library's one-line error when it is not closed genus 0."""
    report = inspect(V, F)
    if not report["usable"]:
        require_sphere_topology(V, F, label)  # raises with the library's message
        raise MultimorphError(f"{label}: {'; '.join(report['problems'])}; a closed genus-0 mesh is needed")
    return {
        "vertices": int(len(V)),
        "faces": int(len(F)),
        "closed_genus0": True,
        "defect": "; ".join(report["problems"]) or None,
    }


def _resolution(value) -> int:
    if value is None:
        return DEFAULT_RESOLUTION
    if isinstance(value, bool) or not isinstance(value, int):
        raise MultimorphError(f"resolution {json.dumps(value)[:40]}: give the segments around as a whole number")
    return value


class Session:
    """The persisted state of the web app in `data_dir`; every method is safe to call from the
    server's request threads."""

    def __init__(self, data_dir):
        self.dir = Path(data_dir).expanduser()
        try:
            for sub in ("", "shapes", "tmp"):
                (self.dir / sub).mkdir(parents=True, exist_ok=True)
            for leftover in (self.dir / "tmp").iterdir():
                _remove(leftover)
            for leftover in self.dir.glob(".compatible-*"):
                _remove(leftover)
        except OSError as exc:
            raise MultimorphError(f"{self.dir}: the data folder cannot be used ({exc.strerror or exc})") from None
        self.lock = threading.RLock()
        self.shapes: list[dict] = []
        self.ui: dict = {}
        self.compatible: dict | None = None
        self.correspondence: dict | None = None
        self._meshes: dict = {}  # id -> (V, F), read once
        self._morphset = None
        self._blender = None
        self._load()

    # ------------------------------------------------------------------ persistence

    def _load(self) -> None:
        path = self.dir / SESSION
        if not path.exists():
            return
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(doc, dict) or doc.get("version") != 1:
                raise ValueError("not a version 1 session")
        except (OSError, ValueError) as exc:
            aside = path.with_name(f"session.json.bad-{int(time.time())}")
            path.replace(aside)
            log(f"{path}: unreadable ({exc}); moved to {aside.name}, starting an empty session")
            return
        for shape in doc.get("shapes") or []:
            try:
                self.shapes.append(self._checked_entry(shape))
            except (KeyError, TypeError, ValueError) as exc:
                log(f"{path}: a shape entry is dropped ({exc})")
        ui = doc.get("ui")
        self.ui = ui if isinstance(ui, dict) else {}
        corr = doc.get("correspondence")
        self.correspondence = corr if isinstance(corr, dict) else None
        comp = doc.get("compatible")
        if isinstance(comp, dict) and (self.dir / "compatible" / "morphset.json").is_file():
            self.compatible = comp
        elif comp:
            log(f"{self.dir / 'compatible'}: the compatible set is missing; run the correspondence again")

    def _checked_entry(self, shape) -> dict:
        """A shape entry of session.json, validated so that no field can become a stray path."""
        sid = shape["id"]
        if not isinstance(sid, str) or not _ID.fullmatch(sid):
            raise ValueError(f"bad id {sid!r}")
        entry = {k: shape[k] for k in ("id", "name", "vertices", "faces", "closed_genus0", "defect")}
        if shape.get("sample") is not None:
            if shape["sample"] not in SHAPES:
                raise ValueError(f"unknown sample {shape['sample']!r}")
            entry.update(sample=shape["sample"], resolution=int(shape["resolution"]))
        else:
            ext = shape["ext"]
            if ext not in FORMATS:
                raise ValueError(f"bad extension {ext!r}")
            entry["ext"] = ext
            if not (self.dir / "shapes" / f"{sid}{ext}").is_file():
                raise ValueError(f"the file of {shape['name']!r} is missing")
        return entry

    def _save(self) -> None:
        doc = {
            "version": 1,
            "shapes": self.shapes,
            "ui": self.ui,
            "compatible": self.compatible,
            "correspondence": self.correspondence,
        }
        with atomic_open(self.dir / SESSION) as f:
            f.write(json.dumps(doc, indent=1).encode("utf-8"))

    # ------------------------------------------------------------------ reading state

    @staticmethod
    def public_shape(entry) -> dict:
        return {k: entry[k] for k in ("id", "name", "vertices", "faces", "closed_genus0", "defect")}

    def ids(self) -> list[str]:
        with self.lock:
            return [s["id"] for s in self.shapes]

    def state(self) -> dict:
        """shapes, ui, compatible (with stale), correspondence: the session part of GET /api/state."""
        with self.lock:
            comp = None
            if self.compatible is not None:
                comp = dict(self.compatible, stale=self.compatible["shape_ids"] != self.ids())
            return {
                "shapes": [self.public_shape(s) for s in self.shapes],
                "ui": self.ui,
                "compatible": comp,
                "correspondence": self.correspondence,
            }

    def _entry(self, sid) -> dict:
        for s in self.shapes:
            if s["id"] == sid:
                return s
        raise NotFound(f"shape {str(sid)[:40]}: no such shape in the session")

    def mesh(self, sid):
        """(V (n, 3), F (m, 3)) of a shape, read or built once."""
        with self.lock:
            entry = dict(self._entry(sid))
            cached = self._meshes.get(sid)
        if cached is not None:
            return cached
        if "sample" in entry:
            mesh = make_sample(entry["sample"], entry["resolution"])
        else:
            mesh = read(self.dir / "shapes" / f"{entry['id']}{entry['ext']}")
        with self.lock:
            self._meshes[sid] = mesh
        return mesh

    def inputs(self):
        """(ids, names, meshes) of the shapes in order: what a correspondence runs on."""
        with self.lock:
            ids = self.ids()
            names = [s["name"] for s in self.shapes]
        return ids, names, [self.mesh(i) for i in ids]

    # ------------------------------------------------------------------ changing state

    def tmp_path(self, ext="") -> Path:
        """A fresh file path in a new private folder of tmp/, named by an id (never a client's
        name); alone in its folder, so that a file it refers to (a glTF buffer) finds nothing.
        `discard` removes it with its folder."""
        folder = self.dir / "tmp" / uuid.uuid4().hex
        folder.mkdir()
        return folder / f"{uuid.uuid4().hex}{ext}"

    def discard(self, path: Path) -> None:
        _remove(path.parent)

    def _prepare_file(self, path: Path, file_name, label=None) -> tuple[dict, tuple]:
        """Read and check a stored upload (`path`, named by an id) of the client's `file_name`.
        Returns its entry (not yet added) and its mesh; the library's errors name `label`."""
        stem, ext = split_file_name(file_name)
        label = label or f"{stem}{ext}"
        check_extension(label, ext)
        try:
            V, F = read(path)
        except MultimorphError as exc:
            # the message names the client's file, not the server's folders
            text = str(exc).replace(str(path), label).replace(path.name, label)
            raise MultimorphError(text.replace(f"{path.parent.resolve()}{os.sep}", "")) from None
        entry = {"id": uuid.uuid4().hex, "name": stem, "ext": ext, **_check_mesh(V, F, label)}
        return entry, (V, F)

    def _prepare_sample(self, name, resolution=None, display=None) -> tuple[dict, tuple]:
        if not isinstance(name, str) or name not in SHAPES:
            raise MultimorphError(f"{str(name)[:40]}: unknown sample shape; use one of {', '.join(SHAPES)}")
        resolution = _resolution(resolution)
        V, F = make_sample(name, resolution)
        stem = clean_name(display) if display else name
        entry = {"id": uuid.uuid4().hex, "name": stem, **_check_mesh(V, F, name), "sample": name,
                 "resolution": resolution}
        return entry, (V, F)

    def _commit(self, prepared, files=()) -> list[dict]:
        """Add prepared (entry, mesh) pairs; files: their stored uploads (None for samples), moved
        into shapes/. Names are made unique here, under the lock."""
        with self.lock:
            taken = [s["name"] for s in self.shapes]
            for (entry, mesh), src in zip(prepared, list(files) or [None] * len(prepared)):
                entry["name"] = _unique(entry["name"], taken)
                taken.append(entry["name"])
                if src is not None:
                    src.replace(self.dir / "shapes" / f"{entry['id']}{entry['ext']}")
                self.shapes.append(entry)
                self._meshes[entry["id"]] = mesh
            self._save()
            return [self.public_shape(e) for e, _ in prepared]

    def add_upload(self, path: Path, file_name) -> dict:
        """Add the upload stored at `path` (in tmp/), sent as `file_name`. Nothing is kept when the
        file is not a closed genus-0 mesh (MultimorphError with the library's message)."""
        try:
            prepared = self._prepare_file(path, file_name)
            return self._commit([prepared], [path])[0]
        finally:
            self.discard(path)

    def add_files(self, paths) -> list[dict]:
        """Add mesh files from disk (the command line's MESH...): all of them or, when one is bad,
        none (its error names the path as given)."""
        copies, prepared = [], []
        try:
            for p in paths:
                p = Path(p)
                copies.append(self.tmp_path(split_file_name(p.name)[1]))
                try:
                    shutil.copyfile(p, copies[-1])
                except OSError as exc:
                    raise MultimorphError(f"{p}: cannot be read ({exc.strerror or exc})") from None
                prepared.append(self._prepare_file(copies[-1], p.name, label=str(p)))
            return self._commit(prepared, copies)
        finally:
            for c in copies:
                self.discard(c)

    def add_sample(self, name, resolution=None) -> dict:
        return self._commit([self._prepare_sample(name, resolution)])[0]

    def delete(self, sid) -> None:
        with self.lock:
            entry = self._entry(sid)
            self.shapes.remove(entry)
            self._meshes.pop(sid, None)
            self._save()
        if "ext" in entry:
            _remove(self.dir / "shapes" / f"{sid}{entry['ext']}")

    def order(self, ids) -> None:
        with self.lock:
            if not isinstance(ids, list) or sorted(map(str, ids)) != sorted(self.ids()) or len(set(ids)) != len(ids):
                raise MultimorphError("order: give every shape id exactly once (a permutation of the shapes)")
            by_id = {s["id"]: s for s in self.shapes}
            self.shapes = [by_id[i] for i in ids]
            self._save()

    def set_ui(self, ui: dict) -> None:
        with self.lock:
            self.ui = ui
            self._save()

    # ------------------------------------------------------------------ the compatible set

    def set_compatible(self, morphset, report, settings, shape_ids) -> None:
        """Keep a new compatible set (saved to compatible/ by `save_morphset`) with its report."""
        new = self.dir / f".compatible-{uuid.uuid4().hex}"
        save_morphset(new, morphset, fmt=COMPATIBLE_FORMAT, report=report)
        rows = [
            {"name": s["name"], "vertices": s.get("input_vertices"), "error": s.get("hausdorff")}
            for s in report["shapes"]
        ]
        meta = {
            "shape_ids": list(shape_ids),
            "names": list(morphset.names),
            "vertices": int(morphset.P.shape[1]),
            "faces": int(len(morphset.F)),
            "settings": settings,
            "rows": rows,
        }
        with self.lock:
            self._drop_compatible_folder()
            new.replace(self.dir / "compatible")
            self.compatible, self.correspondence = meta, settings
            self._morphset, self._blender = morphset, None
            self._save()

    def _drop_compatible_folder(self) -> None:
        old = self.dir / "compatible"
        if old.exists():
            trash = self.dir / f".compatible-old-{uuid.uuid4().hex}"
            old.replace(trash)
            _remove(trash)

    def morphset(self):
        """The last compatible set (MorphSet), or Conflict when there is none yet."""
        with self.lock:
            if self.compatible is None:
                raise Conflict("no compatible set yet; run the correspondence first")
            if self._morphset is None:
                self._morphset = load_morphset(self.dir / "compatible")
            return self._morphset

    def blender(self):
        """A `multimorph.blend.Blender` of the compatible set, kept so that rigid factors once."""
        from ..blend import Blender

        with self.lock:
            ms = self.morphset()
            if self._blender is None or self._blender.P is not ms.P:
                self._blender = Blender(ms)
            return self._blender

    # ------------------------------------------------------------------ project files

    def project(self) -> dict:
        """The project document: every shape (uploads as base64 of their bytes), ui, settings."""
        with self.lock:
            shapes = []
            for s in self.shapes:
                if "sample" in s:
                    shapes.append({"name": s["name"], "sample": s["sample"], "resolution": s["resolution"]})
                else:
                    data = (self.dir / "shapes" / f"{s['id']}{s['ext']}").read_bytes()
                    shapes.append({"name": s["name"], "ext": s["ext"], "data": base64.b64encode(data).decode("ascii")})
            settings = self.compatible["settings"] if self.compatible else self.correspondence
            return {"multimorph_project": PROJECT_VERSION, "shapes": shapes, "ui": self.ui, "correspondence": settings}

    def import_project(self, doc, max_bytes=None) -> None:
        """Replace the session by a project document: every shape re-read and checked first (on any
        error nothing changes); the compatible set is cleared."""
        where = "project"
        if not isinstance(doc, dict) or doc.get("multimorph_project") != PROJECT_VERSION:
            raise MultimorphError(f"{where}: not a multimorph project file (version {PROJECT_VERSION})")
        shapes, ui, corr = doc.get("shapes"), doc.get("ui", {}), doc.get("correspondence")
        if not isinstance(shapes, list):
            raise MultimorphError(f"{where}: 'shapes' must be a list")
        if not isinstance(ui, dict):
            raise MultimorphError(f"{where}: 'ui' must be an object")
        if corr is not None and not isinstance(corr, dict):
            raise MultimorphError(f"{where}: 'correspondence' must be an object or null")
        files, prepared = [], []
        try:
            for i, s in enumerate(shapes):
                if not isinstance(s, dict) or not isinstance(s.get("name"), str):
                    raise MultimorphError(f"{where}: shape {i + 1} must be an object with a name")
                if "sample" in s:
                    prepared.append(self._prepare_sample(s["sample"], s.get("resolution"), display=s["name"]))
                    files.append(None)
                    continue
                ext, data = s.get("ext"), s.get("data")
                label = f"{clean_name(s['name'])}{ext}"
                if not isinstance(ext, str) or not isinstance(data, str):
                    raise MultimorphError(f"{where}: shape {i + 1} ({s['name'][:40]}) needs 'ext' and 'data' or 'sample'")
                check_extension(label, ext)
                try:
                    raw = base64.b64decode(data, validate=True)
                except (binascii.Error, ValueError):
                    raise MultimorphError(f"{where}: the data of {label} is not base64") from None
                if max_bytes is not None and len(raw) > max_bytes:
                    raise MultimorphError(f"{where}: {label} has {len(raw)} bytes, over the upload limit")
                files.append(self.tmp_path(ext))
                files[-1].write_bytes(raw)
                prepared.append(self._prepare_file(files[-1], label))
            with self.lock:
                old = list(self.shapes)
                self.shapes, self._meshes = [], {}
                self.compatible, self._morphset, self._blender = None, None, None
                self._drop_compatible_folder()
                self.ui, self.correspondence = ui, corr
                self._commit(prepared, files)
            for s in old:
                if "ext" in s:
                    _remove(self.dir / "shapes" / f"{s['id']}{s['ext']}")
        finally:
            for f in files:
                if f is not None:
                    self.discard(f)


def _remove(path: Path) -> None:
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    except FileNotFoundError:
        pass
    except OSError as exc:
        log(f"{path}: cannot be removed ({exc.strerror or exc})")
