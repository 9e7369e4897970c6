"""How weights become a shape: the linear methods and the rotation-aware `rigid` method.

Weights w (N,) are one per shape; shape 0 is the base B. The linear methods are one linear
combination M = Σ c_i P_i with coefficients c (N,) (`linear_coefficients`):

  relative  M = B + Σ_{i>=1} w_i (T_i − B); the base weight is ignored (3ds Max Morpher, MPEG-4
            AFX, glTF morph targets). With use_base_weight the base weight counts too:
            M = Σ_i w_i T_i = B + Σ_{i>=1} w_i (T_i − B) + (Σ_i w_i − 1) B, so weights summing to
            1 give the weighted average.
  weighted  M = Σ w_i T_i / Σ w_i (refused when Σ w = 0).
  average   M = Σ T_i / N; weights ignored.

`rigid` blends each face's deformation gradient relative to the base instead: the rotation by
its logarithm, the stretch linearly, with the coefficients of `relative`; then positions are
rebuilt by one prefactored sparse Poisson solve (`RigidBlender`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree

from ..errors import MultimorphError
from ..mesh.measure import cross

METHODS = ("relative", "weighted", "average", "rigid")


def _weights(weights, N) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (N,):
        raise MultimorphError(f"weights: {w.size} given for {N} shapes; give one weight per shape")
    if not np.isfinite(w).all():
        raise MultimorphError("weights: a weight is NaN or infinite")
    return w


def linear_coefficients(weights, method="relative", use_base_weight=False) -> np.ndarray:
    """Coefficients c (N,) with M = Σ c_i P_i for weights (N,) under `method` (see the module
    docstring). `rigid` uses the coefficients of `relative` for its rotations and stretches."""
    w = np.asarray(weights, dtype=np.float64).ravel()
    w = _weights(w, len(w))
    if method not in METHODS:
        raise MultimorphError(f"method '{method}': unknown; use one of {', '.join(METHODS)}")
    N = len(w)
    if N == 0:
        raise MultimorphError("weights: there are no shapes to blend")
    if method == "average":
        return np.full(N, 1.0 / N)
    if method == "weighted":
        total = w.sum()
        if not abs(total) > 1e-12 * max(1.0, float(np.abs(w).max())):
            raise MultimorphError(
                "weights: they sum to 0, so the weighted blend Σ w_i T_i / Σ w_i is undefined; give at least one weight > 0"
            )
        return w / total
    c = w.copy()
    if not use_base_weight:
        c[0] = 1.0 - w[1:].sum()
    return c


def _combine(c, A, out=None) -> np.ndarray:
    """Σ c_i A[i] for a stack A (N, ...) and c (N,), skipping zero coefficients, in one output
    buffer (no BLAS: these are small and BLAS threads only contend)."""
    nz = np.flatnonzero(c)
    if out is None:
        out = np.empty(A.shape[1:])
    if len(nz) == 0:
        out[...] = 0.0
        return out
    np.multiply(A[nz[0]], c[nz[0]], out=out)
    tmp = np.empty_like(out) if len(nz) > 1 else None
    for i in nz[1:]:
        np.multiply(A[i], c[i], out=tmp)
        out += tmp
    return out


_BLOCK = 16384  # columns per block of the (N, 3n) product: N x 128 KiB stays in cache


def blend_linear(P, c, out=None) -> np.ndarray:
    """M = Σ c_i P_i, (n, 3), for positions P (N, n, 3) and coefficients c (N,): one pass over P.
    `out` (n, 3), C-contiguous float64, receives the result if given."""
    P = np.asarray(P)
    N, n = P.shape[:2]
    flat = P.reshape(N, n * 3)
    c = np.ascontiguousarray(c, dtype=np.float64)
    if out is None:
        out = np.empty((n, 3))
    if 3 * np.count_nonzero(c) <= N:
        # few shapes take part (a face rig with one slider up): touch only those
        return _combine(c, P, out=out)
    o = out.reshape(n * 3)
    # a product per block of columns: each block is small enough that BLAS runs it on one
    # thread (threads only contend on a bandwidth-bound pass) and stays in cache
    for s in range(0, n * 3, _BLOCK):
        np.matmul(c, flat[:, s : s + _BLOCK], out=o[s : s + _BLOCK])
    return out


def describe(weights, method="relative", use_base_weight=False, names=None) -> dict:
    """JSON-ready account of a blend: the weights given and the coefficients of each shape."""
    w = np.asarray(weights, dtype=np.float64).ravel()
    c = linear_coefficients(w, method, use_base_weight)
    names = [str(x) for x in names] if names is not None else [str(i) for i in range(len(w))]
    info = {
        "method": method,
        "use_base_weight": bool(use_base_weight),
        "base": names[0],
        "shapes": names,
        "weights": [float(x) for x in w],
        "coefficients": [float(x) for x in c],
    }
    if method == "rigid":
        info["combination"] = "rotation logarithms, stretches and piece centroids are combined with the coefficients"
    else:
        info["combination"] = "the blend is Σ coefficient_i × shape_i"
    return info


# --------------------------------------------------------------------------- rotations


def _quaternions(R) -> np.ndarray:
    """Unit quaternions (k, 4) as (w, x, y, z) of rotation matrices R (k, 3, 3), w >= 0
    (Shepperd's method: the largest of the four candidates is divided by, never a small one)."""
    k = len(R)
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    cand = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    big = np.argmax(cand, axis=1)
    q = np.empty((k, 4))
    d21, d02, d10 = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    s01, s02, s12 = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    for case in range(4):
        i = big == case
        if not i.any():
            continue
        if case == 0:
            r = np.sqrt(np.maximum(1.0 + tr[i], 0.0))
            q[i] = np.stack([0.5 * r, 0.5 * d21[i] / r, 0.5 * d02[i] / r, 0.5 * d10[i] / r], axis=1)
        elif case == 1:
            r = np.sqrt(np.maximum(1.0 + R[i, 0, 0] - R[i, 1, 1] - R[i, 2, 2], 0.0))
            q[i] = np.stack([0.5 * d21[i] / r, 0.5 * r, 0.5 * s01[i] / r, 0.5 * s02[i] / r], axis=1)
        elif case == 2:
            r = np.sqrt(np.maximum(1.0 - R[i, 0, 0] + R[i, 1, 1] - R[i, 2, 2], 0.0))
            q[i] = np.stack([0.5 * d02[i] / r, 0.5 * s01[i] / r, 0.5 * r, 0.5 * s12[i] / r], axis=1)
        else:
            r = np.sqrt(np.maximum(1.0 - R[i, 0, 0] - R[i, 1, 1] + R[i, 2, 2], 0.0))
            q[i] = np.stack([0.5 * d10[i] / r, 0.5 * s02[i] / r, 0.5 * s12[i] / r, 0.5 * r], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q


def quaternion_log(q) -> np.ndarray:
    """Rotation vectors (k, 3) θ·axis of unit quaternions (k, 4) (w, x, y, z). θ = 2 atan2(|v|, w)
    lies in [0, 2π]: a quaternion with w < 0 gives the turn past 180° the other sign stands for."""
    w, v = q[:, 0], q[:, 1:]
    s = np.linalg.norm(v, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # θ/s -> 2/w as s -> 0 (w -> ±1); at w = -1 exactly the axis is undefined: a full turn, 0
        f = np.where(s > 1e-12, 2.0 * np.arctan2(s, w) / s, np.where(w > 0, 2.0 / w, 0.0))
    return f[:, None] * v


def _half_turn(w):
    """The unit quaternion (q_w (k,), u (3, k)) of rotation vectors w (3, k): (cos θ/2, sin(θ/2)/θ · w)."""
    theta = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    h = np.sinc(theta * (0.5 / np.pi))  # 2 sin(θ/2) / θ, smooth at 0
    h *= 0.5
    return np.cos(0.5 * theta), w * h


def _apply(qw, u, v) -> np.ndarray:
    """Rotate v (3, k) by the quaternions (qw, u): v' = v + q_w t + u x t with t = 2 u x v."""
    t0 = u[1] * v[2] - u[2] * v[1]
    t1 = u[2] * v[0] - u[0] * v[2]
    t2 = u[0] * v[1] - u[1] * v[0]
    t0 *= 2.0
    t1 *= 2.0
    t2 *= 2.0
    out = np.empty_like(v)
    out[0] = v[0] + qw * t0 + (u[1] * t2 - u[2] * t1)
    out[1] = v[1] + qw * t1 + (u[2] * t0 - u[0] * t2)
    out[2] = v[2] + qw * t2 + (u[0] * t1 - u[1] * t0)
    return out


def _rotate_soa(w, v) -> np.ndarray:
    """Rotate vectors v (3, k) by rotation vectors w (3, k), components in rows (fast layout)."""
    qw, u = _half_turn(w)
    return _apply(qw, u, v)


def rotate(omega, v) -> np.ndarray:
    """Rotate vectors v (k, 3) by rotation vectors omega (k, 3) (θ·axis; stable at θ -> 0)."""
    omega = np.asarray(omega, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    return _rotate_soa(omega.T, v.T).T


def rotation_matrices(omega) -> np.ndarray:
    """Rotation matrices (k, 3, 3) of rotation vectors (k, 3)."""
    k = len(omega)
    out = np.empty((k, 3, 3))
    for j in range(3):
        e = np.zeros((k, 3))
        e[:, j] = 1.0
        out[:, :, j] = rotate(omega, e)
    return out


# --------------------------------------------------------------------------- per-face frames


def _norm(X) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", X, X))


def _any_perpendicular(t):
    """A unit vector (k, 3) perpendicular to each unit vector t (k, 3)."""
    axis = np.zeros_like(t)
    axis[np.arange(len(t)), np.argmin(np.abs(t), axis=1)] = 1.0
    p = cross(t, axis)
    return p / _norm(p)[:, None]


def _frames(V, F, ref_t1=None, ref_n=None):
    """Orthonormal frame per face: t1 along edge 0->1, n the unit normal, t2 = n x t1; each (m, 3).
    A degenerate face takes what it has (its other edge, else ref_t1 or x) and the reference
    normal (ref_n, else any) made perpendicular to t1. Also returns the edges e1 = v1 − v0,
    e2 = v2 − v0 and |e1 x e2| (m,)."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    cr = cross(e1, e2)
    l1, lc = _norm(e1), _norm(cr)
    with np.errstate(invalid="ignore", divide="ignore"):
        t1 = e1 / l1[:, None]
        n = cr / lc[:, None]
    bad = ~(lc > 0) | ~(l1 > 0)
    if bad.any():
        # rare: fix the few degenerate faces one way or another, so that nothing is NaN
        i = np.flatnonzero(bad)
        t = np.where((l1[i] > 0)[:, None], t1[i], 0.0)
        l2 = _norm(e2[i])
        alt = np.divide(e2[i], l2[:, None], out=np.zeros((len(i), 3)), where=(l2 > 0)[:, None])
        base = np.tile([1.0, 0.0, 0.0], (len(i), 1)) if ref_t1 is None else ref_t1[i]
        t = np.where((l1[i] > 0)[:, None], t, np.where((l2 > 0)[:, None], alt, base))
        nn = np.where((lc[i] > 0)[:, None], n[i], 0.0)
        cand = _any_perpendicular(t) if ref_n is None else ref_n[i] - np.einsum("ij,ij->i", ref_n[i], t)[:, None] * t
        lcand = _norm(cand)
        cand = np.where((lcand > 1e-12)[:, None], cand / np.maximum(lcand, 1e-300)[:, None], _any_perpendicular(t))
        t1[i] = t
        n[i] = np.where((lc[i] > 0)[:, None], nn, cand)
    t2 = cross(n, t1)
    return t1, t2, n, e1, e2, lc


# --------------------------------------------------------------------------- the Poisson solver


class _Factor:
    """A prefactored symmetric positive definite sparse matrix: cholespy (CHOLMOD) when
    installed, else scipy's SuperLU."""

    def __init__(self, A: sp.csr_matrix, solver="auto"):
        self.n = A.shape[0]
        self.kind = None
        if solver in ("auto", "cholespy"):
            try:
                import cholespy

                A = A.tocsr()
                A.sort_indices()
                self._f = cholespy.CholeskySolverD(
                    self.n, A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data, cholespy.MatrixType.CSR
                )
                self.kind = "cholespy"
            except ImportError:
                if solver == "cholespy":
                    raise MultimorphError("solver 'cholespy': the package is not installed; pip install cholespy") from None
        if self.kind is None:
            if solver not in ("auto", "cholespy", "splu"):
                raise MultimorphError(f"solver '{solver}': unknown; use auto, cholespy or splu")
            from scipy.sparse.linalg import splu

            self._f = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
            self.kind = "splu"

    def solve(self, b):
        b = np.ascontiguousarray(b, dtype=np.float64)
        if self.kind == "cholespy":
            x = np.empty_like(b)
            self._f.solve(b, x)
            return x
        return self._f.solve(b)


def _dual_pairs(F, good):
    """Pairs (p, 2) of good faces that share an edge (consecutive faces around each edge)."""
    from ..mesh.topology import edge_table

    t = edge_table(F)
    e = t.FE.ravel()[t.order]
    same = e[1:] == e[:-1]
    a, b = t.order[:-1][same] // 3, t.order[1:][same] // 3
    keep = good[a] & good[b] & (a != b)
    return np.stack([a[keep], b[keep]], axis=1)


def _consistent_signs(Q, pairs, m):
    """Flip the signs of quaternions Q (K, m, 4) (K shapes) so that neighbouring faces agree
    (q·q' >= 0): the logarithms then form a continuous field, and a part that turns past 180°
    keeps its angle (200° stays 200° about the same axis instead of jumping to 160° about the
    opposite one). Signs travel along a minimum spanning tree of the face graph weighted by how
    much neighbours' rotations differ, so an erratic face cannot mislead its neighbours; each
    connected piece starts from its least rotated face, whose quaternion keeps w >= 0."""
    if len(Q) == 0 or m == 0:
        return Q
    a, b = pairs[:, 0], pairs[:, 1]
    if len(a):
        dots = np.abs(np.einsum("kpi,kpi->kp", Q[:, a], Q[:, b]))
        cost = (1.0 - dots).sum(axis=0) + 1e-9  # a zero weight would read as "no edge"
        T = minimum_spanning_tree(sp.coo_matrix((cost, (a, b)), shape=(m, m))).tocoo()
        ta, tb = T.row.astype(np.int64), T.col.astype(np.int64)
    else:
        ta = tb = np.zeros(0, dtype=np.int64)
    forest = sp.coo_matrix((np.ones(len(ta)), (ta, tb)), shape=(m, m))
    _, piece = connected_components(forest, directed=False)
    # the seed of each piece: its face nearest the identity over all shapes
    closeness = np.abs(Q[:, :, 0]).sum(axis=0)
    order = np.lexsort((-closeness, piece))
    first = np.ones(m, dtype=bool)
    first[1:] = piece[order[1:]] != piece[order[:-1]]
    seed_of_piece = np.empty(piece.max() + 1, dtype=np.int64)
    seed_of_piece[piece[order[first]]] = order[first]
    seed = seed_of_piece[piece]
    out = Q.copy()
    for k in range(len(Q)):
        q = Q[k]
        agree = np.einsum("pi,pi->p", q[ta], q[tb]) >= 0
        # double cover: node f (sign kept) and f + m (sign flipped); a tree edge joins equal
        # signs where the neighbours agree and opposite signs where they do not
        rows = np.concatenate([ta, ta + m])
        cols = np.concatenate([np.where(agree, tb, tb + m), np.where(agree, tb + m, tb)])
        g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * m, 2 * m))
        _, label = connected_components(g, directed=False)
        s0 = np.where(q[seed, 0] >= 0, seed, seed + m)  # the seed's own sign class, w >= 0
        keep = label[:m] == label[s0]
        out[k, ~keep] *= -1.0
    return out


class RigidBlender:
    """Prefactored state of the `rigid` method for shapes P (N, n, 3) sharing faces F (m, 3).

    Per face f and shape i the deformation gradient from the base P[0] is split (polar
    decomposition, in the face's plane) into a rotation R_fi and a symmetric stretch S_fi. A blend
    with coefficients c (N,) (those of `relative`) takes R_f = exp(Σ c_i log R_fi), with the
    logarithms made continuous over the surface at set-up so that turns past 180° do not pop
    (a part may turn up to a full turn relative to the base; beyond 360° the logarithm has no
    continuous choice left), and S_f = Σ c_i S_fi. The positions minimizing
    Σ_f area_f |∇x − R_f S_f|² solve L x = div G with L the cotangent Laplacian of the base,
    factored once here, one vertex pinned per connected piece; each piece is then moved so that
    its vertex centroid is the c-weighted centroid of the inputs'. One-hot coefficients give the input back (up to rounding).
    `solver`: "auto" (cholespy when installed, else scipy's SuperLU), "cholespy" or "splu".
    """

    def __init__(self, P, F, solver="auto"):
        P = np.ascontiguousarray(P, dtype=np.float64)
        F = np.ascontiguousarray(F, dtype=np.int64)
        if P.ndim != 3 or P.shape[2] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(P) == 0:
            raise MultimorphError(
                f"rigid blend: positions must be (N, n, 3) and faces (m, 3); got {P.shape} and {F.shape}"
            )
        N, n, _ = P.shape
        m = len(F)
        self.N, self.n, self.m = N, n, m
        self.F = F
        t1, t2, nrm, e1, e2, cr = _frames(P[0], F)
        area = 0.5 * cr
        scale = float(np.median(area)) if m else 0.0
        # faces too thin to define a gradient drop out of the energy (weight 0)
        good = (area > 1e-12 * scale) & (np.einsum("ij,ij->i", e1, e1) > 0)
        self.good = good
        # the base triangle in its own frame: (0, 0), (a, 0), (p, h)
        a_ = np.where(good, np.einsum("ij,ij->i", e1, t1), 1.0)
        p_ = np.einsum("ij,ij->i", e2, t1)
        h_ = np.where(good, np.einsum("ij,ij->i", e2, t2), 1.0)
        # hat function gradients in frame coordinates, ∇φ_j = J(p_{j+2} − p_{j+1}) / 2A, (m, 3)
        X = np.stack([np.zeros(m), a_, p_], axis=1)
        Y = np.stack([np.zeros(m), np.zeros(m), h_], axis=1)
        twoA = a_ * h_
        gx = (Y[:, [1, 2, 0]] - Y[:, [2, 0, 1]]) / twoA[:, None]
        gy = (X[:, [2, 0, 1]] - X[:, [1, 2, 0]]) / twoA[:, None]
        w_area = np.where(good, area, 0.0)
        # inverse of the base edge matrix [[a, p], [0, h]]
        i00, i01, i11 = 1.0 / a_, -p_ / (a_ * h_), 1.0 / h_

        omega = np.zeros((N, 3, m))
        S2 = np.empty((N, 3, m))
        S2[0] = np.array([1.0, 0.0, 1.0])[:, None]
        Qs = []
        for i in range(1, N):
            u1, u2, un, f1, f2, _ = _frames(P[i], F, ref_t1=t1, ref_n=nrm)
            E00, E01 = np.einsum("ij,ij->i", f1, u1), np.einsum("ij,ij->i", f2, u1)
            E10, E11 = np.einsum("ij,ij->i", f1, u2), np.einsum("ij,ij->i", f2, u2)
            # in-plane deformation gradient M = E · inv: base frame coordinates -> shape frame
            M00, M01 = E00 * i00, E00 * i01 + E01 * i11
            M10, M11 = E10 * i00, E10 * i01 + E11 * i11
            phi = np.arctan2(M10 - M01, M00 + M11)
            c, s = np.cos(phi), np.sin(phi)
            # S = R(φ)ᵀ M is symmetric for this φ (the 2D polar decomposition)
            S2[i, 0] = c * M00 + s * M10
            S2[i, 1] = 0.5 * ((c * M01 + s * M11) + (c * M10 - s * M00))
            S2[i, 2] = -s * M01 + c * M11
            # R = [u1 u2 un] (R(φ) ⊕ 1) [t1 t2 n]ᵀ
            c1 = c[:, None] * u1 + s[:, None] * u2
            c2 = c[:, None] * u2 - s[:, None] * u1
            R = c1[:, :, None] * t1[:, None, :] + c2[:, :, None] * t2[:, None, :] + un[:, :, None] * nrm[:, None, :]
            Qs.append(_quaternions(R))
        S2[:, :, ~good] = np.array([1.0, 0.0, 1.0])[:, None]
        if N > 1:
            Q = np.stack(Qs)
            Q[:, ~good] = [1.0, 0.0, 0.0, 0.0]
            Q = _consistent_signs(Q, _dual_pairs(F, good), m)
            for i in range(1, N):
                omega[i] = quaternion_log(Q[i - 1]).T
        self._omega = omega
        self._S2 = S2
        self._t1, self._t2 = np.ascontiguousarray(t1.T), np.ascontiguousarray(t2.T)

        # L = Σ_f A_f ∇φ_j·∇φ_k from the same gradients as the right-hand side
        # pieces: vertices joined by good faces; a vertex of no good face is a piece of its own
        Fg = F[good]
        adj = sp.coo_matrix((np.ones(3 * len(Fg)), (Fg.ravel(), Fg[:, [1, 2, 0]].ravel())), shape=(n, n))
        npieces, label = connected_components(adj, directed=False)
        self.pieces, self._label = int(npieces), label
        _, pin = np.unique(label, return_index=True)
        free = np.ones(n, dtype=bool)
        free[pin] = False
        self._free = np.flatnonzero(free)
        nf = len(self._free)
        slot = np.full(n, -1, dtype=np.int64)  # row of each vertex in the reduced system
        slot[self._free] = np.arange(nf)
        # L = Σ_f A_f ∇φ_j·∇φ_k from the same gradients as the right-hand side, built directly
        # on the free vertices (the pinned ones are known)
        K = (gx[:, :, None] * gx[:, None, :] + gy[:, :, None] * gy[:, None, :]) * w_area[:, None, None]
        rows = slot[np.repeat(F, 3, axis=1).ravel()]
        cols = slot[np.tile(F, (1, 3)).ravel()]
        keep = (rows >= 0) & (cols >= 0)
        L = sp.csr_matrix((K.ravel()[keep], (rows[keep], cols[keep])), shape=(nf, nf))
        self._factor = _Factor(L, solver) if nf else None
        self.solver = self._factor.kind if self._factor else "none"
        # right-hand side of the free vertices = [Gx Gy] @ [a; b], with a, b (m, 3) per face
        # (a = R Fr S e_x, b = R Fr S e_y) and G the area-weighted gradients scattered to vertices
        fidx = np.repeat(np.arange(m), 3)
        r = slot[F.ravel()]
        keep = r >= 0
        self._G = sp.csr_matrix(
            (
                np.concatenate([(gx * w_area[:, None]).ravel()[keep], (gy * w_area[:, None]).ravel()[keep]]),
                (np.concatenate([r[keep], r[keep]]), np.concatenate([fidx[keep], fidx[keep] + m])),
            ),
            shape=(nf, 2 * m),
        )
        counts = np.bincount(label, minlength=npieces).astype(np.float64)
        self._avg = sp.csr_matrix((1.0 / counts[label], (label, np.arange(n))), shape=(npieces, n))
        self._centroids = np.stack([self._avg @ P[i] for i in range(N)])  # (N, pieces, 3)

    def face_rotations(self, c) -> np.ndarray:
        """Blended rotation vectors (m, 3) of every face for coefficients c (N,)."""
        c = _weights(c, self.N)
        return _combine(c, self._omega).T

    def blend(self, c) -> np.ndarray:
        """Blended positions V (n, 3) for coefficients c (N,) (see `linear_coefficients`)."""
        c = _weights(c, self.N)
        N, m = self.N, self.m
        omega = _combine(c, self._omega)
        # the base's stretch is the identity: its coefficient enters through S2[0] = I
        S = _combine(c, self._S2)
        qw, u = _half_turn(omega)
        r1 = _apply(qw, u, self._t1)
        r2 = _apply(qw, u, self._t2)
        AB = np.empty((3, 2 * m))  # columns: a = R Fr S e_x per face, then b = R Fr S e_y
        a, b = AB[:, :m], AB[:, m:]
        np.multiply(S[0], r1, out=a)
        a += S[1] * r2
        np.multiply(S[1], r1, out=b)
        b += S[2] * r2
        x = np.zeros((self.n, 3))
        if self._factor is not None:
            rhs = np.empty((len(self._free), 3))
            for k in range(3):
                rhs[:, k] = self._G @ AB[k]
            x[self._free] = self._factor.solve(rhs)
        target = _combine(c, self._centroids)
        x += (target - self._avg @ x)[self._label]
        return x

    __call__ = blend
