"""common/ros2.py against independent references: rosbags' Jazzy CDR serializer and RIHS01
hasher, rmw_zenoh's design document (keys and tokens) and the reference XXH3."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from common import ros2
from common.errors import WallsimError
from common.xxh3 import xxh3_128, xxh3_128_le

JAZZY = get_typestore(Stores.ROS2_JAZZY)
T = JAZZY.types
INF = math.inf


def rosbags_cdr(message, type_name: str, little_endian: bool = True) -> bytes:
    return bytes(JAZZY.serialize_cdr(message, type_name, little_endian=little_endian))


def header(t: float, frame_id: str):
    sec, nanosec = ros2.stamp(t)
    time = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    return T["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


# ---------------------------------------------------------------------- hashes and stamps
@pytest.mark.parametrize("ros_type", list(ros2.TYPES.values()), ids=lambda t: t.name)
def test_type_hash_is_the_one_rosbags_computes_for_jazzy(ros_type):
    assert JAZZY.hash_rihs01(ros_type.name) == ros_type.hash


def test_humble_range_has_another_hash_so_it_never_matches():
    humble = get_typestore(Stores.ROS2_HUMBLE)
    assert "variance" not in humble.types["sensor_msgs/msg/Range"].__dataclass_fields__
    assert humble.hash_rihs01("sensor_msgs/msg/Range") != ros2.RANGE.hash


@pytest.mark.parametrize("t, expected", [
    (0.0, (0, 0)), (0.5, (0, 500_000_000)), (12.25, (12, 250_000_000)),
    (1.9999999999, (2, 0)),            # nanosec rounds to 1e9: carried into sec
    (1.9999999994, (1, 999_999_999)),  # just below the carry
    (3.0000000004, (3, 0)), (3.000000001, (3, 1)),
])
def test_stamp_splits_seconds_and_carries_a_rounded_second(t, expected):
    assert ros2.stamp(t) == expected


def test_stamp_refuses_non_finite_time():
    for bad in (math.nan, INF, -INF):
        with pytest.raises(ValueError, match="finite"):
            ros2.stamp(bad)


# ---------------------------------------------------------------------- CDR golden bytes
def test_range_known_bytes():
    """The layout of ros2.md §2.1, checked in: 56 bytes with frame_id robot0/sonar/left."""
    data = ros2.encode_range(1.000000005, "robot0/sonar/left", INF, field_of_view=0.5,
                             min_range=0.02, max_range=4.0)
    assert data.hex() == ("00010000" "01000000" "05000000" "12000000"
                          "726f626f74302f736f6e61722f6c65667400"  # 17 chars and the NUL
                          "00" "00"  # radiation_type, one byte of padding to 4
                          "0000003f" "0ad7a33c" "00008040" "0000807f" "00000000")
    assert len(data) == 56


# frame ids of 0..8 characters put every padding case on the fields after the string
FRAMES = ["", "a", "ab", "abc", "abcd", "robot0/left", "robot_12/base_link", "abcdefgh"]


@pytest.mark.parametrize("frame_id", FRAMES)
@pytest.mark.parametrize("t, range_m", [(0.0, 1.25), (1.9999999999, INF), (7.5, -INF),
                                        (123.000000001, 0.3)])
def test_range_equals_rosbags(frame_id, t, range_m):
    message = T["sensor_msgs/msg/Range"](
        header=header(t, frame_id), radiation_type=ros2.ULTRASOUND, field_of_view=0.5236,
        min_range=0.3, max_range=3.0, range=range_m, variance=0.0)
    ours = ros2.encode_range(t, frame_id, range_m, field_of_view=0.5236, min_range=0.3,
                             max_range=3.0)
    assert ours == rosbags_cdr(message, ros2.RANGE.name)
    decoded = JAZZY.deserialize_cdr(ours, ros2.RANGE.name)
    if math.isfinite(range_m):
        assert decoded.range == pytest.approx(range_m)
    else:
        assert decoded.range == range_m  # ±inf survive float32 (REP-117)
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == ros2.stamp(t)


def test_range_infrared_and_variance_go_through():
    message = T["sensor_msgs/msg/Range"](
        header=header(2.0, "r/ir"), radiation_type=ros2.INFRARED, field_of_view=0.1,
        min_range=0.05, max_range=0.8, range=0.4, variance=0.01)
    assert ros2.encode_range(2.0, "r/ir", 0.4, field_of_view=0.1, min_range=0.05,
                             max_range=0.8, radiation_type=ros2.INFRARED, variance=0.01) \
        == rosbags_cdr(message, ros2.RANGE.name)


def odometry_message(t, child, x, y, theta, v, w, frame_id="map"):
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(theta / 2),
                                          w=math.cos(theta / 2))
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                       orientation=q)
    vec = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/Twist"](linear=vec(x=v, y=0.0, z=0.0),
                                         angular=vec(x=0.0, y=0.0, z=w))
    return T["nav_msgs/msg/Odometry"](
        header=header(t, frame_id), child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


# child frame ids of 0..8 characters put every padding case before the float64 fields
@pytest.mark.parametrize("child", ["", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg",
                                   "abcdefgh", "robot0/base_link"])
@pytest.mark.parametrize("t, x, y, theta, v, w", [
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (1.9999999999, 1.5, -2.25, math.pi / 3, 0.2, -0.5),
    (60.5, -3.0, 4.0, -math.pi, -0.1, 1.0),
])
def test_odometry_equals_rosbags(child, t, x, y, theta, v, w):
    ours = ros2.encode_odometry(t, child, x, y, theta, v, w)
    assert ours == rosbags_cdr(odometry_message(t, child, x, y, theta, v, w),
                               ros2.ODOMETRY.name)
    decoded = JAZZY.deserialize_cdr(ours, ros2.ODOMETRY.name)
    q = decoded.pose.pose.orientation
    assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) == pytest.approx(
        math.atan2(math.sin(theta), math.cos(theta)))
    assert decoded.header.frame_id == "map" and decoded.child_frame_id == child


@pytest.mark.parametrize("frame_id", ["odom", "ab", "world_frame", ""])
def test_odometry_in_another_frame_equals_rosbags(frame_id):
    ours = ros2.encode_odometry(2.5, "robot0/base_link", 1.0, 2.0, 0.5, 0.1, 0.2,
                                frame_id=frame_id)
    assert ours == rosbags_cdr(odometry_message(2.5, "robot0/base_link", 1.0, 2.0, 0.5, 0.1,
                                                0.2, frame_id), ros2.ODOMETRY.name)


def test_odometry_size_matches_the_notes():
    assert len(ros2.encode_odometry(1.0, "robot0/base_link", 1, 2, 0.3, 0.1, 0.2)) == 724


@pytest.mark.parametrize("t", [0.0, 1.9999999999, 1234.5678])
def test_clock_equals_rosbags(t):
    sec, nanosec = ros2.stamp(t)
    message = T["rosgraph_msgs/msg/Clock"](clock=T["builtin_interfaces/msg/Time"](
        sec=sec, nanosec=nanosec))
    assert ros2.encode_clock(t) == rosbags_cdr(message, ros2.CLOCK.name)
    assert len(ros2.encode_clock(t)) == 12


def tf_message(transforms):
    vec, quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    return T["tf2_msgs/msg/TFMessage"](transforms=[
        T["geometry_msgs/msg/TransformStamped"](
            header=header(tf.stamp, tf.parent), child_frame_id=tf.child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=vec(x=tf.x, y=tf.y, z=tf.z),
                rotation=quat(x=0.0, y=0.0, z=math.sin(tf.theta / 2),
                              w=math.cos(tf.theta / 2))))
        for tf in transforms])


@pytest.mark.parametrize("transforms", [
    [],
    [ros2.Transform(1.5, "map", "robot0/base_link", 1.0, 2.0, 0.5)],
    [ros2.Transform(1.9999999999, "map", "robot0/base_link", 1.0, 2.0, 0.5),
     ros2.Transform(1.9999999999, "robot0/base_link", "robot0/left", 0.1, 0.05, math.pi / 4,
                    z=0.2),
     ros2.Transform(1.9999999999, "robot0/base_link", "robot0/front_right_x", 0.1, -0.05,
                    -math.pi / 4)],
], ids=["empty", "one", "three"])
def test_tf_message_equals_rosbags(transforms):
    assert ros2.encode_tf(transforms) == rosbags_cdr(tf_message(transforms),
                                                     ros2.TF_MESSAGE.name)


@pytest.mark.parametrize("ranges, intensities", [
    ([], []), ([1.0, INF, -INF, 2.5, 0.3], []), ([0.5] * 7, [1.0] * 7)])
@pytest.mark.parametrize("frame_id", ["laser", "robot0/laser_front"])
def test_laser_scan_equals_rosbags(ranges, intensities, frame_id):
    message = T["sensor_msgs/msg/LaserScan"](
        header=header(3.25, frame_id), angle_min=-1.5, angle_max=1.5, angle_increment=0.01,
        time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=10.0,
        ranges=np.array(ranges, dtype=np.float32),
        intensities=np.array(intensities, dtype=np.float32))
    ours = ros2.encode_laser_scan(3.25, frame_id, ranges, angle_min=-1.5, angle_max=1.5,
                                  angle_increment=0.01, range_min=0.1, range_max=10.0,
                                  scan_time=0.1, intensities=intensities)
    assert ours == rosbags_cdr(message, ros2.LASER_SCAN.name)


# ---------------------------------------------------------------------- Twist
def twist_message(lx=0.0, ly=0.0, lz=0.0, ax=0.0, ay=0.0, az=0.0):
    vec = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/Twist"](linear=vec(x=lx, y=ly, z=lz),
                                        angular=vec(x=ax, y=ay, z=az))


def test_twist_encoder_equals_rosbags():
    assert ros2.encode_twist(0.2, -0.7, linear_y=1.0, linear_z=2.0, angular_x=3.0,
                             angular_y=4.0) == \
        rosbags_cdr(twist_message(0.2, 1.0, 2.0, 3.0, 4.0, -0.7), ros2.TWIST.name)
    assert len(ros2.encode_twist()) == 52


@pytest.mark.parametrize("little_endian", [True, False])
def test_twist_decoder_reads_what_rosbags_writes(little_endian):
    data = rosbags_cdr(twist_message(0.25, 9.0, 9.0, 9.0, 9.0, -1.5), ros2.TWIST.name,
                       little_endian=little_endian)
    assert ros2.decode_twist(data) == (0.25, -1.5)


def test_twist_round_trip_keeps_non_finite_values_for_the_caller_to_reject():
    assert ros2.decode_twist(ros2.encode_twist(0.3, 0.1)) == (0.3, 0.1)
    linear, angular = ros2.decode_twist(ros2.encode_twist(math.nan, INF))
    assert math.isnan(linear) and angular == INF


@pytest.mark.parametrize("payload, message", [
    (b"", "0 bytes, expected 52"),
    (ros2.CDR_HEADER, "4 bytes, expected 52"),
    (ros2.encode_twist(0.2, 0.1)[:51], "51 bytes, expected 52"),
    (b"\x00\x02\x00\x00" + bytes(48), "unknown CDR encapsulation 0002"),   # PL_CDR_BE
    (b"\x00\x07\x00\x00" + bytes(48), "unknown CDR encapsulation 0007"),   # XCDR2
    (b"\x01\x00\x00\x00" + bytes(48), "unknown CDR encapsulation 0100"),
])
def test_twist_decoder_refuses_bad_payloads_with_a_clear_error(payload, message):
    with pytest.raises(ros2.Ros2WireError, match=message):
        ros2.decode_twist(payload)


def test_twist_decoder_error_is_a_value_error():
    assert issubclass(ros2.Ros2WireError, ValueError)


# ---------------------------------------------------------------------- keys and tokens
def test_dds_names():
    assert ros2.RANGE.dds_name == "sensor_msgs::msg::dds_::Range_"
    assert ros2.TF_MESSAGE.dds_name == "tf2_msgs::msg::dds_::TFMessage_"
    assert ros2.CLOCK.dds_name == "rosgraph_msgs::msg::dds_::Clock_"


def test_topic_key_is_the_one_in_the_notes():
    assert ros2.topic_key(0, ros2.sonar_topic("robot0", "left"), ros2.RANGE) == (
        "0/robot0/sonar/left/sensor_msgs::msg::dds_::Range_/"
        "RIHS01_b42b62562e93cbfe9d42b82fe5994dfa3d63d7d5c90a317981703f7388adff3a")
    assert ros2.topic_key(7, "/clock", ros2.CLOCK) == (
        "7/clock/rosgraph_msgs::msg::dds_::Clock_/"
        "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564")
    assert ros2.topic_key(0, ros2.cmd_vel_topic("robot0"), ros2.TWIST).startswith(
        "0/robot0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16")


def test_topic_names():
    assert ros2.sonar_topic("robot0", "left") == "/robot0/sonar/left"
    assert ros2.odom_topic("r_1") == "/r_1/odom"
    assert ros2.cmd_vel_topic("robot0") == "/robot0/cmd_vel"
    assert ros2.base_frame("robot0") == "robot0/base_link"
    assert ros2.sensor_frame("robot0", "left") == "robot0/left"


@pytest.mark.parametrize("robot_id", ["robot-1", "0bot", "r.1", "a__b", ""])
def test_robot_ids_that_are_not_ros_names_are_refused_in_one_line(robot_id):
    """wallsim ids may hold '-', '.', a leading digit: ROS names may not."""
    assert not ros2.valid_ros_token(robot_id)
    with pytest.raises(WallsimError, match="not a fully qualified ROS 2 topic name") as err:
        ros2.odom_topic(robot_id)
    assert "\n" not in str(err.value)


def test_mangle():
    assert ros2.mangle("/") == "%"
    assert ros2.mangle("/robot0/cmd_vel") == "%robot0%cmd_vel"
    assert ros2.mangle("wallsim") == "wallsim"


STRING = ros2.RosType("std_msgs/msg/String",
                      "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")


def test_tokens_reproduce_rmw_zenoh_design_examples():
    """The examples of rmw_zenoh's docs/design.md, §Graph Cache, byte for byte."""
    assert JAZZY.hash_rihs01(STRING.name) == STRING.hash
    assert ros2.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener") == \
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    assert ros2.endpoint_token(
        2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, 10, ros2.SUBSCRIPTION, "listener",
        "/chatter", STRING) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        "std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,")
    assert ros2.endpoint_token(
        2, "8b20917502ee955ac4476e0266340d5c", 0, 10, ros2.PUBLISHER, "talker", "/chatter",
        STRING, ros2.qos_chunk(depth=7)) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        "std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")


