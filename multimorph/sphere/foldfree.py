"""Keeping sphere maps fold-free: safe steps between maps, and local untangling of folds.

A sphere map S (n, 3) of a mesh F (m, 3) is fold-free when every face has det[a, b, c] > 0 for its
corners a, b, c on the unit sphere. Normalizing a vertex scales its row by a positive number, so
the sign of det along the renormalized path normalize((1 - t) S0 + t S1) is the sign of a cubic
polynomial in t per face: where the path first becomes unsafe can be found exactly, not by trial.

A fold-free map whose signed solid angles sum to 4π is a bijection (a degree-1 covering with no
branch points), and degree cannot change along a path of fold-free maps: moving only by safe steps
from a bijection keeps a bijection.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import connected_components

from ..errors import MeshTopologyError
from ..mesh.laplacian import adjacency
from ..mesh.measure import cross
from .quality import orientation  # det[a, b, c] per face, re-exported: foldfree.orientation

# fraction of the exact distance to the first degenerate face that a safe step goes
BACKOFF = 0.9
# untangling gives up once this many rounds in a row left more folds than the one before, and more
# than this many times the folds it started with
GIVE_UP_ROUNDS = 4
GIVE_UP_GROWTH = 4


def _normalize(X):
    return X / np.linalg.norm(X, axis=1, keepdims=True)


def path_cubics(S0, S1, F):
    """Coefficients (4, m) of det[a, b, c] of each face along the path (1 - t) S0 + t S1, lowest
    degree first (normalizing the rows scales det by a positive number only)."""
    a, b, c = S0[F[:, 0]], S0[F[:, 1]], S0[F[:, 2]]
    D = S1 - S0
    da, db, dc = D[F[:, 0]], D[F[:, 1]], D[F[:, 2]]
    bc, dbc, bdc, dbdc = cross(b, c), cross(db, c), cross(b, dc), cross(db, dc)
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    return np.stack([
        dot(a, bc),
        dot(da, bc) + dot(a, dbc + bdc),
        dot(da, dbc + bdc) + dot(a, dbdc),
        dot(da, dbdc),
    ])


def _poly(c, t):
    return c[0] + t * (c[1] + t * (c[2] + t * c[3]))


def first_zero(c) -> np.ndarray:
    """Smallest t in (0, 1] where the cubics c (4, m) vanish, inf where none does; c[0] > 0 assumed.

    The roots of the derivative split [0, 1] into at most three pieces on which the cubic is
    monotone, so checking the sign at the piece ends finds every crossing; bisection then locates it.
    """
    m = c.shape[1]
    A, B, C = 3.0 * c[3], 2.0 * c[2], c[1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = B * B - 4.0 * A * C
        sq = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (B + np.where(B >= 0, sq, -sq))
        r1 = np.where(A != 0, q / A, np.where(B != 0, -C / B, np.nan))
        r2 = np.where(q != 0, C / q, np.nan)
    r1 = np.where((disc >= 0) & (r1 > 0) & (r1 < 1), r1, 1.0)
    r2 = np.where((disc >= 0) & (A != 0) & (r2 > 0) & (r2 < 1), r2, 1.0)
    T = np.stack([np.zeros(m), np.minimum(r1, r2), np.maximum(r1, r2), np.ones(m)])
    P = _poly(c[:, None, :], T)
    hit = P[1:] <= 0.0
    out = np.full(m, np.inf)
    any_hit = hit.any(axis=0)
    if not any_hit.any():
        return out
    k = np.argmax(hit, axis=0)[any_hit]  # first piece whose end is not positive
    idx = np.flatnonzero(any_hit)
    lo, hi = T[k, idx], T[k + 1, idx]
    cc = c[:, idx]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        pos = _poly(cc, mid) > 0.0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    out[idx] = lo
    return out


def largest_safe_step(S_old, S_new, F, per_vertex=False, spread=0, return_t=False, limits=None):
    """The furthest point along normalize((1 - t) S_old + t S_new), t in [0, 1], that keeps every
    face positively oriented, S (n, 3). S_old (n, 3) must be fold-free; S_new (n, 3) is any target.

    The step stops at BACKOFF times the exact distance to the first face that would degenerate.
    With per_vertex=True each vertex gets its own t: the smallest over its faces, lowered over
    `spread` rings around it so that t changes gradually, then, where a face between vertices of
    different t still folds, lowered to the face's smallest (a face whose corners share t is safe).
    One bad corner then holds back its neighbourhood instead of the whole map. With return_t=True
    also returns t: a float, or (n,) with per_vertex. limits (m,), optional, are the faces' first
    zeros `first_zero(path_cubics(S_old, S_new, F))` if the caller has them already.
    """
    S_old = np.asarray(S_old, dtype=np.float64)
    S_new = np.asarray(S_new, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if np.any(orientation(S_old, F) <= 0.0):
        raise ValueError("largest_safe_step: S_old has folded faces")
    tf = first_zero(path_cubics(S_old, S_new, F)) if limits is None else limits
    if not per_vertex:
        t = 1.0 if np.isinf(tf.min()) else BACKOFF * float(tf.min())
        S = _normalize((1.0 - t) * S_old + t * S_new)
        # the root is exact up to round-off; confirm on the normalized result
        while t > 0.0 and np.any(orientation(S, F) <= 0.0):
            t = 0.5 * t if t > 1e-12 else 0.0
            S = _normalize((1.0 - t) * S_old + t * S_new)
        if t == 0.0:
            S = S_old.copy()
        return (S, t) if return_t else S
    n = len(S_old)
    tv = np.ones(n)
    np.minimum.at(tv, F.ravel(), np.repeat(np.where(np.isinf(tf), 1.0, BACKOFF * tf), 3))
    if spread and tv.min() < 1.0:
        A = adjacency(F, n)
        deg = np.asarray(A.sum(axis=1)).ravel()
        for _ in range(spread):
            tv = np.minimum(tv, (tv + A @ tv) / (1.0 + deg))
    for _ in range(200):
        S = _normalize((1.0 - tv)[:, None] * S_old + tv[:, None] * S_new)
        bad = orientation(S, F) <= 0.0
        if not bad.any():
            break
        low = tv[F[bad]].min(axis=1)
        before = tv.copy()
        np.minimum.at(tv, F[bad].ravel(), np.repeat(low, 3))
        if np.array_equal(tv, before):
            # corners already equal and still folded: round-off at the limit, step back
            tv[np.unique(F[bad])] *= 0.5
    else:
        for _ in range(n):
            S = _normalize((1.0 - tv)[:, None] * S_old + tv[:, None] * S_new)
            bad = orientation(S, F) <= 0.0
            if not bad.any():
                break
            tv[np.unique(F[bad])] = 0.0
        S[tv == 0.0] = S_old[tv == 0.0]
    return (S, tv) if return_t else S


def coloring(F, n, seed=0) -> np.ndarray:
    """Vertex colours (n,) such that no edge of F (m, 3) joins two vertices of one colour: rounds
    of random-priority local maxima (Luby), vectorized. Vertices of one colour can move at once
    without sharing a face."""
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    A = sp.coo_matrix((np.ones(2 * len(i)), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)).tocsr()
    A.sum_duplicates()
    rng = np.random.default_rng(seed)
    color = np.full(n, -1)
    c = 0
    while (color < 0).any():
        for _ in range(4):
            # a vertex joins colour c if no neighbour has it and it beats every eligible neighbour
            blocked = (A @ (color == c).astype(np.float64)) > 0
            eligible = (color < 0) & ~blocked
            if not eligible.any():
                break
            pri = np.where(eligible, rng.random(n), -1.0)
            mx = np.maximum.reduceat(pri[A.indices], A.indptr[:-1])
            color[eligible & (pri > mx)] = c
        c += 1
    return color


# trial step lengths of a kernel move, as fractions of the vertex's shortest edge
_STEPS = 2.0 ** -np.arange(0, 10)
# directions tried, relative to the perceptron direction
_ANGLES = np.pi * np.array([0.0, 0.25, -0.25, 0.5, -0.5])


def _min_det(F):
    """The smallest det untangle accepts, 1e-12 of that of a fair share of the sphere: far above
    round-off, so that every way of computing det agrees on the sign, and far below the dets of
    faces that are merely squeezed."""
    return 1e-12 * 8.0 * np.pi / len(F)


def _kernel_pass(S, F, free, sweeps, color):
    """Move free vertices into the kernels of their one-rings, colour by colour (color (n,):
    `coloring`; neighbours fixed). det(x, b, c) = x . (b x c) is linear in x, so each face around
    x is a half-space x . n_f > 0; x steps along the sum of the unit normals of the faces it
    violates (a perceptron step), by the trial length that most raises its worst margin, and only
    if it does. Returns the new S."""
    S = S.copy()
    n = len(S)
    eps = _min_det(F)
    Fc = np.concatenate([F, np.roll(F, -1, axis=1), np.roll(F, -2, axis=1)])  # face seen from each corner
    for _ in range(sweeps):
        bad = orientation(S, F) <= eps
        if not bad.any():
            break
        active = np.zeros(n, dtype=bool)
        active[F[bad]] = True
        active &= free
        if not active.any():
            break
        for c in np.unique(color[active]):
            sel = Fc[active[Fc[:, 0]] & (color[Fc[:, 0]] == c)]
            verts, inv = np.unique(sel[:, 0], return_inverse=True)
            # each moving vertex's faces as one run (of `by_vertex`), so that per-vertex minima
            # are reduceats, many times faster than minimum.at
            by_vertex = np.argsort(inv, kind="stable")
            owner = inv[by_vertex]
            start = np.searchsorted(owner, np.arange(len(verts)))
            nrm = cross(S[sel[:, 1]], S[sel[:, 2]])
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
            x = S[verts]
            margin = np.einsum("ij,ij->i", x[inv], nrm)
            worst = np.minimum.reduceat(margin[by_vertex], start)
            push = np.zeros((len(verts), 3))
            np.add.at(push, inv, nrm * (margin <= eps)[:, None])
            push -= np.einsum("ij,ij->i", push, x)[:, None] * x
            length = np.linalg.norm(push, axis=1)
            ok = length > 0
            if not ok.any():
                continue
            push[ok] /= length[ok, None]
            edge = np.minimum.reduceat(np.linalg.norm(S[sel[:, 1]] - S[sel[:, 0]], axis=1)[by_vertex], start)
            # besides the perceptron direction, try a fan of tangent directions: a kernel that is
            # a thin sliver sideways of the push is found too
            e1 = push
            e2 = cross(x, e1)
            best_gain, best_x = worst.copy(), x.copy()
            k, faces = len(verts), np.tile(nrm[by_vertex], (len(_STEPS), 1))
            starts = (start[None, :] + len(sel) * np.arange(len(_STEPS))[:, None]).ravel()
            for angle in _ANGLES:
                d = np.cos(angle) * e1 + np.sin(angle) * e2
                # all step lengths at once, (steps, k, 3); the first longest gain wins, as if
                # they were tried one after another keeping only strict improvements
                y = _normalize((x + (_STEPS[:, None] * edge)[:, :, None] * d).reshape(-1, 3)).reshape(-1, k, 3)
                w = np.minimum.reduceat(np.einsum("ij,ij->i", y[:, owner].reshape(-1, 3), faces),
                                        starts).reshape(len(_STEPS), k)
                pick = np.argmax(w, axis=0)
                w, y = w[pick, np.arange(k)], y[pick, np.arange(k)]
                better = ok & (w > best_gain)
                best_gain[better] = w[better]
                best_x[better] = y[better]
            S[verts] = best_x
    return S


def _tutte_region(S, A, free):
    """Replace the free vertices by the Tutte solution under the positive symmetric weights A
    (n, n) with all other vertices fixed, solved in R^3 and normalized. Every free vertex becomes a positive combination of its
    neighbours; seen in the gnomonic projection of any hemisphere holding a component this is a
    Tutte embedding, fold-free when the component's fixed rim is a convex spherical polygon."""
    idx = np.flatnonzero(free)
    fixed = ~free
    deg = np.asarray(A.sum(axis=1)).ravel()
    Aff = A[idx][:, idx]
    K = (sp.diags(deg[idx]) - Aff).tocsc()
    rhs = A[idx][:, np.flatnonzero(fixed)] @ S[fixed]
    X = sla.splu(K).solve(np.ascontiguousarray(rhs))
    S = S.copy()
    S[idx] = _normalize(X)
    return S


