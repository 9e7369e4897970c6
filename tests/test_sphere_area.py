"""Area-preserving sphere maps: bijective on every kind of input, and even.

Every check is computed here, independently of multimorph's own measures: orientation by numpy's
det, solid angles by Girard's spherical excess from corner angles.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import multimorph
from multimorph.errors import MeshTopologyError
from multimorph.samples import ellipsoid, icosphere
from multimorph.sphere import authalic
from multimorph.sphere.authalic import area_map

from conftest import MESHES
from test_foldfree import excess

GOAL = 0.05  # mean |log area ratio| the issue asks for


def mesh_areas(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


def check(V, F, S, goal=GOAL):
    """The guarantees and the goal, measured here. Returns the mean |log area ratio|."""
    assert S.shape == V.shape
    assert np.all(np.isfinite(S))
    assert np.allclose(np.linalg.norm(S, axis=1), 1.0, atol=1e-12)
    det = np.linalg.det(S[F])
    assert np.count_nonzero(det <= 0) == 0, "folded faces"
    omega = excess(S, F)
    assert abs(omega.sum() - 4 * np.pi) <= 1e-6 * 4 * np.pi
    a = mesh_areas(V, F)
    ratio = np.log((omega / omega.sum()) / (a / a.sum()))
    d = float(np.mean(np.abs(ratio)))
    if goal is not None:
        assert d <= goal, f"mean |log area ratio| {d:.4f} > {goal}"
    return d


@pytest.mark.parametrize("name", ["spot.obj", "bunny.obj", "hand_closed.obj"])
def test_real_meshes(name):
    V, F = multimorph.read(MESHES / "genus0" / name)
    check(V, F, area_map(V, F))


def test_a_lion_pose_whose_limbs_the_band_map_squeezes():
    """lion-07: its start leaves a mean |log area ratio| of 3.7, and stretch steps that aim at the
    full target at once are cut to 0.1-15 % of their length by the fold-safe step (0.23 when the
    iterations ran out); aiming partway reaches the goal."""
    V, F = multimorph.read(MESHES / "blendsets" / "sumner-lion-poses" / "lion-07.obj")
    check(V, F, area_map(V, F))


def test_a_lion_pose_that_gains_slowly_from_its_conformal_start(monkeypatch):
    """lion-08 from its conformal start alone (its band maps, tried first, untangle since a ring
    of folds is filled to a disk): there the stretch steps gain only 1-3 % an iteration, and the
    runs still reach the goal."""
    monkeypatch.setattr(authalic, "BLENDS", ())
    monkeypatch.setattr(authalic, "RETRY_BLENDS", ())
    V, F = multimorph.read(MESHES / "blendsets" / "sumner-lion-poses" / "lion-08.obj")
    check(V, F, area_map(V, F))


@pytest.mark.parametrize("pose, seed", [(7, 4), (6, 12)])
def test_a_lion_pose_with_its_vertices_shuffled(pose, seed):
    """Lion poses shuffled and moved as the alignment tests do (other poles for their band maps,
    whose folds then form a ring round one of them): lion-07 reached no goal and embed fell back
    to the conformal map; lion-06 ended at 0.150 after 24 s. Now both reach the goal."""
    from test_align import moved

    W, G, _, _ = moved(*multimorph.read(MESHES / "blendsets" / "sumner-lion-poses" / f"lion-{pose:02d}.obj"), seed)
    check(W, G, area_map(W, G))


def test_a_run_whose_faces_stop_tiling_the_sphere_is_dropped(monkeypatch):
    """The shuffled lion-07 from its conformal start alone: a Newton step, each vertex moved as far
    as its own faces stay oriented, carried an edge's corners to antipodal points; every face kept
    its orientation, but the solid angles no longer summed to 4π, and the map was refused at the
    end ("lost its bijectivity"). Such a step is declined, and a run that ends so is dropped."""
    from test_align import lion_pair

    monkeypatch.setattr(authalic, "BLENDS", ())
    monkeypatch.setattr(authalic, "RETRY_BLENDS", ())
    W, G = lion_pair(7)[1]
    check(W, G, area_map(W, G), goal=None)


def test_elongated_ellipsoid():
    V, F = ellipsoid((1.0, 1.0, 30.0))
    check(V, F, area_map(V, F))


@pytest.mark.parametrize("shape, aspect", [("capsule", 30.0), ("hose", 30.0), ("pin", 10.0), ("pin", 30.0), ("glass", None)])
def test_sample_tubes(shape, aspect):
    # the pin's neck and the glass's stem are thin tubes of rings with few vertices: their
    # triangles span up to 60 degrees of longitude, where great circles bulge past the next ring
    from multimorph.samples import make

    V, F = make(shape, 32, aspect) if aspect else make(shape, 32)
    check(V, F, area_map(V, F))


def test_hammer_start_is_fold_free():
    # the full hammer run (30k vertices, aspect 12, angles down to 0.24 degrees) belongs to the
    # benchmark, bench/embed_area.py; here its start and a first step, which keep every guarantee
    V, F = multimorph.read(MESHES / "genus0" / "hammer.obj")
    S = area_map(V, F, tol=0.45, max_iter=1)
    assert check(V, F, S, goal=None) <= 0.45


def thin_triangle_mesh():
    """A sphere whose every face is split in three at a point next to one edge: slivers with
    smallest angles well under 1 degree."""
    V, F = icosphere(3)
    w = np.array([0.495, 0.495, 0.01])
    P = (V[F] * w[None, :, None]).sum(axis=1)
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    c = len(V) + np.arange(len(F))
    V = np.vstack([V, P])
    F = np.concatenate([np.stack([F[:, 0], F[:, 1], c], 1), np.stack([F[:, 1], F[:, 2], c], 1),
                        np.stack([F[:, 2], F[:, 0], c], 1)])
    return V * np.array([1.0, 1.0, 3.0]), F


def test_thin_triangles():
    V, F = thin_triangle_mesh()
    e = [V[F[:, (k + 1) % 3]] - V[F[:, k]] for k in range(3)]
    smallest = min(
        np.degrees(np.arccos(np.clip(np.sum(e[k] * -e[(k + 2) % 3], 1)
                                     / np.linalg.norm(e[k], axis=1) / np.linalg.norm(e[(k + 2) % 3], axis=1), -1, 1))).min()
        for k in range(3))
    assert smallest < 1.0
    check(V, F, area_map(V, F))


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(2, 8), st.floats(0.3, 1.5))
def test_random_star_shaped_bumpy_shapes(seed, bumps, height):
    rng = np.random.default_rng(seed)
    V, F = icosphere(3)
    centres = rng.normal(size=(bumps, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    width = rng.uniform(0.2, 0.5, size=bumps)
    r = 1.0 + height * np.exp(-(1.0 - V @ centres.T) / width ** 2).sum(axis=1)
    V = V * r[:, None] * rng.uniform(0.5, 2.0, size=3)
    check(V, F, area_map(V, F))


def test_progress_is_reported_and_ends_at_one():
    V, F = ellipsoid((1.0, 1.0, 10.0), 3)
    seen = []
    area_map(V, F, progress=seen.append)
    assert seen[0] == 0.0 and seen[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in seen)


def test_a_run_that_ends_far_from_the_goal_is_tried_again(monkeypatch):
    """Where the stretch steps stall far from equal area (a pin of aspect 30 at 0.40 from its band
    map on one machine, at 0.03 on another), they run again: from where they stopped, then from
    the other starts. Here every first run is made to fail (it returns its start): the map still
    reaches the goal, from its second run on, and the progress never goes back."""
    V, F = ellipsoid((1.0, 1.0, 10.0), 3)
    runs = []
    even_out = authalic._even_out

    def failing_first(S, F, target, *rest):
        runs.append(authalic._distortion(S, F, target))
        return (S, runs[-1]) if len(runs) == 1 else even_out(S, F, target, *rest)

    monkeypatch.setattr(authalic, "_even_out", failing_first)
    seen = []
    d = check(V, F, area_map(V, F, progress=seen.append))
    assert len(runs) == 2 and runs[0] == runs[1] > authalic.RETRY_ABOVE >= d
    assert seen == sorted(seen) and seen[-1] == 1.0


def test_the_most_even_of_the_runs_is_kept(monkeypatch):
    """When no run reaches RETRY_ABOVE, at most 1 + RETRIES run, and the most even map is kept."""
    V, F = ellipsoid((1.0, 1.0, 10.0), 3)
    results = []
    even_out = authalic._even_out

    def far(S, F, target, axis, order, color, tol, max_iter, advance):
        # every run stops early, after another number of iterations, and says it ended far
        S, d = even_out(S, F, target, axis, order, color, tol, 1 + len(results), advance)
        results.append((d, S))
        return S, d + 1.0

    monkeypatch.setattr(authalic, "_even_out", far)
    S = area_map(V, F)
    assert len(results) == 1 + authalic.RETRIES
    best = min(results, key=lambda r: r[0])
    assert np.array_equal(S, best[1])


@pytest.fixture
def untangled(monkeypatch):
    """The maps (a list, filled as they come) that the area map's untangling is asked to repair."""
    calls = []
    untangle = authalic.foldfree.untangle

    def recording(S, F, **kw):
        calls.append(S)
        return untangle(S, F, **kw)

    monkeypatch.setattr(authalic.foldfree, "untangle", recording)
    return calls


