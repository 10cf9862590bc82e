"""The layers beyond the paper (robot/beyond.py, robot/senses.py), one by one, on readings
made by hand. Pure Python, simulated times only. Each layer is off in the paper's defaults
and switched on by its own parameter."""

from __future__ import annotations

import math

import msgspec
import pytest

from common.description import load_description
from robot.beyond import (
    ALL_LAYERS,
    Approach,
    Avoid,
    ChooseSide,
    Corner,
    Cross,
    Failover,
    GiveWay,
    Leave,
    LookRound,
    Meet,
)
from robot.controller import (
    LAYERS,
    Command,
    ControllerParams,
    Mode,
    OutOfRange,
    Sonar,
    WallFollower,
    load_params,
    sonars_of,
    with_follow,
)
from robot.senses import SILENT, STUCK, SonarMonitor

INF = math.inf
EXTENDED = load_params("robot/params/wall_follower_extended.yaml")
P = ControllerParams()
LEFT = Sonar("left", +1, 3.0, 0.7854)
RIGHT = Sonar("right", -1, 3.0, -0.7854)
FRONT = Sonar("front", +1, 3.0, 0.0)
DT = 0.1


def on(**switches) -> ControllerParams:
    return msgspec.structs.replace(P, **switches)


def run(wf: WallFollower, readings, start: float = 0.0, steps: int = 1, dt: float = DT):
    """Step ``steps`` times with the same readings; the last command."""
    command = None
    for i in range(steps):
        command = wf.step(start + i * dt, readings)
    return command


def following(tracked: str, params: ControllerParams, reading: float = 1.0,
              sonars=(LEFT, RIGHT, FRONT)) -> WallFollower:
    wf = WallFollower(list(sonars), params)
    other = "right" if tracked == "left" else "left"
    wf.step(0.0, {tracked: reading, other: INF, "front": INF})
    assert wf.state.mode is Mode.FOLLOWING and wf.state.tracked == tracked
    return wf


# --------------------------------------------------------------------------- switches

def test_the_papers_defaults_run_the_papers_layers_only():
    wf = WallFollower([LEFT, RIGHT], P)
    assert [type(layer) for layer in wf.layers] == list(LAYERS)
    assert wf.monitor is None and not wf.extended


@pytest.mark.parametrize("switch, added", [
    ({"avoid": True}, [Avoid]), ({"check_sensors": True}, [Failover]),
    ({"follow": "outer"}, [Leave, Cross]), ({"follow": "inner"}, [Leave, Cross]),
    ({"follow": "left"}, [ChooseSide]), ({"follow": "right"}, [ChooseSide]),
    ({"corner": True}, [Corner]), ({"approach": True}, [Approach]),
    ({"give_way": True}, [GiveWay]), ({"meet": True}, [Meet]),
    ({"look_round": True}, [LookRound]),
])
def test_each_layer_is_switched_on_by_its_own_parameter(switch, added):
    layers = [type(x) for x in WallFollower([LEFT, RIGHT], on(**switch)).layers]
    assert [x for x in layers if x not in LAYERS] == added
    assert layers == [x for x in ALL_LAYERS if x in layers]  # in the stack's order


def test_the_extended_file_switches_every_layer_on_and_each_can_go_off(tmp_path):
    layers = [type(x) for x in WallFollower([LEFT, RIGHT], EXTENDED).layers]
    text = open("robot/params/wall_follower_extended.yaml").read()
    # follow: any in the file, so no ChooseSide (--follow left|right brings it); Leave and
    # Cross hold the first wall's kind (hold_wall)
    assert set(ALL_LAYERS) - set(layers) == {ChooseSide}
    path = tmp_path / "hold_wall.yaml"
    path.write_text(text.replace("\nhold_wall: true", "\nhold_wall: false"))
    without = [type(x) for x in WallFollower([LEFT, RIGHT], load_params(path)).layers]
    assert set(ALL_LAYERS) - set(without) == {Leave, Cross, ChooseSide}
    assert Leave in [type(x) for x in WallFollower([LEFT], with_follow(EXTENDED, "inner")).layers]
    for switch, layer in (("avoid", Avoid), ("check_sensors", Failover), ("corner", Corner),
                          ("approach", Approach), ("give_way", GiveWay), ("meet", Meet),
                          ("look_round", LookRound)):
        path = tmp_path / f"{switch}.yaml"
        path.write_text(text.replace(f"\n{switch}: true", f"\n{switch}: false"))
        without = [type(x) for x in WallFollower([LEFT, RIGHT], load_params(path)).layers]
        assert layer not in without and len(without) == len(layers) - 1


