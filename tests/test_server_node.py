"""The server over real Zenoh: a client in this process, the server in another."""

from __future__ import annotations

import math
import time

import msgpack
import pytest

from common import keys
from common.messages import (Collision, DeleteRequest, Error, MapInfo, MoveRequest, Odometry,
                             Pose, Range, RobotDescription, SensorDescription, Spawned,
                             SpawnRequest, Twist, decode, encode)
from support import Inbox, query, running_server, status

pytestmark = pytest.mark.system

P = keys.DEFAULT_PREFIX

# d.yaml: arena [0, 12] x [0, 14]; the left band between the arena wall (x = 0) and the D.
FRONT_SONAR = RobotDescription(
    name="pointer", radius=0.2,
    sensors=[SensorDescription(name="front", pose=Pose(0.2, 0.0, 0.0))])


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("server"), "d.yaml",
                        "--cmd-timeout", "0.5") as running:
        yield running


def spawn(session, **fields):
    answer = query(session, keys.spawn_key(P), SpawnRequest(**fields))
    assert answer is not None
    return answer


def spawned(session, **fields) -> Spawned:
    kind, data = spawn(session, **fields)
    assert kind == "ok", decode(data, Error).error
    return decode(data, Spawned)


def drive(session, robot_id, linear, angular=0.0):
    session.put(keys.cmd_vel_key(P, robot_id), encode(Twist(linear, angular)))


def test_map_queryable_serves_the_loaded_map(server):
    _, _, session = server
    kind, data = query(session, keys.map_key(P))
    world_map = decode(data, MapInfo)
    assert kind == "ok" and world_map.name == "d"
    assert world_map.bounds == (0.0, 0.0, 12.0, 14.0)
    assert len(world_map.segments) > 4 and all(len(s) == 4 for s in world_map.segments)


def test_drive_into_a_wall_odometry_sonar_and_collision(server):
    _, _, session = server
    robot = spawned(session, id="pointer", description=FRONT_SONAR, pose=Pose(1.0, 7.0, math.pi))
    assert robot.id == "pointer" and robot.pose.x == pytest.approx(1.0)
    odom = Inbox(session, keys.odom_key(P, "pointer"), Odometry)
    sonar = Inbox(session, keys.sonar_key(P, "pointer", "front"), Range)
    bumps = Inbox(session, keys.collision_key(P, "pointer"), Collision)
    ranges = []
    collision = None
    while collision is None:  # face the arena wall at x = 0 and drive into it
        drive(session, "pointer", 0.3)
        _, reading = sonar.next()
        ranges.append(reading.range)
        assert reading.frame_id == "pointer/front" and reading.max_range == 3.0
        if not bumps.queue.empty():
            _, collision = bumps.next()
    _, rest = odom.until(lambda o: o.stamp > collision.stamp)
    # stopped at its last free pose: the footprint (r = 0.2) touches but never crosses x = 0
    assert 0.2 <= rest.x <= 0.2 + 0.3 / 50 + 1e-6 and rest.linear == 0.0
    assert collision.count == 1 and collision.x == pytest.approx(rest.x, abs=1e-6)
    finite = [r for r in ranges if math.isfinite(r)]
    assert finite[0] == pytest.approx(0.8, abs=0.05)  # the sensor sits 0.2 m ahead of x = 1.0
    assert all(b <= a + 1e-9 for a, b in zip(finite, finite[1:])), "readings shrink"
    assert finite[-1] < 0.4
    assert ranges[-1] == -math.inf  # closer than min_range: REP-117
    drive(session, "pointer", 0.0)
    assert query(session, keys.delete_key(P), DeleteRequest("pointer"))[0] == "ok"


def test_stale_command_stops_the_robot(server):
    _, _, session = server
    robot = spawned(session, pose=Pose(2.0, 3.0, math.pi / 2))
    odom = Inbox(session, keys.odom_key(P, robot.id), Odometry)
    drive(session, robot.id, 0.2)
    _, moving = odom.until(lambda o: o.linear > 0.1)
    _, stopped = odom.until(lambda o: o.linear == 0.0)
    assert stopped.stamp - moving.stamp <= 0.5 + 0.15  # the timeout, plus one odom period
    _, later = odom.until(lambda o: o.stamp > stopped.stamp + 0.5)
    assert (later.x, later.y) == (stopped.x, stopped.y)
    query(session, keys.delete_key(P), DeleteRequest(robot.id))


