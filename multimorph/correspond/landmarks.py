"""Landmarks: vertices that must correspond, read from a JSON file, and the sphere warp that makes
them coincide exactly on every map while keeping the maps fold-free.

File format (UTF-8 JSON, at most MAX_BYTES), one list of 0-based vertex indices per mesh, the same
count for every mesh, the j-th entries of all lists corresponding:

    {"landmarks": [[12, 940, 3051], [7, 88, 1200]]}              one list per mesh, in input order
    {"landmarks": {"cat.obj": [12, 940, 3051], "dog.obj": [7, 88, 1200]}}   by file name

A bare list of lists is accepted too. Mapping keys match an input by its name as given, its file
name, or its file name without extension.

The warp (`warp_to_landmarks`) is a flow: in increments, the landmarks move along great circles
towards their targets, carrying the map with a smooth tangent displacement field (Shepard's
weighting of their moves, flat around each landmark). Each increment goes all the way except
near faces that would fold, where it slows down smoothly (`_local_safe_step`), and is followed by
a few sweeps of local relaxation that reopen squeezed faces (`_Relaxer`); where slivers still
stop it near its targets, sweeps of the area relaxation (`sphere.authalic.relax_areas`, the
landmarks held) reopen them and the flow goes on. No step ever folds a face, so the map stays a
bijection. Once the landmarks are within SNAP of their targets they are set onto them exactly.
Maps with slivers or with clusters of triangles finer than the float spacing (conformal or Tutte
maps of long limbs) are the hard cases; the flow is retried with smaller steps, and a warp that
still cannot finish raises MultimorphError.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import MultimorphError
from ..mesh.io import read_limited
from ..mesh.measure import cross
from ..sphere.foldfree import coloring
from .grids import normalize

MAX_BYTES = 16 * 1024 * 1024
MIN_SEPARATION = 1e-9  # chord distance two landmark targets must keep
# the flow: at most STEP_ANGLE radians per landmark and increment, slowing down over RAMP (chord)
# towards faces that would fold, no face below STEP_FLOOR; retried with smaller steps (TRIES)
STEP_ANGLE = 0.05
RAMP = 0.2
# (step angle, ramp, start from the map with tiny clusters enlarged to INFLATE_DET)
TRIES = ((STEP_ANGLE, RAMP, False), (STEP_ANGLE / 4, RAMP / 2, False), (STEP_ANGLE, RAMP, True),
         (STEP_ANGLE / 4, RAMP / 2, True))
INFLATE_DET = 1e-13
STEP_FLOOR = 5e-15
SHEPARD_POWER = 2.0
MAX_INCREMENTS = 400
STALL = 20  # increments without 0.1 % progress that end the flow,
# unless it stalls within UNBLOCK_BELOW (chord) of its targets, where slivers around a landmark
# block it: then UNBLOCK_SWEEPS sweeps of the area relaxation reopen them, at most UNBLOCKS times
# per try (lion-07 with 32 and 40 landmarks stalled 0.00136 and 0.00678 short; now both finish).
# Farther out a stall is landmarks that would have to pass each other, or steps too long, which
# the next try's shorter ones may pass; unblocking did not move lion-07's first try from 0.12.
UNBLOCKS = 8
UNBLOCK_SWEEPS = 50
UNBLOCK_BELOW = 0.05
# relaxation (`_Relaxer`): sweeps after each increment, at the end of the flow, and before a snap
RELAX_SWEEPS = 3
DRAG_SWEEPS = 2000
SNAP_SWEEPS = 20
SNAP_TRIES = 5
STEP_HALVINGS = 7
MARGIN = 0.05  # relative height below which a free vertex pushes away from a face's edge
LANDMARK_FLOOR = 0.01  # relative height a dragged landmark leaves its faces at least
SNAP = 1e-12  # chord distance below which a landmark is set onto its target


def _fail(source, what):
    raise MultimorphError(f"{source}: {what}")


def _indices(value, source, label, count):
    if not isinstance(value, list):
        _fail(source, f"{label} must be a list of vertex indices, not {type(value).__name__}")
    if not value:
        _fail(source, f"{label} is empty; give at least one landmark")
    if any(isinstance(x, bool) or not isinstance(x, int) for x in value):
        bad = next(x for x in value if isinstance(x, bool) or not isinstance(x, int))
        _fail(source, f"{label} holds {json.dumps(bad)[:40]}, not a whole number; vertex indices are 0-based integers")
    idx = np.array(value, dtype=object)
    low, high = min(value), max(value)
    if low < 0 or high >= count:
        bad = low if low < 0 else high
        _fail(source, f"{label} refers to vertex {bad}, but the mesh has {count} vertices (indices 0..{count - 1})")
    idx = np.asarray(idx.astype(np.int64))
    u, c = np.unique(idx, return_counts=True)
    if (c > 1).any():
        _fail(source, f"{label} lists vertex {int(u[c > 1][0])} more than once; each landmark needs its own vertex")
    return idx


def check_landmarks(landmarks, vertex_counts, names=None, source="landmarks") -> list[np.ndarray]:
    """Validate landmark lists: one list (or array) of vertex indices per mesh, all of the same
    length, in range (vertex_counts (N,)) and unique within a mesh. Returns N int64 arrays (L,)."""
    N = len(vertex_counts)
    names = [f"mesh {i}" for i in range(N)] if names is None else [str(x) for x in names]
    if not isinstance(landmarks, (list, tuple)) or len(landmarks) != N:
        got = len(landmarks) if isinstance(landmarks, (list, tuple)) else type(landmarks).__name__
        _fail(source, f"landmarks are given for {got} meshes, but there are {N}; give one list per mesh")
    out = []
    for i, value in enumerate(landmarks):
        if isinstance(value, np.ndarray):
            if value.ndim != 1 or not np.issubdtype(value.dtype, np.integer):
                _fail(source, f"the landmarks of {names[i]} must be a 1-D array of vertex indices")
            value = [int(x) for x in value]
        elif isinstance(value, tuple):
            value = list(value)
        out.append(_indices(value, source, f"the landmarks of {names[i]}", int(vertex_counts[i])))
    counts = [len(x) for x in out]
    if len(set(counts)) > 1:
        detail = ", ".join(f"{names[i]}: {c}" for i, c in enumerate(counts))
        _fail(source, f"every mesh needs the same number of landmarks ({detail})")
    return out


def _matches(key, names) -> list[int]:
    """The inputs (indices) a mapping key names: by path as given, file name or file name without extension."""
    return [i for i, name in enumerate(names) if key in (name, Path(name).name, Path(name).stem)]


def read_landmarks(path, names, vertex_counts) -> list[np.ndarray]:
    """Read a landmark file (see the module docstring) for N meshes named `names` (their file
    names or paths, in input order) with vertex_counts (N,). Returns N int64 arrays (L,).
    Raises MultimorphError naming the file and what is wrong."""
    path = Path(path)
    names = [str(x) for x in names]
    data = read_limited(path, MAX_BYTES, "landmark file")
    if not data.strip():
        _fail(path, "the landmark file is empty; it must hold JSON like {\"landmarks\": [[...], [...]]}")
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError:
        _fail(path, "the landmark file is not UTF-8 text")
    except json.JSONDecodeError as exc:
        _fail(path, f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})")
    except RecursionError:
        _fail(path, "the JSON is nested too deeply")
    if isinstance(doc, dict):
        if "landmarks" not in doc:
            _fail(path, "no \"landmarks\" entry; expected {\"landmarks\": [[...], [...]]}")
        doc = doc["landmarks"]
    if isinstance(doc, dict):
        lists = [None] * len(names)
        for key, value in doc.items():
            found = _matches(key, names)
            if not found:
                _fail(path, f"\"{key[:80]}\" names none of the inputs ({', '.join(Path(n).name for n in names)})")
            if len(found) > 1:
                _fail(path, f"\"{key[:80]}\" names {len(found)} inputs ({', '.join(names[i] for i in found)}); "
                            "key them by their paths as given")
            i = found[0]
            if lists[i] is not None:
                _fail(path, f"{names[i]} is given landmarks twice")
            lists[i] = value
        missing = [names[i] for i, x in enumerate(lists) if x is None]
        if missing:
            _fail(path, f"no landmarks for {', '.join(missing)}; give a list for every input")
        doc = lists
    if not isinstance(doc, list):
        _fail(path, "the landmarks must be a list with one list of vertex indices per mesh, or a mapping from file name to list")
    return check_landmarks(doc, vertex_counts, names, source=str(path))


def farthest_points(V, count, start=0) -> np.ndarray:
    """`count` well-spread vertex indices (count,) of V (n, 3) by farthest-point sampling in space,
    from vertex `start`."""
    V = np.asarray(V, dtype=np.float64)
    count = min(int(count), len(V))
    out = np.empty(count, dtype=np.int64)
    out[0] = start
    d = np.linalg.norm(V - V[start], axis=1)
    for k in range(1, count):
        out[k] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(V - V[out[k]], axis=1))
    return out


# ---------------------------------------------------------------- the warp


def _reproducing_weights(X, F):
    """Sparse (n, n) edge weights mu under which the map X (n, 3) reproduces itself:
    X_v = sum_u mu_vu X_u for every vertex. They are Floater's mean value coordinates of v in the
    gnomonic projection of its one-ring onto its tangent plane (positive for a fold-free map),
    divided by u . v, which undoes the projection."""
    import scipy.sparse as sp

    n = len(X)
    rows, cols, vals = [], [], []
    for k in range(3):
        v, a, b = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        Xv = X[v]
        # gnomonic projections of the two neighbours onto v's tangent plane, relative to v
        ga = X[a] / np.einsum("ij,ij->i", X[a], Xv)[:, None] - Xv
        gb = X[b] / np.einsum("ij,ij->i", X[b], Xv)[:, None] - Xv
        la, lb = np.linalg.norm(ga, axis=1), np.linalg.norm(gb, axis=1)
        sine = np.einsum("ij,ij->i", cross(ga, gb), Xv)
        # tan(angle / 2) at v of this face, from its sine and cosine: stable for any angle
        half = sine / np.maximum(la * lb + np.einsum("ij,ij->i", ga, gb), 1e-300)
        rows += [v, v]
        cols += [a, b]
        vals += [half / np.maximum(la, 1e-300), half / np.maximum(lb, 1e-300)]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    W = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    lam = (sp.diags(1.0 / np.asarray(W.sum(axis=1)).ravel()) @ W).tocoo()
    dots = np.einsum("ij,ij->i", X[lam.col], X[lam.row])
    return sp.coo_matrix((lam.data / dots, (lam.row, lam.col)), shape=(n, n)).tocsr()


def _field(P, D, X):
    """The tangent displacement field at X (k, 3) that takes the values D (L, 3) (tangent) at the
    landmarks P (L, 3): Shepard's inverse-distance weighting, a convex combination of the D_j (so
    it never overshoots, where interpolating radial basis functions of clustered landmarks do),
    projected onto the tangent planes. With power SHEPARD_POWER > 1 it is flat at every landmark,
    so the triangles around a landmark move rigidly to first order."""
    d = np.linalg.norm(X[:, None] - P[None], axis=2)
    hit = d <= 0.0
    with np.errstate(divide="ignore"):
        w = np.where(hit, 0.0, d**-SHEPARD_POWER)
    rows = hit.any(axis=1)
    w[rows] = hit[rows]
    w /= w.sum(axis=1, keepdims=True)
    out = w @ D
    return out - np.einsum("ij,ij->i", out, X)[:, None] * X


class _Relaxer:
    """Gauss-Seidel moves of a map, colour by colour, that never fold a face: det[x, a, b] is linear
    in the moving corner x, so every candidate move is checked exactly on all of x's faces by their
    relative heights q (height of x over the opposite edge, divided by its length).

    A landmark moves towards its target, as far as its faces keep q >= LANDMARK_FLOOR (or their
    worst q, if lower). Every other vertex moves towards where its mean-value relation to its
    one-ring in the map before the warp puts it (`_reproducing_weights`), or, where one of its faces
    is flatter than MARGIN, by the move (among a few directions and lengths) that raises its worst
    q most: squeezed faces reopen and neighbours make way for a landmark."""

    def __init__(self, X0, F, idx):
        n = len(X0)
        self.M = _reproducing_weights(X0, F)
        self.is_mark = np.zeros(n, dtype=bool)
        self.is_mark[idx] = True
        self.idx = idx
        self.color = color = coloring(F, n)  # vertices of one colour share no face: they move at once
        corners = np.concatenate([F, np.roll(F, -1, axis=1), np.roll(F, -2, axis=1)])  # (vertex, a, b)
        self.classes = []
        for c in range(color.max() + 1):
            g = corners[color[corners[:, 0]] == c]
            verts, slot = np.unique(g[:, 0], return_inverse=True)
            self.classes.append((g, verts, slot))

    def __call__(self, X, T, sweeps, stop=True):
        """X (n, 3) after up to `sweeps` sweeps, stopping early (if stop) once the landmarks are
        within SNAP of T (L, 3), or when they stop getting closer."""
        X = X.copy()
        goal = np.zeros_like(X)
        goal[self.idx] = T
        steps = 0.5 ** np.arange(STEP_HALVINGS)
        last = np.inf
        for sweep in range(sweeps):
            for g, verts, slot in self.classes:
                self._sweep_class(X, goal, g, verts, slot, steps)
            left = np.linalg.norm(X[self.idx] - T, axis=1).max()
            if left <= SNAP and stop:
                break
            if sweep % 50 == 49:
                if left > (1 - 1e-3) * last:
                    break
                last = left
        return X

    def _sweep_class(self, X, goal, g, verts, slot, steps):
        x = X[verts]
        a, b = X[g[:, 1]], X[g[:, 2]]
        nrm = cross(a, b - a)
        length = np.linalg.norm(b - a, axis=1)
        nlen = np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)
        nrm_q = nrm / np.maximum(nlen * length, 1e-300)[:, None]  # (x - a) . nrm_q is q

        def worst(y):
            out = np.full(len(verts), np.inf)
            np.minimum.at(out, slot, np.einsum("ij,ij->i", y[slot] - a, nrm_q))
            return out

        def tangent(d):
            return d - np.einsum("ij,ij->i", d, x)[:, None] * x

        q_now = worst(x)
        mark = self.is_mark[verts]
        target = np.where(mark[:, None], goal[verts], normalize(self.M[verts] @ X))
        # each face flatter than MARGIN asks for its missing height, along its normal
        q_c = np.einsum("ij,ij->i", x[slot] - a, nrm_q)
        push = np.zeros((len(verts), 3))
        np.add.at(push, slot, (np.maximum(MARGIN - q_c, 0.0) * length / nlen)[:, None] * nrm)
        to_target, push = tangent(target - x), tangent(push)
        best_x, best_q = x.copy(), q_now.copy()
        moved = np.zeros(len(verts), dtype=bool)
        floor = np.minimum(q_now, np.where(mark, LANDMARK_FLOOR, MARGIN))
        for k, d in enumerate((to_target, push, push + to_target)):
            for sigma in steps:
                y = normalize(x + sigma * d)
                q = worst(y)
                if k == 0:
                    # towards the target: the longest step that keeps the faces fair
                    take = ~moved & (q > 0) & (q >= floor)
                    moved |= take
                else:
                    # free vertices with squeezed faces: whatever raises the worst q most
                    take = ~mark & (q_now < MARGIN) & (q > best_q) & (q > q_now)
                best_x[take], best_q[take] = y[take], q[take]
        X[verts] = best_x


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _local_safe_step(S_old, S_new, F, radius):
    """A step from the fold-free map S_old (n, 3) towards S_new (n, 3) that goes all the way except
    near faces that would fold: there a vertex goes a fraction t (n,) that rises smoothly with its
    distance on the sphere from such faces, to 1 at `radius`. Since t depends on position, not on
    the mesh, a cluster of tiny triangles (limb tips of conformal or Tutte maps) moves as one,
    where per-vertex fractions would tear it. No face ends below STEP_FLOOR (or half its size, if
    smaller). Returns the map and t."""
    from scipy.spatial import cKDTree

    from ..sphere.foldfree import BACKOFF, first_zero
    from .align import _cubic, orientation, stable_normalize

    n = len(S_old)
    # STEP_FLOOR is far above the rounding noise (~2e-16) of the plain determinant later stages check
    before = orientation(S_old, F)
    floor = np.where(before >= 2 * STEP_FLOOR, STEP_FLOOR, 0.5 * before)
    c = _cubic(S_old, S_new, F)
    c[0] -= floor
    tf = first_zero(c)
    allow = np.where(np.isinf(tf), 1.0, BACKOFF * tf)
    centroid = normalize(S_old[F[:, 0]] + S_old[F[:, 1]] + S_old[F[:, 2]])
    points = cKDTree(S_old)
    blocked = np.flatnonzero(allow < 1.0)
    for _ in range(40):
        tv = np.ones(n)
        if blocked.size:
            pairs = points.sparse_distance_matrix(cKDTree(centroid[blocked]), radius, output_type="ndarray")
            a = allow[blocked][pairs["j"]]
            np.minimum.at(tv, pairs["i"], a + (1.0 - a) * _smoothstep(pairs["v"] / radius))
            # the corners of a blocked face go no further than the face allows
            np.minimum.at(tv, F[blocked].ravel(), np.repeat(allow[blocked], 3))
        S = stable_normalize((1.0 - tv)[:, None] * S_old + tv[:, None] * S_new)
        bad = np.flatnonzero(orientation(S, F) <= floor)
        if not bad.size:
            return S, tv
        allow[bad] *= 0.5
        allow[allow < 1e-6] = 0.0
        blocked = np.union1d(blocked, bad)
    return S_old.copy(), np.zeros(n)


def _slerp(P, T, limit):
    """Points (L, 3) at most `limit` radians from P along the great circles to T (L, 3)."""
    cos = np.clip(np.einsum("ij,ij->i", P, T), -1.0, 1.0)
    angle = np.arccos(cos)
    axis = T - cos[:, None] * P
    n = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.divide(axis, n, out=np.zeros_like(axis), where=n > 0)
    step = np.minimum(angle, limit)[:, None]
    Q = np.cos(step) * P + np.sin(step) * axis
    return np.where((angle <= limit)[:, None], T, normalize(Q))


def _unblocked(X, F, idx, target, color=None):
    """X (n, 3) after UNBLOCK_SWEEPS sweeps of `sphere.authalic.relax_areas` towards the face solid
    angles target (m,) (the map's before the warp), the landmarks idx held: slivers that stop the
    flow, which the relaxation by the map's own one-rings (`_Relaxer`) does not open, reopen.
    color (n,): the mesh's `foldfree.coloring`, if made already (the relaxer's)."""
    from ..sphere.authalic import relax_areas

    free = np.ones(len(X), dtype=bool)
    free[idx] = False
    return relax_areas(X, F, target, UNBLOCK_SWEEPS, free, color)


def _flow(X, F, idx, T, relax, step_angle, ramp):
    """The landmark flow from X (n, 3): increments of at most step_angle along the great circles to
    T, carried by `_field`, taken by `_local_safe_step`, each followed by a few relaxation sweeps;
    where it stops getting closer, `_unblocked` (at most UNBLOCKS times), then relaxation alone.
    Returns the map."""
    from ..sphere.quality import solid_angles

    areas = np.maximum(solid_angles(X, F), 1e-300)
    history, unblocks = [], 0
    for _ in range(MAX_INCREMENTS):
        P = X[idx]
        left = np.linalg.norm(P - T, axis=1).max()
        if left <= SNAP:
            return X
        history.append(left)
        if len(history) > STALL and left > (1 - 1e-3) * history[-1 - STALL]:
            if unblocks == UNBLOCKS or left > UNBLOCK_BELOW:
                break
            X, history, unblocks = _unblocked(X, F, idx, areas, relax.color), [], unblocks + 1
            continue
        Q = _slerp(P, T, step_angle)
        # the gnomonic displacement: normalize(P + D) is exactly Q
        D = Q / np.einsum("ij,ij->i", P, Q)[:, None] - P
        X, _ = _local_safe_step(X, normalize(X + _field(P, D, X)), F, ramp)
        X = relax(X, T, RELAX_SWEEPS)
    return relax(X, T, DRAG_SWEEPS)


def warp_to_landmarks(S, F, idx, targets, name="map") -> np.ndarray:
    """Warp the fold-free sphere map S (n, 3) of F (m, 3) so that its vertices idx (L,) land exactly
    on the unit vectors targets (L, 3), staying fold-free. Returns the new map (n, 3), whose rows
    idx equal targets bit for bit and whose every face is positively oriented (also by the plain
    a . (b x c)). Raises MultimorphError if the warp stalls (landmarks that would have to pass
    through each other, or maps too degenerate around them)."""
    from .align import condition_map, orientation, stable_normalize

    F = np.asarray(F, dtype=np.int64)
    idx = np.asarray(idx, dtype=np.int64)
    T = stable_normalize(np.asarray(targets, dtype=np.float64).reshape(-1, 3))
    X0 = stable_normalize(S)
    if not (orientation(X0, F) > 0).all():
        raise MultimorphError(f"{name}: the sphere map folds before the landmark warp; recompute it")
    if len(idx) != len(T):
        raise MultimorphError(f"{name}: {len(idx)} landmarks but {len(T)} targets")
    if len(T) > 1:
        gap = np.linalg.norm(T[:, None] - T[None], axis=2) + 3 * np.eye(len(T))
        if gap.min() < MIN_SEPARATION:
            i, j = np.unravel_index(np.argmin(gap), gap.shape)
            raise MultimorphError(f"{name}: landmarks {i} and {j} would have to meet on the sphere; check the landmark file")
    left = np.inf
    starts, relaxers = {False: X0}, {}
    for step_angle, ramp, inflate in TRIES:
        if inflate not in starts:
            # last resort for degenerate maps: enlarge clusters of tiny triangles, so that the flow
            # has room to move them (a visible change of the map there, where it was degenerate)
            starts[inflate] = condition_map(X0, F, min_det=INFLATE_DET)
        start = starts[inflate]
        if inflate and np.array_equal(start, X0):
            continue  # nothing was enlarged: the flow would repeat a try that failed, bit for bit
        if inflate not in relaxers:
            relaxers[inflate] = _Relaxer(start, F, idx)
        relax = relaxers[inflate]
        X = _flow(start, F, idx, T, relax, step_angle, ramp)
        left = np.linalg.norm(X[idx] - T, axis=1).max()
        if left > SNAP:
            continue
        for _ in range(SNAP_TRIES):
            Y = X.copy()
            Y[idx] = T
            if (orientation(Y, F) > 0).all():
                out = _pin(Y, F, idx, T)
                if out is not None:
                    return out
                break
            # faces squeezed flat around a landmark: reopen them (the landmarks stay), try again
            X = relax(X, T, SNAP_SWEEPS, stop=False)
    if left <= SNAP:
        raise MultimorphError(
            f"{name}: the landmarks reach their targets, but setting them there exactly would fold "
            "triangles finer than the float spacing; the sphere map is too degenerate around them"
        )
    travel = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", X0[idx], T), -1.0, 1.0)))
    stuck = int(np.argmax(np.linalg.norm(X[idx] - T, axis=1)))  # of the last try
    raise MultimorphError(
        f"{name}: the landmark warp stalls {left:.3g} from its targets without folding the map (landmark {stuck}, "
        f"which has to move {travel[stuck]:.0f}° on the sphere; the farthest has to move {travel.max():.0f}°); check "
        "that the landmarks are listed in the same order for every mesh, or give fewer"
    )


def _pin(X, F, idx, T):
    """X (rows idx equal to T) with no face folded by the plain determinant either (later stages
    check that one): triangles finer than the float spacing that it flips are re-embedded locally,
    the landmarks held. None if that fails."""
    from .align import is_fold_free, repair_map

    if is_fold_free(X, F):
        return X
    pinned = np.zeros(len(X), dtype=bool)
    pinned[idx] = True
    try:
        return repair_map(X, F, pinned=pinned)
    except MultimorphError:
        return None


def landmark_targets(maps, landmarks) -> np.ndarray:
    """Where the landmarks go: the normalized mean (L, 3) of their positions over all maps (N maps
    S_i (n_i, 3), N index arrays (L,))."""
    M = np.mean([normalize(np.asarray(S, np.float64)[np.asarray(i)]) for S, i in zip(maps, landmarks)], axis=0)
    if (np.linalg.norm(M, axis=1) < 1e-9).any():
        raise MultimorphError("landmarks: some landmark sits at opposite points on the maps, so it has no mean position")
    return normalize(M)


def align_to_landmarks(faces, maps, landmarks, names=None, aligned=False) -> list[np.ndarray]:
    """Make the landmarks coincide exactly: faces (N arrays F_i (m_i, 3)), maps (N fold-free S_i
    (n_i, 3)), landmarks (N index arrays (L,)). Each map is first rotated (Kabsch) onto the
    landmarks' mean positions, then, with at least 4 landmarks, moved by the Möbius map that fits
    them best where that brings them closer, and finally warped so that they land on their mean
    positions exactly. aligned: the maps agree already (aligned through their fields), so the warp
    alone moves them: a fit to a few landmarks undoes more of that agreement than it adds (lion
    poses, 8 landmarks: 4.46 % with the rotation, 4.11 % without). Returns N fold-free maps."""
    from .align import condition_map, fit_mobius, kabsch, mobius as apply_mobius, stable_normalize, transform_map

    N = len(maps)
    names = [f"shape{i}" for i in range(N)] if names is None else [str(x) for x in names]
    landmarks = [np.asarray(i, dtype=np.int64) for i in landmarks]
    maps = [condition_map(stable_normalize(np.asarray(S, np.float64)), F) for S, F in zip(maps, faces)]
    L = len(landmarks[0])
    if L >= 2 and not aligned:
        # rotate each map's landmarks onto the first map's, then all onto their mean
        ref = maps[0][landmarks[0]]
        maps = [maps[0]] + [
            transform_map(S, F, R=kabsch(S[i], ref), name=n)
            for S, F, i, n in zip(maps[1:], faces[1:], landmarks[1:], names[1:])
        ]
        T = landmark_targets(maps, landmarks)
        maps = [transform_map(S, F, R=kabsch(S[i], T), name=n) for S, F, i, n in zip(maps, faces, landmarks, names)]
    if not aligned and L >= 4:
        T = landmark_targets(maps, landmarks)
        out = []
        for S, F, i, n in zip(maps, faces, landmarks, names):
            p = fit_mobius(S[i], T)
            before = np.linalg.norm(S[i] - T, axis=1).mean()
            after = np.linalg.norm(apply_mobius(S[i], p) - T, axis=1).mean()
            moved = S
            if after < before:
                try:
                    moved = transform_map(S, F, params=p, name=n)
                except MultimorphError:
                    pass  # a Möbius map that folds large triangles beyond repair: the warp alone
            out.append(moved)
        maps = out
    T = landmark_targets(maps, landmarks)
    return [warp_to_landmarks(S, F, i, T, name=n) for S, F, i, n in zip(maps, faces, landmarks, names)]
