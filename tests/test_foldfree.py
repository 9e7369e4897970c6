"""Fold-free machinery: exact first zero of the orientation cubic, safe steps, untangling."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from multimorph.errors import MeshTopologyError
from multimorph.samples import icosphere
from multimorph.sphere import foldfree


def dets(S, F):
    """Orientation of each spherical triangle, computed independently with numpy's det."""
    return np.linalg.det(S[F])


def excess(S, F):
    """Signed solid angle of each spherical triangle by Girard (the sum of its corner angles
    minus π), with the sign of its orientation."""
    angles = np.zeros(len(F))
    for k in range(3):
        a, b, c = S[F[:, k]], S[F[:, (k + 1) % 3]], S[F[:, (k + 2) % 3]]
        tb = b - np.sum(a * b, axis=1, keepdims=True) * a
        tc = c - np.sum(a * c, axis=1, keepdims=True) * a
        cosang = np.sum(tb * tc, axis=1) / (np.linalg.norm(tb, axis=1) * np.linalg.norm(tc, axis=1))
        angles += np.arccos(np.clip(cosang, -1, 1))
    return np.sign(dets(S, F)) * (angles - np.pi)


def signed_area_sum(S, F):
    """Sum of signed solid angles by Girard (spherical excess from the corner angles)."""
    return np.sum(excess(S, F))


V3, F3 = icosphere(3)


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


coefficient = st.one_of(st.just(0.0), st.floats(1e-3, 10), st.floats(-10, -1e-3))


@settings(max_examples=300, deadline=None)
@given(st.floats(1e-3, 10), coefficient, coefficient, coefficient)
def test_first_zero_matches_numpy_roots(c0, c1, c2, c3):
    t = foldfree.first_zero(np.array([[c0], [c1], [c2], [c3]]))[0]
    poly = [c3, c2, c1, c0]
    roots = np.roots(poly)
    real = roots[np.abs(roots.imag) < 1e-7].real
    real = real[(real > 0) & (real <= 1)]
    if len(real):
        assert t == pytest.approx(real.min(), abs=1e-6)
    else:
        # no crossing in (0, 1], unless numpy called a double root complex: then p(t) = 0
        assert np.isinf(t) or abs(np.polyval(poly, t)) < 1e-6


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.01, 2.0), st.booleans())
def test_largest_safe_step_never_folds(seed, noise, per_vertex):
    rng = np.random.default_rng(seed)
    S_old = V3 @ random_rotation(rng).T
    # a random target: the same map, rotated and shaken hard enough to fold many faces
    S_new = V3 @ random_rotation(rng).T + noise * rng.normal(size=V3.shape)
    S, t = foldfree.largest_safe_step(S_old, S_new, F3, per_vertex=per_vertex, return_t=True)
    assert np.all(dets(S, F3) > 0)
    assert np.allclose(np.linalg.norm(S, axis=1), 1.0)
    assert signed_area_sum(S, F3) == pytest.approx(4 * np.pi, rel=1e-7)
    t = np.broadcast_to(t, (len(S),))
    assert np.all((t >= 0) & (t <= 1))
    # every vertex lies on its renormalized path from S_old to S_new
    X = (1 - t)[:, None] * S_old + t[:, None] * S_new
    assert np.allclose(S, X / np.linalg.norm(X, axis=1, keepdims=True), atol=1e-12)


def test_largest_safe_step_takes_a_harmless_step_whole():
    rng = np.random.default_rng(3)
    R = random_rotation(rng)
    S, t = foldfree.largest_safe_step(V3, V3 @ R.T, F3, return_t=True)
    # a rotation keeps every face positive along the whole path (the chord path is a rotation
    # about the same axis, rescaled), so the step is taken in full
    assert t == 1.0
    assert np.allclose(S, V3 @ R.T)


def test_largest_safe_step_stops_before_the_first_degenerate_face():
    # push one vertex across its ring: the path crosses det = 0 on the way
    S_new = fold_vertices(V3, F3, [0], np.random.default_rng(0))
    assert np.any(dets(S_new, F3) <= 0)
    S, t = foldfree.largest_safe_step(V3, S_new, F3, return_t=True)
    assert 0 < t < 1
    assert np.all(dets(S, F3) > 0)
    # a little further along the same path a face degenerates: the step went BACKOFF of the way
    t_zero = t / foldfree.BACKOFF
    X = (1 - t_zero * 1.0001) * V3 + t_zero * 1.0001 * S_new
    assert np.any(dets(X / np.linalg.norm(X, axis=1, keepdims=True), F3) <= 0)


def test_largest_safe_step_refuses_a_folded_start():
    S_bad = V3.copy()
    S_bad[:, 2] *= -1  # a mirror image: every face is folded
    with pytest.raises(ValueError):
        foldfree.largest_safe_step(S_bad, V3, F3)


