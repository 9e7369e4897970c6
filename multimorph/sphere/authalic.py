"""Area-preserving (authalic) sphere maps, fold-free at every step.

Stage 1, a start no shape can squeeze (`band_map`). The mesh minus two poles N, S (ends of an
approximate geodesic diameter) is an annulus. u is harmonic with u(N) = 0, u(S) = 1 under positive
weights, so it has no interior extrema; the longitude is the harmonic 1-form with period 2π around
N (made single-valued by a cut along a dual path from N to S). u grows linearly along a tube, where
a conformal map squeezes the ends of an aspect-30 tube by ~e^-60. The latitude is the monotone
function of u that gives every band {u < c} its share of the sphere. Few faces come out folded
(near the poles, or thin tubes whose rings have few vertices, where the great circle between two
vertices of a ring bulges past the next ring); `foldfree.untangle` repairs them, and where it
cannot, the latitude is blended with u, which spaces such rings by length instead of area.

Stage 2, towards equal area (`area_map`): stretch energy minimization (Yueh, Lin, Wu, Yau, J. Sci.
Comput. 2019; spherical version 2020) in the stereographic charts of two opposite hemispheres,
centred each time on the most uneven faces (or, after a step that gained little, on the rim of the
last charts). A step solves the Laplacian whose weights are the cotangents of the current image
scaled by each face's area ratio sphere / mesh; with equal ratios the current map solves it, so
equal area is the fixed point, and faces that are too large get stiffer and shrink; far from it a
step aims only part of the way (`_step_target`), where its linearization still holds. While a
chart's vertices stay put, later steps factor its matrix again on the first factor's analysis
(LDL^T), or are solved by conjugate gradients preconditioned by it (SuperLU, for large charts). Each
candidate is accepted only as far as `foldfree.largest_safe_step` allows: no fold ever appears.
Faces the step left far from their share, or that nearly stopped it, get vertex-by-vertex Newton
moves on sum t (σ + 1/σ) (σ = area ratio, t = target area), whose 1/σ term is a barrier: such a
move never folds a face. What the stretch steps leave is mostly a checkerboard between
neighbouring faces, and its slivers cut the next steps short: near the goal a sweep of the same
moves over all vertices follows each iteration, and sweeps finish it.
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import dijkstra

from ..errors import MeshTopologyError
from ..mesh.laplacian import face_areas, vertex_areas
from ..mesh.measure import cross
from . import foldfree
from .foldfree import _normalize
from .quality import coverage_error, solid_angles
from .sparse import LDL, ND_MIN_SIZE, Factor, nested_dissection, restrict

# stop once the mean |log area ratio| is this small
TOLERANCE = 0.03
MAX_ITERATIONS = 80
# a hemisphere chart moves the vertices up to this far (in z) past its equator
REACH = 0.1
# re-choose a chart's moving vertices once a held one is this far inside, or a moving one this
# far outside (until then its factor preconditions the solves)
MARGIN = (0.02, 0.1)
# Gauss-Seidel sweeps to finish once the stretch steps stop paying: at most this many vertex
# moves in all (a sweep moves every vertex), and at least 30 sweeps
POLISH_MOVES = 1_000_000
# sweeps over all vertices after a stretch step that gained little
UNBLOCK_SWEEPS = 3
# near the goal, sweeps over all vertices follow each iteration of the stretch steps while a sweep
# gains at least this share of the iteration's log gain (a sweep costs about half an iteration)
SWEEP_PARITY = 0.5
# at most this many global Newton steps once the sweeps stall, starting with this Levenberg damping
NEWTON_STEPS = 15
NEWTON_DAMPING = 1e-3
# a map's faces cover the sphere once if their solid angles sum to 4π within this (relative);
# round-off leaves under 1e-15; steps that carry an edge's corners to antipodal points leave more
# (the shuffled lion-07 from its conformal start: 8e-10), and such a map no longer tiles the sphere
COVERS_ONCE = 1e-12
# at most this many steps towards equal area along the axis, after a start not spaced by area,
# and only while the axial imbalance (`_axial_imbalance`) is above this
REBALANCE_STEPS = 60
AXIAL_IMBALANCE = 0.3
# a stretch step aims at face areas at most this far (mean |log ratio|) from the current ones
STEP_REACH = 0.6
# an iteration that leaves more than this share of its start's distortion counts as stalled
# (three in a row end the stretch steps); while the distortion is above FAR, SLOW_GAIN instead
STALL_GAIN = 0.97
SLOW_GAIN = 0.99
FAR = 0.1
# starts: band maps with latitudes blended with u by these weights, the first that untangles;
# RETRY_BLENDS only for a run that ends above RETRY_ABOVE (the goal), as are at most
# RETRIES runs after the first (`area_map`)
BLENDS = (0.0, 0.5, 1.0)
RETRY_BLENDS = (0.75,)
RETRY_ABOVE = 0.05
RETRIES = 3
# a given start (area_map's S0, with fallback) or the conformal start is passed over if more of
# its faces than this are folded or flatter than `foldfree.untangle` accepts: it would be rebuilt
# rather than repaired (conformal maps of a glass at 50k vertices and of a pin of aspect 30: 22 %
# and 41 % of their faces, 7 s of untangling that fails)
START_MAX_FLAT = 0.01


# ---------------------------------------------------------------- small geometry helpers


def _cot(X, F):
    """cot of the corner angles (m, 3) of the triangles X[F]; X is (n, 2) or (n, 3).

    All three use one doubled area per face, floored at 1e-12 of the squared edge lengths: the
    per-face cotangent Laplacian is then a Gram matrix over a positive number, hence positive
    semi-definite even for slivers, which separate cross products would not guarantee."""
    e = [X[F[:, (k + 2) % 3]] - X[F[:, (k + 1) % 3]] for k in range(3)]  # edge opposite corner k
    if X.shape[1] == 2:
        area2 = np.abs(e[1][:, 0] * e[2][:, 1] - e[1][:, 1] * e[2][:, 0])
    else:
        area2 = np.linalg.norm(cross(e[1], e[2]), axis=1)
    scale = sum(np.einsum("ij,ij->i", x, x) for x in e)
    area2 = np.maximum(area2, 1e-12 * scale + 1e-300)
    # cot of corner k = -(e_{k+1} . e_{k+2}) / 2A
    return np.stack([-np.einsum("ij,ij->i", e[(k + 1) % 3], e[(k + 2) % 3]) / area2 for k in range(3)], axis=1)


def _edge_matrix(F, w, n):
    """Symmetric (n, n) sparse matrix with w[:, k] / 2 summed on the edge opposite corner k."""
    i = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    x = 0.5 * np.concatenate([w[:, 0], w[:, 1], w[:, 2]])
    W = sp.coo_matrix((np.concatenate([x, x]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    return W.tocsr()


def _laplacian(F, w, n):
    """L = D - W (n, n) from per-corner weights w (m, 3)."""
    W = _edge_matrix(F, w, n)
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()


def _frame(p):
    """Unit vectors e1, e2 completing p (3,) to a right-handed orthonormal frame."""
    a = np.array([1.0, 0.0, 0.0]) if abs(p[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = cross(p, a)
    e1 /= np.linalg.norm(e1)
    return e1, cross(p, e1)


def _frames(X):
    """Tangent frames (e1, e2), each (k, 3), at the unit vectors X (k, 3)."""
    a = np.where(np.abs(X[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = _normalize(cross(X, a))
    return e1, cross(X, e1)


# ---------------------------------------------------------------- linear solvers


class _Factor:
    """A sparse factor of an SPD matrix A (k, k): LDL^T (`sparse.LDL`) below ND_MIN_SIZE unknowns,
    SuperLU in a nested-dissection order of the unknowns (order (k,), `sparse.Factor`) above, both
    without pivoting, and a Cholesky factor by cholespy for a large A without an order (SuperLU
    with partial pivoting if cholespy is missing). The chart matrices are definite only up to
    round-off on meshes with near-degenerate faces, where a factor without pivoting can lose the
    solution: its first solve is verified, and if the residual is not small the matrix is factored
    by cholespy instead, or by SuperLU with partial pivoting where cholespy finds it not definite."""

    def __init__(self, A, order=None):
        self._A = A.tocsr()
        self.n = A.shape[0]
        self._lu = self._chol = None
        self._unchecked = False
        if self.n < ND_MIN_SIZE or order is not None:
            self._lu = LDL(self._A) if self.n < ND_MIN_SIZE else Factor(self._A, order)
            self._unchecked = True
            return
        self._cholesky()

    def _cholesky(self):
        self._lu = None
        try:
            import cholespy
        except ImportError:  # pragma: no cover - cholespy is optional
            self._pivoted()
            return
        low = sp.tril(self._A).tocoo()
        self._chol = cholespy.CholeskySolverD(self.n, low.row.astype(np.int32), low.col.astype(np.int32),
                                              low.data.astype(np.float64), cholespy.MatrixType.COO)

    def _pivoted(self):
        """SuperLU with partial pivoting, for what cholespy cannot factor."""
        self._lu = sla.splu(self._A.tocsc(), permc_spec="MMD_AT_PLUS_A")

    def refactor(self, A) -> bool:
        """Factor A (k, k) in place of the matrix given, if this is an LDL^T factor and A has the
        same nonzero pattern (`sparse.LDL.refactor`); its first solve is verified again. Returns
        whether it did."""
        if not (isinstance(self._lu, LDL) and self._lu.refactor(A)):
            return False
        self._A = A.tocsr()
        self._unchecked = True
        return True

    def solve(self, B):
        B = np.ascontiguousarray(B, dtype=np.float64)
        if self._chol is None:
            X = self._lu.solve(B)
            if not self._unchecked:
                return X
            self._unchecked = False
            with np.errstate(all="ignore"):
                R = self._A @ X - B
                # squared norms as sums, not np.linalg.norm: its dot product of a long vector wakes
                # numpy's BLAS threads, which then spin on the other core for a while
                good = np.all(np.isfinite(X)) and (R * R).sum() <= 1e-16 * max((B * B).sum(), 1e-300)
            if good:
                return X
            try:
                self._cholesky()
            except ValueError:
                # not definite in floating point, which cholespy refuses
                self._pivoted()
            if self._chol is None:
                return self._lu.solve(B)
        X = np.zeros_like(B)
        self._chol.solve(B, X)
        return X


def _pcg(A, B, X, factor, rtol, max_iter):
    """Conjugate gradients on A X = B (columns independent), preconditioned by `factor`, from X.
    Returns (X, converged)."""
    R = B - A @ X
    norm_b = np.maximum(np.linalg.norm(B, axis=0), 1e-300)
    Z = factor.solve(R)
    P = Z.copy()
    rz = np.einsum("ij,ij->j", R, Z)
    for _ in range(max_iter):
        if np.all(np.linalg.norm(R, axis=0) <= rtol * norm_b):
            return X, True
        AP = A @ P
        alpha = rz / np.maximum(np.einsum("ij,ij->j", P, AP), 1e-300)
        X = X + P * alpha
        R = R - AP * alpha
        Z = factor.solve(R)
        rz_new = np.einsum("ij,ij->j", R, Z)
        P = Z + P * (rz_new / np.maximum(rz, 1e-300))
        rz = rz_new
    return X, bool(np.all(np.linalg.norm(R, axis=0) <= rtol * norm_b))


# ---------------------------------------------------------------- stage 1: the band map


def _halfedge_twins(F, n, name):
    """Twin of every half-edge h = 3 f + k (F[f, k] -> F[f, k+1]), (3m,); raises unless every
    edge has exactly two opposite half-edges."""
    H = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    fwd = H[:, 0] * n + H[:, 1]
    rev = H[:, 1] * n + H[:, 0]
    order = np.argsort(fwd)
    sorted_fwd = fwd[order]
    if np.any(sorted_fwd[1:] == sorted_fwd[:-1]):
        raise MeshTopologyError(f"{name}: some edge is used twice in the same direction (non-manifold or "
                                "inconsistently oriented); run `multimorph info` on it")
    pos = np.minimum(np.searchsorted(sorted_fwd, rev), len(order) - 1)
    twin = order[pos]
    if np.any(fwd[twin] != rev):
        raise MeshTopologyError(f"{name}: the mesh is not closed (some edges have one face); a closed "
                                "genus-0 mesh is needed, see `multimorph info`")
    return H, twin


def _check_mesh(V, F, name):
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) < 4:
        raise MeshTopologyError(f"{name}: expected V (n, 3) and F (m, 3) with at least 4 faces")
    if F.min() < 0 or F.max() >= len(V):
        raise MeshTopologyError(f"{name}: face indices outside 0..{len(V) - 1}")
    if not np.all(np.isfinite(V)):
        raise MeshTopologyError(f"{name}: vertex coordinates are not all finite")
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        raise MeshTopologyError(f"{name}: {int((~used).sum())} vertices belong to no face; remove them "
                                "(multimorph repair)")
    H, twin = _halfedge_twins(F, len(V), name)
    euler = len(V) - len(F) * 3 // 2 + len(F)
    if euler != 2:
        raise MeshTopologyError(f"{name}: Euler characteristic {euler}, not 2: the mesh is not a single "
                                "genus-0 surface; see `multimorph info`")
    return H, twin


def _positive_weights(V, F):
    """Symmetric edge weights W (n, n), all positive: cotangent weights clamped from below, so that
    harmonic functions keep a maximum principle even on meshes with thin triangles."""
    W = _edge_matrix(F, _cot(V, F), len(V))
    W.sum_duplicates()
    W.data = np.maximum(W.data, 1e-2 * np.median(np.abs(W.data)))
    return W


def _poles(V, F):
    """Two far-apart vertices: two sweeps of Dijkstra over edge lengths."""
    n = len(V)
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    G = sp.coo_matrix((np.linalg.norm(V[i] - V[j], axis=1), (i, j)), shape=(n, n)).tocsr()
    d0 = dijkstra(G, directed=False, indices=0)
    a = int(np.argmax(d0))
    d1 = dijkstra(G, directed=False, indices=a)
    return a, int(np.argmax(d1))


def _dual_cut(F, H, twin, n, N, S):
    """A 1-form (n, n) sparse antisymmetric, closed on every face not touching N or S, with period
    1 around N: +1 on each edge a->b crossed by a shortest path of faces from the star of N to the
    star of S, directed as in the face the path leaves. The path leaves the star of N at once and
    enters the star of S only at its end, so it crosses the link of N exactly once."""
    m = len(F)
    fa = np.arange(3 * m) // 3
    fb = twin // 3
    G = sp.coo_matrix((np.ones(3 * m), (fa, fb)), shape=(m, m)).tocsr()
    near_n = np.flatnonzero((F == N).any(axis=1))
    dist, pred, _ = dijkstra(G, indices=near_n, min_only=True, return_predecessors=True, unweighted=True)
    targets = np.flatnonzero((F == S).any(axis=1))
    end = int(targets[np.argmin(dist[targets])])
    # walk back along the predecessors (the path is short: about the mesh's diameter in faces)
    path = [end]
    while pred[path[-1]] >= 0:
        path.append(int(pred[path[-1]]))
    path = np.array(path[::-1])
    f0, f1 = path[:-1], path[1:]
    h = 3 * f0[:, None] + np.arange(3)[None, :]
    k = np.argmax(fb[h] == f1[:, None], axis=1)
    he = H[3 * f0 + k]
    a, b = he[:, 0], he[:, 1]
    ones = np.ones(len(a))
    return sp.coo_matrix((np.concatenate([ones, -ones]), (np.concatenate([a, b]), np.concatenate([b, a]))),
                         shape=(n, n)).tocsr()


def band_map(V, F, name="mesh"):
    """The band-equalized annulus map (stage 1): S (n, 3) unit vectors, N on +z and S on -z.
    Every band between two levels of u has its share of the sphere; a few faces near the poles or
    the cut may come out folded (see `foldfree.untangle`)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    H, twin = _check_mesh(V, F, name)
    return _band_map(V, F, H, twin)


