"""glTF export: the Khronos validator finds no error, and the file read back here (an independent
GLB/glTF parser and the spec's sampler formulas) gives the shapes and the weights over time."""

import base64
import json
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import MESHES
from multimorph import read
from multimorph.animate import Keyframes
from multimorph.correspond.morphset import MorphSet, load_morphset
from multimorph.errors import MultimorphError
from multimorph.export import export_gltf, split_vertices
from multimorph.render import face_normals

VALIDATOR = Path(__file__).resolve().parents[1] / "tools" / "gltf-validate"


@pytest.fixture(scope="module")
def lions():
    ms = load_morphset(MESHES / "blendsets" / "sumner-lion-poses")
    return MorphSet(ms.names[:4], ms.F, ms.P[:4])


def validate(path):
    """The Khronos glTF validator's report on path (node + the gltf-validator npm package)."""
    assert (VALIDATOR / "node_modules" / "gltf-validator").is_dir(), (
        f"the validator is not installed: run `npm ci --prefix {VALIDATOR}`"
    )
    run = subprocess.run(["node", str(VALIDATOR / "validate.js"), str(path)], capture_output=True, text=True, timeout=120)
    assert run.returncode in (0, 1), run.stderr
    return json.loads(run.stdout)


# --- an independent reader ---------------------------------------------------------------------

_DTYPES = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5121: "u1"}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}


def load(path):
    data = Path(path).read_bytes()
    if data[:4] == b"glTF":
        magic, version, total = struct.unpack_from("<4sII", data)
        assert version == 2 and total == len(data)
        jlen, jtype = struct.unpack_from("<II", data, 12)
        assert jtype == 0x4E4F534A
        doc = json.loads(data[20 : 20 + jlen])
        blen, btype = struct.unpack_from("<II", data, 20 + jlen)
        assert btype == 0x004E4942
        binary = data[28 + jlen : 28 + jlen + blen]
    else:
        doc = json.loads(data)
        uri = doc["buffers"][0]["uri"]
        assert uri.startswith("data:application/octet-stream;base64,")
        binary = base64.b64decode(uri.split(",", 1)[1])

    def accessor(i):
        a = doc["accessors"][i]
        v = doc["bufferViews"][a["bufferView"]]
        start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
        k = _WIDTH[a["type"]]
        arr = np.frombuffer(binary, dtype=_DTYPES[a["componentType"]], count=a["count"] * k, offset=start)
        return arr.reshape(a["count"], k) if k > 1 else arr

    return doc, accessor


def sample(doc, accessor, t):
    """The weights (T, targets) at times t as a glTF player computes them (spec, Appendix C)."""
    anim = doc["animations"][0]
    s = anim["samplers"][anim["channels"][0]["sampler"]]
    times = accessor(s["input"]).astype(np.float64)
    out = accessor(s["output"]).astype(np.float64)
    n = len(doc["meshes"][0]["primitives"][0]["targets"])
    K = len(times)
    if s["interpolation"] == "CUBICSPLINE":
        out = out.reshape(K, 3, n)
        a, v, b = out[:, 0], out[:, 1], out[:, 2]
    else:
        v = out.reshape(K, n)
    res = []
    for x in np.atleast_1d(t):
        if x <= times[0]:
            res.append(v[0])
            continue
        if x >= times[-1]:
            res.append(v[-1])
            continue
        k = int(np.searchsorted(times, x, side="right") - 1)
        td = times[k + 1] - times[k]
        u = (x - times[k]) / td
        if s["interpolation"] == "STEP":
            res.append(v[k])
        elif s["interpolation"] == "LINEAR":
            res.append((1 - u) * v[k] + u * v[k + 1])
        else:
            res.append((2 * u**3 - 3 * u**2 + 1) * v[k] + td * (u**3 - 2 * u**2 + u) * b[k]
                       + (-2 * u**3 + 3 * u**2) * v[k + 1] + td * (u**3 - u**2) * a[k + 1])
    return np.array(res)


def geometry(doc, accessor):
    prim = doc["meshes"][0]["primitives"][0]
    base = accessor(prim["attributes"]["POSITION"]).astype(np.float64)
    deltas = np.stack([accessor(t["POSITION"]) for t in prim.get("targets", [])]).astype(np.float64) \
        if prim.get("targets") else np.zeros((0,) + base.shape)
    faces = accessor(prim["indices"]).astype(np.int64).reshape(-1, 3)
    return base, deltas, faces


def relative(P, w):
    return P[0] + np.tensordot(w[1:], P[1:] - P[0], axes=1)


# --- tests -------------------------------------------------------------------------------------

KEYS = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0.3, 0.7, 0], [0.2, 0, 0, 0.8], [1, 0, 0, 0]]
TIMES = [0.0, 0.8, 1.5, 2.5, 3.0]
# monotone ramps: the smooth curve keeps its speed through the middle keys (tangents not 0)
RAMPS = [[1, 0, 1, 0.2], [0.4, 0.3, 0.6, 0.2], [0.1, 0.6, 0.3, 0.2], [0, 1, 0, 0.2]]
RAMP_TIMES = [0.0, 1.0, 2.0, 3.5]