def test_wallsim_tokens():
    zid = "59249a02b0fcaddba8718b94ae7db0a0"
    assert ros2.node_token(0, zid, 0, "wallsim") == f"@ros2_lv/0/{zid}/0/0/NN/%/%/wallsim"
    assert ros2.endpoint_token(0, zid, 0, 3, ros2.PUBLISHER, "wallsim", "/robot0/sonar/left",
                               ros2.RANGE) == (
        f"@ros2_lv/0/{zid}/0/3/MP/%/%/wallsim/%robot0%sonar%left/"
        "sensor_msgs::msg::dds_::Range_/"
        "RIHS01_b42b62562e93cbfe9d42b82fe5994dfa3d63d7d5c90a317981703f7388adff3a/::,10:,:,:,,")
    with pytest.raises(ValueError, match="kind"):
        ros2.endpoint_token(0, zid, 0, 3, "NN", "wallsim", "/tf", ros2.TF_MESSAGE)


@pytest.mark.parametrize("kwargs, chunk", [
    ({}, "::,10:,:,:,,"),
    ({"depth": 42}, "::,:,:,:,,"),                      # every field at rmw_zenoh's default
    ({"reliability": ros2.BEST_EFFORT, "depth": 5}, "2::,5:,:,:,,"),
    ({"durability": ros2.TRANSIENT_LOCAL, "depth": 1}, ":1:,1:,:,:,,"),
    ({"history": ros2.KEEP_ALL}, "::2,10:,:,:,,"),
])
def test_qos_chunk(kwargs, chunk):
    assert ros2.qos_chunk(**kwargs) == chunk


