"""A reader of rmw_zenoh's wire format, written from rmw_zenoh's own parsing rules.

It is independent of common/ros2.py (it imports nothing from wallsim) so that the tests check
wallsim's tokens and samples against the receiver's rules, not against the sender's code:

- ``parse_token``: a port of ``Entity::make(keyexpr)`` (rmw_zenoh ``liveliness_utils.cpp``):
  at least 9 chunks, none empty, admin space ``@ros2_lv``, a known kind (NN MP MS SS SC), a
  decimal domain; endpoints need 13 chunks and a QoS chunk that ``parse_qos`` accepts. Names
  are demangled ('%' back to '/').
- ``parse_qos``: a port of ``keyexpr_to_qos``: 6 ':'-fields, the ','-sub-fields, empty
  meaning rmw_zenoh's default, enum values from rmw's tables.
- ``read_attachment``: ``AttachmentData(const zenoh::Bytes &)`` with zenoh-cpp's
  deserializer: int64 LE seq, int64 LE source timestamp, a LEB128 sequence length that must be
  16, then 16 GID bytes.

``strict=True`` (the default) adds wallsim's own rules on top of rmw_zenoh's, which tolerate
more: exactly 9 chunks for a node and 13 for an endpoint, a node's two ids equal, a lowercase
hex zid, decimal ids, a topic starting with '/', a ``pkg::msg::dds_::Name_`` type, a
``RIHS01_`` + 64 hex hash, numbers made of digits only (``strtoul`` also takes signs and
spaces), and an attachment of exactly 33 bytes (rmw_zenoh ignores trailing bytes).
"""

from __future__ import annotations

import re
import struct
from typing import NamedTuple

ADMIN_SPACE = "@ros2_lv"
KINDS = ("NN", "MP", "MS", "SS", "SC")
NODE_CHUNKS, ENDPOINT_CHUNKS = 9, 13  # KeyexprIndex::NodeName + 1, KeyexprIndex::TopicQoS + 1

# rmw/types.h values that liveliness_utils.cpp's string-to-enum maps accept.
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown"}
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
              5: "best_available"}
INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE as {sec, nsec}
# rmw_zenoh's defaults (qos.cpp), which an empty field stands for.
DEFAULT_QOS = {"reliability": 1, "durability": 2, "history": 1, "depth": 42,
               "deadline": INFINITE, "lifespan": INFINITE, "liveliness": 1,
               "lease": INFINITE}

_HEX_ZID = re.compile(r"[0-9a-f]{1,32}")
_DDS_TYPE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*::(msg|srv|action)::dds_::[A-Za-z0-9_]+_")
_TYPE_HASH = re.compile(r"RIHS01_[0-9a-f]{64}")


class ConformanceError(ValueError):
    """A token, QoS chunk or attachment that an rmw_zenoh receiver would refuse."""


class Entity(NamedTuple):
    domain_id: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    type_name: str | None = None
    type_hash: str | None = None
    qos: dict | None = None


class Attachment(NamedTuple):
    sequence_number: int
    source_timestamp: int
    gid: bytes


def demangle(chunk: str) -> str:
    return chunk.replace("%", "/")


def _number(text: str, default, what: str, strict: bool):
    if text == "":
        return default
    if strict and not text.isdigit():
        raise ConformanceError(f"QoS {what}: {text!r} is not a decimal number")
    try:
        return int(text.strip(), 10)
    except ValueError:
        raise ConformanceError(f"QoS {what}: {text!r} is not a number") from None


def _enum(text: str, table: dict, default: int, what: str) -> int:
    if text == "":
        return default
    if not text.isdigit() or int(text) not in table:
        raise ConformanceError(f"QoS {what}: unknown value {text!r}")
    return int(text)


def _fields(text: str, at_least: int, what: str) -> list[str]:
    parts = text.split(",")
    if len(parts) < at_least:
        raise ConformanceError(f"QoS {what}: {text!r} has {len(parts)} ','-fields, "
                               f"expected {at_least}")
    return parts


def parse_qos(chunk: str, strict: bool = True) -> dict:
    """The QoS of a token's last chunk, with rmw_zenoh's defaults filled in."""
    parts = chunk.split(":")
    if len(parts) < 6:
        raise ConformanceError(f"QoS {chunk!r}: {len(parts)} ':'-fields, expected 6")
    if strict and len(parts) != 6:
        raise ConformanceError(f"QoS {chunk!r}: {len(parts)} ':'-fields, expected 6")
    history = _fields(parts[2], 2, "history")
    deadline = _fields(parts[3], 2, "deadline")
    lifespan = _fields(parts[4], 2, "lifespan")
    liveliness = _fields(parts[5], 3, "liveliness")
    d = DEFAULT_QOS
    return {
        "reliability": _enum(parts[0], RELIABILITY, d["reliability"], "reliability"),
        "durability": _enum(parts[1], DURABILITY, d["durability"], "durability"),
        "history": _enum(history[0], HISTORY, d["history"], "history"),
        "depth": _number(history[1], d["depth"], "depth", strict),
        "deadline": (_number(deadline[0], d["deadline"][0], "deadline sec", strict),
                     _number(deadline[1], d["deadline"][1], "deadline nsec", strict)),
        "lifespan": (_number(lifespan[0], d["lifespan"][0], "lifespan sec", strict),
                     _number(lifespan[1], d["lifespan"][1], "lifespan nsec", strict)),
        "liveliness": _enum(liveliness[0], LIVELINESS, d["liveliness"], "liveliness"),
        "lease": (_number(liveliness[1], d["lease"][0], "lease sec", strict),
                  _number(liveliness[2], d["lease"][1], "lease nsec", strict)),
    }


