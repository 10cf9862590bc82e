"""Where robots may start on image maps: the occupancy grid (common/maps/grid.py), the
whole-image passes behind it (raster.py), placement through the engine, the default spawn."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
import shapely
from map_images import FREE, UNKNOWN, WALL, course_d, rooms, write_map

from common.description import load_description
from common.maps import load_map
from common.maps.grid import OccupancyGrid
from common.maps.raster import column_runs, near_blocked, row_runs, run_components
from common.messages import Pose, Region
from server.engine import PLACEMENT_TRIES, PlacementError, World

ROBOT = load_description(None)  # the shipped robot, radius 0.2 m
RES = 0.05


def brute_near(blocked: np.ndarray, reach: float) -> np.ndarray:
    """Cells whose centre is closer than ``reach`` to some blocked cell's square."""
    rows, cols = np.nonzero(blocked)
    near = np.zeros(blocked.shape, dtype=bool)
    for r in range(blocked.shape[0]):
        for c in range(blocked.shape[1]):
            dy = np.maximum(np.abs(rows - r) - 0.5, 0)
            dx = np.maximum(np.abs(cols - c) - 0.5, 0)
            near[r, c] = bool(np.any(dx * dx + dy * dy < reach * reach))
    return near


@pytest.mark.parametrize("reach", [0.5, 1.0, 2.5, 3.0, 4.2, 7.0])
def test_near_blocked_matches_the_distance_to_every_blocked_cell(reach):
    rng = np.random.default_rng(int(reach * 10))
    blocked = rng.random((23, 31)) < 0.04
    assert np.array_equal(near_blocked(blocked, reach), brute_near(blocked, reach))
    assert not near_blocked(np.zeros((5, 5), bool), reach).any()


def flood_labels(mask: np.ndarray, diagonal: bool) -> np.ndarray:
    """A plain flood fill: a label per True cell (-1 elsewhere)."""
    labels = np.full(mask.shape, -1)
    steps = [(0, 1), (1, 0), (0, -1), (-1, 0)]
    if diagonal:
        steps += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    count = 0
    for start in zip(*np.nonzero(mask)):
        if labels[start] >= 0:
            continue
        stack = [start]
        labels[start] = count
        while stack:
            r, c = stack.pop()
            for dr, dc in steps:
                rr, cc = r + dr, c + dc
                if 0 <= rr < mask.shape[0] and 0 <= cc < mask.shape[1] and mask[rr, cc] \
                        and labels[rr, cc] < 0:
                    labels[rr, cc] = count
                    stack.append((rr, cc))
        count += 1
    return labels


@pytest.mark.parametrize("diagonal", [False, True])
def test_runs_and_regions_match_a_flood_fill(diagonal):
    rng = np.random.default_rng(7)
    mask = rng.random((40, 50)) < 0.45
    rows, starts, ends = row_runs(mask)
    painted = np.zeros_like(mask)
    for r, s, e in zip(rows, starts, ends):
        assert not painted[r, s:e].any()
        painted[r, s:e] = True
    assert np.array_equal(painted, mask)
    cols, first, last = column_runs(mask)
    painted[:] = False
    for c, s, e in zip(cols, first, last):
        painted[s:e, c] = True
    assert np.array_equal(painted, mask)
    labels = run_components(rows, starts, ends, mask.shape[1], diagonal)
    cells = np.full(mask.shape, -1)
    for label, r, s, e in zip(labels, rows, starts, ends):
        cells[r, s:e] = label
    expected = flood_labels(mask, diagonal)
    on = mask
    # the same partition: a one-to-one map between the two labellings
    pairs = set(zip(cells[on].tolist(), expected[on].tolist()))
    assert len(pairs) == len(set(cells[on].tolist())) == len(set(expected[on].tolist()))


def grid_of(pixels: np.ndarray, res: float = RES) -> OccupancyGrid:
    return OccupancyGrid(pixels == FREE, (0.0, 0.0), res)


def test_is_free_matches_the_distance_to_every_cell_that_is_not_free():
    pixels = rooms()
    grid = grid_of(pixels)
    height, width = pixels.shape
    rows, cols = np.nonzero(pixels != FREE)
    boxes = shapely.union_all(shapely.box(cols * RES, (height - rows - 1) * RES,
                                          (cols + 1) * RES, (height - rows) * RES))
    rng = np.random.default_rng(2)
    xy = rng.uniform((0, 0), (width * RES, height * RES), (400, 2))
    for radius in (0.05, 0.2, 0.6):
        got = grid.is_free(xy, radius)
        distance = shapely.distance(boxes, shapely.points(xy))
        inside = ((xy[:, 0] >= radius) & (xy[:, 0] <= width * RES - radius)
                  & (xy[:, 1] >= radius) & (xy[:, 1] <= height * RES - radius))
        assert np.array_equal(got, (distance > radius + 1e-9) & inside), radius
        assert got.any() and not got.all()


def spawn_many(world_map, region: Region, count: int = 40):
    """Many starts in one world: ghosts, so that only the map decides where they go."""
    world = World(world_map, robots_interact=False)
    return [world.spawn(f"r{i}", ROBOT, region=region, seed=i) for i in range(count)]


def test_starts_never_land_in_a_thick_black_border(tmp_path):
    """STDR's simple_rooms has a 0.75 m black border: a region over it and the floor next
    to it gives starts on the floor only, each clear of the border by the robot's radius."""
    world_map = load_map(write_map(tmp_path, rooms(border=15), res=RES))  # 0.75 m border
    region = Region(x=(0.0, 2.0), y=(1.0, 9.0))  # most of it inside the border
    for placement in spawn_many(world_map, region):
        p = placement.pose
        assert not placement.fallback and placement.tries <= 3
        assert p.x - ROBOT.radius > 0.75 and 0.0 <= p.x <= 2.0 and 1.0 <= p.y <= 9.0


def test_unknown_cells_are_not_floor(tmp_path):
    pixels = rooms()
    world_map = load_map(write_map(tmp_path, pixels, res=RES))
    grey = np.argwhere(pixels == UNKNOWN)
    (r0, c0), (r1, c1) = grey.min(axis=0), grey.max(axis=0) + 1
    height = pixels.shape[0]
    block = Region(x=(c0 * RES, c1 * RES), y=((height - r1) * RES, (height - r0) * RES))
    # all grey: nothing to try, the default pose at once
    for placement in spawn_many(world_map, block, 5):
        assert placement.fallback and placement.tries == 0
        assert (placement.pose.x, placement.pose.y) == (world_map.spawn.x, world_map.spawn.y)
    # a region around the grey block: starts only beside it, clear of it
    around = Region(x=(block.x[0] - 1.0, block.x[1] + 1.0), y=(block.y[0] - 1.0, block.y[1]))
    grey_box = shapely.box(block.x[0], block.y[0], block.x[1], block.y[1])
    for placement in spawn_many(world_map, around):
        assert not placement.fallback
        assert grey_box.distance(shapely.Point(placement.pose.x, placement.pose.y)) > 0.2
    world = World(world_map)
    world.spawn("r", ROBOT, pose=Pose(around.x[0] + 0.3, around.y[0] + 0.3, 0.0))
    with pytest.raises(PlacementError):  # moving onto unknown cells is refused too
        world.move("r", Pose(float(grey_box.centroid.x), float(grey_box.centroid.y), 0.0))


def test_a_region_mostly_inside_walls_still_gives_random_starts(tmp_path):
    pixels = np.full((200, 200), WALL, dtype=np.uint8)
    pixels[90:110, 90:110] = FREE  # a 1 x 1 m pocket in a 10 x 10 m block of wall
    world_map = load_map(write_map(tmp_path, pixels, res=RES, extra="spawn: {x: 5, y: 5}\n"))
    starts = spawn_many(world_map, Region(x=(0.0, 10.0), y=(0.0, 10.0)))
    assert all(not s.fallback and s.tries == 1 for s in starts)
    xy = np.array([(s.pose.x, s.pose.y) for s in starts])
    assert np.all(np.abs(xy - 5.0) < 0.5 - ROBOT.radius + 1e-9)
    assert len(np.unique(xy, axis=0)) == len(xy)  # random, not one pose


def test_vector_maps_draw_exactly_as_the_paper_rule_did():
    """Vector maps keep today's draws (x, y, heading per try), so docs/results.md stands."""
    world_map = load_map("maps/dd.yaml")
    for region in (world_map.start_region, Region(x=(1.0, 13.0), y=(1.0, 23.0)),
                   Region(x=(1.9, 2.1), y=(5.0, 6.0))):
        for seed in range(30):
            rng = np.random.default_rng(seed)
            world = World(world_map)
            expected = None
            for tries in range(1, PLACEMENT_TRIES + 1):
                x, y = rng.uniform(*region.x), rng.uniform(*region.y)
                theta = rng.uniform(-math.pi, math.pi)
                if world.is_free(x, y, ROBOT.radius):
                    expected = (x, y, theta, False, tries)
                    break
            if expected is None:
                spawn = world_map.spawn
                expected = (spawn.x, spawn.y, rng.uniform(-math.pi, math.pi), True, 50)
            got = world.spawn("r", ROBOT, region=region, seed=seed)
            assert (got.pose.x, got.pose.y, got.pose.theta, got.fallback, got.tries) == expected


@pytest.mark.parametrize("name", ["d", "dd"])
def test_a_clear_region_draws_as_on_the_vector_map(name):
    """The shipped image maps' start regions are clear: the same starts as their vector maps
    for the same seeds (so docs/results.md compares like with like)."""
    vector, image = load_map(f"maps/{name}.yaml"), load_map(f"maps/{name}_image.yaml")
    for seed in range(1, 41):
        assert World(image).spawn("r", ROBOT, seed=seed) == \
            World(vector).spawn("r", ROBOT, seed=seed)


def test_default_spawn_is_on_the_largest_region_not_inside_the_inner_d(tmp_path):
    """A course map at 0.005 m/px: the free point nearest the image centre is inside the
    inner D; the default spawn is on the floor around the outer D, 0.5 m from every wall."""
    pixels = course_d(2000, 0.005)
    world_map = load_map(write_map(tmp_path, pixels, res=0.005))
    spawn = world_map.spawn
    inner_d = shapely.Polygon([(4.0 + 1.5 * math.cos(a), 5.0 + 1.5 * math.sin(a))
                               for a in np.linspace(-math.pi / 2, math.pi / 2, 91)])
    outer_d = shapely.Polygon([(2.5 + 4.5 * math.cos(a), 5.0 + 4.5 * math.sin(a))
                               for a in np.linspace(-math.pi / 2, math.pi / 2, 91)])
    assert inner_d.contains(shapely.Point(5.0, 5.0))  # the image centre
    assert not outer_d.buffer(0.1).contains(shapely.Point(spawn.x, spawn.y))
    assert world_map.grid.is_free([[spawn.x, spawn.y]], 0.5 - 1e-9)[0]
    assert shapely.distance(world_map.walls, shapely.Point(spawn.x, spawn.y)) >= 0.5 - 0.005


def test_default_spawn_keeps_its_clearance_at_every_resolution(tmp_path):
    for res in (0.05, 0.02, 0.01, 0.005):
        size = round(5.0 / res)  # 5 x 5 m, a wall block over the centre
        pixels = np.full((size, size), FREE, dtype=np.uint8)
        pixels[[0, -1], :] = pixels[:, [0, -1]] = WALL
        lo, hi = round(2.0 / res), round(3.0 / res)
        pixels[lo:hi, lo:hi] = WALL
        world_map = load_map(write_map(tmp_path, pixels, res=res, name=f"room{size}"))
        spawn = world_map.spawn
        assert world_map.grid.is_free([[spawn.x, spawn.y]], 0.5 - 1e-9)[0], res
        distance = shapely.distance(world_map.walls, shapely.Point(spawn.x, spawn.y))
        assert 0.5 - 1e-9 <= distance < 0.6 + 2 * res, res  # hugging the block


def test_no_room_for_a_default_spawn_asks_for_a_spawn_key(tmp_path):
    pixels = np.full((10, 10), FREE, dtype=np.uint8)  # 0.5 x 0.5 m: no point 0.5 m clear
    with pytest.raises(Exception, match="add a spawn key"):
        load_map(write_map(tmp_path, pixels, res=RES))


def test_a_world_map_pickles_small_and_whole(tmp_path):
    world_map = load_map(write_map(tmp_path, rooms(), res=RES))
    data = pickle.dumps(world_map)
    again = pickle.loads(data)
    assert np.array_equal(again.grid.free, world_map.grid.free)
    assert np.array_equal(again.segments, world_map.segments)
    assert (again.spawn, again.wall_names) == (world_map.spawn, world_map.wall_names)
    assert len(pickle.dumps(world_map.grid)) < world_map.grid.free.size / 8 + 1000  # bits
    region = Region(x=(1.0, 6.0), y=(1.0, 8.0))
    first = World(world_map).spawn("r", ROBOT, region=region, seed=3)
    assert World(again).spawn("r", ROBOT, region=region, seed=3) == first
