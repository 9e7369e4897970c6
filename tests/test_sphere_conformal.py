"""The conformal and Tutte sphere maps and Möbius centring, checked by formulas of the tests' own:
orientation as the determinant of the corner matrix [a, b - a, c - a], coverage as the sum of
spherical excesses by L'Huilier's theorem, corner angles by arccos."""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import multimorph
from multimorph.samples import ellipsoid, icosphere
from multimorph.sphere import mobius
from multimorph.sphere.authalic import area_map
from multimorph.sphere.conformal import conformal_map, one_pole_map, two_pole_map
from multimorph.sphere.tutte import centre_by_safe_steps, centre_if_safe, tutte_map

from conftest import MESHES

GENUS0 = MESHES / "genus0"


# ------------------------------------------------------------------ independent measures


def dets(S, F):
    """det[a, b, c] per face, as numpy's determinant of [a, b - a, c - a] (same value, better
    conditioned for tiny triangles)."""
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    return np.linalg.det(np.stack([a, b - a, c - a], axis=1))


def excess_sum(S, F):
    """Sum of the spherical excesses of all faces by L'Huilier's theorem (unsigned)."""
    return float(face_excess(S, F).sum())


def assert_bijective(S, F, n):
    assert S.shape == (n, 3) and S.dtype == np.float64
    assert np.all(np.isfinite(S))
    assert np.abs(np.linalg.norm(S, axis=1) - 1.0).max() < 1e-12
    d = dets(S, F)
    assert np.count_nonzero(d <= 0) == 0, f"{np.count_nonzero(d <= 0)} folded faces"
    assert abs(excess_sum(S, F) - 4 * np.pi) / (4 * np.pi) <= 1e-6


