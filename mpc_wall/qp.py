r"""The QP core of the MPC (mpc_wall.corridor_mpc): the kinematic bicycle in CasADi, its discretisation and
Jacobians over a horizon, a solved plan, and the sparse-QP backends (set up once, values updated per solve).

Model (rear-axle reference, L = wheelbase [m]):
    state s = (x [m], y [m], theta [rad], delta [rad], v [m/s]), input u = (delta_dot [rad/s], a [m/s^2])
    x' = v cos(theta),  y' = v sin(theta),  theta' = v tan(delta) / L,  delta' = delta_dot,  v' = a
discretised with RK4 (`substeps` sub-steps per step) over the steps dt_0 .. dt_{N-1} [s]; linearised as
    s_{k+1} = A_k s_k + B_k u_k + c_k  around a rollout (one CasADi call gives the rollout and every A_k, B_k).
QP: min 0.5 z'Pz + q'z  s.t.  lo <= A z <= hi  (QPBackend; OSQPBackend is OSQP 1.x: setup once, update values
and bounds, warm start, solve with an iteration and time cap; the status is always checked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from mpc_wall.controllers import clip_steering
from mpc_wall.models.bicycle import arc_step
from mpc_wall.mpc_config import MPCConfig

NX, NU = 5, 2
IX, IY, ITH, IDL, IV = range(NX)  # state components
IRATE, IACC = range(NU)  # input components


# --------------------------------------------------------------------------- model
def bicycle_ode(s: ca.SX, u: ca.SX, wheelbase: float) -> ca.SX:
    """Continuous dynamics s' = f(s, u) (see the module docstring)."""
    return ca.vertcat(s[IV] * ca.cos(s[ITH]), s[IV] * ca.sin(s[ITH]), s[IV] * ca.tan(s[IDL]) / wheelbase,
                      u[IRATE], u[IACC])


def step_function(wheelbase: float, substeps: int) -> ca.Function:
    """F(s, u, dt) -> s+ : RK4 with `substeps` sub-steps (SX)."""
    s = ca.SX.sym("s", NX)
    u = ca.SX.sym("u", NU)
    dt = ca.SX.sym("dt")
    h = dt / substeps
    x = s
    for _ in range(substeps):
        k1 = bicycle_ode(x, u, wheelbase)
        k2 = bicycle_ode(x + 0.5 * h * k1, u, wheelbase)
        k3 = bicycle_ode(x + 0.5 * h * k2, u, wheelbase)
        k4 = bicycle_ode(x + h * k3, u, wheelbase)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [s, u, dt], [x], ["s", "u", "dt"], ["s_next"])


@dataclass(frozen=True)
class Linearisation:
    """CasADi functions of the discrete model, built once.

    Attributes:
        step: F(s, u, dt) -> s+.
        jac: J(s, u, dt) -> (A nonzeros, B nonzeros, c = F - A s - B u).
        rollout_and_jacobians: [s0, vec(U)] -> [vec(S (5,N+1)), vec(A_nz (nnzA,N)), vec(B_nz (nnzB,N)), vec(c (5,N))].
        a_rows, a_cols, b_rows, b_cols: structural nonzeros of A = dF/ds and B = dF/du.
    """

    step: ca.Function
    jac: ca.Function
    rollout_and_jacobians: ca.Function
    a_rows: np.ndarray
    a_cols: np.ndarray
    b_rows: np.ndarray
    b_cols: np.ndarray


def build_linearisation(wheelbase: float, substeps: int, steps: np.ndarray) -> Linearisation:
    """Discrete dynamics, Jacobians (mapped over the horizon) and the rollout, as one SX function.

    The step lengths are baked in; the horizon function takes one vector
    [s0 (5), vec(U) (2N)] and returns one vector [vec(S), vec(A_nz), vec(B_nz), vec(c)]
    (column-major), so a call costs one conversion each way.
    """
    n_steps = int(steps.shape[0])
    F = step_function(wheelbase, substeps)
    s = ca.SX.sym("s", NX)
    u = ca.SX.sym("u", NU)
    dt = ca.SX.sym("dt")
    sn = F(s, u, dt)
    A = ca.jacobian(sn, s)
    B = ca.jacobian(sn, u)
    c = sn - ca.mtimes(A, s) - ca.mtimes(B, u)
    a_sp, b_sp = A.sparsity(), B.sparsity()
    J = ca.Function("J", [s, u, dt], [ca.vertcat(*A.nonzeros()), ca.vertcat(*B.nonzeros()), c])
    arg = ca.SX.sym("arg", NX + NU * n_steps)
    s0 = arg[:NX]
    U = ca.reshape(arg[NX:], NU, n_steps)
    D = ca.DM(np.asarray(steps, dtype=float)).T
    S_rest = F.mapaccum("roll", n_steps)(s0, U, D)
    S = ca.horzcat(s0, S_rest)
    Anz, Bnz, C = J.map(n_steps)(S[:, :n_steps], U, D)
    out = ca.vertcat(ca.vec(S), ca.vec(Anz), ca.vec(Bnz), ca.vec(C))
    fun = ca.Function("rollout_and_jacobians", [arg], [out], {"cse": True})
    ar, ac = a_sp.get_triplet()
    br, bc = b_sp.get_triplet()
    return Linearisation(F, J, fun, np.asarray(ar), np.asarray(ac), np.asarray(br), np.asarray(bc))


