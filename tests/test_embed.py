"""embed(): input checks, verification and fallbacks, the sample shapes, and `multimorph embed`."""

import importlib
import json

import numpy as np
import pytest

import multimorph
from multimorph import samples
from multimorph.cli import main
from multimorph.errors import MeshTopologyError, MultimorphError

from conftest import BAD, MESHES

# the module (the package's `embed` attribute is the function)
E = importlib.import_module("multimorph.sphere.embed")


def dets(S, F):
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    return np.linalg.det(np.stack([a, b - a, c - a], axis=1))


def girard_sum(S, F):
    """Sum over faces of (sum of the spherical corner angles - π), Girard's theorem."""
    return float(girard_excess(S, F).sum())


def girard_excess(S, F):
    """Per face (m,): the sum of its spherical corner angles - π, its area by Girard's theorem."""
    total = np.zeros(len(F))
    for k in range(3):
        a, b, c = S[F[:, k]], S[F[:, (k + 1) % 3]], S[F[:, (k + 2) % 3]]
        # tangent directions at a towards b and c, from the differences (accurate for tiny faces)
        db, dc = b - a, c - a
        tb = db - np.einsum("ij,ij->i", a, db)[:, None] * a
        tc = dc - np.einsum("ij,ij->i", a, dc)[:, None] * a
        total += np.arctan2(np.linalg.norm(np.cross(tb, tc), axis=1), np.einsum("ij,ij->i", tb, tc))
    return total - np.pi


def assert_bijective(S, F, n):
    assert S.shape == (n, 3) and S.dtype == np.float64
    assert np.abs(np.linalg.norm(S, axis=1) - 1.0).max() < 1e-12
    assert np.count_nonzero(dets(S, F) <= 0) == 0
    assert abs(girard_sum(S, F) - 4 * np.pi) / (4 * np.pi) <= 1e-6


# ------------------------------------------------------------------ API


def test_embed_returns_unit_vectors_in_vertex_order_and_a_report():
    V, F = samples.icosphere(3)
    S, info = multimorph.embed(V * 2.0 + 1.0, F, method="conformal", return_info=True)
    assert_bijective(S, F, len(V))
    # the conformal self-map of a sphere is a rotation once centred: same vertex order
    U, _, Wt = np.linalg.svd(V.T @ S)
    assert np.abs(V @ (U @ Wt) - S).max() < 0.05
    for key in ("method", "fallback", "folds", "coverage_error", "angle_distortion_mean_deg",
                "angle_distortion_max_deg", "area_distortion", "seconds"):
        assert key in info
    assert info["method"] == "conformal" and info["fallback"] is None and info["folds"] == 0
    assert info["seconds"] > 0
    assert multimorph.embed(V, F, method="tutte").shape == V.shape


@pytest.mark.parametrize("method", ["conformal", "area"])
def test_the_report_measures_what_the_tests_measure(method):
    # spot: every figure of the report recomputed here, the angles by arccos of normalized dot
    # products, the sphere areas by Girard's theorem face by face
    V, F = multimorph.read(MESHES / "genus0" / "spot.obj")
    S, info = multimorph.embed(V, F, method=method, return_info=True)

    def angles(X):
        out = []
        for k in range(3):
            u, w = X[F[:, (k + 1) % 3]] - X[F[:, k]], X[F[:, (k + 2) % 3]] - X[F[:, k]]
            cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
            out.append(np.arccos(np.clip(cos, -1.0, 1.0)))
        return np.stack(out, axis=1)

    diff = np.degrees(np.abs(angles(S) - angles(V)))
    assert info["angle_distortion_mean_deg"] == pytest.approx(diff.mean(), rel=1e-6)
    assert info["angle_distortion_max_deg"] == pytest.approx(diff.max(), rel=1e-6)
    sphere = girard_excess(S, F)
    mesh = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    ratio = np.log((sphere / sphere.sum()) / (mesh / mesh.sum()))
    assert info["area_distortion"] == pytest.approx(np.abs(ratio).mean(), rel=1e-6)
    assert info["folds"] == np.count_nonzero(dets(S, F) <= 0) == 0
    assert info["coverage_error"] == pytest.approx(abs(girard_sum(S, F) - 4 * np.pi) / (4 * np.pi), abs=1e-12)
    assert info["vertices"] == len(V) and info["faces"] == len(F)


@pytest.mark.parametrize("method", ["conformal", "area"])
def test_a_mesh_far_out_of_the_float_range_gets_the_map_of_its_shape(method):
    """Sphere maps do not depend on scale. Scaled by a power of two, far beyond where areas and
    cotangents overflow or underflow, spot gets the very same map (it is brought back into range
    exactly); scaled by 1e160 or 1e-160 (rounded), a map as close as that rounding allows. The
    unguarded factorizations failed there, and at 1e-80 the map came out wrong."""
    V, F = multimorph.read(MESHES / "genus0" / "spot.obj")
    S = multimorph.embed(V, F, method=method)
    for k in (-1000, -300, 300, 1000):
        np.testing.assert_array_equal(multimorph.embed(np.ldexp(V, k), F, method=method), S)
    for factor in (1e-160, 1e-80, 1e80, 1e160):
        T = multimorph.embed(V * factor, F, method=method)
        assert_bijective(T, F, len(V))
        assert np.abs(T - S).max() < 1e-9


