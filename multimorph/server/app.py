"""The HTTP side of the web app: routing, request parsing and responses (see notes/web-api.md for
the contract). Every endpoint parses its request and calls the library or the session; every
failure is a JSON one-liner `{"error": "..."}`, never a traceback.

Safe by default: bound to 127.0.0.1; request sizes checked from Content-Length before reading;
uploads stored under ids; only files inside the static folder are served; on a loopback address
the Host header must name the loopback (no DNS rebinding) and a cross-site Origin is refused.
"""

from __future__ import annotations

import ipaddress
import json
import mimetypes
import re
import socket
import struct
import threading
import traceback
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

import numpy as np

from ..correspond.grids import DEFAULT_GRID
from ..errors import MultimorphError
from ..mesh.formats import FORMATS
from ..samples import SHAPES
from .jobs import Jobs, StageProgress
from .session import Conflict, NotFound, Session, log, split_file_name, check_extension

DEFAULT_MAX_UPLOAD = 200 * 2**20
JSON_LIMIT = 1 * 2**20  # ui, blend, settings
KEYS_LIMIT = 16 * 2**20  # the keyframe files' own limit (animate.files.MAX_BYTES)
PROJECT_FACTOR = 4  # a project holds several uploads, base64-encoded
CHUNK = 2**20
DRAIN = 64 * 2**20  # a refused body up to this size is read and dropped after the answer (see _fail)
STATIC = Path(__file__).resolve().parent / "static"
_TYPES = {
    ".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8",
    ".json": "application/json", ".map": "application/json", ".svg": "image/svg+xml",
    ".png": "image/png", ".ico": "image/x-icon", ".wasm": "application/wasm", ".woff2": "font/woff2",
    ".txt": "text/plain; charset=utf-8",
}
_FILE_TYPES = {"glb": "model/gltf-binary", "gltf": "model/gltf+json", "xml": "application/xml; charset=utf-8",
               "mp4": "video/mp4", "json": "application/json"}
BLEND_FORMATS = ("positions",) + tuple(sorted(e[1:] for e in FORMATS if e != ".par"))
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


class HTTPError(Exception):
    def __init__(self, status, message):
        super().__init__(message)
        self.status = int(status)
        self.message = message


def mesh_binary(P, F) -> bytes:
    """The "Mesh binary" of the contract: b"MMB1", uint32 N, n, m, float32 P (N, n, 3), uint32 F (m, 3)."""
    P = np.asarray(P)
    head = b"MMB1" + struct.pack("<III", P.shape[0], P.shape[1], len(F))
    return head + np.ascontiguousarray(P, dtype="<f4").tobytes() + np.ascontiguousarray(F, dtype="<u4").tobytes()


def _mb(nbytes) -> str:
    return f"{nbytes / 2**20:.4g}"


