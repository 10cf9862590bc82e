"""The network-namespace test hosts (tests/netns.py) do not depend on the host's firewall.

A stock dockerd sets the iptables FORWARD policy to DROP, and with bridge netfilter on
(``net.bridge.bridge-nf-call-iptables = 1``, this kernel's default in every namespace) a
Linux bridge then drops the frames it would forward between its ports. netns.Network keeps
its bridge in a namespace of its own (the hub), whose firewall is empty, so the policy of
the namespace the tests run in does not reach it. (docker/dockerd.sh runs the daemon with
--iptables=false anyway.)

The test makes a namespace whose FORWARD policy is DROP, as the root namespace's is after a
stock dockerd, and from inside it: a bridge of its own loses the traffic between two hosts
(the control: the condition is real), and a netns.Network carries it, host to host and
host to caller.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

import netns

pytestmark = [
    pytest.mark.system,
    pytest.mark.skipif(netns.available() is not None, reason=str(netns.available())),
    pytest.mark.skipif(shutil.which("iptables") is None,
                       reason="needs iptables (apt-get install iptables)"),
]

TESTS = Path(__file__).resolve().parent

# Run inside the namespace whose FORWARD policy is DROP; prints one verdict per line.
CHILD = r"""
import subprocess, sys
sys.path.insert(0, sys.argv[1])
import netns

SERVE = "import socket, sys; s = socket.create_server((sys.argv[1], 7000)); " \
        "print('listening', flush=True); [s.accept()[0].sendall(b'ok') for _ in range(2)]"
ASK = "import socket, sys; print(socket.create_connection((sys.argv[1], 7000), timeout=2).recv(2).decode())"

def talks(prefix, address):
    done = subprocess.run([*prefix, sys.executable, "-c", ASK, address], capture_output=True,
                          text=True, timeout=30)
    return done.stdout.strip() == "ok"

def serve(ns, address):
    server = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-c", SERVE, address],
                              stdout=subprocess.PIPE, text=True)
    assert server.stdout.readline().strip() == "listening"
    return server

tag = sys.argv[2]
# the control: a bridge in this namespace, between two hosts
hosts = [f"wsfc{tag}{i}" for i in (1, 2)]
netns.ip("link", "add", "wsfcbr", "type", "bridge")
netns.ip("link", "set", "wsfcbr", "up")
try:
    for i, ns in enumerate(hosts, 1):
        netns.ip("netns", "add", ns)
        netns.ip("link", "add", f"wsfc{i}", "type", "veth", "peer", "name", "eth0", "netns", ns)
        netns.ip("link", "set", f"wsfc{i}", "master", "wsfcbr", "up")
        netns.ip("addr", "add", f"10.77.250.{i}/24", "dev", "eth0", ns=ns)
        netns.ip("link", "set", "eth0", "up", ns=ns)
    server = serve(hosts[1], "10.77.250.2")
    print("control", talks(["ip", "netns", "exec", hosts[0]], "10.77.250.2"))
    server.kill()
finally:
    for ns in hosts:
        subprocess.run(["ip", "netns", "delete", ns])
    subprocess.run(["ip", "link", "delete", "wsfcbr"])

net = netns.Network()
try:
    a, b = net.host("a"), net.host("b")
    server = serve(net.namespace("b"), b)
    print("hosts", talks(["ip", "netns", "exec", net.namespace("a")], b))
    print("caller", talks([], b))
    server.kill()
finally:
    net.close()
"""


def test_namespace_hosts_talk_whatever_the_callers_forward_policy():
    tag = uuid.uuid4().hex[:4]
    outer = f"wsfw{tag}"
    netns.ip("netns", "add", outer)
    try:
        netns.ip("link", "set", "lo", "up", ns=outer)
        inside = ["ip", "netns", "exec", outer]
        subprocess.run([*inside, "iptables", "-P", "FORWARD", "DROP"], check=True)
        bridge_netfilter = subprocess.run(
            [*inside, "sysctl", "-n", "net.bridge.bridge-nf-call-iptables"],
            capture_output=True, text=True).stdout.strip()
        if bridge_netfilter != "1":
            pytest.skip(f"bridge netfilter is off here ({bridge_netfilter or 'absent'}): "
                        "a DROP policy does not reach bridges")
        done = subprocess.run([*inside, sys.executable, "-c", CHILD, str(TESTS), tag],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
        verdicts = dict(line.split() for line in done.stdout.splitlines())
        assert verdicts == {"control": "False", "hosts": "True", "caller": "True"}, verdicts
    finally:
        subprocess.run(["ip", "netns", "delete", outer], capture_output=True)


DOCKERD_SH = TESTS.parent / "docker" / "dockerd.sh"

# What a stock dockerd does to a firewall on starting (moby's bridge driver, iptables on).
STOCK_DOCKERD = """
iptables -P FORWARD DROP
iptables -N DOCKER
iptables -N DOCKER-USER
iptables -A DOCKER-USER -j RETURN
iptables -A FORWARD -j DOCKER-USER
iptables -A FORWARD -o docker0 -j DOCKER
iptables -t nat -N DOCKER
iptables -t nat -A POSTROUTING -s 172.17.0.0/16 ! -o docker0 -j MASQUERADE
sysctl -q -w net.ipv4.ip_forward=1
sysctl -q -w net.bridge.bridge-nf-call-iptables=1
"""


def tables(saved: str) -> dict[str, list[str]]:
    """iptables-save's tables, without counters; a table whose chains all accept and hold
    no rule filters nothing, and counts as absent (iptables cannot delete a table)."""
    found: dict[str, list[str]] = {}
    for line in saved.splitlines():
        if line.startswith("*"):
            name, lines = line[1:], []
        elif line == "COMMIT":
            if any(not (rule.startswith(":") and rule.endswith(" ACCEPT")) for rule in lines):
                found[name] = lines
        elif line and not line.startswith("#"):
            lines.append(re.sub(r" \[\d+:\d+\]", "", line))
    return found


def test_dockerd_sh_puts_back_the_firewall_a_stock_dockerd_rewrote(tmp_path):
    """docker/dockerd.sh's record and restore, in a namespace of their own (iptables and
    these sysctls are per namespace): the FORWARD policy there is DROP already, and
    bridge netfilter is off, so that the restore has something to put back."""
    outer = f"wsfr{uuid.uuid4().hex[:4]}"
    netns.ip("netns", "add", outer)
    inside = ["ip", "netns", "exec", outer]
    env = {"WALLSIM_DOCKERD_STATE": str(tmp_path / "state"), "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}

    def sh(script: str) -> str:
        done = subprocess.run([*inside, "bash", "-c", script], capture_output=True, text=True,
                              env=env, timeout=60)
        assert done.returncode == 0, done.stderr
        return done.stdout

    def state() -> tuple[dict, str]:
        return (tables(sh("iptables-save")),
                sh("sysctl -n net.ipv4.ip_forward net.bridge.bridge-nf-call-iptables"))

    try:
        sh("iptables -P FORWARD DROP; iptables -A INPUT -i lo -j ACCEPT; "
           "sysctl -q -w net.bridge.bridge-nf-call-iptables=0")
        before = state()
        sh(f"bash {DOCKERD_SH} record")
        # the demo's bridges may forward to one another while the daemon runs
        assert "-A FORWARD -i wsdemo+ -o wsdemo+ -j ACCEPT" in sh("iptables -S FORWARD")
        sh(STOCK_DOCKERD)
        assert state() != before
        sh(f"bash {DOCKERD_SH} restore")
        assert state() == before
    finally:
        subprocess.run(["ip", "netns", "delete", outer], capture_output=True)
