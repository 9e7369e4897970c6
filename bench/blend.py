"""Benchmark of blending (issue 6).

Goals:
- linear methods: one blend of 8 shapes x 1M vertices within 2x the time of one pass over its
  data (the 8 shapes read, the result written) at this machine's memory bandwidth, measured in
  the same run by a numpy copy of the same 8 x 1M x 3 array;
- rigid: <= 1 s one-time set-up and <= 50 ms per blend at 50k vertices;
- rigid quality: a straight tube and the same tube bent by 90° (same faces), blended half-half,
  keep length and volume within 2 % of the inputs' (linear shown beside it: it shrinks); a shape
  and its copy rotated by 170° blend without flipped faces.

Times are the best of several runs, wall clock and CPU (the machine is shared: CPU time shows
the work when other jobs compete for the two cores).

    .venv/bin/python bench/blend.py
"""

from __future__ import annotations

import time

import numpy as np

from multimorph.blend import Blender, blend_linear, linear_coefficients
from multimorph.blend.methods import RigidBlender
from multimorph.correspond.morphset import load_morphset
from multimorph.mesh.measure import face_areas, face_normals, signed_volume
from multimorph.samples import make
from pathlib import Path

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def best_of(fn, repeats):
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return min(wall), min(cpu)


def verdict(ok):
    return "PASS" if ok else "FAIL"


def tube(rings, segments, length=10.0, radius=0.5, bend=0.0):
    """Closed tube along z; bent in the xz plane by `bend` radians keeping its centreline length."""
    s = np.linspace(0.0, length, rings)
    a = 2 * np.pi * np.arange(segments) / segments
    if bend:
        rho = length / bend
        th = s / rho
        C = np.stack([rho * (1 - np.cos(th)), 0 * th, rho * np.sin(th)], 1)
        Nrm = np.stack([np.cos(th), 0 * th, -np.sin(th)], 1)
    else:
        C = np.stack([0 * s, 0 * s, s], 1)
        Nrm = np.tile([1.0, 0, 0], (rings, 1))
    V = C[:, None] + radius * (np.cos(a)[None, :, None] * Nrm[:, None] + np.sin(a)[None, :, None] * [0.0, 1.0, 0.0])
    V = np.vstack([V.reshape(-1, 3), C[0], C[-1]])
    i, j = np.arange(rings - 1)[:, None] * segments, np.arange(segments)[None, :]
    a0, a1 = i + j, i + (j + 1) % segments
    b0, b1 = a0 + segments, a1 + segments
    jj = np.arange(segments)
    last = (rings - 1) * segments
    F = np.concatenate([
        np.stack([a0, a1, b1], -1).reshape(-1, 3), np.stack([a0, b1, b0], -1).reshape(-1, 3),
        np.stack([np.full(segments, len(V) - 2), (jj + 1) % segments, jj], 1),
        np.stack([np.full(segments, len(V) - 1), last + jj, last + (jj + 1) % segments], 1),
    ])
    return V, F.astype(np.int64)


def centreline_length(V, rings, segments):
    C = V[: rings * segments].reshape(rings, segments, 3).mean(axis=1)
    return float(np.linalg.norm(np.diff(C, axis=0), axis=1).sum())


def rotation(axis, deg):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def bench_linear():
    N, n = 8, 1_000_000
    print(f"linear blend: {N} shapes x {n:,} vertices, best of 15")
    rng = np.random.default_rng(0)
    P = rng.random((N, n, 3))
    dst = np.empty_like(P)
    out = np.empty((n, 3))
    w = rng.uniform(0, 1, N)
    copy_wall, _ = best_of(lambda: np.copyto(dst, P), 15)
    bandwidth = 2 * P.nbytes / copy_wall  # a copy reads and writes every byte
    data = P.nbytes + out.nbytes  # one pass: read the shapes, write the result
    one_pass = data / bandwidth
    print(f"  memory bandwidth (numpy copy of {P.nbytes / 1e6:.0f} MB): {copy_wall * 1e3:.1f} ms, {bandwidth / 1e9:.1f} GB/s")
    print(f"  one pass over the blend's {data / 1e6:.0f} MB at that bandwidth: {one_pass * 1e3:.1f} ms; goal <= {2 * one_pass * 1e3:.1f} ms")
    ok_all = True
    for method in ("relative", "weighted", "average"):
        c = linear_coefficients(w, method)
        wall, cpu = best_of(lambda: blend_linear(P, c, out=out), 15)
        ok = wall <= 2 * one_pass
        ok_all &= ok
        print(
            f"  {method:9s} {wall * 1e3:6.1f} ms wall {cpu * 1e3:6.1f} ms cpu  {data / wall / 1e9:5.1f} GB/s "
            f"(copy {bandwidth / 1e9:.1f} GB/s)  {wall / one_pass:.2f}x one pass, {wall / copy_wall:.2f}x the copy  {verdict(ok)}"
        )
    np.matmul(linear_coefficients(w), P.reshape(N, -1), out=out.reshape(-1))
    assert np.allclose(blend_linear(P, linear_coefficients(w)), out)
    return ok_all


