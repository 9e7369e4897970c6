"""Quality measures of a sphere map S of a mesh (V, F): folds, coverage, angle and area distortion.

The spherical triangle of face f has the unit vectors S[F[f]] as corners. Its orientation is the
sign of det[a, b, c], computed as a · ((b − a) × (c − a)): the same value, but the cross product of
two short edges keeps its relative accuracy on a tiny triangle, where b × c of two nearly equal unit
vectors cancels to a few significant digits. Its signed solid angle comes from Van Oosterom &
Strackee (1983) with that determinant as numerator, accurate for tiny and nearly degenerate
triangles.
"""

from __future__ import annotations

import numpy as np

from ..mesh.measure import corner_angles, cross, face_areas


def corners(X, F) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corners X[F[:, 0]], X[F[:, 1]], X[F[:, 2]] of every face, each (m, 3) (np.take gathers
    rows several times faster than fancy indexing)."""
    return tuple(np.take(X, F[:, k], axis=0) for k in range(3))


def orientation(S, F) -> np.ndarray:
    """det[a, b, c] per face, (m,): positive where the spherical triangle is counter-clockwise
    seen from outside (as a · ((b − a) × (c − a)), see the module docstring)."""
    a, b, c = corners(S, F)
    return np.einsum("ij,ij->i", a, cross(b - a, c - a))


def solid_angles(S, F, det=None) -> np.ndarray:
    """Signed solid angle of every spherical triangle, (m,), in steradians. det (m,), optional:
    `orientation(S, F)`, if already computed."""
    a, b, c = corners(S, F)
    num = np.einsum("ij,ij->i", a, cross(b - a, c - a)) if det is None else det
    den = 1.0 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
    return 2.0 * np.arctan2(num, den)


def folds(S, F, det=None) -> int:
    """Number of faces that are not positively oriented on the sphere. det (m,), optional:
    `orientation(S, F)`, if already computed."""
    return int(np.count_nonzero((orientation(S, F) if det is None else det) <= 0.0))


def coverage_error(S, F, det=None) -> float:
    """Relative error of the summed signed solid angles against 4π; 0 when the faces cover the
    sphere exactly once. det (m,), optional: `orientation(S, F)`, if already computed."""
    return float(abs(solid_angles(S, F, det).sum() - 4.0 * np.pi) / (4.0 * np.pi))


def log_area_ratios(V, F, S, det=None) -> np.ndarray:
    """log(sphere area share / mesh area share) per face, (m,); 0 everywhere for an equal-area map.
    Faces of zero mesh area or zero (or negative) solid angle get ±inf. det (m,), optional:
    `orientation(S, F)`, if already computed."""
    mesh = face_areas(V, F)
    sphere = solid_angles(S, F, det)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log((sphere / sphere.sum()) / (mesh / mesh.sum()))


def area_distortion(V, F, S, det=None) -> float:
    """Mean |log area ratio| over faces, with both areas normalized to their totals. det (m,),
    optional: `orientation(S, F)`, if already computed."""
    return float(np.mean(np.abs(log_area_ratios(V, F, S, det))))


def angle_distortion(V, F, S) -> tuple[float, float]:
    """Mean and maximum |angle on the sphere mesh − angle on the mesh| over all face corners, in
    degrees. The sphere mesh is the flat triangulation of the points S (as in Choi et al. 2015)."""
    diff = np.degrees(np.abs(corner_angles(S, F) - corner_angles(V, F)))
    return float(diff.mean()), float(diff.max())


def report(V, F, S) -> dict:
    """All measures of a sphere map as a JSON-ready dict."""
    mean_angle, max_angle = angle_distortion(V, F, S)
    det = orientation(S, F)
    return {
        "vertices": int(len(V)),
        "faces": int(len(F)),
        "folds": folds(S, F, det),
        "coverage_error": coverage_error(S, F, det),
        "angle_distortion_mean_deg": mean_angle,
        "angle_distortion_max_deg": max_angle,
        "area_distortion": area_distortion(V, F, S, det),
    }