def test_front_sonars_are_told_apart_by_their_mount():
    sonars = {s.name: s for s in sonars_of(load_description(
        "common/descriptions/front_sonar.yaml"))}
    assert sonars["front"].front and not sonars["left"].front and not sonars["right"].front
    assert not Sonar("left", +1, 3.0).front  # no mount angle: a side sonar, as the paper's


# --------------------------------------------------------------------------- avoid

def test_avoid_turns_away_from_the_wall_and_slows_down_for_what_is_ahead():
    wf = following("left", on(avoid=True))
    command = run(wf, {"left": 1.0, "right": INF, "front": 0.7}, start=0.1)
    assert wf.state.behaviour == "avoid"
    assert command.angular == -P.angular  # the wall is on the left: turn right
    assert 0 < command.linear < P.low_linear
    command = run(wf, {"left": 1.0, "right": INF, "front": 2.0}, start=0.2)
    assert wf.state.behaviour == "band"  # the way is clear: the paper's layers again


def test_avoid_keeps_the_way_it_turns_and_never_into_a_side_too_close():
    wf = following("right", on(avoid=True))
    # the wall is on the right, so away is left; but the left sonar reads too close
    command = run(wf, {"right": 1.0, "left": 0.3, "front": 0.6}, start=0.1)
    assert command.angular == -P.angular and command.linear == 0.0
    command = run(wf, {"right": 1.0, "left": INF, "front": 0.6}, start=0.2)
    assert command.angular == -P.angular  # still the same way


def test_avoid_creeps_out_when_squeezed_with_the_way_ahead_clear():
    wf = following("left", on(avoid=True, guard=True), reading=0.5)
    command = run(wf, {"left": -INF, "right": -INF, "front": INF}, start=0.1)
    assert wf.state.behaviour == "avoid"
    assert command == Command(P.search_start_linear, 0.0)


def test_avoid_turns_on_the_spot_before_finding_a_wall_too_close():
    wf = WallFollower([LEFT, RIGHT, FRONT], on(avoid=True))
    command = wf.step(0.0, {"left": -INF, "right": INF, "front": INF})
    assert wf.state.mode is Mode.SEARCHING and wf.state.behaviour == "avoid"
    assert command == Command(0.0, -P.angular)  # away from the left, without driving on
    wf.step(0.1, {"left": 0.5, "right": INF, "front": INF})
    assert wf.state.tracked == "left"


def test_a_blocked_robot_backs_off():
    monitor = SonarMonitor(["left", "right", "front"], dead_after=1.0, stuck_turn=0.5,
                           median=False)
    frozen = {"left": 0.8, "right": 1.6, "front": INF}
    for i in range(10):  # told to drive 0.4 m, but nothing it sees moves
        monitor.update(i * DT, 0.0, frozen, odometer=0.04 * i)
    assert monitor.blocked and monitor.healthy("left") and monitor.healthy("right")
    wf = following("left", on(avoid=True, check_sensors=True))
    for i in range(12):
        command = wf.step(0.1 + i * DT, frozen)
    assert wf.state.behaviour == "avoid" and command == Command(-P.search_start_linear, 0.0)


def test_avoid_never_tracks_a_sonar_that_looks_ahead():
    wf = WallFollower([LEFT, RIGHT, FRONT], on(avoid=True))
    wf.step(0.0, {"left": INF, "right": INF, "front": 1.5})
    assert wf.state.mode is Mode.SEARCHING
    wf.step(0.1, {"left": 2.0, "right": INF, "front": 1.5})
    assert wf.state.tracked == "left"


# --------------------------------------------------------------------------- senses

