"""`mpc-wall`: the offline simulator's command line.

    mpc-wall compare [--quick] [--out DIR] [--jobs N]      MPC vs PD report (DIR/report.md, results.json, plots/)
    mpc-wall sim --scenario NAME --controller pd|mpc [--plot FILE] [--record FILE.mcap] [--no-finish]
    mpc-wall faults [--quick] [--out DIR] [--jobs N]       fault-injection campaign (DIR/faults.md, faults.json)
    mpc-wall stop-test                                     safety-stop margins at 0.5 .. 4 m/s
    mpc-wall bench-sim                                     simulated seconds per wall second
    mpc-wall list                                          scenario names
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence


def _cmd_compare(args: argparse.Namespace) -> int:
    from mpc_wall.sim.report import compare

    controllers = args.controllers.split(",") if args.controllers else None
    scenarios = args.scenarios.split(",") if args.scenarios else None
    payload = compare(args.out, quick=args.quick, jobs=args.jobs, scenarios=scenarios, controllers=controllers,
                      grid=not args.no_grid, progress=not args.no_progress, seed=args.seed)
    runs = payload["runs"]
    failed = {c: [m["scenario"] for m in runs if m["controller"] == c and m.get("failed")]
              for c in dict.fromkeys(m["controller"] for m in runs)}
    summary = "; ".join(f"{c}: {len(names)} failed" + (f" ({', '.join(names)})" if names else "")
                        for c, names in failed.items())
    print(f"wrote {args.out}/report.md, results.json, plots/ ({len(runs)} runs; {summary}; a run fails on a "
          f"collision, a timeout or a wrong safety stop)")
    return 0


def _cmd_sim(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from mpc_wall.sim.report import run_result, run_scenario, write_plots
    from mpc_wall.sim.scenarios import make_scenario

    scenario = make_scenario(args.scenario)
    if args.no_finish:
        scenario = replace(scenario, finish=None)
    if args.record:
        from mpc_wall.sim.env import SimConfig, run_episode
        from mpc_wall.sim.record import write_bag

        log = run_episode(scenario, args.controller, SimConfig(seed=args.seed + scenario.seed, keep_scans=True))
        lid = scenario.lidar
        bag = write_bag(log, args.record, lid.range_min, lid.range_max)
        print(f"recorded {bag}")
        result = run_result(log, scenario)  # no wall_time: the episode also stored every scan
    else:
        result = run_scenario(scenario, args.controller, args.seed, args.scenario)
    metrics = result["metrics"]
    if args.plot:
        import shutil
        import tempfile
        from pathlib import Path

        with tempfile.TemporaryDirectory() as tmp:
            write_plots(Path(tmp), [result], {scenario.name: scenario})
            shutil.copyfile(Path(tmp) / "plots" / f"path_{scenario.name}.png", args.plot)
            err = Path(tmp) / "plots" / f"error_{scenario.name}.png"
            if err.exists():
                root, ext = os.path.splitext(args.plot)
                shutil.copyfile(err, f"{root}_error{ext or '.png'}")
        print(f"plotted {args.plot}")
    print(json.dumps(metrics, indent=1))
    return 1 if metrics.get("error") else 0


def _cmd_faults(args: argparse.Namespace) -> int:
    from mpc_wall.sim.faults import campaign

    controllers = args.controllers.split(",") if args.controllers else ("pd", "mpc")
    payload = campaign(args.out, quick=args.quick, jobs=args.jobs, seed=args.seed, controllers=controllers,
                       stop_test_too=not args.no_stop_test)
    tot = payload["totals"]["all"]
    bad_stops = sum(1 for r in payload["stop_test"] if r["contact"] or r["min_clearance"] < 0.0)
    print(f"wrote {args.out}/faults.md, faults.json ({tot['runs']} runs, {payload['faults_injected']} faults injected, "
          f"{tot['collisions']} collisions, {tot['unsafe_commands']} unsafe commands, {tot['errors']} errors, "
          f"{bad_stops} stop-test failures)")
    return 1 if tot["collisions"] or tot["unsafe_commands"] or tot["errors"] or bad_stops else 0


def _cmd_stop_test(args: argparse.Namespace) -> int:
    from mpc_wall.sim.faults import STOP_TEST_SPEEDS, stop_table, stop_test

    speeds = [float(v) for v in args.speeds.split(",")] if args.speeds else STOP_TEST_SPEEDS
    controllers = args.controllers.split(",") if args.controllers else ("pd", "mpc")
    rows = stop_test(speeds, controllers)
    print("\n".join(stop_table(rows)))
    return 1 if any(r["contact"] or r["min_clearance"] < 0.0 for r in rows) else 0


def _cmd_list(args: argparse.Namespace) -> int:
    from mpc_wall.sim.scenarios import scenario_names

    for name in scenario_names():
        print(name)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mpc-wall", description="Offline wall-following simulator and the MPC-vs-PD "
                                 "comparison.")
    sub = ap.add_subparsers(dest="command", required=True)
    c = sub.add_parser("compare", help="run MPC and PD over the scenario suite and the front-turn grid")
    c.add_argument("--quick", action="store_true", help="a subset that finishes in a few minutes on 2 cores")
    c.add_argument("--out", default="report", help="output directory (default: report)")
    c.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="parallel processes")
    c.add_argument("--scenarios", default="", help="comma-separated scenario names instead of the suite")
    c.add_argument("--controllers", default="", help="comma-separated controllers (default: pd and, if it works, mpc)")
    c.add_argument("--no-grid", action="store_true", help="skip the front-turn grid")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=_cmd_compare)
    s = sub.add_parser("sim", help="run one scenario")
    s.add_argument("--scenario", required=True, help="a name from `mpc-wall list`")
    s.add_argument("--controller", default="pd", choices=("pd", "mpc"))
    s.add_argument("--plot", default="", help="write the path plot here (PNG; the error plot goes next to it)")
    s.add_argument("--record", default="", help="record scan/drive/odom as a rosbag2 MCAP (needs rosbags)")
    s.add_argument("--no-finish", action="store_true",
                   help="ignore the scenario's finish gate: run until its time limit (max_time)")
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=_cmd_sim)
    f = sub.add_parser("faults", help="fault-injection campaign over the suite and the grid (+ the stop test)")
    f.add_argument("--quick", action="store_true", help="the quick suite and grid subset")
    f.add_argument("--out", default="report", help="output directory (default: report)")
    f.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="parallel processes")
    f.add_argument("--controllers", default="", help="comma-separated controllers (default: pd,mpc)")
    f.add_argument("--no-stop-test", action="store_true", help="skip the safety-stop test")
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(func=_cmd_faults)
    st = sub.add_parser("stop-test", help="safety stop guarantee: obstacle at the stopping distance, 0.5 .. 4 m/s")
    st.add_argument("--speeds", default="", help="comma-separated speeds [m/s] (default: 0.5,1.0,...,4.0)")
    st.add_argument("--controllers", default="", help="comma-separated controllers (default: pd,mpc)")
    st.set_defaults(func=_cmd_stop_test)
    # listed for --help only: main() hands `bench-sim ...` to sim.bench before parsing
    b = sub.add_parser("bench-sim", help="simulator speed benchmark")
    b.add_argument("rest", nargs=argparse.REMAINDER)
    a = sub.add_parser("list", help="list scenario names")
    a.set_defaults(func=_cmd_list)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(argv) if argv is not None else sys.argv[1:]
    if argv[:1] == ["bench-sim"]:  # argparse.REMAINDER drops leading options: hand them to sim.bench as they are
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
