"""Topology merging: one exact supermesh of N shapes, by overlaying their sphere maps.

The supermesh has every vertex and every edge of every input, plus the points where their edges
cross on the sphere (see `overlay`); each output reproduces its input surface exactly, because
every supermesh face lies inside one face of each input and its vertices are placed on that face.

Two strategies build the same supermesh (the arrangement of all the inputs' edges does not
depend on the order; faces are triangulated only at the end):
  pairs        the original scheme: merge the maps in pairs, then the pairs in pairs, ... (an odd
               one is carried to the next pass), ceil(log2 N) passes; the merges of one pass run
               in parallel processes.
  incremental  overlay the maps one after the other onto the growing supermesh.

Size prediction: two random maps with total great-arc edge lengths L_a and L_b (radians) cross
about L_a L_b / (2 pi^2) times (Buffon: a random great circle meets an arc of length l with
probability l / pi, and a map's edges are L / (2 pi) great circles' worth), so the supermesh is
expected to have sum n_k + sum_{i<j} L_i L_j / (2 pi^2) vertices.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..errors import MultimorphError
from ..mesh.distance import directed_distances, summarize_distances
from ..mesh.measure import corner_products, cross, safe_exponent
from . import overlay as ov
from .grids import check_shapes, normalize
from .morphset import MorphSet

STRATEGIES = ("pairs", "incremental")
DEFAULT_STRATEGY = "pairs"
DEFAULT_WORKERS = 2
DEFAULT_SAMPLES = 20_000
# a face counts as zero-area (a sliver) when its area is below this times its longest edge squared
# (a height below ~2e-12 of its length: collinear up to rounding), whatever its size
ZERO_AREA = 1e-12


@dataclass(frozen=True)
class Supermesh:
    """The merged mesh: F (m, 3) faces shared by all inputs, P (N, n, 3) every vertex's position on
    every input, labels (n, N, 2) what each vertex is for each input (kind: 0 vertex, 1 on an
    edge, 2 inside a face; and that vertex's, edge's or face's index in the input), polygons (the
    arrangement's face count before triangulation), retries (overlays recomputed exactly),
    passes (the overlays of each pass, as lists of input-index tuples), pass_seconds (wall time of
    each pass), seconds per stage."""

    F: np.ndarray
    P: np.ndarray
    labels: np.ndarray
    polygons: int
    retries: int
    passes: list
    pass_seconds: list
    seconds: dict


def _check_inputs(meshes, maps, names):
    if len(meshes) < 2:
        raise MultimorphError(f"merge: {len(meshes)} shape given; merging needs at least two")
    names, shapes = check_shapes("merge", meshes, maps, names)
    return names, [(V, F) for V, F, _ in shapes], [S for _, _, S in shapes]


# the worker processes of the pairs strategy hold the inputs once, from their initializer
_WORKER_INPUTS = None


def _init_worker(ctx):
    global _WORKER_INPUTS
    _WORKER_INPUTS = ctx
    try:
        # a fresh worker otherwise returns every large temporary array to the kernel and faults its
        # pages in again for the next one (about a fifth of a cold overlay's time, glibc only)
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, (1 << 31) - 1)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def _overlay_job(args):
    M1, M2, tau, final = args
    M = ov.overlay(_WORKER_INPUTS, M1, M2, tau, final)
    if M.derived is not None:
        M.derived._tree = None
    return M


def _light(M):
    """M without its cached incidences, for sending to another process (they are recomputed)."""
    from dataclasses import replace

    return replace(M, derived=None)


def _pool(workers, ctx):
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else None)
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(ctx,))


def merge_maps(ctx, strategy=DEFAULT_STRATEGY, workers=DEFAULT_WORKERS, tau=ov.TAU, progress=None):
    """The overlay (a PolyMap) of all inputs of ctx by one strategy, the passes it took (lists of
    (inputs, inputs) pairs) and each pass's wall time."""
    say = progress or (lambda stage, done, total: None)
    N = len(ctx.V)
    if strategy == "incremental":
        M = ov.input_map(ctx, 0)
        passes, seconds = [], []
        for k in range(1, N):
            t = time.perf_counter()
            M = ov.overlay(ctx, M, ov.input_map(ctx, k), tau, final=k == N - 1)
            passes.append([(tuple(range(k)), (k,))])
            seconds.append(time.perf_counter() - t)
            say("overlay", k, N - 1)
        return M, passes, seconds
    if strategy != "pairs":
        raise MultimorphError(f"merge: unknown strategy '{strategy}'; use one of {', '.join(STRATEGIES)}")
    level = [ov.input_map(ctx, k) for k in range(N)]
    passes, seconds, done, total = [], [], 0, N - 1
    pool = None
    try:
        while len(level) > 1:
            t = time.perf_counter()
            pairs = [(level[i], level[i + 1]) for i in range(0, len(level) - 1, 2)]
            carry = [level[-1]] if len(level) % 2 else []
            final = len(level) == 2
            passes.append([(a.inputs, b.inputs) for a, b in pairs])
            if len(pairs) > 1 and workers > 1:
                if pool is None:
                    pool = _pool(workers, ctx)
                jobs = [(_light(a), _light(b), tau, final) for a, b in pairs]
                results = []
                for M in pool.map(_overlay_job, jobs):
                    results.append(M)
                    done += 1
                    say("overlay", done, total)
            else:
                results = []
                for a, b in pairs:
                    results.append(ov.overlay(ctx, a, b, tau, final))
                    done += 1
                    say("overlay", done, total)
            level = results + carry
            seconds.append(time.perf_counter() - t)
    finally:
        if pool is not None:
            pool.shutdown()
    return level[0], passes, seconds


def supermesh(meshes, maps, strategy=DEFAULT_STRATEGY, workers=DEFAULT_WORKERS, tau=ov.TAU, progress=None) -> Supermesh:
    """The exact supermesh of N >= 2 closed genus-0 shapes (V_k (n_k, 3), F_k (m_k, 3)) with
    fold-free, aligned sphere maps S_k (n_k, 3), without checking the inputs (see `merge`)."""
    t0 = time.perf_counter()
    ctx = ov.build_inputs(meshes, maps)
    t1 = time.perf_counter()
    M, passes, pass_seconds = merge_maps(ctx, strategy, workers, tau, progress)
    t2 = time.perf_counter()
    P = ov.positions(ctx, M)
    t3 = time.perf_counter()
    F = ov.triangulate(M, P)
    t4 = time.perf_counter()
    labels = np.stack([M.fk.astype(np.int64), M.fid], axis=2)
    seconds = {"inputs": t1 - t0, "overlay": t2 - t1, "positions": t3 - t2, "triangulate": t4 - t3}
    return Supermesh(F, P, labels, len(M.poly), M.retries, passes, pass_seconds, seconds)


def great_arc_length(S, F) -> float:
    """Total great-arc length (radians) of the edges of the sphere map S (n, 3), F (m, 3)."""
    S = normalize(S)
    E = ov._unique_edges(np.asarray(F, dtype=np.int64))
    a, b = S[E[:, 0]], S[E[:, 1]]
    return float(np.arctan2(np.linalg.norm(cross(a, b), axis=1), np.einsum("ij,ij->i", a, b)).sum())


def predicted_vertices(counts, lengths) -> tuple[float, float]:
    """(crossings, vertices) expected for maps with the vertex counts and total edge lengths given."""
    L = np.asarray(lengths, dtype=np.float64)
    crossings = float((L.sum() ** 2 - (L**2).sum()) / 2 / (2 * np.pi**2))
    return crossings, float(np.sum(counts)) + crossings


def _face_measures(V, F):
    """Smallest angle (degrees) and number of zero-area faces (see ZERO_AREA) of V (n, 3), F (m, 3)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    longest = np.max([((b - a) ** 2).sum(axis=1), ((c - b) ** 2).sum(axis=1), ((a - c) ** 2).sum(axis=1)], axis=0)
    dots, two_area = corner_products(V, F)
    angles = np.degrees(np.arctan2(two_area[:, None], dots))
    return float(np.min(angles)), int(np.count_nonzero(0.5 * two_area <= ZERO_AREA * longest))


def merge(
    meshes,
    maps,
    names=None,
    strategy: str = DEFAULT_STRATEGY,
    workers: int = DEFAULT_WORKERS,
    tau: float = ov.TAU,
    samples: int = DEFAULT_SAMPLES,
    distances: bool = True,
    progress=None,
):
    """Merge N >= 2 shapes into one exact supermesh through their sphere maps.

    meshes: N pairs (V_k (n_k, 3), F_k (m_k, 3)), closed genus-0, outward; maps: N sphere maps
    S_k (n_k, 3), fold-free and already aligned with each other. strategy: "pairs" (balanced
    passes, parallel in `workers` processes) or "incremental". tau: snap distance (radians) for
    rounding-level degeneracies (0: exact predicates only). samples: area samples per surface for
    the Hausdorff distances (0: vertices only); distances=False skips them (hausdorff and rms are
    then None). progress: called as progress(stage, done, total).

    Returns (MorphSet(names, F (m, 3), P (N, n, 3)), report dict). The report (JSON-ready) has
    strategy, workers, tau, vertices, faces, polygons, input_vertices (sum over inputs),
    shared_vertices (input vertices welded to another input's), crossings, edge_lengths (each
    map's total great-arc edge length, radians), predicted_crossings, predicted_vertices,
    size_ratio (vertices / predicted), passes (the merges of each pass, as pairs of input-index
    lists), pass_seconds, exact_retries, distance_samples, per shape in
    `shapes`: name, input_vertices, input_faces, diagonal, hausdorff and rms (relative to the
    diagonal), all_vertices_present, min_angle_deg, zero_area_faces (slivers: area below
    ZERO_AREA times the longest edge squared); and seconds."""
    t_start = time.perf_counter()
    if strategy not in STRATEGIES:
        raise MultimorphError(f"merge: unknown strategy '{strategy}'; use one of {', '.join(STRATEGIES)}")
    if not (isinstance(workers, (int, np.integer)) and workers >= 1):
        raise MultimorphError(f"merge: workers must be a positive integer, got {workers!r}")
    if not (np.isfinite(tau) and tau >= 0):
        raise MultimorphError(f"merge: tau must be a non-negative number of radians, got {tau!r}")
    names, meshes, maps = _check_inputs(meshes, maps, names)
    # as in `remesh`: far out of the float range's middle, worked on scaled by a power of two
    scale = safe_exponent(*(V for V, _ in meshes))
    meshes = [(np.ldexp(V, scale), F) for V, F in meshes]
    say = progress or (lambda stage, done, total: None)
    t_check = time.perf_counter() - t_start
    sm = supermesh(meshes, maps, strategy, int(workers), float(tau), progress)
    morphset = MorphSet(names, sm.F, np.ldexp(sm.P, -scale))
    n = sm.P.shape[1]
    kinds = sm.labels[:, :, 0]
    lengths = [great_arc_length(S, F) for S, (_, F) in zip(maps, meshes)]
    counts = [len(V) for V, _ in meshes]
    crossings_pred, vertices_pred = predicted_vertices(counts, lengths)
    is_input_vertex = (kinds == ov.VERTEX).any(axis=1)
    entries = []
    t = time.perf_counter()
    for k, (name, (V, F)) in enumerate(zip(names, meshes)):
        diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) or 1.0
        h = rms = None
        if distances:
            d_out, _, _ = directed_distances(sm.P[k], sm.F, V, F, samples)
            d_in, _, _ = directed_distances(V, F, sm.P[k], sm.F, samples)
            h, rms = summarize_distances(d_out, n, d_in, len(V))
        present = np.zeros(len(V), dtype=bool)
        present[sm.labels[kinds[:, k] == ov.VERTEX, k, 1]] = True
        min_angle, zero = _face_measures(sm.P[k], sm.F)
        entries.append(
            {
                "name": name,
                "input_vertices": int(len(V)),
                "input_faces": int(len(F)),
                "diagonal": float(np.ldexp(diag, -scale)),
                "hausdorff": None if h is None else h / diag,
                "rms": None if rms is None else rms / diag,
                "all_vertices_present": bool(present.all()),
                "min_angle_deg": min_angle,
                "zero_area_faces": zero,
            }
        )
        say("distance", k + 1, len(names))
    t_distance = time.perf_counter() - t
    report = {
        "strategy": strategy,
        "workers": int(workers),
        "tau": float(tau),
        "vertices": int(n),
        "faces": int(len(sm.F)),
        "polygons": int(sm.polygons),
        "input_vertices": int(sum(counts)),
        "shared_vertices": int((kinds == ov.VERTEX).sum() - is_input_vertex.sum()),
        "crossings": int((~is_input_vertex).sum()),
        "edge_lengths": lengths,
        "predicted_crossings": crossings_pred,
        "predicted_vertices": vertices_pred,
        "size_ratio": n / vertices_pred,
        "passes": [[[list(a), list(b)] for a, b in p] for p in sm.passes],
        "pass_seconds": [round(t, 4) for t in sm.pass_seconds],
        "exact_retries": int(sm.retries),
        "distance_samples": int(samples) if distances else None,
        "shapes": entries,
        "seconds": {
            "check": round(t_check, 4),
            **{k: round(v, 4) for k, v in sm.seconds.items()},
            "distance": round(t_distance, 4),
            "total": round(time.perf_counter() - t_start, 4),
        },
    }
    return morphset, report