def test_a_sonar_without_readings_for_dead_after_is_silent_and_comes_back():
    monitor = SonarMonitor(["left", "right"], dead_after=1.0, stuck_turn=0.5, median=False)
    monitor.update(0.0, 0.0, {"left": 1.0, "right": 2.0})
    for t in (0.1, 0.5, 0.9):
        monitor.update(t, 0.0, {"left": None, "right": 2.0 + t})
        assert monitor.healthy("left")
    monitor.update(1.1, 0.0, {"left": None, "right": 2.5})
    assert monitor.dead("left") == SILENT and monitor.healthy("right")
    assert monitor.view({"left": 1.0, "right": 2.5})["left"] is None
    monitor.update(1.2, 0.0, {"left": 1.3, "right": 2.5})
    assert monitor.healthy("left")


def test_a_sonar_is_stuck_when_its_value_survives_a_turn_not_a_straight_drive():
    monitor = SonarMonitor(["left"], dead_after=1.0, stuck_turn=0.5, median=False)
    for i in range(100):  # driving straight beside a straight wall: the same value
        monitor.update(i * DT, 0.0, {"left": 1.25})
    assert monitor.healthy("left")
    monitor.update(10.1, 0.4, {"left": 1.25})
    assert monitor.healthy("left")
    monitor.update(10.2, 0.6, {"left": 1.25})
    assert monitor.dead("left") == STUCK
    monitor.update(10.3, 0.7, {"left": 1.26})
    assert monitor.healthy("left")
    for value in (INF, INF):  # +inf stays +inf in open space: never "stuck"
        monitor.update(11.0, 5.0, {"left": value})
    assert monitor.healthy("left")


def test_the_median_removes_a_lost_echo_and_an_outlier():
    monitor = SonarMonitor(["left"], dead_after=INF, stuck_turn=INF, median=True)
    seen = []
    for t, value in enumerate([1.0, 1.02, INF, 1.04, 0.31, 1.06]):
        monitor.update(t * DT, 0.0, {"left": value})
        seen.append(monitor.view({"left": value})["left"])
    assert seen[2] == 1.02 and seen[4] == 1.04 and all(v < 2 for v in seen[1:])


# --------------------------------------------------------------------------- failover

def test_failover_turns_round_towards_the_dead_side_and_follows_with_the_other():
    params = on(check_sensors=True, dead_after=0.5)
    wf = following("left", params, sonars=(LEFT, RIGHT))
    t = 0.1
    while wf.state.behaviour != "failover":
        wf.step(t, {"left": None, "right": INF})
        t += DT
        assert t < 2
    assert wf.state.angular == P.angular  # towards the dead (left) side
    # the right sonar sees the wall (its echo moving as the robot turns) but is taken
    # only after half a turn: the robot then has the wall on its right
    wf.step(t, {"left": None, "right": 1.2})
    assert wf.state.tracked == "left" and wf.state.behaviour == "failover"
    for i in range(int(math.pi / (P.angular * DT)) + 2):
        t += DT
        wf.step(t, {"left": None, "right": 1.2 + 0.001 * i})
    assert wf.state.tracked == "right" and wf.state.mode is Mode.FOLLOWING
    assert abs(wf.state.heading) > math.pi - 0.3


def test_failover_takes_the_other_sonar_at_once_when_it_has_a_wall():
    wf = following("left", on(check_sensors=True, dead_after=0.5), sonars=(LEFT, RIGHT))
    for i in range(1, 8):
        wf.step(i * DT, {"left": None, "right": 1.4})
    assert wf.state.tracked == "right"


# --------------------------------------------------------------------------- follow

def test_follow_right_tracks_only_right_and_turns_a_left_wall_round():
    wf = WallFollower([LEFT, RIGHT], with_follow(P, "right"))
    command = wf.step(0.0, {"left": 1.5, "right": INF})
    assert wf.state.mode is Mode.SEARCHING and wf.state.behaviour == "choose_side"
    assert command == Command(0.0, P.angular)  # on the spot, towards the left wall
    wf.step(0.1, {"left": 1.5, "right": 1.9})
    assert wf.state.tracked == "right"


def test_follow_outer_leaves_a_wall_it_goes_round():
    params = with_follow(P, "outer")
    wf = WallFollower([LEFT, RIGHT], params)
    wf.step(0.0, {"left": 2.0, "right": INF})  # far (d): turning towards the left wall
    t = 0.0
    while wf.state.mode is Mode.FOLLOWING:
        t += DT
        wf.step(t, {"left": 2.0, "right": INF})
        assert t < 100
    # turned classify_turn towards it: an inner wall, left
    assert wf.state.behaviour == "leave" and wf.state.wall_kind == "inner"
    assert wf.state.turned >= params.classify_turn
    assert wf.state.task == "leave_turn"


