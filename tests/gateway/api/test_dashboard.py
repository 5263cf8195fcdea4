"""The dashboard in Debian's chromium against an in-thread gateway fed known epochs: the position
through the model's transform, health, stale data shown, a refused calibration's reason, the
token asked once, and the page coming back by itself after the gateway restarts."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from tests.support.browser import browser, new_page  # noqa: F401  (fixture)
from tests.support.gateway import LiveServer, epoch_at, make_model_dir

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone

M = [[0.5, 0.0, 1.0], [0.0, 0.5, 1.0]]


class Feeder:
    """Epochs at 40 Hz at chart (4, 6) while running."""

    def __init__(self, server) -> None:
        self.server = server
        self.run = threading.Event()
        self.stop = threading.Event()
        self.seq = 0
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while not self.stop.is_set():
            if self.run.is_set():
                self.seq += 1
                try:
                    self.server.feed(epoch_at(self.seq, 4.0, 6.0, t=time.time()))
                except Exception:  # the gateway restarting
                    pass
            time.sleep(0.025)


def test_dashboard_live_stale_token_and_reconnect(make_server, tmp_path, browser):  # noqa: F811
    server = make_server(make_model_dir(tmp_path / "m", transform=M), api_token="tok", health_interval_s=0.3)
    feeder = Feeder(server)
    feeder.run.set()
    try:
        page, console = new_page(browser)
        page.goto(server.url + "/")
        page.wait_for_selector("#conn.on", timeout=10_000)
        page.wait_for_function("window.pcc.state.frames > 5", timeout=10_000)
        # chart (4, 6) -> metres (3, 4) through the model's transform
        marker = page.evaluate("window.pcc.state.marker")
        assert (marker["x"], marker["y"]) == pytest.approx((3.0, 4.0), abs=0.01)
        assert "x 3.00 m" in page.inner_text("#l-xy")
        page.wait_for_function("document.getElementById('cal-state').textContent.includes('from model')", timeout=5_000)
        assert page.evaluate("Object.keys(window.pcc.state.nodesById).length") == 6
        # without a mesh room setting the plan gets the nodes' outline grown by 1 m
        room = page.evaluate("window.pcc.state.mesh.room")
        assert room is not None and min(p[0] for p in room) == pytest.approx(-1.0)

        # stale: no positions for a while is shown, and goes away when they come back
        feeder.run.clear()
        page.wait_for_selector("#stale:not([hidden])", timeout=3_000)
        assert page.evaluate("window.pcc.state.stale") is True
        feeder.run.set()
        page.wait_for_selector("#stale[hidden]", state="attached", timeout=3_000)

        # a calibration where the person never moved: refused with the gateway's reason; the token
        # is asked for once (on the first 401) and kept for the tab
        page.select_option("#cal-n", "4")
        page.select_option("#cal-s", "0.5")
        page.click("#cal-start")
        for i in range(4):
            page.locator("#cal-spots button.capture").nth(i).click()
            page.wait_for_function(f"document.querySelectorAll('#cal-spots li')[{i}].dataset.tEnd !== undefined",
                                   timeout=5_000)
        page.click("#cal-apply")
        page.wait_for_selector("#token-dialog[open]", timeout=5_000)
        page.fill("#token-input", "tok")
        page.click("#token-ok")
        page.wait_for_function("document.getElementById('cal-msg').textContent.includes('refused')", timeout=5_000)
        msg = page.inner_text("#cal-msg")
        assert "refused (422)" in msg and "collinear" in msg, msg
        assert page.evaluate("sessionStorage.getItem('pcc-api-token')") == "tok"

        # the gateway restarts on the same port: the page reconnects by itself
        port = server.port
        feeder.run.clear()
        server.stop()
        page.wait_for_selector("#conn.off", timeout=5_000)
        again = LiveServer(server.app, port=port).start()
        feeder.server = again
        feeder.run.set()
        try:
            page.wait_for_selector("#conn.on", timeout=10_000)
            seq_before = page.evaluate("window.pcc.state.frames")
            page.wait_for_function(f"window.pcc.state.frames > {seq_before + 5}", timeout=10_000)
            assert not page.evaluate("window.pcc.state.stale")
        finally:
            feeder.run.clear()
            again.stop()
        # a WebSocket refused while the gateway was down is the browser's own console line
        assert [e for e in console.errors if "WebSocket connection" not in e and "Failed to load resource" not in e] == []
    finally:
        feeder.stop.set()
        feeder.thread.join(2)


def test_dashboard_geometry_in_the_browser(make_server, tmp_path, browser):  # noqa: F811
    """The page's pure parts, run by the browser from the served module: calibration spots, the
    preview fit, the heat map, the link colours."""
    server = make_server(make_model_dir(tmp_path / "m", transform=M))
    page, console = new_page(browser)
    page.goto(server.url + "/")
    out = page.evaluate("""async () => {
        const g = await import("/static/js/geometry.js");
        const zone = [[3.4, 1.8], [8.4, 1.8], [8.4, 5.8], [3.4, 5.8]];
        const ell = [[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]];
        const m = [[0.5, -0.2, 1.0], [0.1, 0.4, -2.0]];
        const pts = [[1, 1], [8, 2], [4, 9], [6, 6], [2, 7], [9, 8], [5, 1]].map(([u, v]) =>
            ({ u, v, x: m[0][0] * u + m[0][1] * v + m[0][2], y: m[1][0] * u + m[1][1] * v + m[1][2] }));
        const noisy = pts.map((p, i) => ({ ...p, x: p.x + (i === 3 ? 0.3 : 0) }));
        const walk = Array.from({ length: 401 }, (_, i) => ({ t: i / 40, x: i < 200 ? 1.1 : 2.6, y: 1.1 }));
        const grid = g.heatGrid(walk, { x0: 0, x1: 4, y0: 0, y1: 3 }, 0.5);
        return {
            six: g.proposeSpots(zone, 6), nine: g.proposeSpots(zone, 9), ell: g.proposeSpots(ell, 9),
            fit: g.affineFit(pts), noisy: g.affineFit(noisy), collinear: g.affineFit(pts.slice(0, 2)),
            cells: Array.from(grid.cells), max: grid.max,
            states: [0, 1, 2, 3, 4, 65535].map(g.linkState),
            shown: [g.shownLinkState("fresh", "missing"), g.shownLinkState("late", "missing"),
                    g.shownLinkState(undefined, "missing"), g.shownLinkState("missing", "fresh")],
        };
    }""")
    six = np.array([[s["x"], s["y"]] for s in out["six"]])
    assert len(six) == 6 and len(out["nine"]) == 9
    assert six[:, 0].min() == pytest.approx(3.4 + 0.15 * 5) and six[:, 0].max() == pytest.approx(8.4 - 0.15 * 5)
    assert len({tuple(p) for p in six}) == 6  # spread: no two alike
    assert len(out["ell"]) < 9 and all(s["x"] < 1 or s["y"] < 1 for s in out["ell"])  # only inside the L
    np.testing.assert_allclose(out["fit"]["matrix"], [[0.5, -0.2, 1.0], [0.1, 0.4, -2.0]], atol=1e-9)
    assert max(out["fit"]["residuals"]) < 1e-9
    res = out["noisy"]["residuals"]  # one spot 0.3 m off: its residual stands out
    assert res[3] == max(res) and res[3] > 0.15 and out["noisy"]["rmse"] > 0.05
    assert out["collinear"] is None  # fewer than 3 points
    assert sum(out["cells"]) == pytest.approx(10.0, rel=0.01) and out["max"] == pytest.approx(5.0, rel=0.02)
    assert out["states"] == ["fresh", "fresh", "late", "late", "missing", "missing"]
    assert out["shown"] == ["late", "missing", "late", "fresh"]
    assert console.errors == []
