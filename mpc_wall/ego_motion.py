"""The car's speed without odometry: the drive model's prediction, corrected by the motion between two scans.

Without odometry the follower knows its speed only from its commands (models.drive). That is exact while the
drive does what it is told, and wrong by the whole speed when the car was already moving when the follower
started (a node restarted on a rolling car, a car handed over by teleop), was pushed, or slips. The scans tell
the motion: a wall the car drives past moves the other way in the car's frame.

Frames: each scan's rear-axle frame (x forward, y left) [m]; the LiDAR at (lx, ly) in it. The motion
m = (tx, ty, phi) [m, m, rad] is the current frame's pose in the previous one:  p_prev = R(phi) q + t.

1. Matching (point-to-line ICP with projective association, as in Censi's PL-ICP): each current return q_j, moved
   into the previous frame by the motion guess, has a bearing from the previous LiDAR; the two previous returns
   either side of that bearing, on adjacent beams (at most MATCH_BEAMS increments apart) and within MATCH_GAP of
   each other, span a segment with unit normal n_j through p_j. Residual  r_j = n_j . (R q_j + t - p_j)  [m],
   Jacobian  J_j = [n_x, n_y, n_j . (R' q_j)]  (R' = dR/dphi). Gauss-Newton on
       sum_j w_j r_j^2 / sigma^2 + (m - m0)^T L0 (m - m0),
   m0 the drive model's arc (the prior's guess), L0 a weak prior on ty and phi (the arc of the wheels) and
   none worth the name on tx (PRIOR_TX: numerical only). Residuals beyond GATES[i] [m] at iteration i are left
   out (a moving person, a return that has no counterpart); w_j are Huber weights at HUBER [m].
2. The forward displacement's variance  var_tx = ((H + L0)^-1)_00 [m^2], H = sum w J^T J / sigma^2 (sigma: the
   fit's RMS residual, at least SIGMA_MIN), and at least (max(TX_STD_MIN, TX_STD_PER_RAD |increment|))^2 (the
   residuals are not independent: constants' comments): a straight corridor, whose walls all run along x, leaves tx
   unobserved (var_tx large), and then the scans correct nothing. A match with fewer than MIN_MATCHES residuals
   kept is none.
3. Scalar Kalman filter on the signed speed v [m/s], variance P [m^2/s^2]:
       predict  v- = the drive model over dt from v (models.drive.DriveQueue), P- = P + Q dt, Q = PROCESS_NOISE
       measure  z = tx / dt + (v- - s- / dt)   [m/s]: the mean speed over the span, moved to its end by the
                model's own end-minus-mean (s- = the model's distance over dt); R = var_tx / dt^2
       robust   an innovation nu = z - v- beyond HUBER_SIGMAS sqrt(P- + R) counts with the Huber weight
                w = HUBER_SIGMAS sqrt(P- + R) / |nu| (R / w): one match that slid along a repeated structure
                moves the speed little, while a model that is wrong for good (a car stuck against something, its
                wheels turning) is pulled back scan by scan, as a hard gate would never let it be
       update   K = P- / (P- + R / w),  v = v- + K nu,  P = (1 - K) P-.
   The filter starts at rest (v = 0) but unsure of it (P = START_STD^2): the first scans of a car that is
   already moving set it right. |v| <= max_speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.models.lidar import Scan
from mpc_wall.models.params import VehicleParams

#: [m] the largest distance between the two previous returns that make a segment
MATCH_GAP = 0.25
#: [-] the largest number of beam increments between them (1: adjacent beams; 2: one dropout between)
MATCH_BEAMS = 2.5
#: [m] the residual gates of the Gauss-Newton iterations, one per iteration (the last ones repeat until a step
#: moves the motion by less than STEP_TOL)
GATES = (0.30, 0.20, 0.15, 0.10, 0.08, 0.06, 0.05, 0.05, 0.05, 0.05)
#: [m] (and [rad]) the step below which the iterations stop once the gates have narrowed to their last
STEP_TOL = 1e-4
#: [m] the smallest standard deviation of tx, and [m/rad] its part that grows with the beams' spacing: the residuals
#: are not independent (the previous scan's noise is in every segment, and a segment between sparse beams cuts a
#: curved wall's chord), so their count overstates what they tell. Measured on recorded suite scans (a Hokuyo's
#: 0.25 deg beams: 1-3 mm at the median and p90; a 100-beam LiDAR's 2.7 deg: 10-45 mm, from a guess 0.01 m off)
TX_STD_MIN = 0.003
TX_STD_PER_RAD = 0.7
#: [m] the Huber weights' scale
HUBER = 0.02
#: [m] the smallest residual RMS the information is scaled with (the LiDAR's noise and its beams' spacing)
SIGMA_MIN = 0.01
#: [-] the fewest residuals a match needs
MIN_MATCHES = 20
#: [1/m^2, 1/m^2, 1/rad^2] the prior's information on (tx, ty, phi): tx none worth the name, ty and phi the arc
#: of the wheels to within 5 cm and 0.1 rad per scan
PRIOR_INFO = (1e-2, 1.0 / 0.05**2, 1.0 / 0.1**2)
#: [m^2/s^3] the speed's process noise: what the drive does beyond its model (a speed-controlled drive wanders off
#: the model's speed by about 0.14 m/s in a second: load, slope, battery, wheel slip)
PROCESS_NOISE = 0.02
#: [m/s] the start's standard deviation (a car may be moving when the follower starts)
START_STD = 4.0
#: [-] the innovations beyond this many standard deviations count with a Huber weight
HUBER_SIGMAS = 3.0
#: [s] the shortest span between two scans whose motion is used (stamps closer than that tell no speed)
MIN_DT = 1e-3


@dataclass(frozen=True)
class ScanMotion:
    """The motion between two scans (module docstring, steps 1-2).

    Attributes:
        tx, ty: the current rear axle's position in the previous rear-axle frame [m]. phi: its heading there [rad].
        var_tx: the variance of tx [m^2] (inf: not observed).
        matches: residuals kept at the last iteration [-].
    """

    tx: float
    ty: float
    phi: float
    var_tx: float
    matches: int

    @property
    def valid(self) -> bool:
        return self.matches >= MIN_MATCHES and math.isfinite(self.var_tx)


NO_MOTION = ScanMotion(0.0, 0.0, 0.0, math.inf, 0)


@dataclass(frozen=True)
class ScanPoints:
    """One scan's returns for matching: rear-axle frame points [m] (ascending beam angle), their laser-frame
    bearings [rad], the beam increment [rad] and the LiDAR's position in the rear-axle frame [m]."""

    x: np.ndarray
    y: np.ndarray
    angles: np.ndarray
    increment: float
    lidar_x: float
    lidar_y: float

    @staticmethod
    def of(scan: Scan, increment: float, vehicle: VehicleParams) -> ScanPoints:
        x, y = scan.rear_axle_points(vehicle.lidar_x, vehicle.lidar_y)
        return ScanPoints(x, y, scan.angles, abs(float(increment)), vehicle.lidar_x, vehicle.lidar_y)


