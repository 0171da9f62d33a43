"""Simulated planar LiDAR: exact ray casting on segments, ray marching on grids.

Beam i leaves the LiDAR at p = (ox, oy) [m] (the rear-axle pose shifted by the
mount offset vehicle.lidar_x/lidar_y) with world direction
phi_i = theta + angle_min + i * angle_increment [rad], d_i = (cos phi_i, sin phi_i).

Vector worlds (exact): the ray p + t d meets segment a + u e (e = b - a) where

    t = (q x e) / (d x e),   u = (q x d) / (d x e),   q = a - p,   v x w = v_x w_y - v_y w_x

with d x e != 0, t > 0 and 0 <= u <= 1; the range is the smallest such t. This is
one (segments x beams) numpy expression (`cast_rotated`): the per-world constants
live in a `SegmentSet` built once per world, d x e and q x d for all pairs come out
of a single (2m, 2) x (2, n) product with the scan's rotation folded in (no per-step
cos/sin of the beams), and worlds with more than CULL_MIN_SEGMENTS segments first
drop segments whose bounding box lies outside the range_max square around p (they
cannot be hit). `cast_segments_reference` loops beam by beam, segment by segment.

Occupancy grids (sphere tracing over the distance transform D [m], sim.occupancy):
a point inside cell c is at least D(c) - sqrt(2) res from any occupied cell, so
the ray may advance by max(D(c) - sqrt(2) res, res / 4) without crossing an
occupied cell (up to corner clips thinner than res / 4). When the point lands in
an occupied cell the hit is refined by bisection between the last free and the
occupied sample (`cast_grid`). All beams march together in the padded cell frame
of the map; once at most _SCALAR_TAIL beams are left (rays grazing a wall need
many short steps) they finish one at a time in scalar code with the same
arithmetic, since a numpy pass costs the same for 1 beam as for 100.
`cast_grid_reference` marches every beam in fixed res / 20 steps: slow,
obviously right, used to test the fast one.

Measurement model: range r = true range + N(0, noise_std^2); beams with no
return within range_max give +inf (REP 117); with probability dropout_prob a
beam is a dropout reported as NaN or +inf (`dropout_value`); ranges below
range_min give -inf (REP 117: too close to measure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.models.validation import require_number
from mpc_wall.sim.occupancy import OccupancyMap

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
        require_number("LidarConfig", "fov", self.fov, minimum=0.0, strict=True, maximum=2.0 * math.pi)
        require_number("LidarConfig", "rate", self.rate, minimum=0.0, strict=True)
        require_number("LidarConfig", "range_min", self.range_min, minimum=0.0)
        require_number("LidarConfig", "range_max", self.range_max, minimum=0.0)
        if not self.range_min < self.range_max:
            raise ValueError(f"LidarConfig.range_min must be < range_max, got {self.range_min!r} >= "
                             f"{self.range_max!r}")
        require_number("LidarConfig", "noise_std", self.noise_std, minimum=0.0)
        require_number("LidarConfig", "dropout_prob", self.dropout_prob, minimum=0.0, maximum=1.0)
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
    # the MIT racecar_simulator's default scan: 100 beams over 4.71 rad. Rate and noise are NOT its defaults:
    # its params.yaml has update_pose_rate: 0.02, a timer period in seconds despite the name (the ROS 2 port
    # calls it update_pose_period: 0.02), and node/simulate.cpp publishes one scan per pose update, i.e. 50 Hz,
    # with scan_std_dev: 0.01 m. This preset keeps 40 Hz and no noise (changing them changes every result).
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
#: a world with more segments than this is culled by bounding box before casting
CULL_MIN_SEGMENTS = 48


class SegmentSet:
    """Per-world constants of `cast_segments`, computed once per segment array.

    Rows of `_dm` give d x e = c ey - s ex for a unit direction (c, s); the
    bounding boxes serve the range cull (a segment whose box lies farther than
    range_max from the origin along x or y cannot be hit within range_max)."""

    __slots__ = ("segments", "m", "ax", "ay", "ex", "ey", "xmin", "xmax", "ymin", "ymax", "_dm")

    def __init__(self, segments: np.ndarray) -> None:
        seg = np.ascontiguousarray(np.asarray(segments, dtype=float).reshape(-1, 4))
        self.segments = segments
        self.m = seg.shape[0]
        self.ax, self.ay = seg[:, 0].copy(), seg[:, 1].copy()
        self.ex, self.ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
        self.xmin, self.xmax = np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2])
        self.ymin, self.ymax = np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])
        self._dm = np.column_stack([self.ey, -self.ex])

    def near(self, ox: float, oy: float, range_max: float) -> np.ndarray | None:
        """Indices of the segments whose bounding box meets the square |x - ox|, |y - oy| <= range_max
        (a superset of those a ray of length range_max can reach); None = all."""
        if self.m <= CULL_MIN_SEGMENTS or not math.isfinite(range_max):
            return None
        keep = (self.xmax >= ox - range_max) & (self.xmin <= ox + range_max)
        keep &= (self.ymax >= oy - range_max) & (self.ymin <= oy + range_max)
        return np.flatnonzero(keep)


def cast_rotated(ox: float, oy: float, theta: float, cs: np.ndarray, ss: SegmentSet,
                 range_max: float = math.inf) -> np.ndarray:
    """Exact ranges [m] of beams with laser-frame unit directions cs = [[cos a_i], [sin a_i]] (2, n), turned by
    theta [rad], from (ox, oy) to the segments of `ss`; inf = no hit within range_max.

    The world directions (c, s) = R(theta) (cos a, sin a) enter only linearly, so every (segment, beam)
    quantity comes out of one (2m, 2) x (2, n) product: rows (ey, -ex) R give d x e, rows (-qy, qx) R
    give q x d; then t = (q x e) / (d x e), u = (q x d) / (d x e) as in `cast_segments_reference`."""
    n = cs.shape[1]
    sel = ss.near(ox, oy, range_max)
    if sel is None:
        ax, ay, ex, ey, dm = ss.ax, ss.ay, ss.ex, ss.ey, ss._dm
    else:
        ax, ay, ex, ey, dm = ss.ax[sel], ss.ay[sel], ss.ex[sel], ss.ey[sel], ss._dm[sel]
    m = ax.shape[0]
    if m == 0:
        return np.full(n, math.inf)
    qx = ax - ox
    qy = ay - oy
    t_num = qx * ey - qy * ex                                   # q x e, (m,)
    ct, st = math.cos(theta), math.sin(theta)
    rot = np.array([[ct, -st], [st, ct]])
    mat = np.empty((2 * m, 2))
    mat[:m] = dm
    mat[m:, 0] = -qy
    mat[m:, 1] = qx
    prod = (mat @ rot) @ cs                                     # (2m, n): d x e | q x d
    den = prod[:m]
    u = prod[m:]
    with np.errstate(divide="ignore", invalid="ignore"):
        u /= den
        t = np.divide(t_num[:, None], den)
    bad = u < 0.0
    bad |= u > 1.0
    bad |= ~(t > 1e-9)                                          # also NaN (parallel, 0/0)
    t[bad] = math.inf
    r = t.min(axis=0)
    r[r > range_max] = math.inf
    return r


def cast_segments(ox: float, oy: float, directions: np.ndarray, segments: np.ndarray | SegmentSet,
                  range_max: float = math.inf) -> np.ndarray:
    """Exact ranges [m] from (ox, oy) along world directions [rad] to segments (n, 4); inf = no hit."""
    phi = np.asarray(directions, dtype=float).reshape(-1)
    ss = segments if isinstance(segments, SegmentSet) else SegmentSet(segments)
    return cast_rotated(ox, oy, 0.0, np.vstack([np.cos(phi), np.sin(phi)]), ss, range_max)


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
_SCALAR_TAIL = 16  # march the last few (grazing) beams one at a time: a numpy pass costs ~15 us however few beams


class _GridRays:
    """Beams in the padded cell frame of an occupancy map: cell index of the point at range t [m] along beam i is
    (floor(v0 + t dv_i), floor(u0 + t du_i)), clipped to the padding ring
    (OccupancyMap._flat: the distance transform with a ring of zeros, flattened row by row)."""

    __slots__ = ("flat", "width", "umax", "vmax", "u0", "v0", "du", "dv", "cells")

    def __init__(self, grid: OccupancyMap, ox: float, oy: float, c: np.ndarray, s: np.ndarray) -> None:
        cg, sg, r = grid._cos, grid._sin, grid.resolution  # type: ignore[attr-defined]
        rows, cols = grid.shape
        self.flat = grid._flat  # type: ignore[attr-defined]
        self.width = cols + 2
        self.umax, self.vmax = float(cols + 1), float(rows + 1)
        dx, dy = ox - grid.origin[0], oy - grid.origin[1]
        self.u0 = (cg * dx + sg * dy) / r + 1.0
        self.v0 = (cg * dy - sg * dx) / r + 1.0
        self.du = (cg * c + sg * s) / r
        self.dv = (cg * s - sg * c) / r
        self.cells = memoryview(self.flat).cast("B").cast("d")  # scalar reads as Python floats

    def march_one(self, t: float, t_prev: float, du: float, dv: float, margin: float, min_step: float,
                  range_max: float, budget: int) -> tuple[float, float]:
        """The vectorised march of `cast_grid` for one beam, same arithmetic: (last free, first occupied) range
        [m], or (t, inf) if none within range_max or `budget` more samples."""
        cells, width, umax, vmax, u0, v0 = self.cells, self.width, self.umax, self.vmax, self.u0, self.v0
        for _ in range(budget):
            u = min(max(t * du + u0, 0.0), umax)
            v = min(max(t * dv + v0, 0.0), vmax)
            d = cells[int(v) * width + int(u)]
            if d <= 0.0:
                return t_prev, t
            t_next = max(d - margin, min_step) + t
            if t_next > range_max:
                break
            t_prev, t = t, t_next
        return t, math.inf

    def distance(self, t: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """Distance transform [m] at range t along the beams with cell-frame directions (du, dv)."""
        u = t * du
        u += self.u0
        np.maximum(u, 0.0, out=u)                # clip (>= 0 afterwards, so truncation = floor)
        np.minimum(u, self.umax, out=u)
        v = t * dv
        v += self.v0
        np.maximum(v, 0.0, out=v)
        np.minimum(v, self.vmax, out=v)
        k = v.astype(np.intp)
        k *= self.width
        k += u.astype(np.intp)
        return self.flat[k]


def cast_grid(ox: float, oy: float, directions: np.ndarray, grid: OccupancyMap,
              range_max: float = 30.0) -> np.ndarray:
    """Ranges [m] to the first occupied cell by sphere tracing over the distance transform; inf = none."""
    phi = np.asarray(directions, dtype=float)
    n = phi.shape[0]
    res = grid.resolution
    margin = math.sqrt(2.0) * res
    min_step = 0.25 * res
    out = np.full(n, math.inf)
    if grid.is_occupied(np.array([ox]), np.array([oy]))[0]:
        out[:] = 0.0
        return out
    rays = _GridRays(grid, ox, oy, np.cos(phi), np.sin(phi))
    idx = np.arange(n)
    t = np.zeros(n)
    t_prev = np.zeros(n)
    du, dv = rays.du, rays.dv
    lo_all = np.zeros(n)
    hi_all = np.full(n, math.inf)
    for it in range(_MAX_MARCH):
        if idx.shape[0] <= _SCALAR_TAIL:
            for k in range(idx.shape[0]):
                lo_k, hi_k = rays.march_one(float(t[k]), float(t_prev[k]), float(du[k]), float(dv[k]), margin,
                                            min_step, range_max, _MAX_MARCH - it)
                if hi_k < math.inf:
                    lo_all[idx[k]], hi_all[idx[k]] = lo_k, hi_k
            break
        d = rays.distance(t, du, dv)
        hit = d <= 0.0
        if hit.any():
            lo_all[idx[hit]] = t_prev[hit]
            hi_all[idx[hit]] = t[hit]
        d -= margin
        np.maximum(d, min_step, out=d)
        d += t                                   # t_next
        keep = d <= range_max
        keep &= ~hit
        if not keep.any():
            break
        idx, du, dv = idx[keep], du[keep], dv[keep]
        t_prev, t = t[keep], d[keep]
    # bisection between the last free and the first occupied sample, all hit beams at once
    hit = np.isfinite(hi_all)
    lo, hi = lo_all[hit], hi_all[hit]
    duh, dvh = rays.du[hit], rays.dv[hit]
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        occ = rays.distance(mid, duh, dvh) <= 0.0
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
        self._cs = np.vstack([np.cos(self.angles), np.sin(self.angles)])
        self._static: SegmentSet | None = None

    def origin(self, pose: np.ndarray) -> tuple[float, float]:
        """LiDAR position [m] for a rear-axle pose (x, y, theta)."""
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        ct, st = math.cos(th), math.sin(th)
        return x + ct * self.mount_x - st * self.mount_y, y + st * self.mount_x + ct * self.mount_y

    def _static_set(self, segments: np.ndarray) -> SegmentSet:
        if self._static is None or self._static.segments is not segments:
            self._static = SegmentSet(segments)
        return self._static

    def true_ranges(self, pose: np.ndarray, scene, t: float) -> np.ndarray:
        """Noise-free ranges [m] at rear-axle pose (x, y, theta) and time t [s]; inf = no return."""
        ox, oy = self.origin(pose)
        th = float(pose[2])
        rmax = self.config.range_max
        if scene.is_grid:
            r = cast_grid(ox, oy, th + self.angles, scene.static, rmax)
        else:
            r = cast_rotated(ox, oy, th, self._cs, self._static_set(scene.static.segments), rmax)
        if scene.movers:
            movers = scene.mover_segments(t)
            if movers.shape[0]:
                np.minimum(r, cast_rotated(ox, oy, th, self._cs, SegmentSet(movers), rmax), out=r)
        return r

    def measure(self, true_ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Apply noise, range limits and dropouts to noise-free ranges [m]."""
        cfg = self.config
        r = np.array(true_ranges, dtype=float)
        if cfg.noise_std > 0.0:
            finite = np.isfinite(r)
            r[finite] += rng.normal(0.0, cfg.noise_std, int(np.count_nonzero(finite)))
        r[r > cfg.range_max] = math.inf              # (inf stays inf, NaN compares False)
        r[r < cfg.range_min] = -math.inf             # (-inf stays -inf)
        if cfg.dropout_prob > 0.0:
            drop = rng.random(r.shape[0]) < cfg.dropout_prob
            r[drop] = math.nan if cfg.dropout_value == "nan" else math.inf
        return r
