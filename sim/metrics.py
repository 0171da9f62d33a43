"""Run metrics from ground-truth geometry (never the controller's own estimate).

Per scan k (period dt [s]):
    e_k = true LiDAR -> followed-wall distance - desired      [m]  (sim.env.true_wall_distance)
Summary:
    mean |e|, RMS e, max |e| [m]; cumulative error  sum |e_k| dt  [m s] (the seed's grid figure)
    post-corner error: mean |e| over POST_WINDOW s after each corner gate is crossed [m]
    settling time: time after the gate until |e| stays <= SETTLE_TOL to the next gate / the end [s]
    minimum clearance of the body [m], collision, safety-stop count (rising edges), stopped time [s]
    completion: finish gate crossed or end area entered (or time limit survived when the scenario has
                neither), no collision
    steering rate  (delta_k - delta_{k-1}) / dt of the ACTUAL wheel angle [rad/s]: RMS and max
    lateral jerk   d/dt (v^2 tan(delta) / L) [m/s^3]: RMS
    controller latency: wall-clock time of WallFollower.step [ms]: mean, p95, max; MPC solve time [ms]

MIT RSS grader (its wall-follower test): per scan, dist_k = mean |y| of the
noise-free scan points on the followed side with 0 < x < 1.5 m (laser frame);
    loss  = mean_k |dist_k - desired|   [m]
    score = 1 / (1 + (alpha loss)^2)     alpha = GRADER_ALPHA [1/m]
alpha sets how quickly the score falls with the loss: with alpha = 1 / m a loss of
0.1 m scores 0.990 and 1 m scores 0.5. The grader's own alpha is not in the seed
material; GRADER_ALPHA is this project's choice and is reported with every score.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.sim.env import RunLog
from mpc_wall.sim.scenarios import Scenario

POST_WINDOW = 3.0   # [s]
SETTLE_TOL = 0.10   # [m]
GRADER_ALPHA = 1.0  # [1/m]


def _f(x: float) -> float | None:
    """JSON-safe float (None for nan/inf)."""
    x = float(x)
    return x if math.isfinite(x) else None


def settling_time(t: np.ndarray, abs_err: np.ndarray, t0: float, t1: float, tol: float = SETTLE_TOL) -> float:
    """Time [s] after t0 until |e| stays <= tol up to t1 (inf if it never settles)."""
    win = (t >= t0) & (t <= t1) & np.isfinite(abs_err)
    if not win.any():
        return math.inf
    tw, ew = t[win], abs_err[win]
    bad = np.nonzero(ew > tol)[0]
    if bad.size == 0:
        return 0.0
    last = bad[-1]
    if last == tw.shape[0] - 1:
        return math.inf
    return float(tw[last + 1] - t0)


def summarise(log: RunLog, scenario: Scenario, vehicle: VehicleParams | None = None) -> dict:
    """All metrics of one run as a JSON-ready dict."""
    veh = vehicle or VehicleParams()
    dt = log.dt
    t = log.t
    e = log.true_distance - scenario.desired_distance
    ae = np.abs(e)
    fin = np.isfinite(ae)
    out: dict = {
        "scenario": scenario.name,
        "group": scenario.group,
        "controller": log.controller,
        "desired_distance": scenario.desired_distance,
        "velocity": scenario.velocity,
        "duration": _f(t[-1] + dt if t.size else 0.0),
        "end_reason": log.end_reason,
        "distance_travelled": _f(log.travelled),
    }
    out["mean_abs_error"] = _f(ae[fin].mean()) if fin.any() else None
    out["rms_error"] = _f(math.sqrt(float(np.mean(e[fin] ** 2)))) if fin.any() else None
    out["max_abs_error"] = _f(ae[fin].max()) if fin.any() else None
    out["cumulative_abs_error"] = _f(float(ae[fin].sum() * dt))

    # corners
    gate_t = [g for g in log.gate_times if math.isfinite(g)]
    post, settle = [], []
    t_last = float(t[-1]) if t.size else 0.0
    for k, g in enumerate(gate_t):
        nxt = gate_t[k + 1] if k + 1 < len(gate_t) else t_last
        win = (t >= g) & (t <= g + POST_WINDOW) & fin
        post.append(float(ae[win].mean()) if win.any() else math.nan)
        settle.append(settling_time(t, ae, g, nxt))
    out["corners_total"] = int(scenario.gates.shape[0])
    out["corners_passed"] = len(gate_t)
    out["post_corner_error"] = _f(np.nanmean(post)) if post and np.isfinite(post).any() else None
    out["settling_time"] = _f(max(settle)) if settle else None
    out["settling_times"] = [_f(s) for s in settle]

    # safety
    stops = log.safety_stop
    rising = int(np.count_nonzero(stops[1:] & ~stops[:-1]) + (1 if stops.size and stops[0] else 0))
    out["safety_stops"] = rising
    out["stopped_time"] = _f(float(stops.sum() * dt))
    reasons = Counter(r for r, s in zip(log.safety_reason, stops, strict=True) if s and r != "hold")
    out["safety_reasons"] = dict(reasons)
    out["min_clearance"] = _f(log.clearance.min()) if log.clearance.size else None
    out["collision"] = bool(log.collided)
    if scenario.finish is not None or scenario.finish_area is not None:
        completed = log.end_reason == "finished"
    else:
        completed = (log.end_reason == "timeout" and log.travelled >= scenario.min_travel)
    out["completed"] = bool(completed and not log.collided)
    out["finish_time"] = _f(log.finished_at)

    # smoothness
    if t.size > 2:
        rate = np.diff(log.steering) / dt
        out["steering_rate_rms"] = _f(math.sqrt(float(np.mean(rate ** 2))))
        out["steering_rate_max"] = _f(np.abs(rate).max())
        a_lat = log.speed ** 2 * np.tan(log.steering) / veh.wheelbase
        jerk = np.diff(a_lat) / dt
        out["lateral_jerk_rms"] = _f(math.sqrt(float(np.mean(jerk ** 2))))
        cmd_rate = np.diff(log.cmd_steering) / dt
        out["cmd_steering_rate_rms"] = _f(math.sqrt(float(np.mean(cmd_rate ** 2))))
    else:
        out.update(steering_rate_rms=None, steering_rate_max=None, lateral_jerk_rms=None, cmd_steering_rate_rms=None)

    lat = log.latency * 1e3
    out["latency_ms_mean"] = _f(lat.mean()) if lat.size else None
    out["latency_ms_p95"] = _f(np.percentile(lat, 95)) if lat.size else None
    out["latency_ms_max"] = _f(lat.max()) if lat.size else None
    out["solve_ms_mean"] = _f(log.solve_time.mean() * 1e3) if lat.size else None
    out["solve_ms_max"] = _f(log.solve_time.max() * 1e3) if lat.size else None

    # MIT grader
    gd = log.grader_distance
    gfin = np.isfinite(gd)
    loss = float(np.mean(np.abs(gd[gfin] - scenario.desired_distance))) if gfin.any() else math.nan
    out["grader_loss"] = _f(loss)
    out["grader_score"] = _f(1.0 / (1.0 + (GRADER_ALPHA * loss) ** 2)) if math.isfinite(loss) else None
    out["grader_alpha"] = GRADER_ALPHA

    n = max(len(log.source), 1)
    out["sources"] = {k: round(v / n, 4) for k, v in sorted(Counter(log.source).items())}
    # an expected stop (someone steps in front) is met by the safety stop or by the controller
    # bringing the car to rest by itself before the safety layer has to (the MPC plans that stop)
    moving = np.flatnonzero(log.speed > 0.5)
    halted = bool(moving.size and np.any(np.abs(log.speed[moving[0]:]) < 0.05))
    out["planned_stop"] = bool(halted and rising == 0)
    stop_wrong = (rising == 0 and not halted) if scenario.expect_stop else (rising > 0)
    out["failed"] = bool(log.collided or not out["completed"] or stop_wrong)
    return out
