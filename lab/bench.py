"""``wallsim bench``: measurements of this machine, one subcommand each.

    wallsim bench engine [--json OUT] [--quick]   the world engine alone (lab/bench_engine.py)

Each subcommand module has ``add_arguments(parser)`` and ``run(args)``; more go in BENCHES.
"""

from __future__ import annotations

import importlib

# name -> (module, help)
BENCHES = {
    "engine": ("lab.bench_engine", "the world engine alone: robots per tick, spawns, memory, "
               "cost per robot by map"),
}


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="bench", required=True, metavar="{" + ",".join(BENCHES) + "}")
    for name, (module_name, help_text) in BENCHES.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        module = importlib.import_module(module_name)
        module.add_arguments(command)
        command.set_defaults(_bench_run=module.run)


def run(args) -> int:
    return args._bench_run(args)
