"""Zenoh sessions for every wallsim process: flags to a Config, opening, waiting, stopping.

One idiom in every node's ``run()``::

    stop = stop_on_signals()
    with open_session(config_from_args(args), retry_for=..., stop=stop) as session:
        ...
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import msgspec
import zenoh

from common import keys
from common.args import endpoint, input_file
from common.errors import WallsimError
from common.messages import ServerStatus, decode

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def make_config(
    mode: str | None = None,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | Path | None = None,
    multicast_scouting: bool | None = False,
) -> zenoh.Config:
    """A Zenoh config: an optional JSON5 file, overridden by explicit flags.

    Multicast scouting is off unless asked for: it joins any Zenoh on the network.
    ``None`` keeps whatever the file (or Zenoh's default) says.
    """
    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise WallsimError(path, "no such Zenoh config file")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises ZError with a multi-line text
            raise WallsimError(path, f"invalid Zenoh config: {exc}") from None
    else:
        config = zenoh.Config()
    settings = [("mode", mode, "--mode"), ("listen/endpoints", list(listen), "--listen"),
                ("connect/endpoints", list(connect), "--connect"),
                ("scouting/multicast/enabled",
                 None if multicast_scouting is None else bool(multicast_scouting),
                 "--multicast-scouting")]
    for key, value, flag in settings:
        if value is None or value == []:
            continue
        try:
            config.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:  # e.g. an endpoint Zenoh cannot read: one line
            reason = " ".join(str(exc).split()).split(" at /")[0]
            raise WallsimError(flag, f"Zenoh refused it: {reason[:300]}") from None
    return config


def add_zenoh_arguments(parser, default_mode: str, default_listen=(), default_connect=()) -> None:
    """Zenoh's own flags, the same on every wallsim command."""
    group = parser.add_argument_group("Zenoh")
    group.add_argument("-m", "--mode", choices=["router", "peer", "client"], default=None,
                       help=f"Zenoh session mode (default {default_mode})")
    group.add_argument("-l", "--listen", action="append", type=endpoint, default=None,
                       metavar="EP",
                       help="endpoint to listen on, repeatable"
                       + (f" (default {', '.join(default_listen)})" if default_listen else ""))
    group.add_argument("-e", "--connect", action="append", type=endpoint, default=None,
                       metavar="EP",
                       help="endpoint to connect to, repeatable"
                       + (f" (default {', '.join(default_connect)})" if default_connect else ""))
    group.add_argument("-c", "--config", type=input_file, default=None,
                       metavar="FILE.json5",
                       help="Zenoh configuration file; explicit flags override it")
    scouting = group.add_mutually_exclusive_group()
    scouting.add_argument("--multicast-scouting", dest="multicast_scouting", action="store_true",
                          default=False, help="enable multicast scouting (off by default)")
    scouting.add_argument("--no-multicast-scouting", dest="multicast_scouting",
                          action="store_false")
    parser.set_defaults(_default_mode=default_mode, _default_listen=list(default_listen),
                        _default_connect=list(default_connect))


def config_from_args(args) -> zenoh.Config:
    listen = args.listen if args.listen is not None else args._default_listen
    connect = args.connect if args.connect is not None else args._default_connect
    if args.config and args.listen is None:
        listen = []  # a config file's own endpoints win over our defaults
    if args.config and args.connect is None:
        connect = []
    mode = args.mode if args.mode is not None else (None if args.config else args._default_mode)
    return make_config(mode, listen, connect, args.config, args.multicast_scouting)


class Stopped(Exception):
    """``stop`` was set while a session was being opened or a server awaited."""


RETRY_PERIOD = 0.25  # s between attempts to reach a router that is not up yet


def open_session(config: zenoh.Config, *, retry_for: float = 0.0,
                 stop: threading.Event | None = None,
                 on_retry: Callable[[str], None] | None = None) -> zenoh.Session:
    """``zenoh.open``, retried for ``retry_for`` seconds while no router answers (a client
    fails at once when its router is down; math.inf: until ``stop``). Zenoh's multi-line
    error becomes our one-line ``WallsimError``; ``on_retry(reason)`` hears the first
    failure; a set ``stop`` raises ``Stopped``. The session is a context manager."""
    deadline = time.monotonic() + retry_for
    told = False
    while True:
        if stop is not None and stop.is_set():
            raise Stopped()
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            reason = " ".join(str(exc).split()).split(" at /")[0] or "failed"
            if time.monotonic() >= deadline:
                raise WallsimError("zenoh", f"cannot open a session: {reason}") from None
            if on_retry is not None and not told:
                on_retry(reason)
                told = True
        wait = min(RETRY_PERIOD, max(0.0, deadline - time.monotonic()))
        if stop is not None:
            stop.wait(wait)
        else:
            time.sleep(wait)  # nothing to await: the router's port is not open yet


def wait_for_status(session: zenoh.Session, prefix: str = keys.DEFAULT_PREFIX,
                    timeout: float = 20.0, stop: threading.Event | None = None,
                    alive: Callable[[], bool] | None = None) -> ServerStatus:
    """The server's status, once it answers ``P/server/status`` (each query waits up to a
    second for its reply). ``alive()`` false (say, the server process exited) or the
    timeout raise WallsimError; a set ``stop`` raises ``Stopped``."""
    deadline = time.monotonic() + timeout
    key = keys.status_key(prefix)
    while True:
        if stop is not None and stop.is_set():
            raise Stopped()
        if alive is not None and not alive():
            raise WallsimError(key, "the server exited before it answered (see its log)")
        sent = time.monotonic()
        for reply in session.get(key, timeout=min(1.0, max(0.05, deadline - sent))):
            if reply.ok is not None:
                try:
                    return decode(reply.ok.payload.to_bytes(), ServerStatus)
                except msgspec.DecodeError:
                    break
        if time.monotonic() >= deadline:
            raise WallsimError(key, f"no server answered within {timeout:g} s")
        # a refused or unanswered query returns at once: do not spin on it
        pause = sent + 0.1 - time.monotonic()
        if pause > 0:
            (stop.wait if stop is not None else time.sleep)(pause)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM: every node's loop runs until it is set."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop
