"""``wallsim view``, the process side: HTTP, the JSON API, the event stream, the snapshot.

A real server and a real viewer process over local Zenoh (multicast off, free ports). The
viewer binds port 0 and prints its URL. Waiting is done on events: lines of the event stream,
HTTP answers that change, Zenoh queries; never on a guessed sleep.
"""

from __future__ import annotations

import http.client
import json
import math
import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest
from support import (
    MAPS,
    ROOT,
    Inbox,
    free_endpoint,
    query,
    run_wallsim,
    running_server,
    status,
    stop_process,
    wallsim,
)

from common import keys
from common.messages import (
    Clock,
    Collision,
    DeleteRequest,
    Error,
    MapInfo,
    Odometry,
    Pose,
    Range,
    RobotDescription,
    RobotState,
    SensorDescription,
    ServerStatus,
    Spawned,
    SpawnRequest,
    Twist,
    decode,
    encode,
)
from viewer.scene import Scene

P = keys.DEFAULT_PREFIX
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------- helpers
def _strict_json(text: str):
    """JSON as a browser parses it: NaN and Infinity are errors."""
    def refuse(name):
        raise AssertionError(f"{name} in the viewer's JSON")
    return json.loads(text, parse_constant=refuse)


class Viewer:
    """A ``wallsim view`` process on a free HTTP port, and a tiny HTTP client for it."""

    def __init__(self, endpoint: str, log: Path, *extra: str):
        self.log = log
        self._stderr = open(log, "wb")
        self.child = subprocess.Popen(
            [sys.executable, "-m", "lab.cli", "view", "-e", endpoint,
             "--http", "127.0.0.1:0", *extra],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=self._stderr,
            stdin=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        line = self._first_line(timeout=20.0)
        assert line.startswith("wallsim view: http://"), line
        self.url = line.split(": ", 1)[1].strip()
        parts = urlsplit(self.url)
        self.host, self.port = parts.hostname, parts.port

    def _first_line(self, timeout: float) -> str:
        with selectors.DefaultSelector() as selector:
            selector.register(self.child.stdout, selectors.EVENT_READ)
            if not selector.select(timeout):
                raise TimeoutError(f"the viewer printed nothing: {self.log.read_text()}")
        return self.child.stdout.readline().decode()

    def request(self, method: str, path: str, body=None, timeout: float = 10.0):
        """(status, headers, body bytes)."""
        conn = http.client.HTTPConnection(self.host, self.port, timeout=timeout)
        try:
            data = None if body is None else (body if isinstance(body, bytes)
                                              else json.dumps(body).encode())
            conn.request(method, path, body=data,
                         headers={"Content-Type": "application/json"} if data else {})
            response = conn.getresponse()
            return response.status, response.headers, response.read()
        finally:
            conn.close()

    def get_json(self, path: str):
        code, _, body = self.request("GET", path)
        return code, _strict_json(body.decode())

    def post(self, path: str, body):
        code, _, data = self.request("POST", path, body)
        return code, _strict_json(data.decode())

    def scene(self) -> dict:
        code, frame = self.get_json("/api/scene")
        assert code == 200
        return frame

    def eventually(self, probe, what: str, timeout: float = 10.0):
        """Ask the viewer again until ``probe()`` returns something truthy."""
        deadline = time.monotonic() + timeout
        while True:
            result = probe()
            if result:
                return result
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what}; the viewer's log: {self.log.read_text()}")
            time.sleep(0.05)  # the viewer refreshes its frames at most every 1/30 s

    @contextmanager
    def events(self, timeout: float = 10.0):
        """The raw SSE stream: yields a function returning the next (event, data) pair."""
        conn = http.client.HTTPConnection(self.host, self.port, timeout=timeout)
        conn.request("GET", "/events")
        response = conn.getresponse()
        assert response.status == 200
        assert response.headers["Content-Type"].startswith("text/event-stream")

        def next_event():
            fields = {}
            while True:
                line = response.readline()
                if not line:
                    raise EOFError("the event stream ended")
                line = line.decode().rstrip("\n")
                if not line:
                    if fields:
                        return fields.get("event", "message"), fields.get("data"), fields
                    continue
                name, _, value = line.partition(":")
                fields[name] = value[1:] if value.startswith(" ") else value
        try:
            yield next_event
        finally:
            conn.close()

    def frame_where(self, predicate, timeout: float = 10.0) -> dict:
        deadline = time.monotonic() + timeout
        with self.events(timeout=timeout) as next_event:
            while time.monotonic() < deadline:
                event, data, _ = next_event()
                if event == "frame":
                    frame = _strict_json(data)
                    if predicate(frame):
                        return frame
        raise TimeoutError("no such frame")

    def stop(self, signum=signal.SIGTERM, timeout: float = 5.0) -> tuple[int, float]:
        start = time.monotonic()
        if self.child.poll() is None:
            self.child.send_signal(signum)
        try:
            code = self.child.wait(timeout)
        except subprocess.TimeoutExpired:
            self.child.kill()
            self.child.wait()
            code = None
        self.child.stdout.close()
        self._stderr.close()
        return code, time.monotonic() - start


