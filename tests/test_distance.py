"""Point-to-mesh distance and Hausdorff distance, against brute force with trimesh's own
closest-point-on-triangle code."""

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import multimorph.mesh.distance as distance
from conftest import GENUS0
from multimorph.correspond.grids import icosphere
from multimorph.mesh.distance import (
    closest_point_on_triangles,
    directed_distances,
    hausdorff,
    max_distance,
    point_mesh_distance,
    sample_surface,
    spatial_order,
    vertex_max_and_samples,
)
from multimorph.mesh.io import read


def brute_force(points, V, F):
    """Distance (k,) from every point to every triangle with trimesh, minimum over triangles."""
    tri = V[F]
    out = np.empty(len(points))
    for s in range(0, len(points), 64):
        p = points[s : s + 64]
        P = np.repeat(p, len(F), axis=0)
        T = np.tile(tri, (len(p), 1, 1))
        q = trimesh.triangles.closest_point(T, P)
        out[s : s + 64] = np.linalg.norm(q - P, axis=1).reshape(len(p), len(F)).min(axis=1)
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_closest_point_on_triangles_matches_trimesh(seed):
    rng = np.random.default_rng(seed)
    k = 500
    a, b, c = rng.normal(size=(3, k, 3))
    # some thin and some tiny triangles too
    c[:50] = a[:50] + 1e-3 * rng.normal(size=(50, 3)) + 0.5 * (b[:50] - a[:50])
    p = rng.normal(size=(k, 3)) * 2
    q = closest_point_on_triangles(p, a, b, c)
    ref = trimesh.triangles.closest_point(np.stack([a, b, c], axis=1), p)
    assert np.allclose(np.linalg.norm(q - p, axis=1), np.linalg.norm(ref - p, axis=1), rtol=1e-9, atol=1e-12)
    # the closest point lies in the triangle's plane
    n = np.cross(b - a, c - a)
    assert np.allclose(np.einsum("ij,ij->i", q - a, n), 0.0, atol=1e-9)


def test_closest_point_on_degenerate_triangles():
    p = np.array([[0.5, 1.0, 0.0], [3.0, 0.0, 0.0], [0.2, -0.1, 0.3]])
    a = np.zeros((3, 3))
    b = np.tile([1.0, 0.0, 0.0], (3, 1))
    c = np.tile([2.0, 0.0, 0.0], (3, 1))  # collinear: the segment from 0 to 2 on the x axis
    q = closest_point_on_triangles(p, a, b, c)
    assert np.allclose(q, [[0.5, 0, 0], [2.0, 0, 0], [0.2, 0, 0]])
    # a triangle collapsed to a point
    q = closest_point_on_triangles(p, b, b, b)
    assert np.allclose(q, b)


@pytest.fixture(scope="module")
def spot():
    return read(next(p for p in GENUS0 if p.name == "spot.obj"))


def test_point_mesh_distance_on_a_real_mesh(spot):
    V, F = spot
    rng = np.random.default_rng(0)
    lo, hi = V.min(axis=0), V.max(axis=0)
    near = sample_surface(V, F, 60, seed=1) + 0.01 * rng.normal(size=(60, 3))
    box = lo + (hi - lo) * rng.uniform(-0.5, 1.5, size=(60, 3))
    far = V.mean(axis=0) + 20 * (hi - lo) * rng.normal(size=(10, 3))
    points = np.vstack([near, box, far, V[:10]])
    d, q, f = point_mesh_distance(points, V, F, return_closest=True)
    ref = brute_force(points, V, F)
    assert np.allclose(d, ref, rtol=1e-10, atol=1e-13)
    assert np.allclose(d[-10:], 0.0, atol=1e-15)
    # the closest points are on the reported faces, at the reported distance
    assert np.allclose(np.linalg.norm(q - points, axis=1), d)
    on_face = closest_point_on_triangles(q, V[F[f, 0]], V[F[f, 1]], V[F[f, 2]])
    assert np.allclose(on_face, q, atol=1e-12)