def test_follow_inner_keeps_a_wall_it_goes_round():
    wf = WallFollower([LEFT, RIGHT], with_follow(P, "inner"))
    for i in range(600):
        wf.step(i * DT, {"left": 2.0, "right": INF})
    assert wf.state.mode is Mode.FOLLOWING and wf.state.wall_kind == "inner"


# --------------------------------------------------------------------------- corner, approach

def test_corner_swings_tight_after_the_wall_was_near_then_the_paper_again():
    params = on(corner=True)
    wf = following("left", params)
    command = wf.step(0.1, {"left": INF, "right": INF})
    assert wf.state.behaviour == "corner"
    assert command == Command(params.corner_linear, params.corner_angular_tight)
    later = 0.1 + params.corner_window + 0.5
    wf.step(later, {"left": INF, "right": INF})
    assert wf.state.behaviour in ("out_of_range", "lost")


def test_corner_goes_straight_on_first_when_lost_from_too_close():
    """Lost from too close (it turned away on the spot from something beside it, often
    another robot), ``corner_clear`` s straight on before the swing comes back to it."""
    for clear, first in ((0.0, 0.5), (1.0, 0.0)):
        wf = following("left", on(corner=True, corner_clear=clear))
        run(wf, {"left": 0.3 - 1e-3, "right": INF, "front": INF}, 0.1, steps=3)  # too close
        assert wf.state.behaviour == "too_close"
        command = run(wf, {"left": INF, "right": INF, "front": INF}, 0.4)
        assert wf.state.behaviour == "corner" and command.angular == first
        command = run(wf, {"left": INF, "right": INF, "front": INF}, 0.5, steps=12)
        assert command == Command(P.corner_linear, P.corner_angular_tight)  # then the swing


def test_approach_drives_to_a_wall_seen_at_range():
    params = on(approach=True)
    wf = WallFollower([LEFT, RIGHT], params)
    command = wf.step(0.0, {"left": 2.8, "right": INF})  # found, too far (e)
    command = wf.step(0.1, {"left": 2.8, "right": INF})
    assert wf.state.behaviour == "approach"
    assert command == Command(P.fast_linear, P.far_angular)  # not (e)'s stop and turn
    command = wf.step(0.2, {"left": INF, "right": INF})  # lost at range: straight on
    assert command == Command(P.fast_linear, 0.0)
    paper = WallFollower([LEFT, RIGHT], P)
    paper.step(0.0, {"left": 2.8, "right": INF})
    assert paper.step(0.1, {"left": 2.8, "right": INF}) == Command(0.0, P.angular)


# --------------------------------------------------------------------------- give way

def test_give_way_stops_for_something_moving_on_the_right_then_goes_on():
    params = on(give_way=True)
    wf = following("left", params)
    t, reading = 0.1, 0.8
    for _ in range(10):  # something closing in on the right: wait
        command = wf.step(t, {"left": 1.0, "right": reading})
        assert command == Command(0.0, 0.0) and wf.state.behaviour == "give_way"
        t, reading = t + DT, reading - 0.03
    for _ in range(12):  # it stopped there: a wall, not a robot; go on after a second
        command = wf.step(t, {"left": 1.0, "right": reading})
        t += DT
    assert wf.state.behaviour == "band"
    command = wf.step(t, {"left": 1.0, "right": reading})
    assert wf.state.behaviour == "band"  # and not again for the same thing


def test_give_way_ignores_the_left_and_the_tracked_sonar():
    wf = following("right", on(give_way=True))
    wf.step(0.1, {"right": 0.8, "left": 0.5})
    assert wf.state.behaviour != "give_way"


def test_the_paper_layer_f_is_unchanged_below_the_beyond_layers():
    wf = following("left", P, sonars=(LEFT, RIGHT))
    assert wf.step(0.1, {"left": INF, "right": INF}) == Command(P.fast_linear,
                                                               P.corner_angular)
    assert wf.state.behaviour == OutOfRange.name


