"""The commands after correspondence, run through the CLI on real blend sets: blend, render,
animate, export; and their refusals of bad input (exit status 2, one line on stderr)."""

import json

import numpy as np
import pytest

import multimorph
from multimorph.cli import main
from multimorph.errors import MultimorphError

from conftest import MESHES

FACE = sorted((MESHES / "blendsets" / "ict-face").glob("*.obj"))
LIONS = MESHES / "blendsets" / "sumner-lion-poses"


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_blend_of_shared_face_meshes_is_the_relative_formula(tmp_path, capsys):
    out = tmp_path / "face.ply"
    code, stdout, _ = _run(capsys, "blend", *FACE, "--weights", "0,100%,0.5", "-o", out, "--json")
    assert code == 0
    info = json.loads(stdout)
    assert info["coefficients"] == [-0.5, 1.0, 0.5]
    V, F = multimorph.read(out)
    (B, F0), (T1, _), (T2, _) = (multimorph.read(p) for p in FACE)
    # PLY stores one normal per vertex, so vertices on creases are split: compare corner by corner
    assert F.shape == F0.shape
    np.testing.assert_allclose(V[F], (B + (T1 - B) + 0.5 * (T2 - B))[F0], atol=1e-12)


def test_blend_point_in_the_ngon_of_a_morph_set_folder(tmp_path, capsys):
    out = tmp_path / "lion.obj"
    # the centre of the 10-gon weighs every pose the same
    code, stdout, _ = _run(capsys, "blend", LIONS, "--point", "0,0", "--method", "average", "-o", out, "--json")
    assert code == 0
    info = json.loads(stdout)
    np.testing.assert_allclose(info["weights"], np.full(10, 0.1), atol=1e-12)
    V, _ = multimorph.read(out)
    P = multimorph.load_morphset(LIONS).P
    np.testing.assert_allclose(V, P.mean(axis=0), atol=1e-9)


def test_a_point_outside_the_ngon_is_said_to_be_moved(tmp_path, capsys):
    out = tmp_path / "face.obj"
    code, stdout, _ = _run(capsys, "blend", *FACE, "--point", "2,0", "-o", out)
    # the triangle's nearest point to (2, 0) is its corner 2, (0.866, -0.5)
    assert code == 0 and stdout.splitlines()[1] == "(the point 2,0 lies outside the 3-gon: its nearest point 0.866,-0.5 was used)"
    code, stdout, _ = _run(capsys, "blend", *FACE, "--point", "0.1,0", "-o", out)
    assert code == 0 and len(stdout.splitlines()) == 1