def test_names_come_from_a_counter_that_is_never_reused(server):
    _, _, session = server
    first = spawned(session)
    assert query(session, keys.delete_key(P), DeleteRequest(first.id))[0] == "ok"
    second = spawned(session)
    assert first.id.startswith("robot") and second.id.startswith("robot")
    assert int(second.id[5:]) > int(first.id[5:])
    assert first.id not in status(session).robots and second.id in status(session).robots
    query(session, keys.delete_key(P), DeleteRequest(second.id))


def test_a_spawn_asked_again_with_its_request_id_gets_the_same_body(server):
    _, _, session = server
    first = spawned(session, request_id="a1b2", static=True)
    again = spawned(session, request_id="a1b2", static=True)  # a retry: its reply was lost
    other = spawned(session, request_id="c3d4", static=True)
    assert again.id == first.id and other.id != first.id
    assert status(session).robots.count(first.id) == 1
    named = spawned(session, id="named", request_id="e5f6", static=True)
    assert spawned(session, id="named", request_id="e5f6", static=True).id == named.id
    kind, data = spawn(session, id="renamed", request_id="a1b2", static=True)
    assert kind == "ok" and decode(data, Spawned).id == "renamed"  # another id: a new body
    kind, data = spawn(session, request_id="x" * 65)
    assert kind == "err" and "request_id" in decode(data, Error).error
    for robot_id in (first.id, other.id, "named", "renamed"):
        assert query(session, keys.delete_key(P), DeleteRequest(robot_id))[0] == "ok"
    after = spawned(session, request_id="c3d4", static=True)  # its body went: a new one
    assert after.id not in (first.id, other.id)
    query(session, keys.delete_key(P), DeleteRequest(after.id))


def test_a_fleets_command_batch_drives_each_robot_and_bad_ones_are_counted(server):
    from common.messages import CommandBatch, RobotCommand
    _, _, session = server
    for robot_id, y in (("b1", 7.0), ("b2", 8.0)):
        spawned(session, id=robot_id, pose=Pose(1.0, y, 0.0), static=True)
    odom = Inbox(session, keys.odom_key(P, "b2"), Odometry)
    before = status(session).rejected
    batch_key = keys.fleet_commands_key(P, "f1")
    try:
        moving = None
        while moving is None:  # the batch is the only thing that drives them
            session.put(batch_key, encode(CommandBatch([RobotCommand("b1", 0.0, 0.5),
                                                        RobotCommand("b2", 0.2, 0.0, 3),
                                                        RobotCommand("ghost", 0.1, 0.0),
                                                        RobotCommand("b1", math.nan, 0.0)])))
            _, reading = odom.next()
            if reading.linear > 0:
                moving = reading
        assert moving.linear == pytest.approx(0.2) and moving.angular == 0.0
        session.put(batch_key, b"\xc1junk")
        session.put(batch_key, encode(CommandBatch([RobotCommand("b1", 0.1, 0.0)] * 10_001)))
        deadline = time.monotonic() + 10
        while True:
            after = status(session).rejected
            grew = {k: after.get(k, 0) - before.get(k, 0) for k in
                    ("unknown_robot", "non_finite", "malformed", "too_long")}
            if all(grew.values()) or time.monotonic() > deadline:
                break
        assert all(v >= 1 for v in grew.values()), grew
    finally:
        odom.close()
        for robot_id in ("b1", "b2"):
            query(session, keys.delete_key(P), DeleteRequest(robot_id))


