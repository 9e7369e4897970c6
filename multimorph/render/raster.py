"""Headless rendering of a triangle mesh to an image, with OpenGL through EGL.

No display and no GPU are needed: on a machine without one, Mesa's software rasterizer
(llvmpipe) runs the shaders on the CPU. The system packages are libegl1, libgl1, libegl-mesa0
and libgl1-mesa-dri (`scripts/install-system-deps.sh` installs them on Debian).

The mesh is drawn unindexed, three vertices per face, so every face corner carries its own
normal (crease-angle normals keep sharp edges sharp) and its own barycentric coordinate (for the
wireframe overlay, drawn in the same pass). Lighting: a head light plus a key light from the upper
left, Lambert and a little Blinn-Phong, both sides of a face lit alike (open meshes show their
inside), computed in linear light from an sRGB colour.

Camera: y is up. The view is (azimuth, elevation) in degrees: (0, 0) looks from +z towards -z,
positive azimuth moves the camera towards +x, positive elevation raises it. A perspective camera
with a 30 degree vertical field of view frames the mesh automatically: the nearest position that
shows every vertex with a 5 % margin, the picture centred (or given points, for a camera that
stays still over an animation).

Speed: a closed, consistently oriented mesh is drawn with its hidden side culled; crease-angle
normals of a connectivity seen twice go through a CreaseNormals set up once; render_frames
computes the next frame while llvmpipe's threads rasterize the current one.

One `Renderer` keeps its context, shaders and buffers from frame to frame; make one per thread.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import MultimorphError
from ..mesh.measure import cross
from ..mesh.normals import CreaseNormals, corner_normals

FOV_Y = 30.0  # degrees
MARGIN = 0.05  # fraction of the image kept free around the framed mesh
DEFAULT_VIEW = (30.0, 20.0)
DEFAULT_COLOR = (0.72, 0.74, 0.78, 1.0)
DEFAULT_BACKGROUND = (1.0, 1.0, 1.0, 1.0)
WIRE_COLOR = (0.08, 0.08, 0.1, 1.0)
MAX_SIZE = 8192

_NAMED = {
    "white": "#ffffff", "black": "#000000", "gray": "#808080", "grey": "#808080",
    "lightgray": "#d3d3d3", "lightgrey": "#d3d3d3", "darkgray": "#404040", "darkgrey": "#404040",
    "red": "#d62728", "green": "#2ca02c", "blue": "#1f77b4", "orange": "#ff7f0e",
    "purple": "#9467bd", "brown": "#8c564b", "pink": "#e377c2", "olive": "#bcbd22",
    "cyan": "#17becf", "yellow": "#ffd92f", "clay": "#b8bcc7", "transparent": "#00000000",
}

# --- argument parsing helpers (shared by the CLI and the server) ------------------------------


def parse_size(text) -> tuple[int, int]:
    """'WxH' (or a (W, H) pair) -> (W, H) in pixels, each 1..MAX_SIZE."""
    if isinstance(text, str):
        # up to 12 digits each, so that a size too large is told so (the range check below)
        m = re.fullmatch(r"\s*(\d{1,12})\s*[xX×,]\s*(\d{1,12})\s*", text)
        if not m:
            raise MultimorphError(f"size '{text[:40]}': give it as WIDTHxHEIGHT in pixels, e.g. 1280x720")
        w, h = int(m[1]), int(m[2])
    else:
        try:
            w, h = (int(x) for x in text)
        except (TypeError, ValueError):
            raise MultimorphError(f"size {text!r}: give it as (width, height) in pixels") from None
    if not (1 <= w <= MAX_SIZE and 1 <= h <= MAX_SIZE):
        raise MultimorphError(f"size {w}x{h}: width and height must be 1 to {MAX_SIZE} pixels")
    return w, h


def parse_view(text) -> tuple[float, float]:
    """'AZ,EL' in degrees (or an (az, el) pair) -> (azimuth, elevation); elevation in [-90, 90]."""
    try:
        if isinstance(text, str):
            parts = [p for p in re.split(r"[\s,]+", text.strip()) if p]
            if len(parts) != 2:
                raise ValueError
            az, el = float(parts[0]), float(parts[1])
        else:
            az, el = (float(x) for x in text)
    except (TypeError, ValueError):
        raise MultimorphError(f"view '{text}': give it as AZIMUTH,ELEVATION in degrees, e.g. 30,20") from None
    if not (math.isfinite(az) and math.isfinite(el)) or abs(el) > 90:
        raise MultimorphError(f"view '{text}': the elevation must be -90 to 90 degrees and both finite")
    return az, el


def parse_color(text) -> tuple[float, float, float, float]:
    """A colour -> (r, g, b, a) in [0, 1]: a name (white, clay, transparent, ...), '#rgb',
    '#rrggbb', '#rrggbbaa', 'r,g,b[,a]' with numbers in [0, 1], or an (r, g, b[, a]) tuple."""
    if not isinstance(text, str):
        try:
            c = [float(x) for x in text]
        except (TypeError, ValueError):
            raise MultimorphError(f"colour {text!r}: give 3 or 4 numbers in [0, 1]") from None
    else:
        s = _NAMED.get(text.strip().lower(), text.strip())
        if s.startswith("#") and re.fullmatch(r"#([0-9a-fA-F]{3}|[0-9a-fA-F]{6}|[0-9a-fA-F]{8})", s):
            h = s[1:]
            if len(h) == 3:
                h = "".join(ch * 2 for ch in h)
            c = [int(h[i : i + 2], 16) / 255 for i in range(0, len(h), 2)]
        else:
            try:
                c = [float(x) for x in re.split(r"[\s,]+", s) if x]
            except ValueError:
                c = []
            if len(c) not in (3, 4):
                raise MultimorphError(
                    f"colour '{text[:40]}': use a name ({', '.join(sorted(_NAMED)[:6])}, ...), #rrggbb or r,g,b in [0, 1]"
                )
    if len(c) not in (3, 4) or not all(0.0 <= x <= 1.0 for x in c):
        raise MultimorphError(f"colour {text!r}: give 3 or 4 numbers in [0, 1]")
    return tuple(c) + ((1.0,) if len(c) == 3 else ())


# --- camera ------------------------------------------------------------------------------------


def _look(view) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera axes (right, up, back) as rows, for the view (azimuth, elevation) in degrees."""
    az, el = (math.radians(x) for x in view)
    back = np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
    up = np.array([-math.sin(el) * math.sin(az), math.cos(el), -math.sin(el) * math.cos(az)])
    right = cross(up, back)
    return right, up, back


