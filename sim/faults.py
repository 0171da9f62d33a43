"""Fault injection for the closed loop, the fault campaign and the safety-stop guarantee test.

`FaultConfig` (frozen, validated) says what goes wrong and how often; `FaultInjector` (built by
`sim.env.run_episode(..., faults=FaultConfig(...))`) makes it happen, deterministically: every fault
kind draws from its own generator spawned from numpy.random.SeedSequence(config.seed), so turning
one kind on or off does not move the others, and a run is a pure function of (scenario, controller,
sim seed, fault seed).

Per scan (40 Hz) the injector, in this order:

* scan loss: a window of scan_loss_duration [s] starts with probability scan_loss_prob per scan
  (or at the times in scan_loss_windows): no scan is delivered, the follower and the safety check
  get nothing. The car keeps its last command (nobody publishes) until no scan has arrived for
  scan_timeout [s] (the ROS wall_follower node's scan_timeout), then it is commanded speed 0 with
  the last steering ("stale_scan").
* sector blackout: a period of sector_duration [s] starts with probability sector_prob per scan;
  the beams within a sector_width [rad] sector (random centre in the field of view) read NaN.
* beam dropouts: each beam with probability beam_dropout_prob reads NaN or +inf (50/50).
* noise spikes: each beam with probability spike_prob reads a wrong range: half of them short
  (uniform in [range_min, true range)), half long (the true range + 1 .. 10 m, or +inf beyond range_max).
* solver failures (MPC only): a burst of 1 .. solver_failure_steps scans during which every QP solve
  fails starts with probability solver_failure_prob per scan (or over solver_failure_windows); the
  kind ("infeasible": a primal-infeasible status, "exception": the solver raises, "time_limit": a
  time-limit status) is drawn from solver_failure_kinds. Injected through the MPC's QP backend
  (the same seam tests/test_mpc.py uses), so MPCLaw walks mpc -> mpc_shifted -> pd_fallback -> stop.
* latency / jitter: the command answering the scan takes effect scan_latency + U(0, scan_jitter) [s]
  later than the nominal actuation latency (a scan delivered late, or a command applied late: the
  same thing to the plant; FIFO, commands are not reordered).
* steering lag: the plant's servo time constant becomes steering_time_constant [s] (the follower keeps
  its nominal model).

The corrupted scan goes to the follower and to the safety check alike (the safety check is the last
block in the command path and sees what the real sensor delivers).
"""

from __future__ import annotations

import json
import math
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.safety.monitor import SafetyVerdict

SOLVER_FAILURE_KINDS = ("infeasible", "exception", "time_limit")
#: what each forced failure returns (a status) or raises
_FAILURE_STATUS = {"infeasible": "primal infeasible (injected)", "time_limit": "time limit reached (injected)"}
FAULT_KINDS = ("beam_dropout", "sector_blackout", "scan_lost", "noise_spike", "solver_failure", "delayed_command",
               "steering_lag")


def _number(name: str, value: object, lo: float = 0.0, hi: float = math.inf) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not lo <= value <= hi:
        raise ValueError(f"FaultConfig.{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}")


def _windows(name: str, value: object, with_kind: bool) -> tuple:
    try:
        rows = tuple(tuple(w) for w in value)  # type: ignore[union-attr]
    except TypeError:
        raise ValueError(f"FaultConfig.{name} must be a sequence of windows, got {value!r}") from None
    out = []
    for w in rows:
        n = 3 if with_kind else 2
        if len(w) != n:
            raise ValueError(f"FaultConfig.{name}: each window must be {'(t0, t1, kind)' if with_kind else '(t0, t1)'}"
                             f", got {w!r}")
        t0, t1 = w[0], w[1]
        for v in (t0, t1):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"FaultConfig.{name}: window times must be finite numbers, got {w!r}")
        if not 0.0 <= t0 < t1:
            raise ValueError(f"FaultConfig.{name}: each window needs 0 <= t0 < t1, got {w!r}")
        if with_kind and w[2] not in SOLVER_FAILURE_KINDS:
            raise ValueError(f"FaultConfig.{name}: kind must be one of {SOLVER_FAILURE_KINDS}, got {w[2]!r}")
        out.append((float(t0), float(t1), w[2]) if with_kind else (float(t0), float(t1)))
    return tuple(out)


