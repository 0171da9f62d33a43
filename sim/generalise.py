"""The generalisation suite: `mpc-wall generalise`.

The built-in scenarios are a dozen hand-made cases, all started parallel to the wall at the desired distance on a
kinematic plant; a controller tuned on them has learnt them. This suite measures what a user meets instead: worlds
drawn by `sim.generator` (corridors, textured walls, race tracks, people and boxes, routes in the Stata map), each
run from a random start, on two plants, with two LiDARs mounted anywhere on the body, at random speeds and desired
distances. Every draw is seeded and deterministic (`plan`).

One run (a `RunSpec`) = world (family, seed) x plant x start x speed v [m/s] x desired distance d [m] x vehicle
preset x LiDAR preset, mount, noise and dropouts x occupancy-map or vector representation x controller. The same draws go to every
controller, so their rows pair up.

Outcome of a run (`classify`), first that applies:
    finished        the finish gate crossed after min_travel, no collision
    collision       the body touched an obstacle while the car moved
    struck          the body was touched while the car stood (speed <= STRUCK_SPEED at both ends of the step of
                    the first contact): a
                    person walked into the stopped car (the simulator's people keep to their schedule, they do
                    not yield); counted apart from collisions, never as finished
    circling        the heading turned more than 2 pi beyond what the route needs (`loops` below)
    held            the safety stop held the car for most (>= HELD_SHARE) of the last TAIL_WINDOW s
    stalled         the car moved less than STALL_DISTANCE m in the last TAIL_WINDOW s
    timeout         time limit while moving
A run also ends early once the car has stood still for MAX_STANDSTILL s (longer than any person stands in the
lane: it will not finish); it is then held or stalled by the rules above.
`loops` (a flag, counted also for finished runs): with theta(t) the car's unwrapped heading and psi(s) the route's
unwrapped tangent angle at the car's progress s(t) along the route (projected, searched forward from the previous
projection), max_t |(theta(t) - theta(0)) - (psi(s(t)) - psi(s(0)))| > 2 pi [rad].

Error: e_k = true LiDAR -> followed-wall distance - d [m] (ground truth, `sim.env`), counted from ERROR_FROM s after
the start (the approach from a random start 0.3-3 m off is not tracking error) on every scan after that; a run's
mean |e| and the p95 of |e| over all such scans of a controller's runs are reported.

Modes: deterministic (default: the solver's wall-clock cap lifted to sim.env.SIM_SOLVER_TIME_LIMIT, max_iter still
bounds, results repeat exactly) and, with `--realtime`, also a real-time pass: the controller runs with its real caps
(MPCConfig defaults) while a child process keeps one core busy; the report lists every outcome that changed. Only
OSQP (`mpc.solver` "osqp") has a wall-clock cap; PIQP, the default, is bounded by iterations only, so with it the
real-time pass can differ only where something else in the loop reads the wall clock (nothing does today).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

PLANTS = ("kinematic", "single_track")
CONTROLLERS = ("mpc", "pd")
OUTCOMES = ("finished", "collision", "struck", "circling", "held", "stalled", "timeout")
#: [m/s] a car at most this fast at its first contact stood: it was struck (`classify`)
STRUCK_SPEED = 0.05
VEHICLES = ("mit_racecar", "f1tenth")
LIDARS = ("mit_sim", "hokuyo_ust10lx")
SPEED_RANGE = (0.5, 4.0)          # [m/s]
DISTANCE_RANGE = (0.25, 1.5)      # [m]
LIDAR_OFFSET_RANGE = (0.0, 0.3)   # LiDAR mount ahead of the rear axle [m]
NOISE_LEVELS = (0.0, 0.01, 0.02)  # range noise standard deviation [m]
DROPOUT_RANGE = (0.0, 0.05)       # share of beams lost per scan [-] (NaN or inf, drawn)
MAP_SHARE = 0.3                   # share of vector-world runs on their rasterised occupancy map
RUNS_PER_WORLD = 2                # (start, speed, d) draws per world and plant
DEFAULT_WORLDS = 80               # x 2 draws x 2 plants = 320 runs per controller
QUICK_WORLDS = 8                  # x 2 draws x 2 plants = 32 runs per controller (64 with both)
ERROR_FROM = 2.0                  # [s]
TAIL_WINDOW = 5.0                 # [s]
HELD_SHARE = 0.5
STALL_DISTANCE = 0.3              # [m]
LOOP_ANGLE = 2.0 * math.pi        # [rad]
WORST_PLOTS = 10
MAX_STANDSTILL = 10.0             # [s] a run ends early after standing this long (people stand <= 4 s)
TRACE_POINTS = 600                # path samples kept per run for the plots


@dataclass(frozen=True)
class RunSpec:
    """One run of the suite (everything drawn; picklable, cheap to send to a worker).

    Attributes:
        family, world_seed: the world (`sim.generator.generate_world`).
        draw: index of the (start, speed, d) draw within the world.
        plant: "kinematic" | "single_track".
        controller: follower controller name.
        velocity: commanded speed [m/s]. desired_distance: LiDAR -> wall [m] (capped by what the lane admits).
        vehicle: vehicle preset name. lidar: LiDAR preset name. lidar_x: LiDAR mount ahead of the rear axle [m].
        noise_std: range noise [m]. dropout_prob: share of dropout beams [-]. dropout_value: "nan" | "inf".
        use_map: run on the world's rasterised occupancy map instead of its vector form.
        start_seed: seed of the random start. sim_seed: seed of the sensor noise.
        measured_speed: the follower gets the plant's speed.
        realtime: the controller's real wall-clock caps (else lifted).
    """

    family: str
    world_seed: int
    draw: int
    plant: str
    controller: str
    velocity: float
    desired_distance: float
    vehicle: str
    lidar: str
    lidar_x: float
    noise_std: float
    dropout_prob: float
    dropout_value: str
    use_map: bool
    start_seed: int
    sim_seed: int
    measured_speed: bool = True
    realtime: bool = False

    def __post_init__(self) -> None:
        from mpc_wall.config import CONTROLLERS as KNOWN
        from mpc_wall.models.params import PRESETS
        from mpc_wall.models.validation import require_number
        from mpc_wall.sim.generator import FAMILIES
        from mpc_wall.sim.lidar import LIDAR_PRESETS

        for name, value, allowed in (("family", self.family, FAMILIES), ("plant", self.plant, PLANTS),
                                     ("controller", self.controller, KNOWN), ("vehicle", self.vehicle, PRESETS),
                                     ("lidar", self.lidar, LIDAR_PRESETS), ("dropout_value", self.dropout_value,
                                                                            ("nan", "inf"))):
            if value not in allowed:
                raise ValueError(f"RunSpec.{name} must be one of {sorted(allowed)}, got {value!r}")
        for name in ("world_seed", "draw", "start_seed", "sim_seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"RunSpec.{name} must be an int >= 0, got {v!r}")
        require_number("RunSpec", "velocity", self.velocity, minimum=0.0, strict=True)
        require_number("RunSpec", "desired_distance", self.desired_distance, minimum=0.0, strict=True)
        require_number("RunSpec", "lidar_x", self.lidar_x)
        require_number("RunSpec", "noise_std", self.noise_std, minimum=0.0)
        require_number("RunSpec", "dropout_prob", self.dropout_prob, minimum=0.0, maximum=1.0)
        for name in ("use_map", "measured_speed", "realtime"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"RunSpec.{name} must be a bool, got {getattr(self, name)!r}")

    @property
    def key(self) -> str:
        """Names the draw (the same for every controller and mode)."""
        return f"{self.family}-{self.world_seed:04d}/{self.plant}/{self.draw}"


def plan(n_worlds: int, seed: int = 0, plants: Sequence[str] = PLANTS, controllers: Sequence[str] = CONTROLLERS,
         measured_speed: bool = True, realtime: bool = False) -> list[RunSpec]:
    """The suite's runs: n_worlds worlds (families in turn), RUNS_PER_WORLD draws each, x plants x controllers.
    Deterministic in (n_worlds, seed); every plant and controller gets the same draws."""
    from mpc_wall.config import CONTROLLERS as KNOWN
    from mpc_wall.sim.generator import FAMILIES

    if isinstance(n_worlds, bool) or not isinstance(n_worlds, int) or n_worlds < 1:
        raise ValueError(f"worlds must be an int >= 1, got {n_worlds!r}")
    bad = [p for p in plants if p not in PLANTS] + [c for c in controllers if c not in KNOWN]
    if bad or not plants or not controllers:
        raise ValueError(f"plan: unknown or no plants / controllers {bad or (list(plants), list(controllers))}; "
                         f"plants {PLANTS}, controllers {KNOWN}")
    specs: list[RunSpec] = []
    for w in range(n_worlds):
        family = FAMILIES[w % len(FAMILIES)]
        world_seed = seed * 100_003 + w
        for plant in PLANTS:
            if plant not in plants:
                continue
            for draw in range(RUNS_PER_WORLD):
                rng = np.random.default_rng([seed, w, draw])  # the same draw on both plants: paired by plant too
                v = float(np.round(rng.uniform(*SPEED_RANGE), 2))
                d = float(np.round(rng.uniform(*DISTANCE_RANGE), 2))
                vehicle = VEHICLES[int(rng.integers(len(VEHICLES)))]
                lidar = LIDARS[int(rng.integers(len(LIDARS)))]
                lidar_x = float(np.round(rng.uniform(*LIDAR_OFFSET_RANGE), 3))
                noise = float(NOISE_LEVELS[int(rng.integers(len(NOISE_LEVELS)))])
                dropout = float(np.round(rng.uniform(*DROPOUT_RANGE), 3))
                dropout_value = ("nan", "inf")[int(rng.integers(2))]
                use_map = family != "stata" and bool(rng.random() < MAP_SHARE)
                start_seed = int(rng.integers(2**31))
                sim_seed = int(rng.integers(2**31))
                for controller in controllers:
                    specs.append(RunSpec(family, world_seed, draw, plant, controller, v, d, vehicle, lidar, lidar_x,
                                         noise, dropout, dropout_value, use_map, start_seed, sim_seed,
                                         measured_speed, realtime))
    return specs


# -- one run ------------------------------------------------------------------------
def _route_progress(path: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Index into `path` (resampled, ~0.1 m spacing) of each pose, searched forward from the previous one
    (a closed lap's start and end are close: a global nearest point would jump)."""
    n = path.shape[0]
    out = np.zeros(x.shape[0], dtype=int)
    back, ahead = 30, 80  # [vertices] = 3 m back, 8 m ahead
    d0 = np.hypot(path[: min(n, 200), 0] - x[0], path[: min(n, 200), 1] - y[0])
    i = int(np.argmin(d0)) if x.size else 0
    for k in range(x.shape[0]):
        lo, hi = max(0, i - back), min(n, i + ahead)
        i = lo + int(np.argmin(np.hypot(path[lo:hi, 0] - x[k], path[lo:hi, 1] - y[k])))
        out[k] = i
    return out


