"""Reference NMPC (CasADi Opti + ipopt) of the same OCP as mpc_wall.mpc, for tests and benchmarks only.

Same model (the RK4 step function of mpc_wall.mpc), time steps, cost (with the
same terminal matrix), hard limits and soft constraints, but solved as a full
nonlinear program: exact distances (line / circle around the wall end / wall
ahead), exact stop point, no linearisation. `NMPCLaw` is MPCLaw with this solver
in place of the QP, so the closed loops are comparable.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from mpc_wall.config import FollowerConfig
from mpc_wall.mpc import (
    IDL,
    ITH,
    IV,
    IX,
    IY,
    NU,
    NX,
    MPCLaw,
    MPCPlan,
    MPCProblem,
    QPResult,
    build_linearisation,
    riccati_terminal,
)


class NMPCReference:
    """The OCP as an Opti problem, built once with parameters; `solve(problem, U_ref, y)` per instance."""

    def __init__(self, cfg: FollowerConfig, max_iter: int = 200) -> None:
        self.cfg = cfg
        m, veh = cfg.mpc, cfg.vehicle
        self.dt = m.steps
        self.n = n = self.dt.shape[0]
        self.times = np.concatenate(([0.0], np.cumsum(self.dt)))
        lin = build_linearisation(veh.wheelbase, m.integrator_substeps, self.dt)
        PT = riccati_terminal(lin, cfg, float(self.dt[-1])) if m.terminal == "riccati" else None
        if PT is None:
            f = m.terminal_factor
            PT = np.diag([f * m.w_lateral, f * m.w_heading, f * m.w_steering])
        margin = 0.5 * veh.width + cfg.safety.side_distance
        decel = min(m.max_decel, veh.max_decel)
        opti = ca.Opti()
        S = opti.variable(NX, n + 1)
        U = opti.variable(NU, n)
        ss = opti.variable(n)
        sf = opti.variable(n)
        p_x0 = opti.parameter(NX)
        p_wall = opti.parameter(4)  # side, normal_x, normal_y, offset
        p_end = opti.parameter(3)  # has_end, end_x, end_y
        p_turn = opti.parameter(4)  # has_turn, normal_x, normal_y, offset
        p_front = opti.parameter(4)  # active, normal_x, normal_y, offset
        p_vref = opti.parameter()
        side = p_wall[0]
        wx, wy = -side * p_wall[2], side * p_wall[1]

        def pieces(px, py):
            d = p_wall[1] * px + p_wall[2] * py - p_wall[3]
            ref = ca.atan2(wy, wx)
            dx, dy = px - p_end[1], py - p_end[2]
            beyond = ca.logic_and(p_end[0] > 0.5, dx * wx + dy * wy > 0.0)
            d = ca.if_else(beyond, ca.sqrt(dx * dx + dy * dy + 1e-12), d)
            ref = ca.if_else(beyond, ca.atan2(side * dx, -side * dy), ref)
            dt_ = p_turn[3] - (p_turn[1] * px + p_turn[2] * py)
            on = ca.logic_and(p_turn[0] > 0.5, dt_ < d)
            d = ca.if_else(on, dt_, d)
            ref = ca.if_else(on, ca.atan2(-side * p_turn[1], side * p_turn[2]), ref)
            return d, ref

        F = self._F = lin.step
        opti.subject_to(S[:, 0] == p_x0)
        cost = 0
        lx, ly, fo = veh.lidar_x, veh.lidar_y, veh.front_overhang
        stop = cfg.safety.stopping
        for k in range(n + 1):
            th = S[ITH, k]
            d, ref = pieces(S[IX, k] + lx * ca.cos(th) - ly * ca.sin(th), S[IY, k] + lx * ca.sin(th) + ly * ca.cos(th))
            e = d - cfg.desired_distance
            # heading error wrapped next to the state (as the QP unwraps the reference)
            psi = ca.atan2(ca.sin(th - ref), ca.cos(th - ref))
            if k < n:
                opti.subject_to(S[:, k + 1] == F(S[:, k], U[:, k], self.dt[k]))
                dtk = float(self.dt[k])
                if k > 0:
                    cost += dtk * (m.w_lateral * e ** 2 + m.w_heading * psi ** 2 + m.w_steering * S[IDL, k] ** 2)
                    if m.speed_modulation:
                        cost += m.w_speed * dtk * (S[IV, k] - p_vref) ** 2
                cost += dtk * (m.w_steering_rate * U[0, k] ** 2 + m.w_accel * U[1, k] ** 2)
            else:
                z = ca.vertcat(e, psi, S[IDL, k])
                cost += ca.mtimes([z.T, ca.DM(PT), z])
                if m.speed_modulation:
                    cost += m.terminal_factor * m.w_speed * float(self.dt[-1]) * (S[IV, k] - p_vref) ** 2
            if k >= 1:
                x, y = S[IX, k], S[IY, k]
                d_r, _ = pieces(x, y)
                d_b, _ = pieces(x + fo * ca.cos(th), y + fo * ca.sin(th))
                opti.subject_to(d_r + ss[k - 1] >= margin)
                opti.subject_to(d_b + ss[k - 1] >= margin)
                v = S[IV, k]
                if stop.model == "seed":
                    dstop = ca.fmax(stop.min_distance, stop.time_gain * v)
                else:
                    dstop = stop.d0 + v * stop.reaction_time + v * v / (2.0 * stop.brake_decel)
                reach = fo + dstop
                g = p_front[1] * (x + reach * ca.cos(th)) + p_front[2] * (y + reach * ca.sin(th)) - sf[k - 1]
                opti.subject_to(p_front[0] * (g - p_front[3] + margin) <= 0.0)
        cost += m.slack_l1 * (ca.sum1(ss) + ca.sum1(sf)) + m.slack_l2 * (ca.sumsqr(ss) + ca.sumsqr(sf))
        opti.minimize(cost)
        opti.subject_to(opti.bounded(-veh.max_steering_angle, S[IDL, 1:], veh.max_steering_angle))
        opti.subject_to(opti.bounded(0.0, S[IV, 1:], cfg.velocity))
        opti.subject_to(opti.bounded(-veh.max_steering_rate, U[0, :], veh.max_steering_rate))
        if m.speed_modulation:
            opti.subject_to(opti.bounded(-decel, U[1, :], veh.max_accel))
        else:
            opti.subject_to(U[1, :] == 0.0)
        opti.subject_to(ss >= 0.0)
        opti.subject_to(sf >= 0.0)
        opti.solver("ipopt", {"print_time": False, "expand": True},
                    {"print_level": 0, "max_iter": max_iter, "tol": 1e-8, "sb": "yes"})
        self.opti, self.S, self.U, self.ss, self.sf = opti, S, U, ss, sf
        self.p = (p_x0, p_wall, p_end, p_turn, p_front, p_vref)

    def solve(self, prob: MPCProblem, U_ref: np.ndarray, y_warm: object = None) -> tuple[QPResult, MPCPlan | None]:
        """Solve one instance warm-started from the inputs U_ref (N, 2) rolled out from x0."""
        opti = self.opti
        p_x0, p_wall, p_end, p_turn, p_front, p_vref = self.p
        w = prob.wall
        opti.set_value(p_x0, prob.x0)
        opti.set_value(p_wall, [w.side, w.normal_x, w.normal_y, w.offset])
        opti.set_value(p_end, [1.0, w.end_x, w.end_y] if w.has_end else [0.0, 0.0, 0.0])
        opti.set_value(p_turn, [1.0, w.turn_normal_x, w.turn_normal_y, w.turn_offset] if w.has_turn
                       else [0.0, 1.0, 0.0, 0.0])
        f = prob.front
        opti.set_value(p_front, [1.0, f.normal_x, f.normal_y, f.offset] if f is not None else [0.0, 1.0, 0.0, 0.0])
        opti.set_value(p_vref, prob.v_ref)
        # initial guess: rollout of U_ref
        s = np.asarray(prob.x0, dtype=float)
        guess = [s]
        for k in range(self.n):
            s = np.asarray(self._F(s, U_ref[k], self.dt[k])).ravel()
            guess.append(s)
        opti.set_initial(self.S, np.array(guess).T)
        opti.set_initial(self.U, U_ref.T)
        opti.set_initial(self.ss, 0.0)
        opti.set_initial(self.sf, 0.0)
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
        except RuntimeError as exc:
            return QPResult(False, f"ipopt: {exc}", solve_time=time.perf_counter() - t0), None
        elapsed = time.perf_counter() - t0
        stats = sol.stats()
        states = np.asarray(sol.value(self.S)).T
        inputs = np.asarray(sol.value(self.U)).T.reshape(self.n, NU)
        slack = float(max(0.0, np.max(sol.value(self.ss)), np.max(sol.value(self.sf))))
        it = int(stats.get("iter_count", 0))
        res = QPResult(True, str(stats.get("return_status", "")), None, None, it, elapsed)
        return res, MPCPlan(self.times, states, inputs, slack, it, elapsed)


class NMPCLaw(MPCLaw):
    """MPCLaw with the ipopt NMPC in place of the QP (same perception, geometry and fallback)."""

    def _make_qp(self, backend=None):
        return NMPCReference(self.cfg)


__all__ = ["NMPCLaw", "NMPCReference"]
