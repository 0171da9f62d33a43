"""The fault campaign (`mpc-wall faults`) and the safety-stop guarantee test (`mpc-wall stop-test`).

The faults themselves (what goes wrong, how often, deterministically) are sim.faults; this module runs the
scenarios of `mpc-wall compare` with them (sim.env.run_episode(..., faults=...)) and writes the report. Kept
apart from sim.faults so that sim.env can use the injector without importing the campaign that uses sim.env
(no import circle).
"""

from __future__ import annotations

import json
import math
import time
import zlib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.sim.faults import CAMPAIGN_FAULTS, FaultConfig


# ============================================================================ unsafe commands
def unsafe_commands(log, velocity: float, vehicle: VehicleParams | None = None) -> int:
    """Rows of a RunLog whose command is unsafe: non-finite steering or speed, |steering| above the
    vehicle limit, speed above the configured velocity, or below 0 (the follower's and the drive's) except for the
    supervisor's back-up (source "reverse", down to -min(REVERSE_SPEED, velocity))."""
    from mpc_wall.controllers import REVERSE_SPEED

    veh = vehicle or VehicleParams()
    lim = veh.max_steering_angle + 1e-12
    st, cs, ds = (np.asarray(a, dtype=float) for a in (log.cmd_steering, log.cmd_speed, log.drive_speed))
    back = np.asarray(log.source) == "reverse" if len(log.source) == len(cs) else np.zeros(cs.shape, bool)
    floor = np.where(back, -min(REVERSE_SPEED, velocity) - 1e-12, 0.0)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(st) | ~np.isfinite(cs) | ~np.isfinite(ds) | (np.abs(st) > lim)
        bad |= (cs < floor) | (ds < floor) | (cs > velocity + 1e-12) | (ds > velocity + 1e-12)
        bad |= back & ((cs > 0.0) | (ds > 0.0))
    return int(np.count_nonzero(bad))


# ============================================================================ campaign
def campaign_plan(quick: bool) -> list[str]:
    """The campaign's scenarios: those of `mpc-wall compare` (sim.report.plan: suite + grid, or the quick subset)."""
    from mpc_wall.sim.report import plan

    return plan(quick)


def fault_seed(name: str, controller: str, seed: int) -> int:
    """The fault generators' seed of one run (the same for both controllers: same fault draws)."""
    del controller
    return (zlib.crc32(name.encode()) + 7919 * seed) % (2 ** 31)


# ============================================================================ time limit and failure modes
#: a run is simulated up to nominal x (1 + this) so that the allowance below fits; judged at its own limit
LIMIT_HEADROOM = 0.6
LOST_SOURCES = ("scan_lost", "stale_scan")
TIMEOUT_MODES = ("held", "lost_wall", "circling", "stalled", "slowed")
CIRCLE_WINDOW = 10.0  # [s] the heading turning > 2 pi within this long is circling (the loops take > 15 s per turn)


def loss_windows(log) -> list[tuple[float, float]]:
    """The scan-loss windows of a RunLog: (start [s], length [s]) of each run of lost scans."""
    lost = np.isin(np.asarray(log.source, dtype=object).astype(str), LOST_SOURCES)
    if not lost.any():
        return []
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(log.t[a]), float((b - a) * log.dt)) for a, b in zip(starts, ends, strict=True)]


def time_limit(nominal: float, windows: Sequence[tuple[float, float]], velocity: float,
               vehicle: VehicleParams | None = None) -> float:
    """A run's time limit [s]: the scenario's nominal limit plus the downtime its scan losses force.

    A scan loss of length T_w [s] (no scan reaches the follower or the safety check) keeps the car from
    travelling for at most T_w (it is stopped after the scan timeout), plus the time lost braking from the
    scenario's speed v and regaining it at the drive's limits: v / max_decel + v / max_accel (an upper bound:
    braking and accelerating each cost half that against driving on at v). Each window that starts before the
    limit (the limit grows with it) adds T_w + v / max_decel + v / max_accel; nothing else is added."""
    veh = vehicle or VehicleParams()
    per = velocity / veh.max_decel + velocity / veh.max_accel
    limit = float(nominal)
    for start, length in sorted(windows):
        if start < limit:
            limit += length + per
    return limit


