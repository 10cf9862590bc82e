"""Laser scanners: descriptions (bad fields refused, naming them), the engine's scans against
analytic distances, their schedule and rows, the sectors a controller may read, the wire
limits and the viewer's scene. No processes here (tests/test_laser_node.py has those)."""

from __future__ import annotations

import json
import math

import msgspec
import numpy as np
import pytest

from common import wire
from common.description import DESCRIPTIONS_DIR, load_description, validate_description
from common.errors import WallsimError
from common.maps import load_map
from common.messages import (MAX_LASER_RAYS, LaserDescription, LaserScan, LaserSector, Pose,
                             RobotDescription, SensorDescription, encode)
from common.yamlfile import decode_yaml
from lab.episodes import EpisodeSpec, run_inproc
from robot.controller import load_params
from robot.laser_sectors import sector_readings
from robot.pilot import Pilot
from server.engine import World
from server.outputs import laser_scan
from support import MAPS
from test_engine import make_map
from viewer.scene import Scene

FRONT = LaserDescription("front", Pose(0.1, 0.0, 0.0), min_angle=-1.0, max_angle=1.0,
                         min_range=0.1, max_range=3.0, rays=21, rate=10.0)
WALL_X = 2.0  # a wall x = 2 from y = -10 to 10


def laser_robot(*lasers, sensors=()) -> RobotDescription:
    return RobotDescription(name="laser", radius=0.2, sensors=list(sensors), lasers=list(lasers))


def replace(laser, **fields):
    return msgspec.structs.replace(laser, **fields)


# ---------------------------------------------------------------------- descriptions
def test_the_shipped_laser_robot_is_the_default_robot_with_a_laser():
    default, laser = load_description(), load_description(DESCRIPTIONS_DIR / "laser.yaml")
    assert laser.sensors == default.sensors and laser.radius == default.radius
    assert [(s.name, s.rays, s.min_range, s.max_range) for s in laser.lasers] == \
        [("front", 241, 0.1, 4.0)]
    assert default.lasers == []  # the paper's robot has none


@pytest.mark.parametrize("change, field", [
    (dict(rays=MAX_LASER_RAYS + 1), "lasers[0].rays"),
    (dict(rate=1000.0), "lasers[0].rate"),
    (dict(rate=float("nan")), "lasers[0].rate"),
    (dict(max_range=float("inf")), "lasers[0].max_range"),
    (dict(min_range=5.0), "lasers[0]: min_range must be below max_range"),
    (dict(min_angle=1.0, max_angle=-1.0), "lasers[0]: min_angle must be below max_angle"),
    (dict(max_angle=4.0), "lasers[0].max_angle"),
    (dict(min_angle=float("-inf")), "lasers[0].min_angle"),
    (dict(pose=Pose(1e9, 0.0, 0.0)), "lasers[0].pose.x"),
    (dict(pose=Pose(0.0, 0.0, float("nan"))), "lasers[0].pose.theta"),
    (dict(name="a/b"), "lasers[0].name"),
    (dict(name="left"), "lasers[0].name: duplicate sensor name"),
    (dict(sectors=[LaserSector("s", 2.0)]), "lasers[0].sectors[0].angle"),
    (dict(sectors=[LaserSector("s", 0.0, 0.0)]), "lasers[0].sectors[0].field_of_view"),
    (dict(sectors=[LaserSector("s", 0.0), LaserSector("s", 0.1)]),
     "lasers[0].sectors[1].name: duplicate"),
])
def test_a_bad_laser_field_is_refused_in_one_line_naming_it(change, field):
    sonar = SensorDescription("left", Pose(0.0, 0.0, 0.0))
    description = laser_robot(replace(FRONT, **change), sensors=[sonar])
    with pytest.raises(WallsimError) as error:
        validate_description(description, "robot.yaml", max_rate=50.0)
    message = str(error.value)
    assert message.startswith("robot.yaml: ") and field in message and "\n" not in message


def test_a_laser_field_of_the_wrong_kind_in_a_file_is_refused_naming_it():
    text = b"lasers:\n  - name: front\n    pose: {x: 0, y: 0}\n    rays: 1\n"
    with pytest.raises(WallsimError, match=r"lasers\[0\]\.rays"):
        decode_yaml(text, RobotDescription, "robot.yaml")
    text = b"lasers:\n  - name: front\n    pose: {x: 0, y: 0}\n    num_rays: 10\n"
    with pytest.raises(WallsimError, match="num_rays"):
        decode_yaml(text, RobotDescription, "robot.yaml")


def test_the_engine_refuses_a_laser_it_cannot_cast():
    world = World(make_map())
    with pytest.raises(ValueError, match=r"lasers\[0\]"):
        world.spawn("a", laser_robot(replace(FRONT, max_range=float("nan"))), pose=Pose(0, 0))
    assert len(world) == 0


# ---------------------------------------------------------------------- the engine's scans
def angles_of(laser) -> np.ndarray:
    return laser.min_angle + (laser.max_angle - laser.min_angle) / (laser.rays - 1) * \
        np.arange(laser.rays)


