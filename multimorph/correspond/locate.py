"""Point location on a sphere map: which spherical triangle of (S, F) holds each query direction.

A query unit vector p lies in the spherical triangle (a, b, c) (counter-clockwise, det[a, b, c] > 0)
exactly when it is on the inner side of the three great circles through its edges:
p . (a x b) >= 0, p . (b x c) >= 0, p . (c x a) >= 0. These three conditions describe the cone
spanned by a, b, c, so no extra hemisphere test is needed.

Search: a KD-tree over the faces' (normalized) centroids gives a few candidate faces per point, all
tested at once. The few points whose triangle is not among them (long thin spherical triangles,
whose centroids are far from parts of them) walk from their best candidate across the edge they
are outside of, a stochastic visibility walk (Devillers, Pion & Teillaud 2002), which terminates in
any triangulation. Nothing ever loops over all faces.

Points on an edge or at a vertex belong to every triangle there; a tolerance of `EPS` (the sine of
the angular distance to the edge's great circle) accepts them in one of them, so there are no gaps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import MeshTopologyError
from ..mesh.distance import spatial_order
from ..mesh.measure import cross
from .grids import normalize

EPS = 1e-12
CANDIDATES = 4
FALLBACK_CANDIDATES = 64
# queries of at least this many points use both cores' threads; below it starting the threads costs
# more than they save (the alignment locates a few hundred points hundreds of times)
THREADED_QUERY = 50_000
# queries of at least this many points are made in Z-order, which keeps the tree in cache
ORDERED_QUERY = 4096


@dataclass(frozen=True)
class MapIndex:
    """Search structure of one sphere map, reusable across queries: S (n, 3) unit vectors, F (m, 3),
    C (m, 3, 3) edge cross products [a x b, b x c, c x a], U (m, 3, 3) the same normalized,
    nbr (m, 3) face across edge k (F[f, k] -> F[f, k+1]) or -1, tree over face centroids."""

    S: np.ndarray
    F: np.ndarray
    C: np.ndarray
    U: np.ndarray
    nbr: np.ndarray
    tree: cKDTree


def face_neighbors(F) -> np.ndarray:
    """nbr (m, 3): the face across edge k of face f (the edge F[f, k] -> F[f, (k+1) % 3]), found
    as the face holding the reversed half-edge; -1 on boundary edges."""
    F = np.asarray(F, dtype=np.int64)
    n = int(F.max()) + 1
    u, v = F.ravel(), np.roll(F, -1, axis=1).ravel()
    # closed manifold meshes (the usual case): one sort pairs every half-edge with its twin
    pair_key = (np.minimum(u, v) * n + np.maximum(u, v)) * 2 + (u > v)
    order = np.argsort(pair_key)
    if len(order) % 2 == 0:
        sk = pair_key[order]
        first, second = sk[0::2], sk[1::2]
        if ((first >> 1) == (second >> 1)).all() and not (first & 1).any() and (second & 1).all():
            if len(first) < 2 or ((first[1:] >> 1) != (first[:-1] >> 1)).all():
                nbr = np.empty(len(u), dtype=np.int64)
                nbr[order[0::2]] = order[1::2] // 3
                nbr[order[1::2]] = order[0::2] // 3
                return nbr.reshape(-1, 3)
    key = u * n + v
    order = np.argsort(key)
    skey = key[order]
    rev = v * n + u
    pos = np.searchsorted(skey, rev).clip(max=len(skey) - 1)
    found = skey[pos] == rev
    nbr = np.where(found, order[pos] // 3, -1)
    return nbr.reshape(-1, 3)


def build_index(S_map, F_map) -> MapIndex:
    """Precompute the search structure of a sphere map S_map (n, 3), F_map (m, 3)."""
    S = normalize(S_map)
    F = np.asarray(F_map, dtype=np.int64)
    if len(F) == 0:
        raise MeshTopologyError("sphere map: it has no faces to locate points in")
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    C = np.stack([cross(a, b), cross(b, c), cross(c, a)], axis=1)
    length = np.linalg.norm(C, axis=2, keepdims=True)
    U = np.divide(C, length, out=np.zeros_like(C), where=length > 0)
    centroid = normalize(a + b + c)
    # unbalanced: two thirds of the build time, queries as fast
    return MapIndex(S, F, C, U, face_neighbors(F), cKDTree(centroid, balanced_tree=False))


def edge_scores(U, faces, p):
    """Signed sines (..., 3) of p's angular distances to the three edge circles of `faces`."""
    return np.einsum("...ec,...c->...e", U[faces], p)


