"""The viewer's web page in a real browser: Debian's headless Chromium driven by Playwright.

One world for the module: a ``wallsim server`` on the double-D map at a realtime factor of 3,
two ``wallsim robot`` processes (r0, r1) and the real ``wallsim view`` process serving the page.
The page's test hooks (``window.wallsim``, viewer/INTERFACE.md "Page") are compared with
what this test receives over Zenoh itself. Waiting is done with page.wait_for_function and
Zenoh queues, never with fixed sleeps.

The screenshot of test_screenshot_artifact goes to $WALLSIM_ARTIFACTS/viewer.png, or else to
<project>/artifacts/viewer.png (not committed).
"""

from __future__ import annotations

import json
import math
import os
import queue
import socket
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from common import keys
from common.messages import Odometry
from support import ROOT, Inbox, running_server, status, stop_process, wallsim

sync_api = pytest.importorskip(
    "playwright.sync_api",
    reason="the Python package playwright is not installed (pip install playwright; "
           "the browser is Debian's /usr/bin/chromium, never a downloaded one)")

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = [pytest.mark.system, pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason="Debian's Chromium is not installed (apt-get install chromium): /usr/bin/chromium")]

P = keys.DEFAULT_PREFIX
ROBOTS = ("r0", "r1")
REALTIME_FACTOR = 3.0
MAX_SPEED = 0.5  # m/s, the default robot's linear limit
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1280, "height": 800}
FREE_POINT = (3.5, 4.0)   # in dd's corridor, about 1.5 m from every wall
WALL_POINT = (2.0, 12.0)  # on the outer D's straight side: a spawn there is refused
FOLLOWING = ("too_close", "close", "band", "far", "too_far", "out_of_range")
WAIT_MS = 20_000  # wait_for_function's default timeout


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def artifacts_dir() -> Path:
    path = Path(os.environ.get("WALLSIM_ARTIFACTS") or ROOT / "artifacts")
    path.mkdir(parents=True, exist_ok=True)
    return path


class World:
    """The processes of the module, the test's own Zenoh session and the browser."""

    def __init__(self, tmp: Path, endpoint: str, session, browser):
        self.tmp = tmp
        self.endpoint = endpoint
        self.session = session
        self.browser = browser
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.viewer = None
        self.starts = 0
        self.odom = Inbox(session, keys.any_robot(P, "odom"), Odometry)
        self.history: dict[str, list[Odometry]] = {}

    def start_viewer(self, timeout: float = 20.0) -> None:
        self.starts += 1
        self.viewer = wallsim("view", "-e", self.endpoint, "--http", f"127.0.0.1:{self.port}",
                              log=self.tmp / f"view{self.starts}.log")
        deadline = time.monotonic() + timeout
        while True:  # polling a port that is not open yet: nothing to await
            if self.viewer.poll() is not None:
                log = (self.tmp / f"view{self.starts}.log").read_text(errors="replace")
                raise RuntimeError(f"wallsim view exited with {self.viewer.returncode}:\n{log}")
            try:
                with urllib.request.urlopen(self.url + "healthz", timeout=1.0) as reply:
                    if reply.status == 200:
                        return
            except (urllib.error.URLError, OSError):
                pass
            if time.monotonic() > deadline:
                raise TimeoutError("wallsim view never answered /healthz")
            time.sleep(0.05)

    def drain_odom(self) -> None:
        """Move every odometry message received so far into ``history``."""
        while True:
            try:
                key, odom = self.odom.queue.get_nowait()
            except queue.Empty:
                return
            self.history.setdefault(keys.robot_id_of(key, P), []).append(odom)

    def latest_odom(self, robot_id: str, newer_than: float, timeout: float = 10.0) -> Odometry:
        """The newest odometry of ``robot_id`` once one with a stamp >= newer_than came."""
        deadline = time.monotonic() + timeout
        while True:
            self.drain_odom()
            track = self.history.get(robot_id, [])
            if track and track[-1].stamp >= newer_than:
                return track[-1]
            if time.monotonic() > deadline:
                raise TimeoutError(f"no odometry of {robot_id} at or after {newer_than}")
            key, odom = self.odom.next(timeout=max(deadline - time.monotonic(), 0.01))
            self.history.setdefault(keys.robot_id_of(key, P), []).append(odom)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("viewer")
    # ghosts: a click may spawn where a following robot happens to be
    with running_server(tmp, "dd.yaml", "--ghost-robots",
                        realtime_factor=REALTIME_FACTOR) as (endpoint, _, session):
        robots = [wallsim("robot", "--id", rid, "-e", endpoint, "--seed", str(21 + i),
                          log=tmp / f"{rid}.log") for i, rid in enumerate(ROBOTS)]
        world = None
        try:
            with sync_api.sync_playwright() as pw:
                browser = pw.chromium.launch_persistent_context(
                    str(tmp / "chromium-profile"), executable_path=str(CHROMIUM),
                    headless=True, args=CHROMIUM_ARGS, viewport=VIEWPORT,
                    device_scale_factor=1)
                try:
                    world = World(tmp, endpoint, session, browser)
                    world.start_viewer()
                    yield world
                finally:
                    browser.close()
        finally:
            if world is not None:
                world.odom.close()
                if world.viewer is not None:
                    stop_process(world.viewer)
            for robot in robots:
                stop_process(robot)


