"""Ros2Node on a real Zenoh link: two sessions in this process, a router (the wallsim server's
role) and a peer connected to it (an rmw_zenoh node's role). The peer checks every token and
every sample with the conformance reader, which knows nothing of common/ros2.py."""

from __future__ import annotations

import json
import math
import queue

import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore
from support import free_endpoint

import ros2_conformance as rc
from common import ros2
from common.xxh3 import xxh3_128_le

pytestmark = pytest.mark.system
JAZZY = get_typestore(Stores.ROS2_JAZZY)
WAIT = 10.0  # s: a bound on waiting for an event, never a pause


def session(mode: str, listen=(), connect=()) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return zenoh.open(config)


def await_matching(publisher: zenoh.Publisher) -> None:
    """A put made before the remote subscriber is known can be lost: wait for the match."""
    changes: queue.Queue = queue.Queue()
    listener = publisher.declare_matching_listener(lambda status: changes.put(status.matching))
    try:
        matched = publisher.matching_status.matching
        while not matched:
            matched = changes.get(timeout=WAIT)
    finally:
        listener.undeclare()


class Graph:
    """The liveliness view of a ROS 2 context: token PUTs and DELETEs under a domain.

    A history subscriber may deliver a token twice (seen with zenoh 1.10.2): like a graph
    cache, a PUT of a token already alive is not a new event.
    """

    def __init__(self, s: zenoh.Session, domain: int = 0) -> None:
        self.events: queue.Queue = queue.Queue()
        self.alive: set[str] = set()
        self.subscriber = s.liveliness().declare_subscriber(
            f"{rc.ADMIN_SPACE}/{domain}/**", self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        self.events.put((sample.kind, str(sample.key_expr)))

    def next_token(self, kind=zenoh.SampleKind.PUT) -> tuple[str, rc.Entity]:
        while True:
            got_kind, key = self.events.get(timeout=WAIT)
            if got_kind == zenoh.SampleKind.PUT and key in self.alive:
                continue
            assert got_kind == kind, (got_kind, key)
            (self.alive.add if kind == zenoh.SampleKind.PUT else self.alive.discard)(key)
            return key, rc.parse_token(key)


def test_ros2_node_talks_rmw_zenoh_over_a_zenoh_link():
    endpoint = free_endpoint()
    server = session("router", listen=[endpoint])
    client = None
    node = ros_client = None
    try:
        commands: queue.Queue = queue.Queue()
        node = ros2.Ros2Node(server, 0)
        sonar_topic = ros2.sonar_topic("robot0", "left")
        sonar = node.publisher(sonar_topic, ros2.RANGE)
        cmd_vel = node.subscriber(ros2.cmd_vel_topic("robot0"), ros2.TWIST,
                                  lambda s: commands.put(s))

        # a ROS context starting: a liveliness get on the domain, then a subscriber
        client = session("peer", connect=[endpoint])
        replies = {str(r.ok.key_expr) for r in client.liveliness().get("@ros2_lv/0/**",
                                                                        timeout=WAIT)}
        graph = Graph(client)
        data: queue.Queue = queue.Queue()
        data_sub = client.declare_subscriber(  # a plain subscriber on the whole domain
            "0/**", lambda s: data.put((str(s.key_expr), s.payload.to_bytes(),
                                        None if s.attachment is None else s.attachment.to_bytes())))

        # the graph: one node, one publisher, one subscription, all conformant and consistent
        zid = str(server.zid())
        seen = dict(graph.next_token() for _ in range(3))
        assert replies == set(seen)
        by_kind = {entity.kind: (key, entity) for key, entity in seen.items()}
        assert sorted(by_kind) == ["MP", "MS", "NN"]
        assert all(e.zid == zid and e.node_id == str(node.node_id) and e.node_name == "wallsim"
                   for e in seen.values())
        mp_key, mp = by_kind["MP"]
        assert (mp.topic, mp.type_name, mp.type_hash) == (sonar_topic, ros2.RANGE.dds_name,
                                                          ros2.RANGE.hash)
        assert rc.topic_key_of(mp) == sonar.key
        assert by_kind["MS"][1].topic == "/robot0/cmd_vel"
        assert len({e.entity_id for e in seen.values()}) == 3  # ids unique within the session

        # Range samples: key, CDR and a conformant attachment with seq 1, 2, ... and one GID
        await_matching(sonar.zenoh_publisher)
        ranges = [1.5, math.inf, -math.inf, 0.75, 2.0]
        for i, r in enumerate(ranges):
            sonar.put(ros2.encode_range(10.0 + i * 0.1, "robot0/left", r, field_of_view=0.5,
                                        min_range=0.3, max_range=3.0))
        gids = set()
        for i, r in enumerate(ranges):
            key, payload, attachment = data.get(timeout=WAIT)
            assert key == sonar.key
            rc.check_cdr(payload)
            message = JAZZY.deserialize_cdr(payload, ros2.RANGE.name)
            if math.isfinite(r):
                assert message.range == pytest.approx(r)
            else:
                assert message.range == r
            seq, stamp_ns, gid = rc.read_attachment(attachment)
            assert seq == i + 1 and stamp_ns > 0
            gids.add(gid)
        # one GID, and it is the XXH3-128 of the token the graph saw (rmw_zenoh's derivation)
        assert gids == {sonar.gid} == {xxh3_128_le(mp_key.encode())}

        # Twist commands from a ROS-format client reach the node's subscriber, with attachments
        ros_client = ros2.Ros2Node(client, 0, name="teleop")
        teleop = ros_client.publisher(ros2.cmd_vel_topic("robot0"), ros2.TWIST)
        await_matching(teleop.zenoh_publisher)
        sent = [(0.2, 0.0), (0.1, -0.5), (0.0, 1.0)]
        for linear, angular in sent:
            teleop.put(ros2.encode_twist(linear, angular))
        for i, expected in enumerate(sent):
            sample = commands.get(timeout=WAIT)
            assert str(sample.key_expr) == cmd_vel.key
            assert ros2.decode_twist(sample.payload.to_bytes()) == expected
            seq, _, gid = rc.read_attachment(sample.attachment.to_bytes())
            assert (seq, gid) == (i + 1, teleop.gid)
        client_tokens = [graph.next_token()[1] for _ in range(2)]  # its own NN and MP
        assert sorted(e.kind for e in client_tokens) == ["MP", "NN"]
        assert {e.zid for e in client_tokens} == {str(client.zid())}

        # undeclaring takes the entity out of the graph; closing the node takes the rest
        sonar.undeclare()
        assert graph.next_token(zenoh.SampleKind.DELETE)[0] == mp_key
        sonar.undeclare()  # a second undeclare is harmless
        node.close()
        gone = {graph.next_token(zenoh.SampleKind.DELETE)[0] for _ in range(2)}
        assert gone == {by_kind["NN"][0], by_kind["MS"][0]}
        data_sub.undeclare()
    finally:
        for n in (ros_client, node):
            if n is not None:
                n.close()
        if client is not None:
            client.close()
        server.close()


def test_node_ids_close_and_reuse_on_one_session():
    endpoint = free_endpoint()
    s = session("router", listen=[endpoint])
    try:
        graph = Graph(s, domain=3)
        first, second = ros2.Ros2Node(s, 3), ros2.Ros2Node(s, 3, name="other")
        endpoints = [first.publisher("/tf", ros2.TF_MESSAGE),
                     first.publisher("/clock", ros2.CLOCK),
                     second.subscriber("/a/cmd_vel", ros2.TWIST, zenoh.handlers.RingChannel(1)),
                     second.subscriber("/b/cmd_vel", ros2.TWIST, None)]  # the token only
        ids = [first.node_id, second.node_id, *(e.entity_id for e in endpoints)]
        assert len(set(ids)) == len(ids)  # unique within the session, across nodes
        tokens = {graph.next_token()[0] for _ in range(6)}
        assert tokens == {first.token_key, second.token_key, *(e.token_key for e in endpoints)}
        assert first.endpoints == 2 and second.endpoints == 2
        assert endpoints[2].try_recv() is None  # a channel handler is reachable
        # a token-only subscription: a publisher on its key finds no Zenoh subscriber
        probe = s.declare_publisher(endpoints[3].key)
        assert not probe.matching_status.matching
        probe.undeclare()

        first.close()
        gone = {graph.next_token(zenoh.SampleKind.DELETE)[0] for _ in range(3)}
        assert gone == {first.token_key, endpoints[0].token_key, endpoints[1].token_key}
        assert first.endpoints == 0
        first.close()  # closing twice is harmless
        with pytest.raises(RuntimeError, match="closed"):
            first.publisher("/tf", ros2.TF_MESSAGE)
        second.close()
        gone = {graph.next_token(zenoh.SampleKind.DELETE)[0] for _ in range(3)}
        assert gone == {second.token_key, endpoints[2].token_key, endpoints[3].token_key}
    finally:
        s.close()
