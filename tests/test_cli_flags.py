"""Every flag of every subcommand, given hostile values: a one-line ``error:`` and exit 2, or
a clean start; never a traceback (issue 12).

The flags are read from the parsers ``lab.cli.build_parser`` builds, so a new flag is walked
without anyone listing it. The commands run in this process up to the point where they
would start something (open a Zenoh session, start a child process, bind the viewer's port,
run the episodes): there a sentinel is raised and counted as a clean start. The cases the
issue names are checked by value, and a few of them in real processes too.
"""

from __future__ import annotations

import argparse

import pytest

import lab.cli as cli
from support import MAPS, run_wallsim

HOSTILE = ["nan", "inf", "-1", "0", "1e308", "1e-320", "", "x" * 100_000, "a/**", "a$b",
           "9223372036854775808", " ", "\u00e9\u4e2d\U0001F916", "1" * 400]
# each command's required arguments, with good values
BASE = {
    "server": ["server", "--map", str(MAPS / "d.yaml")],
    "robot": ["robot"],
    "view": ["view"],
    "demo": ["demo", "--map", str(MAPS / "d.yaml")],
    "eval": ["eval", "--map", str(MAPS / "d.yaml")],
    "map check": ["map", "check", str(MAPS / "d.yaml")],
    "map render": ["map", "render", str(MAPS / "d_small.yaml"), "out.yaml"],
    "map obstacles": ["map", "obstacles", str(MAPS / "dd.yaml"), "out.yaml"],
    "router": ["router"],
    "bench engine": ["bench", "engine", "--quick"],
    "bench loop": ["bench", "loop", "--quick"],
    "bench eval": ["bench", "eval", "--quick"],
    "bench peer": ["bench", "peer", "--quick"],
}


class Started(BaseException):
    """Raised where a command would start something: it got past every check."""


def _start(*_args, **_kwargs):
    raise Started()


@pytest.fixture
def contained(monkeypatch, tmp_path):
    """Every command stops with ``Started`` where it would start something for real."""
    import lab.bench
    import lab.bench_engine
    import lab.bench_loop
    import lab.demo
    import lab.eval
    import lab.router
    import robot.node
    import server.node
    import viewer.node
    import viewer.snapshot

    for module in (server.node, robot.node, lab.router, lab.demo):
        monkeypatch.setattr(module, "open_session", _start)
    monkeypatch.setattr(lab.demo.Processes, "start", _start)
    monkeypatch.setattr(viewer.node, "ViewerHTTPServer", _start)
    monkeypatch.setattr(viewer.snapshot, "take_snapshot", _start)
    monkeypatch.setattr(lab.eval, "_run_inproc_all", _start)
    monkeypatch.setattr(lab.eval, "_run_zenoh_all", _start)
    monkeypatch.setattr(lab.bench_engine, "bench", _start)
    monkeypatch.setattr(lab.bench_loop, "bench", _start)
    monkeypatch.setattr(lab.bench, "_script", _start)
    monkeypatch.chdir(tmp_path)  # outputs (--json, --log-dir, map render) land here
    return tmp_path


def outcome(argv: list[str], capsys) -> str:
    """ "error" (exit 2, one ``error:`` line), "started", or "ran" (exit 0)."""
    capsys.readouterr()
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    except Started:
        return "started"
    err = capsys.readouterr().err
    if code == 0:
        return "ran"
    lines = err.strip().splitlines()
    assert code == 2, (argv[:6], code, err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), (argv[:6], err[-2000:])
    assert len(lines[0]) <= 1100, len(lines[0])  # a 100 kB value is not echoed whole
    return "error"


def commands() -> dict[str, argparse.ArgumentParser]:
    """Each (sub)command's parser, by its name in BASE."""
    top = cli.build_parser()
    found = {}

    def walk(parser: argparse.ArgumentParser, name: str) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            found[name] = parser
        for action in subs:
            for sub_name, sub in action.choices.items():
                walk(sub, f"{name} {sub_name}".strip())

    walk(top, "")
    return found


