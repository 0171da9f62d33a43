"""Simulated planar LiDAR: exact ray casting on segments, ray marching on grids.

Beam i leaves the LiDAR at p = (ox, oy) [m] (the rear-axle pose shifted by the
mount offset vehicle.lidar_x/lidar_y) with world direction
phi_i = theta + angle_min + i * angle_increment [rad], d_i = (cos phi_i, sin phi_i).

Vector worlds (exact): the ray p + t d meets segment a + u e (e = b - a) where

    t = (q x e) / (d x e),   u = (q x d) / (d x e),   q = a - p,   v x w = v_x w_y - v_y w_x

with d x e != 0, t > 0 and 0 <= u <= 1; the range is the smallest such t. This is
one (beams x segments) numpy expression (`cast_segments`).

Occupancy grids (sphere tracing over the distance transform D [m], sim.occupancy):
a point inside cell c is at least D(c) - sqrt(2) res from any occupied cell, so
the ray may advance by max(D(c) - sqrt(2) res, res / 4) without crossing an
occupied cell (up to corner clips thinner than res / 4). When the point lands in
an occupied cell the hit is refined by bisection between the last free and the
occupied sample (`cast_grid`). `cast_grid_reference` marches every beam in
fixed res / 20 steps: slow, obviously right, used to test the fast one.

Measurement model: range r = true range + N(0, noise_std^2); beams with no
return within range_max give +inf (REP 117); with probability dropout_prob a
beam is a dropout reported as NaN or +inf (`dropout_value`); ranges below
range_min give -inf (REP 117: too close to measure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.occupancy import OccupancyMap

DROPOUT_VALUES = ("nan", "inf")


@dataclass(frozen=True)
class LidarConfig:
    """Beam geometry and measurement model of a planar LiDAR.

    Attributes:
        n_beams: number of beams (>= 2).
        fov: field of view [rad], centred on the heading, 0 < fov <= 2 pi.
        rate: scan rate [Hz]; the simulator's time step is 1 / rate [s].
        range_min: shortest measurable range [m].
        range_max: longest range [m]; no return -> +inf.
        noise_std: Gaussian range noise standard deviation [m].
        dropout_prob: probability that a beam is a dropout [-], 0..1.
        dropout_value: how a dropout is reported: "nan" or "inf".
    """

    n_beams: int = 100
    fov: float = 4.71
    rate: float = 40.0
    range_min: float = 0.02
    range_max: float = 30.0
    noise_std: float = 0.0
    dropout_prob: float = 0.0
    dropout_value: str = "nan"

    def __post_init__(self) -> None:
        if isinstance(self.n_beams, bool) or not isinstance(self.n_beams, int) or self.n_beams < 2:
            raise ValueError(f"LidarConfig.n_beams must be an int >= 2, got {self.n_beams!r}")
        for name in ("fov", "rate", "range_min", "range_max", "noise_std", "dropout_prob"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"LidarConfig.{name} must be a finite number >= 0, got {v!r}")
        if not 0.0 < self.fov <= 2.0 * math.pi:
            raise ValueError(f"LidarConfig.fov must be in (0, 2 pi], got {self.fov!r}")
        if self.rate <= 0.0:
            raise ValueError(f"LidarConfig.rate must be > 0, got {self.rate!r}")
        if not self.range_min < self.range_max:
            raise ValueError("LidarConfig.range_min must be < range_max")
        if self.dropout_prob > 1.0:
            raise ValueError(f"LidarConfig.dropout_prob must be <= 1, got {self.dropout_prob!r}")
        if self.dropout_value not in DROPOUT_VALUES:
            raise ValueError(f"LidarConfig.dropout_value must be one of {DROPOUT_VALUES}, got {self.dropout_value!r}")

    @property
    def angle_min(self) -> float:
        """First beam angle in the laser frame [rad]."""
        return -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        """Angle between beams [rad] (ROS REP: angle_max = angle_min + (n - 1) increment)."""
        return self.fov / (self.n_beams - 1)

    @property
    def angle_max(self) -> float:
        return self.angle_min + (self.n_beams - 1) * self.angle_increment

    @property
    def period(self) -> float:
        """Time between scans [s]."""
        return 1.0 / self.rate

    def angles(self) -> np.ndarray:
        """Beam angles in the laser frame [rad], shape (n_beams,)."""
        return self.angle_min + self.angle_increment * np.arange(self.n_beams, dtype=float)


#: Named sensor presets.
LIDAR_PRESETS: dict[str, LidarConfig] = {
    # the MIT racecar_simulator's default scan: 100 beams over 4.71 rad, noise-free
    "mit_sim": LidarConfig(n_beams=100, fov=4.71, rate=40.0, range_min=0.02, range_max=30.0),
    # Hokuyo UST-10LX: 1081 beams over 270 deg (0.25 deg), 40 Hz, 0.06 .. 10 m, ~1 cm noise
    "hokuyo_ust10lx": LidarConfig(n_beams=1081, fov=math.radians(270.0), rate=40.0, range_min=0.06,
                                  range_max=10.0, noise_std=0.01),
}


def lidar_preset(name: str, **overrides: object) -> LidarConfig:
    """A preset by name ("mit_sim", "hokuyo_ust10lx"), optionally with fields replaced."""
    from dataclasses import replace

    if name not in LIDAR_PRESETS:
        raise ValueError(f"unknown LiDAR preset {name!r}; choose one of {sorted(LIDAR_PRESETS)}")
    return replace(LIDAR_PRESETS[name], **overrides) if overrides else LIDAR_PRESETS[name]


# -- vector worlds ------------------------------------------------------------
def cast_segments(ox: float, oy: float, directions: np.ndarray, segments: np.ndarray,
                  range_max: float = math.inf) -> np.ndarray:
    """Exact ranges [m] from (ox, oy) along world directions [rad] to segments (n, 4); inf = no hit."""
    phi = np.asarray(directions, dtype=float)
    n = phi.shape[0]
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    if seg.shape[0] == 0:
        return np.full(n, math.inf)
    c = np.cos(phi)[:, None]
    s = np.sin(phi)[:, None]
    ex = seg[:, 2] - seg[:, 0]
    ey = seg[:, 3] - seg[:, 1]
    qx = seg[:, 0] - ox
    qy = seg[:, 1] - oy
    denom = c * ey - s * ex                     # d x e, (n, m)
    t_num = qx * ey - qy * ex                   # q x e, (m,)
    u_num = qx * s - qy * c                     # q x d, (n, m)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / denom
        t = t_num * inv
        u = u_num * inv
    ok = (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    r = np.where(ok, t, math.inf).min(axis=1)
    r[r > range_max] = math.inf
    return r


def cast_segments_reference(ox: float, oy: float, directions: np.ndarray, segments: np.ndarray,
                            range_max: float = math.inf) -> np.ndarray:
    """Same as `cast_segments`, one beam and one segment at a time (slow reference)."""
    out = []
    for phi in np.asarray(directions, dtype=float):
        dx, dy = math.cos(phi), math.sin(phi)
        best = math.inf
        for x0, y0, x1, y1 in np.asarray(segments, dtype=float).reshape(-1, 4):
            ex, ey = x1 - x0, y1 - y0
            den = dx * ey - dy * ex
            if den == 0.0:
                continue
            qx, qy = x0 - ox, y0 - oy
            t = (qx * ey - qy * ex) / den
            u = (qx * dy - qy * dx) / den
            if t > 1e-9 and 0.0 <= u <= 1.0:
                best = min(best, t)
        out.append(best if best <= range_max else math.inf)
    return np.array(out)


# -- occupancy grids ------------------------------------------------------------
_MAX_MARCH = 512
_BISECTIONS = 6


def cast_grid(ox: float, oy: float, directions: np.ndarray, grid: OccupancyMap,
              range_max: float = 30.0) -> np.ndarray:
    """Ranges [m] to the first occupied cell by sphere tracing over the distance transform; inf = none."""
    phi = np.asarray(directions, dtype=float)
    n = phi.shape[0]
    res = grid.resolution
    margin = math.sqrt(2.0) * res
    min_step = 0.25 * res
    c_all = np.cos(phi)
    s_all = np.sin(phi)
    out = np.full(n, math.inf)
    if grid.is_occupied(np.array([ox]), np.array([oy]))[0]:
        out[:] = 0.0
        return out
    idx = np.arange(n)
    t = np.zeros(n)
    t_prev = np.zeros(n)
    c, s = c_all, s_all
    lo_all = np.zeros(n)
    hi_all = np.full(n, math.inf)
    for _ in range(_MAX_MARCH):
        d = grid.distance_lookup(ox + t * c, oy + t * s)
        hit = d <= 0.0
        if hit.any():
            lo_all[idx[hit]] = t_prev[hit]
            hi_all[idx[hit]] = t[hit]
        t_next = t + np.maximum(d - margin, min_step)
        keep = ~hit & (t_next <= range_max)
        if not keep.any():
            break
        idx, c, s = idx[keep], c[keep], s[keep]
        t_prev, t = t[keep], t_next[keep]
    # bisection between the last free and the first occupied sample, all hit beams at once
    hit = np.isfinite(hi_all)
    lo, hi = lo_all[hit], hi_all[hit]
    ch, sh = c_all[hit], s_all[hit]
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        occ = grid.distance_lookup(ox + mid * ch, oy + mid * sh) <= 0.0
        hi = np.where(occ, mid, hi)
        lo = np.where(occ, lo, mid)
    out[hit] = hi
    out[out > range_max] = math.inf
    return out


def cast_grid_reference(ox: float, oy: float, directions: np.ndarray, grid: OccupancyMap,
                        range_max: float = 30.0) -> np.ndarray:
    """First occupied sample along each beam in fixed res/20 steps (slow reference)."""
    step = grid.resolution / 20.0
    ts = np.arange(0.0, range_max + step, step)
    out = []
    for phi in np.asarray(directions, dtype=float):
        occ = grid.is_occupied(ox + ts * math.cos(phi), oy + ts * math.sin(phi))
        k = int(np.argmax(occ)) if occ.any() else -1
        out.append(ts[k] if k >= 0 and ts[k] <= range_max else math.inf)
    return np.array(out)


# -- the sensor -----------------------------------------------------------------
class Lidar:
    """A LiDAR with a configuration (one verb: `scan`)."""

    def __init__(self, config: LidarConfig, mount_x: float = 0.0, mount_y: float = 0.0) -> None:
        if not isinstance(config, LidarConfig):
            raise ValueError("Lidar needs a LidarConfig")
        self.config = config
        self.mount_x = float(mount_x)
        self.mount_y = float(mount_y)
        self.angles = config.angles()
        self.angles.setflags(write=False)

    def origin(self, pose: np.ndarray) -> tuple[float, float]:
        """LiDAR position [m] for a rear-axle pose (x, y, theta)."""
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        ct, st = math.cos(th), math.sin(th)
        return x + ct * self.mount_x - st * self.mount_y, y + st * self.mount_x + ct * self.mount_y

    def true_ranges(self, pose: np.ndarray, scene, t: float) -> np.ndarray:
        """Noise-free ranges [m] at rear-axle pose (x, y, theta) and time t [s]; inf = no return."""
        ox, oy = self.origin(pose)
        phi = float(pose[2]) + self.angles
        rmax = self.config.range_max
        if scene.is_grid:
            r = cast_grid(ox, oy, phi, scene.static, rmax)
            movers = scene.mover_segments(t)
            if movers.shape[0]:
                r = np.minimum(r, cast_segments(ox, oy, phi, movers, rmax))
            return r
        return cast_segments(ox, oy, phi, scene.segments_at(t), rmax)

    def measure(self, true_ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Apply noise, range limits and dropouts to noise-free ranges [m]."""
        cfg = self.config
        r = np.array(true_ranges, dtype=float)
        finite = np.isfinite(r)
        if cfg.noise_std > 0.0:
            r[finite] += rng.normal(0.0, cfg.noise_std, int(finite.sum()))
        r[finite & (r > cfg.range_max)] = math.inf
        r[finite & (r < cfg.range_min)] = -math.inf
        if cfg.dropout_prob > 0.0:
            drop = rng.random(r.shape[0]) < cfg.dropout_prob
            r[drop] = math.nan if cfg.dropout_value == "nan" else math.inf
        return r
