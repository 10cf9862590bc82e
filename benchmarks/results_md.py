"""docs/results.md, generated: every run behind it, the commands, and the page from their JSON.

    .venv/bin/python benchmarks/results_md.py --run        # every run, then the page
    .venv/bin/python benchmarks/results_md.py --run NAME   # these runs only, then the page
    .venv/bin/python benchmarks/results_md.py              # the page from docs/results/*.json

``RUNS`` is the one list of what is measured: each run is one ``wallsim eval`` command that
writes docs/results/NAME.{json,png,txt}. benchmarks/results.sh calls ``--run``. The page's
figures are read from the JSON files only; the speed section is benchmarks/speed.py's (run
by hand: it measures this machine, not the controller).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "results.md"
LAYOUTS = OUT / "layouts"
EXTENDED = ["--params", "robot/params/wall_follower_extended.yaml",
            "--description", "common/descriptions/front_sonar.yaml"]
EXTENDED_DEFAULT_ROBOT = ["--params", "robot/params/wall_follower_extended.yaml"]
SMALL_D_STARTS = ["--x-range", "4.8", "5.4", "--y-range", "8.5", "11.5"]
LASER_ROBOT = "common/descriptions/laser_sectors.yaml"  # item 7: sonars read off a laser
NOISE = {  # --sensor-noise levels of item 7
    "low": "noise_std=0.02,noise_proportional=0.01,dropout_probability=0.02,"
           "outlier_probability=0.01",
    "medium": "noise_std=0.05,noise_proportional=0.03,dropout_probability=0.1,"
              "outlier_probability=0.03",
    "high": "noise_std=0.1,noise_proportional=0.05,dropout_probability=0.2,"
            "outlier_probability=0.05",
}
LAYOUT_SEEDS = {"dd": (101, 102), "d": (103,)}  # random obstacle layouts (lab/obstacles.py)


@dataclass(frozen=True)
class Run:
    name: str
    map: str
    args: tuple[str, ...] = ()
    episodes: int = 100
    plot: bool = True
    prepare: tuple[str, ...] = field(default=())  # a wallsim command run first

    def command(self, jobs: str = "2") -> list[str]:
        argv = ["wallsim", "eval", "--map", self.map, "--episodes", str(self.episodes),
                "--duration", "600", "--seed", "1", "--jobs", jobs, "--quiet", *self.args,
                "--json", f"docs/results/{self.name}.json"]
        if self.plot:
            argv += ["--plot", f"docs/results/{self.name}.png"]
        return argv

    def shown(self) -> str:
        text = " ".join(shlex.quote(a) for a in self.command()) + \
            f" > docs/results/{self.name}.txt"
        if self.prepare:
            text = " ".join(self.prepare) + "\n" + text
        return text


def _runs() -> list[Run]:
    runs = [Run(m, f"maps/{m}.yaml") for m in ("d", "dd", "d_image", "dd_image")]
    runs += [
        Run("d_small", "maps/d_small.yaml", tuple(SMALL_D_STARTS)),
        Run("dd_silent_left", "maps/dd.yaml", ("--fault", "left:silent@30")),
        Run("d_guarded", "maps/d.yaml",
            ("--params", "robot/params/wall_follower_guarded.yaml")),
        Run("dd_guarded", "maps/dd.yaml",
            ("--params", "robot/params/wall_follower_guarded.yaml")),
    ]
    # 1. obstacles
    for m in ("dd_obstacles", "dd_obstacles_image"):
        runs += [Run(f"{m}_paper", f"maps/{m}.yaml"),
                 Run(f"{m}_ext_default_robot", f"maps/{m}.yaml", tuple(EXTENDED_DEFAULT_ROBOT)),
                 Run(f"{m}_ext", f"maps/{m}.yaml", tuple(EXTENDED))]
    for base, seeds in LAYOUT_SEEDS.items():
        for seed in seeds:
            layout = f"docs/results/layouts/{base}_{seed}.yaml"
            prepare = ("wallsim", "map", "obstacles", f"maps/{base}.yaml", layout, "--count",
                       "6", "--seed", str(seed))
            runs += [Run(f"layout_{base}_{seed}_paper", layout, (), 30, False, prepare),
                     Run(f"layout_{base}_{seed}_ext", layout, tuple(EXTENDED), 30, True, prepare)]
    # 2. robots
    runs += [Run("dd_4robots_paper", "maps/dd.yaml", ("--robots", "4"), 50),
             Run("dd_4robots_ext", "maps/dd.yaml", ("--robots", "4", *EXTENDED), 50)]
    # 3. choosing the wall (the paper's figures come from d.json and dd.json)
    for m in ("dd", "d"):
        for follow in ("outer", "inner", "left", "right"):
            runs.append(Run(f"{m}_follow_{follow}", f"maps/{m}.yaml",
                            ("--follow", follow, *EXTENDED), plot=follow == "inner"))
    # 4. a failing sonar
    runs += [Run("dd_silent_left_ext", "maps/dd.yaml", ("--fault", "left:silent@30", *EXTENDED)),
             Run("dd_silent_left_ext_default_robot", "maps/dd.yaml",
                 ("--fault", "left:silent@30", *EXTENDED_DEFAULT_ROBOT), plot=False)]
    for kind, fault in (("stuck", "left:stuck@30"), ("noisy", "left:noisy@30:0.3"),
                        ("dropout", "left:dropout@30:0.5")):
        runs += [Run(f"dd_{kind}_left_paper", "maps/dd.yaml", ("--fault", fault), plot=False),
                 Run(f"dd_{kind}_left_ext", "maps/dd.yaml", ("--fault", fault, *EXTENDED),
                     plot=False)]
    # 5. the small inner D (the paper's figures are d_small.json)
    runs += [Run("d_small_ext", "maps/d_small.yaml", (*SMALL_D_STARTS, *EXTENDED)),
             Run("d_small_ext_inner", "maps/d_small.yaml",
                 (*SMALL_D_STARTS, "--follow", "inner", *EXTENDED))]
    # 6. open floor
    for m in ("open_d", "open_d_inner", "open_d_outer"):
        runs += [Run(f"{m}_paper", f"maps/{m}.yaml"), Run(f"{m}_ext", f"maps/{m}.yaml",
                                                          tuple(EXTENDED))]
    # 7. sensor noise
    for level, noise in NOISE.items():
        runs += [Run(f"dd_noise_{level}_paper", "maps/dd.yaml", ("--sensor-noise", noise),
                     plot=False),
                 Run(f"dd_noise_{level}_ext", "maps/dd.yaml",
                     ("--sensor-noise", noise, *EXTENDED), plot=False)]
    # 7. a laser: the paper's controller on a laser's two sectors instead of its sonars
    for m in ("d", "dd"):
        runs.append(Run(f"{m}_laser", f"maps/{m}.yaml", ("--description", LASER_ROBOT),
                        plot=False))
    return runs


RUNS = _runs()
BY_NAME = {run.name: run for run in RUNS}


def execute(runs: list[Run], jobs: str) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    LAYOUTS.mkdir(parents=True, exist_ok=True)
    wallsim = [sys.executable, "-m", "lab.cli"]
    for run in runs:
        if run.prepare:
            subprocess.run(wallsim + list(run.prepare[1:]), cwd=ROOT, check=True,
                           stdout=subprocess.DEVNULL)
        print(f"results: {run.name}", file=sys.stderr, flush=True)
        with open(OUT / f"{run.name}.txt", "w") as table:
            subprocess.run(wallsim + run.command(jobs)[1:], cwd=ROOT, check=True, stdout=table)


# --------------------------------------------------------------------------- the page
def load(name: str) -> dict | None:
    path = OUT / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def pct(value) -> str:
    return "-" if value is None else f"{100 * value:.0f} %"


def pct1(value) -> str:
    return "-" if value is None else f"{100 * value:.1f} %"


def num(value, spec: str = ".2f", unit: str = "") -> str:
    return "-" if value is None else f"{value:{spec}}{unit}"


def rate(report: dict | None, key: str) -> float | None:
    """The fraction of episodes (robot runs) whose ``key`` is true."""
    if not report:
        return None
    rows = report["episodes"]
    return sum(bool(r.get(key)) for r in rows) / len(rows) if rows else None


def walls(report: dict | None, labels: dict[str, str]) -> str:
    if not report:
        return "-"
    counts = report["summary"]["walls"]
    never = report["summary"]["episodes"] - sum(counts.values())
    text = ", ".join(f"{labels.get(w, w)} {n}" for w, n in
                     sorted(counts.items(), key=lambda kv: -kv[1]))
    return text + (f" ({never} never settled on one)" if never else "")


def row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table(head: list[str], rows: list[list]) -> str:
    return "\n".join([row(head), row(["---"] * len(head))] + [row(r) for r in rows])


def commands(*names: str) -> str:
    shown = [BY_NAME[n].shown() for n in names if n in BY_NAME]
    return "```sh\n" + "\n".join(shown) + "\n```"


def summary_cells(report: dict | None) -> list:
    if not report:
        return ["-"] * 5
    s = report["summary"]
    return [f"**{pct1(s['success_rate'])}**", s["collisions"], pct1(s["median_time_in_band"]),
            s["tracking_losses"], num(s.get("median_settled_at"), ".1f", " s")]


D_LABELS = {"arena": "arena", "wall0": "the D"}
DD_LABELS = {"wall0": "outer D", "wall1": "inner D"}
IMAGE_D = {"wall0": "arena", "wall1": "the D"}
IMAGE_DD = {"wall1": "outer D", "wall2": "inner D"}


def paper_section() -> list[str]:
    rows = []
    for name, title, labels in (
            ("d", "`d` (one D in an arena)", D_LABELS),
            ("dd", "`dd` (a ring between two Ds)", DD_LABELS),
            ("d_image", "`d_image` (d as a map_server image)", IMAGE_D),
            ("dd_image", "`dd_image` (dd as a map_server image)", IMAGE_DD)):
        r = load(name)
        if not r:
            continue
        s = r["summary"]
        rows.append([title, s["episodes"], f"**{pct(s['success_rate'])}**", s["collisions"],
                     pct1(s["median_time_in_band"]), pct(s["median_time_in_limits"]),
                     num(s["median_mean_abs_error"], ".2f", " m"), s["tracking_losses"],
                     num(s["median_laps"], ".1f"), num(s["median_distance_travelled"], ".0f",
                                                       " m"), walls(r, labels)])
    head = ["map", "episodes", "success", "collisions", "median in band", "median in limits",
            "median error", "losses (total)", "median laps", "median distance",
            "walls followed"]
    guarded = []
    for name, title in (("d_guarded", "`d`, guarded"), ("dd_guarded", "`dd`, guarded")):
        r = load(name)
        if r:
            s = r["summary"]
            guarded.append([title, s["episodes"], f"**{pct(s['success_rate'])}**",
                            s["collisions"], pct1(s["median_time_in_band"]),
                            s["tracking_losses"]])
    small, silent = load("d_small"), load("dd_silent_left")
    lines = [
        "## The paper's table", "",
        "The paper's controller (robot/params/wall_follower.yaml) on the shipped robot: 100 "
        "episodes of 600 simulated seconds per map, each from its own random start.", "",
        table(head, rows), "",
        commands("d", "dd", "d_image", "dd_image"), "",
        "Per-episode tables: [d](results/d.txt), [dd](results/dd.txt), "
        "[d_image](results/d_image.txt), [dd_image](results/dd_image.txt) (and the JSON "
        "beside them).", "",
        "![d: 100 trajectories](results/d.png) ![dd: 100 trajectories](results/dd.png)", "",
        "**What this says.** The paper's robot does follow the wall for ever, but \"without "
        "ever bumping\" does not quite hold: the collisions above have one cause, the paper's "
        "own design choice. Once a sonar is tracked the other one is ignored, and in a "
        "concave corner approached at a bad angle the robot drives into the wall that only "
        "the ignored sonar sees. The two map formats agree to within a collision or two.", "",
        "### The untracked sonar may veto a bump (`guard`)", "",
        "The first layer beyond the paper, and the only one in "
        "robot/params/wall_follower_guarded.yaml: if the untracked sonar reads closer than "
        "R/8, stop and turn away from it.", "",
        table(["map", "episodes", "success", "collisions", "median in band",
               "losses (total)"], guarded), "",
        commands("d_guarded", "dd_guarded"), "",
        "## The paper's limitations, reproduced", "",
        "### An inner D too small (`maps/d_small.yaml`)", "",
        "The ring of `dd`, but the inner D is 1 m tall (radius 0.5 m); the robots start "
        "beside it.", "",
        table(["map", "episodes", "success", "collisions", "losses (total)", "walls followed"],
              [["`d_small`", small["summary"]["episodes"],
                pct(small["summary"]["success_rate"]), small["summary"]["collisions"],
                f"**{small['summary']['tracking_losses']}**",
                walls(small, DD_LABELS)]] if small else []), "",
        commands("d_small"), "",
        "As the paper warns, the abrupt turns of a small inner D lose the robot: its sonar "
        "sweeps off the wall at each corner and the out-of-range swing (f) is too wide to "
        "come back to a 1 m wall. [Table](results/d_small.txt), "
        "![d_small](results/d_small.png)", "",
        "### A sonar that stops answering (`--fault left:silent@30`)", "",
        table(["map", "episodes", "success", "collisions", "losses (total)",
               "episodes with a loss"],
              [["`dd`, left sonar silent from 30 s", silent["summary"]["episodes"],
                pct(silent["summary"]["success_rate"]),
                f"**{silent['summary']['collisions']}**", silent["summary"]["tracking_losses"],
                sum(e["tracking_losses"] > 0 for e in silent["episodes"])]] if silent else []),
        "",
        commands("dd_silent_left"), "",
        "The paper predicts frequent tracking losses; what it does not say is the worse half: "
        "a robot blind on its left collides whenever its path brings a wall up on that side. "
        "[Table](results/dd_silent_left.txt), ![silent](results/dd_silent_left.png)", "",
    ]
    return lines


def beyond_head() -> list[str]:
    return [
        "## Beyond the paper (issue 10)", "",
        "The **extended controller** is robot/params/wall_follower_extended.yaml: the paper's "
        "behaviours and velocities with every layer beyond the paper switched on (robot/"
        "beyond.py; robot/README.md says what each does), each of which can be switched off "
        "on its own. Its robot is common/descriptions/front_sonar.yaml: the shipped robot "
        "plus a third sonar looking straight ahead, because the shipped robot's two sonars "
        "(45 degrees forward of each side, 30 degree cones) leave the 60 degrees ahead of it "
        "blind, and nothing that comes from there can be avoided (the obstacle table shows "
        "the extended controller on the shipped robot too). The **paper's controller** is "
        "the default, on the shipped robot. Both run on the same seeds, so on the same "
        "starts.", "",
        "Columns beyond the paper's: *on obstacle*, episodes whose followed wall is an "
        "obstacle (a failure: the paper's \"stuck at some obstacle\"); *settled*, the median "
        "time from which the robot stays within [R/8, 7R/8] of its wall (95 % of the rest "
        "of the episode, at least 60 s of it); *as asked*, episodes whose followed wall is "
        "the kind (`outer`: it encloses the robot; `inner`: the robot goes round it) or on "
        "the side asked for with `--follow`.", "",
    ]


def pair_rows(pairs) -> list[list]:
    rows = []
    for title, names in pairs:
        for who, name in names:
            r = load(name)
            if r:
                rows.append([title, who, r["summary"]["episodes"], *summary_cells(r),
                             r["summary"].get("on_obstacle", 0)])
    return rows


PAIR_HEAD = ["scenario", "controller", "episodes", "success", "collisions", "median in band",
             "losses", "settled", "on obstacle"]


def obstacles_section() -> list[str]:
    pairs = [
        ("`dd_obstacles`", [("paper", "dd_obstacles_paper"),
                            ("extended, shipped robot", "dd_obstacles_ext_default_robot"),
                            ("**extended**", "dd_obstacles_ext")]),
        ("`dd_obstacles_image`", [("paper", "dd_obstacles_image_paper"),
                                  ("extended, shipped robot",
                                   "dd_obstacles_image_ext_default_robot"),
                                  ("**extended**", "dd_obstacles_image_ext")]),
    ]
    for base, seeds in LAYOUT_SEEDS.items():
        for seed in seeds:
            pairs.append((f"random layout `{base}` seed {seed}",
                          [("paper", f"layout_{base}_{seed}_paper"),
                           ("**extended**", f"layout_{base}_{seed}_ext")]))
    names = [n for _, group in pairs for _, n in group]
    return [
        "### 1. Obstacles", "",
        "maps/dd_obstacles.yaml is `dd` with four boxes (0.6 m) and two pillars (0.6 m "
        "across), each centred 1 m from a wall, on the wall-following paths; "
        "maps/dd_obstacles_image.yaml is it drawn by `wallsim map render`. Obstacles are "
        "walls named `obstacle_*`. The random layouts were drawn by `wallsim map obstacles` "
        "(6 obstacles, 1 m from the walls, on the robots' side) and never used for tuning "
        "(30 episodes each; tests/test_obstacles.py draws more).", "",
        table(PAIR_HEAD, pair_rows(pairs)), "",
        commands(*names), "",
        "The paper's robot drives into the obstacles it cannot see ahead, or ends up beside "
        "one for good. The `avoid` layer turns away from the followed wall's side while the "
        "front sonar sees something within 1 m, keeping its turn until the way is clear; "
        "the paper's layers then follow the obstacle's side and, past it, come back to the "
        "wall. Without the front sonar it stops the bumps but not the stalls.", "",
        "![dd_obstacles, paper](results/dd_obstacles_paper.png) "
        "![dd_obstacles, extended](results/dd_obstacles_ext.png)", "",
    ]


def robots_section() -> list[str]:
    rows = pair_rows([("`dd`, 4 robots an episode",
                       [("paper", "dd_4robots_paper"), ("**extended**", "dd_4robots_ext")])])
    return [
        "### 2. Robots that see and block each other", "",
        "`wallsim eval --robots 4`: four robots in each episode's world, each from its own "
        "start (robot k from the episode's seed plus k times 1000003, drawn again while it "
        "would overlap another); each robot is a row of the tables and the summary counts "
        "every robot (50 episodes, 200 robot runs).", "",
        table(PAIR_HEAD, rows), "",
        commands("dd_4robots_paper", "dd_4robots_ext"), "",
        "The robots see and block each other (the engine's default; `wallsim server "
        "--ghost-robots` turns it off, as in STDR): another robot's body is hit by sonar "
        "rays, and touching it is a collision for both, reported on `.../collision` with "
        "`hit` the other robot's id. The collisions above count both kinds. The extended "
        "controller meets the other robots with `avoid` for what the front sonar sees ahead, "
        "`give_way` (stop for something close on the right that moves: priority to the "
        "right) for a robot coming from the side, and two layers made for the encounters "
        "that bumped once robots blocked each other (before them: 58.0 % of robots "
        "successful, 142 collisions, every one robot against robot). Head-on on one wall, "
        "one robot has the wall on its left and the other on its right, and `avoid` turned "
        "both away from the wall, towards the middle, still in each other's way; then each "
        "tracked the other as its wall, turned away from it on the spot when too close, "
        "lost it and swung back into it with `corner`, again and again. `meet` tells a "
        "robot coming from a wall by the front range alone (it falls faster than the "
        "robot's own speed while it drives straight) and keeps right: the one with the wall "
        "on its right waits by it, `yield_for` s at most, while the other turns out and "
        "passes. `corner_clear` makes the corner swing go straight on for a second when "
        "the wall was lost from too close, so that it does not swing back into a body "
        "beside it, out of the sonars' view. Those alone left no bump in these 50 episodes "
        "but only 69.5 % of the robots successful: after an encounter about 30 % of them "
        "followed the other wall of the ring for part of the episode (pushed off a corner "
        "of the inner D, or out into the corridor while passing; turned round on the spot, "
        "so that the tracked sonar took the other wall; or following the other robot "
        "itself). `hold_wall` keeps to the kind of the first wall: once it is classified "
        "(`classify_turn`), the robot tells the kind of the wall it follows at any time "
        "from the way it goes round the middle of its own path (dead reckoning), and "
        "after `hold_judge` (1 m) along the other kind it leaves it and crosses back, as "
        "`--follow outer|inner` does; a tracked reading lost within `corner_clear` of "
        "being too close (something small beside it: another robot) sends it back to its "
        "wall at once: 0 collisions and 96.5 % of the robots successful. The margin is "
        "thin: `hold_judge` 0.5 m gave the same, 2 m left 4 collisions and 93 % (without "
        "the lost-from-too-close rule, 1 m gave 93.5 % and 0, 0.5 m 93 % and 16 "
        "collisions). One of the 7 robot runs that failed then (episode 34, robot0) found "
        "no wall at all: its side sonar read too close at the start, and `avoid` turned it "
        "on the spot, searching, for the whole episode (it moved 1 m). `look_round` (made "
        "for item 5) tracks a wall too close at the start at once, and that robot follows "
        "its wall. **Both met:** 0 collisions and 97.0 % of the robots successful; the 6 "
        "robot runs that fail spend 87 to 95 % of the time within the limits (one to four "
        "tracking losses each).", "",    ]


def follow_section() -> list[str]:
    rows = []
    for m, title in (("dd", "`dd`"), ("d", "`d`")):
        paper = load(m)
        for follow in ("outer", "inner", "left", "right"):
            r = load(f"{m}_follow_{follow}")
            key = "wall_kind" if follow in ("outer", "inner") else "wall_side"
            chance = None
            if paper:
                got = [e.get(key) for e in paper["episodes"]]
                chance = sum(g == follow for g in got) / len(got) if None not in got else None
            if r:
                s = r["summary"]
                rows.append([title, f"`{follow}`", pct(chance), f"**{pct(s['as_asked_rate'])}**",
                             num(s["median_settled_at"], ".1f", " s"), s["never_settled"],
                             pct(s["success_rate"]), s["collisions"]])
    return [
        "### 3. Choosing the wall (`--follow`)", "",
        "`--follow outer|inner|left|right` (on `wallsim robot` and `wallsim eval`; `any`, "
        "the paper's first wall met, by default). *paper*: how often the paper's robot "
        "happens to follow that kind of wall (its own runs above, which have no choice); "
        "*extended*: episodes that follow the wall asked for, and the median time to settle "
        "on it. Success still counts the whole episode, so the time spent on the wrong wall "
        "first costs it its 95 % within the limits.", "",
        table(["map", "asked for", "paper", "extended: as asked", "extended: settled",
               "never settled", "extended: success", "collisions"], rows), "",
        commands(*(f"{m}_follow_{f}" for m in ("dd", "d")
                   for f in ("outer", "inner", "left", "right"))), "",
        "left/right: only that side's sonar may be tracked, and a wall seen on the other "
        "side is brought round by turning on the spot. outer/inner: the controller adds up "
        "its commanded turning while it follows (deterministic, the same in process and "
        "over Zenoh); round a wall the robot turns towards it, inside one away. Past 2.5 rad "
        "the wall is judged; a wrong one is left, an inner one straight away from it, an "
        "outer one after most of a loop, towards the middle of the path run along it (dead "
        "reckoning), where the inner wall is.", "",
        "![dd, follow inner](results/dd_follow_inner.png)", "",
    ]


def faults_section() -> list[str]:
    pairs = [("`left:silent@30`", [("paper", "dd_silent_left"),
                                   ("extended, shipped robot",
                                    "dd_silent_left_ext_default_robot"),
                                   ("**extended**", "dd_silent_left_ext")])]
    for kind, fault in (("stuck", "left:stuck@30"), ("noisy", "left:noisy@30:0.3"),
                        ("dropout", "left:dropout@30:0.5")):
        pairs.append((f"`{fault}`", [("paper", f"dd_{kind}_left_paper"),
                                     ("**extended**", f"dd_{kind}_left_ext")]))
    names = [n for _, group in pairs for _, n in group if n != "dd_silent_left"]
    return [
        "### 4. A failing sonar", "",
        "Faults in `--fault ROBOT:SENSOR:KIND@T[:ARG]` and on the `P/robots/<id>/faults` "
        "queryable (docs/protocol.md): `silent`, `stuck` (repeats the value read at T), "
        "`noisy@T:STD`, `dropout@T:P` (each reading lost with probability P), all seeded. "
        "On `dd`, from 30 s:", "",
        table(PAIR_HEAD, pair_rows(pairs)), "",
        commands(*names), "",
        "`check_sensors` (robot/senses.py) calls a sonar dead when it has not answered for "
        "1 s, or when it repeats one value, bit for bit, while the robot turns half a "
        "radian; the `failover` layer then tracks a healthy side sonar that has a wall, or "
        "turns round on the spot towards the dead side until it has one, and follows the "
        "same wall the other way.", "",
        "![silent left, extended](results/dd_silent_left_ext.png)", "",
    ]


def small_d_section() -> list[str]:
    rows = []
    for who, name in (("paper", "d_small"), ("**extended**", "d_small_ext"),
                      ("**extended**, `--follow inner`", "d_small_ext_inner")):
        r = load(name)
        if r:
            s = r["summary"]
            inner = sum(e["wall"] == "wall1" for e in r["episodes"])
            rows.append([who, s["episodes"], f"**{inner}**", pct(s["success_rate"]),
                         s["collisions"], s["tracking_losses"], pct1(s["median_time_in_band"]),
                         pct1(s["median_time_in_limits"]), walls(r, DD_LABELS)])
    return [
        "### 5. The small inner D", "",
        "`maps/d_small.yaml` from the starts beside the 1 m inner D "
        f"(`{' '.join(SMALL_D_STARTS)}`). *on the inner D*: episodes whose followed wall is "
        "the 1 m D.", "",
        table(["controller", "episodes", "on the inner D", "success", "collisions", "losses",
               "median in band", "median in limits", "walls followed"], rows), "",
        commands("d_small_ext", "d_small_ext_inner"), "",
        "The `corner` layer: out of range while the wall was within 7R/8 in the last 12 s, "
        "swing on a 0.8 m circle instead of (f)'s 1.3 m one, tight enough for a sonar turned "
        "45 degrees forward to come back to a 1 m wall. The robot then holds the small D "
        "within the limits but close (a 30 degree cone 45 degrees forward only sees a 1 m "
        "wall from nearer than the band), so the band column is low. With `any`, the "
        "robot keeps to the kind of its first wall (`hold_wall`), and before `look_round` "
        "only 47 of the 100 ended on the inner D: the other 53 all started facing away "
        "from it, their first return the outer D at the edge of range (2.75 to 3 m, beyond "
        "maxLimit) while the inner D, 0.4 to 1.7 m away, lay behind the robot or in the "
        "blind sector ahead, and the outer D was held. `look_round` turns the robot round "
        "once on the spot at the start when no wall is within maxLimit, and takes the "
        "first wall that comes within it (one too close at once: `avoid` would turn the "
        "robot off it first, and a 1 m wall slips out of the cone): the inner D in every "
        "episode. `--follow inner` reached it before by leaving the outer D (47 % "
        "successful over the whole episode, 63 losses, settled after a median 69 s); it "
        "no longer has to.", "",
        "![d_small, extended](results/d_small_ext.png)", "",
    ]


def open_section() -> list[str]:
    pairs = []
    for m, title in (("open_d", "`open_d`: a D in a 20 x 20 m arena"),
                     ("open_d_inner", "`open_d_inner`: the D alone in 40 x 40 m"),
                     ("open_d_outer", "`open_d_outer`: inside one big D")):
        pairs.append((title, [("paper", f"{m}_paper"), ("**extended**", f"{m}_ext")]))
    return [
        "### 6. Open floor", "",
        "Maps with 5-10 m of free floor, starts anywhere on it: maps/open_d.yaml (the D of "
        "`d` with 7-9 m of floor round it), open_d_inner.yaml (the D alone in a 40 m arena, "
        "starts 0-14 m from it), open_d_outer.yaml (one big D with nothing inside). "
        "*settled*: the median time to settle on a wall.", "",
        table(PAIR_HEAD, pair_rows(pairs)), "",
        commands(*(f"{m}_{w}" for m in ("open_d", "open_d_inner", "open_d_outer")
                   for w in ("paper", "ext"))), "",
        "The paper's robot meets a wall at sonar range, stops and turns towards it (e), which "
        "swings its side sonar off the wall, circles (f), gives the wall up after 12 s and "
        "drives off. The `approach` layer drives on instead, fast and turning gently "
        "towards the wall as (d) does (straight on if it is lost at range), while the wall "
        "has not been near lately.", "",
        "![open_d, paper](results/open_d_paper.png) ![open_d, extended](results/open_d_ext.png)",
        "",
    ]


def noise_section() -> list[str]:
    pairs = [(f"{level}: `{noise}`", [("paper", f"dd_noise_{level}_paper"),
                                      ("**extended**", f"dd_noise_{level}_ext")])
             for level, noise in NOISE.items()]
    return [
        "### 7. Sensor noise", "",
        "Range noise in the robot description (`SensorDescription`, docs/protocol.md): "
        "Gaussian, constant (`noise_std`) plus proportional to the range "
        "(`noise_proportional`); lost echoes (`dropout_probability`: +inf) and spurious ones "
        "(`outlier_probability`: anywhere in range); all seeded. `wallsim eval "
        "--sensor-noise` sets them on every sensor. On `dd`, three levels:", "",
        table(PAIR_HEAD, pair_rows(pairs)), "",
        commands(*(f"dd_noise_{level}_{w}" for level in NOISE for w in ("paper", "ext"))), "",
        "The extended controller's `filter` takes the median of each sonar's last three "
        "readings (one lost echo or outlier is gone; a tenth of a second of lag).", "",
        "**A laser.** A robot may carry laser scanners (`LaserDescription`: STDR's laser, "
        "published as a `LaserScan` on `P/robots/<id>/scan/<name>`, and as "
        "`sensor_msgs/LaserScan` on the ROS 2 face; drawn by the viewer; docs/protocol.md). "
        "The controller reads a laser through the same percept as the sonars: a laser's "
        "`sectors` are read as sonars (robot/laser_sectors.py), in process and over Zenoh. "
        f"`{LASER_ROBOT}` is the shipped robot with a 181-ray, 180-degree laser on the front "
        "of its body in place of its sonars, whose two sectors look where the sonars look "
        "(45 degrees either side, 30-degree cones); the paper's controller, unchanged, beside "
        "the sonar robot's runs:", "",
        table(PAIR_HEAD, pair_rows([("`d`", [("paper, sonars", "d"),
                                             ("paper, laser sectors", "d_laser")]),
                                    ("`dd`", [("paper, sonars", "dd"),
                                              ("paper, laser sectors", "dd_laser")])])), "",
        commands("d_laser", "dd_laser"), "",
        "The sectors look from the front of the body (0.2 m ahead of the centre), the sonars "
        "from the rim at 45 degrees, and a sector's rays are 1 degree apart where a sonar "
        "casts 32 over its cone: the two robots see nearly, not exactly, the same. Mounted at "
        "the body's centre instead, the laser robot held the d map's wall in 37 % of 30 "
        "episodes (100 % from the front).", "",
    ]


def _goal(met: bool | None) -> str:
    return "-" if met is None else ("**met**" if met else "**not met**")


def _summary(name: str) -> dict | None:
    report = load(name)
    return report["summary"] if report else None


def _success_and_bumps(names, success: float, bumps: int):
    """(figure, met) for: every run at ``success`` or better, ``bumps`` collisions at most."""
    found = [(n, _summary(n)) for n in names]
    if any(s is None for _, s in found):
        return "not run", None
    figure = "; ".join(f"{n}: {pct1(s['success_rate'])}, {s['collisions']} collisions"
                       for n, s in found)
    met = all(s["success_rate"] >= success and s["collisions"] <= bumps for _, s in found)
    return figure, met


def _on_inner(name: str):
    """Episodes of d_small: in all, on its 1 m inner D (wall1), of them settled on it (within
    the limits for the rest of the episode, 95 %), and of them successful."""
    report = load(name)
    if not report:
        return None
    rows = report["episodes"]
    on = [e for e in rows if e["wall"] == "wall1"]
    settled = [e for e in on if e.get("settled_at") is not None]
    times = sorted(e["settled_at"] for e in settled)
    median = (times[(len(times) - 1) // 2] + times[len(times) // 2]) / 2 if times else None
    return len(rows), len(on), len(settled), sum(bool(e["success"]) for e in on), median


def goals_section() -> list[str]:
    """Issue 10's goals, each with its figure, judged from the JSON."""
    rows = []
    figure, met = _success_and_bumps(["dd_obstacles_ext", "dd_obstacles_image_ext"], 0.95, 0)
    rows.append(["1", "obstacle maps, extended: >= 95 % success, 0 collisions (100 "
                 "episodes each)", figure, _goal(met)])
    layouts = [f"layout_{b}_{seed}_ext" for b, seeds in LAYOUT_SEEDS.items() for seed in seeds]
    figure, met = _success_and_bumps(layouts, 0.95, 0)
    rows.append(["1", "obstacle layouts never tuned on, extended: the same (30 episodes "
                 "each)", figure, _goal(met)])
    s = _summary("dd_4robots_ext")
    rows.append(["2", "4 robots in `dd`, extended: 0 collisions, >= 95 % of robots "
                 "successful (50 episodes)",
                 f"{pct1(s['success_rate'])} of {s['episodes']} robot runs, "
                 f"{s['collisions']} collisions" if s else "not run",
                 _goal(s["collisions"] == 0 and s["success_rate"] >= 0.95) if s else "-"])
    asked = [(f"{m}_follow_{f}", _summary(f"{m}_follow_{f}")) for m in ("dd", "d")
             for f in ("outer", "inner", "left", "right")]
    if all(s is not None for _, s in asked):
        figure = "; ".join(f"{n.replace('_follow_', ' ')}: {pct(s['as_asked_rate'])} "
                           f"(settled {num(s['median_settled_at'], '.0f', ' s')})"
                           for n, s in asked)
        met = all(s["as_asked_rate"] >= 0.95 for _, s in asked)
    else:
        figure, met = "not run", None
    rows.append(["3", "`--follow` on `dd` and `d`: >= 95 % follow the wall asked for, "
                 "median time to it reported", figure, _goal(met)])
    figure, met = _success_and_bumps(["dd_silent_left_ext"], 0.95, 1)
    rows.append(["4", "`--fault left:silent@30` on `dd`, extended: >= 95 % success, at "
                 "most 1 collision (paper: 56 %, 78)", figure, _goal(met)])
    for name, how in (("d_small_ext", "extended"),
                      ("d_small_ext_inner", "extended, `--follow inner`")):
        counted = _on_inner(name)
        if counted:
            total, on, settled, ok, median = counted
            rows.append(["5", f"small inner D, {how}: follows the 1 m inner D in >= 90 % "
                         "of 100 episodes (paper: 70 %, 182 losses, 97 on the outer D)",
                         f"{on} of {total} on the inner D, {settled} settled on it (median "
                         f"{num(median, '.0f', ' s')}), {ok} successful over the whole "
                         "episode (the time spent leaving the outer D counts against it)",
                         _goal(settled >= 0.9 * total)])
    for m in ("open_d", "open_d_inner", "open_d_outer"):
        s = _summary(f"{m}_ext")
        rows.append(["6", f"open floor `{m}`, extended: >= 95 % success, time to settle "
                     "reported",
                     f"{pct1(s['success_rate'])}, settled {num(s['median_settled_at'], '.0f', ' s')}"
                     if s else "not run", _goal(s["success_rate"] >= 0.95) if s else "-"])
    noise = [(level, _summary(f"dd_noise_{level}_paper"), _summary(f"dd_noise_{level}_ext"))
             for level in NOISE]
    rows.append(["7", "range noise: both controllers at three levels",
                 "; ".join(f"{level}: paper {pct(a['success_rate'])}, extended "
                           f"{pct(b['success_rate'])}" for level, a, b in noise if a and b)
                 or "not run", "**met** (reported)" if all(a and b for _, a, b in noise)
                 else "-"])
    lasers = [(m, _summary(f"{m}_laser")) for m in ("d", "dd")]
    rows.append(["7", "a laser scanner (LaserScan on `P/robots/<id>/scan/<name>`, drawn by "
                 "the viewer), usable by the controller through the sonars' percept",
                 "; ".join(f"{m}, paper's controller on a laser's sectors: "
                           f"{pct(r['success_rate'])}, {r['collisions']} collisions"
                           for m, r in lasers if r) or "not run",
                 "**met** (built, reported)" if all(r for _, r in lasers) else "-"])
    rows.append(["done when", "the viewer shows obstacles, robot-robot collisions, the laser "
                 "and faulty sensors", "obstacles (walls), collisions (a ring, magenta for a "
                 "robot), lasers and faulty sensors (the cone outlined dashed, the fault named; "
                 "from `P/server/status`'s `faults`) are drawn (docs/viewer.md)",
                 "**met**"])
    return [
        "### The issue's goals", "",
        "Each goal of issue 10 with the figure measured for it (the tables below have the "
        "rest), judged by this page's script from the JSON. Item 2, four robots in the "
        "`dd` ring, is met with `meet` and `corner_clear` (no bumps) and `hold_wall` "
        "(back to the robot's own wall after an encounter, section 2), with little "
        "margin. Item 5, the small inner D with `follow: any`, is met with `look_round` "
        "(section 5): the robot looks round at the start instead of taking the outer D at "
        "the edge of range.", "",
        table(["item", "goal", "measured", ""], rows), "",
    ]


