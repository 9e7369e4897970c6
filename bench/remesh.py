"""Benchmark of compatible remeshing: point location speed and accuracy on the common grids.

Five tables. Location and synthetic accuracy use star-shaped shapes (sphere vertices moved
radially by a smooth r(direction)), whose radial projection S = V / |V| is an exact sphere map,
so they measure the remesh stage alone. The accuracy table embeds real meshes and aspect-10
samples by the default method and remeshes each on the uniform icosphere and on the adaptive
grid with the same vertex count. The creases table remeshes shapes with sharp edges with the
grid's vertices moved onto their creases (the default, features 60) and without (0). The time
table takes 8 sample meshes of ~50k vertices through make_compatible to ico:6, and remeshes their
aligned maps at the default grid too. Goals (issue 4): location <= 0.2 s per mesh for 40,962
grid points; Hausdorff <= 0.5 % of the diagonal at 10,242 vertices on smooth meshes, <= 1 % on hammer and
aspect-10 shapes, <= 0.25 % / 0.5 % at 40,962; 8 x 50k vertices to ico:6 in <= 20 s with
embedding, <= 3 s without (medians of --runs runs, default 3).

    nice .venv/bin/python bench/remesh.py [--quick] [--only location|synthetic|accuracy|creases|time] [--runs K]
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from multimorph.correspond.grids import DEFAULT_GRID, icosphere, normalize, uv_sphere
from multimorph.correspond.locate import build_index, locate
from multimorph.correspond.remesh import remesh
from multimorph.samples import random_sphere, star

REPEATS = 5


def best_of(fn):
    wall, cpu = [], []
    for _ in range(REPEATS):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return min(wall), min(cpu)


def bench_location():
    print("point location: 40,962 points (ico:6) on a 50,000-face map, best of", REPEATS)
    print(f"  {'map':34s} {'index s':>8s} {'locate s':>9s} {'total s':>8s} {'cpu s':>7s}")
    S, F = random_sphere(25002, 1, axes=True)
    G, _ = icosphere(6)
    for label, A in [
        ("random Delaunay", np.eye(3)),
        ("stretched 1 : 0.3 : 0.1 (thin faces)", np.diag([1.0, 0.3, 0.1])),
    ]:
        M = normalize(S @ A.T)
        index_s, _ = best_of(lambda: build_index(M, F))
        index = build_index(M, F)
        locate_s, _ = best_of(lambda: locate(M, F, G, index=index))
        total, cpu = best_of(lambda: locate(M, F, G))
        print(f"  {label:34s} {index_s:8.3f} {locate_s:9.3f} {total:8.3f} {cpu:7.3f}")


def bench_accuracy():
    shapes = [
        ("ico:5 rotated, r0", icosphere(5)),
        ("random 16k vertices, r1", random_sphere(16000, 2, axes=True)),
        ("uv 200x100, r2", uv_sphere(200, 100)),
        ("random 25k vertices, r3", random_sphere(25002, 3, axes=True)),
    ]
    meshes, maps, names = [], [], []
    for k, (label, (S, F)) in enumerate(shapes):
        if k == 0:
            q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
            S = S @ q.T
        meshes.append(star(S, F, k))
        maps.append(S)
        names.append(label)
    for grid, max_error in [("ico:5", None), ("ico:6", None), ("uv:256x128", None), ("ico:3", 0.001)]:
        t = time.perf_counter()
        ms, report = remesh(meshes, maps, grid=grid, max_error=max_error, names=[f"s{i}" for i in range(4)])
        total = time.perf_counter() - t
        title = grid if max_error is None else f"{grid} --max-error {max_error}"
        print(f"\n{title}: {ms.P.shape[1]} vertices, {len(ms.F)} faces, {total:.1f} s for 4 shapes"
              + (f", {report['refinement_rounds']} refinement rounds" if max_error else ""))
        print(f"  {'shape':26s} {'in faces':>8s} {'Hausdorff %':>11s} {'RMS %':>8s} {'zero-area':>9s}"
              f" {'locate s':>8s} {'refine s':>8s} {'dist s':>7s}")
        for name, e in zip(names, report["shapes"]):
            s = e["seconds"]
            print(f"  {name:26s} {e['input_faces']:8d} {100 * e['hausdorff']:11.4f} {100 * e['rms']:8.4f}"
                  f" {e['zero_area_faces']:9d} {s['locate']:8.3f} {s['refine']:8.3f} {s['distance']:7.3f}")


GENUS0 = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "genus0"
# (label, source, goal at ico:5 / adaptive:10242, goal at ico:6 / adaptive:40962); goals of issue 4
SMOOTH = ("spot", "decimated-max", "bunny", "armadillo", "hand_closed", "fandisk")
ACCURACY_SHAPES = (
    [(name, GENUS0 / f"{name}.obj", 0.005, 0.0025) for name in SMOOTH]
    + [("hammer", GENUS0 / "hammer.obj", 0.01, 0.005)]
    + [(f"{name} aspect 10", name, 0.01, 0.005) for name in ("capsule", "pin", "hose")]
)
QUICK_SHAPES = ("spot", "bunny", "hand_closed", "pin aspect 10")


def _load(source):
    from multimorph.mesh.io import read
    from multimorph.samples import make

    return read(source) if isinstance(source, Path) else make(source, aspect=10.0)


def bench_real_meshes(quick=False):
    """Hausdorff distance of real meshes and elongated samples, each embedded by the default
    method and remeshed alone, on the uniform icosphere and on the adaptive grid of the same size."""
    from multimorph.sphere.embed import DEFAULT_METHOD, embed

    levels = [("ico:5", "adaptive:10242", 2)] + ([] if quick else [("ico:6", "adaptive:40962", 3)])
    print(f"\nreal meshes and aspect-10 samples, embedded by '{DEFAULT_METHOD}', remeshed alone: two-sided "
          "Hausdorff % of the bounding-box diagonal")
    head = "".join(f" {u:>8s} {a:>15s} {'goal':>6s}" for u, a, _ in levels)
    print(f"  {'mesh':18s} {'vertices':>8s} {'embed s':>7s}{head} {'adaptive s':>10s}")
    worst = {}
    for label, source, *goals in ACCURACY_SHAPES:
        if quick and label not in QUICK_SHAPES:
            continue
        V, F = _load(source)
        t = time.perf_counter()
        S = embed(V, F)
        t_embed = time.perf_counter() - t
        cells, t_adaptive = [], 0.0
        for uniform, adaptive, goal_index in levels:
            goal = goals[goal_index - 2]
            hu = remesh([(V, F)], [S], grid=uniform)[1]["shapes"][0]["hausdorff"]
            t = time.perf_counter()
            ms, report = remesh([(V, F)], [S], grid=adaptive)
            t_adaptive = time.perf_counter() - t
            ha = report["shapes"][0]["hausdorff"]
            worst.setdefault((uniform, goal), [0.0, 0.0])
            w = worst[(uniform, goal)]
            w[0], w[1] = max(w[0], hu), max(w[1], ha)
            cells.append(f" {100 * hu:8.3f} {100 * ha:9.3f} {'ok' if ha <= goal else 'MISS':>5s} {100 * goal:6.2f}")
        print(f"  {label:18s} {len(V):8d} {t_embed:7.2f}{''.join(cells)} {t_adaptive:10.2f}", flush=True)
    print("  (adaptive s: the last adaptive grid's remesh, distances included)")
    for (uniform, goal), (hu, ha) in worst.items():
        print(f"  {uniform} goal <= {100 * goal:.2f} %: worst uniform {100 * hu:.3f} % "
              f"({'meets' if hu <= goal else 'misses'}), worst adaptive {100 * ha:.3f} % "
              f"({'meets' if ha <= goal else 'misses'})")


CREASE_SHAPES = ("cube", "cylinder", "prism", "glass", "letter_g")


def bench_creases(quick=False):
    """Hausdorff and RMS distance of shapes with sharp edges remeshed with the grid's vertices
    moved onto their creases and without: the demo's three shapes as one set, sharp-edged samples
    and fandisk alone, at ico:5 and the default grid."""
    from multimorph.correspond.align import align_for_remesh
    from multimorph.correspond.compatible import embed_for_alignment
    from multimorph.correspond.features import FEATURE_ANGLE
    from multimorph.mesh.io import read
    from multimorph.samples import make
    from multimorph.sphere.embed import embed

    print(f"\ncreases: two-sided Hausdorff / RMS % of the bounding-box diagonal, the grid's vertices moved onto the "
          f"creases (features {FEATURE_ANGLE:g}) or not (0)")
    print(f"  {'mesh':26s} {'grid':>15s} {'Hausdorff 0':>11s} {f'{FEATURE_ANGLE:g}':>7s} {'RMS 0':>8s} "
          f"{f'{FEATURE_ANGLE:g}':>8s} {'moved':>6s} {'s 0':>6s} {'s':>6s}  (moved, s: the grid vertices moved and "
          "the remesh's seconds)")
    demo = ["cube", "sphere", "cylinder"]
    meshes = [make(name, 24) for name in demo]
    embedded, conformal, aligned = embed_for_alignment(meshes, demo)
    cases = [("demo set: " + ", ".join(demo), meshes, align_for_remesh(meshes, [S for S, _ in embedded],
                                                                       conformal=conformal, conformal_aligned=aligned))]
    for name in CREASE_SHAPES[: 2 if quick else None]:
        V, F = make(name)
        cases.append((name, [(V, F)], [embed(V, F)]))
    if not quick:
        V, F = read(GENUS0 / "fandisk.obj")
        cases.append(("fandisk", [(V, F)], [embed(V, F)]))
    for label, meshes, maps in cases:
        for grid in ("ico:5", DEFAULT_GRID):
            runs = {}
            for features in (0, FEATURE_ANGLE):
                t = time.perf_counter()
                report = remesh(meshes, maps, grid=grid, features=features)[1]
                runs[features] = report, time.perf_counter() - t
            (r0, t0), (r1, t1) = runs[0], runs[FEATURE_ANGLE]
            for i, (a, b) in enumerate(zip(r0["shapes"], r1["shapes"])):
                shape = label if len(meshes) == 1 else f"demo set: {demo[i]}"
                # the set's vertex count moved and seconds on its first row
                tail = f"{r1['feature_vertices']:6d} {t0:6.2f} {t1:6.2f}" if i == 0 else ""
                print(f"  {shape:26s} {grid:>15s} {100 * a['hausdorff']:11.3f} {100 * b['hausdorff']:7.3f} "
                      f"{100 * a['rms']:8.4f} {100 * b['rms']:8.4f} {tail}", flush=True)


# 8 sample shapes at about 50,000 vertices each (resolution found from the count at 128)
TIME_SHAPES = ("capsule", "pin", "glass", "hose", "cylinder", "prism", "cube", "sphere")
TIME_VERTICES = 50_000
GOAL_WITH_EMBED = 20.0
GOAL_WITHOUT = 3.0
TIME_RUNS = 3


def _spread(values) -> str:
    """'median s (min-max, median of N)' of a list of seconds ('median s' for one)."""
    return (f"{np.median(values):6.2f} s" if len(values) == 1 else
            f"{np.median(values):6.2f} s ({min(values):.2f}-{max(values):.2f}, median of {len(values)})")


def _verdict(seconds, goal, count) -> str:
    """Whether a time for `count` meshes meets a goal stated for all 8."""
    if count != len(TIME_SHAPES):
        return "partial run"
    return "meets" if seconds <= goal else "misses"


def bench_time(quick=False, runs=TIME_RUNS):
    """8 meshes of ~50k vertices to ico:6 through make_compatible (embedding, area and conformal
    maps, in worker processes on both cores, alignment, remesh with distances), and the same
    without the embedding; medians of `runs` runs, since this machine's speed drifts by a quarter
    within minutes."""
    import os

    from multimorph.correspond.align import align_for_remesh
    from multimorph.correspond.compatible import embed_for_alignment, make_compatible
    from multimorph.correspond.remesh import resample
    from multimorph.samples import make

    count = 3 if quick else len(TIME_SHAPES)
    meshes = []
    for name in TIME_SHAPES[:count]:
        n128 = len(make(name, 128)[0])
        meshes.append(make(name, int(round(128 * (TIME_VERTICES / n128) ** 0.5))))
    names = list(TIME_SHAPES[:count])
    print(f"\ntime: {count} sample meshes of {min(len(V) for V, _ in meshes)}-{max(len(V) for V, _ in meshes)} "
          f"vertices to ico:6, {os.cpu_count()} cores, {runs} runs")
    totals, stages = [], {"embed": [], "align": [], "remesh": []}
    for _ in range(runs):
        t = time.perf_counter()
        _, report = make_compatible(meshes, names, grid="ico:6")
        totals.append(time.perf_counter() - t)
        for stage, sec in stages.items():
            sec.append(report["seconds_per_stage"][stage])
    print(f"  with embedding: {_spread(totals)} (embed {np.median(stages['embed']):.2f}, align "
          f"{np.median(stages['align']):.2f}, remesh {np.median(stages['remesh']):.2f}); goal <= "
          f"{GOAL_WITH_EMBED:.0f} s for 8: {_verdict(np.median(totals), GOAL_WITH_EMBED, count)}")

    # what the embedding stage hands on: area maps, started from the conformal maps aligned by
    # their fields (that search is part of the embedding, as the area maps' starts)
    done, conformal, conformal_aligned = embed_for_alignment(meshes, names)
    maps = [S for S, _ in done]
    G = icosphere(6)[0]
    t_align, t_remesh, t_locate, t_default = [], [], [], []
    for _ in range(runs):
        t = time.perf_counter()
        aligned = align_for_remesh(meshes, maps, conformal=conformal, conformal_aligned=conformal_aligned)
        t_align.append(time.perf_counter() - t)
        # as make_compatible remeshes the aligned maps: not checked again
        t = time.perf_counter()
        remesh(meshes, aligned, grid="ico:6", check_maps=False)
        t_remesh.append(time.perf_counter() - t)
        t = time.perf_counter()
        remesh(meshes, aligned, grid=DEFAULT_GRID, check_maps=False)
        t_default.append(time.perf_counter() - t)
        t = time.perf_counter()
        for (V, F), S in zip(meshes, aligned):
            resample(V, F, S, G, index=build_index(S, F))
        t_locate.append(time.perf_counter() - t)
    without = [a + r for a, r in zip(t_align, t_remesh)]
    print(f"  without embedding: {_spread(without)} (align {np.median(t_align):.2f} given the aligned conformal maps, "
          f"remesh {np.median(t_remesh):.2f}, in worker processes, with the grid moved onto the creases and the "
          f"report's distances; locating and placing all grid points alone, one mesh after another: "
          f"{np.median(t_locate):.2f}); goal <= {GOAL_WITHOUT:.0f} s "
          f"for 8: {_verdict(np.median(without), GOAL_WITHOUT, count)}")
    print(f"  point location: {np.median(t_locate) / count:.3f} s per mesh for {len(G)} grid points (goal <= 0.2 s)")
    print(f"  remesh at the default grid {DEFAULT_GRID} (refined where the shapes need it), given the aligned maps: "
          f"{_spread(t_default)} (no goal)")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer shapes, no ico:6 accuracy, 3 meshes timed")
    ap.add_argument("--only", choices=("location", "synthetic", "accuracy", "creases", "time"), help="run one table")
    ap.add_argument("--runs", type=int, default=TIME_RUNS, help=f"runs of the time table (median; default {TIME_RUNS})")
    args = ap.parse_args()
    if args.only in (None, "location"):
        bench_location()
    if args.only in (None, "synthetic"):
        bench_accuracy()
    if args.only in (None, "accuracy"):
        bench_real_meshes(args.quick)
    if args.only in (None, "creases"):
        bench_creases(args.quick)
    if args.only in (None, "time"):
        bench_time(args.quick, max(1, args.runs))
