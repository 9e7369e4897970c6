"""Normals of a triangle mesh: face normals and crease-angle corner normals, and the two ways
files store them.

Crease-angle normals are smooth where the surface is smooth and sharp across creases: each face
corner averages the normals of the faces around its vertex that lie within the crease angle of
its own face's normal (default 30°), so a corner never borrows a normal from across a sharp edge.
The average is weighted by the corner angle of each face at the vertex, which makes it
independent of how a flat or smooth region happens to be cut into triangles. `corner_normals`
computes them for one mesh; `CreaseNormals` gives the same for many positions of one
connectivity (animation frames, morph targets), with what depends on the faces found once.

Per-corner normals (m, 3, 3) are what a renderer needs. Files store them in one of two ways:
- indexed (OBJ `vn` lines with `f v//vn`, VRML normalIndex): `indexed_normals` gives the
  distinct normals and one index per corner; the vertices stay as they are;
- per vertex (PLY nx ny nz, glTF NORMAL): `split_vertices` duplicates each vertex once per
  distinct normal around it, so that every vertex carries one normal.
"""

from __future__ import annotations

import numpy as np

from ..errors import MultimorphError
from .measure import corner_angles, face_cross, face_normals

__all__ = ["WEIGHTINGS", "CreaseNormals", "corner_normals", "face_normals", "indexed_normals", "split_vertices"]

WEIGHTINGS = ("angle", "area", "uniform")

# at most this many (corner, corner) pairs are formed at once (vertices of one valence d are
# handled together, d² pairs each)
_PAIRS_PER_CHUNK = 1 << 22


def check_crease(crease) -> float:
    """The crease angle in degrees as a float; MultimorphError unless a number from 0 to 180."""
    try:
        crease = float(crease)
    except (TypeError, ValueError):
        raise MultimorphError(f"crease angle {crease!r}: not a number of degrees") from None
    if not 0.0 <= crease <= 180.0:
        raise MultimorphError(f"crease angle {crease:g}°: give an angle from 0 to 180 degrees")
    return crease


def corner_normals(V, F, crease=30.0, weighting="angle") -> np.ndarray:
    """Unit normals (m, 3, 3) at the corners of faces F (m, 3) of V (n, 3): normal [f, k] belongs
    to corner k of face f. Each is the `weighting`-weighted ("angle", "area" or "uniform") mean of
    the normals of the faces at that vertex within `crease` degrees of face f's normal. A corner
    of a zero-area face gets the mean over all its vertex's faces; one with nothing to average
    gets a zero vector."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    crease = check_crease(crease)
    if weighting not in WEIGHTINGS:
        raise MultimorphError(f"normal weighting '{weighting}': unknown; use one of {', '.join(WEIGHTINGS)}")
    m = len(F)
    cross = face_cross(V, F)
    length = np.linalg.norm(cross, axis=1)
    flat = length > 0
    Nf = np.divide(cross, length[:, None], out=np.zeros_like(cross), where=flat[:, None])
    if weighting == "angle":
        W = corner_angles(V, F)
    elif weighting == "area":
        W = np.repeat(0.5 * length[:, None], 3, axis=1)
    else:
        W = np.ones((m, 3))
    W = W.ravel()
    W[~np.repeat(flat, 3)] = 0.0  # a degenerate face has no normal to give
    # within the crease angle <=> n_f·n_g >= cos(crease); the slack keeps coplanar faces, whose
    # normals differ in the last bit, together even at crease = 0
    cos_c = np.cos(np.radians(crease)) - 1e-12

    # corners sorted by vertex: the corners of vertex v are sorted[start[v]:start[v] + deg[v]]
    vert = F.ravel()
    order = np.argsort(vert, kind="stable")
    n = int(vert.max()) + 1 if len(vert) else 0
    deg = np.bincount(vert, minlength=n)
    start = np.concatenate([[0], np.cumsum(deg)[:-1]])
    sface = order // 3
    sN = Nf[sface]  # (3m, 3) face normal of each sorted corner
    sW = W[order]
    sflat = flat[sface]
    acc = np.zeros((3 * m, 3))
    # vertices of one valence d at a time: their fans are (k, d) blocks, the crease test a
    # (k, d, d) mask and the sums one batched product
    by_deg = np.argsort(deg, kind="stable")
    bounds = np.searchsorted(deg[by_deg], np.arange(deg.max() + 2 if n else 1))
    for d in range(1, len(bounds) - 1):
        group = by_deg[bounds[d] : bounds[d + 1]]
        step = max(1, _PAIRS_PER_CHUNK // (d * d))
        for g0 in range(0, len(group), step):
            idx = start[group[g0 : g0 + step], None] + np.arange(d)  # (k, d) sorted corners
            Nb = sN[idx]
            mask = np.matmul(Nb, Nb.transpose(0, 2, 1)) >= cos_c
            mask |= ~sflat[idx][:, :, None]  # a degenerate face's corner takes every face
            acc[idx] = np.matmul(mask * sW[idx][:, None, :], Nb)
    out = np.empty_like(acc)
    out[order] = acc
    length = np.linalg.norm(out, axis=1)
    out = np.divide(out, length[:, None], out=np.zeros_like(out), where=(length > 0)[:, None])
    return out.reshape(m, 3, 3)


def indexed_normals(normals) -> tuple[np.ndarray, np.ndarray]:
    """Distinct normals and an index per corner, for formats with indexed normals (OBJ `vn`,
    `f v//vn`). normals (m, 3, 3) -> (N_unique (k, 3), FN (m, 3) int64)."""
    C = np.ascontiguousarray(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
    U, inverse = np.unique(C, axis=0, return_inverse=True)
    return U, inverse.reshape(-1, 3).astype(np.int64)


def split_vertices(V, F, normals) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One normal per vertex, for formats that store normals per vertex (PLY nx ny nz, glTF, ...):
    every vertex is duplicated once per distinct corner normal around it. V (n, 3), F (m, 3),
    normals (m, 3, 3) -> (V2 (n2, 3), F2 (m, 3), N2 (n2, 3), source (n2,) original vertex index).
    Corners of one smooth fan share their vertex (normals equal to about 1e-9); vertices no face
    uses are dropped."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    C = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if C.shape[0] != F.size:
        raise MultimorphError(f"normals: {C.shape[0]} corner normals for {len(F)} faces; need (m, 3, 3)")
    # distinct (vertex, normal) pairs; normals are compared on a 1e-9 grid, so that sums that
    # differ in the last bits (the same faces added in another order) still count as one
    key = np.empty((len(C), 4), dtype=np.int64)
    key[:, 0] = F.ravel()
    key[:, 1:] = np.round(C * 1e9).astype(np.int64)
    srt = np.lexsort(key.T[::-1])  # by vertex, then the normal; stable, so ties keep corner order
    ks = key[srt]
    new_group = np.ones(len(ks), dtype=bool)
    new_group[1:] = (ks[1:] != ks[:-1]).any(axis=1)
    group = np.cumsum(new_group) - 1
    first = srt[new_group]  # the first corner of each group
    inverse = np.empty(len(ks), dtype=np.int64)
    inverse[srt] = group
    # keep the original vertex order: new vertices sorted by (source vertex, first corner)
    src = F.ravel()[first]
    rank = np.lexsort((first, src))
    new_of_unique = np.empty(len(first), dtype=np.int64)
    new_of_unique[rank] = np.arange(len(first))
    F2 = new_of_unique[inverse].reshape(-1, 3)
    source = src[rank]
    return V[source], F2, C[first[rank]], source


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenated aranges [starts[i], starts[i] + counts[i]), as one index array."""
    ends = np.cumsum(counts)
    return np.repeat(starts - ends + counts, counts) + np.arange(int(ends[-1]) if len(ends) else 0)