def overview() -> list[str]:
    """One bar chart: the success of both controllers, scenario by scenario."""
    scenarios = [("dd_obstacles", "dd_obstacles_paper", "dd_obstacles_ext"),
                 ("dd_obstacles_image", "dd_obstacles_image_paper", "dd_obstacles_image_ext"),
                 ("silent left", "dd_silent_left", "dd_silent_left_ext"),
                 ("stuck left", "dd_stuck_left_paper", "dd_stuck_left_ext"),
                 ("d_small", "d_small", "d_small_ext"),
                 ("open_d", "open_d_paper", "open_d_ext"),
                 ("open_d_inner", "open_d_inner_paper", "open_d_inner_ext"),
                 ("open_d_outer", "open_d_outer_paper", "open_d_outer_ext"),
                 ("noise high", "dd_noise_high_paper", "dd_noise_high_ext")]
    data = [(label, load(a), load(b)) for label, a, b in scenarios]
    data = [(label, a["summary"]["success_rate"], b["summary"]["success_rate"])
            for label, a, b in data if a and b]
    if not data:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6))
    xs = range(len(data))
    ax.bar([x - 0.2 for x in xs], [100 * p for _, p, _ in data], 0.4, label="paper")
    ax.bar([x + 0.2 for x in xs], [100 * e for _, _, e in data], 0.4, label="extended")
    ax.set_xticks(list(xs), [label for label, _, _ in data], rotation=25, ha="right")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(OUT / "beyond.png", dpi=100)
    plt.close(fig)
    return ["![success, paper and extended, scenario by scenario](results/beyond.png)", ""]


