"""Robot clients end to end: a server and two robot processes over local Zenoh.

The test judges the robots by itself, from the server's odometry and the map's geometry,
never from the controllers' own view of the world.
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
import zenoh

from common import keys
from common.maps import load_map
from common.messages import Collision, Odometry, RobotState
from robot.controller import load_params
from server.geometry import point_segment_distance
from support import (MAPS, Inbox, free_endpoint, open_client, running_server, status,
                     stop_process, wait_for_server, wallsim)

pytestmark = pytest.mark.system

P = keys.DEFAULT_PREFIX
FOLLOW_FOR = 120.0  # simulated seconds of following that each robot must show
SONAR_RANGE = 3.0
MIN_LIMIT, MAX_LIMIT = SONAR_RANGE / 8, 7 * SONAR_RANGE / 8


def wait_until_listed(session, robot_id, present=True, timeout=10.0) -> float:
    """Wall seconds until ``robot_id`` is (or is no longer) in the server's status."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if (robot_id in status(session).robots) == present:
            return time.monotonic() - start
    raise TimeoutError(f"{robot_id} {'never appeared' if present else 'never went away'}")


@pytest.mark.parametrize("map_name", ["d.yaml", "dd.yaml", "dd_image.yaml"])
def test_two_robots_find_and_follow_the_wall(tmp_path, map_name):
    world_map = load_map(MAPS / map_name)
    fast = load_params().fast_linear
    # ghosts: the paper's controller does not avoid other robots (that is issue 10's)
    with running_server(tmp_path, map_name, "--ghost-robots",
                        realtime_factor=8.0) as (endpoint, _, session):
        odom = Inbox(session, keys.any_robot(P, "odom"), Odometry)
        states = Inbox(session, keys.any_robot(P, "state"), RobotState)
        bumps = Inbox(session, keys.any_robot(P, "collision"), Collision)
        robots = [wallsim("robot", "--id", f"bot{i}", "-e", endpoint, "--seed", str(11 + i),
                          log=tmp_path / f"bot{i}.log") for i in range(2)]
        try:
            found: dict[str, float] = {}
            tracks: dict[str, list[Odometry]] = {"bot0": [], "bot1": []}
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                while not states.queue.empty():
                    key, state = states.next()
                    rid = keys.robot_id_of(key, P)
                    if state.tracked_sonar is not None:
                        found.setdefault(rid, state.stamp)
                key, o = odom.next(timeout=10)
                tracks[keys.robot_id_of(key, P)].append(o)
                if len(found) == 2 and all(
                        t and found.get(r) is not None and t[-1].stamp >= found[r] + FOLLOW_FOR
                        for r, t in tracks.items()):
                    break
            else:
                pytest.fail(f"robots did not find and follow a wall in time: found {found}")
        finally:
            for robot in robots:
                stop_process(robot)
        assert bumps.queue.empty(), f"collisions: {[bumps.next() for _ in range(3)]}"
        for rid, track in tracks.items():
            after = [o for o in track if found[rid] <= o.stamp <= found[rid] + FOLLOW_FOR]
            xy = np.array([(o.x, o.y) for o in after])
            distance = point_segment_distance(xy, world_map.segments)
            in_limits = np.mean((distance >= MIN_LIMIT) & (distance <= MAX_LIMIT))
            travelled = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
            span = after[-1].stamp - after[0].stamp
            assert in_limits >= 0.9, f"{rid}: {in_limits:.2%} of the time within limits"
            assert travelled >= 0.5 * fast * span, f"{rid}: {travelled:.1f} m in {span:.0f} s"


def test_a_killed_robot_leaves_no_ghost(tmp_path):
    with running_server(tmp_path, "dd.yaml") as (endpoint, _, session):
        tokens = Inbox(session, keys.alive_key(P, "doomed"))
        alive = session.liveliness().declare_subscriber(
            keys.alive_key(P, "doomed"), lambda s: tokens.queue.put(s.kind), history=True)
        robot = wallsim("robot", "--id", "doomed", "-e", endpoint, log=tmp_path / "robot.log")
        try:
            assert tokens.next(timeout=15) == zenoh.SampleKind.PUT  # spawned, token declared
            assert "doomed" in status(session).robots
            robot.send_signal(signal.SIGKILL)
            robot.wait(5)
            assert wait_until_listed(session, "doomed", present=False, timeout=5) < 1.0
        finally:
            stop_process(robot)
            alive.undeclare()


def test_sigterm_stops_deletes_and_exits_within_two_seconds(tmp_path):
    with running_server(tmp_path, "dd.yaml") as (endpoint, _, session):
        robot = wallsim("robot", "--id", "polite", "-e", endpoint, log=tmp_path / "robot.log")
        commands = Inbox(session, keys.cmd_vel_key(P, "polite"))
        try:
            wait_until_listed(session, "polite")
            commands.next(timeout=10)  # it is driving
            start = time.monotonic()
            robot.send_signal(signal.SIGTERM)
            robot.wait(5)
            assert time.monotonic() - start < 2.0 and robot.returncode == 0
            assert "polite" not in status(session).robots
        finally:
            stop_process(robot)
        log = (tmp_path / "robot.log").read_text()
        assert "polite: spawned" in log and "polite: stopped" in log


def test_bad_robot_arguments_fail_with_one_line(tmp_path):
    for argv, needle in ([("--x-range", "1", "2"), "--x-range"],
                         [("--description", str(tmp_path / "none.yaml")), "none.yaml"],
                         [("--id", "a/b"), "--id"]):
        child = wallsim("robot", *argv, "--spawn-timeout", "1", log=tmp_path / "bad.log")
        assert child.wait(20) == 2
        lines = (tmp_path / "bad.log").read_text().strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0]


def test_a_robot_survives_a_server_restart(tmp_path):
    """The server goes away and a new one comes up on the same endpoint: the robot spawns
    its body again by itself, drives it, and still leaves no ghost when it dies."""
    endpoint = free_endpoint()
    first = wallsim("server", "--map", str(MAPS / "dd.yaml"), "-l", endpoint,
                    log=tmp_path / "server1.log")
    robot = wallsim("robot", "--id", "phoenix", "-e", endpoint, log=tmp_path / "robot.log")
    second = None
    try:
        session = open_client(endpoint)
        try:
            wait_for_server(session)
            wait_until_listed(session, "phoenix", timeout=20)
        finally:
            session.close()
        stop_process(first)
        second = wallsim("server", "--map", str(MAPS / "dd.yaml"), "-l", endpoint,
                         log=tmp_path / "server2.log")
        session = open_client(endpoint)
        try:
            wait_for_server(session)
            commands = Inbox(session, keys.cmd_vel_key(P, "phoenix"))
            wait_until_listed(session, "phoenix", timeout=20)  # re-spawned, not restarted
            commands.next(timeout=10)  # and driving again
            assert robot.poll() is None
            robot.send_signal(signal.SIGKILL)
            robot.wait(5)
            assert wait_until_listed(session, "phoenix", present=False, timeout=5) < 1.0
        finally:
            session.close()
        assert "spawned again" in (tmp_path / "robot.log").read_text()
    finally:
        stop_process(robot)
        if second is not None:
            stop_process(second)
        stop_process(first)