def timeout_mode(log, limit: float) -> str:
    """Why a run that reached its limit did not finish, from its last TAIL_WINDOW s before the limit (first that
    applies): "held" (a safety stop for >= HELD_SHARE of it), "lost_wall" (the follower without a wall, "no_wall",
    for >= HELD_SHARE of it), "circling" (the heading turned > 2 pi within the last CIRCLE_WINDOW s), "stalled"
    (moved < STALL_DISTANCE), else "slowed" (moving, but slowed by stops and faults)."""
    from mpc_wall.sim.generalise import HELD_SHARE, STALL_DISTANCE, TAIL_WINDOW

    t = log.t
    tail = (t >= limit - TAIL_WINDOW) & (t < limit)
    if not tail.any():
        return "slowed"
    if float(np.mean(log.safety_stop[tail])) >= HELD_SHARE:
        return "held"
    src = np.asarray(log.source, dtype=object)[tail].astype(str)
    if float(np.mean(src == "no_wall")) >= HELD_SHARE:
        return "lost_wall"
    win = (t >= limit - CIRCLE_WINDOW) & (t < limit)
    heading = np.unwrap(log.theta[win])
    if heading.size and float(np.max(heading) - np.min(heading)) > 2.0 * math.pi:
        return "circling"
    if float(np.sum(np.hypot(np.diff(log.x[tail]), np.diff(log.y[tail])))) < STALL_DISTANCE:
        return "stalled"
    return "slowed"


def run_fault_task(task: tuple) -> dict:
    """Worker: one (scenario, controller, seed[, FaultConfig]) with faults -> a JSON-ready row.

    The run is simulated up to nominal (1 + LIMIT_HEADROOM) and judged at its time limit (`time_limit`: nominal +
    the downtime its scan losses force); every figure of the row is over the scans before that limit, except the
    fault counts and `collision` (over the whole simulated time: a collision after the limit still counts). A run that did not finish by it gets its failure mode (`timeout_mode`)."""
    from mpc_wall.sim.env import SimConfig, run_episode
    from mpc_wall.sim.scenarios import make_scenario

    name, controller, seed = task[:3]
    base = task[3] if len(task) > 3 and task[3] is not None else CAMPAIGN_FAULTS
    scenario = make_scenario(name)
    faults = replace(base, seed=fault_seed(name, controller, seed))
    row = {"scenario": name, "controller": controller, "group": scenario.group, "seed": seed,
           "fault_seed": faults.seed}
    w0 = time.perf_counter()
    nominal = float(scenario.max_time)
    try:
        log = run_episode(scenario, controller, SimConfig(seed=seed + scenario.seed), faults=faults,
                          max_time=nominal * (1.0 + LIMIT_HEADROOM))
    except Exception as exc:  # noqa: BLE001 - a crash is a finding, not a lost campaign
        row.update(error=f"{type(exc).__name__}: {exc}", collision=None, unsafe_commands=None)
        return row
    windows = loss_windows(log)
    limit = min(time_limit(nominal, windows, scenario.velocity), nominal * (1.0 + LIMIT_HEADROOM))
    keep = log.t < limit
    end = log.end_reason
    if end == "finished" and log.finished_at is not None and log.finished_at > limit:
        end = "timeout"
    elif end != "finished" and end != "collision":
        end = "timeout"
    src, cnt = np.unique(np.asarray(log.source, dtype=object)[keep].astype(str), return_counts=True)
    cl = log.clearance[keep]
    clear = cl[np.isfinite(cl)]
    stops = log.safety_stop[keep].astype(int)
    xs, ys = log.x[keep], log.y[keep]
    sub = replace_log(log, keep)
    row.update(
        scans=int(np.count_nonzero(keep)), duration=float(min(limit, log.t[-1] + log.dt)) if log.t.size else 0.0,
        time_limit=limit, nominal_time_limit=nominal, scan_loss_windows=len(windows),
        end_reason=end, collision=bool(log.collided),
        timeout_mode=timeout_mode(log, limit) if end == "timeout" else None,
        min_clearance=float(clear.min()) if clear.size else None,
        unsafe_commands=unsafe_commands(sub, scenario.velocity),
        sources={str(s): int(c) for s, c in zip(src, cnt, strict=True)},
        safety_stops=int(np.count_nonzero(np.diff(np.concatenate([[0], stops])) == 1)),
        safety_stop_scans=int(np.count_nonzero(stops)),
        faults=log.faults, travelled=float(np.sum(np.hypot(np.diff(xs), np.diff(ys)))) if xs.size > 1 else 0.0,
        wall_time=time.perf_counter() - w0)
    return row


