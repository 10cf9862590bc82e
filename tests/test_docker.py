"""docker/compose.yaml for real: the demo in containers, brought up and down by compose.

The image is docker/build.sh's (a Debian base made here, a wheelhouse, no network in the
build). Each test runs its own compose project with its own network (10.78.N.0/24 on the
bridge wsdemoN) and the viewer on a free port of 127.0.0.1, the only port published. The
test sees the demo as a user does, through the viewer's HTTP API (its event stream and
/api/map), and asks the server's status from inside the demo network (a Zenoh client run
with ``docker exec`` in the viewer's container). The robots are judged from odometry and
the map's geometry, not by their own account.

Needs a Docker daemon (docker/dockerd.sh starts one that leaves the firewall alone),
docker-compose or the compose plugin, and for the first build mmdebstrap: the tests skip
with the reason when one is missing. tests/test_compose.py runs the same compose file in
network namespaces where there is no daemon.
"""

from __future__ import annotations

import http.client
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from support import ROOT

pytestmark = pytest.mark.system

COMPOSE = ROOT / "docker" / "compose.yaml"
SECURE = ROOT / "docker" / "secure" / "compose.secure.yaml"
MAKE_CERTS = ROOT / "docker" / "secure" / "make-certs.sh"
BUILD = ROOT / "docker" / "build.sh"
IMAGE_UID = 10001  # the image's user (docker/Dockerfile)
SONAR_RANGE = 3.0  # the default robot's sonars; the wall follower's limits are R/8 and 7R/8
MIN_LIMIT, MAX_LIMIT = SONAR_RANGE / 8, 7 * SONAR_RANGE / 8
FAST_LINEAR = 0.4  # m/s, robot/params/wall_follower.yaml

# A Zenoh client in the demo network: the server's status, as JSON. argv[1]: a Zenoh config
# file (the secure profile's identities); without it, a plain client of tcp/router:7447.
STATUS_SCRIPT = r"""
import json, sys
import zenoh
from common import keys
from common.messages import ServerStatus, decode
if len(sys.argv) > 1:
    config = zenoh.Config.from_file(sys.argv[1])
else:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", '["tcp/router:7447"]')
config.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(config) as session:
    for reply in session.get(keys.status_key(keys.DEFAULT_PREFIX), timeout=5):
        if reply.ok is not None:
            status = decode(reply.ok.payload.to_bytes(), ServerStatus)
            print(json.dumps({"map": status.map, "robots": status.robots,
                              "sim_time": status.sim_time, "rejected": status.rejected}))
            break
    else:
        sys.exit("the server did not answer its status query")
"""


