"""The paper's subsumption wall follower (robot/controller.py, paper section II).

Zones, their half-open boundaries, the layer priorities and "towards the wall" are the ones
the controller's module docstring defines. Everything here is pure Python: no Zenoh, no
sleeps, simulated times only.
"""

from __future__ import annotations

import math

import msgspec
import pytest

from common.description import load_description
from common.errors import WallsimError
from robot.controller import (
    Guard,
    LAYERS,
    PARAMS_FILE,
    Band,
    Behaviour,
    Close,
    Command,
    ControllerParams,
    ControllerState,
    Far,
    FoundWall,
    Lost,
    Mode,
    OutOfRange,
    Percept,
    Proposal,
    Search,
    Sonar,
    Thresholds,
    TooClose,
    TooFar,
    WallFollower,
    Zone,
    arbitrate,
    load_params,
    sonars_of,
)

INF, NAN = math.inf, math.nan
EPS = 1e-6

# Distinctive values, so a command using the wrong parameter (or a hard-coded default) shows.
PARAMS = ControllerParams(fast_linear=0.9, low_linear=0.3, angular=0.7, far_angular=0.15,
                          corner_angular=0.45, search_start_linear=0.05,
                          search_acceleration=0.2, lost_after=5.0)
LEFT = Sonar("left", +1, 3.0)
RIGHT = Sonar("right", -1, 3.0)
SIDE = {"left": +1, "right": -1}  # "towards the wall": +angular on the left, -angular on the right
OTHER = {"left": "right", "right": "left"}


def follower(params: ControllerParams = PARAMS, max_range: float = 3.0, **kw) -> WallFollower:
    return WallFollower([Sonar("left", +1, max_range), Sonar("right", -1, max_range)],
                        params, **kw)


def following(sonar: str, params: ControllerParams = PARAMS, max_range: float = 3.0,
              at: float = 0.0, hit: float = 1.0) -> WallFollower:
    """A controller that found the wall with ``sonar`` through a search step that hits."""
    wf = follower(params, max_range)
    command = wf.step(at, {sonar: hit, OTHER[sonar]: None})
    assert command == Command(params.fast_linear, 0.0)
    assert wf.state.mode is Mode.FOLLOWING and wf.state.tracked == sonar
    return wf


# --------------------------------------------------------------------------- thresholds


@pytest.mark.parametrize("R, expected", [
    (3.0, (0.375, 0.75, 1.5, 2.625, 3.0)),
    (4.0, (0.5, 1.0, 2.0, 3.5, 4.0)),
])
def test_thresholds_are_the_papers_fractions_of_the_max_range(R, expected):
    t = Thresholds.for_range(R, ControllerParams())
    got = (t.min_limit, t.min_range, t.max_range, t.max_limit, t.out_of_range)
    assert got == pytest.approx(expected, abs=1e-12)
    assert got == pytest.approx((R / 8, R / 4, R / 2, 7 * R / 8, R), abs=1e-12)


def test_thresholds_scale_with_the_tracked_sonars_range():
    wf = WallFollower([Sonar("left", +1, 3.0), Sonar("right", -1, 4.0)], PARAMS)
    assert wf.thresholds["left"].max_limit == pytest.approx(2.625)
    assert wf.thresholds["right"].max_limit == pytest.approx(3.5)
    # 3.6 is out of range for the 3 m sonar but too far (7R/8 <= r < R) for the 4 m one
    wf.step(0.0, {"right": 1.5})
    wf.step(0.1, {"right": 3.6})
    assert wf.state.zone is Zone.TOO_FAR
    # 1.8 is band for the 4 m sonar (R/4 <= r <= R/2) but far for the 3 m one
    wf.step(0.2, {"right": 1.8})
    assert wf.state.zone is Zone.BAND
    wf = WallFollower([Sonar("left", +1, 3.0), Sonar("right", -1, 4.0)], PARAMS)
    wf.step(0.0, {"left": 1.5})
    wf.step(0.1, {"left": 3.6})
    assert wf.state.zone is Zone.OUT_OF_RANGE
    wf.step(0.2, {"left": 1.8})
    assert wf.state.zone is Zone.FAR


