"""Every stream the server publishes: each robot's sonars (one ``Range`` per sonar, and one
``SonarScan`` with all of a tick's readings), each laser's ``LaserScan``, odometry and
collisions, and the clock.

Publishers are declared soon after a body is made, between ticks and after the world changes
waiting (``declare_pending``: a declaration costs Zenoh time in proportion to the session's
entities, so a storm of spawns is answered first and declared after), and undeclared the
same way soon after it goes, so that a subscriber's matching status follows the world. A
robot's streams start once its publishers are declared. Free-running, a stream is encoded
and sent only while something subscribes to it (``Heard``: Zenoh tells each publisher when):
a fleet listening to its robots' scans costs one put per robot per tick, not one per sonar.
In lockstep everything is sent. Collisions are rare: they go out with ``session.put``, no
publisher declared.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import zenoh

from common import keys
from common.messages import (
    ULTRASOUND,
    Clock,
    Collision,
    LaserScan,
    Odometry,
    Range,
    RobotDescription,
    SonarScan,
    encode,
)
from server.engine import StepResult, World
from server.lasers import increment

log = logging.getLogger("wallsim.server")



class Heard:
    """A publisher and whether anything subscribes to it, kept up to date by a Zenoh
    matching listener (on Zenoh's own thread: ``indirect=False``, no Python thread), so
    the hot path reads a flag. Asking ``matching_status`` instead costs about 30 us per
    put in a world of 1,000 robots: most of the server's time. A new subscriber gets the
    samples from the moment its declaration reaches the server."""

    __slots__ = ("publisher", "matched", "_listener")

    def __init__(self, publisher: zenoh.Publisher):
        self.publisher, self.matched = publisher, False  # a match is reported at once
        self._listener = publisher.declare_matching_listener(
            zenoh.handlers.Callback(self._on_matching, indirect=False))

    def _on_matching(self, status) -> None:
        self.matched = status.matching

    def undeclare(self) -> None:
        self._listener.undeclare()
        self.publisher.undeclare()


@dataclass
class RobotLink:
    """A robot's publishers (kept referenced: dropping one undeclares it)."""

    sonars: dict[str, Heard]
    scan: Heard
    odom: Heard
    frame: dict[str, str]  # sensor name -> its Range frame_id, made once
    odom_seq: int = 0
    lasers: dict[str, Heard] = field(default_factory=dict)  # laser name -> its scan stream
    robot_id: str = ""
    scan_sent: bool = False  # its first SonarScan went out (and was logged)

    def heards(self) -> list[Heard]:
        return [*self.sonars.values(), self.scan, self.odom, *self.lasers.values()]

    def undeclare(self) -> None:
        for heard in self.heards():
            heard.undeclare()


class Outputs:
    def __init__(self, session: zenoh.Session, prefix: str,
                 congestion: zenoh.CongestionControl, always: bool = False):
        self.session, self.prefix, self.congestion = session, prefix, congestion
        self.always = always  # lockstep: send every stream, listened to or not
        self.links: dict[str, RobotLink] = {}  # robots whose streams are declared
        self.pending: dict[str, RobotDescription] = {}  # spawned, publishers not declared yet
        self.retired: dict[str, RobotLink] = {}  # removed, publishers not undeclared yet
        self._clock = session.declare_publisher(keys.clock_key(prefix))

    def __contains__(self, robot_id: str) -> bool:
        return robot_id in self.links

    def add_robot(self, robot_id: str, description: RobotDescription) -> None:
        """Queue a robot's publishers for ``declare_pending``: declaring one costs Zenoh time
        in proportion to every entity the session holds (about 0.3 ms each at 2,000 robots),
        so a spawn's reply must not wait for them. Until they are declared the robot's
        streams are not sent (``robot_id in outputs`` is False)."""
        self.pending[robot_id] = description  # a re-used id's old ones may still be retired

    def has_work(self) -> bool:
        return bool(self.pending or self.retired)

    def declare_pending(self, deadline: float) -> list[str]:
        """Declare the queued publishers, oldest robot first, until ``deadline`` (at least
        one robot), then undeclare those of removed robots in the time left. Returns the
        robots whose publishers could not be declared (the caller removes them)."""
        failed = []
        while self.pending:
            robot_id, description = next(iter(self.pending.items()))
            del self.pending[robot_id]
            try:
                self.links[robot_id] = self._declare(robot_id, description)
            except zenoh.ZError as exc:
                log.warning("%s: its streams could not be declared: %s", robot_id, exc)
                failed.append(robot_id)
            if time.monotonic() >= deadline:
                return failed
        while self.retired and time.monotonic() < deadline:
            robot_id, link = next(iter(self.retired.items()))
            del self.retired[robot_id]
            link.undeclare()
        return failed

    def _declare(self, robot_id: str, description: RobotDescription) -> RobotLink:
        """A robot's publishers, all or nothing: a failure undeclares what was declared."""
        p, declared = self.prefix, []

        def publisher(key: str) -> Heard:
            entity = self.session.declare_publisher(key, congestion_control=self.congestion)
            try:
                declared.append(Heard(entity))
            except BaseException:
                entity.undeclare()
                raise
            return declared[-1]

        try:
            return RobotLink(
                sonars={s.name: publisher(keys.sonar_key(p, robot_id, s.name))
                        for s in description.sensors},
                scan=publisher(keys.sonars_key(p, robot_id)),
                odom=publisher(keys.odom_key(p, robot_id)),
                frame={s.name: f"{robot_id}/{s.name}"
                       for s in (*description.sensors, *description.lasers)},
                lasers={laser.name: publisher(keys.scan_key(p, robot_id, laser.name))
                        for laser in description.lasers},
                robot_id=robot_id)
        except BaseException:
            for entity in declared:
                entity.undeclare()
            raise

    def remove_robot(self, robot_id: str) -> None:
        """Stop sending a robot's streams at once; its publishers are undeclared by
        ``declare_pending`` (undeclaring costs as much as declaring)."""
        self.pending.pop(robot_id, None)
        link = self.links.pop(robot_id, None)
        if link is not None:
            old = self.retired.pop(robot_id, None)
            if old is not None:  # removed twice before the first was undeclared
                old.undeclare()
            self.retired[robot_id] = link

    def publish(self, result: StepResult, world: World) -> None:
        """A step's readings and collision events, each on its robot's keys (right after
        the step: the readings' rows are the world's rows until it changes)."""
        readings = result.readings
        always = self.always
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
            if always or heard.matched:
                heard.publisher.put(encode(Range(
                    stamp, seq, link.frame[name], ULTRASOUND, sensor.field_of_view,
                    sensor.min_range, sensor.max_range, value)))
        for link, stamp, seq, names, ranges in scans.values():
            if always or link.scan.matched:
                link.scan.publisher.put(encode(SonarScan(stamp, seq[0], names, ranges)))
                if not link.scan_sent:  # when its client's controller could start
                    link.scan_sent = True
                    log.info("first sonar scan of %s sent, sim time %.3f s", link.robot_id,
                             stamp)
        if len(result.scans):
            self.publish_scans(result, world)
        for event in result.collisions:
            log.info("collision: %s at (%.3f, %.3f) with %s, %d so far", event.robot_id,
                     event.x, event.y, event.hit, event.count)
            if event.robot_id in self.links or event.robot_id in self.pending:
                self.session.put(keys.collision_key(self.prefix, event.robot_id),
                                 encode(Collision(event.stamp, event.x, event.y, event.count,
                                                  event.hit)),
                                 congestion_control=self.congestion)

    def publish_scans(self, result: StepResult, world: World) -> None:
        """Each scan of the step as a LaserScan on its laser's key, while listened to."""
        scans, always = result.scans, self.always
        for k, (row, laser_row, seq, stamp) in enumerate(zip(
                scans.robot.tolist(), scans.laser.tolist(), scans.seq.tolist(),
                scans.stamp.tolist())):
            link = self.links.get(world.robot_id(row))
            laser = world.laser(laser_row)
            heard = link.lasers.get(laser.name) if link is not None else None
            if heard is not None and (always or heard.matched):
                heard.publisher.put(encode(laser_scan(laser, link.frame[laser.name], seq,
                                                      stamp, scans.ranges_of(k).tolist())))

    def publish_odometry(self, world: World) -> None:
        now, always = world.sim_time, self.always
        poses, velocities = world.poses(), world.velocities()
        for row, robot_id in enumerate(world.robot_ids):
            link = self.links.get(robot_id)
            if link is None:
                continue
            seq = link.odom_seq
            link.odom_seq += 1  # counted whether sent or not: a gap says "not listened to"
            if always or link.odom.matched:
                x, y, theta = poses[row].tolist()
                linear, angular = velocities[row].tolist()
                link.odom.publisher.put(encode(Odometry(now, seq, x, y, theta, linear,
                                                        angular)))

    def publish_clock(self, sim_time: float, realtime_factor: float) -> None:
        self._clock.put(encode(Clock(sim_time, realtime_factor)))


def laser_scan(laser, frame_id: str, seq: int, stamp: float, ranges: list[float]) -> LaserScan:
    """The LaserScan of one scan of ``laser`` (a LaserDescription)."""
    return LaserScan(stamp, seq, frame_id, laser.min_angle, laser.max_angle,
                     increment(laser), 0.0,
                     1.0 / laser.rate, laser.min_range, laser.max_range, ranges)
