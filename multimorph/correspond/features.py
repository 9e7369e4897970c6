"""Sharp features kept by the common grid: grid vertices snapped onto the shapes' creases.

A sphere grid crosses a shape's creases (a cube's edges, a cylinder's rims) wherever it happens
to, so the remesh cuts each crease with a zig-zag of triangles that no refinement removes, only
makes finer; a blend shows it as ragged edges (the original work's lost sharp edges). Here the
grid is moved onto the creases before the shapes are placed on it:

- A crease edge is an edge whose two faces' normals differ by more than the feature angle, in a
  connected run of at least MIN_CHAIN such edges (scans have short runs of them in their noise).
  On the sphere it is the arc between its two vertices' map positions, and a grid point on that
  arc is placed on the crease itself (its barycentric coordinates lie on the map triangles' edge).
- Corners (where one, three or more crease edges meet) take their nearest grid vertex; where a
  shape's creases cross an earlier shape's, the vertex on the earlier crease nearest the crossing
  moves to it (so it is on both); then every grid edge that crosses a crease arc has its endpoint
  nearer the crossing moved onto the arc (the arc's closest point), in a few passes, until no
  crossing edge has a free endpoint left.
- A move is kept only if every grid face around the vertex stays positively oriented and no
  thinner than MIN_QUALITY, so the grid stays a fold-free triangulation of the sphere with no
  slivers; shapes are taken in input order, and a vertex moved for one stays put for the others.
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import MultimorphError
from ..mesh.measure import cross, safe_exponent
from .grids import normalize, unique_edges

FEATURE_ANGLE = 60.0  # degrees between the normals of a crease edge's two faces, default
MIN_CHAIN = 8  # crease edges a connected run needs to count (4 let decimation noise in: decimated-max 0.113 -> 0.126 %)
# a grid face around a moved vertex must keep det / (longest chord)^2 at least this (an
# equilateral face has 0.87, a right isosceles one 0.5; 0.1 is a smallest angle of about 6 deg)
MIN_QUALITY = 0.1
# a grid vertex this close (sine of the angle) to a crease arc's great circle is on the crease: a
# snapped vertex is within round-off of it
ON_ARC = 1e-12
PASSES = 4


def check_angle(angle) -> None:
    """Raise MultimorphError unless angle is None or 0 (no snapping) to under 180 degrees."""
    if angle is not None and not 0.0 <= float(angle) < 180.0:
        raise MultimorphError(f"crease angle {float(angle):g}: give 0 (off) to under 180 degrees")


def crease_edges(V, F, angle=FEATURE_ANGLE) -> np.ndarray:
    """The crease edges (k, 2) of a closed mesh V (n, 3), F (m, 3): the two faces' normals more
    than `angle` degrees apart, in connected runs of at least MIN_CHAIN edges."""
    V = np.asarray(V, dtype=np.float64)
    V = np.ldexp(V, safe_exponent(V))  # normals of shapes far out of the float range would underflow
    F = np.asarray(F, dtype=np.int64)
    normal = cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    length = np.sqrt(np.einsum("ij,ij->i", normal, normal))[:, None]
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    # a closed manifold mesh's half-edges pair up: sorted by their edge, twins are neighbours
    # (the keys come in sorted runs, face by face, which the stable sort uses: 3x faster)
    u, v = F.ravel(), np.roll(F, -1, axis=1).ravel()
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    order = np.argsort(lo * len(V) + hi, kind="stable")
    first, second = order[0::2], order[1::2]
    if len(order) % 2 or np.any(lo[first] != lo[second]) or np.any(hi[first] != hi[second]):
        return np.zeros((0, 2), dtype=np.int64)  # not closed and manifold: no creases to keep
    cos = np.einsum("ij,ij->i", normal[first // 3], normal[second // 3])
    # a face of zero area has no normal: its edges are no creases
    defined = (length[first // 3, 0] > 0) & (length[second // 3, 0] > 0)
    sharp = np.flatnonzero((cos < np.cos(np.radians(angle))) & defined)
    edges = np.stack([lo[first[sharp]], hi[first[sharp]]], axis=1)
    if len(edges) == 0:
        return edges
    n = len(V)
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    runs = np.bincount(label[edges[:, 0]])
    return edges[runs[label[edges[:, 0]]] >= MIN_CHAIN]


def corners(edges, n) -> np.ndarray:
    """Vertices (c,) where the crease edges (k, 2) end or branch: one, three or more of them."""
    degree = np.bincount(edges.ravel(), minlength=n)
    return np.flatnonzero((degree > 0) & (degree != 2))


def _least_per(key, value) -> np.ndarray:
    """Indices (u,) of the smallest value (k,) for each distinct key (k,), in key order."""
    order = np.lexsort((value, key))
    return order[np.r_[True, key[order][1:] != key[order][:-1]]] if len(key) else order


def _quality(S, F) -> np.ndarray:
    """det[a, b, c] / (longest chord)^2 (m,) of the spherical triangles S[F]."""
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    det = np.einsum("ij,ij->i", a, cross(b, c))
    longest = np.maximum(np.maximum(((a - b) ** 2).sum(1), ((b - c) ** 2).sum(1)), ((c - a) ** 2).sum(1))
    return det / np.maximum(longest, 1e-300)


def _between(A, B, X, slack=0.0) -> np.ndarray:
    """Whether the points X (k, 3) on the great circles through A, B (each (k, 3)) lie on the short
    arcs A-B (up to `slack`), (k,) bool."""
    n = normalize(cross(A, B))
    return (np.einsum("ij,ij->i", cross(A, X), n) >= -slack) & (np.einsum("ij,ij->i", cross(X, B), n) >= -slack)


def _closest_on_arcs(X, A, B) -> np.ndarray:
    """The closest points (k, 3) to unit vectors X (k, 3) on the short great-circle arcs A-B."""
    n = normalize(cross(A, B))
    T = normalize(X - np.einsum("ij,ij->i", X, n)[:, None] * n)
    inside = _between(A, B, T)
    nearer = np.where((np.einsum("ij,ij->i", X, A) >= np.einsum("ij,ij->i", X, B))[:, None], A, B)
    return np.where(inside[:, None], T, nearer)


def _circles_meet(A, B, P, Q) -> np.ndarray:
    """Where the great circles through A, B and through P, Q (each (k, 3)) meet (k, 3): of the two
    opposite points, the one on the side of the short arc P-Q."""
    x = normalize(cross(cross(A, B), cross(P, Q)))
    return x * np.sign(np.einsum("ij,ij->i", x, P + Q))[:, None]


def _pieces(A, B, longest):
    """The arcs A-B (each (k, 3)) cut into pieces no longer (as chords) than `longest`, on the same
    great circles: (A', B') (k', 3)."""
    count = np.maximum(np.ceil(np.linalg.norm(A - B, axis=1) / longest), 1).astype(np.int64)
    owner = np.repeat(np.arange(len(A)), count)
    j = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    t0, t1 = (j / count[owner])[:, None], ((j + 1) / count[owner])[:, None]
    a, b = A[owner], B[owner]
    return normalize((1 - t0) * a + t0 * b), normalize((1 - t1) * a + t1 * b)


def _near_pairs(tree, chord, A, B):
    """Pairs (edge (r,), arc (r,)) of grid edges and arcs A-B (each (k, 3), no longer than chord)
    that may cross, now or after the snap's moves: `tree` over the candidate edges' midpoints,
    chord their longest chord. A vertex moves once, by at most that chord, so a midpoint by at
    most half of it; every point of a short arc is within its half chord (times 1 + its sagitta)
    of its midpoint."""
    reach = 1.01 * 1.5 * chord + 1e-12
    # a ball search per arc: a fifth of the time of sparse_distance_matrix between two trees,
    # which also measures every pair's distance
    near = tree.query_ball_point(normalize(A + B), reach, return_sorted=False)
    count = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
    edge = np.fromiter(itertools.chain.from_iterable(near), dtype=np.int64, count=int(count.sum()))
    arc = np.repeat(np.arange(len(near)), count)
    order = np.lexsort((arc, edge))  # in one order, whatever the tree's
    return edge[order], arc[order]


def _crossings(GS, ends, A, B):
    """For pairs of grid edges (their ends (r, 2) on GS) and arcs A-B (each (r, 3)): whether the
    edge's great-circle arc crosses the arc (r,) bool, and whether each end lies on it (r, 2)
    (within ON_ARC of its great circle, between its ends): an edge from such a vertex does not
    cross."""
    p, q = GS[ends[:, 0]], GS[ends[:, 1]]
    nab = normalize(cross(A, B))
    sp_, sq_ = np.einsum("ij,ij->i", nab, p), np.einsum("ij,ij->i", nab, q)
    on = np.zeros((len(ends), 2), dtype=bool)
    for k, (x, s_) in enumerate(((p, sp_), (q, sq_))):
        close = np.flatnonzero(np.abs(s_) <= ON_ARC)  # few: the span test only for those
        on[close, k] = _between(A[close], B[close], x[close], ON_ARC)
    npq = cross(p, q)
    sa, sb = np.einsum("ij,ij->i", npq, A), np.einsum("ij,ij->i", npq, B)
    hit = (sp_ * sq_ < 0) & (np.abs(sp_) > ON_ARC) & (np.abs(sq_) > ON_ARC) & (sa * sb < 0)
    hit &= np.einsum("ij,ij->i", p + q, A + B) > 0
    return hit, on


def _try_moves(GS, GF, faces_of, vertex, target, on):
    """GS with `vertex` (k,) moved to `target` (k, 3) where the faces around them stay positively
    oriented and at least MIN_QUALITY (or as good as before, if less), and each keeps a corner off
    this shape's creases (on (k_grid,) bool: the vertices on them; three on one straight crease
    would make a face of zero area on the shape). Where a face fails, the one of its moving
    vertices that moves farthest stays where it was, and the rest are checked again. faces_of: CSR
    (vertices x faces) incidence. Returns (GS, the vertices moved (k,) bool)."""
    ok = np.ones(len(vertex), dtype=bool)
    step = np.full(len(GS), -1.0)
    step[vertex] = np.linalg.norm(target - GS[vertex], axis=1)
    faces = np.unique(faces_of[vertex].indices)
    floor = np.minimum(MIN_QUALITY, _quality(GS, GF[faces]))
    while ok.any():
        out = GS.copy()
        out[vertex[ok]] = target[ok]
        moving = np.zeros(len(GS), dtype=bool)
        moving[vertex[ok]] = True
        quality = _quality(out, GF[faces])
        bad = faces[(quality <= 0) | (quality < floor) | (on | moving)[GF[faces]].all(axis=1)]
        if bad.size == 0:
            return out, ok
        corners_ = GF[bad]
        far = corners_[np.arange(len(bad)), np.argmax(np.where(moving[corners_], step[corners_], -1.0), axis=1)]
        ok &= ~np.isin(vertex, far)
    return GS.copy(), ok


def crease_arcs(V, F, S, angle=FEATURE_ANGLE):
    """A shape's creases on its sphere map S (n, 3): arcs (A (k, 3), B (k, 3)) between the map
    positions of the crease edges' ends, and the corners' positions C (c, 3)."""
    edges = crease_edges(V, F, angle)
    S = normalize(np.asarray(S, dtype=np.float64))
    return S[edges[:, 0]], S[edges[:, 1]], S[corners(edges, len(V))]


def snap_to_features(GS, GF, creases, movable=None, E=None):
    """The grid GS (k, 3), GF (m, 3) with vertices moved onto the creases (N `crease_arcs`
    triples, the first shape's first); movable (k,) bool: the vertices that may move (default
    all); E: the grid's edges (`unique_edges`), if known. Returns (GS' (k, 3), moved (k,) bool).
    The faces and their orientation are the grid's."""
    GS0 = np.asarray(GS, dtype=np.float64)
    GS = GS0.copy()
    GF = np.asarray(GF, dtype=np.int64)
    moving = np.ones(len(GS), dtype=bool) if movable is None else np.asarray(movable, dtype=bool)
    if not moving.any() or not any(len(A) for A, _, _ in creases):
        return GS, np.zeros(len(GS), dtype=bool)
    E = unique_edges(GF)[0] if E is None else E
    # only edges from a vertex that may move can be fixed; only faces around one can change
    candidates = np.flatnonzero(moving[E].any(axis=1))
    around = np.flatnonzero(moving[GF].any(axis=1))
    faces_of = sp.csr_matrix((np.ones(3 * len(around)), (GF[around].ravel(), np.repeat(around, 3))),
                             shape=(len(GS), len(GF)))
    locked = ~moving
    # the shape onto whose crease (not a corner) a vertex was moved, and every shape's pieces
    owner = np.full(len(GS), -1)
    earlier = []
    # unbalanced trees: half the build time, queries as fast (`locate.build_index`)
    tree = cKDTree(GS, balanced_tree=False) if any(len(C) for _, _, C in creases) else None
    ends = E[candidates]
    mid_tree = cKDTree(normalize(GS[ends[:, 0]] + GS[ends[:, 1]]), balanced_tree=False)
    chord = float(np.linalg.norm(GS[ends[:, 0]] - GS[ends[:, 1]], axis=1).max())
    for shape, (A, B, C) in enumerate(creases):
        if len(A) == 0:
            earlier.append((A, B))
            continue
        # long arcs in pieces, so that one search radius fits all (the closest points and
        # crossings are on the same great circles)
        A, B = _pieces(A, B, chord)
        edge, arc = _near_pairs(mid_tree, chord, A, B)
        edge = candidates[edge]
        on = np.zeros(len(GS), dtype=bool)  # grid vertices on this shape's creases
        on[E[edge][_crossings(GS, E[edge], A[arc], B[arc])[1]]] = True
        failed = np.zeros(len(GS), dtype=bool)
        snapped = np.zeros(len(GS), dtype=bool)  # moved onto a piece of this shape's creases
        if len(C):
            # each corner takes its nearest grid vertex (the nearest corner, where two pick one),
            # unless a grid vertex sits on it already
            dist, v = tree.query(C)
            first = _least_per(v, dist)
            first = first[~locked[v[first]] & (np.linalg.norm(GS[v[first]] - C[first], axis=1) > 1e-12)]
            GS, moved = _try_moves(GS, GF, faces_of, v[first], C[first], on)
            locked[v[first][moved]] = on[v[first][moved]] = True
        # where this shape's creases cross an earlier one's, the nearest vertex on that one moves
        # to the crossing: it stays on the earlier crease and is on this one too
        X, v = _meetings(GS, owner, earlier, A, B, chord)
        if len(v):
            GS, moved = _try_moves(GS, GF, faces_of, v, X, on)
            on[v[moved]] = True
            owner[v[moved]] = -1  # at a crossing of two creases: it stays there
        for _ in range(PASSES):
            # an edge from a vertex on the crease does not cross it; a vertex moves only onto it,
            # so after the first pass only the pairs that crossed can cross still
            hit = _crossings(GS, E[edge], A[arc], B[arc])[0] & ~on[E[edge]].any(axis=1)
            edge, arc = edge[hit], arc[hit]
            hit = np.ones(len(edge), dtype=bool)
            if not hit.any():
                break
            ends = E[edge[hit]]
            x = _circles_meet(A[arc[hit]], B[arc[hit]], GS[ends[:, 0]], GS[ends[:, 1]])
            # the endpoint nearer the crossing, or the other where that one is locked or could
            # not move in the last pass
            near0 = np.einsum("ij,ij->i", GS[ends[:, 0]], x) >= np.einsum("ij,ij->i", GS[ends[:, 1]], x)
            pick = np.where(near0, ends[:, 0], ends[:, 1])
            other = np.where(near0, ends[:, 1], ends[:, 0])
            pick = np.where(locked[pick] | failed[pick], other, pick)
            keep = ~locked[pick]
            if not keep.any():
                break
            pick, to = pick[keep], arc[hit][keep]
            target = _closest_on_arcs(GS[pick], A[to], B[to])
            # a vertex that several crossings pick takes its smallest move
            first = _least_per(pick, np.linalg.norm(target - GS[pick], axis=1))
            GS, moved = _try_moves(GS, GF, faces_of, pick[first], target[first], on)
            done = pick[first][moved]
            on[done] = locked[done] = True
            snapped[done] = True
            failed[pick[first][~moved]] = True
            if not moved.any():
                break
        owner[snapped] = shape
        earlier.append((A, B))
    return GS, np.any(GS != GS0, axis=1)


def _meetings(GS, owner, earlier, A, B, chord):
    """The points X (r, 3) where the crease pieces A-B (each (k, 3)) cross those of earlier shapes
    (`earlier`: their (A, B) pieces, by shape), and for each the grid vertex v (r,) on that
    earlier crease (owner (k_grid,): the shape a vertex was moved onto the crease of) nearest to
    it, within `chord`; one point per vertex, the nearest."""
    found_X, found_v = [np.zeros((0, 3))], [np.zeros(0, dtype=np.int64)]
    for shape, (P, Q) in enumerate(earlier):
        mine = np.flatnonzero(owner == shape)
        if len(P) == 0 or len(mine) == 0:
            continue
        reach = 0.505 * (np.linalg.norm(A - B, axis=1).max() + np.linalg.norm(P - Q, axis=1).max()) + 1e-12
        pairs = cKDTree(normalize(A + B)).sparse_distance_matrix(cKDTree(normalize(P + Q)), reach,
                                                                   output_type="ndarray")
        i, j = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
        x = _circles_meet(P[j], Q[j], A[i], B[i])
        x = x[_between(A[i], B[i], x) & _between(P[j], Q[j], x) & np.all(np.isfinite(x), axis=1)]
        if len(x) == 0:
            continue
        dist, k = cKDTree(GS[mine]).query(x, distance_upper_bound=chord)
        near = np.isfinite(dist)
        found_X.append(x[near])
        found_v.append(mine[k[near]])
    X, v = np.concatenate(found_X), np.concatenate(found_v)
    first = _least_per(v, np.linalg.norm(X - GS[v], axis=1))
    return X[first], v[first]