# --------------------------------------------------------------------------- behaviours a-f

# zone, a reading in it (R = 3), expected (linear param or 0, turn: +1 towards, -1 away, 0,
# the angular velocity's parameter)
BEHAVIOURS = [
    ("too_close", 0.2, "zero", -1, "angular"),      # a) stop, keep turning away
    ("close", 0.5, "low_linear", -1, "angular"),    # b) low linear, turn away
    ("band", 1.0, "fast_linear", 0, "angular"),     # c) fast linear, straight
    ("far", 2.0, "low_linear", +1, "far_angular"),  # d) low linear, turn towards (gently)
    ("too_far", 2.8, "zero", +1, "angular"),        # e) stop, turn towards
    ("out_of_range", INF, "fast_linear", +1, "corner_angular"),  # f) fast, swing towards
]


@pytest.mark.parametrize("sonar", ["left", "right"])
@pytest.mark.parametrize("zone, reading, linear, turn, angular", BEHAVIOURS,
                         ids=[b[0] for b in BEHAVIOURS])
def test_following_behaviour_gives_the_documented_command(sonar, zone, reading, linear, turn,
                                                          angular):
    wf = following(sonar)
    command = wf.step(0.1, {sonar: reading, OTHER[sonar]: None})
    expected_linear = 0.0 if linear == "zero" else getattr(PARAMS, linear)
    expected_angular = turn * SIDE[sonar] * getattr(PARAMS, angular)
    assert command.linear == pytest.approx(expected_linear)
    assert command.angular == pytest.approx(expected_angular)
    if turn:  # the sign says the direction: left towards = +, right towards = -
        assert math.copysign(1, command.angular) == turn * SIDE[sonar]
    else:
        assert command.angular == 0.0
    assert wf.state.zone is Zone(zone)
    assert wf.state.behaviour == zone
    assert wf.state.mode is Mode.FOLLOWING and wf.state.tracked == sonar


@pytest.mark.parametrize("sonar", ["left", "right"])
def test_minus_infinity_is_too_close_and_turns_away(sonar):
    wf = following(sonar)
    command = wf.step(0.1, {sonar: -INF})
    assert command == Command(0.0, -SIDE[sonar] * PARAMS.angular)
    assert wf.state.behaviour == "too_close"


@pytest.mark.parametrize("sonar", ["left", "right"])
def test_found_wall_with_minus_infinity_follows_it(sonar):
    wf = follower()
    command = wf.step(0.0, {sonar: -INF, OTHER[sonar]: INF})
    assert command == Command(PARAMS.fast_linear, 0.0)
    assert wf.state.tracked == sonar and wf.state.zone is Zone.TOO_CLOSE


# --------------------------------------------------------------------------- zone boundaries

def _boundary_cases(R: float):
    t = Thresholds.for_range(R, ControllerParams())
    return [
        (t.min_limit - EPS, Zone.TOO_CLOSE), (t.min_limit, Zone.CLOSE),
        (t.min_limit + EPS, Zone.CLOSE),
        (t.min_range - EPS, Zone.CLOSE), (t.min_range, Zone.BAND), (t.min_range + EPS, Zone.BAND),
        (t.max_range - EPS, Zone.BAND), (t.max_range, Zone.BAND), (t.max_range + EPS, Zone.FAR),
        (t.max_limit - EPS, Zone.FAR), (t.max_limit, Zone.TOO_FAR),
        (t.max_limit + EPS, Zone.TOO_FAR),
        (R - EPS, Zone.TOO_FAR), (R, Zone.OUT_OF_RANGE), (R + EPS, Zone.OUT_OF_RANGE),
        (-INF, Zone.TOO_CLOSE), (INF, Zone.OUT_OF_RANGE), (NAN, Zone.OUT_OF_RANGE),
        (None, Zone.OUT_OF_RANGE),
    ]