def corner_angles(X, F):
    out = []
    for k in range(3):
        u = X[F[:, (k + 1) % 3]] - X[F[:, k]]
        v = X[F[:, (k + 2) % 3]] - X[F[:, k]]
        cos = np.einsum("ij,ij->i", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        out.append(np.arccos(np.clip(cos, -1, 1)))
    return np.stack(out, axis=1)


def mean_angle_error_deg(V, F, S):
    return float(np.degrees(np.abs(corner_angles(S, F) - corner_angles(V, F))).mean())


def vertex_area_weights(V, F):
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    w = np.zeros(len(V))
    for k in range(3):
        np.add.at(w, F[:, k], area / 3)
    return w


# ------------------------------------------------------------------ test shapes


def sliver_sphere(level=3, seed=0):
    """An icosphere with a sixth of its edges split very close to one end: smallest angles < 1°."""
    V, F = icosphere(level)
    rng = np.random.default_rng(seed)
    for _ in range(1):
        E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        E = np.unique(E, axis=0)
        E = E[rng.permutation(len(E))[: len(E) // 6]]
        for i, j in E:  # a short loop over a few edges of a small test mesh
            fa = np.flatnonzero(((F == i) | (F == j)).sum(axis=1) == 2)
            if len(fa) != 2:
                continue
            m = len(V)
            V = np.vstack([V, V[i] + rng.uniform(0.004, 0.012) * (V[j] - V[i])])
            new = []
            for f in fa:
                tri = F[f]
                k = int(np.flatnonzero(tri == i)[0])
                tri = np.roll(tri, -k)  # tri = (i, x, y); the edge is i-x or y-i
                if tri[1] == j:
                    new += [[i, m, tri[2]], [m, j, tri[2]]]
                else:
                    new += [[i, tri[1], m], [m, tri[1], j]]
            F = np.vstack([np.delete(F, fa, axis=0), new])
    return V, F


def sliver_cylinder(segments=300):
    """A closed cylinder with one row of side triangles 2 long and 0.02 wide, and fan caps."""
    a = 2 * np.pi * np.arange(segments) / segments
    ring = np.column_stack([np.cos(a), np.sin(a)])
    V = np.vstack([np.column_stack([ring, -np.ones(segments)]), np.column_stack([ring, np.ones(segments)]),
                   [[0, 0, -1], [0, 0, 1]]])
    i = np.arange(segments)
    j = (i + 1) % segments
    bot, top = 2 * segments, 2 * segments + 1
    F = np.vstack([np.column_stack([i, j, segments + j]), np.column_stack([i, segments + j, segments + i]),
                   np.column_stack([np.full(segments, bot), j, i]),
                   np.column_stack([np.full(segments, top), segments + i, segments + j])])
    return V, F


def split_4to1(V, F):
    """Every triangle split into four at its edge midpoints (flat: the surface is unchanged)."""
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    edges, inv = np.unique(E, axis=0, return_inverse=True)
    ab, bc, ca = (len(V) + inv.reshape(3, len(F))).reshape(3, -1)
    a, b, c = F.T
    V2 = np.vstack([V, 0.5 * (V[edges[:, 0]] + V[edges[:, 1]])])
    F2 = np.concatenate([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return V2, F2


def face_excess(S, F):
    """Spherical excess (solid angle) of every face by L'Huilier's theorem, (m,)."""
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]

    def arc(u, v):
        return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))

    x, y, z = arc(b, c), arc(c, a), arc(a, b)
    s = 0.5 * (x + y + z)
    t = np.tan(s / 2) * np.tan((s - x) / 2) * np.tan((s - y) / 2) * np.tan((s - z) / 2)
    return 4.0 * np.arctan(np.sqrt(np.maximum(t, 0.0)))


def mean_abs_log_area_ratio(V, F, S):
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    omega = face_excess(S, F)
    return float(np.mean(np.abs(np.log((omega / omega.sum()) / (area / area.sum())))))


def min_angle_deg(V, F):
    return float(np.degrees(corner_angles(V, F).min()))


# ------------------------------------------------------------------ tests


@pytest.mark.parametrize("name", ["spot.obj", "bunny.obj", "decimated-max.obj", "armadillo.obj", "fandisk.obj",
                                  "hand_closed.obj"])
def test_conformal_and_tutte_are_bijective_on_real_meshes(name):
    V, F = multimorph.read(GENUS0 / name)
    for method in ("conformal", "tutte"):
        S = multimorph.embed(V, F, method=method)
        assert_bijective(S, F, len(V))


@pytest.mark.parametrize("name", ["spot.obj", "bunny.obj", "decimated-max.obj", "armadillo.obj"])
def test_conformal_angle_distortion_on_smooth_meshes(name):
    V, F = multimorph.read(GENUS0 / name)
    S_conf = multimorph.embed(V, F, method="conformal")
    S_tutte = multimorph.embed(V, F, method="tutte")
    conf = mean_angle_error_deg(V, F, S_conf)
    # any conformal map of these meshes measures ~2.4-2.9° here (the scale of a conformal map
    # changes too fast across the coarse triangles of ears and legs); far below that is not
    # reachable by a conformal map, above 3.2° would be a regression
    assert conf <= 3.2
    assert conf <= mean_angle_error_deg(V, F, S_tutte)


def test_conformal_map_of_a_sphere_is_a_rotation():
    # the conformal self-maps of the sphere are Möbius maps; centred, only rotations remain
    V, F = icosphere(4)
    S, info = conformal_map(V, F)
    assert info["poles"] == 1
    U, _, Wt = np.linalg.svd(V.T @ S)
    R = U @ Wt
    assert np.abs(V @ R - S).max() < 0.02
    assert mean_angle_error_deg(V, F, S) < 0.2


def test_pole_shear_removal_makes_the_map_more_conformal():
    V, F = ellipsoid((1.0, 1.0, 2.0), 4)
    S, info = one_pole_map(V, F)
    assert info["pole_shear"] > 0.01  # the discrete pole leaves a measurable shear to remove
    assert mean_angle_error_deg(V, F, S) < 1.2
    # the same map without the correction: the shear is the dominant error
    from multimorph.sphere import conformal as C

    saved = C.remove_shear
    try:
        C.remove_shear = lambda z, V, F, good: (z, 0.0)
        S0, _ = one_pole_map(V, F)
    finally:
        C.remove_shear = saved
    assert mean_angle_error_deg(V, F, S) < 0.75 * mean_angle_error_deg(V, F, S0)


@pytest.mark.parametrize("c", [10.0, 30.0])
def test_elongated_ellipsoids_are_bijective_and_conformal(c):
    # the reference fast spherical conformal map folds 1,110 and 7,594 of these 20,480 faces
    V, F = ellipsoid((1.0, 1.0, c), 5)
    S, info = conformal_map(V, F)
    assert info["poles"] == 2
    assert_bijective(S, F, len(V))
    assert mean_angle_error_deg(V, F, S) < 2.0
    S = multimorph.embed(V, F, method="tutte")
    assert_bijective(S, F, len(V))


def test_two_pole_map_keeps_squeezed_ends_exact():
    V, F = ellipsoid((1.0, 1.0, 30.0), 4)
    S, info = two_pole_map(V, F)
    assert_bijective(S, F, len(V))
    # the ends of a 1:1:30 ellipsoid are squeezed far below double precision near 1.0 (points
    # closer than 1.5e-8 to a pole all have z = ±1 exactly); they are only representable because
    # they sit near the poles, where x and y keep their digits (Möbius centring, accepted only if
    # the independent check above still holds, moves them by far less than it would need to lose them)
    near_pole = np.hypot(S[:, 0], S[:, 1])
    assert near_pole[near_pole > 0].min() < 1e-9
    if not info["centred"]:
        assert near_pole[near_pole > 0].min() < 1e-12


def test_thin_triangles():
    for V, F in (sliver_sphere(), sliver_cylinder()):
        assert min_angle_deg(V, F) < 1.0
        for method in ("conformal", "tutte"):
            assert_bijective(multimorph.embed(V, F, method=method), F, len(V))


def test_hammer():
    V, F = multimorph.read(GENUS0 / "hammer.obj")
    for method in ("conformal", "tutte"):
        S, info = multimorph.embed(V, F, method=method, return_info=True)
        assert_bijective(S, F, len(V))
        # the thin triangles of the hammer may need a local untangling, never a change of method
        assert info["fallback"] in (None, "untangle")


def test_conformal_map_is_mobius_centred():
    for name in ("spot.obj", "bunny.obj"):
        V, F = multimorph.read(GENUS0 / name)
        S, _ = conformal_map(V, F)
        w = vertex_area_weights(V, F)
        assert np.linalg.norm(w @ S / w.sum()) < 1e-9
        S, _ = tutte_map(V, F)
        assert np.linalg.norm(w @ S / w.sum()) < 1e-9


def bumpy(seed, aspect):
    rng = np.random.default_rng(seed)
    V, F = icosphere(3)
    centres = rng.normal(size=(6, 3))
    centres /= np.linalg.norm(centres, axis=1)[:, None]
    heights = rng.uniform(-0.5, 1.0, size=6)
    widths = rng.uniform(0.2, 0.8, size=6)
    r = np.exp(sum(h * np.exp(-np.sum((V - c) ** 2, axis=1) / w**2) for c, h, w in zip(centres, heights, widths)))
    return V * r[:, None] * np.array([1.0, 1.0, aspect]), F


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), aspect=st.floats(1.0, 6.0))
def test_random_star_shaped_bumpy_shapes(seed, aspect):
    V, F = bumpy(seed, aspect)
    for method in ("conformal", "tutte"):
        S = multimorph.embed(V, F, method=method)
        assert_bijective(S, F, len(V))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), strength=st.floats(0.0, 0.9))
