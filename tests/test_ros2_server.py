"""``wallsim server --ros2`` on loopback, seen by a client that speaks only rmw_zenoh's format.

The client knows nothing of common/ros2.py: it reads the ROS graph from liveliness tokens
with the conformance reader (tests/ros2_conformance.py), decodes CDR with rosbags, and
drives a robot with Twists it serialises with rosbags, attachment and all.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import struct
import time

import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore
from support import (MAPS, Inbox, free_endpoint, open_client, query, run_wallsim, status,
                     stop_process, wait_for_server, wallsim)

import ros2_conformance as rc
from common import keys
from common.messages import DeleteRequest, Odometry, RobotState, SpawnRequest

pytestmark = pytest.mark.system
JAZZY = get_typestore(Stores.ROS2_JAZZY)
WAIT = 15.0
P = keys.DEFAULT_PREFIX
RANGE_HASH = "RIHS01_b42b62562e93cbfe9d42b82fe5994dfa3d63d7d5c90a317981703f7388adff3a"
ODOM_HASH = "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"


def ros_peer(endpoint: str) -> zenoh.Session:
    """An rmw_zenoh node's session: a peer that connects to the router, multicast off."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(config)


class Graph:
    """The ROS graph as a ROS context builds it: a liveliness get, then a subscriber."""

    def __init__(self, session: zenoh.Session, domain: int = 0):
        self.alive: dict[str, rc.Entity] = {}
        self.events: queue.Queue = queue.Queue()
        for reply in session.liveliness().get(f"{rc.ADMIN_SPACE}/{domain}/**", timeout=WAIT):
            key = str(reply.ok.key_expr)
            self.alive[key] = rc.parse_token(key)
        self.subscriber = session.liveliness().declare_subscriber(
            f"{rc.ADMIN_SPACE}/{domain}/**", lambda s: self.events.put((s.kind, str(s.key_expr))))

    def until(self, predicate, timeout: float = WAIT) -> None:
        """Apply token events until ``predicate(alive)`` holds."""
        deadline = time.monotonic() + timeout
        while not predicate(self.alive):
            kind, key = self.events.get(timeout=max(0.01, deadline - time.monotonic()))
            if kind == zenoh.SampleKind.PUT:
                self.alive[key] = rc.parse_token(key)  # every token must parse, strictly
            else:
                self.alive.pop(key, None)

    def topics(self, kind: str) -> set[str]:
        return {e.topic for e in self.alive.values() if e.kind == kind}


def twist_cdr(linear_x: float, angular_z: float) -> bytes:
    Twist = JAZZY.types["geometry_msgs/msg/Twist"]
    Vector3 = JAZZY.types["geometry_msgs/msg/Vector3"]
    message = Twist(linear=Vector3(linear_x, 0.0, 0.0), angular=Vector3(0.0, 0.0, angular_z))
    return bytes(JAZZY.serialize_cdr(message, "geometry_msgs/msg/Twist"))


def attachment(seq: int, gid: bytes) -> bytes:
    return struct.pack("<qqB", seq, time.time_ns(), 16) + gid


@contextlib.contextmanager
def ros2_server(tmp_path, *flags: str):
    """A ``wallsim server --ros2`` on d.yaml with ``flags``: (endpoint, a wallsim client
    session, a ROS peer session)."""
    endpoint = free_endpoint()
    child = wallsim("server", "--map", str(MAPS / "d.yaml"), "-l", endpoint, "--ros2", *flags,
                    log=tmp_path / "server.log")
    session = peer = None
    try:
        session = open_client(endpoint)
        wait_for_server(session)
        peer = ros_peer(endpoint)
        yield endpoint, session, peer
    finally:
        for s in (peer, session):
            if s is not None:
                s.close()
        stop_process(child)


@pytest.fixture
def ros_server(tmp_path):
    with ros2_server(tmp_path, "--realtime-factor", "2", "--ros-domain-id", "3",
                     "--spawn", "rosbot@1.0,7.0,0") as (endpoint, session, peer):
        yield endpoint, session, peer, tmp_path


