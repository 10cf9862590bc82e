"""wallsim across hosts with their own network stacks (network namespaces on a bridge).

A router on host A, the server on host B, two robots on host C that know only the router's
address. The robots find and follow the wall; host C's link goes down and the server stops
both robots within the command timeout; the link comes back and they carry on, never
restarted.
"""

from __future__ import annotations

import time

import pytest

from common import keys
from common.messages import Collision, Odometry, RobotState
from support import MAPS, Inbox, open_client, stop_process, wait_for_server

import netns

P = keys.DEFAULT_PREFIX
pytestmark = [pytest.mark.system, pytest.mark.skipif(netns.available() is not None,
                                reason=str(netns.available()))]


@pytest.fixture
def network():
    net = netns.Network()
    try:
        yield net
    finally:
        net.close()


def latest_by_robot(inbox: Inbox, ids: set[str], until: float) -> dict[str, Odometry]:
    """Read odometry until ``until`` (wall clock); the newest message of each robot."""
    newest: dict[str, Odometry] = {}
    while time.monotonic() < until:
        try:
            key, odom = inbox.next(timeout=max(0.01, until - time.monotonic()))
        except Exception:
            break
        robot_id = keys.robot_id_of(key, P)
        if robot_id in ids:
            newest[robot_id] = odom
    return newest


def test_robots_on_another_host_survive_a_cut_link(network, tmp_path):
    router_ip = network.host("a")
    network.host("b")
    network.host("c")
    router = f"tcp/{router_ip}:7447"
    processes = [network.wallsim("a", ["router", "-l", router], tmp_path / "router.log")]
    try:
        processes.append(network.wallsim(
            "b", ["server", "--map", str(MAPS / "dd.yaml"), "-m", "client", "-e", router,
                  "--realtime-factor", "2", "--cmd-timeout", "0.5"], tmp_path / "server.log"))
        session = open_client(router, timeout=20)
        try:
            wait_for_server(session)
            odom = Inbox(session, keys.any_robot(P, "odom"), Odometry)
            states = Inbox(session, keys.any_robot(P, "state"), RobotState)
            bumps = Inbox(session, keys.any_robot(P, "collision"), Collision)
            robots = [network.wallsim("c", ["robot", "--id", f"far{i}", "-e", router,
                                             "--seed", str(i)], tmp_path / f"far{i}.log")
                      for i in range(2)]
            processes += robots
            ids = {"far0", "far1"}
            following: set[str] = set()
            while following != ids:  # both find a wall
                key, state = states.next(timeout=30)
                if state.tracked_sonar is not None:
                    following.add(keys.robot_id_of(key, P))
            moving = latest_by_robot(odom, ids, time.monotonic() + 4.0)
            assert set(moving) == ids and all(o.linear > 0 for o in moving.values()), moving

            network.link("c", up=False)  # host C drops off the network
            cut = time.monotonic()
            # within the command timeout (0.5 s simulated = 0.25 s wall at factor 2) plus
            # an odometry period, the server has stopped both bodies
            stopped: dict[str, Odometry] = {}
            while stopped.keys() != ids:
                key, o = odom.next(timeout=5)
                rid = keys.robot_id_of(key, P)
                if rid in ids and o.linear == 0.0 and o.angular == 0.0:
                    stopped[rid] = o
            assert time.monotonic() - cut < 2.0
            still = latest_by_robot(odom, ids, time.monotonic() + 2.0)
            for rid in ids:  # standing still while cut off
                assert (still[rid].x, still[rid].y) == (stopped[rid].x, stopped[rid].y)
            assert bumps.queue.empty(), "no collision while cut off"

            network.link("c", up=True)  # back, well within Zenoh's 10 s link lease
            resumed: set[str] = set()
            deadline = time.monotonic() + 20
            while resumed != ids and time.monotonic() < deadline:
                key, o = odom.next(timeout=10)
                rid = keys.robot_id_of(key, P)
                if rid in ids and o.linear > 0:
                    resumed.add(rid)
            assert resumed == ids, "the robots did not resume"
            assert all(robot.poll() is None for robot in robots), "never restarted"
            assert bumps.queue.empty()
        finally:
            session.close()
    finally:
        for process in reversed(processes):
            stop_process(process)
