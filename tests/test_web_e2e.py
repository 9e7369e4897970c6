"""End-to-end tests of the web app in real headless Chromium (Debian's /usr/bin/chromium, driven by
Playwright; `make test` installs both and builds the front end): the real server
(multimorph.server.make_server) in a thread on a temporary data folder, the built page, clicks and
keys as a person would give them. Expected values come from the library (wachspress,
interpolation, keyframe files, mesh checks), never from the page itself.

One session is built once per module (three samples made compatible on a small grid); each test
opens a fresh page on it, which also exercises restoring the session from the server."""

from __future__ import annotations

import io
import json
import struct
import threading
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from scipy.spatial import cKDTree
from playwright.sync_api import Page, expect, sync_playwright

import multimorph
from multimorph.animate import Keyframes, load_keyframes
from multimorph.blend.weights import TETRAHEDRON, polygon_corners, snap_to_polygon, tetrahedron_coordinates, wachspress
from multimorph.correspond.features import check_angle
from multimorph.server import make_server

from conftest import BAD, MESHES

CHROMIUM = "/usr/bin/chromium"
# as root in a sandboxless container, with the machine's closed network: no background traffic
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",  # WebGL on the CPU (SwiftShader) with --disable-gpu
]
SAMPLES = ["cube", "sphere", "cylinder"]
GRID = "ico:3"


class App:
    """The server under test; `restart()` starts a new one on the same data folder."""

    def __init__(self, data_dir: Path, **options):
        self.data_dir = data_dir
        self.options = options
        self.server = None
        self.start()

    def start(self):
        self.server = make_server(self.data_dir, **self.options)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def stop(self):
        self.server.shutdown()
        self.server.server_close()

    def restart(self):
        self.stop()
        self.start()

    @property
    def url(self) -> str:
        return self.server.url


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    a = App(tmp_path_factory.mktemp("web-session"))
    yield a
    a.stop()


@pytest.fixture(scope="module")
def browser():
    assert Path(CHROMIUM).exists(), "Debian's chromium is needed: make test installs it"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Opened:
    """A page with what it asked the network for and what it logged as errors."""

    def __init__(self, page: Page):
        self.page = page
        self.requests: list[str] = []
        self.errors: list[str] = []
        page.on("request", lambda r: self.requests.append(r.url))
        page.on("pageerror", lambda e: self.errors.append(str(e)))
        # refused requests (a bad upload's 400) are logged by the browser itself: not page errors
        page.on("console", lambda m: m.type == "error" and not m.text.startswith("Failed to load resource")
                and self.errors.append(m.text))


def open_page(browser, app) -> Opened:
    ctx = browser.new_context(viewport={"width": 1280, "height": 860}, accept_downloads=True)
    o = Opened(ctx.new_page())
    o.page.goto(app.url)
    o.page.wait_for_selector("body[data-ready=true]")
    return o


@pytest.fixture
def page(browser, app):
    o = open_page(browser, app)
    yield o.page
    assert o.errors == [], o.errors
    o.page.context.close()


def wait_saved(page: Page):
    expect(page.locator("#save-status")).to_have_text("saved", timeout=5000)


def canvas_image(page: Page) -> np.ndarray:
    """The 3D view as pixels, after the page has drawn a frame with its latest state."""
    # the view draws in animation frames: after two, the latest change is on the canvas
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    return iio.imread(page.locator("#view").screenshot())[..., :3].astype(int)


def changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    return int((np.abs(a - b).sum(axis=2) > 30).sum())


def shown_weights(page: Page) -> tuple[np.ndarray, list[str]]:
    """The weights the page shows: full precision (data-weight) and as text."""
    spans = page.locator("#weights-readout .weight")
    exact = np.array([float(spans.nth(i).get_attribute("data-weight")) for i in range(spans.count())])
    return exact, spans.all_inner_texts()


def shown_point(page: Page) -> np.ndarray:
    r = page.locator("#point-readout")
    return np.array([float(r.get_attribute("data-x")), float(r.get_attribute("data-y"))])


def click_polygon(page: Page, x: float, y: float):
    """Click the N-gon picker at polygon point (x, y) (library coordinates, y up)."""
    cx, cy = page.evaluate(
        """([x, y]) => { const s = document.querySelector('#picker-host svg.ngon');
             const p = new DOMPoint(x, -y).matrixTransform(s.getScreenCTM()); return [p.x, p.y]; }""",
        [x, y],
    )
    page.mouse.click(cx, cy)