def cases():
    """(command, flag or positional, argv) for every value-taking argument and value."""
    for name, parser in commands().items():
        base = BASE[name]
        for action in parser._actions:
            if action.nargs == 0 or isinstance(action, (argparse._HelpAction,
                                                        argparse._SubParsersAction)):
                continue
            count = action.nargs if isinstance(action.nargs, int) else 1
            label = action.option_strings[-1] if action.option_strings else action.dest
            for i, value in enumerate(HOSTILE):
                if action.option_strings:
                    values = [value] * count
                    if count > 1:  # one good value, one hostile
                        values = ["1"] * (count - 1) + [value]
                    argv = [*base, action.option_strings[-1], *values]
                else:  # a positional: put the value in its place
                    argv = list(base)
                    position = [a.dest for a in parser._actions
                                if not a.option_strings and a.nargs != 0
                                and not isinstance(a, argparse._SubParsersAction)
                                ].index(action.dest)
                    argv[len(name.split()) + position] = value
                yield pytest.param(argv, id=f"{name}:{label}:{i}")


def test_the_walk_sees_every_command_and_many_flags():
    found = commands()
    assert set(found) == set(BASE)
    flags = {name: [a for a in parser._actions if a.option_strings and a.nargs != 0]
             for name, parser in found.items()}
    assert len(flags["server"]) >= 15 and len(flags["robot"]) >= 10


@pytest.mark.parametrize("argv", list(cases()))
def test_every_flag_with_a_hostile_value_is_an_error_or_a_clean_start(contained, capsys,
                                                                      argv):
    outcome(argv, capsys)


@pytest.mark.parametrize("extra", [
    ["--seed", "-1"], ["--seed", "9223372036854775808"], ["--prefix", ""], ["--prefix", "a/"],
    ["--prefix", "a$b"], ["--prefix", "a/**"], ["--prefix", "/a"], ["-l", "garbage"],
    ["-e", "tcp"], ["--physics-rate", "1e308"], ["--physics-rate", "0"],
    ["--odom-rate", "1e-320"], ["--realtime-factor", "nan"], ["--cmd-timeout", "-1"],
    ["--lockstep-timeout", "inf"], ["--orphan-grace", "nan"], ["--max-payload", "10"],
    ["--max-payload", "spawn=1e9"], ["--max-payload", "bogus=1000"],
    ["--fault", "r:s:silent@nan"], ["--fault", "x" * 100_000],
])
def test_the_servers_bad_flags_are_refused(contained, capsys, extra):
    assert outcome([*BASE["server"], *extra], capsys) == "error"


@pytest.mark.parametrize("extra", [
    ["--spawn-timeout", "nan"], ["--spawn-timeout", "-1"], ["--seed", "-1"], ["--id", "a/b"],
    ["--id", "spawn"], ["--x-range", "nan", "1"], ["--x-range", "1e308", "1e308"],
    ["--x-range", "2", "1", "--y-range", "0", "1"], ["--prefix", "a$b"],
])
def test_the_robots_bad_flags_are_refused(contained, capsys, extra):
    assert outcome([*BASE["robot"], *extra], capsys) == "error"


@pytest.mark.parametrize("argv", [
    ["view", "--max-fps", "nan"], ["view", "--http", "a/**:1"], ["view", "--http", ":80"],
    ["view", "--snapshot", "no/such/dir/x.png"], ["view", "--snapshot-timeout", "1e308"],
    ["demo", "--robots", "0"], ["demo", "--robots", "1000000"], ["demo", "--seed", "-1"],
    ["demo", "--http", "nowhere"], ["demo", "--json", "no/such/dir/x.json"],
    ["demo", "--description", "no/such/robot.yaml"],
    ["demo", "--description", str(MAPS / "d.yaml")],  # a map is not a robot
    ["eval", "--map", str(MAPS / "d.yaml"), "--seed", "9223372036854775807"],
    ["eval", "--map", str(MAPS / "d.yaml"), "--episodes", "0"],
    ["eval", "--map", str(MAPS / "d.yaml"), "--duration", "inf"],
    ["map", "render", str(MAPS / "d_small.yaml"), "out.yaml", "--resolution", "1e-320"],
    ["map", "render", str(MAPS / "d_small.yaml"), "", "--resolution", "0.1"],
])
def test_other_bad_flags_are_refused(contained, capsys, argv):
    assert outcome(argv, capsys) == "error"


