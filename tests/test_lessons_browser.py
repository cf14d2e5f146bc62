"""A rendered lesson in real headless Chromium: the math is laid out (MathML with the vendored
font), nothing is fetched from outside this machine, a try-it button opens the lab with the
preset's share code, "predict, then run" reveals the answer after the run, and progress is kept.

Screenshots go to tests/artifacts/. Skipped loudly when /usr/bin/chromium is absent.
"""

from __future__ import annotations

import json
import threading
import urllib.parse
import warnings
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from app.lab.share import code_from_request_path, decode_state
from app.web import lessons as lessons_mod
from tests.browser import CHROMIUM, FLAGS

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "tests" / "artifacts"
# The lab stand-in: tells the lesson page that the run is over, as the real lab may.
LAB_STUB = (
    "<!doctype html><html><body style='font:20px sans-serif;background:#dde'>"
    "<p>lab stand-in</p><script>setTimeout(function(){"
    "parent.postMessage({type:'motionlab:run-finished'}, '*')}, 200)</script></body></html>"
)


class _Server:
    """A tiny local server: /static/*, /lessons/<slug>, a lab stand-in and a progress sink."""

    def __init__(self) -> None:
        self.lab_codes: list[str] = []
        self.progress: list[dict] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def _send(self, body: bytes, ctype: str, status: int = 200) -> None:
                self.send_response(status)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                path = urllib.parse.urlsplit(self.path).path
                if path.startswith("/static/"):
                    f = (ROOT / "static" / path.removeprefix("/static/")).resolve()
                    if (ROOT / "static") in f.parents and f.is_file():
                        types = {
                            ".css": "text/css",
                            ".js": "text/javascript",
                            ".woff2": "font/woff2",
                        }
                        return self._send(
                            f.read_bytes(), types.get(f.suffix, "application/octet-stream")
                        )
                elif path.startswith("/lessons/") and path != "/lessons/":
                    lesson = lessons_mod.load_lesson(path.removeprefix("/lessons/"))
                    page = lessons_mod.render_lesson(lesson, outer.site)
                    return self._send(page.encode(), "text/html; charset=utf-8")
                elif path == "/lab/":
                    ws = urllib.parse.parse_qs(urllib.parse.urlsplit(self.path).query)["websocket"][
                        0
                    ]
                    code = code_from_request_path(
                        urllib.parse.urlsplit(ws).path + "?" + urllib.parse.urlsplit(ws).query
                    )
                    outer.lab_codes.append(code or "")
                    return self._send(LAB_STUB.encode(), "text/html")
                self._send(b"not found", "text/plain", 404)

            def do_POST(self) -> None:  # noqa: N802
                n = int(self.headers.get("Content-Length", "0"))
                outer.progress.append(json.loads(self.rfile.read(n)))
                self._send(b"{}", "application/json")

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.site = lessons_mod.Site(lab_base=f"{self.url}/lab", progress_url="/progress")
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture(scope="module")
def server() -> Iterator[_Server]:
    s = _Server()
    yield s
    s.close()


@pytest.fixture(scope="module")
def page(server: _Server) -> Iterator[object]:
    if not Path(CHROMIUM).exists():
        msg = (
            "SKIPPED LOUDLY: no /usr/bin/chromium, the lesson browser tests did not run "
            "(apt-get install chromium)"
        )
        print(f"\n*** {msg} ***\n")
        warnings.warn(msg, stacklevel=1)
        pytest.skip(msg)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        pg = browser.new_page(viewport={"width": 1600, "height": 1000})
        pg.requests = []  # type: ignore[attr-defined]
        pg.on("request", lambda r: pg.requests.append(r.url))  # type: ignore[attr-defined]
        yield pg
        browser.close()


def _offsite(urls: list[str], server: _Server) -> list[str]:
    ok = (server.url, "about:", "data:")
    return [u for u in urls if not u.startswith(ok)]