def goto_blend(page: Page):
    page.get_by_role("button", name="2 · Blend").click()
    expect(page.locator("#blend-screen")).to_be_visible()


def set_method(page: Page, method: str, use_base_weight: bool = False):
    page.get_by_label("blend method").select_option(method)
    box = page.get_by_label("use base weight")
    if box.is_enabled() and box.is_checked() != use_base_weight:
        box.click()


def set_mode(page: Page, mode: str):
    page.get_by_role("button", name="1 · Objects").click()
    page.get_by_label(mode, exact=True).check()
    goto_blend(page)


def key_rows(page: Page) -> list[str]:
    return page.locator("#key-table tbody tr").all_inner_texts()


def download(page: Page, button: str, path: Path, suggested: str | None = None) -> Path:
    """Click the button `button`, check the download's suggested file name (if given), save it at
    path and return path."""
    with page.expect_download() as d:
        page.get_by_role("button", name=button).click()
    if suggested is not None:
        assert d.value.suggested_filename == suggested
    d.value.save_as(path)
    return path


def clear_keys(page: Page):
    rows = page.locator("#key-table tbody tr")
    if rows.count():
        for i in range(rows.count()):
            rows.nth(i).locator("input[type=checkbox]").check()
        page.get_by_role("button", name="remove selected keys").click()
    expect(rows).to_have_count(0)


@pytest.fixture(scope="module")
def three_shapes(browser, app):
    """Three samples added and made compatible through the page (objects screen)."""
    o = open_page(browser, app)
    page = o.page
    for i, name in enumerate(SAMPLES):
        page.get_by_label("sample", exact=True).select_option(name)
        page.get_by_role("button", name="add sample").click()
        expect(page.locator("#shape-list li")).to_have_count(i + 1)
    page.get_by_label("grid").fill(GRID)
    page.get_by_label("grid").press("Tab")
    page.get_by_role("button", name="run correspondence").click()
    expect(page.locator("#compat-table")).to_be_visible(timeout=120_000)
    expect(page.locator("#progress-text")).to_have_text("done")
    assert o.errors == [], o.errors
    # only the page's own server was asked for anything: no CDN, no fonts
    assert o.requests and all(u.startswith(app.url) for u in o.requests), [u for u in o.requests if not u.startswith(app.url)]
    page.context.close()
    return app


# ------------------------------------------------------------------ objects screen


def test_correspondence_table_lists_each_shape(three_shapes, page):
    state = page.request.get(three_shapes.url + "api/state").json()
    c = state["compatible"]
    assert c["names"] == SAMPLES and not c["stale"]
    rows = page.locator("#compat-table tbody tr")
    expect(rows).to_have_count(3)
    for i, (shape, row) in enumerate(zip(state["shapes"], c["rows"])):
        cells = rows.nth(i).locator("td").all_inner_texts()
        assert cells[0] == shape["name"] == SAMPLES[i]
        assert cells[1] == f"{shape['vertices']:,}"
        assert cells[2] == f"{c['vertices']:,}"
        assert cells[3] == (f"{100 * row['error']:.2f} %" if row["error"] is not None else "—")
    assert page.locator("#shape-list li").first.inner_text().startswith("cube (base)")


def test_show_original_draws_an_overlay(three_shapes, page):
    goto_blend(page)
    before = canvas_image(page)
    page.get_by_role("button", name="1 · Objects").click()
    box = page.get_by_label("show original of cylinder")
    box.check()
    page.wait_for_function("window.multimorph.viewer.overlay !== null")
    img = canvas_image(page)
    # drawn in orange: many pixels with red well above blue that the blend (blue-grey) never has
    orange = lambda im: int(((im[..., 0] - im[..., 2]) > 80).sum())
    assert orange(before) == 0 and orange(img) > 200
    box.uncheck()
    page.wait_for_function("window.multimorph.viewer.overlay === null")
    assert orange(canvas_image(page)) == 0


def test_bad_upload_shows_the_library_error(three_shapes, page):
    bad = next(p for p in BAD if p.name == "bob_tri.obj")
    V, F = multimorph.read(bad)
    with pytest.raises(multimorph.MultimorphError) as err:
        multimorph.require_sphere_topology(V, F, bad.name)
    page.locator("#file-input").set_input_files(str(bad))
    expect(page.locator("#shape-error")).to_have_text(str(err.value), timeout=30_000)
    expect(page.locator("#shape-list li")).to_have_count(3)


