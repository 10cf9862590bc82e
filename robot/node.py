"""``wallsim robot``: robot clients running the wall follower over Zenoh.

One robot by default; ``--count N`` runs a fleet of N in this process over one Zenoh
session (robot/fleet.py), each a full protocol client with its own body, keys and
liveliness token. Each spawns its body through ``P/robots/spawn``, declares
``P/alive/robots/<id>`` (so a dead client leaves no ghost), and steps its controller once
per sensor tick on the newest readings, so a slow step never works through a backlog.
"""

from __future__ import annotations

import logging

from common import args as flags
from common import heap, keys
from common.args import add_region_arguments, region_from_args
from common.description import load_description
from common.errors import WallsimError
from common.logs import setup_logging
from common.session import (
    DEFAULT_ENDPOINT,
    Stopped,
    add_zenoh_arguments,
    config_from_args,
    open_session,
    stop_on_signals,
)
from robot.controller import FOLLOW_CHOICES, load_params, with_follow
from robot.fleet import Fleet, FleetOptions
from robot.pilot import require_senses

log = logging.getLogger("wallsim.robot")

MAX_FLEET = 10_000


def add_arguments(parser) -> None:
    parser.add_argument("--id", type=flags.robot_id, default=None,
                        help="robot id (default: the server names it)")
    parser.add_argument("--count", type=flags.integer(1, MAX_FLEET), default=1, metavar="N",
                        help=f"run N robots in this process, on one session, N in [1, "
                        f"{MAX_FLEET}] (default 1)")
    parser.add_argument("--id-prefix", default=None, metavar="P",
                        help="with --count: name the robots P0, P1, ... (default: the server "
                        "names them)")
    parser.add_argument("--description", type=flags.input_file, default=None, metavar="FILE",
                        help="robot description YAML (default: the shipped default robot)")
    parser.add_argument("--params", type=flags.input_file, default=None, metavar="FILE",
                        help="wall follower parameters YAML (default: the shipped defaults)")
    parser.add_argument("--follow", choices=FOLLOW_CHOICES, default=None,
                        help="the wall to follow: any (the paper's: the first met), outer, "
                        "inner, left, right (default: the params file's)")
    add_region_arguments(parser)
    parser.add_argument("--seed", type=flags.seed, default=None,
                        help="start pose seed, in [0, 2^63) (with --count: robot i gets "
                        "seed + i)")
    parser.add_argument("--prefix", type=flags.prefix, default=keys.DEFAULT_PREFIX)
    parser.add_argument("--spawn-timeout", type=flags.number(0, 86400, unit="s"), default=30.0,
                        metavar="S", help="wall seconds to wait for a server, in [0, 86400] "
                        "(default %(default)s)")
    add_zenoh_arguments(parser, default_mode="client", default_connect=[DEFAULT_ENDPOINT])


def fleet_options(args) -> FleetOptions:
    """The robots this command runs, from its flags (one-line errors for bad ones)."""
    if not 1 <= args.count <= MAX_FLEET:
        raise WallsimError("--count", f"expected 1 to {MAX_FLEET}, got {args.count}")
    if args.id is not None and args.count > 1:
        raise WallsimError("--id", "names one robot: with --count use --id-prefix")
    if args.id is not None and not keys.valid_robot_id(args.id):
        raise WallsimError("--id", f"invalid robot id {args.id[:100]!r}")
    if args.id_prefix is not None:
        last = f"{args.id_prefix}{args.count - 1}"
        if not keys.valid_robot_id(last):
            raise WallsimError("--id-prefix", f"{args.id_prefix[:100]!r} does not make valid "
                               f"robot ids (e.g. {last[:100]!r})")
        ids = [f"{args.id_prefix}{i}" for i in range(args.count)]
    else:
        ids = [args.id] if args.count == 1 else [None] * args.count
    if args.seed is not None and not 0 <= args.seed < 2**63 - args.count:
        raise WallsimError("--seed", f"expected an integer in [0, 2^63), got {args.seed}")
    seeds = [None if args.seed is None else args.seed + i for i in range(args.count)]
    return FleetOptions(args.prefix, ids, region_from_args(args), seeds, args.spawn_timeout)


def run(args) -> int:
    setup_logging()
    options = fleet_options(args)
    description = load_description(args.description)
    require_senses(description, args.description or "description")
    params = with_follow(load_params(args.params), args.follow)
    stop = stop_on_signals()
    fleet = None
    try:
        with open_session(config_from_args(args), retry_for=options.spawn_timeout,
                          stop=stop) as session:
            fleet = Fleet(session, description, params, options)
            try:
                fleet.spawn_all(stop)
                heap.freeze()  # the members are made: no full pass walks them again
                fleet.run(stop)
            finally:
                fleet.shutdown()
    except Stopped:
        pass
    names = ", ".join(fleet.robot_ids[:3]) if fleet and fleet.robot_ids else "robot"
    log.info("%s%s: stopped", names, " ..." if fleet and len(fleet.robot_ids) > 3 else "")
    return 0