def test_render_export_and_animate_write_their_files(tmp_path, capsys):
    keys = tmp_path / "keys.json"
    keys.write_text(json.dumps({"objects": 3, "interpolation": "linear",
                                "keys": [{"time": 0, "weights": [1, 0, 0]}, {"time": 1, "weights": [0, 1, 1]}]}))
    png, glb, gif = tmp_path / "a.png", tmp_path / "a.glb", tmp_path / "a.gif"
    assert _run(capsys, "render", FACE[1], "-o", png, "--size", "160x120")[0] == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _run(capsys, "export", *FACE, "--keys", keys, "-o", glb)[0] == 0
    assert glb.read_bytes()[:4] == b"glTF"
    assert _run(capsys, "animate", *FACE, "--keys", keys, "-o", gif, "--size", "64x48", "--fps", "4")[0] == 0
    import imageio.v3 as iio

    assert iio.imread(gif, index=None).shape[:3] == (5, 48, 64)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["blend", FACE[0], "--weights", "1,0", "-o", "x.obj"], "one mesh"),
        (["blend", *FACE, "--weights", "1,0", "-o", "x.obj"], "3"),
        (["blend", *FACE, "--weights", "1,0,2", "-o", "x.obj"], "2"),
        (["export", *FACE, "--keys", "missing.xml", "-o", "x.glb"], "missing.xml"),
        (["remesh", *FACE, "-o", "out"], "share their faces"),
    ],
)
def test_bad_input_is_one_line_and_status_2(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(capsys, *argv)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("multimorph: error: ") and needle in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("options, needle", [
    (["--grid", "uv:100000x100000"], "more than the 655362"), (["--grid", "ico:9"], "between 0 and 8"),
    (["--grid", "template:2"], "no input 2"), (["--grid", "missing-grid.obj"], "missing-grid.obj"),
    # a vertex cap that nothing would reach (the default adaptive grid gave 10242 vertices for 3)
    (["--max-vertices", "3"], "the adaptive:10242 grid starts with 2562 vertices"),
    (["--grid", "ico:3", "--max-vertices", "5000"], "the ico:3 grid is not refined; give a max_error"),
    (["--grid", "ico:3", "--max-error", "0.01", "--max-vertices", "600"], "starts with 642 vertices"),
    (["--max-error", "-1"], "max_error must be positive")])
def test_bad_grid_options_are_refused_before_the_embedding(tmp_path, capsys, monkeypatch, options, needle):
    import multimorph.correspond.compatible as compatible

    def embedding(*args, **kwargs):
        raise AssertionError("embedded before the grid was checked")

    monkeypatch.setattr(compatible, "embed_for_alignment", embedding)
    monkeypatch.chdir(tmp_path)
    spot, bunny = MESHES / "genus0" / "spot.obj", MESHES / "genus0" / "bunny.obj"
    code, _, err = _run(capsys, "remesh", spot, bunny, *options, "-o", "out")
    assert code == 2 and err.count("\n") == 1 and needle in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, needle", [
    (["embed", "SPOT", "-o", "missing/x.par"], "missing/x.par: the folder missing does not exist"),
    (["embed", "SPOT", "-o", "x.xyz"], "unknown mesh file extension '.xyz'"),
    (["embed", "SPOT", "-o", "."], ".: is a folder; give a file name"),
    (["remesh", "SPOT", "BUNNY", "-o", "taken"], "taken: a file is in the way; give a folder"),
    (["blend", "SPOT", "BUNNY", "--weights", "1,0", "-o", "missing/x.obj"], "the folder missing does not exist"),
    (["animate", "SPOT", "BUNNY", "--keys", "k.xml", "-o", "missing/a.mp4"], "the folder missing does not exist"),
    (["animate", "SPOT", "BUNNY", "--keys", "k.xml", "-o", "taken"], "taken: a file is in the way"),
    (["export", "SPOT", "BUNNY", "-o", "missing/a.glb"], "the folder missing does not exist"),
])
def test_an_output_that_cannot_be_written_is_refused_before_the_work(tmp_path, capsys, monkeypatch, argv, needle):
    """Not after embedding every shape (igea: 8.7 s to be told its output folder is missing)."""
    import importlib

    import multimorph.correspond.compatible as compatible

    sphere_embed = importlib.import_module("multimorph.sphere.embed")  # the package's `embed` is the function

    def work(*args, **kwargs):
        raise AssertionError("the work started before the output was checked")

    monkeypatch.setattr(compatible, "embed_for_alignment", work)
    monkeypatch.setattr(sphere_embed, "embed", work)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken").write_text("a file")
    paths = {"SPOT": MESHES / "genus0" / "spot.obj", "BUNNY": MESHES / "genus0" / "bunny.obj"}
    code, _, err = _run(capsys, *(paths.get(a, a) for a in argv))
    assert code == 2 and err.count("\n") == 1 and needle in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


@pytest.mark.parametrize("command, option", [("merge", ["--grid", "ico:3"]), ("merge", ["--max-error", "0.01"]),
                                             ("merge", ["--features", "30"]), ("remesh", ["--strategy", "pairs"])])
def test_the_other_ways_options_are_refused(capsys, command, option):
    """merge took the remesh options and remesh --strategy, and ignored them."""
    spot, bunny = MESHES / "genus0" / "spot.obj", MESHES / "genus0" / "bunny.obj"
    with pytest.raises(SystemExit) as info:
        main([command, str(spot), str(bunny), "-o", "out", *option])
    assert info.value.code == 2 and f"unrecognized arguments: {' '.join(option)}" in capsys.readouterr().err


def test_inputs_that_share_faces_are_used_as_they_are():
    from multimorph.correspond.compatible import load_inputs

    ms, report = load_inputs(FACE)
    assert report is None and ms.names == [p.stem for p in FACE]
    for path, P in zip(FACE, ms.P):
        np.testing.assert_array_equal(P, multimorph.read(path)[0])


