"""Normals written to mesh files: `multimorph.write(..., normals=)` and `multimorph blend -o`.

The files are parsed here directly (and, where it reads the format, by trimesh), not by the
package's readers, so that what a file holds is checked independently of the code that wrote it."""

import re

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import multimorph
from multimorph.blend import blend_command
from multimorph.correspond.morphset import MorphSet
from multimorph.errors import MeshFormatError
from multimorph.mesh.formats import FORMATS
from multimorph.mesh.normals import corner_normals
from multimorph.samples import make
from test_export_gltf import load as load_gltf
from test_export_gltf import validate

NORMAL_FORMATS = [".obj", ".ply", ".wrl", ".glb", ".gltf"]


# --- independent parsers: (V (n, 3), F (m, 3), corner normals (m, 3, 3)) -----------------------


def parse_obj(path):
    V, VN, F, FN = [], [], [], []
    for line in path.read_text().splitlines():
        w = line.split()
        if not w:
            continue
        if w[0] == "v":
            V.append([float(x) for x in w[1:4]])
        elif w[0] == "vn":
            VN.append([float(x) for x in w[1:4]])
        elif w[0] == "f":
            corners = [c.split("/") for c in w[1:]]
            assert len(corners) == 3 and all(len(c) == 3 and c[1] == "" for c in corners)  # v//vn
            F.append([int(c[0]) - 1 for c in corners])
            FN.append([int(c[2]) - 1 for c in corners])
    V, VN, F, FN = np.array(V), np.array(VN), np.array(F), np.array(FN)
    return V, F, VN[FN], FN


def parse_ply(path):
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    assert header[1] == "format binary_little_endian 1.0"
    n = int(next(h for h in header if h.startswith("element vertex")).split()[2])
    m = int(next(h for h in header if h.startswith("element face")).split()[2])
    props = [h.split()[2] for h in header if h.startswith("property double")]
    assert props == ["x", "y", "z", "nx", "ny", "nz"]
    rows = np.frombuffer(data, "<f8", n * 6, end).reshape(n, 6)
    faces = np.frombuffer(data, [("k", "u1"), ("v", "<i4", (3,))], m, end + 48 * n)
    assert (faces["k"] == 3).all() and len(data) == end + 48 * n + 13 * m
    F = faces["v"].astype(np.int64)
    return rows[:, :3], F, rows[:, 3:][F]


def _numbers(text, field):
    body = re.search(field + r"\s*\[([^\]]*)\]", text)[1]
    return np.array([float(x) for x in body.replace(",", " ").split()])


def parse_wrl(path):
    text = path.read_text()
    assert "normalPerVertex TRUE" in text
    V = _numbers(text, "point").reshape(-1, 3)
    N = _numbers(text, "vector").reshape(-1, 3)
    ci = _numbers(text, "coordIndex").astype(int).reshape(-1, 4)
    ni = _numbers(text, "normalIndex").astype(int).reshape(-1, 4)
    assert (ci[:, 3] == -1).all() and (ni[:, 3] == -1).all()
    return V, ci[:, :3], N[ni[:, :3]], ni[:, :3]


def parse_gltf(path):
    doc, accessor = load_gltf(path)
    prim = doc["meshes"][0]["primitives"][0]
    V = accessor(prim["attributes"]["POSITION"]).astype(np.float64)
    N = accessor(prim["attributes"]["NORMAL"]).astype(np.float64)
    F = accessor(prim["indices"]).astype(np.int64).reshape(-1, 3)
    return V, F, N[F]


def parse(path):
    """(V, F, corner normals (m, 3, 3)) as stored in the file."""
    return {".obj": parse_obj, ".ply": parse_ply, ".wrl": parse_wrl, ".glb": parse_gltf,
            ".gltf": parse_gltf}[path.suffix](path)[:3]


def unit_cross(V, F):
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return c / np.linalg.norm(c, axis=1, keepdims=True)


def faces_around(F, n):
    """For each vertex, the faces that use it."""
    out = [[] for _ in range(n)]
    for f, tri in enumerate(F):
        for v in tri:
            out[v].append(f)
    return out


# --- blended shapes ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def boxes():
    """A cube and the same cube stretched along x: blends of them are boxes."""
    V, F = make("cube", resolution=8)
    return MorphSet(["cube", "long"], F, np.stack([V, V * [2.0, 1.0, 1.0]]))


@pytest.fixture(scope="module")
def spheres():
    V, F = make("sphere", resolution=24)
    return MorphSet(["small", "large"], F, np.stack([V, 2.0 * V]))


