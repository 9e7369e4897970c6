"""Landmarks: the JSON file (valid forms, every defect named with the file), and the warp that makes
landmarks coincide exactly on every map while keeping the maps fold-free."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from conftest import MESHES
from multimorph.correspond import align, landmarks
from multimorph.correspond.grids import check_sphere_mesh, icosphere, normalize
from multimorph.correspond.landmarks import (
    align_to_landmarks,
    farthest_points,
    landmark_targets,
    read_landmarks,
    warp_to_landmarks,
)
from multimorph.correspond.remesh import remesh
from multimorph.errors import MultimorphError
from multimorph.mesh.io import read
from multimorph.sphere.embed import embed
from multimorph.sphere.quality import solid_angles

LIONS = MESHES / "blendsets" / "sumner-lion-poses"
SPOT = MESHES / "genus0" / "spot.obj"


def det3(S, F):
    """Independent orientation: np.linalg.det of each face's 3x3 corner matrix."""
    return np.linalg.det(np.stack([S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]], axis=1))


def assert_fold_free(S, F):
    assert np.allclose(np.linalg.norm(S, axis=1), 1.0, atol=1e-12)
    assert int((det3(S, F) <= 0).sum()) == 0
    check_sphere_mesh(S, F, "map")  # what remeshing checks, after its own normalization
    check_sphere_mesh(normalize(S), F, "map")


# ---------------------------------------------------------------- the file


NAMES = ["in/cat.obj", "in/dog.ply"]
COUNTS = [100, 50]


def write(tmp_path, content, name="marks.json"):
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


@pytest.mark.parametrize(
    "doc",
    [
        {"landmarks": [[0, 99, 5], [49, 0, 7]]},
        [[0, 99, 5], [49, 0, 7]],
        {"landmarks": {"cat.obj": [0, 99, 5], "dog.ply": [49, 0, 7]}},
        {"landmarks": {"dog": [49, 0, 7], "in/cat.obj": [0, 99, 5]}},
    ],
)
def test_read_valid_files(tmp_path, doc):
    out = read_landmarks(write(tmp_path, json.dumps(doc)), NAMES, COUNTS)
    assert [x.tolist() for x in out] == [[0, 99, 5], [49, 0, 7]]
    assert all(x.dtype == np.int64 for x in out)


@pytest.mark.parametrize(
    "content,message",
    [
        ("{\"landmarks\": [[1, 2], [3]]}", "same number of landmarks"),
        ("{\"landmarks\": [[1, 2]]}", "given for 1 meshes, but there are 2"),
        ("{\"landmarks\": [[1, 100], [3, 4]]}", "vertex 100, but the mesh has 100 vertices"),
        ("{\"landmarks\": [[1, 2], [-1, 4]]}", "vertex -1"),
        ("{\"landmarks\": [[1, 1], [3, 4]]}", "lists vertex 1 more than once"),
        ("{\"landmarks\": [[1, 2.5], [3, 4]]}", "2.5, not a whole number"),
        ("{\"landmarks\": [[1, true], [3, 4]]}", "true, not a whole number"),
        ("{\"landmarks\": [[1, \"2\"], [3, 4]]}", "not a whole number"),
        ("{\"landmarks\": [[], []]}", "is empty"),
        ("{\"landmarks\": [3, 4]}", "must be a list of vertex indices"),
        ("{\"landmarks\": {\"cat.obj\": [1], \"cow.obj\": [2]}}", "\"cow.obj\" names none of the inputs"),
        ("{\"landmarks\": {\"cat.obj\": [1]}}", "no landmarks for in/dog.ply"),
        ("{\"landmarks\": {\"cat.obj\": [1], \"cat\": [2], \"dog\": [3]}}", "given landmarks twice"),
        ("{\"marks\": []}", "no \"landmarks\" entry"),
        ("{\"landmarks\": 7}", "must be a list with one list"),
        ("{\"landmarks\": [[1, 2], [3, 4]]", "not valid JSON (line 1"),
        ("", "is empty"),
        (b"\xff\xfe\x00[", "not UTF-8"),
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ],
)
def test_bad_files_name_the_file_and_the_defect(tmp_path, content, message):
    path = write(tmp_path, content)
    with pytest.raises(MultimorphError) as info:
        read_landmarks(path, NAMES, COUNTS)
    text = str(info.value)
    assert text.startswith(str(path) + ": ")
    assert message in text
    assert "\n" not in text


