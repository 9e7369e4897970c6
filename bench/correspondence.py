"""Benchmark of correspondence: remesh pairs of lion poses as if they were unrelated meshes and
measure how far each grid vertex lands from where the true correspondence puts it.

The ten Sumner lion poses share connectivity, so the true correspondence is known: a grid vertex
g lands at P_0[g] on pose 0, inside triangle f at barycentric b; the same f and b on pose k are
where it should land there. Pose k is first made unrelated: its vertices and faces are shuffled
and it is moved by a random rotation and translation, so nothing but its shape is shared. Each
pair is embedded as make_compatible embeds a set (compatible.embed_for_alignment: default method;
with area maps and auto alignment, conformal maps first, aligned, as the area maps' starts), the
maps are aligned (align_for_remesh, --align auto unless given), remeshed at ico:5, and the
distance |P_k[g] - truth| is
reported relative to pose k's bounding-box diagonal (in its original position): mean and 95th
percentile over the grid vertices, without landmarks and with 8 landmarks (farthest-point
samples of pose 0, the same vertices on pose k; align_for_remesh with landmarks, whose time,
alignment included, is 'marks s'). Goals (issue 4): mean <= 6 % without landmarks,
<= 3 % with 8.

For reference, the "oracle" column aligns the maps by the Möbius map fitted to the true vertex
correspondence (which alignment without landmarks cannot know): what rotations and Möbius maps
can achieve at best with these sphere maps. The embedding column says which method made pose k's
map (the default method, or the fallback embed used).

    .venv/bin/python bench/correspondence.py [--poses 1,3,5,7,9] [--grid ico:5] [--method conformal] [--align warp]
        [--landmarks N]

--landmarks N measures the second alignment with N landmarks instead of 8 (the goal's count); a
pose whose landmark warp fails is reported as such, its columns left blank.

--floor adds a table of what a smooth warp can do at best with these maps: where each vertex v of
pose 0 lands on pose k through the maps (M_0[v] located in pose k's map), against its true image,
mean over pose 0's surface by vertex area, for the maps without and with landmarks, and for pose
0's map moved by the smooth field that fits its disagreement with pose k's map best (least
squares over all vertices, under the true correspondence): Gaussian bumps on the 12 vertices of
an icosahedron and a constant, 39 parameters, more than the 16 that 8 landmarks fix (two per
landmark on the sphere), and 42 bumps (129). No warp pinned at 8 landmarks and smooth between
them knows more than the first of these fits.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from multimorph.correspond.align import DEFAULT_MODE, MODES, align_for_remesh, condition_map, fit_mobius, kabsch, transform_map
from multimorph.correspond.compatible import embed_for_alignment
from multimorph.correspond.grids import icosphere, normalize
from multimorph.correspond.landmarks import farthest_points
from multimorph.correspond.locate import locate
from multimorph.correspond.remesh import remesh
from multimorph.errors import MultimorphError
from multimorph.mesh.distance import point_mesh_distance, sample_surface
from multimorph.mesh.io import read
from multimorph.mesh.laplacian import vertex_areas
from multimorph.sphere.embed import DEFAULT_METHOD

FOLDER = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "blendsets" / "sumner-lion-poses"
GOAL_MEAN = {"none": 0.06, "8": 0.03}
LANDMARKS = 8
SURFACE_SAMPLES = 20_000


def barycentric(X, T):
    """Barycentric coordinates (k, 3) of points X (k, 3) on triangles T (k, 3, 3)."""
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    v0, v1, v2 = b - a, c - a, X - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - v - w, v, w], axis=1)


def unrelated(V, F, seed):
    """V, F shuffled (vertices and faces) and moved rigidly; returns V', F', the old-to-new vertex
    index map, and the motion (R, t)."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))  # new index of old vertex i is perm[i]
    Vn = np.empty_like(V)
    Vn[perm] = V
    Fn = perm[F][rng.permutation(len(F))]
    Fn = np.roll(Fn, rng.integers(0, 3), axis=1)  # same orientation, another first corner
    R = Rotation.random(random_state=seed).as_matrix()
    t = rng.normal(size=3)
    return Vn @ R.T + t, Fn, perm, (R, t)


def errors(P0, Pk, V0, F0, Vk_true, motion, diag):
    """Distances (k,) relative to diag between Pk and the true images of P0's points."""
    _, q, f = point_mesh_distance(P0, V0, F0, return_closest=True)
    b = barycentric(q, V0[F0[f]])
    R, t = motion
    truth = np.einsum("kj,kjc->kc", b, Vk_true[F0[f]]) @ R.T + t
    return np.linalg.norm(Pk - truth, axis=1) / diag


