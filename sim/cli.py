"""`mpc-wall`: the offline simulator's command line.

    mpc-wall compare [--quick] [--out DIR] [--jobs N] [--scenarios A,B] [--controllers pd,mpc] [--force]
                                                           MPC vs PD report (DIR/report.md, results.json, plots/)
    mpc-wall compare (--map MAP.yaml | --world FILE) [WORLD OPTIONS] [--out DIR]
                                                           both controllers on one's own world (default DIR:
                                                           report/world_<name>)
    mpc-wall sim (--scenario NAME | --map MAP.yaml | --world FILE) [WORLD OPTIONS] --controller pd|mpc
                 [--plot FILE.png] [--record FILE.mcap] [--no-finish]
    mpc-wall faults [--quick] [--out DIR] [--jobs N]       fault-injection campaign (DIR/faults.md, faults.json)
    mpc-wall stop-test                                     safety-stop margins at 0.5 .. 4 m/s
    mpc-wall generalise [--worlds N] [--seed S] [--plant kinematic|single_track|both] [--controllers mpc,pd]
                        [--realtime] [--no-speed] [--jobs J] [--out DIR] [--quick]
                                                           generated worlds, random starts (DIR/generalise.md)
    mpc-wall bench-sim [--time S]                          simulated seconds per wall second
    mpc-wall list                                          scenario names

WORLD OPTIONS: --start x,y,yaw  --end x,y[,radius]  --time-limit S  --side left|right  --velocity V
    --desired-distance D  --vehicle mit_racecar|f1tenth  --plant kinematic|single_track  --lidar PRESET  --realtime
(with a built-in --scenario: all but --side, which its world is built for; a grid cell's name fixes its d and v).

Every argument is checked before any work: a bad value, a missing or malformed map / world file, a start pose
whose footprint touches a wall, an output that cannot be written, gives one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from mpc_wall.config import CONTROLLERS

#: time limit of a run on one's own map or world file without --time-limit [s]
OWN_WORLD_TIME_LIMIT = 60.0
#: the plot files `compare` writes into DIR/plots (removed from a report replaced with --force)
_PLOT_GLOBS = ("path_*.png", "error_*.png", "grid_*.png")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and comma lists of negative numbers as values (--start -1,2,0)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if hasattr(self, "_negative_number_matcher"):  # argparse's test whether "-..." is a value, not an option
            self._negative_number_matcher = re.compile(r"^-\d+$|^-\d*\.\d+$|^-\.?\d[\d.eE+-]*(,[-+\d.eE]*)*$")

    def error(self, message: str):  # noqa: D102 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# -- argument types (argparse turns ArgumentTypeError into the one-line error) ----------------------------------
def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def _positive(text: str) -> float:
    v = _number(text)
    if v <= 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return v


def _numbers(text: str, sizes: tuple[int, ...], shape: str) -> tuple[float, ...]:
    parts = text.split(",")
    if len(parts) not in sizes:
        raise argparse.ArgumentTypeError(f"expected {shape}, got {text!r}")
    try:
        return tuple(_number(p.strip()) for p in parts)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected {shape} (finite numbers), got {text!r}") from None


def _pose(text: str) -> tuple[float, float, float]:
    return _numbers(text, (3,), "x,y,yaw (rear-axle pose [m, m, rad])")  # type: ignore[return-value]


def _end(text: str) -> tuple[float, float, float]:
    from mpc_wall.sim.world_file import DEFAULT_END_RADIUS

    v = _numbers(text, (2, 3), "x,y or x,y,radius (end area [m])")
    if len(v) == 2:
        v = (*v, DEFAULT_END_RADIUS)
    if v[2] <= 0.0:
        raise argparse.ArgumentTypeError(f"the end area's radius must be > 0 [m], got {text!r}")
    return v  # type: ignore[return-value]


def _controllers(text: str) -> tuple[str, ...]:
    from mpc_wall.config import CONTROLLERS

    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    bad = [n for n in names if n not in CONTROLLERS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"unknown controller(s) {', '.join(bad) or repr(text)}; choose from "
                                         f"{', '.join(CONTROLLERS)}")
    return names


def _speeds(text: str) -> tuple[float, ...]:
    try:
        return tuple(_positive(p.strip()) for p in text.split(","))
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected comma-separated speeds > 0 [m/s], got {text!r}") from None


def _lidar(text: str) -> str:
    from mpc_wall.sim.lidar import LIDAR_PRESETS

    if text not in LIDAR_PRESETS:
        raise argparse.ArgumentTypeError(f"unknown LiDAR preset {text!r}; choose from {', '.join(LIDAR_PRESETS)}")
    return text


def _scenario_list(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated scenario names, got {text!r}")
    for n in names:
        _scenario_name(n)
    return names


def _scenario_name(text: str) -> str:
    from mpc_wall.sim.scenarios import SUITE, make_scenario

    if text in SUITE:
        return text
    try:
        if text.startswith("grid_d"):
            make_scenario(text)  # a grid cell: cheap to build, and its name must parse
            return text
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"unknown scenario {text!r}; choose one of {', '.join(SUITE)} or "
                                     f"grid_d<d>_v<v> (mpc-wall list)")


# -- checks of outputs ----------------------------------------------------------------------------------------
def _check_plot(path: str) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise ValueError(f"--plot must name a .png file, got {path!r}")
    if p.is_dir():
        raise ValueError(f"--plot {path} is a directory")
    if not p.parent.is_dir():
        raise ValueError(f"--plot {path}: the directory {p.parent} does not exist")
    if not os.access(p.parent, os.W_OK):
        raise ValueError(f"--plot {path}: cannot write to {p.parent}")
    return p


def _check_out(out: Path, planned: set[tuple[str, str]], force: bool) -> None:
    """Refuse (ValueError) an --out that is not a writable directory, or one holding a report of another plan
    (other scenarios or controllers) unless force; with force, that report's plots are removed."""
    from mpc_wall.sim.report import report_plan

    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot create the directory ({exc.strerror or exc})") from None
    if not os.access(out, os.W_OK):
        raise ValueError(f"--out {out}: cannot write to it")
    try:
        held = report_plan(out)
    except ValueError as exc:
        if not force:
            raise ValueError(f"--out {out}: {exc}; pass --force to replace it") from None
        held = set()
    if held is None or held == planned:
        return
    if not force:
        old = sorted({s for s, _ in held})
        old_c = sorted({c for _, c in held})
        raise ValueError(f"{out} holds a report of another plan ({len(held)} runs: {len(old)} scenarios x "
                         f"{', '.join(old_c)}); this one is {len(planned)} runs: write it elsewhere with --out DIR "
                         f"or pass --force to replace it")
    for pattern in _PLOT_GLOBS:
        for f in (out / "plots").glob(pattern):
            f.unlink()


