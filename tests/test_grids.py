"""Sphere grids: counts, unit length, outward faces, no degenerate faces, spec parsing."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import GENUS0
from multimorph.correspond.grids import (
    check_sphere_mesh,
    icosahedron,
    icosphere,
    parse_grid,
    subdivide,
    unique_edges,
    uv_sphere,
)
from multimorph.errors import MeshFormatError, MeshTopologyError, MultimorphError
from multimorph.mesh.io import write


def orientation(S, F):
    return np.einsum("ij,ij->i", S[F[:, 0]], np.cross(S[F[:, 1]], S[F[:, 2]]))


def assert_sphere_triangulation(S, F):
    """Independent of check_sphere_mesh: every directed edge once and its reverse once, all
    spherical triangles positive, solid angles summing to 4 pi."""
    assert np.allclose(np.linalg.norm(S, axis=1), 1.0, atol=1e-12)
    H = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    directed = {tuple(h) for h in H.tolist()}
    assert len(directed) == len(H)
    assert all((b, a) in directed for a, b in directed)
    assert (orientation(S, F) > 0).all()
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = 1 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
    assert np.isclose((2 * np.arctan2(num, den)).sum(), 4 * np.pi, rtol=1e-9)
    assert len(np.unique(F)) == len(S)


@pytest.mark.parametrize("level", range(6))
def test_icosphere_counts_and_validity(level):
    S, F = icosphere(level)
    assert S.shape == (10 * 4**level + 2, 3) and F.shape == (20 * 4**level, 3)
    assert S.dtype == np.float64 and F.dtype == np.int64
    assert_sphere_triangulation(S, F)
    check_sphere_mesh(S, F)


def test_icosphere_level5_and_6_sizes():
    assert len(icosphere(5)[0]) == 10242
    assert len(icosphere(6)[0]) == 40962


def test_icosahedron_is_regular():
    S, F = icosahedron()
    E, _ = unique_edges(F)
    length = np.linalg.norm(S[E[:, 0]] - S[E[:, 1]], axis=1)
    assert len(E) == 30
    assert np.allclose(length, length[0], rtol=1e-12)


def test_subdivide_keeps_old_vertices_and_halves_edges():
    S, F = icosphere(1)
    S2, F2 = subdivide(S, F)
    assert np.array_equal(S2[: len(S)], S)
    assert len(S2) == len(S) + len(unique_edges(F)[0])
    # each new vertex is the normalized midpoint of an old edge: its neighbours include both ends
    assert_sphere_triangulation(S2, F2)


@pytest.mark.parametrize("level", [-1, 9])
def test_icosphere_rejects_bad_levels(level):
    with pytest.raises(MultimorphError, match="level"):
        icosphere(level)


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 40), st.integers(1, 30))
def test_uv_sphere_counts_and_no_degenerate_faces(m, p):
    S, F = uv_sphere(m, p)
    assert S.shape == (m * p + 2, 3) and F.shape == (2 * m * p, 3)
    assert np.array_equal(S[0], [0, 0, 1]) and np.array_equal(S[-1], [0, 0, -1])
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    assert (area > 1e-6 / (m * p)).all()
    # no two vertices at the same place (no seam duplicates)
    assert len(np.unique(np.round(S, 12), axis=0)) == len(S)
    assert_sphere_triangulation(S, F)


def test_uv_sphere_rings_are_parallels():
    S, _ = uv_sphere(8, 5)
    z = S[1:-1, 2].reshape(5, 8)
    assert np.allclose(z, z[:, :1])
    assert np.allclose(np.arccos(z[:, 0]), np.pi * np.arange(1, 6) / 6)


@pytest.mark.parametrize("m, p", [(2, 4), (5, 0)])
def test_uv_sphere_rejects_too_few(m, p):
    with pytest.raises(MultimorphError, match="at least 3 meridians"):
        uv_sphere(m, p)


def test_uv_sphere_is_capped_at_the_grid_vertex_limit():
    from multimorph.correspond.grids import MAX_GRID_VERTICES

    # 1024 x 640 + 2 is the limit exactly (ico:8's count); one parallel more is refused before
    # anything is allocated (uv:100000x100000 asked numpy for 75 GiB)
    assert len(uv_sphere(1024, 640)[0]) == MAX_GRID_VERTICES == len(icosphere(8)[0])
    for m, p in [(1024, 641), (100000, 100000)]:
        with pytest.raises(MultimorphError, match=f"uv:{m}x{p}: {m * p + 2} vertices is more than the 655362"):
            parse_grid(f"uv:{m}x{p}")


def test_parse_grid_specs():
    g = parse_grid("ico:3")
    assert len(g.S) == 642 and g.template is None and g.spec == "ico:3"
    g = parse_grid(" uv:16x7 ")
    assert len(g.S) == 16 * 7 + 2 and g.template is None


def test_parse_grid_template_is_zero_based():
    maps = [icosphere(1), icosphere(2)]
    g = parse_grid("template:1", maps)
    assert g.template == 1
    assert np.array_equal(g.F, maps[1][1]) and np.allclose(g.S, maps[1][0])
    g = parse_grid("template:0", maps)
    assert np.array_equal(g.F, maps[0][1])
    for bad in ("template:2", "template:-1"):
        with pytest.raises(MultimorphError, match="0-based"):
            parse_grid(bad, maps)
    with pytest.raises(MultimorphError, match="no inputs"):
        parse_grid("template:0", [])


def test_parse_grid_unknown_spec():
    with pytest.raises(MultimorphError, match="unknown grid"):
        parse_grid("hexagons:4")


def test_parse_grid_file_is_normalized(tmp_path):
    S, F = icosphere(2)
    path = tmp_path / "grid.obj"
    write(path, 3.5 * S, F)
    g = parse_grid(str(path))
    assert np.array_equal(g.F, F)
    assert np.allclose(g.S, S, atol=1e-14)
    assert g.template is None


def test_parse_grid_file_rejects_folds_and_inward(tmp_path):
    S, F = icosphere(2)
    folded = F.copy()
    folded[7] = folded[7, ::-1]
    write(tmp_path / "folded.obj", S, folded)
    with pytest.raises(MeshTopologyError, match="folded.obj"):
        parse_grid(str(tmp_path / "folded.obj"))
    write(tmp_path / "inward.obj", S, F[:, ::-1])
    with pytest.raises(MeshTopologyError, match="reverse the face orientation"):
        parse_grid(str(tmp_path / "inward.obj"))
    write(tmp_path / "origin.obj", np.vstack([S, [[0.0, 0.0, 0.0]]]), F)
    with pytest.raises(MeshTopologyError, match="origin"):
        parse_grid(str(tmp_path / "origin.obj"))


def test_parse_grid_missing_file():
    with pytest.raises(MeshFormatError, match="no such file"):
        parse_grid("/nonexistent/grid.obj")


def test_parse_grid_real_mesh_is_not_a_sphere_mesh():
    spot = next(p for p in GENUS0 if p.name == "spot.obj")
    with pytest.raises(MeshTopologyError, match="spot.obj"):
        parse_grid(str(spot))


def test_check_sphere_mesh_rejects_open_and_double_cover():
    S, F = icosphere(1)
    with pytest.raises(MeshTopologyError, match="open"):
        check_sphere_mesh(S, F[1:])
    # two copies of the sphere glued nowhere: Euler characteristic 4
    S2 = np.vstack([S, S])
    F2 = np.vstack([F, F + len(S)])
    with pytest.raises(MeshTopologyError, match="Euler characteristic 4"):
        check_sphere_mesh(S2, F2)
