"""The world engine (server/engine.py) and the ray caster (server/geometry.py).

Geometry tests build WorldMaps by hand so that every expected distance is exact; the
ray-casting tests check against shapely on the shipped dd map.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import msgspec
import numpy as np
import pytest
import shapely

from common.description import load_description
from common.maps import WorldMap, load_map
from common.messages import KinematicNoise, Pose, Region, RobotDescription, SensorDescription
from server.engine import (
    PLACEMENT_TRIES,
    CollisionEvent,
    PlacementError,
    World,
    integrate_arc,
    ray_offsets,
    wrap_angle,
)
from server.geometry import cast_rays, point_segment_distance

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "maps"
TAU = 2 * math.pi


# --- helpers -----------------------------------------------------------------------------


def make_map(segments=(), bounds=(-50.0, -50.0, 50.0, 50.0), spawn=Pose(0.0, 0.0, 0.0),
             region: Region | None = None, name: str = "test") -> WorldMap:
    """A WorldMap with exactly these wall segments (no arena walls unless listed)."""
    seg = np.ascontiguousarray(np.asarray(segments, dtype=float).reshape(-1, 4))
    seg.setflags(write=False)
    walls = shapely.multilinestrings(shapely.linestrings(seg.reshape(-1, 2, 2)))
    return WorldMap(name=name, bounds=tuple(float(v) for v in bounds), segments=seg, walls=walls,
                    spawn=spawn, start_region=region, source="<test>")


@pytest.fixture(scope="module")
def default_robot() -> RobotDescription:
    """STDR's standard sonar on each side, looking straight left and right (the geometry
    below relies on these numbers; the shipped robot turns its sonars forward instead)."""
    sonar = load_description().sensors[0]
    assert (sonar.min_range, sonar.max_range, sonar.rate) == (0.3, 3.0, 10.0)
    sides = [msgspec.structs.replace(sonar, name=name, pose=Pose(0.0, 0.2 * sign,
                                                                    sign * math.pi / 2))
             for name, sign in (("left", 1), ("right", -1))]
    return RobotDescription(name="sides", radius=0.2, sensors=sides)


@pytest.fixture(scope="module")
def dd_map() -> WorldMap:
    return load_map(MAPS / "dd.yaml")


BARE = RobotDescription(radius=0.2)  # no sensors; limits 0.5 m/s, 1.5 rad/s


def left_sonar(**kw) -> SensorDescription:
    """A sonar on the left rim looking left (+y in the body frame)."""
    return SensorDescription(name="left", pose=Pose(0.0, 0.2, math.pi / 2), **kw)


def run_ticks(world: World, ticks: int):
    """Step tick by tick; returns the StepResults."""
    return [world.step(world.tick_dt) for _ in range(ticks)]


def readings_of(world: World, res) -> list:
    """A StepResult's readings (arrays) as SonarReading objects."""
    return world.sonar_readings(res.readings)


def tick_readings(world: World) -> list:
    return readings_of(world, world.step(world.tick_dt))


def next_ranges(world: World, max_ticks: int = 100) -> dict[str, float]:
    """Step until the next tick with sonar readings; their ranges by sensor name."""
    for _ in range(max_ticks):
        res = world.step(world.tick_dt)
        if res.readings:
            return {r.sensor.name: r.range for r in readings_of(world, res)}
    raise AssertionError("no readings")


# --- kinematics --------------------------------------------------------------------------


