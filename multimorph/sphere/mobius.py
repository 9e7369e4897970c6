"""Möbius maps of the unit sphere: stereographic projection and centring of a sphere map.

The plane is the complex plane; `inverse_stereographic` sends 0 to the north pole (0, 0, 1) and ∞ to
the south pole, and keeps orientation: a triangle counter-clockwise in the plane is counter-clockwise
on the sphere seen from outside, so a holomorphic planar map stays orientation-preserving.
"""

from __future__ import annotations

import numpy as np


def inverse_stereographic(z) -> np.ndarray:
    """Points z (n,) complex of the plane to unit vectors (n, 3); z = 0 goes to (0, 0, 1)."""
    z = np.asarray(z, dtype=np.complex128)
    r2 = z.real**2 + z.imag**2
    S = np.column_stack([2.0 * z.real, 2.0 * z.imag, 1.0 - r2])
    return S / (1.0 + r2)[:, None]


def inverse_stereographic_south(zeta) -> np.ndarray:
    """The same map seen from the other pole: the point z = 1/zeta, (n,) complex -> (n, 3), without
    ever forming 1/zeta (zeta = 0 goes to the south pole (0, 0, -1))."""
    zeta = np.asarray(zeta, dtype=np.complex128)
    r2 = zeta.real**2 + zeta.imag**2
    S = np.column_stack([2.0 * zeta.real, -2.0 * zeta.imag, r2 - 1.0])
    return S / (1.0 + r2)[:, None]


def stereographic(S) -> np.ndarray:
    """Unit vectors (n, 3) to the plane, (n,) complex, the inverse of `inverse_stereographic`;
    the south pole goes to ∞."""
    S = np.asarray(S, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (S[:, 0] + 1j * S[:, 1]) / (1.0 + S[:, 2])


def boost(S, c) -> np.ndarray:
    """The Möbius map of the sphere that fixes ±c/|c| and moves every point away from c, (n, 3) ->
    (n, 3), for a point c (3,) inside the unit ball. It is the hyperbolic isometry of the ball that
    sends c to the origin, restricted to the sphere: x -> (1 - |c|²)(x - c)/|x - c|² - c."""
    c = np.asarray(c, dtype=np.float64)
    d = S - c
    out = (1.0 - c @ c) * d / np.einsum("ij,ij->i", d, d)[:, None] - c
    return out / np.linalg.norm(out, axis=1)[:, None]


def centroid(S, weights) -> np.ndarray:
    """Weighted mean (3,) of the points S (n, 3) with weights (n,)."""
    w = np.asarray(weights, dtype=np.float64)
    return (w @ S) / w.sum()


def centring_step(S, w, mu):
    """The Newton step c (3,) that `boost(S, c)` takes towards a centred map, for S (n, 3), weights
    w (n,) summing to 1 and their centroid mu = w @ S (3,); None where it is zero or not finite."""
    # boost(S, c) ≈ S - 2 (I - x xᵀ) c for small c, so the centroid moves by -2 (I - M) c with
    # M the second moment: a Newton step on the centroid, shortened where the map is far off
    M = (S * w[:, None]).T @ S
    try:
        c = 0.5 * np.linalg.solve(np.eye(3) - M, mu)
    except np.linalg.LinAlgError:
        c = 0.5 * mu
    nc = np.linalg.norm(c)
    if not np.isfinite(nc) or nc == 0.0:
        return None
    return c * (0.5 / nc) if nc > 0.5 else c


def center(S, weights, tol: float = 1e-12, max_iter: int = 100) -> tuple[np.ndarray, int]:
    """Möbius-normalize a sphere map: find the Möbius map after which the weighted centroid of the
    points is the origin (Baden, Crane and Kazhdan 2018, "Möbius registration"), and apply it.

    S (n, 3) unit vectors, weights (n,) positive (e.g. the mesh's vertex areas, so that the mesh area
    is centred). Returns the moved points (n, 3) and the number of Newton steps. Orientation is kept.
    """
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    S = np.asarray(S, dtype=np.float64)
    for step in range(max_iter):
        mu = w @ S
        if np.linalg.norm(mu) < tol:
            return S, step
        c = centring_step(S, w, mu)
        if c is None:
            break
        S = boost(S, c)
    return S, max_iter