BOUNDARIES = [(R, reading, zone) for R in (3.0, 4.0) for reading, zone in _boundary_cases(R)]
BOUNDARY_IDS = [f"R{R}-{reading}-{zone}" for R, reading, zone in BOUNDARIES]


@pytest.mark.parametrize("R, reading, zone", BOUNDARIES, ids=BOUNDARY_IDS)
def test_zone_boundaries_are_half_open(R, reading, zone):
    assert Thresholds.for_range(R, ControllerParams()).zone(reading) is zone


@pytest.mark.parametrize("R, reading, zone", BOUNDARIES, ids=BOUNDARY_IDS)
def test_controller_uses_the_zone_of_the_tracked_reading(R, reading, zone):
    wf = following("left", max_range=R)
    wf.step(0.1, {"left": reading, "right": 0.4})
    assert wf.state.zone is zone
    assert wf.state.behaviour == zone.value


def test_boundary_values_named_in_the_docstring():
    t = Thresholds.for_range(3.0, ControllerParams())
    assert t.zone(0.75) is Zone.BAND      # exactly minRange
    assert t.zone(1.5) is Zone.BAND       # exactly maxRange
    assert t.zone(2.625) is Zone.TOO_FAR  # exactly maxLimit
    assert t.zone(3.0) is Zone.OUT_OF_RANGE  # exactly R


# --------------------------------------------------------------------------- searching

NOTHING = [
    pytest.param({"left": INF, "right": INF}, id="inf"),
    pytest.param({"left": None, "right": None}, id="none"),
    pytest.param({}, id="no-readings"),
    pytest.param({"left": 3.0, "right": 3.0}, id="exactly-R"),
    pytest.param({"left": 7.5, "right": 3.0 + EPS}, id="beyond-R"),
    pytest.param({"left": NAN, "right": INF}, id="nan"),
]


@pytest.mark.parametrize("readings", NOTHING)
def test_search_drives_straight_and_speeds_up_to_fast_linear(readings):
    p = ControllerParams(fast_linear=0.4, search_start_linear=0.1, search_acceleration=0.1)
    wf = follower(p)
    dt = 0.5
    expected = [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.4, 0.4, 0.4]
    got = []
    for i in range(len(expected)):
        command = wf.step(i * dt, readings)
        assert command.angular == 0.0
        assert command.linear <= p.fast_linear + 1e-12
        got.append(command.linear)
        assert wf.state.mode is Mode.SEARCHING and wf.state.tracked is None
        assert wf.state.behaviour == "search" and wf.state.zone is None
    assert got == pytest.approx(expected)
    assert wf.state.wall_found_at is None


def test_search_speeds_up_by_acceleration_times_dt_with_uneven_steps():
    wf = follower(PARAMS)  # start 0.05, acceleration 0.2, fast 0.9
    times = [10.0, 10.1, 10.4, 11.4, 11.5, 20.0]
    expected = [0.05, 0.07, 0.13, 0.33, 0.35, 0.9]
    got = [wf.step(t, {"left": INF, "right": None}).linear for t in times]
    assert got == pytest.approx(expected)


@pytest.mark.parametrize("sonar", ["left", "right"])
def test_search_finds_the_wall_when_a_sonar_hits(sonar):
    wf = follower()
    wf.step(0.0, {"left": INF, "right": INF})
    wf.step(0.5, {"left": None, "right": 3.0})
    assert wf.state.mode is Mode.SEARCHING
    command = wf.step(1.0, {sonar: 2.9, OTHER[sonar]: INF})
    assert command.linear == PARAMS.fast_linear
    assert command.angular == 0.0
    assert wf.state.mode is Mode.FOLLOWING
    assert wf.state.tracked == sonar
    assert wf.state.wall_found_at == 1.0
    assert wf.state.behaviour == "found_wall"
    assert wf.state.zone is Zone.TOO_FAR


