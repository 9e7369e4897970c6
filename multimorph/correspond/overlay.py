"""Overlay of sphere maps: the arrangement of the great-arc edges of two (or, repeated, N) maps.

The overlay of maps A and B has every vertex of A and of B, every crossing of an A-edge with a
B-edge, and as faces the non-empty intersections of an A-face with a B-face, convex spherical
polygons. Overlays are kept as polygon maps (`PolyMap`), so that the overlay of overlays is again
the arrangement of all the inputs' edges, whatever the order; only the final map is triangulated.

Every vertex is labelled by what it is for each input k (`fk`, `fid`): a vertex of k, a point on
an edge of k, or a point inside a face of k. Vertices are welded by these labels, never by
coordinates, and the labels give every output position exactly: an input's own vertices are
copied, points on its edges are placed on the original edge at the parameter where the great
arcs cross (central projection), points inside its faces at their barycentric coordinates in the
map triangle, applied to the original triangle.

Predicates. All combinatorial decisions come from one predicate, on which side of the great circle
of an input edge (a "line") a point lies, for points that are input vertices or crossings of two
lines (`predicates`: floating point with an error bound, exact integers in the uncertain cases).
Degeneracies are resolved from these signs: a point of one map on a line of the other is on that
edge (or, on two lines through a vertex, is that vertex), and collinear edges share their
pieces. Rounding-level degeneracies (a vertex 1e-16 off an edge because its coordinates were
rounded, as in subdivided, rotated or latitude-longitude grids) are snapped: a distance below
`tau` radians (and below TAU_REL times the local edge lengths, so that maps with tiny triangles
are left exact) counts as zero. Snapping is a tolerance, so the result is checked (every edge
used once in each direction, Euler characteristic 2, every polygon side on an input edge, the
polygon runs consistent); should a snapped overlay fail the check, it is recomputed exactly
(tau = 0), which is consistent by construction.

Search. Every point is located in the other map (KD-tree over polygon centroids, then a
visibility walk). An edge of map 2 that starts strictly inside a polygon of map 1 is followed
polygon by polygon (it leaves a convex polygon through the side whose first vertex is right of
it and second left), which meets exactly the edges it crosses; edges whose walk meets a zero sign
(through a vertex, along an edge, ending on the boundary) and edges without such a start go to
the general search: KD-trees over the edges' bounding caps, grouped by cap radius (so maps with
very uneven edge lengths stay cheap), and a classification of each candidate pair by its four
endpoint signs. Polygons are assembled by grouping (vertex, polygon of map 1, polygon of map 2)
incidences by polygon pair and ordering each group by angle about its centroid (exactly, where
the float angles are too close to trust); all of it is vectorized.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..errors import MultimorphError
from ..mesh.measure import cross
from .grids import normalize
from .predicates import (
    ccw_order,
    cross_accurate,
    exact_orient,
    exact_orient_crossing,
    exact_points,
    orient_filter,
    unit_float,
)

TAU = 1e-13  # snap distance (radians) for rounding-level degeneracies
TAU_REL = 1e-6  # ...and at most this fraction of the edge lengths around the point and of the line
CAP_MARGIN = 1e-11  # added to the bounding caps of edges, above any snap distance
LOCATE_CANDIDATES = 6
WALK_STEPS = 100_000
FAST = 1e-12  # |sine of the distance to a line| above which the plain dot product decides
XERR = 4e-15  # error of a computed crossing direction, divided by the sine of the crossing angle
VERTEX, EDGE, FACE = 0, 1, 2  # feature kinds: what a vertex is for an input
BIG = np.iinfo(np.int64).max


class Inconsistent(Exception):
    """The (snapped) predicates did not describe one arrangement; recompute exactly."""


@dataclass
class Inputs:
    """The N input shapes and their sphere maps, shared by every overlay.

    V, F, S: per input k, (n_k, 3) positions, (m_k, 3) faces, (n_k, 3) unit sphere positions.
    Sg (sum n_k, 3) all sphere positions, voff (N + 1,) offsets into it. E: per input its unique
    edges (e_k, 2) (lo < hi), ekey the sorted keys lo * n_k + hi with eorder mapping them back.
    Lines are all inputs' edges: L (nl, 2) global vertex ids, loff (N + 1,) offsets, llen (nl,)
    chord lengths, lnorm (nl, 3) normals a x b, lnlen (nl,) their lengths, lunit unit normals.
    hv (sum n_k,) the shortest edge at each vertex (chord length on the sphere)."""

    V: list
    F: list
    S: list
    Sg: np.ndarray
    voff: np.ndarray
    E: list
    ekey: list
    eorder: list
    L: np.ndarray
    loff: np.ndarray
    llen: np.ndarray
    lnorm: np.ndarray
    lnlen: np.ndarray
    lunit: np.ndarray
    hv: np.ndarray

    def edge_id(self, k, i, j) -> np.ndarray:
        """Edge ids (r,) of input k between local vertices i, j (r,), or -1 where there is none."""
        n = len(self.S[k])
        key = np.minimum(i, j) * n + np.maximum(i, j)
        ek = self.ekey[k]
        pos = np.searchsorted(ek, key).clip(max=len(ek) - 1)
        return np.where(ek[pos] == key, self.eorder[k][pos], -1)


def _unique_edges(F):
    H = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    n = int(F.max()) + 1
    key = np.unique(H.min(axis=1) * n + H.max(axis=1))
    return np.stack([key // n, key % n], axis=1)


def build_inputs(meshes, maps) -> Inputs:
    """Inputs from N (V (n_k, 3), F (m_k, 3)) meshes and their sphere maps S_k (n_k, 3), which must
    be fold-free, consistently oriented and aligned (checked by the caller)."""
    V = [np.asarray(v, dtype=np.float64) for v, _ in meshes]
    F = [np.asarray(f, dtype=np.int64) for _, f in meshes]
    S = [normalize(s) for s in maps]
    voff = np.concatenate([[0], np.cumsum([len(s) for s in S])]).astype(np.int64)
    E, ekey, eorder, L = [], [], [], []
    hv = []
    for k, (s, f) in enumerate(zip(S, F)):
        e = _unique_edges(f)
        n = len(s)
        key = e[:, 0] * n + e[:, 1]
        order = np.argsort(key)
        E.append(e)
        ekey.append(key[order])
        eorder.append(order)
        L.append(e + voff[k])
        length = np.linalg.norm(s[e[:, 0]] - s[e[:, 1]], axis=1)
        h = np.full(n, np.inf)
        np.minimum.at(h, e[:, 0], length)
        np.minimum.at(h, e[:, 1], length)
        hv.append(h)
    L = np.concatenate(L)
    loff = np.concatenate([[0], np.cumsum([len(e) for e in E])]).astype(np.int64)
    Sg = np.concatenate(S)
    a, b = Sg[L[:, 0]], Sg[L[:, 1]]
    lnorm = cross_accurate(a, b)
    lnlen = np.linalg.norm(lnorm, axis=1)
    return Inputs(
        V, F, S, Sg, voff, E, ekey, eorder, L, loff, np.linalg.norm(a - b, axis=1), lnorm, lnlen,
        lnorm / lnlen[:, None], np.concatenate(hv),
    )  # fmt: skip


@dataclass
class PolyMap:
    """A convex-polygon map of the sphere, the overlay of the inputs `inputs` (sorted indices).

    Points: X (n, 3) unit positions; definition kind (n,) (0: input vertex pa (global id), 1: the
    crossing sg * (n_pa x n_pb) of lines pa < pb), h (n,) local length scale, xerr (n,) error bound
    of X. Labels: fk, fid (n, q) per input what the point is (VERTEX, EDGE, FACE and the input's
    vertex, edge or face id). Polygons: poly (m, K) vertex cycles counter-clockwise, padded with
    -1, cnt (m,) sizes, prun (m, K) the run of each side (sides on one great circle share a run;
    side j goes from poly[:, j] to the next vertex), pface (m, q) the face of each input that holds
    the polygon."""

    inputs: tuple
    X: np.ndarray
    kind: np.ndarray
    pa: np.ndarray
    pb: np.ndarray
    sg: np.ndarray
    h: np.ndarray
    xerr: np.ndarray
    fk: np.ndarray
    fid: np.ndarray
    poly: np.ndarray
    cnt: np.ndarray
    prun: np.ndarray
    pface: np.ndarray
    retries: int = 0  # overlays in its history that had to be recomputed exactly
    derived: object = field(default=None, repr=False, compare=False)


def input_map(ctx: Inputs, k: int) -> PolyMap:
    """Input k's sphere map as a PolyMap (its triangles are the polygons)."""
    S, F = ctx.S[k], ctx.F[k]
    n, m = len(S), len(F)
    return PolyMap(
        inputs=(k,),
        X=ctx.Sg[ctx.voff[k] : ctx.voff[k + 1]].copy(),
        kind=np.zeros(n, np.int8),
        pa=np.arange(n, dtype=np.int64) + ctx.voff[k],
        pb=np.full(n, -1, np.int64),
        sg=np.zeros(n, np.int8),
        h=ctx.hv[ctx.voff[k] : ctx.voff[k + 1]].copy(),
        xerr=np.zeros(n),
        fk=np.zeros((n, 1), np.int8),
        fid=np.arange(n, dtype=np.int64)[:, None],
        poly=F.copy(),
        cnt=np.full(m, 3, np.int64),
        prun=np.tile(np.arange(3, dtype=np.int64), (m, 1)),
        pface=np.arange(m, dtype=np.int64)[:, None],
    )


