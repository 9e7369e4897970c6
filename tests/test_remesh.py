"""Compatible remeshing on star-shaped shapes (whose radial projection is an exact sphere map),
adaptive refinement, and MorphSet files."""

import json
import sys

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import MESHES
from multimorph.correspond.grids import check_sphere_mesh, icosphere, normalize, uv_sphere
from multimorph.correspond.morphset import MorphSet, load_morphset, save_morphset
from multimorph.correspond.remesh import refine, remesh, resample
from multimorph.errors import MeshFormatError, MeshTopologyError, MultimorphError
from multimorph.mesh.io import read, write
from multimorph.samples import make, random_sphere, star


@pytest.fixture(scope="module")
def shapes():
    """Three star-shaped shapes of different connectivity and their exact sphere maps."""
    S0, F0 = icosphere(4)
    S1, F1 = random_sphere(1506, 1, axes=True)
    S2, F2 = uv_sphere(60, 30)
    meshes = [star(S0, F0, 0), star(S1, F1, 1), star(S2, F2, 2)]
    return meshes, [S0, S1, S2]


def assert_watertight_outward(P, F):
    H = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    directed = set(map(tuple, H.tolist()))
    assert len(directed) == len(H), "no directed edge twice"
    assert all((b, a) in directed for a, b in directed), "every edge in both directions"
    for V in P:
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
        assert volume > 0


def brute_distance(points, V, F):
    tri = V[F]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        q = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(F), axis=0))
        out[i] = np.linalg.norm(q - p, axis=1).min()
    return out


def test_remesh_shares_faces_watertight_outward(shapes):
    meshes, maps = shapes
    ms, report = remesh(meshes, maps, grid="ico:3", names=["a", "b", "c"], samples=2000)
    S, F = icosphere(3)
    assert isinstance(ms, MorphSet)
    assert ms.names == ["a", "b", "c"]
    assert np.array_equal(ms.F, F)
    assert ms.P.shape == (3, 642, 3)
    assert_watertight_outward(ms.P, ms.F)
    assert [e["name"] for e in report["shapes"]] == ["a", "b", "c"]
    assert all(e["vertices"] == 642 and e["faces"] == 1280 for e in report["shapes"])
    assert all(e["zero_area_faces"] == 0 for e in report["shapes"])
    assert set(report["shapes"][0]["seconds"]) == {"locate", "refine", "distance"}
    json.dumps(report)


def test_remeshed_vertices_lie_on_the_original_surface(shapes):
    meshes, maps = shapes
    S, _ = icosphere(2)
    for (V, F), M in zip(meshes, maps):
        P = resample(V, F, M, S)
        assert brute_distance(P[::4], V, F).max() < 1e-12 * np.abs(V).max()


def test_reported_distances_match_an_independent_computation(shapes):
    """With samples=0 the report's distances are over vertices only, so trimesh brute force can
    check them exactly."""
    meshes, maps = shapes
    (V, F), M = meshes[1], maps[1]
    ms, report = remesh([(V, F)], [M], grid="ico:2", samples=0)
    P, G = ms.P[0], ms.F
    d_orig = brute_distance(V, P, G)
    d_grid = brute_distance(P, V, F)
    diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    entry = report["shapes"][0]
    assert entry["hausdorff"] == pytest.approx(max(d_orig.max(), d_grid.max()) / diag, rel=1e-9)
    rms = np.sqrt(0.5 * (np.mean(d_orig**2) + np.mean(d_grid**2)))
    assert entry["rms"] == pytest.approx(rms / diag, rel=1e-9)


def test_template_reproduces_its_input_exactly(shapes):
    meshes, maps = shapes
    ms, report = remesh(meshes, maps, grid="template:1", samples=1000)
    V1, F1 = meshes[1]
    assert np.array_equal(ms.F, F1)
    assert np.array_equal(ms.P[1], V1)
    assert report["template"] == 1
    assert report["shapes"][1]["hausdorff"] < 1e-15 and report["shapes"][1]["rms"] < 1e-15
    assert_watertight_outward(ms.P, ms.F)