def test_mobius_center_moves_the_weighted_centroid_to_the_origin(seed, strength):
    rng = np.random.default_rng(seed)
    V, F = icosphere(3)
    w = rng.uniform(0.8, 1.25, size=len(V))
    c = rng.normal(size=3)
    c *= strength / np.linalg.norm(c)
    S0 = mobius.boost(V, c)  # a Möbius map moves the vertices; the map is now off-centre
    # (a strong Möbius map can fold a big flat-cornered triangle: such cases prove nothing here)
    assume(np.count_nonzero(dets(S0, F) <= 0) == 0)
    assert np.linalg.norm(w @ S0 / w.sum()) > 0.5 * strength - 0.05
    S, _ = mobius.center(S0, w)
    assert np.linalg.norm(w @ S / w.sum()) < 1e-9
    assert np.count_nonzero(dets(S, F) <= 0) == 0
    # a Möbius map keeps cross-ratios: check on the stereographic images of four points
    z0, z1 = mobius.stereographic(S0[:4]), mobius.stereographic(S[:4])

    def cross(z):
        return (z[0] - z[2]) * (z[1] - z[3]) / ((z[0] - z[3]) * (z[1] - z[2]))

    assert abs(abs(cross(z0)) - abs(cross(z1))) < 1e-6 * max(1.0, abs(cross(z0)))


