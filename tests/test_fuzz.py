"""A seeded, bounded fuzz of every queryable and subscriber (issue 12).

20,000 payloads go to a running server (every queryable, shared and per-robot keys,
wildcards, and its cmd_vel subscriber), to a `wallsim robot` (its sonar subscriber) and to
a `wallsim view` (its streams): depth bombs, huge arrays, oversized payloads, NaN and
infinities, wrong types, unicode and 10,000-character ids, wildcard keys, liveliness tokens
of ids that do not exist. Junk values come from Hypothesis (seeded, generation only); the
rest from a seeded ``random.Random``. Afterwards:

- the server is up, and its ``rejected`` counters went up by exactly what was sent, reason by
  reason (each payload's reason is worked out here independently of common/wire.py: the
  nesting and lengths from the Python value, the decoding from msgspec);
- every query that must be refused got an error reply, and the others an ok reply;
- the robot that was following the wall before still follows, and never bumped;
- the viewer is up and serves its page's data;
- the server's memory (VmRSS) is back within 10 % of what it was before the fuzz.
"""

from __future__ import annotations

import http.client
import json
import math
import random
import re
import threading
import time
from collections import Counter
from pathlib import Path

import msgpack
import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from common import keys
from common.messages import (Clock, Collision, DeleteRequest, MoveRequest, Odometry, Pose,
                             Range, Region, ResetRequest, RobotDescription, RobotState,
                             SensorDescription, SpawnRequest, Twist, VelocityLimits, encode)
from support import Inbox, query, running_server, status, stop_process, wallsim

pytestmark = pytest.mark.system

P = keys.DEFAULT_PREFIX
SEED = 12
FOLLOWER, VICTIM = "follower", "victim"
LIVE = {FOLLOWER, VICTIM}
DEPTH, SMALL, BIG, SMALL_LEN, BIG_LEN = 16, 4096, 65536, 256, 1024  # docs/protocol.md
IN_FLIGHT = 256  # queries outstanding at once
BLOCK = zenoh.CongestionControl.BLOCK  # a fuzz put that Zenoh dropped could not be counted

# ---------------------------------------------------------------------- Hypothesis: junk
scalars = (st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12)
           | st.binary(max_size=12))
junk_values = st.recursive(
    scalars, lambda kids: st.lists(kids, max_size=5)
    | st.dictionaries(st.sampled_from(["linear", "angular", "seq", "id", "pose", "x", "y",
                                       "theta", "seed", "description", "region", "stamp",
                                       "range"]) | st.text(max_size=6), kids, max_size=5),
    max_leaves=16)
JUNK: list = []


@settings(max_examples=1000, derandomize=True, database=None, deadline=None,
          phases=[Phase.generate], suppress_health_check=list(HealthCheck))
@given(junk_values)
def draw_junk(value) -> None:
    JUNK.append(value)


# ---------------------------------------------------------------------- the oracle
def first_limit(value, depth: int = DEPTH, length: int = SMALL_LEN) -> str | None:
    """The first decoding limit a value breaks, in MessagePack order (as the server scans),
    worked out from the Python value itself."""
    stack = [(value, 1)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, (list, tuple, dict)):
            if level > depth:
                return "too_deep"
            if len(item) > length:
                return "too_long"
            children = ([c for pair in item.items() for c in pair] if isinstance(item, dict)
                        else list(item))
            stack.extend((c, level + 1) for c in reversed(children))
    return None


def limit_reason(data: bytes, value, size: int, length: int) -> str | None:
    return "too_large" if len(data) > size else first_limit(value, DEPTH, length)


def decodes(data: bytes, kind: type):
    try:
        return msgspec.msgpack.decode(data, type=kind)
    except msgspec.DecodeError:
        return None


def pack(value) -> bytes:
    return msgpack.packb(value, use_bin_type=True)


class Plan:
    """The payloads to send, each with what must come of it."""

    def __init__(self):
        self.puts: list[tuple[str, bytes]] = []
        self.queries: list[tuple[str, bytes, str, int]] = []  # key, payload, ok/err, err count
        self.tokens: list[str] = []
        self.expected: Counter = Counter()

    def put(self, key: str, data: bytes, reason: str | None) -> None:
        self.puts.append((key, data))
        if reason:
            self.expected[reason] += 1

    def ask(self, key: str, data: bytes, reason: str | None, refusals: int = 1) -> None:
        """A query; ``reason`` None: an ok reply, else ``refusals`` error replies."""
        self.queries.append((key, data, "ok" if reason is None else "err",
                             0 if reason is None else refusals))
        if reason:
            self.expected[reason] += refusals

    @property
    def total(self) -> int:
        return len(self.puts) + len(self.queries) + len(self.tokens)


