"""``wallsim router``: a plain Zenoh router, for sites without ``zenohd``.

It routes; it runs no simulation. Its flags are zenohd's own (``-l``, ``-e``, ``-c``,
``--no-multicast-scouting``), so a compose file can run either; any zenohd of the pinned
Zenoh version works in its place.
"""

from __future__ import annotations

import logging

from common.logs import setup_logging
from common.zconfig import add_zenoh_arguments, config_from_args, open_session, stop_on_signals

log = logging.getLogger("wallsim.router")
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def add_arguments(parser) -> None:
    add_zenoh_arguments(parser, default_mode="router", default_listen=[DEFAULT_LISTEN])


def run(args) -> int:
    setup_logging()
    config = config_from_args(args)
    stop = stop_on_signals()
    session = open_session(config)
    try:
        log.info("router %s up", session.info.zid())
        stop.wait()
    finally:
        session.close()
    log.info("stopped")
    return 0
