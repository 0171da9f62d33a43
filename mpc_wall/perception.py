"""Perception: one scan -> the followed side wall and the wall ahead.

Laser frame (origin at the LiDAR, x forward, y left). A side wall is the line
y = m x + b. Its perpendicular distance from the LiDAR and its angle relative
to the car's heading are

    distance = |b| / sqrt(1 + m^2)   [m]        (the seed report's m^2 - 1 is a slip)
    angle    = atan(m)               [rad]

Driving forward at speed v along x, the distance to the wall changes at

    d(distance)/dt = sign(b) v m / sqrt(1 + m^2)   [m/s]

(the report gives +v m / sqrt(1 + m^2) for a wall on the right; for a right
wall b < 0 and a positive slope brings the wall closer, so the sign is minus).

Side fit (the seed's): beams on the followed side (side +1 = left, -1 = right)
within a sector, with range <= max(range_cut_factor * desired, min_fit_range),
fitted by least squares with residual weights 1/R (np.polyfit(x, y, 1, w=1/R)).
The robust default first finds the dominant line by a deterministic RANSAC
over point pairs (perpendicular residuals), then runs the same weighted fit on
its inliers: a doorway, a chair leg or a person next to the wall drop out.
A dominant line steeper than max_wall_angle is not a wall to follow: past an
outside corner it is the far wall of the new corridor, close to an inside corner
the wall ahead, which then outweighs the followed wall in the sector: the fit is
repeated on the points off that line, and kept if the steep line lies on the
car's side of it and does not go on beyond it (an inside corner; past an outside
corner or across a junction the rest is the old wall's tail behind the car).

Wall tracking (PerceptionConfig.track_wall): the previous scan's wall, moved into
the current laser frame by the car's motion since (WallEstimate.moved), is a prior.
When the fresh fit is invalid, or is a different line roughly parallel to the
prior (|angle change| <= track_max_angle, distance change > track_gate: the back
wall of an alcove, a recessed door), the prior's line is kept if it still has
>= min_points inliers AHEAD of the LiDAR (x >= 0, looked for up to track_range,
beyond the fit's range cut): the wall continues past the recess, so the recess is
not the wall to follow. A wall that really steps in or
out has no points ahead on the old line, and a corner's new wall is not parallel
to the old one: both switch as before.

Front wall: beams within +-front_half_angle of the heading, up to
front_range [m], fitted robustly in normal form n . p = c; it counts as a wall
ahead when it faces the car (|angle of n| <= max_front_obliquity). Its
distance ahead along the heading is c / n_x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mpc_wall.models.lidar import Scan
from mpc_wall.models.validation import require_number

FIT_METHODS = ("robust", "lstsq")


@dataclass(frozen=True)
class PerceptionConfig:
    """Wall-fit parameters.

    Attributes:
        method: "robust" (RANSAC + weighted LS, default) or "lstsq" (the seed's fit).
        sector_min: start of the side sector, from the heading towards the side [rad].
        sector_max: end of the side sector [rad] (> pi/2 looks behind the LiDAR).
        range_cut_factor: side points farther than factor x desired distance are dropped.
        min_fit_range: ... but the cut is never below this range [m].
        min_points: fewest inliers for a valid wall.
        inlier_threshold: RANSAC inlier band, perpendicular [m].
        max_residual: weighted RMS residual above which the wall is not trusted [m].
        max_wall_angle: a side fit steeper than this relative to the heading is not a wall to
            follow (it is the far wall of a corridor that bends, seen past an outside corner) [rad].
        front_half_angle: half-width of the front-wall sector [rad].
        front_range: farthest range considered for the wall ahead [m].
        max_front_obliquity: largest angle between the front wall's normal and the heading [rad].
        range_max: beams beyond this are dropouts [m].
        track_wall: keep following the previous scan's wall past a recess (see the module docstring).
        track_gate: band around the prior wall line for its inliers, and the distance change above which
            a parallel fresh fit counts as a different line [m].
        track_max_angle: largest angle between the fresh fit and the prior for them to count as
            parallel lines (a recess) rather than a corner [rad].
        track_max_age: a prior older than this (stamp difference) is not used [s].
        track_range: the prior's wall is looked for up to this range (or the side fit's range cut,
            if larger) [m]: past a recess the wall resumes beyond the cut.
    """

    method: str = "robust"
    sector_min: float = math.radians(10.0)
    sector_max: float = math.radians(135.0)
    range_cut_factor: float = 2.0
    min_fit_range: float = 1.0
    min_points: int = 5
    inlier_threshold: float = 0.05
    max_residual: float = 0.10
    max_wall_angle: float = math.radians(60.0)
    front_half_angle: float = math.radians(30.0)
    front_range: float = 6.0
    max_front_obliquity: float = math.radians(60.0)
    range_max: float = 30.0
    track_wall: bool = True
    track_gate: float = 0.15
    track_max_angle: float = math.radians(15.0)
    track_max_age: float = 0.25
    track_range: float = 4.0

    def __post_init__(self) -> None:
        if self.method not in FIT_METHODS:
            raise ValueError(f"PerceptionConfig.method must be one of {FIT_METHODS}, got {self.method!r}")
        for name in ("sector_min", "sector_max", "range_cut_factor", "min_fit_range", "inlier_threshold",
                     "max_residual", "max_wall_angle", "front_half_angle", "front_range", "max_front_obliquity", "range_max",
                     "track_gate", "track_max_angle", "track_max_age", "track_range"):
            require_number("PerceptionConfig", name, getattr(self, name), minimum=0.0)
        if not self.sector_min < self.sector_max <= math.pi:
            raise ValueError("PerceptionConfig.sector_min < sector_max <= pi required")
        if not isinstance(self.min_points, int) or self.min_points < 2:
            raise ValueError("PerceptionConfig.min_points must be an int >= 2")
        for name in ("inlier_threshold", "max_residual", "range_cut_factor", "front_range", "range_max", "track_gate",
                     "track_range"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"PerceptionConfig.{name} must be > 0")
        if not 0.0 < self.max_wall_angle <= math.pi / 2:
            raise ValueError("PerceptionConfig.max_wall_angle must be in (0, pi/2]")
        if not 0.0 < self.front_half_angle < math.pi / 2:
            raise ValueError("PerceptionConfig.front_half_angle must be in (0, pi/2)")
        if not isinstance(self.track_wall, bool):
            raise ValueError("PerceptionConfig.track_wall must be a bool")
        if not self.track_max_angle < math.pi / 2:
            raise ValueError("PerceptionConfig.track_max_angle must be < pi/2")


@dataclass(frozen=True)
class WallEstimate:
    """The followed wall, y = slope x + intercept in the laser frame.

    Attributes:
        valid: enough consistent points were found.
        side: +1 left, -1 right (the side searched).
        slope: m [-]. intercept: b [m].
        distance: perpendicular distance LiDAR -> wall [m] (nan if invalid).
        angle: wall direction relative to the heading, atan(m) [rad].
        n_points: inliers used in the fit.
        residual: weighted RMS perpendicular residual of the inliers [m].
        inlier_fraction: inliers / candidate points.
    """

    valid: bool
    side: int
    slope: float = 0.0
    intercept: float = 0.0
    distance: float = math.nan
    angle: float = 0.0
    n_points: int = 0
    residual: float = math.nan
    inlier_fraction: float = 0.0

    def distance_rate(self, speed: float) -> float:
        """d(distance)/dt when driving straight at speed [m/s] -> [m/s]."""
        if not self.valid:
            return 0.0
        m = self.slope
        return math.copysign(1.0, self.intercept) * speed * m / math.sqrt(1.0 + m * m)

    def signed_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance [m] of laser-frame points to the wall, positive on the car's side."""
        m, b = self.slope, self.intercept
        return math.copysign(1.0, b) * (b + m * np.asarray(x) - np.asarray(y)) / math.sqrt(1.0 + m * m)

    def moved(self, dx: float, dy: float, dtheta: float) -> WallEstimate:
        """The same wall seen from a laser frame moved by (dx, dy) [m] (in this frame) and turned by dtheta [rad].

        With n . p = c the wall in this frame and p = R(dtheta) p' + (dx, dy), the wall in the new
        frame is (R^T n) . p' = c - n . (dx, dy). Invalid (valid=False) if the wall is not a
        function y(x) in the new frame or has left the side.
        """
        if not self.valid:
            return self
        root = math.sqrt(1.0 + self.slope * self.slope)
        nx, ny, c = -self.slope / root, 1.0 / root, self.intercept / root
        cs, sn = math.cos(dtheta), math.sin(dtheta)
        nx2, ny2 = cs * nx + sn * ny, -sn * nx + cs * ny
        c2 = c - (nx * dx + ny * dy)
        if abs(ny2) < 1e-6:
            return replace(self, valid=False)
        m, b = -nx2 / ny2, c2 / ny2
        if not (math.isfinite(m) and math.isfinite(b)) or b * self.side <= 0.0:
            return replace(self, valid=False)
        root = math.sqrt(1.0 + m * m)
        return replace(self, slope=m, intercept=b, distance=abs(b) / root, angle=math.atan(m))


