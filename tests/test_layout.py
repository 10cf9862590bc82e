"""The house rules, read from the imports themselves (those inside functions too).

    common   the foundation: imports none of server, robot, viewer, lab
    server, robot, viewer   the three kinds of process: never import one another, nor lab
    lab      runs them together for a person: may import all of them; nothing imports it
and the functional core (engine, kernels, geometry, controller, pilot, maps, metrics)
imports no Zenoh.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("common", "server", "robot", "viewer", "lab")
FORBIDDEN = {
    "common": {"server", "robot", "viewer", "lab"},
    "server": {"robot", "viewer", "lab"},
    "robot": {"server", "viewer", "lab"},
    "viewer": {"server", "robot", "lab"},
    "lab": set(),
}
CORE = ["server/engine.py", "server/kernels.py", "server/geometry.py", "server/faults.py",
        "robot/controller.py", "robot/pilot.py", "common/maps", "lab/metrics.py",
        "common/messages.py", "common/keys.py"]


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, top-level package) of every import in a file, however deeply nested."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name.split(".")[0]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module.split(".")[0]))
    return found


def sources(where: str) -> list[Path]:
    path = ROOT / where
    return sorted(path.rglob("*.py")) if path.is_dir() else [path]


@pytest.mark.parametrize("package", PACKAGES)
def test_each_package_imports_only_what_its_floor_allows(package):
    breaches = [f"{path.relative_to(ROOT)}:{line} imports {module}"
                for path in sources(package)
                for line, module in imported_modules(path)
                if module in FORBIDDEN[package]]
    assert breaches == []


def test_nothing_imports_lab_but_lab_and_the_tests():
    breaches = [f"{path.relative_to(ROOT)}:{line}"
                for package in PACKAGES if package != "lab"
                for path in sources(package)
                for line, module in imported_modules(path) if module == "lab"]
    assert breaches == []


@pytest.mark.parametrize("where", CORE)
def test_the_functional_core_imports_no_zenoh(where):
    breaches = [f"{path.relative_to(ROOT)}:{line}"
                for path in sources(where)
                for line, module in imported_modules(path) if module == "zenoh"]
    assert breaches == []


def test_the_rules_see_imports_inside_functions(tmp_path):
    """The reader itself: a nested import is found (as the old plan's breaches were)."""
    path = tmp_path / "m.py"
    path.write_text("def f():\n    from server.engine import World\n    import robot.node\n")
    assert imported_modules(path) == [(2, "server"), (3, "robot")]
