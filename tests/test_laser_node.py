"""Lasers over real Zenoh: the server publishes LaserScan on P/robots/<id>/scan/<name> to a
client in this process, and a viewer process forwards it in its frames."""

from __future__ import annotations

import math

import pytest

from common import keys
from common.messages import (DeleteRequest, LaserDescription, LaserScan, Pose, RobotDescription,
                             SpawnRequest, Spawned, decode)
from support import Inbox, query, running_server
from test_viewer_backend import Viewer, robot_by_id

pytestmark = pytest.mark.system

P = keys.DEFAULT_PREFIX
# d.yaml: arena [0, 12] x [0, 14]; facing the arena wall x = 0 from (1, 7), the laser 0.1 m
# ahead of the centre: 0.9 m to the wall straight ahead
LASER = LaserDescription("front", Pose(0.1, 0.0, 0.0), min_angle=-0.3, max_angle=0.3,
                         min_range=0.1, max_range=4.0, rays=61, rate=10.0)
ROBOT = RobotDescription(name="laser", radius=0.2, lasers=[LASER])


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("laser"), "d.yaml") as running:
        yield running


def test_a_scan_is_published_with_the_ros_fields_and_the_walls_distances(server):
    _, _, session = server
    kind, data = query(session, keys.spawn_key(P),
                       SpawnRequest(id="scanner", description=ROBOT, pose=Pose(1.0, 7.0, math.pi)))
    assert kind == "ok", data
    assert decode(data, Spawned).id == "scanner"
    scans = Inbox(session, keys.scan_key(P, "scanner", "front"), LaserScan)
    try:
        key, first = scans.next()
        _, second = scans.until(lambda s: s.seq > first.seq)
    finally:
        scans.close()
        query(session, keys.delete_key(P), DeleteRequest("scanner"))
    assert key == f"{P}/robots/scanner/scan/front"
    assert first.frame_id == "scanner/front" and len(first.ranges) == 61
    assert (first.angle_min, first.angle_max, first.range_min, first.range_max) == \
        (-0.3, 0.3, 0.1, 4.0)
    assert first.angle_increment == pytest.approx(0.01)
    assert first.scan_time == pytest.approx(0.1) and first.time_increment == 0.0
    assert second.stamp - first.stamp == pytest.approx(0.1 * (second.seq - first.seq))
    for i, value in enumerate(second.ranges):  # standing still, facing x = 0
        angle = first.angle_min + i * first.angle_increment
        assert value == pytest.approx(0.9 / math.cos(angle), abs=1e-6)


def test_the_viewer_forwards_the_laser_in_its_frames(server, tmp_path):
    endpoint, _, session = server
    viewer = Viewer(endpoint, tmp_path / "viewer.log")
    try:
        kind, data = query(session, keys.spawn_key(P),
                           SpawnRequest(id="seen", description=ROBOT, pose=Pose(1.0, 5.0, math.pi),
                                        static=True))
        assert kind == "ok", data

        def scanned(frame):
            robot = robot_by_id(frame, "seen")
            return robot is not None and robot.get("lasers")

        frame = viewer.frame_where(scanned, timeout=20.0)
        [laser] = robot_by_id(frame, "seen")["lasers"]
        assert laser["name"] == "front" and laser["mount"] == [0.1, 0.0, 0.0]
        assert len(laser["ranges"]) == 61 and laser["ranges"][30] == pytest.approx(0.9, abs=1e-3)
        assert laser["angle_min"] == pytest.approx(-0.3)
    finally:
        query(session, keys.delete_key(P), DeleteRequest("seen"))
        code, _ = viewer.stop()
    assert code == 0


SECTORS_ONLY = """\
name: laser_only
radius: 0.2
sensors: []
lasers:
  - name: scan
    pose: {x: 0.0, y: 0.0, theta: 0.0}
    min_angle: -1.5708
    max_angle: 1.5708
    min_range: 0.3
    max_range: 3.0
    rays: 181
    rate: 10.0
    sectors:
      - {name: left, angle: 0.7854, field_of_view: 0.5236}
      - {name: right, angle: -0.7854, field_of_view: 0.5236}
"""


def test_a_wallsim_robot_follows_the_wall_with_its_lasers_sectors_over_zenoh(tmp_path):
    """No sonar at all: the robot client reads its laser's scans (P/robots/<id>/scan/scan),
    turns them into its two sectors and follows the wall as with sonars."""
    from common.messages import Collision, RobotState
    from support import stop_process, wallsim

    description = tmp_path / "laser_only.yaml"
    description.write_text(SECTORS_ONLY)
    with running_server(tmp_path, "dd.yaml", realtime_factor=4.0) as (endpoint, _, session):
        states = Inbox(session, keys.state_key(P, "lz"), RobotState)
        bumps = Inbox(session, keys.collision_key(P, "lz"), Collision)
        robot = wallsim("robot", "--id", "lz", "--description", str(description), "-e",
                        endpoint, "--seed", "7", log=tmp_path / "robot.log")
        try:
            _, state = states.until(lambda s: s.mode == "following", timeout=60)
            assert state.tracked_sonar in ("left", "right")
            assert bumps.queue.empty()
        finally:
            stop_process(robot)
            states.close()
            bumps.close()