def test_a_key_that_names_two_inputs_is_refused(tmp_path):
    names = ["a/x.obj", "b/x.obj"]
    out = read_landmarks(write(tmp_path, json.dumps({"landmarks": {"b/x.obj": [2], "a/x.obj": [1]}})), names, COUNTS)
    assert [x.tolist() for x in out] == [[1], [2]]
    with pytest.raises(MultimorphError, match='"x.obj" names 2 inputs \\(a/x.obj, b/x.obj\\); key them by their paths'):
        read_landmarks(write(tmp_path, json.dumps({"landmarks": {"x.obj": [1], "b/x.obj": [2]}})), names, COUNTS)


def test_the_commands_match_keys_by_file_name(tmp_path, monkeypatch):
    """What a command's INPUT... reads: keys by file name ("spot.obj", as the format's example
    has them), by stem or by path as given; the shapes' names alone (stems) missed "spot.obj"."""
    import multimorph.correspond.compatible as compatible

    bunny = MESHES / "genus0" / "bunny.obj"
    seen = {}
    monkeypatch.setattr(compatible, "make_compatible", lambda meshes, names, landmarks=None, **kw: seen.update(
        names=names, landmarks=[x.tolist() for x in landmarks]))
    for keys in ({"spot.obj": [5, 9], "bunny.obj": [7, 3]}, {"bunny": [7, 3], str(SPOT): [5, 9]}):
        compatible.load_inputs([SPOT, bunny], landmarks_file=write(tmp_path, json.dumps({"landmarks": keys})))
        assert seen == {"names": ["spot", "bunny"], "landmarks": [[5, 9], [7, 3]]}


def test_huge_and_missing_files(tmp_path, monkeypatch):
    monkeypatch.setattr(landmarks, "MAX_BYTES", 1000)
    path = write(tmp_path, json.dumps({"landmarks": [list(range(300)), list(range(300))]}))
    with pytest.raises(MultimorphError, match=f"^{path}: the landmark file has \\d+ bytes, more than the 1000 allowed"):
        read_landmarks(path, NAMES, [1000, 1000])
    with pytest.raises(MultimorphError, match="^.*nothing.json: cannot be read"):
        read_landmarks(tmp_path / "nothing.json", NAMES, COUNTS)


def test_farthest_points_are_farthest():
    V = np.random.default_rng(0).normal(size=(500, 3))
    idx = farthest_points(V, 12, start=7)
    assert idx[0] == 7 and len(set(idx.tolist())) == 12
    for k in range(1, 12):
        d = np.linalg.norm(V[:, None] - V[idx[:k]][None], axis=2).min(axis=1)
        assert d[idx[k]] == d.max()


# ---------------------------------------------------------------- the warp


def shuffled(V, F, seed):
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))
    W = np.empty_like(V)
    W[perm] = V
    R = Rotation.random(random_state=seed).as_matrix()
    return W @ R.T + rng.normal(size=3), perm[F][rng.permutation(len(F))], perm


@pytest.fixture(scope="module")
def lions():
    """lion-reference and lion-05, the second shuffled and moved (nothing shared but the shape),
    conformal maps, aligned without landmarks; 8 farthest-point landmarks of the first and the
    same vertices of the second."""
    V0, F0 = read(LIONS / "lion-reference.obj")
    V1, F1 = read(LIONS / "lion-05.obj")
    W, G, perm = shuffled(V1, F1, 3)
    meshes = [(V0, F0), (W, G)]
    maps = [embed(V, F, method="conformal") for V, F in meshes]
    marks = farthest_points(V0, 8, start=int(np.argmax(np.linalg.norm(V0 - V0.mean(axis=0), axis=1))))
    return meshes, maps, [marks, perm[marks]]