def test_default_method_is_in_the_table():
    assert E.DEFAULT_METHOD in E.METHODS
    V, F = samples.icosphere(2)
    assert_bijective(multimorph.embed(V, F), F, len(V))


def test_unknown_method():
    V, F = samples.icosphere(1)
    with pytest.raises(MultimorphError, match="unknown embedding method 'nope'"):
        multimorph.embed(V, F, method="nope")


@pytest.mark.parametrize("path", BAD, ids=[p.name for p in BAD])
def test_bad_meshes_are_refused(path):
    V, F = multimorph.read(path)
    with pytest.raises(MeshTopologyError, match=path.name):
        multimorph.embed(V, F, name=str(path))


def test_open_mesh_and_unreferenced_vertex_are_refused():
    V, F = samples.icosphere(2)
    with pytest.raises(MeshTopologyError, match="open"):
        multimorph.embed(V, F[1:])
    with pytest.raises(MeshTopologyError, match="not used by any face"):
        multimorph.embed(np.vstack([V, [[5.0, 0, 0]]]), F)
    with pytest.raises(multimorph.MeshFormatError):
        multimorph.embed(np.where(np.arange(len(V))[:, None] == 3, np.nan, V), F)


def _glued(k):
    """Two icospheres sharing their vertices 0..k-1: one piece through vertices, k pinched vertices,
    V - E + F = 4 - k (2 when they share two, as for a sphere)."""
    V, F = samples.icosphere(1)
    n = len(V)
    second = np.concatenate([np.arange(k), n + np.arange(n - k)])
    return np.vstack([V, V[k:] + 3.0]), np.vstack([F, second[F]])


def _sphere_and_torus():
    """An icosphere beside a torus: V - E + F = 2 + 0, in two pieces."""
    V, F = samples.icosphere(1)
    k, t = 8, 6
    i, j = np.meshgrid(np.arange(k), np.arange(t), indexing="ij")
    u, v = 2 * np.pi * i.ravel() / k, 2 * np.pi * j.ravel() / t
    T = np.stack([(2 + 0.5 * np.cos(v)) * np.cos(u), (2 + 0.5 * np.cos(v)) * np.sin(u), 0.5 * np.sin(v)], 1)
    q = lambda a, b: (a % k) * t + (b % t)  # noqa: E731
    a, b = i.ravel(), j.ravel()
    G = np.concatenate([np.stack([q(a, b), q(a + 1, b), q(a + 1, b + 1)], 1),
                        np.stack([q(a, b), q(a + 1, b + 1), q(a, b + 1)], 1)])
    return np.vstack([V, T + 9.0]), np.vstack([F, G + len(V)])


def _topologies():
    """(name, V, F, usable) for meshes that are closed genus-0 surfaces or nearly."""
    V, F = samples.icosphere(1)
    flipped = F.copy()
    flipped[5] = flipped[5, ::-1]
    collapsed = F.copy()
    collapsed[0, 1] = collapsed[0, 0]
    yield "icosphere", V, F, True
    yield "open", V, F[1:], False
    yield "flipped face", V, flipped, False
    yield "collapsed face", V, collapsed, False
    yield "duplicate face", V, np.vstack([F, F[:1]]), False
    yield "two copies", np.vstack([V, V + 3]), np.vstack([F, F + len(V)]), False
    for k in (1, 2, 3):
        yield f"glued at {k}", *_glued(k), False
    yield "sphere and torus", *_sphere_and_torus(), False
    for path in BAD:
        yield path.name, *multimorph.read(path), False
    for path in sorted((MESHES / "genus0").iterdir()):
        yield path.name, *multimorph.read(path), True


TOPOLOGIES = list(_topologies())


@pytest.mark.parametrize("name, V, F, usable", TOPOLOGIES, ids=[t[0] for t in TOPOLOGIES])
def test_the_quick_sphere_test_agrees_with_the_full_report(name, V, F, usable):
    """embed's input check accepts by `topology.is_sphere` (Euler characteristic and connectivity
    across edges, no fan counting) exactly the meshes the full report calls usable, and refuses the
    rest with the full report's message. Two spheres sharing two vertices have V - E + F = 2, and a
    sphere beside a torus too."""
    from multimorph.mesh.check import inspect
    from multimorph.mesh.topology import is_sphere

    assert inspect(V, F)["usable"] == usable
    assert is_sphere(F) == usable
    if not usable:
        with pytest.raises(MeshTopologyError, match=f"^{name}: "):
            E._require_mesh(V, F, name)


def test_inside_out_mesh_still_gets_a_positively_oriented_map():
    V, F = samples.icosphere(2)
    F = F[:, ::-1].copy()
    assert_bijective(multimorph.embed(V, F, method="conformal"), F, len(V))


