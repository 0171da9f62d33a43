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
