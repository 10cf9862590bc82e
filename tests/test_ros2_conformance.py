"""The conformance reader (tests/ros2_conformance.py) accepts what common/ros2.py writes, and
refuses what an rmw_zenoh receiver would refuse."""

from __future__ import annotations

import pytest

from common import ros2
import ros2_conformance as rc

ZID = "59249a02b0fcaddba8718b94ae7db0a0"
HASH = "RIHS01_" + "ab" * 32


def wallsim_tokens():
    yield ros2.node_token(0, ZID, 0, "wallsim")
    yield ros2.node_token(42, ZID, 5, "wallsim", namespace="/sim", enclave="/secure/a")
    for i, (kind, topic, ros_type) in enumerate([
            (ros2.PUBLISHER, ros2.sonar_topic("robot0", "left"), ros2.RANGE),
            (ros2.PUBLISHER, ros2.odom_topic("robot0"), ros2.ODOMETRY),
            (ros2.SUBSCRIPTION, ros2.cmd_vel_topic("robot0"), ros2.TWIST),
            (ros2.PUBLISHER, ros2.TF_TOPIC, ros2.TF_MESSAGE),
            (ros2.PUBLISHER, ros2.CLOCK_TOPIC, ros2.CLOCK)], start=1):
        yield ros2.endpoint_token(0, ZID, 0, i, kind, "wallsim", topic, ros_type)


@pytest.mark.parametrize("token", list(wallsim_tokens()))
def test_every_wallsim_token_parses(token):
    entity = rc.parse_token(token)
    assert entity.zid == ZID and entity.node_name == "wallsim"
    if entity.kind != "NN":
        assert entity.qos["reliability"] == 1 and entity.qos["durability"] == 2
        assert entity.qos["history"] == 1 and entity.qos["depth"] == 10
        assert entity.qos["deadline"] == entity.qos["lifespan"] == rc.INFINITE


def test_the_parsed_endpoint_gives_back_the_topic_key_and_type():
    topic = ros2.sonar_topic("robot0", "left")
    entity = rc.parse_token(ros2.endpoint_token(3, ZID, 0, 1, ros2.PUBLISHER, "wallsim",
                                                topic, ros2.RANGE))
    assert (entity.domain_id, entity.kind, entity.topic) == (3, "MP", "/robot0/sonar/left")
    assert (entity.type_name, entity.type_hash) == (ros2.RANGE.dds_name, ros2.RANGE.hash)
    assert (entity.namespace, entity.enclave) == ("/", "/")
    assert rc.topic_key_of(entity) == ros2.topic_key(3, topic, ros2.RANGE)


def test_namespace_and_enclave_are_demangled():
    entity = rc.parse_token(ros2.node_token(1, ZID, 2, "n", namespace="/a/b", enclave="/e"))
    assert (entity.namespace, entity.enclave, entity.node_id, entity.entity_id) == \
        ("/a/b", "/e", "2", "2")


@pytest.mark.parametrize("kwargs", [
    {}, {"depth": 42}, {"reliability": ros2.BEST_EFFORT, "depth": 5},
    {"durability": ros2.TRANSIENT_LOCAL, "history": ros2.KEEP_ALL, "depth": 1}])
def test_qos_chunks_parse_back_to_what_was_written(kwargs):
    qos = rc.parse_qos(ros2.qos_chunk(**kwargs))
    expected = {"reliability": 1, "durability": 2, "history": 1, "depth": 10, **kwargs}
    assert {k: qos[k] for k in expected} == expected


def test_qos_empty_fields_are_rmw_zenoh_defaults():
    assert rc.parse_qos("::,:,:,:,,") == rc.DEFAULT_QOS
    assert rc.parse_qos("2:1:2,5:1,2:3,4:3,5,6") == {
        "reliability": 2, "durability": 1, "history": 2, "depth": 5, "deadline": (1, 2),
        "lifespan": (3, 4), "liveliness": 3, "lease": (5, 6)}


GOOD_MP = (f"@ros2_lv/0/{ZID}/0/1/MP/%/%/wallsim/%robot0%odom/nav_msgs::msg::dds_::Odometry_/"
           f"{HASH}/::,10:,:,:,,")
GOOD_NN = f"@ros2_lv/0/{ZID}/0/0/NN/%/%/wallsim"


def test_the_good_examples_are_good():
    rc.parse_token(GOOD_MP)
    rc.parse_token(GOOD_NN)


