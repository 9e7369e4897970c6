"""glTF 2.0 export of a morph set: the base mesh with morph targets, and the keyframed weights as
an animation. One file: `.glb` (binary) or `.gltf` (JSON with the buffer in a data: URI).

The base shape (shape 0) is the mesh; every other shape is a morph target with POSITION and
NORMAL deltas; the target names are in mesh.extras.targetNames (the convention Blender and
three.js read). glTF's morph formula is the `relative` blend, M = B + sum_i w_i (T_i - B), so an
animation is exact, with no sampling, whenever the blend's coefficients c (M = sum_i c_i T_i)
are an affine function of the weights that sums to 1: `relative`, `average` (constant weights
1/N), `weighted` when every key's weights have the same sum s (c = w / s), and `relative` with
the base weight when every key sums to 1. The keys become a sampler matching the interpolation:
LINEAR, STEP, or CUBICSPLINE for `smooth`, with the tangents of multimorph.animate's curve, which
is a cubic Hermite spline, so glTF players reproduce it exactly.

Anything else (`rigid`, `weighted` with a varying sum, ...) is baked: the blend is sampled at
the frame rate (at the keys for step interpolation) into one target per frame, and the
animation moves from each frame's target to the next (one-hot weights, LINEAR, or STEP).

Normals: glTF stores one normal per vertex, and crease-angle normals are per face corner, so
a vertex is split where its corners' normals differ in some input shape (corners that agree in
all of them share one glTF vertex). Baked frames average their corner normals over those groups.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

from ..errors import MultimorphError

MAX_BYTES = 2**31 - 1  # browsers and many loaders cannot allocate larger buffers
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = b"glTF", 0x4E4F534A, 0x004E4942
_FLOAT, _U16, _U32 = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_QUANTUM = 2.0**16  # normals that agree to 1/65536 count as one
_SAMPLERS = {"linear": "LINEAR", "step": "STEP", "smooth": "CUBICSPLINE"}


class _Buffer:
    """The binary buffer and the bufferViews / accessors pointing into it."""

    def __init__(self):
        self.chunks, self.size = [], 0
        self.views, self.accessors = [], []

    def add(self, array: np.ndarray, kind: str, component: int, target=None, bounds=False) -> int:
        data = np.ascontiguousarray(array)
        raw = data.tobytes()
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.chunks.append(raw)
        self.size += len(raw)
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        self.views.append(view)
        count = len(data) if data.ndim > 1 or kind == "SCALAR" else 1
        acc = {"bufferView": len(self.views) - 1, "componentType": component, "count": int(count), "type": kind}
        if bounds:
            flat = data.reshape(int(count), -1)
            # min and max exactly as stored (float32 values print exactly as float64)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def bytes(self) -> bytes:
        return b"".join(self.chunks)


def _unit(N: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rows of N (k, 3) normalized; zero rows (degenerate faces) take the rows of fallback."""
    length = np.linalg.norm(N, axis=1, keepdims=True)
    return np.where(length > 1e-30, N / np.where(length > 1e-30, length, 1.0), fallback)


