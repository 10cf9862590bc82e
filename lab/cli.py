"""The ``wallsim`` command: one entry point, a subcommand per tool.

Each subcommand lives in its own module with ``add_arguments(parser)`` and ``run(args)``.
``lab`` is the only package that may import more than one of ``server``, ``robot`` and
``viewer``; nothing imports ``lab``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from common.errors import WallsimError
from common.session import Stopped

# name -> (module, help); each module has add_arguments(parser) and run(args) -> int
COMMANDS = {
    "server": ("server.node", "run the simulator server (owns the world)"),
    "robot": ("robot.node", "run one robot client (the paper's wall follower)"),
    "view": ("viewer.node", "watch a simulation in the browser (or --snapshot a PNG)"),
    "demo": ("lab.demo", "start a server and N robots, watch them, summarise"),
    "eval": ("lab.eval", "measure the wall follower over many random starts"),
    "map": ("lab.map_tools", "inspect and convert maps"),
    "router": ("lab.router", "run a plain Zenoh router (for sites without zenohd)"),
    "bench": ("lab.bench", "measure this machine: wallsim bench engine [--json OUT]"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's usage errors: one line, exit 2
        self.exit(2, f"error: {self.prog}: {message}\n")


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the selected subcommand's module is imported (None: all of them)."""
    parser = _Parser(prog="wallsim", description="A Zenoh-distributed 2D robot simulator.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (module_name, help_text) in COMMANDS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        if selected is None or name == selected:
            module = importlib.import_module(module_name)
            module.add_arguments(command)
            command.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    selected = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(selected if selected in COMMANDS else None).parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except WallsimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Stopped:  # SIGINT or SIGTERM while starting up: a clean stop
        return 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