def _band_map(V, F, H, twin, blend=0.0, order=None):
    n = len(V)
    N, S = _poles(V, F)
    W = _positive_weights(V, F)
    deg = np.asarray(W.sum(axis=1)).ravel()
    inner = np.ones(n, dtype=bool)
    inner[[N, S]] = False
    I = np.flatnonzero(inner)
    WI = W[I][:, I].tocsr()
    A = (sp.diags(deg[I]) - WI).tocsr()  # Dirichlet at N and S
    factor = _Factor(A, None if order is None else restrict(order, I, n))
    u = np.zeros(n)
    u[S] = 1.0
    u[I] = factor.solve(np.asarray(W[I][:, [S]].todense()).ravel())
    # longitude: the harmonic 1-form dv + 2π omega on the mesh minus the poles, where v has no flux
    # through the links of N and S. Its matrix is A minus the weights of the edges to the poles
    # (rank ~ the two valences) plus one pinned vertex (the constants are its kernel): Woodbury
    # reuses the factor of A instead of factoring a second time.
    omega = _dual_cut(F, H, twin, n, N, S)
    rhs = 2.0 * np.pi * np.asarray(WI.multiply(omega[I][:, I]).sum(axis=1)).ravel()
    d = deg[I] - np.asarray(WI.sum(axis=1)).ravel()
    links = np.flatnonzero(d > 0)
    pin = int(np.argmin(np.abs(u[I] - 0.5)))
    links = links[links != pin]
    cols = np.concatenate([links, [pin]])
    coef = np.concatenate([-d[links], [1.0]])
    U = sp.coo_matrix((np.ones(len(cols)), (cols, np.arange(len(cols)))), shape=(len(I), len(cols))).toarray()
    Z = factor.solve(U)
    y = factor.solve(rhs)
    small = np.diag(1.0 / coef) + U.T @ Z
    v = np.zeros(n)
    v[I] = y - Z @ np.linalg.solve(small, U.T @ y)
    # latitude from area: the mesh area with smaller u fills the cap above the vertex. The
    # cumulative area is read at a few hundred quantile knots and interpolated in u, so vertices
    # with (nearly) equal u, such as a ring of a tube, get (nearly) equal latitude: reading it
    # vertex by vertex would stagger a ring by its own area and fold its thin triangles.
    va = vertex_areas(V, F)
    order = np.argsort(u, kind="stable")
    cum = np.concatenate([[0.0], np.cumsum(va[order])]) / va.sum()
    us = np.concatenate([[u[order[0]]], u[order]])
    K = int(np.clip(np.sqrt(n), 16, 1024))
    idx = np.unique(np.searchsorted(cum, np.linspace(0.0, 1.0, K + 1)).clip(0, n))
    knot_u, keep = np.unique(us[idx], return_index=True)
    knot_c = cum[idx][keep]
    knot_c[0], knot_c[-1] = 0.0, 1.0
    frac = np.interp(u, knot_u, knot_c)
    if blend:
        # latitude partly by u: rings of a thin tube spaced by length rather than by their small
        # area, so that great circles between the vertices of one ring clear the next ring
        frac = (1.0 - blend) * frac + blend * u
    frac[N], frac[S] = 0.0, 1.0
    X = _sphere(frac, v)
    if solid_angles(X, F).sum() < 0:
        v = -v
        X[:, 1] = -X[:, 1]
    return X


