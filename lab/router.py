"""``wallsim router``: a plain Zenoh router, for sites without ``zenohd``.

It routes; it runs no simulation. Its flags are zenohd's own (``-l``, ``-e``, ``-c``,
``--no-multicast-scouting``), so a compose file can run either; any zenohd of the pinned
Zenoh version works in its place.
"""

from __future__ import annotations

import logging

from common.logs import setup_logging
from common.session import (
    DEFAULT_ENDPOINT,
    add_zenoh_arguments,
    config_from_args,
    open_session,
    stop_on_signals,
)

log = logging.getLogger("wallsim.router")


def add_arguments(parser) -> None:
    add_zenoh_arguments(parser, default_mode="router", default_listen=[DEFAULT_ENDPOINT])


def run(args) -> int:
    setup_logging()
    stop = stop_on_signals()
    with open_session(config_from_args(args)) as session:
        log.info("router %s up", session.info.zid())
        stop.wait()
    log.info("stopped")
    return 0