def test_drop_a_file_reorder_and_remove(three_shapes, page):
    spot = MESHES / "genus0" / "spot.obj"
    V, F = multimorph.read(spot)
    page.evaluate("""async ([name, data]) => {
        const dt = new DataTransfer();
        dt.items.add(new File([data], name));
        const zone = document.getElementById('drop-zone');
        for (const type of ['dragover', 'drop'])
            zone.dispatchEvent(new DragEvent(type, {dataTransfer: dt, bubbles: true, cancelable: true}));
    }""", [spot.name, spot.read_text()])
    expect(page.locator("#shape-list li")).to_have_count(4, timeout=30_000)
    expect(page.locator("#shape-list li").nth(3)).to_contain_text(f"spot{len(V):,} vertices, {len(F):,} faces")
    expect(page.locator("#stale-note")).to_be_visible()
    page.get_by_role("button", name="move spot up").click()
    expect(page.locator("#shape-list li").nth(2)).to_contain_text("spot")
    names = lambda: [s["name"] for s in page.request.get(three_shapes.url + "api/state").json()["shapes"]]
    assert names() == ["cube", "sphere", "spot", "cylinder"]
    page.get_by_role("button", name="remove spot").click()
    expect(page.locator("#shape-list li")).to_have_count(3)
    assert names() == SAMPLES
    expect(page.locator("#stale-note")).to_be_hidden()


def test_upload_limit(browser, tmp_path):
    """Too large a file gets the server's 413 message in the page (checked before sending it)."""
    big = next(p for p in BAD if p.name == "stanford-bunny.obj")
    app = App(tmp_path, max_upload=2**20)
    try:
        o = open_page(browser, app)
        o.page.locator("#file-input").set_input_files(str(big))
        size = big.stat().st_size
        expect(o.page.locator("#shape-error")).to_have_text(
            f"{big.name}: {size / 2**20:.4g} MB is over the 1 MB upload limit; start the server with --max-upload-mb")
        # the server says the same to a client that sends it anyway
        r = o.page.request.post(app.url + "api/shapes?name=" + big.name, data=big.read_bytes())
        assert r.status == 413 and r.json()["error"] == o.page.locator("#shape-error").inner_text()
        assert o.errors == []
        o.page.context.close()
    finally:
        app.stop()


def test_weights_mode_rules_are_explained(three_shapes, page):
    page.get_by_label("tetrahedron", exact=True).check()
    expect(page.locator("#mode-rules")).to_contain_text("The tetrahedron needs exactly 4 shapes; there are 3.")
    goto_blend(page)
    # the count rule fails: sliders stand in
    expect(page.get_by_role("slider", name="weight of sphere")).to_be_visible()
    set_mode(page, "N-gon")
    expect(page.locator("#picker-host svg.ngon")).to_be_visible()


# ------------------------------------------------------------------ weights


def test_ngon_clicks_show_the_library_weights(three_shapes, page):
    set_mode(page, "N-gon")
    set_method(page, "relative")
    labels = page.locator("#picker-host .ngon-label").all_text_contents()
    assert labels == SAMPLES
    images = [canvas_image(page)]
    # one point inside, one outside the triangle (moved to its edge, as the library does)
    for target in [(0.12, 0.2), (0.9, 0.6)]:
        click_polygon(page, *target)
        p = shown_point(page)
        expected_point, moved = snap_to_polygon(np.array(target), 3)
        assert np.abs(p - expected_point).max() < 0.03, (p, expected_point)
        exact, text = shown_weights(page)
        w = wachspress(p, 3)
        assert np.abs(exact - w).max() < 1e-12, (exact, w)
        assert text == [f"{100 * x:.1f} %" for x in w]
        assert abs(exact.sum() - 1) < 1e-12
        images.append(canvas_image(page))
    assert moved  # the second point was outside
    assert changed_pixels(images[0], images[1]) > 500
    assert changed_pixels(images[1], images[2]) > 500