# -- one world: a built-in scenario or one's own map / world file, with the world options ------------------------
_WORLD_OPTIONS = ("start", "end", "time_limit", "side", "velocity", "desired_distance", "vehicle", "plant", "lidar",
                  "realtime")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _builtin(args: argparse.Namespace):
    from dataclasses import replace

    from mpc_wall.sim.scenarios import SUITE, make_scenario

    if args.side is not None:
        raise ValueError("--side applies to --map/--world: a built-in scenario's world is built for its side")
    kw = {k: getattr(args, k) for k in ("velocity", "desired_distance") if getattr(args, k) is not None}
    if args.scenario in SUITE:
        scenario = make_scenario(args.scenario, **kw)
    elif kw:
        raise ValueError(f"{', '.join(_flag(k) for k in kw)}: a grid cell's name sets its distance and speed "
                         f"(choose grid_d<d>_v<v>)")
    else:
        scenario = make_scenario(args.scenario)
    changes: dict = {}
    if args.start is not None:
        changes["start"] = args.start
    if args.end is not None:  # the end area replaces the finish gate and its minimum travel
        changes.update(finish=None, finish_area=args.end, min_travel=0.0)
    if args.time_limit is not None:
        changes["max_time"] = args.time_limit
    return replace(scenario, **changes) if changes else scenario