@dataclass
class Derived:
    """Edges and incidences of a PolyMap: E (e, 2) vertex pairs lo < hi, eleft / eright (e,) the
    polygons on either side (eleft has the side lo -> hi), eon (e, q) the input edge each lies on
    (-1: inside a face of that input), eline (e,) its line (global line id used by predicates);
    per polygon side: pedge (m, K), pline (m, K), psgn (m, K) (+1 if the side runs along its
    line's direction), nbr (m, K) the polygon across; vp_ptr, vp_idx the polygons around each
    vertex (CSR); centroid (m, 3); esgn (e,); tree: KD-tree over centroids."""

    E: np.ndarray
    eleft: np.ndarray
    eright: np.ndarray
    eon: np.ndarray
    eline: np.ndarray
    pedge: np.ndarray
    pline: np.ndarray
    psgn: np.ndarray
    nbr: np.ndarray
    vp_ptr: np.ndarray
    vp_idx: np.ndarray
    centroid: np.ndarray
    esgn: np.ndarray  # (e,) +1 if the direction E[:, 0] -> E[:, 1] is its line's direction
    _tree: object = None

    @property
    def tree(self):
        if self._tree is None:
            self._tree = cKDTree(self.centroid)
        return self._tree


def _slots(poly, cnt):
    """Valid polygon slots: polygon (s,), position (s,), vertex (s,), next vertex (s,)."""
    K = poly.shape[1]
    j = np.arange(K)
    valid = j[None, :] < cnt[:, None]
    nxt = np.where(j[None, :] + 1 < cnt[:, None], j[None, :] + 1, 0)
    pi, pj = np.nonzero(valid)
    return pi, pj, poly[pi, pj], poly[pi, nxt[pi, pj]]


def edge_on(ctx: Inputs, inputs, fk, fid, x, y) -> np.ndarray:
    """For the segments x -> y (r,) between labelled points, the edge (r, q) of each input on which
    the whole segment lies, -1 where it lies on none (two labels name one input edge)."""
    out = np.full((len(x), len(inputs)), -1, dtype=np.int64)
    for c, k in enumerate(inputs):
        kx, ix, ky, iy = fk[x, c], fid[x, c], fk[y, c], fid[y, c]
        E = ctx.E[k]
        r = np.full(len(x), -1, dtype=np.int64)
        m = (kx == EDGE) & (ky == EDGE) & (ix == iy)
        r[m] = ix[m]
        for ka, ia, kb, ib in ((kx, ix, ky, iy), (ky, iy, kx, ix)):
            m = np.flatnonzero((ka == VERTEX) & (kb == EDGE))
            ok = (E[ib[m], 0] == ia[m]) | (E[ib[m], 1] == ia[m])
            r[m[ok]] = ib[m[ok]]
        m = np.flatnonzero((kx == VERTEX) & (ky == VERTEX))
        if m.size:
            r[m] = ctx.edge_id(k, ix[m], iy[m])
        out[:, c] = r
    return out


def check_topology(M: PolyMap, slots=None):
    """Raise Inconsistent unless M's polygons make a closed, oriented map of the sphere: each edge
    used once in each direction, every vertex used, Euler characteristic 2. Returns the slots
    (polygon, position, vertex, next vertex) (given, or from `_slots`), their edge ids and the
    edges (E, eleft, eright)."""
    m = len(M.poly)
    n = len(M.X)
    pi, pj, u, w = _slots(M.poly, M.cnt) if slots is None else slots
    lo, hi = np.minimum(u, w), np.maximum(u, w)
    key = lo * n + hi
    order = np.argsort(key)
    sk = key[order]
    if len(sk) % 2 or not (sk[0::2] == sk[1::2]).all() or (len(sk) > 2 and (sk[2::2] == sk[1:-1:2]).any()):
        raise Inconsistent("an edge is not shared by exactly two polygons")
    a, b = order[0::2], order[1::2]
    if not ((u[a] == w[b]) & (w[a] == u[b])).all() or (u == w).any():
        raise Inconsistent("two polygons run through an edge in the same direction")
    ne = len(a)
    eid = np.empty(len(u), dtype=np.int64)
    eid[a] = np.arange(ne)
    eid[b] = np.arange(ne)
    E = np.stack([lo[a], hi[a]], axis=1)
    fwd = u[a] == lo[a]
    eleft = np.where(fwd, pi[a], pi[b])
    eright = np.where(fwd, pi[b], pi[a])
    used = np.zeros(n, dtype=bool)
    used[u] = True
    if not used.all() or n - ne + m != 2:
        raise Inconsistent(f"not a sphere: {int((~used).sum())} unused vertices, Euler characteristic {n - ne + m}")
    return (pi, pj, u, w), eid, (E, eleft, eright)