def expected_to_wall(origin_x: float, laser, heading: float = 0.0) -> np.ndarray:
    """Analytic ranges to the wall x = WALL_X, REP-117 classified."""
    a = angles_of(laser) + heading
    with np.errstate(divide="ignore"):
        d = np.where(np.cos(a) > 0, (WALL_X - origin_x) / np.cos(a), np.inf)
    d = np.where(d > laser.max_range, np.inf, d)
    return np.where(d < laser.min_range, -np.inf, d)


def test_a_robot_facing_a_wall_reads_the_analytic_distance_on_every_ray():
    world = World(make_map([(WALL_X, -10.0, WALL_X, 10.0)]))
    world.spawn("a", laser_robot(FRONT), pose=Pose(0.0, 0.0, 0.0))
    ranges = world.scan_all().ranges_of(0)
    expected = expected_to_wall(0.1, FRONT)
    assert np.isinf(expected).sum() == 4 and (expected == np.inf).sum() == 4  # beyond range
    np.testing.assert_allclose(ranges, expected, rtol=1e-12, atol=1e-12)
    assert ranges[10] == pytest.approx(1.9, abs=1e-12)  # straight ahead


def test_a_turned_robot_and_a_turned_mount_read_the_same_wall():
    world = World(make_map([(WALL_X, -10.0, WALL_X, 10.0)]))
    mounted = replace(FRONT, pose=Pose(0.0, 0.0, 0.3))
    world.spawn("a", laser_robot(mounted), pose=Pose(0.0, 0.0, -0.3))
    np.testing.assert_allclose(world.scan_all().ranges_of(0),
                               expected_to_wall(0.0, FRONT), rtol=1e-12)


def test_closer_than_min_range_reads_minus_inf():
    world = World(make_map([(WALL_X, -10.0, WALL_X, 10.0)]))
    near = replace(FRONT, min_range=0.5)
    world.spawn("a", laser_robot(near), pose=Pose(WALL_X - 0.45, 0.0, 0.0))  # 0.35 m away
    ranges = world.scan_all().ranges_of(0)
    assert ranges[10] == -math.inf
    np.testing.assert_allclose(ranges, expected_to_wall(WALL_X - 0.35, near), rtol=1e-12)


def test_other_robots_are_hit_unless_ghosts():
    for interact in (True, False):
        world = World(make_map([(WALL_X, -10.0, WALL_X, 10.0)]), robots_interact=interact)
        world.spawn("a", laser_robot(FRONT), pose=Pose(0.0, 0.0, 0.0))
        world.spawn("b", RobotDescription(radius=0.2), pose=Pose(1.0, 0.0, 0.0))
        ranges = world.scan_all().ranges_of(0)
        if interact:  # the disc of radius 0.2 at x = 1: 0.7 ahead of the mount at x = 0.1
            assert ranges[10] == pytest.approx(0.7, abs=1e-12)
            a = angles_of(FRONT)[9]  # a ray 0.1 rad off: the disc's near intersection
            b = -0.9 * math.cos(a)
            assert ranges[9] == pytest.approx(-b - math.sqrt(b * b - (0.81 - 0.04)), abs=1e-12)
            assert ranges[0] == expected_to_wall(0.1, FRONT)[0]  # misses the disc
        else:
            np.testing.assert_allclose(ranges, expected_to_wall(0.1, FRONT), rtol=1e-12)


def test_a_laser_ray_reads_what_a_sonar_along_it_reads():
    """The same grid walk and segment formula: bit for bit on a real map."""
    world = World(load_map(MAPS / "dd.yaml"))
    laser = LaserDescription("scan", Pose(0.1, 0.05, 0.2), min_angle=-0.5, max_angle=0.5,
                             min_range=0.0, max_range=8.0, rays=3)
    sonars = [SensorDescription(f"s{i}", Pose(0.1, 0.05, 0.2 + a), field_of_view=1e-9,
                                min_range=0.0, max_range=8.0, rays=2)
              for i, a in enumerate(angles_of(laser))]
    world.spawn("a", laser_robot(laser, sensors=sonars), region=None, seed=3)
    ranges = world.scan_all().ranges_of(0)
    sonar = world.sense_all().range
    assert np.isfinite(ranges).sum() >= 2
    np.testing.assert_allclose(ranges, sonar, rtol=1e-8)  # two rays 1e-9 rad apart


def test_scans_fall_due_at_their_rate_with_their_sequence_and_stamp():
    world = World(make_map([(WALL_X, -10.0, WALL_X, 10.0)]))
    world.spawn("a", laser_robot(replace(FRONT, rate=5.0)), pose=Pose(0.0, 0.0, 0.0))
    result = world.step(1.0)
    scans = result.scans
    assert scans.seq.tolist() == [0, 1, 2, 3, 4] and len(result.readings) == 0
    np.testing.assert_allclose(scans.stamp, [0.02, 0.22, 0.42, 0.62, 0.82])
    assert scans.start.tolist() == [0, 21, 42, 63, 84, 105]
    assert world.step_to_next_reading().sim_time == pytest.approx(1.02)


