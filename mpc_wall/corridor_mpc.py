r"""Corridor MPC (controller "mpc"): track the reference path at the desired distance from the followed wall,
inside convex free space taken from the scan, with one supervisor for the modes.

Frame: the rear-axle frame at the scan instant (x forward, y left) [m]. The reference path (mpc_wall.reference:
where the LiDAR should go, in the laser frame) is moved into it by the LiDAR offset (lidar_x, lidar_y).

State, input, model (mpc_wall.qp): s = (x, y, theta, delta, v), u = (delta_dot, a); the kinematic bicycle in
CasADi, RK4 over the N steps dt_k of MPCConfig.steps, linearised around a guess (one CasADi call).

Guess (the linearisation trajectory) \bar s_k: the previous plan's inputs shifted by the time since its scan and
rolled out from the current state (real-time iteration); without a plan (first scan, after a failure or a seek)
the pure-pursuit rollout on the path: a trajectory that already turns with it (no straight-line guess, no second
QP). A guess faster than its own speed bound (below) at some stage, by more than RETIME_TOL, is retimed first
(CorridorQP.retimed): the same track, driven within the bound its poses set along it (the bound before braking
at the limit from v_0 is allowed for; nothing beyond a pose the guess drives into that is bound to rest; braking
at the limit before each bound), never faster than the guess at the same time, the steering the guess's at the
progress reached (by arc length where the guess moves, by time where it stands: it turns its wheels there, and
its bound there is that of its wheels, not of a position; a retimed guess that would stand for the whole
horizon is not used). A plan must keep to that bound; linearised around
poses it cannot reach in time, its lateral errors were measured against stations far ahead along the path, and it
cut bends by metres (a guess that drives on through a wall across a bend: 1.7 m; retimed: 1 cm). Only what stands
still retimes the guess (the bound without the moving objects, then for the QP the bound with them): a moving
object's bound belongs to the stage's time, not to the position.
The guess's LiDAR points \bar l_k project onto the path polyline (stage k among the segments within
PROJECTION_WINDOW of the guess's travelled length: a path that bends back past its start is followed along it)
with feet r_k, unit tangents t_k, left normals n_k; phi_k is the path's tangent angle there, unwrapped
continuously along the path from its start (never modulo 2 pi: a plan that loops pays for the loop). The
feet's arc lengths, made non-decreasing in k, are \bar s_k: the LiDAR's stations (the speed profile, the rear
axle's, is read lidar_x behind them).

Cost (stage weights per second, times dt_k; 0.5 z'Pz + q'z in the QP):

    sum_{k=1}^{N-1} dt_k [ w_lat (e_k - ê_k)^2 + w_head (theta_k - phi_k - psi_k)^2 + w_steer delta_k^2
                           + w_speed (v_k - vbar_k)^2 ]
  + sum_{k=0}^{N-1} dt_k [ w_rate delta_dot_k^2 + w_acc a_k^2 ]
  + r_N' P_T r_N,  r_N = (e_N - ê_N, theta_N - phi_N - psi_N, delta_N),  + terminal_factor w_speed dt (v_N - vbar_N)^2
  + sum_k (rho_1 sigma_k + rho_2 sigma_k^2)                                    (exact L1 + L2 slack penalty)

    e_k = n_k . (l_k - r_k),  l_k = p_k + R(theta_k) (lidar_x, lidar_y)   (linearised in theta at \bar theta_k)

The lead-in (ê_k, psi_k) (lead_in): the path as the car can join it from its lateral error e_0 now,

    ê_k = e_0 exp(-sigma_k / L),  psi_k = -atan(ê_k / L),  sigma_k = \bar s_k - \bar s_0,  L = sqrt(|e_0| R_min)

(R_min = wheelbase / tan(max_steering_angle)): along a straight path it bends no more sharply than the minimum
turning radius (its second derivative at the car, e_0 / L^2, is +-1 / R_min; its curvature, e'' / (1 + e'^2)^1.5,
is at most that). Its heading at the car, -atan(e_0 / L) from the path's (56 deg at 2 m off, 13 deg at 5 cm), does
not depend on the car's own heading (the heading cost and the plan take that). A tracking error decays within
centimetres (e_0 = 5 cm: L = 0.2 m); a start 2 m off joins over metres. Measured to the path itself
the quadratic lateral cost outweighed everything else far from the path: the plan turned at full lock towards it,
the wall it followed left the followed side and the car followed another (generalisation suite: corridor-100053,
a 360 deg loop and the far wall, 1.7-2.5 m mean error in all four runs; 0.06-0.07 m with the lead-in).

P_T: the discrete Riccati cost-to-go of the lateral dynamics (e, psi, delta) along a straight path at the
commanded velocity (MPCConfig.terminal = "riccati").

Constraints (k = 1..N):
  * dynamics, linearised; initial state = the current pose propagated by MPCConfig.delay with the current
    command, its speed the measured (or estimated) one;
  * hard: |delta_k| <= max_steering_angle [rad], |delta_dot| <= max_steering_rate [rad/s],
    -min(MPCConfig.max_decel, vehicle.max_decel) <= a <= max_accel [m/s^2];
  * speed, hard: 0 <= v_k <= vbar_k,
        vbar_k = max( min(velocity, v_path(\bar s_k - lidar_x), v_stop(c_k - release_margin - arc_margin)),
                      v_0 - decel t_k )
    v_path: the path's speed profile (its curvature and lateral acceleration, and the stopping distance to the
    first obstacle on it); c_k: the free length [m] of the safety monitor's front zone (safety.monitor.
    front_clearance: the bands the bumper sweeps on the arcs of \bar delta_{k-1} and \bar delta_k, the two
    ends of the step, as the wheels lag the command; the monitor also samples between them, every 0.1 rad) at
    the guess's stage-k pose; v_stop
    the inverse stopping distance (reference.stop_speed). The plan never drives where the monitor would stop
    it, and a plan that moves again after a stop also releases it (release_margin). The outer max keeps the QP
    feasible: braking at the limit is the most any plan can do.
  * steering, hard, where that arc bound limits stage k (v_stop(...) below the other terms): c_k is the guess's,
    for the arcs of \bar delta_{k-1} and \bar delta_k; turning both by +-ARC_PROBE shows which side shortens
    the free arc (by more than ARC_PROBE_TOL), and on that side delta_k stays at \bar delta_k (delta_k <= \bar
    delta_k, or >=). Without it the plan's steering left the guess's towards the obstacle, where its speed bound
    does not hold: a car at rest planned "wait, then go" with the wheels kept turned into the obstacle, the
    guess of the next scan waited again, and it stood for ever (the suite's "stalled" runs beside a wall). This
    keeps the plan near the guess's arcs on the shortening side, one finite probe and only at stage k's own
    steering (delta_{k-1} is boxed only where stage k-1 is limited itself, and the plan's poses still differ from
    the guess's); the command's own speed is what is capped by its actual arcs (controllers.free_speed). The
    guess's steering with braking at the limit satisfies every hard row, so the QP stays feasible. Known cost:
    while driving into a sharp inside corner the box also holds the plan to the guess's (the pursuit's) steering
    on the side the corner needs (suite: 3 runs of an acute corner end nose-in).
  * free space, soft (one slack sigma_k >= 0 [m] per stage): a safe corridor from the scan points q (the valid
    returns in the rear-axle frame). At stage k's guess pose the point o nearest to the body (safety.footprint)
    within CorridorConfig.reach gives the unit normal a = (nearest body point - o) / |.| and the half-plane

        a . c_k(p_k, theta_k) + sigma_k >= a . o + side_distance + margin,

    c_k the body's support corner in the direction -a (the whole rectangle is then on the free side),
    linearised in theta at \bar theta_k. The points on the far side of it (a . q <= a . o) are dropped and the
    next nearest point gives the next half-plane, up to CorridorConfig.halfplanes per stage.

Corners, doorways, wall ends and recesses are properties of the path and of these constraints, not modes.

Supervisor (one state machine, the command's source says which state answered):
    "mpc"          track: the QP solved (status checked, finite); the command is the plan's stage 1, its speed
                   at most the speed bound above for the command's own arcs (from the current steering to the
                   planned one: the QP's steering may differ from the guess's);
    "mpc_wait"     the same, on a path that ends before a person who stopped in it (ReferencePath.held): the
                   plan stops there and waits for them to go (not stuck: no free arc; safety.movers step 6
                   bounds the wait by MOVER_MEMORY);
    "mpc_shifted"  the QP failed, or the path was lost (a noisy scan): the last good plan, shifted, for up to
                   MPCConfig.max_shifted_steps scans;
    "pd_fallback"  then the seed's law (seek / front turn / PD) for up to MPCConfig.max_pd_steps scans;
    "stop"         then speed 0 until a solve succeeds;
    "no_wall" / "front_turn" / "pd"  no usable path (no wall on the followed side, a path too short to drive):
                   the seed's law, warm start forgotten (the next path starts from the pursuit guess);
    "free_arc"     (WallFollower's supervisor, controllers.wait_for_arc) any of these but "stop" and "no_wall"
                   answering (not "mpc_wait") while the car got nowhere for FREE_ARC_WAIT: the nearest free arc at a walking pace
                   for a body length; the law is told (`overridden`) and forgets the plan that stood.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from mpc_wall.command import DriveCommand, Percept
from mpc_wall.config import FollowerConfig
from mpc_wall.controllers import bounded, clip_steering, free_speed, seed_law
from mpc_wall.qp import (
    IACC,
    IDL,
    IRATE,
    ITH,
    IV,
    IX,
    IY,
    NOMINAL_PERIOD,
    NU,
    NX,
    BufferedCall,
    MPCPlan,
    QPBackend,
    QPResult,
    build_linearisation,
    delayed_state,
    elapsed_since,
    shifted_inputs,
)
from mpc_wall.qp_backends import make_backend
from mpc_wall.reference import ReferencePath, reference_path, stop_speed
from mpc_wall.safety.footprint import Footprint
from mpc_wall.safety.monitor import swept_clearances

__all__ = ["CorridorMPC", "CorridorQP", "Corridor", "safe_corridor", "project_on_path"]

#: a stage's projection onto the path looks this far along it either side of the guess's travelled length [m]
PROJECTION_WINDOW = 1.0
#: the steering box of an arc-limited stage: its arcs turned by this much [rad] to one side ...
ARC_PROBE = 0.05
#: ... with a clearance shorter by more than this [m] keep the plan on the guess's steering on that side
ARC_PROBE_TOL = 0.005
#: a guess faster than its own speed bound by more than this [m/s] at any stage is retimed (CorridorQP.retimed)
RETIME_TOL = 0.05
#: a point closer than this to the body counts as touching it: the half-plane's normal then comes from the
#: body's centre [m]
_TOUCH = 1e-6


# --------------------------------------------------------------------------- geometry
def project_on_path(path_xy: np.ndarray, phi: np.ndarray, s: np.ndarray, px: np.ndarray, py: np.ndarray,
                    along: np.ndarray | None = None, window: float = math.inf
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Project points (K,) onto a polyline (n, 2) with unwrapped segment angles phi (n-1,) and arc lengths s (n,)
    -> (s_k, r_x, r_y, phi_k, seg): the foot's arc length [m], the foot [m], the tangent angle there [rad] (of
    its segment) and the segment index. Beyond the ends the end segments extend as lines (foot on the line,
    arc length < 0 or > the length). With `along` (K,) [m], point k only looks at the segments that overlap
    [along_k - window, along_k + window]: a path that bends back near itself (a U-turn, a recess) is
    followed along its length, not cut short where its end passes close to its start."""
    ax, ay = path_xy[:-1, 0], path_xy[:-1, 1]
    ex, ey = path_xy[1:, 0] - ax, path_xy[1:, 1] - ay
    ll = np.maximum(ex * ex + ey * ey, 1e-18)
    t = ((px[:, None] - ax) * ex + (py[:, None] - ay) * ey) / ll
    tc = np.clip(t, 0.0, 1.0)
    fx, fy = ax + tc * ex, ay + tc * ey
    d2 = (px[:, None] - fx) ** 2 + (py[:, None] - fy) ** 2
    if along is not None and math.isfinite(window):
        a = np.asarray(along, dtype=float)[:, None]
        out = (s[None, 1:] < a - window) | (s[None, :-1] > a + window)
        out[np.all(out, axis=1)] = False  # nothing in the window (beyond the path): every segment
        d2 = np.where(out, np.inf, d2)
    seg = np.argmin(d2, axis=1)
    k = np.arange(px.shape[0])
    tt = t[k, seg]
    last = ex.shape[0] - 1
    tt = np.where((seg == 0) & (tt < 0.0), tt, np.where((seg == last) & (tt > 1.0), tt, tc[k, seg]))
    rx, ry = ax[seg] + tt * ex[seg], ay[seg] + tt * ey[seg]
    sk = s[seg] + tt * np.sqrt(ll[seg])
    return sk, rx, ry, phi[seg], seg


