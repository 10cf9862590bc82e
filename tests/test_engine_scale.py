"""The engine at scale: the wall grid (bit for bit the brute-force minima), robots that see
and block each other, O(1) spawn and removal (rows move), all-or-nothing spawns, and
inputs that must neither crash nor hang it. No timing here: speed is measured by
benchmarks/engine.py (``wallsim bench engine``).
"""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
import shapely

from common.description import load_description
from common.maps import WorldMap, load_map
from common.messages import (
    KinematicNoise,
    Pose,
    Region,
    RobotDescription,
    SensorDescription,
    VelocityLimits,
)
from server import engine as engine_module
from server import kernels
from server.engine import CollisionEvent, PlacementError, World, ray_offsets
from server.geometry import (
    SegmentGrid,
    brute_cast_rays,
    brute_point_segment_distance,
    cast_rays,
    point_segment_distance,
)
from support import MAPS

BARE = RobotDescription(radius=0.2)


def make_map(segments=(), bounds=(-20.0, -20.0, 20.0, 20.0), spawn=Pose(0.0, 0.0, 0.0),
             region: Region | None = None) -> WorldMap:
    seg = np.ascontiguousarray(np.asarray(segments, dtype=float).reshape(-1, 4))
    seg.setflags(write=False)
    walls = shapely.multilinestrings(shapely.linestrings(seg.reshape(-1, 2, 2)))
    return WorldMap(name="test", bounds=tuple(float(v) for v in bounds), segments=seg,
                    walls=walls, spawn=spawn, start_region=region, source="<test>")


def forward_sonar(name="front", **kw) -> SensorDescription:
    """A sonar on the front rim looking ahead, narrow enough to hit what is straight ahead."""
    return SensorDescription(name=name, pose=Pose(0.2, 0.0, 0.0), **kw)


@pytest.fixture(scope="module")
def maps() -> dict[str, WorldMap]:
    return {name: load_map(MAPS / f"{name}.yaml") for name in ("dd", "dd_image", "field")}


# --- the wall grid: the same minima as every segment, bit for bit ------------------------


def _rays(rng, bounds, count, margin=3.0):
    xmin, ymin, xmax, ymax = bounds
    origins = np.column_stack([rng.uniform(xmin - margin, xmax + margin, count),
                               rng.uniform(ymin - margin, ymax + margin, count)])
    angles = rng.uniform(-math.pi, math.pi, count)
    return origins, np.column_stack([np.cos(angles), np.sin(angles)])


@pytest.mark.parametrize("name", ["dd", "dd_image", "field"])
def test_grid_rays_and_distances_equal_every_segment_bit_for_bit(maps, name):
    world_map = maps[name]
    rng = np.random.default_rng(7)
    grid = SegmentGrid(world_map.segments, world_map.bounds)
    assert grid.shape[0] * grid.shape[1] > 50  # a real grid, not one cell
    origins, directions = _rays(rng, world_map.bounds, 4_000 if name == "field" else 20_000)
    for limit in (math.inf, 3.0, 0.5):
        np.testing.assert_array_equal(grid.cast_rays(origins, directions, limit),
                                      brute_cast_rays(origins, directions, world_map.segments,
                                                      limit))
    np.testing.assert_array_equal(grid.distances(origins),
                                  brute_point_segment_distance(origins, world_map.segments))


def test_grid_edge_cases_equal_every_segment():
    """Axis-aligned and grid-aligned segments and rays, points on cell corners, zero-length
    segments, rays from outside the grid, a zero direction."""
    rng = np.random.default_rng(3)
    segments = rng.uniform(0, 10, (400, 4))
    segments[:60, 2] = segments[:60, 0]           # vertical
    segments[60:120, 3] = segments[60:120, 1]     # horizontal
    segments[120:140, 2:] = segments[120:140, :2]  # points
    segments[140:200] = np.round(segments[140:200])  # on cell lines (cell 0.5 and 1)
    for cell in (0.5, 1.0, 3.7, None):
        grid = SegmentGrid(segments, None, cell)
        origins, directions = _rays(rng, (0, 0, 10, 10), 8_000)
        origins[:2000] = np.round(origins[:2000] * 2) / 2  # on corners
        directions[:3000] = np.round(directions[:3000])    # along the axes (and diagonals)
        norms = np.hypot(*directions[:3000].T)
        directions[:3000] /= np.where(norms > 0, norms, 1.0)[:, None]
        for limit in (math.inf, 2.0):
            np.testing.assert_array_equal(grid.cast_rays(origins, directions, limit),
                                          brute_cast_rays(origins, directions, segments, limit))
        np.testing.assert_array_equal(grid.distances(origins),
                                      brute_point_segment_distance(origins, segments))


def test_module_level_geometry_uses_the_grid_and_handles_no_segments():
    segments = np.array([[1.0, -1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(cast_rays(np.zeros((1, 2)), np.array([[1.0, 0.0]]), segments),
                                  [1.0])
    assert np.isposinf(point_segment_distance(np.zeros((1, 2)), np.zeros((0, 4)))).all()
    with pytest.raises(ValueError):
        SegmentGrid(np.array([[0.0, 0.0, math.nan, 1.0]]))


def _brute_reading(world_map: WorldMap, pose, sensor: SensorDescription) -> float:
    """A sonar reading by every ray against every segment (the engine's old loop)."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    ox = x + c * sensor.pose.x - s * sensor.pose.y
    oy = y + s * sensor.pose.x + c * sensor.pose.y
    reach = sensor.max_range * (1.0 + 1e-9) + 1e-9
    best = reach
    for offset in ray_offsets(sensor):
        a = th + sensor.pose.theta + offset
        best = kernels.ray_distance(ox, oy, math.cos(a), math.sin(a), world_map.segments, best)
    value = best if best < reach else math.inf
    return math.inf if value > sensor.max_range else -math.inf if value < sensor.min_range \
        else value


@pytest.mark.parametrize("name", ["dd", "dd_image", "field"])
def test_sonar_cones_read_what_every_ray_against_every_segment_reads(maps, name):
    world_map = maps[name]
    rng = np.random.default_rng(11)
    cones = [(0.5236, 0), (0.02, 0), (1.5, 7), (3.0, 100), (2 * math.pi, 0), (0.3, 2)]
    sensors = [SensorDescription(name=f"s{k}", pose=Pose(*rng.uniform(-0.3, 0.3, 2),
                                                         rng.uniform(-4, 4)),
                                 field_of_view=fov, rays=rays, min_range=0.1,
                                 max_range=float(rng.choice([1.0, 3.0, 8.0])))
               for k, (fov, rays) in enumerate(cones)]
    world = World(world_map, robots_interact=False)
    description = RobotDescription(radius=0.05, sensors=sensors)
    xmin, ymin, xmax, ymax = world_map.bounds
    for i in range(80):
        pose = Pose(rng.uniform(xmin, xmax), rng.uniform(ymin, ymax), rng.uniform(-4, 4))
        if world.is_free(pose.x, pose.y, 0.05):
            world.spawn(f"r{i}", description, pose=pose)
    readings = world.sense_all()
    assert len(readings) > 200
    poses = world.poses()
    expected = [_brute_reading(world_map, poses[row], world.sensor(s))
                for row, s in zip(readings.robot.tolist(), readings.sensor.tolist())]
    np.testing.assert_array_equal(readings.range, expected)
    assert np.isfinite(readings.range).sum() > 50


# --- robots see and block each other -----------------------------------------------------


def _pair(interact: bool, gap: float = 1.5, description=None):
    """Robot a at the origin facing +x; robot b ahead, its near side ``gap`` from a's front."""
    description = description or RobotDescription(radius=0.2, sensors=[forward_sonar(
        field_of_view=0.05)])
    world = World(make_map(), cmd_timeout=None, robots_interact=interact)
    world.spawn("a", description, pose=Pose(0.0, 0.0, 0.0))
    world.spawn("b", description, pose=Pose(0.2 + gap + 0.2, 0.0, math.pi))
    return world


def _front(world: World, robot_id: str) -> float:
    for r in world.sonar_readings(world.sense_all()):
        if r.robot_id == robot_id:
            return r.range
    raise AssertionError("no reading")


def test_a_sonar_sees_another_robot_and_a_ghost_sees_through_it():
    world = _pair(interact=True, gap=1.5)
    # a's sonar is on its rim: b's near side is 1.5 m ahead along the axis
    assert _front(world, "a") == pytest.approx(1.5, abs=1e-3)
    assert _front(world, "b") == pytest.approx(1.5, abs=1e-3)
    ghosts = _pair(interact=False, gap=1.5)
    assert _front(ghosts, "a") == math.inf  # no wall within 3 m: nothing
    assert ghosts.is_free(0.0, 0.0, 0.2) and not world.is_free(0.0, 0.0, 0.2)


def _reference_with_bodies(world: World, row: int, s: int) -> float:
    """A reading by every ray against every segment (exact directions, the engine's old
    loop) and every other body (directions turned from the cone's, as the engine does)."""
    sensor = world.sensor(s)
    poses, radius = world.poses(), world._radius[:len(world)]
    x, y, th = poses[row]
    c, si = math.cos(th), math.sin(th)
    ox = x + c * sensor.pose.x - si * sensor.pose.y
    oy = y + si * sensor.pose.x + c * sensor.pose.y
    reach = sensor.max_range * (1.0 + 1e-9) + 1e-9
    best = reach
    offsets = ray_offsets(sensor)
    for offset in offsets:
        a = th + sensor.pose.theta + offset
        best = kernels.ray_distance(ox, oy, math.cos(a), math.sin(a), world.map.segments, best)
    axis = th + sensor.pose.theta
    ca, sa = math.cos(axis), math.sin(axis)
    dx = ca * np.cos(offsets) - sa * np.sin(offsets)
    dy = sa * np.cos(offsets) + ca * np.sin(offsets)
    others = np.arange(len(world)) != row
    fx, fy = ox - poses[others, 0], oy - poses[others, 1]
    inside = fx * fx + fy * fy - radius[others] ** 2
    if (inside <= 0).any():
        best = 0.0
    b = fx[:, None] * dx[None, :] + fy[:, None] * dy[None, :]
    disc = b * b - inside[:, None]
    with np.errstate(invalid="ignore"):
        t = np.where((disc >= 0) & (b <= 0), -b - np.sqrt(disc), np.inf)
    best = min(best, float(t.min(initial=np.inf)))
    value = best if best < reach else math.inf
    return math.inf if value > sensor.max_range else -math.inf if value < sensor.min_range \
        else value


def test_sonars_in_a_crowd_read_the_nearest_body_or_wall():
    world_map = load_map(MAPS / "dd.yaml")
    world = World(world_map, seed=8)
    rng = np.random.default_rng(8)
    for i in range(120):
        radius = float(rng.choice([0.1, 0.2, 0.35]))
        description = msgspec.structs.replace(load_description(), radius=radius)
        world.spawn(f"r{i}", description, region=Region(x=(0.5, 13.5), y=(0.5, 23.5)))
    readings = world.sense_all()
    expected = [_reference_with_bodies(world, row, s)
                for row, s in zip(readings.robot.tolist(), readings.sensor.tolist())]
    np.testing.assert_array_equal(readings.range, expected)
    ghosts = World(world_map, seed=8, robots_interact=False)
    for robot_id, pose in zip(world.robot_ids, world.poses()):
        ghosts.spawn(robot_id, world.description(robot_id), pose=Pose(*pose))
    seen_through = ghosts.sense_all().range
    assert (readings.range < seen_through).sum() > 30  # bodies were in the way


def test_driving_into_a_robot_stops_at_the_last_free_pose_and_is_one_collision_for_both():
    world = _pair(interact=True, gap=1.0, description=BARE)
    world.command("a", 0.5, 0.0)
    events = []
    for _ in range(200):
        events += world.step(world.tick_dt).collisions
        if events:
            break
    a, b = world.pose("a"), world.pose("b")
    gap = (b.x - a.x) - 0.4
    assert 0.0 < gap <= 0.5 * world.tick_dt + 1e-12  # stopped within one tick of touching
    stamp = world.sim_time
    assert sorted(events, key=lambda e: e.robot_id) == [
        CollisionEvent("a", stamp, a.x, a.y, 1, "b"), CollisionEvent("b", stamp, b.x, b.y, 1, "a")]
    assert world.velocity("a") == (0.0, 0.0)
    # pushing on, and the other pushing back: the same contact, no more events
    world.command("b", 0.5, 0.0)
    for _ in range(50):
        assert world.step(world.tick_dt).collisions == []
    assert (world.pose("a"), world.pose("b")) == (a, b)
    assert (world.collisions("a"), world.collisions("b")) == (1, 1)
    # a backs off, comes again: a new bump, for both
    world.command("b", 0.0, 0.0)
    world.command("a", -0.5, 0.0)
    world.step(0.2)
    world.command("a", 0.5, 0.0)
    again = []
    for _ in range(200):
        again += world.step(world.tick_dt).collisions
        if again:
            break
    assert sorted((e.robot_id, e.count, e.hit) for e in again) == [("a", 2, "b"), ("b", 2, "a")]


def test_a_head_on_meeting_is_one_collision_each():
    world = _pair(interact=True, gap=1.0, description=BARE)
    world.command("a", 0.5, 0.0)
    world.command("b", 0.5, 0.0)
    events = [e for _ in range(300) for e in world.step(world.tick_dt).collisions]
    assert sorted((e.robot_id, e.count, e.hit) for e in events) == [("a", 1, "b"), ("b", 1, "a")]
    a, b = world.pose("a"), world.pose("b")
    assert 0.4 < b.x - a.x < 0.4 + 2 * 0.5 * world.tick_dt


def test_ghost_robots_pass_through_each_other():
    world = _pair(interact=False, gap=1.0, description=BARE)
    world.command("a", 0.5, 0.0)
    events = [e for _ in range(250) for e in world.step(world.tick_dt).collisions]
    assert events == []
    assert world.pose("a").x > world.pose("b").x  # a went through b


def test_one_robot_alone_is_the_same_with_or_without_others_counted():
    """With one robot, interacting or not makes no difference at all (bit for bit)."""
    dd = load_map(MAPS / "dd.yaml")
    logs = []
    for interact in (True, False):
        rng = np.random.default_rng(4)
        world = World(dd, seed=3, robots_interact=interact)
        world.spawn("r", load_description())
        log = []
        for _ in range(1500):
            if rng.random() < 0.2:
                world.command("r", rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5))
            res = world.step(float(rng.choice([0.02, 0.1])))
            log.append((res.sim_time, res.readings.range.tolist(), res.readings.seq.tolist(),
                        [(c.stamp, c.x, c.y, c.count, c.hit) for c in res.collisions],
                        world.poses().tobytes()))
        logs.append(log)
    assert logs[0] == logs[1]
    assert any(entry[3] for entry in logs[0])  # it bumped into walls on the way


def test_placement_avoids_other_robots_and_refuses_a_covered_default_pose():
    spawn = Pose(0.0, 0.0, 0.0)
    world = World(make_map(spawn=spawn), seed=2)
    world.spawn("a", BARE, pose=Pose(0.05, 0.0, 0.0))
    with pytest.raises(PlacementError, match="robot 'a'"):  # every try, and the spawn pose
        world.spawn("b", BARE, region=Region(x=(-0.1, 0.1), y=(-0.1, 0.1)))
    assert world.robot_ids == ["a"]
    with pytest.raises(PlacementError, match="robot 'a'"):
        world.spawn("b", BARE, pose=Pose(0.3, 0.2, 0.0))
    world.spawn("c", BARE, pose=Pose(5.0, 5.0, 0.0))
    with pytest.raises(PlacementError, match="robot 'a'"):
        world.move("c", Pose(0.4, 0.0, 0.0))
    assert world.pose("c") == Pose(5.0, 5.0, 0.0)
    world.move("c", Pose(0.451, 0.0, 0.0))  # just clear of a
    ghosts = World(make_map(spawn=spawn), robots_interact=False)
    ghosts.spawn("a", BARE, pose=Pose(0.05, 0.0, 0.0))
    assert ghosts.spawn("b", BARE, region=Region(x=(-0.1, 0.1), y=(-0.1, 0.1))).tries == 1
    # in a roomy region every body is placed clear of the others
    world = World(make_map(), seed=5)
    for i in range(300):
        world.spawn(f"r{i}", BARE, region=Region(x=(-5, 5), y=(-5, 5)))
    xy = world.poses()[:, :2]
    apart = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert apart[~np.eye(len(xy), dtype=bool)].min() > 0.4


def test_a_crowd_never_overlaps():
    """Many robots driving about in a small room: no two bodies ever overlap."""
    world = World(make_map(bounds=(0.0, 0.0, 6.0, 6.0)), seed=9, cmd_timeout=None)
    rng = np.random.default_rng(9)
    for i in range(60):
        world.spawn(f"r{i}", BARE, region=Region(x=(0.3, 5.7), y=(0.3, 5.7)))
    hits = set()
    for tick in range(600):
        if tick % 10 == 0:
            world.command_rows(np.arange(len(world)), rng.uniform(-0.5, 0.5, len(world)),
                               rng.uniform(-1.5, 1.5, len(world)))
        for event in world.step(world.tick_dt).collisions:
            hits.add(event.hit)
        xy = world.poses()[:, :2]
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        assert d[~np.eye(len(xy), dtype=bool)].min() > 0.4
    assert "wall" in hits and len(hits) > 5  # walls and robots were hit


# --- rows: O(1) spawn and removal ----------------------------------------------------------


def test_removal_moves_the_last_row_into_the_gap_and_everything_follows():
    world = World(make_map(), seed=1)
    description = load_description()
    for i in range(5):
        world.spawn(f"r{i}", description, pose=Pose(3.0 * i - 6.0, 0.0, 0.0))
    world.remove("r1")
    assert world.robot_ids == ["r0", "r4", "r2", "r3"]  # the last row took r1's
    assert world.pose("r4") == Pose(6.0, 0.0, 0.0)
    assert world.poses()[1].tolist() == [6.0, 0.0, 0.0]
    readings = world.sonar_readings(world.step(world.tick_dt).readings)
    assert sorted((r.robot_id, r.sensor.name) for r in readings) == sorted(
        (rid, name) for rid in ("r0", "r2", "r3", "r4") for name in ("left", "right"))
    raw = world.step(0.1).readings  # rows and slots name the right robot and sensor
    for row, s, slot in zip(raw.robot.tolist(), raw.sensor.tolist(), raw.slot.tolist()):
        assert world.description(world.robot_id(row)).sensors[slot] is world.sensor(s)
    world.remove("r4")  # row 1: r3, the last, takes it
    world.remove("r0")  # row 0: r2
    assert world.robot_ids == ["r2", "r3"]
    world.spawn("r1", description, pose=Pose(0.0, 5.0, 0.0))
    assert world.robot_ids == ["r2", "r3", "r1"] and len(world) == 3


def test_random_spawns_and_removals_keep_every_table_consistent():
    rng = np.random.default_rng(12)
    world = World(make_map(bounds=(-30.0, -30.0, 30.0, 30.0)), seed=3)
    base = load_description()
    alive: dict[str, RobotDescription] = {}
    for step in range(600):
        if alive and rng.random() < 0.45:
            victim = str(rng.choice(sorted(alive)))
            world.remove(victim)
            del alive[victim]
        else:
            fov = float(rng.choice([0.5236, 0.3, 1.0 + step / 1000]))  # new cones now and then
            sensors = [msgspec.structs.replace(s, field_of_view=fov)
                       for s in base.sensors[:int(rng.integers(0, 3))]]
            description = msgspec.structs.replace(base, sensors=sensors)
            robot_id = f"r{step}"
            world.spawn(robot_id, description, region=Region(x=(-29, 29), y=(-29, 29)))
            alive[robot_id] = description
        if step % 25 == 0:
            world.step(world.tick_dt)
    assert sorted(world.robot_ids) == sorted(alive)
    for robot_id, description in alive.items():
        assert world.description(robot_id) is description
    readings = world.sense_all()
    got = sorted((world.robot_id(r), world.sensor_name(s), world.sensor(s).field_of_view)
                 for r, s in zip(readings.robot.tolist(), readings.sensor.tolist()))
    assert got == sorted((rid, s.name, s.field_of_view) for rid, d in alive.items()
                         for s in d.sensors)
    for r, s in zip(readings.robot.tolist(), readings.sensor.tolist()):
        assert world._s_rcount[s] == len(ray_offsets(world.sensor(s)))
        start = world._s_rstart[s]
        np.testing.assert_array_equal(world._cones.angles[start:start + world._s_rcount[s]],
                                      ray_offsets(world.sensor(s)))
    cells = [row for _, rows in world._links() for row in rows]
    assert sorted(cells) == list(range(len(world)))  # every body in the grid, once


def test_command_rows_is_command_for_many():
    def run(batch: bool):
        world = World(make_map(), seed=1, cmd_timeout=None)
        for i in range(4):
            world.spawn(f"r{i}", BARE, pose=Pose(3.0 * i, 0.0, 0.0))
        linear, angular = [0.1, 9.0, -9.0, 0.3], [0.2, -9.0, 0.5, 0.0]
        if batch:
            world.command_rows([0, 1, 2, 3], linear, angular)
        else:
            for i in range(4):
                world.command(f"r{i}", linear[i], angular[i])
        world.step(1.0)
        return world.poses().tobytes(), [world.velocity(f"r{i}") for i in range(4)]
    assert run(True) == run(False)
    world = World(make_map())
    world.spawn("r", BARE)
    with pytest.raises(ValueError):
        world.command_rows([0], [math.nan], [0.0])
    with pytest.raises(PlacementError):
        world.command_rows([1], [0.0], [0.0])


# --- all or nothing --------------------------------------------------------------------------


def _equal(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    return a == b


def _world_with_robots() -> World:
    """16 robots: the tables are full, so the next spawn must grow them."""
    world = World(load_map(MAPS / "dd.yaml"), seed=4)
    for i in range(16):
        world.spawn(f"r{i}", load_description(), seed=i)
    assert len(world._pose) == 16
    world.command("r0", 0.3, 0.1)
    world.step(0.3)
    return world


def _run_after(world: World) -> list:
    log = []
    for _ in range(50):
        world.command("r1", 0.4, -0.2)
        res = world.step(0.06)
        log.append((res.readings.range.tolist(), res.readings.robot.tolist(),
                    [(c.robot_id, c.stamp, c.hit) for c in res.collisions],
                    world.poses().tobytes()))
    return log


SPAWN_STEPS = ["_placement", "_place", "_reserve", "_neighbours", "_acquire_cones",
               "_write_body", "_link_new", "_register"]


@pytest.mark.parametrize("when", ["before", "after"])
@pytest.mark.parametrize("step", SPAWN_STEPS + ["check_body"])
def test_a_spawn_refused_at_any_step_leaves_the_world_exactly_as_it_was(monkeypatch, step, when):
    reference = _world_with_robots()
    world = _world_with_robots()
    before = world._live_state()
    owner = engine_module if step == "check_body" else World
    original = getattr(owner, step)

    def failing(*args, **kwargs):
        if when == "after":
            original(*args, **kwargs)
        raise RuntimeError(f"injected failure {when} {step}")

    monkeypatch.setattr(owner, step, failing)
    description = msgspec.structs.replace(load_description(), sensors=[
        *load_description().sensors, forward_sonar(field_of_view=0.777)])  # a new cone too
    with pytest.raises(RuntimeError, match="injected"):
        world.spawn("new", description)  # placement from the region (and the world's rng)
    if step != "_place":  # a spawn at a pose does not place
        with pytest.raises(RuntimeError, match="injected"):
            world.spawn("new2", description, pose=Pose(12.5, 12.0, 0.0), seed=9)
    monkeypatch.setattr(owner, step, original)
    assert _equal(world._live_state(), before)
    assert "new" not in world and world.robot_ids == reference.robot_ids
    assert _run_after(world) == _run_after(reference)
    # and the world still takes the spawn that was refused
    world.spawn("new", description)
    reference.spawn("new", description)
    assert _run_after(world) == _run_after(reference)


def test_a_description_spawned_again_is_checked_once_by_its_value(monkeypatch):
    """A storm or a fleet spawns one description again and again: its checked body is
    kept by value, so an equal copy costs no check, and a description changed in place is
    checked again (and its new numbers used)."""
    checked = []
    original = engine_module.check_body

    def counting(description):
        checked.append(description.radius)
        return original(description)

    monkeypatch.setattr(engine_module, "check_body", counting)
    world = World(make_map(), cmd_timeout=None, robots_interact=False)
    description = RobotDescription(radius=0.2, sensors=[forward_sonar()])
    world.spawn("a", description, pose=Pose(0.0, 0.0, 0.0))
    world.spawn("b", description, pose=Pose(1.0, 0.0, 0.0))
    world.spawn("c", msgspec.structs.replace(description), pose=Pose(2.0, 0.0, 0.0))
    assert checked == [0.2]
    description.radius = 0.3
    world.spawn("d", description, pose=Pose(3.0, 0.0, 0.0))
    assert checked == [0.2, 0.3]
    assert world._radius[world.row("d")] == pytest.approx(0.3)
    description.radius = math.nan  # and a bad value changed in place is refused, as ever
    with pytest.raises(ValueError, match="radius"):
        world.spawn("e", description, pose=Pose(4.0, 0.0, 0.0))
    assert "e" not in world


@pytest.mark.parametrize("bad, match", [
    (dict(sensors=[SensorDescription("s", Pose(0, 0), rate=1e-310)]), "rate"),
    (dict(sensors=[SensorDescription("s", Pose(0, 0), rate=math.inf)]), "rate"),
    (dict(sensors=[SensorDescription("s", Pose(0, 0), field_of_view=1e300)]), "field_of_view"),
    (dict(sensors=[SensorDescription("s", Pose(0, 0), field_of_view=math.nan)]), "field_of_view"),
    (dict(sensors=[SensorDescription("s", Pose(0, 0), rays=100_000)]), "rays"),
    (dict(sensors=[SensorDescription("s", Pose(0, 0), max_range=math.inf)]), "max_range"),
    (dict(sensors=[SensorDescription("s", Pose(math.nan, 0))]), "pose"),
    (dict(sensors=[SensorDescription("s", Pose(0, 0), noise_std=-1.0)]), "noise_std"),
    (dict(sensors=[SensorDescription("s", Pose(0, 0)), SensorDescription("s", Pose(0, 0))]),
     "duplicate"),
    (dict(radius=math.nan), "radius"),
    (dict(radius=-0.2), "radius"),
    (dict(limits=VelocityLimits(linear=math.inf)), "limits.linear"),
    (dict(noise=KinematicNoise(angular=math.nan)), "noise.angular"),
])
def test_absurd_descriptions_are_refused_before_anything_changes(bad, match):
    world = _world_with_robots()
    before = world._live_state()
    with pytest.raises(ValueError, match=match):
        world.spawn("bad", RobotDescription(**bad))
    assert _equal(world._live_state(), before)


@pytest.mark.parametrize("region", [Region(x=(-1.7e308, 1.7e308), y=(-1.7e308, 1.7e308)),
                                    Region(x=(0.0, math.inf), y=(0.0, 1.0)),
                                    Region(x=(math.nan, 1.0), y=(0.0, 1.0))])
def test_absurd_regions_and_poses_are_refused_before_anything_changes(region):
    world = _world_with_robots()
    before = world._live_state()
    with pytest.raises(PlacementError, match="region"):
        world.spawn("bad", BARE, region=region)
    for pose in (Pose(1e308, 0.0, 0.0), Pose(math.inf, 1.0, 0.0), Pose(3.0, 12.0, math.nan)):
        with pytest.raises(PlacementError):
            world.spawn("bad", BARE, pose=pose)
    with pytest.raises(ValueError, match="seed"):
        world.spawn("bad", BARE, seed=-1)
    assert _equal(world._live_state(), before)


def test_absurd_world_settings_and_steps_are_refused():
    dd = load_map(MAPS / "dd.yaml")
    for rate in (0.0, -1.0, math.nan, math.inf, 1e-320):
        with pytest.raises(ValueError, match="physics_rate"):
            World(dd, physics_rate=rate)
    with pytest.raises(ValueError, match="cmd_timeout"):
        World(dd, cmd_timeout=math.nan)
    world = World(dd)
    for dt in (math.nan, -1.0, math.inf):
        with pytest.raises(ValueError, match="dt"):
            world.step(dt)


# --- bounded work per tick, never through a wall -------------------------------------------


@pytest.mark.parametrize("linear, angular", [(1e8, 2e8), (1e8, 1.5), (4.7e19, 1.5),
                                             (1e300, 1e300), (1e5, 1.0)])
def test_absurd_speeds_take_one_bounded_tick_and_never_pass_a_wall(linear, angular):
    """Limits of 1e8 m/s made ~2e7 checks a tick, and above ~4.6e19 a body went through the
    wall; now a tick checks at most MAX_PIECES swept discs a robot."""
    wall_x = 2.0
    world = World(make_map([(wall_x, -5.0, wall_x, 5.0)], bounds=(-10, -10, 10, 10)),
                  cmd_timeout=None)
    fast = RobotDescription(radius=0.2, limits=VelocityLimits(linear, angular))
    world.spawn("r", fast, pose=Pose(0.0, 0.0, 0.0))  # facing the wall
    world.command("r", linear, angular if linear < 1e9 else 0.0)
    events = []
    for _ in range(5):
        events += world.step(world.tick_dt).collisions
        pose = world.pose("r")
        assert pose.x + 0.2 < wall_x  # on its side of the wall, body and all
        assert all(map(math.isfinite, (pose.x, pose.y, pose.theta)))
    assert {e.hit for e in events} <= {"wall"}


def test_a_fast_spin_on_a_small_circle_is_free_and_stays_on_it():
    world = World(make_map([(2.0, -5.0, 2.0, 5.0)], bounds=(-10, -10, 10, 10)),
                  cmd_timeout=None)
    world.spawn("r", RobotDescription(radius=0.2, limits=VelocityLimits(1e8, 2e8)),
                pose=Pose(0.0, 0.0, 0.0))
    world.command("r", 1e8, 2e8)  # a circle of radius 0.5 m, run round 6e5 times a tick
    res = world.step(world.tick_dt)
    pose = world.pose("r")
    assert res.collisions == []
    assert math.hypot(pose.x - 0.0, pose.y - 0.5) == pytest.approx(0.5, abs=1e-6)


def test_a_slow_sensor_still_lets_the_world_step():
    world = World(make_map(), cmd_timeout=None)
    slow = RobotDescription(radius=0.2, sensors=[forward_sonar(rate=1e-12)])
    world.spawn("r", slow, pose=Pose(0.0, 0.0, 0.0))
    assert len(world.step(world.tick_dt).readings) == 1  # the first reading, at once
    world.command("r", 0.0, 0.1)
    result = world.step_to_next_reading()  # at most MAX_BATCH ticks, not 1e12 s
    assert result.sim_time <= world.tick_dt * (engine_module.MAX_BATCH + 1) + 1e-6


# --- the server publishes from the arrays ------------------------------------------------


class _Recorder:
    def __init__(self, key, sent):
        self.key, self.sent = key, sent

    def put(self, data):
        self.sent.append((self.key, data))

    def declare_matching_listener(self, handler):  # a subscriber is always there
        handler.callback(type("Status", (), {"matching": True})())
        return self

    def undeclare(self):
        pass


class _Session:
    def __init__(self):
        self.sent = []

    def declare_publisher(self, key, **_):
        return _Recorder(key, self.sent)

    def put(self, key, data, **_):  # collisions go out without a declared publisher
        self.sent.append((key, data))


def test_outputs_publish_each_reading_on_its_key_and_collisions_with_what_was_hit():
    from common.messages import Collision, Range, decode
    from server.outputs import Outputs

    session = _Session()
    outputs = Outputs(session, "wallsim", None)
    world = World(make_map(), cmd_timeout=None)
    description = RobotDescription(radius=0.2, sensors=[forward_sonar(field_of_view=0.05),
                                                        forward_sonar("back", max_range=2.0)])
    for robot_id, x in (("a", 0.0), ("gone", 5.0), ("b", 1.2)):
        outputs.add_robot(robot_id, description)
        world.spawn(robot_id, description, pose=Pose(x, 0.0, 0.0))
    outputs.declare_pending(math.inf)
    world.remove("gone")  # b's rows move: the readings must still go to b's keys
    outputs.remove_robot("gone")
    world.command("a", 0.5, 0.0)
    sent = []
    for _ in range(200):
        session.sent.clear()
        result = world.step(world.tick_dt)
        outputs.publish(result, world)
        sent += session.sent
        if result.collisions:
            break
    ranges = [(key, decode(data, Range)) for key, data in sent if "/sonar/" in key]
    assert {key for key, _ in ranges} == {f"wallsim/robots/{r}/sonar/{s}"
                                          for r in ("a", "b") for s in ("front", "back")}
    for key, message in ranges:
        robot, sensor = key.split("/")[2], key.split("/")[-1]
        assert message.frame_id == f"{robot}/{sensor}"
        assert message.max_range == (2.0 if sensor == "back" else 3.0)
    first = next(m for k, m in ranges if k == "wallsim/robots/a/sonar/front")
    assert first.range == pytest.approx(0.79, abs=1e-3)  # b's near side after a tick
    bumps = {key: decode(data, Collision) for key, data in sent if key.endswith("/collision")}
    assert {key: (m.hit, m.count) for key, m in bumps.items()} == {
        "wallsim/robots/a/collision": ("b", 1), "wallsim/robots/b/collision": ("a", 1)}


def test_a_spawned_robots_publishers_are_declared_later_and_undeclared_later():
    """A spawn's reply does not wait for Zenoh declarations: add_robot only queues them,
    declare_pending declares them (then its streams go out) and, after a remove, undeclares
    them; a robot whose declaration fails is handed back to be removed."""
    import zenoh

    from server.outputs import Outputs

    session = _Session()
    declared, undeclared = [], []
    make = session.declare_publisher

    def declare_publisher(key, **kw):
        if "/broken/" in key:
            raise zenoh.ZError("no more room")
        declared.append(key)
        publisher = make(key, **kw)
        publisher.undeclare = lambda: undeclared.append(key)
        return publisher

    session.declare_publisher = declare_publisher
    outputs = Outputs(session, "wallsim", None)
    declared.clear()  # the clock's
    world = World(make_map(), cmd_timeout=None)
    description = RobotDescription(radius=0.2, sensors=[forward_sonar()])
    for robot_id, x in (("a", 0.0), ("broken", 3.0)):
        outputs.add_robot(robot_id, description)
        world.spawn(robot_id, description, pose=Pose(x, 0.0, 0.0))
    assert declared == [] and outputs.has_work() and "a" not in outputs
    outputs.publish(world.step(world.tick_dt), world)
    assert session.sent == []  # no streams before the publishers exist
    assert outputs.declare_pending(math.inf) == ["broken"]
    assert "a" in outputs and not outputs.has_work()
    assert sorted(declared) == ["wallsim/robots/a/odom", "wallsim/robots/a/sonar/front",
                                "wallsim/robots/a/sonars"]
    outputs.publish(world.step_to_next_reading(), world)
    assert {key for key, _ in session.sent} == {"wallsim/robots/a/sonar/front",
                                                "wallsim/robots/a/sonars"}
    outputs.remove_robot("a")
    assert undeclared == [] and "a" not in outputs and outputs.has_work()
    assert outputs.declare_pending(math.inf) == []
    assert set(undeclared) == set(declared) and not outputs.has_work()


def test_new_robots_streams_wait_for_a_pause_in_world_changes():
    """In a storm of spawns the replies go first: the new robots' publishers (whose
    declarations cost in proportion to the session's entities) are declared once requests
    have stopped coming for CHANGE_QUIET, and, whatever comes, at least every
    CHANGE_STARVATION."""
    from types import SimpleNamespace

    from server.node import CHANGE_QUIET, CHANGE_STARVATION, ServerNode

    work = SimpleNamespace(has_work=lambda: True)
    idle = SimpleNamespace(has_work=lambda: False)
    now = 1000.0

    def due(outputs, requested, declared):
        node = SimpleNamespace(outputs=outputs, requested=now - requested,
                               _last_declared=now - declared)
        return ServerNode.streams_due(node, now)

    assert not due(work, requested=0.001, declared=0.001)  # a request just came
    assert not due(work, requested=CHANGE_QUIET / 2, declared=CHANGE_STARVATION / 2)
    assert due(work, requested=CHANGE_QUIET * 1.5, declared=0.001)  # a pause
    assert due(work, requested=0.001, declared=CHANGE_STARVATION * 1.5)  # never starved
    assert not due(idle, requested=10.0, declared=10.0)  # nothing to declare


@pytest.mark.system
def test_wallsim_bench_engine_quick_writes_every_section(tmp_path):
    import json

    from support import run_wallsim

    out = tmp_path / "engine.json"
    run = run_wallsim("bench", "engine", "--quick", "--json", str(out), timeout=300)
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert {"environment", "scale", "spawn", "memory", "cost_per_robot", "goals"} <= set(report)
    assert {(r["map"], r["robots"]) for r in report["scale"]} >= {("dd", 1), ("field", 100)}
    assert all(r["rtf"] > 0 and r["placed"] == r["robots"] for r in report["scale"])
    assert "| goal | figure | met |" in run.stdout


def test_the_shipped_field_is_what_its_generator_writes_and_each_tile_is_dd(tmp_path):
    from lab.field_map import DD_CELL, field_yaml

    assert (MAPS / "field.yaml").read_text(encoding="utf-8") == field_yaml()
    field = load_map(MAPS / "field.yaml")
    assert field.bounds == (0.0, 0.0, 200.0, 224.0) and len(field.segments) == 4 + 80 * 74
    assert len(field.wall_names) == 1 + 160  # the arena and two D's a ring
    # the bench's tiles: one cell is dd exactly
    tile = tmp_path / "tile.yaml"
    tile.write_text(field_yaml(1, 1, DD_CELL[0], "dd", offset=DD_CELL[1]), encoding="utf-8")
    np.testing.assert_array_equal(load_map(tile).segments, load_map(MAPS / "dd.yaml").segments)


def test_the_server_has_a_ghost_robots_flag():
    from lab.cli import build_parser

    parser = build_parser("server")
    assert parser.parse_args(["server", "--map", "m.yaml", "--ghost-robots"]).ghost_robots
    assert not parser.parse_args(["server", "--map", "m.yaml"]).ghost_robots
