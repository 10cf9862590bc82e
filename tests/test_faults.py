"""Sensor faults and range noise (server/faults.py): the text form, the pure ``corrupt``,
and the engine's readings through its one hook, seeded and deterministic."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from common.errors import WallsimError
from common.maps import WorldMap
from common.messages import Pose, RobotDescription, SensorDescription
from server.engine import World
from server.faults import Fault, corrupt, make_fault, parse_fault

INF = math.inf
NO_NOISE = (0.0, 0.0, 0.0)


def wall_map() -> WorldMap:
    """One straight wall x = 2 in a 10 m box: a sonar at the origin looking +x reads ~1.8."""
    import shapely

    segments = np.array([[2.0, -3.0, 2.0, 3.0]])
    segments.setflags(write=False)
    return WorldMap("wall", (-5.0, -5.0, 5.0, 5.0), segments,
                    shapely.multilinestrings(shapely.linestrings(segments.reshape(-1, 2, 2))),
                    Pose(0.0, 0.0, 0.0), None, "<test>")


def robot(**noise) -> RobotDescription:
    return RobotDescription(radius=0.2, sensors=[
        SensorDescription(name="front", pose=Pose(0.2, 0.0, 0.0), **noise)])


def ranges(world: World, seconds: float) -> list[float | None]:
    """The front sonar's reading at each of its 10 Hz ticks (None: not published)."""
    out = []
    while world.sim_time < seconds - 1e-9:
        result = world.step_to_next_reading()
        readings = result.readings  # arrays (server/engine.py Readings)
        out.append(float(readings.range[0]) if len(readings) else None)
    return out


def world_with(faults=(), seed: int = 3, **noise) -> World:
    world = World(wall_map(), faults=list(faults), cmd_timeout=None)
    world.reset(seed)
    world.spawn("r", robot(**noise), pose=Pose(0.0, 0.0, 0.0))
    return world


# --------------------------------------------------------------------------- the text

def test_fault_texts_with_and_without_an_argument():
    assert parse_fault("*:left:silent@30") == Fault("*", "left", "silent", 30.0)
    assert parse_fault("robot1:right:stuck@5") == Fault("robot1", "right", "stuck", 5.0)
    assert parse_fault("*:left:noisy@10:0.2") == Fault("*", "left", "noisy", 10.0, 0.2)
    assert parse_fault("*:left:dropout@0:0.5").arg == 0.5
    assert parse_fault("*:left:dropout@0:0.5").text == "*:left:dropout@0:0.5"


@pytest.mark.parametrize("text, needle", [
    ("*:left:noisy@10", "needs an argument"), ("*:left:dropout@1:1.5", "probability"),
    ("*:left:silent@1:0.3", "takes no argument"), ("*:left:loud@1", "unknown fault kind"),
    ("*:left:stuck@-1", "non-negative"), ("left:stuck@1", "ROBOT:SENSOR:KIND@T"),
    ("*:left:noisy@1:-0.1", "STD"),
])
def test_a_bad_fault_text_names_what_is_wrong(text, needle):
    with pytest.raises(WallsimError, match="--fault") as info:
        parse_fault(text)
    assert needle in str(info.value)


def test_make_fault_names_its_source():
    with pytest.raises(WallsimError) as info:
        make_fault("r", "left", "dropout", 0.0, None, source="P/robots/r/faults")
    assert info.value.source == "P/robots/r/faults"


# --------------------------------------------------------------------------- corrupt

def test_corrupt_without_noise_or_fault_only_classifies():
    assert corrupt(1.5, True, None, None, INF, NO_NOISE, 0.3, 3.0, None) == (1.5, True)
    assert corrupt(3.5, True, None, None, INF, NO_NOISE, 0.3, 3.0, None) == (INF, True)
    assert corrupt(0.1, True, None, None, INF, NO_NOISE, 0.3, 3.0, None) == (-INF, True)


