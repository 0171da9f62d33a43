"""Simulator speed: simulated seconds per wall-clock second, controller in the loop.

For each LiDAR preset (100 beams / 4.71 rad, 1081 beams / 270 deg, both 40 Hz)
the closed loop (LiDAR cast + noise, WallFollower.step, SafetyMonitor.check,
car dynamics, footprint clearance, ground-truth metrics) runs the hallway loop
scenario (8 segments) and a jittered, curved 50 m corridor of ~500 segments
(`jittered_corridor`, the kind of world the generated suites use); the plant
alone (no controller, no metrics) is timed as well, and the occupancy-map runs
(stata, 0.05 m cells) show the cost of ray marching.
Targets: >= 200x real time with 100 beams and >= 50x with 1081 beams; at 40 Hz
200x is a budget of 125 us per closed-loop step, controller included (each row
also prints its cost per step and the mean WallFollower.step time).

The ray casting, grid marching, clearance and measurement kernels are numba
(sim.lidar, sim.collision), compiled on the first call in a process or loaded
from numba's cache: a short warm-up run precedes the timings, and its wall time
(the first call's JIT compile or cache load) is printed first.

    python -m mpc_wall.sim.bench      or        mpc-wall bench-sim
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from mpc_wall.sim.dynamics import CarState
from mpc_wall.sim.env import SimConfig, Simulator, run_episode
from mpc_wall.sim.lidar import LIDAR_PRESETS, USE_NUMBA
from mpc_wall.sim.scenarios import Scenario, make_scenario
from mpc_wall.sim.world import Scene, SegmentWorld

JITTER_SEGMENTS = 500


def jittered_corridor(n_segments: int = JITTER_SEGMENTS, length: float = 50.0, width: float = 3.0,
                      seed: int = 0) -> Scenario:
    """A 2-wall corridor along +x, length [m], both walls a gentle sine (0.4 m, 20 m period) plus N(0, 3 cm)
    jitter at every vertex, n_segments segments in all; right wall followed, start 1 m off it heading +x."""
    rng = np.random.default_rng(seed)
    per_wall = max(1, n_segments // 2)
    xs = np.linspace(-2.0, length, per_wall + 1)
    curve = 0.4 * np.sin(2.0 * math.pi * xs / 20.0)
    right = SegmentWorld.from_polylines([np.column_stack([xs, curve + rng.normal(0.0, 0.03, xs.size)])])
    left = SegmentWorld.from_polylines([np.column_stack([xs, width + curve + rng.normal(0.0, 0.03, xs.size)])])
    return Scenario(name=f"jitter{right.segments.shape[0] + left.segments.shape[0]}",
                    description=f"jittered sine corridor, {n_segments} segments", scene=Scene(right + left),
                    start=(0.0, 1.0, 0.0), side=-1, desired_distance=1.0, velocity=1.5, followed_wall=right,
                    finish=(length - 5.0, -1.0, length - 5.0, width + 1.0), max_time=40.0)


def _scenario(name: str) -> Scenario:
    return jittered_corridor() if name == "jitter" else make_scenario(name)


def _closed_loop(name: str, preset: str, controller: str, sim_time: float) -> tuple[float, str]:
    scenario = replace(_scenario(name), lidar=LIDAR_PRESETS[preset], max_time=sim_time)
    w0 = time.perf_counter()
    log = run_episode(scenario, controller, SimConfig(seed=0))
    wall = time.perf_counter() - w0
    per_step = wall / log.t.size * 1e6
    note = f"{per_step:6.0f} us/step, WallFollower.step {float(log.latency.mean()) * 1e6:4.0f} us"
    return (log.t[-1] + log.dt) / wall, note


def _plant_only(name: str, preset: str, sim_time: float) -> float:
    scenario = _scenario(name)
    sim = Simulator(scenario.scene, CarState(*scenario.start), SimConfig(lidar=LIDAR_PRESETS[preset]))
    sim.reset()
    n = int(sim_time / sim.dt)
    w0 = time.perf_counter()
    for _ in range(n):
        sim.step(0.0, 1.0)
    return n * sim.dt / (time.perf_counter() - w0)


def warm_up() -> float:
    """Wall time [s] of one scan + clearance on a vector world, a moving box and a map (the kernels' JIT compile,
    or their load from numba's cache, happens here)."""
    w0 = time.perf_counter()
    for name in ("obstacle", "stata"):
        sc = make_scenario(name)
        sim = Simulator(sc.scene, CarState(*sc.start), SimConfig(lidar=LIDAR_PRESETS["hokuyo_ust10lx"]))
        sim.reset()
        sim.step(0.0, 1.0)
    return time.perf_counter() - w0


def run(sim_time: float = 20.0, controller: str = "pd", grid_map: bool = True,
        jitter: bool = True) -> list[tuple[str, float, float, str]]:
    """[(label, factor, target, note)] with factor = simulated s / wall s (note: the per-step cost); the first row
    is the warm-up (factor NaN, note: its wall time)."""
    kernels = "numba kernels" if USE_NUMBA else "numpy (numba not installed)"
    rows = [("first scan + clearance in this process", math.nan, 0.0,
             f"{warm_up() * 1e3:6.0f} ms: {kernels}, JIT compile or cache load")]
    worlds = [("loop_right", "loop_right", sim_time)]
    if jitter:
        worlds.append(("jitter", f"jittered corridor ({JITTER_SEGMENTS} segments)", sim_time))
    if grid_map:
        worlds.append(("stata", "stata (occupancy)", min(sim_time, 10.0)))
    for name, label, t_sim in worlds:
        for preset, target in (("mit_sim", 200.0), ("hokuyo_ust10lx", 50.0)):
            cfg = LIDAR_PRESETS[preset]
            n = cfg.n_beams
            factor, note = _closed_loop(name, preset, controller, t_sim)
            rows.append((f"closed loop, {controller}, {n} beams, {label}", factor,
                         target if name == "loop_right" else 0.0, note))
            factor = _plant_only(name, preset, t_sim)
            rows.append((f"plant only, {n} beams, {label}", factor, 0.0,
                         f"{cfg.period / factor * 1e6:6.0f} us/step"))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mpc-wall bench-sim", description=__doc__.splitlines()[0])
    ap.add_argument("--time", type=float, default=20.0, help="simulated seconds per case [s]")
    ap.add_argument("--controller", default="pd", choices=("pd", "mpc", "pp"))
    ap.add_argument("--no-map", action="store_true", help="skip the occupancy-map cases")
    ap.add_argument("--no-jitter", action="store_true", help=f"skip the {JITTER_SEGMENTS}-segment corridor cases")
    args = ap.parse_args(argv)
    extra = {"jitter": False} if args.no_jitter else {}
    for label, factor, target, note in run(args.time, args.controller, not args.no_map, **extra):
        if math.isnan(factor):
            print(f"{label:62s} [{note}]")
            continue
        goal = f"(target >= {target:.0f}x: {'met' if factor >= target else 'NOT met'})" if target else ""
        print(f"{label:62s} {factor:7.1f}x real time  [{note}] {goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