class Console:
    """Console messages and uncaught exceptions of one page."""

    def __init__(self, page):
        self.messages: list[tuple[str, str]] = []
        page.on("console", lambda m: self.messages.append((m.type, m.text)))
        page.on("pageerror", lambda e: self.messages.append(("pageerror", str(e))))

    def problems(self, allowed: tuple[str, ...] = ()) -> list[tuple[str, str]]:
        return [(kind, text) for kind, text in self.messages
                if kind in ("error", "warning", "pageerror")
                and not any(a in text for a in allowed)]


ROBOTS_SHOWN = """ids => {
    const w = window.wallsim;
    return !!(w && w.connected && w.map && w.scene && w.scene.server
              && ids.every(id => w.scene.robots.some(r => r.id === id && typeof r.x === 'number')));
}"""


@pytest.fixture
def page(world):
    page = world.browser.new_page()
    page.set_default_timeout(WAIT_MS)
    page.console = Console(page)
    page.goto(world.url)
    page.wait_for_function(ROBOTS_SHOWN, arg=list(ROBOTS))
    yield page
    page.close()


def banner_state(page) -> dict:
    return page.evaluate("""() => {
        const s = document.getElementById('status');
        return {text: s.textContent, disconnected: s.classList.contains('disconnected'),
                visible: !!(s.offsetWidth || s.offsetHeight || s.getClientRects().length)};
    }""")


def scene_robots(page) -> dict[str, dict]:
    robots = page.evaluate("window.wallsim.scene.robots")
    return {r["id"]: r for r in robots}