def test_wallsim_robot_runs_the_layers_in_every_fleet_member(monkeypatch):
    """``wallsim robot --count 3 --params ...extended --follow left``: each member's pilot
    runs the extended stack with the side asked for (robot/node.py -> robot/fleet.py)."""
    import contextlib

    import lab.cli as cli
    import robot.fleet
    import robot.node
    from common.session import Stopped

    fleets = []

    def spawn_all(fleet, _stop):
        fleets.append(fleet)
        raise Stopped()

    monkeypatch.setattr(robot.node, "open_session",
                        lambda *a, **k: contextlib.nullcontext(object()))
    monkeypatch.setattr(robot.fleet.Fleet, "spawn_all", spawn_all)
    monkeypatch.setattr(robot.fleet.Fleet, "shutdown", lambda fleet: None)
    assert cli.main(["robot", "--count", "3", "--id-prefix", "r", "--params",
                     "robot/params/wall_follower_extended.yaml", "--follow", "left"]) == 0
    (fleet,) = fleets
    assert len(fleet.members) == 3
    for member in fleet.members:
        controller = member.pilot.controller
        names = {layer.name for layer in controller.layers}
        assert controller.params.follow == "left"
        assert {"choose_side", "avoid", "failover", "give_way"} <= names
        assert controller.trackable == ("left",)


def _open_box():
    import numpy as np
    import shapely

    from common.maps import WorldMap
    from common.messages import Pose

    segments = np.array([[-9.0, -9.0, 9.0, -9.0], [9.0, -9.0, 9.0, 9.0],
                         [9.0, 9.0, -9.0, 9.0], [-9.0, 9.0, -9.0, -9.0]])
    segments.setflags(write=False)
    return WorldMap("box", (-10.0, -10.0, 10.0, 10.0), segments,
                    shapely.multilinestrings(shapely.linestrings(segments.reshape(-1, 2, 2))),
                    Pose(0.0, 0.0, 0.0), None, "<test>")


@pytest.mark.parametrize("interact", [True, False])
def test_give_way_stops_for_a_robot_the_engine_shows_on_the_right(interact):
    """In the engine (robots seen by sonar rays, main's default), a robot crossing ahead on
    the right makes the extended robot stop; ghost robots (--ghost-robots) do not."""
    from common.messages import Pose
    from robot.pilot import Pilot
    from server.engine import World

    description = load_description()
    world = World(_open_box(), cmd_timeout=None, robots_interact=interact)
    world.spawn("me", description, pose=Pose(0.0, 0.0, 0.0))
    world.spawn("other", description, pose=Pose(0.7, -0.7, math.pi / 2))
    world.command("other", 0.1, 0.0)  # it moves: give_way waits for it
    # look_round off: with ghost robots nothing is near at the start, and it would turn
    # round on the spot first rather than drive on
    pilot = Pilot(description, msgspec.structs.replace(EXTENDED, look_round=False))
    commands = []
    while world.sim_time < 0.5:
        readings = world.step_to_next_reading().readings
        mine = readings.robot == world.row("me")
        names = [world.sensor_name(s) for s in readings.sensor[mine].tolist()]
        command = pilot.step(world.sim_time, zip(names, readings.stamp[mine].tolist(),
                                                 readings.range[mine].tolist()))
        world.command("me", command.linear, command.angular)
        commands.append((pilot.state.behaviour, command.linear))
    if interact:
        assert commands[-1] == ("give_way", 0.0)
    else:
        assert all(behaviour != "give_way" for behaviour, _ in commands)
        assert commands[-1][1] > 0  # searching: it drives on


# --------------------------------------------------------------------------- meet

def _closing(wf: WallFollower, tracked: str, start: float, fall: float, steps: int = 8):
    """Following at 1.0 m; the front range falls by ``fall`` m a tick from 1.4 m."""
    other = "right" if tracked == "left" else "left"
    command = None
    for i in range(steps):
        command = wf.step(start + i * DT, {tracked: 1.0, other: INF,
                                           "front": 1.4 - fall * i})
    return command


