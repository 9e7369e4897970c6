"""Field warp: a smooth, fold-free deformation of a sphere map that makes an intrinsic field of its
shape agree with a reference's field on the sphere (demons registration, Thirion 1998; on the
sphere, Yeo et al. 2010).

Rotations and Möbius maps leave the area maps of two poses of one body apart by what no rigid
motion of the sphere undoes (lion poses: 6.6 % mean distance from the true correspondence with
the best rotation, fitted to the truth). Here every vertex of the map moves along the reference
field's gradient by the demons force (f - F_ref(x)) ∇F_ref / (|∇F_ref|² + (f - F_ref)²), where f
is the vertex's own field value and F_ref the reference's field where the vertex sits; the moves
are smoothed over the mesh's edges, capped, and taken only half as far as the first face would
degenerate, so that faces keep away from degeneracy. A warped area map is no longer even: the
caller relaxes it again (`sphere.authalic.area_map` from the warped start), which keeps most of
the gain.
"""

from __future__ import annotations

import numpy as np

from ..mesh.laplacian import adjacency
from ..sphere import foldfree
from ..sphere.authalic import _frames
from ..sphere.foldfree import _normalize

WARP_STEPS = 20
WARP_STEP = 0.02  # radians a vertex moves per step at most
WARP_SMOOTHING = 10  # averaging sweeps of the moves over the mesh's edges
GRADIENT_STEP = 2e-3  # radians, for the reference field's gradient by central differences


def field_warp(S, F, f, reference, steps: int = WARP_STEPS) -> np.ndarray:
    """The fold-free map S (n, 3) of F (m, 3) warped so that its field f (n,) (per vertex) agrees
    with `reference`, a function of sphere points (k, 3) -> the reference field there (k,) (e.g.
    `align._FieldReader`). Returns the warped map (n, 3), fold-free."""
    S = np.asarray(S, dtype=np.float64).copy()
    A = adjacency(F, len(S))
    deg = np.maximum(np.asarray(A.sum(axis=1)).ravel(), 1.0)[:, None]
    h = GRADIENT_STEP
    for _ in range(steps):
        e1, e2 = _frames(S)
        g1 = (reference(_normalize(S + h * e1)) - reference(_normalize(S - h * e1))) / (2 * h)
        g2 = (reference(_normalize(S + h * e2)) - reference(_normalize(S - h * e2))) / (2 * h)
        diff = f - reference(S)
        scale = diff / (g1**2 + g2**2 + diff**2 + 1e-300)
        u = (scale * g1)[:, None] * e1 + (scale * g2)[:, None] * e2
        for _ in range(WARP_SMOOTHING):
            u = 0.5 * (u + (A @ u) / deg)
        u -= np.einsum("ij,ij->i", u, S)[:, None] * S
        length = np.linalg.norm(u, axis=1)
        u *= (np.minimum(length, WARP_STEP) / np.maximum(length, 1e-300))[:, None]
        T = _normalize(S + u)
        _, t = foldfree.largest_safe_step(S, T, F, per_vertex=True, spread=2, return_t=True)
        # half the safe distance: each step at most halves a face's distance to degenerating
        t = 0.5 * t
        moved = _normalize((1.0 - t)[:, None] * S + t[:, None] * T)
        if not (foldfree.orientation(moved, F) > 0.0).all():
            break
        S = moved
    return S
