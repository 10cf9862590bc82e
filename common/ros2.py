"""rmw_zenoh's wire format, so that ROS 2 (Jazzy and later) tools see wallsim with no bridge.

rmw_zenoh maps ROS 2 onto plain Zenoh (see docs/ros2.md, and the team's notes for sources):

- a topic is the key ``<domain>/<topic without outer '/'>/<dds type>/<RIHS01 hash>`` whose
  payload is CDR (XCDR1, little-endian: header ``00 01 00 00``, alignment counted from the
  byte after it) and whose attachment is 33 bytes: ``int64 seq, int64 source time (ns),
  LEB128 length 16, 16-byte GID``. rmw_zenoh drops samples without it;
- the ROS graph is a set of liveliness tokens, one per node (``NN``) and one per publisher
  (``MP``) or subscription (``MS``); undeclaring a token removes the entity from the graph.

This module has the pure parts (type table, keys, tokens, QoS chunk, GIDs, attachment, CDR
encoders and the Twist decoder: ``struct`` only) and a small object layer (``Ros2Node``) that
declares them on a session the caller already has. Only Jazzy's message layouts and hashes are
supported: Humble's Range has no ``variance`` and Humble's rmw_zenoh sends no type hash.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import re
import struct
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

from common.errors import WallsimError
from common.xxh3 import xxh3_128_le

# ---------------------------------------------------------------------- type table


class RosType(NamedTuple):
    """A ROS 2 message type: its name (``pkg/msg/Name``) and its Jazzy RIHS01 type hash."""

    name: str
    hash: str

    @property
    def dds_name(self) -> str:
        """The DDS name rmw_zenoh puts in keys and tokens: ``pkg::msg::dds_::Name_``."""
        package, kind, short = self.name.split("/")
        return f"{package}::{kind}::dds_::{short}_"


# Hashes from rosbags' Jazzy store (tests/test_ros2_wire.py recomputes them); the Kilted
# store gives the same values.
RANGE = RosType("sensor_msgs/msg/Range",
                "RIHS01_b42b62562e93cbfe9d42b82fe5994dfa3d63d7d5c90a317981703f7388adff3a")
LASER_SCAN = RosType("sensor_msgs/msg/LaserScan",
                     "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828")
TWIST = RosType("geometry_msgs/msg/Twist",
                "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a")
ODOMETRY = RosType("nav_msgs/msg/Odometry",
                   "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0")
CLOCK = RosType("rosgraph_msgs/msg/Clock",
                "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564")
TF_MESSAGE = RosType("tf2_msgs/msg/TFMessage",
                     "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087")
TYPES = {t.name: t for t in (RANGE, LASER_SCAN, TWIST, ODOMETRY, CLOCK, TF_MESSAGE)}

ULTRASOUND, INFRARED = 0, 1  # sensor_msgs/Range radiation types

# ---------------------------------------------------------------------- names

# A ROS 2 name token: a letter or '_' first, then letters, digits, '_' (no '__', no '-', no '.').
_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def valid_ros_token(token: str) -> bool:
    """Whether ``token`` can be one '/'-separated part of a ROS 2 name (a robot id, a sensor)."""
    return bool(_NAME_TOKEN.fullmatch(token)) and "__" not in token


def _check_topic(topic: str) -> str:
    parts = topic.split("/")
    if not topic.startswith("/") or not all(valid_ros_token(p) for p in parts[1:]):
        raise WallsimError(topic, "not a fully qualified ROS 2 topic name: '/' then tokens of "
                           "letters, digits and '_' (not starting with a digit, no '__')")
    return topic


def sonar_topic(robot_id: str, sensor: str) -> str:
    return _check_topic(f"/{robot_id}/sonar/{sensor}")


def laser_topic(robot_id: str, laser: str) -> str:
    return _check_topic(f"/{robot_id}/scan/{laser}")


def odom_topic(robot_id: str) -> str:
    return _check_topic(f"/{robot_id}/odom")


def cmd_vel_topic(robot_id: str) -> str:
    return _check_topic(f"/{robot_id}/cmd_vel")


TF_TOPIC = "/tf"
CLOCK_TOPIC = "/clock"
MAP_FRAME = "map"


def base_frame(robot_id: str) -> str:
    return f"{robot_id}/base_link"


def sensor_frame(robot_id: str, sensor: str) -> str:
    """The frame of a sonar: the same ``<id>/<sensor>`` as wallsim's own Range frame_id."""
    return f"{robot_id}/{sensor}"