def _centre_shift(c: np.ndarray, z: np.ndarray, dist: float, lo: float, hi: float) -> float:
    """The sideways shift s in [lo, hi] that centres the projections (c - s) / (dist - z) of
    points with coordinates c (k,) and depths dist - z (k,): max + min = 0. max + min falls as s
    grows, so bisection finds it; only the convex hull of the (c, z) points can hold the extremes
    of this linear-fractional map, so large point sets are cut down to it first."""
    if len(c) > 4096:
        from scipy.spatial import ConvexHull, QhullError

        try:
            keep = ConvexHull(np.c_[c, z]).vertices
            c, z = c[keep], z[keep]
        except (QhullError, ValueError):
            pass  # collinear points: bisect over all of them
    depth = dist - z
    for _ in range(60):
        s = (lo + hi) / 2
        u = (c - s) / depth
        if u.max() + u.min() > 0:
            lo = s
        else:
            hi = s
        if hi - lo <= 1e-15 * max(1.0, abs(s)):
            break
    return (lo + hi) / 2


def camera(points, view=DEFAULT_VIEW, size=(1280, 720), fit: str = "tight", _parts: bool = False) -> np.ndarray:
    """(4, 4) float64 clip-from-world matrix (column vectors: clip = M @ [x, y, z, 1]) framing
    points (k, 3) (a mesh's vertices, or the corners of its bounding box) seen from view
    (azimuth, elevation) degrees in an image of size (W, H), MARGIN kept free on every side.
    fit 'tight': the nearest camera that shows every point, moved sideways so that the points'
    picture is centred; 'sphere': the sphere round the points' bounding box, centred, at one distance
    for every view (turntables: the framing does not breathe as the camera spins)."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-9 * max(1.0, float(np.abs(centre).max())))
    w, h = size
    ty = math.tan(math.radians(FOV_Y) / 2)
    tx = ty * w / h
    fx, fy = tx * (1 - 2 * MARGIN), ty * (1 - 2 * MARGIN)  # usable half-extent per unit of depth
    R = np.stack(_look(view))  # rows: right, up, back
    shift = np.zeros(2)
    if fit == "sphere":
        t = min(fx, fy)
        dist = radius * math.sqrt(1 + t * t) / t  # the sphere touches the narrower side's planes
    elif fit == "tight":
        x, y, z = R @ (P - centre).T  # z towards the camera
        # a point at depth dist - z shows inside [-f, f] iff |x - shift| <= f (dist - z): the
        # smallest dist with a common shift for all points, and the shift centring them there
        ends = [(np.max(c + f * z), np.min(c - f * z), f) for c, f in ((x, fx), (y, fy))]
        dist = max((top - bottom) / (2 * f) for top, bottom, f in ends)
        dist = max(dist, float(z.max()) + radius * 1e-3)  # every point in front of the camera
        shift = np.array([_centre_shift(c, z, dist, top - f * dist, bottom + f * dist)
                          for c, (top, bottom, f) in zip((x, y), ends)])
    else:
        raise MultimorphError(f"camera fit '{fit}': use 'tight' or 'sphere'")
    near = max(dist - radius * 1.01, dist * 1e-3)
    far = dist + radius * 1.01
    view_m = np.eye(4)
    view_m[:3, :3] = R
    view_m[:3, 3] = -R @ centre - np.array([shift[0], shift[1], dist])
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = 1 / tx, 1 / ty
    proj[2, 2], proj[2, 3] = -(far + near) / (far - near), -2 * far * near / (far - near)
    proj[3, 2] = -1.0
    return (proj, view_m) if _parts else proj @ view_m


# --- normals -----------------------------------------------------------------------------------


def _corner_normals_from(normals, V, F, crease):
    """(m, 3, 3) corner normals, or None for flat shading done by the shader."""
    if isinstance(normals, str):
        if normals != "flat":
            raise MultimorphError(f"render: normals '{normals}': give 'flat', None or an array")
        return None
    if normals is None:
        return corner_normals(V, F, crease)
    N = np.asarray(normals, dtype=np.float64)
    if N.shape == (len(F), 3, 3):
        return N
    if N.shape == (len(V), 3):
        return N[F]
    if N.shape == (len(F), 3):
        return np.repeat(N[:, None, :], 3, axis=1)
    raise MultimorphError(
        f"render: normals of shape {N.shape} fit neither the {len(V)} vertices, the {len(F)} faces nor their corners"
    )


# --- the renderer ------------------------------------------------------------------------------

_VERTEX = """
#version 330
uniform mat4 proj;
uniform mat4 modelview;  // a rotation and a translation
in vec3 in_pos;
in vec3 in_nrm;
out vec3 v_pos;
out vec3 v_nrm;
out vec3 v_bary;
void main() {
    vec4 p = modelview * vec4(in_pos, 1.0);
    gl_Position = proj * p;
    v_pos = p.xyz;
    v_nrm = mat3(modelview) * in_nrm;
    int c = gl_VertexID % 3;  // unindexed drawing: three vertices per face, in order
    v_bary = vec3(c == 0, c == 1, c == 2);
}
"""

_FRAGMENT = """
#version 330
// variants by #define: FLAT (face normals from the screen-space derivatives of the position,
// no normal attribute) and WIRE (edges from the barycentric coordinates); compiled apart because
// llvmpipe pays for both sides of a branch
uniform vec3 color;       // linear
uniform vec3 wire_color;  // linear
uniform float wire;       // line width in pixels
in vec3 v_pos;
in vec3 v_nrm;
in vec3 v_bary;
out vec4 frag;
void main() {
#ifdef FLAT
    vec3 n = cross(dFdx(v_pos), dFdy(v_pos));
    if (dot(n, v_pos) > 0.0) n = -n;  // towards the camera: both sides lit alike
#else
    vec3 n = gl_FrontFacing ? v_nrm : -v_nrm;  // both sides lit alike
#endif
    n *= inversesqrt(max(dot(n, n), 1e-30));
    const vec3 key = vec3(-0.4683, 0.6244, 0.6244);  // unit, from the upper left
    const vec3 hv = vec3(-0.2546, 0.3395, 0.9055);   // half way between key and eye
    float d = 0.55 * max(n.z, 0.0) + 0.45 * max(dot(n, key), 0.0);
    float s = max(dot(n, hv), 0.0);
    s *= s; s *= s; s *= s; s *= s; s *= s;  // ^32, cheaper than pow
    vec3 c = color * (0.12 + 0.88 * d) + vec3(0.12 * s);
#ifdef WIRE
    vec3 width = fwidth(v_bary) * wire;
    vec3 edge = smoothstep(width * 0.5, width, v_bary);
    c = mix(wire_color, c, min(min(edge.x, edge.y), edge.z));
#endif
    frag = vec4(sqrt(clamp(c, 0.0, 1.0)), 1.0);  // gamma 2: close to sRGB, and cheap
}
"""


def _linear(c):
    return tuple(float(x) ** 2 for x in c[:3])  # the inverse of the shader's gamma 2


def _context():
    """A standalone OpenGL 3.3+ context through EGL (headless; llvmpipe without a GPU)."""
    try:
        import moderngl
    except ImportError:
        raise MultimorphError("rendering needs the moderngl package; pip install moderngl") from None
    try:
        return moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # glcontext raises plain Exceptions for missing libraries
        raise MultimorphError(
            f"rendering: no OpenGL context through EGL ({exc}); install Mesa's EGL and drivers "
            "(Debian: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri, see scripts/install-system-deps.sh)"
        ) from None


class Renderer:
    """An offscreen OpenGL renderer: `render(V, F, ...)` -> (H, W, 3) or (H, W, 4) uint8 image.
    Keeps one EGL context, its shaders and buffers across frames; size changes reallocate the
    framebuffer. samples: multisampling (anti-aliased edges; llvmpipe pays about 1.5x for 4);
    ctx: an existing moderngl context to share. Call close() (or use it as a context manager)
    to free what it holds."""

    def __init__(self, size=(1280, 720), samples: int = 4, ctx=None):
        self._own_ctx = ctx is None
        self.ctx = ctx if ctx is not None else _context()
        self._programs: dict = {}
        self._vaos: dict = {}
        self._normals = None  # (faces, crease, CreaseNormals or None) of the last render
        self._closed = None  # (faces, closed and oriented?) of the last render
        self._size = None
        self._capacity = 0
        self.pos = self.nrm = None
        with self.ctx:
            self.samples = max(0, min(int(samples), self.ctx.max_samples))
            self._resize(parse_size(size))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Free the GL context (when this renderer made it) and everything in it."""
        if getattr(self, "ctx", None) is not None:
            if self._own_ctx:
                self.ctx.release()
            else:  # the context lives on: free what is ours in it
                owned = [self.fbo, self.msaa, self.pos, self.nrm, *self._vaos.values(), *self._programs.values()]
                with self.ctx:
                    for obj in owned:
                        if obj is not None:
                            obj.release()
            self.ctx = None

    def _resize(self, size):
        if size == self._size:
            return
        w, h = size
        for name in ("fbo", "msaa"):
            old = getattr(self, name, None)
            if old is not None:
                old.release()
        self.fbo = self.ctx.framebuffer(
            color_attachments=[self.ctx.renderbuffer((w, h), 4)],
            depth_attachment=self.ctx.depth_renderbuffer((w, h)),
        )
        self.msaa = None
        if self.samples > 1:
            self.msaa = self.ctx.framebuffer(
                color_attachments=[self.ctx.renderbuffer((w, h), 4, samples=self.samples)],
                depth_attachment=self.ctx.depth_renderbuffer((w, h), samples=self.samples),
            )
        self._size = size

    def _upload(self, corners: np.ndarray, normals: np.ndarray):
        nbytes = corners.nbytes
        if nbytes > self._capacity:
            for b in (*self._vaos.values(), self.pos, self.nrm):
                if b is not None:
                    b.release()
            self._vaos = {}
            self._capacity = max(nbytes, int(self._capacity * 1.5))
            self.pos = self.ctx.buffer(reserve=self._capacity, dynamic=True)
            self.nrm = self.ctx.buffer(reserve=self._capacity, dynamic=True)
        self.pos.write(corners)
        if normals is not None:  # flat shading ignores the normal buffer
            self.nrm.write(normals)

    def _crease(self, V, F, crease):
        """Crease-angle corner normals; from the second frame with the same faces on, through a
        CreaseNormals set up once (a still pays nothing for the set-up, an animation gains)."""
        cache = self._normals
        if cache is not None and cache[1] == crease and cache[0].shape == F.shape and np.array_equal(cache[0], F):
            if cache[2] is None:
                cache = self._normals = (cache[0], crease, CreaseNormals(cache[0], crease))
            return cache[2](V)
        self._normals = (F.copy(), crease, None)
        return corner_normals(V, F, crease)

    def _program(self, flat: bool, wire: bool):
        key = (flat, wire)
        if key not in self._programs:
            defines = "".join(f"#define {d}\n" for d, on in (("FLAT", flat), ("WIRE", wire)) if on)
            fragment = _FRAGMENT.replace("#version 330\n", "#version 330\n" + defines, 1)
            self._programs[key] = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=fragment)
        if key not in self._vaos:
            self._vaos[key] = self.ctx.vertex_array(
                self._programs[key], [(self.pos, "3f", "in_pos"), (self.nrm, "3f", "in_nrm")], skip_errors=True
            )
        return self._programs[key], self._vaos[key]

    def render(
        self,
        V: np.ndarray,
        F: np.ndarray,
        normals=None,
        *,
        size=None,
        view=DEFAULT_VIEW,
        color=DEFAULT_COLOR,
        background=DEFAULT_BACKGROUND,
        wireframe: bool | float = False,
        wire_color=WIRE_COLOR,
        frame=None,
        fit: str = "tight",
        crease: float = 30.0,
    ) -> np.ndarray:
        """Render V (n, 3), F (m, 3) to an (H, W, 3) uint8 image, or (H, W, 4) when the background
        is not opaque. normals: None (crease-angle normals at `crease` degrees), 'flat', or an
        array: (n, 3) per vertex, (m, 3) per face or (m, 3, 3) per corner. view (azimuth,
        elevation) degrees; colours as parse_color takes them; wireframe True or a line width in
        pixels; frame (k, 3) points to frame instead of V (all shapes of an animation keep the
        camera still); fit see camera(). Closed, consistently oriented meshes are drawn with
        back faces culled (they cannot be seen); others show both sides."""
        job = self._prepare(V, F, normals, size=size, view=view, color=color, background=background,
                            wireframe=wireframe, wire_color=wire_color, frame=frame, fit=fit, crease=crease)
        with self.ctx:  # current on this thread, whatever other context was made since
            self._submit(job)
            return self._finish(job)

    def render_frames(self, frames, F: np.ndarray, **options):
        """Yield the image of every frame: frames an iterable of V (n, 3), or of (V, options)
        pairs whose options (view, color, ...) override the shared `options` of Renderer.render.
        Pipelined: the next frame's positions and normals are computed while the rasterizer
        threads draw the current one."""
        it = iter(frames)

        def job_of(item):
            V, extra = item if isinstance(item, tuple) else (item, {})
            return self._prepare(V, F, extra.pop("normals", options.get("normals")),
                                 **{k: v for k, v in {**options, **extra}.items() if k != "normals"})

        try:
            job = job_of(next(it))
        except StopIteration:
            return
        with self.ctx:
            self._submit(job)
        for item in it:
            following = job_of(item)  # numpy, while llvmpipe's threads rasterize `job`
            with self.ctx:  # current again: the caller may have used another context meanwhile
                image = self._finish(job)
                self._submit(following)
            yield image
            job = following
        with self.ctx:
            image = self._finish(job)
        yield image

    def _prepare(self, V, F, normals, *, size=None, view=DEFAULT_VIEW, color=DEFAULT_COLOR,
                 background=DEFAULT_BACKGROUND, wireframe=False, wire_color=WIRE_COLOR, frame=None,
                 fit="tight", crease=30.0) -> dict:
        """Everything a frame needs that the CPU computes: checked arrays, camera, corners, normals."""
        if self.ctx is None:
            raise MultimorphError("render: this renderer has been closed")
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(V) == 0:
            raise MultimorphError(f"render: V must be (n, 3) and F (m, 3), got {V.shape} and {F.shape}")
        if len(F) and (F.min() < 0 or F.max() >= len(V)):
            raise MultimorphError(f"render: the faces refer to vertices outside 0..{len(V) - 1}")
        if not np.isfinite(V).all():
            raise MultimorphError("render: some vertex positions are NaN or infinite")
        size = self._size if size is None else parse_size(size)
        view = parse_view(view)
        job = {
            "size": size,
            "color": parse_color(color),
            "background": parse_color(background),
            "wire_color": parse_color(wire_color),
            "wire": 0.0 if wireframe is False else (1.5 if wireframe is True else float(wireframe)),
            "camera": camera(V if frame is None else frame, view, size, fit, _parts=True),
            "faces": len(F),
        }
        if len(F):
            job["corners"] = np.take(V.astype(np.float32), F.reshape(-1), axis=0)
            N = self._crease(V, F, crease) if normals is None else _corner_normals_from(normals, V, F, crease)
            job["normals"] = None if N is None else np.asarray(N, dtype=np.float32).reshape(-1, 3)
            job["cull"] = self._cull(F, len(V), job["corners"])
        return job

    def _submit(self, job: dict) -> None:
        """Upload and draw a prepared frame, and hand it to the rasterizer threads (no waiting)."""
        self._resize(job["size"])
        w, h = job["size"]
        target = self.msaa or self.fbo
        target.use()
        self.ctx.viewport = (0, 0, w, h)
        bg = job["background"]
        a = bg[3]  # premultiplied, so that anti-aliased edges come out right
        self.ctx.clear(bg[0] * a, bg[1] * a, bg[2] * a, a, depth=1.0)
        if job["faces"]:
            self._upload(job["corners"], job["normals"])
            wire = job["wire"]
            prog, vao = self._program(job["normals"] is None, wire > 0)
            proj, modelview = job["camera"]
            prog["proj"].write(proj.T.astype(np.float32).tobytes())  # GL is column-major
            prog["modelview"].write(modelview.T.astype(np.float32).tobytes())
            prog["color"].value = _linear(job["color"])
            if wire > 0:
                prog["wire_color"].value = _linear(job["wire_color"])
                prog["wire"].value = wire
            self.ctx.enable(self.ctx.DEPTH_TEST)
            if job["cull"]:
                self.ctx.enable(self.ctx.CULL_FACE)
                self.ctx.front_face = "ccw"
                self.ctx.cull_face = job["cull"]
            else:
                self.ctx.disable(self.ctx.CULL_FACE)
            vao.render(vertices=3 * job["faces"])
        _gl_flush()

    def _finish(self, job: dict) -> np.ndarray:
        """Wait for a submitted frame and read its picture back."""
        w, h = job["size"]
        if self.msaa is not None:
            self.ctx.copy_framebuffer(self.fbo, self.msaa)
        alpha = job["background"][3] < 1.0
        data = self.fbo.read(components=4 if alpha else 3, alignment=1)
        image = np.frombuffer(data, dtype=np.uint8).reshape(h, w, 4 if alpha else 3)[::-1]  # GL rows run upwards
        if alpha:  # anti-aliased edges blend with the clear colour: premultiplied; PNG wants straight alpha
            a = image[..., 3:].astype(np.float32)
            rgb = np.where(a > 0, np.minimum(image[..., :3] * (255.0 / np.maximum(a, 1)), 255), 0)
            image = np.concatenate([np.rint(rgb).astype(np.uint8), image[..., 3:]], axis=2)
        return np.ascontiguousarray(image)

    def _cull(self, F, n, corners):
        """'back' (or 'front' for an inside-out mesh) when F is closed and consistently oriented,
        so one side of every face is hidden; None when both sides may show. corners (3m, 3) are
        the positions of the face corners."""
        closed = self._closed
        if closed is None or closed[0].shape != F.shape or not np.array_equal(closed[0], F):
            closed = self._closed = (F.copy(), closed_oriented(F, n))
        if not closed[1]:
            return None
        T = corners.reshape(-1, 3, 3).astype(np.float64)
        volume = np.einsum("ij,ij->", T[:, 0], cross(T[:, 1], T[:, 2]))
        scale = float(np.prod(corners.max(axis=0) - corners.min(axis=0))) or 1.0
        if abs(volume) < 1e-6 * scale:
            return None  # flat or self-cancelling: no side to trust
        return "back" if volume > 0 else "front"


