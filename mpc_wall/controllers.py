"""The seed's steering laws: PD on the wall estimate, front turn, wall seeking.

PD (report section 2.3, with the physics corrected):
    e     = distance - desired                       [m]
    e_dot = d(distance)/dt = sign(b) v m / sqrt(1+m^2) [m/s]
    delta = side (kp e + kd e_dot), clipped to +-max_steering_angle  [rad]
A positive delta turns left; side +1 = wall on the left, so a wall that is too
far (e > 0) is steered towards on both sides.

Front turn (report section 2.4): a point within +-half_angle of the heading,
closer than the trigger distance D_ft, commands delta = -side max_steering_angle:
    D_ft    = max(c_v v + c_d d,  D_out + s_steer)                    [m]
    D_out   = hypot(b, R_min + w_z) - lidar_x,  R_min = L / tan(delta_max)
    t_steer = delta_max / max_steering_rate + steering_time_constant  [s]
    s_steer = the distance driven in t_steer from v while the law's speed (the configured
              velocity V) is reached at max_accel a: v t_a + a t_a^2 / 2 + V' (t_steer - t_a),
              V' = max(v, V), t_a = min(t_steer, (V' - v) / a)                 [m]
D_out: the LiDAR range ahead from which a full-lock turn away from a wall across the
heading keeps the safety monitor's swept band (half-width w_z = width/2 +
lateral_margin, bumper b = front_overhang; its outer radius about the turning
centre) off that wall; s_steer: the distance driven while the wheels reach full
lock (v t_steer undercounts it for a car that starts the turn slow, after a stop, and
speeds up meanwhile: under the fault campaign's steering lag the PD then ended nose-in
at the d = 0.25 m corners). The seed's c_v v + c_d d is shorter at low speed and small d (0.725 m at
0.5 m/s and d = 0.25 m against ~1 m): a turn started there runs the band into the
wall, and the car ends nose-in in the corner with no forward arc free.

Seeking: no wall on the followed side -> delta = side atan(L kappa_seek) at a
reduced speed, so the car curves back towards where the wall should be.

Speed (every branch): v_cmd = min(v_law, v_free(delta)),
    v_free(delta) = d^-1(c_f(delta) - release_margin - arc_margin)   [m/s]
c_f(delta): the safety monitor's own front-zone clearance of the scan's points on
the arcs between the wheels' angle (the last command, when given) and delta
(safety.monitor.zone_clearance), d^-1 the inverse stopping distance
(reference.stop_speed), arc_margin = CorridorConfig.arc_margin (the range noise
between this scan and the monitor's). The monitor stops a car when c_f < d(v) and
releases one at rest only for a command with d(v_cmd) + release_margin <= c_f: a
law that commands its configured velocity into a shorter clearance (the wall ahead
after a stop close to it, a full-lock arc along a corner) is held for ever; capped,
it drives on at the speed the clearance allows, as the MPC's speed bound and the
pure pursuit's do.

Free arc, after a wait (the "wait for an obstacle" state): where the law follows a wall
(PD or front turn) and its own steering has no free arc (v_free = 0: a car at rest with
the wheels on an arc into a wall beside or ahead of it stood there for ever, though
another arc was free), the car first waits FREE_ARC_WAIT with the law's steering at
speed 0 (someone crossing in front has passed by then; taking the free arc at once drove
the pure pursuit's fallback round people at speed, into some of them: 6 new collisions on
the generalisation suite). Still blocked, the steering is the nearest of
FREE_ARC_CANDIDATES angles over the steering range whose own arc has v_free > 0, at
speed min(V, FREE_ARC_SPEED, v_free on the arcs from the last command), until the law's
own arc is free again. On the first such scan that is 0 (the band between the law's
steering and the candidate is blocked); the wheels lag the command, and until the safety
monitor's estimate of them has reached the candidate its zone still spans the blocked
arcs: the monitor stops (holds) the car at rest, and releases it there, ~0.3 s later on
the MIT car. The wait is timed on the scans the law sees (ArcWait: a gap or another
law's answer starts it again). The command is thus the law's projected onto the arcs the safety monitor lets the
car drive on. No arc free at all: the law's steering at speed 0 (a forward-only car
cannot leave). Seeking ("no_wall") never takes a free arc: round a blocked seek arc it
drove in circles in the open (7 runs of the suite).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.config import FollowerConfig
from mpc_wall.models.lidar import Scan
from mpc_wall.perception import WallEstimate, sector_slice
from mpc_wall.reference import stop_speed
from mpc_wall.safety.monitor import zone_clearance

#: steering angles tried, evenly over [-max_steering_angle, max_steering_angle], when the law's has no free arc [-]
FREE_ARC_CANDIDATES = 17
#: the law's arc must have been blocked this long before a free arc is taken: someone crossing or stepping out in
#: front of the car has passed by then, a wall has not [s]
FREE_ARC_WAIT = 2.0
#: the speed cap on a free arc: it passes close to what blocked the law's arc (a walking pace) [m/s]
FREE_ARC_SPEED = 0.5
#: a scan more than this after the previous one the wait was told of starts the wait again (a 5 Hz LiDAR's period
#: is 0.2 s; lost scans, another law answering in between, are no evidence that the obstacle stayed) [s]
ARC_WAIT_GAP = 0.5


def clip_steering(delta: float, limit: float) -> float:
    """Clip a steering angle [rad] to +-limit; a non-finite angle becomes 0."""
    if not math.isfinite(delta):
        return 0.0
    return max(-limit, min(limit, delta))


def pd_steering(wall: WallEstimate, speed: float, cfg: FollowerConfig) -> tuple[float, float]:
    """PD steering [rad] and distance error [m] from a valid wall estimate at speed [m/s]."""
    error = wall.distance - cfg.desired_distance
    error_rate = wall.distance_rate(speed)
    delta = cfg.side * (cfg.pd.kp * error + cfg.pd.kd * error_rate)
    return clip_steering(delta, cfg.vehicle.max_steering_angle), error


def bounded(steering: float, speed: float, cfg: FollowerConfig) -> tuple[float, float]:
    """(steering, speed) made finite and within |steering| <= vehicle limit [rad], 0 <= speed <= velocity [m/s]."""
    delta = clip_steering(steering, cfg.vehicle.max_steering_angle)
    v = speed if math.isfinite(speed) else 0.0
    return delta, max(0.0, min(cfg.velocity, v))


def turn_out_distance(cfg: FollowerConfig) -> float:
    """D_out [m]: the LiDAR range ahead from which a full-lock turn keeps the safety monitor's swept band off a
    wall across the heading (module docstring)."""
    veh = cfg.vehicle
    zone_w = 0.5 * veh.width + cfg.safety.lateral_margin
    return math.hypot(veh.front_overhang, veh.min_turning_radius + zone_w) - veh.lidar_x


def front_turn_distance(speed: float, cfg: FollowerConfig) -> float:
    """D_ft [m] at the measured speed [m/s]: the seed's c_v v + c_d d, at least D_out + s_steer (module docstring)."""
    veh = cfg.vehicle
    v = abs(speed) if math.isfinite(speed) else 0.0
    t_steer = veh.max_steering_angle / veh.max_steering_rate + veh.steering_time_constant
    return max(cfg.front_turn.trigger_distance(v, cfg.desired_distance),
               turn_out_distance(cfg) + steer_travel(v, t_steer, cfg))