def _own_world(args: argparse.Namespace):
    from mpc_wall.sim.scenarios import Scenario
    from mpc_wall.sim.world import Scene

    if args.map:
        from mpc_wall.sim.occupancy import load_map

        grid = load_map(args.map)
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(args.map).stem) or "map"
        scene, start, end, desc = Scene(grid), None, None, f"map {args.map}"
    else:
        from mpc_wall.sim.world_file import load_world

        world = load_world(args.world)
        name, scene, start, end, desc = world.name, world.scene, world.start, world.end, f"world file {args.world}"
    start = args.start if args.start is not None else start
    if start is None:
        raise ValueError(f"--start x,y,yaw is needed with {'--map' if args.map else '--world'} (rear-axle pose "
                         f"[m, m, rad]{'' if args.map else '; or a start in the world file'})")
    end = args.end if args.end is not None else end
    kw = {k: getattr(args, k) for k in ("velocity", "desired_distance") if getattr(args, k) is not None}
    return Scenario(name, desc, scene, tuple(start), side=+1 if args.side == "left" else -1, finish_area=end,
                    max_time=args.time_limit if args.time_limit is not None else OWN_WORLD_TIME_LIMIT,
                    group="world", **kw)


def _one_world(args: argparse.Namespace, controllers: Sequence[str]):
    """(Scenario, RunSettings) of the arguments, every check done: the world loads, the options fit it, the start
    pose is clear of every wall, the follower of each controller can be built. Raises ValueError (one line)."""
    from dataclasses import replace

    from mpc_wall.sim.env import RunSettings, start_clearance
    from mpc_wall.sim.lidar import LIDAR_PRESETS

    settings = RunSettings(vehicle=args.vehicle, plant=args.plant, realtime=args.realtime)
    scenario = _builtin(args) if getattr(args, "scenario", "") else _own_world(args)
    if getattr(args, "no_finish", False):
        if args.end is not None:
            raise ValueError("--no-finish and --end contradict each other")
        scenario = replace(scenario, finish=None, finish_area=None)
    if args.lidar:
        scenario = replace(scenario, lidar=LIDAR_PRESETS[args.lidar])
    vehicle = settings.vehicle_params()
    if scenario.velocity > vehicle.max_speed:
        raise ValueError(f"--velocity {scenario.velocity:g} m/s is above the {settings.vehicle}'s top speed "
                         f"({vehicle.max_speed:g} m/s)")
    clear = start_clearance(scenario, vehicle)
    if clear <= 0.0:
        x, y, yaw = scenario.start
        raise ValueError(f"the start pose ({x:g}, {y:g}, {yaw:g}) puts the {settings.vehicle}'s body into a wall "
                         f"{'or unknown/outside cells of the map ' if scenario.scene.is_grid else ''}at t = 0: "
                         f"choose another --start")
    for c in controllers:
        settings.follower_config(scenario, c)  # FollowerConfig's own checks (e.g. the desired distance)
    return scenario, settings


def _add_world_options(p: argparse.ArgumentParser, builtin: bool) -> None:
    from mpc_wall.models.params import PRESETS
    from mpc_wall.mpc_config import MPCConfig
    from mpc_wall.sim.dynamics import PLANTS
    from mpc_wall.sim.env import SIM_SOLVER_TIME_LIMIT

    g = p.add_argument_group("one's own world" + (" (or a built-in scenario's overrides)" if builtin else ""))
    g.add_argument("--map", default="", metavar="MAP.yaml", help="a ROS map_server map (YAML + PGM/PNG)")
    g.add_argument("--world", default="", metavar="FILE",
                   help="a vector world file (YAML/JSON: segments, polylines, polygons, boxes, people, start, end; "
                   "see the README)")
    g.add_argument("--start", type=_pose, default=None, metavar="x,y,yaw",
                   help="rear-axle start pose [m, m, rad] (needed with --map; e.g. --start=-1.5,2,3.14)")
    g.add_argument("--end", type=_end, default=None, metavar="x,y[,radius]",
                   help="end area [m]: the run finishes when the rear axle enters the circle (default radius "
                   "0.5 m); replaces a built-in scenario's finish gate")
    g.add_argument("--time-limit", type=_positive, default=None, metavar="S",
                   help=f"time limit [s] (default: the scenario's; own worlds {OWN_WORLD_TIME_LIMIT:g} s)")
    g.add_argument("--side", choices=("left", "right"), default=None,
                   help="followed wall (own worlds; default right)")
    g.add_argument("--velocity", type=_positive, default=None, metavar="V", help="commanded speed [m/s] (default 1.5)")
    g.add_argument("--desired-distance", type=_positive, default=None, metavar="D",
                   help="LiDAR -> followed wall distance to hold [m] (default 1.0)")
    g.add_argument("--vehicle", choices=tuple(PRESETS), default="mit_racecar", help="car preset (default mit_racecar)")
    g.add_argument("--plant", choices=PLANTS, default="kinematic", help="vehicle plant (default kinematic)")
    g.add_argument("--lidar", type=_lidar, default=None, metavar="PRESET",
                   help="LiDAR preset: mit_sim or hokuyo_ust10lx (default: the scenario's; own worlds mit_sim)")
    g.add_argument("--realtime", action="store_true",
                   help=f"the MPC's real wall-clock cap per solve ({MPCConfig().time_limit * 1e3:g} ms, OSQP's: "
                   f"mpc.solver osqp) instead of the simulator's {SIM_SOLVER_TIME_LIMIT:g} s (results then depend on "
                   f"the machine's load); PIQP, the default solver, has no wall-clock cap (its iteration cap bounds it)")