@pytest.mark.parametrize("left, right, tracked", [
    (2.0, 1.0, "right"), (0.5, 2.5, "left"), (-INF, 0.4, "left"), (2.0, -INF, "right"),
])
def test_when_both_sonars_hit_the_nearer_is_tracked(left, right, tracked):
    wf = follower()
    wf.step(0.0, {"left": left, "right": right})
    assert wf.state.tracked == tracked and wf.state.mode is Mode.FOLLOWING


# --------------------------------------------------------------------------- tracking kept

@pytest.mark.parametrize("sonar", ["left", "right"])
@pytest.mark.parametrize("reading, zone", [(1.0, Zone.BAND), (INF, Zone.OUT_OF_RANGE),
                                           (2.0, Zone.FAR), (0.5, Zone.CLOSE)])
def test_the_other_sonar_is_ignored_once_following(sonar, reading, zone):
    alone = following(sonar)
    expected = alone.step(0.1, {sonar: reading})
    wf = following(sonar)
    for t, other in ((0.1, 0.1), (0.2, -INF), (0.3, 0.4)):  # much closer than the wall
        assert wf.step(t, {sonar: reading, OTHER[sonar]: other}) == expected
        assert wf.state.tracked == sonar and wf.state.zone is zone


# --------------------------------------------------------------------------- arbitration

class Always(Behaviour):
    name = "always"

    def propose(self, percept):
        return Proposal(self.name, Command(-1.0, 2.0))


def test_arbitrate_returns_the_first_proposal():
    a, b = Proposal("a", Command(1.0, 0.0)), Proposal("b", Command(2.0, 0.0))
    assert arbitrate([None, a, b]) is a
    assert arbitrate([b, None, a]) is b
    assert arbitrate([None, None, b]) is b
    with pytest.raises(RuntimeError):
        arbitrate([None, None])


def test_a_higher_layer_subsumes_search():
    wf = WallFollower([LEFT, RIGHT], PARAMS, layers=(Always, FoundWall, Search))
    for t, readings in ((0.0, {}), (1.0, {"left": 1.0})):
        assert wf.step(t, readings) == Command(-1.0, 2.0)
        assert wf.state.behaviour == "always" and wf.state.mode is Mode.SEARCHING


def test_a_lower_layer_is_subsumed_by_search():
    wf = WallFollower([LEFT, RIGHT], PARAMS, layers=(FoundWall, Search, Always))
    assert wf.step(0.0, {}) == Command(PARAMS.search_start_linear, 0.0)
    assert wf.state.behaviour == "search"


def test_search_and_found_wall_abstain_when_following():
    wf = WallFollower([LEFT, RIGHT], PARAMS, layers=(FoundWall, Search, Always))
    wf.step(0.0, {"left": 1.0})
    assert wf.state.mode is Mode.FOLLOWING and wf.state.behaviour == "found_wall"
    # only the test layer below them is left to speak
    assert wf.step(0.1, {"left": 1.0, "right": 0.5}) == Command(-1.0, 2.0)
    assert wf.state.behaviour == "always" and wf.state.tracked == "left"
    percept = Percept(0.2, 0.1, {"left": 1.0, "right": 0.5}, wf.state, wf.sonars,
                      wf.thresholds)
    assert Search(PARAMS).propose(percept) is None
    assert FoundWall(PARAMS).propose(percept) is None


def test_zone_layers_abstain_when_searching():
    state = ControllerState()
    t = {"left": Thresholds.for_range(3.0, PARAMS)}
    percept = Percept(0.0, 0.0, {"left": 1.0}, state, {"left": LEFT}, t)
    for layer in (TooClose, Close, Band, Far, TooFar, OutOfRange, Lost):
        assert layer(PARAMS).propose(percept) is None


