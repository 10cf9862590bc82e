"""Hostile input against a real server (issue 12): one message never stops the world.

Each test sends what used to kill, freeze or bloat the server, then checks that the server
is up, that the refusal was counted under its own reason, that the world is as it was, and
that a robot in it still moves. The robot node's and the viewer's own input checks are
tested here too, without Zenoh.
"""

from __future__ import annotations

import math
import time

import msgpack
import pytest
import zenoh

from common import keys, wire
from common.messages import (Collision, DeleteRequest, Error, MoveRequest, Odometry, Pose,
                             Range, Region, RobotDescription, SensorDescription, Spawned,
                             SpawnRequest, Twist, VelocityLimits, decode, encode)
from support import Inbox, query, running_server, status

P = keys.DEFAULT_PREFIX
CHANGES = ("spawn", "delete", "move", "reset")


def bomb(depth: int = 991) -> bytes:
    """A map whose unknown field holds ``depth`` nested arrays: about 1 KB."""
    return (b"\x83" + msgpack.packb("linear") + msgpack.packb(0.1) + msgpack.packb("angular")
            + msgpack.packb(0.0) + msgpack.packb("id") + b"\x91" * depth + b"\xc0")


def counts(session) -> dict[str, int]:
    return dict(status(session).rejected)


def delta(before: dict, after: dict) -> dict:
    return {k: after.get(k, 0) - before.get(k, 0) for k in set(before) | set(after)
            if after.get(k, 0) != before.get(k, 0)}


def spawned(session, **fields) -> Spawned:
    kind, data = query(session, keys.spawn_key(P), SpawnRequest(**fields))
    assert kind == "ok", decode(data, Error).error
    return decode(data, Spawned)


def refusal(answer) -> str:
    assert answer is not None, "no reply at all"
    kind, data = answer
    assert kind == "err", answer
    return decode(data, Error).error


def still_moves(session, robot_id: str) -> None:
    """The robot answers a command: its odometry shows the commanded speed."""
    odom = Inbox(session, keys.odom_key(P, robot_id), Odometry)
    try:
        session.put(keys.cmd_vel_key(P, robot_id), encode(Twist(0.2, 0.0)))
        odom.until(lambda o: o.linear == pytest.approx(0.2))
        session.put(keys.cmd_vel_key(P, robot_id), encode(Twist(0.0, 0.0)))
        odom.until(lambda o: o.linear == 0.0)
    finally:
        odom.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("hostile")
    with running_server(log_dir, "d.yaml") as (endpoint, child, session):
        yield child, session, log_dir / "server.log"


@pytest.fixture
def witness(server):
    """A robot that must keep moving through every test (deleted after it)."""
    child, session, _ = server
    robot = spawned(session, id="witness", pose=Pose(2.0, 3.0, math.pi / 2))
    yield robot.id
    assert child.poll() is None, "the server died"
    still_moves(session, robot.id)
    query(session, keys.delete_key(P), DeleteRequest(robot.id))


# ---------------------------------------------------------------------- decoding limits
@pytest.mark.system
def test_a_huge_id_gets_a_short_reply_and_a_short_log_line(server, witness):
    child, session, log = server
    for size in (50_000, 10_000_000):  # inside the spawn limit, and far over it
        answer = query(session, keys.spawn_key(P), SpawnRequest(id="x" * size), timeout=20)
        assert answer is not None and answer[0] == "err"
        assert len(answer[1]) < 600, len(answer[1])
    for key in (keys.delete_key(P), keys.move_key(P)):
        answer = query(session, key, msgpack.packb({"id": "y" * 50_000, "pose": {"x": 1,
                                                                                  "y": 1}}))
        assert answer is not None and answer[0] == "err" and len(answer[1]) < 600
    session.put(f"{P}/robots/{'z' * 50_000}/cmd_vel", encode(Twist(0.1, 0.0)))
    status(session)  # the put went before this query on the same route
    longest = max(len(line) for line in log.read_text().splitlines())
    assert longest < 1000, longest
    assert log.stat().st_size < 1_000_000


