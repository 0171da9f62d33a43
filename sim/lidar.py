"""Simulated planar LiDAR: exact ray casting on segments, ray marching on grids.

Beam i leaves the LiDAR at p = (ox, oy) [m] (the rear-axle pose shifted by the
mount offset vehicle.lidar_x/lidar_y) with world direction
phi_i = theta + angle_min + i * angle_increment [rad], d_i = (cos phi_i, sin phi_i).

Vector worlds (exact): the ray p + t d meets segment a + u e (e = b - a) where

    t = (q x e) / (d x e),   u = (q x d) / (d x e),   q = a - p,   v x w = v_x w_y - v_y w_x

with d x e != 0, t > 0 and 0 <= u <= 1; the range is the smallest such t. The
scan's rotation is folded into per-segment rows: with the laser-frame direction
(cos a_i, sin a_i) and R = R(theta), d x e = (ey, -ex) R (cos a_i, sin a_i) and
q x d = (-qy, qx) R (cos a_i, sin a_i) (no per-step cos/sin of the beams). A
segment whose bounding box lies outside the range_max square around p, or whose
distance from p exceeds range_max, cannot be hit within range_max and is skipped.

* `cast_fan` (what `Lidar` uses; beams a_i = angle_min + i angle_increment): the
  segment, seen from p, covers the arc of directions from atan2(q) to atan2(q + e),
  of signed width atan2(q x e, q . (q + e)) (< pi in magnitude when p is off the
  segment's line); only the beams inside that arc, widened each side by the arc
  ends' error bound plus up to one beam, are intersected. Work ~ segments + (beams x walls a beam crosses), not
  segments x beams. Segments whose line passes within CANDIDATE_LINE_TOL of p
  (the arc is then ill-conditioned) are intersected with every beam.
* `cast_rotated` (any unit directions): every (segment, beam) pair.

Both run the numba kernel `_cast_segments_kernel`. Its (segment, beam) arithmetic
is that of `_cast_rotated_numpy` (one (segments x beams) numpy expression, the
implementation used without numba), so the two agree to rounding (~1e-15 m; numpy's
matrix product may fuse multiply-adds). The arc ends come from a polynomial atan2
(`_atan2_fast`, error < _ATAN2_FAST_ERR), covered by the margin; they only choose
candidates, never a range. `cast_segments_reference` loops beam by beam, segment
by segment.

Occupancy grids (sphere tracing over the distance transform D [m], sim.occupancy):
a point inside cell c is at least D(c) - sqrt(2) res from any occupied cell, so
the ray may advance by max(D(c) - sqrt(2) res, res / 4) without crossing an
occupied cell (up to corner clips thinner than res / 4). When the point lands in
an occupied cell the hit is refined by bisection between the last free and the
occupied sample, _BISECTIONS times (the boundary to res / 4 / 2^6 along the ray).
Beam coordinates live in the padded cell frame of the map (OccupancyMap._flat).
`cast_grid` (world directions) and `cast_grid_rotated` (laser-frame directions
turned by theta, what `Lidar` uses: no per-scan cos/sin) run the numba kernel
`_cast_grid_kernel`: scalar loops, _GRID_BATCH beams marching side by side so that
their chains of dependent steps overlap in the CPU. `_cast_grid_numpy` (used
without numba) marches all beams together with numpy and finishes the last
_SCALAR_TAIL beams one at a time; both do the same per-beam arithmetic and give
bit-identical ranges for the same directions. `cast_grid_reference` marches every
beam in fixed res / 20 steps: slow, obviously right, used to test the fast ones.

Measurement model: range r = true range + N(0, noise_std^2); beams with no
return within range_max give +inf (REP 117); with probability dropout_prob a
beam is a dropout reported as NaN or +inf (`dropout_value`); ranges below
range_min give -inf (REP 117: too close to measure).

numba: every kernel is @njit(cache=True) (`jit_kernel`): compiled on its first call in
a process (about 2.5 s for all of them), or loaded from numba's cache next to this
file (sim/__pycache__; about 0.2 s, mostly numba's own start-up) by every later
process, e.g. each forkserver worker of the suites (importing numba adds ~0.3 s).
Warming the cache once in the parent (sim.bench.warm_up) before starting a pool
keeps the workers from all compiling at once. The measurement model (`Lidar.measure`) and the footprint
clearance (sim.collision) have kernels too. Without numba (it is in the `sim`
extra) the numpy implementations run; USE_NUMBA says which (tests switch it to
compare the two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.models.validation import require_number
from mpc_wall.sim.occupancy import OccupancyMap

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is in the `sim` extra; without it the numpy paths run
    njit = None

#: run the numba kernels (False: the numpy implementations; False when numba is not installed)
USE_NUMBA = njit is not None


def jit_kernel(fn):
    """numba.njit(cache=True) (compiled once, cached in __pycache__; numpy error model: no ZeroDivisionError
    checks), or `fn` unchanged without numba."""
    if njit is None:  # pragma: no cover
        return fn
    return njit(cache=True, nogil=True, error_model="numpy")(fn)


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
#: a world with more segments than this is culled by bounding box before casting (numpy path)
CULL_MIN_SEGMENTS = 48
#: `cast_fan` intersects a segment with every beam when its line passes within this distance of p [m]
CANDIDATE_LINE_TOL = 1e-6


class SegmentSet:
    """Per-world constants of `cast_segments`, computed once per segment array.

    `seg` is the (m, 4) float64 C-contiguous copy the numba kernel reads. For the numpy
    path, rows of `_dm` give d x e = c ey - s ex for a unit direction (c, s); the
    bounding boxes serve the range cull (a segment whose box lies farther than
    range_max from the origin along x or y cannot be hit within range_max); they are
    computed on first use."""

    __slots__ = ("segments", "m", "seg", "_cols")

    def __init__(self, segments: np.ndarray) -> None:
        self.seg = np.array(segments, dtype=float).reshape(-1, 4)  # a writable C copy (one kernel signature)
        self.segments = segments
        self.m = self.seg.shape[0]
        self._cols: tuple[np.ndarray, ...] | None = None

    def _columns(self) -> tuple[np.ndarray, ...]:
        if self._cols is None:
            seg = self.seg
            ax, ay = seg[:, 0].copy(), seg[:, 1].copy()
            ex, ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
            self._cols = (ax, ay, ex, ey,
                          np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2]),
                          np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3]),
                          np.column_stack([ey, -ex]))
        return self._cols

    ax = property(lambda self: self._columns()[0])
    ay = property(lambda self: self._columns()[1])
    ex = property(lambda self: self._columns()[2])
    ey = property(lambda self: self._columns()[3])
    xmin = property(lambda self: self._columns()[4])
    xmax = property(lambda self: self._columns()[5])
    ymin = property(lambda self: self._columns()[6])
    ymax = property(lambda self: self._columns()[7])
    _dm = property(lambda self: self._columns()[8])

    def near(self, ox: float, oy: float, range_max: float) -> np.ndarray | None:
        """Indices of the segments whose bounding box meets the square |x - ox|, |y - oy| <= range_max
        (a superset of those a ray of length range_max can reach); None = all."""
        if self.m <= CULL_MIN_SEGMENTS or not math.isfinite(range_max):
            return None
        keep = (self.xmax >= ox - range_max) & (self.xmin <= ox + range_max)
        keep &= (self.ymax >= oy - range_max) & (self.ymin <= oy + range_max)
        return np.flatnonzero(keep)


#: bound [rad] of |_atan2_fast - atan2| (measured max 1.7e-6 rad over 1e7 directions; kept 3x)
_ATAN2_FAST_ERR = 5e-6


@jit_kernel
def _atan2_fast(y: float, x: float) -> float:
    """atan2(y, x) [rad] to within _ATAN2_FAST_ERR (octant reduction + an odd degree-11 polynomial on [0, 1]),
    2-3x cheaper than libm's; only for choosing candidate beams (never for a range)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    if mx == 0.0:
        return 0.0
    a = min(ax, ay) / mx
    s = a * a
    r = ((((-0.0117212 * s + 0.05265332) * s - 0.11643287) * s + 0.19354346) * s - 0.33262348) * s * a \
        + 0.99997726 * a
    if ay > ax:
        r = 0.5 * math.pi - r
    if x < 0.0:
        r = math.pi - r
    if y < 0.0:
        r = -r
    return r


