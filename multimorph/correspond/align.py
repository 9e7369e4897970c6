"""Alignment: make the N sphere maps agree, so that corresponding parts land on the same sphere points.

"auto" first tries intrinsic alignment, which no placement of the shapes can mislead:

0. `field_params`: the log area ratio of a conformal map is its conformal factor, intrinsic, so the
   Möbius-centred conformal maps of two poses of one body differ by a rotation, which the fields
   find (coarse-to-fine search over SO(3), then least squares). Area-preserving maps have a flat
   field: `assisted_params` embeds the shapes conformally too, aligns those, fits each area map's
   rotation to the correspondence they give, and polishes it so that the conformal factors agree
   on the area maps themselves. Rigid pre-alignment of posed surfaces turned
   lion poses around (ICP fits them better back to front); this does not.

"warp" is "auto" and then, for area maps aligned through conformal maps, each map but the first
warped so that the shapes' conformal factors agree on the sphere (`warp.field_warp`) and made
even again by the area map's relaxation: for poses of one body, past what a rotation reaches.

Without usable fields (a sphere among the shapes), two stages, both on plain arrays:

1. `rigid_align` moves every shape onto the first one (centroid, optional scale, principal axes,
   then ICP). Principal axes fix a frame only up to the signs (and, for nearly equal moments, the
   order) of its axes; the third moments pick the signs, but mirror-symmetric shapes have none to
   give, so every proper signed permutation of the axes is tried with a few ICP steps and the best
   is refined. Point-to-plane steps against the exact surface end it, so two copies of one shape
   align to rounding.
2. `align_maps` moves every map on the sphere. "rigid": the rotation that best fits each map to the
   directions of its aligned shape about its centroid (Kabsch, area-weighted). "auto": then, for
   every map but the first, the rotation that makes the aligned surfaces agree best through the
   two maps (area-uniform samples of each surface, carried to the other through the maps; the
   rigid frame stays fixed), searched over SO(3) and refined by robust fits to closest-point
   pairs, then a Möbius refinement, kept only where it beats the rotation clearly (a boost
   concentrates grid points on one side).

The shapes are not moved by the alignment, but `rigid_motion` gives the rigid motion into the
first shape's frame that the aligned maps imply (identity where the input placement fits as
well), which `compatible.make_compatible` applies before remeshing or merging, so that blends average
corresponding points that are near each other in space.

Only rotations and orientation-preserving Möbius maps are applied, so a fold-free map stays
fold-free in exact arithmetic. In floating point two things need care. Conformal and Tutte maps
of long limbs hold clusters of triangles finer than the float spacing away from the pole they
sit at; rotating them would fold some, so such clusters are re-embedded first (`condition_map`,
a no-op on maps without degenerate faces). And a Möbius map can flip a triangle that spans a large
part of the sphere; it is then applied gradually by safe steps, or replaced by the rotation.
Orientation tests use det = a . ((b - a) x (c - a)), accurate relative to the triangle's size.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..mesh.laplacian import adjacency, vertex_areas
from ..errors import MultimorphError
from ..mesh.measure import cross, safe_exponent
from ..sphere.quality import orientation  # det[a, b, c], accurate on tiny triangles; re-exported
from .grids import normalize, plain_orientation, require_similar_units
from .locate import EPS, barycentric_in, build_index, edge_scores, locate
from .parallel import parallel_map

MODES = ("none", "rigid", "auto", "warp")
DEFAULT_MODE = "auto"
ICP_SAMPLES = 3000  # area-uniform surface samples per shape for ICP
ICP_ITERATIONS = 15
ICP_START_ITERATIONS = 4  # per candidate frame, before the best few are refined
SCREEN_SAMPLES = 500  # of the ICP samples, used to screen the candidate frames
ICP_REFINED = 2
# point-to-plane steps against exact closest points that end the rigid alignment, on this many
# samples, unless the median distance (relative to the size) shows that the shapes differ
EXACT_ITERATIONS = 12
EXACT_SAMPLES = 1000
EXACT_GAP = 2e-3
TRIM = 2.5  # ICP pairs farther than this times the median pair distance are ignored
SEARCH_ROTATIONS = 2048  # quasi-uniform rotations of the coarse search over SO(3)
SEARCH_KEEP = 3  # best rotations of the search refined by ICP
SEARCH_SAMPLES = 128  # evaluation samples per shape in the first pass of the search
EVAL_SAMPLES = 1500  # area-uniform samples per shape that measure agreement
ROTATION_ICP_ITERATIONS = 12
MAP_ICP_ITERATIONS = 20
MAP_ICP_TOLERANCE = 1e-5  # radians (and boost units) per iteration
CLOSEST_SAMPLES = 20000  # surface samples per shape for the closest-point pairs of the map ICP
# a Möbius refinement must lower the disagreement by this factor to replace the best rotation
MOBIUS_GAIN = 0.9
MAX_BOOST = 0.9  # |c| of a boost, kept inside the ball
UNTANGLE_ROUNDS = 3
BOOST_STEPS = 8
# determinant below which a face counts as degenerate: conformal and Tutte maps of long limbs hold
# clusters of such faces, finer than the float spacing off the pole they sit at, which any rotation
# would fold; they are re-embedded first (moving only vertices of degenerate maps)
MIN_DET = 1e-13
# regions (vertices) up to which `condition_map` grows one ring per fit; larger ones double in size
CONDITION_STEP_VERTICES = 2000
ICP_TOLERANCE = 1e-6  # relative change of the RMS pair distance that ends ICP
WORKERS = 1  # KD-tree query threads: more only cost on a busy machine with these query sizes
COARSE_TABLE = 4000  # samples of the table that the coarse rotation search reads
INPUT_FRAME_TOLERANCE = 1.15  # the input frame is kept if its ICP error is within this factor of the best
# motions into the first shape's frame below both (radians, share of the size) are not applied
SMALL_ANGLE = np.radians(10.0)
SMALL_SHIFT = 0.02
# area fields (`area_field`): log area ratios clipped (conformal maps of limbs reach e^70), the
# area-weighted spread above which a field aligns maps (conformal maps: ~2; area maps: ~0.1)
FIELD_CLIP = (-4.0, 8.0)
# a field's area-weighted spread that makes it usable: area maps measured 0.001-0.08 (50k-vertex
# samples, spot, bunny), conformal maps 0.27 (cube, 50k) to 3.5; a sphere's conformal map ~0
FIELD_MIN_SPREAD = 0.2
PARALLEL_MIN_VERTICES = 100_000  # vertices of all shapes together from which per-shape steps run on all cores
SPHERE_TOLERANCE = 1e-3  # relative radial spread below which a shape is a round sphere
FIELD_ROTATIONS = 4096
FIELD_COARSE_LEVEL = 2  # icosphere levels of the coarse and fine search grids (162, 642 points)
FIELD_FINE_LEVEL = 3
FIELD_RERANK = 256
FIELD_REFINED = 8
FIELD_BALLS = (0.2, 0.08, 0.03)  # radians: the local searches around the best rotations
FIELD_BALL_ROTATIONS = 48
FIELD_TABLE = (256, 512)  # latitude x longitude cells of the table the search reads fields from
FIELD_PICK_LEVEL = 4  # the grid (2562 points) that picks among the locally refined rotations
FIELD_SMOOTHING = 10  # halving steps towards the ring average
FIELD_POLISH_NFEV = 30
POLISH_STEP = 1e-4  # radians, the rotation's central differences on fixed triangles: far below the vertex spacing
# relative step (radians, for rotations of about 1 rad) that ends the polish: with the default 1e-8 a
# sixth of the evaluations shrank steps below 1e-5 degrees (8 samples of 50k vertices: 159 -> 132
# evaluations; 9 lion poses' correspondence 4.82 -> 4.79 %)
POLISH_XTOL = 1e-5
ASSIST = True  # maps without an area field are aligned through the shapes' conformal maps
ASSIST_POINTS = 4000  # vertices per shape whose conformal partners fit its map
FIELD_FIT_POINTS = 4000


# ---------------------------------------------------------------- rigid transforms


def kabsch(A, B, w=None) -> np.ndarray:
    """The rotation R (3, 3) minimizing sum w |R a - b|^2 over rows a of A (k, 3), b of B (k, 3)."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    w = np.ones(len(A)) if w is None else np.asarray(w, dtype=np.float64)
    H = (A * w[:, None]).T @ B
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def _similarity(A, B, w, scale, s=1.0):
    """(R, t, s) minimizing sum w |s R a + t - b|^2 (Umeyama 1991); s stays as given unless scale."""
    w = w / w.sum()
    ca, cb = w @ A, w @ B
    A0, B0 = A - ca, B - cb
    H = (A0 * w[:, None]).T @ B0
    U, sig, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    D = np.array([1.0, 1.0, d])
    R = Vt.T @ np.diag(D) @ U.T
    if scale:
        var = float(w @ (A0**2).sum(axis=1))
        s = float((sig * D).sum() / var) if var > 0 else 1.0
    return R, cb - s * R @ ca, s


