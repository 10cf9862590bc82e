"""Robot descriptions: YAML files decoded into the RobotDescription message type."""

from __future__ import annotations

from pathlib import Path

import msgspec

from common.errors import WallsimError
from common.messages import RobotDescription

DESCRIPTIONS_DIR = Path(__file__).resolve().parent / "descriptions"
DEFAULT_DESCRIPTION = DESCRIPTIONS_DIR / "default.yaml"


def validate_description(description: RobotDescription, source: str) -> RobotDescription:
    """Checks msgspec's types cannot express; raises WallsimError naming the field."""
    names = [sensor.name for sensor in description.sensors]
    for i, sensor in enumerate(description.sensors):
        where = f"sensors[{i}]"
        if not sensor.name or "/" in sensor.name or any(c in sensor.name for c in "*$?#"):
            raise WallsimError(source, f"{where}.name: {sensor.name!r} is not a valid key chunk")
        if names.count(sensor.name) > 1:
            raise WallsimError(source, f"{where}.name: duplicate sensor name {sensor.name!r}")
        if sensor.min_range >= sensor.max_range:
            raise WallsimError(source, f"{where}: min_range must be below max_range")
        values = (sensor.pose.x, sensor.pose.y, sensor.pose.theta, sensor.field_of_view,
                  sensor.max_range, sensor.rate, sensor.noise_std)
        if not all(v == v and abs(v) != float("inf") for v in values):
            raise WallsimError(source, f"{where}: values must be finite numbers")
    values = (description.radius, description.limits.linear, description.limits.angular,
              description.noise.linear, description.noise.angular)
    if not all(v == v and abs(v) != float("inf") for v in values):
        raise WallsimError(source, "radius, limits and noise must be finite numbers")
    return description


def load_description(path: str | Path | None = None) -> RobotDescription:
    """Load a robot description file (the default robot when path is None)."""
    path = Path(path) if path is not None else DEFAULT_DESCRIPTION
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise WallsimError(path, "no such file") from None
    except OSError as exc:
        raise WallsimError(path, exc.strerror or str(exc)) from None
    try:
        description = msgspec.yaml.decode(data, type=RobotDescription)
    except msgspec.ValidationError as exc:
        raise WallsimError(path, str(exc)) from None
    except msgspec.DecodeError as exc:
        raise WallsimError(path, f"invalid YAML: {exc}") from None
    return validate_description(description, str(path))
