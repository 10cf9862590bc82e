"""``P/robots/<id>/faults`` on a real server: faults read, set and cleared at run time."""

from __future__ import annotations

import pytest

from common import keys
from common.messages import (FaultsRequest, Pose, Range, RobotDescription, RobotFaults,
                             SensorDescription, SensorFault, SpawnRequest, decode)
from support import Inbox, query, running_server, status

pytestmark = pytest.mark.system

P = keys.DEFAULT_PREFIX
ROBOT = RobotDescription(name="pointer", radius=0.2,
                         sensors=[SensorDescription(name="front", pose=Pose(0.2, 0.0, 0.0))])


def faults_of(session, robot_id: str, request=None):
    answer = query(session, keys.faults_key(P, robot_id), request)
    assert answer is not None
    return answer


def test_faults_are_set_read_and_cleared_at_run_time(tmp_path):
    with running_server(tmp_path, "d.yaml", "--fault", "*:front:noisy@100:0.1",
                        realtime_factor=10.0) as (_, _, session):
        answer = query(session, keys.spawn_key(P),
                       SpawnRequest(id="r", description=ROBOT, pose=Pose(2.0, 7.0, 0.0)))
        assert answer[0] == "ok"
        kind, data = faults_of(session, "r")  # the command line's fault, in force later
        assert kind == "ok"
        assert decode(data, RobotFaults) == RobotFaults(
            "r", [SensorFault("front", "noisy", 100.0, 0.1)])
        readings = Inbox(session, keys.sonar_key(P, "r", "front"), Range)
        readings.next(timeout=10)
        kind, data = faults_of(session, "r", FaultsRequest([SensorFault("front", "silent")]))
        assert kind == "ok" and decode(data, RobotFaults).faults[-1].kind == "silent"
        assert status(session).faults == {"r": [SensorFault("front", "silent", 0.0)]}
        while True:  # readings already on their way may still come; then none
            try:
                readings.next(timeout=1.5)
            except Exception:
                break
        kind, data = faults_of(session, "r", FaultsRequest([]))
        assert kind == "ok" and [f.kind for f in decode(data, RobotFaults).faults] == ["noisy"]
        # cleared: at most the command line's noisy one (in force from 100 s after the spawn)
        assert [f.kind for f in status(session).faults.get("r", [])] in ([], ["noisy"])
        readings.next(timeout=10)  # it answers again
        for bad, reason in ((FaultsRequest([SensorFault("front", "loud")]), "unknown fault"),
                            (FaultsRequest([SensorFault("back", "silent")]), "no sensor"),
                            (FaultsRequest([SensorFault("front", "dropout", 0, 2.0)]),
                             "probability")):
            kind, data = faults_of(session, "r", bad)
            assert kind == "err" and reason in data.decode("utf-8", "replace")
        kind, data = faults_of(session, "nobody", FaultsRequest([]))
        assert kind == "err" and b"unknown robot" in data
        before = dict(status(session).rejected)
        kind, data = query(session, keys.any_robot(P, "faults"), FaultsRequest([]))
        assert kind == "err" and b"exactly" in data  # a wildcard names no one robot
        kind, data = faults_of(session, "r", FaultsRequest([SensorFault("front", "stuck")] * 65))
        assert kind == "err"  # over the key's decoding limit: 64 faults a request
        after = dict(status(session).rejected)
        assert after.get("bad_query", 0) == before.get("bad_query", 0) + 1
        assert after.get("too_long", 0) == before.get("too_long", 0) + 1
        assert after.get("faults", 0) >= 4  # the refused requests above, each counted
        readings.close()