def bench_rigid_speed():
    rings, segs = 500, 100
    V0, F = tube(rings, segs)
    V1, _ = tube(rings, segs, bend=np.pi / 2)
    S, FS = make("sphere", resolution=400)
    cases = [
        (f"tube (straight + bent), {len(V0):,} vertices, {len(F):,} faces", np.stack([V0, V1]), F),
        (f"sphere + ellipsoid, {len(S):,} vertices, {len(FS):,} faces", np.stack([S, S * [1.0, 1.0, 1.3]]), FS),
    ]
    ok_all = True
    for label, P, F in cases:
        print(f"\nrigid: {label}, 2 shapes, best of 3 set-ups and 15 blends")
        for solver in ("cholespy", "splu"):
            try:
                setup_wall, setup_cpu = best_of(lambda: RigidBlender(P, F, solver=solver), 3)
            except Exception as exc:  # noqa: BLE001 - report an unavailable solver and go on
                print(f"  {solver}: unavailable ({exc})")
                continue
            rb = RigidBlender(P, F, solver=solver)
            c = np.array([0.5, 0.5])
            blend_wall, blend_cpu = best_of(lambda: rb.blend(c), 15)
            ok = setup_wall <= 1.0 and blend_wall <= 0.05
            ok_cpu = setup_cpu <= 1.0 and blend_cpu <= 0.05
            if solver == "cholespy":
                ok_all &= ok
            print(
                f"  {solver:8s} set-up {setup_wall:5.2f} s wall {setup_cpu:5.2f} s cpu (goal <= 1 s);  "
                f"blend {blend_wall * 1e3:5.1f} ms wall {blend_cpu * 1e3:5.1f} ms cpu (goal <= 50 ms)  "
                f"wall {verdict(ok)}, cpu {verdict(ok_cpu)}"
            )
    print("  (the default solver is cholespy when installed, splu the fallback; wall > cpu means other jobs took the cores)")
    print()
    for label, path in [("lion poses", "sumner-lion-poses"), ("ict face rig", "ict-face")]:
        ms = load_morphset(MESHES / "blendsets" / path)
        setup_wall, setup_cpu = best_of(lambda: RigidBlender(ms.P, ms.F), 2)
        rb = RigidBlender(ms.P, ms.F)
        c = linear_coefficients(np.full(len(ms), 0.5))
        blend_wall, blend_cpu = best_of(lambda: rb.blend(c), 10)
        print(
            f"  {label}: {ms.P.shape[1]:,} vertices, {len(ms)} shapes, {rb.pieces} pieces: set-up {setup_wall:.2f} s wall "
            f"{setup_cpu:.2f} s cpu, blend {blend_wall * 1e3:.1f} ms wall {blend_cpu * 1e3:.1f} ms cpu"
        )
    return ok_all


def bench_quality():
    rings, segs = 500, 100
    V0, F = tube(rings, segs)
    V1, _ = tube(rings, segs, bend=np.pi / 2)
    b = Blender(np.stack([V0, V1]), F)
    L_in = 0.5 * (centreline_length(V0, rings, segs) + centreline_length(V1, rings, segs))
    vol_in = 0.5 * (signed_volume(V0, F) + signed_volume(V1, F))
    print(f"\nrigid quality: straight tube + tube bent 90°, half-half (inputs: length {L_in:.4f}, volume {vol_in:.4f})")
    ok_all = True
    for method in ("rigid", "relative"):
        V = b([0.5, 0.5], method=method)
        dl = centreline_length(V, rings, segs) / L_in - 1
        dv = signed_volume(V, F) / vol_in - 1
        ok = abs(dl) <= 0.02 and abs(dv) <= 0.02
        if method == "rigid":
            ok_all &= ok
        print(f"  {method:8s} length {dl * 100:+7.3f} %   volume {dv * 100:+7.3f} %   {verdict(ok) if method == 'rigid' else '(linear, for comparison)'}")

    V, Fs = make("letter_g", resolution=96)
    R170 = rotation([1, 2, 3], 170)
    Vr = V @ R170.T + [1.0, -2.0, 0.5]
    b = Blender(np.stack([V, Vr]), Fs)
    expect_n = face_normals(V, Fs) @ rotation([1, 2, 3], 85).T
    print(f"rigid quality: letter G ({len(V):,} vertices) and its copy rotated by 170°, half-half")
    for method in ("rigid", "relative"):
        M = b([0.5, 0.5], method=method)
        flipped = int((np.einsum("ij,ij->i", face_normals(M, Fs), expect_n) <= 0).sum())
        area = face_areas(M, Fs).sum() / face_areas(V, Fs).sum()
        ok = flipped == 0 and abs(area - 1) < 0.01
        if method == "rigid":
            ok_all &= ok
        print(
            f"  {method:8s} flipped faces {flipped:5d} / {len(Fs)}   area {area * 100:6.1f} % of the input's   "
            f"{verdict(ok) if method == 'rigid' else '(linear, for comparison)'}"
        )
    return ok_all


if __name__ == "__main__":
    import argparse

    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # --help; no options
    results = [bench_linear(), bench_rigid_speed(), bench_quality()]
    print("\nall goals met" if all(results) else "\nsome goals not met")
