"""The loop bench's collision reference: the server's spawn log read back, and the replay
of those spawns without the wire."""

from __future__ import annotations

import pytest
from support import MAPS, query, running_server

from common import keys
from common.messages import Pose, Spawned, SpawnRequest, decode
from lab.bench_loop import replay_collisions, spawn_schedule

P = keys.DEFAULT_PREFIX


@pytest.mark.system
def test_the_spawn_schedule_reads_each_body_the_server_logged(tmp_path):
    with running_server(tmp_path, "d.yaml") as (_, _, session):
        made = {}
        for robot_id in ("a", "b"):
            # a cold numba cache compiles the kernels at the first spawn: give it time
            kind, data = query(session, keys.spawn_key(P),
                               SpawnRequest(robot_id, None, None, None, 7), timeout=60)
            assert kind == "ok", data
            made[robot_id] = decode(data, Spawned).pose
    schedule = spawn_schedule(tmp_path / "server.log")
    assert [robot_id for _, robot_id, _ in schedule] == ["a", "b"]
    for when, robot_id, pose in schedule:
        assert when >= 0
        assert pose.x == pytest.approx(made[robot_id].x, abs=1e-3)
        assert pose.y == pytest.approx(made[robot_id].y, abs=1e-3)
        assert pose.theta == pytest.approx(made[robot_id].theta, abs=1e-3)


def test_the_schedule_reads_a_default_pose_line(tmp_path):
    log = tmp_path / "server.log"
    log.write_text("12:00:00 wallsim.server: spawned r1 at (1.000, -2.500, 3.100), default "
                   "pose after 50 tries, sim time 4.250 s\n"
                   "12:00:00 wallsim.server: spawned r0 at (0.500, 0.500, 0.000), sim time "
                   "1.000 s\n12:00:01 wallsim.server: deleted r0 (deleted on request)\n")
    assert spawn_schedule(log) == [(1.0, "r0", Pose(0.5, 0.5, 0.0)),
                                   (4.25, "r1", Pose(1.0, -2.5, 3.1))]


def test_the_replay_makes_each_body_at_its_time_and_counts_the_window():
    """A body due after the window is never made; a window of no length counts nothing."""
    schedule = [(0.0, "early", Pose(1.0, 1.0, 0.0)), (2.0, "late", Pose(1.5, 3.0, 0.0)),
                (10.0, "never", Pose(2.0, 2.0, 0.0))]
    assert replay_collisions(MAPS / "d.yaml", schedule, 0.0, 6.0)["robots"] == 2
    assert replay_collisions(MAPS / "d.yaml", schedule, 1.0, 1.0)["robots"] == 1
    assert replay_collisions(MAPS / "d.yaml", schedule, 6.0, 6.0)["collisions"] == 0