@jit_kernel
def _beam_hit(ca: float, sa: float, r0: float, r1: float, w0: float, w1: float, tn: float, range_max: float,
              best: float) -> float:
    """min(best, t) if the beam (cos a, sin a) hits the segment at t in (1e-9, range_max], else best; (r0, r1) =
    (ey, -ex) R, (w0, w1) = (-qy, qx) R, tn = q x e (the arithmetic of `_cast_rotated_numpy`)."""
    den = r0 * ca + r1 * sa                                      # d x e
    if den == 0.0:
        return best
    t = tn / den
    if t > 1e-9 and t <= range_max and t < best:
        u = (w0 * ca + w1 * sa) / den                            # (q x d) / (d x e)
        if u >= 0.0 and u <= 1.0:
            return t
    return best


@jit_kernel
def _cast_segments_kernel(ox: float, oy: float, theta: float, cs: np.ndarray, seg: np.ndarray, range_max: float,
                          fan_min: float, fan_inc: float, reset: bool, out: np.ndarray) -> None:
    """Ranges [m] into out (n,) of the beams with laser-frame unit directions cs (2, n) turned by theta [rad], from
    (ox, oy) to the segments seg (m, 4); inf = no hit within range_max. reset: start from inf (else only lower
    what is in out: the min with an earlier cast). fan_inc > 0: cs[:, i] = (cos, sin)(fan_min + i fan_inc), and
    each segment is intersected only with the beams in its arc (with a margin); fan_inc <= 0: with every beam."""
    n = cs.shape[1]
    if reset:
        for i in range(n):
            out[i] = math.inf
    ct = math.cos(theta)
    st = math.sin(theta)
    cull = range_max < math.inf
    reach2 = range_max * range_max * (1.0 + 1e-9) + 1e-18         # squared distance cull, with slack
    tol2 = CANDIDATE_LINE_TOL * CANDIDATE_LINE_TOL
    fan = fan_inc > 0.0
    inv_inc = 1.0 / fan_inc if fan else 0.0
    per_turn = 2.0 * math.pi * inv_inc                            # beam indices per turn
    inv_turn = 1.0 / per_turn if fan else 0.0
    base = theta + fan_min                                        # direction of beam 0
    # margin [beams] each side of the arc: the arc ends' error (2 fast atan2) + 0.01 beam; the indices then
    # reach 0..1 beam further (floor / floor + 1)
    pad = 2.0 * _ATAN2_FAST_ERR * inv_inc + 0.01
    for k in range(seg.shape[0]):
        ax = seg[k, 0]
        ay = seg[k, 1]
        bx = seg[k, 2]
        by = seg[k, 3]
        ex = bx - ax
        ey = by - ay
        ee = ex * ex + ey * ey
        if ee == 0.0:                                             # d x e = 0 for every beam: never hit
            continue
        qx = ax - ox
        qy = ay - oy
        if cull:
            # the numpy path's bounding-box cull (SegmentSet.near), then the distance of p to the segment
            if (max(ax, bx) < ox - range_max or min(ax, bx) > ox + range_max or max(ay, by) < oy - range_max
                    or min(ay, by) > oy + range_max):
                continue
            w = -(qx * ex + qy * ey) / ee
            w = min(max(w, 0.0), 1.0)
            px = qx + w * ex
            py = qy + w * ey
            if px * px + py * py > reach2:
                continue
        tn = qx * ey - qy * ex                                    # q x e
        r0 = ey * ct + (-ex) * st                                 # (ey, -ex) R
        r1 = ey * (-st) + (-ex) * ct
        w0 = (-qy) * ct + qx * st                                 # (-qy, qx) R
        w1 = (-qy) * (-st) + qx * ct
        if fan and tn * tn > tol2 * ee:
            # the arc of directions the segment covers, in beam indices from the first beam (normalised to one
            # turn, [0, per_turn)): from q's direction over the signed angle between q and q + e (|.| < pi)
            sweep = _atan2_fast(tn, qx * (bx - ox) + qy * (by - oy)) * inv_inc
            a0 = (_atan2_fast(qy, qx) - base) * inv_inc
            if sweep < 0.0:
                a0 += sweep
                sweep = -sweep
            a0 -= per_turn * math.floor(a0 * inv_turn)
            for shift in range(-1, 2):
                lo = a0 + shift * per_turn
                i0 = max(int(math.floor(lo - pad)), 0)
                i1 = min(int(math.floor(lo + sweep + pad)) + 1, n - 1)
                for i in range(i0, i1 + 1):
                    out[i] = _beam_hit(cs[0, i], cs[1, i], r0, r1, w0, w1, tn, range_max, out[i])
        else:
            for i in range(n):
                out[i] = _beam_hit(cs[0, i], cs[1, i], r0, r1, w0, w1, tn, range_max, out[i])


def _kernel_segments(segments: np.ndarray | SegmentSet) -> np.ndarray:
    if isinstance(segments, SegmentSet):
        return segments.seg
    return np.array(segments, dtype=float).reshape(-1, 4)


def _cast_rotated_numpy(ox: float, oy: float, theta: float, cs: np.ndarray, ss: SegmentSet,
                        range_max: float = math.inf) -> np.ndarray:
    """`cast_rotated` as one (segments x beams) numpy expression (the path without numba).

    The world directions (c, s) = R(theta) (cos a, sin a) enter only linearly, so every (segment, beam)
    quantity comes out of one (2m, 2) x (2, n) product: rows (ey, -ex) R give d x e, rows (-qy, qx) R
    give q x d; worlds with more than CULL_MIN_SEGMENTS segments are first culled by bounding box."""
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


def cast_rotated(ox: float, oy: float, theta: float, cs: np.ndarray, ss: SegmentSet | np.ndarray,
                 range_max: float = math.inf) -> np.ndarray:
    """Exact ranges [m] of beams with laser-frame unit directions cs = [[cos a_i], [sin a_i]] (2, n), turned by
    theta [rad], from (ox, oy) to the segments of `ss` (a SegmentSet or an (m, 4) array); inf = no hit within
    range_max. Every (segment, beam) pair: t = (q x e) / (d x e), u = (q x d) / (d x e) as in
    `cast_segments_reference`, with d x e and q x d from the rotated rows (ey, -ex) R, (-qy, qx) R."""
    if not USE_NUMBA:
        return _cast_rotated_numpy(ox, oy, theta, cs, ss if isinstance(ss, SegmentSet) else SegmentSet(ss),
                                   range_max)
    cs = np.ascontiguousarray(cs, dtype=float)
    out = np.empty(cs.shape[1])
    _cast_segments_kernel(float(ox), float(oy), float(theta), cs, _kernel_segments(ss), float(range_max), 0.0,
                          0.0, True, out)
    return out