@pytest.mark.parametrize("request_fields, reason", [
    ({"id": "bad/id"}, "invalid robot id"),
    ({"id": "spawn"}, "invalid robot id"),
    ({"pose": Pose(0.0, 0.0, 0.0)}, "collides"),
    ({"description": RobotDescription(sensors=[
        SensorDescription(name="s", pose=Pose(0, 0, 0), min_range=3.0, max_range=1.0)])},
     "min_range"),
])
def test_spawn_errors_say_why(server, request_fields, reason):
    _, _, session = server
    kind, data = spawn(session, **request_fields)
    assert kind == "err" and reason in decode(data, Error).error


def test_duplicate_unknown_and_colliding_requests_are_refused(server):
    _, _, session = server
    spawned(session, id="dup")
    kind, data = spawn(session, id="dup")
    assert kind == "err" and "duplicate" in decode(data, Error).error
    kind, data = query(session, keys.move_key(P), MoveRequest("dup", Pose(0.0, 0.0, 0.0)))
    assert kind == "err" and "collides" in decode(data, Error).error
    kind, data = query(session, keys.move_key(P), MoveRequest("dup", Pose(2.0, 2.0, 1.0)))
    assert kind == "ok" and decode(data, Spawned).pose.theta == pytest.approx(1.0)
    kind, data = query(session, keys.move_key(P), MoveRequest("ghost", Pose(2.0, 2.0, 0.0)))
    assert kind == "err" and "unknown" in decode(data, Error).error
    kind, data = query(session, keys.delete_key(P), DeleteRequest("ghost"))
    assert kind == "err" and "unknown" in decode(data, Error).error
    query(session, keys.delete_key(P), DeleteRequest("dup"))


def test_malformed_payloads_are_counted_and_a_good_robot_keeps_working(server):
    _, child, session = server
    victim = spawned(session, id="victim", pose=Pose(2.0, 2.0, math.pi / 2))
    good = spawned(session, id="good", pose=Pose(3.0, 2.0, math.pi / 2))
    before = status(session).rejected
    hostile = [b"", b"\xff\x00garbage", msgpack.packb({"linear": "fast", "angular": 0}),
               msgpack.packb([1, 2, 3]), msgpack.packb({"linear": 1.0})]
    non_finite = [encode(Twist(math.nan, 0.0)), encode(Twist(0.0, math.inf))]
    for _ in range(20):
        for payload in hostile + non_finite:
            session.put(keys.cmd_vel_key(P, victim.id), payload)
        session.put(keys.cmd_vel_key(P, "nobody"), encode(Twist(0.1, 0.0)))
    kind, _ = query(session, keys.spawn_key(P), b"\x93not a request")
    assert kind == "err"
    kind, _ = query(session, keys.delete_key(P), msgpack.packb({"id": 7}))
    assert kind == "err"
    odom = Inbox(session, keys.odom_key(P, good.id), Odometry)
    drive(session, good.id, 0.3)
    _, moved = odom.until(lambda o: o.y > 2.05)
    assert moved.linear == pytest.approx(0.3)
    after = status(session).rejected
    assert after.get("malformed", 0) - before.get("malformed", 0) == 20 * len(hostile)
    assert after.get("non_finite", 0) - before.get("non_finite", 0) == 20 * len(non_finite)
    assert after.get("unknown_robot", 0) - before.get("unknown_robot", 0) == 20
    assert after.get("bad_query", 0) - before.get("bad_query", 0) == 2
    assert status(session).robots.count("victim") == 1
    assert child.poll() is None  # the server is still running
    victim_pose = decode(query(session, keys.move_key(P), MoveRequest(
        "victim", Pose(2.0, 2.0, math.pi / 2)))[1], Spawned).pose
    assert victim_pose.x == pytest.approx(2.0)
    for robot_id in ("victim", "good"):
        query(session, keys.delete_key(P), DeleteRequest(robot_id))


def test_a_wildcard_query_changes_nothing(server):
    _, _, session = server
    before = status(session).robots
    replies = {}
    for reply in session.get(f"{P}/**", timeout=5.0):
        result = reply.ok if reply.ok is not None else reply.err
        replies[str(reply.ok.key_expr) if reply.ok is not None else f"err{len(replies)}"] = result
    assert keys.map_key(P) in replies and keys.status_key(P) in replies
    assert status(session).robots == before  # no robot was spawned, moved or deleted