def _sphere(frac, phi):
    """Points (n, 3) at height z = 1 - 2 frac (so frac is the area fraction above) and longitude phi."""
    z = np.clip(1.0 - 2.0 * frac, -1.0, 1.0)
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


# ---------------------------------------------------------------- stage 2: towards equal area


class _Chart:
    """One hemisphere of the stretch-energy iteration: the vertices that move (fixed at creation),
    the stereographic chart that views them, and the factor of its last step's matrix."""

    def __init__(self, S, F, center, reach=0.1, order=None):
        self.order = order  # elimination order of all vertices, restricted to the moving ones
        self.p = -np.asarray(center, dtype=np.float64)  # projection point, opposite the centre
        self.e1, self.e2 = _frame(self.p)
        self.reach = reach
        self.free = None
        self._select(S, F)

    def _select(self, S, F):
        self.free = (S @ self.p) < self.reach
        self.I = np.flatnonzero(self.free)
        self.B = np.flatnonzero(~self.free)
        self.faces = np.flatnonzero(self.free[F].any(axis=1))
        self.factor = None

    def _refresh(self, S, F):
        """Choose the moving vertices again once the map has drifted: a held vertex inside the
        hemisphere holds back everything around it, and a moving one near the projection point
        sits where the chart stretches most. Until then the old factor serves the solves."""
        z = S @ self.p
        if np.any(z[self.B] < self.reach - MARGIN[0]) or np.any(z[self.I] > self.reach + MARGIN[1]):
            self._select(S, F)

    def step(self, S, F, target):
        """The stretch-energy candidate (n, 3) for this hemisphere, not yet checked for folds."""
        n = len(S)
        self._refresh(S, F)
        x, y, z = S @ self.e1, S @ self.e2, S @ self.p
        den = np.maximum(1.0 - z, 1e-12)
        h = np.stack([x / den, y / den], axis=1)
        Fk = F[self.faces]
        sigma = solid_angles(S, Fk) / target[self.faces]
        W = _edge_matrix(Fk, _cot(h, Fk) * sigma[:, None], n)
        W.sum_duplicates()
        L = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
        A = L[self.I][:, self.I].tocsr()
        rhs = -(L[self.I][:, self.B] @ h[self.B])
        hI = None
        if self.factor is not None and self.factor.refactor(A):
            # the same moving vertices: an LDL^T factor is made again on its own analysis, an
            # exact solve for less than the ~12 conjugate-gradient iterations (two solves each)
            # that it replaces
            hI = self.factor.solve(rhs)
        elif self.factor is not None:
            with np.errstate(all="ignore"):
                hI, ok = _pcg(A, rhs, h[self.I], self.factor, rtol=1e-6, max_iter=25)
            if not ok or not np.all(np.isfinite(hI)):
                hI = None
        if hI is None:
            order = None if self.order is None else restrict(self.order, self.I, n)
            try:
                self.factor = _Factor(A, order)
            except (ValueError, RuntimeError):
                # semi-definite only in exact arithmetic (faces at the limit of round-off): a
                # shift of 1e-12 of the diagonal makes it definite and changes the step by as much
                self.factor = _Factor(A + sp.diags(1e-12 * A.diagonal() + 1e-300), order)
            hI = self.factor.solve(rhs)
        if not np.all(np.isfinite(hI)):
            return S.copy()
        r2 = (hI ** 2).sum(axis=1)
        loc = np.stack([2.0 * hI[:, 0], 2.0 * hI[:, 1], r2 - 1.0], axis=1) / (r2 + 1.0)[:, None]
        out = S.copy()
        out[self.I] = loc[:, :1] * self.e1 + loc[:, 1:2] * self.e2 + loc[:, 2:] * self.p
        return out


