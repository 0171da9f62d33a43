"""Planar LiDAR geometry: raw LaserScan fields -> validated beams -> points.

Frames: the laser frame has its origin at the LiDAR, x forward, y left. The
rear-axle frame is the laser frame shifted back by the mount offset
(x_rear = x_laser + lidar_x, y_rear = y_laser + lidar_y).

Beam i has angle  angle_min + i * angle_increment  [rad]; the increment may be
negative (clockwise scanners): `Scan` always lists the beams in ascending angle. Both LaserScan conventions for angle_max are
accepted: angle_max = angle_min + (n - 1) inc (ROS REP) and angle_min + n inc.

A beam is valid when its range r [m] is finite, r > max(range_min, 1 mm) and
r <= range_max. Everything else (NaN, +-inf, 0, negative, beyond range) is a
dropout and is ignored, never interpreted as an obstacle at 0 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

MAX_BEAMS = 100_000
#: shortest range any LiDAR reports [m]; below it (0, denormals) a return is a dropout
MIN_RANGE = 1e-3


class ScanError(ValueError):
    """A scan whose fields cannot describe a planar LiDAR sweep."""


@dataclass(frozen=True)
class Scan:
    """Valid beams of one scan, in ascending angle order.

    Attributes:
        ranges: valid ranges [m], shape (k,).
        angles: their beam angles in the laser frame [rad], shape (k,).
        x, y: the points in the laser frame [m], shape (k,).
        n_beams: number of beams in the raw scan (valid or not).
        first_angle, last_angle: the raw scan's lowest and highest beam angle [rad] (its field of view's limits,
            valid or not; NaN: not known, as in a Scan built without them: then no return is taken to lie at a
            limit of the field of view).
    """

    ranges: np.ndarray
    angles: np.ndarray
    x: np.ndarray
    y: np.ndarray
    n_beams: int
    first_angle: float = math.nan
    last_angle: float = math.nan

    @property
    def n_valid(self) -> int:
        return int(self.ranges.shape[0])

    def beams_outside(self, lo: float, hi: float) -> tuple[float, float]:
        """How many of the raw scan's beams lie below the angle lo [rad] and above hi [rad] (typically the first and
        the last return kept), in beam increments [-]: (0, 0) when those are its first and last beam; inf when its
        field of view is not known."""
        if not (math.isfinite(self.first_angle) and math.isfinite(self.last_angle)):
            return math.inf, math.inf
        inc = abs(self.last_angle - self.first_angle) / max(self.n_beams - 1, 1)
        if inc <= 0.0:  # one beam: it is both limits
            return (0.0 if lo == self.first_angle else math.inf), (0.0 if hi == self.last_angle else math.inf)
        return max(0.0, (lo - self.first_angle) / inc), max(0.0, (self.last_angle - hi) / inc)

    def rear_axle_points(self, lidar_x: float, lidar_y: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The valid points in the rear-axle frame [m], for a LiDAR mounted at (lidar_x, lidar_y) [m]."""
        return to_rear_axle(self.x, self.y, lidar_x, lidar_y)


def to_rear_axle(x: np.ndarray, y: np.ndarray, lidar_x: float, lidar_y: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Laser-frame points -> rear-axle frame [m] (the LiDAR is not rotated relative to the body)."""
    return x + lidar_x, y + lidar_y


@lru_cache(maxsize=16)
def _beam_table(angle_min: float, angle_increment: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    angles = angle_min + angle_increment * np.arange(n, dtype=float)
    angles.setflags(write=False)
    c = np.cos(angles)
    s = np.sin(angles)
    c.setflags(write=False)
    s.setflags(write=False)
    return angles, c, s


def beam_angles(angle_min: float, angle_increment: float, n: int) -> np.ndarray:
    """Beam angles [rad] (read-only, cached per scan geometry)."""
    return _beam_table(float(angle_min), float(angle_increment), int(n))[0]


def _finite_number(value: object, name: str) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise ScanError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ScanError(f"{name} must be finite, got {value!r}")
    return out


def sensor_limits(range_min: object, range_max: object) -> tuple[float, float]:
    """The LaserScan's range limits as parse_scan applies them -> (rmin, rmax) [m]: rmin at least MIN_RANGE (a
    missing or non-finite range_min: MIN_RANGE), rmax the range_max when it is a finite number > 0, else inf (a
    driver that leaves it at 0 or NaN sets no limit). Never raises."""
    try:
        lo = float(range_min)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        lo = math.nan
    try:
        hi = float(range_max)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        hi = math.nan
    rmin = max(lo, MIN_RANGE) if math.isfinite(lo) else MIN_RANGE
    rmax = hi if math.isfinite(hi) and hi > 0.0 else math.inf
    return rmin, rmax


def parse_scan(
    ranges: object,
    angle_min: object,
    angle_increment: object,
    *,
    angle_max: object | None = None,
    range_min: float = 0.0,
    range_max: float = 30.0,
) -> Scan:
    """Validate LaserScan fields and return the valid beams.

    Raises:
        ScanError: empty scan, non-numeric ranges, non-finite or zero increment,
            a sweep wider than 2 pi, or angle_max inconsistent with the count.
    """
    try:
        r = np.asarray(ranges, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ScanError("ranges must be a sequence of numbers") from None
    if r.ndim != 1:
        raise ScanError(f"ranges must be 1-D, got shape {r.shape}")
    n = int(r.shape[0])
    if n == 0:
        raise ScanError("empty scan (0 beams)")
    if n > MAX_BEAMS:
        raise ScanError(f"scan has {n} beams, more than {MAX_BEAMS}")
    a0 = _finite_number(angle_min, "angle_min")
    inc = _finite_number(angle_increment, "angle_increment")
    if n > 1 and (inc == 0.0 or abs(inc) < 1e-7):
        raise ScanError(f"angle_increment must be non-zero, got {inc!r}")
    if abs(a0) > 4.0 * math.pi:
        raise ScanError(f"angle_min out of range: {a0!r}")
    if abs(inc) * (n - 1) > 2.0 * math.pi * (1.0 + 1e-6):
        raise ScanError(f"{n} beams x {inc!r} rad cover more than a full turn")
    if angle_max is not None:
        amax = _finite_number(angle_max, "angle_max")
        # REP convention: last beam at angle_max; some drivers give angle_min + n*inc
        err = abs(a0 + inc * (n - 1) - amax)
        if n > 1 and err > 1.05 * abs(inc) + 1e-6:
            raise ScanError(
                f"angle_max {amax:.4f} inconsistent with angle_min {a0:.4f} + {n - 1} x {inc:.6f}"
            )
    if inc < 0.0:
        # clockwise scanner: present the beams in ascending angle order (same points)
        r = r[::-1]
        a0 = a0 + inc * (n - 1)
        inc = -inc
    rmin, rmax = sensor_limits(range_min, range_max)

    angles, c, s = _beam_table(a0, inc, n)
    with np.errstate(invalid="ignore"):
        valid = (r > rmin) & (r <= rmax) & np.isfinite(r)  # NaN compares False; +inf is no return, whatever rmax
    lo, hi = float(angles[0]), float(angles[-1])
    if valid.all():
        rv = r
        return Scan(ranges=rv, angles=angles, x=rv * c, y=rv * s, n_beams=n, first_angle=lo, last_angle=hi)
    rv = r[valid]
    return Scan(ranges=rv, angles=angles[valid], x=rv * c[valid], y=rv * s[valid], n_beams=n, first_angle=lo,
                last_angle=hi)