@pytest.mark.parametrize(
    "interpolation, ext, times, weights",
    [("linear", ".glb", TIMES, KEYS), ("step", ".gltf", TIMES, KEYS), ("smooth", ".glb", TIMES, KEYS),
     ("smooth", ".gltf", RAMP_TIMES, RAMPS)],
)
def test_relative_animation_validates_and_round_trips(lions, tmp_path, interpolation, ext, times, weights):
    keys = Keyframes(times, weights, interpolation)
    out = tmp_path / f"lion{ext}"
    summary = export_gltf(out, lions, keys)
    assert not summary["baked"] and summary["targets"] == 3
    report = validate(out)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]

    doc, accessor = load(out)
    mesh = doc["meshes"][0]
    assert mesh["extras"]["targetNames"] == lions.names[1:]
    assert doc["animations"][0]["samplers"][0]["interpolation"] == {
        "linear": "LINEAR", "step": "STEP", "smooth": "CUBICSPLINE"}[interpolation]
    base, deltas, faces = geometry(doc, accessor)
    # every glTF vertex is a copy of one mesh vertex: find it, and the faces map back to F
    src = np.array([np.argmin(np.abs(lions.P[0] - p).sum(axis=1)) for p in base[:: max(1, len(base) // 300)]])
    assert np.abs(lions.P[0][src] - base[:: max(1, len(base) // 300)]).max() < 1e-6
    t = np.linspace(-0.5, 3.5, 57)
    w_gltf = sample(doc, accessor, t)
    w_keys = keys.at(t)
    assert np.abs(w_gltf - w_keys[:, 1:]).max() < 2e-6
    assert np.allclose(mesh["weights"], weights[0][1:])
    if weights is RAMPS:  # the CUBICSPLINE tangents are exercised: the curve does not stop at keys
        assert np.abs(keys.tangents()[1:-1]).min(axis=0)[:3].min() > 0.1
    # and positions: base + sum w deltas is the relative blend, vertex by vertex
    faces_src = read(out)[1]
    assert faces_src.shape == lions.F.shape
    for i in (5, 20, 41):
        V = base + np.tensordot(w_gltf[i], deltas, axes=1)
        expect = relative(lions.P, w_keys[i])
        # map glTF vertices to mesh vertices through the faces: corner by corner
        assert np.abs(V[faces] - expect[lions.F]).max() < 1e-5


def test_weighted_with_a_constant_sum_is_exact_and_average_is_constant(lions, tmp_path):
    W = 2 * np.array(KEYS, dtype=float)  # every key sums to 2
    keys = Keyframes(TIMES, W, "smooth")
    out = tmp_path / "weighted.glb"
    assert not export_gltf(out, lions, keys, method="weighted")["baked"]
    assert validate(out)["issues"]["numErrors"] == 0
    doc, accessor = load(out)
    t = np.linspace(0, 3, 31)
    assert np.abs(sample(doc, accessor, t) - keys.at(t)[:, 1:] / 2).max() < 2e-6

    out = tmp_path / "average.glb"
    assert not export_gltf(out, lions, keys, method="average")["baked"]
    doc, accessor = load(out)
    assert np.allclose(doc["meshes"][0]["weights"], [0.25] * 3)
    assert np.allclose(sample(doc, accessor, t), 0.25)
    base, deltas, faces = geometry(doc, accessor)
    V = base + np.tensordot(np.full(3, 0.25), deltas, axes=1)
    assert np.abs(V[faces] - lions.P.mean(axis=0)[lions.F]).max() < 1e-5


def test_other_blends_are_baked_at_the_frame_rate(lions, tmp_path):
    keys = Keyframes([0.0, 0.5, 1.0], [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 0, 1]], "linear")  # sums vary

    def weighted(w):
        return np.tensordot(w / w.sum(), lions.P, axes=1)

    def bent(w):  # not linear in w at all: the baker must sample, not interpolate keys
        return weighted(w) * (1 + 0.1 * np.sin(3 * w[1]))

    out = tmp_path / "baked.glb"
    summary = export_gltf(out, lions, keys, method="rigid", fps=6, blend=bent)
    assert summary["baked"] and summary["targets"] == 7
    report = validate(out)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    doc, accessor = load(out)
    base, deltas, faces = geometry(doc, accessor)
    frames = keys.frame_times(6)
    w_gltf = sample(doc, accessor, frames)
    assert np.allclose(w_gltf, np.eye(7), atol=1e-6)  # frame f is target f
    for f in (0, 2, 5, 6):
        V = base + np.tensordot(w_gltf[f], deltas, axes=1)
        assert np.abs(V[faces] - bent(keys.at(frames[f]))[lions.F]).max() < 1e-5
    # half way between two frames, glTF moves linearly from one to the next
    mid = sample(doc, accessor, [(frames[3] + frames[4]) / 2])[0]
    assert np.allclose(mid[[3, 4]], 0.5, atol=1e-6) and np.allclose(np.delete(mid, [3, 4]), 0, atol=1e-6)
    # weighted with a varying sum is baked by the default blender too
    summary = export_gltf(tmp_path / "w.glb", lions, keys, method="weighted", fps=2, blend=weighted)
    assert summary["baked"] and summary["targets"] == 3
    # relative with the base weight counted: exact when every key sums to 1, baked otherwise
    unit = Keyframes([0.0, 1.0], [[0.5, 0.5, 0, 0], [0.2, 0, 0, 0.8]])
    assert not export_gltf(tmp_path / "u.glb", lions, unit, use_base_weight=True)["baked"]
    doc, accessor = load(tmp_path / "u.glb")
    assert np.allclose(sample(doc, accessor, [0.5])[0], [0.25, 0, 0.4], atol=1e-6)  # w[1:] half way
    summary = export_gltf(tmp_path / "u2.glb", lions, keys, use_base_weight=True, fps=2,
                          blend=lambda w: np.tensordot(w, lions.P, axes=1))
    assert summary["baked"]
    # step keys bake at the keys, with a STEP sampler
    step = Keyframes([0.0, 0.5, 1.0], [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 0, 1]], "step")
    summary = export_gltf(tmp_path / "s.gltf", lions, step, method="weighted", blend=weighted)
    assert summary["targets"] == 3 and summary["animation"]["interpolation"] == "STEP"
    assert validate(tmp_path / "s.gltf")["issues"]["numErrors"] == 0


def test_without_keys_the_targets_are_the_shapes(lions, tmp_path):
    out = tmp_path / "static.gltf"
    summary = export_gltf(out, lions)
    assert summary["animation"] is None and summary["targets"] == 3
    report = validate(out)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0
    doc, accessor = load(out)
    assert "animations" not in doc and doc["meshes"][0]["weights"] == [0.0, 0.0, 0.0]
    base, deltas, faces = geometry(doc, accessor)
    for i in range(1, 4):
        assert np.abs((base + deltas[i - 1])[faces] - lions.P[i][lions.F]).max() < 1e-5
    normals = accessor(doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]).astype(float)
    assert np.abs(np.linalg.norm(normals, axis=1) - 1).max() < 1e-6


def test_negative_times_are_shifted_to_start_at_zero(lions, tmp_path):
    keys = Keyframes([-1.0, 1.0], [[1, 0, 0, 0], [0, 1, 0, 0]])
    summary = export_gltf(tmp_path / "n.glb", lions, keys)
    assert summary["animation"]["time_offset"] == 1.0
    doc, accessor = load(tmp_path / "n.glb")
    assert accessor(doc["animations"][0]["samplers"][0]["input"]).tolist() == [0.0, 2.0]
    assert validate(tmp_path / "n.glb")["issues"]["numErrors"] == 0


def test_vertices_split_only_where_normals_differ():
    # a cube: flat normals split each corner into one vertex per side (8 x 3 = 24), normals
    # shared by all corners of a vertex split nothing
    V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    F = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    flat = np.repeat(face_normals(V, F)[:, None], 3, axis=1)
    source, first, faces = split_vertices(F, [flat])
    assert len(source) == 24 and np.array_equal(source[faces], F)
    smooth = (V - 0.5)[F] / np.linalg.norm((V - 0.5)[F], axis=2, keepdims=True)
    source, _, faces = split_vertices(F, [smooth])
    assert len(source) == 8 and np.array_equal(source[faces], F)
    # a second shape whose normals differ splits where either shape does
    source, _, faces = split_vertices(F, [smooth, flat])
    assert len(source) == 24


def test_bad_requests_are_refused(lions, tmp_path):
    keys = Keyframes(TIMES, KEYS)
    with pytest.raises(MultimorphError, match="end in .glb or .gltf"):
        export_gltf(tmp_path / "a.fbx", lions, keys)
    with pytest.raises(MultimorphError, match="3 weights per key but 4 shapes"):
        export_gltf(tmp_path / "a.glb", lions, Keyframes([0, 1], [[1, 0, 0], [0, 1, 0]]))
    with pytest.raises(MultimorphError, match="at least two keys"):
        export_gltf(tmp_path / "a.glb", lions, Keyframes([0], [[1, 0, 0, 0]]))
    with pytest.raises(MultimorphError, match="does not exist"):
        export_gltf(tmp_path / "missing" / "a.glb", lions, keys)
    # a crease angle out of range and a frame rate that is no number were taken (the crease by the
    # normals' set-up, which did not check it; the rate where nothing is baked)
    with pytest.raises(MultimorphError, match="crease angle 200°: give an angle from 0 to 180"):
        export_gltf(tmp_path / "a.glb", lions, keys, crease=200)
    for fps in (float("nan"), 0.0, 1e6):
        with pytest.raises(MultimorphError, match="the frame rate must be above 0 and at most 1000"):
            export_gltf(tmp_path / "a.glb", lions, keys, fps=fps)
    assert list(tmp_path.iterdir()) == []