def _chart_safe_step(S, C, F, faces, rows, sa):
    """`foldfree.largest_safe_step(S, C, F)` for a candidate C (n, 3) that differs from S only in
    the rows (k,), whose faces (indices into F) are `faces`: only those can fold, so only they are
    checked, and the other rows stay bit for bit. sa (m,) are the solid angles of S, updated on
    `faces`. Returns (S, first zeros (m,) of the faces along the path, inf off `faces`, sa)."""
    Fk = F[faces]
    lk = foldfree.first_zero(foldfree.path_cubics(S, C, Fk))
    limit = np.full(len(F), np.inf)
    limit[faces] = lk
    t = 1.0 if not np.isfinite(lk.min(initial=np.inf)) else foldfree.BACKOFF * float(lk.min())
    X = S.copy()
    while True:
        X[rows] = _normalize((1.0 - t) * S[rows] + t * C[rows])
        # the root is exact up to round-off; confirm on the normalized result
        if t == 0.0 or not np.any(foldfree.orientation(X, Fk) <= 0.0):
            break
        t = 0.5 * t if t > 1e-12 else 0.0
    if t == 0.0:
        return S, limit, sa
    sa = sa.copy()
    sa[faces] = solid_angles(X, Fk)
    return X, limit, sa


def _moving_solid_angles(x, b, c, b_plus_c, b_dot_c):
    """det[x, b, c] (k,) and the signed solid angles (k,) of the spherical triangles x, b, c (each
    (k, 3)) whose corner x moves and b, c stay: as `quality.solid_angles` with x as first corner
    (det in the edge form, positive on every face of a fold-free map), b + c and b . c given."""
    det = np.einsum("ij,ij->i", x, cross(b - x, c - x))
    return det, 2.0 * np.arctan2(det, 1.0 + np.einsum("ij,ij->i", x, b_plus_c) + b_dot_c)


