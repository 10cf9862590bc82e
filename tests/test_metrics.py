"""Episode metrics (lab/metrics.py) on hand-made trajectories with known answers, and the
wall identities of maps (common/maps.py: wall_ids, wall_names, connected_walls)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from PIL import Image

from common.maps import WorldMap, connected_walls, load_map
from common.messages import Pose
from lab.metrics import (
    EpisodeMetrics,
    Limits,
    Trajectory,
    distances_to_walls,
    episode_metrics,
    followed_wall,
    laps_about,
    summarize,
    wall_centroid,
)
from robot.controller import ControllerParams

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "maps"
LIMITS = Limits.for_range(3.0)  # 0.375, 0.75, 1.5, 2.625
TAU = 2 * math.pi


# --- helpers -----------------------------------------------------------------------------


def square(half: float, centre=(0.0, 0.0)) -> list[tuple[float, float, float, float]]:
    """The 4 segments of a closed square, corner to corner."""
    cx, cy = centre
    c = [(cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half),
         (cx - half, cy + half)]  # fmt: skip
    return [(*c[i], *c[(i + 1) % 4]) for i in range(4)]


def make_map(segments, **walls) -> WorldMap:
    """A WorldMap with exactly these segments, built by keyword as tests/test_engine.py does."""
    seg = np.ascontiguousarray(np.asarray(segments, dtype=float).reshape(-1, 4))
    seg.setflags(write=False)
    lines = shapely.multilinestrings(shapely.linestrings(seg.reshape(-1, 2, 2)))
    return WorldMap(name="test", bounds=(-50.0, -50.0, 50.0, 50.0), segments=seg, walls=lines,
                    spawn=Pose(0.0, 0.0, 0.0), start_region=None, source="<test>",
                    **walls)  # fmt: skip


ROOM = make_map(square(5.0))  # one wall, "wall0": the square |x|, |y| <= 5
RING = make_map(square(5.0) + square(1.0))  # dd-like: outer square wall0, inner wall1


def lines(world: WorldMap, wall: int) -> shapely.MultiLineString:
    """One wall of ``world`` as shapely lines."""
    mine = world.segments[world.wall_ids == wall]
    return shapely.MultiLineString([s.reshape(2, 2) for s in mine])


def circle(radius: float, turns: float, per_turn: int = 72, centre=(0.0, 0.0)) -> np.ndarray:
    angles = np.linspace(0.0, TAU * turns, int(round(per_turn * abs(turns))) + 1)
    return np.column_stack([centre[0] + radius * np.cos(angles),
                            centre[1] + radius * np.sin(angles)])  # fmt: skip


def trajectory(xy, tracked=None, rate: float = 10.0) -> Trajectory:
    xy = np.asarray(xy, dtype=float)
    return Trajectory(t=np.arange(len(xy)) / rate, xy=xy, tracked=tracked)


def beside_right_wall(distances) -> np.ndarray:
    """Points in ROOM at these distances from its right wall (x = 5), every other wall
    farther than 5 m away."""
    d = np.asarray(distances, dtype=float)
    return np.column_stack([5.0 - d, np.zeros_like(d)])


def metrics(traj, world=ROOM, *, collisions=0, tracking_losses=0, **kwargs) -> EpisodeMetrics:
    return episode_metrics(traj, world, LIMITS, collisions=collisions,
                           tracking_losses=tracking_losses, **kwargs)  # fmt: skip


# --- Limits ------------------------------------------------------------------------------


def test_limits_for_the_papers_fractions_of_the_range():
    assert Limits.for_range(3.0) == Limits(0.375, 0.75, 1.5, 2.625)
    assert LIMITS.target == 1.125
    params = ControllerParams(min_limit_fraction=0.1, min_range_fraction=0.2,
                              max_range_fraction=0.3, max_limit_fraction=0.4)
    assert Limits.for_params(params, 2.0) == Limits(0.2, 0.4, 0.6, 0.8)
    with pytest.raises(ValueError):
        Limits(1.0, 0.5, 1.5, 2.0)  # min_limit above min_range


# --- geometry ----------------------------------------------------------------------------


def test_distances_to_walls_takes_the_nearest_segment_of_each_wall():
    points = [(0.0, 0.0), (4.0, 0.0), (0.0, 2.0), (8.0, 9.0)]
    dist = distances_to_walls(points, RING)
    assert dist.shape == (4, 2)
    assert dist[:, 0] == pytest.approx([5.0, 1.0, 3.0, 5.0])  # (8, 9): 3-4-5 to corner (5, 5)
    assert dist[:, 1] == pytest.approx([1.0, 3.0, 1.0, math.hypot(7.0, 8.0)])


def test_distances_to_walls_in_chunks_equal_the_direct_answer(monkeypatch):
    rng = np.random.default_rng(1)
    points = rng.uniform(-6, 6, (500, 2))
    whole = distances_to_walls(points, RING)
    monkeypatch.setattr("lab.metrics.CHUNK_ELEMENTS", 7)  # 1 point per block
    assert np.allclose(distances_to_walls(points, RING), whole, rtol=0, atol=1e-12)
    walls = [lines(RING, w) for w in range(2)]
    expected = [[wall.distance(shapely.Point(p)) for wall in walls] for p in points]
    assert whole == pytest.approx(np.array(expected), abs=1e-12)


def test_a_wall_without_segments_is_infinitely_far():
    world = make_map(square(5.0), wall_ids=np.zeros(4, dtype=int), wall_names=("a", "empty"))
    assert distances_to_walls([(0.0, 0.0)], world).tolist() == [[5.0, math.inf]]


def test_followed_wall_is_the_most_often_nearest_after_found():
    near = [0, 1, 1, 1, 0, 2]  # the nearest wall of each sample
    dist = np.array([[0.5, 2, 3], [3, 1, 2], [3, 1, 2], [3, 1, 2], [1, 2, 3], [3, 2, 1]])
    assert np.argmin(dist, axis=1).tolist() == near
    assert followed_wall(dist, np.ones(6, dtype=bool)) == 1
    assert followed_wall(dist, [True, False, False, False, True, True]) == 0  # those samples only
    assert followed_wall(dist, [False, False, False, True, False, True]) == 1  # a tie: lower id
    assert followed_wall(dist, np.zeros(6, dtype=bool)) is None


@pytest.mark.parametrize("turns", [1, 2, 2.5, -3])
def test_laps_counts_turns_on_a_circle_either_way(turns):
    assert laps_about(circle(2.0, turns), (0.0, 0.0)) == pytest.approx(abs(turns), abs=1e-12)


def test_laps_of_a_back_and_forth_net_zero():
    there = circle(3.0, 1.5)
    xy = np.vstack([there, there[::-1]])
    assert laps_about(xy, (0.0, 0.0)) == pytest.approx(0.0, abs=1e-12)
    elsewhere = circle(1.0, 1, centre=(4.0, 4.0))  # a loop not round the centre
    assert laps_about(elsewhere, (0.0, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert laps_about(np.zeros((1, 2)), (0.0, 0.0)) == 0.0


def test_wall_centroid_is_the_length_weighted_middle():
    assert wall_centroid(RING, 0) == pytest.approx((0.0, 0.0))
    d = load_map(MAPS / "d.yaml")  # the D: straight side x = 4.5 (6 m), half circle radius 3
    arc = 3 * math.pi
    expected_x = (6 * 4.5 + arc * (4.5 + 2 * 3 / math.pi)) / (6 + arc)
    assert wall_centroid(d, 1) == pytest.approx((expected_x, 7.0), abs=0.01)
    assert wall_centroid(d, 0) == pytest.approx((6.0, 7.0))


# --- one episode -------------------------------------------------------------------------

STEPS = [0.25, 0.375, 0.5, 0.75, 1.0, 1.5, 2.0, 2.625, 3.0]  # m from the wall, exact in binary
IN_BAND = 3 / 9  # 0.75, 1.0, 1.5: both ends in
IN_LIMITS = 7 / 9  # 0.375 .. 2.625: both ends in
ERROR = sum(abs(d - 1.125) for d in STEPS) / 9  # 7.375 / 9


def test_fractions_and_error_count_only_samples_after_found():
    before = beside_right_wall([4.9, 4.9, 0.01])  # not following yet: must not count
    traj = trajectory(np.vstack([before, beside_right_wall(STEPS)]))
    m = metrics(traj, found_wall_at=0.3)  # sample 3 is at t = 0.3
    assert m.found_wall_at == 0.3
    assert m.wall == "wall0"
    assert m.time_in_band == pytest.approx(IN_BAND, abs=1e-15)
    assert m.time_in_limits == pytest.approx(IN_LIMITS, abs=1e-15)
    assert m.mean_abs_error == pytest.approx(ERROR, abs=1e-15)
    assert ERROR == pytest.approx(7.375 / 9)


def test_found_comes_from_the_first_tracked_sample_unless_given():
    traj = trajectory(np.vstack([beside_right_wall([4.9, 4.9, 0.01]), beside_right_wall(STEPS)]),
                      tracked=[False] * 3 + [True, False] + [True] * 7)  # fmt: skip
    m = metrics(traj)
    assert m.found_wall_at == pytest.approx(0.3)
    assert m.time_in_band == pytest.approx(IN_BAND)
    given = metrics(traj, found_wall_at=0.0)  # the argument wins over tracked
    assert given.time_in_band == pytest.approx(3 / 12)


def test_distance_travelled_along_a_square_path_whatever_found():
    side = np.linspace(0.0, 2.0, 5)  # 0.5 m steps
    path = np.vstack([np.column_stack([side, 0 * side]), np.column_stack([2 + 0 * side, side])[1:],
                      np.column_stack([side[::-1], 2 + 0 * side])[1:],
                      np.column_stack([0 * side, side[::-1]])[1:]])  # fmt: skip
    assert len(path) == 17 and np.array_equal(path[0], path[-1])
    assert metrics(trajectory(path)).distance_travelled == pytest.approx(8.0)
    assert metrics(trajectory(path), found_wall_at=1.0).distance_travelled == pytest.approx(8.0)
    assert metrics(trajectory(path[:1])).distance_travelled == 0.0


@pytest.mark.parametrize("turns", [1, 2.5, -2])
def test_laps_of_a_robot_circling_inside_the_room(turns):
    m = metrics(trajectory(circle(4.0, turns)), found_wall_at=0.0)
    assert m.wall == "wall0"
    assert m.laps == pytest.approx(abs(turns), abs=1e-12)


def test_laps_count_only_after_found():
    xy = circle(4.0, 2)  # 72 samples a turn at 10 Hz: the second turn starts at t = 7.2
    assert metrics(trajectory(xy), found_wall_at=7.2).laps == pytest.approx(1.0, abs=1e-12)


def test_back_and_forth_nets_zero_laps():
    there = circle(4.0, 1.5)
    m = metrics(trajectory(np.vstack([there, there[::-1]])), found_wall_at=0.0)
    assert m.laps == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("radius, wall", [(2.0, "wall1"), (4.0, "wall0")])
def test_followed_wall_in_a_ring_of_two_squares(radius, wall):
    """Circling 1 m off the inner square follows it (wall1); 1 m inside the outer, wall0."""
    m = metrics(trajectory(circle(radius, 1.5)), RING, found_wall_at=0.0)
    assert m.wall == wall
    assert m.laps == pytest.approx(1.5, abs=1e-12)
    assert m.time_in_limits == 1.0


def test_success_needs_found_no_collision_and_95_percent_in_limits():
    steps = [1.0] * 19 + [3.0]  # exactly 19 / 20 = 0.95 within the limits
    traj = trajectory(beside_right_wall(steps))
    m = metrics(traj, found_wall_at=0.0)
    assert m.time_in_limits == 0.95 and m.success
    assert not metrics(traj, found_wall_at=0.0, collisions=1).success
    assert metrics(traj, found_wall_at=0.0, success_threshold=0.96).success is False
    just_short = trajectory(beside_right_wall([1.0] * 9499 + [3.0] * 501))
    m = metrics(just_short, found_wall_at=0.0)
    assert m.time_in_limits == 0.9499 and not m.success


def test_never_found_is_no_success_and_no_fractions():
    traj = trajectory(beside_right_wall([1.0] * 10))
    for m in (metrics(traj), metrics(trajectory(traj.xy, tracked=[False] * 10))):
        assert m.found_wall_at is None and m.wall is None
        assert (m.time_in_band, m.time_in_limits, m.mean_abs_error) == (None, None, None)
        assert m.laps == 0.0 and not m.success
    late = metrics(traj, found_wall_at=5.0)  # found after the last sample
    assert late.found_wall_at == 5.0 and late.time_in_limits is None and not late.success


def test_counters_pass_through():
    m = metrics(trajectory(beside_right_wall([1.0] * 3)), found_wall_at=0.0, collisions=2,
                tracking_losses=4)  # fmt: skip
    assert (m.collisions, m.tracking_losses, m.success) == (2, 4, False)


def test_trajectory_checks_its_shapes():
    with pytest.raises(ValueError):
        Trajectory(t=np.arange(3.0), xy=np.zeros((4, 2)))
    with pytest.raises(ValueError):
        Trajectory(t=np.array([0.0, 0.2, 0.1]), xy=np.zeros((3, 2)))
    with pytest.raises(ValueError):
        Trajectory(t=np.arange(3.0), xy=np.zeros((3, 2)), tracked=[True])
    empty = Trajectory(t=np.zeros(0), xy=np.zeros(0))
    assert metrics(empty).distance_travelled == 0.0 and metrics(empty).found_wall_at is None


# --- many episodes -----------------------------------------------------------------------


def episode(found=None, wall=None, band=None, limits=None, error=None, losses=0, laps=0.0,
            travelled=0.0, collisions=0, success=False) -> EpisodeMetrics:  # fmt: skip
    return EpisodeMetrics(found, wall, band, limits, error, losses, laps, travelled, collisions,
                          success)  # fmt: skip


def test_summarize_totals_medians_and_walls():
    episodes = [
        episode(1.0, "wall0", 0.8, 0.99, 0.2, 1, 2.0, 30.0, 0, True),
        episode(3.0, "wall0", 0.6, 0.90, 0.4, 2, 1.0, 20.0, 1, False),
        episode(None, None, None, None, None, 0, 0.0, 10.0, 0, False),
        episode(2.0, "arena", 0.7, 0.97, 0.3, 0, 4.0, 40.0, 2, False),
    ]
    s = summarize(episodes)
    assert s == {
        "episodes": 4,
        "success_rate": 0.25,
        "collisions": 3,
        "median_found_wall_at": 2.0,  # over the 3 that found a wall
        "median_time_in_band": 0.7,
        "median_time_in_limits": 0.97,
        "median_mean_abs_error": 0.3,
        "tracking_losses": 3,
        "median_laps": 1.5,  # over all 4
        "median_distance_travelled": 25.0,
        "walls": {"arena": 1, "wall0": 2},
        "wall_kinds": {},  # beyond the paper: none of these hand-made episodes says
        "on_obstacle": 0,
        "median_settled_at": None,
        "never_settled": 4,
        "as_asked_rate": None,
    }


def test_summarize_is_none_safe():
    s = summarize([])
    assert s["episodes"] == 0 and s["success_rate"] is None and s["walls"] == {}
    assert all(s[k] is None for k in s if k.startswith("median_"))
    s = summarize([episode(travelled=5.0), episode(travelled=7.0)])  # none found a wall
    assert s["success_rate"] == 0.0 and s["median_found_wall_at"] is None
    assert s["median_time_in_limits"] is None and s["median_distance_travelled"] == 6.0


def test_summarize_of_real_metrics():
    traj = trajectory(circle(4.0, 1))
    s = summarize([metrics(traj, found_wall_at=0.0), metrics(traj)])
    assert s["success_rate"] == 0.5 and s["walls"] == {"wall0": 1}
    assert s["median_laps"] == pytest.approx(0.5)


# --- wall identities of maps -------------------------------------------------------------


def test_vector_maps_name_the_arena_and_each_wall_entry():
    d = load_map(MAPS / "d.yaml")
    assert d.wall_names == ("arena", "wall0")
    assert np.bincount(d.wall_ids).tolist() == [4, 37]  # the D: 36 arc pieces + its straight side
    assert d.wall_ids[:4].tolist() == [0] * 4
    assert not d.wall_ids.flags.writeable
    for name in ("dd", "d_small"):
        world = load_map(MAPS / f"{name}.yaml")
        assert world.wall_names == ("arena", "wall0", "wall1")
        assert np.bincount(world.wall_ids).tolist() == [4, 37, 37]


def test_vector_walls_in_file_order_even_when_they_touch(tmp_path):
    path = tmp_path / "touch.yaml"
    path.write_text("name: t\narena: {xmin: 0, ymin: 0, xmax: 10, ymax: 10}\n"
                    "spawn: {x: 5, y: 5}\nwalls:\n"
                    "  - polyline: [[0, 0], [3, 3]]\n"  # touches the arena's corner
                    "  - polyline: [[3, 3], [6, 3]]\n")  # fmt: skip
    world = load_map(path)
    assert world.wall_names == ("arena", "wall0", "wall1")
    assert world.wall_ids.tolist() == [0, 0, 0, 0, 1, 2]


@pytest.mark.parametrize("name, count", [("d", 2), ("dd", 3)])
def test_image_maps_have_the_vector_maps_walls(name, count):
    """Each thick drawn wall has two outlines (inside and outside): they are one wall, so
    the image map has as many walls as its vector map, in the same order."""
    vector, image = load_map(MAPS / f"{name}.yaml"), load_map(MAPS / f"{name}_image.yaml")
    assert image.wall_names == tuple(f"wall{i}" for i in range(count))
    assert len(np.unique(connected_walls(image.segments))) == 2 * count  # the outlines
    for wall in range(count):
        drawn, meant = (lines(world, wall) for world in (image, vector))
        assert shapely.hausdorff_distance(drawn, meant, densify=0.05) < 0.2


def write_image(folder: Path, pixels: np.ndarray) -> Path:
    Image.fromarray(np.where(pixels, 0, 254).astype(np.uint8)).save(folder / "img.pgm")
    path = folder / "img.yaml"
    path.write_text("image: img.pgm\nresolution: 1.0\norigin: [0, 0, 0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
                    "spawn: {x: 0.5, y: 0.5}\n")  # fmt: skip
    return path


def test_image_walls_are_blobs_of_touching_cells(tmp_path):
    cells = np.zeros((20, 20), dtype=bool)
    cells[1:12, 1:12] = True
    cells[4:9, 4:9] = False  # a ring 3 cells thick: 8 segments, one wall
    cells[13, 13] = cells[14, 14] = True  # touching diagonally: one wall
    cells[17, 2:6] = True  # a bar on its own
    world = load_map(write_image(tmp_path, cells))
    assert world.wall_names == ("wall0", "wall1", "wall2", "image_edge")
    # by bounding box: the ring (11 x 11), the bar (4 x 1: as large as the pair's 2 x 2, but
    # wider + higher), the diagonal pair (8 segments: two squares meeting at a corner), and
    # last the image's edge, a wall of its own (4 segments)
    assert np.bincount(world.wall_ids).tolist() == [8, 4, 8, 4]
    assert lines(world, 0).bounds == (1.0, 8.0, 12.0, 19.0)  # image rows 1..11 of 20 (0 on top)


def test_connected_walls_joins_chains_through_shared_endpoints():
    chain = [(10, 10, 11, 10), (11, 10, 11, 11)]
    tiny = [(20, 20, 21, 20 + 1e-9)]  # a bounding box of almost no area
    pair = square(1.0) + square(1.0, centre=(2.0, 0.0))
    segments = np.array(pair + square(5.0) + chain + tiny)
    ids = connected_walls(segments)
    # squares at 0 and 2 share the corners (1, -1) and (1, 1): one wall
    assert ids.tolist() == [1] * 8 + [0] * 4 + [2, 2] + [3]
    assert connected_walls(np.zeros((0, 4))).tolist() == []


def test_worldmap_without_wall_ids_uses_connectivity_and_checks_given_ones():
    assert RING.wall_names == ("wall0", "wall1")
    assert RING.wall_ids.tolist() == [0] * 4 + [1] * 4
    named = make_map(square(1.0), wall_ids=[0, 0, 1, 1], wall_names=("low", "high"))
    assert named.wall_ids.tolist() == [0, 0, 1, 1] and named.wall_names == ("low", "high")
    assert make_map(square(1.0), wall_ids=[0, 0, 1, 1]).wall_names == ("wall0", "wall1")
    with pytest.raises(ValueError):
        make_map(square(1.0), wall_ids=[0, 0, 1])
    with pytest.raises(ValueError):
        make_map(square(1.0), wall_ids=[0, 0, 1, 2], wall_names=("a", "b"))
    with pytest.raises(ValueError):
        make_map(square(1.0), wall_ids=[0, 0, 1, 1], wall_names=("a", "a"))
    assert make_map(np.zeros((0, 4))).wall_names == ()


def test_connected_walls_on_tens_of_thousands_of_segments():
    rng = np.random.default_rng(0)
    corners = rng.integers(0, 2000, (12_500, 2)).astype(float)
    segments = np.vstack([np.asarray(square(0.5, c)) for c in corners])  # 50 000 segments
    ids = connected_walls(segments)
    assert len(ids) == 50_000 and np.all(np.bincount(ids) % 4 == 0)  # whole squares


# --- beyond the paper: which wall, on which side, obstacles, settling ---------------------

from lab.metrics import as_asked, is_obstacle, settle_time, wall_kind_of, wall_side_of  # noqa


def test_outer_is_the_wall_that_encloses_the_robot():
    between = circle(3.0, 1)  # in the ring, between the inner and the outer square
    assert wall_kind_of(RING, 0, between) == "outer"
    assert wall_kind_of(RING, 1, between) == "inner"
    assert metrics(trajectory(circle(4.0, 1)), RING, found_wall_at=0.0).wall_kind == "outer"
    assert metrics(trajectory(circle(2.0, 1)), RING, found_wall_at=0.0).wall_kind == "inner"


def test_the_side_of_the_wall_comes_from_the_heading():
    xy = circle(4.0, 1)  # counter-clockwise, 1 m inside the room's wall: the wall is right
    angles = np.arctan2(xy[:, 1], xy[:, 0])
    ccw = angles + math.pi / 2
    assert wall_side_of(ROOM, 0, xy, ccw) == "right"
    assert wall_side_of(ROOM, 0, xy, ccw + math.pi) == "left"  # the other way round
    m = metrics(Trajectory(np.arange(len(xy)) / 10, xy, None, ccw), ROOM, found_wall_at=0.0)
    assert m.wall_side == "right"
    assert metrics(trajectory(xy), ROOM, found_wall_at=0.0).wall_side is None  # no headings


def test_following_an_obstacle_is_a_failure():
    box = make_map(square(5.0) + square(0.3, centre=(2.0, 2.0)),
                   wall_names=("arena", "obstacle_box"))
    near_box = circle(1.0, 2, centre=(2.0, 2.0))
    m = metrics(trajectory(near_box), box, found_wall_at=0.0)
    assert m.wall == "obstacle_box" and m.on_obstacle and m.time_in_limits == 1.0
    assert not m.success
    assert is_obstacle("obstacle_pillar") and not is_obstacle("outer_d") and not is_obstacle(None)
    assert summarize([m])["on_obstacle"] == 1


def test_settled_is_from_when_the_robot_stays_within_the_limits():
    t = np.arange(0.0, 600.0, 0.1)
    within = t >= 100.0
    assert settle_time(t, within) == pytest.approx(100.0)
    within[3000:3020] = False  # a 2 s slip later on does not unsettle it
    assert settle_time(t, within) == pytest.approx(100.0)
    assert settle_time(t, np.zeros_like(t, dtype=bool)) is None
    late = t >= 580.0  # within only in the last 20 s: less than the window left
    assert settle_time(t, late) is None


def test_as_asked():
    assert as_asked("any", "outer", "left") is None
    assert as_asked("outer", "outer", "left") and not as_asked("inner", "outer", "left")
    assert as_asked("left", "inner", "left") and not as_asked("right", "inner", "left")


def test_vector_walls_may_have_names(tmp_path):
    path = tmp_path / "named.yaml"
    path.write_text("name: n\narena: {xmin: 0, ymin: 0, xmax: 10, ymax: 10}\n"
                    "spawn: {x: 1, y: 1}\nwalls:\n"
                    "  - {name: pillar, polygon: [[4, 4], [5, 4], [5, 5]]}\n"
                    "  - {polyline: [[1, 8], [2, 8]]}\n")
    assert load_map(path).wall_names == ("arena", "pillar", "wall1")
    path.write_text(path.read_text().replace("{polyline", "{name: pillar, polyline"))
    with pytest.raises(Exception, match=r"walls\[1\].name"):
        load_map(path)


def test_the_obstacle_maps_name_their_obstacles_in_both_formats():
    vector = load_map(MAPS / "dd_obstacles.yaml")
    image = load_map(MAPS / "dd_obstacles_image.yaml")
    assert vector.wall_names[:3] == ("arena", "outer_d", "inner_d")
    obstacles = {n for n in vector.wall_names if is_obstacle(n)}
    assert len(obstacles) == 6 and {n for n in image.wall_names if is_obstacle(n)} == obstacles
    # each image wall is drawn where the vector wall of that name is
    from lab.metrics import distances_to_walls
    for index, name in enumerate(image.wall_names):
        mine = np.asarray(image.segments)[np.asarray(image.wall_ids) == index]
        middles = (mine[:, :2] + mine[:, 2:]) / 2
        nearest = np.argmin(distances_to_walls(middles, vector), axis=1)
        assert vector.wall_names[int(np.bincount(nearest).argmax())] == name