def test_corrupt_faults():
    rng = np.random.default_rng(1)
    assert corrupt(1.5, True, "silent", None, INF, NO_NOISE, 0.3, 3.0, rng) == (1.5, False)
    assert corrupt(1.5, True, "stuck", None, 2.2, NO_NOISE, 0.3, 3.0, rng) == (2.2, True)
    noisy = [corrupt(1.5, True, "noisy", 0.1, INF, NO_NOISE, 0.3, 3.0, rng)[0]
             for _ in range(2000)]
    assert np.std(noisy) == pytest.approx(0.1, rel=0.1) and np.mean(noisy) == pytest.approx(
        1.5, abs=0.02)
    assert corrupt(INF, True, "noisy", 0.1, INF, NO_NOISE, 0.3, 3.0, rng) == (INF, True)
    kept = [corrupt(1.5, True, "dropout", 0.3, INF, NO_NOISE, 0.3, 3.0, rng)[1]
            for _ in range(4000)]
    assert np.mean(kept) == pytest.approx(0.7, abs=0.03)


def test_corrupt_range_noise():
    rng = np.random.default_rng(2)
    far = [corrupt(2.0, True, None, None, INF, (0.05, 0, 0), 0.3, 3.0, rng)[0]
           for _ in range(2000)]
    near = [corrupt(1.0, True, None, None, INF, (0.05, 0, 0), 0.3, 3.0, rng)[0]
            for _ in range(2000)]
    assert np.std(far) == pytest.approx(2 * np.std(near), rel=0.15)  # proportional
    assert corrupt(1.0, True, None, None, INF, (0, 1.0, 0), 0.3, 3.0, rng) == (INF, True)
    outliers = [corrupt(1.0, True, None, None, INF, (0, 0, 1.0), 0.3, 3.0, rng)[0]
                for _ in range(500)]
    assert 0.3 <= min(outliers) and max(outliers) <= 3.0 and np.std(outliers) > 0.5


# --------------------------------------------------------------------------- in the engine

def never(*_args):
    raise AssertionError("the fault hook ran")


def test_a_world_without_faults_or_noise_skips_the_hook(monkeypatch):
    world = world_with()
    assert not world.reading_faults.active
    monkeypatch.setattr(world, "_corrupt", never)
    values = ranges(world, 2.0)
    assert len(set(values)) == 1 and values[0] == pytest.approx(1.8, abs=1e-3)
    # a command-line silent fault is the kernel's: the hook still never runs
    silent = world_with([parse_fault("*:front:silent@1")])
    monkeypatch.setattr(silent, "_corrupt", never)
    assert set(ranges(silent, 3.0)[10:]) == {None}
    # noise_std alone is the engine's own noise: no hook either
    noisy = world_with(noise_std=0.01)
    monkeypatch.setattr(noisy, "_corrupt", never)
    assert len(set(ranges(noisy, 2.0))) > 1


def test_only_the_faulty_robots_readings_go_through_the_hook(monkeypatch):
    world = world_with([parse_fault("r:front:noisy@0:0.05")])
    world.spawn("other", robot(), pose=Pose(0.0, 2.0, 0.0))
    seen = []
    apply = world.reading_faults.apply
    monkeypatch.setattr(world.reading_faults, "apply",
                        lambda robot_id, *rest: seen.append(robot_id) or apply(robot_id, *rest))
    while world.sim_time < 1.0:
        world.step_to_next_reading()
    assert seen and set(seen) == {"r"}
    world.set_faults("other", [make_fault("other", "front", "stuck", 0.0)])
    world.remove("other")  # run-time faults go with the body
    world.spawn("other", robot(), pose=Pose(0.0, 2.0, 0.0))
    assert world.reading_faults.of("other") == []