def _filled(region, A):
    """region (n,) bool with its holes filled: every vertex outside the largest connected part of
    the complement (under the adjacency A) joins it, so that each part of the region is a disk,
    as Tutte's theorem needs (a ring of folds round a band map's pole grows into an annulus)."""
    out = np.flatnonzero(~region)
    if len(out) == 0:
        return region
    _, label = connected_components(A[out][:, out], directed=False)
    filled = np.ones_like(region)
    filled[out[label == np.argmax(np.bincount(label))]] = False
    return filled


def untangle(S, F, weights=None, max_rounds=12, name="map", color=None):
    """Remove the folds of a sphere map S (n, 3) of F (m, 3) by local repairs, returning a map whose
    every face is positively oriented. The vertices of folded faces are first moved into the
    kernel of their one-rings; what stays folded is re-embedded, together with a growing band of
    rings around it, as a Tutte embedding inside its fixed rim. weights, optional, is a sparse
    symmetric (n, n) matrix of positive edge weights for that embedding (default: uniform); weights
    that follow the map's local stretch keep anisotropic regions from folding at their rim.
    Raises MeshTopologyError if the folds cannot be removed while at most half of the vertices
    are moved, or once larger regions keep folding more faces (GIVE_UP_ROUNDS, GIVE_UP_GROWTH).
    color (n,): the vertex colouring `coloring(F, n)`, if the caller has made it already."""
    S = _normalize(np.asarray(S, dtype=np.float64))
    F = np.asarray(F, dtype=np.int64)
    n = len(S)
    eps = _min_det(F)
    bad = orientation(S, F) <= eps
    if not bad.any():
        return S
    free = np.zeros(n, dtype=bool)
    free[F[bad]] = True
    # one colouring for every kernel pass (60-70 ms at 58k vertices)
    color = coloring(F, n) if color is None else color
    S = _kernel_pass(S, F, free, sweeps=50, color=color)
    bad = orientation(S, F) <= eps
    if not bad.any():
        return S
    A = adjacency(F, n)
    W = A if weights is None else sp.csr_matrix(weights)
    region = np.zeros(n, dtype=bool)
    region[F[bad]] = True
    left, growing = int(bad.sum()), 0
    for _ in range(max_rounds):
        region = _filled(region | (A @ region > 0), A)
        if region.sum() > n // 2:
            break
        T = _tutte_region(S, W, region)
        bad_t = orientation(T, F) <= eps
        if not bad_t.any():
            return T
        # a rim that is not convex can fold a few faces next to it: try the kernel pass there
        T2 = _kernel_pass(T, F, np.isin(np.arange(n), F[bad_t]), sweeps=10, color=color)
        bad_t2 = orientation(T2, F) <= eps
        if not bad_t2.any():
            return T2
        region[F[bad_t2]] = True
        # a region whose re-embedding folds more faces round after round (a band map's squeezed
        # tube) will not come right: give up early, the caller has other starts
        growing = growing + 1 if bad_t2.sum() > max(left, 1) else 0
        left = int(bad_t2.sum())
        if growing >= GIVE_UP_ROUNDS and left > GIVE_UP_GROWTH * int(bad.sum()):
            break
    raise MeshTopologyError(
        f"{name}: {int(bad.sum())} folded faces of the sphere map could not be untangled locally; "
        "check that the mesh is a clean closed genus-0 surface"
    )