def test_uv_grid(shapes):
    meshes, maps = shapes
    ms, report = remesh(meshes[:2], maps[:2], grid="uv:24x12", samples=1000)
    assert ms.P.shape == (2, 24 * 12 + 2, 3)
    assert_watertight_outward(ms.P, ms.F)


def test_accuracy_goal_at_ico5(shapes):
    """Issue goal: two-sided Hausdorff <= 0.5 % of the bounding-box diagonal at ico:5 on smooth meshes."""
    meshes, maps = shapes
    ms, report = remesh(meshes[1:2], maps[1:2], grid="ico:5", samples=5000)
    assert ms.P.shape[1] == 10242
    assert report["shapes"][0]["hausdorff"] <= 0.005


def test_adaptive_refinement_meets_the_error_with_one_connectivity(shapes):
    meshes, maps = shapes
    coarse, r0 = remesh(meshes, maps, grid="ico:2", samples=2000)
    target = 0.5 * min(e["hausdorff"] for e in r0["shapes"])
    fine, r1 = remesh(meshes, maps, grid="ico:2", max_error=target, samples=2000)
    assert r1["max_error_met"] is True and r1["refinement_rounds"] > 0
    assert all(e["hausdorff"] <= target for e in r1["shapes"])
    assert all(a["hausdorff"] < b["hausdorff"] for a, b in zip(r1["shapes"], r0["shapes"]))
    assert fine.P.shape[1] > coarse.P.shape[1]
    # refinement keeps the old grid vertices in place
    assert np.array_equal(fine.P[:, : coarse.P.shape[1]], coarse.P)
    assert_watertight_outward(fine.P, fine.F)
    # adaptive: fewer vertices than the next uniform level, which has 4x the faces
    assert fine.P.shape[1] < len(icosphere(4)[0])


def test_refinement_stops_at_max_vertices(shapes):
    meshes, maps = shapes
    ms, report = remesh(meshes[:1], maps[:1], grid="ico:1", max_error=1e-7, max_vertices=500, samples=500)
    assert report["max_error_met"] is False
    assert 42 < ms.P.shape[1] <= 500
    assert_watertight_outward(ms.P, ms.F)


def test_refinement_keeps_template_vertices_exact(shapes):
    meshes, maps = shapes
    V0, F0 = meshes[0]
    ms, report = remesh(meshes, maps, grid="template:0", max_error=2e-3, samples=1000)
    assert ms.P.shape[1] > len(V0)
    assert np.array_equal(ms.P[0, : len(V0)], V0)


def min_angle(S, F):
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    cosines = [
        np.einsum("ij,ij->i", normalize(q - p), normalize(r - p)) for p, q, r in ((a, b, c), (b, c, a), (c, a, b))
    ]
    return float(np.degrees(np.arccos(np.max(cosines))))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.floats(0.05, 0.5))
def test_refine_is_conforming(seed, rounds, share):
    """Longest-edge bisection of random face sets, repeated: always a valid sphere mesh (closed,
    no T-junctions, no folds), old vertices kept, marked faces gone, and angles no smaller than
    about half the smallest initial angle (Rivara's bound for longest-edge bisection)."""
    rng = np.random.default_rng(seed)
    S, F = icosphere(1)
    start = min_angle(S, F)
    for _ in range(rounds):
        marked = np.flatnonzero(rng.random(len(F)) < share)
        S2, F2 = refine(S, F, marked)
        assert np.array_equal(S2[: len(S)], S)
        check_sphere_mesh(S2, F2)
        old = {tuple(sorted(f)) for f in F[marked].tolist()}
        assert not old & {tuple(sorted(f)) for f in F2.tolist()}
        S, F = S2, F2
    assert min_angle(S, F) >= start / 2 - 1.0


