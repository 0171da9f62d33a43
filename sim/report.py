"""The MPC-vs-PD comparison: run the suite and the grid in parallel, write the report.

Outputs in the chosen directory:
    report.md      summary tables (suite: one row per scenario and controller; grid:
                   mean |error| per cell, FAIL where the safety stop fired, the car
                   collided or did not finish)
    results.json   every metric of every run (sim.metrics.summarise), plus settings
    plots/         path_<scenario>.png (world + both controllers' paths),
                   error_<scenario>.png (true distance error over time),
                   grid_error_<controller>.png, grid_failures.png (heat maps)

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


def write_markdown(path: Path, results: list[dict], controllers: Sequence[str], notes: list[str]) -> None:
    from mpc_wall.sim.metrics import GRADER_ALPHA, POST_WINDOW, SETTLE_TOL

    lines = ["# MPC vs PD wall following: offline comparison", ""]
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


def _draw_world(ax, scenario, bbox=None) -> None:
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
        ax.scatter(x, y, s=0.3, c="k", marker=".", linewidths=0)
    else:
        seg = scene.static.segments
        ax.plot(np.stack([seg[:, 0], seg[:, 2]]), np.stack([seg[:, 1], seg[:, 3]]), "k-", lw=1.2)
    for m in scene.movers:
        p = np.asarray(m.path)
        ax.plot(p[:, 1], p[:, 2], "m:", lw=1)
        ax.plot(p[0, 1], p[0, 2], "ms", ms=5)
    for g in scenario.gates:
        ax.plot([g[0], g[2]], [g[1], g[3]], color="0.7", ls="--", lw=0.8)
    if scenario.finish is not None:
        f = scenario.finish
        ax.plot([f[0], f[2]], [f[1], f[3]], color="g", ls="--", lw=1)
    if scenario.finish_area is not None:
        cx, cy, r = scenario.finish_area
        a = np.linspace(0.0, 2.0 * math.pi, 73)
        ax.plot(cx + r * np.cos(a), cy + r * np.sin(a), color="g", ls="--", lw=1)


_COLORS = {"pd": "tab:blue", "mpc": "tab:red"}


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
        traced = [r for r in runs if r["trace"]]
        if not traced:
            continue
        xs = np.concatenate([r["trace"]["x"] for r in traced])
        ys = np.concatenate([r["trace"]["y"] for r in traced])
        pad = 3.0
        bbox = (xs.min() - pad, ys.min() - pad, xs.max() + pad, ys.max() + pad)
        fig, ax = plt.subplots(figsize=(7, 6))
        _draw_world(ax, scenario, bbox if scenario.scene.is_grid else None)
        for r in traced:
            c = r["metrics"]["controller"]
            tr = r["trace"]
            ax.plot(tr["x"], tr["y"], color=_COLORS.get(c, "k"), lw=1.4, label=c)
            stop = np.asarray(tr["stop"], dtype=bool)
            if stop.any():
                ax.plot(np.asarray(tr["x"])[stop], np.asarray(tr["y"])[stop], "x", color=_COLORS.get(c, "k"), ms=4)
        ax.plot(*scenario.start[:2], "ko", ms=4)
        if scenario.scene.is_grid:
            ax.set_xlim(bbox[0], bbox[2])
            ax.set_ylim(bbox[1], bbox[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{name}: rear-axle path (x = safety stop)")
        ax.legend(loc="best")
        fig.tight_layout()
        fig.savefig(plots / f"path_{name}.png", dpi=110)
        plt.close(fig)
        if scenario.group == "grid":
            continue
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for r in traced:
            c = r["metrics"]["controller"]
            e = np.array([np.nan if v is None else v for v in r["trace"]["error"]], dtype=float)
            ax.plot(r["trace"]["t"], e, color=_COLORS.get(c, "k"), lw=1, label=c)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("true distance error [m]")
        ax.set_title(f"{name}: error over time")
        ax.legend(loc="best")
        fig.tight_layout()
        fig.savefig(plots / f"error_{name}.png", dpi=110)
        plt.close(fig)
    _grid_plots(plots, [r["metrics"] for r in results if r["metrics"].get("group") == "grid"], plt)


def _grid_plots(plots: Path, grid: list[dict], plt) -> None:
    if not grid:
        return
    ds = sorted({m["desired_distance"] for m in grid})
    vs = sorted({m["velocity"] for m in grid})
    controllers = sorted({m["controller"] for m in grid})
    fail = np.full((len(controllers), len(ds), len(vs)), np.nan)
    for ci, c in enumerate(controllers):
        err = np.full((len(ds), len(vs)), np.nan)
        for m in grid:
            if m["controller"] != c:
                continue
            i, j = ds.index(m["desired_distance"]), vs.index(m["velocity"])
            err[i, j] = m.get("mean_abs_error") if m.get("mean_abs_error") is not None else np.nan
            fail[ci, i, j] = 1.0 if m.get("failed") else 0.0
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        im = ax.imshow(err, origin="lower", cmap="viridis", aspect="auto")
        for i in range(len(ds)):
            for j in range(len(vs)):
                txt = "" if np.isnan(err[i, j]) else f"{err[i, j]:.2f}"
                if fail[ci, i, j] == 1.0:
                    txt += "\nFAIL"
                ax.text(j, i, txt, ha="center", va="center", color="w", fontsize=8)
        ax.set_xticks(range(len(vs)), [f"{v:g}" for v in vs])
        ax.set_yticks(range(len(ds)), [f"{d:g}" for d in ds])
        ax.set_xlabel("speed [m/s]")
        ax.set_ylabel("desired distance [m]")
        ax.set_title(f"front-turn grid, {c}: mean abs error [m]")
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        fig.savefig(plots / f"grid_error_{c}.png", dpi=110)
        plt.close(fig)
    fig, axes = plt.subplots(1, len(controllers), figsize=(4.5 * len(controllers), 4), squeeze=False)
    for ci, c in enumerate(controllers):
        ax = axes[0, ci]
        ax.imshow(fail[ci], origin="lower", cmap="RdYlGn_r", vmin=0, vmax=1, aspect="auto")
        ax.set_xticks(range(len(vs)), [f"{v:g}" for v in vs])
        ax.set_yticks(range(len(ds)), [f"{d:g}" for d in ds])
        ax.set_xlabel("speed [m/s]")
        ax.set_ylabel("desired distance [m]")
        ax.set_title(f"{c}: failures (red)")
    fig.tight_layout()
    fig.savefig(plots / "grid_failures.png", dpi=110)
    plt.close(fig)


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
