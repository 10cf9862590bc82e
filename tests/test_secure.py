"""The secure profile (docker/secure): mutual TLS, passwords and access control, for real.

The certificates, the password dictionary and the Zenoh configs come from
docker/secure/make-certs.sh, run into a temporary directory. The router is
``wallsim router -c router.json5`` and every client opens the config made for its name.
The configs name ``tls/router:7447`` (the compose service): here the router gets
``-l tls/127.0.0.1:PORT`` and the clients ``-e tls/localhost:PORT`` (the router's
certificate names localhost). The test observes the world through the viewer's identity,
which may read everything.

A put the router drops leaves nothing to wait for, so the negative checks send it first
and then something allowed along the same path (a marker), and wait for the marker:
Zenoh keeps the order of one sender's messages on one route.
"""

from __future__ import annotations

import http.client
import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from common import keys
from common.messages import (DeleteRequest, MoveRequest, Odometry, Pose, RobotState,
                             SpawnRequest, Twist, encode)
from common.session import make_config, open_session
from support import (MAPS, ROOT, Inbox, free_endpoint, query, status, stop_process,
                     wait_for_server, wallsim)

import netns

SCRIPT = ROOT / "docker" / "secure" / "make-certs.sh"
COMPOSE = ROOT / "docker" / "compose.yaml"
SECURE_COMPOSE = ROOT / "docker" / "secure" / "compose.secure.yaml"
P = keys.DEFAULT_PREFIX

pytestmark = [pytest.mark.system, pytest.mark.skipif(
    shutil.which("openssl") is None or shutil.which("bash") is None,
    reason="docker/secure/make-certs.sh needs bash and openssl (apt-get install openssl)")]


