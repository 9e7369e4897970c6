"""Topology merging of N shapes: pairs (parallel passes) versus incremental, the report's figures
recomputed independently, MorphSet files, real meshes through the sphere embedding, errors."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_align import moved
from test_overlay import brute_crossings, hull_sphere, min_angle_deg, rotation, star

from conftest import MESHES
from multimorph.correspond.grids import icosphere, normalize, uv_sphere
from multimorph.correspond.merge import merge, supermesh
from multimorph.correspond.morphset import load_morphset, save_morphset
from multimorph.errors import MeshTopologyError, MultimorphError
from multimorph.mesh.check import inspect
from multimorph.mesh.distance import hausdorff
from multimorph.mesh.io import read


def star_set(specs):
    maps = []
    for spec in specs:
        kind, arg = spec
        if kind == "ico":
            S, F = icosphere(arg)
            S = normalize(S @ rotation([1, 2, 3], 0.7).T)
        elif kind == "uv":
            S, F = uv_sphere(*arg)
        else:
            S, F = hull_sphere(*arg)
        maps.append((S, F))
    return [star(S, F, k) for k, (S, F) in enumerate(maps)], [S for S, _ in maps]


FOUR = [("ico", 2), ("hull", (200, 7)), ("uv", (14, 7)), ("hull", (150, 8))]


@pytest.fixture(scope="module")
def four():
    meshes, maps = star_set(FOUR)
    pairs = supermesh(meshes, maps, strategy="pairs", workers=2)
    incremental = supermesh(meshes, maps, strategy="incremental")
    return meshes, maps, pairs, incremental


def canonical_faces(sm):
    """Faces as tuples of vertex labels (what each vertex is for every input), each rotated to
    start at its smallest label: equal sets mean the same mesh up to vertex order."""
    labels = [tuple(map(tuple, row)) for row in sm.labels.tolist()]
    out = set()
    for f in sm.F.tolist():
        t = [labels[i] for i in f]
        r = t.index(min(t))
        out.add(tuple(t[r:] + t[:r]))
    return out


def test_pairs_and_incremental_give_the_same_supermesh(four):
    meshes, maps, pairs, incremental = four
    assert pairs.passes == [[((0,), (1,)), ((2,), (3,))], [((0, 1), (2, 3))]]
    assert incremental.passes == [[((0,), (1,))], [((0, 1), (2,))], [((0, 1, 2), (3,))]]
    assert pairs.P.shape == incremental.P.shape and pairs.polygons == incremental.polygons
    assert canonical_faces(pairs) == canonical_faces(incremental)
    # the same positions for the same labels
    key = {tuple(map(tuple, r)): i for i, r in enumerate(incremental.labels.tolist())}
    idx = np.array([key[tuple(map(tuple, r))] for r in pairs.labels.tolist()])
    np.testing.assert_allclose(pairs.P, incremental.P[:, idx], rtol=0, atol=1e-14)


def assert_reproduces(P, F_out, V, F, seed, atol=0.0):
    """Output P (n, 3), F_out is the surface V, F: Hausdorff within 1e-9 of the diagonal, every
    input vertex a supermesh vertex (at its own position, to atol times the diagonal), a usable
    outward mesh. Returns the output's mesh report."""
    diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    h, _ = hausdorff(P, F_out, V, F, samples=500, seed=seed)
    assert h <= 1e-9 * diag
    d, _ = cKDTree(P).query(V)
    assert d.max() <= atol * diag
    info = inspect(P, F_out)
    assert info["usable"] and info["outward"]
    return info


def test_outputs_exact_and_every_vertex_present(four):
    meshes, _, sm, _ = four
    for k, (V, F) in enumerate(meshes):
        assert assert_reproduces(sm.P[k], sm.F, V, F, seed=3)["zero_area_faces"] == 0


def test_every_crossing_of_every_pair_is_there(four):
    meshes, maps, sm, _ = four
    Fs = [F for _, F in meshes]
    crossings = sum(
        brute_crossings(maps[i], Fs[i], maps[j], Fs[j]) for i in range(4) for j in range(i + 1, 4)
    )
    n_in = sum(len(S) for S in maps)
    assert sm.P.shape[1] == n_in + crossings
    assert len(sm.F) == 2 * sm.P.shape[1] - 4


