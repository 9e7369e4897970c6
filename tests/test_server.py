"""The web app's server: real HTTP requests to an in-process server on a free port."""

import base64
import http.client
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

import multimorph
from conftest import BAD, MESHES
from multimorph.animate import Keyframes, load_keyframes, save_keyframes
from multimorph.blend import blend
from multimorph.correspond.morphset import load_morphset
from multimorph.errors import MultimorphError
from multimorph.server import make_server

SPOT = MESHES / "genus0" / "spot.obj"
COW = MESHES / "bad" / "cow.obj"
SAMPLES = ("cube", "sphere", "cylinder")
RES = 8  # the smallest sample resolution: the correspondence takes about a second
CORRESPOND = {"correspondence": "remesh", "grid": "ico:3", "max_error": None, "max_vertices": None, "features": None,
              "align": "none"}


# --------------------------------------------------------------------------- helpers


class Client:
    def __init__(self, server):
        self.server = server
        self.base = server.url.rstrip("/")
        self.port = server.server_address[1]

    def request(self, method, path, body=None, headers=None):
        headers = dict(headers or {})
        if isinstance(body, (dict, list)):
            body = json.dumps(body).encode()
            headers.setdefault("Content-Type", "application/json")
        elif isinstance(body, str):
            body = body.encode()
        if body is None and method in ("POST", "PUT"):
            body = b""
        req = urllib.request.Request(self.base + path, data=body, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, r.headers, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.headers, e.read()

    def json(self, method, path, body=None, headers=None):
        status, h, data = self.request(method, path, body, headers)
        assert h["Content-Type"] == "application/json", (status, data[:200])
        return status, json.loads(data)

    def ok(self, method, path, body=None):
        status, doc = self.json(method, path, body)
        assert status == 200, doc
        return doc

    def raw(self, method, target, headers=(), body=b""):
        """A request sent as given (no URL normalisation): (status, headers, body)."""
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        try:
            conn.putrequest(method, target, skip_host=True, skip_accept_encoding=True)
            names = {k.lower() for k, _ in headers}
            if "host" not in names:
                conn.putheader("Host", f"127.0.0.1:{self.port}")
            for k, v in headers:
                conn.putheader(k, v)
            conn.endheaders(body or None)
            r = conn.getresponse()
            return r.status, r.headers, r.read()
        finally:
            conn.close()

    def state(self):
        return self.ok("GET", "/api/state")

    def upload(self, name, data):
        from urllib.parse import quote

        return self.json("POST", f"/api/shapes?name={quote(name)}", data)

    def sample(self, name):
        return self.ok("POST", "/api/shapes/sample", {"name": name, "resolution": RES})

    def wait_job(self, timeout=60):
        seen, start = [], time.monotonic()
        while time.monotonic() - start < timeout:
            job = self.ok("GET", "/api/job")
            seen.append(job)
            if job["state"] != "running":
                return job, seen
            time.sleep(0.05)
        raise AssertionError("the job did not finish")


def running(tmp, **kw):
    server = make_server(tmp, **kw)
    threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    return server


def stop(server):
    server.shutdown()
    server.server_close()


@pytest.fixture
def client(tmp_path):
    server = running(tmp_path / "data", static_dir=tmp_path / "static")
    yield Client(server)
    stop(server)


def decode_mesh_binary(data):
    assert data[:4] == b"MMB1"
    N, n, m = struct.unpack("<III", data[4:16])
    assert len(data) == 16 + 12 * N * n + 12 * m
    P = np.frombuffer(data, "<f4", N * n * 3, 16).reshape(N, n, 3)
    F = np.frombuffer(data, "<u4", m * 3, 16 + 12 * N * n).reshape(m, 3)
    return P, F


def error_of(status_doc):
    status, doc = status_doc
    assert set(doc) == {"error"} and "\n" not in doc["error"] and "Traceback" not in doc["error"]
    return status, doc["error"]


def stored_files(client):
    return sorted(p.name for p in (client.server.session.dir / "shapes").iterdir())


def triangles(V, F):
    """Triangles as rows of 9 numbers, each rotated to start at its smallest corner, the rows
    sorted: the same surface compares equal whatever the vertex order (STL welds by position)."""
    T = V[F]
    first = np.lexsort((T[..., 2], T[..., 1], T[..., 0]))[:, 0]
    m = np.arange(len(T))
    rows = np.stack([T[m, (first + k) % 3] for k in range(3)], axis=1).reshape(-1, 9)
    return rows[np.lexsort(rows.T[::-1])]


# --------------------------------------------------------------------------- static files


def test_static_files_only_from_inside_the_static_folder(tmp_path):
    static = tmp_path / "static"
    (static / "assets").mkdir(parents=True)
    (static / "index.html").write_text("<!doctype html><title>mm</title>")
    (static / "assets" / "app.js").write_text("console.log(1)")
    (tmp_path / "secret.txt").write_text("secret")
    (static / "link.txt").symlink_to(tmp_path / "secret.txt")
    server = running(tmp_path / "data", static_dir=static)
    c = Client(server)
    try:
        status, h, body = c.request("GET", "/")
        assert (status, body) == (200, b"<!doctype html><title>mm</title>")
        assert h["Content-Type"].startswith("text/html")
        status, h, body = c.request("GET", "/assets/app.js")
        assert (status, body) == (200, b"console.log(1)") and h["Content-Type"].startswith("text/javascript")
        for target in ["/../secret.txt", "/assets/../../secret.txt", "/%2e%2e/secret.txt", "/assets/%2E%2E/%2e%2e/secret.txt",
                       "/..%2fsecret.txt", "/..%5csecret.txt", "/assets\\..\\..\\secret.txt", "//" + str(tmp_path / "secret.txt"),
                       "/%2f" + str(tmp_path / "secret.txt").lstrip("/"), "/index.html%00.js"]:
            status, h, body = c.raw("GET", target)
            assert status in (400, 404), target
            assert b"secret" not in body and h["Content-Type"] == "application/json", target
            assert set(json.loads(body)) == {"error"}
        for target in ["/link.txt", "/assets/", "/assets", "/nothing.js", str(tmp_path / "secret.txt")]:
            status, h, body = c.raw("GET", target)
            assert status == 404 and b"secret" not in body, target
        assert c.raw("POST", "/index.html")[0] == 405
    finally:
        stop(server)


def test_root_answers_503_when_the_front_end_is_not_built(client):
    status, h, body = client.request("GET", "/")
    assert status == 503 and h["Content-Type"].startswith("text/plain")
    assert body.decode().strip() == "the front end is not built; run make"


# --------------------------------------------------------------------------- shapes


def test_state_of_an_empty_session(client):
    state = client.state()
    assert state["shapes"] == [] and state["ui"] == {} and state["compatible"] is None and state["job"] is None
    assert state["samples"] == list(multimorph.samples.SHAPES)
    assert {".obj", ".ply", ".off", ".stl", ".tri", ".wrl", ".glb"} <= set(state["formats"])
    assert state["max_upload"] == 200 * 2**20


def test_upload_a_real_mesh(client):
    data = SPOT.read_bytes()
    status, shape = client.upload("spot.obj", data)
    assert status == 200
    V, F = multimorph.read(SPOT)
    assert shape["name"] == "spot" and (shape["vertices"], shape["faces"]) == (len(V), len(F)) == (2930, 5856)
    assert shape["closed_genus0"] is True
    assert len(shape["id"]) == 32 and int(shape["id"], 16) >= 0
    assert stored_files(client) == [shape["id"] + ".obj"]
    assert (client.server.session.dir / "shapes" / f"{shape['id']}.obj").read_bytes() == data
    assert client.state()["shapes"] == [shape]
    status, h, body = client.request("GET", f"/api/shapes/{shape['id']}/mesh.bin")
    P, Fb = decode_mesh_binary(body)
    assert P.shape == (1, len(V), 3) and np.array_equal(P[0], V.astype("<f4")) and np.array_equal(Fb, F)


@pytest.mark.parametrize("path", BAD, ids=[p.name for p in BAD])
def test_bad_uploads_get_the_library_message_and_nothing_is_stored(client, path):
    V, F = multimorph.read(path)
    with pytest.raises(MultimorphError) as expected:
        multimorph.require_sphere_topology(V, F, path.name)
    status, message = error_of(client.upload(path.name, path.read_bytes()))
    assert status == 400
    assert message == str(expected.value) and message.startswith(f"{path.name}: ")
    if path.name == "stanford-bunny.obj":
        assert "223 boundary edges" in message
    assert stored_files(client) == [] and client.state()["shapes"] == []
    assert list((client.server.session.dir / "tmp").iterdir()) == []


def mesh_bytes(client, ext, name="cube"):
    path = client.server.session.dir / f"made{ext}"
    multimorph.write(path, *multimorph.samples.make(name, RES))
    data = path.read_bytes()
    path.unlink()
    return data


def test_odd_upload_names_never_become_paths(client):
    obj, ply = mesh_bytes(client, ".obj"), mesh_bytes(client, ".ply")
    sent = ["../../x.obj", "..\\..\\x.obj", "a\x00.obj", "ünï code.OBJ", "/etc/passwd.obj", "...obj.ply"]
    shapes = []
    for name in sent:
        status, shape = client.upload(name, ply if name.endswith(".ply") else obj)
        assert status == 200, shape
        shapes.append(shape)
    assert [s["name"] for s in shapes] == ["x", "x-2", "a", "ünï code", "passwd", "obj"]
    assert stored_files(client) == sorted(s["id"] + (".ply" if n.endswith(".ply") else ".obj") for n, s in zip(sent, shapes))
    data_dir = client.server.session.dir
    assert sorted(p.name for p in data_dir.iterdir()) == ["session.json", "shapes", "tmp"]
    assert sorted(p.name for p in data_dir.parent.iterdir()) == ["data"]


def test_unreadable_uploads(client):
    for name, body, start in [("model.exe", b"x", "model.exe: unknown mesh file extension '.exe'"),
                              ("noext", b"x", "noext: unknown mesh file extension '(none)'"),
                              ("empty.obj", b"", "empty.obj: the file is empty"),
                              ("junk.ply", b"not a mesh at all", "junk.ply: "),
                              ("junk.glb", b"glTF" + bytes(30), "junk.glb: ")]:
        status, message = error_of(client.upload(name, body))
        assert status == 400 and message.startswith(start), message
        assert str(client.server.session.dir) not in message
    # a glTF reads only files beside it: an upload is alone in a private folder
    gltf = json.loads(mesh_bytes(client, ".gltf"))
    for uri, what in [("data.bin", "buffer file 'data.bin' is missing"), ("../session.json", "points outside"),
                      (str(client.server.session.dir / "session.json"), "points outside")]:
        gltf["buffers"][0]["uri"] = uri
        status, message = error_of(client.upload("m.gltf", json.dumps(gltf).encode()))
        assert status == 400 and message.startswith("m.gltf: ") and what in message, message
        assert str(client.server.session.dir / "tmp") not in message
    status, message = error_of(client.json("POST", "/api/shapes", b"x"))
    assert status == 400 and "name" in message
    assert stored_files(client) == [] and list((client.server.session.dir / "tmp").iterdir()) == []


def test_samples_order_and_delete(client):
    shapes = [client.sample(n) for n in SAMPLES]
    for s, n in zip(shapes, SAMPLES):
        V, F = multimorph.samples.make(n, RES)
        assert (s["name"], s["vertices"], s["faces"]) == (n, len(V), len(F))
        P, Fb = decode_mesh_binary(client.request("GET", f"/api/shapes/{s['id']}/mesh.bin")[2])
        assert np.array_equal(P[0], V.astype("<f4")) and np.array_equal(Fb, F)
    assert client.sample("cube")["name"] == "cube-2"
    assert stored_files(client) == []  # samples are rebuilt, not stored
    ids = [s["id"] for s in client.state()["shapes"]]
    new = [ids[2], ids[0], ids[3], ids[1]]
    assert client.ok("PUT", "/api/order", {"ids": new}) == {"ok": True}
    assert [s["id"] for s in client.state()["shapes"]] == new
    for bad in [new[:3], new + [new[0]], new[:3] + [new[0]], new[:3] + ["f" * 32], "abc", None]:
        status, message = error_of(client.json("PUT", "/api/order", {"ids": bad}))
        assert status == 400 and "permutation" in message
    assert [s["id"] for s in client.state()["shapes"]] == new
    assert client.ok("DELETE", f"/api/shapes/{new[1]}") == {"ok": True}
    assert [s["id"] for s in client.state()["shapes"]] == [new[0], new[2], new[3]]
    for path in [f"/api/shapes/{new[1]}", "/api/shapes/" + "0" * 32, "/api/shapes/..%2f..%2fsession.json"]:
        assert error_of(client.json("DELETE", path))[0] == 404
    assert error_of(client.json("GET", f"/api/shapes/{new[1]}/mesh.bin"))[0] == 404
    status, message = error_of(client.json("POST", "/api/shapes/sample", {"name": "teapot"}))
    assert status == 400 and "unknown sample" in message
    status, message = error_of(client.json("POST", "/api/shapes/sample", {"name": "cube", "resolution": 2}))
    assert status == 400 and "resolution" in message


def test_ui_is_stored_verbatim(client):
    ui = {"screen": "view", "weights": [0.2, 0.3, 0.5], "nested": {"ü": [None, True, "x"]}}
    assert client.ok("PUT", "/api/ui", ui) == {"ok": True}
    assert client.state()["ui"] == ui
    status, message = error_of(client.json("PUT", "/api/ui", {"blob": "x" * 2**20}))
    assert (status, message) == (413, f"ui: {2**20 + 12} bytes is over the {2**20}-byte limit of this request")
    assert error_of(client.json("PUT", "/api/ui", [1, 2]))[0] == 400
    assert client.state()["ui"] == ui


# --------------------------------------------------------------------------- hostile requests


def test_hostile_requests(client):
    c = client
    # a huge upload is refused from its Content-Length, before any byte is read
    status, h, body = c.raw("POST", "/api/shapes?name=upload.obj", [("Content-Length", str(300 * 2**20))])
    assert status == 413
    assert json.loads(body) == {
        "error": "upload.obj: 300 MB is over the 200 MB upload limit; start the server with --max-upload-mb"
    }
    status, h, body = c.raw("PUT", "/api/ui", [("Content-Length", str(2**40))])
    assert status == 413
    status, h, body = c.raw("POST", "/api/shapes?name=a.obj", [("Transfer-Encoding", "chunked")], b"0\r\n\r\n")
    assert status == 411
    status, h, body = c.raw("PUT", "/api/ui", [("Content-Length", "-5")])
    assert status == 400
    for body in [b"{", b"\xff\xfe", b'{"a": NaN}', b"[" * 100000, b"null", b'"text"']:
        status, message = error_of(c.json("PUT", "/api/ui", body))
        assert status == 400, body[:10]
    for method, path, code in [("GET", "/api/nothing", 404), ("GET", "/api", 404), ("DELETE", "/api/state", 405),
                               ("POST", "/api/job", 405), ("GET", "/api/shapes/sample", 405)]:
        assert error_of(c.json(method, path))[0] == code, (method, path)
    status, h, body = c.raw("PATCH", "/api/state")
    assert status == 501 and set(json.loads(body)) == {"error"}
    status, h, body = c.raw("GET", "/api/state", [("Host", "evil.example:80")])
    assert status == 403 and "evil.example" in json.loads(body)["error"]
    status, h, body = c.raw("PUT", "/api/ui", [("Origin", "http://evil.example"), ("Content-Length", "2")], b"{}")
    assert status == 403
    status, h, body = c.raw("PUT", "/api/ui", [("Origin", f"http://127.0.0.1:{c.port}"), ("Content-Length", "2")], b"{}")
    assert status == 200
    status, h, body = c.raw("GET", "/" + "a" * 70000)
    assert status in (400, 414) and set(json.loads(body)) == {"error"}
    # no compatible set yet
    for method, path, body in [("GET", "/api/compatible.bin", None),
                               ("POST", "/api/blend", {"weights": [1], "method": "relative"}),
                               ("POST", "/api/export", {"keys": None, "method": "relative"})]:
        status, message = error_of(c.json(method, path, body))
        assert status == 409 and "no compatible set" in message
    c.sample("cube")
    status, message = error_of(c.json("POST", "/api/correspond", CORRESPOND))
    assert status == 400 and "two shapes" in message
    assert error_of(c.json("GET", "/api/video.mp4"))[0] == 404
    # the server still answers
    assert len(c.state()["shapes"]) == 1


def test_an_odd_max_upload(tmp_path):
    server = running(tmp_path / "data", max_upload=1000)
    try:
        c = Client(server)
        status, message = error_of(c.upload("spot.obj", SPOT.read_bytes()))
        assert status == 413 and message.startswith("spot.obj: ") and "upload limit" in message
        assert c.state()["max_upload"] == 1000 and c.state()["shapes"] == []
    finally:
        stop(server)


def test_internal_errors_are_logged_as_one_line_and_answered_without_traceback(client, capsys, monkeypatch):
    def broken():
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(client.server.session, "state", broken)
    status, message = error_of(client.json("GET", "/api/state"))
    assert (status, message) == (500, "internal error (RuntimeError); see the server log")
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "boom second line" in err and "Traceback" not in err


def test_a_failing_correspondence_job_reports_the_library_message(client):
    from multimorph.correspond.grids import parse_grid

    with pytest.raises(MultimorphError) as expected:
        parse_grid("ico:x", [])
    for n in SAMPLES[:2]:
        client.sample(n)
    status, job = client.json("POST", "/api/correspond", dict(CORRESPOND, grid="ico:x"))
    assert status == 202
    job, _ = client.wait_job()
    assert job["state"] == "failed" and job["error"] == str(expected.value)
    assert client.state()["compatible"] is None
    for body, what in [(dict(CORRESPOND, correspondence="magic"), "correspondence 'magic'"),
                       (dict(CORRESPOND, max_error=-1), "max_error"), (dict(CORRESPOND, align="sideways"), "align"),
                       (dict(CORRESPOND, grid=str(SPOT)), "reads no grid files"), (dict(CORRESPOND, grid=7), "grid '7'"),
                       (dict(CORRESPOND, features=200), "crease angle 200"), (dict(CORRESPOND, features="60"), "crease angle")]:
        status, message = error_of(client.json("POST", "/api/correspond", body))
        assert status == 400 and what in message


# --------------------------------------------------------------------------- correspondence and after


@pytest.fixture(scope="module")
def corresponded(tmp_path_factory):
    """Three samples made compatible, then the server restarted on the same folder:
    (client of the restarted server, what the first server said)."""
    data = tmp_path_factory.mktemp("session")
    first = running(data)
    c = Client(first)
    ids = [c.sample(n)["id"] for n in SAMPLES]
    ui = {"method": "relative", "weights": [0.2, 0.3, 0.5], "keys": [[0, [1, 0, 0]], [1, [0, 1, 0]]]}
    c.ok("PUT", "/api/ui", ui)
    status, job = c.json("POST", "/api/correspond", CORRESPOND)
    assert status == 202 and job["kind"] == "correspond" and job["state"] == "running"
    busy = c.json("POST", "/api/correspond", CORRESPOND)
    job, seen = c.wait_job()
    assert job["state"] == "done", job
    before = {"state": c.state(), "bin": c.request("GET", "/api/compatible.bin")[2], "busy": busy, "seen": seen,
              "ids": ids, "ui": ui}
    stop(first)
    second = running(data)
    yield Client(second), before
    stop(second)


def test_correspondence_job_and_report(corresponded):
    c, before = corresponded
    status, message = error_of(before["busy"])
    assert status == 409 and "running" in message
    fractions = [j["fraction"] for j in before["seen"]]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and all(0 <= f <= 1 for f in fractions)
    assert before["seen"][-1] == {"kind": "correspond", "state": "done", "stage": "done", "fraction": 1.0,
                                  "error": None, "result": None}
    comp = before["state"]["compatible"]
    ms = load_morphset(c.server.session.dir / "compatible")
    assert comp["shape_ids"] == before["ids"] and comp["names"] == ms.names == list(SAMPLES)
    assert (comp["vertices"], comp["faces"]) == (642, 1280) == (ms.P.shape[1], len(ms.F))  # ico:3
    assert comp["settings"] == CORRESPOND and comp["stale"] is False
    report = json.loads((c.server.session.dir / "compatible" / "report.json").read_text())
    assert comp["rows"] == [{"name": s["name"], "vertices": s["input_vertices"], "error": s["hausdorff"]}
                            for s in report["shapes"]]
    assert [r["vertices"] for r in comp["rows"]] == [len(multimorph.samples.make(n, RES)[0]) for n in SAMPLES]
    assert all(0 < r["error"] < 0.2 for r in comp["rows"])


def test_restart_keeps_the_session(corresponded):
    c, before = corresponded
    state = c.state()
    assert state["job"] is None  # no job since this start
    assert {k: v for k, v in state.items() if k != "job"} == {k: v for k, v in before["state"].items() if k != "job"}
    assert state["ui"] == before["ui"]
    assert c.request("GET", "/api/compatible.bin")[2] == before["bin"]


def test_compatible_bin_is_the_saved_set(corresponded):
    c, _ = corresponded
    ms = load_morphset(c.server.session.dir / "compatible")
    status, h, body = c.request("GET", "/api/compatible.bin")
    assert status == 200 and h["Content-Type"] == "application/octet-stream"
    P, F = decode_mesh_binary(body)
    assert np.array_equal(P, ms.P.astype("<f4")) and np.array_equal(F, ms.F)


WEIGHTS = [0.2, 0.3, 0.5]


@pytest.mark.parametrize("method", ["relative", "weighted", "average", "rigid"])
@pytest.mark.parametrize("use_base", [False, True])
def test_blend_positions_match_the_library(corresponded, method, use_base):
    c, _ = corresponded
    ms = load_morphset(c.server.session.dir / "compatible")
    for w in (WEIGHTS, [0.0, 1.5, -0.25]):
        status, h, body = c.request("POST", "/api/blend", {"weights": w, "method": method, "use_base_weight": use_base,
                                                          "format": "positions"})
        assert status == 200 and h["Content-Type"] == "application/octet-stream"
        V = np.frombuffer(body, "<f4").reshape(-1, 3)
        expected = blend(ms, weights=w, method=method, use_base_weight=use_base)
        if method == "rigid":
            assert np.allclose(V, expected, atol=1e-5)
        else:
            assert np.array_equal(V, expected.astype("<f4"))


def test_blend_errors(corresponded):
    c, _ = corresponded
    for body, what in [({"weights": [1, 0], "method": "relative"}, "2 given for 3 shapes"),
                       ({"weights": [0, 0, 0], "method": "weighted"}, "sum to 0"),
                       ({"weights": [1, 0, "x"], "method": "relative"}, "not a number"),
                       ({"weights": [1, 0, 0], "method": "magic"}, "unknown"),
                       ({"weights": [1, 0, 0], "format": "exe"}, "format 'exe'")]:
        status, message = error_of(c.json("POST", "/api/blend", body))
        assert status == 400 and what in message, message


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "stl", "tri", "wrl", "glb"])
def test_blend_files_read_back(corresponded, fmt, tmp_path):
    c, _ = corresponded
    ms = load_morphset(c.server.session.dir / "compatible")
    status, h, body = c.request("POST", "/api/blend", {"weights": WEIGHTS, "method": "relative", "format": fmt})
    assert status == 200
    assert h["Content-Disposition"] == f'attachment; filename="blend.{fmt}"'
    path = tmp_path / f"blend.{fmt}"
    path.write_bytes(body)
    V, F = multimorph.read(path)
    expected = blend(ms, weights=WEIGHTS)
    if fmt == "stl":  # one float32 triangle soup: welded back by position
        assert np.allclose(triangles(V, F), triangles(expected.astype(np.float32).astype(float), ms.F), atol=0)
    elif fmt == "glb":  # float32 positions, vertices split where the crease normals differ
        assert F.shape == ms.F.shape and np.array_equal(V[F], expected.astype(np.float32)[ms.F])
    elif fmt == "ply":  # one normal per vertex: vertices split where the crease normals differ
        assert F.shape == ms.F.shape and np.allclose(V[F], expected[ms.F], rtol=0, atol=1e-12)
    else:
        assert np.array_equal(F, ms.F) and np.allclose(V, expected, rtol=0, atol=1e-12)