def test_integrate_arc_straight_moves_v_dt_along_heading():
    x, y, theta = integrate_arc(1.0, 2.0, 0.3, 0.5, 0.0, 0.1)
    assert float(x) == pytest.approx(1.0 + 0.05 * math.cos(0.3), abs=1e-12)
    assert float(y) == pytest.approx(2.0 + 0.05 * math.sin(0.3), abs=1e-12)
    assert float(theta) == pytest.approx(0.3, abs=1e-15)
    # backwards too, and vectorised over rows
    xs, ys, ts = integrate_arc([0.0, 0.0], [0.0, 0.0], [0.0, math.pi / 2], [-1.0, 2.0], [0.0, 0.0], 0.5)
    np.testing.assert_allclose(xs, [-0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(ys, [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ts, [0.0, math.pi / 2], atol=1e-15)


def test_integrate_arc_near_straight_bends_like_the_arc():
    # |w dt| below the straight-line threshold: the step still leaves along the mean heading
    v, w, dt = 2.0, 2e-10, 1.0  # the exact arc: x = v dt (1 - (w dt)^2 / 6), y = v dt w dt / 2
    x, y, theta = integrate_arc(0.0, 0.0, 0.0, v, w, dt)
    assert float(x) == pytest.approx(v * dt, abs=1e-15)
    assert float(y) == pytest.approx(v * dt * w * dt / 2, rel=1e-6)
    assert float(theta) == pytest.approx(w * dt, rel=1e-12)


def test_integrate_arc_pure_rotation_keeps_position():
    x, y, theta = integrate_arc(3.0, -4.0, 0.2, 0.0, 1.5, 0.1)
    assert (float(x), float(y)) == (3.0, -4.0)
    assert float(theta) == pytest.approx(0.35, abs=1e-12)
    x, y, theta = integrate_arc(3.0, -4.0, 0.2, 0.0, -1.5, 3.0)  # turns through -pi: wraps
    assert (float(x), float(y)) == (3.0, -4.0)
    assert float(theta) == pytest.approx(0.2 - 4.5 + TAU, abs=1e-12)


def test_integrate_arc_single_step_is_exact_arc():
    # one big step of a quarter circle: radius v/w = 2, from (0, 0) heading +x to (2, 2) heading +y
    x, y, theta = integrate_arc(0.0, 0.0, 0.0, 1.0, 0.5, math.pi)
    assert (float(x), float(y), float(theta)) == pytest.approx((2.0, 2.0, math.pi / 2), abs=1e-12)


def test_full_circle_through_world_step_is_exact():
    world = World(make_map(), physics_rate=50.0, cmd_timeout=None)
    x0, y0, th0 = 1.0, 2.0, 0.3
    world.spawn("r", BARE, pose=Pose(x0, y0, th0))
    ticks = 400
    w = TAU / (ticks * world.tick_dt)  # a full circle in exactly 400 ticks (8 s)
    v = 0.4
    r = v / w
    world.command("r", v, w)
    assert world.velocity("r") == (0.0, 0.0)  # not applied before a tick
    cx, cy = x0 - r * math.sin(th0), y0 + r * math.cos(th0)
    worst_radius = worst_position = 0.0
    for k in range(1, ticks + 1):
        world.step(world.tick_dt)
        p = world.pose("r")
        worst_radius = max(worst_radius, abs(math.hypot(p.x - cx, p.y - cy) - r))
        th = th0 + w * k * world.tick_dt
        worst_position = max(worst_position, math.hypot(p.x - (cx + r * math.sin(th)),
                                                        p.y - (cy - r * math.cos(th))))
        assert -math.pi <= p.theta < math.pi
    # a first-order (Euler) or midpoint integration would be off by 1e-5 .. 1e-2 here
    assert worst_radius < 1e-9
    assert worst_position < 1e-9
    assert world.sim_time == pytest.approx(8.0, abs=1e-9)
    end = world.pose("r")
    assert math.hypot(end.x - x0, end.y - y0) < 1e-9
    assert abs(float(wrap_angle(end.theta - th0))) < 1e-9
    assert world.velocity("r") == pytest.approx((v, w), abs=1e-15)
    assert world.distance_travelled("r") == pytest.approx(TAU * r, rel=1e-4)


def test_wrap_angle_range():
    values = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 1.5 * math.pi,
                       -1.5 * math.pi, 7.0, -7.0, 100.0, math.pi - 1e-12])
    wrapped = wrap_angle(values)
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    assert wrapped[1] == -math.pi and wrapped[2] == -math.pi  # half-open: pi maps to -pi
    np.testing.assert_allclose(wrapped[[5, 6]], [-math.pi / 2, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(values), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(values), atol=1e-12)
    assert wrapped[-1] == pytest.approx(math.pi - 1e-12, abs=1e-15)
    rng = np.random.default_rng(3)
    many = rng.uniform(-50, 50, 10_000)
    w = wrap_angle(many)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.round((many - w) / TAU), (many - w) / TAU, atol=1e-9)
    # integrate_arc wraps its heading
    _, _, theta = integrate_arc(0.0, 0.0, 3.0, 0.0, 1.0, 1.0)
    assert float(theta) == pytest.approx(4.0 - TAU, abs=1e-12)


def test_wrap_angle_just_below_minus_pi_stays_in_range():
    below = np.nextafter(-math.pi, -np.inf)
    assert -math.pi <= float(wrap_angle(below)) < math.pi
    # reachable from the engine: heading -pi and a tiny clockwise turn
    _, _, theta = integrate_arc(0.0, 0.0, -math.pi, 0.0, -2.5e-14, 0.02)
    assert -math.pi <= float(theta) < math.pi


# --- time ------------------------------------------------------------------------------------


def test_step_advances_whole_ticks():
    world = World(make_map(), physics_rate=50.0)
    res = world.step(0.1)
    assert world.sim_time == pytest.approx(0.1, abs=1e-12)
    assert res.sim_time == world.sim_time
    assert round(world.sim_time / world.tick_dt) == 5


def test_step_carries_over_partial_ticks():
    world = World(make_map(), physics_rate=50.0, cmd_timeout=None)
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 0.5, 0.0)
    world.step(0.03)
    assert world.sim_time == pytest.approx(0.02, abs=1e-12)  # one tick, 0.01 s pending
    assert world.pose("r").x == pytest.approx(0.01, abs=1e-12)  # moved one tick, not 0.03 s
    world.step(0.03)
    assert world.sim_time == pytest.approx(0.06, abs=1e-12)  # 0.04 s due: two more ticks
    assert world.pose("r").x == pytest.approx(0.03, abs=1e-12)
    world.step(0.01)
    assert world.sim_time == pytest.approx(0.06, abs=1e-12)  # not a whole tick yet
    world.step(0.01)
    assert world.sim_time == pytest.approx(0.08, abs=1e-12)
    other = World(make_map(), physics_rate=100.0)
    other.step(0.1)
    assert other.sim_time == pytest.approx(0.1, abs=1e-12)
    assert round(other.sim_time / other.tick_dt) == 10


