"""The dashboard in Debian's chromium against the real thing: `pcc emulate` (truth CSV, node 4
dropping out through its fault settings) -> `pcc serve` (subprocess) -> the page. One emulator,
one gateway and one page for the module; the tests run in order on the same timeline."""

from __future__ import annotations

import json
import threading
import time

import httpx
import numpy as np
import pytest

from pcc.gateway.service.gateway import find_default_model
from tests.stated_figures import shipped_claims
from tests.support.accuracy import read_truth
from tests.support.browser import browser, click_room, give_token, new_page, screenshot  # noqa: F401
from tests.support.procs import start_emulator, start_gateway, wait_for_position
from tests.support.require import require

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone

TOKEN = "dash-token"
ROOM = [[0, 0], [11, 0], [11, 8], [0, 8]]  # simulator/scenarios/office.toml
WALK = [[3.4, 1.8], [8.4, 1.8], [8.4, 5.8], [3.4, 5.8]]
DOOR = [[0.05, 7.0], [0.05, 6.1], [0.95, 7.0]]  # the door's sweep (a triangle is enough for the plan)
NODE4_UP_S = 16.0  # node 4 drops its connection this long after the gateway connected (again after each return) ...
NODE4_DOWN_S = 4.0  # ... and is away this long
NODE4_LINKS = ["0-4", "1-4", "2-4", "3-4"]


def truth_at(truth: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, truth[:, 0], truth[:, 1]), np.interp(t, truth[:, 0], truth[:, 2])])


@pytest.fixture(scope="module")
def live(tmp_path_factory, browser):  # noqa: F811
    model = find_default_model()
    require("shipped-model", model is not None,
            "models/pretrained/ (`make model`): the fixture model has no meaningful positions")
    work = tmp_path_factory.mktemp("dash")
    config = work / "pcc.toml"
    config.write_text(f"[serve]\nroom_polygon_m = {json.dumps(ROOM)}\nwalk_zone_m = {json.dumps(WALK)}\n"
                      f"presence_ignore_areas_m = {json.dumps([DOOR])}\n"
                      "health_interval_s = 0.25\nposition_log_flush_s = 0.5\n")
    emu, urls = start_emulator(person="P1", seed=5, truth_out=work / "truth.csv",
                               faults=[f"node4.disconnect_after_s={NODE4_UP_S}", f"node4.disconnect_down_s={NODE4_DOWN_S}"])
    gw = None
    try:
        gw, base = start_gateway(urls, model, work, token=TOKEN, extra=["--config", str(config)])
        wait_for_position(base, 60, poll_s=0.1)
        page, console = new_page(browser)
        page.goto(base + "/")
        page.wait_for_function("window.pcc !== undefined")
        page.evaluate(PAGE_RECORDER, NODE4_LINKS)
        watcher = NodeWatcher(base)
        try:
            yield {"base": base, "work": work, "page": page, "console": console, "model": model, "node4": watcher}
        finally:
            watcher.stop()
            page.close()
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()


# node 4's links on the page, every 50 ms: when they all turned missing, when all fresh again
PAGE_RECORDER = """(links) => {
    window.node4Changes = [];
    let last = null;
    setInterval(() => {
        const s = window.pcc.state.linkStates;
        const all = (v) => links.every((k) => s[k] === v);
        const now = all("missing") ? "red" : all("fresh") ? "fresh" : last;
        if (now !== last) { window.node4Changes.push([now, Date.now() / 1000]); last = now; }
    }, 50);
}"""


