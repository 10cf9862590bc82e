"""Obstacles (issue 10, item 1): the maps, layouts drawn at random (lab/obstacles.py), the
paper's robot stuck on them, and the extended controller passing them on layouts it was
never tuned on. Episodes are short and few: the 100 x 600 s figures are docs/results.md's."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
import shapely

from common.description import load_description
from common.errors import WallsimError
from common.maps import load_map
from lab.episodes import EpisodeSpec, run_inproc
from lab.metrics import Limits, Trajectory, episode_metrics, is_obstacle
from lab.obstacles import place_obstacles, with_obstacles
from robot.controller import load_params
from support import MAPS

EXTENDED = load_params("robot/params/wall_follower_extended.yaml")
FRONT = load_description("common/descriptions/front_sonar.yaml")
LIMITS = Limits.for_range(3.0)


def judge(record, world_map):
    t, xy = np.asarray(record.t), np.asarray(record.xy)
    return episode_metrics(Trajectory(t, xy, np.asarray(record.tracked)), world_map, LIMITS,
                           collisions=record.collisions,
                           tracking_losses=record.tracking_losses,
                           found_wall_at=record.found_wall_at)


def test_obstacles_are_placed_on_the_paths_one_metre_from_a_wall():
    world = load_map(MAPS / "dd.yaml")
    placed = place_obstacles(world, 6, seed=5)
    assert [name for name, _ in placed] and all(is_obstacle(name) for name, _ in placed)
    outer, inner = (shapely.Polygon(world.segments[world.wall_ids == i][:, :2])
                    for i in (1, 2))
    centres = [np.mean(points, axis=0) for _, points in placed]
    for c in centres:
        point = shapely.Point(c)
        assert outer.contains(point) and not inner.contains(point)  # in the corridor
        assert world.walls.distance(point) == pytest.approx(1.0, abs=0.02)
    assert min(math.dist(a, b) for i, a in enumerate(centres) for b in centres[i + 1:]) >= 2.5
    assert place_obstacles(world, 6, seed=5) == placed  # seeded
    assert place_obstacles(world, 6, seed=6) != placed


def test_with_obstacles_writes_a_map_that_loads(tmp_path):
    out = tmp_path / "dd_random.yaml"
    out.write_bytes(with_obstacles(MAPS / "dd.yaml", 4, seed=2))
    world = load_map(out)
    assert sum(is_obstacle(n) for n in world.wall_names) == 4
    assert world.wall_names[:3] == ("arena", "wall0", "wall1")
    with pytest.raises(WallsimError, match="obstacles"):
        place_obstacles(world, 200, seed=1, tries=500)


def test_image_wall_names_must_match_the_walls(tmp_path):
    for name in ("dd_obstacles_image.yaml", "dd_obstacles.pgm"):
        shutil.copy(MAPS / name, tmp_path / name)
    path = tmp_path / "dd_obstacles_image.yaml"
    path.write_text(path.read_text().replace('"arena", ', ""))
    with pytest.raises(WallsimError, match="wall_names: expected 9 names"):
        load_map(path)


def test_the_papers_robot_is_stuck_at_an_obstacle():
    world = load_map(MAPS / "dd_obstacles.yaml")
    stuck = 0
    for seed in (1, 2, 3):
        m = judge(run_inproc(EpisodeSpec(0, seed, 120.0), world, load_description(),
                             load_params()), world)
        stuck += (m.collisions > 0 or m.on_obstacle) and not m.success
    assert stuck >= 2


@pytest.mark.parametrize("base, seed", [("dd", 21), ("dd", 22), ("d", 23)])
def test_the_extended_robot_passes_obstacles_it_was_not_tuned_on(tmp_path, base, seed):
    path = tmp_path / f"{base}_{seed}.yaml"
    path.write_bytes(with_obstacles(MAPS / f"{base}.yaml", 6, seed=seed))
    world = load_map(path)
    for episode in (1, 2):
        record = run_inproc(EpisodeSpec(0, episode, 240.0), world, FRONT, EXTENDED)
        m = judge(record, world)
        assert m.collisions == 0 and not m.on_obstacle, (episode, m)
        assert m.success, (episode, m)


def test_render_names_the_image_walls_after_the_vector_walls(tmp_path):
    from lab.cli import main

    out = tmp_path / "rendered.yaml"
    assert main(["map", "render", str(MAPS / "dd_obstacles.yaml"), str(out)]) == 0
    assert load_map(out).wall_names == load_map(MAPS / "dd_obstacles_image.yaml").wall_names
    plain = tmp_path / "plain.yaml"  # walls without names of their own: no wall_names key
    assert main(["map", "render", str(MAPS / "dd.yaml"), str(plain)]) == 0
    assert "wall_names" not in plain.read_text()


def test_map_obstacles_command(tmp_path, capsys):
    from lab.cli import main

    out = tmp_path / "layout.yaml"
    assert main(["map", "obstacles", str(MAPS / "d.yaml"), str(out), "--count", "3",
                 "--seed", "9"]) == 0
    assert sum(is_obstacle(n) for n in load_map(out).wall_names) == 3
    with pytest.raises(SystemExit) as refused:  # argparse: one line, exit 2
        main(["map", "obstacles", str(MAPS / "d.yaml"), str(out), "--count", "0"])
    assert refused.value.code == 2 and "--count" in capsys.readouterr().err
