"""Analytic segment worlds and a small closed loop (for the MPC tests and benchmark only).

Independent of sim/ (written elsewhere): exact ray/segment intersection with
numpy, the kinematic bicycle (models.bicycle.arc_step), the steering servo as a
rate limit and the drive as an acceleration limit, and the command applied
after a fixed actuation delay.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mpc_wall.config import FollowerConfig
from mpc_wall.follower import DriveCommand, WallFollower
from mpc_wall.models.bicycle import arc_step


def scan_segments(pose: tuple[float, float, float], segments: np.ndarray, n_beams: int = 1081,
                  fov: float = math.radians(270.0), range_max: float = 30.0) -> tuple[np.ndarray, float, float]:
    """Ranges [m] of a LiDAR at pose (x, y, theta) among segments (k, 4) -> (ranges, angle_min, increment)."""
    a0 = -0.5 * fov
    inc = fov / (n_beams - 1)
    ang = pose[2] + a0 + inc * np.arange(n_beams)
    dx, dy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    x1, y1, x2, y2 = (segments[:, i][None, :] for i in range(4))
    ex, ey = x2 - x1, y2 - y1
    wx, wy = x1 - pose[0], y1 - pose[1]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / den
        u = (wx * dy - wy * dx) / den
    hit = (np.abs(den) > 1e-12) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
    r = np.where(hit, t, np.inf).min(axis=1)
    r[r > range_max] = np.inf
    return r, a0, inc


def point_segment_distance(px: float, py: float, segments: np.ndarray) -> float:
    """Distance [m] of a point to the nearest segment."""
    x1, y1, x2, y2 = segments.T
    ex, ey = x2 - x1, y2 - y1
    t = np.clip(((px - x1) * ex + (py - y1) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    return float(np.min(np.hypot(x1 + t * ex - px, y1 + t * ey - py)))


@dataclass(frozen=True)
class Scenario:
    """A world, a start pose and a duration.

    Attributes:
        name: label. walls: (k, 4) segments [m]. followed: the followed wall's segments [m].
        start: (x, y, theta) of the rear axle [m, m, rad]. duration: [s].
    """

    name: str
    walls: np.ndarray
    followed: np.ndarray
    start: tuple[float, float, float]
    duration: float


def _seg(*pts: tuple[float, float]) -> np.ndarray:
    return np.array([(a[0], a[1], b[0], b[1]) for a, b in zip(pts[:-1], pts[1:], strict=True)], dtype=float)


def straight() -> Scenario:
    """Right wall y = -1, start 0.3 m too far and heading 0.1 rad away."""
    w = _seg((-5.0, -1.0), (60.0, -1.0))
    return Scenario("straight", w, w, (0.0, 0.3 - 0.0, 0.1), 8.0)


def inside_corner() -> Scenario:
    """A corridor that turns 90 deg left; the right wall is followed."""
    right = _seg((-5.0, -1.0), (8.0, -1.0), (8.0, 30.0))
    left = _seg((-5.0, 2.0), (5.0, 2.0), (5.0, 30.0))
    return Scenario("inside_corner", np.vstack([right, left]), right, (0.0, 0.0, 0.0), 9.0)


def outside_corner() -> Scenario:
    """The right wall ends and turns 90 deg right (away); it is followed around."""
    right = _seg((-5.0, -1.0), (6.0, -1.0), (6.0, -30.0))
    return Scenario("outside_corner", right, right, (0.0, 0.0, 0.0), 8.0)


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "straight": straight, "inside_corner": inside_corner, "outside_corner": outside_corner,
}


@dataclass
class Run:
    """Closed-loop record (one row per control period)."""

    t: list[float] = field(default_factory=list)
    pose: list[tuple[float, float, float]] = field(default_factory=list)
    steering: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    error: list[float] = field(default_factory=list)
    clearance: list[float] = field(default_factory=list)
    commands: list[DriveCommand] = field(default_factory=list)

    def cost(self, cfg: FollowerConfig, dt: float) -> float:
        """Closed-loop cost sum dt (w_lat e^2 + w_steer delta^2 + w_rate delta_dot^2 + w_speed (v - V)^2)."""
        m = cfg.mpc
        e = np.asarray(self.error)
        d = np.asarray(self.steering)
        v = np.asarray(self.speed)
        rate = np.diff(d, prepend=d[0]) / dt
        return float(dt * np.sum(m.w_lateral * e * e + m.w_steering * d * d + m.w_steering_rate * rate * rate
                                 + m.w_speed * (v - cfg.velocity) ** 2))


def closed_loop(cfg: FollowerConfig, scenario: Scenario, *, n_beams: int = 1081, period: float = 0.025,
                delay: float = 0.02, follower: WallFollower | None = None,
                step_hook: Callable[[WallFollower, float], None] | None = None) -> Run:
    """Drive `scenario` with a WallFollower; the car starts at the configured velocity."""
    f = follower if follower is not None else WallFollower(cfg)
    veh = cfg.vehicle
    x, y, th = scenario.start
    delta, v = 0.0, cfg.velocity
    cmd_d, cmd_v = 0.0, cfg.velocity
    run = Run()
    n = int(round(scenario.duration / period))
    body = np.array([[-veh.rear_overhang, veh.front_overhang], [-0.5 * veh.width, 0.5 * veh.width]])
    for i in range(n):
        t = i * period
        lx = x + veh.lidar_x * math.cos(th) - veh.lidar_y * math.sin(th)
        ly = y + veh.lidar_x * math.sin(th) + veh.lidar_y * math.cos(th)
        ranges, a0, inc = scan_segments((lx, ly, th), scenario.walls, n_beams)
        if step_hook is not None:
            step_hook(f, t)
        cmd = f.step(ranges, a0, inc, t, speed=v)
        run.commands.append(cmd)
        # actuation: old command for `delay`, then the new one; servo rate and drive accel limits
        for dur, (cd, cv) in ((delay, (cmd_d, cmd_v)), (period - delay, (cmd.steering_angle, cmd.speed))):
            if dur <= 0.0:
                continue
            delta += float(np.clip(cd - delta, -veh.max_steering_rate * dur, veh.max_steering_rate * dur))
            v += float(np.clip(cv - v, -veh.max_decel * dur, veh.max_accel * dur))
            s = arc_step(np.array([x, y, th]), v, delta, dur, veh.wheelbase)
            x, y, th = float(s[0]), float(s[1]), float(s[2])
        cmd_d, cmd_v = cmd.steering_angle, cmd.speed
        lx = x + veh.lidar_x * math.cos(th)
        ly = y + veh.lidar_x * math.sin(th)
        run.t.append(t)
        run.pose.append((x, y, th))
        run.steering.append(delta)
        run.speed.append(v)
        run.error.append(point_segment_distance(lx, ly, scenario.followed) - cfg.desired_distance)
        # body clearance: corners and edge midpoints of the footprint
        c, s_ = math.cos(th), math.sin(th)
        bx = np.array([body[0, 0], body[0, 1], body[0, 1], body[0, 0], 0.0, 0.0, body[0, 1]])
        by = np.array([body[1, 0], body[1, 0], body[1, 1], body[1, 1], body[1, 0], body[1, 1], 0.0])
        run.clearance.append(min(point_segment_distance(x + c * a - s_ * b, y + s_ * a + c * b, scenario.walls)
                                 for a, b in zip(bx, by, strict=True)))
    return run
