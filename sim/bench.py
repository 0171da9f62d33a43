"""Simulator speed: simulated seconds per wall-clock second, controller in the loop.

For each LiDAR preset (100 beams / 4.71 rad, 1081 beams / 270 deg, both 40 Hz)
the closed loop (LiDAR cast + noise, WallFollower.step, SafetyMonitor.check,
car dynamics, footprint clearance, ground-truth metrics) runs the hallway loop
scenario; the plant alone (no controller, no metrics) is timed as well, and
one occupancy-map run (stata) shows the cost of ray marching.
Targets: >= 200x real time with 100 beams and >= 50x with 1081 beams; at 40 Hz
200x is a budget of 125 us per closed-loop step, controller included (each row
also prints its cost per step and the mean WallFollower.step time).

    python -m mpc_wall.sim.bench      or        mpc-wall bench-sim
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from mpc_wall.sim.dynamics import CarState
from mpc_wall.sim.env import SimConfig, Simulator, run_episode
from mpc_wall.sim.lidar import LIDAR_PRESETS
from mpc_wall.sim.scenarios import make_scenario


def _closed_loop(name: str, preset: str, controller: str, sim_time: float) -> tuple[float, str]:
    scenario = make_scenario(name)
    scenario = replace(scenario, lidar=LIDAR_PRESETS[preset], max_time=sim_time)
    w0 = time.perf_counter()
    log = run_episode(scenario, controller, SimConfig(seed=0))
    wall = time.perf_counter() - w0
    per_step = wall / log.t.size * 1e6
    note = f"{per_step:6.0f} us/step, WallFollower.step {float(log.latency.mean()) * 1e6:4.0f} us"
    return (log.t[-1] + log.dt) / wall, note


def _plant_only(name: str, preset: str, sim_time: float) -> float:
    scenario = make_scenario(name)
    sim = Simulator(scenario.scene, CarState(*scenario.start), SimConfig(lidar=LIDAR_PRESETS[preset]))
    sim.reset()
    n = int(sim_time / sim.dt)
    w0 = time.perf_counter()
    for _ in range(n):
        sim.step(0.0, 1.0)
    return n * sim.dt / (time.perf_counter() - w0)


def run(sim_time: float = 20.0, controller: str = "pd",
        grid_map: bool = True) -> list[tuple[str, float, float, str]]:
    """[(label, factor, target, note)] with factor = simulated s / wall s (note: the per-step cost)."""
    rows = []
    for preset, target in (("mit_sim", 200.0), ("hokuyo_ust10lx", 50.0)):
        cfg = LIDAR_PRESETS[preset]
        n = cfg.n_beams
        factor, note = _closed_loop("loop_right", preset, controller, sim_time)
        rows.append((f"closed loop, {controller}, {n} beams, loop_right", factor, target, note))
        factor = _plant_only("loop_right", preset, sim_time)
        rows.append((f"plant only, {n} beams, loop_right", factor, 0.0,
                     f"{cfg.period / factor * 1e6:6.0f} us/step"))
    if grid_map:
        for preset in ("mit_sim", "hokuyo_ust10lx"):
            n = LIDAR_PRESETS[preset].n_beams
            factor, note = _closed_loop("stata", preset, controller, min(sim_time, 10.0))
            rows.append((f"closed loop, {controller}, {n} beams, stata (occupancy)", factor, 0.0, note))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mpc-wall bench-sim", description=__doc__.splitlines()[0])
    ap.add_argument("--time", type=float, default=20.0, help="simulated seconds per case [s]")
    ap.add_argument("--controller", default="pd", choices=("pd", "mpc"))
    ap.add_argument("--no-map", action="store_true", help="skip the occupancy-map cases")
    args = ap.parse_args(argv)
    for label, factor, target, note in run(args.time, args.controller, not args.no_map):
        goal = f"(target >= {target:.0f}x: {'met' if factor >= target else 'NOT met'})" if target else ""
        print(f"{label:50s} {factor:7.1f}x real time  [{note}] {goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
