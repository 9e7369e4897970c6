"""Crease-angle corner normals and the two ways of storing them."""

import numpy as np
import pytest

from conftest import MESHES
from multimorph.mesh import normals as Nm
from multimorph.errors import MultimorphError
from multimorph.mesh.io import read
from multimorph.samples import make


def unit_face_normals(V, F):
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return c / np.linalg.norm(c, axis=1, keepdims=True)


def brute_force(V, F, crease, weighting):
    """The definition, one corner at a time."""
    fn = unit_face_normals(V, F)
    out = np.zeros((len(F), 3, 3))
    for f in range(len(F)):
        for k in range(3):
            v = F[f, k]
            acc = np.zeros(3)
            for g in np.flatnonzero((F == v).any(axis=1)):
                if fn[f] @ fn[g] < np.cos(np.radians(crease)) - 1e-12:
                    continue
                j = int(np.flatnonzero(F[g] == v)[0])
                a, b = V[F[g, (j + 1) % 3]] - V[v], V[F[g, (j + 2) % 3]] - V[v]
                if weighting == "angle":
                    w = np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))
                elif weighting == "area":
                    w = 0.5 * np.linalg.norm(np.cross(a, b))
                else:
                    w = 1.0
                acc += w * fn[g]
            out[f, k] = acc / np.linalg.norm(acc)
    return out


def test_cube_corners_get_exactly_their_face_normal():
    V, F = make("cube", resolution=12)
    NC = Nm.corner_normals(V, F)  # 30° crease: the cube's 90° edges stay sharp
    fn = unit_face_normals(V, F)
    assert np.array_equal(NC, np.repeat(fn[:, None], 3, axis=1))
    assert set(map(tuple, np.abs(fn).round(12))) == {(1, 0, 0), (0, 1, 0), (0, 0, 1)}


def test_cube_with_a_wide_crease_angle_is_smooth_at_the_corners():
    V, F = make("cube", resolution=12)
    NC = Nm.corner_normals(V, F, crease=100)
    at_corner = np.all(np.abs(V[F]) == 1, axis=2)  # (m, 3) corners at a cube corner
    # three faces meet there, each with 90° of corner angle: the mean is the diagonal
    expect = np.sign(V[F][at_corner]) / np.sqrt(3)
    assert NC[at_corner] == pytest.approx(expect, abs=1e-12)


def test_sphere_normals_are_smooth_and_radial():
    V, F = make("sphere", resolution=48)
    NC = Nm.corner_normals(V, F)
    radial = V[F] / np.linalg.norm(V[F], axis=2, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.einsum("ijk,ijk->ij", NC, radial), -1, 1))).max() < 0.5
    V2, F2, N2, src = Nm.split_vertices(V, F, NC)
    assert len(V2) == len(V)  # one normal per vertex: nothing to split


@pytest.mark.parametrize("weighting", Nm.WEIGHTINGS)
@pytest.mark.parametrize("crease", [0.0, 30.0, 60.0, 180.0])
def test_matches_the_definition_on_a_bumpy_mesh(weighting, crease):
    V, F = make("letter_g", resolution=10)
    V = V + 0.02 * np.random.default_rng(3).normal(size=V.shape)
    assert Nm.corner_normals(V, F, crease, weighting) == pytest.approx(brute_force(V, F, crease, weighting), abs=1e-12)


def test_chunked_pairs_give_the_same_normals(monkeypatch):
    V, F = read(MESHES / "blendsets" / "sumner-lion-poses" / "lion-03.obj")
    whole = Nm.corner_normals(V, F, 45)
    monkeypatch.setattr(Nm, "_PAIRS_PER_CHUNK", 500)
    assert np.array_equal(Nm.corner_normals(V, F, 45), whole)


def test_split_and_indexed_normals_on_the_cube():
    V, F = make("cube", resolution=8)
    NC = Nm.corner_normals(V, F)
    V2, F2, N2, src = Nm.split_vertices(V, F, NC)
    assert np.array_equal(V2[F2], V[F]) and np.abs(N2[F2] - NC).max() < 1e-9 and np.array_equal(V2, V[src])
    # each vertex is split once per distinct face direction around it
    fn = unit_face_normals(V, F).round(9)
    expect = sum(len({tuple(fn[f]) for f in np.flatnonzero((F == v).any(axis=1))}) for v in range(len(V)))
    assert len(V2) == expect and expect > len(V)
    U, FN = Nm.indexed_normals(NC)
    assert len(U) == 6 and np.array_equal(U[FN], NC)


def test_open_face_rig_keeps_its_connectivity():
    V, F = read(MESHES / "blendsets" / "ict-face" / "jawOpen.obj")
    NC = Nm.corner_normals(V, F)
    assert NC.shape == (len(F), 3, 3) and np.isfinite(NC).all()
    assert np.allclose(np.linalg.norm(NC.reshape(-1, 3), axis=1)[np.linalg.norm(NC.reshape(-1, 3), axis=1) > 0], 1.0)
    V2, F2, N2, src = Nm.split_vertices(V, F, NC)
    assert np.array_equal(V2[F2], V[F]) and np.abs(N2[F2] - NC).max() < 1e-9


def test_degenerate_faces_and_bad_input():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0.0]])
    F = np.array([[0, 1, 2], [0, 1, 3]])  # the second face has no area
    NC = Nm.corner_normals(V, F)
    assert NC[0] == pytest.approx(np.tile([0, 0, 1.0], (3, 1)))
    assert NC[1, 0] == pytest.approx([0, 0, 1.0]) and np.array_equal(NC[1, 2], [0, 0, 0])
    with pytest.raises(MultimorphError, match="from 0 to 180"):
        Nm.corner_normals(V, F, crease=200)
    with pytest.raises(MultimorphError, match="unknown; use one of angle, area, uniform"):
        Nm.corner_normals(V, F, weighting="max")


@pytest.mark.parametrize("seed", range(20))
def test_cross_is_numpys_bit_for_bit(seed):
    """measure.cross replaces np.cross in the hot paths: the same values, bit for bit, dtype and
    broadcasting included, on random shapes and magnitudes (tiny triangles' edges among them)."""
    from multimorph.mesh.measure import cross

    rng = np.random.default_rng(seed)
    k, j = rng.integers(1, 50, size=2)
    scale = 10.0 ** rng.uniform(-12, 6, size=(k, 1))
    for shape_u, shape_v in [((k, 3), (k, 3)), ((3,), (k, 3)), ((k, 1, 3), (1, j, 3)), ((3,), (3,))]:
        for dtype in (np.float64, np.float32, np.int64):
            u = (rng.normal(size=shape_u) * (scale[:, :, None] if len(shape_u) == 3 else scale[0])).astype(dtype)
            v = (rng.normal(size=shape_v) * 1e3).astype(dtype)
            expected = np.cross(u, v)
            got = cross(u, v)
            assert got.dtype == expected.dtype and got.shape == expected.shape
            assert np.array_equal(got, expected)