def cmd_vel_reason(data: bytes, value, robot: str | None) -> str | None:
    reason = limit_reason(data, value, SMALL, SMALL_LEN)
    if reason:
        return reason
    twist = decodes(data, Twist)
    if twist is None:
        return "malformed"
    if not (math.isfinite(twist.linear) and math.isfinite(twist.angular)):
        return "non_finite"
    return None if robot in LIVE else "unknown_robot"


def bomb(fields: dict, depth: int) -> bytes:
    """``fields`` as a map plus one more field, ``bomb``, nested ``depth`` arrays deep (built
    as bytes: msgpack itself refuses to pack that deep)."""
    head = pack(fields)  # a fixmap: its first byte holds the count
    return bytes([0x80 | len(fields) + 1]) + head[1:] + pack("bomb") + b"\x91" * depth + b"\xc0"


def bomb_reason(data: bytes, size: int) -> str:
    return "too_large" if len(data) > size else "too_deep"  # depth >= 16 below the map


def build(rng: random.Random) -> Plan:
    plan = Plan()
    junk = JUNK

    def hostile_id() -> str:
        return rng.choice(["x" * 10_000, "\u00e9\u4e2d\U0001F916", "a/b", "spawn", "",
                           "robot-" + "9" * 60, "..", "-x", "a b", f"ghost{rng.randrange(10**6)}"])

    # cmd_vel to the victim: Hypothesis junk, bombs, oversized, long, non-finite, valid
    victim = keys.cmd_vel_key(P, VICTIM)
    for value in junk:
        data = pack(value)
        plan.put(victim, data, cmd_vel_reason(data, value, VICTIM))
    for _ in range(400):
        data = bomb({"linear": 0.0, "angular": 0.0}, rng.randrange(16, 6000))
        plan.put(victim, data, bomb_reason(data, SMALL))
    for _ in range(200):
        value = {"linear": 0.1, "angular": 0.0, "pad": "p" * rng.randrange(4097, 200_000)}
        plan.put(victim, pack(value), "too_large")
    for _ in range(300):
        value = {"linear": 0.1, "angular": 0.0, "pad": [0] * rng.randrange(257, 1500)}
        plan.put(victim, pack(value), cmd_vel_reason(pack(value), value, VICTIM))
    for _ in range(500):
        linear, angular = rng.choice([(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0),
                                      (1e308, math.nan)])
        plan.put(victim, encode(Twist(linear, angular)), "non_finite")
    for _ in range(1000):  # valid commands, any size: clamped by the server, never counted
        plan.put(victim, encode(Twist(rng.uniform(-1e9, 1e9), rng.uniform(-5, 5))), None)
    # valid commands to robots that do not exist, under every kind of key (wildcards too)
    for _ in range(1500):
        key = rng.choice([keys.cmd_vel_key(P, hostile_id() or "empty"), f"{P}/robots/*/cmd_vel",
                          f"{P}/**", keys.cmd_vel_key(P, f"nobody{rng.randrange(10**9)}")])
        reaches = zenoh.KeyExpr(key).intersects(zenoh.KeyExpr(keys.any_robot(P, "cmd_vel")))
        plan.put(key, encode(Twist(0.1, 0.0)), "unknown_robot" if reaches else None)
        if zenoh.KeyExpr(key).intersects(zenoh.KeyExpr(keys.any_fleet_commands(P))):
            plan.expected["malformed"] += 1  # P/** reaches the fleets' batches too: no batch

    # the shared world-changing keys, with junk that must not decode (or must be refused)
    kinds = {"spawn": SpawnRequest, "delete": DeleteRequest, "move": MoveRequest,
             "reset": ResetRequest}
    shared = {"spawn": keys.spawn_key(P), "delete": keys.delete_key(P),
              "move": keys.move_key(P), "reset": keys.reset_key(P)}
    for kind, value in ((kind, value) for kind in kinds for value in junk):
        data = pack(value)
        size = BIG if kind == "spawn" else SMALL
        reason = limit_reason(data, value, size, BIG_LEN if kind == "spawn" else SMALL_LEN)
        if reason is None:
            request = decodes(data, kinds[kind])
            if request is None:
                reason = "bad_query"
            elif kind == "spawn":
                continue  # it might make a body: the spawn checks come below, one by one
            elif kind in ("delete", "move") and request.id in LIVE:
                continue
            else:
                reason = kind  # an unknown robot, or a reset with robots in the world
        plan.ask(shared[kind], data, reason)
    # spawns refused by the server's checks (they decode: the types are right)
    bad_sensor = [dict(rate=1e-310), dict(rate=1e9), dict(field_of_view=1e300),
                  dict(max_range=math.inf), dict(min_range=2.0, max_range=1.0),
                  dict(noise_std=math.inf), dict(name="a$b"), dict(name="n" * 65),
                  dict(pose=Pose(math.nan, 0.0)), dict(pose=Pose(0.0, 0.0, 1e300))]
    refused_spawns = [
        *[SpawnRequest(id="fz", description=RobotDescription(sensors=[SensorDescription(
            **{"name": "s", "pose": Pose(0.1, 0.0), **fields})])) for fields in bad_sensor],
        SpawnRequest(description=RobotDescription(limits=VelocityLimits(1e8, 2e8))),
        SpawnRequest(description=RobotDescription(radius=math.inf)),
        SpawnRequest(description=RobotDescription(sensors=[
            SensorDescription(name=f"s{i}", pose=Pose(0.1, 0.0)) for i in range(65)])),
        SpawnRequest(pose=Pose(1e308, 1.0)), SpawnRequest(pose=Pose(2.0, 2.0, math.nan)),
        SpawnRequest(pose=Pose(0.0, 0.0)),  # in a wall
        SpawnRequest(region=Region((1e6, 2e6), (0.0, 1.0))),
        SpawnRequest(region=Region((math.nan, 1.0), (0.0, 1.0))),
        SpawnRequest(seed=-1), SpawnRequest(seed=2**64 - 1),
        SpawnRequest(id=FOLLOWER), SpawnRequest(id=VICTIM),  # duplicates
    ]
    for _ in range(1700):
        request = rng.choice(refused_spawns)
        if rng.random() < 0.3:
            request = SpawnRequest(id=hostile_id(), pose=Pose(2.0, 2.0))
            if keys.valid_robot_id(request.id):
                request = SpawnRequest(id=request.id, seed=-5)
        plan.ask(keys.spawn_key(P), encode(request), "spawn")
    for _ in range(300):  # limits on a spawn
        if rng.random() < 0.4:
            data = bomb({"id": "fz"}, rng.randrange(16, 5000))
            plan.ask(keys.spawn_key(P), data, bomb_reason(data, BIG))
            continue
        value = rng.choice([{"id": "fz", "x": [1] * rng.randrange(1025, 8000)},
                            {"id": "y" * rng.randrange(65_537, 500_000)}])
        data = pack(value)
        plan.ask(keys.spawn_key(P), data, limit_reason(data, value, BIG, BIG_LEN))
    for _ in range(500):  # deletes and moves of robots that are not there, any id
        robot = hostile_id()
        for key, data, kind in ((keys.delete_key(P), encode(DeleteRequest(robot)), "delete"),
                                (keys.move_key(P), encode(MoveRequest(robot, Pose(2.0, 2.0))),
                                 "move")):
            plan.ask(key, data, "too_large" if len(data) > SMALL else kind)

    # per-robot keys (a small pool of ids: each new key costs Zenoh a route)
    pool = [f"fz{i}" for i in range(40)]
    for _ in range(2000):
        robot = rng.choice(pool)
        kind = rng.choice(["spawn", "delete", "move"])
        key = f"{P}/robots/{robot}/{kind}"
        if kind == "spawn":  # another id in the payload, or a bad body: always refused
            data = encode(rng.choice([SpawnRequest(id=VICTIM), SpawnRequest(id="other"),
                                      SpawnRequest(seed=-1), SpawnRequest(pose=Pose(-9, 0))]))
        elif kind == "delete":
            data = rng.choice([b"", encode(DeleteRequest(VICTIM)), encode(DeleteRequest(robot))])
        else:
            data = encode(MoveRequest(rng.choice([robot, VICTIM]), Pose(2.0, 2.0)))
        plan.ask(key, data, kind)
    for _ in range(200):
        plan.ask(f"{P}/robots/{rng.choice(pool)}/{rng.choice(['spawn', 'delete', 'move'])}",
                 bomb({}, rng.randrange(16, 900)), "too_deep")
    # reads: any payload within limits is ignored; over them, refused
    for value in junk:
        data = pack(value)
        key = rng.choice([keys.status_key(P), keys.map_key(P), keys.description_key(P, VICTIM)])
        plan.ask(key, data, limit_reason(data, value, SMALL, SMALL_LEN))
    # wildcard queries: every world-changing queryable they reach refuses them
    wild = {f"{P}/**": 8, f"{P}/robots/**": 7, f"{P}/robots/*/spawn": 1,
            f"{P}/robots/*/delete": 1, f"{P}/robots/*/faults": 1, f"{P}/server/*": 1,
            f"{P}/robots/*": 3}
    for _ in range(100):
        key = rng.choice(sorted(wild))
        plan.ask(key, b"", "bad_query", refusals=wild[key])

    # the robot's sonar subscriber: nothing it may keep (the server counts none of it)
    sonars = [keys.sonar_key(P, FOLLOWER, name) for name in ("left", "right")]
    bad_ranges = [Range(math.nan, 1, "f/left", 0, 0.5, 0.3, 3.0, 1.0),
                  Range(math.inf, 1, "f/left", 0, 0.5, 0.3, 3.0, 1.0),
                  Range(1.0, -1, "f/left", 0, 0.5, 0.3, 3.0, 1.0),
                  Range(1.0, 1, "f/left", 0, 0.5, 0.3, 3.0, math.nan)]
    for value in junk:
        data = pack(value)
        reading = decodes(data, Range)
        if reading is None:
            plan.put(rng.choice(sonars), data, None)
    for _ in range(1500):
        plan.put(rng.choice(sonars), rng.choice(
            [encode(rng.choice(bad_ranges)), bomb({"stamp": 1.0}, 3000),
             b"\xdd\xff\xff\xff\xff", b"z" * 10_000]), None)
    for _ in range(300):  # a perfect reading of a sonar it does not have
        plan.put(keys.sonar_key(P, FOLLOWER, rng.choice(["zz", "x" * 5000, "\u00e9"])),
                 encode(Range(1e9, 1, "f/zz", 0, 0.5, 0.3, 3.0, 0.5)), None)
    # the viewer's streams
    for value in junk:
        key = rng.choice([keys.odom_key(P, hostile_id() or "e"), keys.state_key(P, "ghost"),
                          keys.collision_key(P, VICTIM), keys.clock_key(P)])
        plan.put(key, pack(value), None)
    for _ in range(1000):
        plan.put(rng.choice([keys.odom_key(P, VICTIM), keys.clock_key(P)]), rng.choice(
            [encode(Odometry(math.nan, 0, math.inf, 0.0, 0.0, 0.0, 0.0)),
             encode(Clock(math.nan, 1.0)), encode(Collision(1.0, 1.0, 1.0, -5)),
             encode(RobotState(math.inf, "x" * 5000)), bomb({}, 5000)]), None)
    # liveliness tokens of robots that do not exist (nothing to delete, nothing to count)
    plan.tokens = [keys.alive_key(P, rng.choice([f"ghost{i}", "\u00e9\u4e2d", "x" * 5000]))
                   for i in range(200)]
    return plan