class NodeWatcher:
    """Node 4's connected state in GET /health, every 50 ms, with the (Unix) times it changed."""

    def __init__(self, base: str) -> None:
        self.base = base
        self.changes: list[tuple[bool, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last = None
        with httpx.Client(timeout=5) as client:
            while not self._stop.is_set():
                try:
                    nodes = client.get(self.base + "/health").json()["nodes"]
                    now = bool(next(n for n in nodes if n["id"] == 4)["connected"])
                except (httpx.HTTPError, StopIteration, KeyError):
                    now = last
                if now != last:
                    self.changes.append((now, time.time()))
                    last = now
                self._stop.wait(0.05)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


def test_page_loads_without_console_errors_and_draws_the_room(live):
    page = live["page"]
    page.wait_for_selector("#conn.on", timeout=10_000)
    page.wait_for_function("window.pcc.state.frames > 40 && Object.keys(window.pcc.state.linkStates).length == 14",
                           timeout=10_000)
    # every node up: every link drawn fresh (once the start-up's first superframes are behind)
    page.wait_for_function("Object.values(window.pcc.state.linkStates).every((s) => s === 'fresh')", timeout=5_000)
    mesh = page.evaluate("window.pcc.state.mesh")
    assert mesh["room"] == ROOM and mesh["walk_zone"] == WALK
    assert mesh["presence_ignore_areas"] == [DOOR]  # the door's sweep, drawn greyed
    assert sorted(n["role"] for n in mesh["nodes"]) == ["receiver"] * 2 + ["transceiver"] * 4
    # the page's own readouts: rate at 40 Hz, latency, quality, presence
    page.wait_for_function("parseFloat(document.getElementById('rate').textContent) > 35", timeout=5_000)
    assert "ms" in page.inner_text("#l-latency") and "links" in page.inner_text("#l-quality")
    # frames drawn: requestAnimationFrame keeps up with the 40 Hz stream
    rate = page.evaluate("""() => new Promise((done) => {
        const n0 = window.pcc.state.frames, t0 = performance.now();
        setTimeout(() => done((window.pcc.state.frames - n0) / ((performance.now() - t0) / 1000)), 2000);
    })""")
    print(f"\npositions received by the page: {rate:.1f} per s")
    assert rate >= 35
    screenshot(page, "dashboard-live")
    assert live["console"].errors == []


def test_marker_follows_the_true_path(live):
    page = live["page"]
    # the marker as drawn, on every animation frame for 5 s
    samples = page.evaluate("""() => new Promise((done) => {
        const out = [], t_end = performance.now() + 5000;
        const frame = () => {
            const m = window.pcc.state.marker;
            if (m && m.x !== null && (!out.length || out[out.length - 1][0] !== m.t)) out.push([m.t, m.x, m.y]);
            if (performance.now() < t_end) requestAnimationFrame(frame); else done(out);
        };
        requestAnimationFrame(frame);
    })""")
    time.sleep(1.5)  # the truth CSV is flushed about once a second
    truth = read_truth(live["work"] / "truth.csv")
    s = np.array(samples)
    err = np.linalg.norm(s[:, 1:] - truth_at(truth, s[:, 0]), axis=1)
    moved = float(np.linalg.norm(np.ptp(truth_at(truth, s[:, 0]), axis=0)))
    print(f"\nmarker vs truth: {len(s)} samples, median {np.median(err):.3f} m, p90 {np.percentile(err, 90):.3f} m, "
          f"walked {moved:.2f} m")
    # against what docs/results.md states for this person (P1, not in the training walk; the training
    # transform, not calibrated on this walk): 5 s of walk is a small sample of the room, hence
    # the factors. Not the model's own validation figures: those are the training person's.
    claim = shipped_claims()["P1"]
    assert len(s) >= 25 and moved > 1.0  # painted frames: headless chromium on a loaded 2-core machine paints at 10-60 Hz
    assert np.median(err) <= 1.5 * claim.mae_m, (np.median(err), claim)
    assert np.percentile(err, 90) <= 2 * claim.ce90_m, (np.percentile(err, 90), claim)


def test_a_zone_drawn_in_the_page_is_stored_and_lights_up(live):
    page, base = live["page"], live["base"]
    x_now, y_now = page.evaluate("[window.pcc.state.marker.x, window.pcc.state.marker.y]")
    # the half of the walking zone the walker is not in, split across the nearer of its two
    # middle lines: the zone lights up when they walk into it
    (wx0, wy0), (wx1, wy1) = WALK[0], WALK[2]
    xm, ym = (wx0 + wx1) / 2, (wy0 + wy1) / 2
    if abs(x_now - xm) < abs(y_now - ym):
        x0, x1, y0, y1 = (xm, wx1, wy0, wy1) if x_now < xm else (wx0, xm, wy0, wy1)
    else:
        x0, x1, y0, y1 = (wx0, wx1, ym, wy1) if y_now < ym else (wx0, wx1, wy0, ym)
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    page.click("#zone-draw")
    for x, y in corners:
        click_room(page, x, y)
    page.fill("#zone-name", "half")
    page.click("#zone-finish")
    give_token(page, TOKEN)  # asked once, on the first refused change
    page.wait_for_function("document.getElementById('zone-msg').textContent.includes('created')", timeout=5_000)
    zones = httpx.get(base + "/zones").json()
    assert [z["name"] for z in zones] == ["half"]
    assert np.allclose(zones[0]["polygon"], corners, atol=0.03), zones[0]["polygon"]
    zid = zones[0]["id"]
    page.wait_for_selector(f"#zone-list li[data-zone='{zid}'].occupied", timeout=40_000)
    t_lit = time.time()
    enters = page.evaluate(f"window.pcc.zones.events.get({zid})")
    assert enters and enters[0]["event"] == "enter"
    assert httpx.get(base + "/occupancy").json()["zones"][str(zid)] is True
    screenshot(page, "dashboard-zone")
    time.sleep(1.5)
    truth = read_truth(live["work"] / "truth.csv")
    xy = truth_at(truth, np.array([enters[0]["t"]]))[0]
    # the walker is in the zone at its enter event, to within the model's error
    assert x0 - 0.6 <= xy[0] <= x1 + 0.6 and y0 - 0.6 <= xy[1] <= y1 + 0.6, (xy, corners)
    print(f"\nzone lit {t_lit - enters[0]['t']:.2f} s after its enter event; walker at {xy.round(2)}")


def test_the_calibration_workflow_changes_the_positions_served(live):
    page, base, work = live["page"], live["base"], live["work"]
    before = httpx.get(base + "/calibration").json()["active"]
    assert before["source"] == "model"
    page.select_option("#cal-n", "4")
    page.select_option("#cal-s", "0.5")
    page.click("#cal-start")
    spots = page.locator("#cal-spots li")
    assert spots.count() == 4
    for i in range(4):
        if i:  # the walker does not stand at the spots: captures back to back would lie on one straight
            time.sleep(2.0)  # stretch of the walk, which an affine fit refuses (collinear room points)
        spots.nth(i).locator("button.capture").click()
        page.wait_for_function(f"document.querySelectorAll('#cal-spots li')[{i}].dataset.tEnd !== undefined",
                               timeout=5_000)
    # the walker does not stand still in the emulator: the operator's spot is where the truth says
    # the walker was during the capture
    time.sleep(1.5)
    truth = read_truth(work / "truth.csv")
    for i in range(4):
        li = spots.nth(i)
        t0, t1 = float(li.get_attribute("data-t-start")), float(li.get_attribute("data-t-end"))
        sel = (truth[:, 0] >= t0) & (truth[:, 0] <= t1)
        x, y = truth[sel, 1].mean(), truth[sel, 2].mean()
        li.locator("input.spot-x").fill(f"{x:.3f}")
        li.locator("input.spot-x").dispatch_event("change")
        spots.nth(i).locator("input.spot-y").fill(f"{y:.3f}")
        spots.nth(i).locator("input.spot-y").dispatch_event("change")
    assert "preview: rmse" in page.inner_text("#cal-fit")
    page.click("#cal-apply")
    applied = "document.getElementById('cal-msg').textContent.includes('applied')"
    page.wait_for_function(f"{applied} || document.querySelector('#token-dialog[open]') !== null", timeout=10_000)
    if page.locator("#token-dialog[open]").count():  # run alone: the zone test did not give the token yet
        give_token(page, TOKEN)
    page.wait_for_function(applied, timeout=10_000)
    assert page.locator("#cal-spots .res", has_text="residual").count() == 4
    cal = httpx.get(base + "/calibration").json()
    first = cal["active"]
    assert first["source"] == "calibration" and first["id"] == cal["history"][0]["id"]
    screenshot(page, "dashboard-calibration")

    def served_by(matrix) -> bool:
        p = wait_for_position(base, 5.0, 0.1, present=True)  # no chart while the room reads empty
        expect = np.asarray(matrix) @ np.array([p["chart"][0], p["chart"][1], 1.0])
        return bool(np.allclose([p["x"], p["y"]], expect, atol=2e-3))

    assert served_by(first["matrix"]) and not served_by(before["matrix"])

    # a second fit (one spot moved by 1 m), then the first restored from the page's history
    li = spots.nth(0).locator("input.spot-x")
    li.fill(f"{float(li.input_value()) + 1.0:.3f}")
    li.dispatch_event("change")
    page.click("#cal-apply")
    page.wait_for_function(f"document.getElementById('cal-msg').textContent.includes('applied calibration #{first['id'] + 1}')",
                           timeout=5_000)
    second = httpx.get(base + "/calibration").json()["active"]
    assert second["id"] == first["id"] + 1 and served_by(second["matrix"])
    page.locator(f"#cal-history li[data-id='{first['id']}'] button.restore").click()
    page.wait_for_function("document.getElementById('cal-msg').textContent.includes('restored')", timeout=5_000)
    assert httpx.get(base + "/calibration").json()["active"]["id"] == first["id"]
    assert served_by(first["matrix"])


def test_a_stopped_node_turns_its_links_red_and_back(live):
    """Runs after the zone and calibration tests: node 4 has dropped out (16 s after connecting)
    and come back (4 s later) while they ran; the recorders saw both sides."""
    page, watcher = live["page"], live["node4"]
    deadline = time.monotonic() + NODE4_UP_S + NODE4_DOWN_S + 15
    while not any(c for c, _ in watcher.changes[1:]) and time.monotonic() < deadline:
        time.sleep(0.2)  # a fast run: wait for the first drop and return
    time.sleep(2.5)
    gateway = list(watcher.changes)
    # a slow start: the watcher's first look may come before node 4 has connected at all
    first_up = next((i for i, (c, _) in enumerate(gateway) if c is True), 0)
    gateway = gateway[first_up:]
    shown = page.evaluate("window.node4Changes")
    t_looked = time.time()
    print(f"\nnode 4 in /health: {[(c, round(t, 2)) for c, t in gateway]}\non the page: {[(c, round(t, 2)) for c, t in shown]}")
    lost = [t for c, t in gateway[1:] if c is False]
    back = [t for c, t in gateway[1:] if c is True]
    assert gateway[0][0] is True and lost and back, gateway
    def changed_to(state: str, t0: float, t1: float) -> list[float]:
        return [tc for c, tc in shown if c == state and t0 <= tc <= t1]

    # every drop: its links red on the page within 2 s of the gateway losing the node (the links
    # may go missing a moment before the node is declared lost: that is this drop's red too) ...
    # (a drop less than 2 s before the page was read has not had its 2 s yet: on a slow run node 4
    # may have flapped again just before the look)
    for t_lost in [t for t in lost if t + 2.0 <= t_looked]:
        red = changed_to("red", t_lost - 3.0, t_lost + 2.0)
        assert red, (t_lost, gateway, shown)
        print(f"node 4 lost at {t_lost:.2f}: links red on the page at {red[-1] - t_lost:+.2f} s")
    # ... and fresh again within 2.5 s of its return (before it drops out again: a node that
    # reconnects may flap once more)
    for t_back in back:
        t_next = min([t for t in lost if t > t_back] + [t_back + 2.5])
        if t_next < t_looked:
            fresh = changed_to("fresh", t_back - 0.5, t_next)
            assert fresh, (t_back, gateway, shown)
            print(f"node 4 back at {t_back:.2f}: links fresh on the page at {fresh[0] - t_back:+.2f} s")
    if page.evaluate("window.pcc.state.nodeConnected[4]") is False:
        screenshot(page, "dashboard-node-lost")


def test_the_history_slider_shows_the_positions_of_a_past_minute(live):
    page, base = live["page"], live["base"]
    page.select_option("#hist-span", "600")
    page.click("#hist-load")
    page.wait_for_function("window.pcc.state.history.active && window.pcc.state.history.positions.length > 0",
                           timeout=5_000)
    h = page.evaluate("({start: window.pcc.state.history.start, end: window.pcc.state.history.end})")
    t = h["end"] - 20.0
    page.locator("#hist-slider").fill(str(round(1000 * (t - h["start"]) / (h["end"] - h["start"]))))
    shown = page.evaluate("window.pcc.state.history.shown")
    t_shown = page.evaluate("window.pcc.state.history.t")
    assert abs(t_shown - t) < 1.0
    logged = httpx.get(base + "/positions", params={"start": t_shown - 60, "end": t_shown, "max_points": 20000}).json()
    want = [p for p in logged["positions"] if p["t"] > t_shown - 60]
    # every logged position of that minute is on the slider; the walk has run for more than 10 s
    # (at 30-40 positions/s on these shared cores)
    assert len(shown) == pytest.approx(len(want), abs=2) and len(shown) > 30 * 10
    assert shown[-1]["t"] == pytest.approx(want[-1]["t"], abs=0.05)
    # the minute shown is the walk of that minute: positions near the truth at their times
    truth = read_truth(live["work"] / "truth.csv")
    s = np.array([[p["t"], p["x"], p["y"]] for p in shown if p["x"] is not None])
    err = np.linalg.norm(s[:, 1:] - truth_at(truth, s[:, 0]), axis=1)
    print(f"\nhistory minute: {len(s)} positions, median error {np.median(err):.3f} m")
    assert np.median(err) < 0.6
    assert page.evaluate("window.pcc.state.history.grid.max") > 0  # the heat map has time in it
    screenshot(page, "dashboard-history")
    # at the end of the span the slider lists the zone events up to it: the drawn zone's enter
    page.locator("#hist-slider").fill("1000")
    assert "half: enter" in page.inner_text("#hist-events")
    page.click("#hist-live")
    assert page.evaluate("window.pcc.state.history.active") is False
