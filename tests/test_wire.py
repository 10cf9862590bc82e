"""The boundary's pure checks: decoding limits (common/wire.py), physical sanity of robot
descriptions (common/description.py), typed YAML files, and the spawn request's region, pose
and seed (server/requests.py). No Zenoh, no processes."""

from __future__ import annotations

import math
import sys

import msgpack
import msgspec
import pytest

from common import keys, wire
from common.description import MAX_SENSORS, load_description, validate_description
from common.errors import WallsimError
from common.messages import (Pose, Region, RobotDescription, SensorDescription, SpawnRequest,
                             Twist, VelocityLimits, encode)
from robot.controller import load_params
from server.requests import check_pose, check_seed, clip_region, key_id

LIMITS = wire.SERVER_LIMITS


def refused(data: bytes, limits: wire.Limits) -> str | None:
    try:
        wire.check(data, limits)
    except wire.PayloadRefused as exc:
        return exc.reason
    return None


def depth_bomb(depth: int) -> bytes:
    """A valid Twist with an unknown field nested ``depth`` arrays deep (the issue's 1 KB)."""
    return (b"\x83" + msgpack.packb("linear") + msgpack.packb(0.1) + msgpack.packb("angular")
            + msgpack.packb(0.0) + msgpack.packb("junk") + b"\x91" * depth + b"\xc0")


def deeply(function, depth: int = 60):
    """Call function from ``depth`` frames down (the server's loop is not at the top)."""
    return deeply(function, depth - 1) if depth else function()


# ---------------------------------------------------------------------- decoding limits
def test_a_depth_bomb_is_refused_before_msgspec_sees_it():
    bomb = depth_bomb(991)
    assert len(bomb) < 1100
    with pytest.raises(RecursionError):  # what killed the server: msgspec recursing
        deeply(lambda: msgspec.msgpack.decode(bomb, type=Twist), 200)
    with pytest.raises(wire.PayloadRefused) as refusal:
        deeply(lambda: wire.decode(bomb, Twist, LIMITS["cmd_vel"]), 200)
    assert refusal.value.reason == "too_deep"
    assert refused(depth_bomb(100_000), wire.Limits(10**6)) == "too_deep"


def test_depth_counts_maps_and_arrays_and_allows_the_limit_itself():
    limit = wire.Limits(10**6, max_depth=4)
    assert refused(msgpack.packb([[[[1]]]]), limit) is None
    assert refused(msgpack.packb([[[[[1]]]]]), limit) == "too_deep"
    assert refused(msgpack.packb({"a": {"b": {"c": {"d": 1}}}}), limit) is None
    assert refused(msgpack.packb({"a": {"b": [{"c": {"d": 1}}]}}), limit) == "too_deep"
    assert refused(msgpack.packb([[1], [2], [3], [4], [5]]), limit) is None  # siblings


def test_sizes_and_lengths_are_refused_under_their_own_reasons():
    assert refused(b"\xc0" * 5000, LIMITS["cmd_vel"]) == "too_large"
    long_array = msgpack.packb({"linear": 0.0, "angular": 0.0, "x": list(range(300))})
    assert refused(long_array, LIMITS["cmd_vel"]) == "too_long"
    big_map = msgpack.packb({str(i): i for i in range(300)})
    assert refused(big_map, LIMITS["cmd_vel"]) == "too_long"
    # a 32-bit count that claims more items than the payload holds: refused, not allocated
    assert refused(b"\xdd\xff\xff\xff\xff", LIMITS["spawn"]) == "too_long"
    assert refused(b"\xdf\x00\x01\x00\x00", LIMITS["spawn"]) == "too_long"


@pytest.mark.parametrize("value", [
    None, True, False, 0, 127, -32, 255, 65535, 2**32, 2**63, -2**40, 1.5, -0.0, math.inf,
    "", "s" * 31, "t" * 300, "u" * 70_000, b"", b"b" * 300, b"c" * 70_000, [], {}, [[], {}],
    msgpack.ExtType(5, b"x"), msgpack.ExtType(5, b"x" * 16), msgpack.ExtType(5, b"y" * 300),
    {"nested": [1, {"k": [None, 2.5, "v"]}], "after": "end"},
])
def test_every_msgpack_kind_is_walked_to_its_end(value):
    """The scan must skip each kind exactly: a value followed by a 17-deep bomb inside one
    array is refused as too deep (had it lost its place, it would not see the bomb)."""
    roomy = wire.Limits(10**7, max_depth=16, max_length=10**6)
    bomb = 1
    for _ in range(16):
        bomb = [bomb]
    payload = msgpack.packb([value, bomb], use_bin_type=True)  # 17 deep after the value
    assert refused(msgpack.packb([value], use_bin_type=True), roomy) is None
    assert refused(payload, roomy) == "too_deep"
    single = msgpack.packb([value], use_bin_type=True, use_single_float=True)
    assert refused(single, roomy) is None


