"""The speed estimate without odometry: `python -m benchmarks.bench_ego_motion [--runs KEY ...]`.

Drives generalisation-suite runs (`mpc-wall generalise`'s worlds, seed 0, the MPC, `measured_speed=False`) and
prints, per run, the estimate's error against the plant's speed, |speed_estimate - v| [m/s] (median / p90 / p99 /
max over the scans after the first 0.25 s, and its mean over the first 0.25 s), once with the drive model alone
(`mpc_wall.models.drive`) and once corrected by the scans' motion (`mpc_wall.ego_motion`, the default), with the
time of `ego_motion.match_scans` per scan [ms] (median / p99). The default runs start at the commanded speed (the
follower starts on a moving car) on both LiDARs. Each mode drives its own closed loop, so the two columns are not
the same scans. Timings are wall clock on a shared machine: compare the columns, not the figures across machines.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mpc_wall import ego_motion
from mpc_wall import follower as follower_module
from mpc_wall.sim.env import run_episode
from mpc_wall.sim.generalise import MAX_STANDSTILL, build_run, plan

DEFAULT_RUNS = ("stata-0039/kinematic/0", "stata-0079/kinematic/1", "track-0062/kinematic/0",
                "people-0003/single_track/0")
START = 0.25  # [s]


def measure(key: str, scans: bool) -> dict[str, float]:
    spec = {s.key: s for s in plan(80, 0, controllers=["mpc"], measured_speed=False)}[key]
    world, scenario, sim_config, fcfg = build_run(spec)
    follower = follower_module.WallFollower(fcfg)
    est, match = [], []
    orig_match, orig_step = follower_module.match_scans, follower.step

    def timed_match(*args, **kwargs):
        t0 = time.perf_counter()
        m = orig_match(*args, **kwargs)
        match.append(time.perf_counter() - t0)
        return m if scans else ego_motion.NO_MOTION

    def step(*args, **kwargs):
        cmd = orig_step(*args, **kwargs)
        est.append(follower.speed_estimate)
        return cmd

    follower.step = step  # type: ignore[method-assign]
    follower_module.match_scans = timed_match
    try:
        log = run_episode(scenario, "mpc", sim_config, follower=follower, measured_speed=False,
                          max_standstill=MAX_STANDSTILL)
    finally:
        follower_module.match_scans = orig_match
    t = np.asarray(log.t)
    err = np.abs(np.asarray(est) - np.asarray(log.speed))
    late = err[t >= START]
    ms = np.asarray(match) * 1e3
    return {"p50": float(np.median(late)), "p90": float(np.percentile(late, 90)),
            "p99": float(np.percentile(late, 99)), "max": float(late.max()), "start": float(err[t < START].mean()),
            "match_p50": float(np.median(ms)) if ms.size else float("nan"),
            "match_p99": float(np.percentile(ms, 99)) if ms.size else float("nan"),
            "lidar": spec.lidar, "v0": scenario.start_speed}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", default=list(DEFAULT_RUNS), help="suite run keys (seed 0)")
    args = ap.parse_args(argv)
    print("| run | LiDAR | start speed [m/s] | estimate | err p50 / p90 / p99 / max [m/s] | first 0.25 s mean [m/s] "
          "| match_scans p50 / p99 [ms] |")
    print("|---|---|---|---|---|---|---|")
    for key in args.runs:
        for scans in (False, True):
            r = measure(key, scans)
            print(f"| {key} | {r['lidar']} | {r['v0']:.2f} | {'model + scans' if scans else 'model'} | "
                  f"{r['p50']:.3f} / {r['p90']:.3f} / {r['p99']:.3f} / {r['max']:.2f} | {r['start']:.2f} | "
                  + (f"{r['match_p50']:.2f} / {r['match_p99']:.2f} |" if scans else "- |"), flush=True)


if __name__ == "__main__":
    main()