# ---------------------------------------------------------------------- GID and attachment
# Values of the reference C implementation (python-xxhash 4.1.0, xxh3_128_intdigest), one per
# code path: 0, 1-3, 4-8, 9-16, 17-128, 129-240 bytes and the long (> 240) loop.
XXH3_VECTORS = {
    b"": 0x99AA06D3014798D86001C324468D497F,
    b"a": 0xA96FAF705AF16834E6C632B61E964E1F,
    b"abc": 0x06B05AB6733A618578AF5F94892F3950,
    b"abcd": 0x8D6B60383DFA90C21BE79EECD1B1353D,
    b"abcdefgh": 0xDAC23237AF37353342B702B313880F12,
    b"abcdefghijkl": 0xD5C1C71E1EF3A2B6CA41A0E8A26EF9E2,
    b"@ros2_lv/0/59249a02b0fcaddba8718b94ae7db0a0/0/0/NN/%/%/wallsim":
        0xEC28CF95807DD219252E10B0812C9CE8,
    bytes(range(200)): 0xCB0395310643BA0EDD97E9AF3609D9F5,
    bytes(range(256)) * 5: 0xD92AB3A1CB0542A74844B009E164352E,
}


def test_xxh3_matches_the_reference_implementation():
    xxhash = pytest.importorskip("xxhash")  # optional cross-check over every length range
    for n in [*range(0, 300), 1023, 1024, 1025, 2048, 4097]:
        data = bytes((i * 31 + n) & 0xFF for i in range(n))
        low, high = xxh3_128(data)
        assert (high << 64) | low == xxhash.xxh3_128_intdigest(data), n


def test_xxh3_known_values():
    for data, expected in XXH3_VECTORS.items():
        low, high = xxh3_128(data)
        assert (high << 64) | low == expected, data


def test_gid_is_xxh3_of_the_token_low_half_first():
    token = "@ros2_lv/0/59249a02b0fcaddba8718b94ae7db0a0/0/0/NN/%/%/wallsim"
    gid = ros2.entity_gid(token)
    low, high = xxh3_128(token.encode())
    assert gid == struct.pack("<QQ", low, high) == xxh3_128_le(token.encode())
    assert len(gid) == 16 and ros2.entity_gid(token + "x") != gid


def test_attachment_layout():
    gid = bytes(range(16))
    data = ros2.attachment(7, gid, time_ns=1_700_000_000_123_456_789)
    assert len(data) == ros2.ATTACHMENT_SIZE == 33
    assert data == (struct.pack("<q", 7) + struct.pack("<q", 1_700_000_000_123_456_789)
                    + b"\x10" + gid)
    with pytest.raises(ValueError, match="16 bytes"):
        ros2.attachment(1, b"short", time_ns=0)


@pytest.mark.parametrize("text, expected", [(None, 0), ("", 0), ("0", 0), ("42", 42),
                                            (" 7 ", 7)])
def test_domain_id(text, expected):
    assert ros2.domain_id_from(text) == expected