def _is_loopback(host) -> bool:
    host = host.strip("[]").lower()
    if host in LOOPBACK_NAMES or host.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _host_name(value) -> str:
    """The host part of a Host header or an Origin's netloc ("[::1]:8765" -> "::1")."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1:value.find("]")] if "]" in value else value
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


# --------------------------------------------------------------------------- request parsing


def _number(value, what) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MultimorphError(f"{what}: {json.dumps(value)[:40]} is not a number")
    return float(value)


def _weights(body, key="weights"):
    w = body.get(key)
    if not isinstance(w, list):
        raise MultimorphError(f"{key}: give a list of numbers, one per shape")
    return [_number(x, key) for x in w]


def _method(body):
    from ..blend import METHODS

    method = body.get("method", "relative")
    if method not in METHODS:
        raise MultimorphError(f"method '{str(method)[:40]}': unknown; use one of {', '.join(METHODS)}")
    return method, bool(body.get("use_base_weight", False))


def _keyframes(doc, names=None):
    """Keyframes from the JSON form {"interpolation", "times", "weights"} (the library checks them)."""
    from ..animate import Keyframes

    if not isinstance(doc, dict):
        raise MultimorphError("keys: give an object with interpolation, times and weights")
    times, weights = doc.get("times"), doc.get("weights")
    if not isinstance(times, list) or not isinstance(weights, list):
        raise MultimorphError("keys: times must be a list of seconds and weights a list of lists of numbers")
    times = [_number(t, "keys: a time") for t in times]
    if not all(isinstance(row, list) for row in weights):
        raise MultimorphError("keys: weights must be a list of lists of numbers, one list per key")
    weights = [[_number(x, "keys: a weight") for x in row] for row in weights]
    interpolation = doc.get("interpolation") or "linear"
    if not isinstance(interpolation, str):
        raise MultimorphError("keys: interpolation must be a string")
    width = {len(row) for row in weights}
    if names is not None and width != {len(names)}:
        names = None
    return Keyframes(times, weights, interpolation, names)


def _keys_json(keys) -> dict:
    return {"interpolation": keys.interpolation, "times": keys.times.tolist(), "weights": keys.weights.tolist(),
            "names": list(keys.names) if keys.names is not None else None}


# --------------------------------------------------------------------------- the server


class MultimorphServer(ThreadingHTTPServer):
    """The web app's server over one session folder. `url` is where it listens."""

    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 64

    def __init__(self, data_dir, host="127.0.0.1", port=0, max_upload=DEFAULT_MAX_UPLOAD, static_dir=None):
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise MultimorphError(f"port {port}: give 0 to 65535 (0 picks a free one)")
        if ":" in host:
            self.address_family = socket.AF_INET6
        self.session = Session(data_dir)
        self.jobs = Jobs()
        self.blend_lock = threading.Lock()
        self.max_upload = int(max_upload)
        self.static_dir = Path(static_dir if static_dir is not None else STATIC).resolve()
        self.loopback = _is_loopback(host)
        try:
            super().__init__((host, port), Handler)
        except OSError as exc:
            raise MultimorphError(
                f"{host}:{port}: cannot listen there ({exc.strerror or exc}); pick another --port or --host"
            ) from None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"

    def handle_error(self, request, client_address):
        # an error outside a handler (a client gone mid-response): one line, no traceback
        import sys

        exc = sys.exception() if hasattr(sys, "exception") else sys.exc_info()[1]
        if not isinstance(exc, (ConnectionError, TimeoutError)):
            log(f"connection from {client_address[0]}: {type(exc).__name__}: {exc}")


def make_server(data_dir, host="127.0.0.1", port=0, max_upload=DEFAULT_MAX_UPLOAD, static_dir=None) -> MultimorphServer:
    """A web app server on `host`:`port` (0: a free port) keeping its session in data_dir; run it
    with `serve_forever()`, stop it with `shutdown(); server_close()`."""
    return MultimorphServer(data_dir, host=host, port=port, max_upload=max_upload, static_dir=static_dir)


ROUTES = []


def route(method, pattern):
    def register(fn):
        ROUTES.append((method, re.compile(pattern), fn))
        return fn

    return register