def test_page_loads_without_console_errors(world, page):
    page.wait_for_function("window.wallsim.frames >= 10")
    assert page.title()
    for selector in ("#world", "#fit", "#spawn", "#delete", "#hud", "#info", "#status"):
        assert page.locator(selector).count() == 1, selector
    banner = banner_state(page)
    assert not banner["disconnected"] and not banner["visible"], banner
    assert page.text_content("#hud-rtf") == "×3"
    assert page.text_content("#hud-robots") == str(len(scene_robots(page)))
    assert float(page.text_content("#hud-time").split()[0]) > 0
    # The canvas fills the window, at the device's pixel ratio.
    size = page.evaluate("""() => { const c = document.getElementById('world');
        return [c.width, c.height, c.clientWidth, c.clientHeight, devicePixelRatio]; }""")
    assert size[2:4] == [VIEWPORT["width"], VIEWPORT["height"]]
    assert size[0:2] == [round(size[2] * size[4]), round(size[3] * size[4])]
    # The fitted map is on screen, corners included.
    corners = page.evaluate("""() => { const [x0, y0, x1, y1] = window.wallsim.map.bounds;
        return [window.wallsim.worldToScreen(x0, y0), window.wallsim.worldToScreen(x1, y1)]; }""")
    for px, py in corners:
        assert 0 <= px <= VIEWPORT["width"] and 0 <= py <= VIEWPORT["height"], corners

    # Pan, zoom about the cursor, fit again, select a robot: all without a console error.
    before = page.evaluate("window.wallsim.worldToScreen(7, 12)")
    page.mouse.move(640, 400)
    page.mouse.down()
    page.mouse.move(700, 430, steps=5)
    page.mouse.up()
    moved = page.evaluate("window.wallsim.worldToScreen(7, 12)")
    assert moved == pytest.approx([before[0] + 60, before[1] + 30], abs=1.5)
    anchor = page.evaluate("window.wallsim.screenToWorld(500, 300)")
    page.mouse.move(500, 300)
    page.mouse.wheel(0, -300)  # zoom in, about the cursor
    page.wait_for_function("""p => { const q = window.wallsim.worldToScreen(7, 12);
                                     return Math.hypot(q[0] - p[0], q[1] - p[1]) > 20; }""",
                           arg=moved)
    still = page.evaluate("([x, y]) => window.wallsim.worldToScreen(x, y)", anchor)
    assert still == pytest.approx([500, 300], abs=1.0)
    page.click("#fit")
    assert page.evaluate("window.wallsim.worldToScreen(7, 12)") == pytest.approx(before, abs=0.5)

    robot = scene_robots(page)["r0"]
    px, py = page.evaluate("([x, y]) => window.wallsim.worldToScreen(x, y)",
                           [robot["x"], robot["y"]])
    page.mouse.click(px, py)
    page.wait_for_function("window.wallsim.selected === 'r0'")
    page.wait_for_function("document.getElementById('info').textContent.includes('r0')")
    info = page.text_content("#info")
    for word in ("position", "heading", "velocity", "sonar left", "sonar right", "behaviour",
                 "tracked sonar", "zone", "collisions", "last collision", "faults"):
        assert word in info, info
    assert page.is_enabled("#delete")
    # which collisions are drawn: the last 3 simulated s, a wall or a robot (linked if shown)
    bumps = page.evaluate("""async () => {
        const { recentBumps } = await import(new URL('render.js', location.href).href);
        const robots = [
            {id: 'a', x: 1, y: 1, bump: {hit: 'b', x: 1, y: 1, stamp: 9.0}},
            {id: 'b', x: 1.4, y: 1, bump: {hit: 'wall', x: 1.4, y: 1, stamp: 7.5}},
            {id: 'c', x: 5, y: 5, bump: {hit: 'wall', x: 5, y: 5, stamp: 6.0}},
            {id: 'd', x: 6, y: 6, bump: null}];
        return recentBumps(robots, 10.0).map(b => [b.robot.id, b.kind, b.other?.id ?? null]);
    }""")
    assert bumps == [["a", "robot", "b"], ["b", "wall", None]]
    faulty = page.evaluate("""async () => {
        const { faultySonars } = await import(new URL('render.js', location.href).href);
        const robot = {sonars: [{name: 'left'}, {name: 'right'}],
                       faults: [{sensor: 'right', kind: 'stuck'}, {sensor: 'lidar', kind: 'silent'}]};
        return faultySonars(robot).map(f => [f.sonar.name, f.fault.kind]);
    }""")
    assert faulty == [["right", "stuck"]]  # a fault of a sensor with no cone marks nothing
    frames = page.evaluate("window.wallsim.frames")
    page.wait_for_function("n => window.wallsim.frames > n", arg=frames + 5)
    assert page.console.problems() == []


# Behaviour colours of the robots' bodies in render.js: searching, following, lost, no state.
BODY_COLOURS = [(61, 127, 224), (31, 157, 85), (216, 164, 0), (140, 150, 163)]

# After the next animation frame: every robot of the frame last drawn (window.wallsim.drawn,
# beyond INTERFACE.md's hooks) and the canvas pixel inside its body, a little behind its
# centre (the heading line runs forward from the centre). The canvas is copied to one made
# for reading, so that Chromium does not warn about repeated getImageData on the page's canvas.
DRAWN_ROBOTS = """async () => {
    await new Promise(resolve => requestAnimationFrame(() => resolve()));
    const w = window.wallsim, canvas = document.getElementById('world');
    const copy = document.createElement('canvas');
    copy.width = canvas.width;
    copy.height = canvas.height;
    const ctx = copy.getContext('2d', {willReadFrequently: true});
    ctx.drawImage(canvas, 0, 0);
    const dpr = canvas.width / canvas.clientWidth;
    return w.drawn.robots.map(r => {
        const back = 0.55 * r.radius;
        const [px, py] = w.worldToScreen(r.x - back * Math.cos(r.theta),
                                         r.y - back * Math.sin(r.theta));
        const d = ctx.getImageData(Math.round(px * dpr), Math.round(py * dpr), 1, 1).data;
        return {...r, pixel: [d[0], d[1], d[2]], screen: [px, py]};
    });
}"""