def test_remesh_command_makes_raw_meshes_compatible(tmp_path, capsys):
    shapes = tmp_path / "shapes"
    assert _run(capsys, "samples", "-o", shapes, "--resolution", "12")[0] == 0
    inputs = [shapes / "sphere.obj", shapes / "capsule.obj"]
    code, stdout, _ = _run(capsys, "remesh", *inputs, "--grid", "ico:3", "-o", tmp_path / "set")
    assert code == 0
    ms = multimorph.load_morphset(tmp_path / "set")
    assert ms.names == ["sphere", "capsule"] and ms.P.shape == (2, 642, 3)
    report = json.loads((tmp_path / "set" / "report.json").read_text())
    assert set(report["seconds_per_stage"]) == {"embed", "align", "remesh"}
    from multimorph.mesh.distance import point_mesh_distance

    for P, path, motion in zip(ms.P, inputs, report["motions"]):
        # every remeshed vertex lies on its original surface, moved into the first shape's frame
        # (the sphere fits the capsule in any rotation: which one is up to round-off)
        V, F = multimorph.read(path)
        V = V @ np.array(motion["rotation"]).T + np.array(motion["translation"])
        assert point_mesh_distance(P, V, F).max() < 1e-9 * np.linalg.norm(np.ptp(V, axis=0))
        r = multimorph.inspect(P, ms.F)
        assert r["usable"] and r["outward"]


def test_a_set_far_out_of_the_float_range_is_the_set_of_its_shapes_scaled():
    """A set in units far out of range (2**-600 of spot and the bunny) is remeshed in range, and
    its positions, motions and diagonals come back in its own units: exactly the unscaled set's,
    scaled. A shape 1e160 times smaller than the others is refused, naming it."""
    from multimorph.correspond.compatible import make_compatible

    meshes = [multimorph.read(MESHES / "genus0" / f"{name}.obj") for name in ("spot", "bunny")]
    ms, report = make_compatible(meshes, ["spot", "bunny"], grid="ico:3")
    tiny, tiny_report = make_compatible([(np.ldexp(V, -600), F) for V, F in meshes], ["spot", "bunny"], grid="ico:3")
    np.testing.assert_array_equal(tiny.F, ms.F)
    np.testing.assert_array_equal(tiny.P, np.ldexp(ms.P, -600))
    for a, b in zip(tiny_report["shapes"], report["shapes"]):
        assert a["diagonal"] == np.ldexp(b["diagonal"], -600) and a["hausdorff"] == b["hausdorff"]
    for a, b in zip(tiny_report["motions"], report["motions"]):
        assert a["rotation"] == b["rotation"]
        np.testing.assert_array_equal(a["translation"], np.ldexp(b["translation"], -600))
    with pytest.raises(MultimorphError, match=r"^bunny: its coordinates are about 10\^160 times smaller than those of spot"):
        make_compatible([meshes[0], (meshes[1][0] * 1e-160, meshes[1][1])], ["spot", "bunny"], grid="ico:3")


@pytest.mark.parametrize("exponent", [-600, 600])
def test_align_remesh_merge_and_hausdorff_called_directly_work_far_out_of_the_float_range(exponent):
    """align_for_remesh, remesh, merge and hausdorff on spot and the bunny scaled by 2**-600 or
    2**600 give the unscaled results scaled: the same maps and rotations, translations, positions
    and diagonals times the scale, the same relative distances. Before, the alignment ended in a
    ZeroDivisionError at 2**-600, remesh reported Hausdorff distances of 0 there, and remesh and
    merge ended in a ValueError at 2**600."""
    from multimorph.correspond.align import align_for_remesh
    from multimorph.correspond.merge import merge
    from multimorph.correspond.remesh import remesh
    from multimorph.mesh.distance import hausdorff

    meshes = [multimorph.read(MESHES / "genus0" / f"{name}.obj") for name in ("spot", "bunny")]
    scaled = [(np.ldexp(V, exponent), F) for V, F in meshes]
    embedded = [multimorph.embed(V, F) for V, F in meshes]
    maps, motions = align_for_remesh(meshes, embedded, return_motions=True)
    far_maps, far_motions = align_for_remesh(scaled, embedded, return_motions=True)
    for S, T, (R, t), (Q, u) in zip(maps, far_maps, motions, far_motions):
        np.testing.assert_array_equal(T, S)
        np.testing.assert_array_equal(Q, R)
        np.testing.assert_array_equal(u, np.ldexp(t, exponent))
    for run in (lambda m: remesh(m, maps, grid="ico:3", samples=2000), lambda m: merge(m, maps, samples=2000)):
        (ms, report), (far, far_report) = run(meshes), run(scaled)
        np.testing.assert_array_equal(far.F, ms.F)
        np.testing.assert_array_equal(far.P, np.ldexp(ms.P, exponent))
        for a, b in zip(far_report["shapes"], report["shapes"]):
            assert a["diagonal"] == np.ldexp(b["diagonal"], exponent) > 0
            assert (a["hausdorff"], a["rms"]) == (b["hausdorff"], b["rms"]) and b["hausdorff"] > 0
    h, rms = hausdorff(*meshes[0], *meshes[1], samples=2000)
    assert hausdorff(*scaled[0], *scaled[1], samples=2000) == (np.ldexp(h, exponent), np.ldexp(rms, exponent))


