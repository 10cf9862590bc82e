"""``wallsim robot --count N``: a fleet of full protocol clients in one process."""

from __future__ import annotations

import signal
import time

import pytest
import zenoh
from support import Inbox, running_server, run_wallsim, status, stop_process, wallsim

from common import keys
from common.messages import Collision, RobotState

pytestmark = pytest.mark.system
P = keys.DEFAULT_PREFIX


def test_a_fleet_is_n_robots_each_with_its_body_keys_and_token(tmp_path):
    ids = [f"f{i}" for i in range(6)]
    # ghosts: the paper's controller does not avoid other robots (the fleet is on trial here)
    with running_server(tmp_path, "dd.yaml", "--ghost-robots",
                        realtime_factor=4.0) as (endpoint, _, session):
        states = Inbox(session, keys.any_robot(P, "state"), RobotState)
        bumps = Inbox(session, keys.any_robot(P, "collision"), Collision)
        fleet = wallsim("robot", "--count", "6", "--id-prefix", "f", "-e", endpoint,
                        "--seed", "21", log=tmp_path / "fleet.log")
        try:
            following: set[str] = set()
            deadline = time.monotonic() + 60
            while following != set(ids):  # each member steps its own controller
                left = deadline - time.monotonic()
                assert left > 0, f"only {sorted(following)} found a wall"
                key, state = states.next(timeout=left)
                if state.mode == "following":
                    following.add(keys.robot_id_of(key, P))
            assert sorted(status(session).robots) == ids
            tokens = {str(r.ok.key_expr) for r in
                      session.liveliness().get(keys.any_alive(P), timeout=5.0)}
            assert tokens == {keys.alive_key(P, rid) for rid in ids}
            assert bumps.queue.empty()
            fleet.send_signal(signal.SIGKILL)  # no clean exit: the tokens must clean up
            fleet.wait(5)
            start = time.monotonic()
            while status(session).robots:
                assert time.monotonic() - start < 10, status(session).robots
            print(f"a killed fleet of 6 left no body after {time.monotonic() - start:.3f} s")
        finally:
            stop_process(fleet)
            states.close()
            bumps.close()


def test_a_big_fleet_answers_each_turn_in_one_command_batch(tmp_path):
    """More than 8 robots: the commands go out as CommandBatch messages on the fleet's own
    key, not one cmd_vel a robot, and they still drive every robot to its wall."""
    from common.messages import CommandBatch, decode

    with running_server(tmp_path, "dd.yaml", "--ghost-robots",
                        realtime_factor=4.0) as (endpoint, _, session):
        states = Inbox(session, keys.any_robot(P, "state"), RobotState)
        batches = Inbox(session, keys.any_fleet_commands(P), CommandBatch)
        singles = Inbox(session, keys.any_robot(P, "cmd_vel"), None)
        fleet = wallsim("robot", "--count", "12", "--id-prefix", "b", "-e", endpoint,
                        "--seed", "5", log=tmp_path / "fleet.log")
        ids = {f"b{i}" for i in range(12)}
        try:
            following: set[str] = set()
            deadline = time.monotonic() + 90
            while following != ids:
                left = deadline - time.monotonic()
                assert left > 0, f"only {sorted(following)} found a wall"
                key, state = states.next(timeout=left)
                if state.mode == "following":
                    following.add(keys.robot_id_of(key, P))
            key, batch = batches.next(timeout=10)
            assert key.startswith(f"{P}/fleets/") and key.endswith("/commands")
            assert batch.commands and {c.id for c in batch.commands} <= ids
            assert singles.queue.empty()  # no per-robot cmd_vel while it runs
        finally:
            stop_process(fleet)
            for inbox in (states, batches, singles):
                inbox.close()


def test_a_stopped_fleet_deletes_its_bodies(tmp_path):
    with running_server(tmp_path, "d.yaml") as (endpoint, _, session):
        fleet = wallsim("robot", "--count", "3", "-e", endpoint, log=tmp_path / "fleet.log")
        try:
            deadline = time.monotonic() + 30
            while len(status(session).robots) < 3:  # named by the server: robot0, robot1, ...
                assert time.monotonic() < deadline
        finally:
            assert stop_process(fleet) == 0  # SIGTERM: zero commands, deletes, exit 0
        assert status(session).robots == []
        assert "deleted robot0 (deleted on request)" in (tmp_path / "server.log").read_text()