def test_page_weights_are_the_library_weights(three_shapes, page):
    """The page's port of wachspress and snap_to_polygon against the library on random points
    inside, outside, on edges and at corners of N-gons, N = 3..9."""
    rng = np.random.default_rng(8)
    cases = []
    for N in range(3, 10):
        C = polygon_corners(N)
        j = rng.integers(0, N, 40)
        t = rng.random(40)
        on_edges = C[j] + t[:, None] * (C[(j + 1) % N] - C[j])
        X = np.concatenate([rng.uniform(-1.3, 1.3, (200, 2)), on_edges, C, C * (1 + 1e-13), [[0.0, 0.0]]])
        cases.append((N, X))
    got = page.evaluate("""(cases) => cases.map(([N, X]) => X.map(p => ({
            w: window.multimorph.wachspress(p, N), s: window.multimorph.snapToPolygon(p, N).point })))""",
                        [[N, X.tolist()] for N, X in cases])
    for (N, X), rows in zip(cases, got):
        W = np.array([r["w"] for r in rows])
        S = np.array([r["s"] for r in rows])
        assert np.abs(S - snap_to_polygon(X, N)[0]).max() < 1e-15, N
        assert np.abs(W - wachspress(X, N)).max() < 1e-12, N
        assert (W >= 0).all() and np.abs(W.sum(axis=1) - 1).max() < 1e-12


def test_ngon_arrow_keys_move_the_point(three_shapes, page):
    goto_blend(page)
    click_polygon(page, 0.0, 0.0)
    start = shown_point(page)
    page.locator("#picker-host svg.ngon").focus()
    for _ in range(5):
        page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowDown")
    p = shown_point(page)
    assert np.allclose(p - start, [0.1, -0.02], atol=1e-9)
    exact, _ = shown_weights(page)
    assert np.abs(exact - wachspress(p, 3)).max() < 1e-12
    # a drag moves the point with the pointer
    svg = page.locator("#picker-host svg.ngon")
    to_client = """([x, y]) => { const s = document.querySelector('#picker-host svg.ngon');
        const q = new DOMPoint(x, -y).matrixTransform(s.getScreenCTM()); return [q.x, q.y]; }"""
    page.mouse.move(*page.evaluate(to_client, [0.0, 0.5]))
    page.mouse.down()
    for k in range(1, 6):
        page.mouse.move(*page.evaluate(to_client, [-0.06 * k, 0.5 - 0.1 * k]))
    page.mouse.up()
    assert np.abs(shown_point(page) - [-0.3, 0.0]).max() < 0.02
    assert np.abs(shown_weights(page)[0] - wachspress(shown_point(page), 3)).max() < 1e-12
    assert svg.is_visible()


def test_gpu_blend_matches_the_server_blend(three_shapes, page):
    """The morph-target blend on the GPU has the silhouette of the library's blend (positions from
    POST /api/blend drawn as plain geometry)."""
    goto_blend(page)
    click_polygon(page, -0.3, -0.1)
    for method in ["relative", "weighted"]:
        set_method(page, method, use_base_weight=False)
        gpu = canvas_image(page)
        page.evaluate("""async (method) => { const m = window.multimorph;
            const P = await m.api.blendPositions({weights: m.weights, method, use_base_weight: false});
            m.viewer.setPositions(P); }""", method)
        cpu = canvas_image(page)
        background = gpu[0, 0]
        mask = lambda im: np.abs(im - background).sum(axis=2) > 20
        differ = (mask(gpu) != mask(cpu)).sum()
        assert mask(gpu).sum() > 2000 and differ < 0.01 * mask(gpu).sum(), (method, differ)
    # rigid: the page asks the server for the positions and draws them
    with page.expect_response(lambda r: r.url.endswith("api/blend") and r.request.post_data_json["method"] == "rigid") as r:
        set_method(page, "rigid")
    assert r.value.ok and r.value.request.post_data_json["format"] == "positions"
    page.wait_for_function("window.multimorph.viewer.rigid === true")
    expect(page.locator("#blend-message")).to_have_text("")
    # quick moves: the view ends with the server's rigid blend of the last weights
    page.locator("#picker-host svg.ngon").focus()
    for _ in range(8):
        page.keyboard.press("ArrowRight")
    page.wait_for_function("window.multimorph.rigidIdle")
    same = page.evaluate("""async () => { const m = window.multimorph;
        const P = await m.api.blendPositions({weights: m.weights, method: 'rigid', use_base_weight: false});
        const shown = m.viewer.mesh.geometry.getAttribute('position').array;
        return P.length === shown.length && P.every((x, i) => x === shown[i]); }""")
    assert same
    set_method(page, "relative")
    page.wait_for_function("window.multimorph.viewer.rigid === false")