@pytest.mark.parametrize("text", ["-1", "x", "1.5", "0x10", "²"])
def test_bad_domain_id_is_a_one_line_error_naming_its_source(text):
    with pytest.raises(WallsimError, match=r"^--ros-domain-id: expected a non-negative"):
        ros2.domain_id_from(text, "--ros-domain-id")


def test_default_domain_id_reads_the_environment(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "5")
    assert ros2.default_domain_id() == 5
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert ros2.default_domain_id() == 0
    monkeypatch.setenv("ROS_DOMAIN_ID", "five")
    with pytest.raises(WallsimError, match="^ROS_DOMAIN_ID: "):
        ros2.default_domain_id()


def test_one_key_expression_covers_every_robots_cmd_vel():
    import zenoh  # key expressions only: no session
    everyone = zenoh.KeyExpr(ros2.cmd_vel_key_all(4))
    for robot_id in ("robot0", "r_1", "Alpha"):
        key = ros2.topic_key(4, ros2.cmd_vel_topic(robot_id), ros2.TWIST)
        assert everyone.intersects(zenoh.KeyExpr(key))
        assert ros2.robot_id_of(key) == robot_id
    for other in (ros2.topic_key(0, ros2.cmd_vel_topic("robot0"), ros2.TWIST),   # domain
                  ros2.topic_key(4, ros2.odom_topic("robot0"), ros2.ODOMETRY),
                  ros2.topic_key(4, "/a/b/cmd_vel", ros2.TWIST)):               # namespaced
        assert not everyone.intersects(zenoh.KeyExpr(other))
