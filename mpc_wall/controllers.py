"""The seed's steering laws: PD on the wall estimate, front turn, wall seeking.

PD (report section 2.3, with the physics corrected):
    e     = distance - desired                       [m]
    e_dot = d(distance)/dt = sign(b) v m / sqrt(1+m^2) [m/s]
    delta = side (kp e + kd e_dot), clipped to +-max_steering_angle  [rad]
A positive delta turns left; side +1 = wall on the left, so a wall that is too
far (e > 0) is steered towards on both sides.

Front turn (report section 2.4): a point within +-half_angle of the heading,
closer than the trigger distance D_ft, commands delta = -side max_steering_angle:
    D_ft    = max(c_v v + c_d d,  D_out + v t_steer)                  [m]
    D_out   = hypot(b, R_min + w_z) - lidar_x,  R_min = L / tan(delta_max)
    t_steer = delta_max / max_steering_rate + steering_time_constant  [s]
D_out: the LiDAR range ahead from which a full-lock turn away from a wall across the
heading keeps the safety monitor's swept band (half-width w_z = width/2 +
lateral_margin, bumper b = front_overhang; its outer radius about the turning
centre) off that wall; v t_steer: the distance driven while the wheels reach full
lock. The seed's c_v v + c_d d is shorter at low speed and small d (0.725 m at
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
"""

from __future__ import annotations

import math

from mpc_wall.config import FollowerConfig
from mpc_wall.models.lidar import Scan
from mpc_wall.perception import WallEstimate, sector_slice
from mpc_wall.reference import stop_speed
from mpc_wall.safety.monitor import zone_clearance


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
    """D_ft [m] at the measured speed [m/s]: the seed's c_v v + c_d d, at least D_out + v t_steer."""
    veh = cfg.vehicle
    v = abs(speed) if math.isfinite(speed) else 0.0
    t_steer = veh.max_steering_angle / veh.max_steering_rate + veh.steering_time_constant
    return max(cfg.front_turn.trigger_distance(v, cfg.desired_distance), turn_out_distance(cfg) + v * t_steer)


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
    veh, sc = cfg.vehicle, cfg.safety
    x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)
    c = zone_clearance(x, y, veh, sc, steering, steering_now)
    if not math.isfinite(c):
        return math.inf
    return float(stop_speed(sc.stopping, c - sc.release_margin - cfg.corridor.arc_margin))


def seed_law(scan: Scan, wall: WallEstimate, speed: float, cfg: FollowerConfig,
             steering_now: float | None = None) -> tuple[float, float, str]:
    """The seed's wall follower as one law -> (steering [rad], speed [m/s], "pd" | "front_turn" | "no_wall").

    No trustworthy wall on the followed side: seek it (the front turn would steer away from it at the
    far wall of a corridor that bends). A wall and a point close ahead: front turn. Else the PD.
    The speed is capped by the safety monitor's front zone on the command's arcs, from steering_now [rad] (the
    last command, when given; the monitor's estimate of the wheels lags it at the servo's rate) (module
    docstring). The PD controller uses it, and the MPC falls back to it.
    """
    if not wall.valid:
        delta, v = seek_command(cfg)
        source = "no_wall"
    elif front_turn_triggered(scan, speed, cfg):
        delta, v, source = front_turn_steering(cfg), cfg.velocity, "front_turn"
    else:
        delta, _ = pd_steering(wall, speed, cfg)
        v, source = cfg.velocity, "pd"
    return delta, min(v, free_speed(scan, delta, cfg, steering_now)), source