def split_vertices(F: np.ndarray, corner_normals: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """glTF vertices for faces F (m, 3) whose corners have normals corner_normals[s] (m, 3, 3) in
    every shape s: corners of one vertex share a glTF vertex iff their normals agree in all
    shapes. Returns source (G,) the mesh vertex of each glTF vertex, first (G,) one corner of it
    (index into the 3m corners), and faces (m, 3) over the G glTF vertices."""
    cols = [F.reshape(-1, 1)]
    for N in corner_normals:
        cols.append(np.rint(np.asarray(N).reshape(-1, 3) * _QUANTUM).astype(np.int64))
    key = np.ascontiguousarray(np.concatenate(cols, axis=1))
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return F.reshape(-1)[first], first, inverse.reshape(F.shape).astype(np.int64)


def _group_normals(N: np.ndarray, inverse: np.ndarray, G: int) -> np.ndarray:
    """(G, 3) mean over each glTF vertex's corners of corner normals N (m, 3, 3), unnormalized."""
    idx = inverse.reshape(-1)
    flat = N.reshape(-1, 3)
    return np.stack([np.bincount(idx, weights=flat[:, j], minlength=G) for j in range(3)], axis=1)


def _coefficients(weights: np.ndarray, method: str, use_base_weight: bool) -> np.ndarray:
    from ..blend.methods import linear_coefficients

    return np.stack([linear_coefficients(w, method, use_base_weight) for w in weights])


def _exact_weights(keys, method: str, use_base_weight: bool):
    """(values (K, N-1), tangents (K, N-1)) of the target weights when glTF's formula reproduces
    the blend of `method` exactly along the whole animation, else None (bake it)."""
    W = keys.weights
    if method == "rigid":
        return None
    C = _coefficients(W, method, use_base_weight)
    if np.abs(C.sum(axis=1) - 1.0).max() > 1e-9:
        return None  # use_base_weight with sums other than 1: M has a (sum - 1) B term
    m = keys.tangents()
    if method == "average":
        return C[:, 1:], np.zeros_like(m[:, 1:])
    if method == "weighted":
        s = W.sum(axis=1)
        if np.abs(s - s[0]).max() > 1e-12 * max(1.0, abs(float(s[0]))):
            return None  # c = w / sum(w) is not affine in w along the animation
        return C[:, 1:], m[:, 1:] / s[0]
    return C[:, 1:], m[:, 1:]  # relative: c_i = w_i for i >= 1 (c_0 = 1 - the rest, or w_0)


def export_gltf(
    path,
    morphset,
    keys=None,
    *,
    method: str = "relative",
    use_base_weight: bool = False,
    fps: float = 30.0,
    crease: float = 30.0,
    blend=None,
    progress=None,
) -> dict:
    """Write morphset (MorphSet; shape 0 the base) to path (.glb or .gltf) with one morph target
    per other shape, and with keys (Keyframes, optional) an animation of the weights; methods
    glTF cannot express exactly are baked at fps frames per second (see the module docstring).
    blend: a function weights (N,) -> V (n, 3) for baking, by default multimorph.blend's.
    progress: None, True (tqdm) or callable(done, total) over baked frames. Returns a summary."""
    from ..animate.keyframes import check_frame_rate
    from ..animate.play import blender, check_keys
    from ..mesh.io import atomic_open
    from ..mesh.normals import CreaseNormals
    from ..render.video import _Progress

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".glb", ".gltf"):
        raise MultimorphError(f"{path}: glTF files end in .glb or .gltf")
    check_frame_rate(fps, path)  # unused where nothing is baked, but told
    P, F, names = morphset.P, morphset.F, list(morphset.names)
    N = len(P)
    B = P[0]
    if keys is not None:
        check_keys(keys, morphset, str(path))
    exact = None if keys is None else _exact_weights(keys, method, use_base_weight)
    baked = keys is not None and exact is None and N > 1

    crease_normals = CreaseNormals(F, crease)  # set up once for all shapes and frames
    normals = [crease_normals(V).astype(np.float64) for V in P]  # (m, 3, 3) each
    source, first, faces = split_vertices(F, normals)
    G = len(source)
    base_n = _unit(normals[0].reshape(-1, 3)[first], np.array([0.0, 0.0, 1.0]))

    if baked:
        times = keys.times if keys.interpolation == "step" else keys.frame_times(fps)
        n_targets = len(times)
    else:
        times = None if keys is None else keys.times
        n_targets = N - 1
    estimate = 4 * G * 6 * (n_targets + 1) + 12 * len(F)
    if estimate > MAX_BYTES:
        raise MultimorphError(
            f"{path}: the file would have about {estimate / 2**30:.1f} GiB ({n_targets} targets of {G} vertices), "
            f"more than the 2 GiB loaders accept; lower the frame rate (--fps) or use fewer vertices"
        )

    buf = _Buffer()
    index_type = _U16 if G <= 65535 else _U32  # 65535 itself is the primitive-restart value
    indices = buf.add(faces.reshape(-1).astype("<u2" if index_type == _U16 else "<u4"), "SCALAR", index_type,
                      _ELEMENT_ARRAY_BUFFER)
    position = buf.add(B[source].astype("<f4"), "VEC3", _FLOAT, _ARRAY_BUFFER, bounds=True)
    normal = buf.add(base_n.astype("<f4"), "VEC3", _FLOAT, _ARRAY_BUFFER)

    targets, target_names = [], []
    if baked:
        blend = blend or blender(morphset, method, use_base_weight)
        W = keys.at(times)
        bar = _Progress(progress, len(times), path.name)
        try:
            for i, (t, w) in enumerate(zip(times, W)):
                V = np.asarray(blend(w), dtype=np.float64)
                n = _unit(_group_normals(crease_normals(V).astype(np.float64), faces, G), base_n)
                dp = buf.add((V[source] - B[source]).astype("<f4"), "VEC3", _FLOAT, _ARRAY_BUFFER, bounds=True)
                dn = buf.add((n - base_n).astype("<f4"), "VEC3", _FLOAT, _ARRAY_BUFFER)
                targets.append({"POSITION": dp, "NORMAL": dn})
                target_names.append(f"frame {i:05d} ({t:.4f} s)")
                bar.step()
        finally:
            bar.close()
        values = np.eye(len(times))
        tangents = None
        interpolation = "STEP" if keys.interpolation == "step" else "LINEAR"
    else:
        for i in range(1, N):
            n = _unit(normals[i].reshape(-1, 3)[first], base_n)
            dp = buf.add((P[i][source] - B[source]).astype("<f4"), "VEC3", _FLOAT, _ARRAY_BUFFER, bounds=True)
            dn = buf.add((n - base_n).astype("<f4"), "VEC3", _FLOAT, _ARRAY_BUFFER)
            targets.append({"POSITION": dp, "NORMAL": dn})
            target_names.append(names[i])
        if exact is not None:
            values, tangents = exact
            interpolation = _SAMPLERS[keys.interpolation]
        else:
            values = tangents = interpolation = None

    primitive = {"attributes": {"POSITION": position, "NORMAL": normal}, "indices": indices, "mode": 4, "material": 0}
    mesh = {"name": "multimorph", "primitives": [primitive]}
    doc = {
        "asset": {"version": "2.0", "generator": "multimorph"},
        "scene": 0,
        "scenes": [{"name": "multimorph", "nodes": [0]}],
        "nodes": [{"name": "multimorph", "mesh": 0}],
        "meshes": [mesh],
        "materials": [{
            "name": "multimorph",
            "pbrMetallicRoughness": {"baseColorFactor": [0.72, 0.74, 0.78, 1.0], "metallicFactor": 0.0,
                                     "roughnessFactor": 0.6},
        }],
    }
    offset = 0.0
    summary_anim = None
    if targets:
        primitive["targets"] = targets
        mesh["extras"] = {"targetNames": target_names}
        mesh["weights"] = [0.0] * len(targets) if values is None else [float(x) for x in values[0]]
    if targets and values is not None:
        t = np.asarray(times, dtype=np.float64)
        if t[0] < 0:
            offset = -float(t[0])  # glTF times start at 0 or later
            t = t + offset
        t32 = t.astype("<f4")
        if np.any(np.diff(t32) <= 0):
            raise MultimorphError(f"{path}: two keys are too close in time to be told apart in glTF (float32 seconds)")
        if interpolation == "CUBICSPLINE":  # per key: in-tangents, values, out-tangents
            out = np.stack([tangents, values, tangents], axis=1).reshape(-1)
        else:
            out = np.asarray(values).reshape(-1)
        inp = buf.add(t32, "SCALAR", _FLOAT, bounds=True)
        outp = buf.add(out.astype("<f4"), "SCALAR", _FLOAT)
        doc["animations"] = [{
            "name": "weights",
            "samplers": [{"input": inp, "output": outp, "interpolation": interpolation}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
        }]
        summary_anim = {"interpolation": interpolation, "keys": int(len(t)), "seconds": float(t[-1] - t[0]),
                        "time_offset": offset}
    doc["asset"]["extras"] = {"multimorph": {
        "shapes": names, "base": names[0], "method": method, "use_base_weight": bool(use_base_weight),
        "baked": bool(baked), "time_offset": offset,
    }}
    binary = buf.bytes()
    doc["accessors"], doc["bufferViews"] = buf.accessors, buf.views
    doc["buffers"] = [{"byteLength": len(binary)}]
    if suffix == ".gltf":
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(binary).decode("ascii")
        data = (json.dumps(doc, separators=(",", ":")) + "\n").encode("utf-8")
    else:
        text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
        text += b" " * ((-len(text)) % 4)
        binary += b"\0" * ((-len(binary)) % 4)
        total = 12 + 8 + len(text) + 8 + len(binary)
        data = b"".join([
            struct.pack("<4sII", _GLB_MAGIC, 2, total),
            struct.pack("<II", len(text), _JSON_CHUNK), text,
            struct.pack("<II", len(binary), _BIN_CHUNK), binary,
        ])
    try:
        with atomic_open(path) as f:
            f.write(data)
    except OSError as exc:
        raise MultimorphError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    return {
        "output": str(path),
        "format": suffix[1:],
        "vertices": int(G),
        "faces": int(len(F)),
        "targets": len(targets),
        "target_names": target_names,
        "baked": bool(baked),
        "method": method,
        "animation": summary_anim,
        "bytes": len(data),
    }