class BufferedCall:
    """A one-input, one-output CasADi Function evaluated in place on NumPy buffers (Function.buffer).

    Calling the Function object converts NumPy -> DM -> NumPy (~50 us a call, more than the SX
    evaluation itself); the buffer interface evaluates straight from and into preallocated arrays.
    __call__ returns a fresh copy of the result (the plan keeps views of it).
    """

    def __init__(self, fun: ca.Function) -> None:
        if fun.n_in() != 1 or fun.n_out() != 1:
            raise ValueError("BufferedCall needs a Function with one input and one output")
        self._arg = np.zeros(fun.nnz_in(0))
        self._res = np.zeros(fun.nnz_out(0))
        self._buf, self._eval = fun.buffer()
        self._buf.set_arg(0, memoryview(self._arg))
        self._buf.set_res(0, memoryview(self._res))

    def __call__(self, arg: np.ndarray) -> np.ndarray:
        self._arg[:] = arg
        self._eval()
        return self._res.copy()


@dataclass(frozen=True)
class MPCPlan:
    """A solved horizon.

    Attributes:
        times: stage times from the solve instant [s], shape (N+1,).
        states: (N+1, 5) states; inputs: (N, 2) inputs.
        slack: largest soft-constraint violation [m].
        iterations: solver iterations. solve_time: solver time [s].
        objective: QP objective including the constant terms of the references [-]
            (the OCP cost of the linearised problem).
    """

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    slack: float
    iterations: int
    solve_time: float
    objective: float = math.nan

    def state_at(self, t: float) -> np.ndarray:
        """Linear interpolation of the states at time t [s] (clamped to the horizon)."""
        t = min(max(t, 0.0), float(self.times[-1]))
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        k = min(k, self.times.shape[0] - 2)
        a = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
        return (1.0 - a) * self.states[k] + a * self.states[k + 1]


# --------------------------------------------------------------------------- QP backend
@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        ok: solved (or solved inaccurate) with a finite solution.
        status: solver status text.
        x, y: primal / dual solution (None on failure).
        iterations: solver iterations.
        solve_time: solver time [s].
    """

    ok: bool
    status: str
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    iterations: int = 0
    solve_time: float = 0.0
    objective: float = math.nan


class QPBackend(Protocol):
    """A sparse QP min 0.5 z'Pz + q'z s.t. lo <= Az <= hi, set up once, updated per solve."""

    def setup(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, lo: np.ndarray, hi: np.ndarray,
              cfg: MPCConfig) -> None: ...

    def solve(self, q: np.ndarray, Ax: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              x_warm: np.ndarray | None, y_warm: np.ndarray | None) -> QPResult: ...


_OSQP_OK = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


class OSQPBackend:
    """OSQP 1.x: setup once, then update(q, l, u, Ax) + warm start + solve."""

    def __init__(self) -> None:
        self._solver: osqp.OSQP | None = None

    def setup(self, P, q, A, lo, hi, cfg: MPCConfig) -> None:
        self._solver = osqp.OSQP()
        self._solver.setup(P, q, A, lo, hi, verbose=False, warm_starting=True, polishing=False,
                           max_iter=cfg.max_iter, time_limit=cfg.time_limit, eps_abs=cfg.eps_abs,
                           eps_rel=cfg.eps_rel, rho=cfg.rho, adaptive_rho=cfg.adaptive_rho,
                           check_termination=cfg.check_termination)

    def solve(self, q, Ax, lo, hi, x_warm, y_warm) -> QPResult:
        solver = self._solver
        if solver is None:
            return QPResult(False, "not set up")
        solver.update(q=q, l=lo, u=hi, Ax=Ax)
        if x_warm is not None:
            solver.warm_start(x=x_warm, y=y_warm)
        else:
            solver.warm_start(x=np.zeros(q.shape[0]), y=np.zeros(lo.shape[0]))
        res = solver.solve(raise_error=False)
        info = res.info
        ok = info.status_val in _OSQP_OK and res.x is not None and bool(np.all(np.isfinite(res.x)))
        return QPResult(ok, str(info.status), res.x if ok else None, res.y if ok else None,
                        int(info.iter), float(info.solve_time + info.update_time), float(info.obj_val))


# --------------------------------------------------------------------------- per-scan helpers of both laws
#: the scan period assumed before a second scan tells it [s]
NOMINAL_PERIOD = 0.025


def elapsed_since(stamp: float, last: float, horizon: float, has_plan: bool) -> float:
    """Time since the last command [s]: the stamp difference (capped at the horizon); NOMINAL_PERIOD when the stamps
    do not tell (missing, equal or backwards) after a first scan; 0 on the very first."""
    if math.isfinite(stamp) and math.isfinite(last) and stamp > last:
        return min(stamp - last, horizon)
    return NOMINAL_PERIOD if math.isfinite(last) or has_plan else 0.0


def delayed_state(steering: float, speed: float, delay: float, wheelbase: float, max_steering: float) -> np.ndarray:
    """The initial state (x, y, theta, delta, v): the current pose propagated by `delay` [s] on the current
    command's arc (steering [rad] clipped to +-max_steering) at `speed` [m/s]."""
    delta = clip_steering(steering, max_steering)
    pose = np.zeros(3)
    if delay > 0.0:
        pose = arc_step(pose, speed, delta, delay, wheelbase)
    return np.array([pose[0], pose[1], pose[2], delta, speed])


def shifted_inputs(plan: MPCPlan | None, times: np.ndarray, elapsed: float) -> np.ndarray | None:
    """A plan's inputs at t_k + elapsed, k = 0..N-1 (the last one held, its steering rate 0 past the plan's end);
    None without a plan."""
    if plan is None:
        return None
    t = times[:-1] + elapsed
    k = np.clip(np.searchsorted(plan.times, t, side="right") - 1, 0, times.shape[0] - 2)
    U = plan.inputs[k].copy()
    U[t >= plan.times[-1] - 1e-12, IRATE] = 0.0
    return U
