"""``wallsim eval``: lockstep determinism, inproc == zenoh, faults, the CLI contract."""

from __future__ import annotations

import argparse

import csv
import json
import math
import subprocess

import numpy as np
import pytest
from support import MAPS, free_endpoint, run_wallsim

from common.description import load_description
from lab.episodes import EpisodeSpec, LockstepServer, run_inproc, run_zenoh
from common.maps import load_map
from robot.controller import load_params
from server.faults import parse_fault

DD = MAPS / "dd.yaml"


def wallsim_eval(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return run_wallsim("eval", *argv, timeout=timeout)


@pytest.fixture(scope="module")
def lockstep_server(tmp_path_factory):
    logs = tmp_path_factory.mktemp("lockstep")
    server = LockstepServer(DD, free_endpoint(), logs / "server.log", [], None)
    try:
        yield server, logs
    finally:
        server.close()


def same_run(a, b) -> None:
    assert a.t == b.t
    assert np.array_equal(np.asarray(a.xy), np.asarray(b.xy))  # bit for bit
    assert (a.collisions, a.found_wall_at, a.tracking_losses) == \
        (b.collisions, b.found_wall_at, b.tracking_losses)


@pytest.mark.system
def test_lockstep_runs_across_processes_are_deterministic(lockstep_server):
    server, logs = lockstep_server
    spec = EpisodeSpec(0, 5, 40.0)
    first = run_zenoh(spec, server, logs / "a.log", None, None)
    second = run_zenoh(spec, server, logs / "b.log", None, None)
    assert len(first.t) == 400  # one sample per sensor tick, 10 Hz
    same_run(first, second)
    other = run_zenoh(EpisodeSpec(1, 6, 40.0), server, logs / "c.log", None, None)
    assert other.start != first.start  # the seed picks the start


@pytest.mark.system
def test_inproc_equals_zenoh_for_a_seed(lockstep_server):
    server, logs = lockstep_server
    for seed in (3, 11):
        spec = EpisodeSpec(0, seed, 40.0)
        inproc = run_inproc(spec, load_map(DD), load_description(), load_params())
        over_zenoh = run_zenoh(spec, server, logs / f"z{seed}.log", None, None)
        assert inproc.start == over_zenoh.start
        same_run(inproc, over_zenoh)
        assert inproc.found_wall_at is not None


@pytest.mark.system
def test_a_silent_sonar_stops_answering_and_the_robot_carries_on(tmp_path):
    spec = EpisodeSpec(0, 2, 60.0)
    faults = [parse_fault("*:left:silent@5"), parse_fault("*:right:silent@30")]
    world_map = load_map(DD)
    healthy = run_inproc(spec, world_map, load_description(), load_params())
    broken = run_inproc(spec, world_map, load_description(), load_params(), faults)
    assert healthy.t == broken.t
    assert healthy.xy[:40] == broken.xy[:40]  # identical until the first fault
    assert healthy.xy != broken.xy
    assert broken.tracking_losses > healthy.tracking_losses  # blind: it loses the wall
    server = LockstepServer(DD, free_endpoint(), tmp_path / "server.log",
                            ["*:left:silent@5", "*:right:silent@30"], None)
    try:  # the same fault in a lockstep server: the robot is not waited for in vain
        over_zenoh = run_zenoh(spec, server, tmp_path / "robot.log", None, None)
    finally:
        server.close()
    same_run(broken, over_zenoh)
    assert "lockstep_timeout" not in (tmp_path / "server.log").read_text()


@pytest.mark.system
def test_eval_cli_writes_the_contract(tmp_path):
    out, table = tmp_path / "out.json", tmp_path / "out.csv"
    run = wallsim_eval("--map", str(DD), "--episodes", "3", "--duration", "60", "--seed", "4",
                       "--jobs", "2", "--json", str(out), "--csv", str(table), "--quiet")
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert report["map"].endswith("dd.yaml")
    assert [e["seed"] for e in report["episodes"]] == [4, 5, 6]
    for episode in report["episodes"]:
        assert set(episode) >= {"seed", "start", "success", "collisions", "found_wall_at",
                                "wall", "time_in_band", "time_in_limits", "mean_abs_error",
                                "tracking_losses", "laps", "distance_travelled"}
        assert set(episode["start"]) == {"x", "y", "theta"}
        assert episode["success"] is True and episode["collisions"] == 0
    summary = report["summary"]
    assert summary["episodes"] == 3 and summary["success_rate"] == 1.0
    assert summary["collisions"] == 0
    rows = list(csv.DictReader(table.open()))
    assert [int(r["seed"]) for r in rows] == [4, 5, 6] and "time_in_limits" in rows[0]
    assert "success rate 100.0%" in run.stdout


def test_eval_runs_a_robot_that_reads_its_sonars_off_a_laser(tmp_path):
    """common/descriptions/laser_sectors.yaml has no sonar: its laser's two sectors are
    what the paper's controller reads (and the limits follow the laser's range)."""
    out = tmp_path / "laser.json"
    run = wallsim_eval("--map", str(DD), "--description",
                       str(MAPS.parent / "common" / "descriptions" / "laser_sectors.yaml"),
                       "--episodes", "2", "--duration", "60", "--seed", "4", "--json", str(out),
                       "--quiet")
    assert run.returncode == 0, run.stderr
    episodes = json.loads(out.read_text())["episodes"]
    assert all(e["found_wall_at"] is not None and e["collisions"] == 0 for e in episodes)


def test_a_description_with_nothing_to_read_is_refused_in_one_line(tmp_path):
    blind = tmp_path / "blind.yaml"
    blind.write_text("name: blind\nradius: 0.2\nsensors: []\n")
    run = wallsim_eval("--map", str(DD), "--description", str(blind), "--episodes", "1")
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    assert "blind.yaml" in run.stderr and "at least one sonar" in run.stderr


@pytest.mark.system
def test_jobs_do_not_change_the_results(tmp_path):
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    for jobs, out in ((1, one), (2, two)):
        run = wallsim_eval("--map", str(DD), "--episodes", "2", "--duration", "30", "--seed",
                           "8", "--jobs", str(jobs), "--json", str(out), "--quiet")
        assert run.returncode == 0, run.stderr
    assert json.loads(one.read_text())["episodes"] == json.loads(two.read_text())["episodes"]


@pytest.mark.system
def test_plot_is_a_png(tmp_path):
    plot = tmp_path / "plot.png"
    run = wallsim_eval("--map", str(MAPS / "d.yaml"), "--episodes", "2", "--duration", "20",
                       "--plot", str(plot), "--quiet")
    assert run.returncode == 0, run.stderr
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.system
@pytest.mark.parametrize("argv, needle", [
    (("--map", "missing.yaml"), "missing.yaml"),
    (("--map", str(DD), "--episodes", "0"), "--episodes"),
    (("--map", str(DD), "--duration", "-3"), "--duration"),
    (("--map", str(DD), "--x-range", "1", "2"), "--x-range"),
    (("--map", str(DD), "--fault", "left:broken@2"), "--fault"),
    (("--map", str(DD), "--jobs", "0"), "--jobs"),
    (("--map", str(DD), "--transport", "pigeon"), "--transport"),
])
def test_bad_arguments_give_one_line_and_exit_2(argv, needle):
    run = wallsim_eval(*argv, timeout=60)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], lines
    assert "Traceback" not in run.stderr


def test_the_fault_text_is_checked():
    fault = parse_fault("robot3:left:silent@12.5")
    assert (fault.robot, fault.sensor, fault.kind, fault.after) == ("robot3", "left", "silent",
                                                                     12.5)
    assert fault.applies_to("robot3", "left") and not fault.applies_to("robot4", "left")
    assert parse_fault("*:right:silent@0").applies_to("anyone", "right")
    for bad in ("left:silent@2", "*:left:silent@-1", "*:left:silent@soon", "*:left:loud@1"):
        with pytest.raises(Exception, match="--fault"):
            parse_fault(bad)
    assert math.isfinite(fault.after)


# --------------------------------------------------------------------------- beyond the paper

from lab.episodes import run_inproc_robots  # noqa: E402
from lab.eval import sensor_noise, with_sensor_noise  # noqa: E402


def test_robots_share_a_world_and_robot0_is_the_single_robot():
    world_map = load_map(DD)
    spec = EpisodeSpec(0, 4, 30.0, robots=3)
    alone = run_inproc(EpisodeSpec(0, 4, 30.0), world_map, load_description(), load_params())
    robots = run_inproc_robots(spec, world_map, load_description(), load_params())
    assert [r.robot for r in robots] == ["robot0", "robot1", "robot2"]
    assert robots[0].start == alone.start  # robot0's start is the one-robot episode's
    starts = [r.start[:2] for r in robots]
    assert min(math.dist(a, b) for i, a in enumerate(starts) for b in starts[i + 1:]) > 0.4
    assert all(len(r.t) == 300 and len(r.heading) == 300 for r in robots)