def _segments(prev: ScanPoints) -> tuple[np.ndarray, ...]:
    """The previous scan's segments between neighbouring returns (i, i+1): a point on each (ax, ay) [m], its unit
    normal (nx, ny) and whether it is usable (adjacent beams, within MATCH_GAP). Where the pairs either side are
    usable too, the line is that of the four returns i-1 .. i+2 (their centroid, the direction from i-1 to i+2):
    three times the baseline, a third of the noise in the normal."""
    x, y = prev.x, prev.y
    dx, dy = np.diff(x), np.diff(y)
    length = np.hypot(dx, dy)
    usable = (np.diff(prev.angles) <= MATCH_BEAMS * prev.increment) & (length <= MATCH_GAP) & (length > 1e-9)
    ax, ay, ux, uy = x[:-1].copy(), y[:-1].copy(), dx.copy(), dy.copy()
    if usable.shape[0] >= 3:
        wide = np.zeros_like(usable)
        wide[1:-1] = usable[:-2] & usable[1:-1] & usable[2:]
        j = np.flatnonzero(wide)
        ax[j] = 0.25 * (x[j - 1] + x[j] + x[j + 1] + x[j + 2])
        ay[j] = 0.25 * (y[j - 1] + y[j] + y[j + 1] + y[j + 2])
        ux[j], uy[j] = x[j + 2] - x[j - 1], y[j + 2] - y[j - 1]
    norm = np.hypot(ux, uy)
    usable &= norm > 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        nx, ny = -uy / norm, ux / norm
    return ax, ay, nx, ny, usable


