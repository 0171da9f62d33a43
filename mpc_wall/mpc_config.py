"""MPC settings (frozen, validated dataclasses; kept apart from corridor_mpc.py so that
mpc_wall.config can import them without importing CasADi/OSQP).

The optimal control problem itself is stated in mpc_wall/corridor_mpc.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.models.validation import require_number

TERMINAL_COSTS = ("riccati", "diagonal")
#: the QP solvers of `MPCConfig.solver` (mpc_wall.qp_backends.make_backend)
SOLVERS = ("piqp", "osqp")


def _number(name: str, value: object, *, positive: bool = False, nonnegative: bool = False) -> None:
    require_number("MPCConfig", name, value, minimum=0.0 if positive or nonnegative else None, strict=positive)


def _integer(name: str, value: object, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"MPCConfig.{name} must be an int >= {minimum}, got {value!r}")


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the MPC (mpc_wall.corridor_mpc.CorridorMPC; its own further settings are CorridorConfig's).

    Horizon (non-uniform: short steps first for the steering servo, long steps
    later to see the corner):
        horizon_steps: N, number of steps (>= 2). Ignored when time_steps is given.
        horizon_time: T = sum of the steps [s]. 2.0 s covers, at 4 m/s, the seed
            stopping distance (2.0 m) plus a 90 deg full-lock corner (1.45 m arc)
            with margin (8 m of travel), and at 1 m/s the 0.5 m stopping distance
            plus the corner (2.0 m).
        dt_ratio: last step / first step [-] (>= 1); steps grow linearly.
        time_steps: explicit step lengths [s] (overrides the three above).

    Weights (stage weights are per second of horizon, multiplied by dt_k):
        w_lateral: (the LiDAR's lateral offset from the reference path, the path at the desired distance
            from the wall)^2 [1/(m^2 s)].
        w_steering: steering angle^2 [1/(rad^2 s)].
        w_steering_rate: steering rate^2 in the benchmarks' closed-loop cost (benchmarks.scenarios.Run.cost)
            [s/rad^2]; the corridor MPC's own weight is CorridorConfig.w_steering_rate.
        w_speed: (speed - commanded velocity)^2 [s/m^2].
        w_accel: acceleration^2 [s^3/m^2].
        terminal: "riccati" (the discrete LQR cost-to-go of the lateral dynamics
            at the commanded velocity and the last step; falls back to
            "diagonal" at standstill) or "diagonal".
        terminal_factor: diagonal terminal weight = factor x stage weight [s].
        slack_l1: exact L1 penalty on soft-constraint violations [1/m].
        slack_l2: L2 penalty on soft-constraint violations [1/m^2].

    Behaviour:
        max_decel: largest planned deceleration, positive [m/s^2] (also capped
            by vehicle.max_decel).
        delay: compute + actuation latency; the initial state is propagated by
            it with the current command before solving [s]. Also, for every
            controller, when a command acts in the speed estimate without odometry.
        integrator_substeps: RK4 sub-steps per horizon step.

    Solver and fallback:
        solver: the QP solver, "piqp" (default: PIQP's proximal interior point, mpc_wall.qp_backends.PIQPBackend)
            or "osqp" (OSQP's ADMM, mpc_wall.qp.OSQPBackend). Why PIQP: on the corridor MPC's own QPs
            (`python -m benchmarks.bench_qp`, 22,829 recorded instances) it needs 11 iterations at the median,
            17 at p99 and 50 at most, where OSQP needs > 50 on 47 % and hits max_iter on 145; its p99 solve is
            0.66 ms, OSQP's 20 ms. OSQP's iterations grow with the conditioning of the scan's half-planes, so with
            its wall-clock cap a loaded CPU changed the car's path (the generalisation suite's real-time pass).
        max_iter: iteration cap per solve (OSQP's ADMM; PIQP takes min(max_iter, PIQPBackend.MAX_ITER = 100)).
        time_limit: OSQP's wall-clock cap per solve [s]. PIQP has none: its iteration cap bounds a solve.
        eps_abs, eps_rel: the solver's tolerances (both solvers').
        rho: OSQP's ADMM step size (its default) [-].
        adaptive_rho: let OSQP adapt rho during a solve. On: measured on mpc_v1 (the previous MPC, since
            deleted), a fixed rho halved the inside-corner benchmark's p99 iterations (174 vs 396), but the
            hard solves (the d = 0.25 m front-turn corners, the inner-wall loop) failed and fell back (92 steps
            not from a fresh solve and a safety stop at d = 0.25 m, 0.5 m/s); `python -m benchmarks.osqp_settings`.
        check_termination: OSQP checks convergence every this many iterations (the least
            number of iterations of a solve). Measured on mpc_v1 (deleted): at 5 its loose iterates
            picked the wrong plan at the 3.5 m/s inside corner (0.024 m from the wall, ending at 1.35 m/s
            instead of 3.5 m/s); `python -m benchmarks.osqp_settings`.
        max_shifted_steps: consecutive failed solves answered from the shifted
            previous plan ("mpc_shifted") before the PD law takes over.
        max_pd_steps: further failed solves answered by the PD law
            ("pd_fallback") before the car stops ("stop").

    """

    horizon_steps: int = 20
    horizon_time: float = 2.0
    dt_ratio: float = 4.0
    time_steps: tuple[float, ...] | None = None
    w_lateral: float = 30.0
    w_steering: float = 1.0
    w_steering_rate: float = 0.05
    w_speed: float = 2.0
    w_accel: float = 0.1
    terminal: str = "riccati"
    terminal_factor: float = 5.0
    slack_l1: float = 30.0
    slack_l2: float = 300.0
    max_decel: float = 3.0
    delay: float = 0.02
    integrator_substeps: int = 1
    solver: str = "piqp"
    max_iter: int = 4000
    time_limit: float = 0.01
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    rho: float = 0.1
    adaptive_rho: bool = True
    check_termination: int = 10
    max_shifted_steps: int = 3
    max_pd_steps: int = 40

    def __post_init__(self) -> None:
        _integer("horizon_steps", self.horizon_steps, 2)
        _number("horizon_time", self.horizon_time, positive=True)
        _number("dt_ratio", self.dt_ratio, positive=True)
        if self.dt_ratio < 1.0:
            raise ValueError(f"MPCConfig.dt_ratio must be >= 1, got {self.dt_ratio!r}")
        if self.time_steps is not None:
            try:
                steps = tuple(float(s) for s in self.time_steps)  # type: ignore[union-attr]
            except (TypeError, ValueError):
                raise ValueError(f"MPCConfig.time_steps must be a sequence of numbers, got {self.time_steps!r}") from None
            if len(steps) < 2 or not all(math.isfinite(s) and s > 0.0 for s in steps):
                raise ValueError("MPCConfig.time_steps must hold >= 2 finite steps > 0 [s]")
            object.__setattr__(self, "time_steps", steps)
        for name in ("w_lateral", "w_steering", "w_speed", "terminal_factor", "slack_l1", "slack_l2", "max_decel",
                     "delay"):
            _number(name, getattr(self, name), nonnegative=True)
        _number("w_steering_rate", self.w_steering_rate, positive=True)
        _number("w_accel", self.w_accel, positive=True)
        if self.terminal not in TERMINAL_COSTS:
            raise ValueError(f"MPCConfig.terminal must be one of {TERMINAL_COSTS}, got {self.terminal!r}")
        if self.delay > 0.5:
            raise ValueError(f"MPCConfig.delay must be <= 0.5 s, got {self.delay!r}")
        _integer("integrator_substeps", self.integrator_substeps, 1)
        if self.solver not in SOLVERS:
            raise ValueError(f"MPCConfig.solver must be one of {SOLVERS}, got {self.solver!r}")
        _integer("max_iter", self.max_iter, 1)
        _number("time_limit", self.time_limit, positive=True)
        _number("eps_abs", self.eps_abs, positive=True)
        _number("eps_rel", self.eps_rel, nonnegative=True)
        _number("rho", self.rho, positive=True)
        if not isinstance(self.adaptive_rho, bool):
            raise ValueError(f"MPCConfig.adaptive_rho must be a bool, got {self.adaptive_rho!r}")
        _integer("check_termination", self.check_termination, 1)
        _integer("max_shifted_steps", self.max_shifted_steps, 0)
        _integer("max_pd_steps", self.max_pd_steps, 0)

    @property
    def steps(self) -> np.ndarray:
        """The horizon step lengths dt_k [s], shape (N,)."""
        if self.time_steps is not None:
            return np.asarray(self.time_steps, dtype=float)
        n = self.horizon_steps
        ramp = np.linspace(1.0, self.dt_ratio, n)
        return self.horizon_time * ramp / ramp.sum()

    @property
    def n_steps(self) -> int:
        """N [-]."""
        return len(self.time_steps) if self.time_steps is not None else self.horizon_steps