class _Rows:
    """The command columns of a RunLog restricted to some rows (what unsafe_commands reads)."""

    def __init__(self, log, keep: np.ndarray) -> None:
        self.cmd_steering = np.asarray(log.cmd_steering)[keep]
        self.cmd_speed = np.asarray(log.cmd_speed)[keep]
        self.drive_speed = np.asarray(log.drive_speed)[keep]
        self.source = np.asarray(log.source)[keep]


def replace_log(log, keep: np.ndarray) -> _Rows:
    """The rows `keep` of a RunLog's commands (for unsafe_commands)."""
    return _Rows(log, keep)


def run_campaign(names: Sequence[str], controllers: Sequence[str], jobs: int, seed: int = 0,
                 faults: FaultConfig | None = None) -> list[dict]:
    import multiprocessing as mp
    import os

    tasks = [(n, c, seed, faults) for n in names for c in controllers]
    if jobs <= 1:
        rows = [run_fault_task(t) for t in tasks]
    else:
        # never fork (see sim.report.run_all): a fork server is started clean and forks only itself
        ctx = mp.get_context("spawn" if os.name == "nt" else "forkserver")
        with ctx.Pool(jobs) as pool:
            rows = list(pool.imap(run_fault_task, tasks))
    return rows


SOURCE_ORDER = ("pd", "front_turn", "no_wall", "mpc", "mpc_wait", "mpc_shifted", "pd_fallback", "stop", "pp", "pp_no_path",
                "free_arc", "reverse", "invalid_scan",
                "no_returns", "scan_lost", "stale_scan")


def totals(rows: list[dict]) -> dict:
    """Campaign totals per controller and overall ("faults_injected": `_faults_injected` summed over the runs;
    "finished": runs that crossed the scenario's finish gate, end_reason "finished"; runs with an error count
    in "runs" and "errors" only)."""
    out: dict = {}
    for key in sorted({r["controller"] for r in rows}) + ["all"]:
        sel = [r for r in rows if key == "all" or r["controller"] == key]
        ok = [r for r in sel if "error" not in r]
        src: dict[str, int] = {}
        fl: dict[str, int] = {}
        for r in ok:
            for s, c in r["sources"].items():
                src[s] = src.get(s, 0) + c
            for k, v in r["faults"].items():
                if isinstance(v, dict):
                    for kk, vv in v.items():
                        fl[f"{k}.{kk}"] = fl.get(f"{k}.{kk}", 0) + vv
                else:
                    fl[k] = fl.get(k, 0) + v
        out[key] = {"runs": len(sel), "errors": len(sel) - len(ok),
                    "collisions": sum(1 for r in ok if r["collision"]),
                    "unsafe_commands": sum(r["unsafe_commands"] for r in ok),
                    "scans": sum(r["scans"] for r in ok), "sources": src, "faults": fl,
                    "safety_stops": sum(r["safety_stops"] for r in ok),
                    "faults_injected": sum(_faults_injected(r["faults"]) for r in ok),
                    "finished": sum(1 for r in ok if r["end_reason"] == "finished"),
                    "timeout_modes": {m: sum(1 for r in ok if r.get("timeout_mode") == m) for m in TIMEOUT_MODES}}
    return out


def _faults_injected(f: dict) -> int:
    """Number of injected fault events of one run (beams, scans, commands; not the per-run steering lag flag)."""
    return (f["beam_dropout"] + f["noise_spike"] + f["sector_blackout_scans"] + f["scan_lost"]
            + sum(f["solver_failure_scans"].values()) + f["delayed_command"])


