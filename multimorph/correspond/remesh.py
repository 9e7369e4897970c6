"""Compatible remeshing: sample N shapes on one sphere grid through their sphere maps.

Every grid point g (a unit vector) is located in each map's spherical triangle T holding it; its
barycentric coordinates in T (central projection onto the flat triangle) place it on the
original triangle T' of that shape. All shapes then share the grid's faces, which wind outward
because the grid does and the maps preserve orientation.

Adaptive refinement (max_error) splits the grid where any shape's error estimate exceeds
max_error (relative to that shape's bounding-box diagonal), the same splits for all shapes, by
conforming longest-edge bisection (Rivara): a face with a split edge always splits its longest
edge too, so the grid stays a valid triangulation without T-junctions. "Longest" is measured on
the surfaces (the largest over the shapes), not on the sphere: an edge's length is that of the
polyline through the surface point at its sphere midpoint. The error of a uniform grid on an
area-preserving map sits in faces that are curved across (spot's horns, the bunny's ears), that
the map stretches in one direction, or whose edges cut across a gap (between two fingers), and
those need exactly their long surface edges split.
Each round adds at most a quarter of the grid's vertices, so a vertex budget (adaptive:K) goes
where the error remains largest after the first splits. The error estimate of a grid face is the largest of two distances, both upper
bounds of a distance between the surfaces at a sample point:
  - each original vertex whose sphere position falls in the face, to the remeshed surface point
    at the same sphere position (original -> remesh);
  - the remeshed face's centroid and edge midpoints to the original surface points at the
    corresponding sphere positions (remesh -> original).
Once the estimate is below max_error (with a margin), the sampled two-sided distances that the
report gives are computed, and faces where they exceed it are split too, until the reported
Hausdorff distance of every shape meets max_error.

Before any shape is placed, the grid's vertices are moved onto the shapes' creases
(`features.snap_to_features`), so that sharp edges stay sharp; a refinement round moves only the
vertices it adds.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import MultimorphError
from ..mesh.distance import directed_distances, summarize_distances, vertex_max_and_samples
from ..mesh.measure import face_areas, safe_exponent
from .features import FEATURE_ANGLE, check_angle, crease_arcs, snap_to_features
from .grids import DEFAULT_GRID, check_shapes, is_template, normalize, parse_grid, unique_edges
from .locate import CANDIDATES, build_index, locate
from .morphset import MorphSet
from .parallel import parallel_map

DEFAULT_MAX_VERTICES = 100_000
DEFAULT_SAMPLES = 20_000
# points of all shapes together (input and grid vertices, the report's area samples) from which
# each shape's work runs in a worker process of its own: two sample shapes of 386 and 362 vertices
# to ico:3 took 0.22 s in one process and 0.17 s in two, with the default samples
PARALLEL_MIN_POINTS = 20_000
MAX_ROUNDS = 64
# refine to this fraction of max_error, so that the sampled distances, which can exceed the
# estimate a little, rarely need another round
MARGIN = 0.9
# new vertices per refinement round, at most this share of the grid (and at least MIN_ROUND)
GROWTH = 0.25
MIN_ROUND = 256
ZERO_AREA = 1e-14  # faces below this times the squared diagonal count as zero-area


def interpolate(V, F, face, bary) -> np.ndarray:
    """Points (k, 3) at barycentric coordinates bary (k, 3) of the triangles V[F[face]] (face (k,))."""
    return np.einsum("kj,kjc->kc", bary, V[F[face]])


def resample(V, F, S, grid_S, index=None) -> np.ndarray:
    """Place the grid points grid_S (k, 3) on the surface V (n, 3), F (m, 3) through its sphere map
    S (n, 3): each point's barycentric coordinates in the map triangle holding it, applied to the
    original triangle. Returns P (k, 3)."""
    # one candidate: a point on an edge is placed at the same spot from either face (to rounding),
    # so the best of several is not needed; the misses walk (8 x 41k points: 7 % off remesh)
    face, bary = locate(S, F, grid_S, index=index, candidates=1)
    return interpolate(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), face, bary)


def _closure(F, FE, longest, split):
    """Grow the set of split edges until every face with a split edge also splits its longest."""
    while True:
        has = split[FE].any(axis=1)
        need = longest[has]
        new = need[~split[need]]
        if new.size == 0:
            return split
        split[new] = True


def refine(S, F, marked) -> tuple[np.ndarray, np.ndarray]:
    """Conforming longest-edge bisection of the sphere mesh S (k, 3), F (m, 3) at the faces
    `marked` (indices or (m,) bool). Old vertices keep their indices; new ones (edge midpoints
    pushed out to the sphere) are appended. Returns S (k', 3), F (m', 3)."""
    S = np.asarray(S, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    split = _split_edges(S, F, marked)
    return _bisect(S, F, *split)[:2]


def _split_edges(S, F, marked, E=None, FE=None, length=None):
    """The edges to bisect for the faces `marked`, closed so that the result conforms: (E, FE,
    local longest edge per face, split mask). length (e,): the edge lengths that pick each face's
    longest edge (default: chords on the sphere)."""
    if E is None:
        E, FE = unique_edges(F)
    if length is None:
        length = np.linalg.norm(S[E[:, 0]] - S[E[:, 1]], axis=1)
    local = np.argmax(length[FE], axis=1)
    longest = FE[np.arange(len(F)), local]
    split = np.zeros(len(E), dtype=bool)
    split[longest[np.asarray(marked)]] = True
    return E, FE, local, _closure(F, FE, longest, split)


def _bisect(S, F, E, FE, local, split):
    """S, F bisected at the `split` edges (`_split_edges`), and the old faces touched (m,) bool: the
    faces not touched come first in the new F, in their order."""
    mid = np.full(len(E), -1, dtype=np.int64)
    mid[split] = len(S) + np.arange(int(split.sum()))
    S = np.concatenate([S, normalize(S[E[split, 0]] + S[E[split, 1]])])
    touched = split[FE].any(axis=1)
    keep = F[~touched]
    # rotate each touched face so that its longest edge is local edge 0 (a -> b)
    rot = (local[touched][:, None] + np.arange(3)) % 3
    Ft = np.take_along_axis(F[touched], rot, axis=1)
    Et = np.take_along_axis(FE[touched], rot, axis=1)
    a, b, c = Ft[:, 0], Ft[:, 1], Ft[:, 2]
    m, r, q = mid[Et[:, 0]], mid[Et[:, 1]], mid[Et[:, 2]]  # midpoints of a-b, b-c, c-a
    s1, s2 = split[Et[:, 1]], split[Et[:, 2]]
    parts = [
        keep,
        np.stack([a, m, c], axis=1)[~s2],
        np.stack([a, m, q], axis=1)[s2],
        np.stack([m, c, q], axis=1)[s2],
        np.stack([m, b, c], axis=1)[~s1],
        np.stack([m, b, r], axis=1)[s1],
        np.stack([m, r, c], axis=1)[s1],
    ]
    return S, np.concatenate(parts), touched


def _check_inputs(meshes, maps, names, features=None, check_maps=True):
    """check_shapes, and with a crease angle the shapes' `crease_arcs` (None each otherwise)."""
    if len(meshes) == 0:
        raise MultimorphError("remesh: no shapes given")
    if not features:
        names, shapes = check_shapes("remesh", meshes, maps, names, parallel_vertices=PARALLEL_MIN_POINTS,
                                     check_maps=check_maps)
        return names, shapes, [None] * len(shapes)
    return check_shapes("remesh", meshes, maps, names, parallel_vertices=PARALLEL_MIN_POINTS,
                        also=lambda V, F, S: crease_arcs(V, F, S, features), check_maps=check_maps)