def test_sensor_noise_is_parsed_and_applied():
    noise = sensor_noise("noise_std=0.02,dropout_probability=0.1")
    assert noise == {"noise_std": 0.02, "dropout_probability": 0.1}
    noisy = with_sensor_noise(load_description(), noise)
    assert all(s.noise_std == 0.02 and s.dropout_probability == 0.1 for s in noisy.sensors)
    assert sensor_noise("") == {}
    for bad in ("noise=0.1", "dropout_probability=2", "noise_std=-1", "noise_std=x"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected|unknown field"):
            sensor_noise(bad)


@pytest.mark.system
def test_eval_counts_every_robot_and_reports_the_wall_asked_for(tmp_path):
    out = tmp_path / "out.json"
    run = wallsim_eval("--map", str(DD), "--episodes", "2", "--duration", "60", "--seed", "3",
                       "--robots", "2", "--follow", "right", "--params",
                       "robot/params/wall_follower_extended.yaml", "--json", str(out),
                       "--quiet")
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert report["robots"] == 2 and report["follow"] == "right"
    assert [(e["seed"], e["robot"]) for e in report["episodes"]] == [
        (3, "robot0"), (3, "robot1"), (4, "robot0"), (4, "robot1")]
    assert report["summary"]["episodes"] == 4 and report["summary"]["robots_per_episode"] == 2
    for episode in report["episodes"]:
        assert episode["wall_side"] == "right" and episode["as_asked"] is True
        assert episode["wall_kind"] in ("outer", "inner")
    assert report["summary"]["as_asked_rate"] == 1.0
    assert "2 robots an episode" in run.stdout


@pytest.mark.system
def test_the_extended_controller_is_the_same_in_process_and_over_zenoh(tmp_path):
    """Its odometry integrates its own commands, so lockstep keeps runs bit for bit equal."""
    world_map = MAPS / "dd_obstacles.yaml"
    params = load_params("robot/params/wall_follower_extended.yaml")
    description = MAPS.parent / "common" / "descriptions" / "front_sonar.yaml"
    faults = ["*:left:silent@20"]
    server = LockstepServer(world_map, free_endpoint(), tmp_path / "server.log", faults, None)
    try:
        for seed in (2, 9):
            spec = EpisodeSpec(0, seed, 45.0)
            inproc = run_inproc(spec, load_map(world_map), load_description(description), params,
                                [parse_fault(f) for f in faults])
            over_zenoh = run_zenoh(spec, server, tmp_path / f"r{seed}.log", description,
                                   MAPS.parent / "robot" / "params" /
                                   "wall_follower_extended.yaml")
            same_run(inproc, over_zenoh)
    finally:
        server.close()