def steer_travel(speed: float, t_steer: float, cfg: FollowerConfig) -> float:
    """s_steer [m]: the distance driven in t_steer [s] from speed [m/s] while the law's speed command (the
    configured velocity) is reached at the vehicle's max_accel: a car that starts the turn slow (after a stop)
    is at speed before its wheels are at full lock (v t_steer would under-count it)."""
    v_top = max(speed, cfg.velocity)
    a = cfg.vehicle.max_accel
    t_acc = min(t_steer, (v_top - speed) / a) if a > 0.0 else 0.0
    return speed * t_acc + 0.5 * a * t_acc * t_acc + v_top * (t_steer - t_acc)


def front_turn_triggered(scan: Scan, speed: float, cfg: FollowerConfig) -> bool:
    """True when a point in the forward cone is closer than the trigger distance D_ft."""
    ft = cfg.front_turn
    if not ft.enabled:
        return False
    cone = scan.ranges[sector_slice(scan, -ft.half_angle, ft.half_angle)]
    if cone.shape[0] == 0:
        return False
    return bool(cone.min() < front_turn_distance(speed, cfg))


def front_turn_steering(cfg: FollowerConfig) -> float:
    """Full steering away from the followed wall [rad]."""
    return -cfg.side * cfg.vehicle.max_steering_angle


def seek_command(cfg: FollowerConfig) -> tuple[float, float]:
    """(steering [rad], speed [m/s]) that curves towards the followed side."""
    delta = cfg.side * math.atan(cfg.vehicle.wheelbase * cfg.seek.curvature)
    return clip_steering(delta, cfg.vehicle.max_steering_angle), cfg.velocity * cfg.seek.speed_factor


def free_speed(scan: Scan, steering: float, cfg: FollowerConfig, steering_now: float | None = None) -> float:
    """v_free [m/s]: the fastest command on the arcs between steering_now and steering [rad] that the safety
    monitor's front zone neither stops nor holds (module docstring); inf when nothing is in the zone."""
    veh = cfg.vehicle
    x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)
    return _zone_speed(x, y, steering, cfg, steering_now)