def _face_max(index, values, size):
    out = np.zeros(size)
    np.maximum.at(out, index, values)
    return out


def _vertex_gaps(GS, GF, P, shape, index_grid, candidates=CANDIDATES):
    """Distance (n,) from each vertex of the original to the remesh point at its own sphere
    position (an upper bound of its distance to the remesh), and that position's grid face (n,).
    candidates: see `locate`; for the bounds alone 1 will do (a vertex on a grid edge may get
    either face: its remesh point is the same)."""
    V, _, S = shape
    gface, gbary = locate(GS, GF, S, index=index_grid, candidates=candidates)
    return np.linalg.norm(V - interpolate(P, GF, gface, gbary), axis=1), gface


def _face_errors(GS, GF, P, shape, index_map, index_grid, diag, E, FE, known=None):
    """Error estimate (m_grid,) of each grid face for one shape, relative to its diagonal, and the
    length (e,) of every grid edge E (e, 2) on the surface, relative to the diagonal: the polyline
    through the surface point at the edge's sphere midpoint. FE (m_grid, 3): the faces' edges.
    Also what it measured, for the next round (`_carried`): the surface points (m_grid, 3) at the
    faces' centroid directions and (e, 3) at the edges' midpoints, and each original vertex's grid
    face and gap (n,) (`_vertex_gaps`). known: that tuple carried over the last bisection, with the
    points of the first faces only, NaN rows for new edges and face -1 for vertices whose face was
    split: only those are located and placed again."""
    V, F, S = shape
    if known is None:
        known = (np.zeros((0, 3)), np.full((len(E), 3), np.nan), np.full(len(V), -1), np.zeros(len(V)))
    X_centroid, X_edge, gface, gap = (x.copy() for x in known)
    redo = np.flatnonzero(gface < 0)
    if redo.size:
        gap[redo], gface[redo] = _vertex_gaps(GS, GF, P, (V[redo], None, S[redo]), index_grid)
    e_vertex = _face_max(gface, gap, len(GF))
    rest = GF[len(X_centroid):]
    centroid = normalize(GS[rest[:, 0]] + GS[rest[:, 1]] + GS[rest[:, 2]])
    X_centroid = np.concatenate([X_centroid, resample(V, F, S, centroid, index=index_map)])
    e_centroid = np.linalg.norm(X_centroid - P[GF].mean(axis=1), axis=1)
    # edge midpoints: where a crease of the original crosses a grid edge
    new = np.flatnonzero(np.isnan(X_edge[:, 0]))
    X_edge[new] = resample(V, F, S, normalize(GS[E[new, 0]] + GS[E[new, 1]]), index=index_map)
    e_edge = np.linalg.norm(X_edge - 0.5 * (P[E[:, 0]] + P[E[:, 1]]), axis=1)[FE].max(axis=1)
    length = np.linalg.norm(P[E[:, 0]] - X_edge, axis=1) + np.linalg.norm(X_edge - P[E[:, 1]], axis=1)
    errors = np.maximum(np.maximum(e_vertex, e_centroid), e_edge) / diag
    return errors, length / diag, (X_centroid, X_edge, gface, gap)


