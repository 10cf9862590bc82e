"""The loop bench's collision reference: the server's spawn log read back, and the replay
of those spawns without the wire."""

from __future__ import annotations

import math

import pytest
from support import MAPS, Inbox, query, running_server

from common import keys
from common.messages import Pose, SonarScan, Spawned, SpawnRequest, decode
from lab.bench_loop import REPLAYS, collision_bound, replay_collisions, spawn_schedule

P = keys.DEFAULT_PREFIX


@pytest.mark.system
def test_the_spawn_schedule_reads_each_body_the_server_logged(tmp_path):
    # --orphan-grace 0: these bodies have no client (no token), and must stay
    with running_server(tmp_path, "d.yaml", "--orphan-grace", "0") as (_, _, session):
        scans = Inbox(session, keys.sonars_key(P, "a"), SonarScan)  # only a is listened to
        made = {}
        for robot_id in ("a", "b"):
            # a cold numba cache compiles the kernels at the first spawn: give it time
            kind, data = query(session, keys.spawn_key(P),
                               SpawnRequest(robot_id, None, None, None, 7), timeout=60)
            assert kind == "ok", data
            made[robot_id] = decode(data, Spawned).pose
        _, first = scans.next(timeout=60)  # a cold cache compiles the sonar kernels too
    schedule = spawn_schedule(tmp_path / "server.log")
    assert [robot_id for _, robot_id, _, _ in schedule] == ["a", "b"]
    starts = {robot_id: first_scan for _, robot_id, _, first_scan in schedule}
    assert starts["a"] == pytest.approx(first.stamp, abs=1e-3)
    assert starts["b"] == math.inf  # no scan went out: nobody listened
    for when, robot_id, pose, _ in schedule:
        assert when >= 0
        assert pose.x == pytest.approx(made[robot_id].x, abs=1e-3)
        assert pose.y == pytest.approx(made[robot_id].y, abs=1e-3)
        assert pose.theta == pytest.approx(made[robot_id].theta, abs=1e-3)


def test_the_schedule_reads_a_default_pose_line(tmp_path):
    log = tmp_path / "server.log"
    log.write_text("12:00:00 wallsim.server: spawned r1 at (1.000, -2.500, 3.100), default "
                   "pose after 50 tries, sim time 4.250 s\n"
                   "12:00:00 wallsim.server: spawned r0 at (0.500, 0.500, 0.000), sim time "
                   "1.000 s\n12:00:01 wallsim.server: first sonar scan of r0 sent, sim time "
                   "1.250 s\n12:00:01 wallsim.server: deleted r0 (deleted on request)\n")
    assert spawn_schedule(log) == [(1.0, "r0", Pose(0.5, 0.5, 0.0), 1.25),
                                   (4.25, "r1", Pose(1.0, -2.5, 3.1), math.inf)]


def test_the_replay_makes_each_body_at_its_time_and_counts_the_window():
    """A body due after the window is never made; a window of no length counts nothing."""
    schedule = [(0.0, "early", Pose(1.0, 1.0, 0.0), 0.0),
                (2.0, "late", Pose(1.5, 3.0, 0.0), 2.0),
                (10.0, "never", Pose(2.0, 2.0, 0.0), 10.0)]
    assert replay_collisions(MAPS / "d.yaml", schedule, 0.0, 6.0)["robots"] == 2
    assert replay_collisions(MAPS / "d.yaml", schedule, 1.0, 1.0)["robots"] == 1
    assert replay_collisions(MAPS / "d.yaml", schedule, 6.0, 6.0)["collisions"] == 0


def test_the_replay_keeps_a_body_still_until_its_client_got_its_first_scan():
    """Over the wire a robot's controller starts at the first scan its client got (its
    streams are declared after the spawn's reply); the replay starts it there too."""
    def travelled(first_scan: float, end: float) -> float:
        schedule = [(0.0, "r", Pose(1.0, 1.0, 0.0), first_scan)]
        return replay_collisions(MAPS / "d.yaml", schedule, 0.0, end)["distance_m"]

    assert travelled(0.0, 4.0) > 0.1
    assert travelled(math.inf, 4.0) == 0.0
    assert travelled(3.0, 2.9) == 0.0
    assert 0.0 < travelled(3.0, 4.0) < travelled(0.0, 4.0)


def test_the_collision_bound_is_a_99_percent_prediction_interval():
    """One more run drawn like the replays is above the bound 1 time in 100 (the wire adds
    no bumps); with the replays' spread of the bench (sd 5-8 % of the count), a run with
    30 % more bumps is caught most times and one with 50 % more nearly always."""
    import numpy as np

    assert collision_bound([10, 12, 14, 16]) == pytest.approx(
        13 + 4.541 * np.std([10, 12, 14, 16], ddof=1) * math.sqrt(1.25))
    assert collision_bound([7]) == 7.0
    rng = np.random.default_rng(5)
    draws = rng.normal(800, 60, (4000, REPLAYS + 1))
    bounds = np.array([collision_bound(list(row[:-1])) for row in draws])
    assert 0.004 < np.mean(draws[:, -1] > bounds) < 0.02
    assert np.mean(draws[:, -1] * 1.3 > bounds) > 0.6
    assert np.mean(draws[:, -1] * 1.5 > bounds) > 0.95