def surface_errors(P0, Pk, GF, V0, F0, Vk_true, motion, diag, samples=SURFACE_SAMPLES):
    """Distances (samples,) relative to diag between where the remesh sends area-uniform points x
    of pose 0 (x's closest point on the remesh P0, at the same barycentric coordinates of its
    grid face on Pk) and x's true image on pose k: every part of the surface counts by its area,
    also where the grid is sparse (the limbs of a conformal map)."""
    x, f = sample_surface(V0, F0, samples, seed=1, return_faces=True)
    R, t = motion
    truth = np.einsum("kj,kjc->kc", barycentric(x, V0[F0[f]]), Vk_true[F0[f]]) @ R.T + t
    _, q, g = point_mesh_distance(x, P0, GF, return_closest=True)
    sent = np.einsum("kj,kjc->kc", barycentric(q, P0[GF[g]]), Pk[GF[g]])
    return np.linalg.norm(sent - truth, axis=1) / diag


def oracle(S0, F0, Sk, Fk, perm):
    """Maps aligned by the Möbius map fitted to the true correspondence (vertex v of pose 0 is
    vertex perm[v] of pose k): the best that rotations and Möbius maps can do."""
    A, B = condition_map(S0, F0), condition_map(Sk, Fk)
    R = kabsch(B[perm], A)
    start = np.r_[Rotation.from_matrix(R).as_rotvec(), 0.0, 0.0, 0.0]
    try:
        return [A, transform_map(B, Fk, params=fit_mobius(B[perm], A, start=start))]
    except Exception:
        return [A, transform_map(B, Fk, R=R)]


def landing_errors(M0, Mk, Fk, Vk, perm, w, diag) -> float:
    """Mean over pose 0's vertices, by their areas w (n_0,), of the distance relative to diag
    between where vertex v lands on pose k (Vk (n_k, 3), Fk) through the maps (M0[v] located in
    pose k's map Mk) and its true image Vk[perm[v]]."""
    face, bary = locate(Mk, Fk, M0)
    landed = np.einsum("kj,kjc->kc", bary, Vk[Fk[face]])
    return float(np.sum(w * np.linalg.norm(landed - Vk[perm], axis=1)) / (w.sum() * diag))


def smooth_fit(M0, Mk, perm, w, level) -> np.ndarray:
    """Pose 0's map M0 (n_0, 3) moved by the smooth field that best fits, in least squares weighted
    by vertex area w, its disagreement Mk[perm] - M0 with pose k's map under the true
    correspondence: Gaussian bumps on the icosphere(level) vertices, of width 1.5 times their
    spacing, and a constant (each an ambient vector). Only located, never remeshed: it may fold."""
    C = icosphere(level)[0]
    spacing = np.sort(np.linalg.norm(C - C[0], axis=1))[1]
    basis = np.exp(-((np.linalg.norm(M0[:, None] - C[None], axis=2) / (1.5 * spacing)) ** 2))
    basis = np.c_[basis, np.ones(len(M0))]
    root = np.sqrt(w / w.sum())[:, None]
    coef = np.linalg.lstsq(basis * root, (Mk[perm] - M0) * root, rcond=None)[0]
    return normalize(M0 + basis @ coef)


def _stats(e) -> str:
    """'mean p95' columns (%) of distances e, or blanks where there are none."""
    return f"{100 * e.mean():7.2f} {100 * np.percentile(e, 95):7.2f}" if e is not None and e.size else f"{'-':>7s} {'-':>7s}"