@dataclass(frozen=True)
class FrontWall:
    """The wall ahead, n . p = c in the laser frame (n unit, pointing away from the car).

    Attributes:
        valid: a wall facing the car was found.
        normal_x, normal_y: unit normal n [-].
        offset: c = distance LiDAR -> wall line [m] (nan if invalid).
        distance_ahead: where the heading ray meets the wall, c / n_x [m].
        n_points: inliers used.
    """

    valid: bool
    normal_x: float = 1.0
    normal_y: float = 0.0
    offset: float = math.nan
    distance_ahead: float = math.inf
    n_points: int = 0


def weighted_line_lstsq(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """np.polyfit(x, y, 1, w=w) in closed form: minimises sum (w (y - m x - b))^2 -> (m, b).

    Centred moments from dot products (a handful of BLAS calls: this is on the per-scan path).
    """
    W = w * w
    sw = float(W.sum())
    Wx = W * x
    mx = float(Wx.sum()) / sw
    my = float(W @ y) / sw
    sxx = float(Wx @ x) - sw * mx * mx
    if sxx <= 1e-12 * sw * max(1.0, mx * mx):
        return math.inf, math.nan
    m = (float(Wx @ y) - sw * mx * my) / sxx
    return m, my - m * mx


def weighted_line_tls(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """Weighted total least squares line in normal form -> (n_x, n_y, c), n . p = c."""
    sw = float(w.sum())
    wx = w * x
    wy = w * y
    mx = float(wx.sum()) / sw
    my = float(wy.sum()) / sw
    sxx = float(wx @ x) - sw * mx * mx
    syy = float(wy @ y) - sw * my * my
    sxy = float(wx @ y) - sw * mx * my
    phi = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # direction of the line
    nx, ny = -math.sin(phi), math.cos(phi)
    return nx, ny, nx * mx + ny * my


# Deterministic RANSAC hypotheses: pairs (i, j) as fractions of the point count.
_PAIR_FRACTIONS = np.array(
    [(a, a + s) for s in (0.15, 0.3, 0.5, 0.8) for a in np.linspace(0.0, 1.0 - s, 6)], dtype=float
)


_SCORE_POINTS = 64


def ransac_inliers(x: np.ndarray, y: np.ndarray, threshold: float) -> np.ndarray:
    """Boolean inlier mask of the dominant line among points ordered along the scan."""
    n = x.shape[0]
    idx = (_PAIR_FRACTIONS * (n - 1) + 0.5).astype(np.intp)
    i, j = idx[:, 0], idx[:, 1]
    keep = i != j
    i, j = i[keep], j[keep]
    dx = x[j] - x[i]
    dy = y[j] - y[i]
    norm = np.hypot(dx, dy)
    good = norm > 1e-6
    i, dx, dy, norm = i[good], dx[good], dy[good], norm[good]
    if i.size == 0:
        return np.ones(n, dtype=bool)
    nx = -dy / norm
    ny = dx / norm
    c = nx * x[i] + ny * y[i]
    # score the hypotheses on at most ~_SCORE_POINTS points (evenly strided), then
    # return the winner's inliers among all points
    step = max(1, n // _SCORE_POINTS)
    xs, ys = x[::step], y[::step]
    resid = np.abs(np.outer(nx, xs) + np.outer(ny, ys) - c[:, None])  # (hypotheses, points)
    best = int(np.argmax((resid <= threshold).sum(axis=1)))
    return np.abs(nx[best] * x + ny[best] * y - c[best]) <= threshold


def sector_slice(scan: Scan, lo: float, hi: float) -> slice:
    """Beams with lo <= angle <= hi [rad] (Scan angles ascend): a slice, no mask."""
    a = scan.angles
    return slice(int(a.searchsorted(lo, "left")), int(a.searchsorted(hi, "right")))


def fit_side_wall(scan: Scan, side: int, desired_distance: float, config: PerceptionConfig,
                  prior: WallEstimate | None = None) -> WallEstimate:
    """Fit the followed wall on side +1 (left) / -1 (right).

    prior: the previous scan's wall in this scan's laser frame (WallEstimate.moved), or None;
    used only with config.track_wall (see the module docstring).
    """
    if side > 0:
        sector = sector_slice(scan, config.sector_min, config.sector_max)
    else:
        sector = sector_slice(scan, -config.sector_max, -config.sector_min)
    cut = max(config.range_cut_factor * desired_distance, config.min_fit_range)
    rs = scan.ranges[sector]
    near = rs <= cut
    x = scan.x[sector][near]
    y = scan.y[sector][near]
    r = rs[near]
    n_cand = int(r.shape[0])
    fresh = (WallEstimate(valid=False, side=side, n_points=n_cand) if n_cand < config.min_points
             else _fit_fresh(x, y, 1.0 / r, side, config))
    if not fresh.valid and fresh.n_points >= config.min_points and abs(fresh.angle) > config.max_wall_angle:
        # the sector's dominant line is too steep to follow. Close to an inside corner it is the wall ahead and
        # the followed wall is among the other points; the wall ahead then lies on the car's side of it. Past
        # an outside corner it is the wall's continuation round the corner, beyond the old line (whose tail
        # behind the car must not be followed again): no wall.
        rest = np.abs(fresh.signed_distance(x, y)) > config.inlier_threshold
        if np.count_nonzero(rest) >= config.min_points:
            second = _fit_fresh(x[rest], y[rest], 1.0 / r[rest], side, config)
            if second.valid:
                sd = second.signed_distance(x[~rest], y[~rest])
                thr = config.inlier_threshold
                # an inside corner's wall ahead is on the car's side and ends at the followed wall; a far wall
                # across a junction goes on beyond the refitted line
                if float(np.median(sd)) > thr and np.count_nonzero(sd < -thr) < config.min_points:
                    fresh = second
    if prior is None or not config.track_wall or not prior.valid or prior.side != side:
        return fresh
    if fresh.valid:
        if abs(fresh.angle - prior.angle) > config.track_max_angle:
            return fresh  # a corner's new wall, not a recess
        if abs(fresh.distance - prior.distance) <= config.track_gate:
            return fresh  # the same wall
    far = rs <= max(cut, config.track_range)
    rf = rs[far]
    tracked = _fit_tracked(scan.x[sector][far], scan.y[sector][far], 1.0 / rf, side, prior, config)
    return tracked if tracked is not None else fresh


def _fit_fresh(x: np.ndarray, y: np.ndarray, w: np.ndarray, side: int, config: PerceptionConfig) -> WallEstimate:
    """The scan's own dominant wall among the candidate points (no prior)."""
    n_cand = int(x.shape[0])
    thr = config.inlier_threshold
    m, b = weighted_line_lstsq(x, y, w)
    inl = None
    if config.method == "lstsq":
        inl = np.ones(n_cand, dtype=bool)
    elif math.isfinite(m):
        root = math.sqrt(1.0 + m * m)
        resid = np.abs(m * x + b - y)
        if float(resid.max()) <= thr * root:
            inl = np.ones(n_cand, dtype=bool)  # a clean wall: every point is an inlier already
    if inl is None:
        inl = ransac_inliers(x, y, thr)
        if np.count_nonzero(inl) < config.min_points:
            return WallEstimate(valid=False, side=side, n_points=int(np.count_nonzero(inl)))
        m, b = weighted_line_lstsq(x[inl], y[inl], w[inl])
        if math.isfinite(m):
            # one refinement: inliers of the refined line
            inl2 = np.abs(m * x + b - y) <= thr * math.sqrt(1.0 + m * m)
            if np.count_nonzero(inl2) >= config.min_points:
                inl = inl2
                m, b = weighted_line_lstsq(x[inl], y[inl], w[inl])
    return _estimate(x, y, w, inl, m, b, side, config)


def _fit_tracked(x: np.ndarray, y: np.ndarray, w: np.ndarray, side: int, prior: WallEstimate,
                 config: PerceptionConfig) -> WallEstimate | None:
    """The prior's wall refitted on this scan (the robust fit of the points within track_gate of it),
    or None if it has fewer than min_points inliers ahead of the LiDAR."""
    band = np.abs(prior.signed_distance(x, y)) <= config.track_gate
    if np.count_nonzero(band & (x >= 0.0)) < config.min_points:
        return None
    xb, yb = x[band], y[band]
    est = _fit_fresh(xb, yb, w[band], side, config)
    if not est.valid:
        return None
    on_line = np.abs(est.signed_distance(xb, yb)) <= config.inlier_threshold
    return est if np.count_nonzero(on_line & (xb >= 0.0)) >= config.min_points else None


def _estimate(x: np.ndarray, y: np.ndarray, w: np.ndarray, inl: np.ndarray, m: float, b: float, side: int,
              config: PerceptionConfig) -> WallEstimate:
    """WallEstimate of the line y = m x + b fitted on the inliers `inl` of the candidates (x, y, weights w)."""
    n_cand = int(x.shape[0])
    n_in = int(np.count_nonzero(inl))
    if not (math.isfinite(m) and math.isfinite(b)) or b * side <= 0.0:
        return WallEstimate(valid=False, side=side, n_points=n_in)
    root = math.sqrt(1.0 + m * m)
    if n_in == n_cand:
        xi, yi, wi = x, y, w
    else:
        xi, yi, wi = x[inl], y[inl], w[inl]
    resid = (m * xi + b - yi) / root
    rms = math.sqrt(float((wi * resid) @ resid) / float(wi.sum()))
    angle = math.atan(m)
    valid = n_in >= config.min_points and rms <= config.max_residual and abs(angle) <= config.max_wall_angle
    return WallEstimate(
        valid=valid,
        side=side,
        slope=m,
        intercept=b,
        distance=abs(b) / root,
        angle=angle,
        n_points=n_in,
        residual=rms,
        inlier_fraction=n_in / n_cand,
    )


def detect_front_wall(scan: Scan, config: PerceptionConfig) -> FrontWall:
    """Find a wall ahead (a sharp inside corner) in the forward sector."""
    sector = sector_slice(scan, -config.front_half_angle, config.front_half_angle)
    r = scan.ranges[sector]
    near = r <= config.front_range
    x = scan.x[sector][near]
    y = scan.y[sector][near]
    r = r[near]
    if x.shape[0] < config.min_points:
        return FrontWall(valid=False, n_points=int(x.shape[0]))
    w = 1.0 / np.maximum(r, 0.05)
    thr = config.inlier_threshold
    cos_max = math.cos(config.max_front_obliquity)
    # fast path: everything ahead is one wall facing the car
    nx, ny, c = weighted_line_tls(x, y, w)
    if c < 0.0:
        nx, ny, c = -nx, -ny, -c
    if float(np.abs(nx * x + ny * y - c).max()) <= thr:
        if nx >= cos_max and c > 0.0:
            return FrontWall(valid=True, normal_x=nx, normal_y=ny, offset=c, distance_ahead=c / nx,
                             n_points=int(x.shape[0]))
        return FrontWall(valid=False, n_points=0)  # one line, and it does not face the car
    # sequential RANSAC: the side walls also reach into the sector; skip lines
    # that do not face the car and look again among the remaining points
    for _ in range(3):
        if x.shape[0] < config.min_points:
            break
        inl = ransac_inliers(x, y, thr)
        n_in = int(np.count_nonzero(inl))
        if n_in < config.min_points:
            break
        nx, ny, c = weighted_line_tls(x[inl], y[inl], w[inl])
        if c < 0.0:
            nx, ny, c = -nx, -ny, -c
        if nx >= cos_max and c > 0.0:
            return FrontWall(valid=True, normal_x=nx, normal_y=ny, offset=c, distance_ahead=c / nx, n_points=n_in)
        out = ~inl
        x, y, w = x[out], y[out], w[out]
    return FrontWall(valid=False, n_points=0)
