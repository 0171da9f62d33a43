"""Solver timing benchmark: `python -m benchmarks.bench_mpc [--mpc-set FIELD=VALUE ...]`.

Prints per-step latency of the full WallFollower.step (perception + reference path + linearise +
solve) median / p99 / max [ms], median / p99 / max iterations, and the closed-loop cost
on the same scenario (benchmarks.scenarios.inside_corner at 1 m/s) for: the corridor MPC (the default
solver, MPCConfig.solver = "piqp"; N in {10, 20, 40}) and the PD law; 100 and 1081 beams. --mpc-set changes
MPCConfig fields of the MPC (e.g. solver='osqp', or for OSQP check_termination=5, adaptive_rho=False).
"""

from __future__ import annotations

import argparse
import ast
import time
from dataclasses import replace

import numpy as np

from benchmarks.scenarios import closed_loop, inside_corner
from mpc_wall.command import SOLVED
from mpc_wall.config import FollowerConfig
from mpc_wall.follower import WallFollower
from mpc_wall.mpc_config import MPCConfig


def run_variant(name: str, n_steps: int, beams: int, duration: float, mpc_set: dict | None = None) -> dict:
    ctrl = "pd" if name == "pd" else "mpc"
    cfg = FollowerConfig(controller=ctrl, velocity=1.0, mpc=MPCConfig(horizon_steps=n_steps, **(mpc_set or {})))
    f = WallFollower(cfg)
    times: list[float] = []
    step = f.step

    def timed(*a, **k):
        t0 = time.perf_counter()
        out = step(*a, **k)
        times.append(time.perf_counter() - t0)
        return out

    f.step = timed  # type: ignore[method-assign]
    sc = replace(inside_corner(), duration=duration)
    run = closed_loop(cfg, sc, n_beams=beams, follower=f)
    t = np.array(times[5:]) * 1e3
    it = np.array([c.iterations for c in run.commands if c.source in SOLVED] or [0])
    it99 = int(np.percentile(it, 99))
    srcs = {c.source for c in run.commands}
    return {"name": name, "N": n_steps if ctrl != "pd" else "-", "beams": beams, "median": np.median(t),
            "p99": np.percentile(t, 99), "max": t.max(), "it_med": int(np.median(it)), "it_p99": it99, "it_max": int(it.max()),
            "cost": run.cost(cfg, 0.025), "mean_e": float(np.mean(np.abs(run.error))), "sources": ",".join(sorted(srcs))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true",
                    help="no effect (it dropped the deleted mpc_v1's slow variants); kept so existing calls still run")
    ap.add_argument("--mpc-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="an MPCConfig field for every MPC variant (Python literal value), repeatable")
    args = ap.parse_args()
    mpc_set = {}
    for item in args.mpc_set:
        field, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--mpc-set needs FIELD=VALUE, got {item!r}")
        try:
            mpc_set[field] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            ap.error(f"--mpc-set {field}: not a Python literal: {value!r}")
    try:
        MPCConfig(**mpc_set)
    except (TypeError, ValueError) as exc:
        ap.error(f"--mpc-set: {exc}")
    duration = 9.0  # the whole corner: a shorter run ends on the straight, where every variant's cost is 0
    rows = []
    for beams in (100, 1081):
        rows.append(run_variant("pd", 20, beams, duration))
        for n in (10, 20, 40):
            rows.append(run_variant("corridor", n, beams, duration, mpc_set))  # the corridor MPC (controller "mpc")
    head = f"{'variant':15s} {'N':>3s} {'beams':>5s} {'med ms':>7s} {'p99 ms':>7s} {'max ms':>7s} " \
           f"{'it med':>6s} {'it p99':>6s} {'it max':>6s} {'cost':>9s} {'mean|e|':>8s}  sources"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['name']:15s} {str(r['N']):>3s} {r['beams']:5d} {r['median']:7.3f} {r['p99']:7.3f} {r['max']:7.2f} "
              f"{r['it_med']:6d} {r['it_p99']:6d} {r['it_max']:6d} {r['cost']:9.4f} {r['mean_e']:8.4f}  {r['sources']}")


if __name__ == "__main__":
    main()
