"""Layers beyond the paper, each switched on by its own parameter (all off by default).

They sit in the same subsumption stack as the paper's behaviours (robot/controller.py) and
speak only in the situations the paper names as its limits; ``ALL_LAYERS`` is the whole
stack, highest priority first. ``WallFollower`` leaves out a layer whose parameter is off,
so the paper's defaults run exactly the paper's layers.

    failover  (``check_sensors``)  the tracked sonar died (robot/senses.py): follow with a
                                   healthy one, turning round first if it sees nothing
    avoid     (``avoid``)          an obstacle ahead, seen by a sonar that looks ahead: turn
                                   away from the wall side until the way is clear; the
                                   paper's layers then follow the obstacle's side and come
                                   back to the wall behind it
    meet      (``meet``)           a robot coming head-on (the front range falls faster than
                                   the robot drives): keep right, the one with the wall on
                                   its right waits by it
    give_way  (``give_way``)       something close on the right that moves: stop, let it by
    leave     (``follow``: outer / inner)  the wall turns the wrong way: turn away from it,
                                   cross, and search for the other one
              (``hold_wall``, ``follow: any``)  the same, back to the kind (outer / inner)
                                   of the first wall classified, once the robot follows the
                                   other kind or lost what it followed from too close
    approach  (``approach``)       a wall too far, or lost at range: drive towards it
    corner    (``corner``)         out of range just after the wall was near: a tight swing
    look_round (``look_round``)    the start, no wall within maxLimit: turn round once on
                                   the spot, for one that is (behind, or in the blind sector)
    choose_side (``follow``: left / right)  searching, only the other side sees a wall:
                                   turn on the spot until the side asked for has it

(``guard``, the first layer beyond the paper, lives in robot/controller.py with the paper's:
robot/params/wall_follower_guarded.yaml predates this module.) robot/README.md has the table.
"""

from __future__ import annotations

import math

from robot.controller import (
    LAYERS,
    Band,
    Behaviour,
    Close,
    Command,
    ControllerParams,
    Far,
    FoundWall,
    Guard,
    Lost,
    Mode,
    OutOfRange,
    Percept,
    Proposal,
    Search,
    TooClose,
    TooFar,
    Zone,
    returns_something,
)

LEAVE_TURN, LEAVE_CROSS, TURN_ROUND = "leave_turn", "leave_cross", "turn_round"
CHOOSE, LOOK = "choose_side", "look_round"
CROSS_CLEAR = 1.0  # m: crossing, walls seen before this far are the one left behind


class Beyond(Behaviour):
    beyond = True
    switch = ""  # the parameter that switches the layer on

    @classmethod
    def enabled(cls, params: ControllerParams) -> bool:
        return bool(getattr(params, cls.switch))


def _nearest_return(percept: Percept, names) -> tuple[float, str] | None:
    hits = [(reading, name) for name in names
            if returns_something(reading := percept.readings.get(name), percept.sonars[name])]
    return min(hits) if hits else None