def test_layer_order():
    assert LAYERS == (Guard, TooClose, Close, Band, Far, Lost, TooFar, OutOfRange, FoundWall,
                      Search)
    zones = [TooClose, Close, Band, Far, TooFar]
    i = LAYERS.index
    assert i(TooClose) < i(Close) < i(Band) < i(Far) < i(Lost) < i(TooFar) < i(OutOfRange)
    assert i(OutOfRange) < i(FoundWall) < i(Search)
    assert [layer.zone for layer in (*zones, OutOfRange)] == list(Zone)


# --------------------------------------------------------------------------- lost

@pytest.mark.parametrize("sonar", ["left", "right"])
@pytest.mark.parametrize("missing", [INF, None, NAN, 3.0])
def test_lost_after_being_out_of_range_for_lost_after(sonar, missing):
    wf = following(sonar)  # lost_after = 5 s
    wf.step(1.0, {sonar: 1.0})
    t0 = 2.0
    for t in (t0, t0 + 1.0, t0 + 4.0, t0 + 5.0 - EPS):
        command = wf.step(t, {sonar: missing, OTHER[sonar]: 1.0})
        assert command == Command(PARAMS.fast_linear, SIDE[sonar] * PARAMS.corner_angular)
        assert wf.state.behaviour == "out_of_range" and wf.state.mode is Mode.FOLLOWING
        assert wf.state.tracked == sonar and wf.state.tracking_losses == 0
    command = wf.step(t0 + 5.0, {sonar: missing, OTHER[sonar]: 1.0})
    assert command.angular == 0.0
    assert wf.state.behaviour == "lost"
    assert wf.state.mode is Mode.SEARCHING and wf.state.tracked is None
    assert wf.state.tracking_losses == 1
    assert wf.state.zone is None
    # searching again: a new hit, on either sonar, is tracked
    command = wf.step(t0 + 5.1, {sonar: INF, OTHER[sonar]: 1.2})
    assert command == Command(PARAMS.fast_linear, 0.0)
    assert wf.state.mode is Mode.FOLLOWING and wf.state.tracked == OTHER[sonar]
    assert wf.state.tracking_losses == 1


def test_out_of_range_timer_restarts_when_the_wall_comes_back():
    wf = following("left")  # lost_after = 5 s
    wf.step(1.0, {"left": INF})
    wf.step(5.0, {"left": INF})
    wf.step(5.5, {"left": 1.0})  # back in band: the clock restarts
    for t in (6.0, 9.0, 10.9):
        wf.step(t, {"left": INF})
        assert wf.state.behaviour == "out_of_range"
    wf.step(11.0, {"left": INF})
    assert wf.state.behaviour == "lost" and wf.state.mode is Mode.SEARCHING


def test_circling_between_too_far_and_out_of_range_is_lost_too():
    wf = following("left")  # lost_after = 5 s
    wf.step(1.0, {"left": 1.0})
    for t, reading in ((2.0, 2.8), (3.0, INF), (4.0, 2.9), (6.9, INF)):
        wf.step(t, {"left": reading})
        assert wf.state.behaviour in ("too_far", "out_of_range")
    wf.step(7.0, {"left": 2.8})  # astray since t = 2.0, never back in reach of the wall
    assert wf.state.behaviour == "lost" and wf.state.mode is Mode.SEARCHING


def test_far_readings_reset_the_astray_timer():
    wf = following("left")
    wf.step(1.0, {"left": INF})
    wf.step(5.5, {"left": 2.0})  # far: within reach again
    wf.step(6.5, {"left": INF})
    wf.step(10.0, {"left": INF})
    assert wf.state.behaviour == "out_of_range" and wf.state.mode is Mode.FOLLOWING


def _lose_the_wall(params: ControllerParams = PARAMS) -> WallFollower:
    wf = following("left", params)
    wf.step(1.0, {"left": INF})
    command = wf.step(1.0 + params.lost_after, {"left": INF})
    assert wf.state.behaviour == "lost" and wf.state.mode is Mode.SEARCHING
    # the search starts over slowly, not at the out-of-range behaviour's fast velocity
    assert command == Command(params.search_start_linear, 0.0)
    return wf