@dataclass(frozen=True)
class Corridor:
    """Half-planes per stage: rows a . c_k(p, theta) >= b for k = 1..N, M per stage.

    Attributes:
        ax, ay: unit normals (K, M) (0 where unused).
        b: right-hand sides a . o + clearance [m] (K, M) (-inf where unused).
        cu, cw: the body's support corner in the body frame [m] (K, M).
        used: which rows hold a half-plane (K, M).
    """

    ax: np.ndarray
    ay: np.ndarray
    b: np.ndarray
    cu: np.ndarray
    cw: np.ndarray
    used: np.ndarray


def safe_corridor(qx: np.ndarray, qy: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
                  body: Footprint, halfplanes: int, reach: float, clearance: float, first: int | None = None
                  ) -> Corridor:
    """The safe corridor of the module docstring: up to `halfplanes` half-planes per pose (K,) separating the
    body from the points (P,) -- or (K, P), each pose its own (moving objects predicted) -- within `reach` [m] of
    it, each kept `clearance` [m] from the body. `first`: the points [:first] (the scan's) are taken before the
    others (the predicted ones), nearest first within each group, so a prediction never takes a half-plane from
    what is there now."""
    K, M = x.shape[0], halfplanes
    ax = np.zeros((K, M))
    ay = np.zeros((K, M))
    b = np.full((K, M), -np.inf)
    cu = np.zeros((K, M))
    cw = np.zeros((K, M))
    used = np.zeros((K, M), dtype=bool)
    if qx.shape[-1] == 0 or K == 0:
        return Corridor(ax, ay, b, cu, cw, used)
    dist, bx, by = body.nearest(qx, qy, x, y, theta)
    qx, qy = np.broadcast_to(qx, dist.shape), np.broadcast_to(qy, dist.shape)
    active = dist <= reach
    corners = body.corners
    c, s = np.cos(theta), np.sin(theta)
    # body centre (for points touching the body)
    mu = 0.5 * (body.x_min + body.x_max)
    zx, zy = x + c * mu, y + s * mu
    rows = np.arange(K)
    rank = None
    if first is not None and first < dist.shape[1]:
        rank = np.zeros(dist.shape[1])
        rank[first:] = 1e6  # [m] after every point of the scan
    for j in range(M):
        if not active.any():
            break
        dm = np.where(active, dist if rank is None else dist + rank, np.inf)
        i = np.argmin(dm, axis=1)
        ok = np.isfinite(dm[rows, i])
        if not ok.any():
            break
        ox, oy = qx[rows, i], qy[rows, i]
        nx, ny = bx[rows, i] - ox, by[rows, i] - oy
        nl = np.hypot(nx, ny)
        touch = nl < _TOUCH
        nx = np.where(touch, zx - ox, nx)
        ny = np.where(touch, zy - oy, ny)
        nl = np.maximum(np.hypot(nx, ny), 1e-12)
        nx, ny = nx / nl, ny / nl
        # support corner in -a: minimises a . R(theta) corner
        wx = c[:, None] * corners[None, :, 0] - s[:, None] * corners[None, :, 1]
        wy = s[:, None] * corners[None, :, 0] + c[:, None] * corners[None, :, 1]
        jc = np.argmin(nx[:, None] * wx + ny[:, None] * wy, axis=1)
        ax[ok, j], ay[ok, j] = nx[ok], ny[ok]
        b[ok, j] = (nx * ox + ny * oy + clearance)[ok]
        cu[ok, j], cw[ok, j] = corners[jc, 0][ok], corners[jc, 1][ok]
        used[ok, j] = True
        # drop the points on the far side of this half-plane (and the point itself)
        beyond = nx[:, None] * (qx - ox[:, None]) + ny[:, None] * (qy - oy[:, None]) <= 1e-9
        active &= ~(beyond & ok[:, None])
    return Corridor(ax, ay, b, cu, cw, used)