def resample(path: np.ndarray, spacing: float = 0.1) -> np.ndarray:
    """The polyline `path` (n, 2) [m] resampled at `spacing` [m] along its length."""
    p = np.asarray(path, dtype=float)
    seg = np.hypot(*np.diff(p, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-9])
    p = p[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    if s[-1] <= 0.0:
        return p[:1]
    q = np.arange(0.0, s[-1], spacing)
    return np.column_stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])])


def heading_excess(path: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> float:
    """max_t |car heading change - route heading change at the car's progress| [rad] (see the module doc)."""
    if x.size < 2:
        return 0.0
    p = resample(path)
    if p.shape[0] < 3:
        return float(np.max(np.abs(np.unwrap(theta) - theta[0])))
    tangent = np.unwrap(np.arctan2(np.gradient(p[:, 1]), np.gradient(p[:, 0])))
    idx = _route_progress(p, x, y)
    car = np.unwrap(theta)
    dev = (car - car[0]) - (tangent[idx] - tangent[idx[0]])
    return float(np.max(np.abs(dev)))


def classify(log, scenario, excess: float) -> str:
    """The outcome of a finished RunLog (module doc); the first that applies."""
    if log.collided:
        return "struck" if log.contact_speed <= STRUCK_SPEED else "collision"
    if log.end_reason == "finished":
        return "finished"
    if excess > LOOP_ANGLE:
        return "circling"
    tail = log.t >= (log.t[-1] - TAIL_WINDOW) if log.t.size else np.zeros(0, dtype=bool)
    if tail.any() and float(np.mean(log.safety_stop[tail])) >= HELD_SHARE:
        return "held"
    if tail.any():
        xs, ys = log.x[tail], log.y[tail]
        if float(np.sum(np.hypot(np.diff(xs), np.diff(ys)))) < STALL_DISTANCE:
            return "stalled"
    return "timeout"


def build_run(spec: RunSpec):
    """(world, scenario, SimConfig, FollowerConfig) of a spec."""
    from mpc_wall.models import preset
    from mpc_wall.mpc_config import MPCConfig
    from mpc_wall.sim.dynamics import DynamicsConfig
    from mpc_wall.sim.env import SIM_SOLVER_TIME_LIMIT, SimConfig, follower_config
    from mpc_wall.sim.generator import generate_world, make_run, max_desired_distance
    from mpc_wall.sim.lidar import lidar_preset

    vehicle = replace(preset(spec.vehicle), lidar_x=spec.lidar_x)
    world = generate_world(spec.family, spec.world_seed, vehicle)
    d = min(spec.desired_distance, max_desired_distance(world, vehicle))
    lidar = lidar_preset(spec.lidar, noise_std=spec.noise_std, dropout_prob=spec.dropout_prob,
                         dropout_value=spec.dropout_value)
    scenario = make_run(world, desired_distance=d, velocity=spec.velocity, vehicle=vehicle,
                        start_seed=spec.start_seed, use_map=spec.use_map, lidar=lidar)
    scenario = replace(scenario, name=spec.key, seed=spec.sim_seed % 1_000_000)
    sim_config = SimConfig(lidar=lidar, dynamics=DynamicsConfig(plant=spec.plant), vehicle=vehicle,
                           seed=spec.sim_seed % 1_000_000)
    mpc = MPCConfig() if spec.realtime else MPCConfig(time_limit=SIM_SOLVER_TIME_LIMIT)
    fcfg = follower_config(scenario, spec.controller, vehicle, mpc=mpc)
    return world, scenario, sim_config, fcfg


def run_spec(spec: RunSpec) -> dict:
    """Run one spec -> a JSON-ready row, with "trace": the path thinned to <= TRACE_POINTS (for the plots; not
    written to results.json). Never raises: a broken run is a row with outcome "error" and the message."""
    from mpc_wall import WallFollower
    from mpc_wall.sim.env import run_episode

    row: dict = {"key": spec.key, **asdict(spec)}
    w0 = time.perf_counter()
    try:
        world, scenario, sim_config, fcfg = build_run(spec)
        row["desired_distance"] = scenario.desired_distance
        log = run_episode(scenario, spec.controller, sim_config, follower=WallFollower(fcfg),
                          measured_speed=spec.measured_speed, max_standstill=MAX_STANDSTILL)
        excess = heading_excess(world.path, log.x, log.y, log.theta)
        outcome = classify(log, scenario, excess)
    except Exception as exc:  # noqa: BLE001 - one broken run must not sink the suite
        row.update(outcome="error", error=f"{type(exc).__name__}: {exc}", wall_time=time.perf_counter() - w0)
        return row
    err = np.abs(log.true_distance - scenario.desired_distance)
    sel = (log.t >= ERROR_FROM) & np.isfinite(err)
    sources = Counter(log.source)
    row.update(
        outcome=outcome,
        loops=bool(excess > LOOP_ANGLE),
        heading_excess_rad=excess,
        duration_s=float(log.t[-1] + log.dt) if log.t.size else 0.0,
        time_limit_s=scenario.max_time,
        travelled_m=float(log.travelled),
        route_length_m=float(world.route_length),
        min_clearance_m=float(log.clearance.min()) if log.clearance.size else None,
        contact_speed_mps=float(log.contact_speed) if log.collided else None,
        safety_stops=int(np.count_nonzero(np.diff(log.safety_stop.astype(int), prepend=0) > 0)),
        stopped_time_s=float(np.count_nonzero(log.safety_stop) * log.dt),
        mean_abs_error_m=float(err[sel].mean()) if sel.any() else None,
        abs_errors=np.round(err[sel], 4).tolist(),
        start=[float(v) for v in scenario.start],
        start_speed=scenario.start_speed,
        start_steering=scenario.start_steering,
        sources={k: v / max(1, len(log.source)) for k, v in sources.items()},
        latency_ms_p99=float(np.percentile(log.latency, 99) * 1e3) if log.latency.size else None,
        wall_time=time.perf_counter() - w0,
    )
    step = max(1, math.ceil(log.t.size / TRACE_POINTS))
    row["trace"] = {"x": log.x[::step].tolist(), "y": log.y[::step].tolist(),
                    "stop": log.safety_stop[::step].astype(int).tolist()}
    return row


def _worker(spec: RunSpec) -> dict:
    return run_spec(spec)


# -- CPU load ---------------------------------------------------------------------------
def _burn(stop) -> None:  # pragma: no cover - runs in the child
    x = 0.0
    while not stop.is_set():
        for _ in range(10_000):
            x = x * 0.5 + 1.0


class CpuLoad:
    """A child process that keeps one core busy while the context is open (started and stopped by the suite)."""

    def __init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        self.process = ctx.Process(target=_burn, args=(self._stop,), daemon=True)

    def __enter__(self) -> CpuLoad:
        self.process.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5.0)


