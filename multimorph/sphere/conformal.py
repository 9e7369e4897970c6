"""Angle-preserving (conformal) map of a closed genus-0 mesh onto the unit sphere.

In the spirit of the fast spherical conformal map (Choi, Lam and Lui 2015), with a vertex instead
of a face as the puncture:

1. Puncture at a vertex p in the middle of the shape. The conformal map sends p to infinity, so
   near p it is z ≈ 1/w in a conformal coordinate w centred at p: the 1-ring, flattened around p,
   is inverted and fixed, and the cotan Laplace equation gives every other vertex (one sparse
   factorization). There is no straight-edged triangle boundary, so no corner singularities.
2. The discrete pole is not exact: its error decays like a multipole, and its leading term
   b·conj(z) is a global affine shear with constant Beltrami coefficient. It is measured (the mean
   Beltrami coefficient of the faces) and removed by the inverse affine map, which keeps every
   planar triangle's orientation. The faces near the pole are then re-solved in the opposite
   projection (1/z), where p is an ordinary vertex near 0, with everything else fixed.
3. Inverse stereographic projection and Möbius normalization (area-weighted centroid at 0).

An elongated shape (aspect 10 and more: a hose, a bowling pin, a 1:1:30 ellipsoid) has a conformal
map that squeezes its ends by up to ~e^-45 in length, which no planar solve in double precision
resolves: the one-pole map folds there. For those the sphere minus the two ends is mapped to a
cylinder instead (`two_pole_map`), where the same conformal map is linear along the tube.

Cotan weights are negative at strongly obtuse angles, and a harmonic map with negative weights may
fold. Where the planar map folds, the negative weights around the folds are raised to a small
positive value and the system solved again; with all weights positive the map is a Tutte
embedding and cannot fold (in exact arithmetic).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from ..mesh.laplacian import adjacency, cotangents, face_areas, vertex_areas
from ..mesh.measure import corner_angles, cross
from . import mobius, quality
from .tutte import (centre_if_safe, edge_lengths_graph, harmonic_disk, laplacian_from_weights, one_ring, planar_folds,
                    puncture_vertex, spd_solver)
from .sparse import ND_MIN_SIZE, nested_dissection, restrict

# weights at or below this are raised to it where the map folds: positive, but small enough to keep
# the rest of the cotan structure
WEIGHT_FLOOR = 1e-2
# cotangents are clipped to ±this so that degenerate triangles give large but finite weights
COT_LIMIT = 1e6
# hops around the puncture re-solved in the opposite projection
POLE_HOPS = 8
# faces on which the global shear of the discrete pole is measured (every k-th of a larger mesh)
SHEAR_SAMPLE = 20_000


def cotan_weights(V, F, cot=None) -> sp.csr_matrix:
    """Symmetric edge weights (n, n): (cot α + cot β)/2 of the two angles opposite each edge.
    cot (m, 3), optional: the corner cotangents, if already computed."""
    cot = np.clip(cotangents(V, F) if cot is None else cot, -COT_LIMIT, COT_LIMIT)
    i = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    W = sp.coo_matrix((w, (i, j)), shape=(len(V), len(V))).tocsr()
    return (W + W.T).tocsr()


def raise_weights(W, vertices=None, floor=WEIGHT_FLOOR) -> tuple[sp.csr_matrix, int]:
    """Raise the weights below `floor` on edges touching `vertices` (bool mask, (n,); all if None).
    Returns the new matrix and how many edges changed."""
    W = W.tocoo(copy=True)
    low = W.data < floor
    if vertices is not None:
        low &= vertices[W.row] | vertices[W.col]
    W.data[low] = floor
    return W.tocsr(), int(low.sum()) // 2


def ring_inversion(V, p, ring) -> np.ndarray:
    """The 1-ring of p, flattened around p (angles scaled to sum 2π) and inverted: 1/w, (k,) complex."""
    e = V[ring] - V[p]
    r = np.linalg.norm(e, axis=1)
    e_next = np.roll(e, -1, axis=0)
    ang = np.arctan2(np.linalg.norm(cross(e, e_next), axis=1), np.einsum("ij,ij->i", e, e_next))
    theta = np.concatenate([[0.0], np.cumsum(ang)[:-1]]) * (2.0 * np.pi / ang.sum())
    return np.exp(-1j * theta) / r


def beltrami_to_mesh(z, V, F) -> np.ndarray:
    """Beltrami coefficient (m,) complex of the affine map from each planar triangle z[F] to the mesh
    triangle V[F], measured in the plane's coordinates (so a global planar shear shows as a constant)."""
    a, b, c = quality.corners(V, F)
    e1v, e2v = b - a, c - a
    l1 = np.linalg.norm(e1v, axis=1)
    l2 = np.linalg.norm(e2v, axis=1)
    theta = np.arctan2(np.linalg.norm(cross(e1v, e2v), axis=1), np.einsum("ij,ij->i", e1v, e2v))
    d1 = l1.astype(np.complex128)
    d2 = l2 * np.exp(1j * theta)
    e1 = z[F[:, 1]] - z[F[:, 0]]
    e2 = z[F[:, 2]] - z[F[:, 0]]
    with np.errstate(divide="ignore", invalid="ignore"):
        den = e1 * np.conj(e2) - e2 * np.conj(e1)
        alpha = (d1 * np.conj(e2) - d2 * np.conj(e1)) / den
        beta = (e1 * d2 - e2 * d1) / den
        return beta / alpha


