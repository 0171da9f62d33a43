r"""Wall-following MPC: kinematic bicycle (CasADi) + one sparse QP per scan (OSQP).

Optimal control problem (rear-axle frame at the scan instant: x forward, y left)
--------------------------------------------------------------------------------
State   s = (x [m], y [m], theta [rad], delta [rad], v [m/s])
Input   u = (delta_dot [rad/s], a [m/s^2])

Dynamics (kinematic bicycle, rear-axle reference, L = vehicle.wheelbase [m]):

    x' = v cos(theta),  y' = v sin(theta),  theta' = v tan(delta) / L,
    delta' = delta_dot,  v' = a

discretised with RK4 (MPCConfig.integrator_substeps sub-steps) over the
non-uniform steps dt_0 .. dt_{N-1} (MPCConfig.steps; default N = 20 steps
growing linearly from 0.04 s to 0.16 s, T = 2.0 s: fine steps where the servo
acts, long steps to see a corner; at 4 m/s the horizon covers 8 m, more than the
2.0 m seed stopping distance plus a 1.45 m full-lock 90 deg corner; at 1 m/s
2.0 m = 0.5 m + 1.45 m).

Geometry (from perception, mapped into the rear-axle frame): the followed wall
in normal form D(p) = n . p - c (distance, positive on the car's side), its
direction w, and optionally its end point p_e (an outside corner / doorway).
Beyond the end ((p - p_e) . w > 0) on the car's side ((p - p_e) . n >= 0) the
distance is |p - p_e| (a quarter circle around the end; heading reference its
tangent), and behind it ((p - p_e) . n < 0) it is (p - p_e) . w, the distance to
the wall turned by 90 deg (the line through p_e along -n; heading reference -n):
a rounded convex corner. (A full circle made the plan's tail curl on around the
end, a U-turn into the block, with metres of side slack.) A wall ahead
(front-wall detector) is the half-plane n_f . p <= c_f.

Cost (stage weights per second, times dt_k; 0.5 z'Pz + q'z in the QP):

    sum_{k=0}^{N-1} dt_k [ w_lat (D(p_lidar,k) - d_des)^2 + w_head (theta_k - theta_ref,k)^2
                           + w_steer delta_k^2 + w_rate delta_dot_k^2
                           + w_speed (v_k - v_cmd)^2 + w_acc a_k^2 ]
    + terminal: (e_N, psi_N, delta_N)' P_T (e_N, psi_N, delta_N) + terminal_factor w_speed dt (v_N - v_cmd)^2
    + sum_k rho_1 s_k + rho_2 s_k^2                         (exact L1 + L2 slack penalty)

where p_lidar is the LiDAR position (the desired distance is LiDAR-to-wall,
the seed's / MIT grader's convention), e = D(p_lidar) - d_des, psi = theta -
theta_ref and P_T is the discrete Riccati cost-to-go of the linearised lateral
dynamics at the commanded velocity (MPCConfig.terminal = "riccati").

Constraints, k = 1..N (hard):  |delta_k| <= vehicle.max_steering_angle [rad],
|delta_dot| <= vehicle.max_steering_rate [rad/s], 0 <= v_k <= cfg.velocity [m/s],
-min(max_decel, vehicle.max_decel) <= a <= vehicle.max_accel [m/s^2]
(a = 0 without speed modulation). Soft (slack s >= 0 in metres):

    side:  D(p_rear,k) + s_side,k >= m_lat,
           D(p_k + r_k h(theta_k + r_k tan(delta_k) / (2 L))) + s_side,k >= m_lat + stop_buffer,
           m_lat = vehicle.width / 2 + safety.side_distance,  r_k = front_overhang + d_stop(v_k)   [m]
    ahead: n_f . (p_k + r_k h(theta_k)) - s_front,k <= c_f - m_lat

d_stop is cfg.safety.stopping (linearised with StoppingDistance.slope). The
side row's second point is the end of the safety monitor's front zone: one
stopping distance beyond the bumper along the arc the car is on (its chord
direction theta + r kappa / 2): steering towards the followed wall must not
bring it into the monitor's front zone (at d_des = 0.25 m the body edge is only
0.10 m from the wall), and since D is linear along the chord, rear axle + stop
point also bound the bumper. Ahead, the stop point must stay in the free
half-plane, so the plan turns early at an inside corner and slows down (bounded
deceleration) when the turn cannot be made at the commanded speed. Speed floor
(MPCProblem.v_min, hard): while a wall is ahead and a full-lock turn away from
the followed wall started now would keep the stop point free,
v_k >= min(v_corner, v_0 + a_max t_k), v_corner = min(velocity,
MPCConfig.corner_min_speed): inside the horizon slowing down is cheaper than the
turn (its lateral cost lies beyond the horizon), and a stopped kinematic car
cannot turn; when the front is really blocked the floor is 0 (the full-lock turn
is one CasADi rollout, the steering / speed ramps of the initial guesses closed
form: no Python loop over the horizon).

Solution (real-time iteration): the previous plan's inputs, shifted by the time
since the last scan, are rolled out from the current state; dynamics,
distances and the stop point are linearised around that rollout (one CasADi
call gives the rollout and all A_k, B_k via map/mapaccum), and the QP, set up
once with a fixed sparsity pattern, only gets new values and bounds. The
initial state is the current pose propagated by MPCConfig.delay with the
current command. Linearised around a straight rollout, turning has no
first-order effect on the distance to a wall straight ahead (d cos(theta) /
d theta = 0 at theta = 0): when a wall is ahead and the plan hardly turns but
slows down or uses slack, a second QP is solved around a full-lock turn away
from the followed wall and the plan with the lower objective wins (not when the
followed wall has an end: at an outside corner the turn is towards the wall and
the circle piece of D already linearises it; turning away cannot help). A cold start
(no plan) is linearised around an acceleration towards the commanded speed,
not around standstill (where steering does nothing). Every solve is bounded (max_iter, time_limit) and its status
checked; on failure: warm start reset, the shifted previous plan
("mpc_shifted"), then the PD law ("pd_fallback"), then "stop".
Obstacles and corners one cannot drive out of (MPCLaw._front_obstacle, _stuck, _turn_out):
a wall ahead whose visible face (front_face: the run of consecutive beams on its line
around the heading) is narrower than MPCConfig.obstacle_max_width is an obstacle (a
person stepping into the lane), not a corner: it becomes a stop line across the heading
at its nearest point (its short, often oblique fitted line would push the plan sideways),
with no inside-corner piece in D, no turn candidate and no speed floor: the plan stops
behind it in its lane and goes on when it has left. Stuck in a corner (slower than
MPCConfig.blocked_speed with the corner turn blocked and something inside the front-turn
distance, or stood still for MPCConfig.stall_time although commanded to move: a safety
stop holds it, and the plan would keep asking to creep straight on) the law turns out at
full lock at the corner floor speed, away from the followed wall (the turn-candidate QP
if its plan turns away, else the front-turn law, source "front_turn") or, when stalled,
to the side with the freer swept front zone (safety.monitor.front_clearance), until the
car has turned by turn_candidate_heading and the front is free: the commanded arc leads
out, and the safety stop releases along it. A forward-only car in a real dead end stays
stuck (no reversing). A wall lost without a detected end (a noisy map's outside corner)
is followed around its farthest seen point (wall_tip) for lost_wall_time.
Wall ends (find_wall_end): an occlusion edge after which the same wall line does
not continue (on-line beams beyond a gap spanning MPCConfig.end_min_extent mean a
doorway / side corridor / dropouts, not an end), within 4 m. An end is remembered
(moved with the plan) while the fitted wall is the same line and the scan does not
show it continuing: past the corner the end is no longer an occlusion edge. With
an end, the wall ahead is not the followed wall's continuation (no inside-corner
piece in D; it stays a safety constraint). When the wall is lost, a remembered
wall end is followed around for MPCConfig.lost_wall_time; without one the seek
law ("no_wall").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from mpc_wall.command import DriveCommand, Percept
from mpc_wall.config import FollowerConfig
from mpc_wall.controllers import (
    bounded,
    clip_steering,
    front_turn_triggered,
    seed_law,
    seek_command,
)
from mpc_wall.models.bicycle import arc_step
from mpc_wall.models.lidar import Scan
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.perception import FrontWall, WallEstimate
from mpc_wall.safety.monitor import front_clearance

__all__ = ["MPCConfig", "MPCLaw", "MPCPlan", "MPCProblem", "OSQPBackend", "QPResult", "WallGeometry",
           "FrontConstraint", "find_wall_end", "front_face", "stopping_distance_vec",
           "wall_tip"]

from mpc_wall.qp import (  # noqa: F401 - the QP core, re-exported for the users of this module
    IACC,
    IDL,
    IRATE,
    ITH,
    IV,
    IX,
    IY,
    NU,
    NX,
    BufferedCall,
    Linearisation,
    MPCPlan,
    OSQPBackend,
    QPBackend,
    QPResult,
    bicycle_ode,
    build_linearisation,
    delayed_state,
    elapsed_since,
    shifted_inputs,
    step_function,
    stopping_distance_vec,
)


# --------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class WallGeometry:
    """The followed wall in the rear-axle frame.

    D(p) = normal . p - offset is the distance of p to the wall line, positive
    on the car's side [m]; direction is the wall's unit direction, forward for
    the follower. With an end point (end_x, end_y finite), points beyond it
    ((p - end) . direction > 0) are at distance |p - end| (outside corner).
    With a wall ahead (turn_* finite, the half-plane turn_normal . p <=
    turn_offset), the followed wall continues into it (inside corner): the
    distance is min(D(p), turn_offset - turn_normal . p).
    """

    side: int
    normal_x: float
    normal_y: float
    offset: float
    end_x: float = math.nan
    end_y: float = math.nan
    turn_normal_x: float = math.nan
    turn_normal_y: float = math.nan
    turn_offset: float = math.nan

    @property
    def direction(self) -> tuple[float, float]:
        """Unit wall direction (forward along the followed wall)."""
        return -self.side * self.normal_y, self.side * self.normal_x

    @property
    def has_end(self) -> bool:
        return math.isfinite(self.end_x) and math.isfinite(self.end_y)

    @property
    def has_turn(self) -> bool:
        return math.isfinite(self.turn_offset)

    @staticmethod
    def from_laser(wall: WallEstimate, lidar_x: float, lidar_y: float,
                   end: tuple[float, float] | None = None, front: FrontWall | None = None) -> WallGeometry:
        """From the perception's y = m x + b (laser frame), an optional laser-frame end point and wall ahead."""
        s = wall.side
        r = math.sqrt(1.0 + wall.slope * wall.slope)
        nx, ny = s * wall.slope / r, -s / r
        c = -s * wall.intercept / r + nx * lidar_x + ny * lidar_y
        ex, ey = (end[0] + lidar_x, end[1] + lidar_y) if end is not None else (math.nan, math.nan)
        tx = ty = tc = math.nan
        if front is not None and front.valid:
            tx, ty = front.normal_x, front.normal_y
            tc = front.offset + tx * lidar_x + ty * lidar_y
        return WallGeometry(s, nx, ny, c, ex, ey, tx, ty, tc)

    def moved(self, px: float, py: float, pth: float) -> WallGeometry:
        """The same walls seen from the pose (px, py, pth) of this frame [m, m, rad]."""
        c, s = math.cos(pth), math.sin(pth)

        def rot(ax: float, ay: float) -> tuple[float, float]:
            return c * ax + s * ay, -s * ax + c * ay

        nx, ny = rot(self.normal_x, self.normal_y)
        off = self.offset - (self.normal_x * px + self.normal_y * py)
        ex, ey = rot(self.end_x - px, self.end_y - py) if self.has_end else (math.nan, math.nan)
        tx = ty = tc = math.nan
        if self.has_turn:
            tx, ty = rot(self.turn_normal_x, self.turn_normal_y)
            tc = self.turn_offset - (self.turn_normal_x * px + self.turn_normal_y * py)
        return WallGeometry(self.side, nx, ny, off, ex, ey, tx, ty, tc)

    def _pieces(self, px: np.ndarray, py: np.ndarray):
        """(distance, gradient x, gradient y, heading reference, mask beyond end, mask on the turn wall)."""
        d = self.normal_x * px + self.normal_y * py - self.offset
        gx = np.full_like(d, self.normal_x)
        gy = np.full_like(d, self.normal_y)
        wx, wy = self.direction
        ref = np.full_like(d, math.atan2(wy, wx))
        if self.has_end:
            dx, dy = px - self.end_x, py - self.end_y
            along = dx * wx + dy * wy
            beyond = along > 0.0
            if beyond.any():
                # a quarter circle around the end on the car's side, then the wall turned by 90 deg
                # (the line through the end along -normal): a rounded convex corner, not a U-turn
                behind = beyond & (dx * self.normal_x + dy * self.normal_y < 0.0)
                rad = np.maximum(np.hypot(dx, dy), 1e-6)
                d = np.where(behind, along, np.where(beyond, rad, d))
                gx = np.where(behind, wx, np.where(beyond, dx / rad, gx))
                gy = np.where(behind, wy, np.where(beyond, dy / rad, gy))
                ref = np.where(behind, math.atan2(-self.normal_y, -self.normal_x),
                               np.where(beyond, np.arctan2(self.side * dx, -self.side * dy), ref))
        if self.has_turn:
            dt_ = self.turn_offset - (self.turn_normal_x * px + self.turn_normal_y * py)
            on = dt_ < d
            if on.any():
                d = np.where(on, dt_, d)
                gx = np.where(on, -self.turn_normal_x, gx)
                gy = np.where(on, -self.turn_normal_y, gy)
                ref = np.where(on, math.atan2(-self.side * self.turn_normal_x, self.side * self.turn_normal_y), ref)
        return d, gx, gy, ref

    def distance(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance D [m] of points to the walls and its gradient (dD/dx, dD/dy), vectorised."""
        d, gx, gy, _ = self._pieces(px, py)
        return d, gx, gy

    def heading_reference(self, px: np.ndarray, py: np.ndarray, near: np.ndarray) -> np.ndarray:
        """Direction of the nearest wall piece (circle tangent beyond the end) [rad], unwrapped next to `near`."""
        ref = self._pieces(px, py)[3]
        return near + np.mod(ref - near + math.pi, 2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class FrontConstraint:
    """The wall ahead as the free half-plane normal . p <= offset (rear-axle frame, normal away from the car)."""

    normal_x: float
    normal_y: float
    offset: float

    @staticmethod
    def from_laser(front: FrontWall, lidar_x: float, lidar_y: float) -> FrontConstraint:
        return FrontConstraint(front.normal_x, front.normal_y,
                               front.offset + front.normal_x * lidar_x + front.normal_y * lidar_y)


@dataclass(frozen=True)
class MPCProblem:
    """One OCP instance.

    Attributes:
        x0: initial state (x, y, theta, delta, v) in the rear-axle frame [m, m, rad, rad, m/s].
        wall: the followed wall.
        front: the wall ahead, or None.
        v_ref: commanded velocity [m/s].
        v_min: speed floor of the plan [m/s] (reached from x0 at the acceleration limit;
            0 = may stop). The law sets it while a turnable corner is ahead.
    """

    x0: np.ndarray
    wall: WallGeometry
    front: FrontConstraint | None
    v_ref: float
    v_min: float = 0.0


def _on_line(wall: WallEstimate, x: np.ndarray, y: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Laser-frame points within tolerance [m] (perpendicular) of the wall's line, and their coordinate
    along it [m] (forward = +x for a wall not facing back)."""
    root = math.sqrt(1.0 + wall.slope * wall.slope)
    return np.abs(wall.slope * x + wall.intercept - y) <= tolerance * root, (x + wall.slope * y) / root


def _continues(on: np.ndarray, along: np.ndarray, min_extent: float) -> bool:
    """Does a run of consecutive on-line beams span >= min_extent [m] along the wall?"""
    if not on.any():
        return False
    run = np.cumsum(~on)[on]  # run label of each on-line beam
    a = along[on]
    cut = np.flatnonzero(np.diff(run)) + 1
    starts = np.concatenate(([0], cut))
    ends = np.concatenate((cut, [a.shape[0]]))
    lo = np.minimum.reduceat(a, starts)
    hi = np.maximum.reduceat(a, starts)
    return bool(np.any((hi - lo >= min_extent) & (ends - starts >= 3)))


def find_wall_end(scan: Scan, wall: WallEstimate, tolerance: float, jump: float,
                  min_extent: float = 0.5, max_range: float = 4.0) -> tuple[float, float] | None:
    """End of the followed wall (laser frame [m]) when it is an occlusion edge, else None.

    Walking the beams on the followed side from behind towards the heading, the
    wall ends at the first on-line beam followed by two off-line beams, if the
    next beam sees something at least `jump` [m] farther (or nothing: a gap of
    dropouts): an outside corner or a doorway. A continuous surface after the
    last wall beam (an inside corner turning into the wall ahead, clutter in
    front of the wall) is not an end. Neither is a gap after which the same
    wall line continues (a doorway, a side corridor, a run of dropouts): if the
    on-line beams beyond the gap span at least `min_extent` [m] along the wall,
    the wall goes on and the next gap is examined; a wall that crosses the
    extended line (the far wall of a corridor that bends) spans ~0 m along it.
    Edges farther than `max_range` [m] are ignored (grazing beams far along the wall).
    """
    if not wall.valid or scan.n_valid < 4:
        return None
    s = wall.side
    a = scan.angles
    inc = float(a[-1] - a[0])
    fwd = 1 if (inc > 0.0) == (s < 0) else -1
    sa = s * a
    keep = (sa > 0.0) & (sa <= math.pi)
    r = scan.ranges[keep][::fwd]
    x = scan.x[keep][::fwd]
    y = scan.y[keep][::fwd]
    ang = a[keep][::fwd]
    if r.shape[0] < 4:
        return None
    on, along = _on_line(wall, x, y, tolerance)
    if not on.any():
        return None
    first = int(np.argmax(on))
    edge = on[first:-2] & ~on[first + 1:-1] & ~on[first + 2:]
    if not edge.any():
        return None
    step = abs(inc) / max(scan.n_beams - 1, 1)
    for j in first + np.flatnonzero(edge):
        gap = abs(float(ang[j + 1] - ang[j])) > 3.0 * step + 1e-9
        if not (gap or r[j + 1] > r[j] + jump):
            return None  # a continuous surface after the wall: an inside corner or clutter, not an end
        if _continues(on[j + 1:] & (along[j + 1:] > along[j] + 0.05), along[j + 1:], min_extent):
            continue  # the wall line continues beyond the gap: not an end
        if r[j] > max_range:
            return None  # far along the wall the beams graze it: sparse hits, not a reliable end
        return float(x[j]), float(y[j])
    return None


def front_face(scan: Scan, front: FrontWall, tolerance: float,
               max_gap: int = 3) -> tuple[float, float, float, float]:
    """The wall ahead's visible face: (width [m], nearest x, lowest y, highest y [m], laser frame).

    The face is the run of consecutive beams on the wall's line (within `tolerance` [m], ahead of
    the LiDAR; any valid beam off the line ends the run, and so does a gap of more than
    `max_gap` missing beams) that contains the on-line beam nearest to where the heading ray
    meets the line. A corridor's wall ahead spans metres; a person or a box standing in the lane
    a few decimetres (beyond its edges the beams see the wall behind it). (0, inf, nan, nan)
    without a valid wall ahead.
    """
    none = (0.0, math.inf, math.nan, math.nan)
    if not front.valid or scan.n_valid < 2:
        return none
    nx, ny, c = front.normal_x, front.normal_y, front.offset
    x, y, ang = scan.x, scan.y, scan.angles
    on = (np.abs(nx * x + ny * y - c) <= tolerance) & (x > 0.0)
    if not on.any():
        return none
    dang = np.abs(np.diff(ang))
    step = float(np.median(dang))
    brk = np.concatenate(([True], (~on[1:]) | (~on[:-1]) | (dang > (max_gap + 1.5) * step)))
    run = np.cumsum(brk)  # run label of each beam (an on-line run shares one label)
    t = -ny * x + nx * y  # coordinate along the line
    t_hit = -ny * c / nx if abs(nx) > 1e-9 else 0.0
    idx = np.flatnonzero(on)
    j = idx[int(np.argmin(np.abs(t[idx] - t_hit)))]
    sel = on & (run == run[j])
    return float(np.ptp(t[sel])), float(x[sel].min()), float(y[sel].min()), float(y[sel].max())


def wall_tip(scan: Scan, wall: WallEstimate, tolerance: float, max_range: float = 4.0) -> tuple[float, float] | None:
    """The farthest point forward along the followed wall (laser frame [m]) seen on its line within
    max_range [m] on the followed side (also behind the LiDAR, past the corner), or None: where the wall ends if it is lost next (an outside corner the
    occlusion-edge test missed, e.g. on a noisy map)."""
    if not wall.valid or scan.n_valid == 0:
        return None
    x, y = scan.x, scan.y
    on, along = _on_line(wall, x, y, tolerance)
    on &= (scan.ranges <= max_range) & (wall.side * y > 0.0)
    if not on.any():
        return None
    j = int(np.argmax(np.where(on, along, -np.inf)))
    return float(x[j]), float(y[j])


def _same_wall_end(old: WallGeometry, new: WallGeometry, p: Percept, lidar: tuple[float, float],
                   tolerance: float, min_extent: float, max_angle: float = math.radians(25.0)) -> bool:
    """Is the remembered end `old` (moved into this scan's rear-axle frame) still the end of the wall `new`?

    Same wall: the normals agree within max_angle and the end lies on the new line (within
    3 x tolerance); still an end: the scan does not show the line continuing beyond it.
    """
    if old.normal_x * new.normal_x + old.normal_y * new.normal_y < math.cos(max_angle):
        return False
    if abs(new.normal_x * old.end_x + new.normal_y * old.end_y - new.offset) > 3.0 * tolerance:
        return False
    wall = p.wall
    on, along = _on_line(wall, p.scan.x, p.scan.y, tolerance)
    # the end in the laser frame, along the wall
    vx, vy = lidar
    e_along = (old.end_x - vx + wall.slope * (old.end_y - vy)) / math.sqrt(1.0 + wall.slope * wall.slope)
    return not _continues(on & (along > e_along + 0.05), along, min_extent)



# --------------------------------------------------------------------------- the QP
class _Layout:
    """Index helpers: decision vector z = [S (N+1 x 5), U (N x 2), E (N+1), s_side (N), s_front (N)]
    and the constraint rows [init (5), dynamics (5N), lateral output (N+1), side rear (N),
    side bumper (N), front (N), box (nz)]."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.s0 = 0
        self.u0 = NX * (n + 1)
        self.e0 = self.u0 + NU * n
        self.ss0 = self.e0 + n + 1
        self.sf0 = self.ss0 + n
        self.nz = self.sf0 + n
        self.r_init = 0
        self.r_dyn = NX
        self.r_out = self.r_dyn + NX * n
        self.r_side_rear = self.r_out + n + 1
        self.r_side_bump = self.r_side_rear + n
        self.r_front = self.r_side_bump + n
        self.r_box = self.r_front + n
        self.nc = self.r_box + self.nz

    # variables
    def state(self, k, i):
        return self.s0 + np.asarray(k) * NX + i

    def input(self, k, j):
        return self.u0 + np.asarray(k) * NU + j

    def lateral(self, k):
        return self.e0 + np.asarray(k)

    def slack_side(self, k):  # k = 1..N
        return self.ss0 + np.asarray(k) - 1

    def slack_front(self, k):  # k = 1..N
        return self.sf0 + np.asarray(k) - 1

    # views of a solution
    def states_of(self, z: np.ndarray) -> np.ndarray:
        return z[self.s0:self.u0].reshape(self.n + 1, NX)

    def inputs_of(self, z: np.ndarray) -> np.ndarray:
        return z[self.u0:self.e0].reshape(self.n, NU)

    def slacks_of(self, z: np.ndarray) -> np.ndarray:
        return z[self.ss0:self.nz]


def riccati_terminal(lin: Linearisation, cfg: FollowerConfig, dt: float) -> np.ndarray | None:
    """Terminal cost P_T on (e, psi, delta) from the discrete ARE at the commanded velocity (None at standstill).

    Linearises the model for straight driving along a wall on the followed side
    (A, B from the CasADi Jacobian), maps (y, theta, delta) to (e, psi, delta)
    with e = D(p_lidar) - d_des, and solves the DARE with Q = dt diag(w_lat,
    w_head, w_steer), R = dt w_rate.
    """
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
    Ar = A[np.ix_(lat, lat)]
    Br = B[np.ix_(lat, [IRATE])]
    s = cfg.side
    lx = cfg.vehicle.lidar_x
    T = np.array([[-s, -s * lx, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    Ti = np.linalg.inv(T)
    Ae, Be = T @ Ar @ Ti, T @ Br
    Q = dt * np.diag([m.w_lateral, m.w_heading, max(m.w_steering, 1e-9)])
    R = dt * np.array([[m.w_steering_rate]])
    try:
        P = scipy.linalg.solve_discrete_are(Ae, Be, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return 0.5 * (P + P.T) if np.all(np.isfinite(P)) else None


class QPMPC:
    """The sparse QP of the module docstring, built once; `solve(problem, U_ref)` per scan."""

    def __init__(self, cfg: FollowerConfig, backend: QPBackend | None = None) -> None:
        self.cfg = cfg
        m = cfg.mpc
        veh = cfg.vehicle
        self.dt = m.steps
        self.n = n = self.dt.shape[0]
        self.times = np.concatenate(([0.0], np.cumsum(self.dt)))
        self.lin = build_linearisation(veh.wheelbase, m.integrator_substeps, self.dt)
        self._roll_jac = BufferedCall(self.lin.rollout_and_jacobians)
        self._roll = BufferedCall(self.lin.rollout if self.lin.rollout is not None else self.lin.rollout_and_jacobians)
        self.L = L = _Layout(n)
        self.margin = 0.5 * veh.width + cfg.safety.side_distance
        self.decel = min(m.max_decel, veh.max_decel)
        self.backend: QPBackend = backend if backend is not None else OSQPBackend()
        self._build_pattern()
        self._build_cost()
        self._build_box()
        # per-scan index arrays and constant blocks, built once
        self._i_th = L.state(np.arange(n + 1), ITH)  # heading of every stage
        self._i_v = L.state(np.arange(n + 1), IV)  # speed of every stage
        self._r_vbox = L.r_box + L.state(np.arange(1, n + 1), IV)  # box rows of the speeds 1..N
        self._minus_ones = np.full(n + 1, -1.0)
        self._ones = np.ones(n)
        l0 = np.zeros(L.nc)
        u0 = np.zeros(L.nc)
        l0[L.r_box:] = self.box_l
        u0[L.r_box:] = self.box_u
        self.backend.setup(self.P, self.q_const.copy(), self.A0, l0, u0, m)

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
        dyn_row = L.r_dyn + k[None, :] * NX  # (1, N)
        block("dyn_next", dyn_row + np.arange(NX)[:, None], L.state(k[None, :] + 1, np.arange(NX)[:, None]))
        block("dyn_A", dyn_row + lin.a_rows[:, None], L.state(k[None, :], lin.a_cols[:, None]))
        block("dyn_B", dyn_row + lin.b_rows[:, None], L.input(k[None, :], lin.b_cols[:, None]))
        out_row = L.r_out + ka
        block("out", np.vstack([out_row] * 4),
              np.vstack([L.state(ka, IX), L.state(ka, IY), L.state(ka, ITH), L.lateral(ka)]))
        sr = L.r_side_rear + k1 - 1
        block("side_rear", np.vstack([sr] * 3), np.vstack([L.state(k1, IX), L.state(k1, IY), L.slack_side(k1)]))
        sb = L.r_side_bump + k1 - 1
        block("side_bump", np.vstack([sb] * 6),
              np.vstack([L.state(k1, IX), L.state(k1, IY), L.state(k1, ITH), L.state(k1, IDL), L.state(k1, IV),
                         L.slack_side(k1)]))
        fr = L.r_front + k1 - 1
        block("front", np.vstack([fr] * 5), np.vstack([L.state(k1, IX), L.state(k1, IY), L.state(k1, ITH),
                                                        L.state(k1, IV), L.slack_front(k1)]))
        block("box", L.r_box + np.arange(L.nz), np.arange(L.nz))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        nnz = r.size
        tagged = sp.coo_matrix((np.arange(1, nnz + 1, dtype=float), (r, c)), shape=(L.nc, L.nz)).tocsc()
        if tagged.nnz != nnz:
            raise RuntimeError("duplicate entries in the QP constraint pattern")
        self._perm = tagged.data.astype(np.intp) - 1  # csc data = values[perm]
        self._vals = np.zeros(nnz)
        v = self._vals
        v[self._slices["init"]] = 1.0
        v[self._slices["dyn_next"]] = 1.0
        v[self._slices["box"]] = 1.0
        v[self._slices["side_rear"]] = 1.0  # placeholders, all non-zero
        v[self._slices["side_bump"]] = 1.0
        v[self._slices["front"]] = 1.0
        v[self._slices["out"]] = 1.0
        v[self._slices["dyn_A"]] = 1.0
        v[self._slices["dyn_B"]] = 1.0
        self.A0 = sp.csc_matrix((v[self._perm], tagged.indices, tagged.indptr), shape=tagged.shape)

    def _build_cost(self) -> None:
        cfg, m, L, n = self.cfg, self.cfg.mpc, self.L, self.n
        dt = self.dt
        d = np.zeros(L.nz)
        k = np.arange(1, n)  # stage states 1..N-1 (state 0 is fixed)
        d[L.state(k, ITH)] = m.w_heading * dt[k]
        d[L.state(k, IDL)] = m.w_steering * dt[k]
        d[L.lateral(k)] = m.w_lateral * dt[k]
        ku = np.arange(n)
        d[L.input(ku, IRATE)] = m.w_steering_rate * dt
        d[L.input(ku, IACC)] = m.w_accel * dt
        self.w_speed = np.zeros(n + 1)
        if m.speed_modulation:
            self.w_speed[1:n] = m.w_speed * dt[1:]
            self.w_speed[n] = m.terminal_factor * m.w_speed * dt[-1]
            d[L.state(np.arange(n + 1), IV)] = self.w_speed
        d[L.ss0:L.nz] = m.slack_l2
        P = sp.diags(2.0 * d).tolil()
        PT = riccati_terminal(self.lin, cfg, float(dt[-1])) if m.terminal == "riccati" else None
        if PT is None:
            f = m.terminal_factor
            PT = np.diag([f * m.w_lateral, f * m.w_heading, f * m.w_steering])
        self.PT = PT
        idx = [L.lateral(n), L.state(n, ITH), L.state(n, IDL)]
        for a in range(3):
            for b in range(3):
                P[idx[a], idx[b]] = P[idx[a], idx[b]] + 2.0 * PT[a, b]
        self._terminal_idx = np.array(idx, dtype=np.intp)
        self.P = sp.triu(P.tocsc(), format="csc")
        self.q_const = np.zeros(L.nz)
        self.q_const[L.ss0:L.nz] = m.slack_l1
        self._w_head = d[L.state(np.arange(n + 1), ITH)]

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
        if cfg.mpc.speed_modulation:
            lo[L.input(k, IACC)], hi[L.input(k, IACC)] = -self.decel, veh.max_accel
        else:
            lo[L.input(k, IACC)], hi[L.input(k, IACC)] = 0.0, 0.0
        lo[L.ss0:L.nz] = 0.0
        self.box_l, self.box_u = lo, hi

    # -- per scan ------------------------------------------------------------
    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States (N+1, 5) of the inputs U (N, 2) from x0 (the model's RK4 steps, one CasADi call)."""
        return self._roll(np.concatenate((x0, U.ravel())))[:NX * (self.n + 1)].reshape(self.n + 1, NX)

    def linearise(self, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Rollout of inputs U (N, 2) from x0 and the Jacobians along it -> (S (N+1,5), A_nz, B_nz, c (N,5))."""
        n, lin = self.n, self.lin
        out = self._roll_jac(np.concatenate((x0, U.ravel())))
        i1 = NX * (n + 1)
        i2 = i1 + lin.a_rows.size * n
        i3 = i2 + lin.b_rows.size * n
        S = out[:i1].reshape(n + 1, NX)
        Anz = out[i1:i2].reshape(n, -1).T
        Bnz = out[i2:i3].reshape(n, -1).T
        C = out[i3:].reshape(n, NX)
        return S, Anz, Bnz, C

    def assemble(self, prob: MPCProblem, S: np.ndarray, Anz: np.ndarray, Bnz: np.ndarray, C: np.ndarray):
        """QP values (Ax in CSC order), q, l, u around the reference rollout S."""
        cfg, L, n, sl = self.cfg, self.L, self.n, self._slices
        veh = cfg.vehicle
        v = self._vals
        v[sl["dyn_A"]] = -Anz.ravel()
        v[sl["dyn_B"]] = -Bnz.ravel()
        x, y, th, vel = S[:, IX], S[:, IY], S[:, ITH], S[:, IV]
        ct, st = np.cos(th), np.sin(th)
        wall = prob.wall
        lo = np.empty(L.nc)
        hi = np.empty(L.nc)
        lo[L.r_init:L.r_dyn] = hi[L.r_init:L.r_dyn] = prob.x0
        lo[L.r_dyn:L.r_out] = hi[L.r_dyn:L.r_out] = C.ravel()
        # lateral output at the LiDAR, k = 0..N
        lx, ly = veh.lidar_x, veh.lidar_y
        plx, ply = x + lx * ct - ly * st, y + lx * st + ly * ct
        dpx, dpy = -lx * st - ly * ct, lx * ct - ly * st
        d, gx, gy = wall.distance(plx, ply)
        gth = gx * dpx + gy * dpy
        v[sl["out"]] = np.concatenate((gx, gy, gth, self._minus_ones))
        lo[L.r_out:L.r_side_rear] = hi[L.r_out:L.r_side_rear] = (gx * x + gy * y + gth * th - d
                                                                  + cfg.desired_distance)
        # side clearance, rear axle and bumper, k = 1..N
        xs, ys, ths, cs, ss = x[1:], y[1:], th[1:], ct[1:], st[1:]
        d, gx, gy = wall.distance(xs, ys)
        v[sl["side_rear"]] = np.concatenate((gx, gy, self._ones))
        lo[L.r_side_rear:L.r_side_bump] = self.margin - d + gx * xs + gy * ys
        # ... and the stop point (bumper + stopping distance along the heading): steering towards
        # the wall must keep the safety monitor's front zone free of it (D is linear along the ray,
        # so rear axle + stop point also bound the bumper)
        fo, L_wb = veh.front_overhang, veh.wheelbase
        ds, slope = stopping_distance_vec(cfg.safety.stopping, vel[1:])
        reach = fo + ds
        # along the arc the car is on (as the monitor's front zone): the chord of length reach
        # points at theta + reach kappa / 2, kappa = tan(delta) / L
        dls = S[1:, IDL]
        tdl = np.tan(dls)
        half = 0.5 * reach / L_wb
        chi = ths + half * tdl
        cc, sc = np.cos(chi), np.sin(chi)
        d, gx, gy = wall.distance(xs + reach * cc, ys + reach * sc)
        gchi = reach * (-gx * sc + gy * cc)
        gdl = gchi * half * (1.0 + tdl * tdl)
        gv = slope * (gx * cc + gy * sc) + gchi * 0.5 * slope / L_wb * tdl
        v[sl["side_bump"]] = np.concatenate((gx, gy, gchi, gdl, gv, self._ones))
        lo[L.r_side_bump:L.r_front] = (self.margin + cfg.mpc.stop_buffer - d + gx * xs + gy * ys + gchi * ths + gdl * dls
                                       + gv * vel[1:])
        hi[L.r_side_rear:L.r_front] = np.inf
        # wall ahead: stop point in the free half-plane, k = 1..N
        lo[L.r_front:L.r_box] = -np.inf
        front = prob.front
        if front is not None:
            nx, ny = front.normal_x, front.normal_y
            nh = nx * cs + ny * ss
            ndh = -nx * ss + ny * cs
            fth = reach * ndh
            fv = slope * nh
            v[sl["front"]] = np.concatenate((np.full(n, nx), np.full(n, ny), fth, fv, self._minus_ones[:n]))
            hi[L.r_front:L.r_box] = (front.offset - self.margin - reach * nh + fth * ths + fv * vel[1:])
        else:
            hi[L.r_front:L.r_box] = np.inf
        lo[L.r_box:] = self.box_l
        hi[L.r_box:] = self.box_u
        if prob.v_min > 0.0:
            floor = np.minimum(prob.v_min, prob.x0[IV] + cfg.vehicle.max_accel * self.times[1:])
            iv = self._r_vbox
            lo[iv] = np.maximum(lo[iv], np.minimum(floor, hi[iv]))
        # linear cost: heading and speed references, terminal offset
        q = self.q_const.copy()
        href = wall.heading_reference(plx, ply, th)
        q[self._i_th] -= 2.0 * self._w_head * href
        if cfg.mpc.speed_modulation:
            q[self._i_v] -= 2.0 * self.w_speed * prob.v_ref
        q[self._terminal_idx] -= 2.0 * self.PT @ np.array([0.0, href[-1], 0.0])
        self._const = float(self._w_head @ (href * href) + self.PT[1, 1] * href[-1] ** 2)
        return v[self._perm], q, lo, hi

    def warm_primal(self, S: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Primal warm start from the reference rollout (lateral outputs and slacks left at 0)."""
        z = np.zeros(self.L.nz)
        z[self.L.s0:self.L.u0] = S.ravel()
        z[self.L.u0:self.L.e0] = U.ravel()
        return z

    def solve(self, prob: MPCProblem, U_ref: np.ndarray, y_warm: np.ndarray | None,
              warm: bool = True) -> tuple[QPResult, MPCPlan | None]:
        """One real-time iteration: rollout + linearise + QP."""
        S, Anz, Bnz, C = self.linearise(prob.x0, U_ref)
        Ax, q, lo, hi = self.assemble(prob, S, Anz, Bnz, C)
        xw = self.warm_primal(S, U_ref) if warm else None
        res = self.backend.solve(q, Ax, lo, hi, xw, y_warm if warm else None)
        if not res.ok or res.x is None:
            return res, None
        z = res.x
        states = self.L.states_of(z).copy()
        inputs = self.L.inputs_of(z).copy()
        slack = float(max(0.0, np.max(self.L.slacks_of(z))))
        obj = res.objective + self._const if math.isfinite(res.objective) else math.nan
        return res, MPCPlan(self.times, states, inputs, slack, res.iterations, res.solve_time, obj)


# --------------------------------------------------------------------------- the law
@dataclass
class _Memory:
    """What the law remembers between scans (rear-axle frame of the last scan)."""

    plan: MPCPlan | None = None  # warm start / fallback plan
    y: np.ndarray | None = None  # dual warm start
    stamp: float = math.nan
    steering: float = 0.0  # last commanded steering [rad]
    speed: float = 0.0  # last commanded speed [m/s]
    wall: WallGeometry | None = None
    wall_age: float = 0.0  # time since the remembered wall was last seen [s]
    failures: int = 0
    fallback_plan: MPCPlan | None = None
    fallback_age: float = 0.0
    tip_wall: WallGeometry | None = None  # the remembered wall with its farthest seen point as an end
    stalled: float = 0.0  # how long the car has stood still although a speed > 0 was commanded [s]
    turn_out: float = math.nan  # heading turned so far in a turn out of a corner [rad] (nan: none)
    turn_dir: int = 0  # its direction: +1 left, -1 right
    waited: float = 0.0  # how long the car has stood behind an obstacle in its lane [s]


class MPCLaw:
    """The MPC steering/speed law for WallFollower (`command(percept) -> DriveCommand`).

    Args:
        cfg: the follower configuration (cfg.mpc holds the MPC settings).
        backend: the QP solver (default OSQPBackend); tests inject failing ones.
    """

    def __init__(self, cfg: FollowerConfig, backend: QPBackend | None = None) -> None:
        if not isinstance(cfg, FollowerConfig):
            raise ValueError("MPCLaw needs a FollowerConfig")
        self.cfg = cfg
        self.mcfg: MPCConfig = cfg.mpc
        self.qp = self._make_qp(backend)
        self.n = self.qp.n
        self._fail_next = 0
        self.mem = _Memory()
        self.last_plan: MPCPlan | None = None
        self.last_result: QPResult | None = None

    def _make_qp(self, backend: QPBackend | None):
        return QPMPC(self.cfg, backend)

    # -- public --------------------------------------------------------------
    def reset(self) -> None:
        """Forget warm starts, remembered walls and fallback counters."""
        self.mem = _Memory()
        self.last_plan = None
        self.last_result = None

    def fail_next(self, count: int = 1) -> None:
        """Test seam: treat the next `count` solves as failed."""
        self._fail_next = int(count)

    def solve(self, prob: MPCProblem, U_ref: np.ndarray | None = None) -> MPCPlan | None:
        """Solve one instance (warm-started from the stored plan unless U_ref is given); None on failure.

        Called repeatedly on the same instance this iterates the SQP (real-time iteration) to convergence.
        """
        if U_ref is None:
            U_ref = self.last_plan.inputs if self.last_plan is not None else np.zeros((self.n, NU))
        plan = self._solve_checked(prob, U_ref, self.mem.y if self.last_plan is not None else None)
        if plan is not None:
            self.last_plan = plan
        return plan

    def command(self, p: Percept) -> DriveCommand:
        """Answer one percept (never None, never raises on content)."""
        cfg, mem, m = self.cfg, self.mem, self.mcfg
        elapsed = self._elapsed(p.stamp)
        pose = self._moved_pose(elapsed)
        obstacle = self._front_obstacle(p)
        # waiting behind an obstacle: after MPCConfig.obstacle_wait it counts as a wall (turn out)
        mem.waited = mem.waited + elapsed if obstacle is not None and p.speed < 0.05 else 0.0
        if mem.waited > m.obstacle_wait:
            obstacle = None
        geom = self._geometry(p, pose, elapsed, obstacle is not None)
        error = p.wall.distance - cfg.desired_distance if p.wall.valid else math.nan
        if geom is None:
            delta, v = seek_command(cfg)
            self._forget_plan()
            return self._emit(DriveCommand(delta, v, "no_wall", p.stamp, math.nan, p.wall, p.front))
        v_meas = min(max(p.speed, 0.0), cfg.velocity)
        x0 = self._initial_state(v_meas)
        front = (FrontConstraint.from_laser(p.front, cfg.vehicle.lidar_x, cfg.vehicle.lidar_y)
                 if p.front.valid else None)
        corner = front is not None and obstacle is None  # a wall ahead (not a person in the lane)
        if obstacle is not None:
            front = obstacle
        v_min = self._corner_speed_floor(x0, front) if corner else 0.0
        prob = MPCProblem(x0, geom, front, cfg.velocity, v_min)
        crawl = min(cfg.velocity, m.corner_min_speed) if m.speed_modulation else cfg.velocity
        if (self._stuck(p, v_meas, elapsed, pose, corner and v_min == 0.0, obstacle is not None)
                and crawl > 0.0):
            # stuck in a corner: (nearly) stopped with something close ahead that is not a person in the lane
            return self._emit(self._turn_out(p, prob, crawl, error))
        U_ref = self._shifted_inputs(elapsed)
        y_warm = mem.y if U_ref is not None else None
        if U_ref is None:
            U_ref = self._cold_guess(x0, cfg.velocity)
        plan = self._solve_checked(prob, U_ref, y_warm)
        if corner and not geom.has_end and self._needs_turn_candidate(plan, prob):
            # (at an outside corner the turn is towards the followed wall, around its end: the
            # circle piece of D already linearises it; a turn away cannot help)
            y_keep = mem.y
            alt = self._solve_checked(prob, self._turn_guess(x0, cfg.velocity), None)
            if alt is not None and (plan is None or not alt.objective >= plan.objective):
                plan = alt
            elif plan is not None:
                mem.y = y_keep
        if plan is not None:
            mem.failures = 0
            self.last_plan = mem.plan = mem.fallback_plan = plan
            mem.fallback_age = 0.0
            delta = float(plan.states[1, IDL])
            speed = float(plan.states[1, IV]) if m.speed_modulation else cfg.velocity
            return self._emit(DriveCommand(delta, speed, "mpc", p.stamp, error, p.wall, p.front,
                                           plan.solve_time, plan.iterations, plan.slack,
                                           plan.states[:, :2].copy()))
        return self._emit(self._fallback(p, error, elapsed))

    # -- internals -------------------------------------------------------------
    def _front_obstacle(self, p: Percept) -> FrontConstraint | None:
        """A narrow object in the lane ahead (face narrower than MPCConfig.obstacle_max_width, not a
        corner's wall) as a stop line across the heading at its nearest point (rear-axle frame), else None.

        Its fitted line is short and often oblique (the person's corner and a bit of the wall
        behind): as a half-plane it would push the plan sideways; the car should wait behind it."""
        if not p.front.valid:
            return None
        cfg = self.cfg
        veh = cfg.vehicle
        tol = max(2.0 * cfg.perception.inlier_threshold, 0.08)
        width, x_near, y_lo, y_hi = front_face(p.scan, p.front, tol)
        if width >= self.mcfg.obstacle_max_width or not math.isfinite(x_near):
            return None
        # in the lane: the face overlaps the band the bumper sweeps driving on (plus 0.1 m); a short
        # piece of wall beside the lane is a corner's wall, not something to wait for
        lane = 0.5 * veh.width + cfg.safety.lateral_margin + 0.1
        if y_lo + veh.lidar_y > lane or y_hi + veh.lidar_y < -lane:
            return None
        return FrontConstraint(1.0, 0.0, x_near + veh.lidar_x)

    def _stuck(self, p: Percept, v_meas: float, elapsed: float, pose: tuple[float, float, float],
               blocked: bool, obstacle: bool) -> bool:
        """Is the car stuck in a corner (and so turning out of it)? Sets mem.turn_dir (+1 left, -1 right).

        Stuck: (a) slower than MPCConfig.blocked_speed with something ahead inside the front-turn
        trigger distance (at least the crawl speed's), or stopped, and the corner turn blocked
        (`blocked`: a wall ahead, speed floor 0): turn away from the followed wall; or (b) stood still for
        MPCConfig.stall_time although commanded to move (a safety stop holds it; the plan would keep
        asking to creep on along an arc that is not free, and a stopped kinematic car cannot turn):
        turn at full lock to the side whose arc (the safety monitor's swept front zone) is the
        freest, away from the followed wall on a tie. A narrow obstacle in the lane (a person) is
        waited for, not turned away from. Once started, the turn out goes on until the car has
        turned by turn_candidate_heading and the front is free, for at most pi.
        """
        cfg, mem, m = self.cfg, self.mem, self.mcfg
        veh = cfg.vehicle
        moving = v_meas >= 0.05
        mem.stalled = 0.0 if moving or mem.speed < 0.05 else mem.stalled + elapsed
        crawl = min(cfg.velocity, m.corner_min_speed)
        near = front_turn_triggered(p.scan, max(p.speed, crawl), cfg)
        away = -cfg.side

        def freest() -> int:
            x, y = p.scan.rear_axle_points(veh.lidar_x, veh.lidar_y)
            zone_w = 0.5 * veh.width + cfg.safety.lateral_margin
            kappa = math.tan(veh.max_steering_angle) / veh.wheelbase
            free = {d: front_clearance(x, y, d * kappa, veh.front_overhang, zone_w) for d in (away, -away)}
            return away if free[away] >= free[-away] - 0.05 else -away

        if math.isfinite(mem.turn_out):
            mem.turn_out += mem.turn_dir * pose[2]
            if (mem.turn_out < m.turn_candidate_heading or near) and mem.turn_out < math.pi:
                if mem.stalled >= m.stall_time:  # held again on this arc: the freest one
                    mem.turn_dir, mem.stalled = freest(), 0.0
                return True
            mem.turn_out = math.nan
            return False
        if v_meas >= m.blocked_speed or obstacle:
            return False
        if blocked and (near or v_meas < 0.05):
            mem.turn_out, mem.turn_dir = 0.0, away
            return True
        if mem.stalled >= m.stall_time:
            mem.turn_out, mem.turn_dir, mem.stalled = 0.0, freest(), 0.0
            return True
        return False

    def _turn_out(self, p: Percept, prob: MPCProblem, crawl: float, error: float) -> DriveCommand:
        """Stuck in a corner at low speed: a full-lock turn away from the followed wall at the crawl
        speed. The turn-candidate QP (speed floor = crawl, linearised around the turn) if its plan
        turns away, else the front-turn law. Either way the commanded arc leads out of the corner
        (the safety stop releases along it); a stopped kinematic car cannot turn on the spot."""
        cfg, mem, m = self.cfg, self.mem, self.mcfg
        away = mem.turn_dir if mem.turn_dir != 0 else -cfg.side
        x0 = prob.x0
        prob = replace(prob, v_min=crawl)
        plan = self._solve_checked(prob, self._turn_guess(x0, crawl), None) if away == -cfg.side else None
        if (plan is not None and away * (plan.states[-1, ITH] - plan.states[0, ITH]) >= m.turn_candidate_heading
                and away * plan.states[1, IDL] >= away * x0[IDL] - 1e-6 and plan.states[1, IV] > 0.0):
            mem.failures = 0
            self.last_plan = mem.plan = mem.fallback_plan = plan
            mem.fallback_age = 0.0
            return DriveCommand(float(plan.states[1, IDL]), max(float(plan.states[1, IV]), min(crawl, 0.1)), "mpc",
                                p.stamp, error, p.wall, p.front, plan.solve_time, plan.iterations, plan.slack,
                                plan.states[:, :2].copy())
        self._forget_plan()
        res = self.last_result
        return DriveCommand(away * cfg.vehicle.max_steering_angle, crawl, "front_turn", p.stamp, error, p.wall, p.front,
                            res.solve_time if res is not None else 0.0, res.iterations if res is not None else 0)

    def _needs_turn_candidate(self, plan: MPCPlan | None, prob: MPCProblem) -> bool:
        """Does the plan answer a wall ahead by slowing down instead of turning?

        Linearised around a straight rollout, turning has no first-order effect on the
        distance to a wall straight ahead (d cos(theta)/d theta = 0), so the QP can only
        slow down; a stopped car cannot turn. When the plan barely turns away from the
        followed wall but slows down or violates a soft constraint, a second QP is solved
        around a full-lock turn (see _turn_guess) and the cheaper plan wins.
        """
        if plan is None:
            return True
        if abs(plan.states[-1, ITH] - plan.states[0, ITH]) > self.mcfg.turn_candidate_heading:
            return False
        slow = float(np.min(plan.states[1:, IV])) < 0.9 * prob.v_ref
        return slow or plan.slack > 1e-3

    def _corner_speed_floor(self, x0: np.ndarray, front: FrontConstraint) -> float:
        """Speed floor while a wall is ahead: min(velocity, MPCConfig.corner_min_speed) when a
        full-lock turn away from the followed wall, started now at that speed, keeps the stop
        point (bumper + stopping distance along the heading) in the free half-plane (within
        MPCConfig.corner_block_tolerance); 0 when the front is really blocked (the plan may stop).

        Without the floor, slowing down is the cheapest answer inside the horizon (the turn's
        lateral cost lies beyond it) and the car creeps to a stop in front of the wall.
        """
        cfg, m = self.cfg, self.mcfg
        if not m.speed_modulation:
            return 0.0
        v = min(cfg.velocity, m.corner_min_speed)
        if v <= 0.0:
            return 0.0
        veh = cfg.vehicle
        v = max(v, min(float(x0[IV]), cfg.velocity)) if x0[IV] < v else v
        reach = veh.front_overhang + cfg.safety.stopping.distance(v)
        lim = front.offset - (0.5 * veh.width + cfg.safety.side_distance) + m.corner_block_tolerance
        # the full-lock turn at constant speed v (one CasADi rollout, no loop over the horizon)
        s0 = np.array([x0[IX], x0[IY], x0[ITH], x0[IDL], v])
        U = np.zeros((self.n, NU))
        U[:, IRATE] = self._steer_ramp(float(x0[IDL]), -cfg.side * veh.max_steering_angle)
        S = self._rollout(s0, U)[:-1]
        x, y, th = S[:, IX], S[:, IY], S[:, ITH]
        cross = front.normal_x * (x + reach * np.cos(th)) + front.normal_y * (y + reach * np.sin(th)) > lim
        parallel = -cfg.side * th - abs(math.atan2(front.normal_y, front.normal_x)) > 0.5 * math.pi
        last = int(np.argmax(parallel)) if parallel.any() else self.n - 1  # turned parallel to the wall ahead
        return 0.0 if cross[:last + 1].any() else v

    def _rollout(self, s0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States (N+1, 5) of inputs U from s0: the QP's CasADi rollout, else (a reference solver
        without one) exact arcs."""
        roll = getattr(self.qp, "rollout", None)
        if roll is not None:
            return roll(s0, U)
        S = np.empty((self.n + 1, NX))
        S[0] = s0
        wb = self.cfg.vehicle.wheelbase
        for k, dt in enumerate(self.qp.dt):
            d, v = S[k, IDL] + U[k, IRATE] * dt, S[k, IV] + U[k, IACC] * dt
            S[k + 1, :3] = arc_step(S[k, :3], v, d, float(dt), wb)
            S[k + 1, IDL], S[k + 1, IV] = d, v
        return S

    def _steer_ramp(self, delta0: float, target: float) -> np.ndarray:
        """Steering rates (N,) that move the steering from delta0 to target at the rate limit, then hold."""
        veh, t = self.cfg.vehicle, self.qp.times
        d = delta0 + np.clip(target - delta0, -veh.max_steering_rate * t, veh.max_steering_rate * t)
        return np.diff(d) / self.qp.dt

    def _speed_ramp(self, v0: float, v_ref: float) -> np.ndarray:
        """Accelerations (N,) that move the speed from v0 to v_ref at the limits, then hold."""
        if not self.mcfg.speed_modulation:
            return np.zeros(self.n)
        veh, t = self.cfg.vehicle, self.qp.times
        v = v0 + np.clip(v_ref - v0, -min(self.mcfg.max_decel, veh.max_decel) * t, veh.max_accel * t)
        return np.diff(v) / self.qp.dt

    def _cold_guess(self, x0: np.ndarray, v_ref: float) -> np.ndarray:
        """Cold-start inputs: steering held, speed towards v_ref at the limits (a rollout at
        standstill linearises to a model in which steering does nothing)."""
        U = np.zeros((self.n, NU))
        U[:, IACC] = self._speed_ramp(float(x0[IV]), v_ref)
        return U

    def _turn_guess(self, x0: np.ndarray, v_ref: float) -> np.ndarray:
        """Inputs of a turn away from the followed wall: steering to full lock at the rate limit,
        speed towards v_ref at the acceleration limits (the QP's linearisation point)."""
        U = np.zeros((self.n, NU))
        U[:, IRATE] = self._steer_ramp(float(x0[IDL]), -self.cfg.side * self.cfg.vehicle.max_steering_angle)
        U[:, IACC] = self._speed_ramp(float(x0[IV]), v_ref)
        return U

    def _solve_checked(self, prob: MPCProblem, U_ref: np.ndarray, y_warm: np.ndarray | None) -> MPCPlan | None:
        t0 = time.perf_counter()
        if self._fail_next > 0:
            self._fail_next -= 1
            self.last_result = QPResult(False, "injected failure")
            return None
        try:
            res, plan = self.qp.solve(prob, U_ref, y_warm)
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

    def _moved_pose(self, elapsed: float) -> tuple[float, float, float]:
        """Pose of the car now in the last scan's frame (from the plan, else the last command)."""
        if elapsed <= 0.0:
            return 0.0, 0.0, 0.0
        plan = self.mem.plan
        d = self.mcfg.delay
        if plan is not None and elapsed >= d:
            s = plan.state_at(elapsed - d)
            return float(s[IX]), float(s[IY]), float(s[ITH])
        s = arc_step(np.zeros(3), self.mem.speed, self.mem.steering, elapsed, self.cfg.vehicle.wheelbase)
        return float(s[0]), float(s[1]), float(s[2])

    def _geometry(self, p: Percept, pose: tuple[float, float, float], elapsed: float,
                  obstacle: bool = False) -> WallGeometry | None:
        cfg, mem, m = self.cfg, self.mem, self.mcfg
        veh = cfg.vehicle
        if p.wall.valid:
            tol = max(3.0 * cfg.perception.inlier_threshold, 0.1)
            end = find_wall_end(p.scan, p.wall, tol, m.end_jump, m.end_min_extent)
            # an obstacle ahead is not the followed wall's continuation (no inside-corner piece)
            geom = WallGeometry.from_laser(p.wall, veh.lidar_x, veh.lidar_y, end, None if obstacle else p.front)
            if end is None and mem.wall is not None and mem.wall.has_end:
                # past the corner the end is no longer an occlusion edge (the next wall is seen
                # continuing from it): keep the remembered end while it is the same wall's
                old = mem.wall.moved(*pose)
                if _same_wall_end(old, geom, p, (veh.lidar_x, veh.lidar_y), tol, m.end_min_extent):
                    geom = replace(geom, end_x=old.end_x, end_y=old.end_y)
            if geom.has_end and geom.has_turn:
                # the followed wall ends before the wall ahead: that wall is not its continuation
                # (an outside corner; the wall ahead stays a safety constraint)
                geom = replace(geom, turn_normal_x=math.nan, turn_normal_y=math.nan, turn_offset=math.nan)
            mem.tip_wall = None
            if not geom.has_end:
                tip = wall_tip(p.scan, p.wall, tol)
                if tip is not None:
                    mem.tip_wall = replace(geom, end_x=tip[0] + veh.lidar_x, end_y=tip[1] + veh.lidar_y,
                                           turn_normal_x=math.nan, turn_normal_y=math.nan, turn_offset=math.nan)
            mem.wall, mem.wall_age = geom, 0.0
            return geom
        if mem.wall is None:
            return None
        if not mem.wall.has_end and mem.tip_wall is not None:
            # the wall was lost without a detected end: it ended where it was last seen (an outside corner)
            mem.wall = mem.tip_wall
        mem.tip_wall = None
        mem.wall = mem.wall.moved(*pose)
        mem.wall_age += elapsed
        limit = m.lost_wall_time if mem.wall.has_end else min(m.lost_wall_time, 0.5)
        if mem.wall_age > limit:
            mem.wall = None
            return None
        return mem.wall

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

    def _fallback(self, p: Percept, error: float, elapsed: float) -> DriveCommand:
        """MPC failed: reset the warm start, then shifted plan -> PD -> stop."""
        cfg, mem, m = self.cfg, self.mem, self.mcfg
        mem.failures += 1
        self._forget_plan()
        res = self.last_result
        st = res.solve_time if res is not None else 0.0
        it = res.iterations if res is not None else 0
        fb = mem.fallback_plan
        if fb is not None:
            mem.fallback_age += elapsed
        if mem.failures <= m.max_shifted_steps and fb is not None and mem.fallback_age < fb.times[-1]:
            s_now = fb.state_at(mem.fallback_age)
            s_next = fb.state_at(mem.fallback_age + float(self.qp.dt[0]))
            path = fb.states[:, :2] - s_now[:2]
            c, s = math.cos(s_now[ITH]), math.sin(s_now[ITH])
            path = np.column_stack((c * path[:, 0] + s * path[:, 1], -s * path[:, 0] + c * path[:, 1]))
            speed = float(s_next[IV]) if m.speed_modulation else cfg.velocity
            return DriveCommand(float(s_next[IDL]), speed, "mpc_shifted", p.stamp, error, p.wall, p.front,
                                st, it, fb.slack, path)
        mem.fallback_plan = None
        if mem.failures <= m.max_shifted_steps + m.max_pd_steps:
            delta, v, _ = seed_law(p.scan, p.wall, p.speed, cfg, steering_now=self.mem.steering)
            return DriveCommand(delta, v, "pd_fallback", p.stamp, error, p.wall, p.front, st, it)
        return DriveCommand(clip_steering(mem.steering, cfg.vehicle.max_steering_angle), 0.0, "stop", p.stamp,
                            error, p.wall, p.front, st, it)

    def _emit(self, cmd: DriveCommand) -> DriveCommand:
        """The command within the limits (what the car is told), remembered for the next scan."""
        delta, speed = bounded(cmd.steering_angle, cmd.speed, self.cfg)
        if delta != cmd.steering_angle or speed != cmd.speed:
            cmd = replace(cmd, steering_angle=delta, speed=speed)
        self.mem.steering, self.mem.speed = delta, speed
        if math.isfinite(cmd.stamp):
            self.mem.stamp = cmd.stamp
        return cmd
