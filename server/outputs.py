"""Every stream the server publishes: each robot's sonars, odometry and collisions, and the
clock. Publishers are declared when a body is made and undeclared when it goes, so that a
subscriber's matching status follows the world.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import zenoh

from common import keys
from common.messages import ULTRASOUND, Clock, Collision, Odometry, Range, RobotDescription, encode
from server.engine import StepResult, World

log = logging.getLogger("wallsim.server")


@dataclass
class RobotLink:
    """A robot's publishers (kept referenced: dropping one undeclares it)."""

    sonars: dict[str, zenoh.Publisher]
    odom: zenoh.Publisher
    collision: zenoh.Publisher
    odom_seq: int = 0

    def publishers(self) -> list[zenoh.Publisher]:
        return [*self.sonars.values(), self.odom, self.collision]


class Outputs:
    def __init__(self, session: zenoh.Session, prefix: str,
                 congestion: zenoh.CongestionControl):
        self.session, self.prefix, self.congestion = session, prefix, congestion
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
                sonars={s.name: publisher(keys.sonar_key(p, robot_id, s.name))
                        for s in description.sensors},
                odom=publisher(keys.odom_key(p, robot_id)),
                collision=publisher(keys.collision_key(p, robot_id)))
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
        ids, sensors = world.robot_id, world.sensor
        for row, s, seq, stamp, value in zip(readings.robot.tolist(), readings.sensor.tolist(),
                                             readings.seq.tolist(), readings.stamp.tolist(),
                                             readings.range.tolist()):
            robot_id = ids(row)
            link = self.links.get(robot_id)
            if link is None:
                continue
            sensor = sensors(s)
            message = Range(stamp, seq, f"{robot_id}/{sensor.name}", ULTRASOUND,
                            sensor.field_of_view, sensor.min_range, sensor.max_range, value)
            link.sonars[sensor.name].put(encode(message))
        for event in result.collisions:
            log.info("collision: %s at (%.3f, %.3f) with %s, %d so far", event.robot_id,
                     event.x, event.y, event.hit, event.count)
            link = self.links.get(event.robot_id)
            if link is not None:
                link.collision.put(encode(Collision(event.stamp, event.x, event.y, event.count,
                                                    event.hit)))

    def publish_odometry(self, world: World) -> None:
        now = world.sim_time
        poses, velocities = world.poses(), world.velocities()
        for row, robot_id in enumerate(world.robot_ids):
            link = self.links.get(robot_id)
            if link is None:
                continue
            x, y, theta = poses[row].tolist()
            linear, angular = velocities[row].tolist()
            link.odom.put(encode(Odometry(now, link.odom_seq, x, y, theta, linear, angular)))
            link.odom_seq += 1

    def publish_clock(self, sim_time: float, realtime_factor: float) -> None:
        self._clock.put(encode(Clock(sim_time, realtime_factor)))
