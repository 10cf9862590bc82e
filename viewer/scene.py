"""The viewer's world model: what the simulator last said, kept thread-safe.

Zenoh callbacks call the ``on_*`` methods with a payload; each decodes it (msgspec, the
types of common.messages), checks that every number is finite, and stores it under one lock.
A payload that does not decode, or carries NaN or an infinity where none belongs, is counted
in ``bad_payloads`` and dropped; nothing here ever raises on bad input.

The robot list comes from ``P/server/status`` (see ``apply_status``): robots it does not list
are dropped, even if their odometry still arrives. ``frame()`` turns the state into the FRAME
dict of viewer/INTERFACE.md, JSON-safe (no NaN or infinity: ``null`` plus flags).
"""

from __future__ import annotations

import json
import math
import threading
import time

import msgspec

from common import keys
from common.messages import (
    Clock,
    Collision,
    LaserScan,
    MODES,
    MapInfo,
    Odometry,
    Range,
    RobotDescription,
    RobotState,
    ServerStatus,
    decode,
)

SERVER_FRESH = 3.0        # s: the simulator counts as up if its status answered this recently
DEFAULT_RADIUS = 0.2      # m: RobotDescription's default, shown until the description arrives
DESCRIPTION_TRIES = 3     # queries for one robot's description before settling for defaults
MAX_RECORDS = 20000       # robots not (yet) listed are kept at most up to this many
_finite = math.isfinite


class RobotView:
    """One robot, as the viewer knows it."""

    __slots__ = ("id", "x", "y", "theta", "linear", "angular", "stamp", "radius", "sonars",
                 "readings", "behaviour", "mode", "tracked_sonar", "zone", "collisions", "bump",
                 "listed", "added_at", "description_tries", "described", "dirty", "fragment",
                 "lasers", "scans", "faults")

    def __init__(self, robot_id: str):
        self.id = robot_id
        self.x = self.y = self.theta = self.linear = self.angular = 0.0
        self.stamp: float | None = None          # odometry stamp; None: no pose yet
        self.radius = DEFAULT_RADIUS
        self.sonars: list[tuple[str, str]] = []  # (name, the static JSON head of its entry)
        self.readings: dict[str, float] = {}     # sensor name -> latest range (may be +-inf)
        self.behaviour: str | None = None
        self.mode: str | None = None              # the controller's: searching / following
        self.tracked_sonar: str | None = None
        self.zone: str | None = None
        self.collisions = 0
        self.bump: str = "null"     # the latest collision as JSON: where, when, what it hit
        self.faults = ""            # its sensor faults in force (from the status), JSON tail
        self.listed = False         # named by the latest status (or spawned by the viewer)
        self.added_at = 0.0         # monotonic time it was listed
        self.description_tries = 0
        self.described = False
        self.dirty = True           # changed since its JSON fragment was made
        self.fragment: str | None = None
        self.lasers: list[tuple[str, str]] = []  # (name, the static JSON head of its entry)
        self.scans: dict[str, str] = {}  # laser name -> its latest scan's JSON tail


def map_dict(info: MapInfo) -> dict:
    return {"name": info.name, "bounds": [float(v) for v in info.bounds],
            "segments": [[float(v) for v in s] for s in info.segments]}


def _num(value: float) -> str:
    """A finite float as a JSON number, to 0.1 mm / 0.1 mrad (keeps frames small)."""
    return "%.4f" % value if _finite(value) else "null"


def _static(value: float) -> str:
    """A finite float that is made into JSON once (descriptions): the shortest form."""
    return repr(round(value, 4))


def _text(value: str | None) -> str:
    return "null" if value is None else json.dumps(value)


def _sonar_head(s) -> str:
    """The part of a sonar's FRAME entry that its description fixes, as open JSON."""
    return ('{"name":%s,"mount":[%s,%s,%s],"fov":%s,"min_range":%s,"max_range":%s,'
            % (json.dumps(s.name), _static(s.pose.x), _static(s.pose.y),
               _static(s.pose.theta), _static(s.field_of_view), _static(s.min_range),
               _static(s.max_range)))


