"""Which sonar mounting serves the paper's wall follower best? (robot/README.md)

Runs the engine and the controller in one process (no Zenoh) for each mounting angle of the
two sonars (measured from the heading: 90 looks straight to the side), on each D map, over
several seeds, and prints per map: collisions, the fraction of time after the
wall was found with the true distance to the nearest wall within [R/8, 7R/8] ("geometry"),
the same for the tracked sonar's reading ("reading"), the distance travelled as a fraction
of what the fast velocity allows ("speed"), and tracking losses. Medians / minima over seeds.

    .venv/bin/python benchmarks/sonar_mounting.py --angles 90 60 45 30 --seeds 12
    .venv/bin/python benchmarks/sonar_mounting.py --angles 45 --param far_angular=null
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import msgspec
import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.description import load_description  # noqa: E402
from common.maps import load_map  # noqa: E402
from common.messages import Pose  # noqa: E402
from robot.controller import WallFollower, load_params, sonars_of  # noqa: E402
from server.engine import World  # noqa: E402
from server.geometry import point_segment_distance  # noqa: E402

MAPS = Path(__file__).resolve().parent.parent / "maps"


def mounted(angle_deg: float):
    """The default robot with its sonars on the rim at +/- angle from the heading."""
    base = load_description()
    sensors = []
    for sensor, sign in zip(base.sensors, (1, -1)):
        a = sign * math.radians(angle_deg)
        r = base.radius
        sensors.append(msgspec.structs.replace(sensor, pose=Pose(r * math.cos(a),
                                                                 r * math.sin(a), a)))
    return msgspec.structs.replace(base, sensors=sensors)


def episode(world_map, description, params, seed: int, duration: float):
    world = World(world_map, seed=seed)
    world.spawn("r", description, seed=seed)
    controller = WallFollower(sonars_of(description), params)
    low, high = 3.0 / 8, 7 * 3.0 / 8
    latest: dict[str, float] = {}
    geometry = reading = samples = 0
    for _ in range(int(duration * 10)):
        result = world.step(0.1)
        for r in world.sonar_readings(result.readings):
            latest[r.sensor.name] = r.range
        command = controller.step(result.sim_time, dict(latest))
        world.command("r", command.linear, command.angular)
        if controller.state.tracked is not None:
            xy = world.poses()[:, :2]
            distance = point_segment_distance(xy, world_map.segments)[0]
            value = latest.get(controller.state.tracked, math.inf)
            samples += 1
            geometry += low <= distance <= high
            reading += low <= value <= high
    samples = max(samples, 1)
    return (world.collisions("r"), geometry / samples, reading / samples,
            world.distance_travelled("r") / (duration * params.fast_linear),
            controller.state.tracking_losses)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--angles", type=float, nargs="+", default=[90, 60, 45, 30])
    parser.add_argument("--maps", nargs="+", default=["d", "dd"])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--duration", type=float, default=150.0)
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="override a controller parameter (YAML value), repeatable")
    args = parser.parse_args()
    overrides = {k: yaml.safe_load(v) for k, v in (p.split("=", 1) for p in args.param)}
    params = msgspec.structs.replace(load_params(), **overrides)
    print("| mount | map | collisions | geometry median / min | reading median / min "
          "| speed | losses |")
    print("|---|---|---|---|---|---|---|")
    for angle in args.angles:
        description = mounted(angle)
        for name in args.maps:
            world_map = load_map(MAPS / f"{name}.yaml")
            rows = np.array([episode(world_map, description, params, seed, args.duration)
                             for seed in range(args.seeds)])
            print(f"| {angle:g} deg | {name} | {rows[:, 0].sum():.0f} | "
                  f"{np.median(rows[:, 1]):.3f} / {rows[:, 1].min():.3f} | "
                  f"{np.median(rows[:, 2]):.3f} / {rows[:, 2].min():.3f} | "
                  f"{np.median(rows[:, 3]):.2f} | {rows[:, 4].sum():.0f} |", flush=True)


if __name__ == "__main__":
    main()