# --- commands --------------------------------------------------------------------------------


def test_command_is_clamped_to_description_limits(default_robot):
    from common.messages import VelocityLimits
    slow = RobotDescription(radius=0.2, limits=VelocityLimits(linear=0.25, angular=0.75))
    world = World(make_map(), cmd_timeout=None)
    world.spawn("slow", slow, pose=Pose(0.0, 0.0, 0.0))
    world.spawn("default", default_robot, pose=Pose(10.0, 0.0, 0.0))
    world.command("slow", 10.0, -10.0)
    world.command("default", -10.0, 10.0)
    world.step(world.tick_dt)
    assert world.velocity("slow") == (0.25, -0.75)
    assert world.velocity("default") == (-0.5, 1.5)
    world.command("slow", 0.1, 0.2)  # inside the limits: unchanged
    world.step(world.tick_dt)
    assert world.velocity("slow") == pytest.approx((0.1, 0.2), abs=1e-15)


@pytest.mark.parametrize("linear, angular", [(math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0),
                                             (0.0, -math.inf)])
def test_command_non_finite_raises(linear, angular):
    world = World(make_map(), cmd_timeout=None)
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 0.3, 0.1)
    with pytest.raises(ValueError):
        world.command("r", linear, angular)
    world.step(world.tick_dt)
    assert world.velocity("r") == pytest.approx((0.3, 0.1), abs=1e-15)  # old command kept


def test_command_unknown_robot_raises():
    world = World(make_map())
    with pytest.raises(PlacementError):
        world.command("ghost", 0.1, 0.0)


def test_cmd_timeout_stops_the_robot():
    world = World(make_map(), cmd_timeout=0.5)
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 0.4, 0.0)
    world.step(0.48)
    assert world.velocity("r") == (0.4, 0.0)  # still within the timeout
    world.step(0.06)  # now 0.54 s after the command
    assert world.velocity("r") == (0.0, 0.0)
    stopped = world.pose("r")
    assert 0.4 * 0.48 <= stopped.x <= 0.4 * 0.52 + 1e-12
    world.step(1.0)
    assert world.pose("r") == stopped
    assert world.velocity("r") == (0.0, 0.0)
    world.command("r", 0.4, 0.0)  # a fresh command restarts it
    world.step(0.1)
    assert world.velocity("r") == (0.4, 0.0)
    assert world.pose("r").x == pytest.approx(stopped.x + 0.04, abs=1e-12)


def test_cmd_timeout_is_reset_by_each_command():
    world = World(make_map(), cmd_timeout=0.5)
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    for _ in range(4):  # a command every 0.4 s keeps it going for 1.6 s
        world.command("r", 0.4, 0.0)
        world.step(0.4)
        assert world.velocity("r") == (0.4, 0.0)
    assert world.pose("r").x == pytest.approx(0.64, abs=1e-12)


def test_cmd_timeout_none_disables():
    world = World(make_map(), cmd_timeout=None)
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 0.4, 0.0)
    world.step(5.0)
    assert world.velocity("r") == (0.4, 0.0)
    assert world.pose("r").x == pytest.approx(2.0, abs=1e-9)


# --- collisions ------------------------------------------------------------------------------


def _drive_until_collision(world, robot_id, max_ticks=1000):
    for _ in range(max_ticks):
        res = world.step(world.tick_dt)
        if res.collisions:
            return res
    raise AssertionError("no collision")


def test_collision_stops_at_last_free_pose_and_counts_once_per_bump():
    wall_x = 2.0
    world = World(make_map([(wall_x, -5.0, wall_x, 5.0)]), cmd_timeout=None)
    radius = BARE.radius
    travel = BARE.limits.linear * world.tick_dt
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 0.5, 0.0)
    res = _drive_until_collision(world, "r")
    pose = world.pose("r")
    gap = wall_x - pose.x
    assert radius <= gap < radius + travel + 1e-12
    assert pose.y == 0.0 and pose.theta == 0.0
    assert world.collisions("r") == 1
    assert res.collisions == [CollisionEvent("r", world.sim_time, pose.x, pose.y, 1)]
    assert world.velocity("r") == (0.0, 0.0)

    # holding the push: no new collision, no motion, velocity 0
    for res in run_ticks(world, 100):
        assert res.collisions == []
    assert world.pose("r") == pose
    assert world.collisions("r") == 1
    assert world.velocity("r") == (0.0, 0.0)

    # back off: rotate in place (allowed while touching), then drive away
    world.command("r", 0.0, 1.5)
    res = world.step(world.tick_dt)
    assert res.collisions == []
    assert world.velocity("r") == (0.0, 1.5)
    assert (world.pose("r").x, world.pose("r").y) == (pose.x, pose.y)
    run_ticks(world, 104)  # 105 ticks * 0.03 rad = 3.15 rad: facing away
    assert abs(abs(world.pose("r").theta) - math.pi) < 0.05
    world.command("r", 0.5, 0.0)
    assert all(not r.collisions for r in run_ticks(world, 50))
    assert wall_x - world.pose("r").x > radius + 0.4
    world.command("r", 0.0, 1.5)
    run_ticks(world, 105)
    assert abs(world.pose("r").theta) < 0.05
    world.command("r", 0.5, 0.0)
    res = _drive_until_collision(world, "r")
    again = world.pose("r")
    assert radius <= wall_x - again.x < radius + travel + 1e-12
    assert world.collisions("r") == 2
    assert res.collisions == [CollisionEvent("r", world.sim_time, again.x, again.y, 2)]


