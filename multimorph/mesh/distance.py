"""Distances between points and triangle meshes, and between two meshes (Hausdorff, RMS).

Point-to-mesh distance is exact. Candidate triangles come from a KD-tree, and the closest point on
each candidate is Ericson's region test ("Real-Time Collision Detection", 2005, 5.1.5),
vectorized. The tree holds the centres of small pieces of the triangles: a triangle much larger
than the typical one is covered by the cells of a square grid laid along its longest edge
(`_cell_cover`; a needle gets one row of cells), so that every point of a triangle lies within
rho <= R of one of its pieces' centres, R one radius for the whole mesh. Each piece is lifted to
4-d at height sqrt(R^2 - rho^2), so that the nearest pieces in 4-d are those whose balls come
closest to holding the query point (power distance), and a point's nearest few prove its answer
for most points near the surface, a longer list for most of the rest; the others get every
triangle with a piece centre closer than u + rho tested (u an upper bound of the distance), found
for all points at once by one fixed-radius search between two KD-trees per group of similar u.
A candidate's plane must be within u too (most neighbours of the closest triangle tilt away).
Queries run in Z-order, which keeps the tree in cache. Nothing loops over points or triangles in
Python.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .measure import cross, safe_exponent

NEIGHBOURS = 8  # nearest pieces (in 4-d) per point searched at once; points whose answer lies farther go to `_within`
# the points those leave unproven (near a vertex of high valence, in a cover's overlapping cells) get
# this many first, a cheaper search than `_within`'s, which only what is still unproven then needs
MORE_NEIGHBOURS = 16
REACH = 1.5  # the nearest pieces are searched within this many R
WORKERS = 1  # KD-tree query threads
CHUNK = 32768  # points per batch, to bound memory
BLOCK = 8192  # point-triangle pairs per vectorized step
MAX_PAIRS = 1 << 22  # point-piece pairs per fixed-radius search, to bound memory
PIECES_PER_FACE = 3  # the tree holds at most this many pieces per triangle on average
QUANTILE = 0.9  # R starts at this quantile of the triangles' radii,
TAIL = 8.0  # or at their median where that quantile is more than this times it (see `_Search`)


def _dot(u, v):
    return np.einsum("ij,ij->i", u, v)


def _sq(x):
    """Squared lengths (...) of vectors x (..., 3): three column sums, faster than sum(axis=-1)."""
    return x[..., 0] * x[..., 0] + x[..., 1] * x[..., 1] + x[..., 2] * x[..., 2]


def _closest_on_segments(p, a, b):
    ab = b - a
    den = _dot(ab, ab)
    t = np.divide(_dot(p - a, ab), den, out=np.zeros(len(p)), where=den > 0).clip(0.0, 1.0)
    return a + t[:, None] * ab


def _closest_soa(P, T):
    """Closest points (3, k) of points P (3, k) on triangles T (18, k) (rows of `_face_table`)."""
    ax, ay, az, abx, aby, abz, acx, acy, acz, gx, gy, gz, hx, hy, hz, abab, abac, acac = T
    px, py, pz = P[0] - ax, P[1] - ay, P[2] - az
    d1 = abx * px + aby * py + abz * pz
    d2 = acx * px + acy * py + acz * pz
    # the other four dot products follow from d1, d2 and per-face constants
    d3, d4, d5, d6 = d1 - abab, d2 - abac, d1 - abac, d2 - acac
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    # inside: v = (ap x ac) . n / |n|^2 = ap . g, w = (ab x ap) . n / |n|^2 = ap . h, better
    # conditioned for thin triangles than Ericson's vb / (va + vb + vc)
    v_in = gx * px + gy * py + gz * pz
    w_in = hx * px + hy * py + hz * pz
    # Ericson's order: vertex A, vertex B, edge AB, vertex C, edge AC, edge BC, inside
    conditions = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
    ]
    v = np.select(conditions, [0.0, 1.0, t_ab, 0.0, 0.0, 1.0 - t_bc], v_in)
    w = np.select(conditions, [0.0, 0.0, 0.0, 1.0, t_ac, t_bc], w_in)
    return np.stack([ax + v * abx + w * acx, ay + v * aby + w * acy, az + v * abz + w * acz])


def _face_table(a, b, c):
    """Per-face constants (18, m) for `_closest_soa` of the triangles a, b, c (each (m, 3)), the
    degenerate flag (m,) and the normals ab x ac (m, 3)."""
    ab, ac = b - a, c - a
    n = cross(ab, ac)
    nn = _dot(n, n)
    degenerate = _degenerate(ab, ac, n)
    inv = np.divide(1.0, nn, out=np.zeros_like(nn), where=~degenerate)[:, None]
    g = cross(ac, n) * inv
    h = cross(n, ab) * inv
    T = np.concatenate([a.T, ab.T, ac.T, g.T, h.T, [_dot(ab, ab), _dot(ab, ac), _dot(ac, ac)]])
    return np.ascontiguousarray(T), degenerate, n


def _closest_pairs(p, T, degenerate, faces):
    """Closest points (k, 3) of p (k, 3) on the triangles `faces` (k,) of a face table."""
    Q = _closest_soa(p.T, T[:, faces])
    bad = degenerate[faces] | ~(np.isfinite(Q[0]) & np.isfinite(Q[1]) & np.isfinite(Q[2]))
    q = Q.T
    if bad.any():
        # zero-area triangles: the nearest of the three edges
        Tb = T[:, faces[bad]]
        a, ab, ac = Tb[0:3].T, Tb[3:6].T, Tb[6:9].T
        pb = p[bad]
        cands = [_closest_on_segments(pb, a, a + ab), _closest_on_segments(pb, a + ab, a + ac),
                 _closest_on_segments(pb, a + ac, a)]  # fmt: skip
        d = np.stack([np.linalg.norm(x - pb, axis=1) for x in cands], axis=1)
        q[bad] = np.stack(cands, axis=1)[np.arange(len(pb)), d.argmin(axis=1)]
    return q


def closest_point_on_triangles(p, a, b, c) -> np.ndarray:
    """Closest point (k, 3) to each p (k, 3) on the triangle a, b, c (each (k, 3)); exact, also
    for zero-area triangles (which are treated as their three edges)."""
    p, a, b, c = (np.asarray(x, dtype=np.float64).reshape(-1, 3) for x in (p, a, b, c))
    T, degenerate, _ = _face_table(a, b, c)
    return _closest_pairs(p, T, degenerate, np.arange(len(a)))


def _degenerate(ab, ac, n):
    scale = np.maximum(np.maximum(_dot(ab, ab), _dot(ac, ac)), _dot(ac - ab, ac - ab))
    return _dot(n, n) <= 1e-24 * scale * scale


def _cell_bound(L, H, r):
    """At least as many pieces (m,) as `_cell_cover` makes per triangle at radius r: its columns
    times its most rows, from the longest edges L (m,) and the heights H (m,) over them (one row
    more than H asks for: the cover measures the height by another route)."""
    side = np.sqrt(2.0) * r
    return np.maximum(np.ceil(L / side), 1) * (np.ceil(H / side) + 1)


def _cell_cover(a, b, c, r):
    """Pieces of radius at most r that cover the triangles a, b, c (each (m, 3)): the cells of a
    grid of squares of side sqrt(2) r (shrunk to fit) in each triangle's frame, x along its
    longest edge and y towards the opposite corner (which lies over that edge), those that meet
    the triangle. A needle gets one row of cells (remeshes of stretched maps are full of needles;
    a regular s x s subdivision would stack s**2 overlapping pieces along one, which no short list
    of nearest pieces can rule out). Returns the triangle (k,), centre (k, 3) and radius (k,) (half
    the cell's diagonal) of every piece."""
    P = np.stack([a, b, c], axis=1)
    rows = np.arange(len(a))
    first = np.argmax(np.stack([_sq(b - a), _sq(c - b), _sq(a - c)], axis=1), axis=1)
    p0, p1, p2 = (P[rows, (first + k) % 3] for k in range(3))
    L = np.sqrt(_sq(p1 - p0))
    e = np.divide(p1 - p0, L[:, None], out=np.zeros_like(p0), where=L[:, None] > 0)
    xc = np.clip(_dot(p2 - p0, e), 0.0, L)
    y = p2 - p0 - xc[:, None] * e
    H = np.sqrt(_sq(y))
    up = np.divide(y, H[:, None], out=np.zeros_like(y), where=H[:, None] > 0)
    cols = np.maximum(np.ceil(L / (np.sqrt(2.0) * r)), 1).astype(np.int64)
    most = np.maximum(np.ceil(H / (np.sqrt(2.0) * r)), 1).astype(np.int64)
    w, h = L / cols, H / most
    # column i of a triangle spans x in [i w, (i + 1) w]; the triangle's height over x is a tent
    # with its top H at xc, highest in the column at x clipped to it
    tri = np.repeat(rows, cols)
    i = np.arange(len(tri)) - np.repeat(np.cumsum(cols) - cols, cols)
    x = np.clip(xc[tri], i * w[tri], (i + 1) * w[tri])
    with np.errstate(divide="ignore", invalid="ignore"):
        top = H[tri] * np.where(x <= xc[tri], np.where(xc[tri] > 0, x / xc[tri], 1.0),
                                np.where(L[tri] > xc[tri], (L[tri] - x) / (L[tri] - xc[tri]), 1.0))
        # rows of cells the column needs (1 for a segment); rounding may add one, never drop one
        need = np.where(h[tri] > 0, np.ceil(top / h[tri] * (1 + 1e-12)), 1.0)
    need = np.clip(need, 1, most[tri]).astype(np.int64)
    owner = np.repeat(tri, need)
    j = np.arange(len(owner)) - np.repeat(np.cumsum(need) - need, need)
    i = np.repeat(i, need)
    centre = (p0[owner] + ((i + 0.5) * w[owner])[:, None] * e[owner]
              + ((j + 0.5) * h[owner])[:, None] * up[owner])  # fmt: skip
    return owner, centre, 0.5 * np.sqrt(w[owner] ** 2 + h[owner] ** 2)


class _Search:
    """Triangle data and the KD-tree over the centres of their pieces, lifted to 4-d."""

    def __init__(self, V, F):
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        self.T, self.degenerate, n = _face_table(a, b, c)
        centroid = (a + b + c) / 3.0
        radius = np.sqrt(np.maximum(np.maximum(_sq(a - centroid), _sq(b - centroid)), _sq(c - centroid)))
        # R near the top of the radii keeps the pieces few; but where a tenth of the triangles are
        # far larger than the typical one (an adaptive remesh of a tetrahedron: needles along its
        # edges), pieces that large outrank the small ones in 4-d and prove nothing (20k points
        # took 36 s): then R starts at the median, as far as PIECES_PER_FACE allows
        middle, top = np.quantile(radius, [0.5, QUANTILE])
        r = max(float(top if top <= TAIL * middle else middle), float(radius.max()) * 1e-6, 1e-300)
        longest = np.sqrt(np.maximum(np.maximum(_sq(b - a), _sq(c - b)), _sq(a - c)))
        height = np.divide(np.sqrt(_sq(n)), longest, out=np.zeros_like(longest), where=longest > 0)
        while True:
            # a triangle within r of its centroid is one piece; larger ones are covered by cells,
            # counted before any is made (a small r would make millions)
            big = np.flatnonzero(radius > r)
            if _cell_bound(longest[big], height[big], r).sum() + len(F) - len(big) <= PIECES_PER_FACE * len(F):
                break
            r *= 1.25
        owner, centre, rho = _cell_cover(a[big], b[big], c[big], r)
        one = np.flatnonzero(radius <= r)
        self.owner = np.concatenate([one, big[owner]])
        self.centre = np.concatenate([centroid[one], centre])
        # unit normal and offset of each triangle's plane (0 for zero-area ones: no bound)
        length = np.sqrt(_sq(n))
        flat = ~self.degenerate[:, None] & (length[:, None] > 0)
        unit = np.divide(n, length[:, None], out=np.zeros_like(n), where=flat)
        self.plane = np.concatenate([unit, -_dot(unit, a)[:, None]], axis=1)
        self.scale = float(np.abs(V).max()) if len(V) else 0.0
        # every point of a triangle is within rho of one of its pieces' centres
        self.rho = np.concatenate([radius[one], rho]) * (1 + 1e-9)
        self.radius = float(self.rho.max())
        # a piece sits at height sqrt(R^2 - rho^2) over its centre, a point p at (p, 0): their
        # 4-d distance D has D^2 - R^2 = |p - c|^2 - rho^2 (the power distance), so the nearest
        # pieces in 4-d are those whose balls come closest to holding p, and D - R <= |p - c| - rho
        # bounds the distance to the piece's triangle from below as in 3-d
        lift = np.sqrt(np.maximum(self.radius**2 - self.rho**2, 0.0))
        # unbalanced: half the build time, queries as fast
        self.tree = cKDTree(np.concatenate([self.centre, lift[:, None]], axis=1), balanced_tree=False)

    def exact(self, p, faces):
        q = np.empty_like(p)
        # small blocks keep the many temporaries in cache
        for s in range(0, len(p), BLOCK):
            q[s : s + BLOCK] = _closest_pairs(p[s : s + BLOCK], self.T, self.degenerate, faces[s : s + BLOCK])
        return np.sqrt(((q - p) ** 2).sum(axis=1)), q

    def off_plane(self, p, faces, upper):
        """Whether the planes of `faces` (k,) are no farther from points p (k, 3) than upper (k,),
        a necessary condition for the triangles to be: most neighbours of the closest triangle
        tilt away. The tolerance is far above the rounding of the plane distance."""
        pl = self.plane[faces]
        off = np.abs(_dot(pl[:, :3], p) + pl[:, 3])
        return off <= upper * (1 + 1e-9) + 1e-12 * (self.scale + float(np.abs(p).max(initial=0.0)))

    def lower(self, p, pieces):
        """Lower bounds |p - c| - rho (k,) of the distances of points p (k, 3) to the triangles of
        `pieces` (k,)."""
        return np.sqrt(_sq(p - self.centre[pieces])) - self.rho[pieces]


def _lifted(p):
    return np.concatenate([p, np.zeros((len(p), 1))], axis=1)


def _within(search, p, bound):
    """Exact distance, closest point and face for points p (r, 3) known to be at most bound (r,)
    from the mesh: every triangle one of whose pieces could hold a closer point, and whose plane
    is near enough, is tested."""
    best = bound.copy()
    closest = np.zeros((len(p), 3))
    face = np.full(len(p), -1, dtype=np.int64)
    # one fixed search radius per group of points with similar bounds (most points are near the
    # surface: their bounds are far below R, and their searches reach little beyond R)
    level = np.ceil(np.log2(np.maximum(bound / search.radius, 0.125))).astype(np.int64)
    groups = []
    for lv in np.unique(level):
        ids = np.flatnonzero(level == lv)
        reach = float(bound[ids].max()) + search.radius
        parts = 1
        if lv >= 2:
            # points far from a fine mesh reach many pieces: split their group to bound memory
            parts = -(-int(cKDTree(_lifted(p[ids])).count_neighbors(search.tree, reach)) // MAX_PAIRS)
        groups += [(part, reach) for part in np.array_split(ids, max(1, parts))]
    for ids, reach in groups:
        # every piece with |p - c| - rho <= bound has 4-d distance <= bound + R
        pairs = cKDTree(_lifted(p[ids])).sparse_distance_matrix(search.tree, reach, output_type="ndarray")
        i, j = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
        keep = search.lower(p[ids[i]], j) <= best[ids[i]]
        i, f = i[keep], search.owner[j[keep]]
        key = np.unique(i * len(search.T[0]) + f)
        i, f = key // len(search.T[0]), key % len(search.T[0])
        near_plane = search.off_plane(p[ids[i]], f, best[ids[i]])
        i, f = i[near_plane], f[near_plane]
        if i.size == 0:
            continue
        d, q = search.exact(p[ids[i]], f)
        # per point the first of its pairs at the smallest distance (pairs are sorted by point)
        start = np.flatnonzero(np.diff(i, prepend=-1))
        low = np.minimum.reduceat(d, start)
        is_low = d == np.repeat(low, np.diff(start, append=len(d)))
        sel = np.flatnonzero(is_low)
        sel = sel[np.diff(i[sel], prepend=-1) != 0]
        o = ids[i[sel]]
        better = d[sel] <= best[o]
        o, sel = o[better], sel[better]
        best[o], closest[o], face[o] = d[sel], q[sel], f[sel]
    return best, closest, face


def _fixed_candidates(search, p, neighbours=NEIGHBOURS):
    """Exact distance (r,), closest point (r, 3), face (r,) and proven (r,) for points p (r, 3)
    from their `neighbours` nearest pieces (in 4-d) within REACH * R: the first gives an upper bound
    u, then every other triangle of the list that could be closer (|p - c| - rho <= u, and its
    plane no farther than u) is tested, once. Proven where D - R >= the distance found for the
    farthest of them (or for REACH * R if fewer are that near), so that no piece outside the list
    can hold a closer point; the rest need `_within`."""
    n = len(search.owner)
    k = min(neighbours, n)
    reach = REACH * search.radius
    # a bounded search stops early (most points are far closer to the mesh than R)
    dc, cand = search.tree.query(_lifted(p), k=k, distance_upper_bound=reach, workers=WORKERS)
    dc, cand = dc.reshape(len(p), k), cand.reshape(len(p), k)
    far = np.flatnonzero(cand[:, 0] == n)
    if far.size:
        dc[far], cand[far] = (x.reshape(len(far), k) for x in search.tree.query(_lifted(p[far]), k=k, workers=WORKERS))
    found = cand < n
    cand = np.where(found, cand, 0)
    face = np.where(found, search.owner[cand], -1)
    best, closest = search.exact(p, face[:, 0])
    near = face[:, 0].copy()
    if k > 1:
        rest = face[:, 1:]
        test = found[:, 1:] & (search.lower(p[:, None, :], cand[:, 1:]) <= best[:, None])
        # a triangle met again further down the list is not tested again
        earlier = np.tril(np.ones((k, k), dtype=bool), -1)[1:]
        test &= ~((rest[:, :, None] == face[:, None, :]) & earlier).any(axis=2)
        i, j = np.nonzero(test)
        near_plane = search.off_plane(p[i], rest[i, j], best[i])
        i, j = i[near_plane], j[near_plane]
        if i.size:
            d = np.full(rest.shape, np.inf)
            d[i, j], q = search.exact(p[i], rest[i, j])
            pos = np.full(rest.shape, -1)
            pos[i, j] = np.arange(len(i))
            jb = d.argmin(axis=1)
            o = np.flatnonzero(d[np.arange(len(p)), jb] < best)  # ties keep the earlier piece's
            best[o], closest[o], near[o] = d[o, jb[o]], q[pos[o, jb[o]]], rest[o, jb[o]]
    proven = best <= np.minimum(dc[:, -1], reach) - search.radius
    if k == n:
        proven |= found.all(axis=1)  # every piece is in the list
    return best, closest, near, proven


def point_mesh_distance(points, V, F, return_closest: bool = False):
    """Exact Euclidean distance (k,) from every point (k, 3) to the triangle mesh V (n, 3), F (m, 3),
    in mesh units. With return_closest, also the closest points (k, 3) and their faces (k,)."""
    search = _Search(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))
    d, q, f = _distances(search, np.asarray(points, dtype=np.float64).reshape(-1, 3))
    return (d, q, f) if return_closest else d


def max_distance(points, V, F, upper) -> float:
    """The largest exact distance from the points (k, 3) to the mesh V (n, 3), F (m, 3), given an
    upper bound (k,) of each point's distance (its distance to some point of the mesh). Points are
    measured in decreasing order of their bounds, in doubling batches, until the largest distance
    found is at least every bound left: for a mesh close to the points, a small fraction of them."""
    search = _Search(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))
    return _max_distance(search, np.asarray(points, dtype=np.float64).reshape(-1, 3), upper)