def derive(ctx: Inputs, M: PolyMap) -> Derived:
    """Edges, incidences and side lines of M (cached on M); raises Inconsistent unless M is a
    closed, oriented polygon map of the sphere (`check_topology`) whose every side lies on an
    input edge of a face that holds its polygon."""
    if M.derived is not None:
        return M.derived
    m, K = M.poly.shape
    n = len(M.X)
    (pi, pj, u, w), eid, (E, eleft, eright) = check_topology(M)
    ne = len(E)
    eon = edge_on(ctx, M.inputs, M.fk, M.fid, E[:, 0], E[:, 1])
    offs = ctx.loff[list(M.inputs)]
    glob = np.where(eon >= 0, eon + offs[None, :], BIG)
    ecol = glob.argmin(axis=1)
    eline = glob[np.arange(ne), ecol]
    if (eline == BIG).any():
        raise Inconsistent("an edge lies on no input edge")
    # a side runs along its line's direction iff the input face holding the polygon does
    s_edge = eid
    s_col = ecol[s_edge]
    sgn = np.zeros(len(u), dtype=np.int64)
    for c, k in enumerate(M.inputs):
        sel = np.flatnonzero(s_col == c)
        if sel.size == 0:
            continue
        le = ctx.E[k][eon[s_edge[sel], c]]
        tri = ctx.F[k][M.pface[pi[sel], c]]
        fw = ((tri == le[:, :1]) & (np.roll(tri, -1, axis=1) == le[:, 1:])).any(axis=1)
        bw = ((tri == le[:, 1:]) & (np.roll(tri, -1, axis=1) == le[:, :1])).any(axis=1)
        if not (fw | bw).all():
            raise Inconsistent("a polygon side is not on an edge of the input face holding it")
        # the face traverses (lo, hi) forward: the side does if it goes from the lo end
        ulocal_is_lo = np.where(fw, 1, -1)
        sgn[sel] = ulocal_is_lo
    pedge = np.full((m, K), -1, dtype=np.int64)
    pedge[pi, pj] = eid
    pline = np.full((m, K), -1, dtype=np.int64)
    pline[pi, pj] = eline[eid]
    psgn = np.zeros((m, K), dtype=np.int8)
    psgn[pi, pj] = sgn
    other = np.where(eleft[eid] == pi, eright[eid], eleft[eid])
    nbr = np.full((m, K), -1, dtype=np.int64)
    nbr[pi, pj] = other
    vorder = np.argsort(u, kind="stable")
    vp_idx = pi[vorder]
    vp_ptr = np.concatenate([[0], np.cumsum(np.bincount(u, minlength=n))]).astype(np.int64)
    csum = np.add.reduceat(M.X[u], np.concatenate([[0], np.cumsum(M.cnt)[:-1]]))
    esgn = np.zeros(ne, dtype=np.int8)
    esgn[eid] = np.where(u == E[eid, 0], sgn, -sgn)
    D = Derived(E, eleft, eright, eon, eline, pedge, pline, psgn, nbr, vp_ptr, vp_idx, normalize(csum), esgn)
    M.derived = D
    return D


# ---------------------------------------------------------------------------------------------
# the predicate


def side(ctx: Inputs, M: PolyMap, pts, lines, tau) -> np.ndarray:
    """Sign (r,) int8 of det(a, b, p) for the points pts (r,) of M and the lines (r,) (a -> b),
    0 within the snap distance (tau > 0) or exactly (tau = 0).

    Most points are far from the line: the plain dot product with the line's unit normal (the sine
    of the distance, good to a few 1e-16 plus the point's position error) decides them. The rest
    go through the error-bounded determinant and, when that is uncertain, exact arithmetic."""
    pts = np.asarray(pts, dtype=np.int64)
    lines = np.asarray(lines, dtype=np.int64)
    x = M.X[pts]
    u = ctx.lunit[lines]
    d = x[:, 0] * u[:, 0] + x[:, 1] * u[:, 1] + x[:, 2] * u[:, 2]
    s = np.sign(d).astype(np.int8)
    near = np.flatnonzero(np.abs(d) <= FAST + 2 * tau + M.xerr[pts])
    if near.size:
        s[near] = _side_near(ctx, M, pts[near], lines[near], tau)
    return s


def _side_near(ctx, M, pts, lines, tau):
    a = ctx.Sg[ctx.L[lines, 0]]
    b = ctx.Sg[ctx.L[lines, 1]]
    d, bound = orient_filter(a, b, M.X[pts])
    nl = ctx.lnlen[lines]
    bound = bound + nl * M.xerr[pts]
    s = np.sign(d).astype(np.int8)
    ad = np.abs(d)
    if tau > 0:
        band = nl * np.minimum(tau, TAU_REL * np.minimum(M.h[pts], ctx.llen[lines]))
        snap = ad <= band
        s[snap] = 0
        uncertain = ~snap & (ad <= bound)
    else:
        uncertain = (ad <= bound) & ~((bound == 0) & (d == 0))
    if uncertain.any():
        s[uncertain] = _exact_side(ctx, M, pts[uncertain], lines[uncertain])
    return s


def _exact_side(ctx, M, pts, lines):
    a = ctx.Sg[ctx.L[lines, 0]]
    b = ctx.Sg[ctx.L[lines, 1]]
    out = np.empty(len(pts), dtype=np.int8)
    v = M.kind[pts] == 0
    if v.any():
        out[v] = exact_orient(a[v], b[v], ctx.Sg[M.pa[pts[v]]])
    c = ~v
    if c.any():
        l1, l2 = M.pa[pts[c]], M.pb[pts[c]]
        out[c] = exact_orient_crossing(
            a[c], b[c], ctx.Sg[ctx.L[l1, 0]], ctx.Sg[ctx.L[l1, 1]], ctx.Sg[ctx.L[l2, 0]], ctx.Sg[ctx.L[l2, 1]],
            M.sg[pts[c]],
        )  # fmt: skip
    return out


def _exact_vectors(ctx, kind, pa, pb, sg):
    """Exact integer direction vectors of points given by their definitions (r,)."""
    out = [None] * len(kind)
    v = np.flatnonzero(kind == 0)
    for i, x in zip(v.tolist(), exact_points(ctx.Sg[pa[v]])):
        out[i] = x
    c = np.flatnonzero(kind != 0)
    if c.size:
        L = ctx.L
        xs = exact_points(
            None, ctx.Sg[L[pa[c], 0]], ctx.Sg[L[pa[c], 1]], ctx.Sg[L[pb[c], 0]], ctx.Sg[L[pb[c], 1]], sg[c]
        )
        for i, x in zip(c.tolist(), xs):
            out[i] = x
    return out


# ---------------------------------------------------------------------------------------------
# candidate edge pairs


def _caps(X, E):
    a, b = X[E[:, 0]], X[E[:, 1]]
    c = normalize(a + b)
    r = np.maximum(np.linalg.norm(a - c, axis=1), np.linalg.norm(b - c, axis=1))
    return c, r


def _levels(r):
    lv = np.floor(np.log2(np.maximum(r, 1e-12))).astype(np.int64)
    return [(np.flatnonzero(lv == v)) for v in np.unique(lv)]