def test_a_degenerate_start_gives_way_to_the_own_starts_without_untangling(untangled):
    """fallback=True: a start squeezed into a point (every face flatter than untangling accepts)
    is passed over at once, and the map is the one the own starts give, bit for bit."""
    V, F = ellipsoid((1.0, 1.0, 3.0), 3)
    squeezed = V / np.linalg.norm(V, axis=1, keepdims=True) * 1e-9 + np.array([0.0, 0.0, 1.0])
    S = area_map(V, F, S0=squeezed, fallback=True)
    assert not any(np.array_equal(X, squeezed) for X in untangled)
    assert np.array_equal(S, area_map(V, F))
    with pytest.raises(MeshTopologyError):
        area_map(V, F, S0=squeezed)


def test_a_conformal_start_flattened_on_its_limbs_is_passed_over_without_untangling(untangled):
    """The conformal map of a pin of aspect 30 squeezes 41 % of its faces below what untangling
    accepts: as a start it is refused at once (untangling it failed after 7 s; the area map comes
    from the next start, which test_sample_tubes checks)."""
    from multimorph.samples import make
    from multimorph.sphere.conformal import conformal_map

    V, F = make("pin", aspect=30.0)
    C, _ = conformal_map(V, F)
    assert np.mean(np.linalg.det(C[F]) <= authalic.foldfree._min_det(F)) > 0.3
    with pytest.raises(MeshTopologyError, match="conformal map is degenerate on too many faces"):
        authalic._conformal_start(V, F, "pin", authalic.foldfree.coloring(F, len(V)))
    assert not untangled