def test_lesson_math_renders_in_chromium(server: _Server, page: object) -> None:
    pg = page
    ARTIFACTS.mkdir(exist_ok=True)
    pg.goto(f"{server.url}/lessons/00_introduction")
    pg.wait_for_load_state("networkidle")
    pg.evaluate("document.fonts.ready")
    assert pg.evaluate("document.fonts.check('20px \"Noto Sans Math\"')"), (
        "the vendored math font loads"
    )
    n_math = pg.locator("math").count()
    assert n_math >= 20
    # MathML is laid out as math: a display fraction is taller than a line of text, and a matrix
    # is a table with rows stacked vertically (without MathML support both collapse to a line)
    line = pg.evaluate(
        "parseFloat(getComputedStyle(document.querySelector('.lesson-text p')).lineHeight)"
    )
    frac = pg.locator(".math-display mfrac").first.bounding_box()
    assert frac is not None and frac["height"] > 1.2 * line
    rows = pg.locator("mtable").first.locator("mtr")
    r0, r1 = rows.nth(0).bounding_box(), rows.nth(1).bounding_box()
    assert r0 and r1 and r1["y"] > r0["y"] + 0.5 * r0["height"]
    pg.screenshot(path=str(ARTIFACTS / "lesson_00_introduction.png"))
    pg.locator("#energy").scroll_into_view_if_needed()
    pg.screenshot(path=str(ARTIFACTS / "lesson_00_predict.png"))
    assert not _offsite(pg.requests, server), _offsite(pg.requests, server)


def test_try_it_opens_the_lab_and_predict_reveals_after_the_run(
    server: _Server, page: object
) -> None:
    pg = page
    lesson = lessons_mod.load_lesson("00_introduction")
    pg.goto(f"{server.url}/lessons/00_introduction")
    pg.evaluate("localStorage.clear()")
    pg.reload()
    pg.wait_for_load_state("networkidle")
    # a try-it button: the iframe loads the lab with the preset's share code
    pg.locator("#preset-push button").click()
    pg.wait_for_function("document.getElementById('lab-frame').src.indexOf('/lab/') >= 0")
    pg.wait_for_timeout(500)
    push = next(p for p in lesson.presets if p.id == "push")
    assert server.lab_codes and decode_state(server.lab_codes[-1]) == lessons_mod.preset_state(push)
    # predict: the run button waits for a prediction; the answer waits for the end of the run
    section = pg.locator("section.predict")
    run = section.locator("button.predict-run")
    assert run.is_disabled()
    assert section.locator(".answer").is_hidden()
    section.locator("input[type=radio]").nth(1).check()
    assert run.is_enabled()
    run.click()
    section.locator(".answer").wait_for(state="visible", timeout=5000)  # the stand-in said "done"
    assert "stays constant" in section.locator(".predict-status").inner_text()
    section.scroll_into_view_if_needed()
    pg.screenshot(path=str(ARTIFACTS / "lesson_00_answered.png"))
    progress = json.loads(pg.evaluate("localStorage.getItem('motionlab.progress.v1')"))
    assert "00_introduction" in progress["opened"]
    assert "00_introduction/energy" in progress["answered"]
    kinds = {(e["kind"], e["id"]) for e in server.progress}
    assert {("opened", "page"), ("preset", "push"), ("answered", "energy")} <= kinds
    # a reload remembers the answer
    pg.reload()
    pg.wait_for_load_state("networkidle")
    assert pg.locator("section.predict .answer").is_visible()
    assert not _offsite(pg.requests, server)


@pytest.mark.parametrize("slug", [p.stem for p in lessons_mod.lesson_paths()])
def test_every_lesson_page_loads_in_chromium(server: _Server, page: object, slug: str) -> None:
    pg = page
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(f"{server.url}/lessons/{slug}")
    pg.wait_for_load_state("networkidle")
    assert pg.locator("math").count() >= 5
    assert pg.locator(".tryit button").count() >= 2
    assert not errors, errors
    pg.screenshot(path=str(ARTIFACTS / f"lesson_page_{slug}.png"))
    proof = pg.locator("aside.proof").first
    if proof.count():
        proof.scroll_into_view_if_needed()
        pg.screenshot(path=str(ARTIFACTS / f"lesson_proof_{slug}.png"))
