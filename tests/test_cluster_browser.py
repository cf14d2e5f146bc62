"""The lab through the front in a real browser (headless Chromium): viser's page at /lab/, its
websocket relayed to a worker, the seat script, a hidden tab held, and a killed worker — the
page says it reconnects and comes back in its last configuration."""

from __future__ import annotations

import os
import signal
import time

import pytest

from app.lab.presets import default_scenario_dict
from app.lab.share import encode_state
from app.lab.wsclient import wait_until
from tests.browser import ARTIFACTS, CHROMIUM, FLAGS, require_chromium
from tests.test_cluster import Front

pytestmark = pytest.mark.browser
require_chromium()


def test_the_lab_through_the_front_survives_its_worker(tmp_path):
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    front = Front(2)
    sc = default_scenario_dict("planar2")
    sc["duration"] = 600.0
    sc["payload"]["true"]["mass"] = 1.5
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            pg = browser.new_page(viewport={"width": 1440, "height": 900})
            hide = """h => {
                Object.defineProperty(document, 'hidden', {value: h, configurable: true});
                document.dispatchEvent(new Event('visibilitychange')); }"""
            pg.goto(f"{front.url}/lab/?lab={encode_state({'scenario': sc})}")
            # hidden at once, before the worker has the tab's session (the report's first
            # answer is "not found"): the page asks again until the run is held. The wait
            # covers the tab's whole build as well (before: 60 s for the first status line,
            # then 20 s for the pause; a clean-clone run on a slow stretch passed 60 s here)
            pg.evaluate(hide, True)
            pg.wait_for_selector("canvas", timeout=60_000)
            pg.get_by_text("· paused").first.wait_for(timeout=80_000)
            pg.evaluate(hide, False)
            pg.get_by_text("· running").first.wait_for(timeout=20_000)
            pg.get_by_text("real-time factor").first.wait_for(timeout=60_000)
            # the seat script: a seat in the address, viser's websocket pointed at the relay
            url = pg.url
            assert "seat=" in url and "websocket=" in url, url
            seat = url.split("seat=")[1].split("&")[0]
            wait_until(lambda: seat in front.pool.seats, 10, "the seat in the pool")
            worker = front.pool.seats[seat].worker
            assert worker in ("w0", "w1")

            # hidden → the run is held; shown → it goes on
            pg.evaluate(hide, True)
            pg.get_by_text("· paused").first.wait_for(timeout=20_000)
            pg.evaluate(hide, False)
            pg.get_by_text("· running").first.wait_for(timeout=20_000)

            front.polled()  # the pool has the tab's state
            os.kill(front.pool.workers[worker].pid, signal.SIGKILL)
            t0 = time.monotonic()
            pg.get_by_text("last configuration").first.wait_for(timeout=60_000)
            back = time.monotonic() - t0
            pg.get_by_text("real-time factor").first.wait_for(timeout=30_000)
            time.sleep(1.0)
            pg.screenshot(path=str(ARTIFACTS / "cluster_reconnected.png"))
            print(f"the page was back {back:.1f} s after its worker was killed")
            assert front.pool.seats[seat].worker != worker  # placed on the live one
            state = front.pool.seats[seat]
            wait_until(lambda: bool(state.code), 10, "the restored tab's state")
            from app.lab.share import decode_state

            assert decode_state(state.code)["scenario"]["payload"]["true"]["mass"] == 1.5
            browser.close()
    finally:
        front.close()