def domain_id_from(text: str | None, source: str = "ROS_DOMAIN_ID") -> int:
    """A ROS domain id from a flag or the environment (unset or empty: 0), or a one-line error."""
    if text is None or not text.strip():
        return 0
    if not re.fullmatch(r"[0-9]+", text.strip()):
        raise WallsimError(source, f"expected a non-negative integer ROS domain id, got {text!r}")
    return int(text)


def default_domain_id() -> int:
    """``$ROS_DOMAIN_ID``, else 0: what ROS 2 nodes started in the same shell use."""
    return domain_id_from(os.environ.get("ROS_DOMAIN_ID"))


def mangle(name: str) -> str:
    """A name as one key chunk of a liveliness token: every '/' becomes '%'."""
    return name.replace("/", "%")


def topic_key(domain_id: int, topic: str, ros_type: RosType) -> str:
    """The Zenoh key of a topic's data, e.g. ``0/robot0/odom/nav_msgs::msg::dds_::...``."""
    return f"{int(domain_id)}/{_check_topic(topic).strip('/')}/{ros_type.dds_name}/{ros_type.hash}"


def cmd_vel_key_all(domain_id: int) -> str:
    """One key expression for every robot's ``/<id>/cmd_vel`` (a single Zenoh subscriber)."""
    return f"{int(domain_id)}/*/cmd_vel/{TWIST.dds_name}/{TWIST.hash}"


def robot_id_of(key: str) -> str:
    """The robot id in a ``/<id>/...`` topic's data key (its second chunk)."""
    return str(key).split("/", 2)[1]


# ---------------------------------------------------------------------- QoS chunk

RELIABLE, BEST_EFFORT = 1, 2           # rmw_qos_reliability_policy_e
TRANSIENT_LOCAL, VOLATILE = 1, 2       # rmw_qos_durability_policy_e
KEEP_LAST, KEEP_ALL = 1, 2             # rmw_qos_history_policy_e
# rmw_zenoh leaves a field empty when it equals its own default (qos.cpp).
_ZENOH_DEFAULTS = {"reliability": RELIABLE, "durability": VOLATILE, "history": KEEP_LAST,
                   "depth": 42}


def qos_chunk(reliability: int = RELIABLE, durability: int = VOLATILE,
              history: int = KEEP_LAST, depth: int = 10) -> str:
    """The QoS chunk of an endpoint token (``qos_to_keyexpr``): the default is ``::,10:,:,:,,``.

    ``<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>``;
    deadline, lifespan and liveliness are always rmw_zenoh's defaults (infinite, automatic).
    RELIABLE + VOLATILE is compatible with every subscriber but TRANSIENT_LOCAL ones, so the
    graph's matched counts (``ros2 topic info``) see wallsim's endpoints as matching.
    """
    values = {"reliability": reliability, "durability": durability, "history": history,
              "depth": depth}
    field = {k: "" if v == _ZENOH_DEFAULTS[k] else str(int(v)) for k, v in values.items()}
    return (f"{field['reliability']}:{field['durability']}:{field['history']},{field['depth']}"
            ":,:,:,,")


DEFAULT_QOS = qos_chunk()

# ---------------------------------------------------------------------- tokens

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"


def node_token(domain_id: int, zid: str, node_id: int, name: str, namespace: str = "/",
               enclave: str = "/") -> str:
    """``@ros2_lv/<domain>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<name>``."""
    return "/".join((ADMIN_SPACE, str(int(domain_id)), zid, str(node_id), str(node_id), NODE,
                     mangle(enclave), mangle(namespace), mangle(name)))


def endpoint_token(domain_id: int, zid: str, node_id: int, entity_id: int, kind: str,
                   node_name: str, topic: str, ros_type: RosType, qos: str = DEFAULT_QOS,
                   namespace: str = "/", enclave: str = "/") -> str:
    """The 13-chunk token of a publisher (``MP``) or subscription (``MS``) of a node."""
    if kind not in (PUBLISHER, SUBSCRIPTION):
        raise ValueError(f"endpoint kind must be {PUBLISHER!r} or {SUBSCRIPTION!r}, not {kind!r}")
    return "/".join((ADMIN_SPACE, str(int(domain_id)), zid, str(node_id), str(entity_id), kind,
                     mangle(enclave), mangle(namespace), mangle(node_name),
                     mangle(_check_topic(topic)), mangle(ros_type.dds_name),
                     mangle(ros_type.hash), qos))


def entity_gid(token_key: str) -> bytes:
    """An entity's 16-byte GID, derived as rmw_zenoh does: XXH3-128 of its token key.

    The bytes are low64 then high64, little-endian (``liveliness_utils.cpp``). ``common.xxh3``
    is checked against the reference XXH3; rmw_zenoh's copy is the reference's portable path.
    """
    return xxh3_128_le(token_key.encode("utf-8"))