def write_faults_report(out: Path, rows: list[dict], stop_rows: list[dict], meta: dict) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    tot = totals(rows)
    n_inj = tot["all"]["faults_injected"]
    lines = ["# Fault-injection campaign", ""]
    lines += [f"- {n}" for n in meta.get("notes", [])]
    lines += [f"- faults: `{meta['faults']}`", ""]
    lines += ["## Totals", "", "| controller | runs | scans | faults injected | finished | collisions | unsafe commands "
              "| safety stops | errors |", "|---|---|---|---|---|---|---|---|---|"]
    for k, v in tot.items():
        lines.append(f"| {k} | {v['runs']} | {v['scans']} | {v['faults_injected']} | {v['finished']} | "
                     f"{v['collisions']} | {v['unsafe_commands']} | {v['safety_stops']} | {v['errors']} |")
    lines += ["", "## Runs that did not finish, by failure mode", "",
              "Each run's time limit is the scenario's plus the downtime its scan losses force: per loss window "
              "(start before the limit) its length + v / max_decel + v / max_accel (sim.campaign.time_limit). "
              "Failure mode from the last 5 s before the limit: held (a safety stop >= 50 % of it), lost_wall "
              "(no_wall >= 50 %), circling (heading turned > 2 pi in the last 10 s), stalled (< 0.3 m moved), "
              "slowed (moving).", "",
              "| controller | " + " | ".join(TIMEOUT_MODES) + " |", "|---|" + "---|" * len(TIMEOUT_MODES)]
    for k, v in tot.items():
        if k != "all":
            lines.append(f"| {k} | " + " | ".join(str(v["timeout_modes"][m]) for m in TIMEOUT_MODES) + " |")
    lines += ["", f"Faults injected in total: {n_inj} (beams, scans, commands), by kind:", "",
              "| kind | " + " | ".join(k for k in tot if k != "all") + " | all |", "|---|" + "---|" * len(tot)]
    kinds = sorted({k for v in tot.values() for k in v["faults"]})
    for kind in kinds:
        lines.append(f"| {kind} | " + " | ".join(str(v["faults"].get(kind, 0)) for v in tot.values()) + " |")
    lines += ["", "## Command sources (scans)", "",
              "| controller | " + " | ".join(SOURCE_ORDER) + " |", "|---|" + "---|" * len(SOURCE_ORDER)]
    for k, v in tot.items():
        if k == "all":
            continue
        lines.append(f"| {k} | " + " | ".join(str(v["sources"].get(s, 0)) for s in SOURCE_ORDER) + " |")
    lines += ["", "## Runs", "",
              "| scenario | ctrl | end | limit [s] | collision | min clear [m] | unsafe | stops | faults | sources |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['scenario']} | {r['controller']} | ERROR: {r['error']} ||||||||")
            continue
        src = ", ".join(f"{s} {c}" for s, c in sorted(r["sources"].items(), key=lambda x: -x[1]))
        mc = "-" if r["min_clearance"] is None else f"{r['min_clearance']:.3f}"
        end = r["end_reason"] + (f" ({r['timeout_mode']})" if r.get("timeout_mode") else "")
        lim = f"{r['time_limit']:.1f}" if r.get("time_limit") is not None else "-"
        lines.append(f"| {r['scenario']} | {r['controller']} | {end} | {lim} | {'YES' if r['collision'] else 'no'}"
                     f" | {mc} | {r['unsafe_commands']} | {r['safety_stops']} | {_faults_injected(r['faults'])} "
                     f"| {src} |")
    if stop_rows:
        lines += ["", "## Safety stop guarantee", ""] + stop_table(stop_rows)
    (out / "faults.md").write_text("\n".join(lines) + "\n")
    payload = {**meta, "totals": tot, "faults_injected": n_inj, "runs": rows, "stop_test": stop_rows}
    (out / "faults.json").write_text(json.dumps(payload, indent=1, default=_json_default))
    return payload


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    raise TypeError(type(o))


def campaign(out: str | Path, quick: bool = False, jobs: int = 2, seed: int = 0,
             controllers: Sequence[str] = ("pd", "mpc"), stop_test_too: bool = True) -> dict:
    """The fault campaign (grid + suite, or the quick subset) -> out/faults.md, out/faults.json."""
    names = campaign_plan(quick)
    w0 = time.perf_counter()
    rows = run_campaign(names, controllers, jobs, seed)
    notes = [f"{len(rows)} runs ({', '.join(controllers)}) in {time.perf_counter() - w0:.1f} s on {jobs} "
             f"process(es){' (--quick)' if quick else ' (full: suite + 24-cell grid)'}; sim seed {seed}; "
             "fault seed per run = crc32(scenario) + 7919 seed"]
    stop_rows = stop_test(controllers=controllers) if stop_test_too else []
    meta = {"quick": quick, "seed": seed, "controllers": list(controllers), "notes": notes,
            "faults": repr(CAMPAIGN_FAULTS)}
    return write_faults_report(Path(out), rows, stop_rows, meta)