def test_search_restarts_slowly_after_the_wall_is_lost():
    wf = _lose_the_wall()
    t = 1.0 + PARAMS.lost_after
    got = []
    for i in range(1, 20):
        command = wf.step(t + 0.5 * i, {"left": INF, "right": None})
        assert wf.state.behaviour == "search" and command.angular == 0.0
        assert command.linear <= PARAMS.fast_linear + 1e-12
        got.append(command.linear)
    assert got == sorted(got) and got[0] < PARAMS.fast_linear
    assert got[-1] == pytest.approx(PARAMS.fast_linear)


def test_search_ramp_after_lost_continues_from_search_start_linear():
    wf = _lose_the_wall()  # search_start_linear 0.05, search_acceleration 0.2
    t = 1.0 + PARAMS.lost_after
    c1 = wf.step(t + 0.5, {"left": INF})
    c2 = wf.step(t + 1.0, {"left": INF})
    assert wf.state.behaviour == "search"
    step = PARAMS.search_acceleration * 0.5
    assert c1.linear == pytest.approx(PARAMS.search_start_linear + step)
    assert c2.linear == pytest.approx(PARAMS.search_start_linear + 2 * step)


# --------------------------------------------------------------------------- state read-out

def test_state_read_out_after_each_step_and_reset():
    wf = follower()
    assert wf.state == ControllerState()
    wf.step(0.0, {"left": INF, "right": INF})
    assert (wf.state.mode, wf.state.tracked, wf.state.zone, wf.state.behaviour) == (
        Mode.SEARCHING, None, None, "search")
    assert wf.state.time == 0.0 and wf.state.linear == PARAMS.search_start_linear
    wf.step(0.5, {"left": INF, "right": 2.0})
    assert (wf.state.mode, wf.state.tracked, wf.state.zone, wf.state.behaviour) == (
        Mode.FOLLOWING, "right", Zone.FAR, "found_wall")
    command = wf.step(1.0, {"left": INF, "right": 0.5})
    assert (wf.state.mode, wf.state.tracked, wf.state.zone, wf.state.behaviour) == (
        Mode.FOLLOWING, "right", Zone.CLOSE, "close")
    assert (wf.state.linear, wf.state.angular) == (command.linear, command.angular)
    assert wf.state.time == 1.0 and wf.state.wall_found_at == 0.5
    wf.reset()
    assert wf.state == ControllerState()
    assert wf.state.mode is Mode.SEARCHING and wf.state.tracked is None
    assert wf.state.zone is None and wf.state.wall_found_at is None
    # after reset the search starts over (dt = 0 on the first step)
    assert wf.step(50.0, {}) == Command(PARAMS.search_start_linear, 0.0)


# --------------------------------------------------------------------------- load_params

def test_shipped_params_are_the_defaults():
    assert load_params() == ControllerParams()
    assert load_params(PARAMS_FILE) == ControllerParams()
    assert load_params(str(PARAMS_FILE)) == ControllerParams()
    shipped = msgspec.yaml.decode(PARAMS_FILE.read_bytes())
    assert set(shipped) == {f for f in ControllerParams.__struct_fields__}


