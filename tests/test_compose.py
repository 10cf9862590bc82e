"""docker/compose.yaml, run for real without Docker, and a static check of the Dockerfile.

There is no Docker engine on these machines: each service's command runs in its own network
namespace, with the service names resolvable (``/etc/netns/<ns>/hosts``) and the service's
environment applied. The router service (the official ``eclipse/zenoh`` image, whose
entrypoint is zenohd) runs as ``wallsim router`` with the same arguments.
"""

from __future__ import annotations

import http.client
import re
import shlex
import time
import tomllib

import pytest
import yaml

from common import keys
from common.messages import RobotState
from support import ROOT, Inbox, open_client, stop_process, wait_for_server

import netns

pytestmark = pytest.mark.system

P = keys.DEFAULT_PREFIX
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
ZENOH_IMAGE = re.compile(r"^eclipse/zenoh(:|$)")


def services() -> dict:
    return yaml.safe_load(COMPOSE.read_text())["services"]


def service_argv(service: dict) -> list[str]:
    """The wallsim command line a service runs (image entrypoints: wallsim, or zenohd)."""
    command = service.get("command", [])
    command = shlex.split(command) if isinstance(command, str) else list(command)
    if ZENOH_IMAGE.match(service.get("image", "")):
        return ["router", *command]  # zenohd's flags are wallsim router's flags
    return command


def environment(service: dict) -> dict[str, str]:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: str(v) for k, v in env.items()}


@pytest.mark.skipif(netns.available() is not None, reason=str(netns.available()))
def test_the_compose_demo_runs_as_described(tmp_path):
    spec = services()
    assert {"router", "server", "viewer"} <= set(spec)
    robot_services = [name for name, s in spec.items() if service_argv(s)[:1] == ["robot"]]
    assert len(robot_services) >= 2
    regions = {tuple(service_argv(spec[name])) for name in robot_services}
    assert len(regions) == len(robot_services), "the robots have different start regions"
    for name in robot_services:
        assert "--id" not in service_argv(spec[name]), "ids must not be hard-coded (--scale)"
    net = netns.Network()
    processes = []
    try:
        addresses = net.service_hosts(spec)
        order = ["router", "server", *[n for n in spec if n not in ("router", "server")]]
        for name in order:
            processes.append(net.wallsim(name, service_argv(spec[name]),
                                         tmp_path / f"{name}.log", env=environment(spec[name]),
                                         cwd=ROOT))
        session = open_client(f"tcp/{addresses['router']}:7447", timeout=30)
        try:
            wait_for_server(session, timeout=30)
            states = Inbox(session, keys.any_robot(P, "state"), RobotState)
            following: set[str] = set()
            deadline = time.monotonic() + 60
            while len(following) < len(robot_services) and time.monotonic() < deadline:
                key, state = states.next(timeout=30)
                if state.tracked_sonar is not None and state.behaviour == "band":
                    following.add(keys.robot_id_of(key, P))
            assert len(following) == len(robot_services), f"following: {following}"
            port = _published_port(spec["viewer"])
            page = _get(addresses["viewer"], port, "/", timeout=30)
            assert page.status == 200 and b"<html" in page.body.lower()
        finally:
            session.close()
    finally:
        for process in reversed(processes):
            stop_process(process)
        net.close()


class _Reply:
    def __init__(self, status: int, body: bytes):
        self.status, self.body = status, body


def _get(host: str, port: int, path: str, timeout: float) -> _Reply:
    """GET, retrying while the viewer is still starting (connection refused)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            connection = http.client.HTTPConnection(host, port, timeout=5)
            connection.request("GET", path)
            response = connection.getresponse()
            return _Reply(response.status, response.read())
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)  # polling a port that is not open yet: nothing to await


def _published_port(service: dict) -> int:
    published = service["ports"][0]
    return int(str(published).split(":")[-1])


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments), continuation lines joined, comments dropped."""
    text = "\n".join(line for line in DOCKERFILE.read_text().splitlines()
                     if not line.strip().startswith("#"))
    joined = re.sub(r"\\\n", " ", text)
    return [(parts[0].upper(), parts[1] if len(parts) > 1 else "")
            for line in joined.splitlines() if (parts := line.strip().split(None, 1))]


def test_the_dockerfile_builds_what_compose_runs():
    instructions = dockerfile_instructions()
    lines = [f"{word} {rest}" for word, rest in instructions]
    words = {word for word, _ in instructions}
    assert lines[0] == "FROM python:3.12-slim"
    user = next(rest for word, rest in instructions if word == "USER")
    assert user not in ("root", "0"), "the image runs as a non-root user"
    assert any("useradd" in line for line in lines)
    for word, rest in instructions:  # every COPY source exists in the build context (..)
        if word == "COPY":
            *sources, _ = rest.split()
            for source in sources:
                assert (ROOT / source).exists(), f"COPY {source}: no such path"
    assert any("pip install" in line for line in lines)
    assert 'ENTRYPOINT ["wallsim"]' in lines
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "wallsim" in project["project"]["scripts"]
    assert {"FROM", "WORKDIR", "USER", "ENTRYPOINT"} <= words
    for name, service in services().items():  # every wallsim service runs a real command
        if ZENOH_IMAGE.match(service.get("image", "")):
            assert service["image"].endswith(":1.10.2"), "the pinned Zenoh version"
            continue
        assert service.get("build", {}).get("dockerfile") == "docker/Dockerfile"
        argv = service_argv(service)
        assert argv[0] in ("server", "robot", "view", "router", "demo"), (name, argv)
        for i, arg in enumerate(argv):
            if arg == "--map":
                assert (ROOT / argv[i + 1]).exists(), f"{name}: {argv[i + 1]} is not shipped"