def cast_fan(ox: float, oy: float, theta: float, cs: np.ndarray, angle_min: float, angle_increment: float,
             ss: SegmentSet | np.ndarray, range_max: float = math.inf, out: np.ndarray | None = None) -> np.ndarray:
    """`cast_rotated` for an evenly spaced fan: cs[:, i] = (cos a_i, sin a_i) with a_i = angle_min + i
    angle_increment (angle_increment > 0; as `Lidar` builds them). Each segment is intersected only with
    the beams in the arc it covers seen from (ox, oy) (with a margin); the same ranges.
    out: an (n,) array holding earlier ranges to lower in place (the min with them), returned; None = new."""
    if not angle_increment > 0.0:
        raise ValueError(f"cast_fan: angle_increment must be > 0, got {angle_increment!r}")
    if not USE_NUMBA:
        r = _cast_rotated_numpy(ox, oy, theta, cs, ss if isinstance(ss, SegmentSet) else SegmentSet(ss), range_max)
        if out is None:
            return r
        np.minimum(out, r, out=out)
        return out
    cs = np.ascontiguousarray(cs, dtype=float)
    reset = out is None
    if reset:
        out = np.empty(cs.shape[1])
    _cast_segments_kernel(float(ox), float(oy), float(theta), cs, _kernel_segments(ss), float(range_max),
                          float(angle_min), float(angle_increment), reset, out)
    return out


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
_SCALAR_TAIL = 16  # numpy path: march the last few (grazing) beams one at a time (a numpy pass costs ~15 us)


#: beams marched side by side in `_cast_grid_kernel` (independent dependency chains overlap in the CPU)
_GRID_BATCH = 8