@given(x=st.floats(-1e3, 1e3), y=st.floats(-1e3, 1e3))
def test_stereographic_round_trip(x, y):
    z = np.array([x + 1j * y])
    S = mobius.inverse_stereographic(z)
    assert abs(np.linalg.norm(S) - 1) < 1e-12
    assert abs(mobius.stereographic(S)[0] - z[0]) <= 1e-9 * max(1.0, abs(z[0]))
    if abs(z[0]) > 1e-3:
        assert np.allclose(mobius.inverse_stereographic_south(1 / z), S, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1.0, 1e-3, 1e-6]))
def test_cotangents_and_areas_are_those_of_the_corner_angles(seed, thin):
    # cot by arccos of each corner's angle, on random triangles flattened to caps and needles by
    # `thin`
    from multimorph.mesh.laplacian import cotangents

    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(2, 200, 3))
    c = a + rng.uniform(-0.5, 1.5, size=(200, 1)) * (b - a) + thin * rng.normal(size=(200, 3))
    V = np.concatenate([a, b, c])
    F = np.arange(600).reshape(3, 200).T
    cot, area = cotangents(V, F, return_areas=True)
    assert np.array_equal(cot, cotangents(V, F))
    for k in range(3):
        u = V[F[:, (k + 1) % 3]] - V[F[:, k]]
        w = V[F[:, (k + 2) % 3]] - V[F[:, k]]
        cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        # arccos loses digits near 0 and pi: compare the angles the cotangents give
        assert np.abs(np.arctan2(1.0, cot[:, k]) - angle).max() < 1e-6
    # area: numpy's cross product at each face's largest angle (of its two shortest sides)
    P = np.stack([V[F[:, k]] for k in range(3)], axis=1)
    k = np.argmax(np.stack([np.linalg.norm(P[:, (j + 2) % 3] - P[:, (j + 1) % 3], axis=1) for j in range(3)], 1), 1)
    r = np.arange(len(F))
    ref = 0.5 * np.linalg.norm(np.cross(P[r, (k + 1) % 3] - P[r, k], P[r, (k + 2) % 3] - P[r, k]), axis=1)
    assert np.allclose(area, ref, rtol=1e-6, atol=0.0)


def test_nested_dissection_order_solves_exactly_with_less_fill():
    import scipy.sparse.linalg as spla

    from multimorph.mesh.laplacian import cotan_laplacian
    from multimorph.samples import geodesic_sphere
    from multimorph.sphere.sparse import ND_MIN_SIZE, Factor, nested_dissection, restrict

    V, F = geodesic_sphere(64)  # 40,962 vertices: above the size where the order is used
    n = len(V)
    assert n >= ND_MIN_SIZE
    V = V * (1.0 + 0.2 * np.sin(3.0 * V[:, :1]))
    order = nested_dissection(V, F)
    assert np.array_equal(np.sort(order), np.arange(n))
    L = cotan_laplacian(V, F)
    I = np.flatnonzero(np.arange(n) % 97 != 0)  # a Dirichlet problem on a subset of the vertices
    A = L[I][:, I].tocsc()
    sub = restrict(order, I, n)
    assert np.array_equal(np.sort(sub), np.arange(len(I)))
    B = np.random.default_rng(1).normal(size=(len(I), 2))
    factor = Factor(A, sub)
    assert factor.perm is not None
    X = factor.solve(B)
    assert np.abs(A @ X - B).max() < 1e-9 * np.abs(B).max()
    # fewer factor entries than SuperLU's own minimum-degree order (the point of the order)
    mmd = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    assert factor._lu.L.nnz < mmd.L.nnz