def test_keys_round_trip_and_checks(corresponded, tmp_path):
    c, _ = corresponded
    keys = {"interpolation": "smooth", "times": [0.0, 0.5, 1.25], "weights": [[1, 0, 0], [0.1, 0.7, 0.2], [0, 0, 1]]}
    status, h, xml = c.request("POST", "/api/keys/xml", keys)
    assert status == 200 and h["Content-Disposition"] == 'attachment; filename="keys.xml"'
    (tmp_path / "k.xml").write_bytes(xml)
    loaded = load_keyframes(tmp_path / "k.xml", objects=3)
    assert loaded == Keyframes(keys["times"], keys["weights"], "smooth", SAMPLES)
    parsed = c.ok("POST", "/api/keys/parse", xml.decode())
    assert {k: parsed[k] for k in ("interpolation", "times", "weights")} == {
        "interpolation": "smooth", "times": keys["times"], "weights": [[float(x) for x in r] for r in keys["weights"]]}
    save_keyframes(tmp_path / "two.xml", Keyframes([0.0, 1.0], [[1, 0], [0, 1]]))
    status, message = error_of(c.json("POST", "/api/keys/parse", (tmp_path / "two.xml").read_bytes()))
    assert status == 400 and message.startswith("keys.xml: ") and "2 objects" in message and "3 shapes" in message
    status, message = error_of(c.json("POST", "/api/keys/parse", "<not-keys/>"))
    assert status == 400 and message.startswith("keys.xml: ") and str(c.server.session.dir) not in message
    status, message = error_of(c.json("POST", "/api/keys/parse", '<!DOCTYPE x [<!ENTITY a "b">]><x>&a;</x>'))
    assert status == 400 and "DTD" in message
    dup = dict(keys, times=[0.0, 0.5, 0.5])
    status, message = error_of(c.json("POST", "/api/keys/xml", dup))
    assert status == 400 and "two keys at time 0.5 s" in message
    status, message = error_of(c.json("POST", "/api/keys/xml", dict(keys, weights=[[1, 0, 0], [0, 1], [0, 0, 1]])))
    assert status == 400


def test_export_glb(corresponded, tmp_path):
    c, _ = corresponded
    keys = {"interpolation": "linear", "times": [0.0, 1.0], "weights": [[1, 0, 0], [0, 0.5, 0.5]]}
    for body in [{"keys": None, "method": "relative"}, {"keys": keys, "method": "relative", "use_base_weight": False}]:
        status, h, glb = c.request("POST", "/api/export", body)
        assert status == 200 and h["Content-Disposition"] == 'attachment; filename="multimorph.glb"'
        magic, version, length = struct.unpack("<4sII", glb[:12])
        assert (magic, version, length) == (b"glTF", 2, len(glb))
        chunk, kind = struct.unpack("<I4s", glb[12:20])
        doc = json.loads(glb[20:20 + chunk])
        assert kind == b"JSON" and len(doc["meshes"][0]["primitives"][0]["targets"]) == 2
        assert ("animations" in doc) == (body["keys"] is not None)
    status, message = error_of(c.json("POST", "/api/export", {"keys": dict(keys, times=[0.0], weights=[[1, 0, 0]])}))
    assert status == 400 and "at least two keys" in message


def test_video_job(corresponded):
    c, _ = corresponded
    keys = {"interpolation": "linear", "times": [0.0, 0.2], "weights": [[1, 0, 0], [0, 1, 0]]}
    status, message = error_of(c.json("POST", "/api/video", {"keys": dict(keys, weights=[[1, 0], [0, 1]])}))
    assert status == 400 and "2 weights per key but 3 shapes" in message
    status, job = c.json("POST", "/api/video", {"keys": keys, "method": "relative", "fps": 10, "size": "64x48"})
    assert status == 202 and job["kind"] == "video"
    job, _ = c.wait_job()
    assert job["state"] == "done" and job["result"] == "/api/video.mp4", job
    status, h, mp4 = c.request("GET", job["result"])
    assert status == 200 and h["Content-Type"] == "video/mp4" and mp4[4:8] == b"ftyp"