def test_ros_tools_see_read_and_drive_a_robot(ros_server):
    endpoint, session, peer, tmp_path = ros_server
    graph = Graph(peer, domain=3)
    graph.until(lambda alive: "/rosbot/cmd_vel" in {e.topic for e in alive.values()})
    nodes = [e for e in graph.alive.values() if e.kind == "NN"]
    assert [(n.node_name, n.namespace) for n in nodes] == [("wallsim", "/")]
    assert {"/rosbot/sonar/left", "/rosbot/sonar/right", "/rosbot/odom", "/tf",
            "/clock"} <= graph.topics("MP")
    assert graph.topics("MS") == {"/rosbot/cmd_vel"}
    for entity in graph.alive.values():  # RELIABLE, VOLATILE: every subscriber matches
        assert entity.kind == "NN" or entity.qos["durability"] == 2

    # readings and odometry: CDR that rosbags decodes, attachments rmw_zenoh accepts
    samples: queue.Queue = queue.Queue()
    data = peer.declare_subscriber("3/rosbot/**", lambda s: samples.put(
        (str(s.key_expr), s.payload.to_bytes(),
         None if s.attachment is None else s.attachment.to_bytes())))
    seen: dict[str, list] = {}
    deadline = time.monotonic() + WAIT
    while len(seen) < 3 or min(len(v) for v in seen.values()) < 3:
        key, payload, attached = samples.get(timeout=max(0.01, deadline - time.monotonic()))
        rc.check_cdr(payload)
        seq, stamp_ns, gid = rc.read_attachment(attached)
        seen.setdefault(key, []).append((seq, gid, payload))
    left = f"3/rosbot/sonar/left/sensor_msgs::msg::dds_::Range_/{RANGE_HASH}"
    odom = f"3/rosbot/odom/nav_msgs::msg::dds_::Odometry_/{ODOM_HASH}"
    assert left in seen and odom in seen
    for key, got in seen.items():
        seqs = [s for s, _, _ in got]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # one counter, no gap
        assert len({g for _, g, _ in got}) == 1                  # one GID per publisher
    reading = JAZZY.deserialize_cdr(seen[left][-1][2], "sensor_msgs/msg/Range")
    assert reading.header.frame_id == "rosbot/left" and reading.max_range == pytest.approx(3.0)
    assert reading.range == math.inf or 0.3 <= reading.range <= 3.0
    first = JAZZY.deserialize_cdr(seen[odom][0][2], "nav_msgs/msg/Odometry")
    assert (first.header.frame_id, first.child_frame_id) == ("map", "rosbot/base_link")
    assert first.pose.pose.position.x == pytest.approx(1.0, abs=1e-6)
    data.undeclare()

    # drive it as `ros2 topic pub -r 10 /rosbot/cmd_vel ...` would, from a publisher of its own
    odometry = Inbox(session, keys.odom_key(P, "rosbot"), Odometry)
    key = f"3/rosbot/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}"
    publisher = peer.declare_publisher(key)
    gid = bytes(range(16))
    moving = None
    for seq in range(1, 60):
        publisher.put(twist_cdr(0.3, 0.0), attachment=attachment(seq, gid))
        try:
            _, moving = odometry.until(lambda o: o.x > 1.5, timeout=0.1)
            break
        except (TimeoutError, queue.Empty):
            continue
    assert moving is not None and moving.linear == pytest.approx(0.3)
    assert abs(moving.y - 7.0) < 1e-6  # straight along +x, as commanded
    publisher.put(b"\x00\x01\x00\x00" + b"\x00" * 8, attachment=attachment(60, gid))  # short
    publisher.put(twist_cdr(math.nan, 0.0), attachment=attachment(61, gid))
    stopped = odometry.until(lambda o: o.linear == 0.0, timeout=WAIT)  # the cmd timeout
    assert stopped is not None
    rejected = status(session).rejected
    assert rejected.get("malformed", 0) >= 1 and rejected.get("non_finite", 0) >= 1
    odometry.close()

    # the graph follows the world: a spawn adds topics, a delete removes them;
    # an id ROS refuses gets none (and the robot is still there for wallsim clients)
    assert query(session, keys.spawn_key(P), SpawnRequest(id="second"))[0] == "ok"
    graph.until(lambda alive: "/second/odom" in {e.topic for e in alive.values()})
    assert query(session, keys.spawn_key(P), SpawnRequest(id="not-ros"))[0] == "ok"
    assert query(session, keys.delete_key(P), DeleteRequest("second"))[0] == "ok"
    graph.until(lambda alive: "/second/odom" not in {e.topic for e in alive.values()})
    assert not any("not-ros" in (e.topic or "") for e in graph.alive.values())
    assert "not-ros" in status(session).robots
    # a body made with --spawn has no liveliness token, and is not deleted for it
    assert "rosbot" in status(session).robots