def _laser_head(laser) -> str:
    """The part of a laser's FRAME entry that its description fixes, as open JSON."""
    return ('{"name":%s,"mount":[%s,%s,%s],"range_min":%s,"range_max":%s,'
            % (json.dumps(laser.name), _static(laser.pose.x), _static(laser.pose.y),
               _static(laser.pose.theta), _static(laser.min_range), _static(laser.max_range)))


def _scan_tail(scan: LaserScan) -> str:
    """A scan's own part of its FRAME entry: its angles and ranges (to the mm; null for
    no return or too close, as the sonars' ``range``)."""
    ranges = ",".join(["%.3f" % v if _finite(v) else "null" for v in scan.ranges])
    return ('"stamp":%.4f,"angle_min":%.6f,"angle_increment":%.6f,"ranges":[%s]}'
            % (scan.stamp, scan.angle_min, scan.angle_increment, ranges))


_NO_READING = '"range":null,"hit":false,"too_close":false}'
_NO_RETURN = _NO_READING                         # +inf: nothing within max_range
_TOO_CLOSE = '"range":null,"hit":false,"too_close":true}'   # -inf: closer than min_range


def _robot_json(r: RobotView) -> str:
    sonars = []
    readings = r.readings
    for name, head in r.sonars:
        value = readings.get(name)
        if value is None:
            sonars.append(head + _NO_READING)
        elif _finite(value):
            sonars.append('%s"range":%.4f,"hit":true,"too_close":false}' % (head, value))
        else:
            sonars.append(head + (_TOO_CLOSE if value < 0 else _NO_RETURN))
    lasers = ""  # only robots with lasers carry the key: the others' frames are as before
    if r.lasers:
        lasers = ',"lasers":[%s]' % ",".join(head + r.scans[name] for name, head in r.lasers
                                             if name in r.scans)
    # ids are valid robot ids ([A-Za-z0-9_.-]): nothing to escape
    return ('{"id":"%s","x":%.4f,"y":%.4f,"theta":%.4f,"linear":%.4f,"angular":%.4f,'
            '"radius":%s,"stamp":%.4f,"behaviour":%s,"mode":%s,"tracked_sonar":%s,'
            '"zone":%s,"collisions":%d,"bump":%s,"sonars":[%s]%s%s}'
            % (r.id, r.x, r.y, r.theta, r.linear, r.angular, _static(r.radius), r.stamp,
               _text(r.behaviour), _text(r.mode), _text(r.tracked_sonar), _text(r.zone),
               r.collisions, r.bump, ",".join(sonars), lasers, r.faults))


MAX_FAULTS_SHOWN = 64  # a robot's faults in a frame (the server allows 64 run-time ones)


def _faults_json(faults) -> str:
    """A robot's faults in force (SensorFaults from the status) as the frame's tail:
    ``,"faults":[...]``, or "" for none (the robots without faults keep their frames as
    before). Entries that are not well formed are left out."""
    entries = []
    for fault in faults[:MAX_FAULTS_SHOWN] if isinstance(faults, list) else ():
        if not (isinstance(fault.sensor, str) and len(fault.sensor) <= 64
                and isinstance(fault.kind, str) and len(fault.kind) <= 16
                and _finite(fault.at)
                and (fault.arg is None or _finite(fault.arg))):
            continue
        entries.append('{"sensor":%s,"kind":%s,"at":%s,"arg":%s}' % (
            json.dumps(fault.sensor), json.dumps(fault.kind), _num(fault.at),
            "null" if fault.arg is None else _num(fault.arg)))
    return ',"faults":[%s]' % ",".join(entries) if entries else ""