def test_stale_after_the_shapes_change(corresponded):
    c, before = corresponded
    ids = before["ids"]
    c.ok("PUT", "/api/order", {"ids": ids[::-1]})
    assert c.state()["compatible"]["stale"] is True
    c.ok("PUT", "/api/order", {"ids": ids})
    assert c.state()["compatible"]["stale"] is False


def test_a_damaged_session_folder_starts_with_what_is_left(tmp_path, capsys):
    data = tmp_path / "data"
    server = running(data)
    c = Client(server)
    spot = c.upload("spot.obj", SPOT.read_bytes())[1]
    cube = c.sample("cube")
    stop(server)
    (data / "shapes" / f"{spot['id']}.obj").unlink()
    (data / "tmp" / "left-over.obj").write_text("x")
    server = running(data)
    try:
        assert Client(server).state()["shapes"] == [cube]
        assert list((data / "tmp").iterdir()) == []
    finally:
        stop(server)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the file of 'spot' is missing" in err
    (data / "session.json").write_text("{not json")
    server = running(data)
    try:
        assert Client(server).state()["shapes"] == []
    finally:
        stop(server)
    assert [p.read_text() for p in data.glob("session.json.bad-*")] == ["{not json"]
    assert capsys.readouterr().err.count("\n") == 1