def _max_distance(search, p, upper):
    upper = np.asarray(upper, dtype=np.float64)
    order = np.argsort(-upper, kind="stable")
    best, start, batch = 0.0, 0, 1024
    while start < len(order) and upper[order[start]] > best:
        ids = order[start : start + batch]
        best = max(best, float(_distances(search, p[ids])[0].max()))
        start, batch = start + len(ids), 2 * batch
    return best


def vertex_max_and_samples(Va, Fa, Vb, Fb, upper, samples: int = 20000, seed: int = 0):
    """(largest distance of mesh a's vertices to mesh b, distances (samples,) of a's area samples to
    b): the samples of `directed_distances` (same seed), the vertices measured only as far as
    their maximum needs (`max_distance`, with upper bounds (n_a,) of their distances)."""
    Va = np.asarray(Va, dtype=np.float64)
    search = _Search(np.asarray(Vb, dtype=np.float64), np.asarray(Fb, dtype=np.int64))
    d = _distances(search, sample_surface(Va, Fa, samples, seed))[0]
    return _max_distance(search, Va, upper), d


def _distances(search, p):
    """Exact distance (k,), closest point (k, 3) and face (k,) of points p (k, 3) on the mesh of `search`."""
    order = spatial_order(p)
    d = np.empty(len(p))
    q = np.empty((len(p), 3))
    f = np.empty(len(p), dtype=np.int64)
    for s in range(0, len(p), CHUNK):
        ids = order[s : s + CHUNK]
        d[ids], q[ids], f[ids], proven = _fixed_candidates(search, p[ids])
        rest = ids[~proven]
        if rest.size:
            # the nearest MORE_NEIGHBOURS hold those of NEIGHBOURS: never a larger distance
            d[rest], q[rest], f[rest], proven = _fixed_candidates(search, p[rest], MORE_NEIGHBOURS)
            rest = rest[~proven]
        if rest.size:
            d2, q2, f2 = _within(search, p[rest], d[rest])
            found = f2 >= 0
            d[rest[found]], q[rest[found]], f[rest[found]] = d2[found], q2[found], f2[found]
    return d, q, f


