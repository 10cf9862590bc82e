"""docs/protocol.md stays true: its example runs against a real server, and it names every
key and every message type the code defines."""

from __future__ import annotations

import ast
import inspect
import math
import os
import re
import subprocess
import sys

import msgspec
import pytest

from common import keys, messages
from support import (MAPS, ROOT, free_endpoint, open_client, status, stop_process,
                     wait_for_server, wallsim)

pytestmark = pytest.mark.system

DOC = ROOT / "docs" / "protocol.md"
EXAMPLE_HEADING = "## Example: a client in 40 lines of Python"
EXAMPLE_ENDPOINT = "tcp/127.0.0.1:7447"
EXAMPLE_ID = "example"
# Placeholders for the parameters of the key builders in common/keys.py.
PLACEHOLDERS = {"prefix": "P", "robot_id": "<id>", "sensor": "<sensor>", "leaf": "<leaf>",
                "laser": "<laser>", "fleet": "<fleet>"}


def doc_text() -> str:
    return DOC.read_text(encoding="utf-8")


def example_code() -> str:
    """The first ```python block after the example heading."""
    text = doc_text()
    start = text.find(EXAMPLE_HEADING)
    assert start >= 0, f"no heading {EXAMPLE_HEADING!r} in {DOC}"
    match = re.compile(r"^```python\n(.*?)^```", re.S | re.M).search(text, start)
    assert match, f"no ```python block after {EXAMPLE_HEADING!r}"
    between = text[start + len(EXAMPLE_HEADING):match.start()]
    assert "\n## " not in between, "the python block must be in the example's own section"
    return match.group(1)


def section(text: str, title: str) -> str:
    """The body of the '### title' section, up to the next heading of level 2 or 3."""
    match = re.search(rf"^### {re.escape(title)}\s*$(.*?)(?=^##)", text + "\n##", re.S | re.M)
    assert match, f"docs/protocol.md has no '### {title}' section"
    return match.group(1)


def wire_structs() -> list[type[msgspec.Struct]]:
    return [obj for _, obj in inspect.getmembers(messages, inspect.isclass)
            if issubclass(obj, msgspec.Struct) and obj.__module__ == messages.__name__]


def key_builders():
    """(name, function) for every function of common/keys.py that builds a key expression."""
    return [(name, fn) for name, fn in inspect.getmembers(keys, inspect.isfunction)
            if fn.__module__ == keys.__name__ and (name.endswith("_key") or name.startswith("any_"))]


# ---------------------------------------------------------------------- the example
def test_example_uses_only_zenoh_and_msgpack():
    tree = ast.parse(example_code())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add((node.module or "").split(".")[0])
    third_party = imported - set(sys.stdlib_module_names)
    assert third_party == {"zenoh", "msgpack"}, imported
    assert not imported & {"common", "server", "robot", "wallsim"}, imported


def test_example_runs_against_a_real_server(tmp_path):
    code = example_code()
    assert EXAMPLE_ENDPOINT in code, "the example must connect to the default endpoint"
    endpoint = free_endpoint()
    script = tmp_path / "example.py"
    script.write_text(code.replace(EXAMPLE_ENDPOINT, endpoint), encoding="utf-8")
    server = wallsim("server", "--map", str(MAPS / "dd.yaml"), "-l", endpoint,
                     log=tmp_path / "server.log")
    session = None
    try:
        session = open_client(endpoint)
        wait_for_server(session)
        # Run from an empty directory without our package on the path: only the example.
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        try:
            run = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                                 stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                 timeout=60)
        except subprocess.TimeoutExpired as exc:
            pytest.fail(f"the example did not finish within 60 s; output so far: {exc.stdout!r}")
        report = f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
        assert run.returncode == 0, report
        assert f"spawned {EXAMPLE_ID}" in run.stdout, report
        readings = re.findall(r"^sonar (\S+) stamp \S+ range (\S+) m$", run.stdout, re.M)
        assert readings, f"the example printed no sonar readings\n{report}"
        assert {name for name, _ in readings} == {"left", "right"}, report
        values = [float(value) for _, value in readings]
        assert all(0.3 <= v <= 3.0 or v == math.inf for v in values), report  # REP-117
        assert any(math.isfinite(v) for v in values), report  # beside a wall: some return
        assert f"deleted {EXAMPLE_ID}" in run.stdout, report
        after = status(session)
        assert EXAMPLE_ID not in after.robots, after
        assert not after.rejected, f"the example sent something the server refused: {after}"
    finally:
        if session is not None:
            session.close()
        stop_process(server)


# ---------------------------------------------------------------------- coverage
@pytest.mark.parametrize("name", [name for name, _ in key_builders()])
def test_every_key_expression_is_documented(name):
    fn = dict(key_builders())[name]
    parameters = inspect.signature(fn).parameters
    pattern = fn(*(PLACEHOLDERS[p] for p in parameters))
    assert f"`{pattern}" in doc_text(), f"keys.{name}: {pattern!r} is not in docs/protocol.md"


def test_key_builders_are_found():
    names = {name for name, _ in key_builders()}
    assert {"map_key", "spawn_key", "cmd_vel_key", "sonar_key", "alive_key"} <= names


def test_default_prefix_and_reserved_ids_are_documented():
    text = doc_text()
    assert f"`{keys.DEFAULT_PREFIX}`" in text
    for reserved in keys.RESERVED_IDS:
        assert f"`{reserved}`" in text, reserved
    assert keys._ID_PATTERN.pattern in text, "the id pattern in the doc differs from the code"


@pytest.mark.parametrize("kind", wire_structs(), ids=lambda kind: kind.__name__)
def test_every_message_and_field_is_documented(kind):
    body = section(doc_text(), kind.__name__)
    for field in kind.__struct_fields__:
        assert f"| `{field}` |" in body, f"{kind.__name__}.{field} is not in its section"


def test_message_types_are_found():
    names = {kind.__name__ for kind in wire_structs()}
    assert {"Pose", "SpawnRequest", "Twist", "Range", "ServerStatus", "RobotState"} <= names


def test_every_rejection_reason_is_documented():
    source = "".join(path.read_text(encoding="utf-8")
                     for path in sorted((ROOT / "server").glob("*.py")))
    reasons = set(re.findall(r"(?:\.count|_refuse)\((?:query, )?\"(\w+)\"", source))
    assert {"malformed", "bad_query"} <= reasons, "the reasons were not found in server/"
    body = section(doc_text(), "ServerStatus")
    for reason in reasons:
        assert f"| `{reason}` |" in body, f"rejected reason {reason!r} is not documented"
