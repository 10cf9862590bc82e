"""How each eval episode's start was found: random tries or the map's default pose
(lab/eval.py, lab/episodes.py), and ``wallsim map check``'s notes on a map's edge."""

from __future__ import annotations

import json

import pytest
from map_images import open_field, rooms, write_map
from support import MAPS, run_wallsim

from common.description import load_description
from common.maps import load_map
from common.messages import Region
from lab.episodes import EpisodeSpec, replay_placement, run_inproc
from lab.eval import format_table
from robot.controller import load_params

IN_THE_WALL = Region(x=(1.9, 2.1), y=(5.0, 6.0))  # dd's outer D: the wall x = 2


def test_an_episode_records_its_fallback_and_tries():
    world_map = load_map(MAPS / "dd.yaml")
    description, params = load_description(), load_params()
    stuck = run_inproc(EpisodeSpec(0, 1, 0.5, IN_THE_WALL), world_map, description, params)
    assert (stuck.start_fallback, stuck.start_tries) == (True, 50)
    assert stuck.start[:2] == (world_map.spawn.x, world_map.spawn.y)
    free = run_inproc(EpisodeSpec(1, 2, 0.5), world_map, description, params)
    assert free.start_fallback is False and 1 <= free.start_tries <= 50
    for spec, record in ((EpisodeSpec(0, 1, 0.5, IN_THE_WALL), stuck), (EpisodeSpec(1, 2, 0.5),
                                                                         free)):
        again = replay_placement(spec, world_map, description)  # what zenoh runs report
        assert (again.fallback, again.tries) == (record.start_fallback, record.start_tries)
        assert (again.pose.x, again.pose.y, again.pose.theta) == record.start


def test_the_table_shows_how_each_start_was_found():
    rows = [{"seed": 1, "start_fallback": False, "start_tries": 3},
            {"seed": 2, "start_fallback": True, "start_tries": 50}]
    for row in rows:
        row.update(success=True, collisions=0, found_wall_at=1.0, wall="wall0",
                   time_in_band=1.0, time_in_limits=1.0, mean_abs_error=0.1,
                   tracking_losses=0, laps=1.0, distance_travelled=10.0)
    summary = {"episodes": 2, "success_rate": 1.0, "collisions": 0, "tracking_losses": 0,
               "start_fallbacks": 1, "median_found_wall_at": 1.0, "median_time_in_band": 1.0,
               "median_time_in_limits": 1.0, "median_mean_abs_error": 0.1, "median_laps": 1.0,
               "median_distance_travelled": 10.0}
    table = format_table([(row, None) for row in rows], summary).splitlines()
    assert table[0].split()[:2] == ["seed", "start"]
    assert table[2].split()[:3] == ["1", "try", "3"]
    assert table[3].split()[:2] == ["2", "DEFAULT"]
    assert "start fallbacks 1" in table[-1]


@pytest.mark.system
def test_eval_reports_starts_that_fell_back(tmp_path):
    out = tmp_path / "out.json"
    run = run_wallsim("eval", "--map", str(MAPS / "dd.yaml"), "--episodes", "2", "--duration",
                      "2", "--x-range", "1.9", "2.1", "--y-range", "5", "6", "--json", str(out),
                      "--quiet")
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert [(e["start_fallback"], e["start_tries"]) for e in report["episodes"]] == \
        [(True, 50), (True, 50)]
    assert report["summary"]["start_fallbacks"] == 2
    assert "DEFAULT" in run.stdout and "start fallbacks 2" in run.stdout
    assert "warning: every start (2 of 2) fell back to the map's default pose" in run.stderr


@pytest.mark.system
def test_eval_refuses_a_region_outside_the_map_before_any_episode():
    run = run_wallsim("eval", "--map", str(MAPS / "dd.yaml"), "--episodes", "100",
                      "--duration", "600", "--x-range", "50", "60", "--y-range", "5", "6",
                      "--quiet")
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.count("\n") == 1
    assert run.stderr.startswith("error: --x-range/--y-range: the region x 50 .. 60")


@pytest.mark.system
def test_eval_on_an_image_map_starts_on_free_cells(tmp_path):
    """simple_rooms-like: a region over the thick border still gives random starts."""
    path = write_map(tmp_path, rooms(border=15), res=0.05)
    out = tmp_path / "out.json"
    run = run_wallsim("eval", "--map", str(path), "--episodes", "3", "--duration", "2",
                      "--x-range", "0", "2.5", "--y-range", "1", "9", "--jobs", "2",
                      "--json", str(out), "--quiet")
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert report["summary"]["start_fallbacks"] == 0
    assert all(e["start"]["x"] > 0.75 + 0.2 for e in report["episodes"])
    assert "warning" not in run.stderr


@pytest.mark.system
def test_check_warns_when_free_cells_touch_the_image_edge(tmp_path):
    walled = write_map(tmp_path, open_field(), res=0.05, name="walled")
    opened = write_map(tmp_path, open_field(), res=0.05, name="opened", extra="open: true\n")
    result = run_wallsim("map", "check", str(walled))
    assert result.returncode == 0, result.stderr
    assert "image_edge" in result.stdout and "edge a wall" in result.stdout
    assert result.stderr == (f"warning: {walled}: 796 free cells touch the image edge: the edge "
                             "is a wall there (image_edge); draw the wall, or set open: true "
                             "for an open world\n")
    result = run_wallsim("map", "check", str(opened))
    assert result.returncode == 0 and "edge open" in result.stdout
    assert "the map is open: robots can drive to the edge" in result.stderr
    result = run_wallsim("map", "check", str(MAPS / "dd_image.yaml"))
    assert result.returncode == 0 and result.stderr == ""  # its frame covers the edge
