"""Helpers for tests that run real Zenoh sessions and real wallsim processes.

Every session has multicast scouting off and its own loopback endpoint, so test runs can go
side by side. Waiting is done on events (a queue filled by a subscriber, a query answered),
never by sleeping for a guessed time.
"""

from __future__ import annotations

import queue
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import zenoh

from common import keys
from common.messages import ServerStatus, decode, encode
from common.processes import free_endpoint, start_wallsim, stop
from common.session import make_config, open_session, wait_for_status

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT / "maps"


def wallsim(*argv: str, log: Path | None = None, **kwargs) -> subprocess.Popen:
    """Start ``wallsim ARGV`` as a child process (its output goes to ``log``)."""
    return start_wallsim(argv, open(log, "wb") if log else None, **kwargs)


def run_wallsim(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``wallsim ARGV`` to completion, its output captured as text."""
    return subprocess.run([sys.executable, "-m", "lab.cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def stop_process(child: subprocess.Popen, timeout: float = 5.0) -> int:
    return stop(child, timeout)


def client_config(endpoint: str) -> zenoh.Config:
    return make_config("client", connect=[endpoint])


def open_client(endpoint: str, timeout: float = 15.0) -> zenoh.Session:
    """A client session; retries while the router is not listening yet."""
    return open_session(client_config(endpoint), retry_for=timeout)


def query(session: zenoh.Session, key: str, payload=None, timeout: float = 5.0):
    """One reply: ("ok", bytes) or ("err", bytes), or None without any reply."""
    data = encode(payload) if payload is not None and not isinstance(payload, bytes) else payload
    for reply in session.get(key, payload=data, timeout=timeout):
        if reply.ok is not None:
            return "ok", reply.ok.payload.to_bytes()
        return "err", reply.err.payload.to_bytes()
    return None


def status(session: zenoh.Session, prefix: str = keys.DEFAULT_PREFIX) -> ServerStatus:
    answer = query(session, keys.status_key(prefix))
    assert answer is not None and answer[0] == "ok", answer
    return decode(answer[1], ServerStatus)


def wait_for_server(session: zenoh.Session, prefix: str = keys.DEFAULT_PREFIX,
                    timeout: float = 20.0) -> ServerStatus:
    return wait_for_status(session, prefix, timeout)


class Inbox:
    """A subscriber whose samples land in a queue, to be awaited with a timeout."""

    def __init__(self, session: zenoh.Session, key: str, kind: type | None = None):
        self.kind = kind
        self.queue: queue.Queue = queue.Queue()
        self.subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        self.queue.put((str(sample.key_expr), decode(data, self.kind) if self.kind else data))

    def next(self, timeout: float = 5.0):
        return self.queue.get(timeout=timeout)

    def until(self, predicate, timeout: float = 10.0):
        """The first message (key, value) for which predicate(value) holds."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no matching message")
            key, value = self.queue.get(timeout=left)
            if predicate(value):
                return key, value

    def close(self) -> None:
        self.subscriber.undeclare()


@contextmanager
def running_server(tmp_path: Path, map_name: str = "d.yaml", *extra: str,
                   realtime_factor: float = 4.0, startup_timeout: float = 20.0):
    """A ``wallsim server`` process and a client session connected to it."""
    endpoint = free_endpoint()
    child = wallsim("server", "--map", str(MAPS / map_name), "-l", endpoint,
                    "--realtime-factor", str(realtime_factor), *extra,
                    log=tmp_path / "server.log")
    session = None
    try:
        session = open_client(endpoint)
        wait_for_server(session, timeout=startup_timeout)
        yield endpoint, child, session
    finally:
        if session is not None:
            session.close()
        stop_process(child)