def closed_oriented(F: np.ndarray, n: int) -> bool:
    """True if every edge of faces F (m, 3) over n vertices is used by exactly two faces, once in
    each direction: a closed, consistently oriented surface, whose back faces never show."""
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    fwd = a * n + b
    rev = b * n + a
    fwd.sort()
    rev.sort()
    return bool(len(fwd) and np.all(fwd[1:] != fwd[:-1]) and np.array_equal(fwd, rev))


def _gl_flush():
    """glFlush: start rasterizing what was drawn (moderngl has only the blocking glFinish)."""
    global _GL
    if _GL is None:
        import ctypes
        import ctypes.util

        try:
            _GL = ctypes.CDLL(ctypes.util.find_library("GL") or "libGL.so.1").glFlush
        except (OSError, AttributeError):
            _GL = False
    if _GL:
        _GL()


_GL = None


_shared: dict = {}


def shared_renderer(samples: int = 4) -> Renderer:
    """The process's shared Renderer with `samples` multisamples, made on first use (for callers on
    one thread: the CLI, tests); one GL context serves every sample count."""
    r = _shared.get(samples)
    if r is None or r.ctx is None:
        base = next((x for x in _shared.values() if x.ctx is not None), None)
        r = _shared[samples] = Renderer((64, 64), samples=samples, ctx=None if base is None else base.ctx)
    return r