def _edge_keys(E) -> np.ndarray:
    """One int64 per edge (e,) of E (e, 2), E[:, 0] < E[:, 1] < 2**31: sorted as `unique_edges` sorts."""
    return E[:, 0] * (1 << 31) + E[:, 1]


def _carried(known, touched, E_old, E_new):
    """A shape's `_face_errors` measurements carried over `_bisect`: the faces not touched come
    first in the new grid, in their order, and keep their centroid points and vertices; edges that
    stay keep their midpoint points. touched (m_old,) bool; E_old, E_new: the grids' edges."""
    X_centroid, X_edge, gface, gap = known
    kept = ~touched
    face = np.cumsum(kept) - 1
    old, new = _edge_keys(E_old), _edge_keys(E_new)
    at = np.searchsorted(old, new).clip(max=len(old) - 1)
    found = old[at] == new
    X = np.full((len(E_new), 3), np.nan)
    X[found] = X_edge[at[found]]
    return X_centroid[kept], X, np.where(kept[gface], face[gface], -1), gap


def _zero_area_faces(P, GF, diag) -> int:
    """How many faces of the remesh P (k, 3), GF (m, 3) have at most ZERO_AREA * diag**2 area."""
    return int(np.count_nonzero(face_areas(P, GF) <= ZERO_AREA * diag**2))


