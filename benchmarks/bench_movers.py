"""Moving objects' cost: `python -m benchmarks.bench_movers [--runs KEY ...]`.

Drives generalisation-suite runs (`mpc-wall generalise`'s worlds, seed 0, the MPC) and prints, per run, the time of
`safety.movers.MovingObjects.update` per scan [ms] (median / p99 / max), the scans with a moving object and the
whole `WallFollower.step` [ms] (median / p99), once with the prediction (CorridorConfig.predict_time, default)
and once without it (predict_time = 0: no tracking). The default runs: a people world (people stepping into
the lane), a Stata basement route (an occupancy map: clutter, many small clusters) and a race track. Timings
are wall clock on a shared machine: compare the two columns, not the absolute figures across machines.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from mpc_wall import follower as follower_module
from mpc_wall.safety import movers
from mpc_wall.sim.env import run_episode
from mpc_wall.sim.generalise import MAX_STANDSTILL, build_run, plan

DEFAULT_RUNS = ("people-0043/kinematic/1", "stata-0054/kinematic/1", "track-0007/kinematic/1")


def measure(key: str, predict: bool) -> dict[str, float]:
    spec = {s.key: s for s in plan(80, 0, controllers=["mpc"])}[key]
    world, scenario, sim_config, fcfg = build_run(spec)
    if not predict:
        fcfg = replace(fcfg, corridor=replace(fcfg.corridor, predict_time=0.0))
    upd, step, flagged = [], [], []
    orig_update, orig_step = movers.MovingObjects.update, follower_module.WallFollower.step

    def timed_update(self, *args, **kwargs):
        t0 = time.perf_counter()
        m = orig_update(self, *args, **kwargs)
        upd.append(time.perf_counter() - t0)
        flagged.append(m.any)
        return m

    def timed_step(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = orig_step(self, *args, **kwargs)
        step.append(time.perf_counter() - t0)
        return out

    movers.MovingObjects.update, follower_module.WallFollower.step = timed_update, timed_step
    try:
        log = run_episode(scenario, "mpc", sim_config, follower=follower_module.WallFollower(fcfg),
                          measured_speed=True, max_standstill=MAX_STANDSTILL)
    finally:
        movers.MovingObjects.update, follower_module.WallFollower.step = orig_update, orig_step
    ms = 1e3
    out = {"scans": len(step), "step_med": float(np.median(step)) * ms, "step_p99": float(np.percentile(step, 99)) * ms,
           "outcome_t": float(log.t[-1])}
    if upd:
        out.update(upd_med=float(np.median(upd)) * ms, upd_p99=float(np.percentile(upd, 99)) * ms,
                   upd_max=float(np.max(upd)) * ms, flagged=int(np.sum(flagged)))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="*", default=list(DEFAULT_RUNS))
    args = ap.parse_args(argv)
    print("run | scans | update median / p99 / max [ms] | scans with a mover | step median / p99 [ms] with | "
          "step median / p99 [ms] without")
    for key in args.runs:
        a, b = measure(key, True), measure(key, False)
        print(f"{key} | {a['scans']} | {a['upd_med']:.2f} / {a['upd_p99']:.2f} / {a['upd_max']:.2f} | "
              f"{a['flagged']} | {a['step_med']:.2f} / {a['step_p99']:.2f} | {b['step_med']:.2f} / {b['step_p99']:.2f}")


if __name__ == "__main__":
    main()