def run_specs(specs: Sequence[RunSpec], jobs: int, progress: bool = True, desc: str = "runs") -> list[dict]:
    """Run every spec (a forkserver pool when jobs > 1); rows in spec order."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), desc=desc, unit="run")
    rows: list[dict] = []
    if jobs <= 1:
        for spec in specs:
            rows.append(run_spec(spec))
            if bar:
                bar.update()
    else:
        from mpc_wall.sim.bench import warm_up

        warm_up()  # compile (or load from numba's cache) the LiDAR kernels once, not in every worker at once
        ctx = mp.get_context("forkserver")  # never fork: see sim.report.run_all
        with ctx.Pool(jobs) as pool:
            for row in pool.imap(_worker, specs, chunksize=1):
                rows.append(row)
                if bar:
                    bar.update()
    if bar:
        bar.close()
    return rows


# -- summary ----------------------------------------------------------------------------
def _mean(values) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def summarise(rows: Sequence[dict]) -> dict:
    """{controller: {runs, finished, collisions, struck, safety_stops, timeouts, not_finished, loops, mean_abs_error_m,
    p95_abs_error_m, outcomes, by_family, by_plant}} over rows of one mode. safety_stops counts runs held by a stop
    (outcome "held"); timeouts the runs that reached their time limit while moving (outcome "timeout"); not_finished
    every run that did not finish. mean_abs_error_m is the mean of the runs' mean |e| (each run counts once),
    p95_abs_error_m the 95th percentile of |e| over all their scans (long runs weigh more); both over every run,
    finished or not: `paired_error` compares controllers on the runs both finished."""
    out: dict = {}
    for controller in dict.fromkeys(r["controller"] for r in rows):
        mine = [r for r in rows if r["controller"] == controller]
        out[controller] = _block(mine)
        out[controller]["by_family"] = {f: _block([r for r in mine if r["family"] == f])
                                        for f in dict.fromkeys(r["family"] for r in mine)}
        out[controller]["by_plant"] = {p: _block([r for r in mine if r["plant"] == p])
                                       for p in dict.fromkeys(r["plant"] for r in mine)}
    return out


def _block(rows: Sequence[dict]) -> dict:
    outcomes = Counter(r["outcome"] for r in rows)
    errs = np.concatenate([np.asarray(r.get("abs_errors") or [], dtype=float) for r in rows]) if rows else np.zeros(0)
    return {
        "runs": len(rows),
        "finished": outcomes["finished"],
        "collisions": outcomes["collision"],
        "struck": outcomes["struck"],
        "safety_stops": outcomes["held"],
        "timeouts": outcomes["timeout"],
        "not_finished": len(rows) - outcomes["finished"],
        "loops": sum(1 for r in rows if r.get("loops")),
        "errors": outcomes["error"],
        "mean_abs_error_m": _mean(r.get("mean_abs_error_m") for r in rows),
        "p95_abs_error_m": float(np.percentile(errs, 95)) if errs.size else None,
        "outcomes": {k: outcomes[k] for k in (*OUTCOMES, "error") if outcomes[k]},
    }


def changed_outcomes(det: Sequence[dict], rt: Sequence[dict]) -> list[dict]:
    """Runs whose outcome differs between the deterministic and the real-time pass."""
    by_key = {(r["key"], r["controller"]): r for r in det}
    out = []
    for r in rt:
        d = by_key.get((r["key"], r["controller"]))
        if d is not None and d["outcome"] != r["outcome"]:
            out.append({"key": r["key"], "controller": r["controller"], "deterministic": d["outcome"],
                        "realtime": r["outcome"]})
    return out


_SEVERITY = {"error": 0, "collision": 1, "struck": 1, "circling": 2, "held": 3, "stalled": 4, "timeout": 5, "finished": 6}


def worst(rows: Sequence[dict], controller: str, n: int = WORST_PLOTS) -> list[dict]:
    """The n worst runs of a controller: failures first (by severity), then the highest mean |error|."""
    mine = [r for r in rows if r["controller"] == controller]
    return sorted(mine, key=lambda r: (_SEVERITY.get(r["outcome"], 0), -(r.get("mean_abs_error_m") or 0.0)))[:n]


# -- report -----------------------------------------------------------------------------
def _fmt(v, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def paired_error(rows: Sequence[dict], a: str, b: str) -> tuple[int, float | None, float | None]:
    """(n, mean |e| of a, mean |e| of b) [m] over the draws that both controllers finished (matched by key)."""
    done = {c: {r["key"]: r for r in rows if r["controller"] == c and r["outcome"] == "finished"
                and r.get("mean_abs_error_m") is not None} for c in (a, b)}
    keys = sorted(set(done[a]) & set(done[b]))
    if not keys:
        return 0, None, None
    return (len(keys), float(np.mean([done[a][k]["mean_abs_error_m"] for k in keys])),
            float(np.mean([done[b][k]["mean_abs_error_m"] for k in keys])))


def _pair_verdict(summary: dict, rows: Sequence[dict], a: str, b: str) -> list[str]:
    lines = []
    fams = sorted(set(summary[a]["by_family"]) | set(summary[b]["by_family"]))
    wins: dict[str, list[str]] = {a: [], b: [], "tie": []}
    for f in fams:
        fa, fb = summary[a]["by_family"].get(f), summary[b]["by_family"].get(f)
        if not fa or not fb:
            continue
        if fa["finished"] != fb["finished"]:
            wins[a if fa["finished"] > fb["finished"] else b].append(
                f"{f} ({fa['finished']} vs {fb['finished']} of {fa['runs']})")
        else:
            wins["tie"].append(f)
    lines.append(f"- {a} vs {b}: more runs finished by **{a}** in: {', '.join(wins[a]) or 'no family'}; by **{b}** "
                 f"in: {', '.join(wins[b]) or 'no family'}; equal in: {', '.join(wins['tie']) or 'none'}.")
    n, ea, eb = paired_error(rows, a, b)
    if n and ea is not None and eb is not None:
        lo, hi = (a, b) if ea <= eb else (b, a)
        elo, ehi = min(ea, eb), max(ea, eb)
        ratio = f", {ehi / elo:.1f}x" if elo > 0 else ""
        lines.append(f"- {a} vs {b}, mean |error| on the {n} draws both finished: **{lo}** {_fmt(elo)} m vs "
                     f"{hi} {_fmt(ehi)} m{ratio}.")
    else:
        lines.append(f"- {a} vs {b}: no draw finished by both (no paired error).")
    return lines


def verdict(summary: dict, rows: Sequence[dict] = ()) -> list[str]:
    """Plain sentences: which controller wins where and by how much (errors paired on the draws both finished)."""
    ctrls = list(summary)
    lines = []
    for c in ctrls:
        s = summary[c]
        lines.append(f"- **{c}**: finished {s['finished']}/{s['runs']} ({100.0 * s['finished'] / max(1, s['runs']):.0f} %), "
                     f"{s['collisions']} collisions (+ {s['struck']} struck at rest), {s['loops']} runs with loops, "
                     f"held by a safety stop "
                     f"{s['safety_stops']}, mean |error| over all its runs {_fmt(s['mean_abs_error_m'])} m "
                     f"(p95 {_fmt(s['p95_abs_error_m'])} m).")
    for i, a in enumerate(ctrls):
        for b in ctrls[i + 1:]:
            lines += _pair_verdict(summary, rows, a, b)
    return lines


def _table(summary: dict, key: str | None = None) -> list[str]:
    lines = ["| controller | group | runs | finished | collisions | struck at rest | loops | held | stalled | circling "
             "| timeout (moving) | mean abs err [m] | p95 abs err [m] |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c, s in summary.items():
        groups = [("all", s)] if key is None else list(s[key].items())
        for g, b in groups:
            o = b["outcomes"]
            lines.append(f"| {c} | {g} | {b['runs']} | {b['finished']} | {b['collisions']} | {b['struck']} | {b['loops']} | "
                         f"{o.get('held', 0)} | {o.get('stalled', 0)} | {o.get('circling', 0)} | {o.get('timeout', 0)} | "
                         f"{_fmt(b['mean_abs_error_m'])} | {_fmt(b['p95_abs_error_m'])} |")
    return lines


def write_report(out: Path, payload: dict) -> None:
    s = payload["summary"]
    meta = payload["settings"]
    lines = ["# Generalisation suite", "",
             f"{meta['runs']} runs: {meta['worlds']} worlds (seed {meta['seed']}) x {RUNS_PER_WORLD} draws x plants "
             f"{', '.join(meta['plants'])} x controllers {', '.join(meta['controllers'])}; measured speed "
             f"{'on' if meta['measured_speed'] else 'off'}; {'deterministic and real-time (one core loaded)' if meta['realtime'] else 'deterministic'}. "
             f"Wall time {meta['wall_time_s']:.0f} s with {meta['jobs']} jobs.", "",
             "## Verdict", "", *verdict(s, payload.get("_rows", ())), ""]
    if payload.get("realtime_summary"):
        ch = payload["changed_outcomes"]
        lines += ["## Real-time mode (one core loaded, real solver caps)", "",
                  *verdict(payload["realtime_summary"], payload.get("_rt_rows", ())),
                  "", f"Outcomes that changed from the deterministic pass: {len(ch)}", ""]
        if ch:
            lines += ["| run | controller | deterministic | real-time |", "|---|---|---|---|"]
            lines += [f"| {c['key']} | {c['controller']} | {c['deterministic']} | {c['realtime']} |" for c in ch]
            lines.append("")
    lines += ["## All runs", "", *_table(s), "", "## By family", "", *_table(s, "by_family"), "",
              "## By plant", "", *_table(s, "by_plant"), "",
              "Outcomes: finished; collision; circling (heading turned > 2 pi beyond the route's); held (safety stop "
              f"for >= {HELD_SHARE:.0%} of the last {TAIL_WINDOW:.0f} s); stalled (< {STALL_DISTANCE} m in the last "
              f"{TAIL_WINDOW:.0f} s); timeout (time limit while moving). loops: runs whose heading excess exceeded "
              f"2 pi (finished or not). Error counted from {ERROR_FROM:.0f} s after the start.", ""]
    for c in s:
        lines += [f"## The {WORST_PLOTS} worst runs: {c}", "", "| run | outcome | v [m/s] | d [m] | vehicle | lidar | "
                  "map | mean abs err [m] | plot |", "|---|---|---|---|---|---|---|---|---|"]
        for r in payload["worst"][c]:
            lines.append(f"| {r['key']} | {r['outcome']} | {r['velocity']} | {_fmt(r['desired_distance'], 2)} | "
                         f"{r['vehicle']} | {r['lidar']} x{r['lidar_x']} | {'map' if r['use_map'] else 'vector'} | "
                         f"{_fmt(r.get('mean_abs_error_m'))} | [png](plots/{_plot_name(r)}) |")
        lines.append("")
    (out / "generalise.md").write_text("\n".join(lines) + "\n")


def _plot_name(row: dict) -> str:
    return f"{row['controller']}_{row['key'].replace('/', '_')}.png"


def write_plots(out: Path, rows: Sequence[dict]) -> None:
    """One PNG per run in rows: the world, the route, the car's path (the row's trace)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mpc_wall.sim.report import _draw_world

    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    for row in rows:
        if "trace" not in row:  # a broken run: nothing to draw
            continue
        spec = RunSpec(**{k: row[k] for k in RunSpec.__dataclass_fields__})
        world, scenario, _, _ = build_run(spec)
        again = row
        tr = row["trace"]
        x, y = np.asarray(tr["x"]), np.asarray(tr["y"])
        pts = np.concatenate([np.column_stack([x, y]), world.path])
        lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0
        span = hi - lo
        scale = 8.0 / max(span)
        fig, ax = plt.subplots(figsize=(max(4.0, span[0] * scale + 1.5), max(3.5, span[1] * scale + 1.0)))
        _draw_world(ax, scenario, bbox=(lo[0], lo[1], hi[0], hi[1]))
        ax.plot(world.path[:, 0], world.path[:, 1], color="0.6", ls=":", lw=1, label="route")
        ax.plot(x, y, color="tab:red" if spec.controller == "mpc" else "tab:blue", lw=1.3, label=spec.controller)
        ax.plot(x[0], y[0], "go", ms=6, label="start")
        stops = np.asarray(tr["stop"], dtype=bool)
        if stops.any():
            ax.plot(x[stops], y[stops], "x", color="orange", ms=4, label="safety stop")
        ax.plot(x[-1], y[-1], "k*", ms=9, label=f"end: {again['outcome']}")
        ax.plot([], [], "g--", label="finish")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"{spec.key} {spec.controller}: v {spec.velocity} m/s, d {again.get('desired_distance', 0):.2f} m",
                     fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        fig.savefig(plots / _plot_name(row), dpi=90)
        plt.close(fig)