def test_odd_count_is_carried_and_agrees():
    meshes, maps = star_set([("hull", (60, s)) for s in range(5)])
    a = supermesh(meshes, maps, strategy="pairs", workers=2)
    b = supermesh(meshes, maps, strategy="incremental")
    assert a.passes == [[((0,), (1,)), ((2,), (3,))], [((0, 1), (2, 3))], [((0, 1, 2, 3), (4,))]]
    assert canonical_faces(a) == canonical_faces(b)
    c = supermesh(meshes, maps, strategy="pairs", workers=1)
    assert canonical_faces(c) == canonical_faces(a)


def test_report_figures_checked_independently(tmp_path):
    meshes, maps = star_set([("hull", (300, 1)), ("hull", (200, 2)), ("ico", 2)])
    calls = []
    ms, report = merge(meshes, maps, names=["a", "b", "c"], samples=1000, progress=lambda *a: calls.append(a))
    assert calls and calls[-1][0] == "distance"
    n = ms.P.shape[1]
    assert report["vertices"] == n and report["faces"] == len(ms.F) == 2 * n - 4
    assert report["input_vertices"] == sum(len(S) for S in maps) and report["shared_vertices"] == 0
    Fs = [F for _, F in meshes]
    crossings = sum(brute_crossings(maps[i], Fs[i], maps[j], Fs[j]) for i in range(3) for j in range(i + 1, 3))
    assert report["crossings"] == crossings == n - report["input_vertices"]
    # predicted from the great-arc lengths, and the size goal (random maps: within 10 %)
    L = []
    for S, F in zip(maps, Fs):
        E = np.unique(np.sort(np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2), axis=1), axis=0)
        L.append(float(np.arccos(np.clip(np.einsum("ij,ij->i", S[E[:, 0]], S[E[:, 1]]), -1, 1)).sum()))
    np.testing.assert_allclose(report["edge_lengths"], L, rtol=1e-9)
    pred = (L[0] * L[1] + L[0] * L[2] + L[1] * L[2]) / (2 * np.pi**2)
    assert report["predicted_crossings"] == pytest.approx(pred, rel=1e-9)
    assert report["predicted_vertices"] == pytest.approx(report["input_vertices"] + pred, rel=1e-9)
    assert abs(report["size_ratio"] - 1) < 0.1
    for k, (e, (V, F)) in enumerate(zip(report["shapes"], meshes)):
        diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
        assert e["diagonal"] == pytest.approx(diag)
        assert e["hausdorff"] <= 1e-9 and e["all_vertices_present"]
        h, _ = hausdorff(ms.P[k], ms.F, V, F, samples=1000, seed=5)
        assert h / diag <= 1e-9
        assert e["min_angle_deg"] == pytest.approx(min_angle_deg(ms.P[k], ms.F))
        a, b, c = (ms.P[k][ms.F[:, i]] for i in range(3))
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        longest = np.max([np.linalg.norm(x - y, axis=1) for x, y in ((a, b), (b, c), (c, a))], axis=0)
        assert e["zero_area_faces"] == int((area <= 1e-12 * longest**2).sum()) == 0
        assert inspect(ms.P[k], ms.F)["zero_area_faces"] == 0
        assert (e["input_vertices"], e["input_faces"]) == (len(V), len(F))
    assert report["seconds"]["total"] >= report["seconds"]["overlay"] > 0
    json.dumps(report)
    # written as a morph set: one mesh per shape, identical faces, each closed genus-0 outward
    paths = save_morphset(tmp_path / "out", ms, fmt="ply", report=report)
    assert [p.name for p in paths] == ["a.ply", "b.ply", "c.ply"]
    back = load_morphset(tmp_path / "out")
    assert np.array_equal(back.F, ms.F) and np.allclose(back.P, ms.P, rtol=0, atol=1e-12)
    for path in paths:
        info = inspect(*read(path))
        assert info["usable"] and info["outward"] and info["genus"] == 0 and info["watertight"]
    assert json.loads((tmp_path / "out" / "report.json").read_text())["vertices"] == n


def test_shared_vertices_are_counted():
    S, F = icosphere(2)
    R = rotation(S[0], 0.4)
    meshes = [star(S, F, 0), star(normalize(S @ R.T), F, 1)]
    _, report = merge(meshes, [S, normalize(S @ R.T)], samples=0)
    assert report["shared_vertices"] == 2  # the rotation axis meets the sphere at two vertices
    assert report["vertices"] == 2 * len(S) - 2 + report["crossings"]


@pytest.fixture(scope="module")
def real():
    from multimorph.sphere.embed import embed

    meshes = [read(MESHES / "genus0" / name) for name in ("spot.obj", "bunny.obj")]
    maps = [embed(V, F) for V, F in meshes]
    ms, report = merge(meshes, maps, names=["spot", "bunny"], distances=False)
    return meshes, ms, report