@pytest.mark.system
def test_a_depth_bomb_anywhere_is_counted_and_the_server_lives(server, witness):
    child, session, _ = server
    before = counts(session)
    session.put(keys.cmd_vel_key(P, witness), bomb())
    session.put(keys.cmd_vel_key(P, witness), b"\x91" * 100_000)  # 100 KB: too large first
    answers = {kind: query(session, key, bomb()) for kind, key in (
        ("spawn", keys.spawn_key(P)), ("delete", keys.delete_key(P)),
        ("move", keys.move_key(P)), ("reset", keys.reset_key(P)),
        ("own spawn", keys.robot_spawn_key(P, "x")), ("status", keys.status_key(P)),
        ("map", keys.map_key(P)), ("description", keys.description_key(P, witness)))}
    for kind, answer in answers.items():
        assert "nested more than" in refusal(answer), kind
    after = counts(session)
    assert delta(before, after) == {"too_deep": 1 + len(answers), "too_large": 1}
    assert child.poll() is None


@pytest.mark.system
def test_payloads_over_their_size_or_length_are_refused(server, witness):
    child, session, _ = server
    before = counts(session)
    session.put(keys.cmd_vel_key(P, witness), msgpack.packb(
        {"linear": 0.1, "angular": 0.0, "pad": "x" * 5000}))
    session.put(keys.cmd_vel_key(P, witness), msgpack.packb(
        {"linear": 0.1, "angular": 0.0, "pad": list(range(300))}))
    twenty_thousand = RobotDescription(sensors=[
        SensorDescription(name=f"s{i}", pose=Pose(0.1, 0.0, 0.0)) for i in range(20_000)])
    assert len(encode(twenty_thousand)) > 500_000
    message = refusal(query(session, keys.spawn_key(P),
                            SpawnRequest(id="many", description=twenty_thousand)))
    assert "bytes, more than 65536" in message
    message = refusal(query(session, keys.spawn_key(P), msgpack.packb(
        {"id": "long", "junk": [0] * 2000})))
    assert "items, more than 1024" in message
    after = counts(session)
    assert delta(before, after) == {"too_large": 2, "too_long": 2}
    assert "many" not in status(session).robots


# ---------------------------------------------------------------------- physical sanity
@pytest.mark.system
@pytest.mark.parametrize("request_fields, reason", [
    ({"description": RobotDescription(sensors=[SensorDescription(
        name="s", pose=Pose(0.1, 0, 0), rate=1e-310)])}, "rate"),
    ({"description": RobotDescription(sensors=[SensorDescription(
        name="s", pose=Pose(0.1, 0, 0), field_of_view=1e300)])}, "field_of_view"),
    ({"description": RobotDescription(sensors=[SensorDescription(
        name="s", pose=Pose(0.1, 0, 0), rate=1000.0)])}, "physics rate"),
    ({"description": RobotDescription(limits=VelocityLimits(1e8, 2e8))}, "limits.linear"),
    ({"description": RobotDescription(limits=VelocityLimits(0.5, 4.7e19))}, "limits.angular"),
    ({"description": RobotDescription(radius=1e300)}, "radius"),
    ({"pose": Pose(1e308, 3.0, 0.0)}, "outside the map"),
    ({"pose": Pose(2.0, 3.0, math.inf)}, "finite"),
    ({"region": Region((1e6, 2e6), (0.0, 1.0))}, "outside the map"),
    ({"region": Region((math.nan, 1.0), (0.0, 1.0))}, "finite"),
    ({"seed": -1}, "2^63"),
    ({"seed": 2**63}, "2^63"),
    ({"id": "a" * 65}, "invalid robot id"),
])
def test_spawns_outside_physical_sanity_are_refused_and_change_nothing(
        server, witness, request_fields, reason):
    child, session, _ = server
    before, robots = counts(session), status(session).robots
    message = refusal(query(session, keys.spawn_key(P),
                            SpawnRequest(**{"id": "insane", **request_fields})))
    assert reason in message, message
    assert delta(before, counts(session)) == {"spawn": 1}
    assert status(session).robots == robots


