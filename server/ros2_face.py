"""The server's second face, off by default (``wallsim server --ros2``): ROS 2 topics in
rmw_zenoh's own wire format (common/ros2.py) on the server's own session, so that ROS 2
tools and nodes (Jazzy and later, ``RMW_IMPLEMENTATION=rmw_zenoh_cpp``) see each robot
with no bridge process. docs/ros2.md is the user's guide.

One ROS node, ``/wallsim``. For each robot whose id and sensor names are valid ROS names:
``/<id>/sonar/<sensor>`` (sensor_msgs/Range), ``/<id>/scan/<laser>``
(sensor_msgs/LaserScan), ``/<id>/odom`` (nav_msgs/Odometry, frame
``map``, child ``<id>/base_link``), a ``/<id>/cmd_vel`` subscription (geometry_msgs/Twist)
and its frames on ``/tf``; one ``/clock`` with simulated time. Entities are declared at
spawn and undeclared at delete, so the ROS graph follows the world. Commands from every
robot's ``cmd_vel`` arrive through one Zenoh subscriber and go to the server's command
queue, to be checked exactly as wallsim's own Twists are.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from common import ros2
from common.errors import WallsimError
from common.messages import RobotDescription
from server.engine import StepResult, World
from server.lasers import increment

log = logging.getLogger("wallsim.server")



@dataclass
class RosLink:
    """A robot's ROS endpoints (kept referenced) and its static sensor frames."""

    sonars: dict[str, ros2.Ros2Publisher]
    odom: ros2.Ros2Publisher
    cmd_vel: ros2.Ros2Subscriber
    sensor_frames: list[tuple[str, float, float, float]]  # (child frame, x, y, theta)
    lasers: dict[str, ros2.Ros2Publisher]

    def entities(self) -> list:
        return [*self.sonars.values(), *self.lasers.values(), self.odom, self.cmd_vel]


