"""A storm of world changes does not stall the clock (issue 12, point 3).

2,000 spawn queries are fired at once at a server in which a `wallsim robot` follows the
wall. While they are being served, the robot must keep getting its sonar readings, the clock
must keep ticking and status queries must be answered, without waiting behind the world
changes queued before them; afterwards every spawn has its reply, and the robot still
follows, with no collision. The same for 2,000 deletes. Nothing here is timed: what is
asserted are events (readings and answers that came before the last reply). The storm's
bodies have no sonars, so that the test exercises the server's queue rather than the
sensors. ``benchmarks/storm.py`` runs the same storm, with default robots too, and prints
the figures (reply latencies, real-time factor, reading rate).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import pytest
import zenoh

from common import keys
from common.messages import Clock, Collision, RobotState, ServerStatus, decode, encode
from common.messages import DeleteRequest, RobotDescription, SpawnRequest
from support import Inbox, running_server, status, stop_process, wallsim

P = keys.DEFAULT_PREFIX
COUNT = 2000
FOLLOWER = "follower"
STATUS_EVERY = 100  # a status query after every this many world changes sent
BEHIND = 100        # replies still to come when a status query is sent: it must overtake


@dataclass
class Storm:
    """What one storm of ``count`` queries saw, in monotonic wall seconds."""

    count: int
    fired: float = 0.0                  # the first query went out
    sent: float = 0.0                   # the last query went out
    replies: list[tuple[float, bool]] = field(default_factory=list)  # (arrived, ok)
    waits: list[float] = field(default_factory=list)  # each reply after its own query
    readings: list[float] = field(default_factory=list)  # the follower's sonar readings
    clocks: list[tuple[float, float]] = field(default_factory=list)  # (arrived, sim_time)
    status_answered: float | None = None  # the status query sent right after the storm
    # (sent, answered, replies to the storm still to come when it was sent)
    statuses: list[tuple[float, float, int]] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)

    @property
    def last_reply(self) -> float:
        return max(t for t, _ in self.replies)

    def during(self, times) -> list[float]:
        """Those of ``times`` after the storm was fired and before its last reply."""
        return [t for t in times if self.fired <= t <= self.last_reply]


def run_storm(session: zenoh.Session, requests: list[tuple[str, bytes]], watched: str,
              timeout: float) -> Storm:
    """Fire every (key, payload) query at once; record replies, the watched robot's
    readings, the clock and one status query sent right after the storm."""
    storm = Storm(len(requests))
    lock = threading.Lock()

    def replied(sent: float):
        def on_reply(reply: zenoh.Reply) -> None:
            arrived = time.monotonic()
            with lock:
                storm.replies.append((arrived, reply.ok is not None))
                storm.waits.append(arrived - sent)
                if len(storm.replies) == storm.count:
                    storm.done.set()
        return on_reply

    def asker(sent: float, outstanding: int, last: bool = False):
        def on_status(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                decode(reply.ok.payload.to_bytes(), ServerStatus)
                storm.statuses.append((sent, time.monotonic(), outstanding))
                if last and storm.status_answered is None:
                    storm.status_answered = storm.statuses[-1][1]
        return on_status

    def ask_status(sent_so_far: int, last: bool = False) -> None:
        with lock:
            outstanding = sent_so_far - len(storm.replies)
        session.get(keys.status_key(P), asker(time.monotonic(), outstanding, last),
                    timeout=timeout)

    sonar = session.declare_subscriber(keys.sonar_key(P, watched, "*"),
                                       lambda _: storm.readings.append(time.monotonic()))
    clock = session.declare_subscriber(keys.clock_key(P), lambda s: storm.clocks.append(
        (time.monotonic(), decode(s.payload.to_bytes(), Clock).sim_time)))
    try:
        storm.fired = time.monotonic()
        for i, (key, payload) in enumerate(requests, 1):
            session.get(key, replied(time.monotonic()), payload=payload, timeout=timeout)
            if i % STATUS_EVERY == 0 and i < len(requests):
                ask_status(i)
        storm.sent = time.monotonic()
        ask_status(len(requests), last=True)
        while not storm.done.wait(0.1):  # a status query every 0.1 s until the last reply
            if time.monotonic() > storm.sent + timeout:
                break
            ask_status(len(requests))
    finally:
        sonar.undeclare()
        clock.undeclare()
    return storm


def spawns(count: int, bare: bool = True) -> list[tuple[str, bytes]]:
    """Spawn requests on each robot's own key; ``bare``: bodies without sonars."""
    body = encode(SpawnRequest(description=RobotDescription(name="bare")) if bare
                  else SpawnRequest())
    return [(keys.robot_spawn_key(P, f"storm{i}"), body) for i in range(count)]