def parse_token(key: str, strict: bool = True) -> Entity:
    """The entity a liveliness token key stands for, or ``ConformanceError``."""
    parts = key.split("/")
    if len(parts) < NODE_CHUNKS:
        raise ConformanceError(f"{key}: {len(parts)} chunks, expected at least {NODE_CHUNKS}")
    if any(p == "" for p in parts):
        raise ConformanceError(f"{key}: an empty chunk")
    if parts[0] != ADMIN_SPACE:
        raise ConformanceError(f"{key}: admin space {parts[0]!r}, expected {ADMIN_SPACE!r}")
    kind = parts[5]
    if kind not in KINDS:
        raise ConformanceError(f"{key}: unknown entity kind {kind!r}")
    if not parts[1].isdigit():  # std::stoul throws
        raise ConformanceError(f"{key}: domain id {parts[1]!r} is not a number")
    wanted = NODE_CHUNKS if kind == "NN" else ENDPOINT_CHUNKS
    if len(parts) < wanted or (strict and len(parts) != wanted):
        raise ConformanceError(f"{key}: {len(parts)} chunks for a {kind}, expected {wanted}")
    entity = Entity(int(parts[1]), parts[2], parts[3], parts[4], kind, demangle(parts[6]),
                    demangle(parts[7]), demangle(parts[8]))
    if kind != "NN":
        entity = entity._replace(topic=demangle(parts[9]), type_name=demangle(parts[10]),
                                 type_hash=demangle(parts[11]),
                                 qos=parse_qos(parts[12], strict))
    if strict:
        _check_wallsim_rules(key, entity)
    return entity


def _check_wallsim_rules(key: str, e: Entity) -> None:
    if not _HEX_ZID.fullmatch(e.zid):
        raise ConformanceError(f"{key}: zid {e.zid!r} is not lowercase hex")
    if not (e.node_id.isdigit() and e.entity_id.isdigit()):
        raise ConformanceError(f"{key}: ids {e.node_id!r}, {e.entity_id!r} are not decimal")
    if e.kind == "NN" and e.node_id != e.entity_id:
        raise ConformanceError(f"{key}: a node token repeats its node id")
    for what, name in (("enclave", e.enclave), ("namespace", e.namespace)):
        if not name.startswith("/"):
            raise ConformanceError(f"{key}: {what} {name!r} does not start with '/'")
    if e.kind != "NN":
        if not e.topic.startswith("/") or "//" in e.topic or e.topic.endswith("/"):
            raise ConformanceError(f"{key}: topic {e.topic!r} is not fully qualified")
        if not _DDS_TYPE.fullmatch(e.type_name):
            raise ConformanceError(f"{key}: type {e.type_name!r} is not a DDS type name")
        if not _TYPE_HASH.fullmatch(e.type_hash):
            raise ConformanceError(f"{key}: type hash {e.type_hash!r} is not RIHS01")


def topic_key_of(entity: Entity) -> str:
    """The data key an endpoint's samples travel on (``TopicInfo``'s topic keyexpr)."""
    return f"{entity.domain_id}/{entity.topic.strip('/')}/{entity.type_name}/{entity.type_hash}"


def _leb128(data: bytes, offset: int) -> tuple[int, int]:
    value = shift = 0
    for i in range(offset, min(len(data), offset + 10)):
        value |= (data[i] & 0x7F) << shift
        shift += 7
        if not data[i] & 0x80:
            return value, i + 1
    raise ConformanceError("attachment: the GID's sequence length is cut short")


def read_attachment(data: bytes, strict: bool = True) -> Attachment:
    """The fields of a sample's attachment, or ``ConformanceError``."""
    if data is None:
        raise ConformanceError("attachment: missing (rmw_zenoh drops such samples)")
    data = bytes(data)
    if len(data) < 17:
        raise ConformanceError(f"attachment: {len(data)} bytes, too short for seq and stamp")
    seq, timestamp = struct.unpack_from("<qq", data)
    length, offset = _leb128(data, 16)
    if length != 16:
        raise ConformanceError(f"attachment: GID sequence length {length}, expected 16")
    if len(data) < offset + 16:
        raise ConformanceError(f"attachment: {len(data) - offset} GID bytes, expected 16")
    if strict and len(data) != 33:
        raise ConformanceError(f"attachment: {len(data)} bytes, expected 33")
    return Attachment(seq, timestamp, data[offset:offset + 16])


def check_cdr(payload: bytes) -> None:
    """A CDR payload starts with the little- or big-endian plain CDR encapsulation."""
    if len(payload) < 4 or payload[:4] not in (b"\x00\x01\x00\x00", b"\x00\x00\x00\x00"):
        raise ConformanceError(f"payload: CDR header {bytes(payload[:4]).hex()}, "
                               "expected 00010000")