def test_good_flags_still_start(contained, capsys):
    for argv in ([*BASE["server"], "--seed", "9223372036854775807", "--prefix", "lab/sim-1",
                  "--physics-rate", "100", "--odom-rate", "0.5", "--max-payload", "8192",
                  "--max-payload", "spawn=131072", "--orphan-grace", "0", "-l",
                  "tcp/127.0.0.1:0"],
                 [*BASE["robot"], "--id", "r1", "--seed", "0", "--x-range", "1", "2",
                  "--y-range", "1", "2", "--spawn-timeout", "0"],
                 ["view", "--max-fps", "1000", "--http", "[::1]:0"],
                 [*BASE["demo"], "--description",
                  str(MAPS.parent / "common" / "descriptions" / "laser.yaml")]):
        assert outcome(argv, capsys) == "started", argv


@pytest.mark.parametrize("text", [
    "fast_linear: .inf", "fast_linear: .nan", "low_linear: -0.3", "angular: 0",
    "lost_after: -1", "far_angular: .inf"])
def test_bad_controller_params_are_refused(contained, capsys, text):
    params = contained / "params.yaml"
    params.write_text(text + "\n")
    for base in (BASE["robot"], BASE["eval"]):
        assert outcome([*base, "--params", str(params)], capsys) == "error"


def test_yaml_1_2_floats_in_params_are_numbers(contained, capsys):
    params = contained / "params.yaml"
    params.write_text("fast_linear: 5e-1\nsearch_acceleration: 1e-1\n")
    assert outcome([*BASE["robot"], "--params", str(params)], capsys) == "started"


@pytest.mark.parametrize("text", [
    "sensors: []\n", "{}\n", "sensors: [{name: s, pose: {x: 0, y: 0}, rate: 1e-310}]\n",
    "sensors: [{name: s, pose: {x: 0, y: 0}, field_of_view: 1e300}]\n",
    "limits: {linear: 1e8, angular: 2e8}\n", "radius: .nan\n", "[" * 20 + "]" * 20 + "\n",
    "[" * 100_000 + "\n"])
def test_bad_description_files_are_refused(contained, capsys, text):
    description = contained / "robot.yaml"
    description.write_text(text)
    for base in (BASE["robot"], BASE["eval"]):
        assert outcome([*base, "--description", str(description)], capsys) == "error"
    if "sensors: []" not in text and text != "{}\n":  # a server may serve a sonar-less robot
        assert outcome([*BASE["server"], "--description", str(description)], capsys) == \
            "error"


def test_a_server_refuses_a_description_faster_than_its_physics(contained, capsys):
    description = contained / "robot.yaml"
    description.write_text("sensors: [{name: s, pose: {x: 0, y: 0}, rate: 100}]\n")
    assert outcome([*BASE["server"], "--description", str(description)], capsys) == "error"
    assert outcome([*BASE["server"], "--description", str(description), "--physics-rate",
                    "100"], capsys) == "started"


@pytest.mark.system
@pytest.mark.parametrize("argv", [
    ["server", "--map", "maps/d.yaml", "--seed", "-1"],
    ["server", "--map", "maps/d.yaml", "--prefix", ""],
    ["server", "--map", "maps/d.yaml", "--prefix", "a$b"],
    ["server", "--map", "maps/d.yaml", "--prefix", "a/**"],
    ["server", "--map", "maps/d.yaml", "-l", "garbage"],
    ["server", "--map", "maps/d.yaml", "-l", "tcp/not-an-address"],
    ["server", "--map", "maps/d.yaml", "--physics-rate", "1e308"],
    ["robot", "--spawn-timeout", "nan"],
    ["robot", "--description", "tests/no-such-file.yaml"],
])
def test_in_a_real_process_a_bad_flag_is_one_line_and_exit_2(argv):
    done = run_wallsim(*argv, timeout=60)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert "Traceback" not in done.stderr
