"""Geometric measures of a triangle mesh: normals, areas, volume, bounding box, scale."""

from __future__ import annotations

import numpy as np

SAFE_RANGE = 64  # coordinates whose largest magnitude is within 2**±SAFE_RANGE are used as they are


def cross(u, v) -> np.ndarray:
    """Row-wise cross product u x v of arrays (..., 3), broadcast, bit for bit np.cross (the same
    products and differences) without its casts and axis moves, which copy every operand: six
    times faster on 100k rows, and the sphere maps take millions of them."""
    u, v = np.asarray(u), np.asarray(v)
    out = np.empty(np.broadcast_shapes(u.shape, v.shape), dtype=np.result_type(u, v))
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    np.multiply(u1, v2, out=out[..., 0])
    out[..., 0] -= u2 * v1
    np.multiply(u2, v0, out=out[..., 1])
    out[..., 1] -= u0 * v2
    np.multiply(u0, v1, out=out[..., 2])
    out[..., 2] -= u1 * v0
    return out


def face_cross(V, F) -> np.ndarray:
    """Cross product (m, 3) of the two edges from each face's first corner: twice the area along
    the normal, counter-clockwise faces pointing to the viewer."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return cross(b - a, c - a)


def corner_products(V, F) -> tuple[np.ndarray, np.ndarray]:
    """For every face corner k, the dot product u . v (m, 3) of its two edges (from F[:, k] to the
    next two corners), and |u x v| (m,), twice the face's area: the same at every corner, so one
    cross product per face serves all three (as accurate on slivers as one per corner)."""
    a, b, c = (np.take(V, F[:, k], axis=0) for k in range(3))
    e0, e1, e2 = c - b, a - c, b - a  # the edge opposite each corner
    n = cross(e2, e1)
    dots = np.empty(F.shape, dtype=np.float64)
    dots[:, 0] = -np.einsum("ij,ij->i", e2, e1)
    dots[:, 1] = -np.einsum("ij,ij->i", e0, e2)
    dots[:, 2] = -np.einsum("ij,ij->i", e1, e0)
    return dots, np.sqrt(np.einsum("ij,ij->i", n, n))


def corner_angles(V, F) -> np.ndarray:
    """Interior angle (m, 3) at each corner, radians; column k is the angle at F[:, k]:
    atan2(|u x v|, u . v) (`corner_products`), accurate for every angle, unlike acos of a
    normalized dot."""
    dots, two_area = corner_products(V, F)
    return np.arctan2(two_area[:, None], dots)


def face_normals(V, F) -> np.ndarray:
    """Unit face normals (m, 3); zero rows for zero-area faces."""
    N = face_cross(V, F)
    length = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, length, out=np.zeros_like(N), where=length > 0)


def face_areas(V, F) -> np.ndarray:
    """Face areas (m,), in squared mesh units."""
    return 0.5 * np.linalg.norm(face_cross(V, F), axis=1)


def total_area(V, F) -> float:
    """Surface area, in squared mesh units."""
    return float(face_areas(V, F).sum())


def face_volumes(V, F, cross=None) -> np.ndarray:
    """Signed volume (m,) of the tetrahedron from the centroid of V to each face. Summed over a
    closed piece it is the enclosed volume, positive when the faces wind outward. `cross` (m, 3)
    may pass precomputed `face_cross(V, F)`."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    cross = face_cross(V, F) if cross is None else cross
    # a . ((b - a) x (c - a)) = a . (b x c); measuring from the centroid keeps far-from-origin
    # meshes from losing precision.
    c = V.mean(axis=0) if len(V) else np.zeros(3)
    return np.einsum("ij,ij->i", V[F[:, 0]] - c, cross) / 6.0


def signed_volume(V, F) -> float:
    """Signed enclosed volume, in cubed mesh units; meaningful for closed meshes only (for open
    ones it depends on where the holes are)."""
    return float(face_volumes(V, F).sum())


def bounding_box(V) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box of points V (n, 3): (min (3,), max (3,))."""
    V = np.asarray(V, dtype=np.float64)
    return V.min(axis=0), V.max(axis=0)


def safe_exponent(*positions) -> int:
    """The k for which 2**k times the vertex positions (arrays (n, 3)) has its largest magnitude
    in [1, 2), or 0 where that magnitude is within 2**±SAFE_RANGE already (or 0). Areas,
    cotangents and distances multiply up to six coordinates, which overflow or underflow far out
    (a mesh scaled by 1e80 made the embedding's factorization fail, one scaled by 1e-80 a wrong
    map); scaling by a power of two (np.ldexp) is exact, and sphere maps do not depend on scale."""
    top = max((float(np.abs(V).max()) for V in positions if np.size(V)), default=0.0)
    if not np.isfinite(top) or top == 0.0 or 2.0**-SAFE_RANGE <= top <= 2.0**SAFE_RANGE:
        return 0  # non-finite coordinates are the input checks' to refuse
    return 1 - int(np.frexp(top)[1])