# ------------------------------------------------------------------ verification and fallbacks


def test_a_folded_map_is_never_returned(monkeypatch):
    V, F = samples.icosphere(2)

    def folded(V, F, progress=None, name="mesh"):
        S = V / np.linalg.norm(V, axis=1)[:, None]
        S[:, 0] *= -1  # a mirror image: every face folded
        return S, {}

    monkeypatch.setitem(E.METHODS, "conformal", folded)
    S, info = multimorph.embed(V, F, method="conformal", return_info=True)
    assert_bijective(S, F, len(V))
    assert info["fallback"] is not None and info["fallback"] != "conformal"
    assert info["problems"][0].startswith("conformal:")

    for other in E.METHODS:
        monkeypatch.setitem(E.METHODS, other, folded)
    with pytest.raises(MultimorphError, match="no fold-free sphere map"):
        multimorph.embed(V, F, method="conformal")


def test_the_area_map_starts_from_a_given_map_or_from_its_own_starts():
    """embed(start=...): the area map flows from the start (a rotated conformal map: its result
    differs from the map made from the method's own starts); a start that cannot be untangled
    (a mirror image) gives way to those starts. Other methods take no start."""
    V, F = multimorph.read(MESHES / "genus0" / "spot.obj")
    C = multimorph.embed(V, F, method="conformal")
    R = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]
    R *= np.linalg.det(R)
    own = multimorph.embed(V, F)
    started, info = multimorph.embed(V, F, start=C @ R.T, return_info=True)
    assert_bijective(started, F, len(V))
    assert info["fallback"] is None and info["area_distortion"] <= 0.05
    assert np.abs(started - own).max() > 0.1
    mirrored = C * np.array([-1.0, 1.0, 1.0])
    assert np.array_equal(multimorph.embed(V, F, start=mirrored), own)
    with pytest.raises(MultimorphError, match="area method only"):
        multimorph.embed(V, F, method="conformal", start=C)


def test_a_map_covering_twice_is_refused(monkeypatch):
    V, F = samples.icosphere(2)
    # a map that wraps around twice (z -> z² in the plane) is not a bijection
    z = (V[:, 0] + 1j * V[:, 1]) / (1 - V[:, 2] + 1e-300)
    assert E.check_map(V, F) is None
    twice = multimorph.sphere.mobius.inverse_stereographic(np.where(np.isfinite(z), z, 0) ** 2)
    assert E.check_map(twice, F) is not None


# ------------------------------------------------------------------ sample shapes


@pytest.mark.parametrize("shape", ["capsule", "pin", "hose"])
@pytest.mark.parametrize("aspect", [10.0, 30.0])
def test_elongated_samples(shape, aspect):
    V, F = samples.make(shape, 24, aspect)
    for method in ("conformal", "tutte"):
        S, info = multimorph.embed(V, F, method=method, return_info=True)
        assert_bijective(S, F, len(V))
        assert info["folds"] == 0
        # each method makes its own map of these (two poles where one cannot be represented)
        assert info["fallback"] in (None, "untangle")


def test_every_sample_shape():
    for name in samples.SHAPES:
        V, F = samples.make(name, 16)
        for method in ("conformal", "tutte"):
            assert_bijective(multimorph.embed(V, F, method=method), F, len(V))


# ------------------------------------------------------------------ command


def test_cli_embed_writes_par_and_mesh_files_that_read_back(tmp_path, capsys):
    src = MESHES / "genus0" / "bunny.obj"
    V, F = multimorph.read(src)
    for out in (tmp_path / "bunny.par", tmp_path / "bunny.obj", tmp_path / "bunny.ply"):
        assert main(["embed", str(src), "-o", str(out), "--method", "conformal"]) == 0
        S, F2 = multimorph.read(out)
        assert np.array_equal(F2, F)
        assert S.shape == V.shape
        assert np.abs(np.linalg.norm(S, axis=1) - 1).max() < 1e-9
        assert np.count_nonzero(dets(S, F) <= 0) == 0
    # the default method
    assert main(["embed", str(src), "-o", str(tmp_path / "d.par")]) == 0
    S, F2 = multimorph.read(tmp_path / "d.par")
    assert np.array_equal(F2, F) and np.count_nonzero(dets(S, F) <= 0) == 0
    capsys.readouterr()
    assert main(["embed", str(src), "-o", str(tmp_path / "t.par"), "--method", "tutte", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["method"] == "tutte" and report["folds"] == 0 and report["vertices"] == len(V)
    assert report["coverage_error"] <= 1e-6 and report["seconds"] > 0
    # `multimorph info` reads the written map back
    assert main(["info", str(tmp_path / "t.par")]) == 0
    assert "vertices" in capsys.readouterr().out


def test_cli_embed_bad_input_exits_2(tmp_path, capsys):
    out = tmp_path / "x.par"
    assert main(["embed", str(MESHES / "bad" / "bob_tri.obj"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "genus" in err and err.count("\n") == 1
    assert not out.exists()
    assert main(["embed", str(tmp_path / "missing.obj"), "-o", str(out)]) == 2