def _sweep_order(F, color):
    """The visiting order of `_relax`, made once per mesh: every face from each of its corners,
    (3m, 3) rolled so that the corner comes first, sorted by the corner's colour and then by the
    corner (each vertex's faces are one run, summed by bincount), with each row's face (3m,) and
    colour (3m,). The rows of some active corners, kept in this order, are in the same order."""
    Fc = np.concatenate([F, np.roll(F, -1, axis=1), np.roll(F, -2, axis=1)])
    fid = np.tile(np.arange(len(F)), 3)
    order = np.lexsort((Fc[:, 0], color[Fc[:, 0]]))
    return Fc[order], fid[order], color[Fc[order, 0]]


def _relax(S, F, target, sweep, active, backtracks=6):
    """One Gauss-Seidel sweep over the active vertices, colour by colour (sweep: `_sweep_order`):
    each moves by a Newton step on sum t (σ + 1/σ) over its faces, its neighbours fixed, kept
    where det stays positive and the energy does not grow. Returns the new S."""
    Fc, fid, colour = sweep
    keep = active[Fc[:, 0]]
    Fc, fid = Fc[keep], fid[keep]
    colours = int(colour[-1]) + 1 if len(colour) else 0  # sorted: the last is the largest
    bounds = np.searchsorted(colour[keep], np.arange(colours + 1))
    S = S.copy()
    for c in range(colours):
        lo, hi = bounds[c], bounds[c + 1]
        if lo == hi:
            continue
        fc, ff = Fc[lo:hi], fid[lo:hi]
        start = np.flatnonzero(np.concatenate([[True], fc[1:, 0] != fc[:-1, 0]]))
        verts = fc[start, 0]
        k = len(verts)
        inv = np.repeat(np.arange(k), np.diff(np.append(start, len(fc))))
        b, cc = S[fc[:, 1]], S[fc[:, 2]]
        nrm = cross(b, cc)  # det(x, b, c) = x . (b x c): linear in x
        fixed = (b + cc, np.einsum("ij,ij->i", b, cc))
        x = S[verts]
        xi = x[inv]
        tt = target[ff]
        d0, sa = _moving_solid_angles(xi, b, cc, *fixed)
        sig = sa / tt
        e1, e2 = _frames(x)
        # σ of each face moves with det to first order: σ(δ) ≈ σ + g . δ in the tangent frame
        scale = sig / d0
        g0 = np.einsum("ij,ij->i", e1[inv], nrm) * scale
        g1 = np.einsum("ij,ij->i", e2[inv], nrm) * scale
        wg = tt * (1.0 - 1.0 / sig ** 2)
        wh = tt * 2.0 / sig ** 3
        r0, r1 = np.bincount(inv, g0 * wg, k), np.bincount(inv, g1 * wg, k)
        h00, h01, h11 = (np.bincount(inv, u * wh, k) for u in (g0 * g0, g0 * g1, g1 * g1))
        reg = 1e-12 * (h00 + h11) + 1e-300
        h00, h11 = h00 + reg, h11 + reg
        det = h00 * h11 - h01 * h01
        with np.errstate(divide="ignore", invalid="ignore"):
            delta0 = -(h11 * r0 - h01 * r1) / det
            delta1 = -(h00 * r1 - h01 * r0) / det
        bad = ~(np.isfinite(delta0) & np.isfinite(delta1) & (det > 0))
        delta0[bad] = delta1[bad] = 0.0
        gd = g0 * delta0[inv] + g1 * delta1[inv]
        with np.errstate(divide="ignore", invalid="ignore"):
            reach = np.where(gd < 0, -sig / gd, np.inf)
        alpha = np.minimum(1.0, np.minimum.reduceat(0.5 * reach, start))
        energy = np.bincount(inv, tt * (sig + 1.0 / sig), k)
        step = delta0[:, None] * e1 + delta1[:, None] * e2
        todo = ~bad
        new = x.copy()
        # no two corners of a face share a colour: writing the moving vertices into S changes
        # one corner of each face looked at, and S elsewhere stays as it was
        for _ in range(backtracks):
            if not todo.any():
                break
            tv = np.flatnonzero(todo)
            e = np.flatnonzero(todo[inv])
            if len(tv) == k:  # everyone (the first try, mostly): views, not copies
                tv = e = slice(None)
            S[verts[tv]] = _normalize(x[tv] + alpha[tv, None] * step[tv])
            det, sa = _moving_solid_angles(S[fc[e, 0]], b[e], cc[e], fixed[0][e], fixed[1][e])
            ok = det > 0.0
            sn = sa / tt[e]
            e_new = np.bincount(inv[e], np.where(ok, tt[e] * (sn + 1.0 / np.where(ok, sn, 1.0)), np.inf), k)
            good = todo & (e_new <= energy)
            new[good] = S[verts[good]]
            todo &= ~good
            alpha[todo] *= 0.5
        S[verts] = new
    return S


def relax_areas(S, F, target, sweeps: int, active=None, color=None) -> np.ndarray:
    """S (n, 3), a fold-free map of F (m, 3), after `sweeps` sweeps of the vertex-by-vertex moves
    of `_relax` over the active vertices (n,) bool (default all) towards the face solid angles
    target (m,), all positive. No move folds a face, and the barrier of the energy reopens
    slivers: what the landmark warp uses where they block its way. color (n,): the vertex
    colouring `foldfree.coloring(F, n)`, if the caller has made it already."""
    sweep = _sweep_order(F, foldfree.coloring(F, len(S)) if color is None else color)
    active = np.ones(len(S), dtype=bool) if active is None else np.asarray(active, dtype=bool)
    for _ in range(sweeps):
        S = _relax(S, F, target, sweep, active)
    return S