def test_remesh_rejects_bad_maps(shapes):
    meshes, maps = shapes
    V, F = meshes[0]
    S = maps[0].copy()
    S[F[0, 0]] = -S[F[0, 0]]  # one vertex thrown to the far side folds its faces
    with pytest.raises(MeshTopologyError, match="cow .sphere map.*folded"):
        remesh([(V, F)], [S], grid="ico:1", names=["cow"])
    with pytest.raises(MultimorphError, match="one sphere position per vertex"):
        remesh([(V, F)], [S[:-1]], grid="ico:1")
    with pytest.raises(MultimorphError, match="2 shapes but 1 sphere maps"):
        remesh(meshes[:2], maps[:1])
    with pytest.raises(MultimorphError, match="max_error must be positive"):
        remesh(meshes[:1], maps[:1], grid="ico:1", max_error=0)


@pytest.mark.parametrize("stage,resolution", [("remesh", 40), ("remesh", 80), ("merge", 40), ("merge", 80)])
def test_a_valid_map_with_triangles_below_the_float_spacing_is_taken(stage, resolution):
    """The conformal map of the sample glass squeezes the end of its stem into triangles whose
    plain determinant a . (b x c) is rounding noise: `embed` finds no fold (by the determinant
    that is accurate on tiny triangles), so the correspondence stages must take the map (they
    refused it as folded before) and give a fold-free result. (At resolution 64 a round-off
    change of the conformal map decides whether re-embedding a quarter of the vertices makes it
    usable, or whether it is refused with the advice to use the area map.)"""
    import multimorph
    from multimorph.correspond.merge import merge

    V, F = make("glass", resolution)
    S, info = multimorph.embed(V, F, method="conformal", return_info=True)
    assert info["folds"] == 0 and info["fallback"] is None
    with pytest.raises(MeshTopologyError, match="folded or degenerate"):
        check_sphere_mesh(S, F)  # the plain check alone refuses it: the case this test is about
    Vb, Fb = make("sphere", 16)
    meshes, maps = [(V, F), (Vb, Fb)], [S, normalize(Vb)]
    if stage == "remesh":
        ms, report = remesh(meshes, maps, grid="ico:3")
        assert_watertight_outward(ms.P, ms.F)
        assert ms.P.shape == (2, 642, 3) and np.isfinite(report["shapes"][0]["hausdorff"])
    else:
        ms, report = merge(meshes, maps, samples=0)
        assert ms.P.shape[0] == 2 and len(ms.F) > len(F)
        assert_watertight_outward(ms.P, ms.F)


def test_a_map_too_squeezed_to_resample_is_refused_with_what_to_do():
    """The conformal and Tutte maps of a hose of aspect 30 are fold-free (`embed` proves it with the
    determinant accurate on tiny triangles), but half their faces are below the float spacing:
    no stage can locate points in them or rotate them. The error says so and names the method
    that works, instead of calling the map folded or the mesh unclean."""
    import multimorph
    from multimorph.correspond.compatible import make_compatible

    V, F = make("hose", 32, aspect=30.0)
    ball = make("sphere", 16)
    advice = r"faces are below the float spacing.*use the area-preserving map \(embed method 'area'"
    for method in ("conformal", "tutte"):
        S, info = multimorph.embed(V, F, method=method, return_info=True)
        assert info["folds"] == 0 and info["fallback"] is None
        with pytest.raises(MeshTopologyError, match=r"^hose \(sphere map\): the map has no folds, but faces too "
                                                    r"small to locate points in; \d+ of its 19588 " + advice):
            remesh([(V, F), ball], [S, normalize(ball[0])], names=["hose", "ball"], grid="ico:2")
        with pytest.raises(MultimorphError, match=r"^hose: the aligned sphere map folds and cannot be repaired; "
                                                  r"\d+ of its 19588 " + advice):
            make_compatible([(V, F), ball], ["hose", "ball"], grid="ico:2", align="rigid", embed_method=method)
    ms, _ = make_compatible([(V, F), ball], ["hose", "ball"], grid="ico:2", align="rigid")
    assert ms.P.shape == (2, 162, 3)


