"""`embed`: map a closed genus-0 mesh bijectively onto the unit sphere, by a chosen method, and prove it.

Every result is checked before it is returned: every face positively oriented on the sphere and
the signed solid angles summing to 4π (so the faces cover the sphere exactly once). A method whose
map fails the check is repaired (local untangling of the folds) or replaced by the next method of
its fallback chain, and the info says which; if nothing gives a valid map, MultimorphError.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import MeshTopologyError, MultimorphError
from ..mesh.io import validate
from ..mesh.measure import safe_exponent
from . import quality

# relative error of the summed solid angles against 4π that still counts as covering once
COVERAGE_TOLERANCE = 1e-6


def _area(V, F, progress=None, name="mesh", start=None):
    from .authalic import area_map

    return area_map(V, F, S0=start, progress=progress, name=name, fallback=True), {}


def _conformal(V, F, progress=None, name="mesh"):
    from .conformal import conformal_map

    return conformal_map(V, F)


def _tutte(V, F, progress=None, name="mesh"):
    from .tutte import tutte_map

    return tutte_map(V, F)


# name -> function (V, F, progress, name) -> (S, info); name is the mesh's, for error messages;
# the area method also takes a start (see `embed`)
METHODS = {
    "area": _area,
    "conformal": _conformal,
    "tutte": _tutte,
}
DEFAULT_METHOD = "area"
# what to try, in order, when a method's map cannot be made valid even by untangling it
FALLBACKS = {"area": ["conformal", "tutte"], "conformal": ["tutte", "area"], "tutte": ["conformal", "area"]}


def _require_mesh(V, F, name):
    V, F = validate(V, F, name)
    from ..mesh.check import require_sphere_topology

    require_sphere_topology(V, F, name)
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        k = int((~used).sum())
        raise MeshTopologyError(
            f"{name}: {k} vertices are not used by any face (first: vertex {int(np.flatnonzero(~used)[0])}); "
            "they have no place on the sphere: remove them (multimorph repair)"
        )
    return V, F


def check_map(S, F) -> str | None:
    """Why S (n, 3) is not a valid sphere map of F (m, 3), or None if it is: finite unit vectors,
    every face positively oriented, solid angles summing to 4π."""
    if S is None or S.ndim != 2 or S.shape[1] != 3 or len(S) <= int(F.max()):
        return "no map"
    if not np.isfinite(S).all():
        return "non-finite positions"
    det = quality.orientation(S, F)
    k = int(np.count_nonzero(det <= 0.0))  # quality.folds, with det kept for the solid angles
    if k:
        return f"{k} folded faces"
    err = quality.coverage_error(S, F, det)
    if not err <= COVERAGE_TOLERANCE:
        return f"solid angles sum to 4π·{1 + err:.9g}"
    return None


def _normalized(S):
    """S with unit rows; rows already unit to 1e-13 are left bit for bit as the method made them,
    since renormalizing by one rounding can flip the orientation of a face of determinant ~1e-18."""
    S = np.array(S, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.linalg.norm(S, axis=1)
        off = ~(np.abs(norm - 1.0) <= 1e-13)
        S[off] /= norm[off, None]
    return S


def _untangle(S, F, name):
    try:
        from .foldfree import untangle
    except ImportError:
        return None
    if not np.isfinite(S).all():
        return None
    try:
        return _normalized(untangle(S, F, name=name))
    except MultimorphError:
        return None


def _repaired(S, F, name):
    """(S, problem) after untangling S's folds, problem None if that made it valid."""
    if S is None:
        return None, "no map"
    fixed = _untangle(S, F, name)
    if fixed is None:
        return S, "could not be untangled"
    return fixed, check_map(fixed, F)


def _run(method, V, F, progress=None, name="mesh", start=None):
    """(S, info, problem): the method's map, its info, and why it is not valid (None if it is)."""
    try:
        out = METHODS[method](V, F, progress=progress, name=name, **({} if start is None else {"start": start}))
    except MultimorphError as exc:
        return None, {}, str(exc)
    S, info = out if isinstance(out, tuple) else (out, {})
    S = _normalized(S)
    return S, dict(info), check_map(S, F)


def embed(V, F, method: str = DEFAULT_METHOD, return_info: bool = False, name: str = "mesh", progress=None,
          start=None):
    """Map a closed genus-0 mesh onto the unit sphere, bijectively.

    V (n, 3) float, F (m, 3) int, counter-clockwise seen from outside. method: one of METHODS
    ("area": area-preserving, the default; "conformal": angle-preserving; "tutte": the
    barycentric baseline). progress, optional, is called with a fraction in [0, 1] by the methods
    that iterate (area). start (n, 3), optional, for the area method only: a sphere map of the
    mesh to start from (e.g. its conformal map aligned to another shape's, so that their area
    maps come out alike); where it cannot be untangled or ends far from equal area, the
    method's own starts follow. Returns S (n, 3) float64 unit vectors in the vertex order of V; with
    return_info also a dict: method, fallback (None or what produced the map instead), folds,
    coverage_error, angle_distortion_mean_deg, angle_distortion_max_deg, area_distortion (mean
    |log area ratio|), seconds, and the details of the method that made the map. Raises
    MeshTopologyError for a mesh that is not closed genus-0, MultimorphError if no valid map
    could be made."""
    if method not in METHODS:
        raise MultimorphError(f"{name}: unknown embedding method '{method}'; use one of {', '.join(METHODS)}")
    if start is not None and method != "area":
        raise MultimorphError(f"{name}: a start map is used by the area method only, not by '{method}'")
    began = time.perf_counter()
    V, F = _require_mesh(V, F, name)
    V = np.ldexp(V, safe_exponent(V))
    tried = []
    fallback = None
    S, info, problem = _run(method, V, F, progress, name, start)
    if problem is not None:
        tried.append(f"{method}: {problem}")
        S, problem = _repaired(S, F, name)
        fallback = "untangle"
    if problem is not None:
        for other in (m for m in FALLBACKS.get(method, METHODS) if m in METHODS and m != method):
            S, info, problem = _run(other, V, F, name=name)
            fallback = other
            if problem is None:
                break
            tried.append(f"{other}: {problem}")
            S, problem = _repaired(S, F, name)
            fallback = f"{other}+untangle"
            if problem is None:
                break
    if problem is None and not tried:
        fallback = None
    if problem is not None:
        raise MultimorphError(
            f"{name}: no fold-free sphere map could be made ({'; '.join(tried)}); "
            "check the mesh for degenerate or self-intersecting faces"
        )
    seconds = time.perf_counter() - began
    if not return_info:
        return S
    report = quality.report(V, F, S)
    details = {k: v for k, v in info.items() if k not in report}
    out = {"method": method, "fallback": fallback, **report, "seconds": seconds, **details}
    if tried:
        out["problems"] = tried
    return S, out
