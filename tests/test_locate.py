"""Point location on sphere maps, checked against brute force over all faces."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from multimorph.correspond.grids import icosphere, normalize
from multimorph.correspond.locate import ORDERED_QUERY, build_index, face_neighbors, locate
from multimorph.samples import random_sphere


def edge_sines(S, F, p):
    """(k, m, 3): for every point and face, the signed sine of the distance to each edge circle."""
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    C = np.stack([np.cross(a, b), np.cross(b, c), np.cross(c, a)], axis=1)
    C /= np.linalg.norm(C, axis=2, keepdims=True)
    return np.einsum("mec,kc->kme", C, p)


def assert_located(S, F, p, face, bary, tol=1e-9):
    p = normalize(p)
    # brute force: the faces holding each point (more than one on edges and at vertices)
    holds = edge_sines(S, F, p).min(axis=2) >= -tol
    assert holds.any(axis=1).all(), "brute force finds a face for every point"
    assert holds[np.arange(len(p)), face].all(), "the located face holds the point"
    assert (bary >= 0).all() and np.allclose(bary.sum(axis=1), 1.0)
    # the barycentric point is on the ray through p (central projection)
    q = np.einsum("kj,kjc->kc", bary, S[F[face]])
    assert np.allclose(normalize(q), p, atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 300), st.integers(0, 2**32 - 1), st.integers(1, 200))
def test_locate_matches_brute_force(n, seed, k):
    S, F = random_sphere(n + 6, seed, axes=True)
    p = np.random.default_rng(seed + 1).normal(size=(k, 3))
    face, bary = locate(S, F, p)
    assert face.dtype == np.int64 and face.shape == (k,) and bary.shape == (k, 3)
    assert_located(S, F, p, face, bary)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 1.0), st.floats(0.01, 1.0))
def test_locate_on_stretched_maps(seed, sy, sz):
    """A linear map keeps great circles, so it turns a sphere triangulation into another valid one,
    here with long thin triangles whose centroids are far from parts of them (the walk's case)."""
    S, F = random_sphere(400 + 6, seed, axes=True)
    A = np.diag([1.0, sy, sz])
    S2 = normalize(S @ A.T)
    p = normalize(np.random.default_rng(seed).normal(size=(300, 3)))
    face, bary = locate(S2, F, p)
    assert_located(S2, F, p, face, bary)


def test_points_at_vertices_and_on_edges():
    S, F = icosphere(2)
    mids = normalize(S[F[:, 0]] + S[F[:, 1]])
    p = np.vstack([S, mids])
    face, bary = locate(S, F, p)
    assert_located(S, F, p, face, bary)
    # a vertex is located with weight 1 on itself
    v_face, v_bary = face[: len(S)], bary[: len(S)]
    corner = F[v_face]
    hit = corner == np.arange(len(S))[:, None]
    assert hit.any(axis=1).all()
    assert np.allclose(v_bary[hit], 1.0, atol=1e-12)


def test_index_reuse_and_unnormalized_queries():
    S, F = random_sphere(200 + 6, 3, axes=True)
    index = build_index(S, F)
    p = np.random.default_rng(5).normal(size=(50, 3)) * 7.0
    f1, b1 = locate(S, F, p)
    f2, b2 = locate(None, None, p, index=index)
    assert np.array_equal(f1, f2) and np.array_equal(b1, b2)
    assert_located(S, F, p, f1, b1)


def test_empty_query():
    S, F = icosphere(1)
    face, bary = locate(S, F, np.zeros((0, 3)))
    assert face.shape == (0,) and bary.shape == (0, 3)


def test_face_neighbors_are_mutual():
    S, F = random_sphere(100 + 6, 9, axes=True)
    nbr = face_neighbors(F)
    assert (nbr >= 0).all()
    for f in range(len(F)):
        for k in range(3):
            g = nbr[f, k]
            a, b = F[f, k], F[f, (k + 1) % 3]
            # g holds the reversed edge b -> a
            rolled = np.stack([F[g], np.roll(F[g], -1)], axis=1).tolist()
            assert [b, a] in rolled
    # an open mesh: the boundary edges have no neighbour
    nbr_open = face_neighbors(F[1:])
    assert (nbr_open == -1).sum() == 3


def test_every_point_gets_a_face_even_on_a_folded_map():
    """A map that is not a cover (one face flipped: a hole and a double layer) must still give
    every point some face with valid weights; points far from the fold are located right."""
    S, F = icosphere(2)
    bad = F.copy()
    bad[0] = bad[0, ::-1]
    p = normalize(np.random.default_rng(2).normal(size=(2000, 3)))
    face, bary = locate(S, bad, p)
    assert ((face >= 0) & (face < len(F))).all()
    assert (bary >= 0).all() and np.allclose(bary.sum(axis=1), 1.0)
    centre = normalize(S[F[0]].sum(axis=0, keepdims=True))[0]
    far = p @ centre < 0.5
    good_f, good_b = locate(S, F, p[far])
    assert np.array_equal(face[far], good_f)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2, 4]))
def test_large_queries_in_z_order_and_fewer_candidates_give_each_point_its_face(seed, candidates):
    """A query of ORDERED_QUERY points or more runs in Z-order, and fewer candidates walk more:
    every point still gets the face holding it, the same as when located in small batches."""
    S, F = random_sphere(2000, seed=seed % 1000)
    # (not the sphere's own seed: its vertices lie in several faces)
    rng = np.random.default_rng([seed, 1])
    p = normalize(rng.normal(size=(ORDERED_QUERY + 500, 3)))
    index = build_index(S, F)
    face, bary = locate(S, F, p, index=index, candidates=candidates)
    assert_located(S, F, p[:800], face[:800], bary[:800])
    parts = [locate(S, F, p[s : s + 1000], index=index) for s in range(0, len(p), 1000)]
    assert np.array_equal(face, np.concatenate([f for f, _ in parts]))
    assert np.array_equal(bary, np.concatenate([b for _, b in parts]))
