"""Common sphere grids: the one triangulation of the unit sphere that every shape is sampled on.

A grid is (S, F): unit vectors S (k, 3) and faces F (m, 3) counter-clockwise seen from outside,
covering the sphere exactly once. Specs (as on the command line):

  ico:L        icosahedron subdivided L times, 10 * 4**L + 2 vertices (ico:5 = 10,242)
  uv:MxP       M meridians x P parallels plus one vertex per pole, M * P + 2 vertices
  template:K   input K's own sphere map and faces (K is 0-based, as in Python: template:0 is the
               first input), so that input K is reproduced exactly
  adaptive:K   K vertices placed where the shapes need them: the icosphere one level below the
               finest one with at most K vertices, refined by the remesh stage where any shape's error is largest until it
               has K (adaptive:10242 has the vertex count of ico:5, adaptive:40962 of ico:6)
  FILE         any mesh file whose vertices, scaled to unit length, triangulate the sphere
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshTopologyError, MultimorphError
from ..mesh.measure import SAFE_RANGE, cross

# the default: ico:5's vertex count, placed where the shapes need them (3-11x less error on the genus0 meshes)
DEFAULT_GRID = "adaptive:10242"
MAX_ICO_LEVEL = 8  # ico:8 has 655,362 vertices; beyond that the outputs stop being practical
MAX_GRID_VERTICES = 10 * 4**MAX_ICO_LEVEL + 2  # the most vertices any generated grid may have


@dataclass(frozen=True)
class Grid:
    """A parsed grid: S (k, 3) unit vectors, F (m, 3) outward faces, template = the index of the input
    whose own connectivity this is (None otherwise), spec = the text it came from."""

    S: np.ndarray
    F: np.ndarray
    template: int | None
    spec: str
    budget: int | None = None  # adaptive:K: the vertex count the remesh stage refines to


def unique_edges(F) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges of F (m, 3): E (e, 2) with E[:, 0] < E[:, 1], and FE (m, 3) where FE[f, k]
    is the edge from F[f, k] to F[f, (k + 1) % 3]."""
    F = np.asarray(F, dtype=np.int64)
    H = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    lo, hi = H.min(axis=1), H.max(axis=1)
    n = int(F.max()) + 1
    key, inverse = np.unique(lo * n + hi, return_inverse=True)
    E = np.stack([key // n, key % n], axis=1)
    return E, inverse.reshape(-1, 3)


def normalize(X) -> np.ndarray:
    """Rows of X (k, 3) scaled to unit length (zero rows stay zero)."""
    X = np.asarray(X, dtype=np.float64)
    length = np.linalg.norm(X, axis=1, keepdims=True)
    return np.divide(X, length, out=np.zeros_like(X), where=length > 0)


def require_similar_units(meshes, names=None):
    """Raise unless every shape's coordinates (meshes [(V, F)]), scaled to the set's largest, stay
    above 2**-SAFE_RANGE (a shape of zero size is left to the mesh checks): the shapes of one set
    share a frame and are worked on with one power-of-two scale (`measure.safe_exponent`), and one
    1e20 times smaller than another is a point in it whose areas underflow."""
    names = [f"shape{i}" for i in range(len(meshes))] if names is None else [str(x) for x in names]
    top = [float(np.abs(V).max()) if np.size(V) else 0.0 for V, _ in meshes]
    if not top:
        return
    big = int(np.argmax(top))
    for name, t in zip(names, top):
        if 0.0 < t < 2.0**-SAFE_RANGE * top[big]:
            raise MultimorphError(
                f"{name}: its coordinates are about 10^{np.log10(top[big]) - np.log10(t):.0f} times smaller than "
                f"those of {names[big]}; the shapes of one set must be in similar units: scale it")


def check_shapes(stage, meshes, maps, names, parallel_vertices: int | None = None, also=None,
                 check_maps: bool = True):
    """Shared input check of the correspondence stages: meshes [(V, F)], one sphere map S (n, 3)
    per mesh, optional names. Returns names [str] and [(V, F, S)] with V, F validated and S
    normalized and checked to triangulate the sphere. `stage` ("merge", "remesh") leads the count
    errors; the caller checks how many shapes it needs. parallel_vertices: from this many vertices
    of all shapes together the maps are checked in worker processes (`parallel.parallel_map`; 8
    maps of 100k faces take 0.23 s in one process). also: a function also(V, F, S) of each
    checked shape, run in the same job; with it, its N results are returned third.
    check_maps False: the maps are `align.align_for_remesh`'s, which are conditioned and fold-free
    by both determinants already, so only their shapes and values are checked (8 maps of 100k
    faces: 0.4 s of CPU less).

    The maps are normalized stably, and in a map without folds the clusters of triangles below
    the float spacing are re-embedded (`align.condition_map`, as in every aligned map): a valid
    map from `embed` can have such triangles (the conformal map of a glass, at the end of its
    stem), whose plain determinant a . (b x c), which point location relies on, is rounding
    noise."""
    from ..mesh.io import validate
    # align builds on this module
    from .align import MIN_DET, condition_map, orientation_pair, precision_hint, stable_normalize
    from .parallel import parallel_map

    if len(maps) != len(meshes):
        raise MultimorphError(f"{stage}: {len(meshes)} shapes but {len(maps)} sphere maps")
    names = [f"shape{i}" for i in range(len(meshes))] if names is None else [str(x) for x in names]
    if len(names) != len(meshes):
        raise MultimorphError(f"{stage}: {len(names)} names for {len(meshes)} shapes")
    out = []
    for name, (V, F), S in zip(names, meshes, maps):
        V, F = validate(V, F, name)
        S = np.asarray(S, dtype=np.float64)
        if S.shape != V.shape:
            raise MultimorphError(
                f"{name}: the sphere map has shape {S.shape} but the mesh has {len(V)} vertices; "
                "the map needs one sphere position per vertex"
            )
        if not np.isfinite(S).all() or (np.linalg.norm(S, axis=1) == 0).any():
            raise MultimorphError(f"{name}: the sphere map has NaN, infinite or zero positions; recompute it")
        out.append((V, F, S))
    require_similar_units([(V, F) for V, F, _ in out], names)

    def prepared(i):
        _, F, S = out[i]
        if not check_maps:
            return S, None if also is None else also(out[i][0], F, S)
        S = stable_normalize(S)
        # the determinants once: a map from `align_for_remesh` needs no conditioning, and the
        # sphere check reuses the plain ones
        stable, plain = orientation_pair(S, F)
        if not (stable > 0).all():  # folds are the caller's to fix
            check_sphere_mesh(S, F, f"{names[i]} (sphere map)")
        if (stable < MIN_DET).any() or (plain <= 0.0).any():
            S = condition_map(S, F)
            plain = plain_orientation(S, F)
            if not (plain > 0).all():  # not folded: faces below the float spacing
                raise MeshTopologyError(f"{names[i]} (sphere map): the map has no folds, but faces too small to "
                                        f"locate points in{precision_hint(S, F)}")
        check_sphere_mesh(S, F, f"{names[i]} (sphere map)", det=plain)
        return S, None if also is None else also(out[i][0], F, S)

    parallel = parallel_vertices is not None and sum(len(V) for V, _, _ in out) >= parallel_vertices
    maps, extra = zip(*parallel_map(prepared, len(out), parallel)) if out else ((), ())
    shapes = [(V, F, S) for (V, F, _), S in zip(out, maps)]
    return (names, shapes) if also is None else (names, shapes, list(extra))


def is_template(spec) -> bool:
    """Whether a grid spec (text or `Grid`) names an input's own connectivity (template:K)."""
    if isinstance(spec, Grid):
        return spec.template is not None
    return isinstance(spec, str) and _TEMPLATE.fullmatch(spec.strip()) is not None


def subdivide(S, F) -> tuple[np.ndarray, np.ndarray]:
    """One 1-to-4 split of every face of a sphere mesh, the edge midpoints pushed out to the sphere.
    S (k, 3), F (m, 3) -> S (k + e, 3) (old vertices first, in order), F (4 m, 3)."""
    E, FE = unique_edges(F)
    S = np.concatenate([S, normalize(S[E[:, 0]] + S[E[:, 1]])])
    mid = FE + len(S) - len(E)  # mid[f, k] is the midpoint of edge F[f, k] - F[f, k+1]
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    F = np.concatenate(
        [np.stack(t, axis=1) for t in ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))]
    )
    return S, F


