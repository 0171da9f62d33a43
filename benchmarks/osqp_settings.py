"""OSQP settings tried and rejected: `python -m benchmarks.osqp_settings` (about 30 s).

Runs the MPC with OSQP (MPCConfig.solver = "osqp", its default settings) and two OSQP variants through the hard cases and prints what each does there:

* `check_termination=5` (convergence checked every 5 ADMM iterations instead of 10) and
* `adaptive_rho=False` (OSQP's rho fixed at MPCConfig.rho).

Cases: the 3.5 m/s inside corner (benchmarks.scenarios.inside_corner, 271 beams: minimum and final speed [m/s],
minimum clearance [m]; where mpc_v1, the previous MPC, since deleted, went wrong with check_termination=5); the
same corner at 1 m/s with 1081 beams, the solver benchmark's run (ADMM iterations median / p99 / max); and three
simulator scenarios (the d = 0.25 m front-turn grid cells at 0.5 and 2 m/s, the inner-wall loop: end, mean
|distance error| [m], safety stops). "non-MPC steps" counts the steps not answered by a fresh MPC solution
(mpc_shifted, pd_fallback, front_turn, stop).
"""

from __future__ import annotations

import collections

import numpy as np

from benchmarks.scenarios import closed_loop, inside_corner
from mpc_wall.command import SOLVED
from mpc_wall.config import FollowerConfig
from mpc_wall.follower import WallFollower
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.sim.env import SIM_SOLVER_TIME_LIMIT, SimConfig, follower_config, run_episode
from mpc_wall.sim.metrics import summarise
from mpc_wall.sim.scenarios import make_scenario

VARIANTS = {"default": {}, "check_termination=5": {"check_termination": 5}, "adaptive_rho=False": {"adaptive_rho": False}}
SIM_CASES = ("grid_d0.25_v0.5", "grid_d0.25_v2.0", "loop_left")


def _non_mpc_steps(sources) -> int:
    """Steps not answered by a fresh MPC solution."""
    return sum(n for s, n in collections.Counter(sources).items() if s not in SOLVED)


def corner_at_speed(overrides: dict) -> str:
    cfg = FollowerConfig(controller="mpc", velocity=3.5, mpc=MPCConfig(solver="osqp", time_limit=1.0, **overrides))
    run = closed_loop(cfg, inside_corner(), n_beams=271)
    speed = np.array(run.speed)
    return (f"inside corner 3.5 m/s: min speed {speed.min():.2f}, final speed {speed[-1]:.2f} m/s, "
            f"min clearance {min(run.clearance):.3f} m, non-MPC steps {_non_mpc_steps(c.source for c in run.commands)}")


def corner_iterations(overrides: dict) -> str:
    cfg = FollowerConfig(controller="mpc", velocity=1.0, mpc=MPCConfig(solver="osqp", time_limit=1.0, **overrides))
    run = closed_loop(cfg, inside_corner())
    it = np.array([c.iterations for c in run.commands if c.source in SOLVED])
    return (f"inside corner 1 m/s, 1081 beams: iterations median {np.median(it):.0f}, "
            f"p99 {np.percentile(it, 99):.0f}, max {it.max()}")


def sim_case(name: str, overrides: dict) -> str:
    scenario = make_scenario(name)
    cfg = SimConfig(seed=scenario.seed)
    mpc = MPCConfig(solver="osqp", time_limit=SIM_SOLVER_TIME_LIMIT, **overrides)
    follower = WallFollower(follower_config(scenario, "mpc", cfg.vehicle, mpc=mpc))
    log = run_episode(scenario, "mpc", cfg, follower=follower)
    m = summarise(log, scenario)
    return (f"{name}: {log.end_reason}, mean |e| {m['mean_abs_error']:.3f} m, safety stops {m['safety_stops']}, "
            f"non-MPC steps {_non_mpc_steps(log.source)}")


def main() -> int:
    for label, overrides in VARIANTS.items():
        print(f"== {label}")
        print("  " + corner_at_speed(overrides))
        print("  " + corner_iterations(overrides))
        for name in SIM_CASES:
            print("  " + sim_case(name, overrides))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