def _given_world_options(args: argparse.Namespace) -> list[str]:
    defaults = {"vehicle": "mit_racecar", "plant": "kinematic", "realtime": False}
    return [_flag(k) for k in _WORLD_OPTIONS if getattr(args, k) != defaults.get(k)]


# -- commands ---------------------------------------------------------------------------------------------------
#: compare's controllers unless --controllers says otherwise (pp: --controllers pd,mpc,pp)
DEFAULT_COMPARE = ("pd", "mpc")


def _cmd_compare(args: argparse.Namespace) -> int:
    from mpc_wall.sim.report import compare, compare_world, mpc_status, plan

    own = bool(args.map or args.world)
    if args.map and args.world:
        raise ValueError("give one of --map and --world")
    if own and (args.scenarios or args.quick or args.no_grid):
        raise ValueError("--scenarios, --quick and --no-grid choose runs of the suite; --map/--world compares the "
                         "controllers on that one world")
    if not own and _given_world_options(args):
        raise ValueError(f"{', '.join(_given_world_options(args))}: only with --map/--world (the suite's "
                         f"scenarios keep their settings)")
    if own:
        scenario, settings = _one_world(args, args.controllers or DEFAULT_COMPARE)
        out = Path(args.out or f"report/world_{scenario.name}")
        names = [scenario.name]
    else:
        out = Path(args.out or "report")
        names = plan(args.quick, args.scenarios, not args.no_grid)
    notes: list[str] = []
    controllers = args.controllers
    if controllers is None:  # decided before the plan check: a PD-only machine's report is a PD-only plan
        ok, why = mpc_status()
        controllers = DEFAULT_COMPARE if ok else ("pd",)
        if not ok:
            notes.append(f"MPC not available ({why}); PD only")
    _check_out(out, {(n, c) for n in names for c in controllers}, args.force)
    if own:
        payload = compare_world(out, scenario, controllers, settings, jobs=args.jobs, seed=args.seed,
                                progress=not args.no_progress, notes=notes)
    else:
        payload = compare(out, quick=args.quick, jobs=args.jobs, scenarios=args.scenarios, controllers=controllers,
                          grid=not args.no_grid, progress=not args.no_progress, seed=args.seed, notes=notes)
    runs = payload["runs"]
    failed = {c: [m["scenario"] for m in runs if m["controller"] == c and m.get("failed")]
              for c in dict.fromkeys(m["controller"] for m in runs)}
    summary = "; ".join(f"{c}: {len(names)} failed" + (f" ({', '.join(names)})" if names else "")
                        for c, names in failed.items())
    print(f"wrote {out}/report.md, results.json, plots/ ({len(runs)} runs; {summary}; a run fails on a "
          f"collision, a timeout or a wrong safety stop)")
    return 0