def test_sliders_and_the_base_weight(three_shapes, page):
    set_mode(page, "sliders")
    set_method(page, "relative", use_base_weight=False)
    base = page.get_by_role("slider", name="weight of cube")
    sphere = page.get_by_role("slider", name="weight of sphere")
    expect(base).to_be_disabled()  # relative ignores the base weight
    before = canvas_image(page)
    sphere.fill("60")
    page.get_by_role("slider", name="weight of cylinder").fill("10")
    exact, text = shown_weights(page)
    assert exact[1:].tolist() == [0.6, 0.1] and text[1:] == ["60.0 %", "10.0 %"]
    sphere.focus()
    page.keyboard.press("ArrowRight")  # one step of 0.1 %
    assert shown_weights(page)[0][1] == pytest.approx(0.601, abs=1e-12)
    assert changed_pixels(before, canvas_image(page)) > 500
    page.get_by_label("use base weight").check()
    expect(base).to_be_enabled()
    base.fill("30")
    assert shown_weights(page)[0][0] == 0.3
    page.get_by_label("use base weight").uncheck()
    set_mode(page, "N-gon")


def test_weighted_refuses_zero_weights_with_the_library_message(three_shapes, page):
    from multimorph.blend.methods import linear_coefficients

    set_mode(page, "sliders")
    set_method(page, "weighted")
    for name in SAMPLES:
        page.get_by_role("slider", name=f"weight of {name}").fill("0")
    with pytest.raises(multimorph.MultimorphError) as err:
        linear_coefficients(np.zeros(3), "weighted")
    expect(page.locator("#blend-message")).to_have_text(str(err.value))
    page.get_by_role("slider", name="weight of sphere").fill("50")
    expect(page.locator("#blend-message")).to_have_text("")
    set_method(page, "relative")
    set_mode(page, "N-gon")


def test_bad_grid_shows_the_server_error(three_shapes, page):
    page.get_by_role("button", name="1 · Objects").click()
    page.get_by_label("grid").fill("hex:9")
    page.get_by_label("grid").press("Tab")
    page.get_by_role("button", name="run correspondence").click()
    r = page.request.post(three_shapes.url + "api/correspond", data={
        "correspondence": "remesh", "grid": "hex:9", "max_error": None, "max_vertices": None, "features": None,
        "align": None})
    assert r.status == 400
    expect(page.locator("#corr-error")).to_have_text(r.json()["error"])
    assert "hex:9" in r.json()["error"]
    page.get_by_label("grid").fill(GRID)
    page.get_by_label("grid").press("Tab")
    wait_saved(page)


def test_a_bad_crease_angle_shows_the_server_error(three_shapes, page):
    page.get_by_role("button", name="1 · Objects").click()
    page.get_by_label("crease angle °").fill("200")
    page.get_by_label("crease angle °").press("Tab")
    page.get_by_role("button", name="run correspondence").click()
    with pytest.raises(multimorph.MultimorphError) as err:
        check_angle(200)
    expect(page.locator("#corr-error")).to_have_text(str(err.value))
    page.get_by_label("crease angle °").fill("")
    page.get_by_label("crease angle °").press("Tab")
    wait_saved(page)


def test_average_disables_weights_and_animation(three_shapes, page):
    goto_blend(page)
    set_method(page, "average")
    expect(page.locator("#picker-host svg.ngon")).to_have_attribute("aria-disabled", "true")
    for name in ["add keyframe", "play"]:
        expect(page.get_by_role("button", name=name)).to_be_disabled()
    expect(page.get_by_label("key time (s)")).to_be_disabled()
    expect(page.locator("#play-hint")).to_contain_text("average")
    set_method(page, "relative")
    expect(page.get_by_role("button", name="add keyframe")).to_be_enabled()


# ------------------------------------------------------------------ animation


def add_key(page: Page, corner: int, time: float):
    page.locator("#picker-host .ngon-corner").nth(corner).click()
    page.get_by_label("key time (s)").fill(str(time))
    page.get_by_role("button", name="add keyframe").click()