# ============================================================================ safety stop guarantee
STOP_TEST_SPEEDS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
_CORRIDOR = 3.0          # wall to wall [m]
_BOX_DEPTH = 0.3         # along x [m]


STOP_TEST_OBSTACLES = ("box", "pole")
POLE_WIDTH = 0.02        # the stop test's pole: 2 x 2 cm (SafetyConfig.min_object_width) [m]


def _stop_scenario(speed: float, box_x: float | None, t0: float, t_end: float, obstacle: str = "box",
                   lane_y: float = 1.0):
    """A straight corridor (right wall y = 0, left wall y = 3), the car at y = 1 heading +x; obstacle "box": a
    box across the whole lane (y 0.05 .. 2.95), "pole": a POLE_WIDTH square pole at y = lane_y [m] (the car's
    line), its near face at x = box_x, present from t0 on (None = no obstacle)."""
    from mpc_wall.sim.lidar import LIDAR_PRESETS
    from mpc_wall.sim.scenarios import Scenario
    from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld

    if obstacle not in STOP_TEST_OBSTACLES:
        raise ValueError(f"stop test obstacle must be one of {STOP_TEST_OBSTACLES}, got {obstacle!r}")
    walls = SegmentWorld.from_polylines([[(-3.0, 0.0), (60.0, 0.0)], [(-3.0, _CORRIDOR), (60.0, _CORRIDOR)]])
    movers = ()
    if box_x is not None and obstacle == "box":
        cx, cy = box_x + 0.5 * _BOX_DEPTH, 0.5 * _CORRIDOR
        movers = (MovingBox(path=((t0, cx, cy), (t_end + 10.0, cx, cy)), size=(_BOX_DEPTH, _CORRIDOR - 0.1)),)
    elif box_x is not None:
        cx = box_x + 0.5 * POLE_WIDTH
        movers = (MovingBox(path=((t0, cx, lane_y), (t_end + 10.0, cx, lane_y)), size=(POLE_WIDTH, POLE_WIDTH)),)
    right = SegmentWorld.from_polylines([[(-3.0, 0.0), (60.0, 0.0)]])
    # the pole is seen with the Hokuyo's beams (0.25 deg): the MIT simulator's 100 beams (2.7 deg apart) pass a 2 cm
    # pole beyond w / Delta = 0.42 m without touching it, no check on returns can stop for it there. Noise-free as
    # the box test's sensor (with the Hokuyo's 1 cm noise the PD wanders by ~0.04 rad at 4 m/s and the swept zone
    # meets the side wall before the pole appears: the test would not start at speed)
    kw = {"lidar": replace(LIDAR_PRESETS["hokuyo_ust10lx"], noise_std=0.0)} if obstacle == "pole" else {}
    return Scenario(f"stop_v{speed:.1f}", "an obstacle appears across the lane at the stopping distance",
                    Scene(walls, movers), (0.0, 1.0, 0.0), -1, 1.0, speed, right, max_time=t_end, **kw)


