"""Crease snapping of the common grid (multimorph.correspond.features) and its use by remesh."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from multimorph.cli import main
from multimorph.correspond.features import MIN_QUALITY, corners, crease_arcs, crease_edges, snap_to_features
from multimorph.correspond.grids import icosphere, normalize
from multimorph.correspond.remesh import remesh, resample
from multimorph.errors import MultimorphError
from multimorph.mesh.io import write
from multimorph.samples import make


def box(size=(2.0, 1.0, 0.5)):
    """The sample cube stretched into a box, with its exact sphere map: the central projection,
    fold-free for a convex shape around the origin."""
    V, F = make("cube")
    V = V * np.asarray(size)
    return V, F, normalize(V)


def segment_distance(P, A, B):
    """Distance (k,) of points P (k, 3) to the nearest of the segments A-B (each (s, 3))."""
    d = B - A
    t = np.clip(np.einsum("ksc,sc->ks", P[:, None] - A[None], d) / np.einsum("sc,sc->s", d, d), 0, 1)
    return np.linalg.norm(P[:, None] - (A[None] + t[..., None] * d[None]), axis=2).min(axis=1)


def test_the_creases_of_a_cube_are_its_twelve_edges_and_a_sphere_has_none():
    V, F = make("cube")
    edges = crease_edges(V, F)
    # independently: an edge of the cube has both ends on two of its faces' planes
    on_planes = (np.abs(np.abs(V) - np.abs(V).max()) < 1e-9).sum(axis=1)
    assert len(edges) > 0 and np.all(on_planes[edges] >= 2)
    side = np.abs(V).max()
    lengths = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    assert lengths.sum() == pytest.approx(12 * 2 * side)
    assert sorted(corners(edges, len(V))) == sorted(np.flatnonzero(on_planes == 3))
    assert len(crease_edges(*make("sphere"))) == 0
    # a crease angle above the cube's 90 degrees finds none
    assert len(crease_edges(V, F, angle=95.0)) == 0


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_snapped_grid_vertices_lie_on_the_creases_and_the_grid_stays_fold_free(seed):
    """Cube under a random rotation of its map against the grid: every moved grid vertex, placed
    through the map, lies on one of the cube's edges, and the grid's faces stay positively oriented,
    none thinner than MIN_QUALITY that was not before."""
    V, F = make("cube")
    S = normalize(V)  # the central projection: exact and fold-free for the cube
    R = Rotation.random(random_state=seed).as_matrix()
    S = S @ R.T
    GS, GF = icosphere(4)
    snapped, moved = snap_to_features(GS, GF, [crease_arcs(V, F, S)])
    assert moved.sum() > 100
    P = resample(V, F, S, snapped[moved])
    edges = crease_edges(V, F)
    diag = np.linalg.norm(V.max(0) - V.min(0))
    assert segment_distance(P, V[edges[:, 0]], V[edges[:, 1]]).max() < 1e-9 * diag
    a, b, c = (snapped[GF[:, k]] for k in range(3))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    assert det.min() > 0
    touched = moved[GF].any(axis=1)
    longest = np.maximum(np.maximum(((a - b) ** 2).sum(1), ((b - c) ** 2).sum(1)), ((c - a) ** 2).sum(1))
    assert (det / longest)[touched].min() >= MIN_QUALITY
    # unmoved vertices stay bit for bit
    assert np.array_equal(snapped[~moved], GS[~moved])


def test_snapping_makes_the_remesh_of_a_box_far_closer_and_keeps_zero_area_faces_away():
    V, F, S = box()
    plain, r0 = remesh([(V, F)], [S], grid="ico:4", features=0)
    snapped, r1 = remesh([(V, F)], [S], grid="ico:4")
    assert r0["feature_vertices"] == 0 and r0["feature_angle"] is None
    assert r1["feature_vertices"] > 0 and r1["feature_angle"] == 60.0
    assert np.array_equal(plain.F, snapped.F)
    e0, e1 = r0["shapes"][0], r1["shapes"][0]
    assert e1["rms"] < 0.25 * e0["rms"]
    assert e1["hausdorff"] < e0["hausdorff"]
    assert e1["zero_area_faces"] == 0
    json.dumps(r1)


def test_template_grids_are_never_moved_and_smooth_shapes_leave_the_grid_alone():
    V, F, S = box()
    Vs, Fs = make("sphere")
    Ss = normalize(Vs)
    ms, report = remesh([(V, F), (Vs, Fs)], [S, Ss], grid="template:1")
    assert report["feature_vertices"] == 0
    assert np.array_equal(ms.P[1], Vs)
    a, ra = remesh([(Vs, Fs)], [Ss], grid="ico:3")
    b, rb = remesh([(Vs, Fs)], [Ss], grid="ico:3", features=0)
    assert ra["feature_vertices"] == 0 and np.array_equal(a.P, b.P)


def test_only_movable_vertices_move_and_a_second_snap_changes_nothing():
    V, F = make("cube")
    S = normalize(V) @ Rotation.random(random_state=3).as_matrix().T
    creases = [crease_arcs(V, F, S)]
    GS, GF = icosphere(4)
    movable = np.zeros(len(GS), dtype=bool)
    movable[::3] = True
    snapped, moved = snap_to_features(GS, GF, creases, movable=movable)
    assert moved.any() and not moved[~movable].any()
    full, _ = snap_to_features(GS, GF, creases)
    assert not snap_to_features(full, GF, creases)[1].any()  # every crossing is resolved or stuck


def test_where_two_shapes_creases_cross_a_grid_vertex_sits_on_both():
    """Two cubes whose maps are turned against each other: their creases cross on the sphere, and
    a vertex moved onto the first's crease slides along it to most crossings of the second's."""
    V, F = make("cube")
    S0 = normalize(V)
    S1 = S0 @ Rotation.from_euler("zx", [45, 30], degrees=True).as_matrix().T
    creases = [crease_arcs(V, F, S0), crease_arcs(V, F, S1)]
    GS, GF = icosphere(5)
    snapped, _ = snap_to_features(GS, GF, creases)
    # the crossings of the two crease polylines, brute force over all pairs of arcs
    (A0, B0, _), (A1, B1, _) = creases
    i, j = (x.ravel() for x in np.meshgrid(np.arange(len(A0)), np.arange(len(A1)), indexing="ij"))
    n0, n1 = np.cross(A0[i], B0[i]), np.cross(A1[j], B1[j])
    x = normalize(np.cross(n0, n1))
    x *= np.sign(np.einsum("ij,ij->i", x, A0[i] + B0[i]))[:, None]

    def inside(A, B, n):
        return (np.einsum("ij,ij->i", np.cross(A, x), n) > 1e-9) & (np.einsum("ij,ij->i", np.cross(x, B), n) > 1e-9)

    points = x[inside(A0[i], B0[i], n0) & inside(A1[j], B1[j], n1)]
    assert len(points) >= 8
    gap = np.linalg.norm(points[:, None] - snapped[None], axis=2).min(axis=1)
    plain = np.linalg.norm(points[:, None] - GS[None], axis=2).min(axis=1)
    assert np.mean(gap < 1e-9) >= 0.75 and np.mean(plain < 1e-9) == 0


def test_a_refined_grid_keeps_its_creases_and_reports_honestly():
    V, F, S = box()
    Vs, Fs = make("sphere")
    ms, report = remesh([(V, F), (Vs, Fs)], [S, normalize(Vs)], grid="ico:2", max_error=0.01, max_vertices=3000)
    plain, r0 = remesh([(V, F), (Vs, Fs)], [S, normalize(Vs)], grid="ico:2", max_error=0.01, max_vertices=3000,
                       features=0)
    assert report["feature_vertices"] > 0
    assert report["max_error_met"] == all(e["hausdorff"] <= 0.01 for e in report["shapes"])
    assert report["shapes"][0]["rms"] < 0.5 * r0["shapes"][0]["rms"]
    # the snapped grid needs fewer vertices to meet the same error on the box
    assert report["max_error_met"] and report["grid_vertices"] < r0["grid_vertices"]
    assert [e["zero_area_faces"] for e in report["shapes"]] == [0, 0]


@pytest.mark.parametrize("angle", [-1.0, 180.0, float("nan")])
def test_a_bad_crease_angle_is_refused(angle):
    V, F, S = box()
    with pytest.raises(MultimorphError, match="crease angle"):
        remesh([(V, F)], [S], grid="ico:2", features=angle)


def test_cli_refuses_a_bad_crease_angle_before_any_work(tmp_path, capsys, monkeypatch):
    for name in ("cube", "sphere"):
        write(tmp_path / f"{name}.obj", *make(name))
    out = tmp_path / "set"

    def no_embedding(*args, **kwargs):
        raise AssertionError("embedded before the options were checked")

    monkeypatch.setattr("multimorph.correspond.compatible.embed_for_alignment", no_embedding)
    code = main(["remesh", str(tmp_path / "cube.obj"), str(tmp_path / "sphere.obj"), "--features", "200",
                 "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().count("\n") == 0 and "crease angle 200" in err
    assert "Traceback" not in err and not out.exists()


def test_cli_says_how_many_grid_vertices_it_moved_onto_creases(tmp_path, capsys):
    for name in ("cube", "sphere"):
        write(tmp_path / f"{name}.obj", *make(name, 8))
    inputs = [str(tmp_path / "cube.obj"), str(tmp_path / "sphere.obj")]
    assert main(["remesh", *inputs, "--grid", "ico:3", "-o", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "a" / "report.json").read_text())
    assert report["feature_vertices"] > 0
    assert f"{report['feature_vertices']} grid vertices moved onto creases (faces' normals over 60° apart)" in out
    assert main(["remesh", *inputs, "--grid", "ico:3", "--features", "0", "-o", str(tmp_path / "b")]) == 0
    assert "creases" not in capsys.readouterr().out
    assert json.loads((tmp_path / "b" / "report.json").read_text())["feature_vertices"] == 0
