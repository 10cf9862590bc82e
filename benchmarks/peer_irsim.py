"""wallsim's engine against IR-SIM 2.12 (and irsim-x, its C++ build) on the same world, rays
and starts, for N robots, side by side in one run: simulated seconds per wall second, the
cost per robot per simulated second, and their ratios (medians of repeats).

    .venv/bin/pip install -e '.[bench]'          # ir-sim 2.12 into the project's venv
    .venv/bin/python benchmarks/peer_irsim.py     # N = 1, 10, 100, 1000
    .venv/bin/python benchmarks/peer_irsim.py --quick

The scene: the 78 wall segments of ``maps/dd.yaml`` (IR-SIM gets one linestring obstacle
per connected wall: the arena's edge and the two Ds), discs of radius 0.2 m with diff drive
limited to 0.5 m/s and 1.5 rad/s, two sonars per robot (31 rays over 0.5236 rad, 0.3-3.0 m,
on the rim 45 degrees forward of each side; in IR-SIM a lidar2d per sonar with the same
span, beams and offset), the same seeded starts, the same constant command (0.3 m/s,
1 rad/s) for a fixed simulated duration. Each start keeps its whole turning circle clear of
the walls, so every robot moves all run in both (IR-SIM's ``stop`` mode halts a robot for
good at its first contact, wallsim's robot keeps pushing: robots at walls would cost them
differently). Robots do not see or block each other (wallsim's engine on main has no robot
bodies; IR-SIM's robots are ``unobstructed``), so starts may overlap; ``--robots-interact``
turns interaction on in both where the engine supports it, with starts apart.

Two ways of driving each:
- like for like: a 0.02 s physics step and sensors read at 10 Hz in both. wallsim:
  ``World.step(0.02)``; IR-SIM: ``env.step`` with ``step_time 0.02``, its sensor pass
  skipped on the four ticks of five that read nothing (IR-SIM scans on every step and has
  no sensor rate of its own), headless.
- as each is normally driven: wallsim ``World.step_to_next_reading()``; IR-SIM ``env.step``
  at its default ``step_time`` of 0.1 s (so it integrates 5 times fewer physics steps).
Both get their command at the rate their API takes it: wallsim a ``command`` per robot at
every reading (as the controller loop does), IR-SIM an action per robot at every step.

IR-SIM runs in child processes (``--serve``: JSON lines on stdin/stdout), one per package, so
irsim-x, which installs the same ``irsim`` package, can live in its own venv
(``--irsimx-python``, default ``.venv/irsimx/bin/python`` if present). Runs are capped in
wall time (``--cap``) and report what they reached; ``measure()`` returns the figures as a
dict for ``wallsim bench``.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MAP = ROOT / "maps" / "dd.yaml"
IRSIMX_PYTHON = ROOT / ".venv" / "irsimx" / "bin" / "python"
SIZES = (1, 10, 100, 1000)
TICK = 0.02          # physics step, s (wallsim's 50 Hz)
PERIOD = 0.1         # sensor period, s (10 Hz)
TICKS_PER_READING = 5
NATIVE_IRSIM_STEP = 0.1  # IR-SIM's default step_time
MODES = ("lfl", "native")
MODE_NAMES = {"lfl": "like for like (0.02 s step, 10 Hz sensors)",
              "native": "as each is normally driven"}


# ---------------------------------------------------------------------- the scene
def scenario(n: int, seed: int = 1, linear: float = 0.3, angular: float = 1.0,
             rays: int = 31, interact: bool = False) -> dict:
    """Everything both simulators are given, as plain data (JSON for the IR-SIM child)."""
    sys.path.insert(0, str(ROOT))
    from common.description import load_description
    from common.maps import load_map

    world_map = load_map(MAP)
    description = load_description()
    segments = np.asarray(world_map.segments, float).reshape(-1, 4)
    turn = linear / angular if angular and abs(linear / angular) <= MAX_CLEAR_TURN else None
    spacing = 2 * description.radius + 0.05 if interact else None
    sensors = [{"name": s.name, "x": s.pose.x, "y": s.pose.y, "theta": s.pose.theta,
                "fov": s.field_of_view, "rays": rays, "min": s.min_range, "max": s.max_range,
                "rate": s.rate} for s in description.sensors]
    return {"n": n, "seed": seed, "bounds": list(world_map.bounds),
            "segments": segments.tolist(), "polylines": polylines(segments),
            "starts": draw_starts(n, segments, world_map.bounds, description.radius, seed,
                                  turn_radius=turn, spacing=spacing),
            "turn_radius": turn,
            "radius": description.radius,
            "limits": [description.limits.linear, description.limits.angular],
            "sensors": sensors, "command": [linear, angular], "interact": interact}


def polylines(segments: np.ndarray) -> list[list[list[float]]]:
    """Chains of consecutive segments that share endpoints (one per wall in dd.yaml)."""
    lines: list[list[list[float]]] = []
    for x1, y1, x2, y2 in segments.tolist():
        if lines and math.dist(lines[-1][-1], (x1, y1)) < 1e-9:
            lines[-1].append([x2, y2])
        else:
            lines.append([[x1, y1], [x2, y2]])
    return lines


def _segment_distance(x: float, y: float, segments: np.ndarray) -> float:
    a, b = segments[:, :2], segments[:, 2:]
    e = b - a
    t = np.clip(((x - a[:, 0]) * e[:, 0] + (y - a[:, 1]) * e[:, 1])
                / np.maximum((e * e).sum(axis=1), 1e-300), 0.0, 1.0)
    return float(np.min(np.hypot(a[:, 0] + t * e[:, 0] - x, a[:, 1] + t * e[:, 1] - y)))


def draw_starts(n: int, segments: np.ndarray, bounds, radius: float, seed: int,
                turn_radius: float | None = None, spacing: float | None = None,
                margin: float = 0.05) -> list[list[float]]:
    """n poses, headings uniform (random sequential placement, seeded). Each body is clear
    of every wall and inside the arena by ``margin``; with ``turn_radius`` (signed, v / w)
    along its whole turning circle, so that under the constant command no robot ever meets
    a wall; with ``spacing``, starts are also that far apart (for robots that interact)."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = bounds
    turn = turn_radius or 0.0
    reach = abs(turn) + radius + margin  # from the circle's centre (the body's if no turn)
    grid: dict[tuple[int, int], list[tuple[float, float]]] = {}
    cell = spacing or 1.0
    starts: list[list[float]] = []
    tries = 0
    while len(starts) < n:
        tries += 1
        if tries > 1000 * n + 10_000:
            raise RuntimeError(f"could not place {n} robots clear of the walls"
                               + (" and of each other" if spacing else ""))
        x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
        theta = rng.uniform(-math.pi, math.pi)
        cx, cy = x - turn * math.sin(theta), y + turn * math.cos(theta)
        if not (xmin + reach <= cx <= xmax - reach and ymin + reach <= cy <= ymax - reach):
            continue
        if _segment_distance(cx, cy, segments) <= reach:
            continue
        key = (int(x // cell), int(y // cell))
        if spacing and any(math.dist((x, y), p) < spacing for i in (-1, 0, 1)
                           for j in (-1, 0, 1) for p in grid.get((key[0] + i, key[1] + j), ())):
            continue
        grid.setdefault(key, []).append((x, y))
        starts.append([float(x), float(y), float(theta)])
    return starts


MAX_CLEAR_TURN = 1.0  # m: a turning circle wider than this cannot be kept clear in dd


def classify(ranges, range_min: float, range_max: float) -> float:
    """A sonar's reading from its rays' ranges, as wallsim reports it (REP-117): the nearest
    hit, +inf when nothing is within max range, -inf when the nearest is under min range.
    IR-SIM clips to [min, max] and irsim-x reports raw hits, so both map the same way."""
    nearest = float(np.min(ranges))
    if nearest >= range_max - 1e-9:
        return math.inf
    if nearest <= range_min + 1e-12:
        return -math.inf
    return nearest


# ---------------------------------------------------------------------- wallsim (this process)
def _description(scn: dict):
    import msgspec
    from common.description import load_description

    base = load_description()
    sensors = [msgspec.structs.replace(s, rays=spec["rays"])
               for s, spec in zip(base.sensors, scn["sensors"])]
    return msgspec.structs.replace(base, sensors=sensors)


def _world_kwargs(scn: dict) -> dict:
    from server.engine import World

    if "robots_interact" in inspect.signature(World.__init__).parameters:
        return {"robots_interact": bool(scn["interact"])}
    if scn["interact"]:
        raise SystemExit("peer_irsim: --robots-interact: this engine has no robot bodies")
    return {}


class WallsimRun:
    """wallsim's engine on the scenario, through World's stable API only."""

    flavour = "wallsim"

    def __init__(self, scn: dict):
        sys.path.insert(0, str(ROOT))
        from common.maps import load_map

        self.scn = scn
        self.map = load_map(MAP)
        self.description = _description(scn)

    def build(self):
        from common.messages import Pose
        from server.engine import World

        start = time.perf_counter()
        world = World(self.map, physics_rate=1.0 / TICK, seed=self.scn["seed"],
                      **_world_kwargs(self.scn))
        world.reset(self.scn["seed"])
        ids = [f"r{i}" for i in range(self.scn["n"])]
        for rid, (x, y, theta) in zip(ids, self.scn["starts"]):
            world.spawn(rid, self.description, pose=Pose(x, y, theta))
        self._command(world, ids)
        return world, ids, time.perf_counter() - start

    def _command(self, world, ids) -> None:
        v, w = self.scn["command"]
        for rid in ids:
            world.command(rid, v, w)

    def run(self, mode: str, duration: float, cap: float) -> dict:
        world, ids, setup = self.build()
        end = duration - 1e-9
        start = time.perf_counter()
        calls = 0
        if mode == "lfl":
            while world.sim_time < end:
                for _ in range(TICKS_PER_READING):
                    result = world.step(TICK)
                    calls += 1
                    if len(result.readings):
                        self._command(world, ids)
                if time.perf_counter() - start > cap:
                    break
        else:
            while world.sim_time < end:
                world.step_to_next_reading()
                calls += 1
                self._command(world, ids)
                if time.perf_counter() - start > cap:
                    break
        wall = time.perf_counter() - start
        return {"wall": wall, "sim": world.sim_time, "calls": calls, "setup": setup}

    def check(self, duration: float) -> dict:
        """Readings and poses like for like, for the agreement check (not timed)."""
        world, ids, _ = self.build()
        first, robot0 = None, []
        while world.sim_time < duration - 1e-9:
            result = world.step(TICK)
            table = readings_table(world, result.readings, len(self.scn["sensors"]))
            if table is None:
                continue
            if first is None:
                first = table.tolist()
            robot0.append([result.sim_time, *table[0].tolist()])
            self._command(world, ids)
        return {"first": first, "robot0": robot0, "poses": world.poses().tolist(),
                "sim": world.sim_time}


def readings_table(world, readings, sensors: int) -> np.ndarray | None:
    """(robots, sensors) ranges from one step's readings, None if nothing read. The one
    place that knows how readings leave the engine: a list of SonarReading objects (main
    today) or arrays with ``robot`` and ``slot`` rows (the engine being rewritten)."""
    if not len(readings):
        return None
    table = np.full((len(world), sensors), np.nan)
    if hasattr(readings, "robot") and hasattr(readings, "slot"):
        table[np.asarray(readings.robot), np.asarray(readings.slot)] = np.asarray(readings.range)
        return table
    rows = {rid: i for i, rid in enumerate(world.robot_ids)}
    slots = {s.name: i for i, s in enumerate(world.description(world.robot_ids[0]).sensors)}
    for r in readings:
        table[rows[r.robot_id], slots[r.sensor.name]] = r.range
    return table


def warm_up_wallsim() -> None:
    """Compile (or load) the numba kernels and touch every path before timing."""
    scn = scenario(2, seed=0)
    runner = WallsimRun(scn)
    for mode in MODES:
        runner.run(mode, 0.5, 10.0)
    runner.check(0.2)


# ---------------------------------------------------------------------- IR-SIM (child process)
def irsim_world(scn: dict, step_time: float) -> dict:
    """The scenario as an IR-SIM world file (a dict to dump as YAML)."""
    xmin, ymin, xmax, ymax = scn["bounds"]
    v, w = scn["limits"]
    lidars = [{"name": "lidar2d", "range_min": s["min"], "range_max": s["max"],
               "angle_range": s["fov"], "number": s["rays"],
               "offset": [s["x"], s["y"], s["theta"]], "noise": False}
              for s in scn["sensors"]]
    return {
        "world": {"width": xmax - xmin, "height": ymax - ymin,
                  "offset": [xmin, ymin], "step_time": step_time, "collision_mode": "stop",
                  "control_mode": "auto"},
        "robot": [{"number": scn["n"], "distribution": {"name": "manual"},
                   "kinematics": {"name": "diff"},
                   "shape": {"name": "circle", "radius": scn["radius"]},
                   "state": scn["starts"], "vel_min": [-v, -w], "vel_max": [v, w],
                   "unobstructed": not scn["interact"], "sensors": lidars}],
        "obstacle": [{"shape": {"name": "linestring", "vertices": line}, "state": [0, 0, 0]}
                     for line in scn["polylines"]],
    }


class IrsimRun:
    """One IR-SIM build driven headless; lives in the ``--serve`` child."""

    def __init__(self):
        import irsim  # noqa: F401  (fail here, in hello, if it is missing)

        self.workdir = Path(tempfile.mkdtemp(prefix="wallsim-irsim-"))
        self.flavour, self.version = _irsim_version()
        self.scn: dict | None = None
        self.envs: dict[str, object] = {}

    def _make(self, step_time: float):
        import irsim
        import yaml

        path = self.workdir / f"dd_{self.scn['n']}_{step_time:g}.yaml"
        path.write_text(yaml.safe_dump(irsim_world(self.scn, step_time)))
        if "headless" in inspect.signature(irsim.env.EnvBase.__init__).parameters:
            return irsim.make(str(path), headless=True, log_level="ERROR")  # 2.12: no figure
        # irsim-x (IR-SIM's older API): no window, no plotting
        return irsim.make(str(path), display=False, disable_all_plot=True, log_level="ERROR")

    def build(self, scn: dict) -> dict:
        self.scn = scn
        self.envs.clear()
        v, w = scn["command"]
        self.actions = [np.array([[v], [w]], float) for _ in range(scn["n"])]
        setup = {}
        for mode, step_time in (("lfl", TICK), ("native", NATIVE_IRSIM_STEP)):
            start = time.perf_counter()
            self.envs[mode] = self._make(step_time)
            setup[mode] = time.perf_counter() - start
        return {"setup": setup}

    def _fresh(self, mode: str):
        env = self.envs[mode]
        start = time.perf_counter()
        env.reset()
        if hasattr(env, "_cpp"):  # irsim-x's reset leaves its C++ world where it was
            env._cpp.build()
        return env, time.perf_counter() - start

    def _step(self, env, sense: bool) -> None:
        if sense:
            env.step(self.actions, action_id=0)
            return
        with _sensors_off(env):
            env.step(self.actions, action_id=0)

    def run(self, mode: str, duration: float, cap: float) -> dict:
        env, setup = self._fresh(mode)
        periods = round(duration / PERIOD)
        start = time.perf_counter()
        calls = 0
        for _ in range(periods):
            if mode == "lfl":  # reads on the first tick of five, as wallsim (t = 0.02, 0.12...)
                for k in range(TICKS_PER_READING):
                    self._step(env, sense=(k == 0))
                    calls += 1
            else:
                env.step(self.actions, action_id=0)
                calls += 1
            if time.perf_counter() - start > cap:
                break
        wall = time.perf_counter() - start
        step_time = TICK if mode == "lfl" else NATIVE_IRSIM_STEP
        return {"wall": wall, "sim": calls * step_time, "calls": calls, "setup": setup,
                "stopped": sum(bool(r.stop_flag) for r in env.robot_list)}

    def check(self, duration: float) -> dict:
        env, _ = self._fresh("lfl")
        first, robot0 = None, []
        ticks = round(duration / TICK)
        for k in range(ticks):
            sense = k % TICKS_PER_READING == 0
            self._step(env, sense)
            if not sense:
                continue
            table = [[classify(s.range_data, s.range_min, s.range_max) for s in r.sensors]
                     for r in env.robot_list]
            if first is None:
                first = table
            robot0.append([(k + 1) * TICK, *table[0]])
        poses = [np.asarray(r.state, float).ravel()[:3].tolist() for r in env.robot_list]
        return {"first": first, "robot0": robot0, "poses": poses,
                "stopped": sum(bool(r.stop_flag) for r in env.robot_list),
                "sim": ticks * TICK}


@contextlib.contextmanager
def _sensors_off(env):
    """Skip the sensor pass of one env.step (an instance attribute shadows the method):
    IR-SIM 2.12's ``_objects_sensor_step``, irsim-x's ``_fast_sensor_step`` (which also
    runs its Python fallback)."""
    target, name = ((env._cpp, "_fast_sensor_step") if hasattr(env, "_cpp")
                    else (env, "_objects_sensor_step"))
    setattr(target, name, _nothing)
    try:
        yield
    finally:
        delattr(target, name)


def _nothing(*args, **kwargs) -> None:
    return None


def _irsim_version() -> tuple[str, str]:
    from importlib import metadata

    for dist in ("irsim-x", "ir-sim"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            return dist, metadata.version(dist)
    return "ir-sim", "unknown"


def serve() -> None:
    """The child's loop: one JSON request a line on stdin, one JSON reply a line on stdout
    (stdout itself is redirected to stderr, where IR-SIM prints)."""
    replies = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    run = None
    for line in sys.stdin:
        request = json.loads(line)
        op = request.pop("op")
        try:
            if op == "hello":
                run = IrsimRun()
                _warm_up(run)
                reply = {"flavour": run.flavour, "version": run.version,
                         "python": sys.version.split()[0]}
            elif op == "quit":
                if run is not None:
                    shutil.rmtree(run.workdir, ignore_errors=True)
                break
            else:
                reply = getattr(run, op)(**request)
        except Exception as exc:  # report to the parent, which names the flavour
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        replies.write(json.dumps(reply) + "\n")


def _warm_up(run: IrsimRun) -> None:
    run.build(_tiny_scenario())
    for mode in MODES:
        run.run(mode, 0.5, 10.0)
    run.check(0.2)


def _tiny_scenario() -> dict:
    return {"n": 2, "seed": 0, "bounds": [0, 0, 4, 4],
            "segments": [], "polylines": [[[1, 1], [3, 1], [3, 3], [1, 3], [1, 1]]],
            "starts": [[2, 2, 0], [1.5, 2.5, 1]], "radius": 0.2, "limits": [0.5, 1.5],
            "sensors": [{"name": "s", "x": 0.1, "y": 0.1, "theta": 0.8, "fov": 0.5, "rays": 31,
                         "min": 0.3, "max": 3.0, "rate": 10.0}],
            "command": [0.3, 0.1], "interact": False}


class IrsimChild:
    """The parent's handle on a ``--serve`` child running under ``python``."""

    def __init__(self, python: str | Path, log_dir: Path):
        self.log = open(log_dir / f"irsim-{Path(python).parent.parent.name}.log", "ab")
        env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1",
               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        self.process = subprocess.Popen([str(python), str(Path(__file__).resolve()), "--serve"],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=self.log, text=True, cwd=ROOT, env=env)
        hello = self.call("hello")
        self.flavour, self.version = hello["flavour"], hello["version"]
        self.name = "irsim-x" if self.flavour == "irsim-x" else "IR-SIM"

    def call(self, op: str, **kwargs):
        self.process.stdin.write(json.dumps({"op": op, **kwargs}) + "\n")
        self.process.stdin.flush()
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"peer_irsim: the IR-SIM child exited (see {self.log.name})")
        reply = json.loads(line)
        if isinstance(reply, dict) and "error" in reply:
            raise RuntimeError(f"peer_irsim: {op} in the IR-SIM child: {reply['error']}")
        return reply

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.process.stdin.write(json.dumps({"op": "quit"}) + "\n")
            self.process.stdin.close()
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.log.close()


# ---------------------------------------------------------------------- the comparison
def agreement(ours: dict, theirs: dict, names: list[str]) -> dict:
    """How far the two simulators' views of the same scene are, like for like, per sonar:
    the first reading of every robot, robot 0's readings over the check, and the poses at
    its end."""
    a, b = np.asarray(ours["first"], float), np.asarray(theirs["first"], float)
    kind_a, kind_b = kind_of(a), kind_of(b)
    k = min(len(ours["robot0"]), len(theirs["robot0"]))
    r0a = np.asarray(ours["robot0"], float)[:k, 1:]
    r0b = np.asarray(theirs["robot0"], float)[:k, 1:]
    sonars = []
    for slot, name in enumerate(names):
        finite = np.isfinite(a[:, slot]) & np.isfinite(b[:, slot])
        diff = np.abs(a[finite, slot] - b[finite, slot])
        r0_finite = np.isfinite(r0a[:, slot]) & np.isfinite(r0b[:, slot])
        r0_same = kind_of(r0a[:, slot]) == kind_of(r0b[:, slot])
        sonars.append({
            "sonar": name, "readings": int(len(a)),
            "same_kind": int((kind_a[:, slot] == kind_b[:, slot]).sum()),
            "max_diff_m": float(diff.max()) if diff.size else 0.0,
            "robot0_readings": int(k), "robot0_same_kind": int(r0_same.sum()),
            "robot0_max_diff_m": float(np.abs(r0a[r0_finite, slot] - r0b[r0_finite, slot]).max())
            if r0_finite.any() else 0.0,
            "robot0_first": [float(r0a[0, slot]), float(r0b[0, slot])] if k else []})
    pa, pb = np.asarray(ours["poses"])[:, :2], np.asarray(theirs["poses"])[:, :2]
    apart = np.hypot(*(pa - pb).T)
    return {"sonars": sonars, "check_s": ours["sim"], "pose_max_diff_m": float(apart.max()),
            "pose_over_1cm": int((apart > 0.01).sum()), "peer_stopped": theirs["stopped"]}


def kind_of(x: np.ndarray) -> np.ndarray:
    """0 for a finite range, +1 for +inf (no return), -1 for -inf (too close)."""
    return np.where(np.isfinite(x), 0.0, np.sign(x))


def summarise(runs: list[dict], n: int) -> dict:
    """Medians over repeats: simulated s per wall s, us per robot per simulated s, ms per
    step call (a 0.02 s tick like for like; env.step / step_to_next_reading otherwise)."""
    return {"rate": statistics.median(r["sim"] / r["wall"] for r in runs),
            "us_per_robot_sim_s": statistics.median(r["wall"] / r["sim"] / n * 1e6 for r in runs),
            "ms_per_call": statistics.median(r["wall"] / r["calls"] * 1e3 for r in runs),
            "sim_per_run_s": statistics.median(r["sim"] / r["runs"] for r in runs),
            "setup_s": statistics.median(r["setup"] / r["runs"] for r in runs),
            "stopped": max((r["stopped"] for r in runs if r.get("stopped") is not None),
                           default=None),
            "repeats": len(runs), "wall_s": [r["wall"] for r in runs]}


def _until(run_once, min_wall: float) -> dict:
    """Runs back to back until ``min_wall`` seconds of them are timed, summed (the short
    ones, a few ms, would otherwise measure the scheduler)."""
    total = {"wall": 0.0, "sim": 0.0, "calls": 0, "setup": 0.0, "runs": 0, "stopped": None}
    while total["runs"] == 0 or total["wall"] < min_wall:
        run = run_once()
        for key in ("wall", "sim", "calls", "setup"):
            total[key] += run[key]
        total["runs"] += 1
        total["stopped"] = run.get("stopped")
    return total


def machine() -> dict:
    load = os.getloadavg()
    return {"cpus": os.cpu_count(), "load_1_5_15": [round(x, 2) for x in load],
            "uptime": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()}


def measure(sizes=SIZES, repeats: int = 3, duration: float = 20.0, cap: float = 30.0,
            linear: float = 0.3, angular: float = 1.0, seed: int = 1, rays: int = 31,
            interact: bool = False, min_wall: float = 0.5, irsim_python: str | None = None,
            irsimx_python: str | None = None, progress=None) -> dict:
    """The comparison, as a dict of figures. Every (simulator, mode) run of a repeat is
    taken in turn before the next repeat, so the machine's load falls on all alike."""
    say = progress or (lambda message: None)
    log_dir = Path(tempfile.mkdtemp(prefix="wallsim-peer-"))
    say(f"warming up (logs in {log_dir})")
    warm_up_wallsim()
    children = [IrsimChild(irsim_python or sys.executable, log_dir)]
    if irsimx_python:
        children.append(IrsimChild(irsimx_python, log_dir))
    figures = {"machine_before": machine(), "config": {
        "map": "maps/dd.yaml", "command": [linear, angular], "duration_s": duration,
        "cap_s": cap, "min_wall_s": min_wall, "repeats": repeats, "seed": seed,
        "robots_interact": interact, "tick_s": TICK, "sensor_period_s": PERIOD,
        "irsim_native_step_s": NATIVE_IRSIM_STEP},
        "versions": {c.name: c.version for c in children}, "rows": [], "agreement": {}}
    try:
        for n in sizes:
            say(f"N={n}: drawing the starts, building the IR-SIM worlds, checking agreement")
            scn = scenario(n, seed, linear, angular, rays, interact)
            figures["config"].update(segments=len(scn["segments"]), radius=scn["radius"],
                                     sensors=scn["sensors"], turn_radius=scn["turn_radius"])
            ours = WallsimRun(scn)
            builds = {c.name: c.call("build", scn=scn)["setup"] for c in children}
            check = ours.check(1.0 if n <= 100 else 0.2)
            names = [s["name"] for s in scn["sensors"]]
            figures["agreement"][str(n)] = {c.name: agreement(check, c.call(
                "check", duration=check["sim"]), names) for c in children}
            runs: dict[tuple[str, str], list[dict]] = {}
            for r in range(repeats):
                for mode in MODES:
                    say(f"N={n} repeat {r + 1}/{repeats} {mode}")
                    runs.setdefault(("wallsim", mode), []).append(
                        _until(lambda: ours.run(mode, duration, cap), min_wall))
                    for c in children:
                        runs.setdefault((c.name, mode), []).append(_until(
                            lambda: c.call("run", mode=mode, duration=duration, cap=cap),
                            min_wall))
            for mode in MODES:
                row = {"n": n, "mode": mode, "sims": {name: summarise(rs, n)
                                                      for (name, m), rs in runs.items()
                                                      if m == mode}}
                for c in children:
                    row["sims"][c.name]["build_s"] = builds[c.name][mode]
                base = row["sims"]["wallsim"]["rate"]
                row["ratios"] = {c.name: base / row["sims"][c.name]["rate"] for c in children}
                figures["rows"].append(row)
    except BaseException:
        say(f"failed: the IR-SIM children's logs are in {log_dir}")
        raise
    finally:
        for c in children:
            c.close()
    shutil.rmtree(log_dir, ignore_errors=True)
    figures["machine_after"] = machine()
    return figures


# ---------------------------------------------------------------------- output
def table(figures: dict) -> str:
    peers = list(figures["versions"])
    duration = figures["config"]["duration_s"]
    lines = []
    for mode in MODES:
        lines += ["", f"### {MODE_NAMES[mode]}", ""]
        head = ["N", "wallsim sim s/wall s", "wallsim us/robot/sim s"]
        for p in peers:
            head += [f"{p} sim s/wall s", f"{p} us/robot/sim s", f"{p} ms/step",
                     f"wallsim / {p}"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in figures["rows"]:
            if row["mode"] != mode:
                continue
            ours = row["sims"]["wallsim"]
            cells = [f"{row['n']:,}", f"{ours['rate']:,.1f}", f"{ours['us_per_robot_sim_s']:,.0f}"]
            for p in peers:
                s = row["sims"][p]
                reached = (f" ({s['sim_per_run_s']:.2g} s reached)"
                           if s["sim_per_run_s"] < duration - 1e-6 else "")
                cells += [f"{s['rate']:,.3g}{reached}", f"{s['us_per_robot_sim_s']:,.0f}",
                          f"{s['ms_per_call']:,.2f}", f"**{row['ratios'][p]:,.0f}x**"]
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "### agreement, like for like (the first reading of every robot's sonar; "
              "robot 0's over the check; poses at its end)", "",
              "| N | peer | sonar | same kind (finite, +inf, -inf), first | max diff, first | "
              "robot 0: same kind, max diff | poses > 1 cm apart | peer robots stopped |",
              "|---|---|---|---|---|---|---|---|"]
    for n, by_peer in figures["agreement"].items():
        for p, a in by_peer.items():
            for s in a["sonars"]:
                lines.append(
                    f"| {int(n):,} | {p} | {s['sonar']} | {s['same_kind']}/{s['readings']} | "
                    f"{s['max_diff_m'] * 1000:.3f} mm | {s['robot0_same_kind']}/"
                    f"{s['robot0_readings']}, {s['robot0_max_diff_m'] * 1000:.3f} mm over "
                    f"{a['check_s']:g} s | {a['pose_over_1cm']} (max "
                    f"{a['pose_max_diff_m'] * 1000:.2f} mm) | {a['peer_stopped']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", help=f"robot counts (default {SIZES})")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    parser.add_argument("--cap", type=float, default=30.0, help="wall s at most per run")
    parser.add_argument("--linear", type=float, default=0.3)
    parser.add_argument("--angular", type=float, default=1.0,
                        help="rad/s; a turning circle under 1 m is kept clear of the walls")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--rays", type=int, default=31)
    parser.add_argument("--min-wall", type=float, default=0.5,
                        help="wall s of back-to-back runs timed per repeat, at least")
    parser.add_argument("--robots-interact", action="store_true")
    parser.add_argument("--irsimx-python", default=None,
                        help=f"a python with irsim-x (default {IRSIMX_PYTHON.relative_to(ROOT)}"
                        " if it exists; 'none' to skip)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: N = 1, 10; 1 s")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve:
        serve()
        return 0
    if args.quick:
        args.sizes, args.repeats, args.duration, args.cap = args.sizes or [1, 10], 1, 1.0, 10.0
        args.min_wall = 0.0
    args.sizes = args.sizes or list(SIZES)
    irsimx = args.irsimx_python
    if irsimx is None and IRSIMX_PYTHON.exists():
        irsimx = str(IRSIMX_PYTHON)
    if irsimx == "none":
        irsimx = None
    figures = measure(args.sizes, args.repeats, args.duration, args.cap, args.linear,
                      args.angular, args.seed, args.rays, args.robots_interact, args.min_wall,
                      irsimx_python=irsimx,
                      progress=lambda m: print(f"[peer_irsim] {m}", file=sys.stderr, flush=True))
    print(f"machine: {figures['machine_before']['uptime']}")
    print(f"peers: {figures['versions']}; {figures['config']['segments']} segments, "
          f"command {figures['config']['command']}, {args.duration:g} s simulated per run "
          f"(capped at {args.cap:g} s wall), median of {args.repeats}")
    print(table(figures))
    print(f"machine after: {figures['machine_after']['uptime']}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