@pytest.mark.parametrize("ext", NORMAL_FORMATS)
def test_box_blend_is_written_with_exactly_the_six_face_normals(tmp_path, boxes, ext):
    path = tmp_path / f"box{ext}"
    result = blend_command(boxes, weights="0,0.5", output=path)  # crease 30°: the box's 90° edges stay sharp
    assert result.info["output"] == str(path) and result.info["crease_deg"] == 30.0
    V, F, N = parse(path)
    tol = 0 if ext in (".obj", ".ply", ".wrl") else 1e-6  # glTF stores float32 positions
    assert np.abs(V[F] - result.V[result.F]).max() <= tol
    face = unit_cross(result.V, result.F)
    axes = {tuple(s * row) for row in np.eye(3) for s in (1.0, -1.0)}
    assert {tuple(r) for r in face} == axes  # the box's faces point exactly along the axes
    assert np.array_equal(N, np.repeat(face[:, None], 3, axis=1))  # every corner: its face's normal
    assert {tuple(r) for r in N.reshape(-1, 3)} == axes
    if ext in (".obj", ".wrl"):
        assert len(V) == len(result.V)  # indexed normals leave the vertices as they are
    else:
        # one vertex per (vertex, face direction around it)
        around = faces_around(result.F, len(result.V))
        expect = sum(len({tuple(face[f]) for f in fs}) for fs in around)
        assert len(V) == expect > len(result.V)