def match_scans(prev: ScanPoints, cur: ScanPoints, guess: tuple[float, float, float]) -> ScanMotion:
    """The motion (tx, ty, phi) from `prev` to `cur` by point-to-line ICP from `guess` (module docstring)."""
    n_prev = prev.x.shape[0]
    if n_prev < 2 or cur.x.shape[0] < MIN_MATCHES or not prev.increment > 0.0:
        return NO_MOTION
    m0 = np.asarray(guess, dtype=float)
    if not np.all(np.isfinite(m0)):
        return NO_MOTION
    ax, ay, nx, ny, usable = _segments(prev)
    prior = np.diag(PRIOR_INFO)
    m = m0.copy()
    qx, qy = cur.x, cur.y
    sigma2 = SIGMA_MIN**2
    h = np.zeros((3, 3))
    kept = 0
    for it, gate in enumerate(GATES):
        c, s = math.cos(m[2]), math.sin(m[2])
        px = c * qx - s * qy + m[0]
        py = s * qx + c * qy + m[1]
        bearing = np.arctan2(py - prev.lidar_y, px - prev.lidar_x)
        i = np.searchsorted(prev.angles, bearing)  # segment i-1 lies between returns i-1 and i
        inside = (i >= 1) & (i <= n_prev - 1)
        seg = np.where(inside, i - 1, 0)
        ok = inside & usable[seg]
        nxs, nys = nx[seg], ny[seg]
        r = nxs * (px - ax[seg]) + nys * (py - ay[seg])
        ok &= np.abs(r) <= gate
        kept = int(np.count_nonzero(ok))
        if kept < MIN_MATCHES:
            return NO_MOTION
        r, nxs, nys = r[ok], nxs[ok], nys[ok]
        jphi = nxs * -(py[ok] - m[1]) + nys * (px[ok] - m[0])
        jac = np.stack((nxs, nys, jphi), axis=1)
        w = np.minimum(1.0, HUBER / np.maximum(np.abs(r), 1e-12))
        sigma2 = max(SIGMA_MIN**2, float(np.sum(w * r * r)) / max(kept - 3, 1))
        h = (jac.T * w) @ jac / sigma2
        g = (jac.T * w) @ r / sigma2 + prior @ (m - m0)
        try:
            step = np.linalg.solve(h + prior, -g)
        except np.linalg.LinAlgError:
            return NO_MOTION
        m = m + step
        if not np.all(np.isfinite(m)):
            return NO_MOTION
        if gate <= GATES[-1] and it >= GATES.index(GATES[-1]) and float(np.max(np.abs(step))) < STEP_TOL:
            break
    try:
        cov = np.linalg.inv(h + prior)
    except np.linalg.LinAlgError:
        return NO_MOTION
    var_tx = max(float(cov[0, 0]), max(TX_STD_MIN, TX_STD_PER_RAD * prev.increment)**2)
    if not (math.isfinite(var_tx) and var_tx > 0.0):
        return NO_MOTION
    return ScanMotion(float(m[0]), float(m[1]), float(m[2]), var_tx, kept)


class SpeedFilter:
    """The signed speed [m/s] from the drive model and the scans' motion (module docstring, step 3)."""

    def __init__(self) -> None:
        self.speed = 0.0              # [m/s]
        self.variance = START_STD**2  # [m^2/s^2]
        self.corrected = False        # whether the last step took a scan's motion

    def reset(self) -> None:
        self.speed, self.variance, self.corrected = 0.0, START_STD**2, False

    def measured(self, speed: float) -> None:
        """A measured speed [m/s] (odometry): the filter holds it, sure of it, until the measurements stop."""
        self.speed, self.variance, self.corrected = float(speed), 0.0, False

    def copy_from(self, other: SpeedFilter) -> None:
        self.speed, self.variance, self.corrected = other.speed, other.variance, other.corrected

    def step(self, v_model: float, s_model: float, dt: float, motion: ScanMotion, veh: VehicleParams) -> float:
        """One scan: v_model [m/s] and s_model [m] the drive model's speed at the scan and distance over the
        dt [s] since the last one (from this filter's speed), motion the scans' (NO_MOTION: none). Returns the
        speed [m/s]."""
        p = self.variance + PROCESS_NOISE * max(dt, 0.0)
        v = v_model
        self.corrected = False
        if motion.valid and dt >= MIN_DT:
            z = motion.tx / dt + (v_model - s_model / dt)
            r = motion.var_tx / (dt * dt)
            nu = z - v
            w = min(1.0, HUBER_SIGMAS * math.sqrt(p + r) / abs(nu)) if nu != 0.0 else 1.0
            k = p / (p + r / w)
            v = v + k * nu
            p = (1.0 - k) * p
            self.corrected = True
        self.speed = min(veh.max_speed, max(-veh.max_speed, v))
        self.variance = min(p, START_STD**2)
        return self.speed
