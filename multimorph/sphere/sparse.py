"""Sparse SPD factorization with a geometric nested-dissection ordering, shared by the sphere maps.

Every map here factors Laplacian-like matrices of a surface mesh, and the factorization is what
their time is spent on. SuperLU's minimum-degree ordering factors the Laplacian of a 50k-vertex
bumpy sphere in ~0.4 s and that of igea.ply (134k vertices) in ~6 s. A nested-dissection ordering
(George 1973) splits the mesh by a plane through the centroid of each part, normal to its axis of
largest variance, numbers the two halves first and the separating vertices last, and recurses; told
to keep that order, SuperLU factors the same matrices in ~0.2 s and ~0.8 s (plus ~0.07 s and
~0.5 s for the ordering). The ordering is computed once per mesh from its vertex positions and
reused for every submatrix (a subset of a nested-dissection order is one of the induced subgraph).
Below ND_MIN_SIZE unknowns an LDL^T factor (`LDL`: QDLDL, in its own approximate-minimum-degree
order) is faster still (`bench/embed.py --factors`): half the armadillo split 4:1 (29k unknowns)
in 0.06 s, against 0.10-0.13 s for SuperLU and 0.18 s for cholespy's CHOLMOD, whose supernodes run
on the reference BLAS it ships with; above it QDLDL falls behind (half of igea, 67k unknowns:
0.40 s, SuperLU in nested dissection 0.34 s; 327k unknowns: 5.7 s and 3.5 s).
"""

from __future__ import annotations

import numpy as np
import qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as spla

# below this many unknowns minimum degree is as fast (and far better on long thin meshes such as
# hammer.obj, 30k vertices: half the fill) and needs no ordering pass
ND_MIN_SIZE = 40_000
# parts of at most this many vertices are not split further
ND_LEAF = 8


def _distinct(v, owner) -> np.ndarray:
    """The distinct values of v (k,) (vertex indices), each once; owner (n,) is scratch space.
    Whichever position's write wins for a repeated value, exactly one position reads itself back."""
    at = np.arange(len(v))
    owner[v] = at
    return v[owner[v] == at]


def nested_dissection(X, F, leaf: int = ND_LEAF) -> np.ndarray:
    """Nested-dissection order (n,) of the vertices of a mesh: X (n, 3) positions, F (m, 3) faces.

    Each level splits every part larger than `leaf` by the plane through its centroid normal to its
    axis of largest variance; the vertices of the smaller side of the cut (those with a neighbour
    across it) form the separator, numbered after both halves. Keys of base-3 digits (0 left,
    1 right, 2 separator), padded with 0s once a vertex stops, sort into that order. The arrays of
    a level hold only the vertices still being split and the edges inside their parts."""
    X = np.asarray(X, dtype=np.float64)
    n = len(X)
    # each edge once (a closed mesh has every edge in both directions), (2, e)
    E = np.stack([F.ravel(), np.roll(F, -1, axis=1).ravel()])
    E = np.compress(E[0] < E[1], E, axis=1)
    # a part halves per level; 3^depth stays far below 2^63 for any mesh that fits in memory
    depth = int(np.ceil(np.log2(max(n / leaf, 1.0)))) + 2
    key = np.zeros(n, dtype=np.int64)
    group = np.zeros(n, dtype=np.int64)
    # per vertex: the side of its part's cut (0, 1), 2 on the separator, -1 when not being split
    side = np.full(n, -1, dtype=np.int8)
    # the vertices being split: rows vertex, part, key so far; and their positions (3, k)
    state = np.stack([np.arange(n), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)])
    x = np.ascontiguousarray(X.T)
    owner = np.empty(n, dtype=np.int64)
    for level in range(depth):
        idx, g, k = state
        if len(idx) == 0:
            break
        ng = int(g.max()) + 1
        cnt = np.bincount(g, minlength=ng).astype(np.float64)
        mean = np.stack([np.bincount(g, x[c], ng) for c in range(3)]) / np.maximum(cnt, 1.0)
        # np.take and np.compress: several times faster than fancy indexing of 2-d arrays
        dx = x - np.take(mean, g, axis=1)
        dx2 = dx * dx
        var = np.stack([np.bincount(g, dx2[c], ng) for c in range(3)], axis=1)
        along = np.take(dx.ravel(), np.take(np.argmax(var, axis=1), g) * len(g) + np.arange(len(g)))
        side[idx] = np.where(np.take(cnt, g) > leaf, along > 0.0, -1)
        se, sj = np.take(side, E)
        live = (se >= 0) & (sj >= 0)
        cut = live & (se != sj)
        ic = np.flatnonzero(cut)
        (ce, cj), cs = np.take(E, ic, axis=1), np.take(se, ic)
        left = _distinct(np.where(cs == 0, ce, cj), owner)
        right = _distinct(np.where(cs == 0, cj, ce), owner)
        # edges across a cut or out of a part that is not split never matter again
        E = np.compress(live & ~cut, E, axis=1)
        # the smaller of the two one-sided separators of each part
        gl, gr = group[left], group[right]
        use_right = np.bincount(gr, minlength=ng) < np.bincount(gl, minlength=ng)
        side[left[~use_right[gl]]] = 2
        side[right[use_right[gr]]] = 2
        d = side[idx]
        side[idx] = -1
        # next digit and part, in place in state (only the rows kept below matter)
        k *= 3
        k += np.maximum(d, 0)
        g *= 2
        g += d
        stay = d == 0
        stay |= d == 1
        done = ~stay
        key[idx[done]] = k[done] * 3 ** (depth - 1 - level)
        state = np.compress(stay, state, axis=1)
        x = np.compress(stay, x, axis=1)
        group[state[0]] = state[1]
    key[state[0]] = state[2]
    return np.argsort(key, kind="stable")