def apply_rigid(V, transform) -> np.ndarray:
    """V (n, 3) moved by transform = (R (3, 3), t (3,), s): s R v + t per row."""
    R, t, s = transform
    return s * np.asarray(V, dtype=np.float64) @ np.asarray(R).T + np.asarray(t)


def surface_moments(V, F) -> tuple[float, np.ndarray, np.ndarray]:
    """Area, area centroid (3,) and second moment about the centroid (3, 3) of the surface V (n, 3),
    F (m, 3), integrated exactly over the triangles (independent of the tessellation)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(cross(b - a, c - a), axis=1)
    total = float(area.sum())
    if not total > 0:
        raise MultimorphError("align: a shape has zero surface area")
    s = a + b + c
    centroid = (area @ s) / (3.0 * total)
    # integral of x x^T over a triangle: A / 12 (a a^T + b b^T + c c^T + s s^T)
    X = [a - centroid, b - centroid, c - centroid]
    s0 = X[0] + X[1] + X[2]
    M = sum(np.einsum("k,ki,kj->ij", area, x, x) for x in X) + np.einsum("k,ki,kj->ij", area, s0, s0)
    return total, centroid, M / (12.0 * total)


def _third_moments(V, F, centroid, axes):
    """Integral of ((x - centroid) . e)^3 over the surface for every axis e (columns of axes), (3,)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(cross(b - a, c - a), axis=1)
    u = [(x - centroid) @ axes for x in (a, b, c)]  # (m, 3) each
    # integral of a linear u cubed over a triangle: A / 10 (sum u_i^3 + sum_{i != j} u_i^2 u_j + u_a u_b u_c)
    s = u[0] + u[1] + u[2]
    cubes = u[0] ** 3 + u[1] ** 3 + u[2] ** 3
    squares = u[0] ** 2 + u[1] ** 2 + u[2] ** 2
    mixed = s * squares - cubes  # sum over i != j of u_i^2 u_j
    return area @ (cubes + mixed + u[0] * u[1] * u[2]) / 10.0


