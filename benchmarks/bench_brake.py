"""Braking-steering cost: `python -m benchmarks.bench_brake`.

Prints the time of one `safety.monitor.brake_steering` call [ms] (median / max of 50) on 1081-beam scans of two
worlds, at 1 / 2 / 3 / 4 m/s, the command full lock left (its braking path collides at speed) and straight:
a corridor 3 m wide with a wall across 1.8 m ahead (walls ahead and both sides), and the same with a box
0.3 m x 0.3 m ahead-left only (few points within reach). The README's figures come from here.
"""

from __future__ import annotations

import math
import time

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.safety import SafetyConfig
from mpc_wall.safety.monitor import brake_steering


def _corridor(angles: np.ndarray, half_width: float = 1.5, ahead: float = 1.8) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        side = np.where(np.abs(np.sin(angles)) > 1e-9, half_width / np.abs(np.sin(angles)), np.inf)
        front = np.where(np.cos(angles) > 1e-9, ahead / np.cos(angles), np.inf)
    return np.minimum(side, front)


def _box(angles: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    best = np.full(angles.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for xe in (x0, x1):
            t = xe / c
            best = np.where((t > 0) & (t * s >= y0) & (t * s <= y1), np.minimum(best, t), best)
        for ye in (y0, y1):
            t = ye / s
            best = np.where((t > 0) & (t * c >= x0) & (t * c <= x1), np.minimum(best, t), best)
    return best


def main() -> int:
    car, cfg = VehicleParams(), SafetyConfig()
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    worlds = {"corridor + wall ahead": _corridor(angles), "box ahead-left": _box(angles, 0.6, 0.9, 0.3, 0.6)}
    print("| world | speed [m/s] | command [rad] | held [rad] | median [ms] | max [ms] |")
    print("|---|---|---|---|---|---|")
    for name, r in worlds.items():
        ok = np.isfinite(r)
        x = r[ok] * np.cos(angles[ok]) + car.lidar_x  # LiDAR frame -> rear-axle frame
        y = r[ok] * np.sin(angles[ok])
        for v in (1.0, 2.0, 3.0, 4.0):
            for command in (car.max_steering_angle, 0.0):
                times = []
                held = None
                for _ in range(50):
                    t0 = time.perf_counter()
                    held = brake_steering(x, y, v, command, 0.0, car, cfg)
                    times.append(time.perf_counter() - t0)
                ms = 1e3 * np.array(times)
                shown = "-" if held is None else f"{held:.3f}"
                print(f"| {name} | {v:.1f} | {command:.2f} | {shown} | {np.median(ms):.2f} | {ms.max():.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