def _best_of(index, p, k):
    k = min(k, len(index.F))
    _, cand = index.tree.query(p, k=k, workers=-1 if len(p) >= THREADED_QUERY else 1)
    cand = cand.reshape(len(p), k)
    s = edge_scores(index.U, cand, p[:, None, :])
    score = np.minimum(np.minimum(s[..., 0], s[..., 1]), s[..., 2])
    j = score.argmax(axis=1)
    rows = np.arange(len(p))
    return cand[rows, j], score[rows, j]


def _walk(index, p, face, score, max_steps):
    """Stochastic visibility walk from `face` for every point p (r, 3); returns the face holding
    it, or the best-scoring face seen when a walk does not arrive (maps that do not cover the sphere)."""
    rng = np.random.default_rng(0)
    best, best_score = face.copy(), score.copy()
    cur = face.copy()
    active = np.flatnonzero(score < -EPS)
    steps = np.arange(3)
    for _ in range(max_steps):
        if active.size == 0:
            break
        s = edge_scores(index.U, cur[active], p[active])
        sc = s.min(axis=1)
        better = sc > best_score[active]
        best[active[better]] = cur[active[better]]
        best_score[active[better]] = sc[better]
        out = sc < -EPS
        active, s = active[out], s[out]
        # leave through a random one of the edges the point is outside of
        order = (rng.integers(0, 3, size=len(active))[:, None] + steps) % 3
        neg = np.take_along_axis(s, order, axis=1) < -EPS
        edge = order[np.arange(len(active)), neg.argmax(axis=1)]
        nxt = index.nbr[cur[active], edge]
        keep = nxt >= 0
        active = active[keep]
        cur[active] = nxt[keep]
    return best, best_score


def barycentric(index, faces, p) -> np.ndarray:
    """Barycentric coordinates (k, 3) of the central projection of unit vectors p (k, 3) onto the
    flat triangles `faces` (k,): the weights w with w . [a, b, c] parallel to p, sum 1, clipped at 0
    for points accepted within the edge tolerance."""
    return barycentric_in(index.C[faces], p)


def barycentric_in(C, p) -> np.ndarray:
    """`barycentric` with the triangles' edge cross products C (k, 3, 3) (MapIndex.C rows) given."""
    w = np.stack(
        [np.einsum("ij,ij->i", C[:, 1], p), np.einsum("ij,ij->i", C[:, 2], p), np.einsum("ij,ij->i", C[:, 0], p)],
        axis=1,
    )
    w = np.maximum(w, 0.0)
    total = w.sum(axis=1, keepdims=True)
    return np.divide(w, total, out=np.full_like(w, 1.0 / 3.0), where=total > 0)


def locate(
    S_map, F_map, points, index: MapIndex | None = None, candidates: int = CANDIDATES
) -> tuple[np.ndarray, np.ndarray]:
    """For every query direction, the spherical triangle of the map holding it.

    S_map (n, 3) sphere positions, F_map (m, 3) counter-clockwise faces covering the sphere once,
    points (k, 3) query vectors (normalized here). Returns face (k,) int64 and barycentric (k, 3),
    the coordinates of the point's central projection onto the flat triangle S_map[F_map[face]].
    Every point gets a face. Pass `index=build_index(S_map, F_map)` to reuse the search structure.
    candidates: faces (nearest centroids) tested before a point walks; the best of them is taken,
    so that a point on an edge gets the face it is most inside of, which fewer candidates (faster)
    may not find."""
    if index is None:
        index = build_index(S_map, F_map)
    p = normalize(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    if len(p) >= ORDERED_QUERY:
        order = spatial_order(p)
        face, score = np.empty(len(p), dtype=np.int64), np.empty(len(p))
        face[order], score[order] = _best_of(index, p[order], candidates)
    else:
        face, score = _best_of(index, p, candidates)
    # the walks take the misses in their given order, as their random steps depend on it
    miss = np.flatnonzero(score < -EPS)
    if miss.size:
        max_steps = 100 + 4 * int(np.sqrt(len(index.F)))
        f, s = _walk(index, p[miss], face[miss], score[miss], max_steps)
        lost = s < -EPS
        if lost.any():
            # only maps that are not a fold-free cover get here: take the best of many candidates
            f2, s2 = _best_of(index, p[miss[lost]], FALLBACK_CANDIDATES)
            take = s2 > s[lost]
            f[np.flatnonzero(lost)[take]] = f2[take]
        face[miss] = f
    return face.astype(np.int64), barycentric(index, face, p)