def deletes(count: int) -> list[tuple[str, bytes]]:
    return [(keys.robot_delete_key(P, f"storm{i}"), encode(DeleteRequest(f"storm{i}")))
            for i in range(count)]


@pytest.mark.system
def test_a_storm_of_spawns_and_deletes_never_stalls_the_clock(tmp_path):
    # --orphan-grace 0: the storm's bodies have no client, and must stay until deleted;
    # --ghost-robots: 2,000 bodies do not fit on dd's floor side by side (the test is of
    # the request queue, not of placement)
    with running_server(tmp_path, "dd.yaml", "--orphan-grace", "0", "--ghost-robots",
                        realtime_factor=1.0) as (endpoint, _, session):
        states = Inbox(session, keys.state_key(P, FOLLOWER), RobotState)
        bumps = Inbox(session, keys.collision_key(P, FOLLOWER), Collision)
        robot = wallsim("robot", "--id", FOLLOWER, "-e", endpoint, "--seed", "3",
                        log=tmp_path / "robot.log")
        try:
            states.until(lambda s: s.mode == "following", timeout=60)
            for name, requests in (("spawn", spawns(COUNT)), ("delete", deletes(COUNT))):
                storm = run_storm(session, requests, FOLLOWER, timeout=300)
                assert storm.done.is_set(), f"{len(storm.replies)} of {COUNT} {name} replies"
                assert all(ok for _, ok in storm.replies), f"a {name} was refused"
                # while the storm was served, the world went on: a status query sent with
                # many replies still to come overtook them (one sent when the server had
                # caught up may come after the last: there is nothing left to overtake)
                assert storm.statuses, "no status query got an answer"
                behind = [answered for _, answered, outstanding in storm.statuses
                          if outstanding >= BEHIND]
                assert all(answered < storm.last_reply for answered in behind), \
                    "a status query waited for the whole storm"
                assert storm.during(storm.readings), "no reading during the storm"
                assert storm.during([t for t, _ in storm.clocks]), "no clock during the storm"
                print(f"{name} storm: {report(storm)}")
            assert status(session).robots == [FOLLOWER]
            _, state = states.until(lambda s: True, timeout=10)  # it still reports...
            assert state.mode == "following"                  # ...and still follows
            assert bumps.queue.empty(), "the follower bumped into a wall"
        finally:
            assert stop_process(robot) == 0


def report(storm: Storm) -> str:
    """The figures of a storm (what benchmarks/storm.py prints)."""
    latencies = sorted(t - storm.fired for t, _ in storm.replies)
    waits = sorted(storm.waits)

    def pct(q: float, values=latencies) -> float:
        return values[min(len(values) - 1, int(q * len(values)))]

    span = storm.last_reply - storm.fired
    clocks = [(t, s) for t, s in storm.clocks if storm.fired <= t <= storm.last_reply]
    rtf = ((clocks[-1][1] - clocks[0][1]) / (clocks[-1][0] - clocks[0][0])
           if len(clocks) > 1 and clocks[-1][0] > clocks[0][0] else float("nan"))
    gaps = [b - a for a, b in zip(storm.during(storm.readings),
                                  storm.during(storm.readings)[1:])]
    status = (storm.status_answered - storm.sent) if storm.status_answered else float("nan")
    statuses = sorted(answered - sent for sent, answered, _ in storm.statuses)
    return (f"{storm.count} queries sent in {storm.sent - storm.fired:.2f} s; each reply "
            f"after its own query p50 {pct(0.5, waits) * 1000:.0f} ms, p99 "
            f"{pct(0.99, waits) * 1000:.0f} ms; after the first query p50 {pct(0.5):.2f} s, "
            f"p99 {pct(0.99):.2f} s, last {span:.2f} s; real-time factor "
            f"{rtf:.3f} over the storm; follower readings {len(storm.during(storm.readings))} "
            f"({len(storm.during(storm.readings)) / span if span else 0:.1f}/s, largest gap "
            f"{max(gaps, default=float('nan')):.3f} s); status answered "
            f"{status * 1000:.0f} ms after the last query went out; {len(statuses)} status "
            f"queries during the storm answered in "
            f"{statuses[len(statuses) // 2] * 1000 if statuses else 0:.0f} ms median, "
            f"{statuses[-1] * 1000 if statuses else 0:.0f} ms at most")