def remove_shear(z, V, F, good) -> tuple[np.ndarray, float]:
    """Undo the global planar shear z -> z + b·conj(z) left by the discrete pole. `good` (m,) bool
    selects the faces to measure it on. Returns the corrected z and |b|."""
    # a mean over SHEAR_SAMPLE faces spread over the mesh measures it as well as one over all
    sel = np.flatnonzero(good)
    sel = sel[:: max(1, len(sel) // SHEAR_SAMPLE)]
    mu = beltrami_to_mesh(z, V, F[sel])
    ok = np.isfinite(mu) & (np.abs(mu) < 0.9)
    if not ok.any():
        return z, 0.0
    w = face_areas(V, F[sel])[ok]
    b = -(mu[ok] * w).sum() / w.sum()
    if not abs(b) < 0.5:
        return z, 0.0
    return (z - b * np.conj(z)) / (1.0 - abs(b) ** 2), float(abs(b))


def _scale_to_balance(z, weights, p):
    m = np.abs(z)
    m[p] = np.inf
    order = np.argsort(m, kind="stable")
    cw = np.cumsum(weights[order])
    median = m[order][min(np.searchsorted(cw, 0.5 * cw[-1]), len(m) - 2)]
    return z / median if np.isfinite(median) and median > 0 else z


def resolve_pole(zeta, W, F, p, hops=POLE_HOPS) -> tuple[np.ndarray, int]:
    """Re-solve the vertices within `hops` edges of p in the opposite projection zeta = 1/z (p near
    0), every other vertex fixed: the harmonic equations of the edge weights W (n, n) there. If
    that would fold a face (the first pass's error near p has bent the ring it is held by, e.g.
    around slivers of decimated-max.obj), fewer hops are tried (6, 4, 3, 2, 1). Returns the new
    zeta and the number of vertices re-solved (0 if every try would fold, in which case zeta is
    returned unchanged)."""
    n = W.shape[0]
    # the mesh's edges, not W's pattern: an edge whose cotan weight is exactly 0 (two right angles
    # opposite it, common on the grid of a capsule) is no entry of W
    A = adjacency(F, n)
    hops = max(int(hops), 1)
    dist = dijkstra(A, directed=False, indices=p, unweighted=True, limit=hops + 0.5)
    while hops > 1 and np.count_nonzero(dist <= hops) > max(n // 5, 1):
        hops //= 2
    for h in sorted({hops} | {k for k in (6, 4, 3, 2, 1) if k < hops}, reverse=True):
        region = dist <= h
        if region.sum() >= n - 3:
            continue
        I = np.flatnonzero(region)
        J = np.flatnonzero(~region)
        # the rows I of the Laplacian D - W, built from W's rows alone (the region is small)
        W_I = W[I]
        rhs = W_I[:, J] @ np.column_stack([zeta[J].real, zeta[J].imag])
        x = spd_solver(sp.diags(np.asarray(W_I.sum(axis=1)).ravel()) - W_I[:, I])(rhs)
        out = zeta.copy()
        out[I] = x[:, 0] + 1j * x[:, 1]
        near = F[np.take(region, F).any(axis=1)]
        a, b, c = out[near[:, 0]], out[near[:, 1]], out[near[:, 2]]
        area = ((b - a).conjugate() * (c - a)).imag
        # zeta = 1/z keeps orientation (holomorphic), so faces must stay counter-clockwise
        if (area > 0).all():
            return out, len(I)
    return zeta, 0


def _solve_unfolded(W, F, solve, folded, max_passes):
    """Solve with weights W; where the result folds, raise the low weights around the folds and
    solve again (the last pass raises every low weight). Returns the solution, the final weights and
    the number of edges raised.

    The first raise touches only the edges at the folded faces' vertices, each later one a ring
    more (1, 2, ...): every raised weight is a departure from the cotan weights, so from the angles
    (decimated-max.obj: 5 raised edges and 1.71° mean angle distortion, against 25 and 1.85° when
    two rings around the folds are raised at once)."""
    n = W.shape[0]
    raised = 0
    A = None
    before = None
    for attempt in range(max_passes + 1):
        x = solve(W)
        bad = folded(x)
        # folds that raising weights (two rings wide) did not halve come from precision, not from
        # negative weights
        if len(bad) == 0 or attempt == max_passes or (attempt > 2 and before is not None and 2 * len(bad) > before):
            break
        before = len(bad)
        if attempt == max_passes - 1:
            W, k = raise_weights(W)  # last resort: every weight positive, a Tutte-like embedding
        else:
            if A is None:
                A = adjacency(F, n)
            near = np.zeros(n, dtype=bool)
            near[F[bad].ravel()] = True
            for _ in range(attempt):
                near = near | (A @ near.astype(np.float64) > 0)
            W, k = raise_weights(W, near)
            for _ in range(attempt, 2):  # nothing low there: look a ring further, up to two
                if k:
                    break
                near = near | (A @ near.astype(np.float64) > 0)
                W, k = raise_weights(W, near)
            if k == 0:
                W, k = raise_weights(W)
        raised += k
    return x, W, raised


def one_pole_map(V, F, p=None, max_passes: int = 4) -> tuple[np.ndarray, dict]:
    """The conformal map with one puncture p (steps 1-3 of the module docstring). V (n, 3), F (m, 3).
    Returns S (n, 3) and an info dict; S is not checked for folds here."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    cot, areas = cotangents(V, F, return_areas=True)
    if p is None:
        p = puncture_vertex(V, F, cot)
    ring = one_ring(F, p)
    z_ring = ring_inversion(V, p, ring)
    off = np.arange(n) != p
    order = nested_dissection(V, F) if n >= ND_MIN_SIZE else None

    def solve(W):
        return harmonic_disk(laplacian_from_weights(W), p, ring, z_ring, order)

    def folded(z):
        return planar_folds(z, F, p) if np.isfinite(z[off]).all() else np.arange(len(F))

    z, W, raised = _solve_unfolded(cotan_weights(V, F, cot), F, solve, folded, max_passes)
    in_star = np.zeros(n, dtype=bool)
    in_star[ring] = True
    in_star[p] = True
    good = ~np.take(in_star, F).any(axis=1)
    z, shear = remove_shear(z, V, F, good)
    weights = vertex_areas(V, F, areas)
    z = _scale_to_balance(z, weights, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = 1.0 / z
    zeta[p] = 0.0
    zeta, resolved = resolve_pole(zeta, W, F, p)
    S = mobius.inverse_stereographic_south(zeta)
    S, centred, folds, fixed = centre_if_safe(S, F, weights)
    info = {"poles": 1, "centred": centred, "puncture": int(p), "raised_weights": int(raised), "pole_shear": shear,
            "pole_resolved": int(resolved)}
    if fixed:
        info["slivers_fixed"] = fixed  # flipped by the centring Möbius map, repaired
    if folds is not None:
        info["_folds"] = folds  # counted already; conformal_map need not count again
    return S, info


def diameter_ends(V, F) -> tuple[int, int]:
    """Two vertices far apart along the surface: the extreme of the principal axis, and the vertex
    geodesically farthest from it (the ends of an elongated shape)."""
    X = V - V.mean(axis=0)
    axis = np.linalg.svd(X, full_matrices=False)[2][0]
    a = int(np.argmax(X @ axis))
    d = dijkstra(edge_lengths_graph(V, F), directed=False, indices=a)
    return a, int(np.argmax(np.where(np.isfinite(d), d, -1.0)))


def dual_cut(V, F, north, south) -> np.ndarray:
    """Half-edges (k, 2) crossed by a shortest path of faces from a face at `north` to a face at
    `south`; each row i -> j is the half-edge as seen in the face the path leaves."""
    m = len(F)
    H = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    key = np.minimum(H[:, 0], H[:, 1]) * len(V) + np.maximum(H[:, 0], H[:, 1])
    order = np.argsort(key, kind="stable")
    h1, h2 = order[0::2], order[1::2]  # a closed manifold mesh has two half-edges per edge
    f1, f2 = h1 // 3, h2 // 3
    C = V[F].mean(axis=1)
    d = np.maximum(np.linalg.norm(C[f1] - C[f2], axis=1), 1e-300)
    G = sp.csr_matrix((np.r_[d, d], (np.r_[f1, f2], np.r_[f2, f1])), shape=(m, m))
    # the half-edge by which the path leaves each face towards each neighbour
    via = sp.csr_matrix((np.r_[h1, h2] + 1, (np.r_[f1, f2], np.r_[f2, f1])), shape=(m, m))
    start = int(np.flatnonzero((F == north).any(axis=1))[0])
    dist, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True)
    ends = np.flatnonzero((F == south).any(axis=1))
    face = int(ends[np.argmin(dist[ends])])
    path = [face]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    path = np.asarray(path[::-1], dtype=np.int64)
    hs = np.asarray(via[path[:-1], path[1:]]).ravel().astype(np.int64) - 1
    return H[hs]


def _cylinder_orientation(u, v, F):
    """Signed area of every face on the cylinder (u, v mod 2π), (m,)."""
    vv = v[F] - v[F[:, :1]]
    vv = (vv + np.pi) % (2.0 * np.pi) - np.pi
    uu = u[F] - u[F[:, :1]]
    return uu[:, 1] * vv[:, 2] - uu[:, 2] * vv[:, 1]


def two_pole_map(V, F, max_passes: int = 4, weights=None) -> tuple[np.ndarray, dict]:
    """The conformal map with two punctures, for shapes whose one-pole map cannot be represented.
    weights (n, n) sparse, optional: edge weights instead of the cotan weights (positive weights,
    e.g. uniform ones, give the Tutte-style embedding of the cylinder of Gortler, Gotsman and
    Thurston 2006).

    The sphere minus the ends N, S of the shape is conformally a cylinder: u is the cotan Green's
    function difference (L u = 2π(δ_N − δ_S)) and v its conjugate, the harmonic 1-form of period 2π
    around N (a dual cut from N to S carries the jump). Along a tube u grows linearly, so nothing
    needs to be resolved at e^-60; the sphere point (sech u cos v, -sech u sin v, tanh u) of the
    inverse Mercator projection (v westwards) is conformal, and near the poles tiny triangles stay exact in
    floating point because their z is ±1 exactly. Centred by a shift of u (which keeps the poles
    on the axis), then fully Möbius-centred only if that stays fold-free."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    north, south = diameter_ends(V, F)
    cut = dual_cut(V, F, north, south)
    keep = np.arange(n) != south
    star = (F == north).any(axis=1) | (F == south).any(axis=1)
    order = restrict(nested_dissection(V, F), np.flatnonzero(keep), n) if n >= ND_MIN_SIZE else None

    def solve(W):
        L = laplacian_from_weights(W)
        w = np.asarray(W[cut[:, 0], cut[:, 1]]).ravel()
        rv = np.zeros(n)
        np.add.at(rv, cut[:, 0], w)
        np.add.at(rv, cut[:, 1], -w)
        ru = np.zeros(n)
        ru[north] = 1.0
        ru[south] = -1.0
        x = spd_solver(L[keep][:, keep], order)(2.0 * np.pi * np.column_stack([ru[keep], rv[keep]]))
        u = np.zeros(n)
        v = np.zeros(n)
        u[keep], v[keep] = x[:, 0], x[:, 1]
        o = _cylinder_orientation(u, v, F)
        # the sign of the conjugate depends on the side the cut is crossed from: orient by majority
        if np.count_nonzero(o[~star] < 0) > np.count_nonzero(o[~star] > 0):
            v = -v
        return u, v

    def folded(uv):
        u, v = uv
        if not (np.isfinite(u).all() and np.isfinite(v).all()):
            return np.arange(len(F))
        return np.flatnonzero(~star & ~(_cylinder_orientation(u, v, F) > 0))

    W0 = cotan_weights(V, F) if weights is None else sp.csr_matrix(weights)
    (u, v), W, raised = _solve_unfolded(W0, F, solve, folded, max_passes)
    weights = vertex_areas(V, F)
    # tanh(u + s) summed with the weights is increasing in s: bisect for the shift that centres z
    lo, hi = -np.max(u) - 40.0, -np.min(u) + 40.0
    for _ in range(64):  # halves a bracket of width < 1e4 to below 1e-15
        s = 0.5 * (lo + hi)
        if weights @ np.tanh(u + s) > 0:
            hi = s
        else:
            lo = s
    u = u + s
    # (u, v) counter-clockwise on the cylinder is clockwise seen from outside with +v eastwards
    # (u grows towards the north pole): go westwards to keep the orientation
    S = np.column_stack([np.cos(v) / np.cosh(u), -np.sin(v) / np.cosh(u), np.tanh(u)])
    S[north] = (0.0, 0.0, 1.0)
    S[south] = (0.0, 0.0, -1.0)
    S2, _ = mobius.center(S, weights)
    # full centring moves the poles off the axis, where squeezed ends are no longer representable
    centred = bool(quality.folds(S2, F) == 0 and quality.coverage_error(S2, F) <= 1e-9)
    if centred:
        S = S2
    info = {"poles": 2, "centred": centred, "north": int(north), "south": int(south),
            "raised_weights": int(raised)}
    return S, info


def fix_slivers(S, F, max_faces: int = 64) -> tuple[np.ndarray, int]:
    """Unfold the few faces of a sphere map S (n, 3) whose planar image was fine but which flipped
    in the projection: a sliver whose three corners lie nearly on one circle that the projection
    bends the other way than the great circle through them. Each is repaired by moving one corner
    just across the great circle through the other two, if that keeps its other faces unfolded.
    Returns the map and the number of faces still folded (at most `max_faces` are tried)."""
    det = quality.orientation(S, F)
    bad = np.flatnonzero(det <= 0)
    if len(bad) == 0 or len(bad) > max_faces:
        return S, len(bad)
    S = S.copy()
    for f in bad:  # a short loop over a handful of faces
        tri = F[f]
        if quality.orientation(S, tri[None])[0] > 0:
            continue
        ang = corner_angles(S, tri[None])[0]
        for k in np.argsort(-ang):  # the corner at the obtuse angle first
            x, y, z = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
            n = cross(S[y], S[z])
            size = np.linalg.norm(n)
            if not size > 0:
                continue
            n /= size
            around = np.flatnonzero((F == x).any(axis=1))
            for t in (0.3, 0.1, 0.03, 0.01):
                moved = S[x] + (t * np.linalg.norm(S[y] - S[z]) - S[x] @ n) * n
                old = S[x].copy()
                S[x] = moved / np.linalg.norm(moved)
                if (quality.orientation(S, F[around]) > 0).all():
                    break
                S[x] = old
            else:
                continue
            break
    return S, quality.folds(S, F)


def conformal_map(V, F) -> tuple[np.ndarray, dict]:
    """Conformal map of a closed genus-0 mesh onto the unit sphere.

    V (n, 3) float64, F (m, 3) int64 (counter-clockwise seen from outside). Returns S (n, 3) unit
    vectors in the vertex order of V and an info dict (poles: 1 or 2, and the details of that map).
    The one-pole map is tried first; a few slivers flipped by the projection are repaired locally
    (`fix_slivers`); if it folds on more than a few faces (elongated shapes, whose conformal map
    squeezes the ends beyond double precision), the two-pole map is used. embed() checks the final
    result and untangles or falls back if anything is still folded."""
    best = None
    for build in (one_pole_map, two_pole_map):
        S, info = build(V, F)
        folds = info.pop("_folds", None)
        if folds is None:
            folds = quality.folds(S, F) if np.isfinite(S).all() else len(F)
        if 0 < folds <= max(8, len(F) // 2000):
            # a few slivers flipped by the projection: a local repair keeps the map
            S, left = fix_slivers(S, F)
            info["slivers_fixed"] = info.get("slivers_fixed", 0) + folds - left
            folds = left
        valid = folds == 0 and quality.coverage_error(S, F) <= 1e-9
        # prefer a valid map, then a centred one, then one that needed no repair, then fewer folds
        score = (valid, bool(info.get("centred")), not info.get("slivers_fixed"), -folds)
        if best is None or score > best[0]:
            best = (score, S, info)
        if score[:3] == (True, True, True):
            break
    return best[1], best[2]