def _step_target(target, sa):
    """The face areas (m,) a stretch step aims at: the targets (m,), or where the current solid
    angles sa (m,) are far from them, the areas on the way there (log ratios scaled down to a mean
    of STEP_REACH). Far from equal area the full step's linearization asks for moves that fold
    faces, and its fold-safe part is then ~1 % of it: the stretch steps crawl (lion poses, whose
    limbs a band map squeezes, ended at mean |log area ratio| 0.2-1.6; aiming partway, 0.03)."""
    r = np.log(target / sa)
    spread = float(np.mean(np.abs(r)))
    if spread <= STEP_REACH:
        return target
    aim = sa * np.exp((STEP_REACH / spread) * r)
    return aim * (target.sum() / aim.sum())


def _energy(S, F, target):
    """sum t (σ + 1/σ) over the faces (σ = solid angle / target t): minimal (2 sum t) at equal
    area, infinite once a face folds."""
    sigma = solid_angles(S, F) / target
    return float(np.sum(target * (sigma + 1.0 / sigma))) if np.all(sigma > 0) else np.inf


def _newton_step(S, F, target, damping, order=None, tries=8):
    """One damped Gauss-Newton step of all vertices at once on sum t (σ + 1/σ), the energy `_relax`
    lowers vertex by vertex. σ of a face moves with its determinant to first order, so its gradient
    in the tangent frames of its corners is g = (σ / det) (e_k . (b x c)); with J (m, 2n) stacking
    them, the step solves (Jᵀ D J + damping diag) δ = -Jᵀ t (1 - 1/σ²), D = 2 t / σ³, and is kept
    only as far as `foldfree.largest_safe_step` allows and if the energy drops; otherwise the damping
    grows tenfold and the step is tried again. Returns (S, damping for the next step)."""
    n, m = len(S), len(F)
    sigma = solid_angles(S, F) / target
    det = foldfree.orientation(S, F)
    e1, e2 = _frames(S)
    face = np.arange(m)
    rows, cols, vals = [], [], []
    scale = sigma / det
    for k in range(3):
        v = F[:, k]
        nrm = cross(S[F[:, (k + 1) % 3]], S[F[:, (k + 2) % 3]])
        rows += [face, face]
        cols += [2 * v, 2 * v + 1]
        vals += [scale * np.einsum("ij,ij->i", e1[v], nrm), scale * np.einsum("ij,ij->i", e2[v], nrm)]
    J = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, 2 * n))
    H = (J.T @ sp.diags(2.0 * target / sigma ** 3) @ J).tocsr()
    grad = J.T @ (target * (1.0 - 1.0 / sigma ** 2))
    diag = H.diagonal()
    dof_order = None if order is None else np.stack([2 * order, 2 * order + 1], axis=1).ravel()
    e0 = _energy(S, F, target)
    for _ in range(tries):
        A = H + sp.diags(damping * diag + 1e-12 * diag.mean() + 1e-300)
        try:
            delta = -_Factor(A, dof_order).solve(grad)
        except (ValueError, RuntimeError):
            delta = None
        if delta is not None and np.all(np.isfinite(delta)):
            C = _normalize(S + delta[0::2, None] * e1 + delta[1::2, None] * e2)
            # each vertex as far as its own faces allow: one nearly folded face holds back its
            # neighbourhood, not the whole step
            S_new = foldfree.largest_safe_step(S, C, F, per_vertex=True, spread=2)
            # with per-vertex lengths, a long step keeps every face's orientation and can still
            # carry an edge's corners to antipodal points, where its faces no longer tile the
            # sphere (shuffled lion-07): the coverage tells
            if _energy(S_new, F, target) < e0 and coverage_error(S_new, F) <= COVERS_ONCE:
                return S_new, max(damping / 3.0, 1e-6)
        damping *= 10.0
    return S, damping


def _conformal_start(V, F, name, color):
    """The conformal map, untangled, as a start where no band map could be untangled (lion-08; see
    tests/test_sphere_area.py); its axis is that of its poles. Returns (S, axis). MeshTopologyError
    where it cannot be untangled, at once where it is `_too_flat` (conformal maps of long limbs).
    color (n,): `foldfree.coloring(F, n)`."""
    from .conformal import conformal_map

    S, info = conformal_map(V, F)
    if _too_flat(S, F):
        raise MeshTopologyError(f"{name}: the conformal map is degenerate on too many faces to start from")
    S = foldfree.untangle(S, F, name=name, color=color)
    pole = info.get("north", info.get("puncture"))
    axis = S[pole] if pole is not None else np.array([0.0, 0.0, 1.0])
    return S, axis / np.linalg.norm(axis)


def _axis_equalized(S, F, target, axis):
    """S (n, 3) with every vertex moved along its meridian about `axis` to the height at which the
    faces above it in S have their target share of the sphere (a cap above height h has the
    fraction (1 - h) / 2): the monotone remap of heights that equalizes the area along the axis."""
    h = S @ axis
    hf = h[F].mean(axis=1)
    order = np.argsort(-hf, kind="stable")
    above = np.concatenate([[0.0], np.cumsum(target[order])]) / target.sum()
    heights = np.concatenate([[1.0], hf[order]])
    h_new = np.clip(1.0 - 2.0 * np.interp(-h, -heights, above), -1.0, 1.0)
    perp = S - h[:, None] * axis
    r = np.linalg.norm(perp, axis=1)
    off = r > 0
    T = S.copy()
    T[off] = h_new[off, None] * axis + np.sqrt(1.0 - h_new[off] ** 2)[:, None] * (perp[off] / r[off, None])
    return T


def _axial_imbalance(S, F, target, axis, bands=20):
    """Mean |log(sphere area / target area)| of `bands` groups of equally many faces by height
    along `axis`: how unevenly the map shares the sphere along the shape's axis."""
    parts = np.array_split(np.argsort(-(S @ axis)[F].mean(axis=1), kind="stable"), bands)
    sa = solid_angles(S, F)
    return float(np.mean([abs(np.log(sa[p].sum() / target[p].sum())) for p in parts if len(p)]))


