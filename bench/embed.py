"""Benchmark of the sphere embedding (`multimorph.embed`), printed next to the goals of issue 3.

Part 1: every mesh of shared/meshes/genus0, every sample shape (capsule, pin and hose also at
aspect 10 and 30) and the 1:1:10 and 1:1:30 ellipsoids (a 20,480-face icosphere scaled, the
cases on which the published fast spherical conformal map folds), armadillo split 4:1 at its
edge midpoints (58,342 vertices: a real scan at the size of the time goal) and two lion poses of
shared/meshes/blendsets (limbs) x every method: vertices,
folds, coverage error, mean/max angle distortion, mean |log area ratio|, seconds, fallback.
Part 2: time against size on a bumpy sphere (a geodesic icosphere of frequency f has 10 f² + 2
vertices, so any size can be made) from 50k to 500k vertices, median of 3 runs at 50k, and the
fitted exponent of seconds ~ vertices^k. Seconds are wall clock of embed() (input checks, map,
verification; not the quality report); CPU seconds (of the same, the report's measured again and
subtracted) are printed too, since a busy machine slows wall clock.
Part 3 (in a full run): for the smooth meshes of the angle goal, the conformal map's mean angle
distortion next to the published fast spherical conformal map's (`published_conformal`, the
authors' MATLAB steps redone here) and the lowest that minimizing the corner angles' differences
directly reaches from it (scipy's least_squares, robust soft-L1 loss, every vertex free on the
sphere, folds allowed): how much lower any sphere map near the conformal one gets on these
triangulations.
Part 4 (in a full run; alone with --shuffled): the smooth genus-0 meshes and all lion poses with
their vertices and faces shuffled (two seeds), through the area map: its starts depend on the
vertex order (the band map's poles), so a shuffle takes other paths through it.
Part 5 (alone with --factors): the sparse factorizations the maps spend their time on, of the graph
Laplacian of half a mesh (its vertices below the median x, held at the rest: the Dirichlet problem
of a chart), by each solver: LDL^T (QDLDL, `sphere.sparse.LDL`, which the area map uses below
ND_MIN_SIZE unknowns), SuperLU in minimum degree and in the nested-dissection order
(`sphere.sparse.Factor`), and cholespy's CHOLMOD; best of 3 (of 1 above 100k unknowns), for the
armadillo, the armadillo split 4:1, igea and a geodesic sphere of 655k vertices.
Run: python bench/embed.py [--quick] [--full] [--only NAMES] [--methods NAMES] [--runs K]
[--no-scaling] [--angle-floor] [--shuffled] [--factors] (--quick: no igea nor the split armadillo,
sizes to 100k; --full: also the area map at 500k vertices, which takes minutes; --only: part 1 only
for the meshes whose name contains one of the comma-separated words, "none" for no mesh; --methods:
comma-separated subset of the methods; --runs: runs at 50k for the median, default 3;
--angle-floor: part 3 alone; --shuffled: part 4 alone; --factors: part 5 alone).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import multimorph
from multimorph import samples
from multimorph.correspond.grids import normalize
from multimorph.mesh.measure import corner_angles
from multimorph.sphere import quality
from multimorph.sphere.embed import METHODS

ROOT = Path(__file__).resolve().parents[1]
GENUS0 = ROOT.parent / "shared" / "meshes" / "genus0"
LIONS = ROOT.parent / "shared" / "meshes" / "blendsets" / "sumner-lion-poses"
SMOOTH = {"spot", "bunny", "decimated-max", "armadillo"}
GOALS = {
    "conformal": "0 folds; angle mean <= 1.5 deg on smooth meshes; <= 0.5 s at 50k",
    "area": "0 folds; area <= 0.05; <= 3 s at 50k",
    "tutte": "0 folds",
}


# cpu seconds at 50k vertices (scaled linearly to the bumpy sphere's size)
TIME_GOALS = {"conformal": 0.5, "area": 3.0}


def bumpy(V):
    """A smooth star-shaped surface over the unit-sphere points V."""
    rng = np.random.default_rng(7)
    c = rng.normal(size=(8, 3))
    c /= np.linalg.norm(c, axis=1)[:, None]
    h = rng.uniform(-0.3, 0.6, size=8)
    r = np.exp(sum(hk * np.exp(-np.sum((V - ck) ** 2, axis=1) / 0.3) for ck, hk in zip(c, h)))
    return V * r[:, None] * np.array([1.0, 1.0, 1.4])


def ellipsoid(c):
    V, F = samples.geodesic_sphere(32)  # 10,242 vertices and 20,480 faces, as in the reference's figures
    return V * np.array([1.0, 1.0, c]), F


def split4(V, F):
    """Every triangle of F split into 4 at its edge midpoints, (V2, F2): the same surface, 4x the
    faces, with its slivers and thin parts intact (unlike a remeshing)."""
    n = len(V)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key, inv = np.unique(E.min(axis=1) * n + E.max(axis=1), return_inverse=True)
    V2 = np.vstack([V, 0.5 * (V[key // n] + V[key % n])])
    m01, m12, m20 = (n + inv.reshape(3, -1))
    F2 = np.concatenate([np.stack([F[:, 0], m01, m20], 1), np.stack([m01, F[:, 1], m12], 1),
                         np.stack([m20, m12, F[:, 2]], 1), np.stack([m01, m12, m20], 1)])
    return V2, F2


def meshes(quick, words=None):
    def wanted(name):
        return words is None or any(w in name for w in words)

    for path in sorted(GENUS0.iterdir()):
        if quick and path.stat().st_size > 5_000_000 or not wanted(path.stem):
            continue
        yield path.stem, *multimorph.read(path)
    # a real scan at the size of the time goal (58,342 vertices): slower than the bumpy sphere
    if not quick and wanted("armadillo split 4:1"):
        yield "armadillo split 4:1", *split4(*multimorph.read(GENUS0 / "armadillo.obj"))
    for name in samples.SHAPES:
        if wanted(f"sample {name}"):
            yield f"sample {name}", *samples.make(name)
    for name in ("capsule", "pin", "hose"):
        for aspect in (10.0, 30.0):
            if wanted(f"sample {name} 1:{aspect:g}"):
                yield f"sample {name} 1:{aspect:g}", *samples.make(name, 32, aspect)
    for c in (10.0, 30.0):
        if wanted(f"ellipsoid 1:1:{c:g}"):
            yield f"ellipsoid 1:1:{c:g}", *ellipsoid(c)
    # beyond the list: a body with four legs, a tail and a mane, in the poses whose limbs
    # the area map's start squeezes most
    for pose in ("lion-07", "lion-09"):
        if not quick and wanted(pose):
            yield pose, *multimorph.read(LIONS / f"{pose}.obj")


def run(V, F, method):
    cpu = time.process_time()
    S, info = multimorph.embed(V, F, method=method, return_info=True)
    total = time.process_time() - cpu
    # embed's own time, as its "seconds": without the quality report it adds for return_info,
    # measured again here and subtracted
    cpu = time.process_time()
    quality.report(V, F, S)
    info["cpu"] = total - (time.process_time() - cpu)
    return info


def angle_floor(V, F, S, max_nfev=60):
    """S (n, 3) moved on the sphere to minimize the differences of the corner angles of the flat
    sphere triangles to the mesh's (soft-L1, so the mean rather than the square is pressed down):
    returns the map reached. Every corner angle depends on its face's three vertices only, which
    the Jacobian's sparsity tells least_squares."""
    import scipy.sparse as sp
    from scipy.optimize import least_squares

    n, m = len(V), len(F)
    goal = corner_angles(V, F).ravel()

    def residual(x):
        return corner_angles(normalize(x.reshape(n, 3)), F).ravel() - goal

    # residual 3 f + k (corner k of face f) reads the 3 coordinates of the face's 3 vertices
    cols = (3 * np.repeat(F, 3, axis=0)[:, :, None] + np.arange(3)).reshape(3 * m, 9)
    sparsity = sp.coo_matrix((np.ones(cols.size), (np.repeat(np.arange(3 * m), 9), cols.ravel())),
                             shape=(3 * m, 3 * n))
    out = least_squares(residual, S.ravel(), jac_sparsity=sparsity, method="trf", tr_solver="lsmr",
                        loss="soft_l1", f_scale=0.005, ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    return normalize(out.x.reshape(n, 3))


def published_conformal(V, F):
    """The published fast spherical conformal map (Choi, Lam and Lui 2015) as its authors' MATLAB
    code runs it, for reference (S (n, 3), unit vectors): the mesh's most regular face is the big
    triangle, laid flat and fixed, and the cotan Laplace equation gives every other vertex inside
    it; inverse stereographic projection after the rescaling that balances the big triangle's
    size against the southernmost face's; then the tenth of the vertices nearest the south pole
    stay fixed and a linear Beltrami solve composes the map with the quasi-conformal map of the
    distortion measured in the south-pole projection, which cancels it near the big triangle."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    from multimorph.mesh.laplacian import cotan_laplacian

    def to_sphere(z, sign):  # the authors' projections: z = 0 to the south pole (sign 1) or north (-1)
        r2 = np.abs(z) ** 2
        return np.column_stack([2 * z.real, 2 * z.imag, sign * (r2 - 1)]) / (1 + r2)[:, None]

    def solve_fixed(A, fixed, values):  # A's rows of the fixed vertices replaced by the identity
        mask = np.zeros(len(V), dtype=bool)
        mask[fixed] = True
        A = (sp.diags((~mask).astype(float)) @ A + sp.diags(mask.astype(float))).tocsc()
        b = np.zeros(len(V), dtype=complex)
        b[fixed] = values
        return sla.splu(A.astype(complex)).solve(b)

    n = len(V)
    a, b, c = (V[F[:, k]] for k in range(3))
    e = np.stack([np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1), np.linalg.norm(a - b, axis=1)], axis=1)
    big = int(np.argmin(np.abs(e / e.sum(axis=1, keepdims=True) - 1 / 3).sum(axis=1)))
    p = F[big]
    u, w = V[p[1]] - V[p[0]], V[p[2]] - V[p[0]]
    angle = np.arctan2(np.linalg.norm(np.cross(u, w)), u @ w)
    z = solve_fixed(cotan_laplacian(V, F), p, [0, 1, np.linalg.norm(w) / np.linalg.norm(u) * np.exp(1j * angle)])
    z -= z.mean()
    S = to_sphere(z, 1)
    zs = (S[:, 0] + 1j * S[:, 1]) / (1 + S[:, 2])
    order = np.argsort(np.abs(z[F]).sum(axis=1))
    inner = order[1] if order[0] == big else order[0]
    side = lambda x, f: np.abs(x[F[f]] - x[np.roll(F[f], -1)]).mean()  # noqa: E731
    z *= np.sqrt(side(z, big) * side(zs, inner)) / side(z, big)
    S = to_sphere(z, 1)
    fixed = np.argsort(S[:, 2])[: max(round(n / 10), 3)]
    P = (S[:, 0] + 1j * S[:, 1]) / (1 + S[:, 2])
    # the Beltrami coefficient of each face's affine map from P to the mesh, from its first
    # fundamental form (as the authors compute it: |mu| < 1 also where P's triangle is flipped)
    e1, e2 = P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]
    X1, X2 = b - a, c - a
    det = (e1.real * e2.imag - e2.real * e1.imag)[:, None]
    Ju = (X1 * e2.imag[:, None] - X2 * e1.imag[:, None]) / det
    Jv = (X2 * e1.real[:, None] - X1 * e2.real[:, None]) / det
    E, G, Fm = (Ju * Ju).sum(axis=1), (Jv * Jv).sum(axis=1), (Ju * Jv).sum(axis=1)
    mu = (E - G + 2j * Fm) / (E + G + 2 * np.sqrt(np.maximum(E * G - Fm**2, 0.0)))
    # the linear Beltrami solver: div(A grad f) = 0 with A from mu, P1 elements on the plane P
    q = 1 - np.abs(mu) ** 2
    A11, A12, A22 = (1 - 2 * mu.real + np.abs(mu) ** 2) / q, -2 * mu.imag / q, (1 + 2 * mu.real + np.abs(mu) ** 2) / q
    g = 1j * (P[np.roll(F, -2, axis=1)] - P[np.roll(F, -1, axis=1)])  # each corner's opposite edge turned by 90°
    area = 0.5 * np.abs((np.conj(P[F[:, 1]] - P[F[:, 0]]) * (P[F[:, 2]] - P[F[:, 0]])).imag)
    K = [(A11 * g[:, i].real * g[:, j].real + A12 * (g[:, i].real * g[:, j].imag + g[:, i].imag * g[:, j].real)
          + A22 * g[:, i].imag * g[:, j].imag) / area for i in range(3) for j in range(3)]
    rows = np.concatenate([F[:, i] for i in range(3) for _ in range(3)])
    cols = np.concatenate([F[:, j] for _ in range(3) for j in range(3)])
    L = sp.coo_matrix((np.concatenate(K), (rows, cols)), shape=(n, n)).tocsr()
    return to_sphere(solve_fixed(L, fixed, P[fixed]), -1)


def bench_angle_floor():
    print("angle distortion: the conformal map against the published fast spherical conformal map "
          "(reimplemented) and the floor reached by minimizing it directly")
    print(f"{'mesh':16s} {'verts':>7s} {'conformal':>9s} {'published':>9s} {'folds':>5s} {'floor':>7s} {'folds':>5s} "
          f"{'s':>6s}  goal 1.5 deg")
    for name in sorted(SMOOTH):
        V, F = multimorph.read(next(GENUS0.glob(f"{name}.*")))
        S = multimorph.embed(V, F, method="conformal")
        P = published_conformal(V, F)
        t = time.perf_counter()
        X = angle_floor(V, F, S)
        seconds = time.perf_counter() - t
        print(f"{name:16s} {len(V):7d} {quality.angle_distortion(V, F, S)[0]:9.3f} "
              f"{quality.angle_distortion(V, F, P)[0]:9.3f} {quality.folds(P, F):5d} "
              f"{quality.angle_distortion(V, F, X)[0]:7.3f} {quality.folds(X, F):5d} {seconds:6.1f}", flush=True)


def shuffled(V, F, seed):
    """(V, F) with its vertices and faces in a random order: the same surface."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))
    W = np.empty_like(V)
    W[perm] = V
    return W, perm[F][rng.permutation(len(F))]


def bench_shuffled(seeds=(11, 12)):
    """Prints part 4; returns the missed maps' names for the goal line."""
    print("area maps of shuffled meshes (goal: area <= 0.05, 0 folds, no fallback)")
    print(f"{'mesh':16s} {'seed':>4s} {'verts':>7s} {'folds':>5s} {'area':>7s} {'s':>6s}  fallback / goal")
    paths = [next(GENUS0.glob(f"{name}.*")) for name in sorted(SMOOTH)] + sorted(LIONS.glob("lion-*.obj"))
    total, misses = 0.0, []
    for path in paths:
        V, F = multimorph.read(path)
        for seed in seeds:
            W, G = shuffled(V, F, seed)
            r = run(W, G, "area")
            ok = r["fallback"] is None and r["folds"] == 0 and r["area_distortion"] <= 0.05
            total += r["seconds"]
            if not ok:
                misses.append(f"{path.stem} shuffled {seed} area")
            print(f"{path.stem:16s} {seed:4d} {r['vertices']:7d} {r['folds']:5d} {r['area_distortion']:7.3f} "
                  f"{r['seconds']:6.2f}  {'ok' if ok else 'missed'}{' (' + r['fallback'] + ')' if r['fallback'] else ''}",
                  flush=True)
    print(f"  {len(paths) * len(seeds)} maps in {total:.1f} s, {len(misses)} missed")
    return misses


def bench_factors(runs=3):
    """Prints part 5."""
    import cholespy
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from multimorph.sphere.sparse import LDL, Factor, nested_dissection, restrict

    print(f"factor seconds of half a mesh's graph Laplacian (best of {runs}; of 1 above 100k unknowns)")
    print(f"{'mesh':20s} {'unknowns':>8s} {'LDL':>7s} {'SuperLU md':>10s} {'SuperLU nd':>10s} {'cholespy':>8s}")
    armadillo = multimorph.read(GENUS0 / "armadillo.obj")
    cases = [("armadillo", armadillo), ("armadillo split 4:1", split4(*armadillo)),
             ("igea", multimorph.read(GENUS0 / "igea.ply")), ("geodesic sphere", samples.geodesic_sphere(256))]
    for name, (V, F) in cases:
        n = len(V)
        E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        W = sp.csr_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n))
        W.data[:] = 1.0  # each edge once
        I = np.flatnonzero(V[:, 0] < np.median(V[:, 0]))
        A = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W)[I][:, I].tocsc()
        order = restrict(nested_dissection(V, F), I, n)
        low = sp.tril(A).tocoo()
        solvers = {
            "ldl": lambda: LDL(A),
            "md": lambda: Factor(A),
            # Factor takes the order only from ND_MIN_SIZE unknowns: its call, at every size
            "nd": lambda: spla.splu(A[order][:, order].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                                    options={"SymmetricMode": True}),
            "cholespy": lambda: cholespy.CholeskySolverD(len(I), low.row.astype(np.int32), low.col.astype(np.int32),
                                                         low.data, cholespy.MatrixType.COO),
        }
        best = {}
        for key, make in solvers.items():
            times = []
            for _ in range(runs if len(I) < 100_000 else 1):
                t = time.perf_counter()
                make()
                times.append(time.perf_counter() - t)
            best[key] = min(times)
        print(f"{name:20s} {len(I):8d} {best['ldl']:7.3f} {best['md']:10.3f} {best['nd']:10.3f} "
              f"{best['cholespy']:8.3f}", flush=True)


def _arguments():
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="no igea nor the split armadillo, sizes to 100k")
    ap.add_argument("--full", action="store_true", help="also the area map at 500k vertices (minutes)")
    ap.add_argument("--only", help="part 1 only for the meshes whose name contains one of these comma-separated "
                                   "words; 'none' for no mesh")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of the methods")
    ap.add_argument("--runs", type=int, default=3, help="runs at 50k for the median (default 3)")
    ap.add_argument("--no-scaling", action="store_true", help="part 1 alone")
    ap.add_argument("--angle-floor", action="store_true", help="part 3 alone")
    ap.add_argument("--shuffled", action="store_true", help="part 4 alone")
    ap.add_argument("--factors", action="store_true", help="part 5 alone")
    return ap.parse_args()


def main():
    args = _arguments()
    if args.angle_floor:
        bench_angle_floor()
        return
    if args.shuffled:
        bench_shuffled()
        return
    if args.factors:
        bench_factors()
        return
    quick = args.quick
    methods = [m for m in args.methods.split(",") if m in METHODS]
    only = args.only
    words = None if only is None else [w for w in only.split(",") if w and w != "none"]
    runs = args.runs
    print("goals:")
    for m in methods:
        print(f"  {m:9s} {GOALS.get(m, '')}")
    print()
    head = f"{'mesh':28s} {'method':9s} {'verts':>7s} {'folds':>5s} {'coverage':>8s} {'ang mean':>8s} " \
           f"{'ang max':>7s} {'area':>7s} {'s':>6s} {'cpu s':>6s}  fallback / goal"
    print(head)
    print("-" * len(head))
    misses = []
    for name, V, F in meshes(quick and words is None, words):
        for m in methods:
            try:
                r = run(V, F, m)
            except multimorph.MultimorphError as exc:
                print(f"{name:28s} {m:9s} ERROR {exc}")
                misses.append(f"{name} {m}: error")
                continue
            notes = []
            if r["fallback"]:
                notes.append(f"fallback {r['fallback']}")
            ok = r["folds"] == 0 and r["coverage_error"] <= 1e-6
            if m == "conformal" and name in SMOOTH and r["angle_distortion_mean_deg"] > 1.5:
                ok = False
                notes.append("angle goal 1.5 missed")
            if m == "area" and r["area_distortion"] > 0.05:
                ok = False
                notes.append("area goal 0.05 missed")
            # the time goal is for 50k vertices; a larger mesh gets it scaled linearly
            budget = TIME_GOALS["area"] * r["vertices"] / 50_000
            if m == "area" and r["vertices"] >= 50_000 and r["cpu"] > budget:
                ok = False
                notes.append(f"time goal {budget:.1f} cpu s (3 s at 50k) missed")
            if not ok:
                misses.append(f"{name} {m}")
            print(f"{name:28s} {m:9s} {r['vertices']:7d} {r['folds']:5d} {r['coverage_error']:8.1e} "
                  f"{r['angle_distortion_mean_deg']:8.3f} {r['angle_distortion_max_deg']:7.2f} "
                  f"{r['area_distortion']:7.3f} {r['seconds']:6.2f} {r['cpu']:6.2f}  "
                  f"{'; '.join(notes) if notes else 'ok'}", flush=True)
    if args.no_scaling:
        print()
        print("goal misses:", ", ".join(misses) if misses else "none")
        return
    print()
    print("time against size (bumpy geodesic sphere):")
    freqs = [71, 100] if quick else [71, 100, 141, 224]
    timed = [m for m in ("conformal", "area") if m in methods]
    # the area map at 500k vertices alone takes minutes: only with --full
    skip = {"area": {224}} if not args.full else {}
    print(f"{'vertices':>9s} " + " ".join(f"{m + ' s':>12s} {'cpu':>6s}" for m in timed))
    sizes, secs, cpus = [], {m: [] for m in timed}, {m: [] for m in timed}
    for f in freqs:
        V, F = samples.geodesic_sphere(f)
        V = bumpy(V)
        row = []
        for m in timed:
            if f in skip.get(m, ()):
                row.append(f"{'(--full)':>12s} {'':6s}")
                continue
            results = [run(V, F, m) for _ in range(runs if f == freqs[0] else 1)]
            wall = float(np.median([r["seconds"] for r in results]))
            cpu = float(np.median([r["cpu"] for r in results]))
            assert all(r["folds"] == 0 for r in results)
            secs[m].append(wall)
            cpus[m].append(cpu)
            row.append(f"{wall:12.3f} {cpu:6.2f}")
            if f == freqs[0] and cpu > TIME_GOALS[m] * len(V) / 50_000:
                misses.append(f"{m} time at {len(V)} vertices ({cpu:.2f} cpu s > {TIME_GOALS[m]} s at 50k, scaled)")
        sizes.append(len(V))
        print(f"{len(V):9d} " + " ".join(row), flush=True)
    for m in timed:
        n = sizes[: len(secs[m])]
        k = np.polyfit(np.log(n), np.log(secs[m]), 1)[0]
        kc = np.polyfit(np.log(n), np.log(cpus[m]), 1)[0]
        print(f"  {m}: seconds ~ vertices^{k:.2f}, cpu seconds ~ vertices^{kc:.2f} (fitted over {n[0]}..{n[-1]})")
    print()
    if only is None and not quick and "conformal" in methods:
        bench_angle_floor()
        print()
    if only is None and not quick and "area" in methods:
        misses += bench_shuffled()
        print()
    print("goal misses:", ", ".join(misses) if misses else "none")


if __name__ == "__main__":
    main()
