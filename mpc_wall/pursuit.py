r"""Pure pursuit on the reference path (mpc_wall.reference), the F1TENTH course's standard tracker.

Frames: the path is in the laser frame (x forward, y left) [m]; the rear axle, the pursuit's
reference point, is at r = (-lidar_x, -lidar_y) in it (the LiDAR is not rotated against the body).

    L_d   = clip(k_v v + L_min, L_min, L_max)                      lookahead [m], v = measured speed [m/s]
    i_0   = the path point nearest the rear axle
    g     = the first point on the path after i_0 at distance L_d from r (interpolated on the segment
            that crosses the circle |p - r| = L_d); the car farther than L_d from the path: g = p_{i_0};
            the path ending within L_d: g = its end
    alpha = atan2(g_y - r_y, g_x - r_x)                             bearing of g from the heading [rad]
    delta = atan(2 L sin(alpha) / l),  l = |g - r|  (= L_d but at the path's end or far off it)
            clipped to +-max_steering_angle                        (rear-axle pure pursuit, L = wheelbase)
    v     = min(velocity, v_max(s_0), sqrt(a_lat L / |tan(delta)|), v_stop(c_arc - margin))

with a_lat = ReferenceConfig.lateral_accel [m/s^2] (the arc of radius L / tan(delta) at v has lateral
acceleration v^2 tan(delta) / L). v_max(s_0), the profile where the car is, already holds the limits of
the metres ahead (the profile decelerates towards every slower stretch and stop point); a minimum over
the lookahead would stop the car a lookahead before each stop point. c_arc (with the scan): the free
length of the safety monitor's own front zone on the commanded arc (safety.monitor.zone_clearance, through
controllers.free_speed, the seed law's cap too), v_stop its inverse stopping distance (reference.stop_speed),
margin = SafetyConfig.release_margin + CorridorConfig.arc_margin: off the path (a start far from it, a
corner cut) the car slows down before the monitor would have to stop it, and after a stop it commands only
what the monitor's release at rest accepts (c_arc >= d(v) + release_margin), never a speed it holds the car
for. Stateless: the same path, speed and scan give the same command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.config import FollowerConfig
from mpc_wall.controllers import clip_steering, free_speed
from mpc_wall.models.lidar import Scan
from mpc_wall.reference import ReferencePath


@dataclass(frozen=True)
class PursuitCommand:
    """One pure-pursuit command.

    Attributes:
        steering_angle: front wheel angle, positive left [rad].
        speed: forward speed [m/s] (0 <= speed <= velocity).
        lookahead: L_d [m].
        goal_x, goal_y: the pursued point in the laser frame [m].
        nearest_s: arc length of the path point nearest the rear axle [m].
    """

    steering_angle: float
    speed: float
    lookahead: float
    goal_x: float
    goal_y: float
    nearest_s: float


def lookahead_distance(speed: float, cfg: FollowerConfig) -> float:
    """L_d = clip(k_v v + L_min, L_min, L_max) [m] at speed [m/s] (non-finite or negative speed: L_min)."""
    pc = cfg.pursuit
    v = speed if math.isfinite(speed) and speed > 0.0 else 0.0
    return min(max(pc.lookahead_gain * v + pc.lookahead_min, pc.lookahead_min), pc.lookahead_max)


def pursue(path: ReferencePath, speed: float, cfg: FollowerConfig, scan: Scan | None = None) -> PursuitCommand:
    """The pure-pursuit command on a valid path at the measured speed [m/s] (see the module docstring);
    with the scan, the speed is also limited by the free length of the commanded arc.

    Raises ValueError for an invalid path (the follower uses its seek law then)."""
    if not path.valid:
        raise ValueError(f"pursue needs a valid path, got one with reason {path.reason!r}")
    veh = cfg.vehicle
    rx, ry = -veh.lidar_x, -veh.lidar_y
    px, py = path.xy[:, 0] - rx, path.xy[:, 1] - ry  # relative to the rear axle
    d2 = px * px + py * py
    i0 = int(np.argmin(d2))
    ld = lookahead_distance(speed, cfg)
    beyond = np.flatnonzero(d2[i0:] >= ld * ld)
    if beyond.shape[0] == 0:
        gi = px.shape[0] - 1
        gx, gy = float(px[gi]), float(py[gi])
    else:
        gi = i0 + int(beyond[0])
        gx, gy = float(px[gi]), float(py[gi])
        if gi > i0:  # where the segment (gi-1, gi) crosses the lookahead circle
            ax, ay = float(px[gi - 1]), float(py[gi - 1])
            ex, ey = gx - ax, gy - ay
            qa = ex * ex + ey * ey
            qb = 2.0 * (ax * ex + ay * ey)
            qc = ax * ax + ay * ay - ld * ld
            disc = qb * qb - 4.0 * qa * qc
            if qa > 1e-12 and disc >= 0.0:
                t = min(max((-qb + math.sqrt(disc)) / (2.0 * qa), 0.0), 1.0)
                gx, gy = ax + t * ex, ay + t * ey
    chord = math.hypot(gx, gy)
    wheelbase = veh.wheelbase
    if chord < 1e-6:
        delta = 0.0
    else:
        alpha = math.atan2(gy, gx)
        delta = math.atan(2.0 * wheelbase * math.sin(alpha) / chord)
    delta = clip_steering(delta, veh.max_steering_angle)
    v = min(cfg.velocity, float(path.v_max[i0]))
    tan_d = abs(math.tan(delta))
    if tan_d > 1e-9:
        v = min(v, math.sqrt(cfg.reference.lateral_accel * wheelbase / tan_d))
    if scan is not None and scan.n_valid:
        v = min(v, free_speed(scan, delta, cfg))
    return PursuitCommand(delta, max(0.0, v), ld, gx + rx, gy + ry, float(path.s[i0]))