class Ros2Face:
    """ROS 2 endpoints mirroring the server's own streams; ``on_command(key, payload)``
    receives every robot's CDR Twist (from a Zenoh thread: keep it a queue put)."""

    def __init__(self, session: zenoh.Session, domain_id: int,
                 on_command: Callable[[str, bytes], None]):
        self.domain_id = domain_id
        self.node = ros2.Ros2Node(session, domain_id, "wallsim")
        self.links: dict[str, RosLink] = {}
        self._listened: dict[ros2.Ros2Publisher, list[bool]] = {}
        self._listeners: dict[ros2.Ros2Publisher, object] = {}
        self._clock = self.node.publisher(ros2.CLOCK_TOPIC, ros2.CLOCK)
        self._tf = self.node.publisher(ros2.TF_TOPIC, ros2.TF_MESSAGE)
        self._commands = session.declare_subscriber(
            ros2.cmd_vel_key_all(domain_id),
            lambda sample: on_command(str(sample.key_expr), sample.payload.to_bytes()))

    def add_robot(self, robot_id: str, description: RobotDescription) -> None:
        """Declare the robot's ROS endpoints; a robot whose id or sensor names ROS refuses
        (ROS names: letters, digits and '_', no leading digit) gets none, and says why."""
        names = [robot_id, *(s.name for s in description.sensors),
                 *(laser.name for laser in description.lasers)]
        if not all(ros2.valid_ros_token(name) for name in names):
            log.warning("ros2: %s gets no ROS topics: its id and sensor names must be ROS "
                        "names (letters, digits, '_'; not starting with a digit)", robot_id)
            return
        declared = []

        def keep(entity):
            declared.append(entity)
            return entity

        try:
            self.links[robot_id] = RosLink(
                sonars={s.name: keep(self.node.publisher(ros2.sonar_topic(robot_id, s.name),
                                                         ros2.RANGE))
                        for s in description.sensors},
                odom=keep(self.node.publisher(ros2.odom_topic(robot_id), ros2.ODOMETRY)),
                # token only: the commands come through the one subscriber for all robots
                cmd_vel=keep(self.node.subscriber(ros2.cmd_vel_topic(robot_id), ros2.TWIST,
                                                  None)),
                sensor_frames=[(ros2.sensor_frame(robot_id, s.name), s.pose.x, s.pose.y,
                                s.pose.theta)
                               for s in (*description.sensors, *description.lasers)],
                lasers={laser.name: keep(self.node.publisher(
                    ros2.laser_topic(robot_id, laser.name), ros2.LASER_SCAN))
                    for laser in description.lasers})
        except (WallsimError, zenoh.ZError):
            for entity in declared:
                entity.undeclare()
            raise

    def remove_robot(self, robot_id: str) -> None:
        link = self.links.pop(robot_id, None)
        if link is not None:
            for entity in link.entities():
                self._listened.pop(entity, None)
                listener = self._listeners.pop(entity, None)
                if listener is not None:
                    listener.undeclare()
                entity.undeclare()

    def _heard(self, publisher: ros2.Ros2Publisher, now: float = 0.0) -> bool:
        """Whether anyone subscribes to the publisher's topic: nothing is encoded for a
        topic nobody reads. A matching listener per publisher keeps the answer (asking
        Zenoh at each put costs about 30 us in a big world)."""
        flag = self._listened.get(publisher)
        if flag is None:
            flag = self._listened[publisher] = [False]

            def on_matching(status, flag=flag) -> None:
                flag[0] = status.matching

            self._listeners[publisher] = publisher.zenoh_publisher.declare_matching_listener(
                zenoh.handlers.Callback(on_matching, indirect=False))
        return flag[0]

    def publish(self, result: StepResult, world: World) -> None:
        """A step's readings as Range messages (right after the step: the readings' rows
        are the world's rows until it changes)."""
        readings = result.readings
        if self.links and len(result.scans):
            self._publish_scans(result, world)
        if not self.links or not len(readings.robot):
            return
        now = time.monotonic()
        ids, sensors = world.robot_id, world.sensor
        for row, s, stamp, value in zip(readings.robot.tolist(), readings.sensor.tolist(),
                                        readings.stamp.tolist(), readings.range.tolist()):
            robot_id = ids(row)
            link = self.links.get(robot_id)
            if link is None:
                continue
            sensor = sensors(s)
            publisher = link.sonars[sensor.name]
            if not self._heard(publisher, now):
                continue
            publisher.put(ros2.encode_range(
                stamp, ros2.sensor_frame(robot_id, sensor.name), value,
                field_of_view=sensor.field_of_view, min_range=sensor.min_range,
                max_range=sensor.max_range, variance=sensor.noise_std ** 2))

    def _publish_scans(self, result: StepResult, world: World) -> None:
        """Each laser scan of the step as a sensor_msgs/LaserScan (REP-117 ranges, as
        wallsim's own LaserScan), while a ROS node subscribes to it."""
        scans, now = result.scans, time.monotonic()
        for k, (row, laser_row, stamp) in enumerate(zip(
                scans.robot.tolist(), scans.laser.tolist(), scans.stamp.tolist())):
            robot_id = world.robot_id(row)
            link = self.links.get(robot_id)
            if link is None:
                continue
            laser = world.laser(laser_row)
            publisher = link.lasers.get(laser.name)
            if publisher is None or not self._heard(publisher, now):
                continue
            publisher.put(ros2.encode_laser_scan(
                stamp, ros2.sensor_frame(robot_id, laser.name), scans.ranges_of(k).tolist(),
                angle_min=laser.min_angle, angle_max=laser.max_angle,
                angle_increment=increment(laser), range_min=laser.min_range,
                range_max=laser.max_range, scan_time=1.0 / laser.rate))

    def publish_odometry(self, world: World) -> None:
        """Each robot's Odometry, and one /tf message with every robot's frames: map to
        ``<id>/base_link`` and the body to each sensor (re-sent each time: /tf_static is
        TRANSIENT_LOCAL, which this face does not offer)."""
        now = world.sim_time
        if not self.links:
            return
        wall = time.monotonic()
        tf = self._heard(self._tf, wall)
        poses, velocities = world.poses(), world.velocities()
        transforms = []
        for row, robot_id in enumerate(world.robot_ids):
            link = self.links.get(robot_id)
            if link is None:
                continue
            odom = self._heard(link.odom, wall)
            if not (odom or tf):
                continue
            x, y, theta = poses[row].tolist()
            base = ros2.base_frame(robot_id)
            if odom:
                linear, angular = velocities[row].tolist()
                link.odom.put(ros2.encode_odometry(now, base, x, y, theta, linear, angular))
            if tf:
                transforms.append(ros2.Transform(now, ros2.MAP_FRAME, base, x, y, theta))
                transforms.extend(ros2.Transform(now, base, child, sx, sy, st)
                                  for child, sx, sy, st in link.sensor_frames)
        if transforms:
            self._tf.put(ros2.encode_tf(transforms))

    def publish_clock(self, sim_time: float) -> None:
        if self._heard(self._clock, time.monotonic()):
            self._clock.put(ros2.encode_clock(sim_time))

    def close(self) -> None:
        for listener in self._listeners.values():
            listener.undeclare()
        self._listeners.clear()
        self._commands.undeclare()
        self.node.close()


def decode_command(payload: bytes) -> tuple[float, float]:
    """linear.x and angular.z of a CDR Twist (``ros2.Ros2WireError`` if it is not one)."""
    linear, angular = ros2.decode_twist(payload)
    return float(linear), float(angular)


def parse_spawn(text: str) -> tuple[str, tuple[float, float, float] | None]:
    """``--spawn ID[@X,Y,THETA]``: a robot id and an optional pose (metres, radians)."""
    robot_id, at, pose = text.partition("@")
    if not at:
        return robot_id, None
    parts = pose.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise WallsimError("--spawn", f"expected ID[@X,Y,THETA] with finite numbers, got "
                           f"{text[:100]!r}")
    x, y, theta = (*values, 0.0)[:3]
    return robot_id, (x, y, theta)