def test_collision_with_arena_bounds():
    world = World(make_map(bounds=(-1.0, -1.0, 1.0, 1.0)), cmd_timeout=None)  # no wall segments
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, math.pi / 2))
    world.command("r", 0.5, 0.0)
    res = _drive_until_collision(world, "r")
    pose = world.pose("r")
    assert 1.0 - 0.01 - 1e-12 < pose.y + 0.2 <= 1.0
    assert world.collisions("r") == 1
    assert len(res.collisions) == 1 and res.collisions[0].count == 1
    assert world.velocity("r") == (0.0, 0.0)
    run_ticks(world, 50)
    assert world.pose("r") == pose
    assert world.collisions("r") == 1
    assert not world.is_free(0.5, 0.9, 0.2)
    assert world.is_free(0.5, 0.7, 0.2)
    assert not world.is_free(0.0, 0.5, 0.2)  # the robot's own body is there


def test_fast_robot_does_not_tunnel_through_a_wall():
    from common.messages import VelocityLimits
    fast = RobotDescription(radius=0.2, limits=VelocityLimits(linear=35.0, angular=1.5))
    world = World(make_map([(1.0, -5.0, 1.0, 5.0)]), cmd_timeout=None)
    world.spawn("r", fast, pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 35.0, 0.0)  # 0.7 m per tick: x = 0.7 (free), 1.4 (free, behind the wall)
    run_ticks(world, 2)
    assert world.pose("r").x < 1.0 - 0.2


# --- placement -------------------------------------------------------------------------------


def _fallback_heading(seed: int) -> float:
    """The heading the fallback gets if exactly 50 tries (x, y, theta each) were drawn first."""
    rng = np.random.default_rng(seed)
    rng.uniform(size=3 * PLACEMENT_TRIES)
    return float(rng.uniform(-math.pi, math.pi))


@pytest.mark.parametrize("region", [Region(x=(1.9, 2.1), y=(-0.5, 0.5)),      # inside the wall
                                    Region(x=(60.0, 70.0), y=(0.0, 1.0))])   # outside the arena
def test_placement_falls_back_to_map_spawn_after_50_tries(region):
    assert PLACEMENT_TRIES == 50
    spawn = Pose(-3.0, 4.0, 1.0)
    # ghosts: both may fall back to the spawn pose (robots that interact may not, see below)
    world = World(make_map([(2.0, -1.0, 2.0, 1.0)], spawn=spawn), robots_interact=False)
    a = world.spawn("a", BARE, region=region, seed=1)
    b = world.spawn("b", BARE, region=region, seed=2)
    for placement in (a, b):
        assert placement.fallback is True
        assert placement.tries == 50
        assert (placement.pose.x, placement.pose.y) == (spawn.x, spawn.y)
        assert -math.pi <= placement.pose.theta < math.pi
    assert a.pose.theta != b.pose.theta  # random heading, not the spawn's
    assert a.pose.theta == _fallback_heading(1)
    assert b.pose.theta == _fallback_heading(2)
    assert world.pose("a") == a.pose


def test_placement_in_a_free_region(dd_map, default_robot):
    world = World(dd_map, seed=5)
    region = dd_map.start_region
    (x0, x1), (y0, y1) = region.x, region.y
    thetas = set()
    for i in range(20):
        placement = world.spawn(f"r{i}", default_robot, region=region, seed=i)
        p = placement.pose
        assert placement.fallback is False and 1 <= placement.tries <= 50
        assert x0 <= p.x <= x1 and y0 <= p.y <= y1
        assert not world.is_free(p.x, p.y, 0.2)  # its own body is there now
        assert shapely.distance(shapely.Point(p.x, p.y), dd_map.walls) > 0.2
        others = world.poses()[:-1, :2]  # clear of the robots placed before it
        assert np.all(np.hypot(*(others - [p.x, p.y]).T) > 0.4)
        assert world.pose(f"r{i}") == p
        thetas.add(p.theta)
    assert len(thetas) == 20
    # no region: the map's start region
    p = world.spawn("default-region", default_robot, seed=99).pose
    assert x0 <= p.x <= x1 and y0 <= p.y <= y1