def mixed_mesh(seed, rounds=3):
    """Triangles of very different sizes: a coarse sphere with one region refined `rounds` times."""
    S, F = icosphere(1)
    rng = np.random.default_rng(seed)
    for _ in range(rounds):
        c = S[F].mean(axis=1)
        pick = c[:, 2] > 0.6 + 0.1 * rng.random()
        E = {}
        newF = [F[~pick]]
        S = list(S)
        for f in F[pick]:
            m = []
            for i, j in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
                key = (min(i, j), max(i, j))
                if key not in E:
                    E[key] = len(S)
                    S.append((S[i] + S[j]) / 2)
                m.append(E[key])
            newF.append(np.array([[f[0], m[0], m[2]], [f[1], m[1], m[0]], [f[2], m[2], m[1]], m]))
        S, F = np.array(S), np.vstack(newF)
    return S * (1 + 0.1 * rng.random((len(S), 1))), F


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_point_mesh_distance_matches_brute_force(seed):
    # the refined region has T-junctions; a distance does not care
    V, F = mixed_mesh(seed % 1000)
    rng = np.random.default_rng(seed)
    points = np.vstack(
        [
            sample_surface(V, F, 80, seed=seed % 1000) + 0.02 * rng.normal(size=(80, 3)),
            3 * rng.normal(size=(20, 3)),
        ]
    )
    assert np.allclose(point_mesh_distance(points, V, F), brute_force(points, V, F), rtol=1e-10, atol=1e-13)


def test_memory_bound_splitting_gives_the_same_answer(monkeypatch):
    V, F = mixed_mesh(3, rounds=2)
    points = 5 * np.random.default_rng(1).normal(size=(100, 3))
    expected = brute_force(points, V, F)
    monkeypatch.setattr(distance, "MAX_PAIRS", 5000)
    monkeypatch.setattr(distance, "CHUNK", 37)
    assert np.allclose(point_mesh_distance(points, V, F), expected, rtol=1e-10)


def test_hausdorff_of_a_scaled_convex_polyhedron():
    """For a polyhedron inscribed in the unit sphere and its copy scaled by 1.1, the two-sided
    Hausdorff distance is 0.1, reached at the vertices (the radial direction is in every vertex's
    normal cone); face points are closer."""
    S, F = icosphere(2)
    h, rms = hausdorff(S, F, 1.1 * S, F, samples=2000)
    assert h == pytest.approx(0.1, rel=1e-12)
    inradius = np.abs(np.einsum("ij,ij->i", S[F[:, 0]], np.cross(S[F[:, 1]] - S[F[:, 0]], S[F[:, 2]] - S[F[:, 0]])))
    inradius /= np.linalg.norm(np.cross(S[F[:, 1]] - S[F[:, 0]], S[F[:, 2]] - S[F[:, 0]]), axis=1)
    assert 0.1 * inradius.min() - 1e-12 <= rms < 0.1


def test_hausdorff_is_zero_for_identical_meshes_and_symmetric(spot):
    V, F = spot
    h, rms = hausdorff(V, F, V, F, samples=3000)
    assert h < 1e-14 and rms < 1e-14
    S, G = icosphere(1)
    c, r = V.mean(axis=0), 0.3 * np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    h1, _ = hausdorff(V, F, c + r * S, G, samples=0)
    h2, _ = hausdorff(c + r * S, G, V, F, samples=0)
    assert h1 == h2
    # vertices only: the largest brute-force distance of either vertex set to the other mesh
    ref = max(brute_force(V, c + r * S, G).max(), brute_force(c + r * S, V, F).max())
    assert h1 == pytest.approx(ref, rel=1e-12)


def test_directed_distances_faces(spot):
    V, F = spot
    S, G = icosphere(2)
    W = V.mean(axis=0) + 0.2 * S
    d, on, near = directed_distances(V, F, W, G, samples=500)
    assert len(d) == len(V) + 500
    # vertex samples lie on a face that uses them
    assert (F[on[: len(V)]] == np.arange(len(V))[:, None]).any(axis=1).all()
    pts = np.vstack([V, sample_surface(V, F, 500, seed=0)])
    q = closest_point_on_triangles(pts, W[G[near, 0]], W[G[near, 1]], W[G[near, 2]])
    assert np.allclose(np.linalg.norm(q - pts, axis=1), d)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 3, 16, 64]))
def test_any_number_of_first_neighbours_gives_the_brute_force_answer(seed, neighbours):
    """Few neighbours leave most points unproven (the fixed-radius search finishes them), many prove
    nearly all at once: the distances are exact either way."""
    V, F = mixed_mesh(seed % 1000)
    rng = np.random.default_rng(seed)
    points = np.vstack([sample_surface(V, F, 60, seed=seed % 1000) + 0.01 * rng.normal(size=(60, 3)),
                        2 * rng.normal(size=(20, 3))])
    old = distance.NEIGHBOURS
    try:
        distance.NEIGHBOURS = neighbours
        d = point_mesh_distance(points, V, F)
    finally:
        distance.NEIGHBOURS = old
    assert np.allclose(d, brute_force(points, V, F), rtol=1e-10, atol=1e-13)