def spatial_order(points) -> np.ndarray:
    """A permutation (k,) of the points (k, 3) along a Z-order (Morton) curve through a 1024^3
    grid over their bounding box. KD-tree queries made in this order find the tree's nodes still
    in cache: about twice as fast as in a random order (area samples are in one)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    lo = points.min(axis=0)
    size = float((points.max(axis=0) - lo).max())
    with np.errstate(invalid="ignore", over="ignore"):
        cell = np.nan_to_num((points - lo) * (1023.0 / size if 0 < size < np.inf else 0.0)).clip(0, 1023)
    code = np.zeros(len(points), dtype=np.int64)
    for axis in range(3):
        # spread the 10 bits of the cell index to every third bit
        x = cell[:, axis].astype(np.int64)
        x = (x | (x << 16)) & 0x30000FF
        x = (x | (x << 8)) & 0x300F00F
        x = (x | (x << 4)) & 0x30C30C3
        x = (x | (x << 2)) & 0x9249249
        code |= x << axis
    return np.argsort(code, kind="stable")


def sample_surface(V, F, count: int, seed: int = 0, return_faces: bool = False):
    """`count` points (count, 3) uniformly distributed over the surface area, reproducibly (seed).
    With return_faces, also the face (count,) each point lies on."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    count = max(int(count), 0)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    ab, ac = b - a, c - a
    area = 0.5 * np.linalg.norm(cross(ab, ac), axis=1)
    rng = np.random.default_rng(seed)
    total = area.sum()
    if total > 0:
        face = np.minimum(np.searchsorted(np.cumsum(area) / total, rng.random(count)), len(F) - 1)
    else:
        face = rng.integers(0, len(F), size=count)
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    points = a[face] + u[:, None] * ab[face] + v[:, None] * ac[face]
    return (points, face) if return_faces else points