def test_a_valid_file_is_loaded(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("fast_linear: 0.7\nlost_after: 3\n")
    params = load_params(path)
    assert params.fast_linear == 0.7 and params.lost_after == 3.0
    assert params.low_linear == ControllerParams().low_linear


@pytest.mark.parametrize("text", [
    pytest.param("fast_linear: 0.4\nbogus: 1\n", id="unknown-field"),
    pytest.param("fast_linear: fast\n", id="wrong-type"),
    pytest.param("angular: [1, 2]\n", id="wrong-type-list"),
    pytest.param("- 1\n- 2\n", id="not-a-mapping"),
    pytest.param("min_range_fraction: 0.6\n", id="min_range-above-max_range"),
    pytest.param("min_limit_fraction: 0.3\n", id="min_limit-above-min_range"),
    pytest.param("max_limit_fraction: 0.4\n", id="max_limit-below-max_range"),
    pytest.param("max_limit_fraction: 1.5\n", id="max_limit-above-1"),
    pytest.param("min_limit_fraction: 0\n", id="min_limit-zero"),
    pytest.param("fast_linear: -0.1\n", id="negative-velocity"),
    pytest.param("fast_linear: [\n", id="invalid-yaml"),
])
def test_a_bad_file_raises_wallsim_error_naming_it(tmp_path, text):
    path = tmp_path / "bad_params.yaml"
    path.write_text(text)
    with pytest.raises(WallsimError) as info:
        load_params(path)
    assert str(path) in str(info.value)
    assert info.value.source == str(path)


def test_an_old_threshold_name_says_what_it_was_renamed(tmp_path):
    path = tmp_path / "old.yaml"
    path.write_text("min_range: 0.25\n")
    with pytest.raises(WallsimError) as info:
        load_params(path)
    assert "min_range: renamed min_range_fraction" in str(info.value)


def test_the_paper_thresholds_have_one_source():
    """The shipped params file, ControllerParams' defaults and eval's limits agree."""
    shipped, defaults = load_params(), ControllerParams()
    assert shipped == defaults
    from lab.metrics import Limits

    t = Thresholds.for_range(3.0, defaults)
    assert Limits.for_range(3.0) == Limits(t.min_limit, t.min_range, t.max_range, t.max_limit)
    assert Limits.for_range(3.0) == Limits(3 / 8, 3 / 4, 3 / 2, 21 / 8)


def test_a_missing_file_raises_wallsim_error_naming_it(tmp_path):
    path = tmp_path / "missing.yaml"
    with pytest.raises(WallsimError) as info:
        load_params(path)
    assert str(path) in str(info.value)
    assert "no such file" in str(info.value)


# --------------------------------------------------------------------------- sonars_of

def test_sonars_of_the_default_robot():
    sonars = sonars_of(load_description())
    assert len(sonars) == 2
    by_name = {s.name: s for s in sonars}
    assert by_name["left"] == Sonar("left", +1, 3.0)
    assert by_name["right"] == Sonar("right", -1, 3.0)
    wf = WallFollower(sonars)
    assert wf.thresholds["left"] == Thresholds(0.375, 0.75, 1.5, 2.625, 3.0)


def test_sonar_side_follows_the_mount_angle():
    assert Sonar.from_mount("a", 0.5, 2.0) == Sonar("a", +1, 2.0)
    assert Sonar.from_mount("b", -0.5, 2.0) == Sonar("b", -1, 2.0)


def test_a_follower_needs_a_sonar():
    with pytest.raises(ValueError):
        WallFollower([])


# --------------------------------------------------------------------------- guard (beyond)

def test_the_paper_ignores_the_other_sonar_even_when_it_is_about_to_bump():
    wf = following("left")  # guard is off by default: the paper's robot
    command = wf.step(0.1, {"left": 1.0, "right": -INF})
    assert command == Command(PARAMS.fast_linear, 0.0) and wf.state.behaviour == "band"


@pytest.mark.parametrize("tracked, other, away", [("left", "right", +1), ("right", "left", -1)])
def test_guard_turns_away_from_the_untracked_sonar_that_reads_too_close(tracked, other, away):
    params = ControllerParams(**{**msgspec.structs.asdict(PARAMS), "guard": True})
    wf = following(tracked, params)
    for reading in (-INF, 0.3):  # -inf, and below minLimit (0.375 for R = 3)
        command = wf.step(0.1, {tracked: 1.0, other: reading})
        assert wf.state.behaviour == "guard" and wf.state.tracked == tracked
        assert command == Command(0.0, away * params.angular)
    command = wf.step(0.2, {tracked: 1.0, other: 0.375})  # exactly minLimit: no veto
    assert wf.state.behaviour == "band"