def test_malformed_payloads_are_left_to_msgspec():
    limits = LIMITS["cmd_vel"]
    for data in (b"", b"\xc1", b"\x92\x01", b"\xdc\x00", b"\xd9", b"\x81\xa1x\xcb\x00"):
        assert refused(data, limits) is None  # truncated or invalid: not a limit...
        with pytest.raises(msgspec.DecodeError):
            wire.decode(data, Twist, limits)  # ...but still refused, as malformed


def test_a_real_spawn_request_fits_its_limits():
    sensors = [SensorDescription(name=f"sonar{i:02d}" + "x" * 50, pose=Pose(0.1, 0.0, 0.0))
               for i in range(MAX_SENSORS)]
    request = SpawnRequest(id="r" * 64, description=RobotDescription(name="n" * 64,
                                                                       sensors=sensors),
                           region=Region((0, 1), (0, 1)), pose=Pose(1, 1, 0), seed=2**63 - 1)
    data = encode(request)
    assert refused(data, LIMITS["spawn"]) is None
    assert wire.decode(data, SpawnRequest, LIMITS["spawn"]) == request
    assert refused(encode(Twist(0.1, 0.2, 2**62)), LIMITS["cmd_vel"]) is None


def test_echoes_are_cut_short():
    huge = "x" * 10_000_000
    assert len(wire.echo(huge)) < 140 and "10000000 chars" in wire.echo(huge)
    assert wire.echo("short") == "'short'"
    assert len(wire.clip("y" * 10_000)) < 340


# ---------------------------------------------------------------------- descriptions
def sonar(**fields) -> SensorDescription:
    return SensorDescription(**{"name": "s", "pose": Pose(0.1, 0.0, 0.0), **fields})


@pytest.mark.parametrize("description, field", [
    (RobotDescription(radius=1e300), "radius"),
    (RobotDescription(radius=1e-9), "radius"),
    (RobotDescription(limits=VelocityLimits(1e8, 1.0)), "limits.linear"),
    (RobotDescription(limits=VelocityLimits(0.5, 2e8)), "limits.angular"),
    (RobotDescription(limits=VelocityLimits(math.inf, 1.0)), "limits.linear"),
    (RobotDescription(sensors=[sonar(rate=1e-310)]), "sensors[0].rate"),
    (RobotDescription(sensors=[sonar(rate=51.0)]), "sensors[0].rate"),  # above the physics
    (RobotDescription(sensors=[sonar(field_of_view=1e300)]), "sensors[0].field_of_view"),
    (RobotDescription(sensors=[sonar(field_of_view=7.0)]), "sensors[0].field_of_view"),
    (RobotDescription(sensors=[sonar(max_range=math.inf)]), "sensors[0].max_range"),
    (RobotDescription(sensors=[sonar(min_range=2.0, max_range=1.0)]), "sensors[0]"),
    (RobotDescription(sensors=[sonar(pose=Pose(math.nan, 0.0))]), "sensors[0].pose.x"),
    (RobotDescription(sensors=[sonar(pose=Pose(0.0, 0.0, 1e300))]), "sensors[0].pose.theta"),
    (RobotDescription(sensors=[sonar(noise_std=math.inf)]), "sensors[0].noise_std"),
    (RobotDescription(sensors=[sonar(name="a" * 65)]), "sensors[0].name"),
    (RobotDescription(sensors=[sonar(name="a$b")]), "sensors[0].name"),
    (RobotDescription(sensors=[sonar(name="a\nb")]), "sensors[0].name"),
    (RobotDescription(sensors=[sonar(), sonar()]), "sensors[1].name"),
    (RobotDescription(sensors=[sonar(name=f"s{i}") for i in range(MAX_SENSORS + 1)]),
     "sensors"),
    (RobotDescription(name="n" * 65), "name"),
])
def test_descriptions_outside_physical_sanity_are_refused_naming_the_field(description, field):
    with pytest.raises(WallsimError) as refusal:
        validate_description(description, "description", max_rate=50.0)
    assert refusal.value.message.startswith(f"{field}:") \
        or refusal.value.message.startswith(f"{field} "), refusal.value.message
    assert len(str(refusal.value)) < 400


def test_twenty_thousand_sensors_are_refused_at_once():
    many = RobotDescription(sensors=[sonar(name=f"s{i}") for i in range(20_000)])
    with pytest.raises(WallsimError, match="at most 64"):
        validate_description(many, "description")
    # and the duplicate check is a set, not a quadratic count: 64 distinct names pass
    ok = RobotDescription(sensors=[sonar(name=f"s{i}") for i in range(MAX_SENSORS)])
    assert validate_description(ok, "description") is ok


def test_the_shipped_description_is_within_bounds():
    assert validate_description(load_description(), "default", max_rate=50.0)