def fold_vertices(S, F, vertices, rng):
    """Push each vertex across the far side of its one-ring (beyond the ring, past an edge)."""
    S = S.copy()
    for v in vertices:
        ring = np.unique(F[(F == v).any(axis=1)])
        ring = ring[ring != v]
        far = S[ring[rng.integers(len(ring))]]
        S[v] = S[v] + 1.6 * (far - S[v])
    return S / np.linalg.norm(S, axis=1, keepdims=True)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(1, 6))
def test_untangle_repairs_artificial_folds_locally(seed, count):
    rng = np.random.default_rng(seed)
    S0 = V3 @ random_rotation(rng).T
    # vertices far apart from each other, each pushed across its ring
    vertices = rng.choice(len(V3), size=count, replace=False)
    S_folded = fold_vertices(S0, F3, vertices, rng)
    assert np.any(dets(S_folded, F3) <= 0)
    S = foldfree.untangle(S_folded, F3)
    assert np.all(dets(S, F3) > 0)
    assert signed_area_sum(S, F3) == pytest.approx(4 * np.pi, rel=1e-7)
    # the repair is local: most vertices keep their place
    moved = np.linalg.norm(S - S_folded, axis=1) > 1e-12
    assert moved.sum() <= len(S) // 4


def test_untangle_leaves_a_good_map_alone():
    S = foldfree.untangle(V3, F3)
    assert np.array_equal(S, V3 / np.linalg.norm(V3, axis=1, keepdims=True))


def test_untangle_gives_up_on_a_mirror_image():
    S_bad = V3.copy()
    S_bad[:, 0] *= -1
    with pytest.raises(MeshTopologyError, match="could not be untangled"):
        foldfree.untangle(S_bad, F3, name="mirror")


def test_coloring_is_proper():
    color = foldfree.coloring(F3, len(V3))
    assert color.min() == 0
    for a, b in ((0, 1), (1, 2), (2, 0)):
        assert np.all(color[F3[:, a]] != color[F3[:, b]])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(1e-7, 1e-4))
def test_orientation_is_accurate_on_tiny_triangles(seed, size):
    from fractions import Fraction

    from multimorph.sphere.quality import orientation, solid_angles

    rng = np.random.default_rng(seed)
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    S = a + size * rng.normal(size=(3, 3))
    S[0] = a
    S /= np.linalg.norm(S, axis=1)[:, None]
    F = np.array([[0, 1, 2]])
    # the exact determinant of the rounded corners, in rational arithmetic
    A = [[Fraction(float(x)) for x in row] for row in S]
    exact = float(A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[2][1]) - A[0][1] * (A[1][0] * A[2][2] - A[1][2] * A[2][0])
                  + A[0][2] * (A[1][0] * A[2][1] - A[1][1] * A[2][0]))
    if abs(exact) > 1e-3 * size**2:  # not a needle (random corners rarely are)
        # a . (b x c) of nearly equal unit vectors loses ~2|log10 size| digits (it misses this
        # bound on 186 of 200 such triangles); the edge form keeps them
        assert abs(orientation(S, F)[0] - exact) <= 1e-9 * abs(exact)
        assert np.sign(solid_angles(S, F)[0]) == np.sign(exact)


def test_untangle_gives_up_early_when_every_round_folds_more(monkeypatch):
    """The band map of a pin of aspect 30 (no latitude blending) cannot be untangled: each larger
    re-embedded region folds more faces. It stops after GIVE_UP_ROUNDS such rounds instead of
    running all of them (the area map then tries its next start)."""
    from multimorph.samples import make
    from multimorph.sphere import authalic

    V, F = make("pin", 32, 30.0)
    H, twin = authalic._check_mesh(V, F, "pin")
    B = authalic._band_map(V, F, H, twin, 0.0)
    calls = []
    real = foldfree._tutte_region
    monkeypatch.setattr(foldfree, "_tutte_region", lambda *a: calls.append(1) or real(*a))
    with pytest.raises(MeshTopologyError):
        foldfree.untangle(B, F, name="pin")
    assert len(calls) == foldfree.GIVE_UP_ROUNDS


@pytest.mark.parametrize("pose", [7, 8, 9])
def test_untangle_fills_a_ring_of_folds_to_a_disk(pose):
    """The band maps of three lion poses fold a ring of faces round the pole at a paw: the region
    grown round it is an annulus enclosing some 200 vertices, and its Tutte embedding keeps
    folding as it grows. Filled in to a disk (the region Tutte's theorem is about) it comes right
    within two rounds, moving about 6 % of the vertices."""
    from multimorph.mesh.io import read
    from multimorph.sphere.authalic import band_map

    from conftest import MESHES

    V, F = read(MESHES / "blendsets" / "sumner-lion-poses" / f"lion-{pose:02d}.obj")
    B = band_map(V, F)
    assert np.count_nonzero(dets(B, F) <= 0) > 40
    S = foldfree.untangle(B, F)
    assert np.all(dets(S, F) > 0)
    assert signed_area_sum(S, F) == pytest.approx(4 * np.pi, rel=1e-9)
    assert np.count_nonzero(np.linalg.norm(S - B, axis=1) > 1e-12) < 0.07 * len(V)
