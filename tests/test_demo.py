"""``wallsim demo``: the whole job, headless, as a user runs it."""

from __future__ import annotations

import pytest

import json
import subprocess

from support import run_wallsim

pytestmark = pytest.mark.system


def demo(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return run_wallsim("demo", *argv, timeout=timeout)


def test_headless_demo_writes_its_figures(tmp_path):
    out = tmp_path / "out.json"
    run = demo("--headless", "--duration", "60", "--realtime-factor", "5", "--json", str(out),
               "--log-dir", str(tmp_path / "logs"))
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert report["map"].endswith("dd.yaml") and report["duration"] >= 60
    assert [r["id"] for r in report["robots"]] == ["robot0", "robot1"]
    for robot in report["robots"]:
        assert set(robot) == {"id", "collisions", "found_wall_at", "wall", "time_in_limits",
                              "time_in_band", "tracking_losses", "distance_travelled"}
        assert robot["collisions"] == 0
        assert robot["found_wall_at"] is not None and robot["found_wall_at"] < 30
        # eval's measures, from the true trajectory: in [R/8, 7R/8] of the followed wall
        assert robot["wall"] in ("wall0", "wall1")
        assert 0.9 <= robot["time_in_limits"] <= 1.0
        assert robot["time_in_band"] <= robot["time_in_limits"]
        assert robot["distance_travelled"] > 10
    # the summary table names every robot; the processes left their logs
    assert "robot0" in run.stdout and "robot1" in run.stdout and "collisions" in run.stdout
    assert "spawned robot0" in (tmp_path / "logs" / "server.log").read_text()
    assert "deleted robot0" in (tmp_path / "logs" / "server.log").read_text()


def test_bad_demo_arguments_exit_2_with_one_line(tmp_path):
    for argv, needle in ([("--robots", "0"), "--robots"],
                         [("--map", str(tmp_path / "nope.yaml")), "nope.yaml"],
                         [("--duration", "-1"), "--duration"]):
        run = demo(*argv, "--headless")
        assert run.returncode == 2
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0]