SPEED = """## Speed

The engine's and the loop's speed are measured by `wallsim bench` and reported in
docs/performance.md (and benchmarks/README.md for `wallsim eval`'s own speed). The layers
beyond the paper are left out of the paper's defaults (robot/controller.py builds the
paper's stack when their parameters are off), and the fault and range-noise hook of the
engine (server/faults.py) is skipped when no fault beyond a command-line `silent` and no
range noise beyond `noise_std` is set, so the paper's runs cost what they did.
"""

MEASURED = """## What is measured

Every figure is `wallsim eval`: 100 episodes of 600 simulated seconds unless a table says
otherwise, each from its own random start (a random place in the map's start region and a
random heading, drawn from the episode's seed), judged from the true pose and the map's
geometry. The runs are in-process (`--transport inproc`), which gives the same trajectories,
bit for bit, as a lockstep server with real robot processes (`tests/test_eval.py` checks it).
Distances are from the robot's centre to the wall it follows (the one nearest to it most of
the time after it found a wall), with R = 3 m, the sonar's range:

| column | meaning |
|---|---|
| success | found a wall, **no collision**, within [R/8, 7R/8] = [0.375, 2.625] m of its wall at least 95 % of the time after finding it, and that wall is not an obstacle |
| collisions | bumps (a blocked move after a free one) |
| in band | fraction of time after finding the wall within [R/4, R/2] = [0.75, 1.5] m |
| in limits | the same within [R/8, 7R/8] |
| error | mean distance from the middle of the band, 1.125 m |
| losses | the controller gave the wall up and searched again |
| laps | net turns about the followed wall |

The paper's controller is the shipped default: radius 0.2 m, two STDR standard sonars turned
45 degrees forward of each side, the behaviours of robot/params/wall_follower.yaml.
"""


