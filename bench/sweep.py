"""Sweep of the pipeline's options: every embedding method with every alignment, on the sample
shapes (two resolutions, and capsule, pin and hose at aspect 10 and 30) and the smaller real
meshes, each remeshed with a sphere at ico:3 (and merged, for the auto alignment of meshes under
8,000 vertices); then three sets of shapes through every grid kind and alignment, with and
without --max-error. Prints each combination that fails, with its error, and the counts: a
combination may fail only with an error that says what to do (as conformal and Tutte maps of
long shapes do: their ends are squeezed below the float spacing), never with a traceback.

    nice .venv/bin/python bench/sweep.py [--quick]   (--quick: 198 combinations in 10 minutes here;
    the whole sweep about 25: the failing combinations spend minutes trying to untangle)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from multimorph.correspond.compatible import make_compatible
from multimorph.errors import MultimorphError
from multimorph.mesh.io import read
from multimorph.samples import SHAPES, make

GENUS0 = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "genus0"
REAL = ("spot", "bunny", "decimated-max", "fandisk", "hand_closed")
METHODS = ("area", "conformal", "tutte")
ALIGNMENTS = ("none", "rigid", "auto")
GRIDS = ("ico:4", "uv:64x32", "template:0", "template:1", "adaptive:4000")
MERGE_MAX_VERTICES = 8000


def shapes(quick):
    """(label, V, F) of every shape of the first part."""
    resolutions = (32,) if quick else (32, 64)
    for name in SHAPES:
        for res in resolutions:
            yield f"{name}@{res}", *make(name, res)
    for name in ("capsule", "pin", "hose"):
        for aspect in (10.0, 30.0):
            yield f"{name} 1:{aspect:g}", *make(name, 32, aspect=aspect)
    for name in () if quick else REAL:
        yield name, *read(GENUS0 / f"{name}.obj")


def attempt(label, meshes, **options):
    """None if make_compatible succeeds on the meshes with these options, else its error."""
    try:
        ms, _ = make_compatible(meshes, [f"{label}-{i}" for i in range(len(meshes))], **options)
    except MultimorphError as exc:
        return exc
    if not np.isfinite(ms.P).all():
        return MultimorphError("non-finite positions in the result")
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one resolution, no real meshes, no grid part")
    args = ap.parse_args()
    start = time.perf_counter()
    ball = make("sphere", 16)
    tried, failed = 0, []
    print("part 1: every method and alignment, each shape remeshed with a sphere at ico:3")
    for label, V, F in shapes(args.quick):
        for method in METHODS:
            for align in ALIGNMENTS:
                runs = [("remesh", {"grid": "ico:3"})]
                if align == "auto" and len(V) <= MERGE_MAX_VERTICES:
                    runs.append(("merge", {}))
                for correspond, extra in runs:
                    tried += 1
                    error = attempt(label, [(V, F), ball], correspond=correspond, align=align,
                                    embed_method=method, **extra)
                    if error is not None:
                        failed.append(f"{label} {method} --align {align} {correspond}: {error}")
                        print(f"  fails: {failed[-1]}", flush=True)
    if not args.quick:
        print("part 2: every grid and alignment, with and without --max-error 0.01, default method")
        sets = [("spot+bunny", [read(GENUS0 / "spot.obj"), read(GENUS0 / "bunny.obj")]),
                ("bunny+fandisk+pin", [read(GENUS0 / "bunny.obj"), read(GENUS0 / "fandisk.obj"),
                                       make("pin", 32, aspect=10.0)]),
                ("cube+sphere", [make("cube", 24), make("sphere", 24)])]
        for label, meshes in sets:
            for grid in GRIDS:
                for align in ALIGNMENTS + ("warp",):
                    for bound in ({}, {"max_error": 0.01, "max_vertices": 20000}):
                        if grid.startswith("template") and bound:
                            continue
                        tried += 1
                        error = attempt(label, meshes, grid=grid, align=align, **bound)
                        if error is not None:
                            failed.append(f"{label} --grid {grid} --align {align} {bound}: {error}")
                            print(f"  fails: {failed[-1]}", flush=True)
    print(f"\n{tried} combinations, {len(failed)} refused with an error, 0 crashed, "
          f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
