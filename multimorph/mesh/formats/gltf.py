"""glTF 2.0: `.gltf` (JSON, buffers in files next to it or in data: URIs) and `.glb` (binary).

Reading takes every mesh primitive of mode TRIANGLES, TRIANGLE_STRIP or TRIANGLE_FAN reachable from
the default scene (or, without scenes, from every root node), applies the node transforms (matrix or
TRS, through the hierarchy) and merges all into one mesh. Primitives of one node that share a
POSITION accessor share their vertices; everything else is concatenated. A transform with a negative
determinant mirrors, so its triangles are flipped to stay counter-clockwise seen from outside.

Buffers are read only from data: URIs, the GLB binary chunk, or files inside the folder of the
.gltf: absolute paths, "..", and URL schemes are refused, as is any access outside a buffer.

The writer emits one file: GLB for `.glb`, or JSON with the buffer as a base64 data: URI for `.gltf`;
POSITION is float32 (with min/max), indices uint32. Given corner normals, a float32 NORMAL
attribute too; glTF has one normal per vertex, so vertices are split where their corners' normals
differ, and the file reads back with those extra, coincident vertices (NORMAL is not read).
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ...errors import MeshFormatError
from ..normals import split_vertices
from .polygons import fan_triangulate, strip_triangles

EXTENSIONS = (".gltf", ".glb")  # registered with their writers in formats/__init__.py
NORMALS = "per vertex"  # see formats/__init__.py

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_COMPONENTS = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
_COMPRESSION = ("KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression")


class _Doc:
    """The JSON document and its buffers, with checked access for hostile input."""

    def __init__(self, path: Path, doc, binary_chunk: bytes | None):
        self.path, self.doc, self.bin = path, doc, binary_chunk
        self.buffers: dict[int, bytes] = {}
        if not isinstance(doc, dict):
            self.fail("the JSON document is not an object")
        version = str(self.get(doc, "asset", "asset", dict).get("version", ""))
        if not version.startswith("2."):
            self.fail(f"glTF version '{version}' is not supported (only 2.x)")
        required = doc.get("extensionsRequired", [])
        compressed = [e for e in _COMPRESSION if isinstance(required, list) and e in required]
        if compressed:  # the accessors hold no plain data: reading them would give wrong geometry
            self.fail(f"the file requires the {compressed[0]} extension, which is not supported; "
                      "export it without mesh compression")

    def fail(self, message):
        raise MeshFormatError(f"{self.path}: {message}")

    def get(self, obj, key, where, kind, default=None):
        """obj[key] checked to be of `kind`; ints must be >= 0."""
        if key not in obj:
            if default is None:
                self.fail(f"{where} has no '{key}'")
            return default
        value = obj[key]
        ok = isinstance(value, kind) and not isinstance(value, bool)
        if ok and kind is int and value < 0:
            ok = False
        if not ok:
            self.fail(f"{where}: '{key}' is {json.dumps(value)[:40]}, not a valid {kind.__name__}")
        return value

    def item(self, table, index, where):
        items = self.doc.get(table)
        if not isinstance(items, list) or not isinstance(index, int) or not 0 <= index < len(items):
            self.fail(f"{where} refers to {table}[{str(index)[:20]}], which does not exist")
        if not isinstance(items[index], dict):
            self.fail(f"{table}[{index}] is not an object")
        return items[index]

    def buffer(self, index: int) -> bytes:
        if index in self.buffers:
            return self.buffers[index]
        where = f"buffers[{index}]"
        buf = self.item("buffers", index, "a bufferView")
        length = self.get(buf, "byteLength", where, int)
        uri = buf.get("uri")
        if uri is None:
            if index != 0 or self.bin is None:
                self.fail(f"{where} has no 'uri' and the file has no GLB binary chunk")
            data = self.bin
        elif not isinstance(uri, str):
            self.fail(f"{where}: 'uri' is not a string")
        elif uri.startswith("data:"):
            head, sep, payload = uri.partition(",")
            if not sep or not head.endswith(";base64"):
                self.fail(f"{where}: a data: URI must be base64 encoded ('data:...;base64,...')")
            try:
                data = base64.b64decode(payload, validate=True)
            except (binascii.Error, ValueError):
                self.fail(f"{where}: the base64 data of its data: URI is corrupt")
        else:
            data = self._external(uri, where)
        if len(data) < length:
            self.fail(f"{where} is truncated: it declares {length} bytes but holds {len(data)}")
        self.buffers[index] = data
        return data

    def _external(self, uri: str, where: str) -> bytes:
        name = unquote(uri)
        parts = name.replace("\\", "/").split("/")
        scheme = ":" in parts[0]  # http:, file:, C:
        if scheme or name.startswith(("/", "\\")) or ".." in parts or "\0" in name:
            self.fail(
                f"{where}: buffer URI '{uri[:80]}' points outside the folder of the file; only files beside "
                "it (or data: URIs) are read"
            )
        folder = self.path.parent.resolve()
        target = (folder / name).resolve()
        if not target.is_relative_to(folder):  # e.g. through a symbolic link
            self.fail(f"{where}: buffer file '{uri[:80]}' resolves outside the folder of the file")
        if not target.is_file():
            self.fail(f"{where}: buffer file '{name}' is missing (expected at {target})")
        return target.read_bytes()

    def accessor(self, index, where: str, types: tuple[str, ...]) -> np.ndarray:
        """Accessor `index` as an array (count, width), sparse substitution and normalization applied;
        possibly a read-only view into its buffer."""
        acc = self.item("accessors", index, where)
        where = f"accessors[{index}]"
        ctype = self.get(acc, "componentType", where, int)
        if ctype not in _COMPONENTS:
            self.fail(f"{where}: unknown componentType {ctype}")
        kind = self.get(acc, "type", where, str)
        if kind not in types:
            self.fail(f"{where}: type is '{kind}' but {' or '.join(types)} is needed here")
        count = self.get(acc, "count", where, int)
        width = _WIDTH[kind]
        dtype = np.dtype(_COMPONENTS[ctype])
        if "bufferView" in acc:
            out = self._view(acc.get("bufferView"), self.get(acc, "byteOffset", where, int, 0), count, width, dtype, where)
        else:
            out = np.zeros((count, width), dtype=dtype)
        if "sparse" in acc:
            out = self._sparse(acc["sparse"], out, width, dtype, where)
        if acc.get("normalized") is True and dtype.kind in "iu":
            # glTF normalization: unsigned c / max, signed max(c / max, -1)
            out = np.maximum(out / float(np.iinfo(dtype).max), -1.0)
        return out

    def _view(self, bv_index, offset, count, width, dtype, where):
        bv = self.item("bufferViews", bv_index, where)
        bvw = f"bufferViews[{bv_index}]"
        data = self.buffer(self.get(bv, "buffer", bvw, int))
        start = self.get(bv, "byteOffset", bvw, int, 0)
        length = self.get(bv, "byteLength", bvw, int)
        if start + length > len(data):
            self.fail(f"{bvw}: bytes {start}..{start + length} lie outside its buffer of {len(data)} bytes")
        size = width * dtype.itemsize
        stride = self.get(bv, "byteStride", bvw, int, 0) or size
        if stride < size:
            self.fail(f"{bvw}: byteStride {stride} is smaller than the {size}-byte elements of {where}")
        if count and offset + stride * (count - 1) + size > length:
            self.fail(
                f"{where}: {count} elements from byteOffset {offset} (stride {stride}) run past the "
                f"{length} bytes of {bvw}"
            )
        if count == 0:
            return np.empty((0, width), dtype=dtype)
        # a view into the buffer; callers convert it (one copy) before the buffer goes
        return np.ndarray((count, width), dtype, data, start + offset, (stride, dtype.itemsize))

    def _sparse(self, sparse, out, width, dtype, where):
        if not isinstance(sparse, dict):
            self.fail(f"{where}: 'sparse' is not an object")
        n = self.get(sparse, "count", f"{where}.sparse", int)
        ind = self.get(sparse, "indices", f"{where}.sparse", dict)
        val = self.get(sparse, "values", f"{where}.sparse", dict)
        ictype = self.get(ind, "componentType", f"{where}.sparse.indices", int)
        if ictype not in (5121, 5123, 5125):
            self.fail(f"{where}: sparse indices must be unsigned integers")
        idx = self._view(
            self.get(ind, "bufferView", f"{where}.sparse.indices", int), self.get(ind, "byteOffset", where, int, 0),
            n, 1, np.dtype(_COMPONENTS[ictype]), f"{where}.sparse.indices",
        ).ravel()
        values = self._view(
            self.get(val, "bufferView", f"{where}.sparse.values", int), self.get(val, "byteOffset", where, int, 0),
            n, width, dtype, f"{where}.sparse.values",
        )
        if n and int(idx.max()) >= len(out):
            self.fail(f"{where}: a sparse index is beyond its {len(out)} elements")
        out = out.copy()
        out[idx.astype(np.int64)] = values
        return out


def _load(path: Path):
    data = path.read_bytes()
    binary = None
    if data[:4] == _GLB_MAGIC:
        if len(data) < 20:
            raise MeshFormatError(f"{path}: truncated GLB header")
        _, version, length = struct.unpack_from("<4sII", data)
        if version != 2:
            raise MeshFormatError(f"{path}: GLB version {version} is not supported (only 2)")
        if length > len(data):
            raise MeshFormatError(f"{path}: truncated GLB file: the header declares {length} bytes, the file has {len(data)}")
        pos, chunks = 12, []
        while pos + 8 <= length:
            size, kind = struct.unpack_from("<II", data, pos)
            if pos + 8 + size > length:
                raise MeshFormatError(f"{path}: truncated GLB file: a chunk of {size} bytes runs past the end")
            chunks.append((kind, data[pos + 8 : pos + 8 + size]))
            pos += 8 + size  # chunk lengths include their padding
        if not chunks or chunks[0][0] != _CHUNK_JSON:
            raise MeshFormatError(f"{path}: GLB file does not start with a JSON chunk")
        text = chunks[0][1]
        binary = next((c for k, c in chunks[1:] if k == _CHUNK_BIN), None)
    else:
        text = data
    try:
        doc = json.loads(text.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MeshFormatError(f"{path}: not valid glTF JSON ({exc})") from None
    except RecursionError:
        raise MeshFormatError(f"{path}: not valid glTF JSON (nested too deeply)") from None
    return _Doc(path, doc, binary)


def _node_matrix(d: _Doc, node, where) -> np.ndarray:
    if "matrix" in node:
        m = node["matrix"]
        if not (isinstance(m, list) and len(m) == 16 and all(isinstance(x, (int, float)) for x in m)):
            d.fail(f"{where}: 'matrix' must be 16 numbers")
        return np.array(m, dtype=np.float64).reshape(4, 4).T  # stored column-major
    M = np.eye(4)
    t = node.get("translation", [0, 0, 0])
    q = node.get("rotation", [0, 0, 0, 1])
    s = node.get("scale", [1, 1, 1])
    for key, value, k in (("translation", t, 3), ("rotation", q, 4), ("scale", s, 3)):
        if not (isinstance(value, list) and len(value) == k and all(isinstance(x, (int, float)) for x in value)):
            d.fail(f"{where}: '{key}' must be {k} numbers")
    x, y, z, w = np.array(q, dtype=np.float64) / (np.linalg.norm(q) or 1.0)
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    M[:3, :3] = R * np.asarray(s, dtype=np.float64)
    M[:3, 3] = t
    return M


def _roots(d: _Doc) -> list:
    doc = d.doc
    nodes = doc.get("nodes", [])
    if not isinstance(nodes, list):
        d.fail("'nodes' is not a list")
    scenes = doc.get("scenes")
    if scenes:
        index = doc.get("scene", 0)
        scene = d.item("scenes", index, "'scene'")
        roots = scene.get("nodes", [])
    else:  # no scene: every node that is nobody's child
        children = {c for n in nodes if isinstance(n, dict) for c in n.get("children", []) if isinstance(c, int)}
        roots = [i for i in range(len(nodes)) if i not in children]
    if not isinstance(roots, list):
        d.fail("the scene's 'nodes' is not a list")
    return roots


def _primitive(d: _Doc, prim, where):
    """(positions accessor index, positions (n, 3), triangles (m, 3)) of one primitive, or None."""
    if not isinstance(prim, dict):
        d.fail(f"{where} is not an object")
    mode = d.get(prim, "mode", where, int, _TRIANGLES)
    if mode not in (_TRIANGLES, _STRIP, _FAN):
        return None  # points and lines carry no surface
    attributes = d.get(prim, "attributes", where, dict)
    if "POSITION" not in attributes:
        d.fail(f"{where} has no POSITION attribute")
    pos_index = attributes["POSITION"]
    P = d.accessor(pos_index, f"{where}.attributes.POSITION", ("VEC3",)).astype(np.float64)
    if "indices" in prim:
        acc = d.item("accessors", prim["indices"], f"{where}.indices")
        if acc.get("componentType") not in (5121, 5123, 5125):
            d.fail(f"{where}: indices must be unsigned 8, 16 or 32-bit integers")
        view = d.accessor(prim["indices"], f"{where}.indices", ("SCALAR",))
        idx = np.empty(len(view), dtype=np.int64)
        idx[:] = view[:, 0]
        if len(idx) and int(idx.max()) >= len(P):
            d.fail(f"{where}: index {int(idx.max())} is beyond its {len(P)} vertices")
    else:
        idx = np.arange(len(P), dtype=np.int64)
    if mode == _TRIANGLES:
        if len(idx) % 3:
            d.fail(f"{where}: {len(idx)} indices is not a whole number of triangles")
        T = idx.reshape(-1, 3)
    elif mode == _STRIP:
        T = strip_triangles(idx)
    else:
        T = fan_triangulate(idx, [len(idx)])
        keep = (T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 0] != T[:, 2])
        T = T[keep]
    return pos_index, P, T


def read(path):
    # signalling-NaN bit patterns raise "invalid" in casts; validation reports such vertices
    with np.errstate(invalid="ignore", over="ignore"):
        return _read(Path(path))


def _read(path: Path):
    d = _load(path)
    meshes = d.doc.get("meshes", [])
    if not isinstance(meshes, list):
        d.fail("'meshes' is not a list")
    roots = _roots(d)

    Vs, Fs, count = [], [], 0
    shared = {}  # (node, POSITION accessor) -> vertex offset of its copy
    seen = set()
    stack = [(r, np.eye(4)) for r in reversed(roots)]
    while stack:
        index, parent = stack.pop()
        node = d.item("nodes", index, "the node hierarchy")
        if index in seen:
            d.fail(f"nodes[{index}] is reached twice: the node hierarchy must be a tree")
        seen.add(index)
        where = f"nodes[{index}]"
        M = parent @ _node_matrix(d, node, where)
        children = node.get("children", [])
        if not isinstance(children, list):
            d.fail(f"{where}: 'children' is not a list")
        stack.extend((c, M) for c in reversed(children))
        if "mesh" not in node:
            continue
        mesh = d.item("meshes", node["mesh"], where)
        prims = mesh.get("primitives", [])
        if not isinstance(prims, list):
            d.fail(f"meshes[{node['mesh']}]: 'primitives' is not a list")
        mirror = np.linalg.det(M[:3, :3]) < 0
        for k, prim in enumerate(prims):
            got = _primitive(d, prim, f"meshes[{node['mesh']}].primitives[{k}]")
            if got is None:
                continue
            pos_index, P, T = got
            key = (index, pos_index)
            if key not in shared:
                shared[key] = count
                Vs.append(P if np.array_equal(M, np.eye(4)) else P @ M[:3, :3].T + M[:3, 3])
                count += len(P)
            Fs.append((T[:, ::-1] if mirror else T) + shared[key])
    if not Fs:
        d.fail("no triangles found (no mesh primitive of mode TRIANGLES, TRIANGLE_STRIP or TRIANGLE_FAN in the scene)")
    return np.concatenate(Vs), np.concatenate(Fs)


def _pack(V, F, uri: str | None, normals=None):
    """The JSON document (dict) and binary buffer of one mesh; with corner normals (m, 3, 3) the
    vertices are split where their normals differ and carry a NORMAL attribute."""
    N = None
    if normals is not None:
        V, F, N, _ = split_vertices(V, F, normals)
        length = np.linalg.norm(N, axis=1, keepdims=True)
        # glTF requires unit normals; a corner with none (all its faces degenerate) gets +z
        N = np.where(length > 0, N / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    P = np.ascontiguousarray(V, dtype="<f4")
    I = np.ascontiguousarray(F, dtype="<u4")
    if len(F) and int(np.asarray(F).max()) > np.iinfo(np.uint32).max:
        raise MeshFormatError("mesh: too many vertices for 32-bit glTF indices")
    views = [P.tobytes(), I.tobytes()]
    attributes = {"POSITION": 0}
    accessors = [
        {"bufferView": 0, "componentType": 5126, "count": len(P), "type": "VEC3",
         "min": P.min(axis=0).tolist(), "max": P.max(axis=0).tolist()},
        {"bufferView": 1, "componentType": 5125, "count": I.size, "type": "SCALAR"},
    ]
    targets = [34962, 34963]
    if N is not None:
        views.append(np.ascontiguousarray(N, dtype="<f4").tobytes())
        attributes["NORMAL"] = 2
        accessors.append({"bufferView": 2, "componentType": 5126, "count": len(N), "type": "VEC3"})
        targets.append(34962)
    offsets = np.cumsum([0] + [len(b) for b in views])  # every view's length is a multiple of 4
    blob = b"".join(views)
    buffer = {"byteLength": len(blob)}
    if uri is not None:
        buffer["uri"] = uri + base64.b64encode(blob).decode("ascii")
    doc = {
        "asset": {"version": "2.0", "generator": "multimorph"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": 1, "mode": _TRIANGLES}]}],
        "accessors": accessors,
        "bufferViews": [
            {"buffer": 0, "byteOffset": int(o), "byteLength": len(b), "target": t}
            for o, b, t in zip(offsets, views, targets)
        ],
        "buffers": [buffer],
    }
    return doc, blob


def write(f, V, F, binary: bool, normals=None):
    """Write one mesh: GLB if `binary`, else glTF JSON with the buffer embedded as a data: URI.
    With corner normals (m, 3, 3) the vertices are split to carry them (see _pack)."""
    if not binary:
        doc, _ = _pack(V, F, "data:application/octet-stream;base64,", normals)
        f.write(json.dumps(doc, separators=(",", ":")).encode("utf-8"))
        return
    doc, blob = _pack(V, F, None, normals)
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)  # chunks are 4-byte aligned: JSON pads with spaces, BIN with zeros
    blob += b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    f.write(struct.pack("<4sII", _GLB_MAGIC, 2, total))
    f.write(struct.pack("<II", len(text), _CHUNK_JSON) + text)
    f.write(struct.pack("<II", len(blob), _CHUNK_BIN) + blob)
