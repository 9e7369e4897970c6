"""Combinatorial structure of a triangle mesh: edges, boundaries, manifoldness, components, winding.

Everything here looks at F only (vertex indices), never at positions: two vertices at the same
place are different vertices until they are welded (see `repair`).

Half-edge `h` of face `f` is corner `k = h % 3` going from F[f, k] to F[f, (k + 1) % 3]; `h = 3 f + k`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


def _components(g):
    """(count, labels) of the connected pieces of sparse graph g, links read as undirected."""
    # Weak connectivity of the directed graph is the same partition and skips building A + A^T.
    return connected_components(g, directed=True, connection="weak")


def halfedges(F) -> np.ndarray:
    """Directed edges (3m, 2) in half-edge order h = 3 f + k: F[f, k] -> F[f, (k + 1) % 3]."""
    F = np.asarray(F, dtype=np.int64)
    return np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)


@dataclass(frozen=True)
class EdgeTable:
    """Undirected edges of a mesh and their incidence.

    E        (k, 2) unique edges, E[:, 0] < E[:, 1] (E[:, 0] == E[:, 1] for collapsed faces)
    FE       (m, 3) edge index of each half-edge: FE[f, k] is edge F[f, k]-F[f, (k+1)%3]
    count    (k,) number of faces on each edge (a face counted twice if it uses the edge twice)
    order    (3m,) half-edges sorted by edge, so that each edge's half-edges are consecutive
    start    (k + 1,) edge e's half-edges are order[start[e]:start[e + 1]]
    n        number of vertex slots F refers to (max index + 1)
    """

    E: np.ndarray
    FE: np.ndarray
    count: np.ndarray
    order: np.ndarray
    start: np.ndarray
    n: int


def edge_table(F) -> EdgeTable:
    """Unique undirected edges and edge-face incidence, by one sort of integer edge keys. F (m, 3)."""
    F = np.asarray(F, dtype=np.int64)
    tail, head = F.ravel(), F[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(tail, head), np.maximum(tail, head)
    n = int(F.max()) + 1 if F.size else 0
    key = lo * max(n, 1) + hi
    order = np.argsort(key)
    skey = key[order]
    first = np.empty(len(skey), dtype=bool)
    first[:1] = True
    first[1:] = skey[1:] != skey[:-1]
    edge_of_sorted = np.cumsum(first) - 1
    he_edge = np.empty(len(key), dtype=np.int64)
    he_edge[order] = edge_of_sorted
    start = np.append(np.flatnonzero(first), len(skey))
    E = np.stack([lo[order[start[:-1]]], hi[order[start[:-1]]]], axis=1)
    return EdgeTable(E=E, FE=he_edge.reshape(-1, 3), count=np.diff(start), order=order, start=start, n=n)


def edges(F) -> np.ndarray:
    """Unique undirected edges (k, 2) with E[:, 0] <= E[:, 1], sorted. F (m, 3)."""
    return edge_table(F).E


def boundary_edges(F, table: EdgeTable | None = None) -> np.ndarray:
    """Edges (b, 2) that belong to exactly one face."""
    t = table or edge_table(F)
    return t.E[t.count == 1]


def nonmanifold_edges(F, table: EdgeTable | None = None) -> np.ndarray:
    """Edges (b, 2) shared by more than two faces."""
    t = table or edge_table(F)
    return t.E[t.count > 2]


def boundary_loops(F, table: EdgeTable | None = None) -> int:
    """Number of boundary loops: connected pieces of the graph of boundary edges.

    Exact for manifold meshes (every boundary vertex then has exactly two boundary edges); where
    two holes touch at one vertex they count as one loop, but such a vertex is non-manifold anyway.
    """
    B = boundary_edges(F, table)
    if len(B) == 0:
        return 0
    verts, idx = np.unique(B, return_inverse=True)
    idx = idx.reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(B)), (idx[:, 0], idx[:, 1])), shape=(len(verts), len(verts)))
    return int(_components(g)[0])


def _paired_halfedges(t: EdgeTable):
    """Pairs (a, b, edge) of half-edges on the same edge: consecutive ones in the sorted order,
    which chains all half-edges of an edge together (enough for connectivity)."""
    e = t.FE.ravel()[t.order]
    same = e[1:] == e[:-1]
    return t.order[:-1][same], t.order[1:][same], e[:-1][same]


def vertex_fans(F, table: EdgeTable | None = None) -> np.ndarray:
    """Number of fans (n,) at each vertex: groups of its faces connected through edges at the
    vertex. 1 for a manifold vertex, 0 for an unreferenced one, > 1 where a mesh is pinched."""
    F = np.asarray(F, dtype=np.int64)
    t = table or edge_table(F)
    m = len(F)
    a, b, _ = _paired_halfedges(t)
    # Corner c = 3 f + k sits at vertex F[f, k]; half-edge h covers corners h (its tail) and
    # next(h) (its head). Link the corners of two half-edges on the same edge by vertex.
    nxt = lambda h: h - h % 3 + (h % 3 + 1) % 3  # noqa: E731
    Fr = F.ravel()
    same_dir = Fr[a] == Fr[b]
    ca1, ca2 = a, nxt(a)
    cb1 = np.where(same_dir, b, nxt(b))
    cb2 = np.where(same_dir, nxt(b), b)
    rows = np.concatenate([ca1, ca2])
    cols = np.concatenate([cb1, cb2])
    g = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(3 * m, 3 * m))
    nlab, label = _components(g)
    # Links only join corners at the same vertex, so every fan label belongs to one vertex.
    vertex_of_label = np.empty(nlab, dtype=np.int64)
    vertex_of_label[label] = Fr
    return np.bincount(vertex_of_label, minlength=t.n)


def nonmanifold_vertices(F, table: EdgeTable | None = None) -> np.ndarray:
    """Indices of vertices whose faces form more than one fan (pinched vertices), sorted."""
    return np.flatnonzero(vertex_fans(F, table) > 1)


def face_components(F, table: EdgeTable | None = None, manifold_edges_only: bool = False):
    """Connected pieces of the faces. Returns (count, label (m,)).

    Faces are linked when they share a vertex, so two pieces touching at one vertex are one piece
    (that vertex is reported as non-manifold). With manifold_edges_only, faces are linked only
    across edges with exactly two faces (the adjacency that winding can be propagated along).
    """
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if manifold_edges_only:
        t = table or edge_table(F)
        a, b, e = _paired_halfedges(t)
        ok = t.count[e] == 2
        rows, cols = a[ok] // 3, b[ok] // 3
        g = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(m, m))
        return _components(g)
    n = table.n if table is not None else (int(F.max()) + 1 if F.size else 0)
    # Bipartite face-vertex graph: faces 0..m-1, vertices m..m+n-1.
    rows = np.repeat(np.arange(m), 3)
    cols = m + F.ravel()
    g = sp.coo_matrix((np.ones(3 * m, dtype=np.int8), (rows, cols)), shape=(m + n, m + n))
    _, label = _components(g)
    label = label[:m]
    uniq, label = np.unique(label, return_inverse=True)
    return len(uniq), label


def is_oriented(F, table: EdgeTable | None = None) -> bool:
    """True when the winding is consistent: no directed edge is used by two faces (and so every
    edge shared by two faces is traversed once in each direction)."""
    F = np.asarray(F, dtype=np.int64)
    t = table or edge_table(F)
    # Three or more faces on an edge must repeat one of its two directions.
    if (t.count > 2).any():
        return False
    a, b, _ = _paired_halfedges(t)
    Fr = F.ravel()
    return not bool((Fr[a] == Fr[b]).any())


def is_sphere(F) -> bool:
    """True when the faces F (m, 3) form a closed, consistently oriented, connected genus-0 surface:
    every edge in exactly two faces, crossed once each way, the faces connected across edges, and
    V - E + F = 2 over the referenced vertices. Such a mesh has no pinched vertex: splitting each
    vertex into one per fan adds (fans - 1) to V and gives a closed surface whose Euler
    characteristic is at most 2, so the sum of (fans - 1) is 0. Far cheaper than counting fans
    (one sort of the half-edges, no edge table)."""
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if m == 0:
        return False
    n = int(F.max()) + 1
    tail, head = F.ravel(), np.roll(F, -1, axis=1).ravel()
    # twice the edge's key plus the direction: sorted, every edge must show as exactly 2e, 2e + 1
    # (a collapsed edge u -> u has no second direction)
    key = (np.minimum(tail, head) * n + np.maximum(tail, head)) * 2 + (tail > head)
    order = np.argsort(key)
    first, second = key[order[0::2]], key[order[1::2]]
    if (first & 1).any() or not np.array_equal(second, first + 1):
        return False
    used = np.zeros(n, dtype=bool)
    used[tail] = True
    if int(used.sum()) - len(first) + m != 2:
        return False
    g = sp.coo_matrix((np.ones(len(first), dtype=np.int8), (order[0::2] // 3, order[1::2] // 3)), shape=(m, m))
    return int(_components(g)[0]) == 1


def orientation_classes(F, table: EdgeTable | None = None):
    """Split each piece (across two-face edges) into the faces that agree with its first face and
    those that do not.

    Returns (component (m,), flip (m,) bool, orientable (c,) bool): flipping the faces with
    flip=True makes the winding consistent within every orientable piece. Uses the double cover:
    node f+ / f- per face, linked so that f and g keep their relative orientation.
    """
    F = np.asarray(F, dtype=np.int64)
    t = table or edge_table(F)
    m = len(F)
    a, b, e = _paired_halfedges(t)
    ok = t.count[e] == 2
    a, b = a[ok], b[ok]
    Fr = F.ravel()
    # Consistent neighbours traverse the shared edge in opposite directions (tail of one = head
    # of the other is implied by the edge being the same and the tails differing).
    agree = Fr[a] != Fr[b]
    fa, fb = a // 3, b // 3
    rows = np.concatenate([fa, fa + m])
    cols = np.concatenate([np.where(agree, fb, fb + m), np.where(agree, fb + m, fb)])
    g = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(2 * m, 2 * m))
    _, lab = _components(g)
    plus, minus = lab[:m], lab[m:]
    ncomp, comp = face_components(F, t, manifold_edges_only=True)
    orientable = np.ones(ncomp, dtype=bool)
    orientable[comp[plus == minus]] = False
    # Each orientable piece splits into two classes of double-cover nodes; keep the class that
    # holds more "+" nodes (fewest flips), ties broken by label so that exactly one class wins.
    cp = np.bincount(plus, minlength=2 * m)
    keep = (cp[plus] > cp[minus]) | ((cp[plus] == cp[minus]) & (plus < minus))
    flip = ~keep & orientable[comp]
    return comp, flip, orientable