def test_removing_robots_keeps_each_laser_with_its_robot():
    world = World(make_map([(WALL_X, -10.0, WALL_X, 10.0)]))
    world.spawn("a", laser_robot(FRONT), pose=Pose(0.0, -5.0, 0.0))
    world.spawn("b", RobotDescription(radius=0.2), pose=Pose(0.0, 5.0, 0.0))
    world.spawn("c", laser_robot(replace(FRONT, name="c1"), replace(FRONT, name="c2")),
                pose=Pose(1.0, 0.0, 0.0))
    world.remove("a")  # c moves into a's row
    scans = world.scan_all()
    assert [world.robot_id(r) for r in scans.robot.tolist()] == ["c", "c"]
    assert [world.laser(i).name for i in scans.laser.tolist()] == ["c1", "c2"]
    assert scans.ranges_of(0)[10] == pytest.approx(0.9)
    world.remove("c")
    assert len(world.scan_all()) == 0 and len(world.step(1.0).scans) == 0


def test_a_world_without_lasers_steps_as_before():
    world = World(load_map(MAPS / "dd.yaml"))
    world.spawn("a", load_description(), seed=1)
    result = world.step(1.0)
    assert len(result.scans) == 0 and len(result.readings) == 20


# ---------------------------------------------------------------------- messages
def test_a_laser_scan_carries_the_ros_fields_and_its_wire_limit():
    laser = replace(FRONT, rays=MAX_LASER_RAYS)
    scan = laser_scan(laser, "r/front", 3, 1.5, [math.inf] * MAX_LASER_RAYS)
    assert (scan.angle_min, scan.angle_max, scan.range_min, scan.range_max) == \
        (-1.0, 1.0, 0.1, 3.0)
    assert scan.angle_increment == pytest.approx(2.0 / (MAX_LASER_RAYS - 1))
    assert scan.scan_time == pytest.approx(0.1) and scan.time_increment == 0.0
    assert wire.client_decode(encode(scan), LaserScan) == scan
    longer = msgspec.structs.replace(scan, ranges=[1.0] * (MAX_LASER_RAYS + 1))
    with pytest.raises(wire.PayloadRefused) as refused:
        wire.client_decode(encode(longer), LaserScan)
    assert refused.value.reason == "too_long"


# ---------------------------------------------------------------------- sectors
def test_sectors_read_the_nearest_return_in_their_rays():
    laser = replace(FRONT, sectors=[LaserSector("ahead", 0.0, 0.25), LaserSector("edge", -1.0,
                                                                                 0.05),
                                    LaserSector("close", 0.5, 0.05)])
    ranges = np.full(21, math.inf)
    ranges[9:12] = [1.2, 1.0, 1.1]
    ranges[8] = 0.5      # 0.2 rad off: outside the 0.25 rad cone's half (0.125)
    ranges[15] = -math.inf
    assert sector_readings(laser, 2.0, ranges) == [("ahead", 2.0, 1.0), ("edge", 2.0, math.inf),
                                                   ("close", 2.0, -math.inf)]


def test_a_robot_with_sectors_only_follows_walls_with_its_laser():
    sectors = [LaserSector("left", 0.7854, 0.5236), LaserSector("right", -0.7854, 0.5236)]
    laser = LaserDescription("scan", Pose(0.0, 0.0, 0.0), min_angle=-1.5708, max_angle=1.5708,
                             min_range=0.3, max_range=3.0, rays=181, sectors=sectors)
    description = laser_robot(laser)
    assert sorted(Pilot(description).readings.periods) == ["left", "right"]
    dd = load_map(MAPS / "dd.yaml")
    record = run_inproc(EpisodeSpec(0, 7, 120.0, dd.start_region), dd, description,
                        load_params())
    assert record.found_wall_at is not None and record.collisions == 0


# ---------------------------------------------------------------------- the viewer's scene
def test_the_scene_keeps_each_scan_for_its_described_laser_only():
    scene = Scene(clock=lambda: 0.0)
    scene.add_robot("r", 1.0, 2.0, 0.0, 0.0)
    scene.add_robot("plain", 3.0, 2.0, 0.0, 0.0)
    scene.set_description("r", encode(laser_robot(FRONT)))
    scene.set_description("plain", encode(load_description()))
    scan = laser_scan(FRONT, "r/front", 0, 0.5, [math.inf, -math.inf] + [1.23456] * 19)
    scene.on_scan("r", "front", encode(scan))
    scene.on_scan("r", "front", b"\x93garbage")
    frame = json.loads(scene.frame_json())
    robots = {r["id"]: r for r in frame["robots"]}
    assert "lasers" not in robots["plain"] and frame["bad_payloads"] == 1
    [entry] = robots["r"]["lasers"]
    assert entry["name"] == "front" and entry["mount"] == [0.1, 0.0, 0.0]
    assert entry["ranges"][:3] == [None, None, 1.235] and len(entry["ranges"]) == 21
    assert entry["angle_min"] == -1.0 and entry["angle_increment"] == pytest.approx(0.1)
    assert entry["range_max"] == 3.0