# ---------------------------------------------------------------------- running it
def following(data: bytes) -> bool:
    state = decodes(data, RobotState)
    return state is not None and state.mode == "following"


def rss_kib(pid: int) -> int:
    text = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(r"^VmRSS:\s+(\d+)", text, re.M).group(1))


def send(session: zenoh.Session, plan: Plan, timeout: float = 60.0) -> list[tuple[str, int]]:
    """Every put (BLOCK: none dropped), tokens, and every query with at most IN_FLIGHT
    outstanding; returns, per query, ("ok" | "err" | "none", number of error replies)."""
    publishers: dict[str, zenoh.Publisher] = {}
    for key, data in plan.puts:
        publisher = publishers.get(key)
        if publisher is None and len(publishers) < 64:
            publisher = publishers[key] = session.declare_publisher(key,
                                                                    congestion_control=BLOCK)
        if publisher is not None:
            publisher.put(data)
        else:
            session.put(key, data, congestion_control=BLOCK)
    liveliness = session.liveliness()
    for key in plan.tokens:
        liveliness.declare_token(key).undeclare()
    results: list = [None] * len(plan.queries)
    slots = threading.Semaphore(IN_FLIGHT)
    lock = threading.Lock()
    finished = threading.Event()
    left = [len(plan.queries)]

    def handler(index: int):
        seen = {"ok": 0, "err": 0}

        def on_reply(reply: zenoh.Reply) -> None:
            seen["ok" if reply.ok is not None else "err"] += 1

        def on_done() -> None:
            results[index] = ("err" if seen["err"] else "ok" if seen["ok"] else "none",
                              seen["err"])
            slots.release()
            with lock:
                left[0] -= 1
                if left[0] == 0:
                    finished.set()

        return zenoh.handlers.Callback(on_reply, on_done)

    for index, (key, data, _, _) in enumerate(plan.queries):
        slots.acquire()
        session.get(key, handler(index), payload=data, timeout=timeout,
                    target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE)
    assert finished.wait(timeout + 10), f"{left[0]} queries never finished"
    for publisher in publishers.values():
        publisher.undeclare()
    return results