# ------------------------------------------------------------------------ the engine
def compose_command() -> list[str] | None:
    if shutil.which("docker") and subprocess.run(
            ["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


def engine_problem() -> str | None:
    """None when a daemon answers and compose is installed, else why not."""
    if shutil.which("docker") is None:
        return "no docker command (apt-get install docker.io)"
    if compose_command() is None:
        return "neither `docker compose` nor docker-compose (apt-get install docker-compose)"
    done = subprocess.run(["docker", "version", "--format", "{{.Server.Version}}"],
                          capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or ["no answer"]
        return (f"no Docker daemon answers ({lines[-1]}): start one with "
                "`docker/dockerd.sh start` (as root)")
    return None


@pytest.fixture(scope="module")
def image() -> str:
    """wallsim:latest, built by docker/build.sh (cached: seconds once built)."""
    problem = engine_problem()
    if problem:
        pytest.skip(problem)
    done = subprocess.run(["bash", str(BUILD)], capture_output=True, text=True, timeout=1200,
                          env={**os.environ, "PYTHON": sys.executable},
                          stdin=subprocess.DEVNULL)
    if done.returncode != 0 and "is not installed" in done.stderr:
        pytest.skip(done.stderr.strip().splitlines()[-1])
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout.strip().splitlines()[-1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_subnet() -> int:
    """N for 10.78.N.0/24 and the bridge wsdemoN, used by nothing on this machine."""
    routes = subprocess.run(["ip", "-4", "route"], capture_output=True, text=True).stdout
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    for n in random.sample(range(1, 255), 254):
        if f"10.78.{n}." not in routes and f" wsdemo{n}:" not in links and \
                f" wsdemo{n}@" not in links:
            return n
    raise RuntimeError("no free 10.78.N.0/24")


class Compose:
    """One compose project of its own: its files, its network, its viewer port."""

    def __init__(self, *files: Path, **env: str):
        self.files = files
        self.project = f"wstest{uuid.uuid4().hex[:6]}"
        self.port = free_port()
        n = free_subnet()
        self.bridge = f"wsdemo{n}"
        self.env = {**os.environ, "COMPOSE_PROJECT_NAME": self.project,
                    "WALLSIM_VIEWER_PORT": str(self.port), "WALLSIM_SUBNET": f"10.78.{n}.0/24",
                    "WALLSIM_BRIDGE": self.bridge, **env}

    def __call__(self, *argv: str, timeout: float = 180, check: bool = True):
        command = [*compose_command(), *(a for f in self.files for a in ("-f", str(f))), *argv]
        done = subprocess.run(command, env=self.env, capture_output=True, text=True,
                              timeout=timeout, stdin=subprocess.DEVNULL)
        if check:
            assert done.returncode == 0, f"{' '.join(argv)}: {done.stderr[-3000:]}"
        return done

    def up(self, *argv: str) -> None:
        self("up", "--detach", "--no-build", *argv)

    def containers(self, service: str) -> list[str]:
        return self("ps", "-q", service).stdout.split()

    def status(self, config: str | None = None) -> dict:
        """The server's status, asked from inside the viewer's container."""
        viewer = self.containers("viewer")[0]
        done = subprocess.run(["docker", "exec", "-i", viewer, "python", "-",
                               *([config] if config else [])], input=STATUS_SCRIPT,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    def logs(self) -> str:
        return self("logs", "--no-color", "--tail", "40", check=False, timeout=60).stdout

    def down(self) -> None:
        self("down", "--volumes", "--remove-orphans", "--timeout", "10", check=False)

    def leftovers(self) -> dict[str, list[str]]:
        label = f"label=com.docker.compose.project={self.project}"
        found = {kind: subprocess.run(["docker", *command, "--filter", label, "-q"],
                                      capture_output=True, text=True).stdout.split()
                 for kind, command in (("containers", ["ps", "-a"]),
                                       ("networks", ["network", "ls"]),
                                       ("volumes", ["volume", "ls"]))}
        link = subprocess.run(["ip", "link", "show", self.bridge], capture_output=True)
        found["bridge"] = [self.bridge] if link.returncode == 0 else []
        return {kind: names for kind, names in found.items() if names}


@pytest.fixture
def demo(image):
    project = Compose(COMPOSE)
    try:
        yield project
    finally:
        project.down()


# ------------------------------------------------------------------------ the viewer
class Frames:
    """The viewer's event stream (GET /events): each frame, as it comes."""

    def __init__(self, port: int, timeout: float = 120):
        deadline = time.monotonic() + timeout
        while True:  # docker-proxy accepts at once, and hangs up until the viewer listens
            try:
                self.connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
                self.connection.request("GET", "/events")
                self.response = self.connection.getresponse()
                if self.response.status == 200:
                    break
                self.connection.close()
            except (OSError, http.client.HTTPException):
                self.connection.close()
            if time.monotonic() > deadline:
                raise TimeoutError(f"the viewer never answered on 127.0.0.1:{port}")
            time.sleep(0.2)  # polling a port that is not open yet: nothing to await
        self.last: dict | None = None
        self.map: dict | None = None

    def next(self) -> dict:
        event = None
        while True:
            line = self.response.readline()
            if not line:
                raise ConnectionError("the viewer closed its event stream")
            line = line.rstrip(b"\r\n")
            if line.startswith(b"event:"):
                event = line[6:].strip()
            elif line.startswith(b"data:") and event == b"frame":
                self.last = json.loads(line[5:])
                return self.last
            elif line.startswith(b"data:") and event == b"map":
                self.map = json.loads(line[5:])  # the viewer knows the map from here on
            elif not line:
                event = None

    def until(self, predicate, timeout: float, what: str) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            frame = self.next()
            if predicate(frame):
                return frame
        pytest.fail(f"{what}: not within {timeout:g} s; last frame: {summary(self.last)}")

    def close(self) -> None:
        self.connection.close()


def summary(frame: dict | None) -> str:
    if frame is None:
        return "none"
    robots = [(r["id"], round(r["x"], 2), round(r["y"], 2), r["behaviour"], r["collisions"])
              for r in frame["robots"]]
    return (f"server={frame['server']} sim_time={frame['sim_time']:.1f} "
            f"collisions={frame['collisions']} robots={robots}")


def get(port: int, path: str) -> bytes:
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        connection.request("GET", path)
        response = connection.getresponse()
        assert response.status == 200, (path, response.status)
        return response.read()
    finally:
        connection.close()


def get_json(port: int, path: str):
    return json.loads(get(port, path))


def ids(frame: dict) -> set[str]:
    return {robot["id"] for robot in frame["robots"]}


def wall_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Each point's distance to the nearest segment (x1, y1, x2, y2)."""
    a, b = segments[None, :, :2], segments[None, :, 2:]
    p = points[:, None, :]
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-12), 0, 1)
    return np.min(np.hypot(*(a + t[..., None] * ab - p).transpose(2, 0, 1)), axis=1)


def assert_following(frames: Frames, robots: set[str], segments: np.ndarray,
                     seconds: float = 15.0) -> None:
    """Each robot finds the wall, then for SECONDS (simulated) keeps within the wall
    follower's limits of it, drives on, and never touches it."""
    in_band: set[str] = set()

    def all_in_band(frame: dict) -> bool:
        in_band.update(r["id"] for r in frame["robots"] if r["behaviour"] == "band")
        return robots <= in_band

    frame = frames.until(all_in_band, 90, f"{sorted(robots)} reaching the wall's band")
    start = frame["sim_time"]
    tracks: dict[str, dict[float, tuple[float, float]]] = {r: {} for r in robots}
    deadline = time.monotonic() + 3 * seconds + 30
    while frame["sim_time"] < start + seconds:
        for robot in frame["robots"]:
            if robot["id"] in robots:
                tracks[robot["id"]][robot["stamp"]] = (robot["x"], robot["y"])
                assert robot["collisions"] == 0, summary(frame)
        assert frame["collisions"] == 0, summary(frame)
        assert time.monotonic() < deadline, f"the simulation stalled: {summary(frame)}"
        frame = frames.next()
    for robot_id, track in tracks.items():
        stamps = sorted(track)
        xy = np.array([track[s] for s in stamps])
        distance = wall_distance(xy, segments)
        within = np.mean((distance >= MIN_LIMIT) & (distance <= MAX_LIMIT))
        travelled = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        span = stamps[-1] - stamps[0]
        assert within >= 0.9, f"{robot_id}: {within:.0%} of the time within the limits"
        assert travelled >= 0.5 * FAST_LINEAR * span, f"{robot_id}: {travelled:.1f} m in {span:.0f} s"


# ------------------------------------------------------------------------ the tests
def test_the_compose_demo_runs_scales_survives_a_server_crash_and_comes_down_clean(demo):
    demo.up()
    frames = Frames(demo.port)
    try:
        first = frames.until(lambda f: f["server"] and f["robot_count"] == 2
                             and frames.map is not None, 120,
                             "the server, its map and both robots in the viewer")
        assert b"<html" in get(demo.port, "/").lower()  # the page ships in the wheel
        segments = np.array(get_json(demo.port, "/api/map")["segments"], dtype=float)
        assert len(segments) > 0
        assert_following(frames, ids(first), segments)
        status = demo.status()
        assert status["map"] == "dd" and set(status["robots"]) == ids(first), status

        demo.up("--no-recreate", "--scale", "robot-left=3")
        scaled = frames.until(lambda f: f["robot_count"] == 4, 120, "four robots")
        assert ids(first) < ids(scaled)
        assert len(demo.containers("robot-left")) == 3
        assert set(demo.status()["robots"]) == ids(scaled)
        # driven by their clients: moving, or bumping (a collision is a commanded move that
        # a body blocked: two paper robots that meet head-on in the left corridor block
        # each other for good, which the paper's controller cannot undo; docs/results.md)
        driven: set[str] = set()
        frames.until(lambda f: driven.update(r["id"] for r in f["robots"]
                                             if r["linear"] > 0 or r["collisions"] > 0)
                     or driven == ids(scaled), 60, "the new robots driving")

        # the server's process dies (no `docker kill`, which counts as stopped on purpose):
        # its restart policy starts it again, and the robots spawn their bodies again
        server = demo.containers("server")[0]
        pid = int(subprocess.check_output(
            ["docker", "inspect", "--format", "{{.State.Pid}}", server], text=True))
        before = frames.next()["sim_time"]
        os.kill(pid, signal.SIGKILL)
        frames.until(lambda f: f["sim_time"] < before, 120, "the restarted server's clock")
        # every robot listed again, with odometry from the new world (its clock restarted)
        back = frames.until(lambda f: f["server"] and ids(f) == ids(scaled) and all(
                                r["stamp"] < before for r in f["robots"]), 120,
                            "every robot back after the server's restart")
        restarts = subprocess.check_output(
            ["docker", "inspect", "--format", "{{.RestartCount}}", server], text=True)
        assert int(restarts) == 1
        spawned_at = {r["id"]: (r["x"], r["y"]) for r in back["robots"]}
        moved: set[str] = set()

        def all_moved(frame: dict) -> bool:
            assert ids(frame) == ids(scaled), summary(frame)
            moved.update(r["id"] for r in frame["robots"]
                         if np.hypot(r["x"] - spawned_at[r["id"]][0],
                                     r["y"] - spawned_at[r["id"]][1]) > 0.2)
            return moved == ids(scaled)

        frames.until(all_moved, 60, "every robot driving again")
        assert set(demo.status()["robots"]) == ids(scaled)
    except BaseException:
        print(demo.logs())
        raise
    finally:
        frames.close()
    demo.down()
    assert demo.leftovers() == {}


def make_certs(out: Path, seen_as: str, *names: str) -> Path:
    done = subprocess.run(["bash", str(MAKE_CERTS), str(out), *names], capture_output=True,
                          text=True, timeout=60, env={**os.environ, "WALLSIM_SECURE_DIR": seen_as})
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.skipif(shutil.which("openssl") is None, reason="make-certs.sh needs openssl")
def test_the_secure_profile_runs_and_refuses_a_robot_with_a_foreign_certificate(image, tmp_path):
    certs = make_certs(tmp_path / "secure", "/secure", "server", "viewer", "robot1", "robot2",
                       "robot3")
    # robot3's own password and the profile's CA, but a certificate from another CA
    foreign = make_certs(tmp_path / "foreign", "/foreign", "robot3")
    wrong = (certs / "robot3.json5").read_text()
    wrong = wrong.replace("/secure/robot3.pem", "/foreign/robot3.pem")
    wrong = wrong.replace("/secure/robot3.key", "/foreign/robot3.key")
    assert wrong.count("/foreign/") == 2
    (foreign / "robot3-wrong.json5").write_text(wrong)
    for folder in (certs, foreign):  # the keys are mode 600: the image's user owns them
        for path in (folder, *folder.iterdir()):
            os.chown(path, IMAGE_UID, IMAGE_UID)
    demo = Compose(COMPOSE, SECURE, WALLSIM_SECURE_OUT=str(certs),
                   WALLSIM_UID=str(IMAGE_UID), WALLSIM_GID=str(IMAGE_UID))
    frames = None
    try:
        demo.up()
        frames = Frames(demo.port)
        first = frames.until(lambda f: f["server"] and ids(f) == {"robot1", "robot2"}
                             and frames.map is not None, 120,
                             "the server, its map, robot1 and robot2 in the viewer")
        segments = np.array(get_json(demo.port, "/api/map")["segments"], dtype=float)
        assert_following(frames, ids(first), segments, seconds=10.0)
        status = demo.status("/secure/viewer.json5")
        assert set(status["robots"]) == {"robot1", "robot2"}, status

        robot3 = ["robot", "--id", "robot3", "--spawn-timeout", "5"]
        refused = demo("run", "--rm", "-T", "--no-deps", "-v", f"{foreign}:/foreign:ro",
                       "robot-left", *robot3, "-c", "/foreign/robot3-wrong.json5",
                       check=False, timeout=120)
        assert refused.returncode == 2, refused.stdout + refused.stderr
        assert "cannot open a session" in refused.stdout + refused.stderr
        assert set(demo.status("/secure/viewer.json5")["robots"]) == {"robot1", "robot2"}

        # the same robot with its own certificate is let in: the certificate made the difference
        welcome = demo("run", "--detach", "-T", "--no-deps", "robot-left", *robot3,
                       "-c", "/secure/robot3.json5").stdout.split()[-1]
        frames.until(lambda f: "robot3" in ids(f), 60, "robot3 with its own certificate")
        subprocess.run(["docker", "rm", "--force", welcome], capture_output=True, timeout=60)
    except BaseException:
        print(demo.logs())
        raise
    finally:
        if frames is not None:
            frames.close()
        demo.down()
    assert demo.leftovers() == {}