def assert_follows_odometry(world, page) -> dict[str, dict]:
    """The page's robots are drawn where the server's odometry put them."""
    shown = {r["id"]: r for r in page.evaluate(DRAWN_ROBOTS)}
    for rid in ROBOTS:
        r = shown[rid]
        assert r["stamp"] is not None
        # The newest odometry received after that frame: the page lags by the SSE latency.
        newest = world.latest_odom(rid, newer_than=r["stamp"])
        lag = newest.stamp - r["stamp"]
        assert 0 <= lag < 2.0 * REALTIME_FACTOR, (rid, lag)  # under 2 wall seconds behind
        distance = math.hypot(newest.x - r["x"], newest.y - r["y"])
        assert distance <= MAX_SPEED * lag + 0.05, (rid, distance, lag)
        # And the very message the page shows, matched by its stamp.
        same = [o for o in world.history[rid] if abs(o.stamp - r["stamp"]) < 1e-3]
        assert same, (rid, r["stamp"])
        assert math.hypot(same[-1].x - r["x"], same[-1].y - r["y"]) < 1e-3
        assert abs(math.remainder(same[-1].theta - r["theta"], math.tau)) < 1e-3
        # Drawn there: inside the window, and the canvas shows a robot's body at that point.
        px, py = r["screen"]
        assert 0 <= px <= VIEWPORT["width"] and 0 <= py <= VIEWPORT["height"], (rid, px, py)
        assert any(max(abs(a - b) for a, b in zip(r["pixel"], colour)) <= 12
                   for colour in BODY_COLOURS), (rid, r["pixel"])
    return shown


def test_robots_follow_the_servers_odometry(world, page):
    world.drain_odom()
    first = assert_follows_odometry(world, page)
    # Later, when both robots have moved at least half a metre.
    page.wait_for_function(
        """first => window.wallsim.scene.robots.filter(r => first[r.id]
               && Math.hypot(r.x - first[r.id].x, r.y - first[r.id].y) > 0.5).length === 2""",
        arg={rid: {"x": r["x"], "y": r["y"]} for rid, r in first.items()}, timeout=30_000)
    second = assert_follows_odometry(world, page)
    for rid in ROBOTS:
        assert second[rid]["stamp"] > first[rid]["stamp"]


def info_message_contains(page, text: str) -> None:
    page.wait_for_function(
        "t => document.getElementById('info').textContent.includes(t)", arg=text)


def click_world(page, x: float, y: float) -> None:
    px, py = page.evaluate("([x, y]) => window.wallsim.worldToScreen(x, y)", [x, y])
    on = page.evaluate("([x, y]) => document.elementFromPoint(x, y).id", [px, py])
    assert on == "world", f"({x}, {y}) is under #{on}, not the canvas"
    page.mouse.click(px, py)


def test_spawn_by_clicking_the_map(world, page):
    page.click("#spawn")
    assert "active" in page.get_attribute("#spawn", "class")
    assert page.get_attribute("#spawn", "aria-pressed") == "true"
    click_world(page, *FREE_POINT)
    info_message_contains(page, "spawned")
    assert page.get_attribute("#spawn", "aria-pressed") == "false"  # one click, one spawn
    new_id = page.evaluate("window.wallsim.selected")
    assert new_id and new_id not in ROBOTS
    assert new_id in status(world.session).robots  # the spawn reply came after the spawn
    page.wait_for_function(ROBOTS_SHOWN, arg=[new_id, *ROBOTS])
    spawned = scene_robots(page)[new_id]
    assert math.hypot(spawned["x"] - FREE_POINT[0], spawned["y"] - FREE_POINT[1]) < 0.05
    assert page.console.problems() == []

    # A refused spawn shows the server's reason in the panel.
    page.click("#spawn")
    click_world(page, *WALL_POINT)
    info_message_contains(page, "refused")
    assert "wall" in page.text_content("#info-message")
    # Chromium logs the 400 reply of /api/spawn as a failed resource: that one is expected.
    assert page.console.problems(allowed=("status of 400",)) == []

    # Delete it: select it on the map, then #delete.
    click_world(page, spawned["x"], spawned["y"])
    page.wait_for_function("id => window.wallsim.selected === id", arg=new_id)
    page.click("#delete")
    info_message_contains(page, f"deleted {new_id}")
    assert new_id not in status(world.session).robots
    page.wait_for_function("id => !window.wallsim.scene.robots.some(r => r.id === id)", arg=new_id)


BANNER_DISCONNECTED = """() => {
    const s = document.getElementById('status');
    return !window.wallsim.connected && s.classList.contains('disconnected')
        && s.getClientRects().length > 0;
}"""