def test_an_id_with_a_trailing_newline_is_refused(server):
    _, _, session = server
    kind, data = spawn(session, id="nl\n")
    assert kind == "err" and "invalid robot id" in decode(data, Error).error


def test_descriptions_are_served_per_robot(server):
    _, _, session = server
    spawned(session, id="described", description=FRONT_SONAR, pose=Pose(2.0, 2.0, 0.0))
    kind, data = query(session, keys.description_key(P, "described"))
    assert kind == "ok" and decode(data, RobotDescription) == FRONT_SONAR
    replies = [r.ok for r in session.get(keys.description_key(P, "*"), timeout=5.0)]
    assert keys.description_key(P, "described") in {str(r.key_expr) for r in replies}
    assert query(session, keys.description_key(P, "nobody"), timeout=1.0) is None
    query(session, keys.delete_key(P), DeleteRequest("described"))


def test_a_stop_command_overtaken_by_the_delete_is_not_an_error(server):
    _, _, session = server
    spawned(session, id="leaving", pose=Pose(2.0, 2.0, 0.0))
    assert query(session, keys.delete_key(P), DeleteRequest("leaving"))[0] == "ok"
    before = status(session).rejected.get("unknown_robot", 0)
    drive(session, "leaving", 0.0)  # the client's last stop, arriving after its delete
    drive(session, "never-was", 0.0)  # a robot that never existed: counted
    deadline = time.monotonic() + 5
    while status(session).rejected.get("unknown_robot", 0) == before:
        assert time.monotonic() < deadline, "the unknown robot's command was never counted"
    assert status(session).rejected.get("unknown_robot", 0) == before + 1


def test_a_scan_carries_the_ticks_ranges_and_stats_time_the_answers(server):
    """P/robots/<id>/sonars: one SonarScan a tick with the same values as the Range
    messages; P/server/stats: answers that name the tick's seq are counted and timed."""
    from common.messages import ServerStats, SonarScan

    _, _, session = server
    robot = spawned(session, id="scanner", pose=Pose(2.0, 7.0, math.pi))
    ranges = Inbox(session, keys.sonar_key(P, robot.id, "*"), Range)
    scans = Inbox(session, keys.sonars_key(P, robot.id), SonarScan)
    _, scan = scans.until(lambda s: len(s.names) == 2)
    assert sorted(scan.names) == ["left", "right"]
    seen = {}
    while len(seen) < 2:
        key, reading = ranges.next()
        if reading.stamp == scan.stamp:
            seen[key.rsplit("/", 1)[-1]] = reading
    for name, value in zip(scan.names, scan.ranges):
        assert seen[name].range == value or (math.isnan(value) and math.isnan(seen[name].range))
    assert scan.seq == max(r.seq for r in seen.values())

    def stats() -> ServerStats:
        kind, data = query(session, keys.stats_key(P))
        assert kind == "ok"
        return decode(data, ServerStats)

    before = stats()
    token = session.liveliness().declare_token(keys.alive_key(P, robot.id))
    try:
        answered = 0
        while answered < 5:  # answer five ticks, as a robot client does
            _, scan = scans.next()
            drive(session, robot.id, 0.0, 0.0)  # no seq: applied, not an answer
            session.put(keys.cmd_vel_key(P, robot.id), encode(Twist(0.0, 0.0, scan.seq)))
            answered += 1
        after, deadline = stats(), time.monotonic() + 10
        while after.answered - before.answered < 4:  # the last answers may still travel
            assert time.monotonic() < deadline, (before, after)
            after = stats()
    finally:
        token.undeclare()
    assert after.commands - before.commands >= 8
    assert sum(after.latency_counts) == after.answered
    assert len(after.latency_counts) == len(after.latency_edges) + 1
    assert after.readings > before.readings and after.wall_time > before.wall_time
    query(session, keys.delete_key(P), DeleteRequest(robot.id))
    ranges.close()
    scans.close()
