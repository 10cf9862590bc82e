"""``wallsim bench``: measurements of this machine, one subcommand each.

    wallsim bench engine [--json OUT] [--quick]   the world engine alone (lab/bench_engine.py)
    wallsim bench loop   [--json OUT] [--quick]   server + fleets over Zenoh (lab/bench_loop.py)
    wallsim bench eval   [--json OUT] [--quick]   eval in process and in lockstep
                                                  (benchmarks/eval_speed.py)
    wallsim bench peer   [--json OUT] [--quick]   IR-SIM on the same world, rays and starts
                                                  (benchmarks/peer_irsim.py; the `bench` extra)

``make bench`` runs them all. The last two are scripts of the source tree (they need it, and
IR-SIM for the peer); for their other flags run them directly (``.venv/bin/python
benchmarks/peer_irsim.py --help``). Each module has ``add_arguments(parser)`` and
``run(args)``, each script ``main(argv)``.
"""

from __future__ import annotations

import importlib
import importlib.util

from common import args as flags
from common.errors import WallsimError
from common.processes import PROJECT_ROOT

# name -> (module, help)
BENCHES = {
    "engine": ("lab.bench_engine", "the world engine alone: robots per tick, spawns, memory, "
               "cost per robot by map"),
    "loop": ("lab.bench_loop", "the closed loop over Zenoh: server and fleets, real-time "
             "factor, reading-to-command latency, lost commands, the Zenoh floor"),
}
# name -> (script under benchmarks/, help)
SCRIPTS = {
    "eval": ("eval_speed.py", "wallsim eval's speed: in process, in lockstep over Zenoh, "
             "--jobs 1 and 2"),
    "peer": ("peer_irsim.py", "IR-SIM 2.12 on the same world, rays and starts, as a ratio "
             "(pip install -e '.[bench]')"),
}


def add_arguments(parser) -> None:
    names = [*BENCHES, *SCRIPTS]
    sub = parser.add_subparsers(dest="bench", required=True, metavar="{" + ",".join(names) + "}")
    for name, (module_name, help_text) in BENCHES.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        module = importlib.import_module(module_name)
        module.add_arguments(command)
        command.set_defaults(_bench_run=module.run)
    for name, (script, help_text) in SCRIPTS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        command.add_argument("--json", type=flags.output_file, metavar="OUT",
                             help="also write every figure as JSON")
        command.add_argument("--quick", action="store_true",
                             help="a smoke run of a few seconds (checks the bench only)")
        command.set_defaults(_bench_run=lambda args, script=script: _script(script, args))


def run(args) -> int:
    return args._bench_run(args)


def _script(script: str, args) -> int:
    path = PROJECT_ROOT / "benchmarks" / script
    if not path.is_file():
        raise WallsimError(path, "not found: this bench runs from a source checkout")
    spec = importlib.util.spec_from_file_location(f"wallsim_bench_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ImportError as exc:
        raise WallsimError(path, f"{exc}: pip install -e '.[bench]'") from None
    argv = [*(["--quick"] if args.quick else []), *(["--json", args.json] if args.json else [])]
    return int(module.main(argv) or 0)