def test_start_map_is_used_and_repaired():
    V, F = ellipsoid((1.0, 1.0, 3.0), 3)
    S0 = V / np.linalg.norm(V, axis=1, keepdims=True)
    # fold one vertex of the start across its ring: the map must come back fold-free
    v = 5
    ring = np.unique(F[(F == v).any(axis=1)])
    S0[v] = S0[v] + 1.6 * (S0[ring[ring != v][0]] - S0[v])
    check(V, F, area_map(V, F, S0=S0))
    with pytest.raises(ValueError):
        area_map(V, F, S0=S0[:-1])


def test_band_map_spreads_a_tube_evenly_along_its_length():
    # along a tube the latitude follows the area, so each end keeps its share: a conformal map
    # would squeeze the ends of an aspect-30 capsule to nothing
    from multimorph.samples import make

    V, F = make("capsule", 32, 30.0)
    S = authalic.band_map(V, F)
    top = V[:, 2] > 0.8 * V[:, 2].max()
    a = mesh_areas(V, F)
    share = a[top[F].all(axis=1)].sum() / a.sum()
    cap = excess(S, F)[top[F].all(axis=1)].sum() / (4 * np.pi)
    assert cap == pytest.approx(share, rel=0.05)


@pytest.mark.parametrize("name", ["bob_tri.obj", "stanford-bunny.obj"])
def test_unfit_meshes_are_refused(name):
    V, F = multimorph.read(MESHES / "bad" / name)
    with pytest.raises(MeshTopologyError, match=name.split(".")[0]):
        area_map(V, F, name=name.split(".")[0])