def test_maps_checked_in_worker_processes_are_refused_by_name(shapes, monkeypatch):
    """Large sets check their maps in worker processes: the error is the same, for the first
    shape whose map folds."""
    # the package exports the function remesh under the module's name
    monkeypatch.setattr(sys.modules["multimorph.correspond.remesh"], "PARALLEL_MIN_POINTS", 0)
    meshes, maps = shapes
    folded = [S.copy() for S in maps]
    for k in (1, 2):
        F = meshes[k][1]
        folded[k][F[0, 0]] = -folded[k][F[0, 0]]
    names = [f"s{k}" for k in range(len(meshes))]
    with pytest.raises(MeshTopologyError, match=r"^s1 \(sphere map\): \d+ of \d+ faces are folded"):
        remesh(meshes, folded, grid="ico:1", names=names)
    ms, _ = remesh(meshes, maps, grid="ico:1", names=names)
    assert ms.names == names


def test_progress_is_reported(shapes):
    meshes, maps = shapes
    events = []
    remesh(meshes[:2], maps[:2], grid="ico:1", samples=100, progress=lambda *e: events.append(e))
    assert ("locate", 2, 2) in events and ("distance", 2, 2) in events


def test_morphset_save_load_roundtrip(tmp_path, shapes):
    meshes, maps = shapes
    ms, report = remesh(meshes, maps, grid="ico:2", names=["x", "y", "z"], samples=500)
    paths = save_morphset(tmp_path / "out", ms, report=report)
    assert [p.name for p in paths] == ["x.obj", "y.obj", "z.obj"]
    manifest = json.loads((tmp_path / "out" / "morphset.json").read_text())
    assert [s["name"] for s in manifest["shapes"]] == ["x", "y", "z"]
    assert json.loads((tmp_path / "out" / "report.json").read_text())["grid"] == "ico:2"
    back = load_morphset(tmp_path / "out")
    assert back.names == ms.names
    assert np.array_equal(back.F, ms.F) and np.array_equal(back.P, ms.P)


def test_the_package_makes_a_compatible_set_from_meshes_alone(tmp_path):
    """The README's Python flow: multimorph.make_compatible from plain (V, F) pairs of different
    connectivity to one MorphSet, which save_morphset and load_morphset carry exactly."""
    import multimorph

    meshes = [make("cube"), make("sphere"), make("cylinder")]
    assert len({len(V) for V, _ in meshes}) == 3
    ms, report = multimorph.make_compatible(meshes, ["cube", "sphere", "cylinder"], grid="ico:3")
    assert ms.names == ["cube", "sphere", "cylinder"] and ms.P.shape == (3, 642, 3)
    assert_watertight_outward(ms.P, ms.F)
    assert [s["name"] for s in report["shapes"]] == ms.names and all(s["hausdorff"] < 0.05 for s in report["shapes"])
    multimorph.save_morphset(tmp_path / "set", ms, report=report)
    back = multimorph.load_morphset(tmp_path / "set")
    assert back.names == ms.names and np.array_equal(back.F, ms.F) and np.array_equal(back.P, ms.P)


def test_morphset_manifest_order_is_kept(tmp_path):
    S, F = icosphere(1)
    ms = MorphSet(["zeta", "alpha"], F, np.stack([S, 2 * S]))
    save_morphset(tmp_path, ms, fmt="off")
    back = load_morphset(tmp_path)
    assert back.names == ["zeta", "alpha"]
    assert np.array_equal(back.P[1], 2 * S)


def test_load_folder_of_blend_shapes_by_name():
    """The lion poses share connectivity and have no morphset.json: read in name order."""
    folder = MESHES / "blendsets" / "sumner-lion-poses"
    ms = load_morphset(folder)
    files = sorted(p for p in folder.iterdir() if p.suffix == ".obj")
    assert ms.names == [p.stem for p in files]
    V, F = read(files[3])
    assert np.array_equal(ms.F, F) and np.array_equal(ms.P[3], V)