def test_merge_through_the_server(client):
    for n in SAMPLES[:2]:
        client.sample(n)
    status, job = client.json("POST", "/api/correspond", dict(CORRESPOND, correspondence="merge"))
    assert status == 202
    job, seen = client.wait_job()
    assert job["state"] == "done", job
    assert [j["fraction"] for j in seen] == sorted(j["fraction"] for j in seen)
    assert all(j["fraction"] < 1 for j in seen if j["state"] == "running")
    comp = client.state()["compatible"]
    ms = load_morphset(client.server.session.dir / "compatible")
    assert comp["settings"]["correspondence"] == "merge" and comp["names"] == ms.names == list(SAMPLES[:2])
    assert (comp["vertices"], comp["faces"]) == (ms.P.shape[1], len(ms.F))
    # an exact supermesh holds every input vertex
    assert [r["vertices"] for r in comp["rows"]] == [len(multimorph.samples.make(n, RES)[0]) for n in SAMPLES[:2]]
    assert all(r["error"] < 1e-9 for r in comp["rows"])


def test_correspondence_in_worker_processes_forked_from_the_job_thread(client, monkeypatch):
    """Large inputs embed (and align and measure) in forked worker processes; the server forks them
    from its job thread. Forced here on small samples: the set equals the one made in-process."""
    import importlib

    from multimorph.correspond import align, compatible, parallel
    from multimorph.correspond.compatible import make_compatible

    remesh = importlib.import_module("multimorph.correspond.remesh")  # the package exports the function

    for n in SAMPLES:
        client.sample(n)
    for module in (compatible, align):
        monkeypatch.setattr(module, "PARALLEL_MIN_VERTICES", 0)
    monkeypatch.setattr(remesh, "PARALLEL_MIN_POINTS", 0)
    monkeypatch.setattr(parallel, "WORKERS", 2)
    forks = []
    real = parallel.parallel_map
    for module in (compatible, align, remesh):
        monkeypatch.setattr(module, "parallel_map",
                            lambda *a, **k: forks.append(threading.current_thread()) or real(*a, **k))
    status, _ = client.json("POST", "/api/correspond", CORRESPOND)
    assert status == 202
    job, _ = client.wait_job()
    assert job["state"] == "done", job
    assert forks and all(t is not threading.main_thread() for t in forks)
    served = load_morphset(client.server.session.dir / "compatible")
    meshes = [multimorph.samples.make(n, RES) for n in SAMPLES]
    settings = {k: v for k, v in CORRESPOND.items() if k != "correspondence" and v is not None}
    local, _ = make_compatible(meshes, list(SAMPLES), workers=1, **settings)
    np.testing.assert_array_equal(served.F, local.F)
    np.testing.assert_allclose(served.P, local.P, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- project files


def test_project_export_and_import(client, tmp_path):
    spot = client.upload("spot.obj", SPOT.read_bytes())[1]
    client.sample("cube")
    client.ok("PUT", "/api/ui", {"screen": "objects", "n": 2})
    status, h, data = client.request("GET", "/api/project")
    assert status == 200 and h["Content-Disposition"] == 'attachment; filename="multimorph-project.json"'
    doc = json.loads(data)
    assert doc["multimorph_project"] == 1 and doc["ui"] == {"screen": "objects", "n": 2}
    assert doc["shapes"][0]["name"] == "spot" and base64.b64decode(doc["shapes"][0]["data"]) == SPOT.read_bytes()
    assert doc["shapes"][1] == {"name": "cube", "sample": "cube", "resolution": RES}
    old = client.state()
    fresh = running(tmp_path / "fresh")
    try:
        f = Client(fresh)
        f.sample("sphere")  # replaced by the import
        state = f.ok("POST", "/api/project", doc)
        assert state == f.state()
        strip = lambda shapes: [{k: v for k, v in s.items() if k != "id"} for s in shapes]  # noqa: E731
        assert strip(state["shapes"]) == strip(old["shapes"]) and state["ui"] == old["ui"]
        assert state["compatible"] is None
        for a, b in zip(old["shapes"], state["shapes"]):
            assert f.request("GET", f"/api/shapes/{b['id']}/mesh.bin")[2] == \
                client.request("GET", f"/api/shapes/{a['id']}/mesh.bin")[2]
        # a bad project changes nothing
        for bad, what in [(dict(doc, multimorph_project=2), "not a multimorph project"),
                          (dict(doc, shapes=[dict(doc["shapes"][0], data="@@@")]), "not base64"),
                          (dict(doc, shapes=[{"name": "cow", "ext": ".obj",
                                              "data": base64.b64encode(COW.read_bytes()).decode()}]), "cow.obj: "),
                          (dict(doc, shapes=[{"name": "x", "sample": "teapot"}]), "unknown sample")]:
            status, message = error_of(f.json("POST", "/api/project", bad))
            assert status == 400 and what in message, message
        assert f.state() == state
        assert sorted(p.name for p in (fresh.session.dir / "shapes").iterdir()) == [state["shapes"][0]["id"] + ".obj"]
    finally:
        stop(fresh)
    assert spot["id"] not in [s["id"] for s in state["shapes"]]


# --------------------------------------------------------------------------- the command


def test_serve_command(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "multimorph.cli", "serve", "--port", "0", "--data-dir", str(tmp_path / "d")]
    proc = subprocess.Popen(cmd + [str(SPOT)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("multimorph: serving http://127.0.0.1:") and line.endswith("/ (Ctrl+C stops)\n")
        url = line.split()[2]
        with urllib.request.urlopen(url + "api/state", timeout=30) as r:
            state = json.loads(r.read())
        assert [s["name"] for s in state["shapes"]] == ["spot"]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
        assert proc.stdout.readline().startswith("multimorph: serving http://127.0.0.1:")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0 and proc.stderr.read() == ""
    finally:
        proc.kill()
        proc.wait()
    bad = subprocess.run(cmd + [str(SPOT), str(COW)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.startswith(f"multimorph: error: {COW}: ") and bad.stderr.count("\n") == 1
    # all or nothing: spot from the first run only
    assert [s["name"] for s in json.loads((tmp_path / "d" / "session.json").read_text())["shapes"]] == ["spot"]
    # a port out of range was an OverflowError's traceback from bind()
    for port in ("99999", "-1"):
        bad = subprocess.run(cmd[:4] + ["--port", port] + cmd[6:], capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and bad.stderr == f"multimorph: error: port {port}: give 0 to 65535 (0 picks a free one)\n"
