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

from ..mesh.laplacian import adjacency, cotangents, vertex_areas
from . import mobius
from .sparse import ND_MIN_SIZE, Factor, nested_dissection, restrict


def edge_lengths_graph(V, F) -> sp.csr_matrix:
    """Sparse (n, n) upper-triangular matrix of edge lengths, for shortest paths."""
    A = sp.triu(adjacency(F, len(V)), 1).tocoo()
    lengths = np.linalg.norm(V[A.row] - V[A.col], axis=1)
    # a zero-length edge would vanish from the sparse graph: keep it, tiny
    lengths = np.maximum(lengths, 1e-300)
    return sp.csr_matrix((lengths, (A.row, A.col)), shape=(len(V), len(V)))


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


def centre_if_safe(S, F, vertex_weights) -> tuple[np.ndarray, bool, int | None]:
    """Möbius-centre S (n, 3) (area-weighted centroid at 0) unless that folds a face: a Möbius map
    moves the vertices conformally, but the flat-cornered triangle of a sliver can flip when its
    three vertices no longer lie on nearly the same great circle. Returns the map, whether it
    was centred, and its number of folded faces if that was counted (None otherwise)."""
    from . import quality

    C, _ = mobius.center(S, vertex_weights)
    if np.isfinite(C).all():
        k = quality.folds(C, F)
        if k == 0 or k <= quality.folds(S, F):
            return C, True, k
    return S, False, None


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