class CreaseNormals:
    """corner_normals (angle-weighted, crease-angle) for one
    connectivity F (m, 3) and many positions V: what depends on F alone is found once here.

    A frame first takes every vertex's angle-weighted normal. Where all faces at a vertex lie
    within half the crease angle of it, any two of them lie within the crease angle, so every
    corner there averages all of them: the vertex normal is the answer. Only at the other
    vertices (creases, sharp or noisy spots) are the faces tested pair by pair, as
    corner_normals does, through one sparse product over their corners. The results agree with
    corner_normals to float32 precision.

    Call with V (n, 3) -> (m, 3, 3) float32."""

    def __init__(self, F: np.ndarray, crease: float = 30.0):
        F = np.ascontiguousarray(F, dtype=np.int64)
        m = len(F)
        self.F, self.m, self.crease = F, m, check_crease(crease)
        self._cos = np.cos(np.radians(self.crease)) - 1e-12  # the slack corner_normals uses
        self._cos_half = np.cos(np.radians(self.crease) / 2) + 1e-9  # rounding never lets a pair through
        self._vert = vert = F.reshape(-1)
        self._order = order = np.argsort(vert, kind="stable")  # corners grouped by vertex
        self._start = start = np.searchsorted(vert[order], np.arange(int(vert.max()) + 2))
        self._deg = deg = np.diff(start)
        self.n = len(deg)
        # pairwise machinery: one row per corner (vertex-grouped order), one entry for every
        # corner (i, j) of the same vertex group (local positions), rows already in order
        sq = deg * deg
        self._entry_start = np.concatenate([[0], np.cumsum(sq)])
        vertex = np.repeat(np.arange(len(deg)), sq)
        d = deg[vertex]
        k = np.arange(int(sq.sum())) - np.repeat(self._entry_start[:-1], sq)
        i, j = k // d, k % d
        first = start[vertex]
        self._indices = order[first + j].astype(np.int32)
        # each unordered pair i < j once: two faces meeting at a vertex are tested once there
        self._pair_start = first_pair = np.concatenate([[0], np.cumsum(deg * (deg - 1) // 2)])
        a, b = np.minimum(i, j), np.maximum(i, j)
        slot = first_pair[vertex] + a * d - a * (a + 1) // 2 + (b - a - 1)
        self._n_pairs = n_pairs = int(first_pair[-1])
        self._pair = np.where(i == j, n_pairs, slot).astype(np.intp)  # n_pairs: an always-true slot
        upper = i < j
        self._fa = np.empty(n_pairs, dtype=np.intp)
        self._fb = np.empty(n_pairs, dtype=np.intp)
        self._fa[slot[upper]] = order[(first + i)[upper]] // 3
        self._fb[slot[upper]] = order[(first + j)[upper]] // 3
        self._own = (order[first + i] // 3).astype(np.intp)  # the face of each entry's row corner
        import scipy.sparse as sp

        # (n x 3m) sums corner values into their vertices (one sparse product, not 3 bincounts)
        self._gather_t = sp.csr_matrix(
            (np.ones(3 * m), order.astype(np.int32), start.astype(np.int32)), shape=(self.n, 3 * m)
        )

    def __call__(self, V: np.ndarray) -> np.ndarray:
        """(m, 3, 3) float32 corner normals of positions V (n, 3)."""
        Vt = np.ascontiguousarray(np.asarray(V, dtype=np.float64).T)  # components apart: (3, n)
        p0, p1, p2 = (np.take(Vt, self.F[:, k], axis=1) for k in range(3))  # (3, m) each
        e0, e1, e2 = p1 - p0, p2 - p1, p0 - p2
        # the face's cross product e2 x e0 (= (p1 - p0) x (p2 - p0)), its length, its unit normal
        c = np.stack([e2[1] * e0[2] - e2[2] * e0[1], e2[2] * e0[0] - e2[0] * e0[2], e2[0] * e0[1] - e2[1] * e0[0]])
        length = np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        ok = length > 0
        N = c / np.where(ok, length, 1.0)

        def dot(a, b):
            return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

        # the angle at each corner, atan2(|u x v|, u . v): |u x v| is the same at all three corners
        W = np.arctan2(length, -np.stack([dot(e0, e2), dot(e1, e0), dot(e2, e1)]))  # (3, m)
        W[:, ~ok] = 0.0  # a degenerate face has no normal to give
        Nc = np.repeat(N.T, 3, axis=0)  # (3m, 3): the face normal at corner 3f + k
        Y = W.T.reshape(-1, 1) * Nc
        vsum = self._gather_t @ Y  # (n, 3): each vertex's angle-weighted sum of face normals
        vlen = np.sqrt(np.einsum("ij,ij->i", vsum, vsum))
        vnorm = vsum / np.where(vlen > 0, vlen, 1.0)[:, None]
        out = np.take(vnorm, self._vert, axis=0)  # (3m, 3): right wherever the vertex is smooth
        # a degenerate face's corner averages every face at its vertex: the vertex normal too
        good = (np.einsum("ij,ij->i", Nc, out) >= self._cos_half) | ~np.repeat(ok, 3)
        rough = np.flatnonzero(np.bincount(self._vert, weights=~good, minlength=self.n) > 0)
        if len(rough):
            self._pairwise(rough, N, ok, Y, out)
        return out.astype(np.float32).reshape(self.m, 3, 3)

    def _pairwise(self, rough, N, ok, Y, out):
        """corner_normals' rule at the vertices `rough`: each corner averages the faces at its
        vertex within the crease angle of its own face. Writes their corners' rows of out."""
        import scipy.sparse as sp

        deg = self._deg[rough]
        pairs = _ranges(self._pair_start[rough], deg * (deg - 1) // 2)
        near = np.ones(self._n_pairs + 1, dtype=bool)
        fa, fb = self._fa[pairs], self._fb[pairs]
        near[pairs] = N[0, fa] * N[0, fb] + N[1, fa] * N[1, fb] + N[2, fa] * N[2, fb] >= self._cos
        entries = _ranges(self._entry_start[rough], deg * deg)
        data = near[self._pair[entries]]
        if not ok.all():
            data |= ~ok[self._own[entries]]
        per_row = np.repeat(deg, deg)
        indptr = np.concatenate([[0], np.cumsum(per_row)])
        S = sp.csr_matrix((data.astype(np.float64), self._indices[entries], indptr), shape=(len(per_row), 3 * self.m))
        grouped = S @ Y
        length = np.sqrt(np.einsum("ij,ij->i", grouped, grouped))
        grouped /= np.where(length > 0, length, 1.0)[:, None]
        out[self._order[_ranges(self._start[rough], deg)]] = grouped