@pytest.mark.parametrize("token, why", [
    (f"@ros2_lv/0/{ZID}/0/0/NN/%/%", "8 chunks"),
    (GOOD_NN.replace("/%/%/", "/%//"), "empty chunk"),
    (GOOD_NN + "/", "empty chunk"),
    (GOOD_NN.replace("@ros2_lv", "@ros_lv"), "admin space"),
    (GOOD_NN.replace("@ros2_lv", "ros2_lv"), "admin space"),
    (GOOD_NN.replace("/NN/", "/XX/"), "kind"),
    (GOOD_NN.replace("/NN/", "/nn/"), "kind"),
    (GOOD_NN.replace("@ros2_lv/0/", "@ros2_lv/x/"), "domain"),
    (GOOD_MP.rsplit("/", 1)[0], "12 chunks for a MP"),            # no QoS chunk
    (GOOD_NN.replace("/NN/", "/MS/"), "9 chunks for a MS"),       # endpoint without topic
    (GOOD_MP.replace("::,10:,:,:,,", "::,10"), "':'-fields"),
    (GOOD_MP.replace("::,10:,:,:,,", ":::,:,:,,"), "history"),    # no ',' in history
    (GOOD_MP.replace("::,10:,:,:,,", "::,10:,:,:,"), "liveliness"),
    (GOOD_MP.replace("::,10:,:,:,,", "9::,10:,:,:,,"), "reliability"),
    (GOOD_MP.replace("::,10:,:,:,,", ":9:,10:,:,:,,"), "durability"),
    (GOOD_MP.replace("::,10:,:,:,,", "::9,10:,:,:,,"), "history"),
    (GOOD_MP.replace("::,10:,:,:,,", "::,ten:,:,:,,"), "depth"),
    (GOOD_MP.replace("::,10:,:,:,,", "::,10x:,:,:,,"), "depth"),
    (GOOD_MP.replace("::,10:,:,:,,", "::,10:,:,:2,,"), "liveliness"),  # MANUAL_BY_NODE
])
def test_tokens_that_rmw_zenoh_refuses_are_refused(token, why):
    with pytest.raises(rc.ConformanceError, match=why):
        rc.parse_token(token, strict=False)
    with pytest.raises(rc.ConformanceError):
        rc.parse_token(token)


@pytest.mark.parametrize("token, why", [
    (GOOD_NN + "/extra", "10 chunks"),
    (GOOD_MP + "/extra", "14 chunks"),
    (GOOD_NN.replace(ZID, ZID.upper()), "lowercase hex"),
    (GOOD_NN.replace("/0/0/NN/", "/0/1/NN/"), "repeats its node id"),
    (GOOD_NN.replace("/0/0/NN/", "/a/a/NN/"), "decimal"),
    (GOOD_MP.replace("%robot0%odom", "robot0%odom"), "fully qualified"),
    (GOOD_MP.replace("nav_msgs::msg::dds_::Odometry_", "nav_msgs%msg%Odometry"), "DDS type"),
    (GOOD_MP.replace(HASH, "TypeHashNotSupported"), "RIHS01"),    # Humble's rmw_zenoh
    (GOOD_MP.replace("::,10:", "::,+10:"), "decimal"),
])
def test_wallsim_strict_rules_refuse_what_rmw_zenoh_would_let_through(token, why):
    rc.parse_token(token, strict=False)
    with pytest.raises(rc.ConformanceError, match=why):
        rc.parse_token(token)


# ---------------------------------------------------------------------- attachments
GID = bytes(range(100, 116))


def test_wallsim_attachment_reads_back():
    data = ros2.attachment(12, GID, time_ns=1_700_000_000_000_000_001)
    assert rc.read_attachment(data) == (12, 1_700_000_000_000_000_001, GID)


def test_attachment_with_current_time_and_large_seq():
    data = ros2.attachment(2**62, GID)
    seq, stamp, gid = rc.read_attachment(data)
    assert seq == 2**62 and stamp > 1_600_000_000 * 10**9 and gid == GID


@pytest.mark.parametrize("data, why", [
    (None, "missing"),
    (b"", "too short"),
    (bytes(16), "too short"),
    (bytes(16) + b"\x0f" + bytes(15), "length 15"),
    (bytes(16) + b"\x11" + bytes(17), "length 17"),
    (bytes(16) + b"\x10" + bytes(15), "15 GID bytes"),
    (bytes(16) + b"\x90", "cut short"),                 # LEB128 continuation with no end
])
def test_bad_attachments_are_refused(data, why):
    with pytest.raises(rc.ConformanceError, match=why):
        rc.read_attachment(data, strict=False)


def test_trailing_bytes_pass_rmw_zenoh_but_not_wallsim_rules():
    data = ros2.attachment(1, GID, time_ns=5) + b"\x00"
    assert rc.read_attachment(data, strict=False).gid == GID
    with pytest.raises(rc.ConformanceError, match="34 bytes, expected 33"):
        rc.read_attachment(data)
    # a two-byte LEB128 for 16 is legal for zenoh's reader, and 34 bytes long
    long_length = bytes(16) + b"\x90\x00" + GID
    assert rc.read_attachment(long_length, strict=False).gid == GID
    with pytest.raises(rc.ConformanceError):
        rc.read_attachment(long_length)


def test_cdr_header_check():
    rc.check_cdr(ros2.encode_clock(1.0))
    rc.check_cdr(ros2.encode_twist())
    for bad in (b"", b"\x00\x01", b"\x01\x00\x00\x00" + bytes(8), b"\x00\x07\x00\x00"):
        with pytest.raises(rc.ConformanceError, match="CDR header"):
            rc.check_cdr(bad)