def healthy_viewer(log: Path) -> dict:
    deadline = time.monotonic() + 30
    while not (match := re.search(r"http://[^:]+:(\d+)/", log.read_text())):
        assert time.monotonic() < deadline, "the viewer never said where it serves"
        time.sleep(0.1)  # a log file has no event to wait on
    connection = http.client.HTTPConnection("127.0.0.1", int(match.group(1)), timeout=10)
    connection.request("GET", "/healthz")
    assert connection.getresponse().read() == b"ok"
    connection.request("GET", "/api/scene")
    return json.loads(connection.getresponse().read())


def test_twenty_thousand_hostile_payloads_leave_the_world_unharmed(tmp_path):
    if not JUNK:
        draw_junk()
    plan = build(random.Random(SEED))
    assert plan.total >= 20_000, plan.total
    with running_server(tmp_path, "dd.yaml") as (endpoint, server, session):
        # raw inboxes: a wildcard fuzz put (P/**) reaches them too, and is not theirs
        states = Inbox(session, keys.state_key(P, FOLLOWER))
        bumps = Inbox(session, keys.collision_key(P, FOLLOWER))
        robot = wallsim("robot", "--id", FOLLOWER, "-e", endpoint, "--seed", "3",
                        log=tmp_path / "robot.log")
        viewer = wallsim("view", "-e", endpoint, "--http", "127.0.0.1:0",
                         log=tmp_path / "viewer.log")
        token = session.liveliness().declare_token(keys.alive_key(P, VICTIM))
        try:
            kind, _ = query(session, keys.robot_spawn_key(P, VICTIM),
                            SpawnRequest(pose=Pose(9.0, 12.0, 0.0)))
            assert kind == "ok"
            states.until(lambda data: following(data), timeout=60)
            # a first, small round warms every path up; memory is measured after it
            warm = build(random.Random(SEED + 1))
            warm.puts, warm.queries = warm.puts[::20], warm.queries[::20]
            warm.tokens = []
            send(session, warm)
            rss_before = rss_kib(server.pid)
            before = status(session).rejected
            results = send(session, plan)
            # every query answered as it must be (a refusal counted as it says)
            wrong = [(plan.queries[i][0][:60], plan.queries[i][1][:40], want, got)
                     for i, ((_, _, want, errors), got) in enumerate(zip(plan.queries, results))
                     if got != (want, errors)]
            assert not wrong, f"{len(wrong)} queries answered otherwise, e.g. {wrong[:5]}"
            deadline = time.monotonic() + 30
            while True:  # the puts were all handled before the last query's reply; still,
                after = status(session).rejected  # a count may land a turn later
                delta = Counter({k: after.get(k, 0) - before.get(k, 0) for k in after})
                if delta == plan.expected or +(delta - plan.expected) \
                        or time.monotonic() > deadline:
                    break
            assert +delta == +plan.expected, (
                f"counted {dict(+delta)}, sent {dict(+plan.expected)}")
            assert server.poll() is None and robot.poll() is None and viewer.poll() is None
            assert sorted(status(session).robots) == sorted(LIVE)
            # the follower still follows, and never bumped into anything
            states.queue.queue.clear()
            _, state = states.until(lambda data: decodes(data, RobotState) is not None)
            assert following(state), decodes(state, RobotState)
            bumped = [d for _, d in list(bumps.queue.queue) if decodes(d, Collision)]
            assert not bumped, "the follower bumped into a wall"
            scene = healthy_viewer(tmp_path / "viewer.log")
            assert {r["id"] for r in scene["robots"]} >= {FOLLOWER, VICTIM}
            # the server's memory comes back (allocators keep some: within 10 %)
            rss_after = rss_kib(server.pid)
            print(f"fuzz: {plan.total} payloads; server RSS {rss_before / 1024:.1f} MiB "
                  f"before, {rss_after / 1024:.1f} MiB after; counted {dict(+delta)}")
            assert rss_after <= 1.10 * rss_before, (rss_before, rss_after)
        finally:
            del token
            stop_process(viewer)
            stop_process(robot)