class Scene:
    """Thread-safe: callbacks, the status poller, HTTP handlers and the frame publisher."""

    def __init__(self, prefix: str = keys.DEFAULT_PREFIX, clock=time.monotonic):
        self.prefix = prefix
        self._clock = clock
        self.lock = threading.Lock()
        self.changed = threading.Event()   # set on every change; the publisher clears it
        self.robots: dict[str, RobotView] = {}   # every record; listed ones in status order
        self.sim_time = 0.0
        self.realtime_factor = 0.0
        self.map: dict | None = None
        self.map_version = 0
        self.map_listeners: list = []  # called with the new map dict (SSE: at once)
        self.map_name_reported: str | None = None  # the map name in the latest status
        self.need_map = True           # query P/map (at start, and after a restart)
        self.status_ok_at: float | None = None
        self.bad_payloads = 0
        self.restarts = 0              # times a server restart (or reset) was detected
        self._last_status_time: float | None = None
        self._last_clock_time: float | None = None
        self._deleted_at: dict[str, float] = {}   # ids the viewer deleted, and when
        self._server_flag = False
        self._seq = 0

    # ------------------------------------------------------------------ helpers
    def _bad(self) -> None:
        with self.lock:
            self.bad_payloads += 1

    def _decode(self, data: bytes, kind):
        try:
            return decode(data, kind)
        except (msgspec.DecodeError, TypeError, ValueError):
            self._bad()
            return None

    def _mark(self) -> None:
        self.changed.set()

    def _record(self, robot_id: str | None) -> RobotView | None:
        """The robot's record (call with the lock held); created unlisted if new."""
        robot = self.robots.get(robot_id)
        if robot is None and robot_id is not None and keys.valid_robot_id(robot_id) \
                and len(self.robots) < MAX_RECORDS:
            robot = self.robots[robot_id] = RobotView(robot_id)
        return robot

    # ------------------------------------------------------------------ streams (callbacks)
    def _update(self, robot_id: str | None, message, apply) -> None:
        """Apply a decoded, checked message to its robot's record and flag the change."""
        with self.lock:
            robot = self._record(robot_id)
            if robot is None:
                return
            apply(robot, message)
            robot.dirty = True
            listed = robot.listed
        if listed:
            self._mark()

    def on_odom(self, robot_id: str | None, data: bytes) -> None:
        odom = self._decode(data, Odometry)
        if odom is None:
            return
        if not (_finite(odom.x) and _finite(odom.y) and _finite(odom.theta)
                and _finite(odom.linear) and _finite(odom.angular) and _finite(odom.stamp)):
            self._bad()
            return
        self._update(robot_id, odom, _apply_odom)

    def on_sonar(self, robot_id: str | None, sensor: str, data: bytes) -> None:
        reading = self._decode(data, Range)
        if reading is None:
            return
        if math.isnan(reading.range) or not _finite(reading.stamp):
            self._bad()
            return
        self._update(robot_id, reading,
                     lambda robot, r: robot.readings.__setitem__(sensor, r.range))

    def on_scan(self, robot_id: str | None, laser: str, data: bytes) -> None:
        """A LaserScan: kept (as its FRAME JSON) for a laser the robot's description has."""
        scan = self._decode(data, LaserScan)
        if scan is None:
            return
        if not all(_finite(v) for v in (scan.stamp, scan.angle_min, scan.angle_increment)) \
                or any(math.isnan(v) for v in scan.ranges):
            self._bad()
            return
        tail = _scan_tail(scan)
        self._update(robot_id, scan, lambda robot, _: robot.scans.__setitem__(laser, tail))

    def on_state(self, robot_id: str | None, data: bytes) -> None:
        state = self._decode(data, RobotState)
        if state is not None:
            self._update(robot_id, state, _apply_state)

    def on_collision(self, robot_id: str | None, data: bytes) -> None:
        event = self._decode(data, Collision)
        if event is not None:
            self._update(robot_id, event, _apply_collision)

    def on_clock(self, data: bytes) -> None:
        clock = self._decode(data, Clock)
        if clock is None:
            return
        if not (_finite(clock.sim_time) and _finite(clock.realtime_factor)):
            self._bad()
            return
        with self.lock:
            restarted = (self._last_clock_time is not None
                         and clock.sim_time < self._last_clock_time)
            if restarted:
                self._restarted()
            self._last_clock_time = clock.sim_time
            # the status may have been a little ahead: never show time stepping back by it
            self.sim_time = (clock.sim_time if restarted
                             else max(self.sim_time, clock.sim_time))
            self.realtime_factor = clock.realtime_factor
        self._mark()

    def _restarted(self) -> None:
        """Simulated time went backwards: a new server (or a reset). Lock held."""
        self.need_map = True
        self.restarts += 1
        for robot in self.robots.values():  # a new world: old counts mean nothing, and
            robot.collisions, robot.bump = 0, "null"  # a body of the same id may differ
            robot.dirty = True
            robot.described, robot.description_tries = False, 0

    # ------------------------------------------------------------------ queries (worker)
    def apply_status(self, data: bytes, sent_at: float) -> bool:
        """A status reply (to a query sent at monotonic ``sent_at``); False if it is bad.

        Robots it does not list are dropped, unless the viewer itself spawned them after the
        query went out; robots the viewer deleted after it went out are not brought back.
        """
        status = self._decode(data, ServerStatus)
        if status is None:
            return False
        if not (_finite(status.sim_time) and _finite(status.realtime_factor)):
            self._bad()
            return False
        now = self._clock()
        with self.lock:
            restarted = ((self._last_status_time is not None
                          and status.sim_time < self._last_status_time)
                         or (self.map_name_reported is not None
                             and status.map != self.map_name_reported))
            if restarted:
                self._restarted()
            if self.map is not None and status.map != self.map["name"]:
                self.need_map = True
            if not self._server_flag:
                self.need_map = True   # back after an outage: the map may be another one
            self._last_status_time = status.sim_time
            self.map_name_reported = status.map
            self.sim_time = (status.sim_time if restarted or not self._server_flag
                             else max(self.sim_time, status.sim_time))
            self.realtime_factor = status.realtime_factor
            self.status_ok_at = now
            self._server_flag = True
            self._deleted_at = {i: t for i, t in self._deleted_at.items() if t > sent_at}
            wanted = {}
            for robot_id in status.robots:
                if robot_id in self._deleted_at or not keys.valid_robot_id(robot_id):
                    continue
                robot = self.robots.get(robot_id) or RobotView(robot_id)
                if not robot.listed:
                    robot.listed, robot.added_at = True, now
                faults = _faults_json(status.faults.get(robot_id, []))
                if faults != robot.faults:
                    robot.faults, robot.dirty = faults, True
                wanted[robot_id] = robot
            for robot_id, robot in self.robots.items():  # spawned by us while it travelled
                if robot_id not in wanted and robot.listed and robot.added_at > sent_at:
                    wanted[robot_id] = robot
            self.robots = wanted
        self._mark()
        return True

    def server_down_check(self) -> None:
        """Mark a change when the ``server`` flag goes false (status too old)."""
        with self.lock:
            fresh = self._fresh(self._clock())
            if self._server_flag and not fresh:
                self._server_flag = False
                flipped = True
            else:
                flipped = False
        if flipped:
            self._mark()

    def _fresh(self, now: float) -> bool:
        return self.status_ok_at is not None and now - self.status_ok_at < SERVER_FRESH

    @property
    def server(self) -> bool:
        with self.lock:
            return self._fresh(self._clock())

    def set_map(self, data: bytes) -> bool:
        info = self._decode(data, MapInfo)
        if info is None:
            return False
        if not all(_finite(v) for v in info.bounds) or \
                not all(_finite(v) for s in info.segments for v in s):
            self._bad()
            return False
        new = map_dict(info)
        with self.lock:
            self.need_map = False
            changed = new != self.map
            if changed:
                self.map = new
                self.map_version += 1
        if changed:
            for listener in self.map_listeners:
                listener(new)
        self._mark()
        return True

    def map_snapshot(self) -> tuple[int, dict | None]:
        with self.lock:
            return self.map_version, self.map

    def undescribed(self) -> list[str]:
        with self.lock:
            return [r.id for r in self.robots.values()
                    if r.listed and not r.described and r.description_tries < DESCRIPTION_TRIES]

    def description_asked(self, robot_ids) -> None:
        with self.lock:
            for robot_id in robot_ids:
                robot = self.robots.get(robot_id)
                if robot is not None:
                    robot.description_tries += 1

    def set_description(self, robot_id: str | None, data: bytes) -> None:
        description = self._decode(data, RobotDescription)
        if description is None:
            return
        values = [description.radius]
        for s in description.sensors:
            values += [s.pose.x, s.pose.y, s.pose.theta, s.field_of_view, s.min_range,
                       s.max_range]
        for laser in description.lasers:
            values += [laser.pose.x, laser.pose.y, laser.pose.theta, laser.min_range,
                       laser.max_range]
        if not all(_finite(v) for v in values):
            self._bad()
            return
        sonars = [(s.name, _sonar_head(s)) for s in description.sensors]
        lasers = [(laser.name, _laser_head(laser)) for laser in description.lasers]
        with self.lock:
            robot = self.robots.get(robot_id)
            if robot is None:
                return
            robot.radius, robot.sonars, robot.described = description.radius, sonars, True
            robot.lasers = lasers
            robot.dirty = True
        self._mark()

    # ------------------------------------------------------------------ the page's requests
    def add_robot(self, robot_id: str, x: float, y: float, theta: float,
                  stamp: float | None) -> None:
        """A robot the viewer spawned: listed now, at its spawn pose until odometry comes."""
        with self.lock:
            self._deleted_at.pop(robot_id, None)
            robot = self.robots.get(robot_id)
            if robot is None:
                robot = self.robots[robot_id] = RobotView(robot_id)
            if robot.stamp is None:
                robot.x, robot.y, robot.theta = x, y, theta
                robot.stamp = stamp if stamp is not None and _finite(stamp) else self.sim_time
                robot.dirty = True
            robot.listed, robot.added_at = True, self._clock()
        self._mark()

    def remove_robot(self, robot_id: str) -> None:
        with self.lock:
            self.robots.pop(robot_id, None)
            self._deleted_at[robot_id] = self._clock()
        self._mark()

    # ------------------------------------------------------------------ frames
    def frame_json(self) -> str:
        """The FRAME as JSON text (no NaN, no infinity): listed robots with a known pose.

        Each robot's JSON is cached and made again only when that robot changed, so a frame
        of a thousand robots costs little more than joining their strings.
        """
        now = self._clock()
        with self.lock:
            self._seq += 1
            fragments = []
            total = 0
            for r in self.robots.values():
                if not r.listed or r.stamp is None:
                    continue
                total += r.collisions
                if r.dirty or r.fragment is None:
                    r.fragment = _robot_json(r)
                    r.dirty = False
                fragments.append(r.fragment)
            head = ('{"seq":%d,"sim_time":%s,"realtime_factor":%s,"server":%s,'
                    '"robot_count":%d,"collisions":%d,"bad_payloads":%d,"robots":['
                    % (self._seq, _num(self.sim_time), _num(self.realtime_factor),
                       "true" if self._fresh(now) else "false", len(fragments), total,
                       self.bad_payloads))
        return head + ",".join(fragments) + "]}"

    def frame(self) -> dict:
        """The FRAME as a dict (parsed from ``frame_json``)."""
        return json.loads(self.frame_json())

    def complete(self) -> bool:
        """The map is known and every listed robot has odometry and its description."""
        with self.lock:
            return (self.map is not None and self.status_ok_at is not None
                    and all(r.stamp is not None and (r.described or r.description_tries
                                                     >= DESCRIPTION_TRIES)
                            for r in self.robots.values() if r.listed))

    def readings_complete(self) -> bool:
        """Every described sonar of every listed robot has had a reading."""
        with self.lock:
            return all(name in r.readings for r in self.robots.values() if r.listed
                       for name, _ in r.sonars)


def _apply_odom(robot: RobotView, odom: Odometry) -> None:
    robot.x, robot.y, robot.theta = odom.x, odom.y, odom.theta
    robot.linear, robot.angular, robot.stamp = odom.linear, odom.angular, odom.stamp


def _apply_state(robot: RobotView, state: RobotState) -> None:
    robot.behaviour, robot.tracked_sonar, robot.zone = (state.behaviour, state.tracked_sonar,
                                                        state.zone)
    robot.mode = state.mode if state.mode in MODES else None


def _apply_collision(robot: RobotView, event: Collision) -> None:
    robot.collisions = max(robot.collisions, event.count)
    if _finite(event.stamp) and _finite(event.x) and _finite(event.y):
        # hit: "wall", another robot's id, or null (an older server); ids need no escaping,
        # but a hostile "hit" might: json.dumps it
        hit = event.hit if isinstance(event.hit, str) and len(event.hit) <= 64 else None
        robot.bump = '{"hit":%s,"x":%.4f,"y":%.4f,"stamp":%.4f}' % (
            _text(hit), event.x, event.y, event.stamp)