@jit_kernel
def _cast_grid_kernel(ox: float, oy: float, ct: float, st: float, cs: np.ndarray, flat: np.ndarray,
                      occupied: np.ndarray, origin_x: float, origin_y: float, cg: float, sg: float, res: float,
                      range_max: float, max_march: int, bisections: int, out: np.ndarray) -> None:
    """Sphere tracing of `cast_grid` for the beams with unit directions cs (2, n) turned by theta (ct, st =
    cos, sin theta), ranges into out (n,); inf = none within range_max. The per-beam arithmetic of
    `_cast_grid_numpy` (padded cell frame, OccupancyMap._flat); _GRID_BATCH beams march side by side (each step
    of a beam is a chain of dependent operations ending in a memory read; several chains overlap)."""
    rows, cols = occupied.shape
    n = cs.shape[1]
    dx = ox - origin_x
    dy = oy - origin_y
    # OccupancyMap.is_occupied of the origin: outside the map or in an occupied / unknown cell -> all ranges 0
    gi = math.floor((cg * dx + sg * dy) / res)
    gj = math.floor((-sg * dx + cg * dy) / res)
    if gi < 0 or gi >= cols or gj < 0 or gj >= rows or occupied[gj, gi]:
        for i in range(n):
            out[i] = 0.0
        return
    width = cols + 2
    umax = float(cols + 1)
    vmax = float(rows + 1)
    u0 = (cg * dx + sg * dy) / res + 1.0
    v0 = (cg * dy - sg * dx) / res + 1.0
    margin = math.sqrt(2.0) * res
    min_step = 0.25 * res
    nbatch = _GRID_BATCH
    du = np.empty(nbatch)
    dv = np.empty(nbatch)
    t = np.empty(nbatch)
    t_prev = np.empty(nbatch)
    state = np.empty(nbatch, np.int64)                       # 0 marching, 1 hit, 2 no hit
    for i0 in range(0, n, nbatch):
        nb = min(nbatch, n - i0)
        for j in range(nb):
            c = ct * cs[0, i0 + j] - st * cs[1, i0 + j]       # world direction
            s = st * cs[0, i0 + j] + ct * cs[1, i0 + j]
            du[j] = (cg * c + sg * s) / res                   # cell-frame direction [cells / m]
            dv[j] = (cg * s - sg * c) / res
            t[j] = 0.0
            t_prev[j] = 0.0
            state[j] = 0
        left = nb
        for _ in range(max_march):
            for j in range(nb):
                if state[j] != 0:
                    continue
                tj = t[j]
                u = min(max(tj * du[j] + u0, 0.0), umax)
                v = min(max(tj * dv[j] + v0, 0.0), vmax)
                d = flat[int(v) * width + int(u)]
                if d <= 0.0:
                    state[j] = 1
                    left -= 1
                    continue
                t_next = max(d - margin, min_step) + tj
                if t_next > range_max:
                    state[j] = 2
                    left -= 1
                    continue
                t_prev[j] = tj
                t[j] = t_next
            if left == 0:
                break
        # bisection between the last free (t_prev) and the first occupied (t) sample
        for _ in range(bisections):
            for j in range(nb):
                if state[j] != 1:
                    continue
                mid = 0.5 * (t_prev[j] + t[j])
                u = min(max(mid * du[j] + u0, 0.0), umax)
                v = min(max(mid * dv[j] + v0, 0.0), vmax)
                if flat[int(v) * width + int(u)] <= 0.0:
                    t[j] = mid
                else:
                    t_prev[j] = mid
        for j in range(nb):
            out[i0 + j] = t[j] if state[j] == 1 and t[j] <= range_max else math.inf


def _grid_kernel_call(ox: float, oy: float, ct: float, st: float, cs: np.ndarray, grid: OccupancyMap,
                      range_max: float) -> np.ndarray:
    out = np.empty(cs.shape[1])
    _cast_grid_kernel(float(ox), float(oy), ct, st, cs, grid._flat, grid.occupied,  # type: ignore[attr-defined]
                      grid.origin[0], grid.origin[1], grid._cos, grid._sin,  # type: ignore[attr-defined]
                      float(grid.resolution), float(range_max), _MAX_MARCH, _BISECTIONS, out)
    return out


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
        """The vectorised march of `_cast_grid_numpy` for one beam, same arithmetic: (last free, first occupied)
        range [m], or (t, inf) if none within range_max or `budget` more samples."""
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
    if not USE_NUMBA:
        return _cast_grid_numpy(ox, oy, directions, grid, range_max)
    phi = np.asarray(directions, dtype=float).reshape(-1)
    cs = np.empty((2, phi.shape[0]))
    np.cos(phi, out=cs[0])
    np.sin(phi, out=cs[1])
    return _grid_kernel_call(ox, oy, 1.0, 0.0, cs, grid, range_max)     # R(0) (c, s) = (c, s) exactly