def _zone_speed(x: np.ndarray, y: np.ndarray, steering: float, cfg: FollowerConfig,
                steering_now: float | None = None) -> float:
    """`free_speed` of rear-axle-frame points (x, y) [m] already taken from the scan."""
    sc = cfg.safety
    c = zone_clearance(x, y, cfg.vehicle, sc, steering, steering_now)
    if not math.isfinite(c):
        return math.inf
    return float(stop_speed(sc.stopping, c - sc.release_margin - cfg.corridor.arc_margin))


def seed_law(scan: Scan, wall: WallEstimate, speed: float, cfg: FollowerConfig,
             steering_now: float | None = None, wait: ArcWait | None = None,
             stamp: float = math.nan) -> tuple[float, float, str]:
    """The seed's wall follower as one law -> (steering [rad], speed [m/s], "pd" | "front_turn" | "no_wall").

    No trustworthy wall on the followed side: seek it (the front turn would steer away from it at the
    far wall of a corridor that bends). A wall and a point close ahead: front turn. Else the PD.
    The speed is capped by the safety monitor's front zone on the command's arcs, from steering_now [rad] (the
    last command, when given; the monitor's estimate of the wheels lags it at the servo's rate) (module
    docstring). With a wall, a law arc blocked for FREE_ARC_WAIT (timed by `wait` at the scan's `stamp` [s];
    without `wait` it never is) takes the nearest free arc at up to FREE_ARC_SPEED (module docstring). The PD
    controller uses it, the pure pursuit without a path, and the MPC falls back to it.
    """
    if not wall.valid:
        delta, v = seek_command(cfg)
        source = "no_wall"
    elif front_turn_triggered(scan, speed, cfg):
        delta, v, source = front_turn_steering(cfg), cfg.velocity, "front_turn"
    else:
        delta, _ = pd_steering(wall, speed, cfg)
        v, source = cfg.velocity, "pd"
    v_free = free_speed(scan, delta, cfg, steering_now)
    blocked = source != "no_wall" and v > 0.0 and not v_free > 0.0
    waited = wait.update(stamp, blocked) if wait is not None else 0.0
    if blocked and waited >= FREE_ARC_WAIT:
        delta, v_free = free_arc(scan, delta, cfg, steering_now)
        v = min(v, FREE_ARC_SPEED)
    return delta, min(v, v_free), source


@dataclass
class ArcWait:
    """The "wait for an obstacle" timer of the seed's law: since when [s] (a scan stamp) the law's own arc has
    been blocked (nan: it is not), and the stamp of the last scan it was told of [s]. Owned by the caller of
    `seed_law` (one per follower / law), cleared when another law answers. Scans the law did not see (lost or
    invalid ones, another law's answers, a jump in the stamps) are no evidence of a wait: a stamp more than
    ARC_WAIT_GAP after the last one, or before it, starts the wait again."""

    since: float = math.nan
    last: float = math.nan

    def update(self, stamp: float, blocked: bool) -> float:
        """How long [s] the arc has been blocked, with this scan: 0 when it is not, when the stamp is not finite,
        on the first blocked scan and on one after a gap (> ARC_WAIT_GAP) or backwards in time; a repeated stamp
        adds nothing."""
        last, self.last = self.last, stamp
        if not blocked or not math.isfinite(stamp):
            self.since = math.nan
            return 0.0
        if not (math.isfinite(self.since) and math.isfinite(last) and 0.0 <= stamp - last <= ARC_WAIT_GAP):
            self.since = stamp
        return stamp - self.since

    def clear(self) -> None:
        self.since = self.last = math.nan


def free_arc(scan: Scan, steering: float, cfg: FollowerConfig, steering_now: float | None = None
             ) -> tuple[float, float]:
    """(steering [rad], speed [m/s]) when the law's steering has no free arc (v_free = 0): the candidate nearest
    to it, of FREE_ARC_CANDIDATES spread over the steering range, whose own arc the safety monitor lets the car
    drive on (v_free > 0 with the wheels already there), and its speed on the arcs from steering_now [rad] (the
    last command) to it (0 while the band between them is blocked; the monitor holds the car at rest until its
    estimate of the wheels is there); none free: the law's steering and 0 (stand)."""
    veh = cfg.vehicle
    x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)  # once, for every candidate
    cands = np.linspace(-veh.max_steering_angle, veh.max_steering_angle, FREE_ARC_CANDIDATES)
    for c in cands[np.argsort(np.abs(cands - steering), kind="stable")]:
        if _zone_speed(x, y, float(c), cfg) > 0.0:
            return float(c), _zone_speed(x, y, float(c), cfg, steering_now)
    return steering, 0.0