def test_meet_waits_by_a_wall_on_the_right_for_a_robot_coming_head_on():
    wf = following("right", on(meet=True, avoid=True))
    run(wf, {"right": 1.0, "left": INF, "front": INF}, 0.1, steps=10)  # band: 0.4 m/s
    # the front range falls 0.08 m a tick (0.8 m/s) at 0.4 m/s: something comes
    assert _closing(wf, "right", 1.1, 0.08) == Command(0.0, 0.0)
    assert wf.state.behaviour == "meet"
    # the way clears: on again
    assert run(wf, {"right": 1.0, "left": INF, "front": INF}, 2.0).linear > 0
    # what is still there is waited for yield_for at most, then it is avoid's
    wf = following("right", on(meet=True, avoid=True))
    run(wf, {"right": 1.0, "left": INF, "front": INF}, 0.1, steps=10)
    _closing(wf, "right", 1.1, 0.08)
    ticks = int(P.yield_for / DT)
    behaviours = [(wf.step(2.0 + i * DT, {"right": 1.0, "left": INF,
                                          "front": 0.9 + 0.05 * (i % 2)}),
                   wf.state.behaviour)[1] for i in range(ticks + 5)]
    assert behaviours[ticks - 10] == "meet" and behaviours[-1] == "avoid"


def test_meet_leaves_a_wall_or_a_robot_on_the_left_to_avoid():
    still = following("right", on(meet=True, avoid=True))
    run(still, {"right": 1.0, "left": INF, "front": INF}, 0.1, steps=10)
    _closing(still, "right", 1.1, 0.04, steps=12)  # 0.4 m/s at 0.4 m/s: a wall, not a robot
    assert still.state.behaviour == "avoid"
    left = following("left", on(meet=True, avoid=True))
    run(left, {"left": 1.0, "right": INF, "front": INF}, 0.1, steps=10)
    command = _closing(left, "left", 1.1, 0.08)  # the wall on its left: it turns right
    assert left.state.behaviour == "avoid" and command.angular < 0


def _head_on(params: ControllerParams, gap: float = 4.0, until: float = 30.0):
    """Two robots with front sonars on the same wall (y = -9), head-on: "east" has it on
    its right, "west" on its left. Robot-robot collisions, and the final x of each."""
    from common.messages import Pose
    from robot.pilot import Pilot
    from server.engine import World

    description = load_description("common/descriptions/front_sonar.yaml")
    world = World(_open_box(), cmd_timeout=None)
    world.spawn("east", description, pose=Pose(-gap / 2, -8.2, 0.0))
    world.spawn("west", description, pose=Pose(gap / 2, -8.2, math.pi))
    pilots = {name: Pilot(description, params) for name in ("east", "west")}
    hits = 0
    while world.sim_time < until:
        result = world.step_to_next_reading()
        hits += sum(event.hit != "wall" for event in result.collisions)
        readings = result.readings
        for name, pilot in pilots.items():
            mine = readings.robot == world.row(name)
            names = [world.sensor_name(s) for s in readings.sensor[mine].tolist()]
            command = pilot.step(world.sim_time, zip(names, readings.stamp[mine].tolist(),
                                                     readings.range[mine].tolist()))
            world.command(name, command.linear, command.angular)
    poses = world.poses()
    return hits, float(poses[world.row("east")][0]), float(poses[world.row("west")][0])


@pytest.mark.parametrize("gap", [3.0, 6.0])
def test_two_robots_head_on_on_one_wall_pass_with_meet_and_bump_without(gap):
    hits, east, west = _head_on(EXTENDED, gap)
    assert hits == 0 and east > gap and west < -gap  # passed each other, went on
    hits, _, _ = _head_on(msgspec.structs.replace(EXTENDED, meet=False), gap)
    assert hits > 0


# --------------------------------------------------------------------------- hold_wall

def _held_inner(params: ControllerParams) -> tuple[WallFollower, float]:
    """Round a wall on the left (far (d): turning towards it), until ``hold_wall`` holds it
    as inner; the time of the last step."""
    wf = WallFollower([LEFT, RIGHT], params)
    t = 0.0
    wf.step(t, {"left": 2.0, "right": INF})
    while wf.state.held_kind is None and t < 100:
        t += DT
        wf.step(t, {"left": 2.0, "right": INF})
    return wf, t


def _middle(wf: WallFollower) -> tuple[float, float]:
    sx, sy, total = wf.state.held_sum
    return sx / total, sy / total