def _cmd_sim(args: argparse.Namespace) -> int:
    from mpc_wall.sim.record import check_bag_path

    if sum(bool(v) for v in (args.scenario, args.map, args.world)) != 1:
        raise ValueError("give one of --scenario NAME, --map MAP.yaml and --world FILE")
    plot = _check_plot(args.plot) if args.plot else None
    try:
        record = check_bag_path(args.record) if args.record else None
    except ValueError as exc:
        raise ValueError(f"--record: {exc}") from None
    scenario, settings = _one_world(args, (args.controller,))

    from mpc_wall.sim.report import run_result, run_scenario, write_plots

    if record is not None:
        from mpc_wall import WallFollower
        from mpc_wall.sim.env import run_episode
        from mpc_wall.sim.record import write_bag

        cfg = settings.sim_config(args.seed + scenario.seed, keep_scans=True)
        follower = WallFollower(settings.follower_config(scenario, args.controller))
        log = run_episode(scenario, args.controller, cfg, follower=follower)
        lid = scenario.lidar
        bag = write_bag(log, record, lid.range_min, lid.range_max, vehicle=cfg.vehicle)
        print(f"recorded {bag}")
        result = run_result(log, scenario, vehicle=cfg.vehicle)  # no wall_time: the episode also stored every scan
    else:
        result = run_scenario(scenario, args.controller, args.seed, settings=settings)
    metrics = result["metrics"]
    if plot is not None:
        import shutil
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            write_plots(Path(tmp), [result], {scenario.name: scenario})
            shutil.copyfile(Path(tmp) / "plots" / f"path_{scenario.name}.png", plot)
            err = Path(tmp) / "plots" / f"error_{scenario.name}.png"
            if err.exists():
                shutil.copyfile(err, plot.with_name(f"{plot.stem}_error{plot.suffix}"))
        print(f"plotted {plot}")
    print(json.dumps(metrics, indent=1))
    return 1 if metrics.get("error") else 0


def _cmd_faults(args: argparse.Namespace) -> int:
    from mpc_wall.sim.campaign import campaign

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    controllers = args.controllers or ("pd", "mpc")
    payload = campaign(args.out, quick=args.quick, jobs=args.jobs, seed=args.seed, controllers=controllers,
                       stop_test_too=not args.no_stop_test)
    tot = payload["totals"]["all"]
    bad_stops = sum(1 for r in payload["stop_test"] if r["contact"] or r["min_clearance"] < 0.0)
    print(f"wrote {args.out}/faults.md, faults.json ({tot['runs']} runs, {payload['faults_injected']} faults injected, "
          f"{tot['collisions']} collisions, {tot['unsafe_commands']} unsafe commands, {tot['errors']} errors, "
          f"{bad_stops} stop-test failures)")
    return 1 if tot["collisions"] or tot["unsafe_commands"] or tot["errors"] or bad_stops else 0


def _cmd_stop_test(args: argparse.Namespace) -> int:
    from mpc_wall.sim.campaign import STOP_TEST_SPEEDS, stop_table, stop_test

    speeds = args.speeds or STOP_TEST_SPEEDS
    controllers = args.controllers or ("pd", "mpc")
    rows = stop_test(speeds, controllers)
    print("\n".join(stop_table(rows)))
    return 1 if any(r["contact"] or r["min_clearance"] < 0.0 for r in rows) else 0


