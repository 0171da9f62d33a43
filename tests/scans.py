"""Analytic scans for tests: exact ray/line intersections, no simulator."""

from __future__ import annotations

import math

import numpy as np


def beam_angles(n: int, fov: float = 1.5 * math.pi) -> tuple[np.ndarray, float, float]:
    """Angles of n beams symmetric about the heading over fov [rad] -> (angles, angle_min, increment)."""
    a0 = -0.5 * fov
    inc = fov / (n - 1)
    return a0 + inc * np.arange(n), a0, inc


def ray_to_line(angles: np.ndarray, nx: float, ny: float, c: float, origin=(0.0, 0.0)) -> np.ndarray:
    """Range [m] along each beam from origin to the line n . p = c (inf if parallel or behind)."""
    ox, oy = origin
    denom = nx * np.cos(angles) + ny * np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (c - nx * ox - ny * oy) / denom
    return np.where((denom != 0) & (t > 0), t, np.inf)


def wall_scan(angles: np.ndarray, distance: float, wall_angle: float, side: int) -> np.ndarray:
    """Scan of one infinite straight wall at perpendicular distance [m] from the LiDAR,
    rotated by wall_angle [rad] (the wall direction relative to the heading), on side +1/-1."""
    # wall direction (cos a, sin a); normal pointing from the LiDAR to the wall
    nx, ny = -math.sin(wall_angle) * side, math.cos(wall_angle) * side
    return ray_to_line(angles, nx, ny, distance)


def corner_scan(angles: np.ndarray, side_distance: float, front_distance: float, side: int) -> np.ndarray:
    """Inside corner: a wall on `side` at side_distance and a wall ahead at front_distance [m]."""
    r_side = ray_to_line(angles, 0.0, float(side), side_distance)
    r_front = ray_to_line(angles, 1.0, 0.0, front_distance)
    return np.minimum(r_side, r_front)


def segments_scan(angles: np.ndarray, segments: np.ndarray, pose=(0.0, 0.0, 0.0), range_max: float = 30.0
                  ) -> np.ndarray:
    """Range [m] along each beam (laser-frame angles [rad]) from a LiDAR at pose (x, y, heading) [m, m, rad] to
    the nearest of the segments (S, 4) = (x0, y0, x1, y1) [m] in the world frame (inf: no hit within range_max)."""
    ox, oy, th = pose
    dx, dy = np.cos(angles + th)[:, None], np.sin(angles + th)[:, None]
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    ax, ay = seg[:, 0][None, :] - ox, seg[:, 1][None, :] - oy
    ex, ey = (seg[:, 2] - seg[:, 0])[None, :], (seg[:, 3] - seg[:, 1])[None, :]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ax * ey - ay * ex) / den   # along the beam
        u = (ax * dy - ay * dx) / den   # along the segment (0..1)
    hit = (den != 0) & (t > 0) & (u >= 0) & (u <= 1)
    r = np.where(hit, t, np.inf).min(axis=1)
    return np.where(r <= range_max, r, np.inf)


def box_segments(cx: float, cy: float, size: float) -> np.ndarray:
    """The four sides (4, 4) of an axis-aligned square box of side `size` [m] centred at (cx, cy) [m]."""
    h = 0.5 * size
    c = [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]
    return np.array([(*c[i], *c[(i + 1) % 4]) for i in range(4)])