def test_hold_wall_classifies_the_first_wall_only_with_follow_any():
    wf, _ = _held_inner(on(hold_wall=True))
    assert wf.state.held_kind == "inner" and abs(wf.state.turned) >= P.classify_turn
    assert Leave in [type(x) for x in wf.layers] and Cross in [type(x) for x in wf.layers]
    wf, _ = _held_inner(P)
    assert wf.state.held_kind is None  # off by default: the paper's layers only
    assert Leave not in [type(x) for x in WallFollower([LEFT], with_follow(
        on(hold_wall=True), "left")).layers]


def test_hold_wall_leaves_the_other_kind_after_turning_round():
    """Held inner (going round it counter-clockwise, wall on the left), the robot turns round
    on the spot (too close) and follows on: the left sonar's wall now goes round the middle
    clockwise, an outer wall. Past ``hold_judge`` m it leaves it, towards the middle."""
    for hold in (True, False):
        wf, t = _held_inner(on(hold_wall=True))
        if not hold:  # the same state, without the layer
            wf.layers = [layer for layer in wf.layers if not isinstance(layer, (Leave, Cross))]
        start = wf.state.heading
        while abs(wf.state.heading - start) < math.pi:  # turn round away from the wall
            t += DT
            wf.step(t, {"left": 0.3, "right": INF})
            assert wf.state.behaviour == "too_close"
        odometer, behaviours = wf.state.odometer, set()
        while wf.state.odometer - odometer < 2 * P.hold_judge:
            t += DT
            wf.step(t, {"left": 1.0, "right": INF})  # band: straight on
            behaviours.add(wf.state.behaviour)
            if wf.state.behaviour == "leave":
                break
        if not hold:
            assert behaviours == {"band"} and wf.state.mode is Mode.FOLLOWING
            continue
        assert wf.state.behaviour == "leave" and wf.state.mode is Mode.SEARCHING
        assert wf.state.task == "leave_turn"
        assert P.hold_judge <= wf.state.odometer - odometer < P.hold_judge + 0.1
        mx, my = _middle(wf)
        towards = math.atan2(my - wf.state.y, mx - wf.state.x)
        assert math.cos(wf.state.task_target - towards) > 0.99  # towards the middle


def test_hold_wall_keeps_the_kind_held_while_it_goes_round_it():
    wf, t = _held_inner(on(hold_wall=True))
    for i in range(600):  # whole laps more: always inner
        wf.step(t + (i + 1) * DT, {"left": 2.0, "right": INF})
        assert wf.state.behaviour == "far"
    assert wf.state.wrong_from is None


def test_hold_wall_leaves_what_was_lost_from_too_close():
    """Too close, then nothing at all within ``corner_clear`` s: something small beside the
    robot (another robot), not its wall: back to the kind held at once (held inner: towards
    the middle). Without ``corner_clear``, the paper's layers carry on."""
    for clear in (1.0, 0.0):
        wf, t = _held_inner(on(hold_wall=True, corner_clear=clear))
        run(wf, {"left": 0.3, "right": INF}, t + DT, steps=3)
        assert wf.state.behaviour == "too_close"
        run(wf, {"left": INF, "right": INF}, t + 4 * DT)
        if not clear:
            assert wf.state.behaviour == "out_of_range" and wf.state.mode is Mode.FOLLOWING
            continue
        assert wf.state.behaviour == "leave" and wf.state.task == "leave_turn"
        mx, my = _middle(wf)
        towards = math.atan2(my - wf.state.y, mx - wf.state.x)
        assert math.cos(wf.state.task_target - towards) > 0.99