class Handler(BaseHTTPRequestHandler):
    server: MultimorphServer
    protocol_version = "HTTP/1.1"
    server_version = "multimorph"
    sys_version = ""
    timeout = 120  # a client that stops sending does not hold a thread for ever

    # ----------------------------------------------------------------- plumbing

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass  # requests are not logged; errors are, one line each

    def send_error(self, code, message=None, explain=None):
        """The base class's errors (bad request line, unsupported method...) as JSON too."""
        self.close_connection = True
        text = message or HTTPStatus(code).phrase
        self._send(code, json.dumps({"error": " ".join(str(text).split())}).encode(), "application/json")

    def _send(self, status, body: bytes, ctype, headers=()):
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Cache-Control", "no-store" if getattr(self, "path", "").startswith("/api") else "no-cache")
        for k, v in headers:
            self.send_header(k, v)
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, data, status=200):
        self._send(status, json.dumps(data, allow_nan=False).encode("utf-8"), "application/json")

    def _download(self, data: bytes, filename, ctype=None):
        ext = filename.rsplit(".", 1)[-1]
        self._send(200, data, ctype or _FILE_TYPES.get(ext, "application/octet-stream"),
                   [("Content-Disposition", f'attachment; filename="{filename}"')])

    def _length(self, limit, what) -> int:
        """The request's Content-Length, refused (413) above limit before anything is read."""
        if self.headers.get("Transfer-Encoding"):
            raise HTTPError(411, f"{what}: chunked requests are not supported; send a Content-Length")
        value = self.headers.get("Content-Length")
        if value is None:
            raise HTTPError(411, f"{what}: a Content-Length header is required")
        if not re.fullmatch(r"\s*[0-9]{1,18}\s*", value):
            raise HTTPError(400, f"{what}: bad Content-Length '{value[:40]}'")
        n = int(value)
        if n > limit:
            kind = ("upload limit; start the server with --max-upload-mb" if limit >= self.server.max_upload
                    else "limit of this request")
            size, most = (f"{_mb(n)} MB", f"{_mb(limit)} MB") if _mb(n) != _mb(limit) else (f"{n} bytes", f"{limit}-byte")
            raise HTTPError(413, f"{what}: {size} is over the {most} {kind}")
        return n

    def _read_into(self, n, out):
        left = n
        while left:
            chunk = self.rfile.read(min(CHUNK, left))
            if not chunk:
                raise HTTPError(400, f"the request body ended after {n - left} of {n} bytes")
            out.write(chunk)
            left -= len(chunk)
        self._consumed = True

    def _body(self, limit=JSON_LIMIT, what="request body") -> bytes:
        import io

        n = self._length(limit, what)
        out = io.BytesIO()
        self._read_into(n, out)
        return out.getvalue()

    def _json_body(self, limit=JSON_LIMIT, what="request body"):
        data = self._body(limit, what)

        def constant(name):
            raise ValueError(f"{name} is not a number JSON allows")

        try:
            doc = json.loads(data.decode("utf-8"), parse_constant=constant)
        except UnicodeDecodeError:
            raise HTTPError(400, f"{what}: not UTF-8 text") from None
        except RecursionError:
            raise HTTPError(400, f"{what}: JSON nested too deeply") from None
        except ValueError as exc:
            raise HTTPError(400, f"{what}: not valid JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise HTTPError(400, f"{what}: a JSON object is expected")
        return doc

    def _check_origin(self):
        """No DNS rebinding (Host must be the loopback when bound there) and no cross-site requests."""
        host = self.headers.get("Host", "")
        if self.server.loopback and not _is_loopback(_host_name(host)):
            raise HTTPError(403, f"Host '{host[:60]}' is not this server's address; open {self.server.url}")
        origin = self.headers.get("Origin")
        if origin is not None and self.command not in ("GET", "HEAD"):
            netloc = urlsplit(origin).netloc
            same = netloc.lower() == host.lower() or (_is_loopback(_host_name(netloc)) and _is_loopback(_host_name(host)))
            if not netloc or not same:
                raise HTTPError(403, f"requests from {origin[:60]} are refused; use the page this server serves")

    def _dispatch(self):
        self._consumed = False
        try:
            self._check_origin()
            # split by hand: urlsplit would read "//x/y" as a host x
            path, _, query = self.path.partition("?")
            path = path.partition("#")[0]
            self.query = parse_qs(query, keep_blank_values=True)
            if not path.startswith("/api/") and path != "/api":
                if self.command not in ("GET", "HEAD"):
                    raise HTTPError(405, f"{self.command} {path[:60]}: only GET serves files")
                return self._static(path)
            allowed = []
            for method, pattern, fn in ROUTES:
                m = pattern.fullmatch(path)
                if m:
                    if method == self.command:
                        return fn(self, **m.groupdict())
                    allowed.append(method)
            if allowed:
                raise HTTPError(405, f"{self.command} {path[:60]}: use {' or '.join(allowed)}")
            raise HTTPError(404, f"{path[:60]}: no such endpoint")
        except HTTPError as exc:
            self._fail(exc.status, exc.message)
        except NotFound as exc:
            self._fail(404, str(exc))
        except Conflict as exc:
            self._fail(409, str(exc))
        except MultimorphError as exc:
            self._fail(400, str(exc))
        except (ConnectionError, TimeoutError):
            self.close_connection = True
        except Exception as exc:
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            log(f"{self.command} {self.path[:80]}: {type(exc).__name__}: {exc} (at {frame.filename}:{frame.lineno})")
            self._fail(500, f"internal error ({type(exc).__name__}); see the server log")

    def _fail(self, status, message):
        unread = 0
        if not self._consumed:
            value = self.headers.get("Content-Length", "0").strip()
            unread = int(value) if value.isdigit() else 0
        if unread:
            self.close_connection = True  # the unread body must not be taken for the next request
        self._send(status, json.dumps({"error": " ".join(str(message).split())}).encode(), "application/json")
        if 0 < unread <= DRAIN:
            # the answer is sent; a client still sending its body reads it once the body is through
            # (closing at once would make it see a reset connection instead of the error)
            try:
                self.wfile.flush()
                while unread > 0:
                    chunk = self.rfile.read(min(CHUNK, unread))
                    if not chunk:
                        break
                    unread -= len(chunk)
            except OSError:
                pass

    do_GET = do_POST = do_PUT = do_DELETE = do_HEAD = _dispatch

    # ----------------------------------------------------------------- static files

    def _static(self, path):
        rel = unquote(path)
        if (not rel.startswith("/") or rel.startswith("//") or "\x00" in rel or "\\" in rel
                or any(p == ".." for p in rel.split("/"))):
            raise HTTPError(400, "bad path: no '..', backslashes, NUL or absolute paths")
        root = self.server.static_dir
        if rel == "/":
            rel = "/index.html"
            if not (root / "index.html").is_file():
                return self._send(503, b"the front end is not built; run make\n", "text/plain; charset=utf-8")
        target = (root / rel[1:]).resolve()
        if not target.is_relative_to(root) or not target.is_file():
            raise HTTPError(404, f"{rel[:60]}: not found")
        ctype = _TYPES.get(target.suffix.lower()) or mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        self._send(200, target.read_bytes(), ctype)

    # ----------------------------------------------------------------- endpoints

    @route("GET", "/api/state")
    def get_state(self):
        state = self.server.session.state()
        state.update(job=self.server.jobs.public(), samples=list(SHAPES),
                     formats=sorted(e for e in FORMATS if e != ".par"), max_upload=self.server.max_upload)
        self._json(state)

    @route("PUT", "/api/ui")
    def put_ui(self):
        self.server.session.set_ui(self._json_body(JSON_LIMIT, "ui"))
        self._json({"ok": True})

    @route("POST", "/api/shapes")
    def post_shape(self):
        name = (self.query.get("name") or [""])[0]
        if not name:
            raise HTTPError(400, "upload: give the file name as ?name=<file name>")
        stem, ext = split_file_name(name)
        label = f"{stem}{ext}"
        check_extension(label, ext)
        n = self._length(self.server.max_upload, label)
        session = self.server.session
        path = session.tmp_path(ext)
        try:
            with open(path, "wb") as f:
                self._read_into(n, f)
        except BaseException:
            session.discard(path)
            raise
        self._json(session.add_upload(path, name))

    @route("POST", "/api/shapes/sample")
    def post_sample(self):
        body = self._json_body()
        self._json(self.server.session.add_sample(body.get("name"), body.get("resolution")))

    @route("DELETE", "/api/shapes/(?P<sid>[^/]+)")
    def delete_shape(self, sid):
        self.server.session.delete(sid)
        self._json({"ok": True})

    @route("PUT", "/api/order")
    def put_order(self):
        self.server.session.order(self._json_body().get("ids"))
        self._json({"ok": True})

    @route("GET", "/api/shapes/(?P<sid>[^/]+)/mesh.bin")
    def get_mesh(self, sid):
        V, F = self.server.session.mesh(sid)
        self._send(200, mesh_binary(V[None], F), "application/octet-stream")

    @route("POST", "/api/correspond")
    def post_correspond(self):
        from ..correspond.align import DEFAULT_MODE, MODES
        from ..correspond.compatible import CORRESPONDENCES, make_compatible
        from ..correspond.features import FEATURE_ANGLE, check_angle

        body = self._json_body()
        corr = body.get("correspondence", "remesh")
        if corr not in CORRESPONDENCES:
            raise MultimorphError(f"correspondence '{str(corr)[:40]}': use one of {', '.join(CORRESPONDENCES)}")
        grid = body.get("grid") or DEFAULT_GRID
        # the library also takes a sphere mesh file as grid; a client's text must not name server files
        if not isinstance(grid, str) or not re.fullmatch(r"(ico|adaptive|uv|template):[0-9xX]+", grid.strip()):
            raise MultimorphError(f"grid '{str(grid)[:40]}': give ico:L, adaptive:K, uv:MxP or template:K "
                                  "(the server reads no grid files)")
        max_error = body.get("max_error")
        if max_error is not None and not _number(max_error, "max_error") > 0:
            raise MultimorphError(f"max_error {max_error}: give a positive fraction of the bounding-box diagonal")
        max_vertices = body.get("max_vertices")
        if max_vertices is not None and (isinstance(max_vertices, bool) or not isinstance(max_vertices, int) or max_vertices < 4):
            raise MultimorphError(f"max_vertices {json.dumps(max_vertices)[:40]}: give a whole number of vertices")
        features = body.get("features")
        if features is not None:
            check_angle(_number(features, "crease angle"))
        align = body.get("align") or DEFAULT_MODE
        if align not in MODES:
            raise MultimorphError(f"align '{str(align)[:40]}': use one of {', '.join(MODES)}")
        settings = {"correspondence": corr, "grid": grid, "max_error": max_error, "max_vertices": max_vertices,
                    "features": features, "align": body.get("align")}
        session = self.server.session
        if len(session.ids()) < 2:
            raise MultimorphError("correspondence: at least two shapes are needed; add another shape")
        if self.server.jobs.running():
            raise Conflict(f"a {self.server.jobs.current.kind} job is running; wait for it to finish")

        def work(job):
            ids, names, meshes = session.inputs()
            morphset, report = make_compatible(meshes, names, correspond=corr, grid=grid, max_error=max_error,
                                               max_vertices=max_vertices, align=align,
                                               features=FEATURE_ANGLE if features is None else features,
                                               progress=StageProgress(job, corr))
            job.update("save", job.fraction)
            session.set_compatible(morphset, report, settings, ids)

        self._json(self.server.jobs.start("correspond", work).public(), status=202)

    @route("GET", "/api/job")
    def get_job(self):
        self._json(self.server.jobs.public())

    @route("GET", "/api/compatible.bin")
    def get_compatible(self):
        ms = self.server.session.morphset()
        self._send(200, mesh_binary(ms.P, ms.F), "application/octet-stream")

    @route("POST", "/api/blend")
    def post_blend(self):
        from ..mesh.io import write
        from ..mesh.normals import corner_normals

        body = self._json_body()
        method, use_base = _method(body)
        fmt = body.get("format", "positions")
        if fmt not in BLEND_FORMATS:
            raise MultimorphError(f"format '{str(fmt)[:40]}': use one of {', '.join(BLEND_FORMATS)}")
        blender = self.server.session.blender()
        weights = [0.0] * len(blender) if method == "average" and body.get("weights") is None else _weights(body)
        with self.server.blend_lock:  # rigid factors once, on first use
            V = blender.blend(weights, method=method, use_base_weight=use_base)
        if fmt == "positions":
            return self._send(200, np.ascontiguousarray(V, dtype="<f4").tobytes(), "application/octet-stream")
        path = self.server.session.tmp_path(f".{fmt}")
        try:
            write(path, V, blender.F, normals=corner_normals(V, blender.F))  # crease normals, as `multimorph blend`
            data = path.read_bytes()
        finally:
            self.server.session.discard(path)
        self._download(data, f"blend.{fmt}")

    def _shape_count(self):
        session = self.server.session
        with session.lock:
            if session.compatible is not None:
                return len(session.compatible["names"]), session.compatible["names"]
            return (len(session.shapes) or None), None

    def _via_file(self, name, write, read):
        """Run the library's file function on a private temporary folder; its messages name `name`."""
        path = self.server.session.tmp_path().parent / name
        try:
            write(path)
            return read(path)
        except MultimorphError as exc:
            raise MultimorphError(str(exc).replace(str(path), name)) from None
        finally:
            self.server.session.discard(path)

    @route("POST", "/api/keys/parse")
    def post_keys_parse(self):
        from ..animate import load_keyframes

        data = self._body(KEYS_LIMIT, "keys.xml")
        count, _ = self._shape_count()
        keys = self._via_file("keys.xml", lambda p: p.write_bytes(data), lambda p: load_keyframes(p, objects=count))
        self._json(_keys_json(keys))

    @route("POST", "/api/keys/xml")
    def post_keys_xml(self):
        from ..animate import save_keyframes

        keys = _keyframes(self._json_body(KEYS_LIMIT), names=self._shape_count()[1])
        self._download(self._via_file("keys.xml", lambda p: save_keyframes(p, keys), Path.read_bytes), "keys.xml")

    @route("POST", "/api/export")
    def post_export(self):
        from ..export import export_gltf

        body = self._json_body(KEYS_LIMIT)
        method, use_base = _method(body)
        ms = self.server.session.morphset()
        keys = _keyframes(body["keys"], ms.names) if body.get("keys") is not None else None
        data = self._via_file(
            "multimorph.glb",
            lambda p: export_gltf(p, ms, keys, method=method, use_base_weight=use_base),
            Path.read_bytes,
        )
        self._download(data, "multimorph.glb")

    @route("POST", "/api/video")
    def post_video(self):
        from ..animate import check_keys
        from ..render import render_animation
        from ..render.raster import parse_size

        body = self._json_body(KEYS_LIMIT)
        method, use_base = _method(body)
        session = self.server.session
        ms = session.morphset()
        keys = _keyframes(body.get("keys"), ms.names)
        check_keys(keys, ms, "keys")
        fps = _number(body.get("fps", 30), "fps")
        if not 0 < fps <= 240:
            raise MultimorphError(f"fps {fps:g}: give 1 to 240 frames per second")
        size = parse_size(body.get("size", "640x480"))
        out = session.dir / "video.mp4"

        def work(job):
            render_animation(out, ms, keys, fps=fps, size=size, method=method, use_base_weight=use_base,
                             progress=lambda done, total: job.update("render", done / total))

        self._json(self.server.jobs.start("video", work, result="/api/video.mp4").public(), status=202)

    @route("GET", "/api/video.mp4")
    def get_video(self):
        path = self.server.session.dir / "video.mp4"
        if not path.is_file():
            raise HTTPError(404, "video.mp4: no video yet; record one first")
        self._download(path.read_bytes(), "multimorph.mp4")

    @route("GET", "/api/project")
    def get_project(self):
        data = json.dumps(self.server.session.project(), allow_nan=False).encode("utf-8")
        self._download(data, "multimorph-project.json")

    @route("POST", "/api/project")
    def post_project(self):
        limit = PROJECT_FACTOR * self.server.max_upload
        doc = self._json_body(limit, "project")
        if self.server.jobs.running():
            raise Conflict(f"a {self.server.jobs.current.kind} job is running; wait for it to finish")
        self.server.session.import_project(doc, max_bytes=self.server.max_upload)
        self.get_state()