def plain_orientation(S, F) -> np.ndarray:
    """The plain determinant a . (b x c) (m,) of every spherical triangle of S (k, 3), F (m, 3), as
    point location's edge planes see it: rounding noise on triangles below the float spacing,
    where `sphere.quality.orientation` is accurate."""
    return np.einsum("ij,ij->i", S[F[:, 0]], cross(S[F[:, 1]], S[F[:, 2]]))


def _outward(S, F) -> np.ndarray:
    det = plain_orientation(S, F)
    F = F.copy()
    F[det < 0] = F[det < 0][:, ::-1]
    return F


def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """The regular icosahedron on the unit sphere: S (12, 3), F (20, 3) outward."""
    t = (1.0 + 5.0**0.5) / 2.0
    S = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
         [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
        dtype=np.float64,
    )  # fmt: skip
    F = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
         [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
         [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
        dtype=np.int64,
    )  # fmt: skip
    S = normalize(S)
    return S, _outward(S, F)


def icosphere(level: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron subdivided `level` times, midpoints projected to the sphere after each step.
    Returns S (10 * 4**level + 2, 3) unit vectors and F (20 * 4**level, 3) outward faces."""
    level = int(level)
    if not 0 <= level <= MAX_ICO_LEVEL:
        raise MultimorphError(f"ico:{level}: the level must be between 0 and {MAX_ICO_LEVEL}")
    S, F = icosahedron()
    for _ in range(level):
        S, F = subdivide(S, F)
    return S, F


def uv_sphere(meridians: int, parallels: int) -> tuple[np.ndarray, np.ndarray]:
    """Latitude-longitude grid: `parallels` rings of `meridians` vertices at evenly spaced polar
    angles strictly between the poles, plus one vertex at each pole (no seam duplicates, so no
    zero-area faces). Returns S (M P + 2, 3) with the north pole first and the south pole last, and
    F (2 M P, 3) outward faces."""
    M, P = int(meridians), int(parallels)
    if M < 3 or P < 1:
        raise MultimorphError(f"uv:{M}x{P}: a uv grid needs at least 3 meridians and 1 parallel")
    if M * P + 2 > MAX_GRID_VERTICES:
        raise MultimorphError(f"uv:{M}x{P}: {M * P + 2} vertices is more than the {MAX_GRID_VERTICES} a grid may "
                              "have; give fewer meridians or parallels (e.g. uv:256x128)")
    theta = np.pi * np.arange(1, P + 1) / (P + 1)
    phi = 2.0 * np.pi * np.arange(M) / M
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack([st * np.cos(phi), st * np.sin(phi), np.broadcast_to(ct, (P, M))], axis=2)
    S = np.concatenate([[[0.0, 0.0, 1.0]], ring.reshape(-1, 3), [[0.0, 0.0, -1.0]]])
    south = len(S) - 1
    j = np.arange(M)
    idx = 1 + np.arange(P)[:, None] * M + j  # idx[r, j]: vertex j of ring r
    nxt = np.roll(idx, -1, axis=1)
    parts = [np.stack([np.zeros(M, np.int64), idx[0], nxt[0]], axis=1)]
    if P > 1:
        a, b = idx[:-1].ravel(), idx[1:].ravel()
        an, bn = nxt[:-1].ravel(), nxt[1:].ravel()
        parts += [np.stack([a, b, bn], axis=1), np.stack([a, bn, an], axis=1)]
    parts.append(np.stack([np.full(M, south, np.int64), nxt[-1], idx[-1]], axis=1))
    return S, np.concatenate(parts).astype(np.int64)


def check_sphere_mesh(S, F, name="grid", det=None) -> None:
    """Raise MeshTopologyError unless unit vectors S (k, 3) with faces F (m, 3) triangulate the
    sphere exactly once: closed and consistently oriented (every edge used once in each direction),
    Euler characteristic 2, every vertex used, every spherical triangle positively oriented (no folds,
    no zero-area faces) and total solid angle 4 pi. det (m,), optional: `plain_orientation(S, F)`
    if the caller has it."""
    S = np.asarray(S, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if len(F) < 4:
        raise MeshTopologyError(f"{name}: {len(F)} faces cannot cover the sphere; at least 4 are needed")
    H = np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)
    n = len(S)
    key = np.sort(H[:, 0] * n + H[:, 1])
    if (key[1:] == key[:-1]).any() or (H[:, 0] == H[:, 1]).any():
        raise MeshTopologyError(
            f"{name}: some edge is used twice in the same direction (non-manifold or inconsistently "
            "oriented); a closed, consistently oriented sphere mesh is needed"
        )
    rev = H[:, 1] * n + H[:, 0]
    pos = np.searchsorted(key, rev).clip(max=len(key) - 1)
    if (key[pos] != rev).any():
        raise MeshTopologyError(f"{name}: the mesh is open or inconsistently oriented; a closed sphere mesh is needed")
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        raise MeshTopologyError(
            f"{name}: {int((~used).sum())} vertices are used by no face; remove them"
        )
    euler = n - len(H) // 2 + len(F)
    if euler != 2:
        raise MeshTopologyError(f"{name}: the mesh has Euler characteristic {euler}, not 2 (a sphere)")
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    det = plain_orientation(S, F) if det is None else det
    den = 1.0 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
    total = 2.0 * np.arctan2(det, den).sum()
    if (det <= 0).all() and abs(total + 4 * np.pi) < 1e-6 * 4 * np.pi:
        raise MeshTopologyError(f"{name}: all faces wind inward; reverse the face orientation")
    if (det <= 0).any():
        first = int(np.flatnonzero(det <= 0)[0])
        raise MeshTopologyError(
            f"{name}: {int((det <= 0).sum())} of {len(F)} faces are folded or degenerate on the sphere "
            f"(first: face {first}); a fold-free sphere mesh centred at the origin is needed"
        )
    if abs(total - 4 * np.pi) > 1e-6 * 4 * np.pi:
        raise MeshTopologyError(
            f"{name}: the faces cover {total / (4 * np.pi):.6f} times the sphere, not once; "
            "a fold-free sphere mesh centred at the origin is needed"
        )


def read_grid(path) -> tuple[np.ndarray, np.ndarray]:
    """A sphere mesh from a file: vertices scaled to unit length about the origin, checked to
    triangulate the sphere once. Returns S (k, 3), F (m, 3)."""
    from ..mesh.io import read

    V, F = read(path)
    length = np.linalg.norm(V, axis=1)
    if (length == 0).any():
        raise MeshTopologyError(
            f"{path}: vertex {int(np.flatnonzero(length == 0)[0])} is at the origin, so it has no direction "
            "on the sphere; a sphere mesh centred at the origin is needed"
        )
    S = V / length[:, None]
    check_sphere_mesh(S, F, str(path))
    return S, F


_ICO = re.compile(r"ico:(\d+)")
_UV = re.compile(r"uv:(\d+)[xX](\d+)")
_TEMPLATE = re.compile(r"template:(-?\d+)")
_ADAPTIVE = re.compile(r"adaptive:(\d+)")


def _template_index(text, count) -> int:
    """K of a "template:K" spec, checked against the number of inputs."""
    k = int(_TEMPLATE.fullmatch(text).group(1))
    if not 0 <= k < count:
        raise MultimorphError(
            f"{text}: there is no input {k}; K is 0-based and must be between 0 and {count - 1}"
            if count
            else f"{text}: there are no inputs to take the template from"
        )
    return k


def early_grid(spec, count):
    """A grid spec checked before any sphere map exists, so that a bad one is refused before the
    embedding: the parsed `Grid` (made or read once, and handed on to `remesh`), or for template:K,
    whose grid is input K's map, the spec itself once K is known to name one of the count inputs."""
    if is_template(spec):
        _template_index(str(spec).strip(), count)
        return spec
    return parse_grid(spec)


def parse_grid(spec, maps=()) -> Grid:
    """The common grid a spec names ("ico:L", "adaptive:K", "uv:MxP", "template:K", or a mesh file
    path). An adaptive grid's S, F are its start; `remesh` refines it to its budget.

    maps: the inputs' sphere maps as (S_i (n_i, 3), F_i (m_i, 3)) pairs, needed by template:K, where
    K is 0-based (template:0 is the first input). A (S, F) pair is accepted as spec too."""
    if isinstance(spec, Grid):
        return spec
    if isinstance(spec, tuple) and len(spec) == 2:
        S, F = normalize(spec[0]), np.asarray(spec[1], dtype=np.int64)
        check_sphere_mesh(S, F, "grid")
        return Grid(S, F, None, "custom")
    text = str(spec).strip()
    if m := _ICO.fullmatch(text):
        S, F = icosphere(int(m.group(1)))
        return Grid(S, F, None, text)
    if m := _UV.fullmatch(text):
        S, F = uv_sphere(int(m.group(1)), int(m.group(2)))
        return Grid(S, F, None, text)
    if m := _ADAPTIVE.fullmatch(text):
        k = int(m.group(1))
        if not 162 <= k <= MAX_GRID_VERTICES:
            raise MultimorphError(f"{text}: an adaptive grid needs between 162 and {MAX_GRID_VERTICES} vertices")
        # start a quarter of the way: coarse enough to leave most vertices to the refinement,
        # fine enough that its error estimate sees every feature
        level = 1
        while 10 * 4 ** (level + 2) + 2 <= k:
            level += 1
        S, F = icosphere(level)
        return Grid(S, F, None, text, budget=k)
    if _TEMPLATE.fullmatch(text):
        k = _template_index(text, len(maps))
        S, F = maps[k]
        return Grid(normalize(S), np.asarray(F, dtype=np.int64), k, text)
    from ..mesh.formats import FORMATS

    if Path(text).suffix.lower() in FORMATS or Path(text).exists():
        S, F = read_grid(text)
        return Grid(S, F, None, text)
    raise MultimorphError(
        f"{text}: unknown grid; use ico:L (e.g. ico:5), adaptive:K (K vertices, e.g. adaptive:10242), "
        "uv:MxP (e.g. uv:64x32), template:K (K the 0-based input index) or a sphere mesh file"
    )