def test_keys_play_scrub_and_duplicates(three_shapes, page):
    goto_blend(page)
    set_method(page, "relative")
    clear_keys(page)
    expect(page.get_by_role("button", name="play")).to_be_disabled()
    add_key(page, 0, 0)
    add_key(page, 1, 1)
    expect(page.get_by_role("button", name="play")).to_be_enabled()
    add_key(page, 2, 1)  # the same time again
    expect(page.locator("#key-message")).to_contain_text("a key at 1 s already exists")
    assert len(key_rows(page)) == 2
    add_key(page, 2, 2.5)
    expect(page.locator("#key-message")).to_have_text("")
    rows = key_rows(page)
    assert [r.split("\t")[1] for r in rows] == ["0", "1", "2.5"]
    # a row shows its blend
    page.locator("#key-table tbody tr").nth(1).click()
    assert shown_weights(page)[0].tolist() == [0.0, 1.0, 0.0]
    # the time slider scrubs with the library's interpolation
    keys = Keyframes([0, 1, 2.5], np.eye(3), "linear")
    for interpolation, t in [("linear", 0.4), ("smooth", 1.7), ("step", 2.0)]:
        page.get_by_label("interpolation").select_option(interpolation)
        page.get_by_role("slider", name="time").fill(str(t))
        ref = Keyframes(keys.times, keys.weights, interpolation).at(t)
        assert np.abs(shown_weights(page)[0] - ref).max() < 1e-12, interpolation
    page.get_by_label("interpolation").select_option("linear")
    # play: the time runs and the view moves; pause stops it
    page.get_by_role("slider", name="time").fill("0")
    before = canvas_image(page)
    page.get_by_role("button", name="play").click()
    pause = page.get_by_role("button", name="pause")
    expect(pause).to_be_visible()
    page.wait_for_function("Number(document.getElementById('time').value) > 0.3")
    assert changed_pixels(before, canvas_image(page)) > 500
    pause.click()
    expect(page.get_by_role("button", name="play")).to_be_visible()
    t = page.get_by_role("slider", name="time").input_value()
    page.wait_for_timeout(300)
    assert page.get_by_role("slider", name="time").input_value() == t
    # tick and remove
    page.get_by_label("select key at 1 s").check()
    page.get_by_role("button", name="remove selected keys").click()
    assert [r.split("\t")[1] for r in key_rows(page)] == ["0", "2.5"]


def test_keys_xml_save_and_load(three_shapes, page, tmp_path):
    goto_blend(page)
    clear_keys(page)
    add_key(page, 1, 0)
    add_key(page, 2, 0.5)
    add_key(page, 0, 2)
    page.get_by_label("interpolation").select_option("smooth")
    saved = download(page, "save keys XML", tmp_path / "saved.xml", "keys.xml")
    keys = load_keyframes(saved, objects=3)
    assert keys.interpolation == "smooth"
    assert keys.times.tolist() == [0, 0.5, 2]
    assert np.array_equal(keys.weights, np.eye(3)[[1, 2, 0]])
    clear_keys(page)
    page.get_by_label("interpolation").select_option("linear")
    page.locator("#load-keys").set_input_files(str(saved))
    expect(page.locator("#key-table tbody tr")).to_have_count(3)
    expect(page.get_by_label("interpolation")).to_have_value("smooth")
    assert [r.split("\t")[1] for r in key_rows(page)] == ["0", "0.5", "2"]
    # a file for two shapes is refused with the library's message, and the keys stay
    wrong = tmp_path / "keys.xml"
    multimorph.animate.save_keyframes(wrong, Keyframes([0, 1], np.eye(2)))
    with pytest.raises(multimorph.MultimorphError) as err:
        load_keyframes(wrong, objects=3)
    page.locator("#load-keys").set_input_files(str(wrong))
    expect(page.locator("#key-message")).to_have_text(str(err.value).replace(str(wrong), "keys.xml"))
    expect(page.locator("#key-table tbody tr")).to_have_count(3)


def test_export_glb_and_record_video(three_shapes, page, tmp_path):
    goto_blend(page)
    set_method(page, "relative")
    clear_keys(page)
    add_key(page, 0, 0)
    add_key(page, 1, 0.5)
    data = download(page, "export GLB", tmp_path / "out.glb", "multimorph.glb").read_bytes()
    assert data[:4] == b"glTF"
    length = struct.unpack("<I", data[12:16])[0]
    doc = json.loads(data[20:20 + length])
    assert len(doc["meshes"][0]["primitives"][0]["targets"]) == 2 and len(doc["animations"]) == 1
    page.get_by_label("video size").select_option("320x240")
    page.get_by_label("fps").fill("10")
    page.get_by_label("fps").press("Tab")
    page.get_by_role("button", name="record video (MP4)").click()
    link = page.get_by_role("link", name="download the MP4")
    expect(link).to_be_visible(timeout=60_000)
    video = page.request.get(three_shapes.url + link.get_attribute("href")).body()
    assert video[4:8] == b"ftyp"
    clear_keys(page)


# ------------------------------------------------------------------ saving