@dataclass(frozen=True)
class FaultConfig:
    """What goes wrong in a simulated run (all off by default). Probabilities are per scan or per beam.

    Attributes:
        seed: seed of the fault generators.
        beam_dropout_prob: per beam: reads NaN or +inf [-].
        sector_prob: per scan: a sector blackout period starts [-].
        sector_width: blacked-out sector [rad] (30 deg).
        sector_duration: length of a blackout period [s].
        scan_loss_prob: per scan: a scan-loss window starts [-].
        scan_loss_duration: length of a scan-loss window [s].
        scan_loss_windows: fixed scan-loss windows ((t0, t1), ...) [s] (in addition to the random ones).
        scan_timeout: no scan for this long -> speed 0 [s] (the wall_follower node's scan_timeout).
        spike_prob: per beam: a wrong short or long range [-].
        solver_failure_prob: per scan: a burst of failed QP solves starts (MPC only) [-].
        solver_failure_steps: longest burst [scans] (uniform 1 .. this).
        solver_failure_kinds: kinds drawn for random bursts (of SOLVER_FAILURE_KINDS).
        solver_failure_windows: fixed failure windows ((t0, t1, kind), ...) [s].
        scan_latency: extra delay of every command [s].
        scan_jitter: extra uniform random delay 0 .. scan_jitter of every command [s].
        steering_time_constant: plant steering servo time constant [s]; None = the vehicle's.
    """

    seed: int = 0
    beam_dropout_prob: float = 0.0
    sector_prob: float = 0.0
    sector_width: float = math.radians(30.0)
    sector_duration: float = 0.5
    scan_loss_prob: float = 0.0
    scan_loss_duration: float = 0.5
    scan_loss_windows: tuple = ()
    scan_timeout: float = 0.15
    spike_prob: float = 0.0
    solver_failure_prob: float = 0.0
    solver_failure_steps: int = 60
    solver_failure_kinds: tuple = SOLVER_FAILURE_KINDS
    solver_failure_windows: tuple = ()
    scan_latency: float = 0.0
    scan_jitter: float = 0.0
    steering_time_constant: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"FaultConfig.seed must be an int >= 0, got {self.seed!r}")
        for name in ("beam_dropout_prob", "sector_prob", "scan_loss_prob", "spike_prob", "solver_failure_prob"):
            _number(name, getattr(self, name), 0.0, 1.0)
        _number("sector_width", self.sector_width, 0.0, 2.0 * math.pi)
        if self.sector_width <= 0.0:
            raise ValueError(f"FaultConfig.sector_width must be > 0, got {self.sector_width!r}")
        for name in ("sector_duration", "scan_loss_duration", "scan_timeout"):
            _number(name, getattr(self, name), 0.0, 3600.0)
            if getattr(self, name) <= 0.0:
                raise ValueError(f"FaultConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("scan_latency", "scan_jitter"):
            _number(name, getattr(self, name), 0.0, 1.0)
        n = self.solver_failure_steps
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"FaultConfig.solver_failure_steps must be an int >= 1, got {n!r}")
        kinds = self.solver_failure_kinds
        if isinstance(kinds, str) or not isinstance(kinds, (tuple, list)) or not kinds \
                or any(k not in SOLVER_FAILURE_KINDS for k in kinds):
            raise ValueError(f"FaultConfig.solver_failure_kinds must be a non-empty tuple of {SOLVER_FAILURE_KINDS}, "
                             f"got {kinds!r}")
        object.__setattr__(self, "solver_failure_kinds", tuple(kinds))
        object.__setattr__(self, "scan_loss_windows", _windows("scan_loss_windows", self.scan_loss_windows, False))
        object.__setattr__(self, "solver_failure_windows",
                           _windows("solver_failure_windows", self.solver_failure_windows, True))
        tau = self.steering_time_constant
        if tau is not None:
            _number("steering_time_constant", tau, 0.0, 10.0)

    @property
    def delays(self) -> bool:
        return self.scan_latency > 0.0 or self.scan_jitter > 0.0