def _rebalance(S, F, target, axis, max_steps=REBALANCE_STEPS, patience=5):
    """Move S towards `_axis_equalized` by fold-safe steps (each vertex as far as its faces allow)
    until its axial imbalance is at most AXIAL_IMBALANCE (the stretch steps even out that much
    themselves: a pin of aspect 30 with rings of 32 vertices starts at 0.31 and ends at 0.035, and
    moved further along the axis here it ends less even, 0.045; with rings of 24 it starts at 0.68,
    which they cannot undo: 0.55 without this, 0.035 with it). Returns the most even map met,
    stopping early once `patience` steps in a row found none better by 1%."""
    best, d_best = S, _distortion(S, F, target)
    waited = 0
    for _ in range(max_steps):
        if _axial_imbalance(best, F, target, axis) <= AXIAL_IMBALANCE:
            break
        S = foldfree.largest_safe_step(S, _axis_equalized(S, F, target, axis), F, per_vertex=True, spread=2)
        d = _distortion(S, F, target)
        if d < d_best:
            waited = 0 if d < 0.99 * d_best else waited + 1
            best, d_best = S, d
        else:
            waited += 1
        if waited == patience:
            break
    return best


def _distortion(S, F, target):
    return float(np.mean(np.abs(np.log(solid_angles(S, F) / target))))


def _balanced(S, F, target, axis, name, color):
    """S rebalanced along `axis` and untangled (`_rebalance`): latitudes spaced partly by u (or
    conformally) leave the shape's thick and thin parts with the wrong shares along the axis,
    which no local step redistributes (its steps stop just short of folding faces: untangling
    lifts those off zero; where it cannot, S stays as it was, which the stretch steps then even
    out)."""
    try:
        return foldfree.untangle(_rebalance(S, F, target, axis), F, name=name, color=color)
    except MeshTopologyError:
        return S


def _starts(V, F, H, twin, target, order, name, failures, color):
    """Starting maps (S (n, 3), axis (3,)), lazily, in the order they are tried: the band maps of
    BLENDS that untangle, then the conformal map, then the band maps of RETRY_BLENDS. H, twin: the
    mesh's half-edges (`_check_mesh`); color (n,): `foldfree.coloring(F, n)`. Why a start failed
    is appended to the list `failures`."""
    for blend in BLENDS + ("conformal",) + RETRY_BLENDS:
        try:
            if blend == "conformal":
                S, axis = _conformal_start(V, F, name, color)
            else:
                S = foldfree.untangle(_band_map(V, F, H, twin, blend, order), F, name=name, color=color)
                axis = S[np.argmax(S[:, 2])]
        except MeshTopologyError as exc:
            failures.append(exc)
            continue
        yield (S if blend == 0.0 else _balanced(S, F, target, axis, name, color)), axis


def _sweep_while_paying(S, F, target, sweep, d, ratio, tol):
    """Sweeps (`_relax`) over all vertices of S (n, 3), whose distortion is d, as long as each
    leaves at most `ratio` of the distortion before it and the distortion is above tol; a sweep
    that does not lower it is dropped. Returns (S, its distortion)."""
    everyone = np.ones(len(S), dtype=bool)
    while d > tol:
        S_new = _relax(S, F, target, sweep, everyone)
        d_new = _distortion(S_new, F, target)
        if not d_new < d:
            break
        paid = d_new <= ratio * d
        S, d = S_new, d_new
        if not paid:
            break
    return S, d