def robot_by_id(frame: dict, robot_id: str) -> dict | None:
    return next((r for r in frame["robots"] if r["id"] == robot_id), None)


def ask(session, key, request):
    answer = query(session, key, request)
    assert answer is not None, f"no answer on {key}"
    return answer


def spawned(session, **fields) -> Spawned:
    kind, data = ask(session, keys.spawn_key(P), SpawnRequest(**fields))
    assert kind == "ok", decode(data, Error).error
    return decode(data, Spawned)


def run_view(*argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return run_wallsim("view", *argv, timeout=timeout)


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One server (d.yaml, real time, 0.5 s command timeout) and one viewer on it; ghost
    robots, so that hundreds fit in the start region and poses may overlap."""
    tmp = tmp_path_factory.mktemp("viewer")
    with running_server(tmp, "d.yaml", "--cmd-timeout", "0.5", "--ghost-robots",
                        realtime_factor=1.0) as (endpoint, _, session):
        viewer = Viewer(endpoint, tmp / "viewer.log")
        try:
            yield endpoint, session, viewer
        finally:
            code, took = viewer.stop()
        assert code == 0 and took < 5.0, (code, took, viewer.log.read_text()[-3000:])


@pytest.mark.system
# ---------------------------------------------------------------------- tests
def test_serves_healthz_the_page_and_nothing_else(sim):
    _, _, viewer = sim
    code, headers, body = viewer.request("GET", "/healthz")
    assert (code, body) == (200, b"ok")
    code, headers, body = viewer.request("GET", "/")
    assert code == 200 and headers["Content-Type"].startswith("text/html")
    assert b"<html" in body.lower()
    static = ROOT / "common" / "viewer" / "static"
    for name, kind in (("app.js", "text/javascript"), ("style.css", "text/css")):
        if (static / name).exists():  # the page's own files (written separately)
            code, headers, _ = viewer.request("GET", f"/{name}")
            assert code == 200 and headers["Content-Type"].startswith(kind), name
    for path in ("/nope.html", "/api/nope", "/../node.py", "/%2e%2e/node.py",
                 "/..%2fnode.py", "/%2e%2e%2f%2e%2e%2fpyproject.toml", "//etc/passwd"):
        code, _, _ = viewer.request("GET", path)
        assert code == 404, path


@pytest.mark.system
def test_api_map_is_the_servers_map(sim):
    _, session, viewer = sim
    kind, data = ask(session, keys.map_key(P), None)
    served = decode(data, MapInfo)
    world = viewer.eventually(lambda: (lambda r: r[0] == 200 and r[1])(viewer.get_json(
        "/api/map")), "the viewer never knew the map")
    assert world["name"] == served.name == "d"
    assert world["bounds"] == list(served.bounds)
    assert world["segments"] == [list(s) for s in served.segments]


@pytest.mark.system
def test_scene_shows_spawned_robots_where_their_odometry_says(sim):
    _, session, viewer = sim
    still = spawned(session, id="still", pose=Pose(2.0, 3.0, 0.0))
    mover = spawned(session, id="mover", pose=Pose(2.0, 10.0, math.pi / 2))
    odom = Inbox(session, keys.odom_key(P, "mover"), Odometry)
    try:
        # drive north for a little while, then let the command time out
        start = odom.next()[1]
        while True:
            session.put(keys.cmd_vel_key(P, "mover"), encode(Twist(0.5, 0.0)))
            _, now = odom.next()
            if now.y > start.y + 0.3:
                break
        _, rest = odom.until(lambda o: o.linear == 0.0)
        _, rest = odom.next()  # a stopped robot: every later odometry is the same pose

        def shown():
            frame = viewer.scene()
            robot = robot_by_id(frame, "mover")
            return frame if robot and abs(robot["y"] - rest.y) < 1e-3 else None
        frame = viewer.eventually(shown, "the viewer never showed the robot at rest")
        moved, fixed = robot_by_id(frame, "mover"), robot_by_id(frame, "still")
        assert moved["x"] == pytest.approx(rest.x, abs=1e-3)
        assert moved["theta"] == pytest.approx(rest.theta, abs=1e-3)
        assert moved["y"] > mover.pose.y + 0.3
        assert fixed["x"] == pytest.approx(still.pose.x, abs=1e-3)
        assert fixed["y"] == pytest.approx(still.pose.y, abs=1e-3)
        assert moved["radius"] == 0.2
        assert [s["name"] for s in moved["sonars"]] == ["left", "right"]
        assert moved["sonars"][0]["mount"] == pytest.approx([0.1414, 0.1414, 0.7854])
        for sonar in moved["sonars"]:  # finite readings, or null with the right flag
            assert (sonar["range"] is not None) == sonar["hit"]
            assert not (sonar["hit"] and sonar["too_close"])
        assert frame["robot_count"] == len(frame["robots"]) >= 2
        assert frame["server"] is True
    finally:
        odom.close()
        for robot_id in ("still", "mover"):
            ask(session, keys.delete_key(P), DeleteRequest(robot_id))
    viewer.eventually(lambda: robot_by_id(viewer.scene(), "mover") is None,
                      "a deleted robot stayed in the scene")


@pytest.mark.system
def test_post_spawn_and_delete_go_to_the_server(sim):
    _, session, viewer = sim
    code, answer = viewer.post("/api/spawn", {"x": 2.0, "y": 6.0, "theta": 1.0, "id": "web1"})
    assert code == 200, answer
    assert answer == {"ok": True, "id": "web1",
                      "pose": {"x": 2.0, "y": 6.0, "theta": pytest.approx(1.0)}}
    assert "web1" in status(session).robots
    code, answer = viewer.post("/api/spawn", {"x": 2.5, "y": 6.0})  # the server names it
    assert code == 200 and answer["ok"] and answer["pose"]["theta"] == 0.0
    named = answer["id"]
    assert named in status(session).robots
    viewer.eventually(lambda: robot_by_id(viewer.scene(), "web1"), "web1 never showed")
    for robot_id in ("web1", named):
        code, answer = viewer.post("/api/delete", {"id": robot_id})
        assert (code, answer) == (200, {"ok": True, "id": robot_id})
        assert robot_id not in status(session).robots
    viewer.eventually(lambda: robot_by_id(viewer.scene(), "web1") is None,
                      "web1 stayed in the scene")


@pytest.mark.system
def test_refusals_give_400_with_the_servers_reason(sim):
    _, session, viewer = sim
    # what the server itself says to the same request
    kind, data = ask(session, keys.spawn_key(P), SpawnRequest(pose=Pose(0.1, 7.0, 0.0)))
    assert kind == "err"
    reason = decode(data, Error).error
    code, answer = viewer.post("/api/spawn", {"x": 0.1, "y": 7.0})
    assert (code, answer) == (400, {"ok": False, "error": reason})
    spawned(session, id="twin", pose=Pose(2.0, 6.0, 0.0))
    try:
        code, answer = viewer.post("/api/spawn", {"x": 2.0, "y": 7.0, "id": "twin"})
        assert code == 400 and answer["ok"] is False and "duplicate robot id" in answer["error"]
    finally:
        ask(session, keys.delete_key(P), DeleteRequest("twin"))
    code, answer = viewer.post("/api/delete", {"id": "nobody"})
    assert code == 400 and answer == {"ok": False, "error": "unknown robot id 'nobody'"}
    for body in (b"{not json", b"[1, 2]", {"x": "a", "y": 1}, {"y": 1.0},
                 b'{"x": NaN, "y": 1}', {"x": 1, "y": 1, "id": 7}):
        code, answer = viewer.post("/api/spawn", body)
        assert code == 400 and answer["ok"] is False and answer["error"], body
    code, answer = viewer.post("/api/delete", {})
    assert code == 400 and answer["ok"] is False


@pytest.mark.system
def test_bad_payloads_are_counted_not_fatal(sim):
    _, session, viewer = sim
    spawned(session, id="target", pose=Pose(2.0, 6.0, 0.0))
    try:
        viewer.eventually(lambda: robot_by_id(viewer.scene(), "target"), "target never showed")
        before = viewer.scene()["bad_payloads"]
        nan_odom = encode(Odometry(1.0, 0, math.nan, 1.0, 0.0, 0.0, 0.0))
        nan_range = encode(Range(1.0, 0, "target/left", 0, 0.5, 0.3, 3.0, math.nan))
        garbage = [(keys.sonar_key(P, "target", "left"), b"\x00\xff garbage"),
                   (keys.sonar_key(P, "ghost", "left"), b"\xc1"),
                   (keys.odom_key(P, "target"), b"not msgpack at all"),
                   (keys.odom_key(P, "target"), nan_odom),
                   (keys.sonar_key(P, "target", "left"), nan_range),
                   (keys.odom_key(P, "ghost"), encode(Twist(1.0, 2.0))),
                   (keys.clock_key(P), b"")]

        def counted():
            for key, payload in garbage:
                session.put(key, payload)
            return viewer.scene()["bad_payloads"] >= before + len(garbage)
        viewer.eventually(counted, "bad payloads were not counted")
        frame = viewer.scene()  # still serving, still strict JSON, target still finite
        target = robot_by_id(frame, "target")
        assert target is not None and math.isfinite(target["x"])
        assert robot_by_id(frame, "ghost") is None
        assert viewer.child.poll() is None
    finally:
        ask(session, keys.delete_key(P), DeleteRequest("target"))


@pytest.mark.system
def test_frame_rate_stays_bounded_with_200_robots(sim):
    _, session, viewer = sim
    pending = [session.get(keys.spawn_key(P), payload=encode(SpawnRequest(seed=i)),
                           timeout=10.0) for i in range(200)]
    ids = []
    for replies in pending:
        for reply in replies:
            assert reply.ok is not None, decode(reply.err.payload.to_bytes(), Error).error
            ids.append(decode(reply.ok.payload.to_bytes(), Spawned).id)
    assert len(ids) == 200
    try:
        viewer.frame_where(lambda f: f["robot_count"] >= 200, timeout=15.0)
        frames, seconds = 0, 3.0
        with viewer.events() as next_event:
            start = time.monotonic()
            while time.monotonic() - start < seconds:
                event, data, _ = next_event()
                if event == "frame":
                    frames += 1
                    last = data
            elapsed = time.monotonic() - start
        assert 0 < frames <= 30 * elapsed + 2, (frames, elapsed)
        assert _strict_json(last)["robot_count"] >= 200
    finally:
        pending = [session.get(keys.delete_key(P), payload=encode(DeleteRequest(i)),
                               timeout=10.0) for i in ids]
        for replies in pending:
            for _ in replies:
                pass
    viewer.eventually(lambda: viewer.scene()["robot_count"] == 0,
                      "the deleted robots stayed in the scene", timeout=10.0)


@pytest.mark.system
def test_event_stream_starts_with_retry_then_the_map(sim):
    _, _, viewer = sim
    with viewer.events() as next_event:
        event, data, fields = next_event()
        assert fields == {"retry": "1000"}
        event, data, _ = next_event()
        assert event == "map" and _strict_json(data)["name"] == "d"
        event, data, _ = next_event()
        frame = _strict_json(data)
        assert event == "frame"
        assert {"seq", "sim_time", "realtime_factor", "server", "robot_count", "collisions",
                "robots"} <= set(frame)


@pytest.mark.system
def test_snapshot_writes_a_png(sim, tmp_path):
    endpoint, session, _ = sim
    spawned(session, id="posing", pose=Pose(2.0, 6.0, 1.0))
    try:
        out = tmp_path / "view.png"
        run = run_view("-e", endpoint, "--snapshot", str(out))
        assert run.returncode == 0, run.stderr
        data = out.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 1000
        assert "wrote" in run.stderr
    finally:
        ask(session, keys.delete_key(P), DeleteRequest("posing"))


@pytest.mark.system
def test_snapshot_without_a_simulator_exits_2_with_one_line(tmp_path):
    run = run_view("-e", free_endpoint(), "--snapshot", str(tmp_path / "x.png"),
                   "--snapshot-timeout", "1")
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --snapshot: no simulator"), lines
    assert not (tmp_path / "x.png").exists()


@pytest.mark.system
def test_http_port_in_use_exits_2_with_one_line():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = run_view("-e", free_endpoint(), "--http", f"127.0.0.1:{port}", timeout=20)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --http: "), lines
    assert run.stdout == ""


@pytest.mark.system
def test_viewer_waits_for_the_server_and_survives_its_restart(tmp_path):
    endpoint = free_endpoint()
    viewer = Viewer(endpoint, tmp_path / "viewer.log")  # no simulator yet
    servers = []
    try:
        assert viewer.request("GET", "/healthz")[2] == b"ok"
        assert viewer.get_json("/api/map")[0] == 404
        assert viewer.scene()["server"] is False

        def start(map_name):
            child = wallsim("server", "--map", str(MAPS / map_name), "-l", endpoint,
                            log=tmp_path / f"server-{len(servers)}.log")
            servers.append(child)
            return child

        def map_name():
            code, world = viewer.get_json("/api/map")
            return world["name"] if code == 200 else None

        first = start("d.yaml")
        viewer.eventually(lambda: map_name() == "d", "the first map never came", 20.0)
        viewer.frame_where(lambda f: f["server"] is True)
        stop_process(first)
        viewer.frame_where(lambda f: f["server"] is False, timeout=10.0)
        start("dd.yaml")
        viewer.eventually(lambda: map_name() == "dd", "the second map never came", 20.0)
        with viewer.events() as next_event:  # a new client gets the new map first
            next_event()
            event, data, _ = next_event()
            assert event == "map" and _strict_json(data)["name"] == "dd"
        viewer.frame_where(lambda f: f["server"] is True)
        code, took = viewer.stop(signal.SIGINT)
        assert code == 0 and took < 5.0, (code, took)
    finally:
        viewer.stop()
        for child in servers:
            stop_process(child)


# ---------------------------------------------------------------------- the scene alone
SONARS = RobotDescription(radius=0.25, sensors=[
    SensorDescription(name="left", pose=Pose(0.1, 0.1, 0.7854)),
    SensorDescription(name="right", pose=Pose(0.1, -0.1, -0.7854))])


def _scene_with(count: int) -> Scene:
    scene = Scene()
    ids = [f"robot{i}" for i in range(count)]
    scene.apply_status(encode(ServerStatus("d", ids, 1.0, 1.0, {})), time.monotonic())
    for robot_id in ids:
        scene.set_description(robot_id, encode(SONARS))
    return scene


def _feed(scene: Scene, count: int, t: float) -> None:
    for i in range(count):
        robot_id = f"robot{i}"
        scene.on_odom(robot_id, encode(Odometry(t, 0, 1.0 + i * 1e-3, 2.0, 0.5, 0.3, 0.1)))
        scene.on_sonar(robot_id, "left", encode(Range(t, 0, "", 0, 0.5, 0.3, 3.0, 1.25)))
        scene.on_sonar(robot_id, "right", encode(Range(t, 0, "", 0, 0.5, 0.3, 3.0,
                                                       math.inf if i % 2 else -math.inf)))


def test_frames_are_json_safe_with_flags_for_infinite_readings():
    scene = _scene_with(2)
    _feed(scene, 2, 1.0)
    frame = _strict_json(scene.frame_json())
    first, second = frame["robots"]
    assert first["radius"] == 0.25 and first["x"] == 1.0
    left, right = first["sonars"]
    assert (left["range"], left["hit"], left["too_close"]) == (1.25, True, False)
    assert (right["range"], right["hit"], right["too_close"]) == (None, False, True)  # -inf
    right = second["sonars"][1]
    assert (right["range"], right["hit"], right["too_close"]) == (None, False, False)  # +inf
    assert frame["robot_count"] == 2 and frame["server"] is True


def test_a_frame_of_1000_robots_carries_every_robot_after_every_change():
    """(Its cost is measured by the viewer benchmark, not asserted here.)"""
    scene = _scene_with(1000)
    _feed(scene, 1000, 1.0)
    scene.frame_json()
    for step in range(3):
        _feed(scene, 1000, 2.0 + step)  # every robot changed: the worst case
        frame = _strict_json(scene.frame_json())
        assert frame["robot_count"] == 1000 and len(frame["robots"]) == 1000
        assert all(r["stamp"] == 2.0 + step for r in frame["robots"])


def test_frames_carry_the_controllers_mode_and_nothing_guessed():
    scene = _scene_with(3)
    _feed(scene, 3, 1.0)
    scene.on_state("robot0", encode(RobotState(1.0, "found_wall", "left", "band", "following")))
    scene.on_state("robot1", encode(RobotState(1.0, "lost", None, None, "searching")))
    scene.on_state("robot2", encode(RobotState(1.0, "band", "left", "band", "dancing")))
    robots = {r["id"]: r for r in _strict_json(scene.frame_json())["robots"]}
    assert robots["robot0"]["mode"] == "following"   # whatever the behaviour's name
    assert robots["robot1"]["mode"] == "searching"
    assert robots["robot2"]["mode"] is None           # not a mode: not shown as one


def test_frames_say_what_each_robot_last_bumped_into_and_where():
    scene = _scene_with(3)
    _feed(scene, 3, 1.0)
    scene.on_collision("robot0", encode(Collision(1.5, 2.0, 3.0, 1, "robot1")))
    scene.on_collision("robot1", encode(Collision(1.5, 2.4, 3.0, 4, "wall")))
    scene.on_collision("robot1", encode(Collision(1.6, math.nan, 3.0, 5, "wall")))  # no place
    scene.on_collision("robot2", encode(Collision(1.7, 1.0, 1.0, 1)))  # an older server
    robots = {r["id"]: r for r in _strict_json(scene.frame_json())["robots"]}
    assert robots["robot0"]["bump"] == {"hit": "robot1", "x": 2.0, "y": 3.0, "stamp": 1.5}
    assert robots["robot1"]["bump"] == {"hit": "wall", "x": 2.4, "y": 3.0, "stamp": 1.5}
    assert robots["robot1"]["collisions"] == 5
    assert robots["robot2"]["bump"]["hit"] is None
    scene.on_clock(encode(Clock(2.0, 1.0)))
    scene.on_clock(encode(Clock(0.5, 1.0)))  # time went back: a new world, no old bumps
    robots = {r["id"]: r for r in _strict_json(scene.frame_json())["robots"]}
    assert all(r["bump"] is None and r["collisions"] == 0 for r in robots.values())


def test_frames_carry_the_faults_in_force_from_the_status_for_those_robots_only():
    from common.messages import SensorFault
    scene = _scene_with(3)
    _feed(scene, 3, 1.0)
    ids = ["robot0", "robot1", "robot2"]
    faults = {"robot0": [SensorFault("left", "silent", 30.0)],
              "robot1": [SensorFault("right", "noisy", 0.0, 0.25),
                         SensorFault("x" * 500, "silent", 0.0),      # not well formed: left out
                         SensorFault("left", "stuck", math.inf)],
              "ghost": [SensorFault("left", "silent")]}              # not listed: ignored
    scene.apply_status(encode(ServerStatus("d", ids, 2.0, 1.0, {}, faults)), time.monotonic())
    robots = {r["id"]: r for r in _strict_json(scene.frame_json())["robots"]}
    assert robots["robot0"]["faults"] == [{"sensor": "left", "kind": "silent", "at": 30.0,
                                           "arg": None}]
    assert robots["robot1"]["faults"] == [{"sensor": "right", "kind": "noisy", "at": 0.0,
                                           "arg": 0.25}]
    assert "faults" not in robots["robot2"]  # no fault: its frame as before
    scene.apply_status(encode(ServerStatus("d", ids, 3.0, 1.0, {})), time.monotonic())
    robots = {r["id"]: r for r in _strict_json(scene.frame_json())["robots"]}
    assert not any("faults" in r for r in robots.values())  # cleared


def test_the_snapshot_colours_bodies_by_mode_as_the_page_does(tmp_path):
    from PIL import Image

    from viewer.snapshot import COLOURS, render

    world_map = {"name": "box", "bounds": [0.0, 0.0, 4.0, 4.0],
                 "segments": [[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]]}
    robots = [{"id": rid, "x": x, "y": 2.0, "theta": 0.0, "radius": 0.4, "behaviour": behaviour,
               "mode": mode, "tracked_sonar": None, "sonars": []}
              for rid, x, behaviour, mode in (("a", 1.0, "out_of_range", "following"),
                                              ("b", 3.0, "lost", "searching"))]
    frame = {"robots": robots, "robot_count": 2, "collisions": 0, "sim_time": 0.0,
             "server": True}
    out = tmp_path / "s.png"
    render(world_map, frame, out)
    image = Image.open(out).convert("RGB")
    # find the axes' data area from the black arena walls, then sample behind each centre
    pixels = np.asarray(image)
    dark = np.argwhere(pixels.sum(axis=2) < 150)
    (top, left), (bottom, right) = dark.min(axis=0), dark.max(axis=0)

    def pixel(x, y):
        col = left + (right - left) * x / 4.0
        row = bottom - (bottom - top) * y / 4.0
        return pixels[int(round(row)), int(round(col))].astype(float)

    def expected(name):
        rgb = np.array([int(COLOURS[name][i:i + 2], 16) for i in (1, 3, 5)], float)
        return 0.9 * rgb + 0.1 * 255  # drawn at alpha 0.9 over white

    assert np.abs(pixel(1.0 - 0.2, 2.0) - expected("following")).max() < 12
    assert np.abs(pixel(3.0 - 0.2, 2.0) - expected("searching")).max() < 12