def test_lion_landmarks_coincide_exactly(lions):
    meshes, maps, marks = lions
    out = align.align_for_remesh(meshes, maps, mode="auto", landmarks=marks)
    before = np.linalg.norm(align.stable_normalize(maps[0])[marks[0]] - align.stable_normalize(maps[1])[marks[1]], axis=1)
    assert before.min() > 1e-3  # there was something to do
    assert np.array_equal(out[0][marks[0]], out[1][marks[1]])
    for S, (_, F) in zip(out, meshes):
        assert_fold_free(S, F)
    # remeshing accepts the maps, and a landmark on the grid lands on the same vertex of both
    grid_S = np.concatenate([icosphere(3)[0], out[0][marks[0]]])
    from multimorph.correspond.remesh import resample

    P0 = resample(*meshes[0], out[0], grid_S)
    P1 = resample(*meshes[1], out[1], grid_S)
    # (within point location's edge tolerance, which tiny limb-tip triangles magnify)
    assert np.allclose(P0[-8:], meshes[0][0][marks[0]], atol=1e-6)
    assert np.allclose(P1[-8:], meshes[1][0][marks[1]], atol=1e-6)
    remesh(meshes, out, grid="ico:2", samples=0)


def test_spot_with_random_landmarks():
    """Two different maps of spot (conformal and Tutte), random landmark vertices."""
    V, F = read(SPOT)
    maps = [embed(V, F, method="conformal"), embed(V, F, method="tutte")]
    idx = np.random.default_rng(5).choice(len(V), size=6, replace=False)
    assert np.linalg.norm(maps[0][idx] - maps[1][idx], axis=1).min() > 1e-2
    out = align_to_landmarks([F, F], maps, [idx, idx])
    assert np.array_equal(out[0][idx], out[1][idx])
    for S in out:
        assert_fold_free(S, F)


def test_warp_to_given_targets_and_its_limits():
    S, F = icosphere(3)
    idx = np.array([0, 100, 300])
    # a single landmark moved a long way: everything else follows, fold-free
    target = normalize(S[[0]] + np.array([[0.9, -0.4, 0.2]]))
    out = warp_to_landmarks(S, F, idx[:1], target)
    assert np.array_equal(out[0], align.stable_normalize(target)[0])
    assert_fold_free(out, F)
    # landmarks already in place: the map is returned as it was
    same = warp_to_landmarks(S, F, idx, S[idx])
    assert np.array_equal(same, align.stable_normalize(S))
    # two landmarks asked to meet
    with pytest.raises(MultimorphError, match="^shape: landmarks 0 and 1 would have to meet"):
        warp_to_landmarks(S, F, idx[:2], np.stack([S[0], S[0]]), name="shape")
    with pytest.raises(MultimorphError, match="opposite points"):
        landmark_targets([S, -S], [idx, idx])


def test_a_stalled_warp_says_how_far_and_tries_only_what_differs(monkeypatch):
    """Two landmarks asked to trade places cannot pass each other: the warp stalls, the message
    says how far the farthest had to go, and on a map with nothing to enlarge the two tries from
    an enlarged start (which would repeat the first two bit for bit) are skipped."""
    S, F = icosphere(3)
    idx = np.array([0, 5])
    calls = []
    flow = landmarks._flow
    monkeypatch.setattr(landmarks, "_flow", lambda *a: calls.append(a[5:]) or flow(*a))
    travel = np.degrees(np.arccos(S[0] @ S[5]))
    with pytest.raises(MultimorphError, match=f"^m: the landmark warp stalls .* \\(landmark [01], which has to move "
                                              f"{travel:.0f}° on the sphere; the farthest has to move {travel:.0f}°\\)"):
        warp_to_landmarks(S, F, idx, S[idx[::-1]], name="m")
    assert calls == [(step, ramp) for step, ramp, inflate in landmarks.TRIES if not inflate]


def with_slivers(S, F, seed, count=80, squeeze=0.99999):
    """S with `count` random vertices moved 99.999 % of the way to the midpoint of an edge of one of
    their faces (where that folds nothing): slivers of relative height ~1e-5, as a stalled warp
    leaves around its landmarks."""
    rng = np.random.default_rng(seed)
    X = S.copy()
    for v in rng.choice(len(S), size=count, replace=False):
        a, b = [u for u in F[rng.choice(np.flatnonzero((F == v).any(axis=1)))] if u != v]
        Y = X.copy()
        m = (X[a] + X[b]) / np.linalg.norm(X[a] + X[b])
        Y[v] = X[v] + squeeze * (m - X[v])
        Y[v] /= np.linalg.norm(Y[v])
        if (det3(Y, F) > 0).all():
            X = Y
    return X