def test_hold_judge_is_checked(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("hold_wall: true\nhold_judge: -1\n")
    with pytest.raises(Exception, match="hold_judge"):
        load_params(path)


# --------------------------------------------------------------------------- look_round

def test_look_round_turns_once_for_a_wall_nearer_than_one_seen_at_range():
    """At the start only a wall at range (left, beyond maxLimit): the paper's robot takes
    it; with ``look_round`` the robot turns on the spot, away from it, and takes the first
    wall within maxLimit that comes round (here on the right)."""
    paper = WallFollower([LEFT, RIGHT, FRONT], on(avoid=True))
    paper.step(0.0, {"left": 2.8, "right": INF, "front": INF})
    assert paper.state.tracked == "left"
    wf = WallFollower([LEFT, RIGHT, FRONT], on(avoid=True, look_round=True))
    command = run(wf, {"left": 2.8, "right": INF, "front": INF}, steps=20)
    assert wf.state.mode is Mode.SEARCHING and wf.state.behaviour == "look_round"
    assert command == Command(0.0, -P.angular)  # on the spot, away from the far wall
    run(wf, {"left": INF, "right": 0.9, "front": INF}, 20 * DT)
    assert wf.state.tracked == "right" and wf.state.behaviour == "found_wall"
    run(wf, {"left": INF, "right": 2.8, "front": INF}, 21 * DT, steps=50)
    assert "look_round" not in wf.state.behaviour  # once: never again after a wall


def test_look_round_takes_the_far_wall_after_a_whole_turn_and_never_again():
    wf = WallFollower([LEFT, RIGHT], on(look_round=True))
    ticks = int(2 * math.pi / P.angular / DT)
    for i in range(ticks):
        wf.step(i * DT, {"left": 2.8, "right": INF})
        assert wf.state.behaviour == "look_round"
    run(wf, {"left": 2.8, "right": INF}, ticks * DT, steps=2)
    assert wf.state.tracked == "left" and abs(wf.state.heading) >= 2 * math.pi - 0.1
    # nothing seen at all: one turn, then the paper's search straight on
    wf = WallFollower([LEFT, RIGHT], on(look_round=True))
    for i in range(ticks):
        assert wf.step(i * DT, {"left": INF, "right": INF}) == Command(0.0, P.angular)
    command = run(wf, {"left": INF, "right": INF}, ticks * DT, steps=20)
    assert wf.state.behaviour == "search" and command.linear > 0 and command.angular == 0


def test_look_round_takes_a_wall_too_close_before_avoid_turns_it_out_of_view():
    """Turning round, a side sonar comes onto a wall too close: it is tracked at once and
    the robot turns away from it on the spot, as (a) does. Without the layer, ``avoid``
    turns away from it while still searching, and a small wall can slip out of the cone."""
    wf = WallFollower([LEFT, RIGHT, FRONT], on(avoid=True, look_round=True))
    run(wf, {"left": INF, "right": INF, "front": INF}, steps=5)
    command = run(wf, {"left": 0.3, "right": INF, "front": INF}, 5 * DT)
    assert wf.state.tracked == "left" and command == Command(0.0, -P.angular)
    plain = WallFollower([LEFT, RIGHT, FRONT], on(avoid=True))
    plain.step(0.0, {"left": 0.3, "right": INF, "front": INF})
    assert plain.state.mode is Mode.SEARCHING and plain.state.behaviour == "avoid"


@pytest.mark.parametrize("look", [True, False])
def test_look_round_finds_the_small_inner_d_behind_the_robot(look):
    """maps/d_small.yaml, a start beside the 1 m inner D facing away from it, the outer D at
    the edge of range on the left: with ``look_round`` the extended robot takes the inner D
    and holds it (``hold_wall``); without, it takes the outer D and holds that."""
    from common.maps import load_map
    from common.messages import Pose
    from robot.pilot import Pilot
    from server.engine import World

    description = load_description("common/descriptions/front_sonar.yaml")
    world = World(load_map("maps/d_small.yaml"), cmd_timeout=None)
    world.spawn("me", description, pose=Pose(4.957, 9.395, 1.974))
    pilot = Pilot(description, msgspec.structs.replace(EXTENDED, look_round=look))
    near_inner = 0
    while world.sim_time < 60.0:
        readings = world.step_to_next_reading().readings
        names = [world.sensor_name(s) for s in readings.sensor.tolist()]
        command = pilot.step(world.sim_time, zip(names, readings.stamp.tolist(),
                                                 readings.range.tolist()))
        world.command("me", command.linear, command.angular)
        x, y, _ = world.poses()[0]
        near_inner += math.hypot(x - 6.0, y - 10.0) < 2.0
    assert pilot.state.held_kind == ("inner" if look else "outer")
    if look:
        assert near_inner > 0.9 * 600  # stayed beside the inner D