def render(V: np.ndarray, F: np.ndarray, normals=None, *, size=(1280, 720), **options) -> np.ndarray:
    """Render V (n, 3), F (m, 3) to an (H, W, 3|4) uint8 image with the shared renderer; options as
    Renderer.render (view, color, background, wireframe, frame, fit, crease)."""
    return shared_renderer().render(V, F, normals, size=size, **options)


def render_file(mesh, output, *, size="1280x720", view=DEFAULT_VIEW, wireframe: bool | float = False,
                color=DEFAULT_COLOR, background=DEFAULT_BACKGROUND, crease: float = 30.0, samples: int = 4) -> dict:
    """Read the mesh file `mesh`, render it (see Renderer.render; size 'WxH', view 'AZ,EL' or
    pairs, colours as parse_color) and write the picture to `output` as PNG. Returns a summary."""
    from ..mesh.io import read

    if Path(output).suffix.lower() != ".png":
        raise MultimorphError(f"{output}: pictures are written as PNG; name the output *.png")
    V, F = read(mesh)
    size, view = parse_size(size), parse_view(view)
    image = shared_renderer(samples).render(V, F, size=size, view=view, wireframe=wireframe, color=color,
                                            background=background, crease=crease)
    write_png(output, image)
    return {"input": str(mesh), "output": str(output), "size": list(size), "view": list(view),
            "vertices": int(len(V)), "faces": int(len(F)), "channels": int(image.shape[2])}


def write_png(path, image: np.ndarray) -> None:
    """Write an (H, W, 3|4) uint8 image to path as PNG, atomically."""
    import imageio.v3 as iio

    from ..mesh.io import atomic_open

    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise MultimorphError(f"{path}: a PNG is written from an (H, W, 3|4) uint8 image, got {image.dtype} {image.shape}")
    data = iio.imwrite("<bytes>", image, extension=".png")
    try:
        with atomic_open(path) as f:
            f.write(data)
    except OSError as exc:
        raise MultimorphError(f"{path}: cannot be written ({exc.strerror or exc})") from None
