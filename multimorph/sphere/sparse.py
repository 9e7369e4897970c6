"""Sparse SPD factorization with a geometric nested-dissection ordering, shared by the sphere maps.

Every map here factors Laplacian-like matrices of a surface mesh, and the factorization is what
their time is spent on. SuperLU's minimum-degree ordering factors the Laplacian of a 50k-vertex
bumpy sphere in ~0.4 s and that of igea.ply (134k vertices) in ~6 s. A nested-dissection ordering
(George 1973) splits the mesh by a plane through the centroid of each part, normal to its axis of
largest variance, numbers the two halves first and the separating vertices last, and recurses; told
to keep that order, SuperLU factors the same matrices in ~0.2 s and ~0.8 s (plus ~0.07 s and
~0.5 s for the ordering). The ordering is computed once per mesh from its vertex positions and
reused for every submatrix (a subset of a nested-dissection order is one of the induced subgraph).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

# below this many unknowns minimum degree is as fast (and far better on long thin meshes such as
# hammer.obj, 30k vertices: half the fill) and needs no ordering pass
ND_MIN_SIZE = 40_000
# parts of at most this many vertices are not split further
ND_LEAF = 8


def nested_dissection(X, F, leaf: int = ND_LEAF) -> np.ndarray:
    """Nested-dissection order (n,) of the vertices of a mesh: X (n, 3) positions, F (m, 3) faces.

    Each level splits every part larger than `leaf` by the plane through its centroid normal to its
    axis of largest variance; the vertices of the smaller side of the cut (those with a neighbour
    across it) form the separator, numbered after both halves. Keys of base-3 digits (0 left,
    1 right, 2 separator), padded with 0s once a vertex stops, sort into that order."""
    X = np.asarray(X, dtype=np.float64)
    n = len(X)
    ei = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    ej = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    # each edge once (a closed mesh has every edge in both directions)
    once = ei < ej
    ei, ej = ei[once], ej[once]
    group = np.zeros(n, dtype=np.int64)
    key = np.zeros(n, dtype=np.int64)
    side = np.full(n, -1, dtype=np.int64)
    # a part halves per level; 3^depth stays far below 2^63 for any mesh that fits in memory
    depth = int(np.ceil(np.log2(max(n / leaf, 1.0)))) + 2
    idx = np.arange(n)
    for level in range(depth):
        if len(idx) == 0:
            key *= 3 ** (depth - level)
            break
        key *= 3
        g = group[idx]
        ng = int(g.max()) + 1
        x = X[idx]
        cnt = np.bincount(g, minlength=ng).astype(np.float64)
        mean = np.stack([np.bincount(g, x[:, k], ng) for k in range(3)], axis=1) / np.maximum(cnt, 1.0)[:, None]
        dx = x - mean[g]
        var = np.stack([np.bincount(g, dx[:, k] ** 2, ng) for k in range(3)], axis=1)
        axis = np.argmax(var, axis=1)
        split = cnt[g] > leaf
        side[:] = -1
        side[idx] = np.where(split, dx[np.arange(len(idx)), axis[g]] > 0.0, -1)
        se, sj = side[ei], side[ej]
        live = (se >= 0) & (sj >= 0) & (group[ei] == group[ej])
        # edges between frozen vertices or across parts never matter again
        ei, ej, se = ei[live], ej[live], se[live]
        cut = se != sj[live]
        on_left = np.zeros(n, dtype=bool)
        on_left[np.where(se == 0, ei, ej)[cut]] = True
        on_right = np.zeros(n, dtype=bool)
        on_right[np.where(se == 0, ej, ei)[cut]] = True
        # the smaller of the two one-sided separators of each part
        use_right = np.bincount(group[on_right], minlength=ng) < np.bincount(group[on_left], minlength=ng)
        sep = np.where(use_right[np.minimum(group, ng - 1)], on_right, on_left)
        s = side[idx]
        ss = sep[idx]
        key[idx] += np.where(s < 0, 0, np.where(ss, 2, s))
        group[idx] = 2 * g + (s == 1)
        idx = idx[~ss & (s >= 0)]
    return np.argsort(key, kind="stable")


def restrict(order, I, n) -> np.ndarray:
    """The order (k,) of the unknowns I (k,) (indices into 0..n-1) induced by a vertex order (n,):
    positions into I."""
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    return np.argsort(rank[I], kind="stable")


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
