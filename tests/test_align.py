"""Alignment: rigid pre-alignment of real shapes, map alignment that makes maps agree, helpers that
keep maps fold-free (rotations of maps with triangles below the float spacing, Möbius maps)."""

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from conftest import MESHES
from multimorph.correspond import align
from multimorph.correspond.grids import check_sphere_mesh, icosphere
from multimorph.correspond.remesh import remesh
from multimorph.errors import MultimorphError
from multimorph.mesh.io import read
from multimorph.mesh.laplacian import vertex_areas
from multimorph.sphere.embed import embed

SPOT = MESHES / "genus0" / "spot.obj"
LIONS = MESHES / "blendsets" / "sumner-lion-poses"


def det3(S, F):
    """Independent orientation: np.linalg.det of each face's 3x3 corner matrix."""
    return np.linalg.det(np.stack([S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]], axis=1))


def assert_fold_free(S, F):
    assert np.allclose(np.linalg.norm(S, axis=1), 1.0, atol=1e-12)
    assert (det3(S, F) > 0).all()
    check_sphere_mesh(S, F, "map")  # what remeshing checks


@pytest.fixture(scope="module")
def spot():
    V, F = read(SPOT)
    return V, F, embed(V, F, method="conformal")


def moved(V, F, seed, scale=1.0, R=None):
    """A copy of (V, F) with shuffled vertices and faces, moved by a random rigid motion (or R)
    and scaled; returns it, the old-to-new index map and the motion."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))
    W = np.empty_like(V)
    W[perm] = V
    G = perm[F][rng.permutation(len(F))]
    R = Rotation.random(random_state=seed).as_matrix() if R is None else R
    t = rng.normal(size=3)
    return scale * W @ R.T + t, G, perm, (R, t)


@pytest.mark.parametrize("seed,scale", [(1, 1.0), (3, 0.3)])
def test_rigid_align_recovers_a_random_motion(spot, seed, scale):
    V, F, _ = spot
    W, G, perm, _ = moved(V, F, seed, scale)
    transforms = align.rigid_align([(V, F), (W, G)], scale=scale != 1.0)
    assert np.array_equal(transforms[0][0], np.eye(3)) and transforms[0][2] == 1.0
    back = align.apply_rigid(W, transforms[1])
    diag = np.linalg.norm(V.max(0) - V.min(0))
    assert np.abs(back[perm] - V).max() < 1e-9 * diag
    assert transforms[1][2] == pytest.approx(1.0 / scale, rel=1e-9)


@pytest.mark.parametrize("axis", [0, 2])
def test_rigid_align_needs_the_signs_of_the_principal_axes(spot, axis):
    """A half turn about a principal axis leaves the principal frame as it is up to signs: naive
    principal axes would return the identity."""
    V, F, _ = spot
    c, axes, _, _ = align.principal_frame(V, F)
    half = Rotation.from_rotvec(np.pi * axes[:, axis]).as_matrix()
    W = (V - c) @ half.T + c
    # the moments alone cannot tell W from V
    assert np.allclose(np.abs(align.principal_frame(W, F)[1]), np.abs(axes), atol=1e-6)
    R, t, s = align.rigid_align([(V, F), (W, F)])[1]
    assert np.abs(align.apply_rigid(W, (R, t, s)) - V).max() < 1e-9
    assert np.abs(R - half.T).max() < 1e-9


def test_third_moments_fix_the_axis_signs(spot):
    V, F, _ = spot
    c, axes, moments, _ = align.principal_frame(V, F)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    assert (np.diff(moments) <= 0).all()
    skew = align._third_moments(V, F, c, axes)
    # against a dense surface sample: the two most skewed axes point to positive third moments
    from multimorph.mesh.distance import sample_surface

    X = sample_surface(V, F, 400_000, seed=5) - c
    sampled = ((X @ axes) ** 3).mean(axis=0) * align.surface_moments(V, F)[0]
    assert np.allclose(skew, sampled, rtol=0.05, atol=1e-3 * np.abs(sampled).max())
    order = np.argsort(-np.abs(skew) / moments**1.5)
    assert (skew[order[:2]] > 0).all()


def test_surface_moments_match_a_dense_sample(spot):
    V, F, _ = spot
    from multimorph.mesh.distance import sample_surface

    area, c, M = align.surface_moments(V, F)
    X = sample_surface(V, F, 400_000, seed=1)
    assert np.allclose(c, X.mean(axis=0), atol=2e-3)
    assert np.allclose(M, np.cov(X.T, bias=True), atol=2e-3 * np.abs(M).max())


def angles(A, B):
    return np.arccos(np.clip(np.einsum("ij,ij->i", A, B), -1.0, 1.0))


@pytest.mark.parametrize("mode", ["rigid", "auto"])
def test_maps_of_two_copies_agree_after_alignment(spot, mode):
    """The same mesh twice, the copy shuffled and moved in space, its map rotated another way:
    after alignment vertex v of the first and its copy sit at the same sphere point."""
    V, F, S = spot
    W, G, perm, _ = moved(V, F, 7)
    Q = Rotation.random(random_state=11).as_matrix()
    S2 = np.empty_like(S)
    S2[perm] = S @ Q.T
    before = angles(S, S2[perm])
    assert np.median(before) > 0.5
    maps = align.align_for_remesh([(V, F), (W, G)], [S, S2], mode=mode)
    for m, faces in zip(maps, (F, G)):
        assert_fold_free(m, faces)
    after = angles(maps[0], maps[1][perm])
    assert np.median(after) < 1e-3 and after.max() < 1e-2


def lion_pair(pose):
    """lion-reference and lion-<pose> shuffled and moved: (V0, F0), (W, G) and the motion (R, t)."""
    V0, F0 = read(LIONS / "lion-reference.obj")
    V1, F1 = read(LIONS / f"lion-{pose:02d}.obj")
    W, G, _, motion = moved(V1, F1, 4)
    return (V0, F0), (W, G), V1, motion


def correspondence_error(lions, maps):
    """Mean distance, relative to the diagonal, between where a grid vertex lands on the moved
    pose and where the true correspondence (the poses share faces) carries its place on the
    reference, for the remesh of `lion_pair`'s shapes through `maps` (on the grid as it is: moving
    its vertices onto creases would change where the maps are compared, not how well they agree)."""
    from multimorph.mesh.distance import point_mesh_distance

    (V0, F0), (W, G), V1, (R, t) = lions
    ms, _ = remesh([(V0, F0), (W, G)], maps, grid="ico:3", samples=0, features=0)
    _, q, f = point_mesh_distance(ms.P[0], V0, F0, return_closest=True)
    T = V0[F0[f]]
    # barycentric coordinates of q in its face
    v0, v1, v2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0], q - T[:, 0]
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    bv, bw = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    B = np.stack([1 - bv - bw, bv, bw], axis=1)
    truth = np.einsum("kj,kjc->kc", B, V1[F0[f]]) @ R.T + t
    return float(np.mean(np.linalg.norm(ms.P[1] - truth, axis=1)) / np.linalg.norm(np.ptp(V1, axis=0)))


@pytest.mark.parametrize("pose, bound", [(3, 0.04), (5, 0.04), (9, 0.09)])
def test_auto_aligns_two_lion_poses_better_than_none(pose, bound):
    """Two poses of the lion, embedded as unrelated meshes: the true correspondence is known, and
    remeshed through aligned maps a grid vertex lands near its true place on the other pose.
    Poses 5 and 9 are the ones whose rigid pre-alignment turns the body around (ICP of the
    surfaces fits them better back to front), which alignment by the conformal factor avoids."""
    lions = lion_pair(pose)
    meshes = list(lions[:2])
    maps = [embed(V, F, method="conformal") for V, F in meshes]
    mean_error = lambda m: correspondence_error(lions, m)  # noqa: E731
    unaligned = mean_error([align.stable_normalize(m) for m in maps])
    aligned = mean_error(align.align_for_remesh(meshes, maps, mode="auto"))
    assert unaligned > 0.1
    assert aligned < bound


@functools.lru_cache(maxsize=None)
def lion_area_maps(pose):
    """lion_pair(pose) with the area and the conformal maps of both shapes."""
    lions = lion_pair(pose)
    meshes = list(lions[:2])
    return lions, [embed(V, F, method="area") for V, F in meshes], [embed(V, F, method="conformal") for V, F in meshes]


def test_area_maps_of_two_lion_poses_take_the_rotation_their_conformal_factors_agree_on(monkeypatch):
    """Area maps of two poses, aligned through their conformal maps: the rotation fitted to the
    conformal partners and then polished so that the conformal factors agree on the area maps
    puts a grid vertex nearer its true place than the fitted rotation alone (4.8 % against 9.0 %;
    on a machine whose round-off gave other area maps, under 8 % against over 10 %)."""
    lions, maps, conformal = lion_area_maps(5)
    meshes = list(lions[:2])
    polished = correspondence_error(lions, align.align_for_remesh(meshes, maps, conformal=conformal))
    monkeypatch.setattr(align, "_polish_rotation", lambda R, ref, S, f: R)
    fitted = correspondence_error(lions, align.align_for_remesh(meshes, maps, conformal=conformal))
    assert polished < min(0.08, 0.8 * fitted)


@functools.lru_cache(maxsize=None)
def lion_consistent_maps(pose):
    """lion_pair(pose) embedded as make_compatible embeds a set (`embed_for_alignment`)."""
    from multimorph.correspond.compatible import embed_for_alignment

    lions = lion_pair(pose)
    return lions, embed_for_alignment(list(lions[:2]), ["reference", "pose"])


def test_area_maps_started_from_the_aligned_conformal_maps_agree_better():
    """compatible.embed_for_alignment: the two poses' area maps flowed from their conformal maps,
    aligned by their fields, put a grid vertex nearer its true place than area maps made shape by
    shape, through the same alignment (lion-03 at ico:3: 7.4 % -> 3.9 %; 7.1 % -> 2.9 % on a
    machine whose round-off gave other area maps)."""
    lions, maps, conformal = lion_area_maps(3)
    meshes = list(lions[:2])
    own = correspondence_error(lions, align.align_for_remesh(meshes, maps, conformal=conformal))
    _, (embedded, starts, aligned) = lion_consistent_maps(3)
    assert aligned and all(info["fallback"] is None and info["area_distortion"] <= 0.05 for _, info in embedded)
    consistent = correspondence_error(
        lions, align.align_for_remesh(meshes, [S for S, _ in embedded], conformal=starts, conformal_aligned=True))
    assert consistent < min(0.045, 0.6 * own)


def test_landmarks_move_maps_aligned_through_their_fields_by_the_warp_alone():
    """With 8 landmarks after the alignment through the fields, only the warp moves the maps: it
    makes the landmarks coincide and keeps the agreement the fields found, which a rotation and a
    Möbius map fitted to the landmarks first partly undo (lion-03 at ico:3: 3.7 % against 4.2 %;
    2.7 % against 3.3 % on a machine whose round-off gave other area maps)."""
    from multimorph.correspond.landmarks import align_to_landmarks, farthest_points

    lions, (embedded, starts, _) = lion_consistent_maps(3)
    (V0, F0), (W, G) = lions[:2]
    perm = moved(*read(LIONS / "lion-03.obj"), 4)[2]  # lion_pair's shuffle: vertex v is perm[v]
    marks = farthest_points(V0, 8, start=int(np.argmax(np.linalg.norm(V0 - V0.mean(axis=0), axis=1))))
    landmarks = [marks, perm[marks]]
    maps = align.align_for_remesh([(V0, F0), (W, G)], [S for S, _ in embedded], conformal=starts,
                                  conformal_aligned=True)
    warped = align_to_landmarks([F0, G], maps, landmarks, aligned=True)
    fitted = align_to_landmarks([F0, G], maps, landmarks)
    for out in (warped, fitted):
        assert np.array_equal(out[0][marks], out[1][perm[marks]])
        for S, F in zip(out, (F0, G)):
            assert_fold_free(S, F)
    assert correspondence_error(lions, warped) < min(0.04, 0.92 * correspondence_error(lions, fitted))
    # the same as align_for_remesh with the landmarks
    marked = align.align_for_remesh([(V0, F0), (W, G)], [S for S, _ in embedded], landmarks=landmarks,
                                    conformal=starts, conformal_aligned=True)
    assert all(np.array_equal(a, b) for a, b in zip(marked, warped))


def test_warp_brings_two_lion_poses_closer_and_keeps_their_area_maps_even():
    """--align warp, on the maps make_compatible aligns (area maps started from the aligned
    conformal maps): after the rotation, the second area map is warped so that the conformal
    factors agree, then relaxed to equal area again: nearer the true correspondence than auto,
    fold-free, and as even as an area map must be. The area maps are chaotic in round-off, so the
    pair is also taken with its coordinates scaled by 1 + 1e-15, 3e-15 and 1e-14, which gives
    other area maps: pose 3 at ico:3, warped / auto 0.95, 0.85, 0.94, 0.81 (and 0.99, 0.83, 0.85,
    0.78 with the chart matrices summed in another order, which was tried)."""
    from multimorph.correspond.compatible import embed_for_alignment
    from multimorph.sphere.quality import log_area_ratios

    (V0, F0), (W, G), V1, (R, t) = lion_pair(3)
    ratios = []
    for s in (1.0, 1 + 1e-15, 1 + 3e-15, 1 + 1e-14):
        lions = ((V0 * s, F0), (W * s, G), V1 * s, (R, t * s))
        meshes = list(lions[:2])
        embedded, starts, aligned = embed_for_alignment(meshes, ["reference", "pose"])
        assert aligned
        maps = [S for S, _ in embedded]
        auto = align.align_for_remesh(meshes, maps, mode="auto", conformal=starts, conformal_aligned=True)
        warped = align.align_for_remesh(meshes, maps, mode="warp", conformal=starts, conformal_aligned=True)
        assert np.array_equal(warped[0], auto[0])
        assert_fold_free(warped[1], meshes[1][1])
        assert np.mean(np.abs(log_area_ratios(*meshes[1], warped[1]))) <= 0.05
        ratios.append(correspondence_error(lions, warped) / correspondence_error(lions, auto))
    assert max(ratios) < 1.0 and np.mean(ratios) < 0.92, ratios


def test_area_field_tells_conformal_maps_from_area_maps():
    """The log area ratio is the conformal factor of a conformal map (spread well above the
    threshold, so the field aligns them) and nearly flat on an area-preserving map (below it, so
    alignment falls back to the shapes' positions). The centred map has its area centroid at the
    origin."""
    V, F = read(MESHES / "genus0" / "spot.obj")
    spreads = {}
    for method in ("conformal", "area"):
        S = embed(V, F, method=method)
        w, Sc, f = align.area_field(V, F, S)
        assert np.linalg.norm(w @ Sc) / w.sum() < 1e-6
        assert (f >= align.FIELD_CLIP[0]).all() and (f <= align.FIELD_CLIP[1]).all()
        spreads[method] = float(np.sqrt(np.average((f - np.average(f, weights=w)) ** 2, weights=w)))
        params = align.field_params([(V, F), (V, F)], [S, S])
        assert (params is not None) == (method == "conformal")
    assert spreads["conformal"] > 2 * align.FIELD_MIN_SPREAD > 4 * spreads["area"]


def test_mode_none_keeps_the_maps_and_unknown_modes_fail(spot):
    V, F, S = spot
    out = align.align_for_remesh([(V, F), (V, F)], [S, S], mode="none")
    assert all(np.array_equal(o, align.stable_normalize(S)) for o in out)
    with pytest.raises(MultimorphError, match="unknown mode 'best'"):
        align.align_for_remesh([(V, F)], [S], mode="best")


def squeezed_icosphere(level=4, radius=0.5, power=30):
    """A fold-free map whose triangles around the north pole are far below the float spacing (as
    conformal maps of long limbs are): an icosphere with a vertex at the pole, squeezed radially
    in the pole's gnomonic chart by rho -> radius (rho / radius)**power. Near the pole the tiny
    coordinates are still resolved; anywhere else they would not be."""
    S, F = icosphere(level)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(S[0], z)
    Q = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.arccos(S[0] @ z)).as_matrix()
    S = align.stable_normalize(S @ Q.T)
    S[0] = z
    g = S[:, :2] / S[:, 2:3]
    rho = np.linalg.norm(g, axis=1)
    inside = (S[:, 2] > 0) & (rho < radius)
    g[inside] *= ((rho[inside] / radius) ** power)[:, None]
    X = S.copy()
    X[inside] = align.stable_normalize(np.c_[g[inside], np.ones(int(inside.sum()))])
    return align.stable_normalize(X), F


def test_rotating_a_map_below_the_float_spacing_stays_fold_free():
    X, F = squeezed_icosphere()
    assert (det3(X, F) > 0).all() and det3(X, F).min() < 1e-40
    R = Rotation.from_rotvec([0.7, -1.1, 0.4]).as_matrix()
    naive = X @ R.T
    assert (det3(naive, F) <= 0).sum() > 0  # the plain rotation folds some
    out = align.transform_map(X, F, R=R)
    assert_fold_free(out, F)
    # away from the squeezed cap the map is exactly the rotated one
    far = np.linalg.norm(X - [0.0, 0.0, 1.0], axis=1) > 0.6
    assert np.abs(out[far] - naive[far]).max() < 1e-15
    # and the cap stays where the rotation puts it
    assert np.linalg.norm(out[~far] - naive[~far], axis=1).max() < 0.6


def test_condition_map_search_finds_the_ring_count_of_the_one_ring_steps(monkeypatch):
    """Large regions double and bisect back instead of growing one ring per sparse solve; on a
    rotated squeezed cap (good from the fourth ring) both find the same fit."""
    import scipy.sparse.linalg as sla

    X, F = squeezed_icosphere(level=5)
    Y = align.stable_normalize(X @ Rotation.from_rotvec([0.7, -1.1, 0.4]).as_matrix().T)
    assert (det3(Y, F) <= 0).any()
    splu, solved = sla.splu, []
    monkeypatch.setattr(sla, "splu", lambda K: solved.append(K.shape[0]) or splu(K))
    monkeypatch.setattr(align, "CONDITION_STEP_VERTICES", 10**9)
    step = align.condition_map(Y, F)
    steps = list(solved)
    solved.clear()
    monkeypatch.setattr(align, "CONDITION_STEP_VERTICES", 0)
    search = align.condition_map(Y, F)
    assert np.array_equal(step, search)
    assert_fold_free(search, F)
    assert align.orientation(search, F).min() >= align.MIN_DET
    # one ring per solve until good; the search overshoots the final region and bisects back
    assert len(steps) > 2 and all(a < b for a, b in zip(steps, steps[1:]))
    assert solved[0] == steps[0] and max(solved) > steps[-1] and solved[-1] == steps[-1]
    assert int((search != Y).any(axis=1).sum()) <= steps[-1]


@settings(max_examples=25, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0),
       st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))  # fmt: skip
def test_mobius_inverse_and_fit(a, b, c, x, y, z):
    S, _ = icosphere(2)
    p = np.array([a, b, c, x, y, z])
    M = align.mobius(S, p)
    assert np.allclose(np.linalg.norm(M, axis=1), 1.0)
    assert np.allclose(align._inverse_points(M, p), S, atol=1e-9)
    # orientation preserving: small triangles keep their sign
    Sf, Ff = icosphere(4)
    assert (det3(align.mobius(Sf, p), Ff) > 0).all()
    fitted = align.fit_mobius(S, M)
    assert np.abs(align.mobius(S, fitted) - M).max() < 1e-6


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(3, 60))
def test_kabsch_recovers_rotations(seed, k):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, 3))
    R = Rotation.random(random_state=seed).as_matrix()
    assert np.allclose(align.kabsch(A, A @ R.T), R, atol=1e-9)


def test_quasi_uniform_rotations_cover_so3():
    Rs = align.quasi_uniform_rotations(4096)
    assert np.allclose(np.einsum("rij,rkj->rik", Rs, Rs), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(Rs), 1.0)
    probes = Rotation.random(200, random_state=3).as_matrix()
    # every probe rotation is within 20 degrees of one of them
    cos = (np.einsum("pij,rij->pr", probes, Rs) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos.max(axis=1), -1, 1))).max() < 20


def test_make_compatible_moves_shapes_into_the_first_frame():
    """A letter G and a shuffled copy turned and shifted in space: the maps pair vertex v with its
    copy (up to how the embeddings of the shuffled copy differ: 2 % of the diagonal on average), and the copy is moved back, so
    that the remeshed shapes coincide (a blend of the two is the G, not an average of two
    placements). The motion is in the report."""
    from multimorph.correspond.compatible import make_compatible
    from multimorph.samples import make

    V, F = make("letter_g", 24)  # no symmetry: the motion is unique
    W, G, perm, (R, t) = moved(V, F, 3)
    ms, report = make_compatible([(V, F), (W, G)], ["a", "b"], grid="ico:3")
    diag = np.linalg.norm(V.max(0) - V.min(0))
    assert np.linalg.norm(ms.P[1] - ms.P[0], axis=1).mean() < 0.03 * diag
    motion = report["motions"][1]
    assert np.allclose(np.array(motion["rotation"]) @ R, np.eye(3), atol=0.05)
    assert report["motions"][0]["rotation"] == np.eye(3).tolist()


def _angles(A, B):
    return np.arccos(np.clip(np.einsum("ij,ij->i", A, B), -1.0, 1.0))


def test_is_round_tells_spheres_from_other_shapes():
    S, F = icosphere(3)
    w = np.ones(len(S))
    assert align.is_round(2.5 * S + [1.0, -2.0, 3.0], w)
    assert not align.is_round(S * [1.0, 1.0, 1.01], w)
    V, G = read(SPOT)
    assert not align.is_round(V, np.ones(len(V)))


def test_a_round_sphere_among_conformal_maps_keeps_the_field_alignment(spot, monkeypatch):
    """A sphere's conformal field is flat, yet the field search still aligns the other maps, and
    the sphere gets no search at all (any rotation fits it)."""
    V, F, S = spot
    Q = Rotation.random(random_state=5).as_matrix()
    G, GF = icosphere(3)
    R = Rotation.random(random_state=6).as_matrix()
    Gmap = align.stable_normalize(G @ R.T)

    def no_fallback(*args):
        raise AssertionError("the slow path was taken")

    monkeypatch.setattr(align, "_fallback_rotation", no_fallback)
    params = align.field_params([(V, F), (V, F), (3.0 * G, GF)], [S, S @ Q.T, Gmap])
    assert params is not None
    A, B = align.mobius(S, params[0]), align.mobius(S @ Q.T, params[1])
    assert _angles(A, B).max() < 1e-3
    # turned like the reference's map from the reference's directions: back in space, the sphere's
    # map points where its surface does
    R0 = align.direction_rotation(V, F, align.area_field(V, F, S)[1])
    assert _angles(align.mobius(Gmap, params[2]) @ R0.T, G).max() < 1e-2


def test_a_shape_without_a_field_among_shapes_with_one_is_aligned_by_position(spot):
    """Spot's area map (flat field, not round) next to its conformal map: aligned by the shapes'
    positions, nearly as well as the best rotation between the two maps (known here, since both
    map the same vertices)."""
    V, F, S = spot
    A = embed(V, F, method="area")
    Q = Rotation.random(random_state=7).as_matrix()
    params = align.field_params([(V, F), (V, F)], [S, A @ Q.T])
    assert params is not None
    X, Y = align.mobius(S, params[0]), align.mobius(A @ Q.T, params[1])
    w = vertex_areas(V, F)
    best = A @ Q.T @ align.kabsch(A @ Q.T, X, w).T
    assert np.average(_angles(X, A @ Q.T), weights=w) > 0.5
    assert np.average(_angles(X, Y), weights=w) < 1.5 * np.average(_angles(X, best), weights=w) + 0.02


def test_parallel_map_matches_the_loop_and_passes_errors_back(monkeypatch):
    from multimorph.correspond import parallel

    monkeypatch.setattr(parallel, "WORKERS", 2)
    data = np.random.default_rng(3).normal(size=(5, 100))
    expect = [np.sort(x) for x in data]
    got = parallel.parallel_map(lambda k: np.sort(data[k]), 5)
    assert all(np.array_equal(a, b) for a, b in zip(got, expect))

    def fail(k):
        if k == 3:
            raise MultimorphError("shape3: cannot")
        return k

    with pytest.raises(MultimorphError, match="shape3: cannot"):
        parallel.parallel_map(fail, 5)


def test_parallel_map_hands_out_the_largest_jobs_first_and_keeps_the_index_order():
    """With sizes, the two largest of four jobs start first on two workers (each job sleeps, so the
    other two wait for a free worker); the results come back in index order all the same."""
    import time

    from multimorph.correspond import parallel

    def job(k):
        start = time.monotonic()
        time.sleep(0.5)  # far longer than a worker takes to start
        return k, start

    for sizes, first in (([1, 2, 3, 4], {2, 3}), ([4, 3, 2, 1], {0, 1}), ([3, 1, 4, 2], {0, 2})):
        out = parallel.parallel_map(job, 4, workers=2, sizes=sizes)
        assert [k for k, _ in out] == [0, 1, 2, 3]
        starts = [t for _, t in out]
        assert max(starts[k] for k in first) < min(starts[k] for k in set(range(4)) - first)


def test_alignment_in_worker_processes_equals_the_sequential_one(spot, monkeypatch):
    V, F, S = spot
    Q = Rotation.random(random_state=8).as_matrix()
    meshes, maps = [(V, F), (V, F)], [S, S @ Q.T]
    one = align.align_for_remesh(meshes, maps)
    monkeypatch.setattr(align, "PARALLEL_MIN_VERTICES", 0)
    two = align.align_for_remesh(meshes, maps)
    assert all(np.array_equal(a, b) for a, b in zip(one, two))


def test_area_maps_with_conformal_maps_given_are_aligned_through_them(spot, monkeypatch):
    """Given the shapes' conformal maps, area maps are aligned through them (`assisted_params`),
    never by their own fields: an uneven area map of a limbed shape has some field, which says
    nothing about where its parts are. The result is the assisted rotation of each map."""
    V, F, C = spot
    A = embed(V, F, method="area")
    Q = Rotation.random(random_state=8).as_matrix()
    maps = [A, align.stable_normalize(A @ Q.T)]
    seen = []
    real = align.field_params
    monkeypatch.setattr(align, "field_params", lambda meshes, ms, **kw: seen.append(ms) or real(meshes, ms, **kw))
    out = align.align_for_remesh([(V, F), (V, F)], maps, conformal=[C, C])
    assert seen and all(not np.allclose(ms[1], maps[1]) for ms in seen)
    # both maps of the same vertices end up on each other (the copy turned back by Q^T)
    assert _angles(out[0], out[1]).max() < 1e-2
    assert_fold_free(out[1], F)


def test_a_boost_that_folds_beyond_repair_falls_back_to_its_rotation(spot, monkeypatch):
    V, F, S = spot
    params = np.r_[0.3, -0.2, 0.1, 0.5, 0.0, 0.0]
    real = align.transform_map

    def no_boost(S, F, R=None, params=None, name="map"):
        if params is not None and np.any(params[3:]):
            raise MultimorphError(f"{name}: the aligned sphere map folds and cannot be repaired")
        return real(S, F, R=R, params=params, name=name)

    monkeypatch.setattr(align, "transform_map", no_boost)
    out = align._moved_map(S, F, params, "spot")
    R = Rotation.from_rotvec(params[:3]).as_matrix()
    assert _angles(out, align.stable_normalize(S) @ R.T).max() < 1e-6


def test_field_warp_undoes_a_smooth_twist_of_a_map_and_never_folds(spot):
    """Spot's conformal map against itself twisted about the z axis (an angle growing with the
    height, fold-free): warping the twisted map by spot's own field towards the untwisted one
    brings the field's values back towards where they were, and every step stays fold-free."""
    from multimorph.correspond.warp import field_warp

    V, F, S = spot
    f = align.area_field(V, F, S)[2]
    angle = 0.15 * S[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    twisted = align.stable_normalize(np.stack([c * S[:, 0] - s * S[:, 1], s * S[:, 0] + c * S[:, 1], S[:, 2]], axis=1))
    assert_fold_free(twisted, F)
    reference = align._FieldReader(F, S, f)
    warped = field_warp(twisted, F, f, reference)
    assert_fold_free(warped, F)
    before = np.mean((reference(twisted) - f) ** 2)
    after = np.mean((reference(warped) - f) ** 2)
    assert after < 0.75 * before
    assert np.median(angles(warped, S)) < 0.75 * np.median(angles(twisted, S))


def assert_ready_for_remesh(S, F):
    """What `remesh(..., check_maps=False)` takes on trust: every face positive by the plain
    determinant, also once normalized again, and at least MIN_DET by the well-conditioned one
    (else remesh's check would re-embed it)."""
    assert align.is_fold_free(S, F)
    assert (align.orientation_pair(S, F)[0] >= align.MIN_DET).all()


def test_mode_none_conditions_maps_below_the_float_spacing():
    """Mode none moves no map, but leaves it as every other mode does: a cap of triangles below the
    float spacing (determinants below MIN_DET) re-embedded, so that remeshing can
    take the maps without checking them again, with the same result as after its own check."""
    X, F = squeezed_icosphere()
    assert (align.orientation_pair(X, F)[0] < align.MIN_DET).any()
    V = icosphere(4)[0]
    out = align.align_for_remesh([(V, F), (V, F)], [X, X], mode="none")
    for S in out:
        assert_ready_for_remesh(S, F)
    far = np.linalg.norm(X - [0.0, 0.0, 1.0], axis=1) > 0.6
    assert np.abs(out[0][far] - X[far]).max() < 1e-15  # away from the cap the map stays
    checked, report = remesh([(V, F), (V, F)], [X, X], grid="ico:3", features=None)
    trusted, report_trusted = remesh([(V, F), (V, F)], out, grid="ico:3", features=None, check_maps=False)
    assert np.array_equal(checked.P, trusted.P)
    assert report["shapes"][0]["hausdorff"] == report_trusted["shapes"][0]["hausdorff"]


@pytest.mark.parametrize("mode", ["none", "rigid", "auto", "warp"])
def test_every_mode_leaves_the_maps_as_remesh_takes_them_unchecked(mode):
    """The maps of every alignment mode, with and without landmarks, need nothing of remesh's
    check: remeshed unchecked (as make_compatible does), they give the checked result."""
    lions, (embedded, starts, aligned) = lion_consistent_maps(3)
    meshes, maps = list(lions[:2]), [S for S, _ in embedded]
    from multimorph.correspond.landmarks import farthest_points

    V1, F1 = read(LIONS / "lion-03.obj")
    perm = moved(V1, F1, 4)[2]  # as lion_pair shuffles the pose
    first = farthest_points(meshes[0][0], 4)
    marks = [first, perm[first]]
    for landmarks in (None, marks):
        out = align.align_for_remesh(meshes, maps, mode=mode, landmarks=landmarks, conformal=starts,
                                     conformal_aligned=aligned)
        for S, (_, F) in zip(out, meshes):
            assert_ready_for_remesh(S, F)
        checked, _ = remesh(meshes, out, grid="ico:3", samples=0)
        trusted, _ = remesh(meshes, out, grid="ico:3", samples=0, check_maps=False)
        # up to the last bits: the check normalizes the warped maps once more
        assert np.abs(checked.P - trusted.P).max() <= 1e-12 * np.abs(checked.P).max()