def _limit_marks(GS, GF, order, budget, E, FE, length):
    """The split edges for the worst faces `order` (sorted, worst first), as many of them as fit in
    `budget` new vertices (binary search over the count, since the closure adds edges).
    E, FE: the grid's edges (`unique_edges`); length (e,): the lengths that choose the bisected
    edges."""
    split = _split_edges(GS, GF, order, E, FE, length)
    if split[3].sum() <= budget:
        return split
    lo, hi, best = 1, len(order) - 1, None
    while lo <= hi:
        k = (lo + hi) // 2
        split = _split_edges(GS, GF, order[:k], E, FE, length)
        if split[3].sum() <= budget:
            best, lo = split, k + 1
        else:
            hi = k - 1
    return best


def _sampled(shape, P, GF, samples, gaps=None):
    """Both directions' sample distances between a shape and its remesh, summarized as (Hausdorff,
    RMS), and the error (m_grid,) they give each grid face (a remesh sample counts for the face it
    lies on, an original sample for the grid face closest to it). With gaps (n,), upper bounds of
    the original's vertex distances (`_vertex_gaps`), and area samples, the vertices are measured
    only as far as their largest distance needs (the RMS is over the area samples) and the face
    errors are None: the same figures, for the report."""
    V, F, _ = shape
    # every grid vertex is placed on one of the original's triangles: at distance 0
    d_grid, on, _ = directed_distances(P, GF, V, F, samples, vertices_on_b=True)
    if gaps is not None and samples > 0:
        top, d_area = vertex_max_and_samples(V, F, P, GF, gaps, samples)
        h, rms = summarize_distances(np.r_[top, d_area], 1, d_grid, len(P))
        return h, rms, None
    d_orig, _, near = directed_distances(V, F, P, GF, samples)
    err = np.zeros(len(GF))
    np.maximum.at(err, near, d_orig)
    np.maximum.at(err, on[on >= 0], d_grid[on >= 0])
    h, rms = summarize_distances(d_orig, len(V), d_grid, len(P))
    return h, rms, err


def vertex_cap(grid, max_error=None, max_vertices=None) -> int | None:
    """The vertex count at which the refinement of a `Grid` stops: the smaller of an adaptive
    grid's budget and max_vertices (either alone where the other is not given), DEFAULT_MAX_VERTICES
    where max_error alone asks for refinement, None where nothing refines. Raises MultimorphError
    where max_error is not positive, or where max_vertices is given but cannot hold: a cap that
    nothing would reach is a mistake worth telling, not a setting to ignore."""
    if max_error is not None and not float(max_error) > 0:
        raise MultimorphError(f"remesh: max_error must be positive, got {float(max_error)}")
    if max_error is None and grid.budget is None:
        if max_vertices is not None:
            raise MultimorphError(f"max_vertices {int(max_vertices)}: the {grid.spec} grid is not refined; give a "
                                  "max_error too, or an adaptive:K grid")
        return None
    if max_vertices is None:
        return DEFAULT_MAX_VERTICES if grid.budget is None else grid.budget
    if int(max_vertices) < len(grid.S):
        raise MultimorphError(f"max_vertices {int(max_vertices)}: the {grid.spec} grid starts with {len(grid.S)} "
                              "vertices; give at least that many, or a coarser grid")
    return int(max_vertices) if grid.budget is None else min(grid.budget, int(max_vertices))