def test_page_recovers_after_a_viewer_restart(world, page):
    frames = page.evaluate("window.wallsim.frames")
    world.viewer.kill()  # not a clean stop: the connection just breaks
    world.viewer.wait()
    page.wait_for_function(BANNER_DISCONNECTED)
    state = banner_state(page)
    assert state["visible"] and "disconnected" in state["text"], state

    world.start_viewer()
    page.wait_for_function(
        """n => { const w = window.wallsim, s = document.getElementById('status');
                  return w.connected && w.frames > n && !s.classList.contains('disconnected')
                      && s.getClientRects().length === 0; }""", arg=frames)
    page.wait_for_function(ROBOTS_SHOWN, arg=list(ROBOTS))
    page.wait_for_function("n => window.wallsim.frames > n + 3",
                           arg=page.evaluate("window.wallsim.frames"))
    assert not banner_state(page)["disconnected"]


def test_page_recreates_an_event_source_that_gave_up(world):
    """A refused /events (here a 503) closes the EventSource for good: the page makes a new one."""
    refused = []

    def events(route):
        if len(refused) < 2:
            refused.append(route.request.url)
            route.fulfill(status=503, content_type="text/plain", body="busy")
        else:
            route.continue_()

    page = world.browser.new_page()
    try:
        page.set_default_timeout(WAIT_MS)
        page.route("**/events", events)
        page.goto(world.url)
        page.wait_for_function(BANNER_DISCONNECTED)
        page.wait_for_function(ROBOTS_SHOWN, arg=list(ROBOTS))
        assert len(refused) == 2
        assert not banner_state(page)["disconnected"]
    finally:
        page.close()


def test_screenshot_artifact(world, page):
    """viewer.png with both robots following a wall, trails drawn (kept, not committed)."""
    page.wait_for_function(
        """following => window.wallsim.scene.robots.filter(
               r => following.includes(r.behaviour)).length >= 2""",
        arg=list(FOLLOWING), timeout=60_000)
    # Enough simulated time since the page opened for visible trails (12 s of sim time).
    start = page.evaluate("window.wallsim.scene.sim_time")
    page.wait_for_function("t => window.wallsim.scene.sim_time > t", arg=start + 12.0)
    renders = page.evaluate("window.wallsim.renders")
    page.wait_for_function("n => window.wallsim.renders > n", arg=renders)
    out = artifacts_dir() / "viewer.png"
    page.screenshot(path=str(out))
    assert out.stat().st_size > 10_000
    assert page.console.problems() == []


def test_the_page_stays_usable_with_1000_robots(world, tmp_path):
    """1,000 robots (made at start-up with --spawn, standing still; odometry still flows at
    10 Hz): every one is drawn, and the page's own draw time is recorded as an artefact
    (viewer-1000.json; a figure for docs/performance.md, not a timed assertion). The page
    opens in the module's browser (one Playwright per process), on a viewer of its own."""
    box = tmp_path / "hall.yaml"
    box.write_text("name: hall\narena: {xmin: 0, ymin: 0, xmax: 80, ymax: 80}\n"
                   "spawn: {x: 40, y: 40}\nstart_region: {x: [1, 79], y: [1, 79]}\n")
    spawns = [flag for i in range(1000)
              for flag in ("--spawn", f"h{i}@{2 + (i % 38) * 2.0},{2 + (i // 38) * 2.0},0")]
    with running_server(tmp_path, str(box), *spawns, realtime_factor=1.0,
                        startup_timeout=120) as (endpoint, _, session):
        assert len(status(session).robots) == 1000
        port = free_port()
        viewer = wallsim("view", "-e", endpoint, "--http", f"127.0.0.1:{port}",
                         log=tmp_path / "view.log")
        try:
            page = world.browser.new_page()
            try:
                page.set_default_timeout(60_000)
                console = Console(page)
                for _ in range(200):  # polling a port that is not open yet
                    try:
                        page.goto(f"http://127.0.0.1:{port}/")
                        break
                    except sync_api.Error:
                        time.sleep(0.1)
                page.wait_for_function(
                    "() => window.wallsim.drawn && window.wallsim.drawn.robots.length === 1000")
                samples = page.evaluate("""async () => {
                    const w = window.wallsim, out = [];
                    let last = w.renders;
                    while (out.length < 40) {
                        await new Promise(r => requestAnimationFrame(r));
                        if (w.renders !== last) { last = w.renders; out.push(w.renderMs); }
                    }
                    return out;
                }""")
                assert console.problems() == []
            finally:
                page.close()
        finally:
            stop_process(viewer)
    samples.sort()
    figures = {"robots": 1000, "draws": len(samples),
               "median_ms": samples[len(samples) // 2],
               "p95_ms": samples[int(0.95 * (len(samples) - 1))]}
    (artifacts_dir() / "viewer-1000.json").write_text(json.dumps(figures) + "\n")
    print(f"page draw time with 1000 robots: {figures}")