def _cmd_list(args: argparse.Namespace) -> int:
    from mpc_wall.sim.scenarios import scenario_names

    for name in scenario_names():
        print(name)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="mpc-wall", description="Offline wall-following simulator and the MPC-vs-PD comparison.")
    sub = ap.add_subparsers(dest="command", required=True)
    jobs = min(2, os.cpu_count() or 1)
    c = sub.add_parser("compare", help="run MPC and PD over the scenario suite and the front-turn grid, or on "
                       "one's own world (--map / --world)")
    c.add_argument("--quick", action="store_true", help="a subset that finishes in a few minutes on 2 cores")
    c.add_argument("--out", default="", help="output directory (default: report; with --map/--world "
                   "report/world_<name>)")
    c.add_argument("--force", action="store_true",
                   help="replace a report of another plan (other scenarios or controllers) in --out")
    c.add_argument("--jobs", type=_positive_int, default=jobs, help=f"parallel processes (default {jobs})")
    c.add_argument("--scenarios", type=_scenario_list, default=None,
                   help="comma-separated scenario names instead of the suite (refused into a directory holding "
                   "a report of another plan: give --out, or --force)")
    c.add_argument("--controllers", type=_controllers, default=None,
                   help="comma-separated controllers (default: pd and, if it works, mpc)")
    c.add_argument("--no-grid", action="store_true", help="skip the front-turn grid")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--seed", type=_seed, default=0, help="seed of the sensor noise (default 0)")
    _add_world_options(c, builtin=False)
    c.set_defaults(func=_cmd_compare)
    s = sub.add_parser("sim", help="run one scenario, map or world file")
    s.add_argument("--scenario", default=None, type=_scenario_name, help="a name from `mpc-wall list`")
    s.add_argument("--controller", default="pd", choices=CONTROLLERS)
    s.add_argument("--plot", default="", metavar="FILE.png",
                   help="write the path plot here (PNG; the error plot goes next to it as FILE_error.png)")
    s.add_argument("--record", default="", metavar="FILE.mcap",
                   help="record scan/drive/odom as a rosbag2 MCAP file, exactly this file (needs rosbags)")
    s.add_argument("--no-finish", action="store_true",
                   help="ignore the finish gate / end area: run until the time limit")
    s.add_argument("--seed", type=_seed, default=0, help="seed of the sensor noise (default 0)")
    _add_world_options(s, builtin=True)
    s.set_defaults(func=_cmd_sim)
    f = sub.add_parser("faults", help="fault-injection campaign over the suite and the grid (+ the stop test)")
    f.add_argument("--quick", action="store_true", help="the quick suite and grid subset")
    f.add_argument("--out", default="report", help="output directory (default: report)")
    f.add_argument("--jobs", type=_positive_int, default=jobs, help=f"parallel processes (default {jobs})")
    f.add_argument("--controllers", type=_controllers, default=None, help="comma-separated controllers (default: pd,mpc)")
    f.add_argument("--no-stop-test", action="store_true", help="skip the safety-stop test")
    f.add_argument("--seed", type=_seed, default=0)
    f.set_defaults(func=_cmd_faults)
    st = sub.add_parser("stop-test", help="safety stop guarantee: obstacle at the stopping distance, 0.5 .. 4 m/s")
    st.add_argument("--speeds", type=_speeds, default=None, help="comma-separated speeds [m/s] (default: 0.5,1.0,...,4.0)")
    st.add_argument("--controllers", type=_controllers, default=None, help="comma-separated controllers (default: pd,mpc)")
    st.set_defaults(func=_cmd_stop_test)
    from mpc_wall.sim import generalise as gen

    g = sub.add_parser("generalise", help="procedurally generated worlds, random starts, two plants: how the "
                       "controllers generalise (DIR/generalise.md, results.json, plots/)")
    g.add_argument("--worlds", type=_positive_int, default=None,
                   help=f"number of worlds (default {gen.DEFAULT_WORLDS}; --quick: {gen.QUICK_WORLDS}); each is run "
                   f"{gen.RUNS_PER_WORLD}x per plant and controller")
    g.add_argument("--seed", type=_seed, default=0, help="seed of the worlds and draws (default 0)")
    g.add_argument("--plant", choices=(*gen.PLANTS, "both"), default="both", help="vehicle plant (default both)")
    g.add_argument("--controllers", type=_controllers, default=gen.CONTROLLERS, help="comma-separated (default mpc,pd)")
    g.add_argument("--realtime", action="store_true",
                   help="also run with the real solver caps while a child process loads one core; report changes")
    g.add_argument("--no-speed", action="store_true", help="the follower does not get the measured speed")
    g.add_argument("--jobs", type=_positive_int, default=jobs, help=f"parallel processes (default {jobs})")
    g.add_argument("--out", default="report/generalise", help="output directory (default report/generalise)")
    g.add_argument("--quick", action="store_true", help=f"{gen.QUICK_WORLDS} worlds (the CI run)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.set_defaults(func=gen.cmd_generalise)
    # listed for --help only: main() hands `bench-sim ...` to sim.bench before parsing
    b = sub.add_parser("bench-sim", help="simulator speed benchmark (--time S: simulated seconds per case)")
    b.add_argument("rest", nargs=argparse.REMAINDER)
    a = sub.add_parser("list", help="list scenario names")
    a.set_defaults(func=_cmd_list)
    return ap


def _check_bench_args(argv: list[str]) -> None:
    """bench-sim's --time [s] must be a finite number > 0 (sim.bench parses the rest); exits 2 with one line."""
    p = _Parser(prog="mpc-wall bench-sim", add_help=False)
    p.add_argument("--time", type=_positive, default=None)
    p.parse_known_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(argv) if argv is not None else sys.argv[1:]
    if argv[:1] == ["bench-sim"]:  # argparse.REMAINDER drops leading options: hand them to sim.bench as they are
        _check_bench_args(argv[1:])
        from mpc_wall.sim.bench import main as bench_main

        return bench_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"mpc-wall: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
