"""Fault injection for the closed loop (the campaign that uses it: sim.campaign).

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
  (the same seam tests/test_corridor_mpc.py uses), so the MPC walks mpc -> mpc_shifted -> pd_fallback -> stop.
* latency / jitter: the command answering the scan takes effect scan_latency + U(0, scan_jitter) [s]
  later than the nominal actuation latency (a scan delivered late, or a command applied late: the
  same thing to the plant; FIFO, commands are not reordered).
* steering lag: the plant's servo time constant becomes steering_time_constant [s] (the follower keeps
  its nominal model).

The corrupted scan goes to the follower and to the safety check alike (the safety check is the last
block in the command path and sees what the real sensor delivers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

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
        from mpc_wall.qp import QPResult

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
        from mpc_wall.command import DriveCommand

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


__all__ = ["CAMPAIGN_FAULTS", "FAULT_KINDS", "SOLVER_FAILURE_KINDS", "FaultBackend", "FaultConfig", "FaultInjector"]