class Avoid(Beyond):
    """Something ahead, nearer than ``avoid_distance``, on a sonar that looks ahead: turn
    away from the wall being followed (searching: towards the side that sees farther; a
    side whose sonar reads too close is never chosen while the other is clear), slowing
    down as it comes nearer, and keep turning that way until the way is clear. Squeezed,
    with both side sonars too close: turn on the spot, or creep straight on once the way
    ahead is clear. The paper's layers then follow the obstacle's side and come back.
    Searching with a side sonar too close: turn away from it on the spot before anything
    drives on (the paper's found_wall would, at fast linear). Blocked (robot/senses.py:
    sonars frozen while the robot is told to move): back off slowly."""

    name, switch = "avoid", "avoid"

    def propose(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        fronts = [name for name, sonar in percept.sonars.items() if sonar.front]
        sides = [name for name, sonar in percept.sonars.items() if not sonar.front]
        ahead = _nearest_return(percept, fronts)
        blocked = ahead is not None and ahead[0] < p.avoid_distance
        cramped = {percept.sonars[n].side for n in sides if _too_close(percept, n)}
        if percept.monitor is not None and percept.monitor.blocked:
            return Proposal(self.name, Command(-p.search_start_linear, 0.0))
        if not blocked and state.mode is Mode.SEARCHING and len(cramped) == 1:
            return Proposal(self.name, Command(0.0, -next(iter(cramped)) * p.angular))
        if not blocked:
            if fronts and cramped == {1, -1}:  # squeezed, the way ahead clear: creep out
                return Proposal(self.name, Command(p.search_start_linear, 0.0))
            return None
        if state.behaviour == self.name:
            turn = state.avoid_side  # keep turning the way it started
        else:
            turn = -percept.towards_wall if state.mode is Mode.FOLLOWING \
                else _roomier_side(percept)
            if turn in cramped and -turn not in cramped:
                turn = -turn
            state.avoid_side = turn
        distance = max(0.0, ahead[0]) if math.isfinite(ahead[0]) else 0.0
        slow = p.min_limit_fraction * percept.sonars[ahead[1]].max_range
        scale = min(1.0, max(0.0, (distance - slow) / max(1e-9, p.avoid_distance - slow)))
        linear = 0.0 if cramped else p.low_linear * scale
        return Proposal(self.name, Command(linear, turn * p.angular))


def _too_close(percept: Percept, name: str) -> bool:
    return percept.thresholds[name].zone(percept.readings.get(name)) is Zone.TOO_CLOSE


def _roomier_side(percept: Percept) -> int:
    """+1 (left) or -1 (right): the side whose sonars see farther (left on a tie)."""
    best = {}
    for name, sonar in percept.sonars.items():
        if sonar.front:
            continue
        reading = percept.readings.get(name)
        far = math.inf if reading is None or not reading == reading else reading
        best[sonar.side] = min(best.get(sonar.side, math.inf), far)
    return -1 if best.get(-1, -math.inf) > best.get(1, -math.inf) else 1


class Failover(Beyond):
    """The tracked sonar is dead (silent or stuck). If a healthy side sonar has a wall
    within maxLimit now, track it. Otherwise the wall is on the dead side: turn round on
    the spot towards it, half a turn at least, until a healthy sonar has it, and follow
    the same wall the other way round (a whole turn with nothing seen: search)."""

    name, switch = "failover", "check_sensors"

    def propose(self, percept: Percept) -> Proposal | None:
        state, monitor = percept.state, percept.monitor
        if state.mode is not Mode.FOLLOWING or monitor.healthy(state.tracked):
            return None
        healthy = [name for name in (percept.trackable or percept.sonars)
                   if monitor.healthy(name) and not percept.sonars[name].front]
        hits = sorted(_hits_within_limit(percept, healthy))
        turning = state.task == TURN_ROUND and state.behaviour == self.name
        turned = abs(state.heading - state.task_heading) if turning else 0.0
        if hits and (not turning or turned >= math.pi - HALF_TURN_SLACK):
            return Proposal(self.name, Command(0.0, 0.0), track=hits[0][1], task="")
        if not turning:
            dead = percept.sonars[state.tracked]
            return Proposal(self.name, Command(0.0, dead.side * self.params.angular),
                            task=TURN_ROUND)
        if turned > 2 * math.pi:  # nothing all round: search
            return Proposal(self.name, Command(self.params.search_start_linear, 0.0),
                            give_up=True, task="")
        return Proposal(self.name, Command(0.0, state.task_side * self.params.angular))


HALF_TURN_SLACK = 0.3  # rad: turning round may stop this short of half a turn


def _hits_within_limit(percept: Percept, names):
    for name in names:
        reading = percept.readings.get(name)
        limit = percept.thresholds[name].max_limit
        if returns_something(reading, percept.sonars[name]) and reading < limit:
            yield reading, name


class Leave(Beyond):
    """``follow: outer`` or ``inner``. While following, the controller adds up its turning
    towards the wall (``turned``, robot/controller.py): going round a wall turns towards it,
    along a wall that encloses the robot away from it. Past ``classify_turn`` radians the
    wall is inner or outer, and the wrong kind is left for the other one. Where to: the
    middle of the path run along the wall so far (dead reckoning) lies inside the loop.
    An outer wall is left towards it once the robot has turned ``leave_outer_turn``
    radians (most of a loop: the inner wall is in there), an inner one at once, straight
    away from it. Turn on the spot to that heading, drive straight until a side sonar has
    a wall within maxRange (or ``cross_distance`` m), then search; the next wall is judged
    afresh."""

    name = "leave"

    @classmethod
    def enabled(cls, params: ControllerParams) -> bool:
        return params.follow in ("outer", "inner") or _holds(params)

    def propose(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        if state.mode is Mode.FOLLOWING:
            return self._hold(percept) if p.follow == "any" else self._judge(percept)
        if state.task == LEAVE_TURN:
            error = _wrap(state.task_target - state.heading)
            if abs(error) > 0.05:
                turn = math.copysign(min(p.angular, abs(error) / max(percept.dt, 0.1)), error)
                return Proposal(self.name, Command(0.0, turn))
            return Proposal(self.name, Command(p.fast_linear, 0.0), task=LEAVE_CROSS)
        return None

    def _judge(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        if abs(state.turned) < p.classify_turn:
            return None
        kind = "inner" if state.turned > 0 else "outer"
        state.wall_kind = kind
        if kind == p.follow:
            return None
        if kind == "outer" and abs(state.turned) < p.leave_outer_turn:
            return None  # most of a loop first, so that its middle is inside
        return self._leave(percept, kind, state.path_sum)

    def _leave(self, percept: Percept, kind: str, path_sum) -> Proposal:
        """Leave a wall of ``kind``: turn towards the middle of the path ``path_sum`` ran
        round (from an outer wall; away from it from an inner one), then cross. With no path
        yet, the middle is taken to lie away from the tracked wall."""
        state = percept.state
        sx, sy, total = path_sum
        middle = math.atan2(sy / total - state.y, sx / total - state.x) if total > 0 \
            else state.heading - percept.towards_wall * math.pi / 2
        if kind == "inner":  # away from the middle
            middle += math.pi
        return Proposal(self.name, Command(0.0, 0.0), give_up=True, task=LEAVE_TURN,
                        target=state.heading + _wrap(middle - state.heading))

    def _hold(self, percept: Percept) -> Proposal | None:
        """``hold_wall`` with ``follow: any``: the first wall classified (``classify_turn``)
        sets the kind to keep; the path run along walls of that kind keeps the middle of
        the loop (dead reckoning). Afterwards the kind of the wall followed is read at
        once from the way the robot goes round that middle: on the tracked side's wall,
        going round it towards that side is an inner wall, the other way an outer one.
        Judged only while following steadily (band, close, far), going round the middle
        rather than towards or away from it. The other kind for ``hold_judge`` m on end
        (another robot pushed it across, or it turned round on the spot and its sonar
        took the other wall): leave it, cross back and search, as ``follow: outer|inner``
        does."""
        state, p = percept.state, self.params
        if state.held_kind is None:
            if abs(state.turned) >= p.classify_turn:
                state.held_kind = "inner" if state.turned > 0 else "outer"
                state.held_sum = state.path_sum
            return None
        if percept.tracked_zone is Zone.OUT_OF_RANGE and state.too_close_at is not None \
                and percept.time - state.too_close_at < p.corner_clear \
                and state.behaviour not in ("corner", self.name):
            return self._back(percept, "outer" if state.held_kind == "inner" else "inner")
        kind = _kind_round(percept)
        if kind is None:
            return None
        if kind == state.held_kind:
            state.wrong_from = None
            return None
        if state.wrong_from is None:
            state.wrong_from = state.odometer
        if state.odometer - state.wrong_from < p.hold_judge:
            return None
        return self._back(percept, kind)

    def _back(self, percept: Percept, kind: str) -> Proposal:
        """Leave a wall of ``kind`` for the kind held, round the held path's middle."""
        percept.state.wrong_from = None
        return self._leave(percept, kind, percept.state.held_sum)


def _holds(params: ControllerParams) -> bool:
    return params.hold_wall and params.follow == "any"


STEADY = ("band", "close", "far")  # following layers that keep the robot along its wall
ROUND_FROM = 1.0  # m: nearer the middle than this, which way round is not judged
ROUND_SINE = 0.5  # the sine of the heading from the middle, at least: going round it


def _kind_round(percept: Percept) -> str | None:
    """The kind of the wall followed, from the way round the held middle (None: not now)."""
    state = percept.state
    sx, sy, total = state.held_sum
    if total <= 0 or state.behaviour not in STEADY or state.tracked is None:
        return None
    dx, dy = state.x - sx / total, state.y - sy / total
    radius = math.hypot(dx, dy)
    if radius < ROUND_FROM:
        return None
    across = (dx * math.sin(state.heading) - dy * math.cos(state.heading)) / radius
    if abs(across) < ROUND_SINE:
        return None
    way = 1 if across > 0 else -1  # +1: counter-clockwise round the middle
    return "inner" if way == percept.towards_wall else "outer"


class Cross(Beyond):
    """The second half of ``leave``, below ``avoid``: drive straight across from the wall
    left behind until a side sonar has a wall within maxRange (once ``CROSS_CLEAR`` m
    away) or ``cross_distance`` m are run, then search."""

    name = "leave"

    @classmethod
    def enabled(cls, params: ControllerParams) -> bool:
        return Leave.enabled(params)

    def propose(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        if state.task != LEAVE_CROSS or state.mode is not Mode.SEARCHING:
            return None
        sides = [n for n, sonar in percept.sonars.items() if not sonar.front]
        gone = state.odometer - state.task_odometer
        arrived = gone > CROSS_CLEAR and any(
            reading <= percept.thresholds[name].max_range
            for reading, name in _hits(percept, sides))
        if gone < p.cross_distance and not arrived:
            return Proposal(self.name, Command(p.fast_linear, 0.0))
        return Proposal("search", Command(p.fast_linear, 0.0), task="")


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _hits(percept: Percept, names):
    for name in names:
        reading = percept.readings.get(name)
        if returns_something(reading, percept.sonars[name]):
            yield reading, name


class ChooseSide(Beyond):
    """``follow: left`` or ``right``, searching: the side asked for sees nothing but the
    other does: turn on the spot towards the other side's wall, and keep turning (the wall
    passes the blind sector ahead on its way) until the side asked for has it; FoundWall
    then tracks it (only that side's sonars are trackable). A whole turn for nothing:
    give up turning and search on."""

    name = "choose_side"

    @classmethod
    def enabled(cls, params: ControllerParams) -> bool:
        return params.follow in ("left", "right")

    def propose(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        if state.mode is not Mode.SEARCHING:
            return None
        if _nearest_return(percept, percept.trackable or ()) is not None:
            return None  # the side asked for has a wall: found_wall takes it
        if state.task == CHOOSE and state.behaviour == self.name:
            if abs(state.heading - state.task_heading) > 2 * math.pi:
                return Proposal("search", Command(p.search_start_linear, 0.0), task="")
            return Proposal(self.name, Command(0.0, state.task_side * p.angular))
        if state.task is not None:
            return None
        others = [name for name, sonar in percept.sonars.items()
                  if not sonar.front and name not in (percept.trackable or ())]
        nearest = _nearest_return(percept, others)
        if nearest is None:
            return None
        side = percept.sonars[nearest[1]].side
        return Proposal(self.name, Command(0.0, side * p.angular), task=CHOOSE)


class LookRound(Beyond):
    """The start: searching for the first wall, and no sonar that may be tracked has a wall
    within maxLimit. The paper's robot drives straight ahead, or takes a wall seen at the
    edge of range, while the wall beside it may lie behind it or in the blind sector ahead.
    Turn round once on the spot first (away from the side that sees something at range, if
    one does); as soon as a trackable sonar has a wall within maxLimit, found_wall takes it
    (a wall too close is taken here, turning away from it on the spot as (a) does:
    ``avoid`` would turn away from it before anything tracks it, and a small wall slips out
    of the cone, the robot then searching away from it). A whole turn without one: on as
    the paper (the far wall, or the search), one turn later. Once per controller run: a
    wall within maxLimit, or the turn done, and it speaks no more (a search after
    ``leave`` or ``lost`` takes the next wall met, as before)."""

    name, switch = "look_round", "look_round"

    def propose(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        if state.looked or state.mode is not Mode.SEARCHING or state.wall_found_at is not None:
            return None
        names = percept.trackable if percept.trackable is not None else tuple(percept.sonars)
        hits = list(_hits(percept, names))
        near = [(reading, name) for reading, name in hits
                if reading < percept.thresholds[name].max_limit]
        if near:
            state.looked = True
            reading, name = min(near)
            if _too_close(percept, name):  # take it now, turning away as (a) does
                side = percept.sonars[name].side
                return Proposal(self.name, Command(0.0, -side * p.angular), track=name)
            return None  # found_wall takes it
        if state.task == LOOK:
            if abs(state.heading - state.task_heading) >= 2 * math.pi:
                state.looked, state.task = True, None  # nothing nearer all round
                return None
            return Proposal(self.name, Command(0.0, state.task_side * p.angular))
        if state.task is not None:
            return None
        turn = -percept.sonars[min(hits)[1]].side if hits else 1  # the other way first
        return Proposal(self.name, Command(0.0, turn * p.angular), task=LOOK)


class Approach(Beyond):
    """Open floor: the tracked wall is far (too far, or lost at range) and has not been
    near lately. The paper stops and turns towards it (e), which swings a side sonar off a
    far wall, then circles (f) without reaching it. Instead drive on, fast, turning gently
    towards it as (d) does (straight on once it is out of range): a sonar turned forward
    keeps seeing the wall as the robot closes in, until (d) and the band take over."""

    name, switch = "approach", "approach"

    def propose(self, percept: Percept) -> Proposal | None:
        p = self.params
        zone = percept.tracked_zone
        if zone not in (Zone.TOO_FAR, Zone.OUT_OF_RANGE) or self._near(percept):
            return None
        turn = p.far_angular if p.far_angular is not None else p.angular
        if zone is Zone.OUT_OF_RANGE:
            turn = 0.0  # lost at range: the wall is still ahead and to that side
        return Proposal(self.name, Command(p.fast_linear, turn * percept.towards_wall))

    def _near(self, percept: Percept) -> bool:
        return _near_lately(percept.state, percept.time, self.params)


def _near_lately(state, now: float, p: ControllerParams) -> bool:
    """The tracked wall was within maxLimit ``corner_window`` s ago at most: out of range
    now, it turned a corner (else it was only ever seen at the edge of range)."""
    return state.seen_at is not None and now - state.seen_at <= p.corner_window


class Corner(Beyond):
    """Out of range, and the wall was near lately (``_near_lately``): it turned away (a
    corner, or a wall too small to be seen while going round it). Swing round on a circle
    of ``corner_linear / corner_angular_tight`` metres, tight enough to bring the sonar back
    to a 1 m wall; once the wall has not been near for the window, the paper's wide (f).
    Lost from too close (less than ``corner_clear`` s ago: it turned away on the spot from
    something at its side, often another robot, and now sees nothing), drive straight on
    first: a swing at once would come back into what is beside it, out of the sonars' view."""

    name, switch = "corner", "corner"

    def propose(self, percept: Percept) -> Proposal | None:
        p = self.params
        if percept.tracked_zone is not Zone.OUT_OF_RANGE:
            return None
        state = percept.state
        if not _near_lately(state, percept.time, p):
            return None
        if state.too_close_at is not None and percept.time - state.too_close_at < p.corner_clear:
            return Proposal(self.name, Command(p.corner_linear, 0.0))  # clear of it first
        return Proposal(self.name, Command(p.corner_linear,
                                           p.corner_angular_tight * percept.towards_wall))


class GiveWay(Beyond):
    """Other robots: something within ``give_way_distance`` on a right-hand sonar that is
    not the tracked one: stop and let it pass (priority to the right: of two robots whose
    paths converge, exactly one has the other on its right). Given up as soon as the
    thing shows it does not move (its range unchanged for a second), after ``yield_for``
    s at most, and not taken up again before it has gone out of that distance."""

    name, switch = "give_way", "give_way"

    def propose(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        rights = [n for n, sonar in percept.sonars.items()
                  if sonar.side < 0 and not sonar.front and n != state.tracked]
        near = _nearest_return(percept, rights)
        if near is None or near[0] >= p.give_way_distance:
            state.gave_way = False
            return None
        if state.gave_way:
            return None  # waited already: that one is not going to move
        if state.behaviour == self.name:  # waiting already
            waited = percept.time - state.wait_since
            moved = abs(near[0] - state.wait_reading) > STILL
            if waited > p.yield_for or (percept.time - state.wait_still >= STILL_FOR
                                        and not moved):
                state.gave_way = True
                return None
            if moved:  # it moves: wait from its new range
                state.wait_reading, state.wait_still = near[0], percept.time
            return Proposal(self.name, Command(0.0, 0.0))
        state.wait_since = state.wait_still = percept.time
        state.wait_reading = near[0]
        return Proposal(self.name, Command(0.0, 0.0))


STILL, STILL_FOR = 0.02, 1.0  # m, s: a range that moves less in that time is a wall's


class Meet(Beyond):
    """Other robots head-on on the same wall: one follows it on its left, the other on its
    right, and ``avoid`` alone turns both away from the wall, towards the middle, still in
    each other's way. A robot coming is told from a wall or an obstacle by the front sonar
    alone: its range falls faster than the robot's own speed (odometry) can explain, by
    ``meet_margin`` over the last ``CLOSING_OVER`` s. Within ``meet_distance``, keep right:
    the robot with the wall on its right stops and waits by its wall, so the other, whose
    ``avoid`` turns it away from its wall (to its right as well), passes on the outside.
    The wait ends once the way ahead is clear, or after ``yield_for`` s (then ``avoid``
    takes what is still there for an obstacle, and it is not waited for again before the
    way has been clear). Waiting until a still range shows a wall (as give_way does) ends
    it too early: the other robot stops too while it turns away."""

    name, switch = "meet", "meet"

    def propose(self, percept: Percept) -> Proposal | None:
        state, p = percept.state, self.params
        fronts = [name for name, sonar in percept.sonars.items() if sonar.front]
        ahead = _nearest_return(percept, fronts)
        now = percept.time
        seen = [s for s in state.front_seen if now - s[0] <= CLOSING_OVER]
        if ahead is not None and math.isfinite(ahead[0]):
            seen.append((now, ahead[0], state.odometer, state.heading))
        else:
            seen = []
        state.front_seen = tuple(seen)
        near = ahead is not None and ahead[0] < p.meet_distance
        if not near:
            state.meet_since, state.met = None, False
            return None
        if state.met or state.mode is not Mode.FOLLOWING or percept.towards_wall > 0:
            return None
        if state.meet_since is None:
            if not _coming(seen, p.meet_margin):
                return None
            state.meet_since = now
        if now - state.meet_since > p.yield_for:
            state.meet_since, state.met = None, True  # waited enough: go on
            return None
        return Proposal(self.name, Command(0.0, 0.0))


CLOSING_OVER = 0.5  # s: the front range's fall is measured over this


def _coming(seen, margin: float) -> bool:
    """The front range fell faster than the robot drove, by ``margin`` m/s, while it drove
    on nearly straight (a turn sweeps the front sonar along a wall, which can look alike)."""
    if len(seen) < 3 or seen[-1][0] - seen[0][0] < CLOSING_OVER / 2:
        return False
    (t0, r0, o0, h0), (t1, r1, o1, h1) = seen[0], seen[-1]
    return abs(h1 - h0) < STRAIGHT and (r0 - r1) - (o1 - o0) > margin * (t1 - t0)


STRAIGHT = 0.15  # rad turned at most over the window


ALL_LAYERS: tuple[type[Behaviour], ...] = (  # highest priority first
    Failover, ChooseSide, Leave, LookRound, Meet, Avoid, Guard, GiveWay, Cross, TooClose, Close,
    Band, Far, Lost, Approach, TooFar, Corner, OutOfRange, FoundWall, Search)

assert [layer for layer in ALL_LAYERS if not issubclass(layer, Beyond)] == list(LAYERS)

__all__ = ["ALL_LAYERS", "Avoid", "Failover", "Leave", "Cross", "ChooseSide", "GiveWay", "Meet",
           "Approach", "Corner", "LookRound"]