def test_placement_with_a_fixed_seed_is_reproducible(dd_map, default_robot):
    first = World(dd_map, seed=1).spawn("r", default_robot, seed=42)
    second = World(dd_map, seed=2).spawn("r", default_robot, seed=42)
    assert first == second
    other = World(dd_map, seed=1).spawn("r", default_robot, seed=43)
    assert other.pose != first.pose
    # without a spawn seed, the world's seed decides
    assert World(dd_map, seed=7).spawn("r", default_robot) == World(dd_map, seed=7).spawn("r", default_robot)


def test_spawn_at_colliding_pose_raises():
    world = World(make_map([(2.0, -1.0, 2.0, 1.0)], bounds=(-5.0, -5.0, 5.0, 5.0)))
    for pose in (Pose(2.1, 0.0, 0.0), Pose(1.8, 0.0, 0.0), Pose(4.9, 0.0, 0.0), Pose(20.0, 0.0, 0.0),
                 Pose(math.nan, 0.0, 0.0)):
        with pytest.raises(PlacementError):
            world.spawn("r", BARE, pose=pose)
    assert len(world) == 0 and "r" not in world
    placement = world.spawn("r", BARE, pose=Pose(1.79, 0.0, 4.0))
    assert placement.fallback is False and placement.tries == 0
    assert placement.pose.theta == pytest.approx(4.0 - TAU, abs=1e-12)


def test_spawn_duplicate_id_raises():
    world = World(make_map())
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    with pytest.raises(PlacementError):
        world.spawn("r", BARE, pose=Pose(5.0, 0.0, 0.0))
    assert world.robot_ids == ["r"]
    assert world.pose("r") == Pose(0.0, 0.0, 0.0)


def test_move():
    world = World(make_map([(2.0, -1.0, 2.0, 1.0)]), cmd_timeout=None)
    world.spawn("r", BARE, pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 0.5, 0.0)
    world.step(world.tick_dt)
    before = world.pose("r")
    with pytest.raises(PlacementError):
        world.move("r", Pose(2.1, 0.0, 0.0))
    assert world.pose("r") == before
    with pytest.raises(PlacementError):
        world.move("ghost", Pose(0.0, 0.0, 0.0))
    world.move("r", Pose(-3.0, 1.0, 4.0))
    after = world.pose("r")
    assert (after.x, after.y) == (-3.0, 1.0)
    assert after.theta == pytest.approx(4.0 - TAU, abs=1e-12)
    assert world.velocity("r") == (0.0, 0.0)


def test_remove_then_unknown_id(default_robot):
    world = World(make_map())
    world.spawn("a", default_robot, pose=Pose(0.0, 0.0, 0.0))
    world.spawn("b", default_robot, pose=Pose(5.0, 0.0, 0.0))
    world.remove("a")
    assert world.robot_ids == ["b"] and len(world) == 1 and "a" not in world
    for call in (lambda: world.pose("a"), lambda: world.remove("a"), lambda: world.velocity("a"),
                 lambda: world.command("a", 0.0, 0.0), lambda: world.collisions("a")):
        with pytest.raises(PlacementError):
            call()
    assert world.pose("b") == Pose(5.0, 0.0, 0.0)
    readings = tick_readings(world)
    assert {r.robot_id for r in readings} == {"b"} and len(readings) == 2


# --- ray casting against shapely -------------------------------------------------------------


def _shapely_first_hits(origins, directions, walls, reach=100.0):
    out = np.full(len(origins), np.inf)
    for i, (o, d) in enumerate(zip(origins, directions)):
        ray = shapely.LineString([o, o + reach * d])
        coords = shapely.get_coordinates(shapely.intersection(ray, walls))
        if len(coords):
            out[i] = np.hypot(*(coords - o).T).min()
    return out


def test_cast_rays_matches_shapely_on_dd(dd_map):
    rng = np.random.default_rng(11)
    xmin, ymin, xmax, ymax = dd_map.bounds
    count = 500
    origins = np.column_stack([rng.uniform(xmin, xmax, count), rng.uniform(ymin, ymax, count)])
    angles = rng.uniform(-math.pi, math.pi, count)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    got = cast_rays(origins, directions, np.asarray(dd_map.segments))
    expected = _shapely_first_hits(origins, directions, dd_map.walls)
    assert np.all(np.isfinite(expected))  # the arena walls close the map: every ray hits
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    # rays from outside the arena pointing away find nothing
    outside = np.column_stack([rng.uniform(20, 30, 50), rng.uniform(30, 40, 50)])
    away = np.tile([0.6, 0.8], (50, 1))
    got = cast_rays(outside, away, np.asarray(dd_map.segments))
    assert np.all(np.isposinf(got))
    assert np.all(np.isposinf(_shapely_first_hits(outside, away, dd_map.walls)))