def cast_grid_rotated(ox: float, oy: float, theta: float, cs: np.ndarray, grid: OccupancyMap,
                      range_max: float = 30.0) -> np.ndarray:
    """`cast_grid` for the beams with laser-frame unit directions cs (2, n) turned by theta [rad] (what `Lidar`
    uses: no per-scan cos/sin of the beams; the world directions differ from cos/sin(theta + a) by rounding)."""
    if not USE_NUMBA:
        ct, st = math.cos(theta), math.sin(theta)
        return _cast_grid_numpy(ox, oy, np.arctan2(st * cs[0] + ct * cs[1], ct * cs[0] - st * cs[1]), grid,
                                range_max)
    return _grid_kernel_call(ox, oy, math.cos(theta), math.sin(theta), np.ascontiguousarray(cs, dtype=float),
                             grid, range_max)


def _cast_grid_numpy(ox: float, oy: float, directions: np.ndarray, grid: OccupancyMap,
                     range_max: float = 30.0) -> np.ndarray:
    """`cast_grid` with all beams marching together in numpy (the path without numba). Once at most _SCALAR_TAIL
    beams are left (rays grazing a wall need many short steps) they finish one at a time in scalar code with the
    same arithmetic, since a numpy pass costs the same for 1 beam as for 100."""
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
        self._cs = np.ascontiguousarray(np.vstack([np.cos(self.angles), np.sin(self.angles)]))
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
        cfg = self.config
        if scene.is_grid:
            r = cast_grid_rotated(ox, oy, th, self._cs, scene.static, rmax)
        else:
            r = cast_fan(ox, oy, th, self._cs, cfg.angle_min, cfg.angle_increment,
                         self._static_set(scene.static.segments), rmax)
        if scene.movers:
            movers = scene.mover_segments(t)
            if movers.shape[0]:
                cast_fan(ox, oy, th, self._cs, cfg.angle_min, cfg.angle_increment, movers, rmax, out=r)
        return r

    def measure(self, true_ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Apply noise, range limits and dropouts to noise-free ranges [m]."""
        cfg = self.config
        r = np.array(true_ranges, dtype=float)
        if USE_NUMBA and r.ndim == 1:
            # the same random draws in the same order as the numpy path below, applied in one pass
            noise = rng.normal(0.0, cfg.noise_std, _count_finite(r)) if cfg.noise_std > 0.0 else _NO_DRAWS
            drop = rng.random(r.shape[0]) if cfg.dropout_prob > 0.0 else _NO_DRAWS
            _measure_kernel(r, noise, drop, cfg.range_min, cfg.range_max, cfg.dropout_prob,
                            math.nan if cfg.dropout_value == "nan" else math.inf)
            return r
        if cfg.noise_std > 0.0:
            finite = np.isfinite(r)
            r[finite] += rng.normal(0.0, cfg.noise_std, int(np.count_nonzero(finite)))
        r[r > cfg.range_max] = math.inf              # (inf stays inf, NaN compares False)
        r[r < cfg.range_min] = -math.inf             # (-inf stays -inf)
        if cfg.dropout_prob > 0.0:
            drop = rng.random(r.shape[0]) < cfg.dropout_prob
            r[drop] = math.nan if cfg.dropout_value == "nan" else math.inf
        return r


_NO_DRAWS = np.zeros(0)


@jit_kernel
def _count_finite(r: np.ndarray) -> int:
    k = 0
    for i in range(r.shape[0]):
        if math.isfinite(r[i]):
            k += 1
    return k


@jit_kernel
def _measure_kernel(r: np.ndarray, noise: np.ndarray, drop: np.ndarray, range_min: float, range_max: float,
                    dropout_prob: float, dropout_value: float) -> None:
    """`Lidar.measure` in place: noise[k] added to the k-th finite range (none if noise is empty), > range_max ->
    inf, < range_min -> -inf, drop[i] < dropout_prob -> dropout_value (none if drop is empty)."""
    k = 0
    for i in range(r.shape[0]):
        v = r[i]
        if noise.shape[0] and math.isfinite(v):
            v += noise[k]
            k += 1
        if v > range_max:
            v = math.inf
        if v < range_min:
            v = -math.inf
        if drop.shape[0] and drop[i] < dropout_prob:
            v = dropout_value
        r[i] = v