def test_stuck_repeats_the_value_read_at_t_while_the_robot_moves():
    world = world_with([parse_fault("*:front:stuck@1")])
    world.command("r", 0.3, 0.0)
    values = ranges(world, 3.0)  # readings at 0.02, 0.12, ...: the 11th is the first at T
    before, after = values[:10], values[10:]
    assert len(set(before)) == len(before)  # closing in: every reading differs
    assert len(set(after)) == 1 and after[0] < before[-1]


def test_dropout_loses_readings_and_silent_all_of_them():
    values = ranges(world_with([parse_fault("*:front:dropout@0:0.5")]), 60.0)
    lost = sum(v is None for v in values) / len(values)
    assert 0.4 < lost < 0.6
    silent = ranges(world_with([parse_fault("*:front:silent@1")]), 3.0)
    assert None not in silent[:10] and set(silent[10:]) == {None}


def test_faults_and_noise_are_seeded():
    faults = [parse_fault("*:front:noisy@0:0.05"), parse_fault("*:front:dropout@2:0.2")]
    a = ranges(world_with(faults, seed=7), 10.0)
    b = ranges(world_with(faults, seed=7), 10.0)
    c = ranges(world_with(faults, seed=8), 10.0)
    assert a == b and a != c


def test_the_descriptions_range_noise_is_applied():
    values = ranges(world_with(noise_proportional=0.05, dropout_probability=0.2), 60.0)
    assert 0.1 < sum(v == INF for v in values) / len(values) < 0.3
    finite = [v for v in values if v is not None and math.isfinite(v)]
    assert np.std(finite) == pytest.approx(0.05 * 1.8, rel=0.2)


def test_faults_set_and_cleared_at_run_time():
    world = world_with()
    assert ranges(world, 1.0)[-1] == pytest.approx(1.8, abs=1e-3)
    world.set_faults("r", [make_fault("r", "front", "silent", 0.0)])
    assert world.reading_faults.of("r")[0].kind == "silent"
    assert ranges(world, 2.0)[-5:] == [None] * 5
    world.set_faults("r", [])
    assert world.reading_faults.of("r") == []
    assert ranges(world, 3.0)[-1] == pytest.approx(1.8, abs=1e-3)
    with pytest.raises(Exception, match="unknown robot"):
        world.set_faults("nobody", [])


def test_noise_fields_are_bounded_in_descriptions():
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"name": "s", "pose": {"x": 0, "y": 0}, "dropout_probability": 1.5},
                        SensorDescription)
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"name": "s", "pose": {"x": 0, "y": 0}, "noise_proportional": -0.1},
                        SensorDescription)


def test_the_faults_in_force_are_those_started_one_a_sensor():
    """What the server's status reports (and the viewer marks): per robot, per sensor, the
    fault that started last, once its time has come; robots without one are left out."""
    world = World(wall_map(), faults=[parse_fault("*:front:silent@1"),
                                      parse_fault("r:front:noisy@0.5:0.1"),
                                      parse_fault("*:back:stuck@0")], cmd_timeout=None)
    world.reset(1)
    world.spawn("r", robot(), pose=Pose(0.0, 0.0, 0.0))
    world.spawn("q", robot(), pose=Pose(0.0, 2.0, 0.0))
    assert world.faults_in_force() == {}  # "back" is no sensor of theirs; the rest later
    ranges(world, 0.6)
    assert [f.kind for f in world.faults_in_force()["r"]] == ["noisy"]
    assert "q" not in world.faults_in_force()
    ranges(world, 1.2)
    assert {rid: [f.kind for f in found] for rid, found in world.faults_in_force().items()} \
        == {"r": ["silent"], "q": ["silent"]}  # the one that started last
    world.set_faults("q", [make_fault("q", "front", "dropout", 0.0, 0.5)])
    assert [f.kind for f in world.faults_in_force()["q"]] == ["silent"]  # @1 started later
    world.set_faults("q", [make_fault("q", "front", "dropout", 1.1, 0.5)])
    assert [(f.kind, f.arg) for f in world.faults_in_force()["q"]] == [("dropout", 0.5)]