def principal_frame(V, F) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The surface's principal frame: centroid (3,), axes (3, 3) as columns (a rotation, largest
    moment first) with each of the two most skewed axes pointing to its positive third moment and
    the remaining one completing a right-handed frame, moments (3,) and area."""
    area, centroid, M = surface_moments(V, F)
    moments, axes = np.linalg.eigh(M)
    moments, axes = moments[::-1], axes[:, ::-1].copy()
    skew = _third_moments(V, F, centroid, axes)
    order = np.argsort(-np.abs(skew) / np.maximum(moments, 1e-300) ** 1.5)
    for k in order[:2]:
        if skew[k] < 0:
            axes[:, k] *= -1
    if np.linalg.det(axes) < 0:
        axes[:, order[2]] *= -1
    return centroid, axes, moments, area


def _proper_signed_permutations():
    """The 24 rotations (24, 3, 3) that map the coordinate axes onto themselves."""
    out = []
    for perm in ([0, 1, 2], [1, 2, 0], [2, 0, 1], [0, 2, 1], [2, 1, 0], [1, 0, 2]):
        for signs in np.ndindex(2, 2, 2):
            P = np.zeros((3, 3))
            P[np.arange(3), perm] = 1.0 - 2.0 * np.array(signs)
            if np.linalg.det(P) > 0:
                out.append(P)
    # the identity first, so that ties go to the third-moment frame
    out.sort(key=lambda P: -np.trace(P))
    return np.array(out)


def _samples(V, F, count, seed):
    from ..mesh.distance import sample_surface

    return sample_surface(V, F, count, seed=seed)


def icp(X, Y, transform, iterations=ICP_ITERATIONS, scale=False, tree=None, symmetric=True):
    """Refine transform = (R, t, s) so that s R X + t fits the point set Y: point-to-point ICP with
    trimmed pairs, both ways unless not symmetric. X (k, 3), Y (l, 3); tree: a cKDTree of Y.
    Returns (R, t, s) and the final RMS pair distance."""
    tree_y = tree or cKDTree(Y)
    R, t, s = transform
    err = np.inf
    for _ in range(iterations):
        Xm = s * X @ R.T + t
        d1, j = tree_y.query(Xm, workers=WORKERS)
        A, B, d = X, Y[j], d1
        if symmetric:
            d2, i = cKDTree(Xm).query(Y, workers=WORKERS)
            A = np.concatenate([X, X[i]])
            B = np.concatenate([Y[j], Y])
            d = np.concatenate([d1, d2])
        keep = d <= TRIM * np.median(d) + 1e-300
        R, t, s = _similarity(A[keep], B[keep], np.ones(int(keep.sum())), scale, s)
        new = float(np.sqrt(np.mean(d**2)))
        if abs(err - new) <= ICP_TOLERANCE * max(new, 1e-300):
            err = new
            break
        err = new
    Xm = s * X @ R.T + t
    d1, _ = tree_y.query(Xm, workers=WORKERS)
    if not symmetric:
        return (R, t, s), float(np.sqrt(np.mean(d1**2)))
    d2, _ = cKDTree(Xm).query(Y, workers=WORKERS)
    return (R, t, s), float(np.sqrt(0.5 * (np.mean(d1**2) + np.mean(d2**2))))


def rigid_align(meshes, scale: bool = False, samples: int = ICP_SAMPLES) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Rigid (with scale: similarity) transforms (R (3, 3), t (3,), s) that move every shape of
    meshes (N pairs V (n_i, 3), F (m_i, 3)) onto the first: s R v + t. The first gets the identity;
    with scale, s makes the surface areas equal (a scale fitted by ICP would shrink onto parts).
    Principal frames with third-moment signs start ICP; every proper signed permutation of the
    axes is tried, so symmetric shapes and nearly equal moments cannot send it the wrong way."""
    frames = [principal_frame(np.asarray(V, np.float64), np.asarray(F, np.int64)) for V, F in meshes]
    c0, E0, _, area0 = frames[0]
    Y = _samples(*meshes[0], samples, seed=0)
    tree = cKDTree(Y)
    out = [(np.eye(3), np.zeros(3), 1.0)]
    candidates = _proper_signed_permutations()
    for k in range(1, len(meshes)):
        ck, Ek, _, areak = frames[k]
        X = _samples(*meshes[k], samples, seed=k)
        s = float(np.sqrt(area0 / areak)) if scale else 1.0
        starts = []
        Xs = X[:: max(1, len(X) // SCREEN_SAMPLES)]
        for P in candidates:
            R = E0 @ P @ Ek.T
            tr = (R, c0 - s * R @ ck, s)
            tr, err = icp(Xs, Y, tr, ICP_START_ITERATIONS, tree=tree, symmetric=False)
            starts.append((err, len(starts), tr))
        starts.sort(key=lambda e: (e[0], e[1]))
        best = None
        for err0, _, tr in starts[:ICP_REFINED]:
            tr, err = icp(X, Y, tr, ICP_ITERATIONS, tree=tree)
            if best is None or err < best[0] * (1 - 1e-9):
                best = (err, tr)
        # the input frame itself (centroids on each other), refined: shapes modelled in one frame
        # (a cube and a cylinder around one origin) keep their placement unless another frame fits
        # clearly better; for symmetric shapes ICP's choice among equal frames is arbitrary
        tr, err = icp(X, Y, (np.eye(3), c0 - s * ck, s), ICP_ITERATIONS, tree=tree)
        if err <= INPUT_FRAME_TOLERANCE * best[0]:
            best = (err, tr)
        out.append(_refine_exact(X, meshes[0], best[1]))
    return out


def _refine_exact(X, mesh, transform, iterations=EXACT_ITERATIONS):
    """A few point-to-plane ICP steps (Chen & Medioni) of the samples X (k, 3) against the exact
    closest points of the reference surface mesh = (V, F), trimmed: for two copies of one shape
    this converges to the true motion (quadratically near it), which sample-to-sample pairs only
    approximate. The scale s stays."""
    from ..mesh.distance import point_mesh_distance

    V, F = mesh
    R, t, s = transform
    n_face = cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n_face /= np.maximum(np.linalg.norm(n_face, axis=1, keepdims=True), 1e-300)
    size = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    X = X[:: max(1, len(X) // EXACT_SAMPLES)]
    for _ in range(iterations):
        Y = s * X @ R.T + t
        d, q, f = point_mesh_distance(Y, V, F, return_closest=True)
        if np.median(d) > EXACT_GAP * size:
            break  # different shapes: there is no exact motion to converge to
        keep = d <= TRIM * np.median(d) + 1e-300
        Y, q, nrm = Y[keep], q[keep], n_face[f[keep]]
        c = Y.mean(axis=0)
        # residual (Y + w x (Y - c) + u - q) . n, linear in the small rotation w and shift u
        A = np.concatenate([cross(Y - c, nrm), nrm], axis=1)
        b = np.einsum("ij,ij->i", q - Y, nrm)
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        w, u = x[:3], x[3:]
        dR = Rotation.from_rotvec(w).as_matrix()
        R = dR @ R
        t = dR @ (t - c) + c + u
        if np.abs(x).max() < 1e-14:
            break
    return R, t, s


# ---------------------------------------------------------------- Möbius maps of the sphere


def mobius(S, params) -> np.ndarray:
    """The Möbius map x -> R boost_c(x) applied to unit vectors S (n, 3): params (6,) = rotation
    vector (3,) of R and the boost centre c (3,), |c| < 1 (see `multimorph.sphere.mobius.boost`)."""
    from ..sphere.mobius import boost

    params = np.asarray(params, dtype=np.float64)
    c = params[3:]
    X = np.asarray(S, dtype=np.float64)
    if np.any(c != 0):
        X = boost(X, c)
    return X @ Rotation.from_rotvec(params[:3]).as_matrix().T


def _boost_from(v, max_boost):
    """A boost centre inside the ball of radius max_boost from any v (3,) (smooth, c ~ v near 0)."""
    r = float(np.linalg.norm(v))
    return v * (max_boost * np.tanh(r / max_boost) / r) if r > 0 else np.zeros(3)


def _boost_to(c, max_boost):
    r = float(np.linalg.norm(c))
    if r == 0:
        return np.zeros(3)
    r = min(r, max_boost * (1 - 1e-9))
    return c / np.linalg.norm(c) * (max_boost * np.arctanh(r / max_boost))


def fit_mobius(A, B, w=None, start=None, max_boost=MAX_BOOST) -> np.ndarray:
    """Möbius params (6,) (see `mobius`) minimizing sum w |M(a) - b|^2 over rows of A, B (k, 3),
    started from `start` (default: the best rotation); the boost stays within |c| < max_boost."""
    from scipy.optimize import least_squares

    A = normalize(A)
    B = normalize(B)
    w = np.ones(len(A)) if w is None else np.asarray(w, dtype=np.float64)
    sw = np.sqrt(w / w.sum())[:, None]
    if start is None:
        start = _rotvec(kabsch(A, B, w))
    start = np.asarray(start, dtype=np.float64)

    def params(x):
        return np.r_[x[:3], _boost_from(x[3:], max_boost)]

    def residual(x):
        return ((mobius(A, params(x)) - B) * sw).ravel()

    x0 = np.r_[start[:3], _boost_to(start[3:], max_boost)]
    # solved for the change from the start: MINPACK sizes its first step by |x|, which would
    # stall a start within rounding of the identity
    step = least_squares(lambda d: residual(x0 + d), np.zeros(6), method="lm", max_nfev=200).x
    return params(x0 + step)


def orientation_pair(S, F) -> tuple[np.ndarray, np.ndarray]:
    """`orientation` (m,) and the plain a . (b x c) (m,) (`grids.plain_orientation`), bit for bit,
    from one gather of the corners: the checks of every moved map need both."""
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    return np.einsum("ij,ij->i", a, cross(b - a, c - a)), np.einsum("ij,ij->i", a, cross(b, c))


def _cubic(S0, S1, F):
    """Coefficients (4, m) of the well-conditioned det along S0 + t (S1 - S0), lowest first."""
    D = S1 - S0
    a, da = S0[F[:, 0]], D[F[:, 0]]
    u, du = S0[F[:, 1]] - a, D[F[:, 1]] - da
    v, dv = S0[F[:, 2]] - a, D[F[:, 2]] - da
    uv, mid, dd = cross(u, v), cross(du, v) + cross(u, dv), cross(du, dv)
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    return np.stack([dot(a, uv), dot(da, uv) + dot(a, mid), dot(da, mid) + dot(a, dd), dot(da, dd)])


def safe_step(S_old, S_new, F, per_vertex=False):
    """The furthest point along normalize((1 - t) S_old + t S_new), t in [0, 1], that keeps every
    face positively oriented by `orientation`, and t. Like `foldfree.largest_safe_step`, but with
    the well-conditioned determinant, so that triangles below the float spacing (conformal maps of
    long limbs) do not stop the step with rounding noise. S_old (n, 3) must be fold-free. With
    per_vertex, every vertex gets its own t (n,): the smallest over its faces, halved where faces
    between vertices of different t still fold, so that one huge sliver does not stall the map."""
    from ..sphere.foldfree import BACKOFF, first_zero

    tf = first_zero(_cubic(S_old, S_new, F))
    if not per_vertex:
        t = 1.0 if np.isinf(tf.min()) else BACKOFF * float(tf.min())
        while True:
            S = stable_normalize((1.0 - t) * S_old + t * S_new)
            if (orientation(S, F) > 0).all():
                return S, t
            if t < 1e-12:
                return S_old.copy(), 0.0
            t *= 0.5
    tv = np.ones(len(S_old))
    np.minimum.at(tv, F.ravel(), np.repeat(np.where(np.isinf(tf), 1.0, BACKOFF * tf), 3))
    for _ in range(64):
        S = stable_normalize((1.0 - tv)[:, None] * S_old + tv[:, None] * S_new)
        bad = orientation(S, F) <= 0
        if not bad.any():
            return S, tv
        tv[np.unique(F[bad])] *= 0.5
    tv[np.unique(F[bad])] = 0.0
    for _ in range(len(S_old)):
        S = stable_normalize((1.0 - tv)[:, None] * S_old + tv[:, None] * S_new)
        S[tv == 0] = S_old[tv == 0]
        bad = orientation(S, F) <= 0
        if not bad.any():
            return S, tv
        if (tv[F[bad]] == 0).all():
            break
        tv[np.unique(F[bad])] = 0.0
    return S_old.copy(), np.zeros(len(S_old))


def stable_normalize(X) -> np.ndarray:
    """Rows of X (n, 3) scaled to unit length so that normalizing them again changes no bit: maps
    with clusters finer than the float spacing must not fold when a later stage normalizes them."""
    X = normalize(X)
    for _ in range(4):
        Y = normalize(X)
        if np.array_equal(X, Y):
            break
        X = Y
    return X


def is_fold_free(S, F) -> bool:
    """Whether every face of the map S (n, 3), F (m, 3) is positively oriented, by `orientation`
    and by the plain a . (b x c) that later stages check, also after S is normalized once more."""
    stable, plain = orientation_pair(S, F)
    return not ((stable <= 0).any() or (plain <= 0).any() or (plain_orientation(normalize(S), F) <= 0).any())


def condition_map(S, F, pinned=None, min_det=MIN_DET, max_fraction=0.25) -> np.ndarray:
    """S (n, 3) with every face's determinant (`orientation`) at least min_det where possible.

    Conformal maps squeeze the tips of long limbs into triangles far below the float spacing,
    whose plain determinant a . (b x c) is rounding noise: any motion of the map flips some of
    them. Such faces, and rings around them until the result is good, are re-embedded as a Tutte
    embedding (uniform weights) inside their fixed rim; vertices flagged in pinned (n,) bool stay.
    The moved region is tiny on the sphere. Returns S unchanged if nothing needs it, or if the
    region would exceed max_fraction of the vertices; if no region within it is good, the
    fold-free fit with the largest smallest determinant that was tried.

    Rings are added one at a time while the region is small (the fits are cheap, and the best
    of them is kept if none is good). Beyond CONDITION_STEP_VERTICES the ring count is searched:
    each fit is a sparse solve, and a limb tip can hold a quarter of the vertices, so one ring at
    a time cost 20 solves of that size (1.9 s on a 50k glass). There the counts are tried with the
    region doubling in size each time (the last try at the largest region allowed), then the
    smallest good count is bisected for, so the solves cost a few times the one at the final size."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    S = np.asarray(S, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    stable, plain = orientation_pair(S, F)
    small = (stable < min_det) | (plain <= 0.0)
    if not small.any():
        return S
    n = len(S)
    A = adjacency(F, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    keep = np.zeros(n, dtype=bool) if pinned is None else np.asarray(pinned, dtype=bool)
    # ring[v]: the ring count from which v belongs to the region; sizes[r - 1]: region size at r
    seed = np.zeros(n, dtype=bool)
    seed[F[small]] = True
    ring = np.where(seed, 0, np.iinfo(np.int64).max)
    region, sizes = seed, []
    while True:
        grown = region | (A @ region > 0)
        if grown.sum() > max_fraction * n:
            break
        ring[grown & ~region] = len(sizes) + 1
        sizes.append(int(grown.sum()))
        if np.array_equal(grown, region):
            break  # the whole component: more rings change nothing
        region = grown
    top = len(sizes)
    if top == 0:
        return S
    fits = {}

    def fit(r):
        free = np.flatnonzero((ring <= r) & ~keep)
        fixed = np.flatnonzero(~((ring <= r) & ~keep))
        T = S.copy()
        if len(free):
            K = (sp.diags(deg[free]) - A[free][:, free]).tocsc()
            T[free] = stable_normalize(sla.splu(K).solve(np.ascontiguousarray(A[free][:, fixed] @ S[fixed])))
        stable, plain = orientation_pair(T, F)
        d, fold_free = float(stable.min()), not (plain <= 0.0).any()
        fits[r] = (T, d, fold_free)
        return d >= min_det and fold_free

    good, bad = None, 0
    r = 1
    while True:
        if fit(r):
            good = r
            break
        bad = r
        if r == top:
            break
        if sizes[r - 1] < CONDITION_STEP_VERTICES:
            r += 1
        else:
            # the next count at which the region has at most doubled (at least one ring more)
            r = min(top, max(r + 1, int(np.searchsorted(sizes, 2 * sizes[r - 1], side="right"))))
    if good is not None:
        while good - bad > 1:
            mid = (good + bad) // 2
            if fit(mid):
                good = mid
            else:
                bad = mid
        return fits[good][0]
    best, best_det = S, float(orientation(S, F).min())
    for r in sorted(fits):
        T, d, fold_free = fits[r]
        if d > best_det and fold_free:
            best, best_det = T, d
    return best


def transform_map(S, F, R=None, params=None, name="map") -> np.ndarray:
    """A fold-free map S (n, 3) of F (m, 3) moved by the rotation R (3, 3) or the Möbius params
    (6,), then repaired where rounding folded triangles finer than the float spacing (see
    `repair_map`). A Möbius map keeps every small triangle's orientation but can flip a triangle
    spanning a large part of the sphere (its chords are not mapped to chords); if that cannot be
    repaired, the boost is applied gradually by safe steps instead, so that such triangles lag."""
    X = np.asarray(S, dtype=np.float64)
    if params is not None:
        try:
            return transform_map(mobius(X, params), F, R=R, name=name)
        except MultimorphError:
            X = _boost_gradually(stable_normalize(X), F, np.asarray(params[3:], dtype=np.float64))
            R = Rotation.from_rotvec(params[:3]).as_matrix() if R is None else R @ Rotation.from_rotvec(params[:3]).as_matrix()
    if R is not None:
        X = X @ np.asarray(R, dtype=np.float64).T
    return repair_map(X, F, name)


def _moved_map(S, F, params, name):
    """`transform_map` by the Möbius params (6,), or by their rotation alone where the boost folds
    the map beyond repair (a field fitted to a map that is not conformal can ask for that)."""
    try:
        return transform_map(S, F, params=params, name=name)
    except MultimorphError:
        if not np.any(params[3:]):
            raise
        return transform_map(S, F, params=np.r_[params[:3], 0.0, 0.0, 0.0], name=name)


def _boost_gradually(S, F, c, steps=BOOST_STEPS):
    """S (n, 3) moved towards boost_c(S) along boost_{s c}, s from 0 to 1, each vertex as far as
    safe steps allow (fold-free throughout)."""
    from ..sphere.mobius import boost

    X = condition_map(S, F)
    if (orientation(X, F) <= 0).any():
        raise MultimorphError("map: the sphere map folds before its alignment")
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        for _ in range(4):
            X, tv = safe_step(X, boost(S, s * c), F, per_vertex=True)
            if (np.asarray(tv) >= 1.0).all():
                break
    return X


def precision_hint(S, F) -> str:
    """'' if no face of the map S (n, 3), F (m, 3) is below the float spacing (`orientation` under
    MIN_DET, or the plain a . (b x c) not positive), else what to do about it, to end an error."""
    stable, plain = orientation_pair(S, F)
    k = int(np.count_nonzero((stable < MIN_DET) | (plain <= 0.0)))
    if k == 0:
        return ""
    return (f"; {k} of its {len(F)} faces are below the float spacing, as conformal and Tutte maps "
            "squeeze the ends of long shapes: use the area-preserving map (embed method 'area', "
            "the default)")


def repair_map(S, F, name="map", pinned=None) -> np.ndarray:
    """S (n, 3) normalized stably, its sub-precision triangles re-embedded (`condition_map`), and
    what still folds untangled locally (`foldfree.untangle`, unless pinned vertices are given).
    Raises MultimorphError if folds remain."""
    from ..sphere.foldfree import untangle

    X = stable_normalize(S)
    stable, plain = orientation_pair(X, F)
    if (stable >= MIN_DET).all() and (plain > 0.0).all():
        # nothing to condition and no fold (normalizing X again changes no bit): what
        # `condition_map` and `is_fold_free` would find, without computing it twice more
        return X
    X = condition_map(X, F, pinned)
    rounds = 0 if pinned is None else UNTANGLE_ROUNDS
    while not is_fold_free(X, F):
        if rounds == UNTANGLE_ROUNDS:
            raise MultimorphError(f"{name}: the aligned sphere map folds and cannot be repaired{precision_hint(S, F)}")
        rounds += 1
        try:
            X = condition_map(stable_normalize(untangle(X, F, name=name)), F)
        except MultimorphError as exc:
            # where the given map's tiny faces are what folds, the untangling's advice (check the
            # mesh) would mislead
            reason = precision_hint(S, F) or f" ({exc})"
            raise MultimorphError(f"{name}: the aligned sphere map folds and cannot be repaired{reason}") from None
    return X


# ---------------------------------------------------------------- aligning maps


def direction_rotation(V, F, S) -> np.ndarray:
    """The rotation R (3, 3) that best fits the map S (n, 3) to the directions of V (n, 3) about its
    area centroid: Kabsch of S onto normalize(V - c), weighted by vertex area."""
    _, c, _ = surface_moments(V, F)
    return kabsch(S, normalize(V - c), vertex_areas(V, F))


class _Sampler:
    """One shape seen through its map: the surface point X(p) (k, 3) at sphere directions p, and
    a table of surface samples (its vertices and area-uniform points) with their sphere positions,
    searchable both ways: nearest sample in space, nearest sample on the sphere. A subset of the
    area-uniform samples measures agreement, so every part of the surface counts by its area (a
    grid on the sphere would count the parts a map makes large)."""

    def __init__(self, V, F, S, samples=CLOSEST_SAMPLES, seed=0):
        from ..mesh.distance import sample_surface

        self.V, self.F, self.S = V, F, S
        self.index = build_index(S, F)
        X, face = sample_surface(V, F, samples, seed=seed, return_faces=True)
        X, face = np.concatenate([V, X]), np.concatenate([_vertex_faces(F, len(V)), face])
        self.points = X
        self.sphere = normalize(np.einsum("kj,kjc->kc", _barycentric(X, V[F[face]]), S[F[face]]))
        self.sphere[: len(V)] = S  # a vertex sits exactly at its own map position
        self.tree = cKDTree(X)
        self.sphere_tree = cKDTree(self.sphere)
        # area-uniform samples only, fewer: enough for ranking thousands of rotations, faster
        self.coarse = len(V) + np.arange(min(COARSE_TABLE, samples))
        self.coarse_tree = cKDTree(self.sphere[self.coarse])
        rng = np.random.default_rng(seed)
        self.eval = len(V) + rng.choice(samples, size=min(EVAL_SAMPLES, samples), replace=False)

    def __call__(self, p):
        face, bary = locate(self.S, self.F, p, index=self.index)
        return np.einsum("kj,kjc->kc", bary, self.V[self.F[face]])

    def closest(self, X):
        """Distance (k,) from points X (k, 3) to the nearest sample, and its sphere position (k, 3)."""
        d, j = self.tree.query(X, workers=WORKERS)
        return d, self.sphere[j]


def _vertex_faces(F, n):
    out = np.zeros(n, dtype=np.int64)
    out[F.ravel()] = np.repeat(np.arange(len(F)), 3)
    return out


def _barycentric(X, T):
    """Barycentric coordinates (k, 3) of points X (k, 3) in triangles T (k, 3, 3), clipped to the
    triangle (the points are closest points, so inside up to rounding)."""
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    v0, v1, v2 = b - a, c - a, X - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    ok = den > 0
    v = np.divide(d11 * d20 - d01 * d21, den, out=np.full(len(X), 1 / 3), where=ok)
    w = np.divide(d00 * d21 - d01 * d20, den, out=np.full(len(X), 1 / 3), where=ok)
    B = np.clip(np.stack([1.0 - v - w, v, w], axis=1), 0.0, None)
    return B / B.sum(axis=1, keepdims=True)


def _halton(count, bases=(2, 3, 5)):
    """The first `count` points (count, len(bases)) of the Halton sequence in the unit cube."""
    out = np.zeros((count, len(bases)))
    for d, base in enumerate(bases):
        i = np.arange(1, count + 1)
        f = 1.0
        while i.any():
            f /= base
            out[:, d] += f * (i % base)
            i //= base
    return out


def quasi_uniform_rotations(count) -> np.ndarray:
    """`count` rotations (count, 3, 3) spread evenly over SO(3), reproducibly."""
    u = _halton(count)
    # Shoemake's map sends uniform points of the cube to uniform unit quaternions
    a, b = np.sqrt(1 - u[:, 0]), np.sqrt(u[:, 0])
    q = np.stack(
        [a * np.sin(2 * np.pi * u[:, 1]), a * np.cos(2 * np.pi * u[:, 1]),
         b * np.sin(2 * np.pi * u[:, 2]), b * np.cos(2 * np.pi * u[:, 2])], axis=1
    )  # fmt: skip
    return Rotation.from_quat(q).as_matrix()


def _search_rotations(ref, shape, keep):
    """Coarse search over SO(3): the `keep` rotations R (3, 3) of `shape`'s map under which the two
    aligned surfaces agree best (`_disagreement`, with each sample read at the nearest sample of
    the other shape's table on the sphere instead of located exactly), best first. A cheap pass
    with a few samples ranks all rotations; the best are re-ranked with all evaluation samples."""
    Rs = quasi_uniform_rotations(SEARCH_ROTATIONS)

    def errors(Rs, count, coarse):
        i0, ik = ref.eval[:count], shape.eval[:count]
        tree_k, table_k = (shape.coarse_tree, shape.coarse) if coarse else (shape.sphere_tree, None)
        tree_0, table_0 = (ref.coarse_tree, ref.coarse) if coarse else (ref.sphere_tree, None)
        # R carries shape's sphere onto ref's: ref's samples read shape at R^T g, and back
        _, j = tree_k.query(np.matmul(ref.sphere[i0], Rs).reshape(-1, 3), workers=WORKERS)
        _, l = tree_0.query(np.matmul(shape.sphere[ik], Rs.transpose(0, 2, 1)).reshape(-1, 3), workers=WORKERS)
        j = j if table_k is None else table_k[j]
        l = l if table_0 is None else table_0[l]
        d1 = ((shape.points[j].reshape(len(Rs), -1, 3) - ref.points[i0]) ** 2).sum(axis=2).mean(axis=1)
        d2 = ((ref.points[l].reshape(len(Rs), -1, 3) - shape.points[ik]) ** 2).sum(axis=2).mean(axis=1)
        return d1 + d2

    Rs = Rs[np.argsort(errors(Rs, SEARCH_SAMPLES, True))[: 8 * keep]]
    return Rs[np.argsort(errors(Rs, EVAL_SAMPLES, False))[:keep]]



def _inverse_points(G, params):
    """The points p (k, 3) with M(p) = G for the Möbius map M of params, by inverting its parts:
    M = R boost_c, so p = boost_{-c}(R^T G) (the boost by -c undoes the boost by c)."""
    from ..sphere.mobius import boost

    X = np.asarray(G) @ Rotation.from_rotvec(params[:3]).as_matrix()
    c = np.asarray(params[3:])
    return normalize(boost(X, -c)) if np.any(c != 0) else X


def _disagreement(ref, shape, params):
    """How far apart the aligned surfaces are when shape's map is moved by the Möbius params (6,):
    each evaluation sample of one shape (area-uniform) goes to the other through the two maps, and
    the squared distances to where it lands are averaged, both ways. The shapes stay where the
    rigid alignment put them: with a free rigid motion per candidate, a symmetric shape (a lion's
    front and back legs) could swap its parts unpunished."""
    i0, ik = ref.eval, shape.eval
    d1 = ((shape(_inverse_points(ref.sphere[i0], params)) - ref.points[i0]) ** 2).sum(axis=1)
    d2 = ((ref(mobius(shape.sphere[ik], params)) - shape.points[ik]) ** 2).sum(axis=1)
    return float(d1.mean() + d2.mean())


def _map_icp(ref, shape, params, iterations, allow_boost):
    """Refine the Möbius params (6,) of shape's map (a rotation unless allow_boost) so that the maps
    agree on the aligned surfaces: each evaluation sample of one shape is paired with the sphere
    position of the nearest sample of the other (in space), and the map fitted to the pairs of
    sphere positions (trimmed: pairs far apart, like limbs in other poses, drop out)."""
    params = np.asarray(params, dtype=np.float64).copy()
    i0, ik = ref.eval, shape.eval
    d1, a1 = shape.closest(ref.points[i0])
    d2, b2 = ref.closest(shape.points[ik])
    A = np.concatenate([a1, shape.sphere[ik]])
    B = np.concatenate([ref.sphere[i0], b2])
    d = np.concatenate([d1, d2])
    keep = d <= TRIM * np.median(d) + 1e-300
    A, B = A[keep], B[keep]
    for _ in range(iterations):
        # the pairs carry shape's sphere onto ref's; the nearest samples stay, since the shapes
        # do not move: what changes is which pairs agree with the current map
        res = np.linalg.norm(mobius(A, params) - B, axis=1)
        use = res <= TRIM * np.median(res) + 1e-300
        if allow_boost:
            new = fit_mobius(A[use], B[use], start=params)
        else:
            new = _rotvec(kabsch(A[use], B[use]))
        step = np.abs(new - params).max()
        params = new
        if step < MAP_ICP_TOLERANCE:
            break
    return params


# ---------------------------------------------------------------- the area field of a map


def area_field(V, F, S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map S (n, 3) of V (n, 3), F (m, 3) Möbius-centred (the surface-area-weighted centroid of
    the mapped vertices at the origin, `sphere.mobius.center`), and the log area ratio of every
    vertex there: log(share of the surface area / share of the sphere area), clipped to FIELD_CLIP.
    Returns (weights (n,) the vertex areas, centred map (n, 3), field (n,)).

    For conformal maps the field is the conformal factor: intrinsic, so the centred conformal maps
    of two poses of one shape differ by a rotation only, and the field (large on limbs, which
    conformal maps squeeze) tells which rotation. Area-preserving maps make it flat."""
    from ..sphere.mobius import center

    w = vertex_areas(V, F)
    Sc, _ = center(S, w)
    Sc = stable_normalize(Sc)
    sphere = vertex_areas(Sc, F)
    f = np.log(np.maximum(w / w.sum(), 1e-300) / np.maximum(sphere / sphere.sum(), 1e-300))
    f = np.clip(f, *FIELD_CLIP)
    # smoothed over a few rings: fields are read at the nearest vertex, and a vertex's own ratio
    # is noisy (the map's triangles vary in shape); of 9 lion poses, unsmoothed fields picked the
    # wrong side of the body for one to two
    A = adjacency(F, len(V))
    deg = np.maximum(np.asarray(A.sum(axis=1)).ravel(), 1.0)
    for _ in range(FIELD_SMOOTHING):
        f = 0.5 * (f + (A @ f) / deg)
    return w, Sc, f


def _ball_rotations(count, radius):
    """`count` rotations (count, 3, 3) spread evenly within `radius` radians of the identity, the
    identity first."""
    u = _halton(count - 1)
    # uniform in the ball: radius by the cube root, direction from two uniforms
    r = radius * np.cbrt(u[:, 0])
    z, phi = 2 * u[:, 1] - 1, 2 * np.pi * u[:, 2]
    d = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], axis=1)
    return np.concatenate([np.eye(3)[None], Rotation.from_rotvec(d * r[:, None]).as_matrix()])


def _field_rotation(ref, shape):
    """The rotation R (3, 3) carrying shape's centred map onto ref's under which their area fields
    agree best on an even grid of the sphere: ref, shape = (centred map (n, 3), field (n,)), the
    fields read at the nearest map vertex. Coarse to fine over SO(3): every quasi-uniform rotation
    on a coarse grid, the best re-ranked on a finer grid, then the best few searched locally in
    shrinking balls of rotations around them (the right basin can be narrower than the spacing
    of the first search)."""
    from .grids import icosphere

    (S0, f0), (Sk, fk) = ref, shape
    tree0 = cKDTree(S0)
    # the shape's field read once into a latitude-longitude table (nearest vertex of each cell
    # centre), which the search reads by index arithmetic: a KD-tree query per point and rotation
    # cost 1 s per pair of shapes
    H, W = FIELD_TABLE
    theta = (np.arange(H) + 0.5) * np.pi / H
    phi = (np.arange(W) + 0.5) * 2 * np.pi / W - np.pi
    centres = np.stack([np.outer(np.sin(theta), np.cos(phi)), np.outer(np.sin(theta), np.sin(phi)),
                        np.outer(np.cos(theta), np.ones(W))], axis=2).reshape(-1, 3)
    table = fk[cKDTree(Sk).query(centres)[1]]
    grids = {}

    def read(X):
        i = np.minimum((np.arccos(np.clip(X[:, 2], -1.0, 1.0)) * (H / np.pi)).astype(np.int64), H - 1)
        j = np.minimum(((np.arctan2(X[:, 1], X[:, 0]) + np.pi) * (W / (2 * np.pi))).astype(np.int64), W - 1)
        return table[i * W + j]

    def rank(Rs, level):
        if level not in grids:
            G = icosphere(level)[0]
            grids[level] = (G, f0[tree0.query(G)[1]])
        G, g0 = grids[level]
        # at R^T g: the rows of G R (matmul: ten times faster than the same einsum)
        values = read(np.matmul(G, Rs).reshape(-1, 3))
        return ((values.reshape(len(Rs), -1) - g0) ** 2).mean(axis=1)

    Rs = quasi_uniform_rotations(FIELD_ROTATIONS)
    Rs = Rs[np.argsort(rank(Rs, FIELD_COARSE_LEVEL))[:FIELD_RERANK]]
    e = rank(Rs, FIELD_FINE_LEVEL)
    keep = np.argsort(e)[:FIELD_REFINED]
    Rs, e = Rs[keep], e[keep]
    for radius in FIELD_BALLS:
        ball = _ball_rotations(FIELD_BALL_ROTATIONS, radius)
        cand = np.matmul(Rs[:, None], ball[None]).reshape(-1, 3, 3)
        ec = rank(cand, FIELD_FINE_LEVEL).reshape(len(Rs), -1)
        best = np.argmin(ec, axis=1)
        Rs, e = cand.reshape(len(Rs), -1, 3, 3)[np.arange(len(Rs)), best], ec[np.arange(len(Rs)), best]
    # the final pick on a finer grid still: candidates from the two sides of a symmetric shape
    # can be within the coarser grid's noise
    return Rs[int(np.argmin(rank(Rs, FIELD_PICK_LEVEL)))]


class _FieldReader:
    """A field f (n,) of the map S (n, 3), F (m, 3), interpolated linearly in the map's triangles:
    reader(points (k, 3)) -> values (k,); `faces` and `at` split that into the search for the
    triangles holding the points and the reading of given triangles' linear pieces (extended past
    their edges), which a derivative by nearby points can reuse."""

    def __init__(self, F, S, f):
        self.index = build_index(S, F)
        self.S, self.F, self.f = S, F, f

    def faces(self, points, start=None) -> np.ndarray:
        """The triangles (k,) holding the points (k, 3); start (k,): triangles that held them a
        moment ago, kept where they still do (a polish step moves them little), so that only the
        points that left theirs are searched."""
        if start is None:
            return locate(self.S, self.F, points, index=self.index)[0]
        p = normalize(points)
        face = start.copy()
        left = np.flatnonzero(edge_scores(self.index.U, start, p).min(axis=1) < -EPS)
        if left.size:
            face[left] = locate(self.S, self.F, p[left], index=self.index)[0]
        return face

    def at(self, face, points, rows=None) -> np.ndarray:
        """The linear pieces of the triangles `face` (k,) read at the points (k, 3); rows: those
        triangles' `pieces`, if known."""
        C, values = self.pieces(face) if rows is None else rows
        return np.einsum("kj,kj->k", barycentric_in(C, normalize(points)), values)

    def pieces(self, face):
        """What `at` reads of the triangles `face` (k,): their edge cross products (k, 3, 3) and
        corner values (k, 3)."""
        return self.index.C[face], self.f[self.F[face]]

    def __call__(self, points) -> np.ndarray:
        face, bary = locate(self.S, self.F, points, index=self.index)
        return np.einsum("kj,kj->k", bary, self.f[self.F[face]])


def _polish_rotation(R, ref, S, f):
    """R (3, 3), which carries the map S (n, 3) onto ref's map, refined by least squares so that
    the vertex field f (n,) agrees with ref's field (a `_FieldReader`: linear in its triangles, as
    nearest-vertex reads leave plateaus as wide as the vertex spacing) at R s, for the vertices s
    nearest an even grid's points: exact for two copies of a map. Only ref's map is searched, so
    one reader serves every shape. The Jacobian reads the triangles found for the residual (their
    linear pieces), so each iteration searches once, where differences of searched reads took four."""
    from scipy.optimize import least_squares

    from .grids import icosphere

    G = icosphere(FIELD_FINE_LEVEL)[0]
    v = np.unique(cKDTree(S).query(G @ R, workers=WORKERS)[1])  # the vertices nearest R^T g
    P, fv = S[v], f[v]
    points = lambda x: P @ Rotation.from_rotvec(x).as_matrix().T  # noqa: E731
    found = {}

    def residual(x):
        found["x"], found["face"] = x.copy(), ref.faces(points(x), found.get("face"))
        return ref.at(found["face"], points(x)) - fv

    def jacobian(x):
        face = found["face"] if np.array_equal(found.get("x"), x) else ref.faces(points(x))
        rows = ref.pieces(face)  # gathered once for the six reads
        step = np.eye(3) * POLISH_STEP
        return np.stack([(ref.at(face, points(x + e), rows) - ref.at(face, points(x - e), rows)) / (2 * POLISH_STEP)
                         for e in step], axis=1)

    x = least_squares(residual, Rotation.from_matrix(R).as_rotvec(), jac=jacobian, max_nfev=FIELD_POLISH_NFEV,
                      xtol=POLISH_XTOL).x
    return Rotation.from_rotvec(x).as_matrix()


def _field_spread(w, f) -> float:
    """Area-weighted standard deviation of a field f (n,) with vertex weights w (n,)."""
    return float(np.sqrt(np.average((f - np.average(f, weights=w)) ** 2, weights=w)))


def is_round(V, w) -> bool:
    """Whether the shape V (n, 3) is a round sphere (every vertex at one distance from the
    w-weighted centroid, to SPHERE_TOLERANCE): every rotation of its map fits it equally."""
    r = np.linalg.norm(V - np.average(V, axis=0, weights=w), axis=1)
    return bool(np.ptp(r) <= SPHERE_TOLERANCE * r.mean())


def _fallback_rotation(meshes, ref, k, Sc_ref, Sc_k):
    """The rotation R (3, 3) of shape k's centred map Sc_k onto the reference's centred map
    Sc_ref by the shapes' positions (`rigid_align` of the pair, then `fit_params`' search), for a
    shape without a usable area field among shapes with one."""
    pair = [meshes[ref], meshes[k]]
    transforms = rigid_align(pair, scale=True)
    aligned = [(apply_rigid(V, tr), F) for (V, F), tr in zip(pair, transforms)]
    R_dir = [direction_rotation(V, F, S) for (V, F), S in zip(aligned, (Sc_ref, Sc_k))]
    # the rotation choice (the last); fit_params moves the reference by R_dir[0], undone here
    p = fit_params(aligned, [Sc_ref, Sc_k], R_dir)[1][-1]
    return R_dir[0].T @ Rotation.from_rotvec(p[:3]).as_matrix()


def field_params(meshes, maps, return_fields=False):
    """Möbius params (6,) per map, or None when no map has an area field with spread (area-preserving
    maps); with return_fields, also the N fields (n_i,) (see `area_field`). Each map is centred,
    and every map rotated so that its field agrees with the reference's
    (`_field_rotation`; the reference is the first map with a field, which stays). Decided per
    shape: a round sphere (its conformal field is flat) needs no search, since every rotation fits
    it equally (it is turned consistently with the reference's placement); any other shape without a field is aligned to the reference by the shapes'
    positions (`_fallback_rotation`, slower). meshes: N pairs (V_i, F_i) (the shapes need not be
    aligned: the field is intrinsic); maps: N maps S_i."""
    big = _parallel(meshes)
    fields = parallel_map(lambda k: area_field(*meshes[k], maps[k]), len(meshes), big)
    usable = [_field_spread(w, f) >= FIELD_MIN_SPREAD for w, _, f in fields]
    if not any(usable):
        return (None, [f for _, _, f in fields]) if return_fields else None
    ref = usable.index(True)
    round_ = [not u and is_round(V, w) for (V, _), u, (w, _, _) in zip(meshes, usable, fields)]
    ref_field = (meshes[ref][1], fields[ref][1], fields[ref][2])
    ref_read = _FieldReader(*ref_field)

    def params(k):
        (V, F), S, (_, Sc, f) = meshes[k], maps[k], fields[k]
        if k == ref:
            target = Sc
        elif round_[k]:
            # no search: every rotation fits the sphere's surface equally; this one turns its map
            # as the reference's map is turned from the reference's directions in space, so that
            # the sphere stays in its input frame when the shapes are moved into the first's
            R = direction_rotation(*meshes[ref], fields[ref][1]).T @ direction_rotation(V, F, Sc)
            target = normalize(Sc @ R.T)
        elif usable[k]:
            R = _polish_rotation(_field_rotation(ref_field[1:], (Sc, f)), ref_read, Sc, f)
            target = normalize(Sc @ R.T)
        else:
            target = normalize(Sc @ _fallback_rotation(meshes, ref, k, fields[ref][1], Sc).T)
        # the centring and the rotation as one Möbius map, fitted on a subset of the vertices
        pick = np.linspace(0, len(S) - 1, min(len(S), FIELD_FIT_POINTS)).astype(np.int64)
        return fit_mobius(S[pick], target[pick])

    # a rotation search costs about 0.3 s whatever the shape's size: two of them pay for the workers
    # (spot, bunny, armadillo and hand_closed, 28.8k vertices: conformal_starts 1.27-1.38 s in one
    # process, 1.05-1.10 s in two)
    searches = sum(1 for k in range(len(meshes)) if k != ref and usable[k])
    out = parallel_map(params, len(meshes), big or searches >= 2)
    return (out, [f for _, _, f in fields]) if return_fields else out


def _parallel(meshes) -> bool:
    """Whether per-shape steps pay for worker processes (`parallel.parallel_map`)."""
    return len(meshes) > 1 and sum(len(V) for V, _ in meshes) >= PARALLEL_MIN_VERTICES


def conformal_starts(meshes, conformal) -> list[np.ndarray] | None:
    """The shapes' conformal maps (N arrays (n_i, 3)) aligned by their fields (`field_params`), as
    starts for area maps that agree: an area map flowed from the aligned conformal map of its
    shape keeps most of the agreement (lion poses remeshed against the reference, mean distance
    from the true correspondence: 8.0 % with area maps from their own starts, 4.8 % from these),
    where area maps from starts made shape by shape differ by more than any rotation undoes.
    None entries where a map cannot be moved; None if the fields cannot align them.
    meshes: N pairs (V_i, F_i), scaled by a power of two where far out of the float range (as in
    `align_for_remesh`: their areas would underflow)."""
    scale = safe_exponent(*(V for V, _ in meshes))
    meshes = [(np.ldexp(np.asarray(V, np.float64), scale), F) for V, F in meshes]
    big = _parallel(meshes)
    try:
        C = parallel_map(lambda k: condition_map(stable_normalize(conformal[k]), meshes[k][1]), len(meshes), big)
        params = field_params(meshes, C)
    except MultimorphError:
        return None
    if params is None:
        return None

    def moved(k):
        try:
            return transform_map(C[k], meshes[k][1], params=params[k])
        except MultimorphError:
            return None

    return parallel_map(moved, len(meshes), big)


def assisted_params(meshes, maps, conformal=None):
    """Rotation params (6,) (see `mobius`) per map for maps without a usable area field (area-preserving maps),
    fitted to the correspondence that the shapes' conformal maps give: each shape is embedded
    conformally as well (`sphere.embed`, method "conformal"), those maps are aligned by their area
    fields (`field_params`: intrinsic, so poses of one body do not turn around as a rigid
    pre-alignment of their surfaces can), and every map but the first is then fitted, trimmed, to
    carry each vertex to the first map's position of its conformal partner (a rotation, trimmed
    least squares; the first map stays). That fit is ruled by the body, where conformal maps put
    most vertices; the rotation is then polished so that the shapes' conformal factors (their
    fields, intrinsic) agree on the maps themselves, area by area (`_polish_rotation`; lion poses:
    mean distance from the true correspondence 10.2 % -> 7.4 %). None if the conformal maps cannot
    be made or aligned. conformal: the shapes' conformal maps, if already made. (`align_for_remesh`
    does the same through `_Assist`, each shape in one job with its map's move.)"""
    assist = _Assist.made(meshes, maps[0], conformal, aligned=False)
    if assist is None:
        return None
    fitted = parallel_map(lambda j: assist.rotation(j + 1, maps[j + 1]), len(meshes) - 1, _parallel(meshes))
    return [np.zeros(6)] + [p for p, _ in fitted]


class _Assist:
    """What `assisted_params` fits every map's rotation with: the shapes, their conformal maps with
    the Möbius params that align them, the first one aligned (C0) with its search index, and a
    reader of the first conformal field on the first (area) map. Made in the parent process, read
    by the per-shape jobs, which find the other fields themselves where they are not known yet."""

    def __init__(self, meshes, conformal, params, fields, C0, ref):
        self.meshes, self.conformal, self.params, self.fields = meshes, conformal, params, fields
        self.C0, self.index, self.ref = C0, build_index(C0, meshes[0][1]), ref

    @classmethod
    def made(cls, meshes, map0, conformal, aligned):
        """The shared part for the maps whose first is map0 (n_0, 3); None if the conformal maps
        cannot be made or aligned. conformal: the shapes' conformal maps, made here if None;
        aligned: they are conditioned and aligned already (`conformal_starts`), so neither is
        repeated."""
        from ..sphere.embed import embed

        try:
            if conformal is None:
                conformal = [embed(V, F, method="conformal") for V, F in meshes]
            F0 = meshes[0][1]
            if aligned:
                # conditioned and moved by `conformal_starts` (conditioning them again would cost a
                # failed try on each map whose limb tips are finer than any fit can lift)
                params = [np.zeros(6)] * len(meshes)
                fields = [area_field(*meshes[0], conformal[0])[2]] + [None] * (len(meshes) - 1)
                C0 = conformal[0]
            else:
                given = conformal
                conformal = parallel_map(lambda k: condition_map(stable_normalize(given[k]), meshes[k][1]),
                                         len(meshes), _parallel(meshes))
                params, fields = field_params(meshes, conformal, return_fields=True)
                if params is None:
                    return None
                # the first aligned conformal map in full, to locate in; of the others only the
                # points that are located (a fold-free map of them is not needed)
                C0 = transform_map(conformal[0], F0, params=params[0])
        except MultimorphError:
            return None
        return cls(meshes, conformal, params, fields, C0, _FieldReader(F0, map0, fields[0]))

    def rotation(self, k, S) -> tuple[np.ndarray, np.ndarray]:
        """(params (6,) of the rotation fitted to shape k's map S (n_k, 3), shape k's conformal
        field (n_k,)); k >= 1."""
        (_, F0), (V, F) = self.meshes[0], self.meshes[k]
        f = area_field(V, F, self.conformal[k])[2] if self.fields[k] is None else self.fields[k]
        pick = np.linspace(0, len(F.ravel()) - 1, min(F.size, ASSIST_POINTS)).astype(np.int64)
        v = np.unique(F.ravel()[pick])
        face, bary = locate(self.C0, F0, stable_normalize(mobius(self.conformal[k][v], self.params[k])),
                            index=self.index)
        A, B = S[v], normalize(np.einsum("kj,kjc->kc", bary, self.ref.S[F0[face]]))
        # a rotation only: a boost would crowd the grid on one side of an area-preserving map,
        # and can fold its large triangles
        use = np.ones(len(v), dtype=bool)
        for _ in range(4):
            R = kabsch(A[use], B[use])
            res = np.linalg.norm(A @ R.T - B, axis=1)
            use = res <= TRIM * np.median(res) + 1e-300
        return _rotvec(_polish_rotation(R, self.ref, S, f)), f


def align_maps(meshes_aligned, maps, mode: str = DEFAULT_MODE, names=None) -> list[np.ndarray]:
    """Move the sphere maps so that they agree: maps (N arrays S_i (n_i, 3)) of the rigidly aligned
    shapes meshes_aligned (N pairs V_i, F_i). mode "none" returns them unchanged, "rigid" rotates
    each onto its shape's directions, "auto" also fits every map but the first to the first (best
    rotation over SO(3), then a Möbius refinement where it helps). Returns N fold-free maps."""
    if mode not in MODES:
        raise MultimorphError(f"align: unknown mode '{mode}'; use one of {', '.join(MODES)}")
    N = len(maps)
    names = [f"shape{i}" for i in range(N)] if names is None else list(names)
    meshes = [(np.asarray(V, np.float64), np.asarray(F, np.int64)) for V, F in meshes_aligned]
    maps = [stable_normalize(S) for S in maps]
    if mode == "none":
        return maps
    # in the maps' own frame, where clusters finer than the float spacing are still resolved
    maps = [condition_map(S, F) for (_, F), S in zip(meshes, maps)]
    R_dir = [direction_rotation(V, F, S) for (V, F), S in zip(meshes, maps)]
    if mode == "rigid" or N == 1:
        return [transform_map(S, F, R, name=n) for (V, F), S, R, n in zip(meshes, maps, R_dir, names)]
    field = field_params(meshes, maps)
    if field is not None:
        return [transform_map(S, F, params=p, name=n) for (_, F), S, p, n in zip(meshes, maps, field, names)]
    out = []
    for ((V, F), S, n, choices) in zip(meshes, maps, names, fit_params(meshes, maps, R_dir)):
        for i, p in enumerate(choices):
            try:
                out.append(transform_map(S, F, params=p, name=n))
                break
            except MultimorphError:
                # a Möbius map that folds large triangles beyond repair: the rotation instead
                if i == len(choices) - 1:
                    raise
    return out


def _warped(meshes, maps, fields, names):
    """Every area map but the first warped so that its shape's conformal factor (fields: N arrays
    (n_i,)) agrees with the first's on the sphere (`warp.field_warp`), then made even again by the
    area map's relaxation from there; a map whose relaxation fails stays as it was."""
    from ..sphere.authalic import area_map
    from .warp import field_warp

    ref = _FieldReader(meshes[0][1], maps[0], fields[0])

    def one(j):
        (V, F), S = meshes[j + 1], maps[j + 1]
        try:
            return repair_map(area_map(V, F, S0=field_warp(S, F, fields[j + 1], ref), name=names[j + 1]), F,
                              names[j + 1])
        except MultimorphError:
            return S

    return [maps[0]] + parallel_map(one, len(maps) - 1, _parallel(meshes))


def _rotvec(R):
    return np.r_[Rotation.from_matrix(R).as_rotvec(), 0.0, 0.0, 0.0]


def fit_params(meshes, maps, R_dir):
    """For every map, the Möbius params (6,) that move it onto the first's, best first: the
    Möbius refinement (where it helps) and then the rotation it started from. The first map gets
    its direction rotation R_dir[0] only. See `align_maps`."""
    V0, F0 = meshes[0]
    ref = _Sampler(V0, F0, normalize(maps[0] @ R_dir[0].T))
    out = [[_rotvec(R_dir[0])]]
    for k in range(1, len(meshes)):
        Vk, Fk = meshes[k]
        shape = _Sampler(Vk, Fk, maps[k], seed=k)
        best = None
        for R in [R_dir[k], *_search_rotations(ref, shape, SEARCH_KEEP)]:
            p = _map_icp(ref, shape, _rotvec(R), ROTATION_ICP_ITERATIONS, allow_boost=False)
            e = _disagreement(ref, shape, p)
            if best is None or e < best[0]:
                best = (e, p)
        e_rot, p = best
        pm = _map_icp(ref, shape, p, MAP_ICP_ITERATIONS, allow_boost=True)
        e_mob = _disagreement(ref, shape, pm)
        out.append([pm, p] if e_mob < MOBIUS_GAIN * e_rot else [p])
    return out


def rigid_motion(meshes, maps, level: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """Rigid motions (R (3, 3), t (3,)) that move every shape onto the first as its aligned map
    pairs them: the points of an icosphere grid (level) placed on each shape through its map, and
    the least-squares rotation and translation between them (trimmed: parts in another pose drop
    out). The input placement is kept (an exact identity) where it fits about as well, or where
    the motion is small: shapes modelled in one frame stay exactly where they are.
    meshes: N pairs (V_i, F_i); maps: N aligned maps S_i."""
    from .grids import icosphere
    from .remesh import resample

    G = icosphere(level)[0]
    P = parallel_map(lambda k: resample(*meshes[k], maps[k], G), len(meshes), _parallel(meshes))
    out = [(np.eye(3), np.zeros(3))]
    for Pk in P[1:]:
        w = np.ones(len(G))
        for _ in range(4):
            R, t, _ = _similarity(Pk, P[0], w, False)
            d = np.linalg.norm(Pk @ R.T + t - P[0], axis=1)
            w = (d <= TRIM * np.median(d) + 1e-300).astype(np.float64)
        d_in = np.linalg.norm(Pk - P[0], axis=1)
        rms = lambda d: float(np.sqrt(np.mean(d**2)))  # noqa: E731
        size = float(np.linalg.norm(np.ptp(P[0], axis=0)))
        angle = float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
        small = angle < SMALL_ANGLE and np.linalg.norm(t + R @ Pk.mean(axis=0) - Pk.mean(axis=0)) < SMALL_SHIFT * size
        keep = small or rms(d_in) <= INPUT_FRAME_TOLERANCE * rms(d)
        out.append((np.eye(3), np.zeros(3)) if keep else (R, t))
    return out


def align_for_remesh(meshes, maps, mode: str = DEFAULT_MODE, landmarks=None, names=None,
                     return_motions: bool = False, conformal=None, conformal_aligned: bool = False):
    """The one call before `remesh(meshes, maps, ...)`: rigid alignment of the shapes (with scale,
    which only steers the maps), then `align_maps`, then, given landmarks (N index arrays of equal
    length), the landmark warp. meshes: N pairs (V_i, F_i); maps: N fold-free sphere maps S_i.
    Returns N maps S_i (n_i, 3), fold-free by both determinants also once normalized again
    (`is_fold_free`), their clusters below the float spacing re-embedded (`condition_map`), which
    `remesh(..., check_maps=False)` takes as they are; the shapes themselves are not moved. With
    return_motions also N rigid motions (R, t) that move each shape into the first's frame
    consistently with the maps (`rigid_motion`; identities for mode "none"), which a blend of the
    shapes needs: corresponding points must be near each other in space, not only on the sphere.
    conformal: optional conformal maps of the shapes when `maps` are not conformal (area maps):
    auto alignment then goes through them (`assisted_params`) instead of the maps' own fields;
    conformal_aligned: those are aligned already (`conformal_starts`)."""
    # shapes far out of the float range's middle are aligned scaled by a power of two (exact;
    # their areas would underflow), and the motions' translations given back in their units
    require_similar_units(meshes, names)
    scale = safe_exponent(*(V for V, _ in meshes))
    meshes = [(np.ldexp(np.asarray(V, np.float64), scale), np.asarray(F, np.int64)) for V, F in meshes]
    maps = _align_for_remesh(meshes, maps, mode, landmarks, names, conformal, conformal_aligned)
    if not return_motions:
        return maps
    if mode == "none" or len(meshes) == 1:
        return maps, [(np.eye(3), np.zeros(3)) for _ in meshes]
    return maps, [(R, np.ldexp(t, -scale)) for R, t in rigid_motion(meshes, maps)]


def _align_for_remesh(meshes, maps, mode, landmarks, names, conformal=None, conformal_aligned=False):
    if mode not in MODES:
        raise MultimorphError(f"align: unknown mode '{mode}'; use one of {', '.join(MODES)}")
    names = [f"shape{i}" for i in range(len(maps))] if names is None else list(names)
    if mode == "none" and landmarks is None:
        # as every other path leaves them: fold-free by both determinants (`remesh` relies on it)
        return [repair_map(S, F, n) for S, (_, F), n in zip(maps, meshes, names)]
    given = maps
    conditioned = lambda k: condition_map(stable_normalize(given[k]), meshes[k][1])  # noqa: E731
    if mode in ("auto", "warp") and len(meshes) > 1:
        if conformal is not None and ASSIST:
            # the maps are known not to be conformal: what is left of an area map's field (an
            # uneven one of a limbed shape has some) says nothing about where its parts are
            X0 = conditioned(0)
            assist = _Assist.made(meshes, X0, conformal, conformal_aligned)
            if assist is not None:
                # each shape in one job: its map conditioned, its rotation fitted, the map moved
                def moved(k):
                    X = X0 if k == 0 else conditioned(k)
                    p, f = (np.zeros(6), assist.fields[0]) if k == 0 else assist.rotation(k, X)
                    return _moved_map(X, meshes[k][1], p, names[k]), f

                out, fields = zip(*parallel_map(moved, len(maps), _parallel(meshes), sizes=[len(V) for V, _ in meshes]))
                return _finished(meshes, list(out), list(fields), mode, landmarks, names)
        maps = parallel_map(conditioned, len(given), _parallel(meshes))
        if conformal is None or not ASSIST:
            # conformal maps: their area fields align them, intrinsically; no rigid frame to get wrong
            field = field_params(meshes, maps)
            if field is None and ASSIST:
                field = assisted_params(meshes, maps, conformal)
            if field is not None:
                out = parallel_map(lambda k: _moved_map(maps[k], meshes[k][1], field[k], names[k]), len(maps),
                                   _parallel(meshes))
                return _finished(meshes, out, None, mode, landmarks, names)
    transforms = rigid_align(meshes, scale=True) if mode != "none" else None
    aligned = meshes if transforms is None else [(apply_rigid(V, tr), F) for (V, F), tr in zip(meshes, transforms)]
    out = align_maps(aligned, maps, mode, names=names)
    if landmarks is not None:
        from .landmarks import align_to_landmarks

        out = align_to_landmarks([F for _, F in meshes], out, landmarks, names=names)
    return out


def _finished(meshes, out, fields, mode, landmarks, names):
    """Maps `out` aligned through fields, warped by the conformal fields (N arrays, or None if the
    maps are conformal themselves) in mode "warp", then to the landmarks if any are given."""
    if mode == "warp" and fields is not None:
        out = _warped(meshes, out, fields, names)
    if landmarks is not None:
        from .landmarks import align_to_landmarks

        # maps aligned through their fields agree already beyond what a rotation or Möbius map
        # fitted to a few landmarks adds: the warp alone moves them (lion poses, 8 landmarks:
        # 4.73 % with both fits, 4.46 % with the rotation, 4.11 % with neither)
        out = align_to_landmarks([F for _, F in meshes], out, landmarks, names=names, aligned=True)
    return out