def test_load_rejects_different_faces(tmp_path):
    S, F = icosphere(1)
    write(tmp_path / "a.obj", S, F)
    write(tmp_path / "b.obj", S, F[:, [1, 2, 0]][::-1])
    with pytest.raises(MeshTopologyError, match="b.obj.*different faces"):
        load_morphset(tmp_path)
    S2, F2 = icosphere(2)
    write(tmp_path / "b.obj", S2, F2)
    with pytest.raises(MeshTopologyError, match="b.obj: 162 vertices"):
        load_morphset(tmp_path)


def test_load_rejects_empty_and_missing(tmp_path):
    with pytest.raises(MeshFormatError, match="no mesh files"):
        load_morphset(tmp_path)
    with pytest.raises(MeshFormatError, match="no such folder"):
        load_morphset(tmp_path / "missing")
    (tmp_path / "morphset.json").write_text("{not json")
    with pytest.raises(MeshFormatError, match="not a morph set manifest"):
        load_morphset(tmp_path)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["shapes"][0].update(file="../outside.obj"), "shape 0's file '../outside.obj' is not a file in the folder"),
    (lambda d: d["shapes"][1].update(file=str(MESHES / "genus0" / "spot.obj")), "shape 1's file '/"),
    (lambda d: d["shapes"].extend([d["shapes"][0]] * 100_000), "shapes 0 and 2 are both 'a.obj'"),
    (lambda d: d.update(version=2), "manifest version 2; this multimorph reads version 1 and earlier"),
    (lambda d: d.update(vertices=10**15), "it says 1000000000000000 vertices, but a.obj has 42"),
    (lambda d: d.update(faces=7), "it says 7 faces, but a.obj has 80"),
    (lambda d: d["shapes"][0].update(name=7), "shape 0 needs a \"name\" and a \"file\", both text"),
    (lambda d: d.update(shapes={"a": "a.obj"}), "no \"shapes\" list"),
])
def test_load_refuses_a_hostile_manifest(tmp_path, change, message):
    """A morph set folder from elsewhere must not read files outside itself, one file for many
    shapes (100,000 entries read one mesh 100,000 times and stacked them), nor a later format."""
    S, F = icosphere(1)
    (tmp_path / "set").mkdir()
    write(tmp_path / "outside.obj", S, F)
    save_morphset(tmp_path / "set", MorphSet(["a", "b"], F, np.stack([S, 2 * S])))
    manifest = tmp_path / "set" / "morphset.json"
    doc = json.loads(manifest.read_text())
    change(doc)
    manifest.write_text(json.dumps(doc))
    with pytest.raises(MeshFormatError) as info:
        load_morphset(tmp_path / "set")
    assert str(info.value).startswith(f"{manifest}: ") and message in str(info.value)


def test_morphset_validation():
    S, F = icosphere(1)
    with pytest.raises(MultimorphError, match="2 names for 1 shapes"):
        MorphSet(["a", "b"], F, S[None])
    with pytest.raises(MultimorphError, match="used twice"):
        MorphSet(["a", "a"], F, np.stack([S, S]))
    with pytest.raises(MultimorphError, match="file name"):
        MorphSet(["a/b"], F, S[None])
    with pytest.raises(MeshTopologyError, match="shapes have 30 vertices"):
        MorphSet(["a"], F, S[None, :30])
    ms = MorphSet(("a",), F.astype(np.int32), S[None].astype(np.float32))
    assert ms.F.dtype == np.int64 and ms.P.dtype == np.float64 and ms.names == ["a"]
    V, G = ms.shape("a")
    assert np.array_equal(G, F) and V.shape == (42, 3)