@dataclass(frozen=True)
class CorridorConfig:
    """Settings of the corridor MPC (mpc_wall.corridor_mpc; its horizon, weights and solver settings are
    MPCConfig's).

    Attributes:
        halfplanes: M, half-planes per stage separating the body from the scan points [-] (>= 1).
        reach: scan points farther than this from the body at a stage's guess pose give no half-plane [m] (> 0).
        margin: clearance kept beyond the safety monitor's side distance [m] (>= 0).
        arc_margin: the front zone's free length kept beyond the stopping distance, on top of the monitor's
            release margin (so that a plan that moves also releases a stop) [m] (>= 0).
        w_progress: reward per metre of path travelled by the horizon's end [1/m] (>= 0); 0 = speed tracking only.
        guess: the linearisation trajectory: "pursuit" (the pure-pursuit rollout on this scan's path, every
            scan) or "shifted" (the previous plan's inputs shifted, real-time iteration; pursuit without one).
        w_heading: (heading - the path's tangent angle, unwrapped along the path)^2 [1/(rad^2 s)] (>= 0).
        w_steering_rate: steering rate^2 [s/rad^2] (> 0: the Riccati terminal cost needs it).
        predict_time: moving objects (safety.movers) are predicted at their velocity for up to this long [s]
            (>= 0): their points are also constraints where they will be at each stage (0 = not predicted).
    """

    halfplanes: int = 4
    reach: float = 1.0
    margin: float = 0.02
    arc_margin: float = 0.02
    w_progress: float = 0.0
    guess: str = "pursuit"
    w_heading: float = 3.0
    w_steering_rate: float = 0.5
    predict_time: float = 2.0

    def __post_init__(self) -> None:
        if self.guess not in ("pursuit", "shifted"):
            raise ValueError(f"CorridorConfig.guess must be 'pursuit' or 'shifted', got {self.guess!r}")
        if isinstance(self.halfplanes, bool) or not isinstance(self.halfplanes, int) or self.halfplanes < 1:
            raise ValueError(f"CorridorConfig.halfplanes must be an int >= 1, got {self.halfplanes!r}")
        require_number("CorridorConfig", "reach", self.reach, minimum=0.0, strict=True)
        for name in ("margin", "arc_margin", "w_progress", "w_heading", "predict_time"):
            require_number("CorridorConfig", name, getattr(self, name), minimum=0.0)
        require_number("CorridorConfig", "w_steering_rate", self.w_steering_rate, minimum=0.0, strict=True)