def restrict(order, I, n) -> np.ndarray:
    """The order (k,) of the unknowns I (k,) (indices into 0..n-1) induced by a vertex order (n,):
    positions into I."""
    pos = np.full(n, -1, dtype=np.int64)
    pos[I] = np.arange(len(I))
    sub = pos[order]
    return sub[sub >= 0]


class Factor:
    """LU factor of a sparse symmetric positive definite matrix A (k, k) without pivoting, in the
    given order (k,) of its unknowns (e.g. `restrict(nested_dissection(...), I, n)`), or SuperLU's
    minimum degree if none is given or A is small. solve(B) for B (k,) or (k, r)."""

    def __init__(self, A, order=None):
        A = sp.csc_matrix(A)
        self.k = A.shape[0]
        if order is not None and self.k >= ND_MIN_SIZE:
            self.perm = np.asarray(order, dtype=np.int64)
            self._lu = spla.splu(A[self.perm][:, self.perm].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                                 options={"SymmetricMode": True})
        else:
            self.perm = None
            self._lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                 options={"SymmetricMode": True})

    def solve(self, B):
        B = np.asarray(B, dtype=np.float64)
        if self.perm is None:
            return self._lu.solve(B)
        X = np.empty_like(B)
        X[self.perm] = self._lu.solve(np.ascontiguousarray(B[self.perm]))
        return X

    __call__ = solve


class LDL:
    """LDL^T factor (QDLDL, without pivoting) of a sparse symmetric positive definite matrix A (k, k)
    of fewer than about ND_MIN_SIZE unknowns. solve(B) for B (k,) or (k, r). Raises RuntimeError
    where a pivot is zero."""

    def __init__(self, A):
        self.k = A.shape[0]
        U = sp.triu(A, format="csc")
        self._pattern = (U.indptr, U.indices)
        self._ldl = qdldl.Solver(U, upper=True)

    def refactor(self, A) -> bool:
        """Factor A (k, k) in place of the matrix given, reusing its ordering and symbolic analysis
        (about 70 % of the time of a new factor), if A has the same nonzero pattern; returns
        whether it did (else the factor is unchanged)."""
        U = sp.triu(A, format="csc")
        if not (np.array_equal(U.indptr, self._pattern[0]) and np.array_equal(U.indices, self._pattern[1])):
            return False
        self._ldl.update(U, upper=True)
        return True

    def solve(self, B):
        B = np.asarray(B, dtype=np.float64)
        if B.ndim == 1:
            return self._ldl.solve(B)
        X = np.empty_like(B)
        for j in range(B.shape[1]):  # QDLDL solves one right-hand side at a time
            X[:, j] = self._ldl.solve(np.ascontiguousarray(B[:, j]))
        return X

    __call__ = solve