def test_vertices_known_on_b_are_zero_and_the_samples_unchanged(spot):
    """A remesh's vertices lie on the original's triangles: vertices_on_b takes their distances as 0
    (the full search agrees to rounding) and computes the area samples exactly as without it."""
    V, F = spot
    S, G = icosphere(3)
    rng = np.random.default_rng(4)
    face = rng.integers(0, len(F), size=len(S))
    b = rng.dirichlet(np.ones(3), size=len(S))
    W = np.einsum("kj,kjc->kc", b, V[F[face]])  # G's vertices placed on spot's triangles
    full, on_full, near_full = directed_distances(W, G, V, F, samples=300)
    known, on, near = directed_distances(W, G, V, F, samples=300, vertices_on_b=True)
    n = len(W)
    diag = np.linalg.norm(np.ptp(V, axis=0))
    assert (known[:n] == 0).all() and (near[:n] == -1).all()
    assert full[:n].max() < 1e-12 * diag
    assert np.array_equal(known[n:], full[n:]) and np.array_equal(on, on_full)
    assert np.array_equal(near[n:], near_full[n:])


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.05, 1.0]))
def test_max_distance_from_upper_bounds_is_the_largest_distance(seed, slack):
    """Bounds from a point of the mesh (a random vertex's distance, at least the true one, loosened
    by `slack` of it) give the same maximum as measuring every point."""
    V, F = mixed_mesh(seed % 1000)
    rng = np.random.default_rng(seed)
    points = sample_surface(V, F, 3000, seed=seed % 1000) + 0.05 * rng.normal(size=(3000, 3))
    d = point_mesh_distance(points, V, F)
    near_vertex = np.linalg.norm(points - V[rng.integers(0, len(V), size=len(points))], axis=1)
    upper = np.maximum(d * (1 + slack * rng.random(len(d))), np.minimum(near_vertex, d * (1 + slack)))
    assert max_distance(points, V, F, upper) == d.max()


def test_vertex_max_and_samples_match_directed_distances(spot):
    V, F = spot
    S, G = icosphere(3)
    W = S * np.linalg.norm(np.ptp(V, axis=0)) / 3 + V.mean(axis=0)
    full, _, _ = directed_distances(V, F, W, G, samples=500)
    top, area = vertex_max_and_samples(V, F, W, G, full[: len(V)] * 1.5, samples=500)
    assert top == full[: len(V)].max() and np.array_equal(area, full[len(V):])


def test_spatial_order_is_a_permutation_along_a_curve():
    rng = np.random.default_rng(2)
    points = rng.random((5000, 3)) * [3.0, 1.0, 0.01]
    order = spatial_order(points)
    assert np.array_equal(np.sort(order), np.arange(len(points)))
    # consecutive points along the Z-order curve are close: far closer than in the random order
    step = np.linalg.norm(np.diff(points[order], axis=0), axis=1).mean()
    assert step < 0.1 * np.linalg.norm(np.diff(points, axis=0), axis=1).mean()
    assert len(spatial_order(np.zeros((0, 3)))) == 0
    assert np.array_equal(np.sort(spatial_order(np.array([[np.nan, 0, 0], [np.inf, 1, 1], [0, 0, 0]]))), [0, 1, 2])


def test_distances_do_not_depend_on_the_order_of_the_points(spot):
    """Each point's answer is its own: the Z-order of the queries changes no bit of it."""
    V, F = spot
    rng = np.random.default_rng(5)
    points = sample_surface(V, F, 3000, seed=3) + 0.003 * rng.normal(size=(3000, 3))
    d, q, f = point_mesh_distance(points, V, F, return_closest=True)
    perm = rng.permutation(len(points))
    d2, q2, f2 = point_mesh_distance(points[perm], V, F, return_closest=True)
    assert np.array_equal(d2, d[perm]) and np.array_equal(q2, q[perm]) and np.array_equal(f2, f[perm])