@pytest.mark.system
def test_a_region_as_wide_as_floats_go_is_clipped_to_the_map(server, witness):
    child, session, _ = server
    robot = spawned(session, id="wide", region=Region((-1.7e308, 1.7e308),
                                                      (-1.7e308, 1.7e308)))
    assert 0 <= robot.pose.x <= 12 and 0 <= robot.pose.y <= 14
    assert query(session, keys.delete_key(P), DeleteRequest("wide"))[0] == "ok"


@pytest.mark.system
def test_moves_outside_the_map_are_refused(server, witness):
    child, session, _ = server
    for pose in (Pose(1e308, 1.0, 0.0), Pose(math.nan, 1.0, 0.0), Pose(-5.0, 1.0, 0.0)):
        answer = query(session, keys.move_key(P), msgpack.packb(
            {"id": witness, "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta}}))
        assert "pose" in refusal(answer)


# ---------------------------------------------------------------------- the nodes' own inputs
class FakeSample:
    def __init__(self, key: str, payload: bytes):
        self.key_expr = key
        self.payload = zenoh.ZBytes(payload)


def test_the_robot_node_keeps_only_good_readings_of_its_own_sonars():
    """A robot client listens to its scans (P/robots/<id>/sonars): what is malformed, over
    the limits, not finite, NaN or not one of its sonars is dropped and counted."""
    from common.description import load_description
    from common.messages import SonarScan
    from robot.fleet import Fleet, FleetOptions

    fleet = Fleet(None, load_description(), None, FleetOptions(robot_ids=["r"], seeds=[None]))
    member = fleet.members[0]
    key = keys.sonars_key(P, "r")

    def arrive(payload: bytes) -> None:
        fleet._handle("scan", member, (key, payload))

    arrive(encode(SonarScan(1.0, 3, ["left"], [1.2])))
    hostile = [
        bomb(),
        b"\xdd\xff\xff\xff\xff",
        encode(SonarScan(math.inf, 4, ["left"], [1.0])),   # would freeze it
        encode(SonarScan(2.0, -1, ["left"], [1.0])),
        encode(SonarScan(2.0, 5, ["left", "right"], [1.0])),  # names and ranges differ
        b"x" * 10_000,
        b"\xc1",
    ]
    for payload in hostile:
        arrive(payload)
    assert {name: (r.stamp, r.range) for name, r in member.latest.items()} == {"left": (1.0, 1.2)}
    assert fleet.rejected.counts["bad_range"] == len(hostile)
    # not its sonars, or NaN: those readings are dropped, the good one of the scan is kept
    arrive(encode(SonarScan(3.0, 6, ["x" * 1000, "other", "left", "right"],
                            [1.0, 1.0, 0.9, math.nan])))
    assert {name: (r.stamp, r.range) for name, r in member.latest.items()} == {"left": (3.0, 0.9)}
    assert fleet.rejected.counts["bad_range"] == len(hostile) + 3


def test_the_viewer_counts_payloads_over_the_limits_and_keeps_going():
    from viewer.link import _guard
    from viewer.scene import Scene
    scene = Scene(P)
    seen = []
    callback = _guard(scene, Odometry, lambda key, data: seen.append(data))
    for payload in (bomb(), b"\x00" * 10_000, b"\xdd\xff\xff\xff\xff"):
        callback(FakeSample(keys.odom_key(P, "r"), payload))
    good = encode(Odometry(1.0, 0, 1.0, 2.0, 0.0, 0.0, 0.0))
    callback(FakeSample(keys.odom_key(P, "r"), good))
    assert seen == [good] and scene.bad_payloads == 3
    explode = _guard(scene, Collision, lambda key, data: 1 / 0)
    explode(FakeSample(keys.collision_key(P, "r"), encode(Collision(1.0, 1.0, 1.0, 1))))
    assert scene.bad_payloads == 4


def test_a_handler_that_raises_is_counted_and_the_loop_goes_on():
    """ServerNode's guard, without Zenoh: an unexpected exception in a world change or an
    input handler is counted as internal_error, and the next change still runs."""
    import logging

    from common.logs import RateLimitedLog, Rejections
    from server.node import ServerNode

    node = object.__new__(ServerNode)
    node.rejected = Rejections(logging.getLogger("test"))
    node._errors = RateLimitedLog(logging.getLogger("test"))
    from collections import deque
    node.changes = deque()
    done = []
    node.changes.append((lambda: 1 / 0, ()))
    node.changes.append((lambda: done.append("next"), ()))
    node.changes.append((lambda: [].pop(), ()))
    assert node.apply_changes(deadline=math.inf) == 3
    assert done == ["next"] and node.rejected.counts["internal_error"] == 2
    node._guarded("cmd_vel", lambda: (_ for _ in ()).throw(RecursionError("deep")))
    assert node.rejected.counts["internal_error"] == 3


def test_world_changes_wait_their_turn_within_the_budget(monkeypatch):
    """Each poll applies queued changes until its deadline, at least one, oldest first
    (a fake clock: each change costs 1 ms)."""
    import logging
    from collections import deque

    import server.node as server_node
    from common.logs import RateLimitedLog, Rejections

    clock = [0.0]
    monkeypatch.setattr(server_node.time, "monotonic", lambda: clock[0])
    node = object.__new__(server_node.ServerNode)
    node.rejected = Rejections(logging.getLogger("test"))
    node._errors = RateLimitedLog(logging.getLogger("test"))
    node.changes = deque()
    order = []

    def change(i: int) -> None:
        order.append(i)
        clock[0] += 0.001

    for i in range(10):
        node.changes.append((change, (i,)))
    assert node.apply_changes(deadline=-1.0) == 1  # a deadline already past: still one
    assert node.apply_changes(deadline=clock[0] + 0.0035) == 4  # 1 ms each: 4 fit
    assert order == list(range(5))
    node.apply_changes(deadline=math.inf)
    assert order == list(range(10)) and not node.changes


def test_no_wire_reason_goes_undocumented():
    """The limit reasons come from common/wire.py, not from literals in server/: the doc must
    still name them (tests/test_protocol_doc.py reads the literals)."""
    from support import ROOT
    text = (ROOT / "docs" / "protocol.md").read_text()
    for reason in ("too_large", "too_deep", "too_long", "internal_error", "busy"):
        assert f"| `{reason}` |" in text, reason
    assert set(wire.SERVER_LIMITS) == {"cmd_vel", "commands", *CHANGES, "map", "status", "stats",
                                       "description", "faults"}


# ---------------------------------------------------------------------- per-robot keys
@pytest.mark.system
def test_per_robot_keys_name_their_robot(server, witness):
    child, session, _ = server
    kind, data = query(session, keys.robot_spawn_key(P, "own"), b"")  # empty: the key's id
    assert kind == "ok" and decode(data, Spawned).id == "own"
    assert "differ" in refusal(query(session, keys.robot_spawn_key(P, "own2"),
                                     SpawnRequest(id="other")))
    assert "differ" in refusal(query(session, keys.robot_delete_key(P, "own"),
                                     DeleteRequest(witness)))
    assert "differ" in refusal(query(session, keys.robot_move_key(P, "own"),
                                     MoveRequest(witness, Pose(2.0, 2.0, 0.0))))
    kind, data = query(session, keys.robot_move_key(P, "own"),
                       msgpack.packb({"pose": {"x": 2.5, "y": 2.5}}))  # no id: the key's
    assert kind == "ok" and decode(data, Spawned).pose.x == pytest.approx(2.5)
    for bad in (f"{P}/robots/*/spawn", f"{P}/robots/{'x' * 65}/delete"):
        assert "exactly" in refusal(query(session, bad, b""))
    assert witness in status(session).robots and "other" not in status(session).robots
    kind, data = query(session, keys.robot_delete_key(P, "own"), b"")
    assert kind == "ok" and decode(data, DeleteRequest).id == "own"
    assert "unknown robot id" in refusal(query(session, keys.robot_delete_key(P, "own"), b""))


# ---------------------------------------------------------------------- orphans
@pytest.mark.system
def test_a_body_whose_token_never_comes_is_deleted_after_the_grace(tmp_path):
    """The liveliness race: a client killed between its spawn reply and its token left a
    body for ever. Now it goes after --orphan-grace; a body with a token stays."""
    with running_server(tmp_path, "d.yaml", "--orphan-grace", "1") as (_, child, session):
        token = session.liveliness().declare_token(keys.alive_key(P, "owned"))
        spawned(session, id="owned", pose=Pose(2.0, 3.0, 0.0))
        spawned(session, id="orphan", pose=Pose(2.0, 4.0, 0.0))  # no token, ever
        spawned(session, id="kept", pose=Pose(2.0, 5.0, 0.0), static=True)  # no client: kept
        deadline = time.monotonic() + 20
        while "orphan" in status(session).robots:  # a status has no stream: ask again
            assert time.monotonic() < deadline, "the orphan body was never deleted"
        # their graces have passed too: the owned one and the static one stay
        assert sorted(status(session).robots) == ["kept", "owned"]
        log = (tmp_path / "server.log").read_text()
        assert "deleted orphan (no liveliness token within 1 s of its spawn)" in log
        del token


def test_static_and_tokened_bodies_are_never_orphans(monkeypatch):
    """The orphan rule, without Zenoh: a static body (made by the server itself) and one
    whose token came are skipped; one respawned since it was queued is left alone."""
    from collections import deque

    import server.node as server_node
    from server.node import ServerNode, ServerOptions

    node = object.__new__(ServerNode)
    node.options = ServerOptions(orphan_grace=5.0)
    node.world = {"static", "tokened", "orphan", "respawned"}
    node._tokens = {"tokened"}
    node.static = {"static"}
    node._spawned_at = {"static": 0.0, "tokened": 0.0, "orphan": 0.0, "respawned": 7.0}
    node._untokened = {"orphan": 0.0, "respawned": 0.0, "late": 9.0}
    node.changes = deque()
    removed = []
    monkeypatch.setattr(node, "remove_robot", lambda rid, why: removed.append(rid),
                        raising=False)
    node._find_orphans(now=10.0)
    assert node._untokened == {"late": 9.0}  # not past its grace yet
    for function, arguments in node.changes:
        function(*arguments)
    node._orphan_gone("static", 0.0)
    node._orphan_gone("tokened", 0.0)
    assert removed == ["orphan"]
    node.options = ServerOptions(orphan_grace=0.0)  # 0: the rule is off
    node._untokened = {"old": -100.0}
    node._find_orphans(now=10.0)
    assert node._untokened == {"old": -100.0}
    assert server_node.ORPHAN_CHECK > 0


def test_a_cmd_vel_flood_past_the_queue_is_dropped_and_counted(monkeypatch):
    """The callback never lets the command queue grow past MAX_QUEUED_COMMANDS: the rest is
    dropped and counted as overflow; an oversized payload is queued by its size only."""
    import logging
    import queue

    import server.node as server_node
    from common.logs import Rejections

    monkeypatch.setattr(server_node, "MAX_QUEUED_COMMANDS", 3)
    node = object.__new__(server_node.ServerNode)
    node.rejected = Rejections(logging.getLogger("test"))
    node._command_queue = queue.SimpleQueue()
    node._command_limit = 4096
    node._overflow = node._overflow_counted = 0
    key = keys.cmd_vel_key(P, "r")
    node._on_command_sample(FakeSample(key, b"x" * 10_000))
    for _ in range(9):
        node._on_command_sample(FakeSample(key, encode(Twist(0.1, 0.0))))
    assert node._command_queue.qsize() == 3 and node._command_queue.get() == (key, 10_000, False)
    node._count_overflow()
    node._count_overflow()  # nothing new: nothing more
    assert node.rejected.counts["overflow"] == 7