def test_cast_rays_on_partial_map_finds_none_where_shapely_finds_none(dd_map):
    segments = np.asarray(dd_map.segments)[4:]  # the two Ds without the arena walls
    walls = shapely.multilinestrings(shapely.linestrings(segments.reshape(-1, 2, 2)))
    rng = np.random.default_rng(12)
    count = 500
    origins = np.column_stack([rng.uniform(0, 14, count), rng.uniform(0, 24, count)])
    angles = rng.uniform(-math.pi, math.pi, count)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    got = cast_rays(origins, directions, segments)
    expected = _shapely_first_hits(origins, directions, walls)
    assert np.isinf(expected).sum() > 50 and np.isfinite(expected).sum() > 50
    assert np.array_equal(np.isinf(got), np.isinf(expected))
    finite = np.isfinite(expected)
    np.testing.assert_allclose(got[finite], expected[finite], rtol=0, atol=1e-6)


def test_cast_rays_max_distance_and_empty():
    segments = np.array([[1.0, -1.0, 1.0, 1.0], [3.0, -1.0, 3.0, 1.0]])
    origins = np.zeros((2, 2))
    directions = np.array([[1.0, 0.0], [-1.0, 0.0]])
    np.testing.assert_array_equal(cast_rays(origins, directions, segments), [1.0, np.inf])
    np.testing.assert_array_equal(cast_rays(origins, directions, segments, 0.5), [np.inf, np.inf])
    np.testing.assert_array_equal(cast_rays(origins, directions, segments, np.array([2.0, 2.0])),
                                  [1.0, np.inf])
    assert np.all(np.isposinf(cast_rays(origins, directions, np.zeros((0, 4)))))
    assert cast_rays(np.zeros((0, 2)), np.zeros((0, 2)), segments).shape == (0,)
    assert np.all(np.isposinf(point_segment_distance(origins, np.zeros((0, 4)))))