def directed_distances(Va, Fa, Vb, Fb, samples: int = 20000, seed: int = 0, vertices_on_b: bool = False):
    """Exact distances from samples of mesh a to mesh b, in mesh units.

    The samples are a's n_a vertices, then `samples` area-uniform points of a (seeded). Returns
    d (n_a + samples,), the face of a each sample lies on (a vertex: one face using it; -1 for
    unused vertices) and the face of b closest to it, both (n_a + samples,). vertices_on_b: the
    caller knows that a's vertices lie on b (each placed on one of b's triangles, as a remesh's
    are): their distances are 0 and their faces of b -1, and only the area samples are searched."""
    Va = np.asarray(Va, dtype=np.float64)
    Fa = np.asarray(Fa, dtype=np.int64)
    pts, faces = sample_surface(Va, Fa, samples, seed, return_faces=True)
    vertex_face = np.full(len(Va), -1, dtype=np.int64)
    vertex_face[Fa.ravel()] = np.repeat(np.arange(len(Fa)), 3)
    if vertices_on_b:
        d, _, near = point_mesh_distance(pts, Vb, Fb, return_closest=True)
        d = np.concatenate([np.zeros(len(Va)), d])
        near = np.concatenate([np.full(len(Va), -1, dtype=np.int64), near])
    else:
        d, _, near = point_mesh_distance(np.concatenate([Va, pts]), Vb, Fb, return_closest=True)
    return d, np.concatenate([vertex_face, faces]), near