def remesh(
    meshes,
    maps,
    grid=DEFAULT_GRID,
    max_error=None,
    max_vertices: int | None = None,
    names=None,
    progress=None,
    samples: int = DEFAULT_SAMPLES,
    features: float | None = FEATURE_ANGLE,
    check_maps: bool = True,
):
    """Remesh N shapes onto one common sphere grid.

    meshes: N pairs (V_i (n_i, 3), F_i (m_i, 3)), closed genus-0; maps: N sphere maps S_i (n_i, 3),
    fold-free and already aligned with each other. grid: a spec for `parse_grid` ("ico:5",
    "adaptive:10242", "uv:64x32", "template:K" with K 0-based, a sphere mesh file) or an (S, F)
    pair. max_error: if given, refine the grid until every shape's two-sided Hausdorff distance to
    its original is at most max_error times its bounding-box diagonal, or the grid has
    max_vertices vertices (default DEFAULT_MAX_VERTICES). An adaptive:K grid refines to K
    vertices (or max_vertices, if given and fewer), splitting the faces with the largest error
    estimate, or until max_error is met if given. A max_vertices that cannot hold (nothing
    refines, or the grid has more vertices already) is refused (`vertex_cap`).
    progress: called as progress(stage, done, total) (total 0 when unknown). samples: area
    samples per surface for the distances (see `multimorph.mesh.distance.hausdorff`). features:
    the crease angle in degrees (`features.snap_to_features`; None or 0: none) of the creases the
    grid's vertices are moved onto (a refined grid's as they are added; never a template's).
    check_maps False: the maps come from `align.align_for_remesh` and are not checked again
    (`grids.check_shapes`).

    Returns (MorphSet(names, F (m, 3), P (N, k, 3)), report dict). The report (JSON-ready) has
    grid, grid_vertices, grid_faces, template (K or None), max_error, max_vertices,
    refinement_rounds, max_error_met, error_estimate (the cheap per-face estimate's maximum,
    relative), distance_samples, feature_angle, feature_vertices (grid vertices moved onto
    creases), seconds {grid, total}, and per shape in `shapes`: name,
    input_vertices, input_faces, vertices, faces, hausdorff and rms (relative to the shape's
    bounding-box diagonal, which is given as diagonal), zero_area_faces, and seconds
    {locate, refine, distance}."""
    t_start = time.perf_counter()
    check_angle(features)
    # the creases are found in the maps' check jobs; a template grid is never moved
    snapping = bool(features) and not is_template(grid)
    names, shapes, creases = _check_inputs(meshes, maps, names, features if snapping else None, check_maps)
    # shapes far out of the float range's middle are worked on scaled by a power of two (exact,
    # and the maps do not depend on scale); positions and diagonals go back in their own units
    scale = safe_exponent(*(V for V, _, _ in shapes))
    shapes = [(np.ldexp(V, scale), F, S) for V, F, S in shapes]
    N = len(shapes)
    say = progress or (lambda stage, done, total: None)
    diag = [float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) or 1.0 for V, _, _ in shapes]
    seconds = [{"locate": 0.0, "refine": 0.0, "distance": 0.0} for _ in range(N)]

    t = time.perf_counter()
    g = parse_grid(grid, [(S, F) for _, F, S in shapes])
    GS, GF = g.S, g.F  # parse_grid has checked file grids; template maps are checked above
    grid_seconds = time.perf_counter() - t

    max_vertices = vertex_cap(g, max_error, max_vertices)
    if max_error is not None:
        max_error = float(max_error)
    refining = max_vertices is not None
    snapped = np.zeros(len(GS), dtype=bool)
    if snapping:
        # the grid's vertices onto the creases before any is placed; a refinement round moves
        # the vertices it adds (`_bisect`), no others, so what the last round measured stays valid
        t = time.perf_counter()
        GS, snapped = snap_to_features(GS, GF, creases)
        grid_seconds += time.perf_counter() - t
    # the refinement locates new grid points in the maps again: their search structures are kept
    indices = [None] * N
    for i, (_, F, S) in enumerate(shapes if refining else []):
        t = time.perf_counter()
        indices[i] = build_index(S, F)
        seconds[i]["locate"] = time.perf_counter() - t

    def place(i):
        t = time.perf_counter()
        V, F, S = shapes[i]
        # the template's own vertices sit exactly on its own map vertices
        Pi = V.copy() if g.template == i else resample(V, F, S, GS, index=indices[i])
        return Pi, time.perf_counter() - t

    def distances(i, Pi, index_grid, gaps=None):
        # index_grid or the gaps given: for the report alone, the vertices' bounds spare most of
        # their distances
        t = time.perf_counter()
        if gaps is None and index_grid is not None:
            gaps = _vertex_gaps(GS, GF, Pi, shapes[i], index_grid, candidates=1)[0]
        return _sampled(shapes[i], Pi, GF, samples, gaps), time.perf_counter() - t

    def report_grid_index():
        return build_index(GS, GF) if samples > 0 else None  # without area samples the RMS needs every vertex

    def measure(report_only=False, gaps=None):
        """The sampled distances of every shape; report_only: for the report, from the vertices'
        bounds, which gaps (N arrays (n_i,), `_vertex_gaps`) give if known."""
        index_grid = report_grid_index() if report_only and gaps is None else None
        results = parallel_map(lambda i: distances(i, P[i], index_grid, None if gaps is None else gaps[i]), N,
                               parallel, done=lambda count: say("distance", count, N), sizes=sizes)
        for i, (_, sec) in enumerate(results):
            seconds[i]["distance"] += sec
        return [r for r, _ in results]

    # one shape per forked worker process (`parallel.parallel_map`); without refinement each does
    # all of its shape's work at once, locating and then the report's distances (a shape of 50k
    # vertices to ico:6: about 0.5 s of work), so that the processes are forked once
    grid_size = max(len(GS), max_vertices or 0)
    parallel = sum(len(V) for V, _, _ in shapes) + N * (grid_size + 2 * samples) >= PARALLEL_MIN_POINTS
    sizes = [len(V) for V, _, _ in shapes]  # the largest shapes first
    rounds, met, estimate, measured, gaps = 0, None, None, None, None
    if not refining:
        index_grid = report_grid_index()

        def both(i):
            Pi, sec = place(i)
            return Pi, sec, *distances(i, Pi, index_grid), _zero_area_faces(Pi, GF, diag[i])

        def done(count):
            say("locate", count, N)
            say("distance", count, N)

        P, measured, zero_area = [], [], []
        results = parallel_map(both, N, parallel, done=done, sizes=sizes)
        for i, (Pi, sec, result, sec_distance, zero) in enumerate(results):
            P.append(Pi)
            measured.append(result)
            zero_area.append(zero)
            seconds[i]["locate"] += sec
            seconds[i]["distance"] += sec_distance
    else:
        P = []
        placed = parallel_map(place, N, parallel, done=lambda count: say("locate", count, N), sizes=sizes)
        for i, (Pi, sec) in enumerate(placed):
            P.append(Pi)
            seconds[i]["locate"] += sec
        E, FE = unique_edges(GF)
        known = [None] * N  # per shape, what the last round measured (`_face_errors`)
        while True:
            # cheap estimate first; the sampled distances only once the estimate is met
            index_grid = build_index(GS, GF)

            def estimated(i):
                # one job per shape and round: the grid points the last split added placed on the
                # shape, then its error estimate, measured anew only where the split changed the grid
                t = time.perf_counter()
                V, F, S = shapes[i]
                new = resample(V, F, S, GS[len(P[i]):], index=indices[i]) if len(P[i]) < len(GS) else P[i][:0]
                e, l, seen = _face_errors(GS, GF, np.concatenate([P[i], new]), shapes[i], indices[i], index_grid,
                                          diag[i], E, FE, known[i])
                return new, e, l, seen, time.perf_counter() - t

            err, length = np.zeros(len(GF)), np.zeros(len(E))
            for i, (new, e, l, seen, sec) in enumerate(parallel_map(estimated, N, parallel, sizes=sizes)):
                P[i] = np.concatenate([P[i], new])
                err, length = np.maximum(err, e), np.maximum(length, l)
                known[i] = seen
                seconds[i]["refine"] += sec
            # ties (equal lengths on every shape) go to the longer chord on the sphere
            length += 1e-9 * np.linalg.norm(GS[E[:, 0]] - GS[E[:, 1]], axis=1)
            estimate = float(err.max())
            measured = None
            # an adaptive grid without max_error: split the worst faces until the budget is spent
            target = 0.0 if max_error is None else MARGIN * max_error
            if max_error is not None and estimate <= target:
                measured = measure()
                err = np.max([e / diag[i] for i, (_, _, e) in enumerate(measured)], axis=0)
                met = all(h <= max_error * diag[i] for i, (h, _, _) in enumerate(measured))
                if met:
                    break
            bad = np.flatnonzero(err > target)
            budget = int(max_vertices) - len(GS)
            if budget <= 0 or rounds >= MAX_ROUNDS or bad.size == 0:
                break
            # a share per round, so that a vertex budget goes where the error stays largest
            # after the first splits rather than once over everything above the target
            budget = min(budget, max(MIN_ROUND, int(GROWTH * len(GS))))
            order = bad[np.argsort(-err[bad], kind="stable")]
            split = _limit_marks(GS, GF, order, budget, E, FE, length)
            if split is None:
                break
            GS, GF, touched = _bisect(GS, GF, *split)  # the next round places the new vertices
            E_old, (E, FE) = E, unique_edges(GF)
            if snapping:
                t = time.perf_counter()
                added = np.arange(len(GS)) >= len(snapped)
                GS, moved = snap_to_features(GS, GF, creases, movable=added, E=E)
                snapped = np.r_[snapped, np.zeros(int(added.sum()), dtype=bool)] | moved
                grid_seconds += time.perf_counter() - t
            known = [_carried(k, touched, E_old, E) for k in known]
            rounds += 1
            say("refine", rounds, 0)
        met = None if max_error is None else bool(met)
        zero_area = [_zero_area_faces(P[i], GF, diag[i]) for i in range(N)]
        # the last round estimated the final grid: its vertex gaps bound the report's distances
        gaps = [k[3] for k in known]

    if measured is None:
        measured = measure(report_only=True, gaps=gaps)
    morphset = MorphSet(names, GF, np.ldexp(np.stack(P), -scale))
    entries = []
    for i, (V, F, S) in enumerate(shapes):
        h, rms, _ = measured[i]
        entries.append(
            {
                "name": names[i],
                "input_vertices": int(len(V)),
                "input_faces": int(len(F)),
                "vertices": int(len(GS)),
                "faces": int(len(GF)),
                "hausdorff": h / diag[i],
                "rms": rms / diag[i],
                "diagonal": float(np.ldexp(diag[i], -scale)),
                "zero_area_faces": zero_area[i],
                "seconds": {k: round(v, 4) for k, v in seconds[i].items()},
            }
        )
    report = {
        "grid": g.spec,
        "grid_vertices": int(len(GS)),
        "grid_faces": int(len(GF)),
        "template": g.template,
        "max_error": max_error,
        "max_vertices": max_vertices,
        "refinement_rounds": rounds,
        "max_error_met": met,
        "error_estimate": estimate,
        "distance_samples": int(samples),
        "feature_angle": float(features) if snapping else None,
        "feature_vertices": int(snapped.sum()),
        "shapes": entries,
        "seconds": {"grid": round(grid_seconds, 4), "total": round(time.perf_counter() - t_start, 4)},
    }
    return morphset, report
