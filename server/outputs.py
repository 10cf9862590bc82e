"""Every stream the server publishes: each robot's sonars (one ``Range`` per sonar, and one
``SonarScan`` with all of a tick's readings), odometry and collisions, and the clock.

Publishers are declared when a body is made and undeclared when it goes, so that a
subscriber's matching status follows the world. Free-running, a stream is encoded and sent
only while something subscribes to it (``Heard``): a fleet listening to its robots' scans
costs one put per robot per tick, not one per sonar. In lockstep everything is sent.
Collisions are rare: they go out with ``session.put``, no publisher declared.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import zenoh

from common import keys
from common.messages import (
    ULTRASOUND,
    Clock,
    Collision,
    Odometry,
    Range,
    RobotDescription,
    SonarScan,
    encode,
)
from server.engine import StepResult, World

log = logging.getLogger("wallsim.server")

MATCH_RECHECK = 0.25  # wall s between checks of whether a publisher has a subscriber


class Heard:
    """A publisher and whether anything subscribes to it. A publisher nobody listens to is
    asked again at each put (half a microsecond: a new subscriber gets the very next
    sample); one that has a listener is trusted for MATCH_RECHECK before asking again."""

    __slots__ = ("publisher", "until")

    def __init__(self, publisher: zenoh.Publisher):
        self.publisher, self.until = publisher, 0.0

    def __call__(self, now: float) -> bool:
        if now < self.until:
            return True
        if self.publisher.matching_status.matching:
            self.until = now + MATCH_RECHECK
            return True
        return False


@dataclass
class RobotLink:
    """A robot's publishers (kept referenced: dropping one undeclares it)."""

    sonars: dict[str, Heard]
    scan: Heard
    odom: Heard
    frame: dict[str, str]  # sensor name -> its Range frame_id, made once
    odom_seq: int = 0

    def publishers(self) -> list[zenoh.Publisher]:
        return [h.publisher for h in (*self.sonars.values(), self.scan, self.odom)]


class Outputs:
    def __init__(self, session: zenoh.Session, prefix: str,
                 congestion: zenoh.CongestionControl, always: bool = False):
        self.session, self.prefix, self.congestion = session, prefix, congestion
        self.always = always  # lockstep: send every stream, listened to or not
        self.links: dict[str, RobotLink] = {}
        self._clock = session.declare_publisher(keys.clock_key(prefix))

    def __contains__(self, robot_id: str) -> bool:
        return robot_id in self.links

    def add_robot(self, robot_id: str, description: RobotDescription) -> None:
        """Declare a robot's publishers (before its body exists: a body never exists
        without them). All or nothing: a failure undeclares what was declared."""
        p, declared = self.prefix, []

        def publisher(key: str) -> zenoh.Publisher:
            declared.append(self.session.declare_publisher(key,
                                                           congestion_control=self.congestion))
            return declared[-1]

        try:
            self.links[robot_id] = RobotLink(
                sonars={s.name: Heard(publisher(keys.sonar_key(p, robot_id, s.name)))
                        for s in description.sensors},
                scan=Heard(publisher(keys.sonars_key(p, robot_id))),
                odom=Heard(publisher(keys.odom_key(p, robot_id))),
                frame={s.name: f"{robot_id}/{s.name}" for s in description.sensors})
        except BaseException:
            for entity in declared:
                entity.undeclare()
            raise

    def remove_robot(self, robot_id: str) -> None:
        link = self.links.pop(robot_id, None)
        if link is not None:
            for publisher in link.publishers():
                publisher.undeclare()

    def publish(self, result: StepResult, world: World) -> None:
        """A step's readings and collision events, each on its robot's keys (right after
        the step: the readings' rows are the world's rows until it changes)."""
        readings = result.readings
        now, always = time.monotonic(), self.always
        ids, sensors = world.robot_id, world.sensor
        scans: dict[int, tuple] = {}  # robot row -> (link, stamp, seq, names, ranges)
        for row, s, seq, stamp, value in zip(readings.robot.tolist(), readings.sensor.tolist(),
                                             readings.seq.tolist(), readings.stamp.tolist(),
                                             readings.range.tolist()):
            scan = scans.get(row)
            if scan is None:
                link = self.links.get(ids(row))
                if link is None:
                    continue
                scan = scans[row] = (link, stamp, [seq], [], [])
            link = scan[0]
            sensor = sensors(s)
            name = sensor.name
            scan[2][0] = max(scan[2][0], seq)
            scan[3].append(name)
            scan[4].append(value)
            heard = link.sonars[name]
            if always or heard(now):
                heard.publisher.put(encode(Range(
                    stamp, seq, link.frame[name], ULTRASOUND, sensor.field_of_view,
                    sensor.min_range, sensor.max_range, value)))
        for link, stamp, seq, names, ranges in scans.values():
            if always or link.scan(now):
                link.scan.publisher.put(encode(SonarScan(stamp, seq[0], names, ranges)))
        for event in result.collisions:
            log.info("collision: %s at (%.3f, %.3f) with %s, %d so far", event.robot_id,
                     event.x, event.y, event.hit, event.count)
            if event.robot_id in self.links:
                self.session.put(keys.collision_key(self.prefix, event.robot_id),
                                 encode(Collision(event.stamp, event.x, event.y, event.count,
                                                  event.hit)),
                                 congestion_control=self.congestion)

    def publish_odometry(self, world: World) -> None:
        now, wall, always = world.sim_time, time.monotonic(), self.always
        poses, velocities = world.poses(), world.velocities()
        for row, robot_id in enumerate(world.robot_ids):
            link = self.links.get(robot_id)
            if link is None:
                continue
            seq = link.odom_seq
            link.odom_seq += 1  # counted whether sent or not: a gap says "not listened to"
            if always or link.odom(wall):
                x, y, theta = poses[row].tolist()
                linear, angular = velocities[row].tolist()
                link.odom.publisher.put(encode(Odometry(now, seq, x, y, theta, linear,
                                                        angular)))

    def publish_clock(self, sim_time: float, realtime_factor: float) -> None:
        self._clock.put(encode(Clock(sim_time, realtime_factor)))