def test_ldl_factor_solves_every_shape_of_right_hand_side():
    import scipy.sparse as sp

    from multimorph.mesh.laplacian import cotan_laplacian
    from multimorph.samples import geodesic_sphere
    from multimorph.sphere.sparse import LDL

    V, F = geodesic_sphere(24)  # 5,762 vertices
    n = len(V)
    V = V * (1.0 + 0.2 * np.sin(3.0 * V[:, :1]))
    L = cotan_laplacian(V, F)
    I = np.flatnonzero(np.arange(n) % 89 != 0)  # a Dirichlet problem on a subset of the vertices
    A = L[I][:, I].tocsc()
    factor = LDL(A)
    rng = np.random.default_rng(2)
    for B in (rng.normal(size=len(I)), rng.normal(size=(len(I), 3)), np.zeros((len(I), 0))):
        X = factor.solve(B)
        assert X.shape == B.shape
        assert np.abs(A @ X - B).max(initial=0.0) < 1e-9 * np.abs(B).max(initial=1.0)
    with pytest.raises(RuntimeError):
        LDL(sp.block_diag([A, sp.csc_matrix((1, 1))], format="csc"))  # a zero pivot: singular
    # new values on the same pattern are factored on the old analysis; another pattern is refused
    B = rng.normal(size=(len(I), 2))
    A2 = (A + sp.diags(rng.uniform(0.5, 2.0, size=len(I)))).tocsc()
    assert factor.refactor(A2)
    assert np.abs(A2 @ factor.solve(B) - B).max() < 1e-9 * np.abs(B).max()
    fewer = A2.tocoo()
    gone = (fewer.row == 0) & (fewer.col > 0) | (fewer.col == 0) & (fewer.row > 0)  # vertex 0's edges
    fewer = sp.csc_matrix((fewer.data[~gone], (fewer.row[~gone], fewer.col[~gone])), shape=A2.shape)
    assert not factor.refactor(fewer)
    assert np.abs(A2 @ factor.solve(B) - B).max() < 1e-9 * np.abs(B).max()  # still A2's factor


def test_raised_weights_stay_local_on_a_mesh_with_slivers():
    # decimated-max has slivers whose negative cotan weights fold the first planar map; raising
    # only the weights at the folds (a ring more each pass) keeps the rest conformal. Below the
    # 1.79° that the reference method (big-triangle puncture, second pass on the southern
    # hemisphere) reaches on it in this measure; 1.96° when two rings are raised at once
    V, F = multimorph.read(GENUS0 / "decimated-max.obj")
    S, info = conformal_map(V, F)
    assert_bijective(S, F, len(V))
    assert 0 < info["raised_weights"] < 20
    assert info["pole_resolved"] > 0
    assert mean_angle_error_deg(V, F, S) < 1.79


@pytest.mark.parametrize("name", ["decimated-max.obj", "spot.obj"])
def test_split_meshes_are_centred_evenly_and_area_maps_reach_the_goal(name):
    # the 4:1 split leaves the surface as it was, so its conformal map must share the sphere as
    # evenly as the unsplit mesh's: on decimated-max the full centring Möbius map flips 6 slivers,
    # and a map left uncentred had mean |log area ratio| 5.6 against 0.68
    V0, F0 = multimorph.read(GENUS0 / name)
    V, F = split_4to1(V0, F0)
    assert len(F) == 4 * len(F0) and np.isclose(vertex_area_weights(V, F).sum(), vertex_area_weights(V0, F0).sum())
    S, info = multimorph.embed(V, F, method="conformal", return_info=True)
    assert_bijective(S, F, len(V))
    assert info["fallback"] is None and info["centred"] is True
    w = vertex_area_weights(V, F)
    assert np.linalg.norm(w @ S / w.sum()) < 1e-9
    S0 = multimorph.embed(V0, F0, method="conformal")
    assert mean_abs_log_area_ratio(V, F, S) <= mean_abs_log_area_ratio(V0, F0, S0) + 0.1
    assert mean_angle_error_deg(V, F, S) <= mean_angle_error_deg(V0, F0, S0) + 0.1
    # the area map, by default and started from the conformal map (from the uncentred one it
    # stalled at 0.17 on decimated-max)
    for A in (multimorph.embed(V, F), area_map(V, F, S0=S)):
        assert_bijective(A, F, len(V))
        assert mean_abs_log_area_ratio(V, F, A) <= 0.05