def test_vertex_cap_of_each_grid_and_bound():
    from multimorph.correspond.grids import parse_grid
    from multimorph.correspond.remesh import DEFAULT_MAX_VERTICES, vertex_cap

    ico, adaptive = parse_grid("ico:3"), parse_grid("adaptive:10242")
    assert vertex_cap(ico) is None and vertex_cap(ico, max_error=0.01) == DEFAULT_MAX_VERTICES
    assert vertex_cap(ico, 0.01, 642) == 642 and vertex_cap(ico, 0.01, 5000) == 5000
    assert vertex_cap(adaptive) == 10242 and vertex_cap(adaptive, 0.01) == 10242
    assert vertex_cap(adaptive, None, 4000) == 4000 and vertex_cap(adaptive, 0.01, 50000) == 10242
    with pytest.raises(MultimorphError, match="the ico:3 grid is not refined"):
        vertex_cap(ico, None, 5000)
    with pytest.raises(MultimorphError, match="max_vertices 641: the ico:3 grid starts with 642 vertices"):
        vertex_cap(ico, 0.01, 641)
    with pytest.raises(MultimorphError, match="adaptive:10242 grid starts with 2562"):
        vertex_cap(adaptive, None, 2000)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(MultimorphError, match="max_error must be positive"):
            vertex_cap(ico, bad)


def test_adaptive_grid_spec():
    from multimorph.correspond.grids import parse_grid

    g = parse_grid("adaptive:10242")
    assert g.budget == 10242 and len(g.S) == len(icosphere(4)[0])
    assert parse_grid("adaptive:40961").budget == 40961 and len(parse_grid("adaptive:40961").S) == 2562
    assert parse_grid("ico:5").budget is None
    with pytest.raises(MultimorphError, match="adaptive:100: an adaptive grid needs between 162"):
        parse_grid("adaptive:100")


@pytest.fixture(scope="module")
def spot():
    from multimorph.sphere.embed import embed

    V, F = read(MESHES / "genus0" / "spot.obj")
    return V, F, embed(V, F)


def test_adaptive_grid_beats_the_uniform_grid_of_equal_size(spot):
    """adaptive:K ends with at most K vertices (closures may leave a few unused), spends them
    where the error is (spot's horns and ears): its Hausdorff distance is well below the uniform
    ico:4 grid's at the same count, and the result is a closed outward mesh."""
    V, F, S = spot
    uniform, ru = remesh([(V, F)], [S], grid="ico:4", samples=5000)
    ms, ra = remesh([(V, F)], [S], grid="adaptive:2562", samples=5000)
    assert 2562 - 16 <= ms.P.shape[1] <= 2562
    assert ra["max_vertices"] == 2562 and ra["max_error_met"] is None and ra["refinement_rounds"] > 0
    assert ra["shapes"][0]["hausdorff"] < 0.5 * ru["shapes"][0]["hausdorff"]
    assert_watertight_outward(ms.P, ms.F)
    # max_vertices below K caps it (it was ignored: K replaced it)
    capped, rc = remesh([(V, F)], [S], grid="adaptive:2562", max_vertices=1500, samples=5000)
    assert rc["max_vertices"] == 1500 and 1500 - 16 <= capped.P.shape[1] <= 1500


def test_refinement_splits_the_edges_long_on_the_surface():
    """A map that squashes a star shape along z (fold-free: a linear map, then normalized) makes
    the grid faces near the equator tall and thin on the surface. Bisection of the edges longest
    on the surface splits those; bisection of the edges longest on the sphere would mostly split
    the short horizontal ones (0.75 % Hausdorff and longest edge 12.6 % of the diagonal here)."""
    S, F = icosphere(4)
    V, _ = star(S, F, 5)
    M = normalize(S * [1.0, 1.0, 0.08])
    uniform, ru = remesh([(V, F)], [M], grid="ico:4", samples=2000)
    ms, ra = remesh([(V, F)], [M], grid="adaptive:2562", samples=2000)

    def longest(P, G):
        return max(np.linalg.norm(P[G[:, k]] - P[G[:, (k + 1) % 3]], axis=1).max() for k in range(3))

    diag = ra["shapes"][0]["diagonal"]
    assert ms.P.shape[1] <= 2562
    assert ru["shapes"][0]["hausdorff"] > 0.05
    assert ra["shapes"][0]["hausdorff"] <= 0.005
    assert longest(ms.P[0], ms.F) <= 0.1 * diag < 0.3 * longest(uniform.P[0], uniform.F)


