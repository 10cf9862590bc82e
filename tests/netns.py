"""Hosts with their own network stacks, for tests: Linux network namespaces on a bridge.

Each host is a namespace with one veth link to a bridge that lives in a hub namespace; the
test process itself joins the bridge through one more veth in the root namespace, so that
it can talk to the hosts. Everything is named after the test run and removed on exit, even
when the test fails. Needs root and ``ip`` (iproute2).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from dataclasses import dataclass, field
from pathlib import Path

SUBNET = "10.77"  # addresses of our own test hosts only, inside our own namespaces


def available() -> str | None:
    """None when namespaces can be made here, else the reason why not."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "network namespaces need iproute2's ip"
    probe = f"wsprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True)
    if made.returncode != 0:
        return f"ip netns add failed: {made.stderr.decode().strip()}"
    subprocess.run(["ip", "netns", "delete", probe], capture_output=True)
    return None


def ip(*argv: str, ns: str | None = None) -> None:
    command = ["ip", *(["-n", ns] if ns else []), *argv]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)}: {done.stderr.strip()}")


@dataclass
class Network:
    """A bridge and the hosts on it; ``host(name)`` adds one and returns its address."""

    tag: str = field(default_factory=lambda: uuid.uuid4().hex[:6])
    subnet: int = 1
    hosts: dict[str, str] = field(default_factory=dict)  # name -> address
    _next: int = 1
    _etc: list[Path] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.hub = f"wsh{self.tag}"
        ip("netns", "add", self.hub)
        ip("link", "add", "br0", "type", "bridge", ns=self.hub)
        ip("link", "set", "br0", "up", ns=self.hub)
        ip("link", "set", "lo", "up", ns=self.hub)
        # the test process's own door onto the bridge
        self.local = self._address(254)
        self._root_link = f"wsr{self.tag}"
        ip("link", "add", self._root_link, "type", "veth", "peer", "name", f"p{self.tag}r")
        ip("link", "set", f"p{self.tag}r", "netns", self.hub)
        ip("link", "set", f"p{self.tag}r", "master", "br0", "up", ns=self.hub)
        ip("addr", "add", f"{self.local}/24", "dev", self._root_link)
        ip("link", "set", self._root_link, "up")

    def _address(self, number: int) -> str:
        return f"{SUBNET}.{self.subnet}.{number}"

    def namespace(self, name: str) -> str:
        return f"ws{self.tag}{name}"[:15]

    def host(self, name: str) -> str:
        ns = self.namespace(name)
        address = self._address(self._next)
        self._next += 1
        ip("netns", "add", ns)
        ip("link", "set", "lo", "up", ns=ns)
        inner, outer = "eth0", f"v{self.tag}{len(self.hosts)}"
        ip("link", "add", inner, "netns", ns, "type", "veth", "peer", "name", outer,
           "netns", self.hub)
        ip("link", "set", outer, "master", "br0", "up", ns=self.hub)
        ip("addr", "add", f"{address}/24", "dev", inner, ns=ns)
        ip("link", "set", inner, "up", ns=ns)
        self.hosts[name] = address
        return address

    def link(self, name: str, up: bool) -> None:
        """Cut (or restore) a host's only link, on the bridge side."""
        outer = f"v{self.tag}{list(self.hosts).index(name)}"
        ip("link", "set", outer, "up" if up else "down", ns=self.hub)

    def service_hosts(self, names) -> dict[str, str]:
        """A host per service, each resolving every service's name (as compose does)."""
        addresses = {name: self.host(name) for name in names}
        for name in names:
            self.write_hosts(name, addresses)
        return addresses

    def write_hosts(self, name: str, entries: dict[str, str]) -> None:
        """``/etc/netns/<ns>/hosts``: names that ``ip netns exec`` resolves in that host."""
        folder = Path("/etc/netns") / self.namespace(name)
        folder.mkdir(parents=True, exist_ok=True)
        lines = ["127.0.0.1 localhost"] + [f"{addr} {host}" for host, addr in entries.items()]
        (folder / "hosts").write_text("\n".join(lines) + "\n")
        self._etc.append(folder)

    def run(self, name: str, argv: list[str], log: Path, env: dict | None = None,
            cwd: Path | None = None) -> subprocess.Popen:
        """Start ``argv`` on host ``name`` (a wallsim command when argv[0] is not a path)."""
        return subprocess.Popen(["ip", "netns", "exec", self.namespace(name), *argv],
                                stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, cwd=cwd,
                                env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})

    def wallsim(self, name: str, argv: list[str], log: Path, **kwargs) -> subprocess.Popen:
        return self.run(name, [sys.executable, "-m", "lab.cli", *argv], log, **kwargs)

    def close(self) -> None:
        for name in list(self.hosts):
            subprocess.run(["ip", "netns", "delete", self.namespace(name)], capture_output=True)
        subprocess.run(["ip", "netns", "delete", self.hub], capture_output=True)
        subprocess.run(["ip", "link", "delete", self._root_link], capture_output=True)
        for folder in self._etc:
            shutil.rmtree(folder, ignore_errors=True)