def page() -> str:
    lines = [
        "# The paper's claims, measured, and beyond the paper", "",
        "The paper's result is one sentence: *\"the robot always was capable of following "
        "the wall forever, without ever bumping into it\"*. Here it is as numbers, with its "
        "limitations, and the controller that goes beyond them (issue 10).", "",
        "This page is generated: every table and plot comes from docs/results/*.json, "
        "written by the commands shown under each table. To regenerate all of it (about an "
        "hour on this 2-core machine):", "",
        "```sh", "bash benchmarks/results.sh            # runs everything, then writes this "
        "page", ".venv/bin/python benchmarks/results_md.py   # the page only, from the JSON",
        "```", "",
        MEASURED,
    ]
    lines += paper_section()
    lines += beyond_head()
    lines += goals_section()
    lines += overview()
    for section in (obstacles_section, robots_section, follow_section, faults_section,
                    small_d_section, open_section, noise_section):
        lines += section()
    lines.append(SPEED)
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", nargs="*", metavar="NAME",
                        help="run these (no name: every run) before writing the page")
    parser.add_argument("--list", action="store_true", help="print the runs' commands")
    args = parser.parse_args()
    if args.list:
        for run in RUNS:
            print(run.shown())
        return 0
    if args.run is not None:
        unknown = [n for n in args.run if n not in BY_NAME]
        if unknown:
            print(f"error: unknown runs {unknown}", file=sys.stderr)
            return 2
        execute([BY_NAME[n] for n in args.run] if args.run else RUNS,
                os.environ.get("JOBS", "2"))
    PAGE.write_text(page())
    print(f"wrote {PAGE.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