def test_align_remesh_and_merge_called_directly_refuse_shapes_in_units_far_apart():
    """One power-of-two scale serves a whole set: a bunny 1e160 times smaller than spot (its areas
    underflow once the set is scaled to spot) is refused by every stage, naming it."""
    from multimorph.correspond.align import align_for_remesh
    from multimorph.correspond.merge import merge
    from multimorph.correspond.remesh import remesh

    meshes = [multimorph.read(MESHES / "genus0" / f"{name}.obj") for name in ("spot", "bunny")]
    maps = [multimorph.embed(V, F) for V, F in meshes]
    far = [meshes[0], (meshes[1][0] * 1e-160, meshes[1][1])]
    for run in (lambda: align_for_remesh(far, maps, names=["spot", "bunny"]),
                lambda: remesh(far, maps, grid="ico:2", names=["spot", "bunny"]),
                lambda: merge(far, maps, names=["spot", "bunny"])):
        with pytest.raises(MultimorphError, match=r"^bunny: its coordinates are about 10\^160 times smaller than those of spot"):
            run()
    # unnamed shapes are named by their place
    with pytest.raises(MultimorphError, match=r"^shape1: "):
        remesh(far, maps, grid="ico:2")


def test_embedding_in_worker_processes_gives_the_serial_maps(monkeypatch):
    from multimorph.correspond import compatible

    shapes = [multimorph.samples.make("capsule", 12, 4), multimorph.samples.make("cone", 12)]
    serial = compatible.embed_all(shapes, ["a", "b"], workers=1)
    monkeypatch.setattr(compatible, "PARALLEL_MIN_VERTICES", 0)
    stages = []
    parallel = compatible.embed_all(shapes, ["a", "b"], workers=2, progress=lambda *a: stages.append(a))
    assert stages == [("embed", 1, 2), ("embed", 2, 2)]
    for (S1, _), (S2, _) in zip(serial, parallel):
        np.testing.assert_array_equal(S1, S2)
    # without the info (its distortion measures): the same maps alone
    bare = compatible.embed_all(shapes, ["a", "b"], workers=2, return_info=False)
    assert all(isinstance(S, np.ndarray) for S in bare)
    for (S1, _), S2 in zip(serial, bare):
        np.testing.assert_array_equal(S1, S2)
    # area maps aligned through conformal maps: those first, then the area maps, counted as one stage
    stages.clear()
    embedded, conformal, aligned = compatible.embed_for_alignment(shapes, ["a", "b"], workers=2,
                                                                  progress=lambda *a: stages.append(a))
    assert stages == [("embed", k, 4) for k in (1, 2, 3, 4)]
    assert aligned and len(conformal) == 2 and all(info["method"] == "area" for _, info in embedded)


def test_merge_command_keeps_every_moved_input_exactly(tmp_path, capsys):
    shapes = tmp_path / "shapes"
    assert _run(capsys, "samples", "-o", shapes, "--resolution", "10")[0] == 0
    inputs = [shapes / "cube.obj", shapes / "cone.obj"]
    code, stdout, _ = _run(capsys, "merge", *inputs, "-o", tmp_path / "set", "--format", "ply")
    assert code == 0 and "2 shapes" in stdout
    ms = multimorph.load_morphset(tmp_path / "set")
    motions = json.loads((tmp_path / "set" / "report.json").read_text())["motions"]
    for P, path, motion in zip(ms.P, inputs, motions):
        V, F = multimorph.read(path)
        # every input vertex, moved into the first shape's frame, is a vertex of the supermesh
        V = V @ np.array(motion["rotation"]).T + np.array(motion["translation"])
        d = np.linalg.norm(P[None, :, :] - V[:, None, :], axis=2).min(axis=1)
        assert d.max() <= 1e-12 * np.linalg.norm(np.ptp(V, axis=0))
        r = multimorph.inspect(P, ms.F)
        assert r["usable"] and r["outward"]