def relative_heights(S, F):
    """Every corner's distance to the great circle of the opposite edge (the plane through it and
    the origin) divided by that edge's length (m, 3), as the warp measures its faces."""
    out = []
    for k in range(3):
        x, a, b = S[F[:, k]], S[F[:, (k + 1) % 3]], S[F[:, (k + 2) % 3]]
        n = np.cross(a, b)
        out.append(np.einsum("ij,ij->i", x, n) / (np.linalg.norm(n, axis=1) * np.linalg.norm(b - a, axis=1)))
    return np.stack(out, axis=1)


def test_unblocking_reopens_slivers_and_holds_the_landmarks():
    """Sweeps of the area relaxation towards the unsqueezed map's face areas reopen every sliver
    (relative height ~1e-5 -> above 1e-4), fold nothing, and leave the landmarks bit for bit."""
    S, F = icosphere(3)
    X = with_slivers(S, F, 1)
    idx = np.array([3, 50, 400])
    q = relative_heights(X, F).min(axis=1)
    assert (q < 1e-4).sum() >= 40
    Y = landmarks._unblocked(X, F, idx, solid_angles(S, F))
    assert np.array_equal(Y[idx], X[idx])
    assert_fold_free(Y, F)
    assert (relative_heights(Y, F).min(axis=1) < 1e-4).sum() == 0


def test_a_flow_stalled_near_its_targets_is_unblocked_before_it_gives_up(monkeypatch):
    """Within UNBLOCK_BELOW of the targets a stall is taken for slivers in the way: the flow is
    unblocked UNBLOCKS times before it ends; farther away (landmarks that would have to pass each
    other) it ends at once. Here no step or relaxation moves anything, so every flow stalls where it
    starts."""
    S, F = icosphere(3)
    idx = np.array([0, 5])
    calls = []
    monkeypatch.setattr(landmarks, "_local_safe_step", lambda X, *a: (X, None))
    monkeypatch.setattr(landmarks._Relaxer, "__call__", lambda self, X, *a, **k: X)
    monkeypatch.setattr(landmarks, "_unblocked", lambda X, *a: calls.append(1) or X)
    tries = sum(1 for _, _, inflate in landmarks.TRIES if not inflate)
    for distance, unblocked in ((0.5 * landmarks.UNBLOCK_BELOW, landmarks.UNBLOCKS), (2 * landmarks.UNBLOCK_BELOW, 0)):
        calls.clear()
        T = normalize(S[idx] + distance * normalize(np.cross(S[idx], [0.0, 0.0, 1.0])))
        with pytest.raises(MultimorphError, match="the landmark warp stalls"):
            warp_to_landmarks(S, F, idx, T)
        assert len(calls) == tries * unblocked


def smooth_warp(S, seed, amount):
    """S moved by a smooth random tangent field (a few Gaussian bumps), small enough to stay
    fold-free on an icosphere map."""
    rng = np.random.default_rng(seed)
    centres = normalize(rng.normal(size=(4, 3)))
    D = rng.normal(size=(4, 3)) * amount
    w = np.exp(-(np.linalg.norm(S[:, None] - centres[None], axis=2) / 0.8) ** 2)
    v = w @ D
    v -= np.einsum("ij,ij->i", v, S)[:, None] * S
    return normalize(S + v)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 8), st.floats(0.0, 0.12))
def test_random_landmarks_coincide_on_random_maps(seed, count, amount):
    S, F = icosphere(3)
    R = Rotation.random(random_state=seed).as_matrix()
    maps = [S, smooth_warp(S, seed, amount) @ R.T, smooth_warp(S, seed + 1, amount)]
    for m in maps:
        assert (det3(m, F) > 0).all()
    rng = np.random.default_rng(seed)
    idx = [rng.choice(len(S), size=count, replace=False)] * 3
    out = align_to_landmarks([F, F, F], maps, idx)
    for m in out[1:]:
        assert np.array_equal(m[idx[0]], out[0][idx[0]])
    for m in out:
        assert_fold_free(m, F)
