"""The spawn path's memory of what it has checked: a storm or a fleet sends the same
request bytes and the same description again and again, and each is checked once, by
value; whatever fails a check is refused every time and never remembered."""

from __future__ import annotations

import msgspec
import pytest

from common import wire
from common.description import load_description
from common.errors import WallsimError
from common.maps import load_map
from common.messages import Error, SpawnRequest, decode, encode
from common.session import make_config, open_session
from server import node as node_module
from server import requests as requests_module
from server.engine import World
from server.node import ServerNode, ServerOptions
from support import MAPS


@pytest.fixture
def node():
    with open_session(make_config("peer")) as session:  # no endpoints, no scouting
        world = World(load_map(MAPS / "dd.yaml"), robots_interact=False, seed=1)
        server = ServerNode(session, world, ServerOptions())
        try:
            yield server
        finally:
            server.close()


def test_a_spawn_description_is_validated_once_by_its_value(node, monkeypatch):
    validated = []
    original = node_module.validate_description

    def counting(description, *args, **kwargs):
        validated.append(description.radius)
        return original(description, *args, **kwargs)

    monkeypatch.setattr(node_module, "validate_description", counting)
    description = load_description()
    node.spawn_robot(SpawnRequest(id="a", description=description))
    node.spawn_robot(SpawnRequest(id="b", description=msgspec.structs.replace(description)))
    assert validated == [description.radius]
    bad = msgspec.structs.replace(description, radius=1e9)
    for robot_id in ("c", "d"):  # refused each time: a failure is not remembered
        with pytest.raises(WallsimError, match="radius"):
            node.spawn_robot(SpawnRequest(id=robot_id, description=bad))
    assert validated == [description.radius, 1e9, 1e9]
    assert node.world.robot_ids == ["a", "b"]


class _Payload:
    def __init__(self, data: bytes):
        self.data = data

    def __len__(self) -> int:
        return len(self.data)

    def to_bytes(self) -> bytes:
        return self.data


class _Query:
    def __init__(self, data: bytes):
        self.key_expr = "wallsim/robots/spawn"
        self.payload = _Payload(data)
        self.errors: list[str] = []

    def reply_err(self, data: bytes) -> None:
        self.errors.append(decode(data, Error).error)


def test_a_payload_passes_the_decoding_limits_once_and_a_bomb_never(node, monkeypatch):
    checked = []
    original = wire.check

    def counting(data, limits):
        checked.append(data)
        return original(data, limits)

    monkeypatch.setattr(requests_module.wire, "check", counting)
    requests = node.requests
    good = encode(SpawnRequest(description=load_description()))
    assert [requests._payload(_Query(good), "spawn") for _ in range(3)] == [good] * 3
    assert checked == [good]
    bomb = b"\x91" * 2000 + b"\xc0"  # 2,000 nested arrays: over the depth limit
    for _ in range(2):
        query = _Query(bomb)
        assert requests._payload(query, "spawn") is None
        assert "deep" in query.errors[0]
    assert checked == [good, bomb, bomb]
    assert node.rejected.counts["too_deep"] == 2


def test_a_payload_that_passed_one_kinds_limits_is_checked_again_for_another(node):
    """Each key has its own limits: bytes remembered as within a spawn's are checked again
    as a move's, and refused there if they are over its limits."""
    requests = node.requests
    wide = dict(requests.limits)
    wide["move"] = wire.Limits(max_bytes=wide["spawn"].max_bytes, max_depth=1,
                               max_length=wide["spawn"].max_length)
    requests.limits = wide
    good = encode(SpawnRequest(description=load_description()))  # nested 3 deep and more
    assert requests._payload(_Query(good), "spawn") == good
    query = _Query(good)
    assert requests._payload(query, "move") is None
    assert "deep" in query.errors[0]