def make_certs(out: Path, *names: str) -> Path:
    done = subprocess.run(["bash", str(SCRIPT), str(out), *names], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    return make_certs(tmp_path_factory.mktemp("secure"))


class Secure:
    """A running secure router and the generated files."""

    def __init__(self, certs: Path, port: int):
        self.certs = certs
        self.endpoint = f"tls/localhost:{port}"

    def config(self, name: str, **overrides) -> zenoh.Config:
        """``name``'s generated config (mode, TLS, usrpwd), connected to this router."""
        config = make_config(None, connect=[self.endpoint],
                             config_file=self.certs / f"{name}.json5")
        for key, value in overrides.items():
            config.insert_json5(key, json.dumps(value))
        return config

    def open(self, name: str, timeout: float = 15.0, **overrides) -> zenoh.Session:
        return open_session(self.config(name, **overrides), retry_for=timeout)

    def args(self, name: str) -> list[str]:
        """The flags a wallsim command takes to run as ``name``."""
        return ["-c", str(self.certs / f"{name}.json5"), "-e", self.endpoint]

    def password(self, name: str) -> str:
        for line in (self.certs / "credentials.txt").read_text().splitlines():
            user, _, password = line.partition(":")
            if user == name:
                return password
        raise KeyError(name)


@pytest.fixture
def router(certs, tmp_path):
    port = int(free_endpoint().rsplit(":", 1)[1])
    child = wallsim("router", "-c", str(certs / "router.json5"), "-l", f"tls/127.0.0.1:{port}",
                    log=tmp_path / "router.log")
    try:
        secure = Secure(certs, port)
        secure.open("viewer").close()  # it accepts sessions
        yield secure
    finally:
        stop_process(child)


@pytest.fixture
def server(router, tmp_path):
    """A secure wallsim server, and a session with the viewer's identity that watches it."""
    child = wallsim("server", "--map", str(MAPS / "d.yaml"), "--realtime-factor", "4",
                    *router.args("server"), log=tmp_path / "server.log")
    viewer = None
    try:
        viewer = router.open("viewer")
        wait_for_server(viewer)
        yield router, viewer
    finally:
        if viewer is not None:
            viewer.close()
        stop_process(child)


def until(predicate, timeout: float = 10.0, what: str = "the condition"):
    """Poll ``predicate`` (a query, a channel) until it returns something truthy."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.01)


def matching(publisher: zenoh.Publisher) -> zenoh.Publisher:
    """The publisher, once the router has told it of a subscriber (before, a put is dropped)."""
    until(lambda: publisher.matching_status.matching, what=f"a subscriber of "
          f"{publisher.key_expr}")
    return publisher


def spawn(session: zenoh.Session, robot_id: str, x: float, y: float, theta: float) -> None:
    """A robot spawns its own body, on its own key (the shared key is denied to robots)."""
    answer = query(session, keys.robot_spawn_key(P, robot_id),
                   SpawnRequest(id=robot_id, pose=Pose(x, y, theta)))
    assert answer is not None and answer[0] == "ok", answer


def delete(session: zenoh.Session, robot_id: str):
    return query(session, keys.robot_delete_key(P, robot_id), b"")


# ---------------------------------------------------------------------- (a)
def test_a_robot_with_its_certificate_and_password_spawns_and_drives(server, tmp_path):
    secure, viewer = server
    odom = Inbox(viewer, keys.odom_key(P, "robot1"), Odometry)
    states = Inbox(viewer, keys.any_robot(P, "state"), RobotState)
    robot = wallsim("robot", "--id", "robot1", "--spawn-timeout", "20", *secure.args("robot1"),
                    log=tmp_path / "robot.log")
    try:
        _, first = odom.next(timeout=20)
        _, moved = odom.until(lambda o: math.hypot(o.x - first.x, o.y - first.y) > 0.1
                              and o.linear > 0.05, timeout=20)
        assert moved.stamp > first.stamp
        key, _ = states.next(timeout=10)  # the robot's own state reaches a reader
        assert key == keys.state_key(P, "robot1")
        assert status(viewer).robots == ["robot1"]
    finally:
        assert stop_process(robot) == 0, (tmp_path / "robot.log").read_text()
    # on exit it deleted its body (a delete query: allowed to a robot)
    until(lambda: status(viewer).robots == [], what="the robot's body to go")


# ---------------------------------------------------------------------- (b)
def test_a_wrong_password_is_refused(router, tmp_path):
    with pytest.raises(zenoh.ZError):
        zenoh.open(router.config("robot1", **{"transport/auth/usrpwd/password": "guess"}))
    with pytest.raises(zenoh.ZError):  # an unknown user, with a valid certificate
        zenoh.open(router.config("robot1", **{"transport/auth/usrpwd/user": "mallory"}))
    text = (router.certs / "robot1.json5").read_text()
    wrong = tmp_path / "robot1-wrong.json5"
    wrong.write_text(text.replace(router.password("robot1"), "0" * 48))
    done = subprocess.run([sys.executable, "-m", "lab.cli", "robot", "--id", "robot1",
                           "--spawn-timeout", "1", "-c", str(wrong), "-e", router.endpoint],
                          cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: zenoh: cannot open a session"), lines


# ---------------------------------------------------------------------- (c)
def test_a_client_without_credentials_cannot_connect_or_do_anything(router, tmp_path):
    certs = router.certs
    ca = str(certs / "ca.pem")
    refused = {
        "plain tcp": make_config("client", connect=[router.endpoint.replace("tls/localhost",
                                                                             "tcp/127.0.0.1")]),
        "tls, no certificate, no password": make_config("client", connect=[router.endpoint]),
        "no password": router.config("robot1", **{"transport/auth": {}}),
        "no certificate": router.config("robot1", **{"transport/link/tls": {
            "root_ca_certificate": ca}}),
        "mTLS off": router.config("robot1", **{"transport/link/tls/enable_mtls": False}),
    }
    refused["tls, no certificate, no password"].insert_json5(
        "transport/link/tls/root_ca_certificate", json.dumps(ca))
    other = make_certs(tmp_path / "other-ca", "robot1")  # the same name, another CA
    refused["a certificate from another CA"] = router.config("robot1", **{
        "transport/link/tls/connect_certificate": str(other / "robot1.pem"),
        "transport/link/tls/connect_private_key": str(other / "robot1.key")})
    for what, config in refused.items():
        try:
            zenoh.open(config).close()
        except zenoh.ZError:
            continue
        pytest.fail(f"{what}: the session opened")

    # robot1's password with robot2's certificate: it connects, but matches no subject
    server = router.open("server")
    try:
        answer = server.declare_queryable(  # noqa: F841 (kept: dropping it undeclares it)
            keys.any_robot(P, "spawn"), lambda q: (q.reply(str(q.key_expr), b""), q.drop()))
        robot1 = router.open("robot1")
        try:  # the real robot1 is answered
            until(lambda: query(robot1, keys.robot_spawn_key(P, "robot1"), timeout=2.0),
                  what="a spawn reply")
        finally:
            robot1.close()
        mixed = zenoh.open(router.config("robot1", **{
            "transport/link/tls/connect_certificate": str(certs / "robot2.pem"),
            "transport/link/tls/connect_private_key": str(certs / "robot2.key")}))
        try:
            for robot_id in ("robot1", "robot2"):
                assert query(mixed, keys.robot_spawn_key(P, robot_id), timeout=2.0) is None
        finally:
            mixed.close()
    finally:
        server.close()


# ---------------------------------------------------------------------- (d)
def test_a_robot_cannot_drive_another_robots_body(server):
    secure, viewer = server
    robot1, robot2 = secure.open("robot1"), secure.open("robot2")
    try:
        spawn(robot2, "robot2", 2.25, 7.0, math.pi / 2)  # spawned, never driven
        spawn(robot1, "robot1", 9.5, 3.0, math.pi / 2)   # free floor ahead
        odom1 = Inbox(viewer, keys.odom_key(P, "robot1"), Odometry)
        odom2 = Inbox(viewer, keys.odom_key(P, "robot2"), Odometry)
        _, still = odom2.next()
        # Both publishers know of the server's subscriber, so robot1 does send both puts:
        # it is the router that must drop the one on robot2's key.
        theirs = matching(robot1.declare_publisher(keys.cmd_vel_key(P, "robot2")))
        mine = matching(robot1.declare_publisher(keys.cmd_vel_key(P, "robot1")))
        # a malformed command would be counted, had it reached the server; the marker after
        # it (a non-finite command on robot1's own key) is counted under another reason
        theirs.put(b"\xc1")
        mine.put(encode(Twist(math.nan, 0.0)))
        rejected = until(lambda: (r := status(viewer).rejected).get("non_finite") and r,
                         what="robot1's own non-finite command to be counted")
        assert "malformed" not in rejected and "unknown_robot" not in rejected, rejected
        # a real command for robot2, then one for robot1: robot1 moves, robot2 does not
        for _ in range(5):
            theirs.put(encode(Twist(0.5, 1.0)))
            mine.put(encode(Twist(0.3, 0.0)))
        _, moving = odom1.until(lambda o: o.linear > 0.05)
        _, later = odom2.until(lambda o: o.stamp >= moving.stamp + 0.2)
        for odom in (later, *[v for _, v in list(odom2.queue.queue)]):
            assert odom.linear == 0.0 and odom.angular == 0.0, odom
        assert math.hypot(later.x - still.x, later.y - still.y) < 1e-9
        assert abs(later.theta - still.theta) < 1e-9
        assert delete(robot2, "robot2")[0] == "ok"
        assert delete(robot1, "robot1")[0] == "ok"
    finally:
        robot1.close()
        robot2.close()


# ---------------------------------------------------------------------- (d')
def test_a_robot_cannot_delete_move_or_take_another_robots_body(server):
    """Issue 12: robot1 could delete robot2's body and spawn its own "robot2" through the
    shared keys. Now robots ask on their own keys only, and the server refuses a payload
    that names another id."""
    secure, viewer = server
    robot1, robot2 = secure.open("robot1"), secure.open("robot2")
    try:
        spawn(robot2, "robot2", 2.25, 7.0, math.pi / 2)
        spawn(robot1, "robot1", 9.5, 3.0, math.pi / 2)
        before = status(viewer).rejected
        # the router drops these: no reply at all, and nothing reaches the server
        for key, payload in (
                (keys.delete_key(P), DeleteRequest("robot2")),
                (keys.robot_delete_key(P, "robot2"), b""),
                (keys.move_key(P), MoveRequest("robot2", Pose(2.25, 8.0, 0.0))),
                (keys.robot_move_key(P, "robot2"), MoveRequest("robot2", Pose(2.25, 8.0, 0.0))),
                (keys.spawn_key(P), SpawnRequest(id="robot3")),
                (keys.robot_spawn_key(P, "robot3"), SpawnRequest(id="robot3"))):
            assert query(robot1, key, payload, timeout=2.0) is None, key
        # its own keys, with another robot's id in the payload: refused by the server
        for key, payload in (
                (keys.robot_delete_key(P, "robot1"), DeleteRequest("robot2")),
                (keys.robot_move_key(P, "robot1"), MoveRequest("robot2", Pose(2.25, 8.0, 0.0))),
                (keys.robot_spawn_key(P, "robot1"), SpawnRequest(id="robot2"))):
            kind, data = query(robot1, key, payload)
            assert kind == "err" and b"differ" in data, (key, data)
        assert sorted(status(viewer).robots) == ["robot1", "robot2"]
        after = status(viewer).rejected
        assert {k: after[k] - before.get(k, 0) for k in after if after[k] != before.get(k, 0)} \
            == {"delete": 1, "move": 1, "spawn": 1}
        # robot1 may move and delete its own body; robot2, once gone, may come back
        answer = query(robot1, keys.robot_move_key(P, "robot1"),
                       MoveRequest("robot1", Pose(9.5, 4.0, 0.0)))
        assert answer is not None and answer[0] == "ok", answer
        assert delete(robot2, "robot2")[0] == "ok"
        assert query(robot1, keys.robot_spawn_key(P, "robot1"), SpawnRequest(id="robot2"),
                     timeout=2.0)[0] == "err"  # still not robot2's to take
        spawn(robot2, "robot2", 2.25, 7.0, math.pi / 2)
        assert delete(robot2, "robot2")[0] == "ok"
        assert delete(robot1, "robot1")[0] == "ok"
    finally:
        robot1.close()
        robot2.close()


# ---------------------------------------------------------------------- (e)
def test_the_viewer_reads_but_cannot_change_the_world(server):
    secure, viewer = server
    robot2 = secure.open("robot2")
    try:
        spawn(robot2, "robot2", 2.25, 7.0, math.pi / 2)
        assert query(viewer, keys.spawn_key(P), SpawnRequest(id="intruder")) is None
        assert query(viewer, keys.spawn_key(P), b"") is None
        assert query(viewer, keys.delete_key(P), DeleteRequest("robot2")) is None
        assert query(viewer, keys.move_key(P),
                     MoveRequest("robot2", Pose(2.25, 8.0, 0.0))) is None
        assert query(viewer, keys.reset_key(P), b"") is None
        for key in (keys.robot_spawn_key(P, "intruder"), keys.robot_delete_key(P, "robot2"),
                    keys.robot_move_key(P, "robot2")):
            assert query(viewer, key, b"") is None, key
        assert status(viewer).robots == ["robot2"]  # nothing spawned, nothing deleted
        # what it may ask
        for key in (keys.map_key(P), keys.description_key(P, "robot2"),
                    keys.any_robot(P, "description")):
            answer = query(viewer, key)
            assert answer is not None and answer[0] == "ok", key
        assert delete(robot2, "robot2")[0] == "ok"
    finally:
        robot2.close()


# ---------------------------------------------------------------------- the whole matrix
class FakeServer:
    """A session with the server's identity: the world's queryables (each answers with
    b"server") and its subscribers, all on FIFO channels so that arrival order shows."""

    QUERYABLES = (keys.map_key(P), keys.spawn_key(P), keys.delete_key(P), keys.move_key(P),
                  keys.status_key(P), keys.reset_key(P), keys.any_robot(P, "description"),
                  keys.any_robot(P, "spawn"), keys.any_robot(P, "delete"),
                  keys.any_robot(P, "move"), keys.any_robot(P, "faults"))

    def __init__(self, session: zenoh.Session):
        self.session = session
        fifo = zenoh.handlers.FifoChannel
        self.queryables = [session.declare_queryable(k, fifo(256)) for k in self.QUERYABLES]
        self.asked: list[str] = []
        self.cmd = session.declare_subscriber(keys.any_robot(P, "cmd_vel"), fifo(256))
        self.alive = session.liveliness().declare_subscriber(keys.any_alive(P), fifo(256))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            idle = True
            for queryable in self.queryables:
                while (q := queryable.try_recv()) is not None:
                    idle = False
                    with q:
                        self.asked.append(str(q.key_expr))
                        key = str(q.key_expr)
                        q.reply(key.replace("*", "robot1"), b"server")
            if idle:
                self._stop.wait(0.002)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def replies(session: zenoh.Session, key: str) -> list[bytes]:
    """Every reply, from every queryable (by default a query reaches only the best one)."""
    return sorted(r.ok.payload.to_bytes() if r.ok is not None else b"error"
                  for r in session.get(key, timeout=3.0, target=zenoh.QueryTarget.ALL,
                                       consolidation=zenoh.ConsolidationMode.NONE))


def test_each_identity_may_do_exactly_its_part(router):
    names = ("server", "viewer", "robot1", "robot2")
    sessions = {name: router.open(name) for name in names}
    server, viewer, robot1, robot2 = (sessions[n] for n in names)
    fake = FakeServer(server)
    try:
        # queries: who may ask what (a refused query ends at once, without a reply)
        allowed = {"viewer": {keys.map_key(P), keys.status_key(P),
                              keys.description_key(P, "robot1"), keys.any_robot(P, "description")},
                   "robot1": {keys.robot_spawn_key(P, "robot1"), keys.robot_delete_key(P, "robot1"),
                              keys.robot_move_key(P, "robot1"),
                              keys.description_key(P, "robot1"),  # is its body still there?
                              keys.faults_key(P, "robot1")}}  # its own faults only
        asks = [*FakeServer.QUERYABLES, keys.description_key(P, "robot1"), f"{P}/**",
                f"{P}/robots/*", *[f(P, robot_id) for robot_id in ("robot1", "robot2")
                                   for f in (keys.robot_spawn_key, keys.robot_delete_key,
                                             keys.robot_move_key, keys.faults_key)]]
        for who, may in allowed.items():
            for key in asks:
                expected = [b"server"] if key in may else []
                assert replies(sessions[who], key) == expected, (who, key)

        # a queryable declared by anyone but the server is refused. A query never goes back
        # to the session that asked, so others ask; and before they do, each impostor
        # declares a subscriber that the server sees: the router handles one link in order,
        # so by then it has handled the queryable declared before it.
        fakes = [robot2.declare_queryable(keys.any_robot(P, "spawn"), lambda q: q.reply(
                     str(q.key_expr), b"robot2")),
                 robot2.declare_subscriber(keys.sonar_key(P, "robot2", "mark")),
                 viewer.declare_queryable(keys.status_key(P), lambda q: q.reply(
                     keys.status_key(P), b"viewer")),
                 viewer.declare_subscriber(keys.clock_key(P))]
        marks = [matching(server.declare_publisher(keys.sonar_key(P, "robot2", "mark"))),
                 matching(server.declare_publisher(keys.clock_key(P)))]
        viewer2 = router.open("viewer")
        try:
            assert replies(robot1, keys.robot_spawn_key(P, "robot1")) == [b"server"]
            assert replies(viewer2, keys.status_key(P)) == [b"server"]
        finally:
            viewer2.close()
        for entity in (*fakes, *marks):
            entity.undeclare()

        # cmd_vel: only a robot's own reaches the server (marker: robot1's own, after)
        theirs = matching(robot1.declare_publisher(keys.cmd_vel_key(P, "robot2")))
        mine = matching(robot1.declare_publisher(keys.cmd_vel_key(P, "robot1")))
        theirs.put(b"robot1 for robot2")
        mine.put(b"robot1 for robot1")
        sample = until(fake.cmd.try_recv, what="robot1's command")
        assert sample.payload.to_bytes() == b"robot1 for robot1"
        # the viewer publishes nothing (marker: its status query, after, on the same route)
        viewer.put(keys.cmd_vel_key(P, "robot1"), b"viewer")
        viewer.put(keys.cmd_vel_key(P, "robot2"), b"viewer")
        assert replies(viewer, keys.status_key(P)) == [b"server"]
        assert fake.cmd.try_recv() is None

        # sonars: a robot hears its own only (marker: robot2's own, published after; the
        # spy was declared before it, on the same link)
        spy = robot2.declare_subscriber(keys.sonar_key(P, "robot1", "*"),
                                        zenoh.handlers.FifoChannel(16))
        own2 = robot2.declare_subscriber(keys.sonar_key(P, "robot2", "*"),
                                         zenoh.handlers.FifoChannel(16))
        own1 = robot1.declare_subscriber(keys.sonar_key(P, "robot1", "*"),
                                         zenoh.handlers.FifoChannel(16))
        sonar1 = matching(server.declare_publisher(keys.sonar_key(P, "robot1", "left")))
        sonar2 = matching(server.declare_publisher(keys.sonar_key(P, "robot2", "left")))
        sonar1.put(b"1")
        sonar2.put(b"2")
        until(own2.try_recv, what="robot2's sonar")
        assert spy.try_recv() is None
        until(own1.try_recv, what="robot1's sonar")

        # what the world's readers see of a robot: its state, never forged world data
        everything = viewer.declare_subscriber(f"{P}/**", zenoh.handlers.FifoChannel(256))
        state = matching(robot1.declare_publisher(keys.state_key(P, "robot1")))
        for forged in (keys.odom_key(P, "robot1"), keys.sonar_key(P, "robot1", "left"),
                       keys.collision_key(P, "robot1"), keys.clock_key(P),
                       keys.state_key(P, "robot2"), keys.cmd_vel_key(P, "robot2")):
            robot1.put(forged, b"forged")
        state.put(b"state")
        sample = until(everything.try_recv, what="robot1's state")
        assert str(sample.key_expr) == keys.state_key(P, "robot1")

        # liveliness: a robot declares its own token only (marker: its own, after)
        forged_token = robot1.liveliness().declare_token(keys.alive_key(P, "robot2"))
        token = robot1.liveliness().declare_token(keys.alive_key(P, "robot1"))
        sample = until(fake.alive.try_recv, what="robot1's token")
        assert str(sample.key_expr) == keys.alive_key(P, "robot1")
        assert sample.kind == zenoh.SampleKind.PUT
        assert forged_token and token  # kept declared until here
    finally:
        fake.close()
        for session in sessions.values():
            session.close()


# ---------------------------------------------------------------------- the script, the compose
def test_make_certs_makes_what_the_configs_name(tmp_path):
    out = make_certs(tmp_path / "made", "server", "viewer", "r7")
    names = ("router", "server", "viewer", "r7")
    for name in names:
        assert (out / f"{name}.key").stat().st_mode & 0o777 == 0o600
        verify = subprocess.run(["openssl", "verify", "-CAfile", str(out / "ca.pem"),
                                 str(out / f"{name}.pem")], capture_output=True, text=True)
        assert verify.returncode == 0, verify.stdout + verify.stderr
        subject = subprocess.run(["openssl", "x509", "-in", str(out / f"{name}.pem"), "-noout",
                                  "-subject"], capture_output=True, text=True, check=True).stdout
        assert f"CN = {name}" in subject or f"CN={name}" in subject, subject
    san = subprocess.run(["openssl", "x509", "-in", str(out / "router.pem"), "-noout", "-ext",
                          "subjectAltName"], capture_output=True, text=True, check=True).stdout
    assert "DNS:router, DNS:localhost, IP Address:127.0.0.1" in san
    credentials = dict(line.split(":", 1) for line in
                       (out / "credentials.txt").read_text().splitlines())
    assert set(credentials) == {"server", "viewer", "r7"}
    assert len(set(credentials.values())) == 3 and all(len(p) >= 32 for p in
                                                       credentials.values())
    assert (out / "credentials.txt").stat().st_mode & 0o777 == 0o600
    robot = (out / "r7.json5").read_text()
    assert credentials["r7"] in robot and f'"{out}/r7.key"' in robot
    assert "tls/router:7447" in robot
    acl = (out / "router.json5").read_text()
    assert '"wallsim/robots/r7/cmd_vel"' in acl and "robot1" not in acl
    # the paths the processes will see, for a compose volume
    elsewhere = subprocess.run(["bash", str(SCRIPT), str(tmp_path / "vol")], capture_output=True,
                               text=True, env={**os.environ, "WALLSIM_SECURE_DIR": "/secure"})
    assert elsewhere.returncode == 0, elsewhere.stderr
    assert '"/secure/robot1.key"' in (tmp_path / "vol" / "robot1.json5").read_text()
    assert '"/secure/credentials.txt"' in (tmp_path / "vol" / "router.json5").read_text()
    bad = subprocess.run(["bash", str(SCRIPT), str(tmp_path / "bad"), "router"],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "reserved" in bad.stderr


def _merged_services() -> dict:
    """docker/compose.yaml with docker/secure/compose.secure.yaml over it (commands replaced,
    environments merged, as compose does)."""
    base = yaml.safe_load(COMPOSE.read_text())["services"]
    override = yaml.safe_load(SECURE_COMPOSE.read_text())["services"]
    assert set(override) <= set(base), "the override adds no service"
    merged = {}
    for name, service in base.items():
        extra = override.get(name, {})
        merged[name] = {**service, **extra,
                        "environment": {**(service.get("environment") or {}),
                                        **(extra.get("environment") or {})}}
    return merged


def _argv(service: dict) -> list[str]:
    command = list(service.get("command", []))
    if service.get("image", "").startswith("eclipse/zenoh"):
        return ["router", *command]  # zenohd's flags are wallsim router's flags
    entrypoint = list(service.get("entrypoint", []))  # ["wallsim", "router"] for the router
    return [*entrypoint[1:], *command]


def test_the_secure_compose_profile_names_the_generated_files():
    spec = _merged_services()
    made = {"router", "server", "viewer", "robot1", "robot2"}  # make-certs.sh's defaults
    assert _argv(spec["router"])[0] == "router"  # wallsim router, or zenohd (compose.zenohd.yaml)
    for name, service in spec.items():
        argv = _argv(service)
        assert any(v.endswith(":/secure:ro") for v in service.get("volumes", [])), name
        config = argv[argv.index("-c") + 1]
        assert config.startswith("/secure/") and Path(config).stem in made, (name, config)
        assert "-e" not in argv and "-l" not in argv, "the endpoints come from the config"
        if argv[0] == "robot":
            assert argv[argv.index("--id") + 1] == Path(config).stem, "the ACL is per id"
    robots = [a[a.index("--id") + 1] for a in map(_argv, spec.values()) if a[0] == "robot"]
    assert sorted(robots) == ["robot1", "robot2"]


@pytest.mark.skipif(netns.available() is not None, reason=str(netns.available()))
def test_the_secure_compose_profile_runs(tmp_path):
    """Each service in its own network namespace, the service names resolvable: the clients
    connect to tls/router:7447 and check the router's certificate against that name."""
    out = make_certs(tmp_path / "secure")
    spec = _merged_services()
    net = netns.Network()
    processes = []
    try:
        addresses = net.service_hosts(spec)

        def start(name: str):
            argv = [a.replace("/secure/", f"{out}/") for a in _argv(spec[name])]
            env = {k: str(v) for k, v in spec[name]["environment"].items()
                   if k != "NUMBA_CACHE_DIR"}  # here: the source tree's own numba cache
            processes.append(net.wallsim(name, argv, tmp_path / f"{name}.log", env=env,
                                         cwd=ROOT))

        start("router")
        # the test, outside the namespaces, reaches the router by address, so it cannot
        # check the certificate's name (the services do)
        watcher = Secure(out, 7447)
        watcher.endpoint = f"tls/{addresses['router']}:7447"
        session = watcher.open("viewer", timeout=30,
                               **{"transport/link/tls/verify_name_on_connect": False})
        try:
            with pytest.raises(zenoh.ZError):  # names are checked: the address is not one
                zenoh.open(watcher.config("viewer"))
            start("server")
            wait_for_server(session, timeout=30)
            states = Inbox(session, keys.any_robot(P, "state"), RobotState)
            for name in spec:
                if name not in ("router", "server"):
                    start(name)
            following: set[str] = set()
            deadline = time.monotonic() + 45
            while following != {"robot1", "robot2"} and time.monotonic() < deadline:
                key, state = states.next(timeout=30)
                if state.tracked_sonar is not None:
                    following.add(keys.robot_id_of(key, P))
            assert following == {"robot1", "robot2"}
            assert status(session).rejected == {}
            # the viewer sees both robots, and may not spawn one
            viewer = addresses["viewer"]
            until(lambda: {"robot1", "robot2"} <= {r["id"] for r in json.loads(
                _http(viewer, "GET", "/api/scene")[1]).get("robots", [])},
                timeout=30, what="the viewer to show both robots")
            code, body = _http(viewer, "POST", "/api/spawn", {"x": 3.5, "y": 12.0})
            assert code == 400 and not json.loads(body)["ok"], body
            assert sorted(status(session).robots) == ["robot1", "robot2"]
        finally:
            session.close()
    finally:
        for process in reversed(processes):
            stop_process(process)
        net.close()


def _http(host: str, method: str, path: str, body: dict | None = None) -> tuple[int, bytes]:
    """One request to the viewer, retrying while it is not listening yet."""
    deadline = time.monotonic() + 30
    while True:
        try:
            connection = http.client.HTTPConnection(host, 8000, timeout=10)
            connection.request(method, path, body=json.dumps(body) if body else None,
                               headers={"Content-Type": "application/json"})
            response = connection.getresponse()
            return response.status, response.read()
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)  # polling a port that is not open yet: nothing to await
