"""Documentation that states facts the code also holds: they must agree."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from common.description import load_description

ROOT = Path(__file__).resolve().parent.parent


def test_protocol_doc_describes_the_shipped_default_robot():
    text = (ROOT / "docs" / "protocol.md").read_text()
    paragraph = text[text.index("### RobotDescription"):]
    paragraph = paragraph[:paragraph.index("| field |")]
    robot = load_description()
    assert f"radius {robot.radius:g} m" in paragraph
    assert f"{robot.limits.linear:g} m/s and {robot.limits.angular:g} rad/s" in \
        " ".join(paragraph.split())
    for sensor in robot.sensors:
        match = re.search(rf"`{sensor.name}`\s+at\s+`\{{x: ([-\d.]+), y: ([-\d.]+), theta: ([-\d.]+)\}}`",
                          paragraph)
        assert match, f"the doc does not give {sensor.name}'s mount"
        documented = tuple(float(v) for v in match.groups())
        assert documented == pytest.approx((sensor.pose.x, sensor.pose.y, sensor.pose.theta),
                                           abs=1e-4)


def test_readme_says_where_every_package_is():
    text = (ROOT / "README.md").read_text()
    table = text[text.index("## Where things are"):]
    for folder in ("common", "server", "robot", "viewer", "lab", "maps", "tests", "docker",
                   "docs", "benchmarks"):
        assert f"| `{folder}/` |" in table, folder
