"""docker/compose.yaml without Docker, and static checks of the Dockerfile and compose files.

tests/test_docker.py runs the demo in containers where a Docker daemon answers. This is the
fallback that needs none: each service's command runs in its own network namespace, with the
service names resolvable (``/etc/netns/<ns>/hosts``) and the service's environment applied,
as compose would. A router from the official ``eclipse/zenoh`` image (compose.zenohd.yaml)
would run zenohd with the same arguments as ``wallsim router``.
"""

from __future__ import annotations

import http.client
import re
import shlex
import time
import tomllib
from pathlib import Path

import pytest
import yaml

from common import keys
from common.messages import RobotState
from support import ROOT, Inbox, open_client, stop_process, wait_for_server

import netns

pytestmark = pytest.mark.system

P = keys.DEFAULT_PREFIX
COMPOSE = ROOT / "docker" / "compose.yaml"
ZENOHD = ROOT / "docker" / "compose.zenohd.yaml"
SECURE = ROOT / "docker" / "secure" / "compose.secure.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
ZENOH_IMAGE = re.compile(r"^eclipse/zenoh(:|$)")


def services(path: Path = COMPOSE) -> dict:
    return yaml.safe_load(path.read_text())["services"]


def words(value) -> list[str]:
    if value is None:
        return []
    return shlex.split(value) if isinstance(value, str) else [str(v) for v in value]


def service_argv(service: dict) -> list[str]:
    """The wallsim command line a service runs (the image's entrypoint is wallsim, or
    ``wallsim router`` for the router, or zenohd, whose flags are wallsim router's)."""
    command = words(service.get("command"))
    if ZENOH_IMAGE.match(service.get("image", "")):
        return ["router", *command]
    entrypoint = words(service.get("entrypoint"))
    if entrypoint:
        assert entrypoint[0] == "wallsim", entrypoint
        return [*entrypoint[1:], *command]
    return command


def environment(service: dict) -> dict[str, str]:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: str(v) for k, v in env.items()}


@pytest.mark.system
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
    """The container's side of the viewer's only port (host 127.0.0.1:PORT:8000)."""
    published = service["ports"][0]
    return int(str(published).split(":")[-1])


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments), continuation lines joined, comments dropped."""
    text = "\n".join(line for line in DOCKERFILE.read_text().splitlines()
                     if not line.strip().startswith("#"))
    joined = re.sub(r"\\\n", " ", text)
    return [(parts[0].upper(), parts[1] if len(parts) > 1 else "")
            for line in joined.splitlines() if (parts := line.strip().split(None, 1))]


def test_the_dockerfile_installs_the_wheelhouse_and_lists_no_module():
    instructions = dockerfile_instructions()
    lines = [f"{word} {rest}" for word, rest in instructions]
    assert lines[0] == "ARG BASE=python:3.11-slim", "CPython 3.11, as the wheelhouse's wheels"
    assert [rest for word, rest in instructions if word == "FROM"] == \
        ["${BASE} AS install", "${BASE}"]
    user = next(rest for word, rest in instructions if word == "USER")
    assert user not in ("root", "0"), "the image runs as a non-root user"
    assert any("useradd" in line for line in lines)
    installs = [line for line in lines if "pip install" in line]
    assert any("--no-index" in line and "/wheelhouse/deps/" in line for line in installs)
    assert any("--no-index" in line and "/wheelhouse/wallsim/" in line for line in installs)
    packages = {path.parent.name for path in ROOT.glob("*/__init__.py")}
    assert packages >= {"common", "server", "robot"}
    for word, rest in instructions:  # every COPY source exists; no package is named
        if word == "COPY" and not rest.startswith("--from="):
            *sources, _ = rest.split()
            for source in sources:
                assert (ROOT / source).exists(), f"COPY {source}: no such path"
                assert source.strip("/").split("/")[0] not in packages, f"COPY {source}"
    assert 'ENTRYPOINT ["wallsim"]' in lines
    ignored = [line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
               if line.strip() and not line.startswith("#")]
    assert {".git", ".venv"} <= set(ignored), "the context leaves the venv and git out"
    assert not any(line.startswith("docker") and "wheelhouse" in line for line in ignored)


def test_compose_publishes_only_the_viewer_on_loopback_on_its_own_network():
    spec = yaml.safe_load(COMPOSE.read_text())
    network = spec["networks"]["demo"]
    subnet = network["ipam"]["config"][0]["subnet"]
    assert re.fullmatch(r"\$\{WALLSIM_SUBNET:-10\.\d+\.\d+\.0/24\}", subnet), subnet
    assert network["driver_opts"]["com.docker.network.bridge.name"].startswith(
        "${WALLSIM_BRIDGE:-wsdemo")  # docker/dockerd.sh's firewall rule names wsdemo+
    for name, service in spec["services"].items():
        assert service.get("networks") == ["demo"], name
        assert "network_mode" not in service, name
        if name == "viewer":
            assert service["ports"] == ["127.0.0.1:${WALLSIM_VIEWER_PORT:-8000}:8000"]
        else:
            assert "ports" not in service, f"{name} publishes a port"
        assert service["image"] == "wallsim:latest", name
        argv = service_argv(service)
        assert argv[0] in ("server", "robot", "view", "router"), (name, argv)
        if name != "router":
            assert service["build"]["dockerfile"] == "docker/Dockerfile", name
        for i, arg in enumerate(argv):
            if arg == "--map":
                assert (ROOT / argv[i + 1]).exists(), f"{name}: {argv[i + 1]} is not shipped"
    # the router builds nothing: the zenohd override swaps its image and entrypoint only
    assert "build" not in spec["services"]["router"]


def test_the_zenohd_override_runs_the_router_with_the_same_arguments():
    plain, override = services()["router"], services(ZENOHD)["router"]
    assert set(override) == {"image", "entrypoint"}
    assert override["image"] == "eclipse/zenoh:1.10.2", "the pinned Zenoh version"
    requirement = next(d for d in tomllib.loads((ROOT / "pyproject.toml").read_text())
                       ["project"]["dependencies"] if d.startswith("eclipse-zenoh"))
    assert requirement.endswith("1.10.2"), requirement
    merged = {**plain, **override}
    assert service_argv(merged) == service_argv(plain) == [
        "router", "-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    secure = services(SECURE)["router"]
    assert words(secure["command"]) == ["-c", "/secure/router.json5"], \
        "the secure router's flags are zenohd's too"