@settings(max_examples=10, deadline=None)
@given(st.floats(0.3, 3.0))
def test_rebalance_evens_out_the_area_along_the_axis(power):
    # a fold-free map whose heights are warped monotonically (z -> sign(z)|z|^power) has the right
    # ring structure but the wrong share of the sphere along the axis, which the remap undoes
    V, F = icosphere(4)
    V = V / np.linalg.norm(V, axis=1)[:, None]
    target = 4.0 * np.pi * authalic.face_areas(V, F) / authalic.face_areas(V, F).sum()
    z = np.sign(V[:, 2]) * np.abs(V[:, 2]) ** power
    r = np.sqrt(np.maximum(1.0 - z**2, 0.0))
    rho = np.hypot(V[:, 0], V[:, 1])
    S = np.column_stack([V[:, 0] * r / np.where(rho > 0, rho, 1.0), V[:, 1] * r / np.where(rho > 0, rho, 1.0), z])
    assert (np.linalg.det(S[F]) > 0).all()
    axis = np.array([0.0, 0.0, 1.0])
    before = authalic._axial_imbalance(S, F, target, axis)
    T = authalic._axis_equalized(S, F, target, axis)
    assert authalic._axial_imbalance(T, F, target, axis) < 0.05
    R = authalic._rebalance(S, F, target, axis)
    assert (np.linalg.det(R[F]) > 0).all()
    assert abs(excess(R, F).sum() - 4.0 * np.pi) < 1e-9
    after = authalic._axial_imbalance(R, F, target, axis)
    assert after <= before
    if before > authalic.AXIAL_IMBALANCE:
        assert after < 0.8 * before


def test_a_start_whose_rebalancing_cannot_be_untangled_is_kept():
    """lion-01 with its vertices and faces shuffled: no band map of it can be untangled, and the
    conformal start, moved along its axis by fold-safe steps, leaves 3 faces too thin to untangle;
    the start as it was is kept and evened out instead of giving up the area map (embed fell back
    to the conformal map, mean |log area ratio| 7.65)."""
    from test_align import moved

    V, F = multimorph.read(MESHES / "blendsets" / "sumner-lion-poses" / "lion-01.obj")
    W, G, _, _ = moved(V, F, 4)
    S, info = multimorph.embed(W, G, method="area", return_info=True)
    assert info["fallback"] is None
    check(W, G, S)


def _shifted_graph_laplacian(shift):
    """D - W + shift I (n, n), csr, of the graph of a level-3 icosphere."""
    import scipy.sparse as sp

    V, F = icosphere(3)
    n = len(V)
    i, j = np.r_[F[:, 0], F[:, 1], F[:, 2]], np.r_[F[:, 1], F[:, 2], F[:, 0]]
    W = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    W = ((W + W.T) > 0).astype(float)
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel() + shift) - W).tocsr()


def test_a_factor_whose_first_solve_misses_is_replaced_by_a_cholesky_factor(monkeypatch):
    # the unpivoted factors (LDL^T below sparse.ND_MIN_SIZE unknowns, SuperLU in a nested-dissection
    # order above) can lose the solution of a chart matrix that is definite only up to round-off:
    # the first solve is checked against the matrix, and a miss refactors it by Cholesky
    from multimorph.sphere import sparse

    A = _shifted_graph_laplacian(0.1)
    n = A.shape[0]
    B = np.random.default_rng(3).normal(size=(n, 2))
    good = authalic._Factor(A)
    assert good._lu is not None and good._chol is None  # LDL^T, not cholespy
    X = good.solve(B)
    assert np.abs(A @ X - B).max() < 1e-10 and good._chol is None
    assert good.refactor((2.0 * A).tocsr())  # the same pattern: factored again on the old analysis
    assert np.abs(2.0 * (A @ good.solve(B)) - B).max() < 1e-10
    real = sparse.LDL.solve
    monkeypatch.setattr(sparse.LDL, "solve", lambda self, B: 1.01 * real(self, B))  # a 1 % miss
    bad = authalic._Factor(A)
    X = bad.solve(B)
    assert bad._chol is not None
    assert np.abs(A @ X - B).max() < 1e-10


def test_a_missed_solve_of_a_matrix_not_definite_in_floating_point_is_refactored_with_pivoting(monkeypatch):
    # where the checked solve misses and cholespy refuses the matrix as not definite, LU with
    # partial pivoting solves it; before, the error escaped from solve(), outside the callers'
    # handling of a factor that cannot be made
    from multimorph.sphere import sparse

    # shifted between its two smallest eigenvalues (0 and 0.067): symmetric, nonsingular, indefinite
    A = _shifted_graph_laplacian(-0.05)
    n = A.shape[0]
    B = np.random.default_rng(4).normal(size=(n, 2))
    real = sparse.LDL.solve
    monkeypatch.setattr(sparse.LDL, "solve", lambda self, B: 1.01 * real(self, B))
    factor = authalic._Factor(A)
    X = factor.solve(B)
    assert factor._chol is None and factor._lu is not None
    assert np.abs(A @ X - B).max() < 1e-9
    X = factor.solve(B[:, 0])  # and later solves by the same factor
    assert np.abs(A @ X - B[:, 0]).max() < 1e-9

