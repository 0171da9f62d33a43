"""The MPC-vs-PD comparison: run the suite and the grid in parallel, write the report.

Outputs in the chosen directory:
    report.md      the verdict first (`verdict`: which controller wins each metric and by how
                   much, where the MPC loses to the PD, why from the law shares and the
                   failure modes), then the tables (suite: one row per scenario and
                   controller; grid: mean |error| per cell, FAIL where the safety stop
                   fired, the car collided or did not finish)
    results.json   every metric of every run (sim.metrics.summarise), plus settings
    plots/         path_<scenario>.png (world + both controllers' paths),
                   error_<scenario>.png (true distance error over time),
                   grid_error_<controller>.png (heat maps on one colour scale for all
                   controllers), grid_failures.png

Runs are independent processes (multiprocessing, one task per scenario x
controller); each worker builds its scenario by name, so nothing heavy is pickled.
`compare_world` writes the same outputs for the controllers on one given Scenario
(one's own map or world file: `mpc-wall compare --map/--world`; the Scenario is pickled).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from mpc_wall.command import SOLVED
from mpc_wall.sim.scenarios import GRID_DISTANCES, GRID_SPEEDS, QUICK_SUITE, SUITE, grid_name, grid_names, make_scenario

QUICK_GRID = ((0.5, 1.0), (0.5, 2.0), (1.0, 1.0), (1.5, 2.0))
_TRACE_POINTS = 1500


def mpc_status() -> tuple[bool, str]:
    """Can the MPC be built and stepped? -> (available, reason)."""
    try:
        from mpc_wall import FollowerConfig, WallFollower

        follower = WallFollower(FollowerConfig(controller="mpc"))
        n = 100
        a = -2.355 + 4.71 / (n - 1) * np.arange(n)
        with np.errstate(divide="ignore"):
            r = np.where(np.sin(a) < -1e-3, -1.0 / np.sin(a), np.inf)
        follower.step(r, -2.355, 4.71 / (n - 1), 0.0)
    except Exception as exc:  # noqa: BLE001 - any failure means "not available"
        return False, f"{type(exc).__name__}: {exc}"
    return True, "ok"


def run_result(log, scenario, wall: float | None = None, vehicle=None) -> dict:
    """A finished RunLog -> {"metrics": sim.metrics.summarise (+ wall_time [s] and realtime_factor when the
    episode's wall-clock time `wall` is given), "trace": the path and error, thinned to <= _TRACE_POINTS}.
    vehicle: the run's VehicleParams (lateral jerk uses its wheelbase; None = the MIT racecar)."""
    from mpc_wall.sim.metrics import summarise

    m = summarise(log, scenario, vehicle)
    if wall is not None:
        m["wall_time"] = wall
        m["realtime_factor"] = (m["duration"] or 0.0) / wall if wall > 0 else None
    step = max(1, math.ceil(log.t.size / _TRACE_POINTS))
    err = log.true_distance - scenario.desired_distance
    trace = {"t": log.t[::step].tolist(), "x": log.x[::step].tolist(), "y": log.y[::step].tolist(),
             "error": [v if math.isfinite(v) else None for v in err[::step].tolist()],
             "stop": log.safety_stop[::step].astype(int).tolist()}
    return {"metrics": m, "trace": trace}


def run_scenario(scenario, controller: str, seed: int = 0, name: str | None = None, settings=None) -> dict:
    """Run one scenario (a Scenario) -> {"metrics": ..., "trace": ...}; a failing run gives error metrics
    (named `name`, default scenario.name) and no trace. settings: a sim.env.RunSettings (vehicle, plant,
    real-time solver cap); None = the suite's defaults."""
    from mpc_wall import WallFollower
    from mpc_wall.sim.env import RunSettings, SimConfig, run_episode

    if settings is not None and not isinstance(settings, RunSettings):
        raise ValueError(f"run_scenario: settings must be a RunSettings or None, got {settings!r}")
    w0 = time.perf_counter()
    vehicle = None
    try:
        if settings is None:
            log = run_episode(scenario, controller, SimConfig(seed=seed + scenario.seed))
        else:
            cfg = settings.sim_config(seed + scenario.seed)
            vehicle = cfg.vehicle
            follower = WallFollower(settings.follower_config(scenario, controller))
            log = run_episode(scenario, controller, cfg, follower=follower)
    except Exception as exc:  # noqa: BLE001 - one broken run must not sink the report
        return {"metrics": {"scenario": name or scenario.name, "controller": controller, "group": scenario.group,
                            "error": f"{type(exc).__name__}: {exc}", "failed": True,
                            "desired_distance": scenario.desired_distance, "velocity": scenario.velocity},
                "trace": None}
    return run_result(log, scenario, time.perf_counter() - w0, vehicle)


def run_task(task: tuple[str, str, int]) -> dict:
    """Worker: run one (scenario, controller, seed) -> {"metrics": ..., "trace": ...}."""
    name, controller, seed = task
    return run_scenario(make_scenario(name), controller, seed, name)


def plan(quick: bool, scenarios: Sequence[str] | None = None, grid: bool = True) -> list[str]:
    if scenarios:
        return list(scenarios)
    names = list(QUICK_SUITE if quick else SUITE)
    if grid:
        names += ([grid_name(d, v) for d, v in QUICK_GRID] if quick else grid_names())
    return names


def run_all(names: Iterable[str], controllers: Sequence[str], jobs: int, seed: int = 0,
            progress: bool = True) -> list[dict]:
    tasks = [(n, c, seed) for n in names for c in controllers]
    results: list[dict] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc="runs", unit="run")
    if jobs <= 1:
        for task in tasks:
            results.append(run_task(task))
            if bar:
                bar.update()
    else:
        # never fork: a process that has threads (rclpy/DDS in the test session, BLAS pools) can deadlock
        # its forked children; a fork server is started clean and forks only itself
        ctx = mp.get_context("spawn" if os.name == "nt" else "forkserver")
        with ctx.Pool(jobs) as pool:
            for res in pool.imap_unordered(run_task, tasks):
                results.append(res)
                if bar:
                    bar.update()
    if bar:
        bar.close()
    order = {t: i for i, t in enumerate((n, c) for n, c, _ in tasks)}
    results.sort(key=lambda r: order[(r["metrics"]["scenario"], r["metrics"]["controller"])])
    return results


# -- writing ------------------------------------------------------------------------
def _fmt(v, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


_SUITE_COLUMNS = (
    ("mean_abs_error", "mean abs e [m]"), ("rms_error", "RMS e [m]"), ("max_abs_error", "max abs e [m]"),
    ("post_corner_error", "post-corner [m]"), ("settling_time", "settle [s]"), ("min_clearance", "min clear [m]"),
    ("safety_stops", "stops"), ("collision", "collision"), ("completed", "done"),
    ("steering_rate_rms", "steer rate RMS [rad/s]"), ("lateral_jerk_rms", "lat jerk RMS [m/s^3]"),
    ("latency_ms_mean", "latency [ms]"), ("grader_score", "grader"),
)


# -- the verdict ----------------------------------------------------------------------
#: the suite metrics the verdict judges: (key, label, unit, better: "lower" | "higher", tie [unit]: differences
#: up to this (or up to TIE_REL of the larger value) are a tie)
VERDICT_METRICS = (
    ("mean_abs_error", "mean |error|", "m", "lower", 0.002),
    ("rms_error", "RMS error", "m", "lower", 0.002),
    ("max_abs_error", "max |error|", "m", "lower", 0.005),
    ("post_corner_error", "post-corner error", "m", "lower", 0.002),
    ("settling_time", "settling time", "s", "lower", 0.05),
    ("min_clearance", "minimum clearance", "m", "higher", 0.005),
    ("safety_stops", "safety stops per run", "", "lower", 0.5),
    ("steering_rate_rms", "steering rate RMS", "rad/s", "lower", 0.01),
    ("lateral_jerk_rms", "lateral jerk RMS", "m/s^3", "lower", 0.05),
    ("latency_ms_mean", "controller latency (mean)", "ms", "lower", 0.05),
    ("grader_score", "grader score", "", "higher", 0.002),
)
TIE_REL = 0.05
#: grid cells with a desired distance up to this are the "small d" cells of the verdict [m]
SMALL_D = 0.5


def _num(m: Mapping, key: str) -> float | None:
    v = m.get(key)
    if v is None or isinstance(v, bool) or "error" in m:
        return None
    return float(v)


def _unit(v: float, unit: str, digits: int = 3) -> str:
    return f"{v:.{digits}f}" + (f" {unit}" if unit else "")


def _compare(a: float, b: float, better: str, tie: float) -> int:
    """+1 when a is better than b, -1 when worse, 0 for a tie."""
    if abs(a - b) <= max(tie, TIE_REL * max(abs(a), abs(b))):
        return 0
    return (1 if a < b else -1) if better == "lower" else (1 if a > b else -1)


def _by_how_much(a: float, b: float) -> str:
    """a relative to b: '6.2x lower', '12 % higher'."""
    word = "lower" if a < b else "higher"
    lo, hi = min(abs(a), abs(b)), max(abs(a), abs(b))
    if hi == 0:
        return "equal"
    return (f"{hi / lo:.1f}x" if lo > 0 and hi / lo >= 1.5 else f"{100.0 * abs(a - b) / hi:.0f} %") + f" {word}"


def _ratio(a: float, b: float, better: str, tie: float, name_a: str, name_b: str) -> str:
    """'MPC 6.2x lower than PD' style: a's value relative to b's."""
    if _compare(a, b, better, tie) == 0:
        return f"{name_a} and {name_b} even (within the tie tolerance)"
    good = _compare(a, b, better, tie) > 0
    return f"{name_a} {_by_how_much(a, b)} than {name_b}" + ("" if good else " (worse)")


def _law_shares(runs: Sequence[Mapping]) -> dict[str, float]:
    """Share of scans per command source over runs, weighted by run duration (~ scans)."""
    tot: dict[str, float] = {}
    weight = 0.0
    for m in runs:
        w = float(m.get("duration") or 0.0)
        for k, v in (m.get("sources") or {}).items():
            tot[k] = tot.get(k, 0.0) + w * v
        weight += w
    return {k: v / weight for k, v in sorted(tot.items(), key=lambda kv: -kv[1])} if weight > 0 else {}


def _shares_text(shares: Mapping[str, float], limit: int = 4) -> str:
    items = [f"{k} {100.0 * v:.0f} %" for k, v in shares.items() if v >= 0.005][:limit]
    return ", ".join(items) or "none"


def _others(m: Mapping, primary: str) -> dict[str, float]:
    """The run's command sources other than the controller's own law (fraction of scans)."""
    return {k: v for k, v in sorted((m.get("sources") or {}).items(), key=lambda kv: -kv[1])
            if k != primary and v >= 0.005}


def _failure(m: Mapping) -> str:
    if "error" in m:
        return f"{m['scenario']} (crashed: {m['error']})"
    if m.get("collision"):
        why = "collision"
    elif m.get("safety_stops") and not m.get("planned_stop"):
        reasons = ", ".join(m.get("safety_reasons") or {})
        why = f"{m['safety_stops']} safety stop(s)" + (f", zone {reasons}" if reasons else "")
        if not m.get("completed"):
            why += f", {m.get('end_reason') or 'not finished'}"
    elif not m.get("completed"):
        why = f"not finished ({m.get('end_reason') or '?'})"
    else:
        why = "expected stop not made"
    return f"{m['scenario']} ({why})"


def verdict(results: Sequence[Mapping], controllers: Sequence[str]) -> list[str]:
    """The report's lead: plain sentences computed from the runs' metrics (results: run_scenario's dicts or
    bare metrics dicts). First, when both the MPC and the PD ran (over the suite scenarios both ran): on how many
    metrics the MPC is better / worse, where it wins most and why, every metric and scenario where it is worse
    than the PD and why, the law shares (which command source answered the scans); then every controller's
    failed runs with their failure mode, the grid (all cells and the small-d ones); last, per metric of
    VERDICT_METRICS, the winner over the suite scenarios every controller ran (mean over them, and in how many
    scenarios each is best)."""
    ms = [r["metrics"] if "metrics" in r else r for r in results]
    ctrls = [c for c in controllers if any(m["controller"] == c for m in ms)]
    suite = [m for m in ms if m.get("group") != "grid"]
    grid = [m for m in ms if m.get("group") == "grid"]
    lines: list[str] = []
    if not ctrls:
        return ["- No runs."]
    by = {(m["scenario"], m["controller"]): m for m in suite}
    names = list(dict.fromkeys(m["scenario"] for m in suite))
    common = [n for n in names if all((n, c) in by and "error" not in by[n, c] for c in ctrls)]
    both = "mpc" in ctrls and "pd" in ctrls
    if len(ctrls) == 1:
        lines.append(f"- Only **{ctrls[0]}** ran: nothing to compare; its figures are in the tables below.")

    # per metric: the winner over the scenarios every controller ran; the MPC-vs-PD part over theirs
    per_metric: list[str] = []
    if len(ctrls) > 1 and common:
        judged, per_metric = _judge(by, common, ctrls, both)
        per_metric = [f"Per metric over the {len(common)} suite scenario(s) every controller ran (mean over them; "
                      f"'best in' counts the scenarios where each controller is best, ties within "
                      f"{100 * TIE_REL:.0f} % or the metric's tolerance):", "", *per_metric]
    elif len(ctrls) > 1:
        per_metric = ["No suite scenario ran (without an error) with every controller: no per-metric winner."]
    pair = [n for n in names if all((n, c) in by and "error" not in by[n, c] for c in ("mpc", "pd"))] if both else []
    if pair:
        lines += _mpc_vs_pd(by, pair, _judge(by, pair, ["mpc", "pd"], True)[0], suite)
    elif both:
        lines.append("- No suite scenario ran with both the MPC and the PD.")

    # failure modes, every controller
    fails = {c: [m for m in ms if m["controller"] == c and (m.get("failed") or "error" in m)] for c in ctrls}
    lines.append("- **Failed runs** (collision, timeout or a wrong safety stop): " + "; ".join(
        f"{c} {len(f)} of {sum(1 for m in ms if m['controller'] == c)}"
        + (": " + ", ".join(_failure(m) for m in f) if f else "") for c, f in fails.items()) + ".")
    if grid:
        lines += _grid_verdict(grid, ctrls)
    if per_metric:
        lines += ["", *per_metric]
    return lines


def _judge(by: Mapping, rows_all: Sequence[str], ctrls: Sequence[str], both: bool) -> tuple[dict, list[str]]:
    """Per metric of VERDICT_METRICS over the scenarios rows_all -> ({key: (label, unit, better, tie, rows,
    mean per controller, winner or None for a tie)}, one sentence per metric)."""
    judged: dict[str, tuple] = {}
    out: list[str] = []
    for key, label, unit, better, tie in VERDICT_METRICS:
        rows = [n for n in rows_all if all(_num(by[n, c], key) is not None for c in ctrls)]
        if not rows:
            continue
        mean = {c: float(np.mean([_num(by[n, c], key) for n in rows])) for c in ctrls}
        wins = dict.fromkeys([*ctrls, "tie"], 0)
        for n in rows:
            vals = {c: _num(by[n, c], key) for c in ctrls}
            best = min(vals.values()) if better == "lower" else max(vals.values())
            top = [c for c in ctrls if _compare(vals[c], best, better, tie) == 0]
            wins[top[0] if len(top) == 1 else "tie"] += 1
        order = sorted(ctrls, key=lambda c: mean[c] if better == "lower" else -mean[c])
        win = order[0]
        even = [c for c in order if _compare(mean[c], mean[win], better, tie) == 0]
        head = ("even: " + ", ".join(f"**{c}**" for c in even)) if len(even) > 1 else f"**{win}** wins"
        digits = 2 if key == "safety_stops" else 3
        vals = ", ".join(f"{c} {_unit(mean[c], unit, digits)}" for c in order)
        counts = ", ".join(f"{c} {wins[c]}" for c in [*ctrls, "tie"])
        line = f"- **{label}** ({better} is better): {head} ({vals}; best in: {counts} of {len(rows)})"
        if both:
            line += f"; {_ratio(mean['mpc'], mean['pd'], better, tie, 'MPC', 'PD')}"
        out.append(line + ".")
        judged[key] = (label, unit, better, tie, rows, mean, None if len(even) > 1 else win)
    return judged, out


def _mpc_vs_pd(by: Mapping, common: Sequence[str], judged: Mapping, suite: Sequence[Mapping]) -> list[str]:
    """The MPC-vs-PD part of the verdict: wins, losses and why."""
    lines: list[str] = []
    win_keys = [k for k, j in judged.items() if _compare(j[5]["mpc"], j[5]["pd"], j[2], j[3]) > 0]
    lose_keys = [k for k, j in judged.items() if _compare(j[5]["mpc"], j[5]["pd"], j[2], j[3]) < 0]
    tie_keys = [k for k in judged if k not in win_keys and k not in lose_keys]
    lines.append(f"- **MPC vs PD** over {len(common)} scenario(s): the MPC is better on {len(win_keys)} of "
                 f"{len(judged)} metrics ({', '.join(judged[k][0] for k in win_keys) or 'none'}), worse on "
                 f"{len(lose_keys)} ({', '.join(judged[k][0] for k in lose_keys) or 'none'}), even on "
                 f"{len(tie_keys)} ({', '.join(judged[k][0] for k in tie_keys) or 'none'}).")
    # where it wins most: the mean-|error| gaps
    gaps = []
    for n in common:
        a, b = _num(by[n, "mpc"], "mean_abs_error"), _num(by[n, "pd"], "mean_abs_error")
        if a is not None and b is not None and _compare(a, b, "lower", 0.002) > 0:
            gaps.append((b - a, n, a, b))
    if gaps:
        gaps.sort(reverse=True)
        lines.append("- **Where the MPC wins most** (mean |error|, MPC vs PD): " + ", ".join(
            f"{n} {a:.3f} vs {b:.3f} m ({_by_how_much(a, b)})"
            for _, n, a, b in gaps[:3]) + ".")
        pd_heur = [(n, _others(by[n, "pd"], "pd")) for _, n, _, _ in gaps[:3]]
        pd_heur = [(n, o) for n, o in pd_heur if o]
        if pd_heur:
            lines.append("  Why: there the PD's own law is not what steers: " + "; ".join(
                f"{n}: {_shares_text(o)} of its scans" for n, o in pd_heur)
                + " (front_turn = full lock away from a wall ahead, no_wall = seeking a lost wall, free_arc = the"
                  " supervisor's way out after the car got nowhere for 2 s); the MPC plans "
                  "through the corner on the wall model instead.")
    # where it is worse: every metric x scenario
    worse = []
    for key, (label, unit, bt, tie, rows, _mean, _w) in judged.items():
        items = []
        for n in rows:
            a, b = _num(by[n, "mpc"], key), _num(by[n, "pd"], key)
            if _compare(a, b, bt, tie) < 0:
                items.append((n, a, b))
        if items:
            worse.append((key, label, unit, items, len(rows)))
    if worse:
        lines.append("- **Where the MPC is worse than the PD**:")
        for key, label, unit, items, n_rows in worse:
            if len(items) > 4:
                a = float(np.mean([i[1] for i in items]))
                b = float(np.mean([i[2] for i in items]))
                txt = (f"in {len(items)} of {n_rows} scenarios (mean there MPC {_unit(a, unit)} vs PD "
                       f"{_unit(b, unit)})")
            else:
                txt = ", ".join(f"{n} ({_unit(a, unit)} vs {_unit(b, unit)})" for n, a, b in items)
            lines.append(f"  - {label}: {txt}{_why_worse(key, by, items)}")
    else:
        lines.append("- **Where the MPC is worse than the PD**: on no metric of any scenario (beyond the tie "
                     "tolerance).")
    # law shares and the MPC's fallbacks
    mpc_runs = [m for m in suite if m["controller"] == "mpc" and "error" not in m]
    pd_runs = [m for m in suite if m["controller"] == "pd" and "error" not in m]
    ms, ps = _law_shares(mpc_runs), _law_shares(pd_runs)
    fresh = sum(ms.get(k, 0.0) for k in SOLVED)  # (a wait for a person: a fresh QP solution too)
    fb = {k: v for k, v in ms.items() if k not in SOLVED}
    txt = (f"- **Law shares** over the suite (scans, weighted by run length): MPC {_shares_text(ms)}; PD "
           f"{_shares_text(ps)}. The MPC answered {100.0 * fresh:.1f} % of its scans with a fresh QP solution")
    if fb:
        where = sorted(((sum(v for k, v in (m.get('sources') or {}).items() if k != 'mpc'), m["scenario"])
                        for m in mpc_runs), reverse=True)
        where = [f"{n} {100.0 * v:.0f} %" for v, n in where if v >= 0.005][:3]
        txt += f"; the rest ({_shares_text(fb)}) mostly on {', '.join(where) or 'no scenario'}"
    lines.append(txt + ".")
    return lines


def _why_worse(key: str, by: Mapping, items: Sequence[tuple]) -> str:
    """A reason for an MPC loss, from the runs (law shares, latency), or ''."""
    if key == "min_clearance":
        ft = [(n, by[n, "pd"].get("sources", {}).get("front_turn", 0.0)) for n, _, _ in items]
        ft = [(n, v) for n, v in ft if v >= 0.005]
        corners = [n for n, _, _ in items if (by[n, "mpc"].get("corners_total") or 0) > 0]
        if ft:
            return (". Why: the PD turns away early at full lock with its front-turn law ("
                    + ", ".join(f"{n}: front_turn {100.0 * v:.0f} % of its scans" for n, v in ft)
                    + "); the MPC holds the desired distance into the corner and passes closer to the wall ahead"
                    + (" (corner scenarios: " + ", ".join(corners) + ")" if corners else "") + ".")
        return "."
    if key.startswith("latency"):
        p95 = [(by[n, "mpc"].get("latency_ms_p95"), by[n, "pd"].get("latency_ms_p95")) for n, _, _ in items]
        p95 = [(a, b) for a, b in p95 if a is not None and b is not None]
        tail = (f"; p95 MPC {max(a for a, _ in p95):.2f} ms vs PD {max(b for _, b in p95):.2f} ms (worst scenario)"
                if p95 else "")
        return f". Why: a QP (linearisation + the QP solver) per scan against a closed-form law{tail}."
    if key in ("mean_abs_error", "rms_error", "max_abs_error", "post_corner_error", "settling_time"):
        fbs = []
        for n, _, _ in items:
            o = _others(by[n, "mpc"], "mpc")
            if o:
                fbs.append(f"{n}: {_shares_text(o)}")
        return (". The MPC's fallbacks there: " + "; ".join(fbs) + ".") if fbs else "."
    return "."


def _grid_verdict(grid: Sequence[Mapping], ctrls: Sequence[str]) -> list[str]:
    cells = {(m["desired_distance"], m["velocity"], m["controller"]): m for m in grid}
    keys = sorted({(d, v) for d, v, _ in cells})
    lines = []
    fails = {c: [k for k in keys if (m := cells.get((*k, c))) and (m.get("failed") or "error" in m)] for c in ctrls}
    lines.append(f"- **Front-turn grid** ({len(keys)} cells of d x v): failed cells " + "; ".join(
        f"{c} {len(f)}" + (" (" + ", ".join(f"d {d:g} v {v:g}" for d, v in f) + ")" if f else "")
        for c, f in fails.items()) + ".")
    if "mpc" in ctrls and "pd" in ctrls:
        pairs = []
        for d, v in keys:
            a, b = cells.get((d, v, "mpc")), cells.get((d, v, "pd"))
            if a and b and _num(a, "mean_abs_error") is not None and _num(b, "mean_abs_error") is not None:
                pairs.append((d, v, a["mean_abs_error"], b["mean_abs_error"]))
        if pairs:
            better = [p for p in pairs if _compare(p[2], p[3], "lower", 0.002) > 0]
            worse = [p for p in pairs if _compare(p[2], p[3], "lower", 0.002) < 0]
            ratios = [b / a for _, _, a, b in pairs if a > 0]
            txt = (f"  MPC vs PD, mean |error|: MPC lower in {len(better)} of {len(pairs)} cells, higher in "
                   f"{len(worse)}" + (f"; median PD / MPC ratio {float(np.median(ratios)):.1f}" if ratios else ""))
            if worse:
                txt += ("; the MPC is worse at " + ", ".join(f"d {d:g} v {v:g} ({a:.3f} vs {b:.3f} m)"
                                                           for d, v, a, b in worse))
            lines.append(txt + ".")
            small = [p for p in pairs if p[0] <= SMALL_D + 1e-9]
            if small:
                sb = [p for p in small if _compare(p[2], p[3], "lower", 0.002) > 0]
                sw = [p for p in small if _compare(p[2], p[3], "lower", 0.002) < 0]
                sf = {c: [k for k in fails[c] if k[0] <= SMALL_D + 1e-9] for c in ("mpc", "pd")}
                lines.append(f"  Small d (<= {SMALL_D:g} m, {len(small)} cells): MPC lower error in {len(sb)}, "
                             f"higher in {len(sw)}; failed: MPC {len(sf['mpc'])}, PD {len(sf['pd'])}"
                             + (" (the MPC's: " + ", ".join(f"d {d:g} v {v:g}: {_failure(cells[d, v, 'mpc'])}"
                                                            for d, v in sf["mpc"]) + ")" if sf["mpc"] else "")
                             + ".")
    return lines


def write_markdown(path: Path, results: list[dict], controllers: Sequence[str], notes: list[str]) -> None:
    from mpc_wall.sim.metrics import GRADER_ALPHA, POST_WINDOW, SETTLE_TOL

    lines = ["# MPC vs PD wall following: offline comparison", "", "## Verdict", ""]
    lines += verdict(results, controllers)
    lines += ["", "## Runs and definitions", ""]
    lines += [f"- {n}" for n in notes]
    lines += [f"- errors are ground truth (LiDAR to the followed wall from the world geometry); post-corner = mean "
              f"abs error over {POST_WINDOW:g} s after each corner gate; settle = time until abs error stays "
              f"<= {SETTLE_TOL:g} m; grader = MIT RSS score 1/(1+(alpha loss)^2), alpha = {GRADER_ALPHA:g} 1/m", ""]
    suite = [r["metrics"] for r in results if r["metrics"].get("group") != "grid"]
    if suite:
        lines += ["## Scenario suite" if all(m.get("group") == "suite" for m in suite) else "## Runs", ""]
        head = ["scenario", "ctrl"] + [h for _, h in _SUITE_COLUMNS]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for m in suite:
            if "error" in m:
                lines.append(f"| {m['scenario']} | {m['controller']} | ERROR: {m['error']} |")
                continue
            row = [m["scenario"], m["controller"]] + [_fmt(m.get(k)) for k, _ in _SUITE_COLUMNS]
            lines.append("| " + " | ".join(row) + " |")
        lines += ["", "Command sources (fraction of scans):", ""]
        for m in suite:
            if "sources" in m:
                src = ", ".join(f"{k} {v:.2f}" for k, v in m["sources"].items())
                lines.append(f"- {m['scenario']} / {m['controller']}: {src}; end: {m['end_reason']}")
        lines.append("")
    grid = [r["metrics"] for r in results if r["metrics"].get("group") == "grid"]
    if grid:
        lines += ["## Front-turn grid (seed report 3.3)", "",
                  "Mean abs error [m] / cumulative abs error [m s]; FAIL = safety stop fired, collision or not "
                  "finished (reason in brackets).", ""]
        ds = sorted({m["desired_distance"] for m in grid})
        vs = sorted({m["velocity"] for m in grid})
        for c in controllers:
            cells = {(m["desired_distance"], m["velocity"]): m for m in grid if m["controller"] == c}
            lines += [f"### {c}", "", "| d [m] \\ v [m/s] | " + " | ".join(f"{v:g}" for v in vs) + " |",
                      "|" + "---|" * (len(vs) + 1)]
            for d in ds:
                row = [f"{d:g}"]
                for v in vs:
                    m = cells.get((d, v))
                    if m is None:
                        row.append("")
                    elif "error" in m:
                        row.append("ERROR")
                    elif m["failed"]:
                        why = ("collision" if m["collision"] else "stop" if m["safety_stops"] else "unfinished")
                        row.append(f"FAIL ({why}) {_fmt(m['mean_abs_error'], 2)}")
                    else:
                        row.append(f"{_fmt(m['mean_abs_error'], 3)} / {_fmt(m['cumulative_abs_error'], 2)}")
                lines.append("| " + " | ".join(row) + " |")
            n_fail = sum(1 for m in cells.values() if m.get("failed"))
            lines += ["", f"{c}: {n_fail} of {len(cells)} cells failed.", ""]
    plots = sorted(p.name for p in (path.parent / "plots").glob("*.png"))
    if plots:
        lines += ["## Plots", ""] + [f"- [plots/{p}](plots/{p})" for p in plots]
    path.write_text("\n".join(lines) + "\n")


#: legend entries of the path plots
LEGEND_WALLS, LEGEND_CELLS = "walls", "occupied cells (edge)"
LEGEND_GATE, LEGEND_FINISH, LEGEND_END_AREA = "corner gate", "finish line", "end area"
LEGEND_START, LEGEND_PERSON = "start", "person / box (path, start)"


def legend_stop(controller: str) -> str:
    """The legend entry of a controller's safety-stop marks."""
    return f"{controller}: safety stop"


def _draw_world(ax, scenario, bbox=None, labels: bool = False) -> None:
    """The world, its movers, gates, finish line and end area; labels=True names each once for a legend."""
    def lab(text: str) -> str | None:
        return text if labels else None

    scene = scenario.scene
    if scene.is_grid:
        from scipy.ndimage import binary_dilation

        grid = scene.static
        occ = grid.occupied
        edge = occ & binary_dilation(~occ)
        j, i = np.nonzero(edge)
        x, y = grid.cell_center(i, j)
        if bbox is not None:
            keep = (x > bbox[0]) & (x < bbox[2]) & (y > bbox[1]) & (y < bbox[3])
            x, y = x[keep], y[keep]
        ax.scatter(x, y, s=0.3, c="k", marker=".", linewidths=0, label=lab(LEGEND_CELLS))
    else:
        seg = scene.static.segments
        for k in range(seg.shape[0]):
            ax.plot([seg[k, 0], seg[k, 2]], [seg[k, 1], seg[k, 3]], "k-", lw=1.2,
                    label=lab(LEGEND_WALLS) if k == 0 else None)
    for k, m in enumerate(scene.movers):
        p = np.asarray(m.path)
        ax.plot(p[:, 1], p[:, 2], "m:", lw=1, marker="s", ms=5, markevery=[0],
                label=lab(LEGEND_PERSON) if k == 0 else None)
    for k, g in enumerate(scenario.gates):
        ax.plot([g[0], g[2]], [g[1], g[3]], color="0.6", ls="--", lw=0.8, label=lab(LEGEND_GATE) if k == 0 else None)
    if scenario.finish is not None:
        f = scenario.finish
        ax.plot([f[0], f[2]], [f[1], f[3]], color="g", ls="--", lw=1.2, label=lab(LEGEND_FINISH))
    if scenario.finish_area is not None:
        cx, cy, r = scenario.finish_area
        a = np.linspace(0.0, 2.0 * math.pi, 73)
        ax.plot(cx + r * np.cos(a), cy + r * np.sin(a), color="g", ls="-.", lw=1.2, label=lab(LEGEND_END_AREA))


def _world_extent(scenario, traced: Sequence[Mapping]) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) [m] to draw: the paths, the start and the finish marks with 3 m around them; for a
    vector world also its walls (an occupancy map is cropped to the paths: its file may cover a building)."""
    xs = [np.asarray(r["trace"]["x"], dtype=float) for r in traced] + [np.array([scenario.start[0]])]
    ys = [np.asarray(r["trace"]["y"], dtype=float) for r in traced] + [np.array([scenario.start[1]])]
    if scenario.finish is not None:
        xs.append(np.array(scenario.finish)[[0, 2]])
        ys.append(np.array(scenario.finish)[[1, 3]])
    if scenario.finish_area is not None:
        cx, cy, r = scenario.finish_area
        xs.append(np.array([cx - r, cx + r]))
        ys.append(np.array([cy - r, cy + r]))
    x, y = np.concatenate(xs), np.concatenate(ys)
    pad = 3.0
    x0, y0, x1, y1 = x.min() - pad, y.min() - pad, x.max() + pad, y.max() + pad
    if not scenario.scene.is_grid:
        seg = scenario.scene.static.segments
        if seg.size:
            x0, x1 = min(x0, seg[:, [0, 2]].min() - 0.5), max(x1, seg[:, [0, 2]].max() + 0.5)
            y0, y1 = min(y0, seg[:, [1, 3]].min() - 0.5), max(y1, seg[:, [1, 3]].max() + 0.5)
    return float(x0), float(y0), float(x1), float(y1)


def figure_size(width: float, height: float, long_side: float = 9.0, short_min: float = 2.5) -> tuple[float, float]:
    """Figure size [in] whose plot area has the world's aspect (width x height [m]): the long side long_side,
    the short one in proportion but at least short_min (an equal-aspect axes then leaves margins, which
    savefig's bbox_inches='tight' crops)."""
    if width >= height:
        return long_side, max(short_min, long_side * height / width)
    return max(short_min, long_side * width / height), long_side


def path_figure(scenario, runs: Sequence[Mapping], plt):
    """The world and each traced run's rear-axle path, its safety-stop marks and the start -> (fig, ax); the
    figure has the world's aspect and a legend that names every mark drawn."""
    traced = [r for r in runs if r.get("trace")]
    bbox = _world_extent(scenario, traced)
    w, h = bbox[2] - bbox[0], bbox[3] - bbox[1]
    wide = w > 2.0 * h
    fig, ax = plt.subplots(figsize=figure_size(w, h))
    _draw_world(ax, scenario, bbox if scenario.scene.is_grid else None, labels=True)
    for r in traced:
        c = r["metrics"]["controller"]
        tr = r["trace"]
        ax.plot(tr["x"], tr["y"], color=_COLORS.get(c, "k"), lw=1.4, label=f"{c} path")
        stop = np.asarray(tr["stop"], dtype=bool)
        if stop.any():
            ax.plot(np.asarray(tr["x"])[stop], np.asarray(tr["y"])[stop], "x", color=_COLORS.get(c, "k"), ms=5,
                    ls="none", label=legend_stop(c))
    ax.plot(*scenario.start[:2], "ko", ms=5, ls="none", label=LEGEND_START)
    ax.set_xlim(bbox[0], bbox[2])
    ax.set_ylim(bbox[1], bbox[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{scenario.name}: rear-axle paths")
    if wide:  # a long, narrow world: the legend below it
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=4, fontsize=8, frameon=False)
    else:
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8)
    return fig, ax


def error_figure(name: str, runs: Sequence[Mapping], plt):
    """True distance error over time of each traced run -> (fig, ax)."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for r in runs:
        if not r.get("trace"):
            continue
        c = r["metrics"]["controller"]
        e = np.array([np.nan if v is None else v for v in r["trace"]["error"]], dtype=float)
        ax.plot(r["trace"]["t"], e, color=_COLORS.get(c, "k"), lw=1, label=c)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("true distance error [m]")
    ax.set_title(f"{name}: error over time")
    ax.legend(loc="best")
    return fig, ax


_COLORS = {"pd": "tab:blue", "mpc": "tab:red", "pp": "tab:green"}


def _save(fig, path: Path, plt) -> None:
    fig.savefig(path, dpi=110, bbox_inches="tight")  # nothing clipped: the box holds every label and legend
    plt.close(fig)


def write_plots(out: Path, results: list[dict], scenarios: Mapping | None = None) -> None:
    """Path, error and grid plots into out/plots; scenarios: name -> Scenario to draw (default: make_scenario)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    by_name: dict[str, list[dict]] = {}
    for r in results:
        by_name.setdefault(r["metrics"]["scenario"], []).append(r)
    for name, runs in by_name.items():
        scenario = scenarios[name] if scenarios and name in scenarios else make_scenario(name)
        if not any(r["trace"] for r in runs):
            continue
        fig, _ = path_figure(scenario, runs, plt)
        _save(fig, plots / f"path_{name}.png", plt)
        if scenario.group == "grid":
            continue
        fig, _ = error_figure(name, runs, plt)
        _save(fig, plots / f"error_{name}.png", plt)
    grid = [r["metrics"] for r in results if r["metrics"].get("group") == "grid"]
    for c, fig in grid_error_figures(grid, plt).items():
        _save(fig, plots / f"grid_error_{c}.png", plt)
    if grid:
        _save(grid_failure_figure(grid, plt), plots / "grid_failures.png", plt)


def _grid_axes(grid: Sequence[Mapping]) -> tuple[list, list, list]:
    ds = sorted({m["desired_distance"] for m in grid})
    vs = sorted({m["velocity"] for m in grid})
    controllers = list(dict.fromkeys(m["controller"] for m in grid))
    return ds, vs, controllers


def grid_error_scale(grid: Sequence[Mapping]) -> tuple[float, float]:
    """(vmin, vmax) [m] of the grid heat maps: one scale for every controller, 0 to the largest cell's mean
    |error| of any of them (so a 3x difference shows as one)."""
    errs = [m["mean_abs_error"] for m in grid if m.get("mean_abs_error") is not None]
    top = max(errs) if errs else 1.0
    return 0.0, float(top) if top > 0 else 1.0


def grid_error_figures(grid: Sequence[Mapping], plt) -> dict:
    """controller -> the heat map of its mean |error| per (d, v) cell, all on grid_error_scale's one scale
    (the colour bar says so); FAIL marks the failed cells."""
    if not grid:
        return {}
    ds, vs, controllers = _grid_axes(grid)
    vmin, vmax = grid_error_scale(grid)
    cmap = plt.get_cmap("viridis")
    figs = {}
    for c in controllers:
        err = np.full((len(ds), len(vs)), np.nan)
        fail = np.zeros((len(ds), len(vs)), dtype=bool)
        for m in grid:
            if m["controller"] != c:
                continue
            i, j = ds.index(m["desired_distance"]), vs.index(m["velocity"])
            err[i, j] = m["mean_abs_error"] if m.get("mean_abs_error") is not None else np.nan
            fail[i, j] = bool(m.get("failed") or "error" in m)
        fig, ax = plt.subplots(figsize=(1.2 * len(vs) + 3.0, 0.7 * len(ds) + 2.0))
        im = ax.imshow(err, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
        for i in range(len(ds)):
            for j in range(len(vs)):
                txt = "" if np.isnan(err[i, j]) else f"{err[i, j]:.2f}"
                if fail[i, j]:
                    txt += "\nFAIL"
                light = not np.isnan(err[i, j]) and (err[i, j] - vmin) / (vmax - vmin) > 0.6
                ax.text(j, i, txt, ha="center", va="center", color="k" if light else "w", fontsize=8)
        ax.set_xticks(range(len(vs)), [f"{v:g}" for v in vs])
        ax.set_yticks(range(len(ds)), [f"{d:g}" for d in ds])
        ax.set_xlabel("speed [m/s]")
        ax.set_ylabel("desired distance [m]")
        ax.set_title(f"front-turn grid, {c}: mean abs error [m]")
        bar = fig.colorbar(im, ax=ax)
        bar.set_label(f"mean abs error [m]; one scale for {', '.join(controllers)} ({vmin:g} - {vmax:.2f} m)")
        figs[c] = fig
    return figs


def grid_failure_figure(grid: Sequence[Mapping], plt):
    """Failed (red) and passed (green) cells of each controller side by side -> fig."""
    ds, vs, controllers = _grid_axes(grid)
    fig, axes = plt.subplots(1, len(controllers), figsize=(4.5 * len(controllers), 4), squeeze=False)
    for ci, c in enumerate(controllers):
        fail = np.full((len(ds), len(vs)), np.nan)
        for m in grid:
            if m["controller"] == c:
                fail[ds.index(m["desired_distance"]), vs.index(m["velocity"])] = float(bool(m.get("failed")
                                                                                           or "error" in m))
        ax = axes[0, ci]
        ax.imshow(fail, origin="lower", cmap="RdYlGn_r", vmin=0, vmax=1, aspect="auto")
        ax.set_xticks(range(len(vs)), [f"{v:g}" for v in vs])
        ax.set_yticks(range(len(ds)), [f"{d:g}" for d in ds])
        ax.set_xlabel("speed [m/s]")
        ax.set_ylabel("desired distance [m]")
        ax.set_title(f"{c}: failures (red)")
    fig.tight_layout()
    return fig


def _world_task(task: tuple) -> dict:
    """Worker of compare_world: (Scenario, controller, seed, RunSettings) -> run_scenario's result."""
    scenario, controller, seed, settings = task
    return run_scenario(scenario, controller, seed, settings=settings)


def compare_world(out: str | Path, scenario, controllers: Sequence[str] | None = None, settings=None,
                  jobs: int = 2, seed: int = 0, progress: bool = True, notes: Sequence[str] = ()) -> dict:
    """The controllers (default pd and, if it works, mpc) on one scenario, e.g. one's own map or world file
    (`mpc-wall compare --map/--world`): out/report.md, results.json and plots/ as `compare` writes them.
    settings: a sim.env.RunSettings (None = the defaults); notes: extra lines for the report's head."""
    from mpc_wall.sim.env import RunSettings

    settings = settings if settings is not None else RunSettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    notes = list(notes)
    if controllers is None:
        ok, why = mpc_status()
        controllers = ["pd", "mpc"] if ok else ["pd"]
        if not ok:
            notes.append(f"MPC not available ({why}); PD only")
    tasks = [(scenario, c, seed, settings) for c in controllers]
    w0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc="runs", unit="run")
    results: list[dict] = []
    if jobs <= 1 or len(tasks) == 1:
        for task in tasks:
            results.append(_world_task(task))
            if bar:
                bar.update()
    else:  # never fork (see run_all); the Scenario is pickled to the workers
        ctx = mp.get_context("spawn" if os.name == "nt" else "forkserver")
        with ctx.Pool(min(jobs, len(tasks))) as pool:
            for res in pool.imap(_world_task, tasks):
                results.append(res)
                if bar:
                    bar.update()
    if bar:
        bar.close()
    wall = time.perf_counter() - w0
    notes.append(f"{len(results)} runs ({', '.join(controllers)}) on {scenario.name!r} in {wall:.1f} s on "
                 f"{min(jobs, len(tasks))} process(es); vehicle {settings.vehicle}, plant {settings.plant}, "
                 f"{'real-time MPC cap' if settings.realtime else 'MPC cap lifted (deterministic)'}")
    write_plots(out, results, {scenario.name: scenario})
    write_markdown(out / "report.md", results, controllers, notes)
    payload = {"controllers": list(controllers), "quick": False, "seed": seed, "notes": notes,
               "world": {"name": scenario.name, "description": scenario.description,
                         "start": list(scenario.start), "end_area": scenario.finish_area,
                         "time_limit": scenario.max_time, "side": scenario.side, "velocity": scenario.velocity,
                         "desired_distance": scenario.desired_distance, "vehicle": settings.vehicle,
                         "plant": settings.plant, "realtime": settings.realtime},
               "runs": [r["metrics"] for r in results]}
    (out / "results.json").write_text(json.dumps(payload, indent=1, allow_nan=False))
    return payload


def report_plan(path: str | Path) -> set[tuple[str, str]] | None:
    """The (scenario, controller) runs of the report in directory `path` (its results.json); None when there
    is none. Raises ValueError when results.json exists but cannot be read as a report."""
    f = Path(path) / "results.json"
    if not f.exists():
        return None
    try:
        runs = json.loads(f.read_text())["runs"]
        return {(str(m["scenario"]), str(m["controller"])) for m in runs}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{f} is not a report's results.json ({type(exc).__name__}: {exc})") from None


def compare(out: str | Path, quick: bool = False, jobs: int = 2, scenarios: Sequence[str] | None = None,
            controllers: Sequence[str] | None = None, grid: bool = True, progress: bool = True,
            seed: int = 0, notes: Sequence[str] = ()) -> dict:
    """Run the comparison and write report.md, results.json and plots/ into out (notes: extra lines for the
    report's head)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    notes = list(notes)
    if controllers is None:
        ok, why = mpc_status()
        controllers = ["pd", "mpc"] if ok else ["pd"]
        if not ok:
            notes.append(f"MPC not available ({why}); PD only")
    names = plan(quick, scenarios, grid)
    w0 = time.perf_counter()
    results = run_all(names, controllers, jobs, seed, progress)
    wall = time.perf_counter() - w0
    notes.append(f"{len(results)} runs ({', '.join(controllers)}) in {wall:.1f} s on {jobs} process(es)"
                 f"{' (--quick)' if quick else ''}; grid distances {GRID_DISTANCES} m x speeds {GRID_SPEEDS} m/s"
                 f" (quick: {QUICK_GRID})")
    write_plots(out, results)
    write_markdown(out / "report.md", results, controllers, notes)
    payload = {"controllers": list(controllers), "quick": quick, "seed": seed, "notes": notes,
               "runs": [r["metrics"] for r in results]}
    (out / "results.json").write_text(json.dumps(payload, indent=1, allow_nan=False))
    return payload
