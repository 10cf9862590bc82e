"""Zenoh session configuration shared by every wallsim process."""

from __future__ import annotations

import json
import signal
import threading
from collections.abc import Sequence
from pathlib import Path

import zenoh

from common.errors import WallsimError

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
    if mode is not None:
        config.insert_json5("mode", json.dumps(mode))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if multicast_scouting is not None:
        config.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    return config


def add_zenoh_arguments(parser, default_mode: str, default_listen=(), default_connect=()) -> None:
    """Zenoh's own flags, the same on every wallsim command."""
    group = parser.add_argument_group("Zenoh")
    group.add_argument("-m", "--mode", choices=["router", "peer", "client"], default=None,
                       help=f"Zenoh session mode (default {default_mode})")
    group.add_argument("-l", "--listen", action="append", default=None, metavar="EP",
                       help="endpoint to listen on, repeatable"
                       + (f" (default {', '.join(default_listen)})" if default_listen else ""))
    group.add_argument("-e", "--connect", action="append", default=None, metavar="EP",
                       help="endpoint to connect to, repeatable"
                       + (f" (default {', '.join(default_connect)})" if default_connect else ""))
    group.add_argument("-c", "--config", default=None, metavar="FILE.json5",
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


def open_session(config: zenoh.Config) -> zenoh.Session:
    """``zenoh.open``, with Zenoh's multi-line error turned into our one-line error."""
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise WallsimError("zenoh", f"cannot open a session: {exc}") from None


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM: every node's loop runs until it is set."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop
