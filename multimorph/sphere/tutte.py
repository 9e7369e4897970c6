"""Tutte-style spherical embedding, and the planar machinery it shares with the conformal map.

A closed genus-0 mesh minus the star of one vertex p is a disk. Put the 1-ring of p on a convex
polygon and every other vertex at a weighted average of its neighbours (positive weights): by
Tutte's theorem the planar map is a bijection onto the polygon. Inverse stereographic projection
then sends the disk to the sphere minus a cap and p itself to the pole, covering the sphere once.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from ..errors import MeshTopologyError
from ..mesh.laplacian import adjacency, cotangents, vertex_areas
from . import mobius, quality
from .sparse import ND_MIN_SIZE, Factor, nested_dissection, restrict


def edge_lengths_graph(V, F) -> sp.csr_matrix:
    """Sparse (n, n) upper-triangular matrix of edge lengths, for shortest paths. F (m, 3) must be
    closed and consistently oriented (every map here checks that first): each edge is then the
    half-edge i -> j with i < j of exactly one face, and no adjacency matrix need be built."""
    i, j = F.ravel(), np.roll(F, -1, axis=1).ravel()
    up = i < j
    i, j = i[up], j[up]
    lengths = np.linalg.norm(V[i] - V[j], axis=1)
    # a zero-length edge would vanish from the sparse graph: keep it, tiny
    lengths = np.maximum(lengths, 1e-300)
    return sp.csr_matrix((lengths, (i, j)), shape=(len(V), len(V)))


def min_corner_angle_per_vertex(V, F, cot=None) -> np.ndarray:
    """Smallest face-corner angle (radians) among the faces around each vertex, (n,). cot (m, 3),
    optional: the corner cotangents, if already computed."""
    if cot is None:
        cot = cotangents(V, F)
    # the smallest angle of a face has the largest cotangent
    face_min = np.arctan2(1.0, cot.max(axis=1))
    worst = np.full(len(V), np.pi)
    for k in range(3):
        np.minimum.at(worst, F[:, k], face_min)
    return worst


def puncture_vertex(V, F, cot=None) -> int:
    """A vertex in the middle of the shape with a well-shaped 1-ring, where the map is punctured.
    cot (m, 3), optional: the corner cotangents, if already computed.

    The middle (the vertices whose larger geodesic distance to the two ends of the shape is near the
    smallest; among them the one whose smallest corner angle is largest) keeps elongated shapes
    balanced: each end is then squeezed by the conformal map only as much as
    its own length demands, instead of one end carrying the squeeze of the whole length."""
    X = V - V.mean(axis=0)
    axis = np.linalg.svd(X, full_matrices=False)[2][0]
    G = edge_lengths_graph(V, F)
    a = int(np.argmax(X @ axis))
    da = dijkstra(G, directed=False, indices=a)
    b = int(np.argmax(np.where(np.isfinite(da), da, -1.0)))
    db = dijkstra(G, directed=False, indices=b)
    ecc = np.maximum(da, db)
    lo, hi = ecc.min(), ecc[np.isfinite(ecc)].max()
    # near enough to the middle: within a tenth of the range of eccentricities
    candidates = np.flatnonzero(ecc <= lo + 0.1 * (hi - lo))
    candidates = candidates[np.argsort(ecc[candidates], kind="stable")]
    quality = min_corner_angle_per_vertex(V, F, cot)[candidates]
    return int(candidates[np.argmax(quality)])


def one_ring(F, p) -> np.ndarray:
    """Neighbours of vertex p in counter-clockwise order seen from outside, (k,)."""
    fi, ci = np.nonzero(F == p)
    nxt = dict(zip(F[fi, (ci + 1) % 3].tolist(), F[fi, (ci + 2) % 3].tolist()))
    start = int(F[fi[0], (ci[0] + 1) % 3])
    ring = [start]
    for _ in range(len(fi) - 1):
        ring.append(nxt[ring[-1]])
    return np.asarray(ring, dtype=np.int64)


def spd_solver(A, order=None):
    """Factor a sparse symmetric positive definite matrix (k, k) once; returns solve(B) for B (k,) or
    (k, r). order (k,), optional: an elimination order of the unknowns (see `sparse.Factor`)."""
    return Factor(A, order).solve


def laplacian_from_weights(W) -> sp.csr_matrix:
    """L = D - W for a symmetric weight matrix W (n, n) with zero diagonal."""
    W = sp.csr_matrix(W)
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()


def harmonic_disk(L, p, ring, z_ring, order=None) -> np.ndarray:
    """Solve L z = 0 at every vertex off the star of p with z = z_ring on the 1-ring.

    L (n, n) Laplacian, ring (k,) the 1-ring of p, z_ring (k,) complex, order (n,) optional: a vertex
    elimination order (`sparse.nested_dissection`). Returns z (n,) complex with z[p] = nan (p is the
    point at infinity)."""
    n = L.shape[0]
    free = np.ones(n, dtype=bool)
    free[ring] = False
    free[p] = False
    I = np.flatnonzero(free)
    L_I = L[I]
    rhs = -(L_I[:, ring] @ np.column_stack([z_ring.real, z_ring.imag]))
    x = spd_solver(L_I[:, I], None if order is None else restrict(order, I, n))(rhs)
    z = np.full(n, np.nan, dtype=np.complex128)
    z[ring] = z_ring
    z[I] = x[:, 0] + 1j * x[:, 1]
    return z


def planar_folds(z, F, p) -> np.ndarray:
    """Faces (indices) not containing p whose planar image is not counter-clockwise."""
    keep = ~(F == p).any(axis=1)
    a, b, c = z[F[:, 0]], z[F[:, 1]], z[F[:, 2]]
    # the determinant in the differences, accurate for tiny triangles
    area = ((b - a).conjugate() * (c - a)).imag
    bad = keep & ~(area > 0)
    return np.flatnonzero(bad)


# a centring Möbius map that flips at most this many faces (or one in 2000) is kept with its slivers
# repaired one by one; up to this share of the faces, by local untangling (more is no sliver repair)
CENTRE_REPAIR_FACES = 8
CENTRE_UNTANGLE_SHARE = 0.05
# bisections of a blocked centring step, and the centroid norm below which a map counts as centred
CENTRE_BISECTIONS = 12
CENTRED = 1e-9


def _centred(S, vertex_weights) -> bool:
    w = np.asarray(vertex_weights, dtype=np.float64)
    return bool(np.linalg.norm(w @ S) / w.sum() < CENTRED)


def _unfolded(S, F):
    return bool(np.isfinite(S).all() and np.all(quality.orientation(S, F) > 0.0))


def _repaired_slivers(S, F):
    """S (n, 3) with its flipped slivers repaired, and their number; (None, 0) if they are more
    than CENTRE_UNTANGLE_SHARE of the faces, or the repair fails, or the faces would no longer
    cover the sphere once. A few are repaired one by one (`conformal.fix_slivers`: a corner moved
    just across the great circle of the other two), more by local untangling (`foldfree.untangle`)."""
    from .conformal import fix_slivers  # conformal imports this module
    from .foldfree import untangle

    k = quality.folds(S, F) if np.isfinite(S).all() else len(F)
    if k > max(CENTRE_REPAIR_FACES, CENTRE_UNTANGLE_SHARE * len(F)):
        return None, 0
    R = None
    if k <= max(CENTRE_REPAIR_FACES, len(F) // 2000):
        R, left = fix_slivers(S, F)
        if left:
            R = None
    if R is None:
        try:
            R = untangle(S, F)
        except MeshTopologyError:
            return None, 0
    if not (_unfolded(R, F) and quality.coverage_error(R, F) <= 1e-9):
        return None, 0
    return R, k


def _safe_or_repaired(S, F, repair):
    """(S, 0) if S (n, 3) has no folded face, else (its repair, the faces repaired) if repair and
    `_repaired_slivers` can, else (None, 0)."""
    if _unfolded(S, F):
        return S, 0
    return _repaired_slivers(S, F) if repair else (None, 0)


def centre_by_safe_steps(S, F, vertex_weights, tol: float = 1e-12, max_iter: int = 100,
                         repair: bool = True) -> tuple[np.ndarray, int]:
    """The Newton steps of `mobius.center` without folding a face of F: S (n, 3), fold-free, -> the
    most centred map reached, (n, 3), and the number of slivers repaired on the way. A Möbius map
    keeps circles but not great circles, so a sliver (three corners nearly on one great circle) can
    flip: a step is kept if it folds no face, or (repair=True) only a few that `_repaired_slivers`
    repairs; any other is shortened to the largest fraction of its boost that is (bisected), so that
    the slivers are repaired a few at a time as the path reaches them."""
    w = np.asarray(vertex_weights, dtype=np.float64)
    w = w / w.sum()
    repaired = 0
    for _ in range(max_iter):
        mu = w @ S
        if np.linalg.norm(mu) < tol:
            break
        c = mobius.centring_step(S, w, mu)
        if c is None:
            break
        T, k = _safe_or_repaired(mobius.boost(S, c), F, repair)
        if T is None:
            # the largest fraction of this step that is safe or can be repaired, by bisection
            lo, hi = 0.0, 1.0
            for _ in range(CENTRE_BISECTIONS):
                mid = 0.5 * (lo + hi)
                X, kx = _safe_or_repaired(mobius.boost(S, mid * c), F, repair)
                if X is None:
                    hi = mid
                else:
                    lo, T, k = mid, X, kx
            if T is None:
                break
        if not np.linalg.norm(w @ T) < np.linalg.norm(mu):
            break
        S = T
        repaired += k
    return S, repaired


def centre_if_safe(S, F, vertex_weights) -> tuple[np.ndarray, bool, int | None, int]:
    """Möbius-centre S (n, 3) (area-weighted centroid at 0) without folding a face: a Möbius map
    moves the vertices conformally, but the flat-cornered triangle of a sliver can flip when its
    three vertices no longer lie on nearly the same great circle (decimated-max.obj split 4:1 at
    its edge midpoints: 6 of 42k faces). If the full centring flips a few slivers, they are
    repaired locally (`_repaired_slivers`); otherwise the map is centred by steps that stop where
    more would flip than can be repaired, repairing them as they come (`centre_by_safe_steps`).
    Returns the map, whether it is centred (centroid norm below CENTRED), its number of folded
    faces if that was counted (None otherwise), and the number of slivers repaired."""
    C, _ = mobius.center(S, vertex_weights)
    if np.isfinite(C).all():
        k = quality.folds(C, F)
        if k == 0:
            return C, True, 0, 0
        folds_S = quality.folds(S, F) if np.isfinite(S).all() else len(F)
        if k <= folds_S:
            return C, True, k, 0
        R, fixed = _repaired_slivers(C, F)
        if R is not None:
            # the repair moved a few corners off the centred positions: centre again, safely
            R, more = centre_by_safe_steps(R, F, vertex_weights)
            return R, _centred(R, vertex_weights), 0, fixed + more
    else:
        folds_S = quality.folds(S, F) if np.isfinite(S).all() else len(F)
    if folds_S == 0:
        P, fixed = centre_by_safe_steps(S, F, vertex_weights)
        return P, _centred(P, vertex_weights), 0, fixed
    return S, False, None, 0


def to_sphere(z, p, vertex_weights, F=None) -> np.ndarray:
    """Planar map z (n,) complex with p at infinity to the sphere, (n, 3): scale so that half of the
    weight lies inside the unit circle, project, send p to the south pole, Möbius-centre (only if
    that keeps every face of F unfolded, when F is given)."""
    m = np.abs(z)
    m[p] = np.inf
    order = np.argsort(m, kind="stable")
    cw = np.cumsum(vertex_weights[order])
    median = m[order][min(np.searchsorted(cw, 0.5 * cw[-1]), len(m) - 2)]
    if not (np.isfinite(median) and median > 0):
        median = 1.0
    zz = z / median
    zz[p] = 0.0
    S = mobius.inverse_stereographic(zz)
    S[p] = (0.0, 0.0, -1.0)
    if F is None:
        return mobius.center(S, vertex_weights)[0]
    return centre_if_safe(S, F, vertex_weights)[0]


def tutte_map(V, F, p=None) -> tuple[np.ndarray, dict]:
    """Tutte embedding onto the sphere with uniform weights. V (n, 3), F (m, 3) closed genus-0.
    Returns S (n, 3) unit vectors and a small info dict (puncture vertex).

    Uniform weights ignore the geometry, so a Tutte map squeezes where the connectivity is long and
    thin (a strip one triangle wide, many triangles long) to below double precision. If the planar
    map has degenerate faces, the puncture is moved to the vertex of highest valence (a fan centre
    that such strips hang from) and tried again; if that folds too, the sphere minus the two ends
    of the shape is embedded as a cylinder with the same weights (`conformal.two_pole_map`)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    L = laplacian_from_weights(adjacency(F, len(V)))
    order = nested_dissection(V, F) if len(V) >= ND_MIN_SIZE else None
    candidates = [puncture_vertex(V, F) if p is None else int(p)]
    if p is None:
        candidates.append(int(np.argmax(np.bincount(F.ravel(), minlength=len(V)))))
    for q in candidates:
        ring = one_ring(F, q)
        k = len(ring)
        # a regular polygon traversed clockwise, like the inverted 1-ring of the conformal map
        z_ring = np.exp(-2j * np.pi * np.arange(k) / k)
        z = harmonic_disk(L, q, ring, z_ring, order)
        if len(planar_folds(z, F, q)) == 0:
            return to_sphere(z, q, vertex_areas(V, F), F), {"poles": 1, "puncture": int(q)}
    # squeezed below double precision in the plane: embed the sphere minus two ends as a cylinder
    # with the same uniform weights, where a long tube stays linear
    from .conformal import two_pole_map

    S, info = two_pole_map(V, F, weights=adjacency(F, len(V)))
    info.pop("raised_weights", None)
    return S, info