def generalise(out: str | Path, worlds: int = DEFAULT_WORLDS, seed: int = 0, plants: Sequence[str] = PLANTS,
               controllers: Sequence[str] = CONTROLLERS, realtime: bool = False, measured_speed: bool = True,
               jobs: int = 2, progress: bool = True, plots: bool = True) -> dict:
    """Run the suite, write DIR/generalise.md, DIR/results.json and DIR/plots/; returns the payload."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    w0 = time.perf_counter()
    specs = plan(worlds, seed, plants, controllers, measured_speed=measured_speed)
    rows = run_specs(specs, jobs, progress, "deterministic")
    payload: dict = {"summary": summarise(rows)}
    if realtime:
        rt_specs = [replace(s, realtime=True) for s in specs]
        with CpuLoad():
            rt_rows = run_specs(rt_specs, 1, progress, "real-time (1 core loaded)")
        payload["realtime_summary"] = summarise(rt_rows)
        payload["changed_outcomes"] = changed_outcomes(rows, rt_rows)
    else:
        rt_rows = []
    bulky = ("abs_errors", "trace")
    worst_rows = {c: worst(rows, c) for c in controllers}
    payload["worst"] = {c: [{k: v for k, v in r.items() if k not in bulky} for r in worst_rows[c]]
                        for c in controllers}
    payload["settings"] = {"worlds": worlds, "seed": seed, "plants": list(plants), "controllers": list(controllers),
                           "realtime": realtime, "measured_speed": measured_speed, "jobs": jobs, "runs": len(rows),
                           "wall_time_s": time.perf_counter() - w0}
    payload["runs"] = [{k: v for k, v in r.items() if k not in bulky} for r in rows]
    if rt_rows:
        payload["realtime_runs"] = [{k: v for k, v in r.items() if k not in bulky} for r in rt_rows]
    if plots:
        write_plots(out, [r for c in controllers for r in worst_rows[c]])
    payload["settings"]["wall_time_s"] = time.perf_counter() - w0
    write_report(out, {**payload, "_rows": rows, "_rt_rows": rt_rows})
    (out / "results.json").write_text(json.dumps(payload, indent=1, default=_json_default))
    return payload


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# -- command line (its parser is built in sim.cli with the other sub-commands') ---------------
def cmd_generalise(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {args.out} exists and is not a directory")
    worlds = args.worlds if args.worlds is not None else (QUICK_WORLDS if args.quick else DEFAULT_WORLDS)
    plants = PLANTS if args.plant == "both" else (args.plant,)
    payload = generalise(out, worlds=worlds, seed=args.seed, plants=plants, controllers=args.controllers,
                         realtime=args.realtime, measured_speed=not args.no_speed, jobs=args.jobs,
                         progress=not args.no_progress)
    parts = [f"{c}: finished {s['finished']}/{s['runs']}, {s['collisions']} collisions, {s['struck']} struck, "
             f"{s['loops']} loops, "
             f"mean |e| {_fmt(s['mean_abs_error_m'])} m" for c, s in payload["summary"].items()]
    print(f"wrote {out}/generalise.md, results.json, plots/ ({'; '.join(parts)})")
    errors = sum(s["errors"] for s in payload["summary"].values())
    return 1 if errors else 0