def summarize_distances(d12, n1, d21, n2) -> tuple[float, float]:
    """(Hausdorff, RMS) from the two directions' sample distances of `directed_distances`, where
    the first n1 (n2) samples are vertices: the largest distance of all, and sqrt of the mean
    squared distance of the area samples of both directions (of the vertices if there are none)."""
    h = float(max(np.max(d12), np.max(d21)))
    a, b = d12[n1:] if len(d12) > n1 else d12, d21[n2:] if len(d21) > n2 else d21
    return h, float(np.sqrt(0.5 * (np.mean(a**2) + np.mean(b**2))))


def hausdorff(V1, F1, V2, F2, samples: int = 20000, seed: int = 0) -> tuple[float, float]:
    """Two-sided Hausdorff distance and RMS distance between meshes 1 and 2, in mesh units.

    Each mesh is sampled at its vertices plus `samples` area-uniform points, and every sample's
    exact distance to the other mesh is taken. Hausdorff is the largest of all (a lower bound of
    the true value that converges with `samples`); RMS is sqrt of the mean of the squared distances
    of the area-uniform samples of both directions (of the vertices if samples is 0). Meshes far
    out of the float range's middle, whose squared distances would overflow or underflow, are
    measured scaled by a power of two (exact)."""
    scale = safe_exponent(V1, V2)
    V1, V2 = np.ldexp(np.asarray(V1, dtype=np.float64), scale), np.ldexp(np.asarray(V2, dtype=np.float64), scale)
    d12 = directed_distances(V1, F1, V2, F2, samples, seed)[0]
    d21 = directed_distances(V2, F2, V1, F1, samples, seed)[0]
    h, rms = summarize_distances(d12, len(V1), d21, len(V2))
    return float(np.ldexp(h, -scale)), float(np.ldexp(rms, -scale))
