"""The ``wallsim`` command: one entry point, a subcommand per tool.

Each subcommand lives in its own module with ``add_arguments(parser)`` and ``run(args)``.
``lab`` is the only package that may import more than one of ``server``, ``robot`` and
``viewer``; nothing imports ``lab``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from common.errors import WallsimError
from common.session import Stopped
from common.wire import clip

MAX_ERROR = 1000  # characters of an error line (a flag's value may be megabytes)

# name -> (module, help); each module has add_arguments(parser) and run(args) -> int
COMMANDS = {
    "server": ("server.node", "run the simulator server (owns the world)"),
    "robot": ("robot.node", "run robot clients (the paper's wall follower); --count N: a fleet"),
    "view": ("viewer.node", "watch a simulation in the browser (or --snapshot a PNG)"),
    "demo": ("lab.demo", "start a server and N robots, watch them, summarise"),
    "eval": ("lab.eval", "measure the wall follower over many random starts"),
    "map": ("lab.map_tools", "inspect and convert maps"),
    "router": ("lab.router", "run a plain Zenoh router (for sites without zenohd)"),
    "bench": ("lab.bench", "measure this machine: wallsim bench engine [--json OUT]"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's usage errors: one line, exit 2
        message = clip(" ".join(message.split()), MAX_ERROR)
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
        print(f"error: {clip(str(exc), MAX_ERROR)}", file=sys.stderr)
        return 2
    except Stopped:  # SIGINT or SIGTERM while starting up: a clean stop
        return 0
    except KeyboardInterrupt:
        return 130


def entry() -> None:
    """The ``wallsim`` executable: ``main``, then an exit that skips the interpreter's
    finalisation. Every node has closed its Zenoh session by then; what can remain are
    Zenoh's native threads releasing Python objects, and one of them taking the GIL while
    the interpreter finalises aborts the process ("FATAL: exception not rethrown", seen
    about once in 60 viewer exits). Logs and standard streams are flushed first."""
    code = main()
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


if __name__ == "__main__":
    entry()