def _mean(e) -> str:
    return f"{100 * e.mean():7.2f}" if e is not None and e.size else f"{'-':>7s}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", default="lion-reference")
    ap.add_argument("--poses", default="1,3,5,7,9", help="pose numbers k of lion-0k")
    ap.add_argument("--grid", default="ico:5")
    ap.add_argument("--method", default=DEFAULT_METHOD, help="embedding method (default: embed's default)")
    ap.add_argument("--align", choices=MODES, default=DEFAULT_MODE, help=f"alignment mode (default {DEFAULT_MODE})")
    ap.add_argument("--landmarks", type=int, default=LANDMARKS,
                    help=f"landmarks of the second alignment (default {LANDMARKS}, the goal's count)")
    ap.add_argument("--floor", action="store_true", help="also the table of what a smooth warp can do at best")
    args = ap.parse_args()
    count = args.landmarks
    t_all = time.perf_counter()
    V0, F0 = read(FOLDER / f"{args.reference}.obj")
    marks0 = farthest_points(V0, count, start=int(np.argmax(np.linalg.norm(V0 - V0.mean(0), axis=1))))
    print(f"correspondence on Sumner's lion poses: {args.reference} vs lion-0k, shuffled and moved, "
          f"embedding '{args.method}', --align {args.align}, grid {args.grid}")
    print("distance from the true correspondence, relative to pose k's bounding-box diagonal, over the grid vertices"
          f" (the goal's measure) and, 'surface', over {SURFACE_SAMPLES} area-uniform points of pose 0 (every part by"
          " its area)\n")
    head = (f"  {'pose k':10s} {'mean %':>7s} {'p95 %':>7s} {'surface':>7s}   {'mean %':>7s} {'p95 %':>7s} {'surface':>7s}"
            f"   {'mean %':>7s}   {'embedding':18s} {'embed s':>7s} {'align s':>7s} {'marks s':>7s}")
    print(f"  {'':10s} {'no landmarks':>23s}   {f'{count} landmarks':>23s}   {'oracle':>7s}")
    print(head)
    rows, failures, floors = [], [], []
    w0 = vertex_areas(V0, F0)
    for number, k in enumerate(int(x) for x in args.poses.split(",")):
        name = f"lion-{k:02d}"
        Vk, Fk = read(FOLDER / f"{name}.obj")
        if not np.array_equal(Fk, F0):
            raise SystemExit(f"{name}: does not share the faces of {args.reference}")
        diag = float(np.linalg.norm(Vk.max(0) - Vk.min(0)))
        Vm, Fm, perm, motion = unrelated(Vk, Fk, seed=100 + k)
        meshes = [(V0, F0), (Vm, Fm)]
        t = time.perf_counter()
        embedded, conformal, aligned = embed_for_alignment(meshes, [args.reference, name], method=args.method,
                                                           align=args.align)
        t_embed = time.perf_counter() - t
        (S0, _), (Sk, info) = embedded
        method = info["method"] + (f" > {info['fallback']}" if info.get("fallback") else "")
        t = time.perf_counter()
        maps = align_for_remesh(meshes, [S0, Sk], args.align, conformal=conformal, conformal_aligned=aligned)
        t_align = time.perf_counter() - t
        t = time.perf_counter()
        try:
            marked = align_for_remesh(meshes, [S0, Sk], args.align, landmarks=[marks0, perm[marks0]],
                                      conformal=conformal, conformal_aligned=aligned)
        except MultimorphError as exc:  # a warp that stalls is a result of this table, not its end
            marked = None
            failures.append(f"{name}: {exc}")
        t_marks = time.perf_counter() - t
        out = []
        # the surface measure for the two alignments, not for the oracle
        for m, surface in ((maps, True), (marked, True), (oracle(S0, F0, Sk, Fm, perm), False)):
            if m is None:
                out += [None, None]
                continue
            ms, _ = remesh(meshes, m, grid=args.grid, samples=0)
            out.append(errors(ms.P[0], ms.P[1], V0, F0, Vk, motion, diag))
            if surface:
                out.append(surface_errors(ms.P[0], ms.P[1], ms.F, V0, F0, Vk, motion, diag))
        rows.append(out)
        if args.floor:
            land = lambda M: landing_errors(M[0], M[1], Fm, Vm, perm, w0, diag)  # noqa: E731
            floors.append((name, land(maps), None if marked is None else land(marked),
                           *(land([smooth_fit(maps[0], maps[1], perm, w0, level), maps[1]]) for level in (0, 1))))
        e0, s0, e1, s1, e2 = out
        print(f"  {name:10s} {_stats(e0)} {_mean(s0)}   {_stats(e1)} {_mean(s1)}   {_mean(e2)}   "
              f"{method:18s} {t_embed:7.2f} {t_align:7.2f} {t_marks:7.2f}{'  warp failed' if marked is None else ''}",
              flush=True)
    e0, s0, e1, s1, e2 = (np.concatenate([r[i] for r in rows if r[i] is not None] or [np.zeros(0)]) for i in range(5))
    if failures:
        e1 = s1 = None  # over the other poses only, it would compare with no other column
    print(f"  {'all':10s} {_stats(e0)} {_mean(s0)}   {_stats(e1)} {_mean(s1)}   {_mean(e2)}")
    print(f"  {'goal':10s} {'<= 6.00':>7s} {'':>15s}   {'<= 3.00' if count == LANDMARKS else '':>7s}")
    ok0 = e0.mean() <= GOAL_MEAN["none"]
    line = f"\n  without landmarks: mean {100 * e0.mean():.2f} % ({'meets' if ok0 else 'misses'} <= 6 %); with {count}: "
    if failures:
        line += f"the warp failed on {len(failures)} of {len(rows)} poses"
    elif count == LANDMARKS:
        line += f"mean {100 * e1.mean():.2f} % ({'meets' if e1.mean() <= GOAL_MEAN['8'] else 'misses'} <= 3 %)"
    else:
        line += f"mean {100 * e1.mean():.2f} % (the goal is stated for {LANDMARKS})"
    print(line)
    for failure in failures:
        print(f"  {failure}")
    if floors:
        cells = lambda values: " ".join(f"{'-' if v is None else f'{100 * v:.2f}':>9s}" for v in values)  # noqa: E731
        print("\n  where pose 0's vertices land on pose k through the maps, mean % of the diagonal (--floor):")
        print(f"  {'pose k':10s} {'none':>9s} {f'{count} marks':>9s} {'12 bumps':>9s} {'42 bumps':>9s}")
        for name, *values in floors:
            print(f"  {name:10s} {cells(values)}")
        columns = [[f[i] for f in floors] for i in range(1, 5)]
        print(f"  {'all':10s} {cells(None if None in c else np.mean(c) for c in columns)}")
    print(f"  total {time.perf_counter() - t_all:.1f} s ('embed s': both shapes of the pair, the reference embedded anew "
          "for each, as its area map starts from the pair's aligned conformal maps)")


if __name__ == "__main__":
    main()