def test_real_meshes_through_the_embedding(real):
    meshes, ms, report = real
    assert report["exact_retries"] == 0
    assert report["vertices"] > sum(len(V) for V, _ in meshes)
    for k, (V, F) in enumerate(meshes):
        assert_reproduces(ms.P[k], ms.F, V, F, seed=9)
        assert report["shapes"][k]["hausdorff"] is None


@pytest.fixture(scope="module")
def turned_g():
    """A letter G (no symmetry: the motion is unique) and a copy with shuffled vertices and faces,
    turned and shifted in space (test_align.moved), merged through make_compatible."""
    from multimorph.correspond.compatible import make_compatible
    from multimorph.samples import make

    V, F = make("letter_g", 24)
    W, G, perm, (R, _) = moved(V, F, 3)
    return (V, F), (W, G, perm, R), lambda align: make_compatible([(V, F), (W, G)], ["g", "turned"],
                                                                  correspond="merge", align=align, workers=1)


def test_merge_moves_every_shape_into_the_first_frame(turned_g):
    """As for remesh: each output is its input moved by the reported motion, reproduced exactly
    (the report's distances are to the moved input), and the turned copy lands on the G."""
    (V, F), (W, G, perm, R), run = turned_g
    ms, report = run("auto")
    assert [m["name"] for m in report["motions"]] == ["g", "turned"]
    assert report["motions"][0] == {"name": "g", "rotation": np.eye(3).tolist(), "translation": [0.0, 0.0, 0.0]}
    motions = [(np.array(m["rotation"]), np.array(m["translation"])) for m in report["motions"]]
    for k, ((X, Fx), (Rk, tk)) in enumerate(zip([(V, F), (W, G)], motions)):
        assert_reproduces(ms.P[k], ms.F, X @ Rk.T + tk, Fx, seed=4, atol=1e-12)
        entry = report["shapes"][k]
        assert entry["hausdorff"] <= 1e-9 and entry["all_vertices_present"]
    diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    Rk, tk = motions[1]
    assert np.allclose(Rk @ R, np.eye(3), atol=0.05)
    back = (W @ Rk.T + tk)[perm]  # vertex v of the G and its copy
    assert np.linalg.norm(back - V, axis=1).mean() < 0.03 * diag
    assert np.linalg.norm(W[perm] - V, axis=1).mean() > 0.3 * diag  # where the copy was
    # the blend's halfway shape is the G, not an average of two placements: their area centroids
    # (the supermesh's vertices crowd where the maps' edges cross, so vertex means differ)
    from multimorph.correspond.align import surface_moments

    halfway = surface_moments(ms.P.mean(axis=0), ms.F)[1]
    assert np.linalg.norm(halfway - surface_moments(V, F)[1]) < 0.01 * diag


def test_merge_without_alignment_keeps_the_input_placement(turned_g):
    (V, F), (W, G, _, _), run = turned_g
    ms, report = run("none")
    assert [(m["rotation"], m["translation"]) for m in report["motions"]] == [(np.eye(3).tolist(), [0.0] * 3)] * 2
    for k, (X, Fx) in enumerate([(V, F), (W, G)]):
        assert_reproduces(ms.P[k], ms.F, X, Fx, seed=6)


def test_bad_input_is_refused():
    meshes, maps = star_set([("hull", (50, 1)), ("hull", (50, 2))])
    with pytest.raises(MultimorphError, match="at least two"):
        merge(meshes[:1], maps[:1])
    with pytest.raises(MultimorphError, match="sphere maps"):
        merge(meshes, maps[:1])
    with pytest.raises(MultimorphError, match="one sphere position per vertex"):
        merge(meshes, [maps[0][:-1], maps[1]])
    with pytest.raises(MultimorphError, match="strategy"):
        merge(meshes, maps, strategy="random")
    with pytest.raises(MultimorphError, match="workers"):
        merge(meshes, maps, workers=0)
    with pytest.raises(MultimorphError, match="tau"):
        merge(meshes, maps, tau=-1)
    folded = maps[1].copy()
    folded[0] = -folded[0]
    with pytest.raises(MeshTopologyError, match="sphere map"):
        merge(meshes, [maps[0], folded])
    with pytest.raises(MultimorphError, match="NaN"):
        merge(meshes, [maps[0], np.full_like(maps[1], np.nan)])