def with_caps(X, F, edges, eps):
    """A vertex inserted into the face on the left of each edge (i, j), at the edge's midpoint moved
    towards the face's third corner by eps times the edge length, and normalized to the sphere:
    the face splits into three, one of them a cap (an angle near 180°) that a Möbius map of the
    sphere can flip. X (n, 3), F (m, 3), edges (k, 2) -> (X', F')."""
    X, F = X.copy(), F.copy()
    for i, j in edges:  # a short loop over a few edges of a small test mesh
        hit = np.flatnonzero(((F == i) & (np.roll(F, -1, axis=1) == j)).any(axis=1))
        if len(hit) != 1:
            continue
        f = hit[0]
        tri = np.roll(F[f], -int(np.flatnonzero(F[f] == i)[0]))
        y = tri[2]
        mid = 0.5 * (X[i] + X[j])
        p = mid + eps * np.linalg.norm(X[j] - X[i]) * (X[y] - mid) / np.linalg.norm(X[y] - mid)
        m = len(X)
        X = np.vstack([X, p / np.linalg.norm(p)])
        F = np.vstack([np.delete(F, f, axis=0), [[i, j, m], [i, m, y], [m, j, y]]])
    return X, F


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), strength=st.floats(0.5, 0.95), eps=st.floats(1e-6, 1e-3))
def test_centring_never_folds_a_sliver(seed, strength, eps):
    # a map made off centre, with caps inserted in that frame: centring it bends their long edges'
    # great circles to circles, and the full centring Möbius map flips some (14 to 26 of the 40
    # here); the centred map returned must not fold
    V0, F0 = icosphere(3)
    rng = np.random.default_rng(seed)
    c = rng.normal(size=3)
    S0 = mobius.boost(V0, c * strength / np.linalg.norm(c))
    assume(np.count_nonzero(dets(S0, F0) <= 0) == 0)
    E = np.concatenate([F0[:, [0, 1]], F0[:, [1, 2]], F0[:, [2, 0]]])
    edges = E[rng.choice(len(E), size=40, replace=False)]
    S0, F = with_caps(S0, F0, edges, eps)
    V, F_check = with_caps(V0, F0, edges, eps)
    assert np.array_equal(F, F_check)
    assume(np.count_nonzero(dets(S0, F) <= 0) == 0)
    w = vertex_area_weights(V, F)
    start = np.linalg.norm(w @ S0 / w.sum())
    S, centred, folds, _ = centre_if_safe(S0, F, w)
    assert folds == 0
    assert_bijective(S, F, len(V))
    end = np.linalg.norm(w @ S / w.sum())
    # the caps the path flips are repaired as it reaches them, all the way to the centre
    assert centred and end < 1e-9
    # the pure Möbius path (no sliver repair) stops before a flip, never after
    P, repaired = centre_by_safe_steps(S0, F, w, repair=False)
    assert repaired == 0
    assert_bijective(P, F, len(V))
    assert np.linalg.norm(w @ P / w.sum()) <= start


@pytest.mark.parametrize("name", ["bunny.obj", "hammer.obj", "fandisk.obj"])
def test_edge_lengths_graph_holds_every_edge_once_with_its_length(name):
    """The shortest-path graph that places the puncture, built from the half-edges i -> j with
    i < j: against the undirected edges found by sorting all of them."""
    import scipy.sparse as sp

    from conftest import MESHES
    from multimorph.sphere.tutte import edge_lengths_graph

    V, F = multimorph.read(MESHES / "genus0" / name)
    E = np.unique(np.sort(np.stack([F.ravel(), np.roll(F, -1, axis=1).ravel()], axis=1), axis=1), axis=0)
    G = edge_lengths_graph(V, F)
    assert G.nnz == len(E) == len(F) * 3 // 2
    expected = sp.csr_matrix((np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), (E[:, 0], E[:, 1])), shape=G.shape)
    assert abs(G - expected).max() == 0.0