def test_description_files_read_yaml_1_2_floats_and_refuse_bombs(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text("radius: 2e-1\nsensors:\n  - {name: s, pose: {x: 1e-1, y: 0}, "
                    "max_range: 3E0, rate: 1.0e1}\n")
    robot = load_description(path)
    assert robot.radius == 0.2 and robot.sensors[0].pose.x == 0.1
    assert robot.sensors[0].max_range == 3.0 and robot.sensors[0].rate == 10.0
    path.write_text("name: 5e-2\n")  # a str field stays a str
    with pytest.raises(WallsimError):
        load_description(path)  # (msgspec: expected str, got float) - one line
    path.write_text("[" * 100_000)
    with pytest.raises(WallsimError, match="nest"):
        load_description(path)
    path.write_text("radius: .inf\n")
    with pytest.raises(WallsimError, match="radius"):
        load_description(path)
    path.write_text("sensors: [{name: s, pose: {x: 0, y: 0}, rate: 1e-310}]\n")
    with pytest.raises(WallsimError, match=r"sensors\[0\]\.rate"):
        load_description(path)


@pytest.mark.parametrize("text, field", [
    ("fast_linear: .inf", "fast_linear"), ("fast_linear: .nan", "fast_linear"),
    ("low_linear: -0.3", "low_linear"), ("angular: 0", "angular"),
    ("far_angular: .inf", "far_angular"), ("corner_angular: -1", "corner_angular"),
    ("search_acceleration: -1", "search_acceleration"), ("lost_after: .nan", "lost_after"),
    ("search_start_linear: 1e300", "search_start_linear"),
])
def test_controller_params_must_be_finite_and_in_range(tmp_path, text, field):
    path = tmp_path / "params.yaml"
    path.write_text(text + "\n")
    with pytest.raises(WallsimError, match=f"{field}: expected a finite number"):
        load_params(path)


def test_controller_params_read_5e_2_as_a_number(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("fast_linear: 5e-1\nlow_linear: 3e-1\nsearch_acceleration: 1E-1\n")
    params = load_params(path)
    assert (params.fast_linear, params.low_linear, params.search_acceleration) == \
        (0.5, 0.3, 0.1)


# ---------------------------------------------------------------------- spawn requests
BOUNDS = (0.0, 0.0, 14.0, 24.0)


def test_regions_are_clipped_to_the_map_or_refused():
    assert clip_region(Region((-1.7e308, 1.7e308), (-1.7e308, 1.7e308)), BOUNDS) == \
        Region((0.0, 14.0), (0.0, 24.0))
    assert clip_region(Region((4.0, 3.0), (7.0, 17.0)), BOUNDS) == Region((3.0, 4.0),
                                                                           (7.0, 17.0))
    for bad in (Region((math.nan, 1.0), (0.0, 1.0)), Region((0.0, math.inf), (0.0, 1.0)),
                Region((20.0, 30.0), (0.0, 1.0))):
        with pytest.raises(ValueError, match="region"):
            clip_region(bad, BOUNDS)


def test_poses_must_be_finite_and_in_the_map():
    assert check_pose(Pose(1.0, 2.0, 1e9), BOUNDS, "pose").x == 1.0
    for bad in (Pose(math.nan, 1.0), Pose(1.0, 1.0, math.inf), Pose(1e308, 1.0),
                Pose(-0.1, 1.0)):
        with pytest.raises(ValueError, match="pose"):
            check_pose(bad, BOUNDS, "pose")


def test_seeds_and_key_ids():
    assert check_seed(None) is None and check_seed(2**63 - 1) == 2**63 - 1
    for bad in (-1, 2**63, -2**70):
        with pytest.raises(ValueError, match=r"\[0, 2\^63\)"):
            check_seed(bad)
    assert key_id(None, "robot1") == "robot1" and key_id("robot1", "robot1") == "robot1"
    assert key_id("a", None) == "a" and key_id(None, None) is None
    with pytest.raises(ValueError, match="differ"):
        key_id("robot2", "robot1")


def test_request_keys_carry_a_valid_id_only():
    p = keys.DEFAULT_PREFIX
    assert keys.request_id_of(keys.robot_spawn_key(p, "r1"), p, "spawn") == "r1"
    assert keys.request_id_of(keys.robot_move_key(p, "r1"), p, "move") == "r1"
    for bad in (f"{p}/robots/*/spawn", f"{p}/robots/**/spawn", f"{p}/robots/a/b/spawn",
                f"{p}/robots/spawn", f"{p}/robots//spawn", f"{p}/robots/{'x' * 65}/spawn",
                f"{p}/robots/r1/delete"):
        assert keys.request_id_of(bad, p, "spawn") is None, bad
    assert keys.valid_prefix("wallsim") and keys.valid_prefix("lab/sim-1")
    for bad in ("", "a/", "/a", "a//b", "a$b", "a/**", "a/*", "a b", "x" * 201, "a?b"):
        assert not keys.valid_prefix(bad), bad


def test_the_test_interpreter_has_a_default_recursion_limit():
    assert sys.getrecursionlimit() <= 10_000  # else the depth-bomb test proves little


def test_an_empty_container_counts_as_a_level_too():
    limit = wire.Limits(10**6, max_depth=3)
    assert refused(msgpack.packb([[[]]]), limit) is None
    assert refused(msgpack.packb([[[[]]]]), limit) == "too_deep"
    assert refused(msgpack.packb([[{}]]), limit) is None
    assert refused(msgpack.packb([[[{}]]]), limit) == "too_deep"