def _near(qx: np.ndarray, qy: np.ndarray, x: np.ndarray, y: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """The points within the bounding box of the positions (x, y) grown by reach [m] (a cheap superset of the
    points within reach of any of them)."""
    keep = (qx >= x.min() - reach) & (qx <= x.max() + reach) & (qy >= y.min() - reach) & (qy <= y.max() + reach)
    return qx[keep], qy[keep]


# --------------------------------------------------------------------------- the QP
class _Layout:
    """z = [S (N+1 x 5), U (N x 2), E (N+1), sigma (N)];
    rows = [init (5), dynamics (5N), lateral output (N+1), half-planes (N M), box (nz)]."""

    def __init__(self, n: int, m: int) -> None:
        self.n, self.m = n, m
        self.s0 = 0
        self.u0 = NX * (n + 1)
        self.e0 = self.u0 + NU * n
        self.g0 = self.e0 + n + 1
        self.nz = self.g0 + n
        self.r_init = 0
        self.r_dyn = NX
        self.r_out = self.r_dyn + NX * n
        self.r_hp = self.r_out + n + 1
        self.r_box = self.r_hp + n * m
        self.nc = self.r_box + self.nz

    def state(self, k, i):
        return self.s0 + np.asarray(k) * NX + i

    def input(self, k, j):
        return self.u0 + np.asarray(k) * NU + j

    def lateral(self, k):
        return self.e0 + np.asarray(k)

    def slack(self, k):  # k = 1..N
        return self.g0 + np.asarray(k) - 1


def lead_in(e0: float, sigma: np.ndarray, r_min: float) -> tuple[np.ndarray, np.ndarray]:
    """The lead-in from a lateral error e0 [m] onto the path (module docstring, "Cost"): its lateral reference
    e0 exp(-sigma / L) at the stations sigma [m] along the path from the car's, and the heading relative to the
    path's tangent that follows it, -atan(e / L) [rad], with L = sqrt(|e0| r_min) [m] (r_min the minimum turning
    radius [m]: the lead-in's second derivative at the car, e0 / L^2, is 1 / r_min, its curvature at most that)
    -> (e_ref, psi_ref), both (K,)."""
    length = math.sqrt(abs(e0) * r_min)
    sigma = np.maximum(np.asarray(sigma, dtype=float), 0.0)
    if length < 1e-9:
        z = np.zeros(sigma.shape)
        return z, z.copy()
    e_ref = e0 * np.exp(-sigma / length)
    return e_ref, -np.arctan(e_ref / length)


def lateral_riccati(lin, cfg: FollowerConfig, dt: float) -> np.ndarray | None:
    """P_T on (e, psi, delta) of a straight path at the commanded velocity (None at standstill): the DARE of
    the model's Jacobian in (y, theta, delta) mapped to e = y + lidar_x theta (+ lidar_y), psi = theta, with
    Q = dt diag(w_lat, w_head, w_steer), R = dt w_rate."""
    m = cfg.mpc
    v = cfg.velocity
    if v < 0.05:
        return None
    A_nz, B_nz, _ = lin.jac(np.array([0.0, 0.0, 0.0, 0.0, v]), np.zeros(NU), dt)
    A = np.zeros((NX, NX))
    B = np.zeros((NX, NU))
    A[lin.a_rows, lin.a_cols] = np.asarray(A_nz).ravel()
    B[lin.b_rows, lin.b_cols] = np.asarray(B_nz).ravel()
    lat = [IY, ITH, IDL]
    T = np.array([[1.0, cfg.vehicle.lidar_x, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    Ti = np.linalg.inv(T)
    Ae, Be = T @ A[np.ix_(lat, lat)] @ Ti, T @ B[np.ix_(lat, [IRATE])]
    cc = cfg.corridor
    Q = dt * np.diag([m.w_lateral, cc.w_heading, max(m.w_steering, 1e-9)])
    R = dt * np.array([[cc.w_steering_rate]])
    try:
        P = scipy.linalg.solve_discrete_are(Ae, Be, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return 0.5 * (P + P.T) if np.all(np.isfinite(P)) else None


@dataclass(frozen=True)
class Reference:
    """What one solve tracks, in the rear-axle frame: the path (xy (n, 2) [m], s (n,) [m], phi (n-1,) [rad]
    unwrapped segment angles, v_max (n,) [m/s]), the scan points (qx, qy) (P,) [m] and the moving objects' points
    (mx, my) (P_m,) [m] with their velocities (mvx, mvy) [m/s] (safety.movers): the moving ones of the scan's, then
    those predicted on out of sight (Motion.ghost_*: not scan points, so only their predicted places count);
    `moving` (P,) which of the scan's points are the moving ones (None: none)."""

    xy: np.ndarray
    s: np.ndarray
    phi: np.ndarray
    v_max: np.ndarray
    qx: np.ndarray
    qy: np.ndarray
    mx: np.ndarray = field(default_factory=lambda: np.zeros(0))
    my: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mvx: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mvy: np.ndarray = field(default_factory=lambda: np.zeros(0))
    moving: np.ndarray | None = None


def _without_movers(ref: Reference) -> Reference:
    """The reference of what stands still: without the moving objects, where they are now and where they will be
    (`moving`: which of the scan's points move)."""
    empty = np.zeros(0)
    qx, qy = ref.qx, ref.qy
    if ref.moving is not None:
        qx, qy = qx[~ref.moving], qy[~ref.moving]
    return replace(ref, qx=qx, qy=qy, mx=empty, my=empty, mvx=empty, mvy=empty, moving=None)


@dataclass(frozen=True)
class Linearised:
    """The per-stage references of one solve (for inspection and tests): phi (the path's tangent plus the
    lead-in's heading), vbar, the corridor and the lead-in's lateral reference along the guess."""

    guess: np.ndarray     # (N+1, 5) the guess states
    s_ref: np.ndarray     # (N+1,) arc length of each stage's projection [m]
    phi: np.ndarray       # (N+1,) heading reference [rad]
    v_bar: np.ndarray     # (N,) speed bound of stages 1..N [m/s]
    corridor: Corridor
    e_ref: np.ndarray | None = None  # (N+1,) the lead-in's lateral reference [m]


class CorridorQP:
    """The sparse QP of the module docstring, built once (fixed sparsity); `solve(x0, U_guess, ref)` per scan."""

    def __init__(self, cfg: FollowerConfig, backend: QPBackend | None = None) -> None:
        self.cfg = cfg
        m, veh, cc = cfg.mpc, cfg.vehicle, cfg.corridor
        self.dt = m.steps
        self.n = n = self.dt.shape[0]
        self.times = np.concatenate(([0.0], np.cumsum(self.dt)))
        self.lin = build_linearisation(veh.wheelbase, m.integrator_substeps, self.dt)
        self._roll_jac = BufferedCall(self.lin.rollout_and_jacobians)
        self.L = _Layout(n, cc.halfplanes)
        self.body = Footprint.of(veh)
        self._half_diagonal = math.hypot(max(-self.body.x_min, self.body.x_max), self.body.half_width)
        self.clearance = cfg.safety.side_distance + cc.margin
        self.arc_margin = cfg.safety.release_margin + cc.arc_margin
        self.zone_w = 0.5 * veh.width + cfg.safety.lateral_margin
        self.decel = min(m.max_decel, veh.max_decel)
        self.r_min = veh.wheelbase / math.tan(veh.max_steering_angle)
        self.predict_time = cc.predict_time
        self.backend: QPBackend = backend if backend is not None else make_backend(m.solver)
        self._build_pattern()
        self._build_cost()
        self._build_box()
        L = self.L
        l0 = np.zeros(L.nc)
        u0 = np.zeros(L.nc)
        l0[L.r_box:] = self.box_l
        u0[L.r_box:] = self.box_u
        l0[L.r_hp:L.r_box] = -np.inf
        u0[L.r_hp:L.r_box] = np.inf
        self.backend.setup(self.P, self.q_const.copy(), self.A0, l0, u0, m)
        self.last: Linearised | None = None

    # -- setup ---------------------------------------------------------------
    def _build_pattern(self) -> None:
        L, n, lin = self.L, self.n, self.lin
        k = np.arange(n)
        k1 = np.arange(1, n + 1)
        ka = np.arange(n + 1)
        rows, cols, self._slices = [], [], {}

        def block(name: str, r: np.ndarray, c: np.ndarray) -> None:
            start = sum(x.size for x in rows)
            rows.append(np.asarray(r).ravel())
            cols.append(np.asarray(c).ravel())
            self._slices[name] = slice(start, start + rows[-1].size)

        block("init", L.r_init + np.arange(NX), L.state(0, np.arange(NX)))
        dyn_row = L.r_dyn + k[None, :] * NX
        block("dyn_next", dyn_row + np.arange(NX)[:, None], L.state(k[None, :] + 1, np.arange(NX)[:, None]))
        block("dyn_A", dyn_row + lin.a_rows[:, None], L.state(k[None, :], lin.a_cols[:, None]))
        block("dyn_B", dyn_row + lin.b_rows[:, None], L.input(k[None, :], lin.b_cols[:, None]))
        out_row = L.r_out + ka
        block("out", np.vstack([out_row] * 4),
              np.vstack([L.state(ka, IX), L.state(ka, IY), L.state(ka, ITH), L.lateral(ka)]))
        # half-plane rows: stage-major (K, M) flattened; columns x, y, theta, sigma of the stage
        hp = L.r_hp + np.arange(n * L.m).reshape(n, L.m)  # (N, M)
        kk = np.repeat(k1[:, None], L.m, axis=1)
        block("hp", np.stack([hp] * 4), np.stack([L.state(kk, IX), L.state(kk, IY), L.state(kk, ITH),
                                                  L.slack(kk)]))
        block("box", L.r_box + np.arange(L.nz), np.arange(L.nz))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        nnz = r.size
        tagged = sp.coo_matrix((np.arange(1, nnz + 1, dtype=float), (r, c)), shape=(L.nc, L.nz)).tocsc()
        if tagged.nnz != nnz:
            raise RuntimeError("duplicate entries in the QP constraint pattern")
        self._perm = tagged.data.astype(np.intp) - 1
        self._vals = np.ones(nnz)
        self.A0 = sp.csc_matrix((self._vals[self._perm], tagged.indices, tagged.indptr), shape=tagged.shape)

    def _build_cost(self) -> None:
        cfg, m, L, n = self.cfg, self.cfg.mpc, self.L, self.n
        dt = self.dt
        d = np.zeros(L.nz)
        k = np.arange(1, n)
        cc = cfg.corridor
        d[L.state(k, ITH)] = cc.w_heading * dt[k]
        d[L.state(k, IDL)] = m.w_steering * dt[k]
        d[L.lateral(k)] = m.w_lateral * dt[k]
        ku = np.arange(n)
        d[L.input(ku, IRATE)] = cc.w_steering_rate * dt
        d[L.input(ku, IACC)] = m.w_accel * dt
        self.w_speed = np.zeros(n + 1)
        self.w_speed[1:n] = m.w_speed * dt[1:]
        self.w_speed[n] = m.terminal_factor * m.w_speed * dt[-1]
        d[L.state(np.arange(n + 1), IV)] = self.w_speed
        d[L.g0:L.nz] = m.slack_l2
        P = sp.diags(2.0 * d).tolil()
        PT = lateral_riccati(self.lin, cfg, float(dt[-1])) if m.terminal == "riccati" else None
        if PT is None:
            f = m.terminal_factor
            PT = np.diag([f * m.w_lateral, f * cc.w_heading, f * m.w_steering])
        self.PT = PT
        idx = [L.lateral(n), L.state(n, ITH), L.state(n, IDL)]
        for a in range(3):
            for b in range(3):
                P[idx[a], idx[b]] = P[idx[a], idx[b]] + 2.0 * PT[a, b]
        self._terminal_idx = np.array(idx, dtype=np.intp)
        self.P = sp.triu(P.tocsc(), format="csc")
        self.q_const = np.zeros(L.nz)
        self.q_const[L.g0:L.nz] = m.slack_l1
        self._w_head = d[L.state(np.arange(n + 1), ITH)]
        self._w_lat = d[L.lateral(np.arange(n + 1))]
        self._i_e = L.lateral(np.arange(n + 1))
        self._i_th = L.state(np.arange(n + 1), ITH)
        self._i_v = L.state(np.arange(n + 1), IV)
        self._i_x_last = L.state(n, IX)
        self._i_y_last = L.state(n, IY)

    def _build_box(self) -> None:
        cfg, L, n = self.cfg, self.L, self.n
        veh = cfg.vehicle
        lo = np.full(L.nz, -np.inf)
        hi = np.full(L.nz, np.inf)
        k1 = np.arange(1, n + 1)
        lo[L.state(k1, IDL)], hi[L.state(k1, IDL)] = -veh.max_steering_angle, veh.max_steering_angle
        lo[L.state(k1, IV)], hi[L.state(k1, IV)] = 0.0, cfg.velocity
        k = np.arange(n)
        lo[L.input(k, IRATE)], hi[L.input(k, IRATE)] = -veh.max_steering_rate, veh.max_steering_rate
        lo[L.input(k, IACC)], hi[L.input(k, IACC)] = -self.decel, veh.max_accel
        lo[L.g0:L.nz] = 0.0
        self.box_l, self.box_u = lo, hi
        self._r_vbox = L.r_box + L.state(k1, IV)
        self._r_dbox = L.r_box + L.state(k1, IDL)

    # -- per scan ------------------------------------------------------------
    def linearise(self, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Rollout of U (N, 2) from x0 and its Jacobians -> (S (N+1, 5), A_nz, B_nz, c (N, 5))."""
        n, lin = self.n, self.lin
        out = self._roll_jac(np.concatenate((x0, U.ravel())))
        i1 = NX * (n + 1)
        i2 = i1 + lin.a_rows.size * n
        i3 = i2 + lin.b_rows.size * n
        return (out[:i1].reshape(n + 1, NX), out[i1:i2].reshape(n, -1).T, out[i2:i3].reshape(n, -1).T,
                out[i3:].reshape(n, NX))

    def speed_bound(self, S: np.ndarray, ref: Reference, s_ref: np.ndarray) -> np.ndarray:
        """vbar_k, k = 1..N [m/s] (module docstring)."""
        return self.arc_bounds(S, ref, s_ref)[0]

    def braking_floor(self, S: np.ndarray) -> np.ndarray:
        """v_0 - decel t_k, k = 1..N [m/s]: braking at the limit from the guess's initial speed, the most any plan can
        do (the speed bound is never below it: the QP stays feasible)."""
        return S[0, IV] - self.decel * self.times[1:]

    def arc_bounds(self, S: np.ndarray, ref: Reference, s_ref: np.ndarray, floor: bool = True
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vbar_k, delta_lo_k, delta_hi_k), k = 1..N: the speed bound [m/s] and the steering box [rad] that keeps
        the plan where that bound holds (module docstring: the arc clearance is the guess's). `floor` False: the
        bound before braking at the limit from v_0 is allowed for (max(vbar, v_0 - decel t_k) is the QP's)."""
        cfg, veh = self.cfg, self.cfg.vehicle
        n = self.n
        dmax = veh.max_steering_angle
        lo_d, hi_d = np.full(n, -dmax), np.full(n, dmax)
        # s_ref is the LiDAR's station; the profile is the rear axle's (reference.py, 6.), lidar_x behind it
        v = np.minimum(cfg.velocity, np.interp(s_ref[1:] - veh.lidar_x, ref.s, ref.v_max))
        # only points within the longest zone of any stage can limit it
        reach = veh.front_overhang + cfg.safety.stopping.distance(cfg.velocity) + self.arc_margin + self.zone_w
        qx, qy = _near(ref.qx, ref.qy, S[:, IX], S[:, IY], reach)
        if qx.shape[0] or ref.mx.shape[0]:
            # the monitor's zone covers the arcs between the wheels' angle and the command: at stage k those of
            # the steering at stages k - 1 and k
            c_arc = self._arc_clearance(qx, qy, S, 0.0, ref)
            fin = np.isfinite(c_arc)
            if fin.any():
                v_arc = np.full(n, math.inf)
                v_arc[fin] = stop_speed(cfg.safety.stopping, c_arc[fin] - self.arc_margin)
                limited = v_arc < v
                v = np.minimum(v, v_arc)
                idx = np.flatnonzero(limited)  # stage k = idx + 1
                if idx.shape[0]:
                    # steering further to one side shortens the free arc there: the plan keeps to the guess's
                    # steering on that side (else its speed bound, the guess's, would not hold for it); only the
                    # limited stages are probed
                    for sign, box in ((1.0, hi_d), (-1.0, lo_d)):
                        c_turned = self._arc_clearance(qx, qy, S, sign * ARC_PROBE, ref, idx + 1)
                        worse = idx[c_turned < c_arc[idx] - ARC_PROBE_TOL]
                        box[worse] = S[worse + 1, IDL]
                    np.clip(hi_d, -dmax, dmax, out=hi_d)
                    np.clip(lo_d, -dmax, hi_d, out=lo_d)
        v = np.maximum(v, 0.0)
        return (np.maximum(v, self.braking_floor(S)) if floor else v), lo_d, hi_d

    def _arc_clearance(self, qx: np.ndarray, qy: np.ndarray, S: np.ndarray, turn: float, ref: Reference,
                       stages: np.ndarray | None = None) -> np.ndarray:
        """c_k [m] for the stages k (default 1..N): the monitor's front-zone clearance at the guess's stage-k pose
        on the arcs of the steering at stages k - 1 and k, each turned by `turn` [rad] (inf: nothing in the
        zones), of the points (qx, qy) and the moving objects' at stage k (stage_points)."""
        veh = self.cfg.vehicle
        k = np.arange(1, self.n + 1) if stages is None else stages
        m = k.shape[0]
        kap = np.tan(np.concatenate((S[k, IDL], S[k - 1, IDL])) + turn) / veh.wheelbase
        qx, qy = self.stage_points(ref, qx, qy, k)
        if qx.ndim == 2:
            qx, qy = np.concatenate((qx, qx)), np.concatenate((qy, qy))
        c2 = swept_clearances(qx, qy, np.tile(S[k, IX], 2), np.tile(S[k, IY], 2),
                              np.tile(S[k, ITH], 2), kap, veh.front_overhang, self.zone_w)
        return np.minimum(c2[:m], c2[m:])

    def stage_points(self, ref: Reference, qx: np.ndarray, qy: np.ndarray, stages: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The points stage k (of `stages`, 1..N) keeps clear of: the scan's (qx, qy) (P,) -- moving objects where
        they are now -- and the moving objects' where they will be then, at their velocity for
        t = min(delay + t_k, predict_time) [s] -> (P,) arrays when nothing moves, else (len(stages), P + P_m). A
        prediction only adds points (a wrong velocity costs room, never clearance from what is there now)."""
        if ref.mx.shape[0] == 0 or self.predict_time <= 0.0:
            return qx, qy
        t = np.minimum(self.cfg.mpc.delay + self.times[stages], self.predict_time)[:, None]
        m = stages.shape[0]
        px = ref.mx[None, :] + ref.mvx[None, :] * t
        py = ref.my[None, :] + ref.mvy[None, :] * t
        return (np.concatenate((np.broadcast_to(qx, (m, qx.shape[0])), px), axis=1),
                np.concatenate((np.broadcast_to(qy, (m, qy.shape[0])), py), axis=1))

    def project(self, S: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The guess's LiDAR points projected onto the path (module docstring: "Guess") -> (s_ref (N+1,) [m]
        non-decreasing, feet r_x, r_y (N+1,) [m], tangent angles phi (N+1,) [rad])."""
        veh = self.cfg.vehicle
        x, y, th = S[:, IX], S[:, IY], S[:, ITH]
        ct, st = np.cos(th), np.sin(th)
        lx, ly = veh.lidar_x, veh.lidar_y
        plx, ply = x + lx * ct - ly * st, y + lx * st + ly * ct
        # the path starts beside the car (s = 0); stage k looks within PROJECTION_WINDOW of the guess's arc
        # length travelled so far
        travelled = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(plx), np.diff(ply)))))
        s_ref, rx, ry, phi, _ = project_on_path(ref.xy, ref.phi, ref.s, plx, ply, travelled, PROJECTION_WINDOW)
        return np.maximum.accumulate(s_ref), rx, ry, phi

    def retimed(self, S: np.ndarray, U: np.ndarray, bound: np.ndarray) -> np.ndarray | None:
        """Inputs (N, 2) that drive the guess S's own track within a speed bound (module docstring: "Guess"), or
        None when S already keeps to it (within RETIME_TOL [m/s]).

        `bound` (N,) [m/s]: the bound of the guess's stage poses 1..N before braking at the limit from v_0 is
        allowed for (arc_bounds(..., floor=False)); the trigger compares with the floored one, the QP's. The
        retimed guess is the guess's track at a progress p_j (a fractional stage index of the guess, never ahead of
        its time, p_j <= j): by arc length where the guess moves, by time where it stands (it turns its wheels
        there). Its speed is at most the guess's at that time and the bound at that progress (v^2 interpolated;
        braking at the limit before each bound along the track; nothing beyond a pose the guess drives into that
        is bound to rest), within the acceleration limits; its steering is the guess's at p_j. Within RETIME_TOL
        of rest counts as rest (a standing guess's speeds are round-off, +-1e-17 m/s). A retimed guess that would
        stand for the whole horizon is none (None): at rest a pose's bound is that of its wheels, which the guess
        turns there, not of a place; the QP's bounds at the guess's own poses decide."""
        veh, dt, n = self.cfg.vehicle, self.dt, self.n
        if not np.any(S[1:, IV] > np.maximum(bound, self.braking_floor(S)) + RETIME_TOL):
            return None
        # where the guess stands (within RETIME_TOL of rest over a step) its track does not advance
        step = np.hypot(np.diff(S[:, IX]), np.diff(S[:, IY]))
        step[step <= RETIME_TOL * dt] = 0.0
        s_old = np.concatenate(([0.0], np.cumsum(step)))
        b = np.maximum(np.array(bound, dtype=float), 0.0)
        rest = np.flatnonzero((b <= 0.0) & (S[1:, IV] > RETIME_TOL))  # a pose bound to rest the guess drives into
        if rest.shape[0]:
            b[rest[0]:] = 0.0
        for k in range(n - 2, -1, -1):
            b[k] = min(b[k], math.sqrt(b[k + 1] ** 2 + 2.0 * self.decel * (s_old[k + 2] - s_old[k + 1])))
        b2 = b * b  # braking at a constant rate is linear in v^2 along s
        stages = np.arange(1, n + 1, dtype=float)

        def progress(s: float, k: int) -> float:
            i = max(int(np.searchsorted(s_old, s, side="right")) - 1, 0)
            p = float(n) if i >= n else i + (s - s_old[i]) / (s_old[i + 1] - s_old[i])
            return min(p, float(k))

        v = np.empty(n + 1)
        v[0] = max(S[0, IV], 0.0)
        s_new = np.zeros(n + 1)
        p_new = np.zeros(n + 1)
        acc = np.empty(n)
        for k in range(n):
            a = 0.0
            for _ in range(2):  # the progress the step reaches with its own acceleration
                ahead = progress(s_new[k] + (v[k] + 0.5 * a * dt[k]) * dt[k], k + 1)
                target = min(S[k + 1, IV], math.sqrt(float(np.interp(ahead, stages, b2))))
                a = min(max((target - v[k]) / dt[k], -self.decel, -v[k] / dt[k]), veh.max_accel)
            acc[k] = a
            v[k + 1] = max(v[k] + a * dt[k], 0.0)
            s_new[k + 1] = s_new[k] + 0.5 * (v[k] + v[k + 1]) * dt[k]
            p_new[k + 1] = progress(s_new[k + 1], k + 1)
        if s_new[-1] <= RETIME_TOL * self.times[-1]:
            # retimed, it would stand for the whole horizon: a track it never drives is no linearisation point (at
            # rest a pose's bound is that of its wheels, which the guess turns there); the QP's bounds at the
            # guess's own poses decide
            return None
        delta = np.interp(p_new, np.arange(n + 1, dtype=float), S[:, IDL])
        rate = np.clip(np.diff(delta) / dt, -veh.max_steering_rate, veh.max_steering_rate)
        out = U.copy()
        out[:, IRATE], out[:, IACC] = rate, acc
        return out

    def assemble(self, x0: np.ndarray, S: np.ndarray, Anz: np.ndarray, Bnz: np.ndarray, C: np.ndarray,
                 ref: Reference, bounds: tuple | None = None):
        """QP values (Ax in CSC order), q, l, u around the guess S (`bounds`: project() and arc_bounds() of S
        when already computed: (project(S, ref), vbar, delta_lo, delta_hi))."""
        cfg, L, n, sl = self.cfg, self.L, self.n, self._slices
        veh, cc = cfg.vehicle, cfg.corridor
        v = self._vals
        v[sl["dyn_A"]] = -Anz.ravel()
        v[sl["dyn_B"]] = -Bnz.ravel()
        x, y, th = S[:, IX], S[:, IY], S[:, ITH]
        ct, st = np.cos(th), np.sin(th)
        lo = np.empty(L.nc)
        hi = np.empty(L.nc)
        lo[L.r_init:L.r_dyn] = hi[L.r_init:L.r_dyn] = x0
        lo[L.r_dyn:L.r_out] = hi[L.r_dyn:L.r_out] = C.ravel()
        # lateral error of the LiDAR point to the path, k = 0..N
        lx, ly = veh.lidar_x, veh.lidar_y
        plx, ply = x + lx * ct - ly * st, y + lx * st + ly * ct
        dpx, dpy = -lx * st - ly * ct, lx * ct - ly * st
        s_ref, rx, ry, phi = self.project(S, ref) if bounds is None else bounds[0]
        nx, ny = -np.sin(phi), np.cos(phi)
        e = nx * (plx - rx) + ny * (ply - ry)
        gth = nx * dpx + ny * dpy
        v[sl["out"]] = np.concatenate((nx, ny, gth, -np.ones(n + 1)))
        lo[L.r_out:L.r_hp] = hi[L.r_out:L.r_hp] = nx * x + ny * y + gth * th - e
        # the safe corridor at the guess's stages 1..N
        qx, qy = _near(ref.qx, ref.qy, x[1:], y[1:], cc.reach + self._half_diagonal)
        first = qx.shape[0]
        qx, qy = self.stage_points(ref, qx, qy, np.arange(1, n + 1))
        cor = safe_corridor(qx, qy, x[1:], y[1:], th[1:], self.body, L.m, cc.reach, self.clearance,
                            first if qx.ndim == 2 else None)
        c1, s1 = ct[1:, None], st[1:, None]
        # support corner world position and d/dtheta
        wx = c1 * cor.cu - s1 * cor.cw
        wy = s1 * cor.cu + c1 * cor.cw
        gc = cor.ax * (-s1 * cor.cu - c1 * cor.cw) + cor.ay * (c1 * cor.cu - s1 * cor.cw)
        xs, ys, ths = x[1:, None], y[1:, None], th[1:, None]
        v[sl["hp"]] = np.concatenate((cor.ax.ravel(), cor.ay.ravel(), gc.ravel(), np.ones(n * L.m)))
        rhs = cor.b - cor.ax * (xs + wx) - cor.ay * (ys + wy) + cor.ax * xs + cor.ay * ys + gc * ths
        lo[L.r_hp:L.r_box] = np.where(cor.used, rhs, -np.inf).ravel()
        hi[L.r_hp:L.r_box] = np.inf
        # box, with the speed bound
        lo[L.r_box:] = self.box_l
        hi[L.r_box:] = self.box_u
        if bounds is None:
            vbar, d_lo, d_hi = self.arc_bounds(S, ref, s_ref)
        else:
            vbar, d_lo, d_hi = bounds[1:]
        hi[self._r_vbox] = vbar
        lo[self._r_dbox], hi[self._r_dbox] = d_lo, d_hi
        # linear cost: the lead-in's lateral and heading references, speed references, the terminal offsets
        e_ref, psi_ref = lead_in(float(e[0]), s_ref - s_ref[0], self.r_min)
        phi_full = phi + psi_ref
        q = self.q_const.copy()
        q[self._i_th] -= 2.0 * self._w_head * phi_full
        q[self._i_e] -= 2.0 * self._w_lat * e_ref
        vref = np.concatenate(([S[0, IV]], vbar))
        q[self._i_v] -= 2.0 * self.w_speed * vref
        r_T = np.array([e_ref[-1], phi_full[-1], 0.0])
        q[self._terminal_idx] -= 2.0 * self.PT @ r_T
        if cc.w_progress > 0.0:  # reward progress along the lead-in's heading at the horizon's end
            q[self._i_x_last] -= cc.w_progress * math.cos(phi_full[-1])
            q[self._i_y_last] -= cc.w_progress * math.sin(phi_full[-1])
        self._const = float(self._w_head @ (phi_full * phi_full) + self._w_lat @ (e_ref * e_ref)
                            + r_T @ self.PT @ r_T + self.w_speed @ (vref * vref))
        self.last = Linearised(S, s_ref, phi_full, vbar, cor, e_ref)
        return v[self._perm], q, lo, hi

    def solve(self, x0: np.ndarray, U: np.ndarray, ref: Reference, y_warm: np.ndarray | None
              ) -> tuple[QPResult, MPCPlan | None]:
        """One real-time iteration: rollout + linearise + QP (warm-started from the guess)."""
        S, Anz, Bnz, C = self.linearise(x0, U)
        proj = self.project(S, ref)
        raw, d_lo, d_hi = self.arc_bounds(S, ref, proj[0], floor=False)
        vbar = np.maximum(raw, self.braking_floor(S))
        U2 = None
        if np.any(S[1:, IV] > vbar + RETIME_TOL):
            # retimed for what stands still only: a moving object's bound belongs to the stage's time, not to the
            # position on the track (the retimed guess gets there later, when the object is elsewhere)
            static = raw if ref.mx.shape[0] == 0 else self.arc_bounds(S, _without_movers(ref), proj[0], floor=False)[0]
            U2 = self.retimed(S, U, static)
        if U2 is None:
            Ax, q, lo, hi = self.assemble(x0, S, Anz, Bnz, C, ref, (proj, vbar, d_lo, d_hi))
        else:  # linearise around the guess's track driven within its speed bound
            U = U2
            S, Anz, Bnz, C = self.linearise(x0, U)
            Ax, q, lo, hi = self.assemble(x0, S, Anz, Bnz, C, ref)
        z = np.zeros(self.L.nz)
        z[self.L.s0:self.L.u0] = S.ravel()
        z[self.L.u0:self.L.e0] = U.ravel()
        res = self.backend.solve(q, Ax, lo, hi, z, y_warm)
        if not res.ok or res.x is None:
            return res, None
        L = self.L
        states = res.x[L.s0:L.u0].reshape(self.n + 1, NX).copy()
        inputs = res.x[L.u0:L.e0].reshape(self.n, NU).copy()
        slack = float(max(0.0, np.max(res.x[L.g0:L.nz])))
        obj = res.objective + self._const if math.isfinite(res.objective) else math.nan
        return res, MPCPlan(self.times, states, inputs, slack, res.iterations, res.solve_time, obj)


# --------------------------------------------------------------------------- the law and its supervisor
@dataclass
class _Memory:
    """What the law remembers between scans (rear-axle frame of the last scan)."""

    plan: MPCPlan | None = None
    y: np.ndarray | None = None
    stamp: float = math.nan
    steering: float = 0.0
    speed: float = 0.0
    failures: int = 0  # consecutive failed solves (reset by a successful one only)
    lost: int = 0  # consecutive scans without a usable path
    fallback_plan: MPCPlan | None = None
    fallback_age: float = 0.0


class CorridorMPC:
    """The corridor MPC for WallFollower (`command(percept) -> DriveCommand`), QP built once.

    Args:
        cfg: the follower configuration (cfg.mpc: horizon, weights, solver; cfg.corridor; cfg.reference).
        backend: the QP solver (default: MPCConfig.solver's, PIQP); tests inject failing ones.
    """

    def __init__(self, cfg: FollowerConfig, backend: QPBackend | None = None) -> None:
        if not isinstance(cfg, FollowerConfig):
            raise ValueError("CorridorMPC needs a FollowerConfig")
        self.cfg = cfg
        self.mcfg = cfg.mpc
        self.qp = CorridorQP(cfg, backend)
        self.n = self.qp.n
        self.mem = _Memory()
        self._fail_next = 0
        self.last_plan: MPCPlan | None = None
        self.last_result: QPResult | None = None
        self.last_path: ReferencePath | None = None

    def reset(self) -> None:
        """Forget warm starts and fallback counters."""
        self.mem = _Memory()
        self.last_plan = None
        self.last_result = None
        self.last_path = None

    def inherit(self, other: object) -> None:
        """Take over what another law knows (WallFollower.reconfigure): the last command's steering and speed and
        its stamp (the wheels do not jump to 0 with new settings), and, from a CorridorMPC with the same horizon
        steps, its plan (the warm start and the shifted-plan fallback)."""
        mem = getattr(other, "mem", None)
        if mem is None:
            return
        for name in ("steering", "speed", "stamp"):
            value = getattr(mem, name, None)
            if isinstance(value, float) and not isinstance(value, bool):
                setattr(self.mem, name, value)
        if isinstance(other, CorridorMPC) and np.array_equal(other.qp.dt, self.qp.dt):
            self.mem.plan, self.mem.fallback_plan = mem.plan, mem.fallback_plan
            self.last_plan = other.last_plan

    def overridden(self, steering: float, speed: float) -> None:
        """The supervisor drove another command than this law's (WallFollower: a free arc, steering [rad] and
        speed [m/s]): the next plan starts from it, and the plan that stood is forgotten (its shifted inputs
        would hold the wheels on the blocked arc again; the next guess is the pursuit's on the path)."""
        self.mem.steering, self.mem.speed = float(steering), float(speed)
        self._forget_plan()
        self.mem.fallback_plan = None

    def fail_next(self, count: int = 1) -> None:
        """Test seam: treat the next `count` solves as failed."""
        self._fail_next = int(count)

    # -- per scan ------------------------------------------------------------
    def command(self, p: Percept) -> DriveCommand:
        """Answer one percept (never None, never raises on content)."""
        cfg, mem = self.cfg, self.mem
        veh = cfg.vehicle
        elapsed = self._elapsed(p.stamp)
        error = p.wall.distance - cfg.desired_distance if p.wall.valid else math.nan
        # an object seen moving that stands is an obstacle to wait for, not a wall to walk round (safety.movers
        # step 6); one that moves is predicted (_reference), and its returns shape the path as a wall's do
        standing = p.motion.standing if p.motion is not None and cfg.corridor.predict_time > 0.0 else None
        path = reference_path(p.scan, cfg.side, cfg.desired_distance, veh, cfg.reference,
                              stopping=cfg.safety.stopping, velocity=cfg.velocity, obstacles=standing)
        self.last_path = path
        if not path.valid:
            # a path lost for a scan or two (noise, a dropout burst) keeps the last plan, as a failed solve does;
            # lost for longer: the seed's law (seek / front turn / PD), the warm start forgotten
            mem.lost += 1
            held = self._shifted_plan(p, error, elapsed, mem.lost)
            if held is not None:
                return self._emit(held)
            mem.fallback_plan = None
            delta, v, source = seed_law(p.scan, p.wall, p.speed, cfg, steering_now=self.mem.steering)
            self._forget_plan()
            return self._emit(DriveCommand(delta, v, source, p.stamp, error, p.wall, p.front))
        mem.lost = 0
        ref = self._reference(p, path)
        v_meas = min(max(p.speed, 0.0), cfg.velocity)
        x0 = self._initial_state(v_meas)
        U = self._shifted_inputs(elapsed) if self.cfg.corridor.guess == "shifted" else None
        y_warm = mem.y
        if U is None:
            U = self._pursuit_guess(x0, ref)
        plan = self._solve_checked(x0, U, ref, y_warm)
        if plan is not None:
            mem.failures = 0
            self.last_plan = mem.plan = mem.fallback_plan = plan
            mem.fallback_age = 0.0
            # the command holds until the next scan: the plan's steering then (the model's initial steering next
            # time is this command), its speed at the end of the first step (a set-point the drive ramps to)
            hold = min(max(elapsed, 0.0) or NOMINAL_PERIOD, float(self.qp.dt[0]))
            delta = float(plan.state_at(hold)[IDL])
            speed = min(float(plan.states[1, IV]), self._arc_speed(p, delta))
            source = "mpc_wait" if path.held else "mpc"
            return self._emit(DriveCommand(delta, speed, source, p.stamp, error, p.wall, p.front, plan.solve_time,
                                           plan.iterations, plan.slack, plan.states[:, :2].copy()))
        return self._emit(self._fallback(p, error, elapsed))

    # -- internals -------------------------------------------------------------
    def _reference(self, p: Percept, path: ReferencePath) -> Reference:
        veh = self.cfg.vehicle
        xy = path.xy + np.array([veh.lidar_x, veh.lidar_y])
        d = np.diff(xy, axis=0)
        phi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        scan = p.scan
        qx, qy = scan.x + veh.lidar_x, scan.y + veh.lidar_y
        mo = p.motion
        if mo is None or not mo.any or mo.moving.shape != qx.shape or self.cfg.corridor.predict_time <= 0.0:
            return Reference(xy, path.s, phi, path.v_max, qx, qy)
        # the moving returns and the moving objects the scan no longer shows moving (safety.movers, step 5)
        mx, my, mvx, mvy = mo.points(qx, qy)
        return Reference(xy, path.s, phi, path.v_max, qx, qy, mx, my, mvx, mvy, mo.moving)

    def _pursuit_guess(self, x0: np.ndarray, ref: Reference) -> np.ndarray:
        """Inputs (N, 2) of the pure-pursuit rollout on the path from x0 (steering rate and acceleration
        limited; speed towards the path's profile). The nearest path point only moves forwards along the path
        (a local search from the previous one); plain floats: N small steps."""
        cfg, veh = self.cfg, self.cfg.vehicle
        n = self.n
        U = np.zeros((n, NU))
        x, y, th, dl, v = (float(a) for a in x0)
        wb, dmax, rmax = veh.wheelbase, veh.max_steering_angle, veh.max_steering_rate
        decel, amax, vcap = self.qp.decel, veh.max_accel, cfg.velocity
        pc = cfg.pursuit
        px, py = ref.xy[:, 0].tolist(), ref.xy[:, 1].tolist()
        vmax = ref.v_max.tolist()
        sl = ref.s.tolist()
        m = len(px)
        # the path starts beside the car: the nearest point within its first PROJECTION_WINDOW
        d2 = (ref.xy[:, 0] - x) ** 2 + (ref.xy[:, 1] - y) ** 2
        i0 = int(np.argmin(np.where(ref.s <= PROJECTION_WINDOW, d2, np.inf)))
        for k, dt in enumerate(self.qp.dt.tolist()):
            best = (px[i0] - x) ** 2 + (py[i0] - y) ** 2
            while i0 + 1 < m:
                dn = (px[i0 + 1] - x) ** 2 + (py[i0 + 1] - y) ** 2
                if dn > best:
                    break
                i0, best = i0 + 1, dn
            ld = min(max(pc.lookahead_gain * v + pc.lookahead_min, pc.lookahead_min), pc.lookahead_max)
            gi = min(bisect.bisect_left(sl, sl[i0] + ld), m - 1)  # the lookahead along the path
            gx, gy = px[gi] - x, py[gi] - y
            c, s = math.cos(th), math.sin(th)
            lx_, ly_ = c * gx + s * gy, -s * gx + c * gy
            chord = math.hypot(lx_, ly_)
            target = math.atan(2.0 * wb * ly_ / (chord * chord)) if chord > 1e-6 else 0.0
            target = max(-dmax, min(dmax, target))
            rate = max(-rmax, min(rmax, (target - dl) / dt))
            acc = max(-decel, min(amax, (min(vcap, vmax[i0]) - v) / dt))
            U[k, 0], U[k, 1] = rate, acc
            dl = max(-dmax, min(dmax, dl + rate * dt))
            # exact arc of the step (the rollout that is linearised is CasADi's RK4 of these inputs)
            kap = math.tan(dl) / wb
            ds = v * dt
            if abs(kap * ds) < 1e-9:
                x, y = x + ds * c, y + ds * s
            else:
                th1 = th + kap * ds
                x, y = x + (math.sin(th1) - s) / kap, y - (math.cos(th1) - c) / kap
                th = th1
            v = max(0.0, v + acc * dt)
        return U

    def _solve_checked(self, x0: np.ndarray, U: np.ndarray, ref: Reference, y_warm: np.ndarray | None
                       ) -> MPCPlan | None:
        if self._fail_next > 0:
            self._fail_next -= 1
            self.last_result = QPResult(False, "injected failure")
            return None
        t0 = time.perf_counter()
        try:
            res, plan = self.qp.solve(x0, U, ref, y_warm)
        except Exception as exc:  # noqa: BLE001 - any solver error is a failed solve
            self.last_result = QPResult(False, f"exception: {exc!r}", solve_time=time.perf_counter() - t0)
            return None
        self.last_result = res
        if plan is None:
            return None
        if not (np.all(np.isfinite(plan.states)) and np.all(np.isfinite(plan.inputs))):
            self.last_result = replace(res, ok=False, status="non-finite plan")
            return None
        self.mem.y = res.y
        return plan

    def _elapsed(self, stamp: float) -> float:
        return elapsed_since(stamp, self.mem.stamp, float(self.qp.times[-1]), self.mem.plan is not None)

    def _initial_state(self, v_meas: float) -> np.ndarray:
        """Current state propagated by the delay with the current command."""
        veh = self.cfg.vehicle
        return delayed_state(self.mem.steering, v_meas, self.mcfg.delay, veh.wheelbase, veh.max_steering_angle)

    def _shifted_inputs(self, elapsed: float) -> np.ndarray | None:
        """The stored plan's inputs at t_k + elapsed (the last one held) or None without a plan."""
        return shifted_inputs(self.mem.plan, self.qp.times, elapsed)

    def _forget_plan(self) -> None:
        self.mem.plan = None
        self.mem.y = None
        self.last_plan = None

    def _arc_speed(self, p: Percept, delta: float) -> float:
        """The largest speed [m/s] whose stopping distance (+ the margins) fits the safety monitor's front zone on
        the arcs between the current steering and `delta` [rad], from where the car is: the speed bound of the
        module docstring for the command itself (the plan's steering may differ from the guess's), with the
        monitor's own zone geometry (controllers.free_speed, as the seed law and the pursuit)."""
        return free_speed(p.scan, delta, self.cfg, clip_steering(self.mem.steering, self.cfg.vehicle.max_steering_angle))

    def _shifted_plan(self, p: Percept, error: float, elapsed: float, count: int, solve_time: float = 0.0,
                      iterations: int = 0) -> DriveCommand | None:
        """The last good plan, shifted by the time since it was made, while `count` (the consecutive failed
        solves, or scans without a path) <= max_shifted_steps and the plan lasts; None otherwise."""
        mem = self.mem
        fb = mem.fallback_plan
        if fb is None:
            return None
        mem.fallback_age += elapsed
        if count > self.mcfg.max_shifted_steps or mem.fallback_age >= fb.times[-1]:
            return None
        s_now = fb.state_at(mem.fallback_age)
        s_next = fb.state_at(mem.fallback_age + float(self.qp.dt[0]))
        rel = fb.states[:, :2] - s_now[:2]
        c, s = math.cos(s_now[ITH]), math.sin(s_now[ITH])
        rel = np.column_stack((c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]))
        return DriveCommand(float(s_next[IDL]), float(s_next[IV]), "mpc_shifted", p.stamp, error, p.wall,
                            p.front, solve_time, iterations, fb.slack, rel)

    def _fallback(self, p: Percept, error: float, elapsed: float) -> DriveCommand:
        """The QP failed: warm start reset, then the shifted plan -> the seed's law -> stop."""
        cfg, mem, m = self.cfg, self.mem, self.mcfg
        mem.failures += 1
        self._forget_plan()
        res = self.last_result
        st = res.solve_time if res is not None else 0.0
        it = res.iterations if res is not None else 0
        held = self._shifted_plan(p, error, elapsed, mem.failures, st, it)
        if held is not None:
            return held
        mem.fallback_plan = None
        if mem.failures <= m.max_shifted_steps + m.max_pd_steps:
            delta, v, _ = seed_law(p.scan, p.wall, p.speed, cfg, steering_now=self.mem.steering)
            return DriveCommand(delta, v, "pd_fallback", p.stamp, error, p.wall, p.front, st, it)
        return DriveCommand(clip_steering(mem.steering, cfg.vehicle.max_steering_angle), 0.0, "stop", p.stamp,
                            error, p.wall, p.front, st, it)

    def _emit(self, cmd: DriveCommand) -> DriveCommand:
        delta, speed = bounded(cmd.steering_angle, cmd.speed, self.cfg)
        if delta != cmd.steering_angle or speed != cmd.speed:
            cmd = replace(cmd, steering_angle=delta, speed=speed)
        self.mem.steering, self.mem.speed = delta, speed
        if math.isfinite(cmd.stamp):
            self.mem.stamp = cmd.stamp
        return cmd