def stop_run(controller: str, speed: float, obstacle: str = "box") -> dict:
    """The obstacle (a box across the lane, or a 2 cm pole on the car's line) appears at the first scan at or
    after t0 (the car at `speed` for >= 1 s) with its near face exactly stopping.distance(speed) ahead of the
    front bumper; the run goes on until the car has stood still for 1 s. Returns the margins."""
    from mpc_wall.sim.collision import Footprint
    from mpc_wall.sim.env import SimConfig, follower_config, run_episode
    from mpc_wall.sim.world import Scene, SegmentWorld

    veh = VehicleParams()
    t_acc = speed / veh.max_accel
    t0 = round(t_acc + 1.0, 3)
    t_end = t0 + speed / veh.max_decel + 2.0
    probe = _stop_scenario(speed, None, t0, t_end, obstacle)
    fcfg = follower_config(probe, controller, veh)
    stopping = fcfg.safety.stopping
    d_stop = stopping.distance(speed)
    free = run_episode(probe, controller, SimConfig(seed=0), max_time=t0 + 0.1)
    k0 = int(np.searchsorted(free.t, t0 - 1e-9))
    t_scan = float(free.t[k0])
    bumper_x = float(free.x[k0] + veh.front_overhang * math.cos(free.theta[k0]))
    v0 = float(free.speed[k0])
    box_x = bumper_x + d_stop
    scen = _stop_scenario(speed, box_x, t_scan - 1e-6, t_end, obstacle, lane_y=float(free.y[k0]))
    log = run_episode(scen, controller, SimConfig(seed=0, stop_on_collision=True))
    assert np.allclose(log.x[:k0 + 1], free.x[:k0 + 1]), "the run before the box must not depend on it"
    fp = Footprint(veh)
    box_only = Scene(SegmentWorld(scen.scene.movers[0].segments_at(t_scan)))
    after = np.arange(k0, log.t.size)
    gaps = np.array([fp.clearance(np.array([log.x[k], log.y[k], log.theta[k]]), box_only, 0.0) for k in after])
    stops = np.flatnonzero(log.safety_stop[k0:])
    k_stop = k0 + int(stops[0]) if stops.size else None
    moving = np.flatnonzero(log.speed[k0:] > 1e-6)
    k_still = k0 + int(moving[-1]) + 1 if moving.size else k0
    # what the car needs: detection within one scan period after the box is within d(v) + actuation latency +
    # braking at the drive's limit (first-order, as the stopping model)
    dt = log.dt
    need = speed * (dt + 0.02) + speed * speed / (2.0 * veh.max_decel)
    return {"controller": controller, "speed": speed, "obstacle": obstacle, "speed_at_t0": v0,
            "stopping_distance": d_stop,
            "t0": t_scan, "detect_delay": (float(log.t[k_stop]) - t_scan) if k_stop is not None else None,
            "stop_reason": log.safety_reason[k_stop] if k_stop is not None else None,
            "stopped_after": float(log.t[k_still] - t_scan) if k_still < log.t.size else None,
            "travelled_after": float(np.hypot(log.x[-1] - log.x[k0], log.y[-1] - log.y[k0])),
            "final_clearance": float(gaps[-1]), "min_clearance": float(gaps.min()),
            "margin_predicted": d_stop - need, "contact": bool(log.collided or gaps.min() <= 0.0),
            "stopped": bool(log.speed[-1] <= 1e-6), "sources_after": sorted(set(log.source[k0:]))}


def stop_test(speeds: Sequence[float] = STOP_TEST_SPEEDS, controllers: Sequence[str] = ("pd", "mpc"),
              obstacles: Sequence[str] = STOP_TEST_OBSTACLES) -> list[dict]:
    return [stop_run(c, v, o) for o in obstacles for c in controllers for v in speeds]


def stop_table(rows: list[dict]) -> list[str]:
    lines = ["Obstacle (a box across the lane, or a 2 x 2 cm pole on the car's line) appearing exactly d(v) ahead of "
             "the front bumper, the car at v, straight along a wall; safety check last; d(v) = stopping model of the "
             "follower's SafetyConfig. margin = final bumper clearance [m]; predicted = d(v) - v (T_scan + 20 ms) - "
             "v^2 / (2 max_decel).", "",
             "| ctrl | v [m/s] | v at t0 | d(v) [m] | detect [s] | reason | stopped after [s] | final clearance [m] | "
             "min clearance [m] | predicted [m] | contact | obstacle |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        det = "-" if r["detect_delay"] is None else f"{r['detect_delay']:.3f}"
        sa = "-" if r["stopped_after"] is None else f"{r['stopped_after']:.3f}"
        lines.append(f"| {r['controller']} | {r['speed']:.1f} | {r['speed_at_t0']:.3f} | {r['stopping_distance']:.3f} |"
                     f" {det} | {r['stop_reason']} | {sa} | {r['final_clearance']:.3f} | {r['min_clearance']:.3f} | "
                     f"{r['margin_predicted']:.3f} | {'YES' if r['contact'] else 'no'} | {r.get('obstacle', 'box')} |")
    return lines


__all__ = ["campaign", "loss_windows", "stop_run", "stop_table", "stop_test", "time_limit", "timeout_mode",
           "unsafe_commands"]