def edge_pairs(X1, E1, X2, E2, margin=CAP_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (i (p,), j (p,)) of edges of map 1 and map 2 whose bounding caps overlap (every
    pair of arcs that cross or touch is among them). Edges are grouped by cap radius (factors of
    2) so that one long edge does not widen the search for all."""
    c1, r1 = _caps(X1, E1)
    c2, r2 = _caps(X2, E2)
    g1, g2 = _levels(r1), _levels(r2)
    t2 = [(ids, cKDTree(c2[ids]), float(r2[ids].max())) for ids in g2]
    out_i, out_j = [], []
    for ids1 in g1:
        t1 = cKDTree(c1[ids1])
        R1 = float(r1[ids1].max())
        for ids2, tree2, R2 in t2:
            pairs = t1.sparse_distance_matrix(tree2, R1 + R2 + margin, output_type="ndarray")
            if len(pairs) == 0:
                continue
            i, j = ids1[pairs["i"]], ids2[pairs["j"]]
            keep = pairs["v"] <= r1[i] + r2[j] + margin
            out_i.append(i[keep])
            out_j.append(j[keep])
    if not out_i:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_i).astype(np.int64), np.concatenate(out_j).astype(np.int64)


# ---------------------------------------------------------------------------------------------
# location of points in a polygon map


def _scores(ctx, D, polys, x):
    """Signed sines (r, K) of the distances of points x (r, 3) to the sides of polygons (r,)."""
    U = ctx.lunit[D.pline[polys]] * D.psgn[polys][..., None]
    sc = np.einsum("rjc,rc->rj", U, x)
    sc[D.pline[polys] < 0] = np.inf
    return sc


def locate_points(ctx, Mp, pts, Mt, tau, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """The polygon (r,) of map Mt whose closure holds each point pts (r,) of map Mp, by the
    predicate, and whether the point is on that polygon's boundary (r,) (a zero sign: it lies on
    an edge or at a vertex of Mt)."""
    D = derive(ctx, Mt)
    out = np.full(len(pts), -1, dtype=np.int64)
    boundary = np.zeros(len(pts), dtype=bool)
    if len(pts) == 0:
        return out, boundary
    x = Mp.X[pts]
    k = min(LOCATE_CANDIDATES, len(Mt.poly))
    _, cand = D.tree.query(x, k=k)
    cand = cand.reshape(len(pts), k)
    sc = np.stack([_scores(ctx, D, cand[:, j], x).min(axis=1) for j in range(k)], axis=1)
    cur = cand[np.arange(len(pts)), sc.argmax(axis=1)]
    active = np.arange(len(pts))
    rng = rng or np.random.default_rng(0)
    K = Mt.poly.shape[1]
    for step in range(WALK_STEPS):
        polys = cur[active]
        valid = D.pline[polys] >= 0
        rr, jj = np.nonzero(valid)
        s = np.zeros((len(active), K), dtype=np.int8)
        s[rr, jj] = side(ctx, Mp, pts[active[rr]], D.pline[polys[rr], jj], tau) * D.psgn[polys[rr], jj]
        s[~valid] = 1
        neg = s < 0
        done = ~neg.any(axis=1)
        out[active[done]] = polys[done]
        boundary[active[done]] = (s[done] == 0).any(axis=1)
        active, polys, neg = active[~done], polys[~done], neg[~done]
        if active.size == 0:
            return out, boundary
        sc = _scores(ctx, D, polys, x[active])
        sc[~neg] = np.inf
        if step > 64:
            sc = np.where(neg, rng.random(sc.shape), np.inf)
        jmin = sc.argmin(axis=1)
        cur[active] = D.nbr[polys, jmin]
    raise Inconsistent("point location did not terminate")


def _walk(ctx, M1, D1, M2, D2, loc2, tau, max_steps=WALK_STEPS):
    """Crossings of M2 edges with M1 edges, found by following each M2 edge from an endpoint
    strictly inside an M1 polygon (loc2 >= 0) through the polygons it traverses: the arc leaves a
    convex polygon through the side whose first vertex is right of it and the second left.
    Returns the crossing pairs (e1 (c,), e2 (c,)) and a mask (e2,) of the M2 edges left to the
    general search: those without such an endpoint, and those whose walk meets any zero sign (it
    passes through an M1 vertex, runs along an M1 edge, or ends on the boundary)."""
    E2 = D2.E
    free = loc2 >= 0
    from_u = free[E2[:, 0]]
    s = np.where(from_u, E2[:, 0], E2[:, 1])
    t = np.where(from_u, E2[:, 1], E2[:, 0])
    fallback = ~free[s]
    o = D2.esgn.astype(np.int8) * np.where(from_u, 1, -1).astype(np.int8)
    line = D2.eline
    act = np.flatnonzero(~fallback)
    P = loc2[s[act]]
    K = M1.poly.shape[1]
    nxt = np.where(np.arange(K)[None, :] + 1 < M1.cnt[:, None], np.arange(K)[None, :] + 1, 0)
    out1, out2 = [], []
    for _ in range(max_steps):
        if act.size == 0:
            break
        verts = M1.poly[P]
        valid = verts >= 0
        rr, jj = np.nonzero(valid)
        sig = np.zeros((len(act), K), dtype=np.int8)
        sig[rr, jj] = side(ctx, M1, verts[rr, jj], line[act[rr]], tau) * o[act[rr]]
        sig_next = np.take_along_axis(sig, nxt[P], axis=1)
        exit_side = valid & (sig < 0) & (sig_next > 0)
        bad = (valid & (sig < 0) & (sig_next == 0)).any(axis=1) | (exit_side.sum(axis=1) != 1)
        j = exit_side.argmax(axis=1)
        l1 = D1.pline[P, j]
        o1 = D1.psgn[P, j]
        st = side(ctx, M2, t[act], l1, tau) * o1
        ss = side(ctx, M2, s[act], l1, tau) * o1
        bad |= (st == 0) | (ss <= 0)
        ends = ~bad & (st > 0)
        # the arc ends strictly inside P: there t must have been located (else search generally)
        bad |= ends & (loc2[t[act]] != P)
        crossing = ~bad & (st < 0)
        fallback[act[bad]] = True
        out1.append(D1.pedge[P[crossing], j[crossing]])
        out2.append(act[crossing])
        act, P = act[crossing], D1.nbr[P[crossing], j[crossing]]
    fallback[act] = True
    e1 = np.concatenate(out1) if out1 else np.zeros(0, np.int64)
    e2 = np.concatenate(out2) if out2 else np.zeros(0, np.int64)
    keep = ~fallback[e2]
    return e1[keep], e2[keep], fallback


# ---------------------------------------------------------------------------------------------
# the overlay


def _csr_rows(counts):
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ptr


def _cartesian(pp, pv, qp, qv):
    """All combinations of row i of CSR (pp, pv) with row i of CSR (qp, qv): item, p, q."""
    dp, dq = np.diff(pp), np.diff(qp)
    tot = dp * dq
    item = np.repeat(np.arange(len(dp)), tot)
    t = np.arange(int(tot.sum())) - np.repeat(np.cumsum(tot) - tot, tot)
    dqi = dq[item]
    return item, pv[pp[item] + t // dqi], qv[qp[item] + t % dqi]


def _rows(D, verts):
    """CSR rows of the polygons around vertices verts (r,)."""
    start = D.vp_ptr[verts]
    count = D.vp_ptr[verts + 1] - start
    ptr = _csr_rows(count)
    idx = np.repeat(start - ptr[:-1], count) + np.arange(int(count.sum()))
    return ptr, D.vp_idx[idx]


def _mixed_rows(D, vert, edge, poly):
    """CSR rows of polygons of a map with incidences D: the polygons around vert if vert >= 0,
    else the two polygons of edge if edge >= 0, else the single polygon poly."""
    r = len(vert)
    isv, ise = vert >= 0, (vert < 0) & (edge >= 0)
    count = np.ones(r, dtype=np.int64)
    vv = np.flatnonzero(isv)
    count[vv] = D.vp_ptr[vert[vv] + 1] - D.vp_ptr[vert[vv]]
    count[ise] = 2
    ptr = _csr_rows(count)
    vals = np.empty(int(ptr[-1]), dtype=np.int64)
    if vv.size:
        p2, v2 = _rows(D, vert[vv])
        vals[np.repeat(ptr[vv] - p2[:-1], np.diff(p2)) + np.arange(len(v2))] = v2
    ee = np.flatnonzero(ise)
    vals[ptr[ee]] = D.eleft[edge[ee]]
    vals[ptr[ee] + 1] = D.eright[edge[ee]]
    pp = np.flatnonzero(~isv & ~ise)
    vals[ptr[pp]] = poly[pp]
    return ptr, vals


def _edge_features(M, D, edges):
    """Labels (r, q) of points on the edges (r,) of M: on the input edge where the edge lies on
    one, else inside the input face holding the polygon on its left."""
    eon = D.eon[edges]
    face = M.pface[D.eleft[edges]]
    return np.where(eon >= 0, EDGE, FACE).astype(np.int8), np.where(eon >= 0, eon, face)


def _crossings(ctx, M1, D1, M2, D2, e1, e2):
    """The crossing points of edge pairs (e1, e2) whose ends strictly straddle each other's lines,
    as vertex definitions; pairs whose great circles meet only at the antipode are dropped."""
    l1, l2 = D1.eline[e1], D2.eline[e2]
    mid1 = M1.X[D1.E[e1, 0]] + M1.X[D1.E[e1, 1]]
    mid2 = M2.X[D2.E[e2, 0]] + M2.X[D2.E[e2, 1]]
    la, lb = np.minimum(l1, l2), np.maximum(l1, l2)
    Xc = cross(ctx.lnorm[la], ctx.lnorm[lb])
    xn = np.linalg.norm(Xc, axis=1)
    sine = xn / (ctx.lnlen[la] * ctx.lnlen[lb])
    Xc = np.divide(Xc, xn[:, None], out=np.zeros_like(Xc), where=xn[:, None] > 0)
    thin = np.flatnonzero(sine < 1e-8)
    if thin.size:
        # nearly parallel lines: the float cross product of the normals has lost its digits
        L = ctx.L
        pts = exact_points(None, ctx.Sg[L[la[thin], 0]], ctx.Sg[L[la[thin], 1]], ctx.Sg[L[lb[thin], 0]],
                           ctx.Sg[L[lb[thin], 1]], np.ones(len(thin)))  # fmt: skip
        Xc[thin] = [unit_float(v) for v in pts]
    sg = np.where(np.einsum("ij,ij->i", Xc, mid1) >= 0, 1, -1).astype(np.int8)
    Xc *= sg[:, None]
    ok = np.einsum("ij,ij->i", Xc, mid2) > 0
    e1, e2, la, lb, Xc, sg, sine = e1[ok], e2[ok], la[ok], lb[ok], Xc[ok], sg[ok], sine[ok]
    exact_dir = sine < 1e-8
    return dict(
        e1=e1, e2=e2, X=Xc, pa=la, pb=lb, sg=sg, h=np.minimum(ctx.llen[la], ctx.llen[lb]),
        xerr=np.where(exact_dir, 1e-15, XERR / np.maximum(sine, 1e-300)),
    )  # fmt: skip


def _events(ctx, M1, D1, M2, D2, tau, subset=None):
    """Classify candidate edge pairs (all M1 edges against the M2 edges `subset`, all if None) by
    the four endpoint-versus-line signs: proper crossings (pairs (e1, e2)), points of one map on
    an edge of the other, coincident points."""
    sub = np.arange(len(D2.E)) if subset is None else np.flatnonzero(subset)
    if sub.size == 0:
        z = np.zeros(0, dtype=np.int64)
        return (z, z), (z, z), (z, z), (z, z)
    e1, j2 = edge_pairs(M1.X, D1.E, M2.X, D2.E[sub])
    e2 = sub[j2]
    # no event unless both ends of each edge are not strictly on one side of the other's line
    l1 = D1.eline[e1]
    su2, sv2 = side(ctx, M2, D2.E[e2, 0], l1, tau), side(ctx, M2, D2.E[e2, 1], l1, tau)
    k = np.flatnonzero(su2 * sv2 <= 0)
    e1, e2, su2, sv2, l1 = e1[k], e2[k], su2[k], sv2[k], l1[k]
    l2 = D2.eline[e2]
    u1, v1 = D1.E[e1, 0], D1.E[e1, 1]
    su1, sv1 = side(ctx, M1, u1, l2, tau), side(ctx, M1, v1, l2, tau)
    k = np.flatnonzero(su1 * sv1 <= 0)
    e1, e2, su2, sv2, l1, l2, u1, v1, su1, sv1 = (x[k] for x in (e1, e2, su2, sv2, l1, l2, u1, v1, su1, sv1))
    u2, v2 = D2.E[e2, 0], D2.E[e2, 1]
    z1 = (su1 == 0).astype(np.int8) + (sv1 == 0)
    z2 = (su2 == 0).astype(np.int8) + (sv2 == 0)
    straddle1 = su1 * sv1 < 0  # the M1 edge's ends on both sides of the M2 line
    straddle2 = su2 * sv2 < 0
    if (((z1 == 2) & (z2 < 2)) | ((z2 == 2) & (z1 < 2))).any():
        raise Inconsistent("an edge lies on a line whose edge does not lie on its line")
    mid1 = M1.X[u1] + M1.X[v1]
    mid2 = M2.X[u2] + M2.X[v2]
    c = np.flatnonzero(straddle1 & straddle2)
    crossing = (e1[c], e2[c])
    # a point of M2 on an M1 edge, of M1 on an M2 edge, coincident points
    on2 = (z2 == 1) & straddle1
    p2 = np.where(su2 == 0, u2, v2)
    on2 &= np.einsum("ij,ij->i", M2.X[p2], mid1) > 0
    on1 = (z1 == 1) & straddle2
    p1 = np.where(su1 == 0, u1, v1)
    on1 &= np.einsum("ij,ij->i", M1.X[p1], mid2) > 0
    vv = (z1 == 1) & (z2 == 1)
    vv &= np.einsum("ij,ij->i", M1.X[p1], M2.X[p2]) > 0
    return crossing, (p2[on2], e1[on2]), (p1[on1], e2[on1]), (p1[vv], p2[vv])


def _resolve_on_edges(pts, edges, E, n):
    """Points (r,) on edges (r,) -> edge per point (n,) (-1: none) and extra coincidences (a point
    on two edges that share a vertex is that vertex)."""
    key = np.unique(pts * (int(E.shape[0]) + 1) + edges)
    pts, edges = key // (E.shape[0] + 1), key % (E.shape[0] + 1)
    on = np.full(n, -1, dtype=np.int64)
    first = np.flatnonzero(np.diff(pts, prepend=-1) != 0)
    on[pts[first]] = edges[first]
    multi = np.unique(pts[np.diff(pts, prepend=-1) == 0])
    extra = []
    for p in multi.tolist():
        ends = E[edges[pts == p]]
        common = set(ends[0].tolist())
        for row in ends[1:]:
            common &= set(row.tolist())
        if len(common) != 1:
            raise Inconsistent("a point lies on two edges that do not meet")
        extra.append((common.pop(), p))
        on[p] = -1
    return on, extra


def _key_less(Ma, ia, Mb, ib):
    """Whether the definition of point ia of Ma sorts before that of point ib of Mb (kind, pa, pb),
    the canonical representative of coincident points."""
    ka, kb = Ma.kind[ia], Mb.kind[ib]
    return (ka < kb) | ((ka == kb) & ((Ma.pa[ia] < Mb.pa[ib]) | ((Ma.pa[ia] == Mb.pa[ib]) & (Ma.pb[ia] < Mb.pb[ib]))))


def _position_in(rowvals, target):
    """Index (r,) of target (r,) in each row (r, K) (the first match), -1 if absent."""
    hit = rowvals == target[:, None]
    j = hit.argmax(axis=1)
    return np.where(hit[np.arange(len(target)), j], j, -1)


def _run_mask(prun, cnt, polys, pos_in, side_at):
    """Bit masks (r,) uint64 of the runs of polygon polys (r,) a point lies on: the runs of the two
    sides at vertex position pos_in (>= 0), or of side side_at (>= 0)."""
    r = len(polys)
    mask = np.zeros(r, dtype=np.uint64)
    one = np.uint64(1)
    v = np.flatnonzero(pos_in >= 0)
    if v.size:
        p, j = polys[v], pos_in[v]
        prev = (j - 1) % cnt[p]
        mask[v] = (one << prun[p, j].astype(np.uint64)) | (one << prun[p, prev].astype(np.uint64))
    s = np.flatnonzero(side_at >= 0)
    if s.size:
        mask[s] |= one << prun[polys[s], side_at[s]].astype(np.uint64)
    return mask


def _overlay(ctx, M1, M2, tau, final=False):
    D1, D2 = derive(ctx, M1), derive(ctx, M2)
    n1, n2 = len(M1.X), len(M2.X)
    m2 = len(M2.poly)
    # every point's place in the other map; then the crossings: by walking the M2 edges through
    # M1 where that is clean, by the general search (which also finds points on edges) elsewhere
    loc1, bnd1 = locate_points(ctx, M1, np.arange(n1), M2, tau)
    loc2, bnd2 = locate_points(ctx, M2, np.arange(n2), M1, tau)
    w1, w2, fallback = _walk(ctx, M1, D1, M2, D2, np.where(bnd2, -1, loc2), tau)
    (k1, k2), on2_ev, on1_ev, vv_ev = _events(ctx, M1, D1, M2, D2, tau, subset=fallback)
    c1, c2 = np.concatenate([w1, k1]), np.concatenate([w2, k2])
    order = np.lexsort((c2, c1))
    crossing = _crossings(ctx, M1, D1, M2, D2, c1[order], c2[order])
    on2, extra2 = _resolve_on_edges(*on2_ev, D1.E, n2)  # M2 points on M1 edges
    on1, extra1 = _resolve_on_edges(*on1_ev, D2.E, n1)  # M1 points on M2 edges
    q1, q2 = vv_ev
    if extra2:
        e = np.array(extra2, dtype=np.int64)
        q1, q2 = np.concatenate([q1, e[:, 0]]), np.concatenate([q2, e[:, 1]])
    if extra1:
        e = np.array(extra1, dtype=np.int64)
        q1, q2 = np.concatenate([q1, e[:, 1]]), np.concatenate([q2, e[:, 0]])
    key = np.unique(q1 * n2 + q2)
    q1, q2 = key // n2, key % n2
    if len(np.unique(q1)) != len(q1) or len(np.unique(q2)) != len(q2):
        raise Inconsistent("a point coincides with two points of the other map")
    merge1 = np.full(n1, -1, dtype=np.int64)
    merge2 = np.full(n2, -1, dtype=np.int64)
    merge1[q1], merge2[q2] = q2, q1
    on1[merge1 >= 0] = -1
    on2[merge2 >= 0] = -1
    # the points on the other map's edges or vertices are exactly those the location found there
    if ((merge1 >= 0) | (on1 >= 0) != bnd1).any() or ((merge2 >= 0) | (on2 >= 0) != bnd2).any():
        raise Inconsistent("point location and edge events disagree about a point on an edge")
    loc1[bnd1] = -1
    loc2[bnd2] = -1

    # new vertices: all of M1, the M2 points not coincident with one of M1, the crossings
    keep2 = np.flatnonzero(merge2 < 0)
    nc = len(crossing["e1"])
    n = n1 + len(keep2) + nc
    inputs = tuple(M1.inputs) + tuple(M2.inputs)
    perm = np.argsort(inputs)
    qa, qb = len(M1.inputs), len(M2.inputs)

    X = np.empty((n, 3))
    kind = np.empty(n, np.int8)
    pa = np.empty(n, np.int64)
    pb = np.empty(n, np.int64)
    sg = np.empty(n, np.int8)
    h = np.empty(n)
    xerr = np.empty(n)
    fk = np.empty((n, qa + qb), np.int8)
    fid = np.empty((n, qa + qb), np.int64)
    for arr, a1, a2, cr in (
        (X, M1.X, M2.X, crossing["X"]), (kind, M1.kind, M2.kind, np.ones(nc, np.int8)),
        (pa, M1.pa, M2.pa, crossing["pa"]), (pb, M1.pb, M2.pb, crossing["pb"]), (sg, M1.sg, M2.sg, crossing["sg"]),
        (h, M1.h, M2.h, crossing["h"]), (xerr, M1.xerr, M2.xerr, crossing["xerr"]),
    ):  # fmt: skip
        arr[:n1] = a1
        arr[n1 : n1 + len(keep2)] = a2[keep2]
        arr[n1 + len(keep2) :] = cr
        # the canonical representative of coincident points, whatever the overlay order
        rep = q1[_key_less(M2, q2, M1, q1)]
        arr[rep] = a2[merge1[rep]]
    # labels of M1 points for M1's inputs, and for M2's inputs
    fk[:n1, :qa], fid[:n1, :qa] = M1.fk, M1.fid
    fk[:n1, qa:], fid[:n1, qa:] = FACE, M2.pface[np.maximum(loc1, 0)]
    m = np.flatnonzero(on1 >= 0)
    fk[m, qa:], fid[m, qa:] = _edge_features(M2, D2, on1[m])
    fk[q1, qa:], fid[q1, qa:] = M2.fk[q2], M2.fid[q2]
    s2 = slice(n1, n1 + len(keep2))
    fk[s2, qa:], fid[s2, qa:] = M2.fk[keep2], M2.fid[keep2]
    fk[s2, :qa], fid[s2, :qa] = FACE, M1.pface[np.maximum(loc2[keep2], 0)]
    m = np.flatnonzero(on2[keep2] >= 0)
    fk[n1 + m, :qa], fid[n1 + m, :qa] = _edge_features(M1, D1, on2[keep2[m]])
    sc = slice(n1 + len(keep2), n)
    fk[sc, :qa], fid[sc, :qa] = _edge_features(M1, D1, crossing["e1"])
    fk[sc, qa:], fid[sc, qa:] = _edge_features(M2, D2, crossing["e2"])

    # incidences (vertex, M1 polygon, M2 polygon) and the run masks of the vertex in each polygon
    parts = []
    # M1 points
    P_ptr, P_val = _rows(D1, np.arange(n1))
    Q_ptr, Q_val = _mixed_rows(D2, merge1, on1, loc1)
    item, P, Q = _cartesian(P_ptr, P_val, Q_ptr, Q_val)
    posP = _position_in(M1.poly[P], item)
    vq = merge1[item]
    posQ = np.where(vq >= 0, _position_in(M2.poly[Q], np.maximum(vq, 0)), -1)
    eq = on1[item]
    sideQ = np.where(eq >= 0, _position_in(D2.pedge[Q], np.maximum(eq, 0)), -1)
    parts.append((item, P, Q, posP, np.full(len(item), -1), posQ, sideQ))
    # M2 points not merged
    Q_ptr, Q_val = _rows(D2, keep2)
    P_ptr, P_val = _mixed_rows(D1, np.full(len(keep2), -1), on2[keep2], loc2[keep2])
    item, Q, P = _cartesian(Q_ptr, Q_val, P_ptr, P_val)
    p2 = keep2[item]
    posQ = _position_in(M2.poly[Q], p2)
    ep = on2[p2]
    sideP = np.where(ep >= 0, _position_in(D1.pedge[P], np.maximum(ep, 0)), -1)
    parts.append((n1 + item, P, Q, np.full(len(item), -1), sideP, posQ, np.full(len(item), -1)))
    # crossings
    ce1, ce2 = crossing["e1"], crossing["e2"]
    cid = n1 + len(keep2) + np.arange(nc)
    for P_of in (D1.eleft, D1.eright):
        for Q_of in (D2.eleft, D2.eright):
            P, Q = P_of[ce1], Q_of[ce2]
            parts.append((cid, P, Q, np.full(nc, -1), _position_in(D1.pedge[P], ce1), np.full(nc, -1),
                          _position_in(D2.pedge[Q], ce2)))  # fmt: skip
    vid, P, Q, posP, sideP, posQ, sideQ = (np.concatenate(x) for x in zip(*parts))
    maskP = _run_mask(M1.prun, M1.cnt, P, posP, sideP)
    maskQ = _run_mask(M2.prun, M2.cnt, Q, posQ, sideQ)

    # group by polygon pair, order each group by angle about its centroid
    gkey = P * m2 + Q
    order = np.argsort(gkey)
    gkey, vid, P, Q, maskP, maskQ = gkey[order], vid[order], P[order], Q[order], maskP[order], maskQ[order]
    start = np.flatnonzero(np.diff(gkey, prepend=-1) != 0)
    size = np.diff(start, append=len(gkey))
    gid = np.repeat(np.arange(len(start)), size)
    allP = np.bitwise_and.reduceat(maskP, start)
    allQ = np.bitwise_and.reduceat(maskQ, start)
    good = (size >= 3) & (allP == 0) & (allQ == 0)
    sel = good[gid]
    gid = np.cumsum(good)[gid[sel]] - 1
    vid, P, Q, maskP, maskQ = vid[sel], P[sel], Q[sel], maskP[sel], maskQ[sel]
    size = size[good]
    start = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    x = X[vid]
    c = normalize(np.add.reduceat(x, start))
    ref = np.where((np.abs(c[:, 0]) < 0.6)[:, None], [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    b1 = normalize(cross(c, ref))
    b2 = cross(c, b1)
    ang = np.arctan2(np.einsum("ij,ij->i", x, b2[gid]), np.einsum("ij,ij->i", x, b1[gid]))
    G = len(start)
    K = int(size.max())
    if K > 64:
        raise MultimorphError(f"overlay: a polygon has {K} sides; more than 64 are not supported")
    pos = np.arange(len(vid)) - np.repeat(start, size)
    # groups whose float angles cannot be trusted (vertices closer than their position errors, seen
    # from the centroid) are ordered by exact comparisons
    err = (1e-15 + xerr[vid]) / np.maximum(np.linalg.norm(x - c[gid], axis=1), 1e-300)
    order = np.empty(len(vid), dtype=np.int64)
    for k in np.unique(size).tolist():
        g = np.flatnonzero(size == k)
        idx = start[g][:, None] + np.arange(k)
        a = ang[idx]
        r = np.argsort(a, axis=1)
        sa = np.take_along_axis(a, r, axis=1)
        se = np.take_along_axis(err[idx], r, axis=1)
        amb = (np.diff(sa, axis=1) <= 4 * (se[:, 1:] + se[:, :-1])).any(axis=1)
        amb |= 2 * np.pi - (sa[:, -1] - sa[:, 0]) <= 4 * (se[:, -1] + se[:, 0])
        for row in np.flatnonzero(amb).tolist():
            members = vid[idx[row]]
            r[row] = ccw_order(_exact_vectors(ctx, kind[members], pa[members], pb[members], sg[members]))
        order[idx] = np.take_along_axis(idx, r, axis=1)
    vid, maskP, maskQ = vid[order], maskP[order], maskQ[order]
    poly = np.full((G, K), -1, dtype=np.int64)
    poly[gid, pos] = vid
    # runs of the new sides: a side lies on the runs both its ends lie on; consecutive sides on a
    # common run are one run (a straight vertex between them)
    nxt = np.where(pos + 1 < size[gid], np.arange(len(vid)) + 1, np.repeat(start, size))
    comP, comQ = maskP & maskP[nxt], maskQ & maskQ[nxt]
    if ((comP == 0) & (comQ == 0)).any():
        raise Inconsistent("a polygon side lies on no side of either parent polygon")
    prv = np.where(pos > 0, np.arange(len(vid)) - 1, np.repeat(start + size - 1, size))
    cont = ((comP & comP[prv]) != 0) | ((comQ & comQ[prv]) != 0)
    newrun = ~cont
    # a run is named by the position of its first side; the sides before the first run start of a
    # cycle continue the cycle's last run
    idx = np.arange(len(vid))
    run_start = np.maximum.accumulate(np.where(newrun, idx, -1))
    gstart = np.repeat(start, size)
    last = np.maximum.reduceat(np.where(newrun, pos, -1), start)
    runs = np.add.reduceat(newrun.astype(np.int64), start)
    if (runs < 3).any():
        raise Inconsistent("a polygon has fewer than three sides on distinct great circles")
    runpos = np.where(run_start >= gstart, run_start - gstart, last[gid])
    prun = np.full((G, K), -1, dtype=np.int64)
    prun[gid, pos] = runpos
    pface = np.concatenate([M1.pface[P[start]], M2.pface[Q[start]]], axis=1)[:, perm]
    M = PolyMap(
        inputs=tuple(np.asarray(inputs)[perm].tolist()), X=X, kind=kind, pa=pa, pb=pb, sg=sg, h=h, xerr=xerr,
        fk=fk[:, perm], fid=fid[:, perm], poly=poly, cnt=size.astype(np.int64), prun=prun, pface=pface,
    )  # fmt: skip
    if final:
        check_topology(M, (gid, pos, vid, vid[nxt]))
    else:
        derive(ctx, M)
    return M


def overlay(ctx: Inputs, M1: PolyMap, M2: PolyMap, tau: float = TAU, final: bool = False) -> PolyMap:
    """The overlay of two polygon maps of disjoint inputs (the arrangement of all their edges),
    snapped at tau radians, recomputed exactly if the snapped result is inconsistent. final: the
    result will not be overlaid again (only its topology is checked, not its edges' lines)."""
    if set(M1.inputs) & set(M2.inputs):
        raise MultimorphError("overlay: the two maps share an input")
    problems = []
    for t in ([tau, 0.0] if tau > 0 else [0.0]):
        try:
            M = _overlay(ctx, M1, M2, t, final)
        except Inconsistent as exc:
            problems.append(f"tau={t:g}: {exc}")
            continue
        M.retries = M1.retries + M2.retries + len(problems)
        return M
    raise MultimorphError(
        "overlay: the sphere maps could not be overlaid (" + "; ".join(problems) + "); "
        "check that the maps are fold-free and their triangles not below floating-point resolution"
    )


# ---------------------------------------------------------------------------------------------
# output: positions on every input, triangulation


def positions(ctx: Inputs, M: PolyMap) -> np.ndarray:
    """Position (q, n, 3) of every vertex of M on every input shape of M, from its labels: an input
    vertex exactly, a point on an input edge at the arcs' crossing parameter, a point in a face at
    its barycentric coordinates in the map triangle (central projection)."""
    x = M.X
    out = np.empty((len(M.inputs), len(x), 3))
    for c, k in enumerate(M.inputs):
        V, S, F, E = ctx.V[k], ctx.S[k], ctx.F[k], ctx.E[k]
        kind, ids = M.fk[:, c], M.fid[:, c]
        v = kind == VERTEX
        out[c, v] = V[ids[v]]
        e = np.flatnonzero(kind == EDGE)
        i, j = E[ids[e], 0], E[ids[e], 1]
        wa = np.linalg.norm(cross(x[e], S[i]), axis=1)
        wb = np.linalg.norm(cross(x[e], S[j]), axis=1)
        t = np.divide(wa, wa + wb, out=np.full(len(e), 0.5), where=wa + wb > 0)[:, None]
        out[c, e] = (1 - t) * V[i] + t * V[j]
        f = np.flatnonzero(kind == FACE)
        tri = F[ids[f]]
        sa, sb, sc = S[tri[:, 0]], S[tri[:, 1]], S[tri[:, 2]]
        p = x[f]
        w = np.stack(
            [np.einsum("ij,ij->i", p, cross(sb, sc)), np.einsum("ij,ij->i", sa, cross(p, sc)),
             np.einsum("ij,ij->i", sa, cross(sb, p))], axis=1,
        ).clip(min=0.0)  # fmt: skip
        total = w.sum(axis=1, keepdims=True)
        w = np.divide(w, total, out=np.full_like(w, 1 / 3), where=total > 0)
        out[c, f] = np.einsum("ij,ijc->ic", w, V[tri])
    return out


def _quality(C, T):
    """Quality (G, t) of the candidate triangles T (t, 3) (corner positions in the cycle) of G
    polygons whose corners are C (q, G, k, 3) on q shapes: the worst over the shapes of
    4 sqrt(3) area / (sum of squared edge lengths) (1 equilateral, 0 degenerate)."""
    worst = None
    t0, t1, t2 = T[:, 0], T[:, 1], T[:, 2]
    for X in C:
        uu = vv = uv = 0.0
        for i in range(3):
            x = np.ascontiguousarray(X[:, :, i])
            xa = x[:, t0]
            u = x[:, t1] - xa
            v = x[:, t2] - xa
            uu = uu + u * u
            vv = vv + v * v
            uv = uv + u * v
        # |u x v|^2 = |u|^2 |v|^2 - (u.v)^2; |u|^2 + |v|^2 + |v - u|^2 = 2 (|u|^2 + |v|^2 - u.v)
        area2 = np.sqrt(np.maximum(uu * vv - uv * uv, 0.0))
        ss = 2.0 * (uu + vv - uv)
        q = np.divide(2 * np.sqrt(3) * area2, ss, out=np.zeros_like(ss), where=ss > 0)
        worst = q if worst is None else np.minimum(worst, q)
    return worst


def canonical_rank(M: PolyMap) -> np.ndarray:
    """Rank (n,) of every vertex by its labels, the same whatever the order of the overlays."""
    cols = []
    for c in range(len(M.inputs)):
        named = M.fk[:, c] != FACE
        cols += [np.where(named, M.fk[:, c], FACE), np.where(named, M.fid[:, c], -1)]
    order = np.lexsort(cols[::-1])
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return rank


def triangulate(M: PolyMap, P) -> np.ndarray:
    """Triangles (t, 3) of every polygon of M, counter-clockwise: of all triangulations of a polygon
    the one whose worst triangle is best over all shapes P (q, n, 3) (dynamic programming over the
    polygon's diagonals), never a triangle of three points on one side run. Polygons start at
    their vertex of lowest canonical rank, so that equal quality is broken the same way whatever
    the overlay order."""
    rank = canonical_rank(M)
    P = np.asarray(P)
    out = []
    big = np.iinfo(np.int64).max
    for k in np.unique(M.cnt):
        k = int(k)
        ids = np.flatnonzero(M.cnt == k)
        cyc = M.poly[ids, :k]
        run = M.prun[ids, :k]
        shift = np.argmin(np.where(cyc >= 0, rank[np.maximum(cyc, 0)], big), axis=1)
        roll = (shift[:, None] + np.arange(k)) % k
        cyc = np.take_along_axis(cyc, roll, axis=1)
        run = np.take_along_axis(run, roll, axis=1)
        if k == 3:
            out.append(cyc)
            continue
        # runs each vertex lies on: of the side before it and the side after it
        r_after = run
        r_before = np.roll(run, 1, axis=1)
        G = len(ids)
        tri = {}
        for i in range(k):
            for j in range(i + 1, k):
                for m in range(j + 1, k):
                    tri[i, j, m] = len(tri)
        T = np.array(list(tri.keys()))
        q = _quality(P[:, cyc], T)
        # three points on one run (collinear) are never a triangle
        coll = np.zeros(q.shape, dtype=bool)
        for ra in (r_before, r_after):
            rv = ra[:, T[:, 0]]
            on_b = (r_before[:, T[:, 1]] == rv) | (r_after[:, T[:, 1]] == rv)
            on_c = (r_before[:, T[:, 2]] == rv) | (r_after[:, T[:, 2]] == rv)
            coll |= on_b & on_c
        q = np.where(coll, -1.0, q)
        best = np.full((G, k, k), np.inf)
        choice = np.zeros((G, k, k), dtype=np.int64)
        for d in range(2, k):
            for i in range(0, k - d):
                j = i + d
                cand = np.stack(
                    [np.minimum(q[:, tri[i, m, j]], np.minimum(best[:, i, m], best[:, m, j])) for m in range(i + 1, j)],
                    axis=1,
                )
                a = cand.argmax(axis=1)
                best[:, i, j] = cand[np.arange(G), a]
                choice[:, i, j] = a + i + 1
        g = np.arange(G)
        lo = np.zeros(G, dtype=np.int64)
        hi = np.full(G, k - 1, dtype=np.int64)
        while g.size:
            m = choice[g, lo, hi]
            out.append(np.stack([cyc[g, lo], cyc[g, m], cyc[g, hi]], axis=1))
            left = m - lo >= 2
            right = hi - m >= 2
            g, lo, hi = np.concatenate([g[left], g[right]]), np.concatenate([lo[left], m[right]]), np.concatenate(
                [m[left], hi[right]]
            )
    return np.concatenate(out).astype(np.int64)