LASER_SCAN_HASH = "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828"


def test_a_laser_is_a_laser_scan_topic_that_rosbags_decodes(tmp_path):
    """common/descriptions/laser.yaml: a 241-ray front laser 0.1 m ahead of the centre; the
    robot at x = 1.0 faces the arena wall (x = 0), so the middle ray returns 0.9 m."""
    description = MAPS.parent / "common" / "descriptions" / "laser.yaml"
    with ros2_server(tmp_path, "--ros-domain-id", "4", "--description", str(description),
                     "--spawn", f"lasbot@1.0,7.0,{math.pi}") as (_, _, peer):
        graph = Graph(peer, domain=4)
        graph.until(lambda alive: "/lasbot/scan/front" in {e.topic for e in alive.values()})
        samples: queue.Queue = queue.Queue()
        key = f"4/lasbot/scan/front/sensor_msgs::msg::dds_::LaserScan_/{LASER_SCAN_HASH}"
        data = peer.declare_subscriber(key, lambda s: samples.put(s.payload.to_bytes()))
        payload = samples.get(timeout=WAIT)
        rc.check_cdr(payload)
        scan = JAZZY.deserialize_cdr(payload, "sensor_msgs/msg/LaserScan")
        assert scan.header.frame_id == "lasbot/front"
        assert (scan.angle_min, scan.angle_max) == pytest.approx((-2.0944, 2.0944), abs=1e-6)
        assert scan.angle_increment == pytest.approx(2 * 2.0944 / 240, rel=1e-6)
        assert (scan.range_min, scan.range_max) == pytest.approx((0.1, 4.0))
        assert len(scan.ranges) == 241 and scan.ranges[120] == pytest.approx(0.9, abs=1e-4)
        assert all(math.isinf(r) and r > 0 or 0.1 <= r <= 4.0 for r in scan.ranges)  # REP-117
        data.undeclare()


def test_a_wallsim_robot_and_the_viewer_work_beside_ros_traffic(ros_server):
    endpoint, session, peer, tmp_path = ros_server
    sonars = peer.declare_subscriber("3/**", lambda s: None)  # a ROS listener on everything
    states = Inbox(session, keys.state_key(P, "walker"), RobotState)
    robot = wallsim("robot", "--id", "walker", "-e", endpoint, "--x-range", "0.6", "1.4",
                    "--y-range", "4", "10", "--seed", "4", log=tmp_path / "robot.log")
    try:
        states.until(lambda s: s.mode == "following", timeout=WAIT * 2)
        snapshot = tmp_path / "view.png"
        run = run_wallsim("view", "-e", endpoint, "--snapshot", str(snapshot), timeout=60)
        assert run.returncode == 0, run.stderr
        assert snapshot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "walker" in status(session).robots
    finally:
        stop_process(robot)
        states.close()
        sonars.undeclare()


def test_without_ros2_the_server_declares_no_ros_token(tmp_path):
    endpoint = free_endpoint()
    child = wallsim("server", "--map", str(MAPS / "d.yaml"), "-l", endpoint,
                    log=tmp_path / "server.log")
    session = None
    try:
        session = open_client(endpoint)
        wait_for_server(session)
        assert query(session, keys.spawn_key(P), SpawnRequest(id="robot0"))[0] == "ok"
        tokens = list(session.liveliness().get(f"{rc.ADMIN_SPACE}/**", timeout=2.0))
        assert tokens == []
    finally:
        if session is not None:
            session.close()
        stop_process(child)


@pytest.mark.parametrize("argv, needle", [
    (("--ros-domain-id", "x", "--ros2"), "--ros-domain-id"),
    (("--ros-domain-id", "3"), "--ros-domain-id"),
    (("--spawn", "a@1,nan"), "--spawn"),
    (("--spawn", "bad/id"), "--spawn"),
    (("--spawn", "a", "--spawn", "a"), "--spawn"),
    (("--spawn", "a@-50,-50"), "--spawn"),
])
def test_bad_ros_and_spawn_flags_exit_2_with_one_line(argv, needle):
    run = run_wallsim("server", "--map", str(MAPS / "d.yaml"), "-l", free_endpoint(), *argv,
                      timeout=60)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ") and needle in lines[-1], run.stderr