def _even_out(S, F, target, axis, order, sweep, tol, max_iter, advance):
    """The stretch steps and the final sweeps from the fold-free map S (n, 3), charts first centred
    on +-axis; advance(d) is told the distortion as it falls. Returns (S, its distortion)."""
    n = len(S)
    d = _distortion(S, F, target)
    # the band map's poles are where it is least even: one chart is centred on each
    charts = [_Chart(S, F, axis, REACH, order), _Chart(S, F, -axis, REACH, order)]
    stalled = 0
    for it in range(max_iter):
        if d <= tol or stalled >= 3:
            break
        if it >= 1:
            # centre the charts on where the map is most uneven, so that it is far from a rim;
            # after a step that gained little, on the rim of the last charts, where the vertices
            # they held still are; after two, back on the poles of the start
            if stalled == 2:
                c = axis.copy()
            else:
                ls = np.abs(np.log(solid_angles(S, F) / target))
                w = np.where(ls >= np.quantile(ls, 0.9), ls * target, 0.0)
                c = (S[F].mean(axis=1) * w[:, None]).sum(axis=0)
                if stalled == 1:
                    p = charts[0].p
                    c = c - (c @ p) * p
            if np.linalg.norm(c) > 1e-9:
                c /= np.linalg.norm(c)
                if abs(c @ charts[0].p) < 0.99:
                    charts = [_Chart(S, F, c, REACH, order), _Chart(S, F, -c, REACH, order)]
        d_start = d
        sa = solid_angles(S, F)
        for chart in charts:
            C = chart.step(S, F, _step_target(target, sa))
            S, limit, sa = _chart_safe_step(S, C, F, chart.faces, chart.I, sa)
            ratio = np.abs(np.log(sa / target))
            # relax where the step left faces far from their share or nearly folded some
            rough = (ratio > 1.0) | (limit < 2.0)
            if rough.any():
                active = np.zeros(n, dtype=bool)
                active[F[rough]] = True
                S = _relax(S, F, target, sweep, active)
                sa = solid_angles(S, F)
                ratio = np.abs(np.log(sa / target))
            d = float(np.mean(ratio))
            if d <= tol:
                break
        if d > STALL_GAIN * d_start and d > tol:
            # the stretch steps stall where slivers block them; relaxing every vertex clears
            # them (and the checkerboard), after which the steps pay again
            for _ in range(UNBLOCK_SWEEPS):
                S = _relax(S, F, target, sweep, np.ones(n, dtype=bool))
            d = _distortion(S, F, target)
        elif tol < d < FAR:
            # near the goal, a sweep over all vertices after each iteration: it clears the
            # slivers that cut the next chart steps short (armadillo split 4:1: 18 steps instead
            # of 28), and it goes on while it gains as much as SWEEP_PARITY of the iteration did
            S, d = _sweep_while_paying(S, F, target, sweep, d, (d / d_start) ** SWEEP_PARITY, tol)
        # far from the goal a slow gain still pays (lion-08 from its conformal start: 1-3 % an
        # iteration); near it, three such iterations in a row end the steps
        stalled = stalled + 1 if d > (SLOW_GAIN if d > FAR else STALL_GAIN) * d_start else 0
        advance(d)
    # what the stretch steps leave is mostly a checkerboard between neighbouring faces, which
    # they hardly see; vertex-by-vertex relaxation removes it. Where sweeps stop paying (the thin
    # faces of a long shape's map need coordinated moves of many vertices), Newton steps of all
    # vertices at once on the same energy take over.
    everyone = np.ones(n, dtype=bool)
    sweeps = max(30, POLISH_MOVES // n)
    damping = NEWTON_DAMPING
    newtons = 0
    while d > tol and sweeps > 0:
        S = _relax(S, F, target, sweep, everyone)
        sweeps -= 1
        d_new = _distortion(S, F, target)
        if d_new <= 0.99 * d:
            d = d_new
            advance(d)
            continue
        d = min(d, d_new)
        if newtons == NEWTON_STEPS:
            break
        newtons += 1
        S_new, damping = _newton_step(S, F, target, damping, order)
        d_new = _distortion(S_new, F, target)
        if not d_new < 0.995 * d:
            if d_new < d:
                S, d = S_new, d_new
            break
        S, d = S_new, d_new
        advance(d)
    return S, d


def _bijective(S, F) -> bool:
    """Whether every face of the map S (n, 3) is positively oriented and the faces cover the
    sphere once."""
    det = foldfree.orientation(S, F)
    return bool(np.all(det > 0.0)) and coverage_error(S, F, det) <= COVERS_ONCE


def _too_flat(S, F) -> bool:
    """Whether more than START_MAX_FLAT of the faces of the map S (n, 3) are folded or flatter
    than untangling accepts."""
    return bool(np.mean(foldfree.orientation(S, F) <= foldfree._min_det(F)) > START_MAX_FLAT)


def _given(S, F, name, failures, fallback, color):
    """The start S (n, 3) untangled, with the z axis, as the only item of a generator, or nothing
    where it cannot be untangled (why is appended to the list `failures`). With fallback, a start
    that is `_too_flat` is passed over at once."""
    if fallback and _too_flat(S, F):
        failures.append(MeshTopologyError(f"{name}: the starting map is degenerate on too many faces"))
        return
    try:
        yield foldfree.untangle(S, F, name=name, color=color), np.array([0.0, 0.0, 1.0])
    except MeshTopologyError as exc:
        failures.append(exc)


def area_map(V, F, S0=None, progress=None, tol=TOLERANCE, max_iter=MAX_ITERATIONS, name="mesh", fallback=False):
    """Fold-free area-preserving map of a closed genus-0 mesh V (n, 3), F (m, 3) onto the unit
    sphere: S (n, 3) unit vectors. S0 (n, 3), optional, is a starting map (default: `band_map`);
    folds in it are untangled first. With fallback, an S0 that cannot be untangled, or from which
    the runs end far from the goal, is followed by the starts used without S0. progress, optional,
    is called as progress(fraction), fraction in [0, 1]. Iterates until the mean |log area ratio|
    is at most tol, or stops improving. Every face of the result is positively oriented and its
    solid angles sum to 4π.

    Where the steps end far from the goal (above RETRY_ABOVE), they stalled on a few blocked
    faces, and where that happens depends on the start and on round-off (a pin of aspect 30
    ends at 0.03 or at 0.40 on two machines): the steps run once more from where they stopped,
    then from the starts not tried yet, at most RETRIES runs more; the most even map is kept."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    H, twin = _check_mesh(V, F, name)
    n = len(V)
    area = face_areas(V, F)
    if not area.sum() > 0:
        raise MeshTopologyError(f"{name}: the mesh has zero area")
    # a face of zero area cannot get a share; give it a tiny one so its ratio stays finite
    area = np.maximum(area, 1e-12 * area.sum() / len(F))
    target = 4.0 * np.pi * area / area.sum()
    order = nested_dissection(V, F) if n >= ND_MIN_SIZE else None
    failures = []
    # one vertex colouring for the sweeps and every untangling
    color = foldfree.coloring(F, n)
    starts = _starts(V, F, H, twin, target, order, name, failures, color)
    if S0 is not None:
        S = np.asarray(S0, dtype=np.float64)
        if S.shape != (n, 3) or not np.all(np.isfinite(S)) or np.any(np.linalg.norm(S, axis=1) == 0):
            raise ValueError(f"{name}: S0 must be finite and nonzero, of shape ({n}, 3)")
        given = _given(S, F, name, failures, fallback, color)
        starts = itertools.chain(given, starts) if fallback else given
    report = (lambda f: None) if progress is None else progress
    report(0.0)
    sweep = _sweep_order(F, color)
    best, shown, runs = None, [0.0], 0

    def advance(d, d0):
        if d0 > tol:
            shown[0] = max(shown[0], min(1.0, max(0.0, float(np.log(d0 / d) / np.log(d0 / tol)))))
            report(shown[0])

    for S, axis in starts:
        if abs(solid_angles(S, F).sum() - 4.0 * np.pi) > 1e-6 * 4.0 * np.pi:
            failures.append(MeshTopologyError(f"{name}: the starting map covers the sphere more than once"))
            continue
        # once more from where the run stopped: its first charts on the z axis, not the start's
        for first in (axis, np.array([0.0, 0.0, 1.0])):
            d0 = _distortion(S, F, target) if best is None else best[1]
            with np.errstate(divide="ignore", invalid="ignore"):  # a failing run is caught below
                S, d = _even_out(S, F, target, first, order, sweep, tol, max_iter, lambda d: advance(d, d0))
            runs += 1
            if not (np.isfinite(d) and _bijective(S, F)):
                # a start too uneven for the steps' arithmetic (faces whose solid angle rounds to
                # zero, as in the conformal map of a letter G), or whose relaxation sweeps left
                # faces that no longer tile the sphere: dropped, the next start follows
                failures.append(MeshTopologyError(f"{name}: the area steps lost the map's bijectivity"))
                break
            if best is None or d < best[1]:
                best = (S, d)
            if best[1] <= RETRY_ABOVE or runs > RETRIES:
                break
        if best is not None and best[1] <= RETRY_ABOVE or runs > RETRIES:
            break
    if best is None:
        raise failures[-1]
    S = best[0]
    # every step above keeps the map fold-free; say so loudly if that ever failed
    if not _bijective(S, F):
        raise MeshTopologyError(f"{name}: the area map lost its bijectivity; please report this mesh")
    report(1.0)
    return S
