"""From input files to a compatible set: read, check, embed (in parallel), align, remesh or merge.

This is the one path every command that takes raw meshes goes through; inputs that already share
their faces (blend shapes, a saved morph set) skip it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..errors import MultimorphError
from ..mesh.check import require_sphere_topology
from ..mesh.io import read
from ..mesh.repair import repair as repair_mesh
from ..sphere.embed import DEFAULT_METHOD, embed
from .align import DEFAULT_MODE, align_for_remesh, conformal_starts
from .features import FEATURE_ANGLE, check_angle
from .grids import DEFAULT_GRID, early_grid, is_template, require_similar_units
from .landmarks import read_landmarks
from .morphset import MorphSet, load_morphset
from .parallel import parallel_map

CORRESPONDENCES = ("remesh", "merge")
# below this many vertices in all, starting worker processes costs more than it saves
PARALLEL_MIN_VERTICES = 20_000


def unique_names(paths) -> list[str]:
    """Shape names from file stems, with -2, -3, ... added where two stems are equal."""
    names = []
    for path in paths:
        stem, k = Path(path).stem, 2
        name = stem
        while name in names:
            name, k = f"{stem}-{k}", k + 1
        names.append(name)
    return names


def _embed_job(job):
    V, F, method, name, start, info = job
    return embed(V, F, method=method, return_info=info, name=name, start=start)


def embed_all(meshes, names, method=DEFAULT_METHOD, workers=None, progress=None, starts=None, counted=(0, None),
              return_info=True):
    """Sphere maps of N meshes by `method`, in parallel worker processes when that pays; starts: N
    maps (or None) the area method starts from (see `embed`). progress(stage, done, total) counts
    from counted[0] of counted[1] (default N) jobs. Returns N pairs (S_i (n_i, 3), info dict), or
    with return_info False the N maps alone (the info's distortion measures cost ~0.08 s per map
    of 50k vertices)."""
    starts = [None] * len(meshes) if starts is None else list(starts)
    jobs = [(V, F, method, name, s, return_info) for (V, F), name, s in zip(meshes, names, starts)]
    parallel = sum(len(V) for V, _ in meshes) >= PARALLEL_MIN_VERTICES
    first, total = counted[0], counted[1] or len(jobs)
    done = (lambda count: progress("embed", first + count, total)) if progress else None
    return parallel_map(lambda i: _embed_job(jobs[i]), len(jobs), parallel=parallel, done=done, workers=workers,
                        sizes=[len(V) for V, _ in meshes])


def embed_for_alignment(meshes, names, method=DEFAULT_METHOD, align=DEFAULT_MODE, workers=None, progress=None):
    """The sphere maps make_compatible aligns: N pairs (S_i, info), and the shapes' conformal maps
    (N arrays) where the alignment goes through them (area maps, align "auto" or "warp"), else
    None, and whether those are aligned already. Then the conformal maps come first, are aligned
    by their fields, and start the area maps (`align.conformal_starts`), so that the area maps
    agree as their shapes do."""
    if not (align in ("auto", "warp") and method == "area"):
        return embed_all(meshes, names, method=method, workers=workers, progress=progress), None, False
    N = len(meshes)
    conformal = embed_all(meshes, names, method="conformal", workers=workers, progress=progress, counted=(0, 2 * N),
                          return_info=False)
    starts = conformal_starts(meshes, conformal)
    embedded = embed_all(meshes, names, method=method, workers=workers, progress=progress, starts=starts,
                         counted=(N, 2 * N))
    if starts is not None and all(S is not None for S in starts):
        return embedded, starts, True
    return embedded, conformal, False


def make_compatible(
    meshes,
    names,
    correspond="remesh",
    grid=DEFAULT_GRID,
    max_error=None,
    max_vertices=None,
    features=FEATURE_ANGLE,
    align=DEFAULT_MODE,
    landmarks=None,
    strategy=None,
    embed_method=DEFAULT_METHOD,
    workers=None,
    progress=None,
):
    """Make N closed genus-0 meshes compatible. meshes: N pairs (V_i, F_i); landmarks: None or N
    index arrays of equal length. correspond "remesh" samples the aligned maps on one sphere grid
    (grid, max_error, max_vertices, features: the crease angle, see `remesh`); "merge" overlays
    them into an exact supermesh (strategy).
    Every shape, for remesh and merge alike, is first moved rigidly into the first's frame as the
    aligned maps pair them (the motions (R, t), v -> R v + t, are in the report; identities with
    align "none", where the input placement fits as well, and where the motion is small). Merge
    reproduces each moved input exactly, and the report's distances (remesh and merge) are to the
    moved inputs.
    Returns (MorphSet, report dict with per-shape figures and the seconds of every stage)."""
    if correspond not in CORRESPONDENCES:
        raise MultimorphError(f"unknown correspondence '{correspond}'; use one of {', '.join(CORRESPONDENCES)}")
    if len(meshes) < 2:
        raise MultimorphError("at least two shapes are needed to make a compatible set")
    check_angle(features)
    if correspond == "remesh":
        from .remesh import vertex_cap

        grid = early_grid(grid, len(meshes))
        if not is_template(grid):
            vertex_cap(grid, max_error, max_vertices)
    seconds = {}
    start = time.perf_counter()
    # every stage works on shapes far out of the float range's middle scaled by a power of two
    # (`measure.safe_exponent`), which needs the set's shapes in similar units
    require_similar_units(meshes, names)
    embedded, conformal, aligned = embed_for_alignment(meshes, names, method=embed_method, align=align,
                                                       workers=workers, progress=progress)
    maps = [S for S, _ in embedded]
    seconds["embed"] = time.perf_counter() - start

    start = time.perf_counter()
    maps, motions = align_for_remesh(meshes, maps, mode=align, landmarks=landmarks, names=names,
                                     return_motions=True, conformal=conformal, conformal_aligned=aligned)
    # every shape into the first's frame, as the maps pair them, for remesh and merge alike: a
    # blend averages positions. Merge stays exact: a moved input is the same surface.
    meshes = [(V @ R.T + t, F) for (V, F), (R, t) in zip(meshes, motions)]
    seconds["align"] = time.perf_counter() - start

    start = time.perf_counter()
    if correspond == "remesh":
        from .remesh import remesh

        # the aligned maps are checked already (align_for_remesh)
        morphset, report = remesh(meshes, maps, grid=grid, max_error=max_error, max_vertices=max_vertices, names=names,
                                  progress=progress, features=features, check_maps=False)
    else:
        from .merge import DEFAULT_STRATEGY, merge

        morphset, report = merge(meshes, maps, names=names, strategy=strategy or DEFAULT_STRATEGY, progress=progress)
    seconds[correspond] = time.perf_counter() - start
    report["embedding"] = [{"name": name, **info} for name, (_, info) in zip(names, embedded)]
    report["motions"] = [
        {"name": name, "rotation": R.tolist(), "translation": t.tolist()} for name, (R, t) in zip(names, motions)
    ]
    report["seconds_per_stage"] = seconds
    return morphset, report


def load_inputs(paths, landmarks_file=None, repair=False, **options) -> tuple[MorphSet, dict | None]:
    """The compatible set that INPUT... of a command names: a morph set folder, meshes that already
    share their faces (used as they are: blend shapes), or raw closed genus-0 meshes (checked,
    optionally repaired, and made compatible by `make_compatible` with **options).
    Returns (MorphSet, report or None when nothing had to be made compatible)."""
    paths = [Path(p) for p in paths]
    if len(paths) == 1 and paths[0].is_dir():
        return load_morphset(paths[0]), None
    if len(paths) < 2:
        raise MultimorphError(f"{paths[0]}: one mesh is not a set; give two or more meshes or a morph set folder")
    names = unique_names(paths)
    meshes = [read(path) for path in paths]
    V0, F0 = meshes[0]
    if not repair and landmarks_file is None and all(
        len(V) == len(V0) and np.array_equal(F, F0) for V, F in meshes[1:]
    ):
        return MorphSet(names, F0, np.stack([V for V, _ in meshes])), None
    if repair:
        meshes = [repair_mesh(V, F)[:2] for V, F in meshes]
    for (V, F), path in zip(meshes, paths):
        require_sphere_topology(V, F, str(path))
    landmarks = None
    if landmarks_file is not None:
        # keyed by path as given, file name or stem (the names alone would miss "cat.obj")
        landmarks = read_landmarks(landmarks_file, [str(p) for p in paths], [len(V) for V, _ in meshes])
    return make_compatible(meshes, names, landmarks=landmarks, **options)