def test_a_mesh_with_fewer_pieces_than_neighbours_and_far_points():
    """A tetrahedron has fewer pieces than a point's neighbour list, and points far beyond the
    bounded first search (REACH) find their triangles all the same."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    rng = np.random.default_rng(7)
    points = np.vstack([rng.normal(size=(50, 3)), 100 * rng.normal(size=(20, 3)), sample_surface(V, F, 30)])
    assert np.allclose(point_mesh_distance(points, V, F), brute_force(points, V, F), rtol=1e-10, atol=1e-13)


def test_points_over_a_flat_mesh_find_their_triangle():
    """Over a flat mesh every triangle's plane is as far as the point: the plane test must keep
    them (its tolerance covers the rounding), also at heights near 0 and over vertices and edges."""
    n = 20
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(x.size).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])
    rng = np.random.default_rng(3)
    xy = np.concatenate([rng.random((300, 2)), V[rng.integers(0, len(V), 100), :2],
                         (V[a[:100], :2] + V[b[:100], :2]) / 2])
    height = 10.0 ** rng.uniform(-12, -1, len(xy)) * rng.choice([-1, 1], len(xy))
    points = np.concatenate([xy, height[:, None]], axis=1)
    d = point_mesh_distance(points, V, F)
    assert np.allclose(d, brute_force(points, V, F), rtol=1e-10, atol=1e-15)
    assert np.allclose(d, np.abs(height), rtol=1e-9, atol=1e-15)


def _random_triangles(rng, m):
    """m triangles (3 arrays (m, 3)): well shaped, needles (one side 1e-3 of the others), slivers
    (a corner near the middle of the opposite side), segments (collinear corners) and points."""
    a, b, c = rng.normal(size=(3, m, 3))
    kind = rng.integers(0, 5, m)
    t = rng.random((m, 1))
    b[kind == 1] = a[kind == 1] + 1e-3 * (b - a)[kind == 1]
    c[kind == 2] = (a + t * (b - a) + 1e-4 * (c - a))[kind == 2]
    c[kind == 3] = (a + 2.0 * t * (b - a))[kind == 3]
    b[kind == 4], c[kind == 4] = a[kind == 4], a[kind == 4]
    return a, b, c


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 2.0))
def test_the_cells_cover_every_triangle_within_their_radius(seed, r):
    """Every point of a triangle lies within rho of one of its pieces, rho <= r, on well-shaped,
    needle, sliver, segment and point triangles: the lower bounds |p - c| - rho that prune the
    search rest on it."""
    rng = np.random.default_rng(seed)
    a, b, c = _random_triangles(rng, 60)
    owner, centre, rho = distance._cell_cover(a, b, c, r)
    assert (rho <= r * (1 + 1e-12)).all() and set(owner) == set(range(60))
    # points of each triangle, its corners and edge midpoints among them
    u, v = rng.random((2, 60, 200))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    u[:, :6], v[:, :6] = [0, 1, 0, 0.5, 0.5, 0], [0, 0, 1, 0, 0.5, 0.5]
    X = a[:, None] + u[..., None] * (b - a)[:, None] + v[..., None] * (c - a)[:, None]
    for k in range(60):
        mine = owner == k
        gap = np.linalg.norm(X[k][:, None] - centre[mine][None], axis=2) - rho[mine][None]
        assert gap.min(axis=1).max() <= 1e-12 * (1 + np.abs(X[k]).max())


def test_needles_of_a_stretched_remesh_find_their_triangles():
    """A sphere grid squeezed 1 : 40 along one axis is all needles, as remeshes of stretched maps
    are: the cell pieces along them give the brute-force distances."""
    S, F = icosphere(3)
    V = S * np.array([40.0, 1.0, 1.0])
    rng = np.random.default_rng(5)
    points = np.vstack([sample_surface(V, F, 300, seed=2) + 0.3 * rng.normal(size=(300, 3)),
                        40 * rng.normal(size=(30, 3))])
    assert np.allclose(point_mesh_distance(points, V, F), brute_force(points, V, F), rtol=1e-10, atol=1e-13)


def _grid_beside_needles(n=40, needles=400):
    """A flat n x n grid of small triangles on [0, 1]^2 and, beside it on [1, 2] x [0, 1], a row of
    needles of height 1: a tenth of the triangles far larger than the median one, as in an
    adaptive remesh of a tetrahedron (fine along its edges, needles across them)."""
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(x.size).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    u = 1 + np.arange(needles + 1) / needles
    W = np.concatenate([np.stack([u, 0 * u, 0 * u], axis=1), np.stack([u, 0 * u + 1, 0 * u], axis=1)])
    i, k = np.arange(needles), len(V)
    F = np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1),
                        np.stack([k + i, k + i + 1, k + needles + 1 + i], axis=1)])
    return np.concatenate([V, W]), F


def test_a_tail_of_large_triangles_does_not_hide_the_small_ones():
    """Where a tenth of the triangles are far larger than the median one, pieces cut to the top
    decile's size outrank the small triangles' pieces in 4-d, and a point's nearest few prove
    nothing (11 % of the points over the grid were proven, and an adaptive remesh of a
    tetrahedron took 36 s): R follows the median there, most points are proven at once, and the
    distances stay exact."""
    V, F = _grid_beside_needles()
    rng = np.random.default_rng(0)
    points = np.c_[rng.random((2000, 2)), 1e-3 * rng.normal(size=2000)]
    search = distance._Search(V, F)
    _, _, _, proven = distance._fixed_candidates(search, points[spatial_order(points)])
    assert proven.mean() > 0.9
    assert np.allclose(point_mesh_distance(points[:300], V, F), brute_force(points[:300], V, F), rtol=1e-10,
                       atol=1e-13)