def test_save_png_is_the_canvas(three_shapes, page, tmp_path):
    goto_blend(page)
    click_polygon(page, 0.1, 0.1)
    data = download(page, "save PNG", tmp_path / "blend.png", "blend.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert [width, height] == page.evaluate("[document.getElementById('view').width, document.getElementById('view').height]")
    img = iio.imread(io.BytesIO(data))[..., :3].astype(int)
    shape_pixels = (np.abs(img - img[0, 0]).sum(axis=2) > 20).sum()
    assert shape_pixels > 0.02 * width * height  # the blend is in it, not a blank buffer


@pytest.mark.parametrize("fmt", ["obj", "ply", "tri", "wrl", "glb"])
def test_save_mesh(three_shapes, page, tmp_path, fmt):
    goto_blend(page)
    set_method(page, "relative")
    click_polygon(page, 0.0, 0.0)
    page.get_by_label("mesh format").select_option(fmt)
    path = download(page, "save mesh", tmp_path / f"blend.{fmt}", f"blend.{fmt}")
    V, F = multimorph.read(path)
    ms = multimorph.load_morphset(three_shapes.data_dir / "compatible")
    assert len(F) == len(ms.F)
    w = shown_weights(page)[0]
    expected = np.tensordot(np.array([1 - w[1:].sum(), *w[1:]]), ms.P, axes=1)
    # PLY and glTF split vertices where the crease normals differ: compare point sets both ways
    for a, b in [(V, expected), (expected, V)]:
        assert cKDTree(b).query(a)[0].max() < 1e-4
    if fmt in ("obj", "tri", "wrl"):
        assert len(V) == len(expected)


# ------------------------------------------------------------------ view, keyboard, help, names


def test_view_keys_wireframe_and_help(three_shapes, page):
    goto_blend(page)
    page.locator("#view").focus()
    img = canvas_image(page)
    page.keyboard.press("+")
    zoomed = canvas_image(page)
    assert changed_pixels(img, zoomed) > 500
    page.keyboard.press("ArrowLeft")
    panned = canvas_image(page)
    assert changed_pixels(zoomed, panned) > 500
    page.keyboard.press("-")
    page.keyboard.press("F12")
    expect(page.get_by_label("wireframe (F12)")).to_be_checked()
    wire = canvas_image(page)
    assert changed_pixels(panned, wire) > 500
    page.keyboard.press("F12")
    expect(page.get_by_label("wireframe (F12)")).not_to_be_checked()
    help_dialog = page.get_by_role("dialog", name="Help")
    page.keyboard.press("F11")
    expect(help_dialog).to_be_visible()
    page.keyboard.press("Escape")
    expect(help_dialog).to_be_hidden()
    page.keyboard.press("?")
    expect(help_dialog).to_be_visible()
    page.keyboard.press("Tab")  # the focus stays in the modal dialog
    page.keyboard.press("Tab")
    expect(page.get_by_role("button", name="close")).to_be_focused()
    page.get_by_role("button", name="close").click()
    expect(help_dialog).to_be_hidden()
    page.get_by_role("button", name="help (?)").click()
    expect(help_dialog).to_be_visible()


def test_every_control_has_an_accessible_name(three_shapes, page):
    for screen in ["1 · Objects", "2 · Blend"]:
        page.get_by_role("button", name=screen).click()
        unnamed = page.evaluate("""() => [...document.querySelectorAll(
                'button, input, select, textarea, [tabindex], [role=application], [role=slider]')]
            .filter(e => {
                const label = e.getAttribute('aria-label') || (e.labels && [...e.labels].map(l => l.textContent).join(''))
                    || (e.tagName === 'BUTTON' && e.textContent) || '';
                return !label.trim();
            }).map(e => e.outerHTML.slice(0, 80))""")
        assert unnamed == []
    set_mode(page, "N-gon")
    for role, name in [("button", "add keyframe"), ("slider", "time"), ("button", "play"),
                       ("application", "N-gon weight picker")]:
        expect(page.get_by_role(role, name=name)).to_be_attached()
    set_mode(page, "sliders")
    expect(page.get_by_role("slider", name="weight of sphere")).to_be_attached()
    set_mode(page, "N-gon")


# ------------------------------------------------------------------ nothing lost


def session_snapshot(page: Page) -> dict:
    return {
        "screen_blend": page.locator("#blend-screen").is_visible(),
        "method": page.get_by_label("blend method").input_value(),
        "weights": page.locator("#weights-readout").inner_text(),
        "point": page.locator("#point-readout").inner_text(),
        "keys": key_rows(page),
        "interpolation": page.get_by_label("interpolation").input_value(),
        "wireframe": page.get_by_label("wireframe (F12)").is_checked(),
        "grid": page.get_by_label("grid").input_value(),
        "format": page.get_by_label("mesh format").input_value(),
    }


def test_reload_and_server_restart_keep_the_session(three_shapes, browser, page):
    goto_blend(page)
    set_method(page, "weighted")
    clear_keys(page)
    add_key(page, 0, 0)
    add_key(page, 2, 3)
    click_polygon(page, -0.2, 0.1)
    page.get_by_label("interpolation").select_option("step")
    page.get_by_label("mesh format").select_option("ply")
    page.get_by_label("wireframe (F12)").check()
    wait_saved(page)
    before = session_snapshot(page)
    assert before["keys"] and before["wireframe"] and before["method"] == "weighted"
    # back to the objects screen and again: everything still valid is kept
    page.get_by_role("button", name="1 · Objects").click()
    goto_blend(page)
    assert session_snapshot(page) == before
    wait_saved(page)
    page.reload()
    page.wait_for_selector("body[data-ready=true]")
    assert session_snapshot(page) == before
    wait_saved(page)
    page.context.close()
    three_shapes.restart()
    o = open_page(browser, three_shapes)
    assert session_snapshot(o.page) == before
    assert o.errors == []
    o.page.get_by_label("wireframe (F12)").uncheck()
    o.page.get_by_label("blend method").select_option("relative")
    wait_saved(o.page)
    o.page.context.close()


def test_tetrahedron_with_four_shapes(three_shapes, page):
    """A fourth shape: the tetrahedron picker becomes available; its weights are the library's
    barycentric coordinates of the point it shows. Settings that stay valid are kept."""
    page.get_by_role("button", name="1 · Objects").click()
    page.get_by_label("sample", exact=True).select_option("cone")
    page.get_by_role("button", name="add sample").click()
    expect(page.locator("#shape-list li")).to_have_count(4)
    expect(page.locator("#stale-note")).to_be_visible()
    expect(page.get_by_label("grid")).to_have_value(GRID)
    page.get_by_label("tetrahedron", exact=True).check()
    expect(page.locator("#mode-rules")).not_to_contain_text("needs exactly 4")
    page.get_by_role("button", name="run correspondence").click()
    expect(page.locator("#progress-text")).to_have_text("done", timeout=120_000)
    expect(page.locator("#compat-table tbody tr")).to_have_count(4)
    goto_blend(page)
    page.get_by_label("slice height, weight of cube").fill("40")
    cx, cy = page.evaluate("""() => { const s = document.querySelector('.tetra svg.ngon');
        const p = new DOMPoint(0.1, 0.1).matrixTransform(s.getScreenCTM()); return [p.x, p.y]; }""")
    page.mouse.click(cx, cy)
    w, _ = shown_weights(page)
    assert w[0] == pytest.approx(0.4, abs=1e-12) and abs(w.sum() - 1) < 1e-12 and (w > 0).all()
    p = w @ TETRAHEDRON
    assert np.abs(tetrahedron_coordinates(p) - w).max() < 1e-12
    page.locator(".tetra svg.ngon").focus()
    page.keyboard.press("ArrowUp")
    assert shown_weights(page)[0][0] == pytest.approx(0.4, abs=1e-12)
    assert not np.allclose(shown_weights(page)[0], w)



def test_project_export_and_import(three_shapes, page, tmp_path):
    page.get_by_role("button", name="1 · Objects").click()
    path = download(page, "export project", tmp_path / "project.json")
    project = json.loads(path.read_text())
    names = [s["name"] for s in project["shapes"]]
    assert names == SAMPLES + ["cone"] and project["ui"]["mode"] == "tetra"
    page.get_by_role("button", name="remove cone").click()
    page.get_by_label("grid").fill("ico:2")
    page.get_by_label("grid").press("Tab")
    wait_saved(page)
    page.locator("#project-import").set_input_files(str(path))
    expect(page.locator("#shape-list li")).to_have_count(4)
    expect(page.get_by_label("grid")).to_have_value(GRID)
    expect(page.get_by_label("tetrahedron", exact=True)).to_be_checked()
    # the imported shapes are not compatible yet
    expect(page.locator("#compat-table")).to_be_hidden()
    expect(page.locator("#view-message")).to_have_text("Run the correspondence to blend the shapes.")