# ---------------------------------------------------------------------- attachment

_ATTACHMENT = struct.Struct("<qqB")
ATTACHMENT_SIZE = _ATTACHMENT.size + 16  # 33


def attachment(seq: int, gid: bytes, time_ns: int | None = None) -> bytes:
    """The 33-byte attachment of a sample: seq, source time (ns since the epoch), len 16, gid."""
    if len(gid) != 16:
        raise ValueError(f"a GID has 16 bytes, not {len(gid)}")
    return _ATTACHMENT.pack(seq, time.time_ns() if time_ns is None else time_ns, 16) + gid


# ---------------------------------------------------------------------- CDR

CDR_HEADER = b"\x00\x01\x00\x00"  # CDR_LE, options 0


class Ros2WireError(ValueError):
    """A ROS 2 payload that cannot be decoded (too short, unknown encapsulation)."""


def stamp(t: float) -> tuple[int, int]:
    """Seconds as builtin_interfaces/Time ``(sec, nanosec)``; nanosec rounding to 1e9 carries."""
    if not math.isfinite(t):
        raise ValueError(f"a stamp must be finite, not {t}")
    sec = math.floor(t)
    nanosec = round((t - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), int(nanosec)


@functools.lru_cache(maxsize=4096)
def _string_chunk(text: str) -> bytes:
    """A CDR string (uint32 length with the NUL, bytes, NUL), for frame ids used again and again."""
    data = text.encode("utf-8") + b"\x00"
    return struct.pack("<I", len(data)) + data


class _Cdr:
    """A little-endian XCDR1 writer: each primitive aligned to its size after the header."""

    __slots__ = ("buffer",)

    def __init__(self) -> None:
        self.buffer = bytearray(CDR_HEADER)

    def put(self, fmt: str, align: int, *values) -> None:
        self.buffer += bytes(-(len(self.buffer) - 4) % align)
        self.buffer += struct.pack("<" + fmt, *values)

    def string(self, text: str) -> None:
        self.buffer += bytes(-(len(self.buffer) - 4) % 4)
        self.buffer += _string_chunk(text)  # the length counts the NUL

    def header(self, t: float, frame_id: str) -> None:
        self.put("iI", 4, *stamp(t))
        self.string(frame_id)

    def floats32(self, values: Iterable[float]) -> None:
        values = list(values)
        self.put(f"I{len(values)}f", 4, len(values), *values)

    def finish(self) -> bytes:
        return bytes(self.buffer)


_ZERO_COVARIANCE = (0.0,) * 36
_TIME = struct.Struct("<iI")
_RANGE_TAIL = struct.Struct("<5f")


def encode_range(t: float, frame_id: str, range_m: float, *, field_of_view: float,
                 min_range: float, max_range: float, radiation_type: int = ULTRASOUND,
                 variance: float = 0.0) -> bytes:
    """sensor_msgs/msg/Range (Jazzy: ends with ``variance``); ±inf ranges go through (REP-117)."""
    # the hot path (one per reading): Header, uint8, padding to 4, then five float32
    frame = _string_chunk(frame_id)
    after = 8 + len(frame) + 1
    return b"".join((CDR_HEADER, _TIME.pack(*stamp(t)), frame, bytes((radiation_type,)),
                     bytes(-after % 4), _RANGE_TAIL.pack(field_of_view, min_range, max_range,
                                                         range_m, variance)))


def encode_laser_scan(t: float, frame_id: str, ranges: Iterable[float], *, angle_min: float,
                      angle_max: float, angle_increment: float, range_min: float,
                      range_max: float, time_increment: float = 0.0, scan_time: float = 0.0,
                      intensities: Iterable[float] = ()) -> bytes:
    """sensor_msgs/msg/LaserScan."""
    cdr = _Cdr()
    cdr.header(t, frame_id)
    cdr.put("7f", 4, angle_min, angle_max, angle_increment, time_increment, scan_time,
            range_min, range_max)
    cdr.floats32(ranges)
    cdr.floats32(intensities)
    return cdr.finish()


def yaw_quaternion(theta: float) -> tuple[float, float, float, float]:
    """A rotation by ``theta`` about z as ``(x, y, z, w)``."""
    return 0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0)


_ODOMETRY_TAIL = struct.Struct("<85d")  # pose (7), covariance (36), twist (6), covariance (36)