#: the campaign's faults: everything at once, at rates that fire every kind several times per run
CAMPAIGN_FAULTS = FaultConfig(
    beam_dropout_prob=0.02,          # 2 % of the beams: NaN / inf
    sector_prob=0.01,                # a 30 deg blackout every ~2.5 s, 0.5 s long
    scan_loss_prob=0.005,            # a 0.5 s scan loss every ~5 s
    spike_prob=0.005,                # 0.5 % of the beams: wrong short / long range
    solver_failure_prob=0.01,        # a burst of 1..60 failed solves every ~2.5 s (MPC)
    solver_failure_steps=60,         # > max_shifted_steps + max_pd_steps (43): some bursts reach "stop"
    scan_latency=0.01,               # +10 ms ...
    scan_jitter=0.02,                # ... + 0..20 ms on top of the 20 ms actuation latency
    steering_time_constant=0.15,     # 3x the nominal 0.05 s servo lag
)


def _in(t: float, t0: float, t1: float) -> bool:
    """t in the window [t0, t1) [s], robust to the simulator's accumulated time steps (1e-9 s)."""
    return t0 - 1e-9 <= t < t1 - 1e-9


class FaultBackend:
    """A QP backend wrapper: passes solves through to `inner` unless `mode` names a failure kind."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.mode: str | None = None
        self.failed_solves = {k: 0 for k in SOLVER_FAILURE_KINDS}

    def setup(self, *args, **kwargs):
        return self.inner.setup(*args, **kwargs)

    def solve(self, *args, **kwargs):
        mode = self.mode
        if mode is None:
            return self.inner.solve(*args, **kwargs)
        from mpc_wall.mpc import QPResult

        self.failed_solves[mode] += 1
        if mode == "exception":
            raise RuntimeError("solver crashed (injected)")
        return QPResult(False, _FAILURE_STATUS[mode])


class FaultInjector:
    """Applies a FaultConfig inside run_episode (see the module docstring)."""

    def __init__(self, config: FaultConfig, lidar, vehicle: VehicleParams, follower, sim) -> None:
        if not isinstance(config, FaultConfig):
            raise ValueError("run_episode(faults=...) needs a FaultConfig")
        self.cfg = config
        gens = [np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(6)]
        self._r_loss, self._r_sector, self._r_drop, self._r_spike, self._r_solver, self._r_delay = gens
        self.angles = lidar.angles()
        self.range_min, self.range_max = lidar.range_min, lidar.range_max
        self.fov_lo, self.fov_hi = lidar.angle_min, lidar.angle_max
        self.counts = {"beam_dropout": 0, "sector_blackout_scans": 0, "sector_blackout_periods": 0,
                       "scan_lost": 0, "scan_loss_windows": 0, "stale_scan_stops": 0, "noise_spike": 0,
                       "solver_failure_scans": {k: 0 for k in SOLVER_FAILURE_KINDS}, "solver_failure_bursts": 0,
                       "delayed_command": 0, "steering_lag": 0}
        self._loss_until = -math.inf
        self._sector_until = -math.inf
        self._sector = (0.0, 0.0)
        self._burst_left = 0
        self._burst_kind: str | None = None
        self._last_scan_t: float | None = None
        self._last = (0.0, 0.0)  # last (steering, speed) command given to the car
        self._was_lost = False
        self._sim = sim
        self._dyn = sim.car.config
        self.backend: FaultBackend | None = None
        law = getattr(follower, "_mpc", None)  # WallFollower has no public seam for its MPC law's backend
        if law is not None and (config.solver_failure_prob > 0.0 or config.solver_failure_windows):
            self.backend = FaultBackend(law.qp.backend)
            law.qp.backend = self.backend
        if config.steering_time_constant is not None:
            sim.car.vehicle = replace(vehicle, steering_time_constant=config.steering_time_constant)
            self.counts["steering_lag"] = 1

    # -- per scan -----------------------------------------------------------
    def deliver(self, ranges: np.ndarray, t: float) -> np.ndarray | None:
        """The scan the follower and the safety check get at t [s] (None = lost)."""
        cfg = self.cfg
        if self._last_scan_t is None:
            self._last_scan_t = t
        lost = t < self._loss_until or any(_in(t, t0, t1) for t0, t1 in cfg.scan_loss_windows)
        if not lost and cfg.scan_loss_prob > 0.0 and self._r_loss.random() < cfg.scan_loss_prob:
            self._loss_until = t + cfg.scan_loss_duration - 1e-9
            self.counts["scan_loss_windows"] += 1
            lost = True
        if lost:
            if not self._was_lost and not t < self._loss_until:
                self.counts["scan_loss_windows"] += 1  # a fixed window
            self._was_lost = True
            self.counts["scan_lost"] += 1
            return None
        self._was_lost = False
        self._last_scan_t = t
        self._solver_step(t)
        r = np.array(ranges, dtype=float, copy=True)
        n = r.shape[0]
        if cfg.sector_prob > 0.0:
            if t >= self._sector_until and self._r_sector.random() < cfg.sector_prob:
                half = 0.5 * cfg.sector_width
                c = self._r_sector.uniform(self.fov_lo + half, self.fov_hi - half) \
                    if self.fov_hi - self.fov_lo > cfg.sector_width else 0.0
                self._sector = (c - half, c + half)
                self._sector_until = t + cfg.sector_duration - 1e-9
                self.counts["sector_blackout_periods"] += 1
            if t < self._sector_until:
                sel = (self.angles >= self._sector[0]) & (self.angles <= self._sector[1])
                r[sel] = math.nan
                self.counts["sector_blackout_scans"] += 1
        if cfg.beam_dropout_prob > 0.0:
            drop = self._r_drop.random(n) < cfg.beam_dropout_prob
            kind = self._r_drop.random(n) < 0.5
            r[drop & kind] = math.nan
            r[drop & ~kind] = math.inf
            self.counts["beam_dropout"] += int(np.count_nonzero(drop))
        if cfg.spike_prob > 0.0:
            spike = self._r_spike.random(n) < cfg.spike_prob
            short = self._r_spike.random(n) < 0.5
            u = self._r_spike.random(n)
            base = np.where(np.isfinite(ranges), ranges, self.range_max)
            lo = self.range_min
            short_r = lo + u * np.maximum(base - lo, 0.0)
            long_r = base + 1.0 + 9.0 * u
            long_r = np.where(long_r > self.range_max, math.inf, long_r)
            r = np.where(spike & short, short_r, np.where(spike & ~short, long_r, r))
            self.counts["noise_spike"] += int(np.count_nonzero(spike))
        return r

    def _solver_step(self, t: float) -> None:
        if self.backend is None:
            return
        cfg = self.cfg
        kind = next((k for t0, t1, k in cfg.solver_failure_windows if _in(t, t0, t1)), None)
        if kind is None:
            if self._burst_left <= 0 and cfg.solver_failure_prob > 0.0 \
                    and self._r_solver.random() < cfg.solver_failure_prob:
                self._burst_left = int(self._r_solver.integers(1, cfg.solver_failure_steps + 1))
                self._burst_kind = str(self._r_solver.choice(list(cfg.solver_failure_kinds)))
                self.counts["solver_failure_bursts"] += 1
            if self._burst_left > 0:
                self._burst_left -= 1
                kind = self._burst_kind
        self.backend.mode = kind
        if kind is not None:
            self.counts["solver_failure_scans"][kind] += 1

    def no_scan(self, t: float):
        """(command, verdict, hold) for a scan that did not arrive: hold the last command until the timeout."""
        from mpc_wall.follower import DriveCommand

        steer, speed = self._last
        if self.backend is not None:
            self.backend.mode = None
        if t - self._last_scan_t > self.cfg.scan_timeout + 1e-9:
            if speed != 0.0:
                self.counts["stale_scan_stops"] += 1
            return (DriveCommand(steer, 0.0, "stale_scan", t), SafetyVerdict(False, "no_scan", math.nan, math.nan,
                                                                              math.nan), False)
        return DriveCommand(steer, speed, "scan_lost", t), SafetyVerdict(False, "no_scan", math.nan, math.nan,
                                                                          math.nan), True

    def commanded(self, t: float, steering: float, speed: float, hold: bool) -> None:
        """The command about to go to the car (hold = none, the car keeps the last)."""
        if hold:
            return
        self._last = (float(steering), float(speed))
        if self.cfg.delays:
            extra = self.cfg.scan_latency + self._r_delay.uniform(0.0, self.cfg.scan_jitter)
            self._sim.car.config = replace(self._dyn, latency=self._dyn.latency + extra)
            self.counts["delayed_command"] += 1

    def summary(self) -> dict:
        out = dict(self.counts)
        out["solver_failure_scans"] = dict(self.counts["solver_failure_scans"])
        out["solver_failed_solves"] = dict(self.backend.failed_solves) if self.backend is not None else \
            {k: 0 for k in SOLVER_FAILURE_KINDS}
        return out


# ============================================================================ unsafe commands
def unsafe_commands(log, velocity: float, vehicle: VehicleParams | None = None) -> int:
    """Rows of a RunLog whose command is unsafe: non-finite steering or speed, |steering| above the
    vehicle limit, speed < 0 or above the configured velocity (the follower's and the drive's)."""
    veh = vehicle or VehicleParams()
    lim = veh.max_steering_angle + 1e-12
    st, cs, ds = log.cmd_steering, log.cmd_speed, log.drive_speed
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(st) | ~np.isfinite(cs) | ~np.isfinite(ds) | (np.abs(st) > lim)
        bad |= (cs < 0.0) | (ds < 0.0) | (cs > velocity + 1e-12) | (ds > velocity + 1e-12)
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


def run_fault_task(task: tuple) -> dict:
    """Worker: one (scenario, controller, seed[, FaultConfig]) with faults -> a JSON-ready row."""
    from mpc_wall.sim.env import SimConfig, run_episode
    from mpc_wall.sim.scenarios import make_scenario

    name, controller, seed = task[:3]
    base = task[3] if len(task) > 3 and task[3] is not None else CAMPAIGN_FAULTS
    scenario = make_scenario(name)
    faults = replace(base, seed=fault_seed(name, controller, seed))
    row = {"scenario": name, "controller": controller, "group": scenario.group, "seed": seed,
           "fault_seed": faults.seed}
    w0 = time.perf_counter()
    try:
        log = run_episode(scenario, controller, SimConfig(seed=seed + scenario.seed), faults=faults)
    except Exception as exc:  # noqa: BLE001 - a crash is a finding, not a lost campaign
        row.update(error=f"{type(exc).__name__}: {exc}", collision=None, unsafe_commands=None)
        return row
    src, cnt = np.unique(np.asarray(log.source, dtype=object).astype(str), return_counts=True)
    clear = log.clearance[np.isfinite(log.clearance)]
    row.update(
        scans=int(log.t.size), duration=float(log.t[-1] + log.dt) if log.t.size else 0.0,
        end_reason=log.end_reason, collision=bool(log.collided),
        min_clearance=float(clear.min()) if clear.size else None,
        unsafe_commands=unsafe_commands(log, scenario.velocity),
        sources={str(s): int(c) for s, c in zip(src, cnt, strict=True)},
        safety_stops=int(np.count_nonzero(np.diff(np.concatenate([[0], log.safety_stop.astype(int)])) == 1)),
        safety_stop_scans=int(np.count_nonzero(log.safety_stop)),
        faults=log.faults, travelled=float(log.travelled), wall_time=time.perf_counter() - w0)
    return row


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


SOURCE_ORDER = ("pd", "front_turn", "no_wall", "mpc", "mpc_shifted", "pd_fallback", "stop", "pp", "pp_no_path",
                "invalid_scan",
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
                    "finished": sum(1 for r in ok if r["end_reason"] == "finished")}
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
              "| scenario | ctrl | end | collision | min clear [m] | unsafe | stops | faults | sources |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['scenario']} | {r['controller']} | ERROR: {r['error']} |||||||")
            continue
        src = ", ".join(f"{s} {c}" for s, c in sorted(r["sources"].items(), key=lambda x: -x[1]))
        mc = "-" if r["min_clearance"] is None else f"{r['min_clearance']:.3f}"
        lines.append(f"| {r['scenario']} | {r['controller']} | {r['end_reason']} | {'YES' if r['collision'] else 'no'}"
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


def _stop_scenario(speed: float, box_x: float | None, t0: float, t_end: float):
    """A straight corridor (right wall y = 0, left wall y = 3), the car at y = 1 heading +x; a box across the
    whole lane (y 0.05 .. 2.95) whose near face is at x = box_x, present from t0 on (None = no box)."""
    from mpc_wall.sim.scenarios import Scenario
    from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld

    walls = SegmentWorld.from_polylines([[(-3.0, 0.0), (60.0, 0.0)], [(-3.0, _CORRIDOR), (60.0, _CORRIDOR)]])
    movers = ()
    if box_x is not None:
        cx, cy = box_x + 0.5 * _BOX_DEPTH, 0.5 * _CORRIDOR
        movers = (MovingBox(path=((t0, cx, cy), (t_end + 10.0, cx, cy)), size=(_BOX_DEPTH, _CORRIDOR - 0.1)),)
    right = SegmentWorld.from_polylines([[(-3.0, 0.0), (60.0, 0.0)]])
    return Scenario(f"stop_v{speed:.1f}", "an obstacle appears across the lane at the stopping distance",
                    Scene(walls, movers), (0.0, 1.0, 0.0), -1, 1.0, speed, right, max_time=t_end)


def stop_run(controller: str, speed: float) -> dict:
    """The box appears at the first scan at or after t0 (the car at `speed` for >= 1 s) with its near face
    exactly stopping.distance(speed) ahead of the front bumper; the run goes on until the car has stood
    still for 1 s. Returns the margins."""
    from mpc_wall.sim.collision import Footprint
    from mpc_wall.sim.env import SimConfig, follower_config, run_episode
    from mpc_wall.sim.world import Scene, SegmentWorld

    veh = VehicleParams()
    t_acc = speed / veh.max_accel
    t0 = round(t_acc + 1.0, 3)
    t_end = t0 + speed / veh.max_decel + 2.0
    probe = _stop_scenario(speed, None, t0, t_end)
    fcfg = follower_config(probe, controller, veh)
    stopping = fcfg.safety.stopping
    d_stop = stopping.distance(speed)
    free = run_episode(probe, controller, SimConfig(seed=0), max_time=t0 + 0.1)
    k0 = int(np.searchsorted(free.t, t0 - 1e-9))
    t_scan = float(free.t[k0])
    bumper_x = float(free.x[k0] + veh.front_overhang * math.cos(free.theta[k0]))
    v0 = float(free.speed[k0])
    box_x = bumper_x + d_stop
    scen = _stop_scenario(speed, box_x, t_scan - 1e-6, t_end)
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
    return {"controller": controller, "speed": speed, "speed_at_t0": v0, "stopping_distance": d_stop,
            "t0": t_scan, "detect_delay": (float(log.t[k_stop]) - t_scan) if k_stop is not None else None,
            "stop_reason": log.safety_reason[k_stop] if k_stop is not None else None,
            "stopped_after": float(log.t[k_still] - t_scan) if k_still < log.t.size else None,
            "travelled_after": float(np.hypot(log.x[-1] - log.x[k0], log.y[-1] - log.y[k0])),
            "final_clearance": float(gaps[-1]), "min_clearance": float(gaps.min()),
            "margin_predicted": d_stop - need, "contact": bool(log.collided or gaps.min() <= 0.0),
            "stopped": bool(log.speed[-1] <= 1e-6), "sources_after": sorted(set(log.source[k0:]))}


def stop_test(speeds: Sequence[float] = STOP_TEST_SPEEDS, controllers: Sequence[str] = ("pd", "mpc")) -> list[dict]:
    return [stop_run(c, v) for c in controllers for v in speeds]


def stop_table(rows: list[dict]) -> list[str]:
    lines = ["Obstacle across the lane appearing exactly d(v) ahead of the front bumper, the car at v, straight "
             "along a wall; safety check last; d(v) = stopping model of the follower's SafetyConfig. margin = "
             "final bumper clearance [m]; predicted = d(v) - v (T_scan + 20 ms) - v^2 / (2 max_decel).", "",
             "| ctrl | v [m/s] | v at t0 | d(v) [m] | detect [s] | reason | stopped after [s] | final clearance [m] | "
             "min clearance [m] | predicted [m] | contact |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        det = "-" if r["detect_delay"] is None else f"{r['detect_delay']:.3f}"
        sa = "-" if r["stopped_after"] is None else f"{r['stopped_after']:.3f}"
        lines.append(f"| {r['controller']} | {r['speed']:.1f} | {r['speed_at_t0']:.3f} | {r['stopping_distance']:.3f} |"
                     f" {det} | {r['stop_reason']} | {sa} | {r['final_clearance']:.3f} | {r['min_clearance']:.3f} | "
                     f"{r['margin_predicted']:.3f} | {'YES' if r['contact'] else 'no'} |")
    return lines


__all__ = ["CAMPAIGN_FAULTS", "FAULT_KINDS", "SOLVER_FAILURE_KINDS", "FaultBackend", "FaultConfig", "FaultInjector",
           "campaign", "stop_run", "stop_table", "stop_test", "unsafe_commands"]