@pytest.mark.parametrize("grid", ["ico:3", "adaptive:1000"])
def test_work_in_worker_processes_equals_the_sequential_one(shapes, monkeypatch, grid):
    """Locating and distances in forked workers (for a fixed grid both in one, for a refined one
    the locating first): the same remesh and figures bit for bit."""
    from multimorph.correspond import parallel

    # the module, not the function that multimorph.correspond exports under its name
    rm = sys.modules["multimorph.correspond.remesh"]
    meshes, maps = shapes
    monkeypatch.setattr(parallel, "WORKERS", 1)
    ms_one, one = remesh(meshes, maps, grid=grid, samples=1000)
    monkeypatch.setattr(parallel, "WORKERS", 2)
    monkeypatch.setattr(rm, "PARALLEL_MIN_POINTS", 0)
    events = []
    ms_two, two = remesh(meshes, maps, grid=grid, samples=1000, progress=lambda *e: events.append(e))
    assert np.array_equal(ms_one.P, ms_two.P) and np.array_equal(ms_one.F, ms_two.F)
    for a, b in zip(one["shapes"], two["shapes"]):
        assert (a["hausdorff"], a["rms"]) == (b["hausdorff"], b["rms"])
        assert b["seconds"]["distance"] > 0 and b["seconds"]["locate"] > 0
    assert ("locate", 3, 3) in events and ("distance", 3, 3) in events


@pytest.mark.parametrize("grid, max_error", [("adaptive:2562", None), ("ico:2", 0.004)])
def test_refinement_rounds_measure_anew_only_what_the_split_changed(spot, shapes, monkeypatch, grid, max_error):
    """Each round carries the last round's measurements over the bisection (`_carried`) and
    locates only new faces, new edges and the original's vertices in split faces: the same grids,
    positions and figures bit for bit as measuring everything every round, with far fewer points
    located."""
    from multimorph.correspond import parallel

    rm = sys.modules["multimorph.correspond.remesh"]
    monkeypatch.setattr(parallel, "WORKERS", 1)  # in this process, where the counts are kept
    V, F, S = spot
    meshes, maps = [(V, F), shapes[0][1]], [S, shapes[1][1]]
    located = []
    real_locate, real_resample = rm.locate, rm.resample
    monkeypatch.setattr(rm, "locate", lambda *a, **k: located.append(len(a[2])) or real_locate(*a, **k))
    monkeypatch.setattr(rm, "resample", lambda *a, **k: located.append(len(a[3])) or real_resample(*a, **k))
    ms_carried, carried = remesh(meshes, maps, grid=grid, max_error=max_error, samples=2000)
    count_carried = sum(located)
    located.clear()
    monkeypatch.setattr(rm, "_carried", lambda known, touched, E_old, E_new: None)
    ms_fresh, fresh = remesh(meshes, maps, grid=grid, max_error=max_error, samples=2000)
    assert carried["refinement_rounds"] == fresh["refinement_rounds"] >= 3
    assert np.array_equal(ms_carried.F, ms_fresh.F) and np.array_equal(ms_carried.P, ms_fresh.P)
    for a, b in zip(carried["shapes"], fresh["shapes"]):
        assert (a["hausdorff"], a["rms"]) == (b["hausdorff"], b["rms"])
    assert count_carried < 0.6 * sum(located)


def test_the_report_measures_vertices_from_their_bounds_with_the_same_figures(shapes):
    """The report measures the original's vertices only as far as their largest distance needs
    (bounds from the remesh point at each vertex's sphere position); its Hausdorff and RMS equal
    those of measuring every vertex."""
    from multimorph.correspond.remesh import _sampled

    meshes, maps = shapes
    ms, report = remesh(meshes, maps, grid="ico:3", samples=2000)
    for (V, F), S, P, entry in zip(meshes, maps, ms.P, report["shapes"]):
        h, rms, _ = _sampled((V, F, S), P, ms.F, 2000)
        assert (entry["hausdorff"], entry["rms"]) == (h / entry["diagonal"], rms / entry["diagonal"])