def encode_odometry(t: float, child_frame_id: str, x: float, y: float, theta: float,
                    linear_x: float, angular_z: float, frame_id: str = MAP_FRAME) -> bytes:
    """nav_msgs/msg/Odometry: pose in ``frame_id``, twist in the body frame, zero covariances."""
    # the hot path (one per robot and odometry tick): Header, string, padding to 8, 85 float64
    frame, child = _string_chunk(frame_id), _string_chunk(child_frame_id)
    pad_child = bytes(-(8 + len(frame)) % 4)
    after = 8 + len(frame) + len(pad_child) + len(child)
    return b"".join((CDR_HEADER, _TIME.pack(*stamp(t)), frame, pad_child, child,
                     bytes(-after % 8),
                     _ODOMETRY_TAIL.pack(x, y, 0.0, *yaw_quaternion(theta), *_ZERO_COVARIANCE,
                                         linear_x, 0.0, 0.0, 0.0, 0.0, angular_z,
                                         *_ZERO_COVARIANCE)))


def encode_clock(t: float) -> bytes:
    """rosgraph_msgs/msg/Clock."""
    cdr = _Cdr()
    cdr.put("iI", 4, *stamp(t))
    return cdr.finish()


class Transform(NamedTuple):
    """One geometry_msgs/TransformStamped of a planar world: ``child`` seen from ``parent``."""

    stamp: float
    parent: str
    child: str
    x: float
    y: float
    theta: float
    z: float = 0.0


def encode_tf(transforms: Iterable[Transform]) -> bytes:
    """tf2_msgs/msg/TFMessage: a sequence of TransformStamped."""
    transforms = list(transforms)
    cdr = _Cdr()
    cdr.put("I", 4, len(transforms))
    for tf in transforms:
        cdr.header(tf.stamp, tf.parent)
        cdr.string(tf.child)
        cdr.put("7d", 8, tf.x, tf.y, tf.z, *yaw_quaternion(tf.theta))
    return cdr.finish()


def encode_twist(linear_x: float = 0.0, angular_z: float = 0.0, *, linear_y: float = 0.0,
                 linear_z: float = 0.0, angular_x: float = 0.0, angular_y: float = 0.0) -> bytes:
    """geometry_msgs/msg/Twist (for tests and clients: the server only decodes it)."""
    return CDR_HEADER + struct.pack("<6d", linear_x, linear_y, linear_z, angular_x, angular_y,
                                    angular_z)


_TWIST_SIZE = 4 + 48


def decode_twist(payload: bytes) -> tuple[float, float]:
    """``(linear.x, angular.z)`` of a CDR Twist; the caller rejects non-finite values.

    Both CDR byte orders are read (the encapsulation id says which); a payload shorter than a
    Twist or with another encapsulation raises ``Ros2WireError``.
    """
    if len(payload) < _TWIST_SIZE:
        raise Ros2WireError(f"Twist: {len(payload)} bytes, expected {_TWIST_SIZE} "
                            "(a 4-byte CDR header and 6 float64)")
    if payload[0] != 0 or payload[1] not in (0, 1):
        raise Ros2WireError(f"Twist: unknown CDR encapsulation {bytes(payload[:2]).hex()} "
                            "(expected 0001 little- or 0000 big-endian)")
    values = struct.unpack_from("<6d" if payload[1] else ">6d", payload, 4)
    return values[0], values[5]


# ---------------------------------------------------------------------- object layer

_ids_lock = threading.Lock()
_ids: dict[str, itertools.count] = {}  # per session (zid), like rmw_zenoh's per-context counter


def _next_id(zid: str) -> int:
    with _ids_lock:
        return next(_ids.setdefault(zid, itertools.count()))


class Ros2Publisher:
    """A Zenoh publisher on a topic key plus its ``MP`` token; ``put`` adds the attachment.

    ``matched`` says whether any subscriber (ROS or not) matches the key, so a caller can skip
    encoding for topics nobody reads; ``zenoh_publisher`` is the Zenoh publisher itself (for
    its matching listener). ``put`` may be called from several threads.
    """

    def __init__(self, node: Ros2Node, topic: str, ros_type: RosType, qos: str) -> None:
        self.node, self.topic, self.type = node, topic, ros_type
        self.entity_id = _next_id(node.zid)
        self.key = topic_key(node.domain_id, topic, ros_type)
        self.token_key = endpoint_token(node.domain_id, node.zid, node.node_id, self.entity_id,
                                        PUBLISHER, node.name, topic, ros_type, qos,
                                        node.namespace, node.enclave)
        self.gid = entity_gid(self.token_key)
        self._seq = itertools.count(1)  # rmw_zenoh starts at 1; a gap reads as a lost message
        self.zenoh_publisher = node.session.declare_publisher(self.key)
        self._token = node.session.liveliness().declare_token(self.token_key)

    @property
    def matched(self) -> bool:
        return self.zenoh_publisher.matching_status.matching

    def put(self, cdr: bytes, time_ns: int | None = None) -> None:
        self.zenoh_publisher.put(cdr, attachment=attachment(next(self._seq), self.gid, time_ns))

    def undeclare(self) -> None:
        """Remove the token (the topic leaves the ROS graph), then the publisher."""
        if self.node._forget(self):
            self._token.undeclare()
            self.zenoh_publisher.undeclare()


