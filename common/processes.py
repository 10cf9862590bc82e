"""Starting and stopping wallsim child processes (demo, eval, tests).

Children are started with ``subprocess`` (never ``fork`` after Zenoh is open) and stopped
politely: SIGTERM, which every wallsim node answers by cleaning up and exiting, then SIGKILL
after a timeout.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (the OS picks it; another process may take it later)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A Zenoh endpoint on a free loopback port: ``tcp/127.0.0.1:<port>``."""
    return f"tcp/{host}:{free_port(host)}"


def start_wallsim(argv: Sequence[str], log=None, **kwargs) -> subprocess.Popen:
    """``wallsim ARGV`` as a child (output to the open file ``log``, or nowhere)."""
    kwargs.setdefault("cwd", PROJECT_ROOT)
    kwargs.setdefault("env", {**os.environ, "PYTHONUNBUFFERED": "1"})
    return subprocess.Popen([sys.executable, "-m", "lab.cli", *argv],
                            stdout=log if log is not None else subprocess.DEVNULL,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, **kwargs)


def stop_all(children: Sequence[subprocess.Popen], timeout: float = 5.0) -> None:
    """SIGTERM to every child, then wait; SIGKILL what is still running at the timeout."""
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for child in children:
        try:
            child.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def stop(child: subprocess.Popen, timeout: float = 5.0) -> int:
    stop_all([child], timeout)
    return child.returncode