@pytest.mark.parametrize("ext", NORMAL_FORMATS)
def test_sphere_blend_is_written_with_one_smooth_radial_normal_per_vertex(tmp_path, spheres, ext):
    path = tmp_path / f"sphere{ext}"
    result = blend_command(spheres, weights="0,0.5", output=path)
    V, F, N = parse(path)
    assert len(V) == len(result.V)  # nothing to split
    assert np.array_equal(F, result.F)
    # each vertex has one normal: all its corners carry the same vector
    per_vertex = np.zeros((len(V), 3))
    per_vertex[F.ravel()] = N.reshape(-1, 3)
    assert np.array_equal(per_vertex[F], N)
    radial = V / np.linalg.norm(V, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", per_vertex, radial)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0
    assert np.abs(np.linalg.norm(per_vertex, axis=1) - 1).max() < 1e-6


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
def test_gltf_with_normals_passes_the_validator(tmp_path, boxes, spheres, ext):
    for name, shapes in (("box", boxes), ("sphere", spheres)):
        path = tmp_path / f"{name}{ext}"
        blend_command(shapes, weights="0,0.3", output=path)
        issues = validate(path)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def test_gltf_corner_without_a_normal_gets_a_unit_one(tmp_path):
    """A vertex whose faces all have zero area has no normal; glTF still needs a unit vector."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 3, 3], [4, 4, 4], [5, 5, 5.0]])
    F = np.array([[0, 1, 2], [3, 4, 5]])
    N = corner_normals(V, F)
    assert np.array_equal(N[1], np.zeros((3, 3)))
    path = tmp_path / "m.glb"
    multimorph.write(path, V, F, normals=N)
    _, _, got = parse(path)
    assert np.array_equal(got[0], np.tile([0, 0, 1.0], (3, 1))) and np.array_equal(got[1], np.tile([0, 0, 1.0], (3, 1)))
    issues = validate(path)["issues"]
    assert issues["numErrors"] == 0, issues["messages"]


# --- any corner normals, read back corner by corner --------------------------------------------


def random_corner_normals(F, rng, sharing):
    """Unit normals (m, 3, 3); with `sharing`, corners of one vertex often share one."""
    N = rng.normal(size=(len(F), 3, 3))
    if sharing:
        per_vertex = rng.normal(size=(int(F.max()) + 1, 3))
        shared = rng.random(F.shape) < 0.6
        N[shared] = per_vertex[F][shared]
    return N / np.linalg.norm(N, axis=2, keepdims=True)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), sharing=st.booleans(), ext=st.sampled_from(NORMAL_FORMATS))
def test_any_corner_normals_read_back_at_their_corners(tmp_path_factory, seed, sharing, ext):
    rng = np.random.default_rng(seed)
    V, F = make("cube", resolution=8)
    V = V + 0.1 * rng.normal(size=V.shape)
    F = F[rng.permutation(len(F))]
    NC = random_corner_normals(F, rng, sharing)
    path = tmp_path_factory.mktemp("n") / f"m{ext}"
    multimorph.write(path, V, F, normals=NC)
    V2, F2, N2 = parse(path)
    exact = ext in (".obj", ".ply", ".wrl")
    assert np.abs(V2[F2] - V[F]).max() <= (0 if exact else 1e-6)
    assert np.abs(N2 - NC).max() <= (0 if exact else 1e-6)
    # a vertex is split exactly as often as it has distinct normals, in every per-vertex format
    distinct = len({(v, tuple(n)) for v, n in zip(F.ravel(), NC.reshape(-1, 3))})
    assert len(V2) == (len(V) if ext in (".obj", ".wrl") else distinct)
    # and the package's own reader gets the same positions back
    V3, F3 = multimorph.read(path)
    assert np.array_equal(V3, V2) and np.array_equal(F3, F2)


@pytest.mark.parametrize("ext", [".obj", ".ply", ".glb"])
def test_trimesh_reads_the_normals_at_their_corners(tmp_path, ext):
    rng = np.random.default_rng(7)
    V, F = make("cube", resolution=8)
    NC = random_corner_normals(F, rng, sharing=True)
    path = tmp_path / f"m{ext}"
    multimorph.write(path, V, F, normals=NC)
    mesh = trimesh.load(path, process=False)  # (force="mesh" would drop the normals read)
    if isinstance(mesh, trimesh.Scene):
        (mesh,) = mesh.geometry.values()
    assert np.abs(mesh.vertices[mesh.faces] - V[F]).max() < 1e-6
    # random normals: trimesh would never compute these, so they come from the file
    assert np.abs(mesh.vertex_normals[mesh.faces] - NC).max() < 1e-6


def test_ascii_ply_with_normals_reads_back(tmp_path, boxes):
    """The reader skips normals in ASCII PLY as in binary (the writer writes binary only)."""
    V, F = boxes.P[1], boxes.F
    NC = corner_normals(V, F)
    binary = tmp_path / "b.ply"
    multimorph.write(binary, V, F, normals=NC)
    V2, F2, N2 = parse(binary)
    Nv = np.zeros_like(V2)
    Nv[F2.ravel()] = N2.reshape(-1, 3)
    rows = "".join("%r %r %r %r %r %r\n" % tuple(r) for r in np.hstack([V2, Nv]).tolist())
    faces = "".join("3 %d %d %d\n" % tuple(f) for f in F2.tolist())
    ascii_ = tmp_path / "a.ply"
    ascii_.write_text(
        f"ply\nformat ascii 1.0\nelement vertex {len(V2)}\nproperty double x\nproperty double y\n"
        "property double z\nproperty double nx\nproperty double ny\nproperty double nz\n"
        f"element face {len(F2)}\nproperty list uchar int vertex_indices\nend_header\n{rows}{faces}"
    )
    for path in (binary, ascii_):
        V3, F3 = multimorph.read(path)
        assert np.array_equal(V3, V2) and np.array_equal(F3, F2)


# --- formats without normals, and bad normals ----------------------------------------------------


@pytest.mark.parametrize("ext", [e for e, fmt in FORMATS.items() if fmt.normals is None])
def test_formats_without_normals_are_written_as_without(tmp_path, boxes, ext):
    V, F = boxes.P[1], boxes.F
    NC = corner_normals(V, F)
    multimorph.write(tmp_path / f"a{ext}", V, F)
    multimorph.write(tmp_path / f"b{ext}", V, F, normals=NC)
    assert (tmp_path / f"a{ext}").read_bytes() == (tmp_path / f"b{ext}").read_bytes()


def test_the_registry_names_the_formats_that_store_normals():
    stored = {ext: fmt.normals for ext, fmt in FORMATS.items() if fmt.normals}
    assert stored == {".obj": "indexed", ".wrl": "indexed", ".ply": "per vertex", ".glb": "per vertex",
                      ".gltf": "per vertex"}


@pytest.mark.parametrize("ext", NORMAL_FORMATS + [".off"])
def test_bad_normals_are_refused_and_nothing_is_written(tmp_path, boxes, ext):
    V, F = boxes.P[0], boxes.F
    path = tmp_path / f"m{ext}"
    with pytest.raises(MeshFormatError) as err:
        multimorph.write(path, V, F, normals=np.zeros((len(F), 3)))
    assert str(err.value) == (
        f"{path}: normals of shape ({len(F)}, 3) do not fit the {len(F)} faces; give one per face corner, ({len(F)}, 3, 3)"
    )
    N = np.ones((len(F), 3, 3))
    N[5, 1, 2] = np.nan
    with pytest.raises(MeshFormatError, match=r"m\.\w+: 1 corner normals are NaN or infinite"):
        multimorph.write(path, V, F, normals=N)
    assert list(tmp_path.iterdir()) == []


def test_blend_without_output_writes_nothing(tmp_path, boxes):
    result = blend_command(boxes, weights="0,1")
    assert "output" not in result.info and list(tmp_path.iterdir()) == []
    assert np.array_equal(result.V, boxes.P[1])


def test_the_obj_and_vrml_readers_keep_the_vertices(tmp_path, boxes):
    """`f v//vn` corners and a Normal node do not change what the readers return."""
    V, F = boxes.P[1], boxes.F
    NC = corner_normals(V, F)
    for ext in (".obj", ".wrl"):
        multimorph.write(tmp_path / f"m{ext}", V, F, normals=NC)
        V2, F2 = multimorph.read(tmp_path / f"m{ext}")
        assert np.array_equal(V2, V) and np.array_equal(F2, F)