class Ros2Subscriber:
    """A Zenoh subscriber on a topic key plus its ``MS`` token.

    ``handler`` is whatever ``session.declare_subscriber`` takes (a callback receiving
    ``zenoh.Sample``, or a channel such as ``zenoh.handlers.RingChannel``); ``recv`` and
    ``try_recv`` reach a channel. Samples are raw: decode the payload, and check the
    attachment if you need it (rmw_zenoh publishers always send one).

    ``handler=None`` declares the token only: the caller receives the samples another way,
    e.g. one subscriber on ``cmd_vel_key_all`` for every robot instead of one (and one
    callback thread) per robot. The token is what ROS tools count as a subscription.
    """

    def __init__(self, node: Ros2Node, topic: str, ros_type: RosType, handler: Any,
                 qos: str) -> None:
        self.node, self.topic, self.type = node, topic, ros_type
        self.entity_id = _next_id(node.zid)
        self.key = topic_key(node.domain_id, topic, ros_type)
        self.token_key = endpoint_token(node.domain_id, node.zid, node.node_id, self.entity_id,
                                        SUBSCRIPTION, node.name, topic, ros_type, qos,
                                        node.namespace, node.enclave)
        self.gid = entity_gid(self.token_key)
        self._subscriber = (None if handler is None
                            else node.session.declare_subscriber(self.key, handler))
        self._token = node.session.liveliness().declare_token(self.token_key)

    def try_recv(self):
        return self._subscriber.try_recv()

    def recv(self):
        return self._subscriber.recv()

    def undeclare(self) -> None:
        if self.node._forget(self):
            self._token.undeclare()
            if self._subscriber is not None:
                self._subscriber.undeclare()


class Ros2Node:
    """One ROS 2 node (``NN`` token) on an existing Zenoh session, handing out endpoints.

    Every declared entity is referenced here (Zenoh undeclares dropped ones); ``close()``
    undeclares them all and the node token. The session itself stays the caller's.
    """

    def __init__(self, session, domain_id: int = 0, name: str = "wallsim",
                 namespace: str = "/", enclave: str = "/") -> None:
        if not valid_ros_token(name):
            raise WallsimError(name, "not a valid ROS 2 node name")
        self.session, self.domain_id = session, int(domain_id)
        self.name, self.namespace, self.enclave = name, namespace, enclave
        self.zid = str(session.zid())
        self.node_id = _next_id(self.zid)
        self.token_key = node_token(self.domain_id, self.zid, self.node_id, name, namespace,
                                    enclave)
        self._lock = threading.Lock()
        self._entities: set[Ros2Publisher | Ros2Subscriber] = set()
        self._token = session.liveliness().declare_token(self.token_key)

    def publisher(self, topic: str, ros_type: RosType, qos: str = DEFAULT_QOS) -> Ros2Publisher:
        self._check_open()
        return self._keep(Ros2Publisher(self, topic, ros_type, qos))

    def subscriber(self, topic: str, ros_type: RosType, handler: Callable[[Any], None] | Any,
                   qos: str = DEFAULT_QOS) -> Ros2Subscriber:
        self._check_open()
        return self._keep(Ros2Subscriber(self, topic, ros_type, handler, qos))

    @property
    def endpoints(self) -> int:
        """How many publishers and subscribers the node holds now."""
        return len(self._entities)

    def close(self) -> None:
        for entity in list(self._entities):
            entity.undeclare()
        if self._token is not None:
            self._token.undeclare()
            self._token = None

    def _check_open(self) -> None:
        if self._token is None:
            raise RuntimeError(f"ROS 2 node {self.name!r} is closed")

    def _keep(self, entity):
        with self._lock:
            self._entities.add(entity)
        return entity

    def _forget(self, entity) -> bool:
        """Drop ``entity`` from the node: True the first time (it must then undeclare)."""
        with self._lock:
            if entity not in self._entities:
                return False
            self._entities.remove(entity)
            return True