def test_a_spawn_retried_after_a_lost_reply_names_the_same_request(monkeypatch):
    """The first spawn's reply never comes (the server made the body, but the answer was
    lost): the retry carries the same request_id, so the server gives that body back
    instead of making an orphan (the compose demo saw one: robot1, deleted 5 s later)."""
    import threading

    import robot.fleet as fleet_module
    from common.description import load_description
    from common.messages import Pose, Spawned, SpawnRequest, decode, encode
    from common.session import make_config

    monkeypatch.setattr(fleet_module, "SPAWN_QUERY_TIMEOUT", 0.3)
    monkeypatch.setattr(fleet_module, "SPAWN_RETRY_PAUSE", 0.0)
    asked = []

    def fake_server(query) -> None:  # answers from the second query on
        request = decode(query.payload.to_bytes(), SpawnRequest)
        asked.append(request.request_id)
        if len(asked) > 1:
            query.reply(str(query.key_expr), encode(Spawned("robot0", Pose(1.0, 2.0, 0.0))))

    session = zenoh.open(make_config("peer"))
    try:
        queryable = session.declare_queryable(keys.spawn_key(P), fake_server)
        fleet = fleet_module.Fleet(session, load_description(), None,
                                   fleet_module.FleetOptions(spawn_timeout=10.0))
        fleet.spawn_all(threading.Event())
        assert fleet.robot_ids == ["robot0"]
        assert len(asked) == 2 and asked[0] is not None and asked[0] == asked[1]
        fleet.shutdown()
        queryable.undeclare()
    finally:
        session.close()


def test_a_fleet_stopped_mid_spawn_deletes_the_body_it_had_not_heard_of():
    """CI caught it: SIGTERM after the server made robot2 but before its reply was read left
    robot2 behind. shutdown waits for the spawn queries still out and deletes what they made."""
    import threading

    import robot.fleet as fleet_module
    from common.description import load_description
    from common.messages import DeleteRequest, Pose, Spawned, decode, encode
    from common.session import Stopped, make_config

    asked, deleted = threading.Event(), []
    session = zenoh.open(make_config("peer"))
    try:
        def fake_server(query) -> None:  # makes the body, answers a moment later
            key = str(query.key_expr)
            asked.set()
            threading.Timer(0.3, lambda: (query.reply(key, encode(
                Spawned("robot2", Pose(1.0, 2.0, 0.0)))), query.drop())).start()

        def on_delete(query) -> None:
            deleted.append(decode(query.payload.to_bytes(), DeleteRequest).id)
            query.reply(str(query.key_expr), b"")

        spawns = session.declare_queryable(keys.spawn_key(P), fake_server)
        deletes = session.declare_queryable(keys.robot_delete_key(P, "robot2"), on_delete)
        fleet = fleet_module.Fleet(session, load_description(), None,
                                   fleet_module.FleetOptions(spawn_timeout=10.0))
        stop = threading.Event()
        threading.Thread(target=lambda: asked.wait(5) and stop.set(), daemon=True).start()
        with pytest.raises(Stopped):
            fleet.spawn_all(stop)
        assert fleet.robot_ids == []  # the reply had not come when it stopped
        fleet.shutdown()
        assert deleted == ["robot2"]
        spawns.undeclare()
        deletes.undeclare()
    finally:
        session.close()


def test_a_silent_member_whose_body_is_there_asks_less_and_less_often():
    """Silence with the body present (streams not declared yet, a busy server) is not a
    lost body: each probe that finds it doubles the wait before the next, up to
    PROBE_BACKOFF_MAX; a reading brings the member back to respawn_after."""
    import robot.fleet as fleet_module
    from common.description import load_description
    from common.messages import SonarScan, encode
    from common.session import make_config

    description = load_description()
    session = zenoh.open(make_config("peer"))
    try:
        fleet = fleet_module.Fleet(session, description, None,
                                   fleet_module.FleetOptions(respawn_after=3.0))
        member = fleet.members[0]
        member.robot_id, member.heard = "robot0", 0.0
        probes = []
        fleet._probe = lambda m: probes.append(now)
        for turn in range(1, 2001):  # the clock the housekeeping reads: 0.1 s a turn
            now = turn / 10
            fleet._housekeeping(now)
            if probes and probes[-1] == now:  # the server: the body is there
                fleet._handle("present", member, b"")
        waits = [round(b - a, 1) for a, b in zip([0.0, *probes], probes)]
        # each a turn after its patience ran out: 3, 6, 12, 24, then 30 s for ever
        assert waits[:5] == pytest.approx([3.0, 6.0, 12.0, 24.0, 30.0], abs=0.15)
        assert len(waits) > 8 and waits[5:] == pytest.approx([30.0] * len(waits[5:]), abs=0.15)
        scan = encode(SonarScan(1.0, 0, [s.name for s in description.sensors],
                                [1.0] * len(description.sensors)))
        fleet._handle("scan", member, (keys.sonars_key(P, "robot0"), scan))
        assert fleet._patience(member) == 3.0  # heard again: back to respawn_after
    finally:
        session.close()


@pytest.mark.parametrize("argv, needle", [
    (("--count", "0"), "--count"),
    (("--count", "2", "--id", "solo"), "--id"),
    (("--count", "2", "--id-prefix", "a/"), "--id-prefix"),
    (("--count", "2", "--id-prefix", "x" * 70), "--id-prefix"),
    (("--spawn-timeout", "nan"), "--spawn-timeout"),
])
def test_bad_fleet_flags_exit_2_with_one_line(argv, needle):
    run = run_wallsim("robot", *argv, "-e", "tcp/127.0.0.1:9", timeout=60)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], lines