def test_point_segment_distance_matches_shapely(dd_map):
    rng = np.random.default_rng(14)
    xmin, ymin, xmax, ymax = dd_map.bounds
    points = np.column_stack([rng.uniform(xmin - 2, xmax + 2, 1000),
                              rng.uniform(ymin - 2, ymax + 2, 1000)])
    got = point_segment_distance(points, np.asarray(dd_map.segments))
    expected = shapely.distance(shapely.points(points), dd_map.walls)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    # a degenerate (zero-length) segment acts as a point
    dot = np.array([[1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_allclose(point_segment_distance(np.array([[4.0, 5.0]]), dot), [5.0])


# --- sonar readings in the engine ------------------------------------------------------------


def _wall_at_y(y, half_length=10.0):
    return make_map([(-half_length, y, half_length, y)])


def test_ray_offsets_cover_the_cone(default_robot):
    sensor = default_robot.sensors[0]
    offsets = ray_offsets(sensor)
    assert len(offsets) > 1
    assert offsets[0] == pytest.approx(-sensor.field_of_view / 2)
    assert offsets[-1] == pytest.approx(sensor.field_of_view / 2)
    assert np.max(np.diff(offsets)) <= math.radians(1.0) + 1e-12  # at least one ray per degree
    assert len(ray_offsets(left_sonar(rays=7))) == 7


def test_side_sonar_reads_distance_from_its_mount(default_robot):
    world = World(_wall_at_y(2.0))
    world.spawn("r", default_robot, pose=Pose(0.0, 0.0, 0.0))
    res = world.step(world.tick_dt)
    by_name = {r.sensor.name: r for r in readings_of(world, res)}
    assert set(by_name) == {"left", "right"}
    spacing = np.max(np.diff(ray_offsets(default_robot.sensors[0])))
    left = by_name["left"].range
    # the nearest hit from (0, 0.2) is 1.8 straight up; the nearest ray is within half a spacing
    assert 1.8 - 1e-9 <= left <= 1.8 / math.cos(spacing / 2 + 1e-4) + 1e-9
    assert left == pytest.approx(1.8, abs=1e-3)
    assert by_name["right"].range == math.inf  # nothing below
    assert by_name["left"].robot_id == "r" and by_name["left"].sensor == default_robot.sensors[0]
    # turned around, the right sonar sees it
    world.move("r", Pose(0.0, 0.0, math.pi))
    by_name = next_ranges(world)
    assert by_name["right"] == pytest.approx(1.8, abs=1e-3) and by_name["left"] == math.inf


def test_sonar_beyond_max_range_reads_plus_inf(default_robot):
    world = World(_wall_at_y(3.5))  # 3.3 m from the sensor, max_range 3.0
    world.spawn("r", default_robot, pose=Pose(0.0, 0.0, 0.0))
    ranges = {r.sensor.name: r.range for r in tick_readings(world)}
    assert ranges == {"left": math.inf, "right": math.inf}
    world.move("r", Pose(0.0, 0.4, 0.0))  # now 2.9 m: a reading
    ranges = next_ranges(world)
    assert ranges["left"] == pytest.approx(2.9, abs=2e-3)


def test_sonar_closer_than_min_range_reads_minus_inf(default_robot):
    world = World(_wall_at_y(0.45))  # 0.25 m from the sensor, min_range 0.3; body clear (0.45 > 0.2)
    world.spawn("r", default_robot, pose=Pose(0.0, 0.0, 0.0))
    ranges = {r.sensor.name: r.range for r in tick_readings(world)}
    assert ranges == {"left": -math.inf, "right": math.inf}
    world.move("r", Pose(0.0, -0.1, 0.0))  # 0.35 m
    ranges = next_ranges(world)
    assert ranges["left"] == pytest.approx(0.35, abs=1e-3)


def _reading_ticks(default_robot, ticks=51):
    world = World(_wall_at_y(2.0), physics_rate=50.0)
    world.spawn("r", default_robot, pose=Pose(0.0, 0.0, 0.0))
    per_sensor = defaultdict(list)
    for tick in range(1, ticks + 1):
        res = world.step(world.tick_dt)
        assert res.sim_time == pytest.approx(tick * world.tick_dt, abs=1e-12)
        for r in readings_of(world, res):
            assert r.stamp == res.sim_time == world.sim_time
            per_sensor[r.sensor.name].append((tick, r))
    return per_sensor


def test_sonar_readings_at_sensor_rate_with_seq_and_stamp(default_robot):
    per_sensor = _reading_ticks(default_robot)
    assert set(per_sensor) == {"left", "right"}
    for name, entries in per_sensor.items():
        ticks = [t for t, _ in entries]
        assert [r.seq for _, r in entries] == list(range(len(entries)))
        assert ticks[0] <= 5  # the first reading within one period
        assert 10 <= len(entries) <= 11  # 10 Hz over 1.02 s
        assert np.all(np.diff(ticks[1:]) == 5)  # then one every 5 ticks at 50 Hz
    # both sonars of a robot read on the same ticks
    assert [t for t, _ in per_sensor["left"]] == [t for t, _ in per_sensor["right"]]


def test_sonar_first_interval_is_one_period(default_robot):
    per_sensor = _reading_ticks(default_robot)
    ticks = [t for t, _ in per_sensor["left"]]
    assert np.all(np.diff(ticks) == 5), ticks


def test_sonar_cone_detects_wall_at_its_edge(default_robot):
    sensor = default_robot.sensors[0]
    origin = np.array([0.0, 0.2])

    def small_wall(off_axis_degrees, distance=1.5, half=0.05):
        a = sensor.pose.theta - math.radians(off_axis_degrees)
        centre = origin + distance * np.array([math.cos(a), math.sin(a)])
        along = half * np.array([-math.sin(a), math.cos(a)])  # perpendicular to the bearing
        return make_map([(*(centre - along), *(centre + along))])

    def left_range(world_map, description=default_robot):
        world = World(world_map)
        world.spawn("r", description, pose=Pose(0.0, 0.0, 0.0))
        return {r.sensor.name: r.range for r in tick_readings(world)}["left"]

    # 14 degrees off the axis (the cone's half angle is 15): the axis ray misses it
    edge_map = small_wall(14.0)
    axis_hit = cast_rays(origin[None], np.array([[math.cos(sensor.pose.theta),
                                                  math.sin(sensor.pose.theta)]]),
                         np.asarray(edge_map.segments))
    assert axis_hit[0] == math.inf
    got = left_range(edge_map)
    assert got >= 1.5 - 1e-9
    assert got == pytest.approx(1.5, abs=2e-3)
    # outside the cone: nothing
    assert left_range(small_wall(20.0)) == math.inf
    # a narrow sonar in the same place does not see it either
    narrow = RobotDescription(radius=0.2, sensors=[SensorDescription(
        name="left", pose=sensor.pose, field_of_view=0.02)])
    assert left_range(edge_map, narrow) == math.inf


def _noisy_robot(noise_std: float) -> RobotDescription:
    return RobotDescription(radius=0.2, sensors=[left_sonar(rate=50.0, noise_std=noise_std)])


def _left_ranges(noise_std: float, seed: int, ticks: int = 2000) -> np.ndarray:
    world = World(_wall_at_y(2.0), physics_rate=50.0, seed=seed)
    world.spawn("r", _noisy_robot(noise_std), pose=Pose(0.0, 0.0, 0.0))
    values = [r.range for res in run_ticks(world, ticks)
              for r in readings_of(world, res)]
    assert len(values) == ticks  # one reading per tick at 50 Hz
    return np.array(values)


def test_sonar_gaussian_noise():
    std = 0.05
    values = _left_ranges(std, seed=3)
    assert np.all(np.isfinite(values))
    assert np.std(values) == pytest.approx(std, rel=0.1)
    assert np.mean(values) == pytest.approx(1.8, abs=4 * std / math.sqrt(len(values)) + 1e-3)
    assert len(np.unique(values)) == len(values)
    np.testing.assert_array_equal(_left_ranges(std, seed=3), values)  # same seed: same sequence
    assert not np.array_equal(_left_ranges(std, seed=4), values)


def test_sonar_without_noise_is_constant():
    values = _left_ranges(0.0, seed=3, ticks=200)
    assert np.all(values == values[0])
    assert values[0] == pytest.approx(1.8, abs=1e-3)


def test_sense_all_reads_every_sonar_without_touching_the_schedule(default_robot):
    world = World(_wall_at_y(2.0))
    world.spawn("r", default_robot, pose=Pose(0.0, 0.0, 0.0))
    readings = world.sonar_readings(world.sense_all())
    assert readings is not None
    assert {r.sensor.name: r.range for r in readings} == pytest.approx({"left": 1.8, "right": math.inf},
                                                                        abs=1e-3)
    assert [r.seq for r in tick_readings(world)] == [0, 0]


# --- determinism -----------------------------------------------------------------------------


NOISY = RobotDescription(
    radius=0.2,
    noise=KinematicNoise(linear=0.05, angular=0.05),
    sensors=[SensorDescription(name="left", pose=Pose(0.0, 0.2, math.pi / 2), noise_std=0.01),
             SensorDescription(name="right", pose=Pose(0.0, -0.2, -math.pi / 2), noise_std=0.01)],
)


def _run_controlled(world_map, seed, steps=1000):
    world = World(world_map, seed=seed)
    region = world_map.start_region
    world.spawn("a", NOISY, region=region)
    world.spawn("b", NOISY, region=region)
    world.spawn("c", NOISY)  # the map's start region
    latest = {}
    log = []
    for _ in range(steps):
        for robot_id in world.robot_ids:  # a simple wall-keeping controller
            left = latest.get((robot_id, "left"), math.inf)
            right = latest.get((robot_id, "right"), math.inf)
            turn = 0.0
            if math.isfinite(left) and abs(left) < 1.0:
                turn = -1.0
            elif math.isfinite(right) and abs(right) < 1.0:
                turn = 1.0
            world.command(robot_id, 0.3, turn)
        res = world.step(world.tick_dt)
        for r in readings_of(world, res):
            latest[(r.robot_id, r.sensor.name)] = r.range
            log.append((r.robot_id, r.sensor.name, r.seq, r.stamp, r.range))
        log.extend(("collision", c.robot_id, c.stamp, c.x, c.y, c.count) for c in res.collisions)
    return world.poses(), log


def test_same_seed_same_run(dd_map):
    poses_a, log_a = _run_controlled(dd_map, seed=21)
    poses_b, log_b = _run_controlled(dd_map, seed=21)
    assert np.array_equal(poses_a, poses_b)
    assert log_a == log_b
    assert len(log_a) > 600  # 3 robots x 2 sonars x 10 Hz x 20 s
    poses_c, log_c = _run_controlled(dd_map, seed=22)
    assert not np.array_equal(poses_a, poses_c)
    assert log_a != log_c


def test_kinematic_noise_is_seeded_and_matters():
    def run(seed, noise):
        description = RobotDescription(radius=0.2, noise=KinematicNoise(linear=noise, angular=noise))
        world = World(make_map(), seed=seed, cmd_timeout=None)
        world.spawn("r", description, pose=Pose(0.0, 0.0, 0.0))
        world.command("r", 0.4, 0.3)
        world.step(20.0)
        return world.pose("r")

    assert run(1, 0.1) == run(1, 0.1)
    assert run(1, 0.1) != run(2, 0.1)
    assert run(1, 0.1) != run(1, 0.0)
    assert run(1, 0.0) == run(2, 0.0)


@pytest.mark.system
def test_plain_python_kernels_agree_with_the_compiled_ones(dd_map, tmp_path):
    """The one fallback: without numba (NUMBA_DISABLE_JIT) the kernels run as plain Python
    and give the compiled results."""
    from server import kernels

    assert kernels.COMPILED, "numba is a dependency: the kernels must compile"
    rng = np.random.default_rng(42)
    xmin, ymin, xmax, ymax = dd_map.bounds
    points = np.column_stack([rng.uniform(xmin, xmax, 300), rng.uniform(ymin, ymax, 300)])
    angles = rng.uniform(-np.pi, np.pi, 300)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    segments = np.asarray(dd_map.segments)
    np.savez(tmp_path / "in.npz", points=points, directions=directions, segments=segments)
    script = (
        "import numpy as np, sys\n"
        "from server import kernels\n"
        "from server.geometry import cast_rays, point_segment_distance\n"
        "assert not kernels.COMPILED or kernels.numba.config.DISABLE_JIT\n"
        f"d = np.load({str(tmp_path / 'in.npz')!r})\n"
        "np.savez(sys.argv[1], far=cast_rays(d['points'], d['directions'], d['segments']),\n"
        "         near=cast_rays(d['points'], d['directions'], d['segments'], 3.0),\n"
        "         dist=point_segment_distance(d['points'], d['segments']))\n")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = tmp_path / "out.npz"
    subprocess.run([sys.executable, "-c", script, str(out)], check=True, env=env,
                   cwd=Path(__file__).resolve().parent.parent, timeout=120)
    plain = np.load(out)
    np.testing.assert_array_equal(plain["far"], cast_rays(points, directions, segments))
    np.testing.assert_array_equal(plain["near"], cast_rays(points, directions, segments, 3.0))
    np.testing.assert_array_equal(plain["dist"], point_segment_distance(points, segments))
