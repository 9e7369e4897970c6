"""Take docs/screenshot.png: the web app's main screen with three sample shapes blended.

Runs the real server (on a temporary data folder) and Debian's Chromium through Playwright, as
tests/test_web_e2e.py does, and uses the page as a person would: add the samples, run the
correspondence, pick a point in the N-gon. Needs `make` first (the built front end).

    .venv/bin/python scripts/screenshot.py [-o docs/screenshot.png] [--grid ico:4]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
from pathlib import Path

from playwright.sync_api import expect, sync_playwright

from multimorph.server import make_server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=str(Path(__file__).resolve().parents[1] / "docs" / "screenshot.png"))
    ap.add_argument("--grid", default="ico:4")
    ap.add_argument("--samples", default="cube,sphere,cylinder")
    ap.add_argument("--point", default="-0.45,-0.1", help="the N-gon point x,y")
    args = ap.parse_args()
    x, y = (float(v) for v in args.point.split(","))
    with tempfile.TemporaryDirectory() as data:
        server = make_server(data)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(server.url)
                page.wait_for_selector("body[data-ready=true]")
                for i, name in enumerate(args.samples.split(",")):
                    page.get_by_label("sample", exact=True).select_option(name)
                    page.get_by_role("button", name="add sample").click()
                    expect(page.locator("#shape-list li")).to_have_count(i + 1)
                page.get_by_label("grid").fill(args.grid)
                page.get_by_label("grid").press("Tab")
                page.get_by_role("button", name="run correspondence").click()
                expect(page.locator("#progress-text")).to_have_text("done", timeout=600_000)
                page.get_by_role("button", name="2 · Blend").click()
                cx, cy = page.evaluate(
                    """([x, y]) => { const s = document.querySelector('#picker-host svg.ngon');
                         const q = new DOMPoint(x, -y).matrixTransform(s.getScreenCTM()); return [q.x, q.y]; }""",
                    [x, y],
                )
                page.mouse.click(cx, cy)
                expect(page.locator("#save-status")).to_have_text("saved")
                page.locator("#view").focus()  # not the picker: no focus ring in the picture
                page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
                Path(args.output).parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=args.output)
                browser.close()
        finally:
            server.shutdown()
            server.server_close()
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
