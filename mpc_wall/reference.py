r"""Reference path: the path at the desired distance d from the followed wall, from one scan.

Frame: the laser frame of the scan (origin at the LiDAR, x forward, y left) [m]; side +1 = wall on
the left, -1 = on the right. The path is where the LiDAR should go (the desired distance is
LiDAR-to-wall, the seed's / MIT grader's convention). All settings: config.ReferenceConfig;
tol = min(clearance_tolerance, d / 2).

1. Outline. The valid returns p_k (ascending beam angle a_k, range r_k) within max_range + 2 d form
   surfaces separated by depth jumps. Consecutive returns (chord c = |p_{k+1} - p_k|, angular gap
   g = a_{k+1} - a_k, nearer range r_n, inc = the smallest gap) are a jump when c > jump_distance and

       r_n g < c cos(max_incidence)   (the chord runs within 90 deg - max_incidence of the beam: a
                                       surface seen that obliquely is indistinguishable from an occlusion)
    or g > 3.5 inc, or returns beyond max_range + 2 d lie between them  (beams without a usable return).

   Each surface's polyline is resampled at spacing h = min(point_spacing, sqrt(8 (d - tol) 1 cm)) (a
   sparse scan is densified, a dense one thinned; on a smooth wall the samples are then within
   h^2 / (8 (d - tol)) = 1 cm of the polyline, as seen from an offset point).
2-4 W. The walk (ReferenceConfig.method "walk"; the default is "offsets", 2-4 below): the path is the level set at
   distance d from the followed wall's returns, traced from the car. The outline here is the returns themselves
   (the resampled samples cut a sharp corner by up to h / 2) joined by chords: consecutive returns of one surface,
   and the two sides of a depth jump where the nearer surface goes on (its far side on its line ahead: a wall seen
   at grazing incidence; not where it ends: a wall end is rounded at d); plus the virtual walls' samples of
   bridged gaps (below). Each return faces along its surface's normal towards the sensor (the chord between the
   points FACING_BASE either side along the surface).
   Start: the followed side's sample p (side * bearing in [0, sector_max], range <= max_range) nearest to the rear
   axle R among those where the walk leads forward (the surface's tangent there, from the samples either side,
   oriented with the wall on `side`, has x > 0; none: the nearest), q_0 = p + d (R - p) / |R - p|.
   Step (h_w = `spacing`): g is the unit vector from the nearest outline point f (on the nearest return's chords)
   to q, w = -g the direction to the wall; the next point is q + h_w t, t = side (-g_y, g_x) (the wall on `side`
   of the direction of travel), projected back onto the level set, q <- q + (d - |q - f|) g, up to
   WALK_PROJECTIONS times, against the returns r on the wall's side of the walk, (r - q) . w >= -h_w / 4, that do
   not face the followed wall (n_r . w <= FACING_MAX): the far wall of a corridor narrower than 2 d, or the outer
   wall of a bend rising ahead of the walk, does not push it (the path stays at d from the followed wall); the
   followed wall, a wall ahead at an inside corner, a pillar or a plate on the wall do. Where the step came closer
   than d to a feature by more than TURN_VIOLATION h_w (an inside corner: the wall ahead), that feature's g sets
   the next direction (the walk turns along it). While the walk rounds one point (f at a return, not on a chord: a
   wall end, a corner) w stays that of the surface it came along and the point stays eligible, so that a wall
   coming into view beyond an occluder counts (a virtual wall's samples and lone returns have no chords: walking
   along them counts as rounding too); instead of the w-facing rule, a return facing the rounded point itself (n_r
   . (f - r) / |f - r| > FACING_MAX) is the far wall of the branch beyond it (a corridor turning towards the
   followed side, narrower than 2 d) and does not count. Outside corners and wall ends are thus rounded at radius
   d (the level set of a point is a circle), gaps narrower than 2 d are crossed with a shallow dip, protrusions
   and clutter are walked round: one mechanism, no links or joins.
   A projection that lands farther than 2 h_w from the last point (the walk went on along one wall's offset into a
   pocket where another feature, across the walk until then, is closer than d: the tip of a plate at an acute
   angle to the wall) drops the walked points within d - h_w / 4 of that feature and goes on from there (at most
   MAX_CUTBACKS times; still a jump: the end).
   The walk ends: at max_length; where its nearest point is beyond max_range, or is a surface's end that is no
   wall end (stage 1: the scan's next return lies on its line ahead, a wall that goes on unseen beyond max_range +
   2 d or seen ever more obliquely; for the walk a surface of one return takes its line from the previous return),
   walked past along that surface -- both open ends, no stop (ends next to beams without a return are wall ends:
   rounded; a return at the field of view's limit is not: the wall goes on unseen there); after rounding one
   point by more than fan_angle (nothing seen beyond a wall end); where its direction points backwards
   (t_x < -BACKWARDS) behind the rear axle (the far wall of a dead end or a box, walked back past the car);
   after turning by 1.5 pi in all (it would loop); when no return on the wall's side is within 2 d + h_w; when it
   stops advancing, or turns back on itself (> 150 deg in a step of at least h_w / 2; an acute inside corner turns
   less, a step pulled back at a corner's cusp is shorter). Its first
   point within `body` of any return cuts it (an obstacle on the path: the end there is no open end). Then 5-6, with the returns and the virtual walls' samples as the outline.
2. Offsets (method "offsets", the default). The samples of the followed side (side * bearing in
   [-ahead_angle, sector_max], range <= max_range), in path order (key -side * bearing ascending: from behind
   the car forwards), move by d along their local normal:  q = p + d n,  n perpendicular to the chord between
   the samples normal_points either side (clipped to the surface; an isolated return: perpendicular to its beam),
   oriented into the free space, towards the sensor (n . p < 0; |n . p| < 0.02 |p| is ambiguous and the
   sample is skipped; so is a sample of a return `obstacles` marks: a person who stopped is no wall, and stays in
   the outline as an obstacle, 3 and 6). Where the normals of neighbouring samples turn (a convex bend) the offset's arc
   between them is filled in (normals interpolated, spacing <= h).
   Around a visible wall end e (the nearer side of a depth jump, or a surface end next to beams
   without a return, the scan's first or last return kept when more than UNKNOWN_GAP - 1 beam increments lie
   beyond it without a usable return (dropouts, or returns beyond max_range + 2 d); not a return at the limit
   of the field of view: the wall goes on unseen there, and a fan there curled the offsets of a wall behind the
   car forwards, a run that then looked like the way on) the end's offset is also taken in the directions towards the free space beyond
   it:  q = e + d (cos phi n + sin phi t_out),  0 < phi <= fan_angle  (t_out along the surface, out of
   it). This fan, rather than an added arc, rounds an outside wall end with radius d, and the
   clearance test below cuts it like any other offset.
   Gaps: from a wall end or a convex corner turning away from the free space by more than 45 deg, the
   first later sample within bridge_gap where the wall goes on (the gap and the wall after it both
   within 35 deg of the wall before it, nothing in the gap reaching more than h in front of the line
   between them) closes a straight virtual wall, sampled at h: its offsets replace the fans and what
   is seen through the gap (a doorway, a room, a side opening, a glass pane). Wider gaps, corners
   (the far wall of the new corridor is not parallel) and narrow doorways without a resuming wall
   are left to the fans and the clearance test. A bridge is a guess that the wall goes on beyond the gap
   (either method). Where the path along it does not lead on and is not held, the path is also built without
   bridges and taken when it is valid, not held, turns away from the followed side less, and is the better way
   on (reference_path). Not leading on: it leads back -- turns away from the followed side by more than
   LEADS_BACK = 135 deg in all, round a dead end (two inside corners: the closed stub straight ahead at a
   T-junction, whose wall lies in line with the followed wall across the branch the wall turns into), not round
   one inside corner (90 deg) -- or it ends at a stop (stop_s finite, stage 6) that the other path passes by
   more than `spacing`.
3. Clearance. An offset point q of a source p with normal n is dropped when a sample r (real or
   virtual) on the source's side (r . n <= p . n + d: not across the free space beyond q) is closer
   than d - tol, or any sample closer than body = width / 2 + body_margin: at an inside corner the
   offsets of the two walls cut each other, the fans of a doorway narrower than 2 d cut each other
   into a shallow dip; the far wall of a corridor narrower than 2 d only needs the body's clearance
   (the path stays at d from the followed wall).
4. Order. The survivors keep their sources' path order (fans and bridges between their ends).
   Consecutive survivors are linked when they come from one surface with nothing between them but
   offsets within d - 3 tol (a jagged wall), when their sources are at most 6 samples apart on one
   surface and they at most 3 h apart (a small feature of the wall), or when they are at most
   max(link_distance, 1.6 h) apart and the link does not turn back (more than ~107 deg from the
   previous step; links shorter than 1.5 h are not checked). The path starts at the survivor from the
   followed side (side * bearing >= 0) nearest to the rear axle (-lidar_x, -lidar_y) among those whose
   run leads forward there (x increasing in the laser frame; among all of the followed side when none
   does: the offsets of a wall the car heads into at an angle, crossing to the followed side ahead, run
   back towards the car and are no start) and follows links; where they end it goes on with the
   nearest later run starting within that reach that does not turn back (at most 16 such joins).
5. Smoothing. The chain is resampled at `spacing` by arc length (at most max_length) and smoothed
   with a Gaussian (sigma = smoothing). Where |kappa| > 1 / R_min (R_min = wheelbase /
   tan(max_steering_angle)) it is blended (weight 1 within 3 sigma_c of such points, falling linearly
   to 0 over the next 3 sigma_c) with a Gaussian of sigma_c = 1.15 R_min (position smoothing of a 90
   deg corner peaks at kappa = 2 sqrt(2) / (sigma sqrt(2 pi)) ~ 1 / R_min), up to curvature_passes
   times. Both ends stay fixed (odd reflection), straight lines stay straight. That smoothing pulls a
   bend towards its centre: where it brings a point closer than d - tol to a return on the followed
   side of the path (or than `body` to any), the point is pushed out along the path's normal by what
   it lacks, spread along the path (a Gaussian of sigma_c / 2, never less than each point needs).
   kappa: the Menger curvature of consecutive samples [1/m], positive to the left.
6. Speed profile [m/s], s the arc length of the rear axle's position on the path:

       v(s) <= velocity,   v(s) <= sqrt(lateral_accel / |kappa(s)|),
       v(s) <= v_stop(s_stop - s - front_overhang)   (the bumper stops before s_stop),

   v_stop(D) the largest speed with StoppingDistance d(v) <= D (physics: d0 + v t_r + v^2 / (2 a_b)
   -> v = a_b (sqrt(t_r^2 + 2 (D - d0) / a_b) - t_r), 0 below d0; seed: max(d_min, k v) -> D / k,
   0 below d_min). s_stop is the first pushed-out path point still closer than `body` to a return (an
   obstacle on the path), else the path's end when it is nearer to the LiDAR than reliable_range and
   not merely where the samples stop (the ahead_angle or max_range limit, max_length): the car cannot
   see on. Farther away, or cut by those limits, the end is unknown, not a stop. Then
   v(s)^2 <= min_{s' >= s} (v(s')^2 + 2 decel (s' - s))  (slow down before a bend, not in it).

valid False with the reason: no returns ("no_returns"), fewer than MIN_SIDE_POINTS returns on the
followed side within max_range ("no_wall"), no surviving offset from the followed side
("no_offset"), a path shorter than min_length, or one whose end (a stop point) leaves the car at its own
station (its rear axle's foot on the path's first STATION_WINDOW) less than MIN_PATH_SPEED ("too_short":
it ends where the car stands), except a held path: one whose nearest outline sample ahead of its end (within
d + h along its last step, within `body` across its line) is an obstacle's (`obstacles`: a person who stopped;
the car waits for them to go; still "too_short" below min_length). The follower then uses the seed's
law (seek / front turn / PD). Vectorised numpy (distances by broadcasting, a few hundred samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from mpc_wall.config import ReferenceConfig
from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import Scan
from mpc_wall.safety.stopping import StoppingDistance

#: fewest returns on the followed side for a path [-]
MIN_SIDE_POINTS = 3
#: an angular gap of more than this many beam increments has beams without a usable return [-]
UNKNOWN_GAP = 3.5
#: |n . p| / |p| below this: the normal is (almost) perpendicular to the beam, its orientation ambiguous [-]
AMBIGUOUS_FACING = 0.02
#: a link (or join) may turn away from the previous step by at most acos(-TURN_BACK) (~107 deg) [-]
TURN_BACK = 0.3
#: offsets closer than d - tol to a return but not closer than d - this x tol do not separate neighbours [-]
WEAK_TOLERANCES = 3.0
#: links and joins also reach this many outline spacings h [-]
LINK_SPACINGS = 1.6
#: survivors from sources at most this many samples apart on one surface link up to NEAR_SPACINGS h [-]
SOURCE_GAP = 6
NEAR_SPACINGS = 3.0
#: a path whose end lets the car (at its rear axle's station) start at less than this is too short to follow [m/s]
MIN_PATH_SPEED = 0.1
#: the rear axle's station is looked for on the path's first this many metres (the path starts beside the car; a
#: path that bends back past the car is not cut short where its returning leg passes it) [m]
STATION_WINDOW = 2.0
#: the walk (method "walk") ends where its direction points backwards (x component below -this) behind the
#: rear axle: the far wall of a dead end or a box, walked back past the car [-]
BACKWARDS = 0.05
#: projections of a walk step onto the level set, at most (at an inside kink it alternates between the two
#: features and converges to where they meet) [-]
WALK_PROJECTIONS = 8
#: the walk looks for the points within its reach anew after moving this many steps h_w from where it last looked
#: (those within reach meanwhile) [-]
WALK_BLOCK = 5
#: a feature the step came closer than d to by more than this x h_w turns the walk along it [-]
TURN_VIOLATION = 0.1
#: a walk step turning back by more than acos(-this) (150 deg) from the previous one ends the walk [-]
TURN_BACK_STEP = math.cos(math.radians(30.0))
#: the walk cuts itself back (a jump into a pocket's far side) at most this often [-]
MAX_CUTBACKS = 4
#: a return whose surface normal points along the walk's direction to the wall by more than this faces the
#: followed wall: a far wall, not counted (the followed wall: -1, a wall ahead or a pillar's face: ~0, a plate at
#: 50 deg to the wall: 0.64; a parallel far wall: +1) [-]
FACING_MAX = 0.7
#: a return's facing is taken from the chord between the points this far either side along its surface [m]
FACING_BASE = 0.1
#: passes of the push-out after the curvature smoothing (a push moves its neighbours too) [-]
PUSH_PASSES = 1
#: a jump whose far side lies ahead on the nearer surface's line, within CONTINUES_OFF + CONTINUES_SLOPE x the
#: distance along it [m, -], is no wall end
CONTINUES_OFF = 0.1
CONTINUES_SLOPE = math.tan(math.radians(5.0))
#: a bridged gap runs within acos(BRIDGE_COS) (35 deg) of the wall's direction either side of it [-]
BRIDGE_COS = math.cos(math.radians(35.0))
#: a convex corner turning away from the free space by more than asin(CORNER_SIN) (45 deg) can start a bridge [-]
CORNER_SIN = math.sin(math.radians(45.0))
#: later samples tried as the far end of a bridge, per wall end [-]
MAX_BRIDGE_TRIES = 8
#: joins from one run of links to a later one, per path [-]
MAX_JOINS = 16
#: a path that turns away from the followed side by more than this in all leads back: round a dead end (two
#: inside corners, a half turn), not round one inside corner (a quarter turn); midway between them [rad]
LEADS_BACK = 0.75 * math.pi
#: sigma of the curvature-limiting smoothing, per minimum turning radius [-]
CORNER_SIGMA = 1.15
#: query x sample pairs per distance matrix (more query points are taken in chunks) [-]
BRUTE_PAIRS = 200_000
#: largest distance error of the resampled outline against the scan's polyline [m]: sets the spacing h
OUTLINE_ERROR = 0.01
_DEFAULT_STOPPING = StoppingDistance()
REASONS = ("ok", "no_returns", "no_wall", "no_offset", "too_short")


@dataclass(frozen=True)
class ReferencePath:
    """The path at the desired distance from the followed wall, in the scan's laser frame.

    Attributes:
        xy: path points, from beside the car forwards [m], shape (n, 2).
        s: arc length at each point, s[0] = 0 [m], shape (n,).
        kappa: curvature, positive to the left [1/m], shape (n,).
        v_max: speed profile [m/s], shape (n,).
        valid: a path was found (n >= 2).
        reason: "ok" or why not (REASONS).
        stop_s: arc length of the stop point (first obstacle on the path, or the path's end within the
            reliable range) [m]; inf if none.
        held: the path ends before an obstacle that is no wall (`reference_path`'s obstacles: a person who
            stopped), and its end is a stop (stop_s finite): the car waits there for it to go, it is not stuck.
    """

    xy: np.ndarray
    s: np.ndarray
    kappa: np.ndarray
    v_max: np.ndarray
    valid: bool
    reason: str
    stop_s: float = math.inf
    held: bool = False

    def __post_init__(self) -> None:
        xy = self.xy
        if not isinstance(xy, np.ndarray) or xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError("ReferencePath.xy must be an (n, 2) array [m]")
        n = xy.shape[0]
        for name in ("s", "kappa", "v_max"):
            a = getattr(self, name)
            if not isinstance(a, np.ndarray) or a.shape != (n,):
                raise ValueError(f"ReferencePath.{name} must be an array of shape ({n},)")
        if not isinstance(self.valid, bool):
            raise ValueError(f"ReferencePath.valid must be a bool, got {self.valid!r}")
        if self.reason not in REASONS:
            raise ValueError(f"ReferencePath.reason must be one of {REASONS}, got {self.reason!r}")
        if self.valid and n < 2:
            raise ValueError("ReferencePath.xy: a valid path needs at least 2 points")
        if not isinstance(self.stop_s, float) or math.isnan(self.stop_s) or self.stop_s < 0.0:
            raise ValueError(f"ReferencePath.stop_s must be a float >= 0 (or inf) [m], got {self.stop_s!r}")
        if not isinstance(self.held, bool):
            raise ValueError(f"ReferencePath.held must be a bool, got {self.held!r}")

    @property
    def length(self) -> float:
        """Path length [m] (0 if invalid)."""
        return float(self.s[-1]) if self.s.shape[0] else 0.0


def invalid_path(reason: str) -> ReferencePath:
    """An empty, invalid path with the reason."""
    e = np.zeros(0)
    return ReferencePath(np.zeros((0, 2)), e, e.copy(), e.copy(), False, reason)


def stop_speed(model: StoppingDistance, distance: np.ndarray) -> np.ndarray:
    """Largest speed [m/s] from which the car stops within `distance` [m] (the inverse of
    StoppingDistance.distance; 0 where even standstill needs more), vectorised."""
    D = np.maximum(np.asarray(distance, dtype=float), 0.0)
    if model.model == "seed":
        if model.time_gain <= 0.0:
            return np.where(D >= model.min_distance, math.inf, 0.0)
        return np.where(D >= model.min_distance, D / model.time_gain, 0.0)
    a, t = model.brake_decel, model.reaction_time
    free = np.maximum(D - model.d0, 0.0)
    return a * (np.sqrt(t * t + 2.0 * free / a) - t)


@lru_cache(maxsize=32)
def _gauss_kernel(sigma: float, half: int) -> np.ndarray:
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    k.setflags(write=False)
    return k


@lru_cache(maxsize=32)
def _blend_kernel(reach: int) -> np.ndarray:
    """1 within `reach` samples of the centre, falling linearly to 0 over the next `reach`."""
    half = np.concatenate((np.ones(reach), np.linspace(1.0, 0.0, reach + 1)[1:]))
    k = np.concatenate((half[::-1], half[1:]))
    k.setflags(write=False)
    return k


def _gauss_smooth(x: np.ndarray, y: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian smoothing of a polyline with sigma in samples; ends fixed by odd reflection."""
    n = x.shape[0]
    half = min(int(math.ceil(3.0 * sigma)), n - 1)
    if half < 1 or sigma <= 0.0:
        return x, y
    k = _gauss_kernel(round(sigma, 6), half)
    ex = np.concatenate((2.0 * x[0] - x[half:0:-1], x, 2.0 * x[-1] - x[-2:-half - 2:-1]))
    ey = np.concatenate((2.0 * y[0] - y[half:0:-1], y, 2.0 * y[-1] - y[-2:-half - 2:-1]))
    return np.convolve(ex, k, "valid"), np.convolve(ey, k, "valid")


def curvature(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Menger curvature [1/m] of a polyline at each point (ends: their neighbour's), positive to the left."""
    n = x.shape[0]
    if n < 3:
        return np.zeros(n)
    ax, ay = x[1:-1] - x[:-2], y[1:-1] - y[:-2]
    bx, by = x[2:] - x[1:-1], y[2:] - y[1:-1]
    cx, cy = x[2:] - x[:-2], y[2:] - y[:-2]
    den = np.sqrt((ax * ax + ay * ay) * (bx * bx + by * by) * (cx * cx + cy * cy))
    k = 2.0 * (ax * by - ay * bx) / np.maximum(den, 1e-12)
    return np.concatenate((k[:1], k, k[-1:]))


def _continues(tx: np.ndarray, ty: np.ndarray, tl: np.ndarray, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
    """Does w lie ahead on the line of direction t (length tl), within CONTINUES_OFF + CONTINUES_SLOPE x along?"""
    tl = np.maximum(tl, 1e-12)
    along = (tx * wx + ty * wy) / tl
    return (along > 0.0) & (np.abs(tx * wy - ty * wx) / tl <= CONTINUES_OFF + CONTINUES_SLOPE * along)


def _station(x: np.ndarray, y: np.ndarray, s: np.ndarray, px: float, py: float) -> float:
    """Arc length [m] of the foot of (px, py) on the polyline (x, y) with arc lengths s, clipped to [0, s[-1]],
    among the segments that start within STATION_WINDOW of the path's start."""
    ax, ay, ex, ey = x[:-1], y[:-1], np.diff(x), np.diff(y)
    t = np.clip(((px - ax) * ex + (py - ay) * ey) / np.maximum(ex * ex + ey * ey, 1e-18), 0.0, 1.0)
    d2 = np.where(s[:-1] <= STATION_WINDOW, (ax + t * ex - px) ** 2 + (ay + t * ey - py) ** 2, np.inf)
    i = int(np.argmin(d2))
    return float(s[i] + t[i] * (s[i + 1] - s[i]))


def _arc_length(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]
    return np.concatenate(([0.0], np.sqrt(dx * dx + dy * dy).cumsum()))


class _Outline:
    """Distances from query points to the outline samples, by broadcasting (query rows in chunks of at most
    BRUTE_PAIRS pairs; a scan's outline has a few hundred samples)."""

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.x, self.y = x, y

    def _chunks(self, n: int) -> list[slice]:
        step = max(1, BRUTE_PAIRS // max(1, self.x.shape[0]))
        return [slice(0, n)] if step >= n else [slice(i, min(n, i + step)) for i in range(0, n, step)]

    def _d2(self, qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
        """Squared distances [m^2] (rows: the query points, columns: the samples)."""
        dx = qx[:, None] - self.x
        dy = qy[:, None] - self.y
        dx *= dx
        dy *= dy
        dx += dy
        return dx

    def min_dist(self, qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
        """Distance [m] from each query point to the nearest sample."""
        out = np.empty(qx.shape[0])
        for sl in self._chunks(qx.shape[0]):
            out[sl] = self._d2(qx[sl], qy[sl]).min(axis=1)
        return np.sqrt(out)

    def clearance(self, qx: np.ndarray, qy: np.ndarray, nx: np.ndarray, ny: np.ndarray, thr: np.ndarray,
                  lim: float) -> tuple[np.ndarray, np.ndarray]:
        """For offset points q of sources with surface normal n: (distance to the nearest sample r on the
        source's side, r . n <= thr (thr = p . n + d: not across the free space beyond the offset); distance
        to the nearest sample) [m]. The first is only told apart where the second is below lim (elsewhere
        both are the second)."""
        n = qx.shape[0]
        d_all = np.empty(n)
        d_own = np.empty(n)
        lim2 = lim * lim
        for sl in self._chunks(n):
            g = self._d2(qx[sl], qy[sl])
            gmin = g.min(axis=1)
            d_all[sl] = gmin
            rows = np.flatnonzero(gmin < lim2)
            if rows.shape[0]:
                gr = g[rows]
                r0 = rows + sl.start
                gr[nx[r0, None] * self.x + ny[r0, None] * self.y > thr[r0, None]] = np.inf
                gmin = gmin.copy()
                gmin[rows] = gr.min(axis=1)
            d_own[sl] = gmin
        return np.sqrt(d_own), np.sqrt(d_all)

    def nearest_on_side(self, qx: np.ndarray, qy: np.ndarray, nx: np.ndarray, ny: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For points q with a unit normal n: (distance, index) of the nearest sample with (r - q) . n > 0,
        and of the nearest sample of all [m] (inf / -1 where none)."""
        n = qx.shape[0]
        d_side = np.full(n, np.inf)
        i_side = np.full(n, -1, dtype=np.intp)
        d_all = np.empty(n)
        i_all = np.empty(n, dtype=np.intp)
        for sl in self._chunks(n):
            g = self._d2(qx[sl], qy[sl])
            k = np.arange(g.shape[0])
            i = g.argmin(axis=1)
            i_all[sl], d_all[sl] = i, np.sqrt(g[k, i])
            g[nx[sl, None] * self.x + ny[sl, None] * self.y <= (qx[sl] * nx[sl] + qy[sl] * ny[sl])[:, None]] = np.inf
            i = g.argmin(axis=1)
            gi = g[k, i]
            ok = np.isfinite(gi)
            d_side[sl] = np.where(ok, np.sqrt(np.where(ok, gi, 0.0)), np.inf)
            i_side[sl] = np.where(ok, i, -1)
        return d_side, i_side, d_all, i_all




def _level_walk(X: np.ndarray, Y: np.ndarray, chord: np.ndarray, limit: np.ndarray, face_x: np.ndarray,
                face_y: np.ndarray, start: tuple[float, float],
                origin: tuple[float, float], side: int,
                d: float, step: float, max_length: float, fan_angle: float, max_range: float
                ) -> tuple[np.ndarray, np.ndarray, bool]:
    """The walk of the method "walk" (module docstring, 2-4 W): the level set at distance d [m] from the points
    (X, Y) (the returns, then the virtual walls' samples; chord[i]: points i and i + 1 are joined; limit[i]: a
    surface end that is no wall end; (face_x, face_y): each return's facing, NaN for virtual samples) on the
    followed side of the walk, traced from the wall point `start` (x, y) towards `origin` (the rear axle) [m],
    with the wall on `side`, every `step` [m] -> (x, y, open_end): open_end when the walk ended at max_length,
    max_range or a surface limit (where the scan stops telling), not at the scene."""
    n_chords = chord.shape[0]
    XL, YL, chordL, limitL = X.tolist(), Y.tolist(), chord.tolist(), limit.tolist()  # scalar reads: plain floats
    px, py = start
    gx, gy = origin[0] - px, origin[1] - py  # from the wall towards the rear axle
    gl = math.hypot(gx, gy)
    gx, gy = (gx / gl, gy / gl) if gl > 1e-9 else (0.0, float(side) * -1.0)
    qx, qy = px + d * gx, py + d * gy
    tol = 0.25 * step
    out_x, out_y = [], []
    anchor, anchor_head = -1, 0.0
    prev_near, prev_at = -1, False
    cutbacks = 0
    head_prev = None
    turned = 0.0
    stuck = 0
    open_end = False
    length = 0.0
    wx, wy = -gx, -gy  # towards the followed wall
    # the samples within reach of the walk's next WALK_BLOCK steps (each step looks no farther than 2 d + step)
    reach = 2.0 * d + (WALK_BLOCK + 2) * step
    sub, Xs, Ys, FXs, FYs = np.zeros(0, dtype=np.intp), X[:0], Y[:0], X[:0], Y[:0]
    ref_x, ref_y = math.inf, math.inf
    for _ in range(int(math.ceil(max_length / step)) + 2):
        if (qx - ref_x) ** 2 + (qy - ref_y) ** 2 > (WALK_BLOCK * step) ** 2:
            ref_x, ref_y = qx, qy
            sub = np.flatnonzero((X - qx) ** 2 + (Y - qy) ** 2 <= reach * reach)
            Xs, Ys, FXs, FYs = X[sub], Y[sub], face_x[sub], face_y[sub]
        # project onto the level set: the nearest sample on the wall's side of the walk (r - q) . w >= -tol
        nearest = -1
        worst, ax_, ay_, a_near, a_at = 0.0, 0.0, 0.0, -1, False
        at_sample = False
        # the point it was rounding (a wall end, a corner) stays eligible whichever way the walk has turned
        j_prev = int(np.searchsorted(sub, prev_near)) if prev_near >= 0 and prev_at else -1
        if not (0 <= j_prev < sub.shape[0] and sub[j_prev] == prev_near):
            j_prev = -1  # (it has left the samples within reach)
        # ... and not facing the followed wall: a far wall (a corridor narrower than 2 d, the outer wall of a bend
        # rising ahead) faces it, the followed wall, a wall ahead, a pillar or a plate on the wall do not; while
        # rounding a point (a wall end), a return facing that point is the far wall of the branch beyond it (a
        # corridor turning towards the followed side, narrower than 2 d). Fixed for the step (q moves, w does not)
        if sub.shape[0] == 0:
            break  # no return within reach: no wall on the followed side near the walk any more
        if j_prev >= 0:
            ex_, ey_ = XL[prev_near] - Xs, YL[prev_near] - Ys
            facing = FXs * ex_ + FYs * ey_ > FACING_MAX * np.sqrt(ex_ * ex_ + ey_ * ey_)
        else:
            facing = FXs * wx + FYs * wy > FACING_MAX
        for _it in range(WALK_PROJECTIONS):
            rx, ry = Xs - qx, Ys - qy
            dist2 = rx * rx + ry * ry
            bad = (rx * wx + ry * wy < -tol) | facing
            if j_prev >= 0:
                bad[j_prev] = False
            dist2[bad] = np.inf
            j = int(np.argmin(dist2))
            nearest = int(sub[j])
            dn = math.sqrt(float(dist2[j]))
            if not math.isfinite(dn) or dn > 2.0 * d + step:
                nearest = -1
                break
            fx, fy = XL[nearest], YL[nearest]
            at_sample = True
            # the nearest point of the outline's polyline, not only of its samples: the chords either side
            for a in (nearest - 1, nearest):
                if 0 <= a < n_chords and chordL[a]:
                    xa, ya = XL[a], YL[a]
                    ex, ey = XL[a + 1] - xa, YL[a + 1] - ya
                    el2 = ex * ex + ey * ey
                    if el2 > 1e-18:
                        u = min(1.0, max(0.0, ((qx - xa) * ex + (qy - ya) * ey) / el2))
                        cx_, cy_ = xa + u * ex, ya + u * ey
                        dc = math.hypot(qx - cx_, qy - cy_)
                        if dc < dn - 1e-9:
                            dn, fx, fy, at_sample = dc, cx_, cy_, False
            gx, gy = (qx - fx) / max(dn, 1e-9), (qy - fy) / max(dn, 1e-9)
            if d - dn > worst:  # the feature the step came closest to (at an inside corner: the wall ahead)
                worst, ax_, ay_, a_near, a_at = d - dn, gx, gy, nearest, at_sample
            qx, qy = qx + (d - dn) * gx, qy + (d - dn) * gy
            if abs(d - dn) < 1e-3:
                break
        if worst > TURN_VIOLATION * step:
            gx, gy, nearest, at_sample = ax_, ay_, a_near, a_at  # it turns the walk: the next step runs along it
        if nearest < 0:
            break  # no wall on the followed side near the walk any more
        if (at_sample and nearest < len(limitL) and limitL[nearest] and out_x
                and not (prev_near == nearest and prev_at)
                and (prev_near == nearest or (abs(prev_near - nearest) == 1 and chordL[min(prev_near, nearest)]))):
            # walked along a surface past its end, where it is no wall end (it goes on unseen): where we stop
            # knowing (coming to it from elsewhere, round an occluder's shadow, it is where the surface starts)
            open_end = True
            break
        prev_near, prev_at = nearest, at_sample
        if XL[nearest] ** 2 + YL[nearest] ** 2 > max_range * max_range:
            open_end = True  # the wall beyond max_range (kept only for the clearances): where we stop looking
            break
        if out_x:
            mx, my = qx - out_x[-1], qy - out_y[-1]
            moved = math.hypot(mx, my)
            stuck = stuck + 1 if moved < 0.3 * step else 0
            if stuck >= 3:
                break
            if moved > 2.0 * step:
                # the projection jumped: the walk had gone on along one wall's offset into a pocket where another
                # feature, across the walk until then (the tip of a plate at an acute angle to the wall), is
                # closer than d. The level set goes on from where that feature's circle cuts the walk: drop the
                # points within d of it (at most MAX_CUTBACKS times; else, or nothing left, the walk ends)
                cutbacks += 1
                fx_, fy_ = XL[nearest], YL[nearest]
                while out_x and (out_x[-1] - fx_) ** 2 + (out_y[-1] - fy_) ** 2 < (d - tol) ** 2:
                    out_x.pop()
                    out_y.pop()
                if cutbacks > MAX_CUTBACKS or not out_x:
                    break
                mx, my = qx - out_x[-1], qy - out_y[-1]
                moved = math.hypot(mx, my)
                if moved > 2.0 * step:
                    break  # still a jump: the level set does not go on from the walk
                length = float(np.hypot(np.diff(out_x), np.diff(out_y)).sum()) if len(out_x) > 1 else 0.0
            if len(out_x) > 1 and moved >= 0.5 * step:  # (a step pulled back at an inside corner's cusp is short)
                px_, py_ = out_x[-1] - out_x[-2], out_y[-1] - out_y[-2]
                if mx * px_ + my * py_ < -TURN_BACK_STEP * moved * math.hypot(px_, py_):
                    break  # it turns back on itself (by more than 150 deg in one step): a pocket's far side
            length += moved
        out_x.append(qx)
        out_y.append(qy)
        if length >= max_length:
            open_end = True
            break
        if qx * qx + qy * qy > max_range * max_range:
            open_end = True
            break
        tx, ty = -side * gy, side * gx  # the wall on `side` of the direction of travel
        if tx < -BACKWARDS and qx < origin[0]:
            break  # it leads backwards behind the rear axle (the far wall of a dead end, a box): it ends here
        head = math.atan2(ty, tx)
        if head_prev is not None:
            turned += math.remainder(head - head_prev, 2.0 * math.pi)
        head_prev = head
        if nearest != anchor:
            anchor, anchor_head = nearest, turned
        elif abs(turned - anchor_head) > fan_angle:
            break  # rounding one wall end further than fan_angle: nothing seen beyond it
        if abs(turned) > 1.5 * math.pi:
            break  # the walk would loop
        if not at_sample:
            # towards the wall: while the walk rounds one point (a wall end, a corner) it keeps the direction of
            # the surface it came along, so that a wall beyond it, coming into view past an occluder, counts
            wx, wy = -gx, -gy
        qx, qy = qx + step * tx, qy + step * ty
    return np.array(out_x), np.array(out_y), open_end


def reference_path(scan: Scan, side: int, desired_distance: float, vehicle: VehicleParams, cfg: ReferenceConfig,
                   *, stopping: StoppingDistance | None = None, velocity: float | None = None,
                   obstacles: np.ndarray | None = None) -> ReferencePath:
    """The path at desired_distance [m] from the wall on `side` (+1 left / -1 right), in the laser frame.

    stopping: the follower's stopping-distance model (FollowerConfig.safety.stopping; default StoppingDistance()).
    velocity: the configured speed [m/s], the profile's cap (default vehicle.max_speed).
    obstacles: per return of the scan (scan.x's order), whether it belongs to an object that is no wall (the
        corridor MPC passes Motion.standing: a person seen moving who stopped, safety.movers step 6). The offsets
        take no path from them (stage 2: their samples are no sources), but they stay in the outline: they cut
        the offsets of the wall behind them (stage 3), so the path ends before them (a stop within
        reliable_range, stage 6) instead of walking round a person standing in the lane at d, where they will
        walk next; such a path is `held` (see the valid-False paragraph of the module docstring). None, or not
        one bool per return: none. The walk ignores it.
    Never raises on scan content: a scan without a usable wall gives valid=False with a reason.

    Bridged gaps (stage 2) are a guess that the wall goes on beyond them. Where the path along a bridge does not
    lead on -- it leads back (turns away from the followed side by more than LEADS_BACK in all: round a dead end)
    or it ends at a stop (stop_s finite) -- and is not held, the path without bridges is also built, and taken
    when it is valid, not held, turns away from the followed side less, and leads on where the bridged one leads
    back or goes farther (a stop_s larger by more than cfg.spacing, its resolution). At a T-junction the bridge
    closes the branch the wall turns into: the path along it runs into the closed stub straight ahead and turns
    away round its end; without the bridge it turns towards the followed side, round the corner into the branch.
    A doorway or a glass pane keeps its bridge: the path along it goes on down the corridor, turning away at most
    round the corridor's own inside corner, while the path into the room behind turns in and away again round
    its walls (through glass the room can look open, so a longer path alone is no test of which way is on).
    Limits: the stub's end must be in view (before that the path along the bridge runs straight into the stub,
    and the path round the corner ends at the corner: the one with the farther stop is kept); the path into a
    room is taken where it turns away less than the corridor ahead and goes farther (a corridor turning away
    right after a doorway, the room seen open), or where the corridor's own hairpin right after a doorway turns
    away by more than LEADS_BACK.
    """
    info: dict = {}
    path = _reference_path(scan, side, desired_distance, vehicle, cfg, stopping, velocity, obstacles, info)
    if info.get("bridges", 0) and path.valid and not path.held:
        away = -side * _net_turn(path.xy)  # turned away from the followed side [rad]
        if away > LEADS_BACK or math.isfinite(path.stop_s):
            alt = _reference_path(scan, side, desired_distance, vehicle, _unbridged(cfg), stopping, velocity,
                                  obstacles, {})
            # farther: by more than the path's spacing, the resolution of stop_s (a centimetre is noise)
            if alt.valid and not alt.held and -side * _net_turn(alt.xy) < away and (
                    away > LEADS_BACK or alt.stop_s > path.stop_s + cfg.spacing):
                return alt
    return path


def _net_turn(xy: np.ndarray) -> float:
    """The path's heading at its end minus at its start, unwrapped along it [rad] (0 for fewer than 3 points)."""
    if xy.shape[0] < 3:
        return 0.0
    d = np.diff(xy, axis=0)
    phi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return float(phi[-1] - phi[0])


@lru_cache(maxsize=8)
def _unbridged(cfg: ReferenceConfig) -> ReferenceConfig:
    """cfg without bridges (built once per configuration)."""
    return replace(cfg, bridge_gap=0.0)


def _reference_path(scan: Scan, side: int, desired_distance: float, vehicle: VehicleParams, cfg: ReferenceConfig,
                    stopping: StoppingDistance | None, velocity: float | None, obstacles: np.ndarray | None,
                    info: dict) -> ReferencePath:
    """reference_path's body; sets info["bridges"] to the number of gaps bridged (missing: none was tried)."""
    if isinstance(side, bool) or side not in (-1, 1):
        raise ValueError(f"reference_path: side must be -1 or +1, got {side!r}")
    d = float(desired_distance)
    if not (math.isfinite(d) and d > 0.0):
        raise ValueError(f"reference_path: desired_distance must be > 0 [m], got {desired_distance!r}")
    model = stopping if stopping is not None else _DEFAULT_STOPPING
    v_cap = float(vehicle.max_speed if velocity is None else velocity)
    clear = d - min(cfg.clearance_tolerance, 0.5 * d)
    weak = d - min(WEAK_TOLERANCES * cfg.clearance_tolerance, 0.75 * d)
    body = 0.5 * vehicle.width + cfg.body_margin
    h = min(cfg.point_spacing, math.sqrt(8.0 * clear * OUTLINE_ERROR))

    # -- 1. outline ----------------------------------------------------------------------------------------
    r_all = scan.ranges
    if r_all.shape[0] == 0:
        return invalid_path("no_returns")
    keep = r_all <= cfg.max_range + 2.0 * d
    kept = np.flatnonzero(keep)
    if kept.shape[0] == r_all.shape[0]:
        r, a, x, y = r_all, scan.angles, scan.x, scan.y
    else:
        r, a, x, y = r_all[kept], scan.angles[kept], scan.x[kept], scan.y[kept]
    # returns on the followed side (side * bearing in [0, sector_max]) within max_range
    on_side = (side * y >= 0.0) & (x >= r * math.cos(cfg.sector_max)) & (r <= cfg.max_range)
    if np.count_nonzero(on_side) < MIN_SIDE_POINTS:
        return invalid_path("no_wall")
    n = r.shape[0]
    dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]
    c = np.sqrt(dx * dx + dy * dy)
    g = a[1:] - a[:-1]
    inc = max(float(g.min()), 1e-9)
    # beams without a return between: dropouts in a row, or returns beyond max_range + 2 d left out here
    unknown = (g > UNKNOWN_GAP * inc) | (kept[1:] - kept[:-1] > 1)
    r0, r1 = r[:-1], r[1:]
    jump = (c > cfg.jump_distance) & ((np.minimum(r0, r1) * g < c * math.cos(cfg.max_incidence)) | unknown)
    jumps = np.flatnonzero(jump)
    starts = np.concatenate(([0], jumps + 1))
    ends = np.concatenate((jumps, [n - 1]))
    # a surface end is a wall end (an edge) on the nearer side of a jump, either side of beams without a
    # return, and at the scan's own first or last return kept where more than UNKNOWN_GAP - 1 beam increments
    # without a usable return lie beyond it (the dropouts between two returns that make a gap); not at the limit
    # of the field of view (the wall goes on unseen beyond it). Unlike between two returns, one or two far returns
    # (beyond max_range + 2 d) at the limit count as dropouts there: a depth edge within two beams of the limit is
    # not rounded
    unk = unknown[jumps]
    near = r0[jumps] < r1[jumps]
    out_lo, out_hi = scan.beams_outside(float(a[0]), float(a[-1]))
    edge_end = np.concatenate((near | unk, [out_hi > UNKNOWN_GAP - 1.0]))    # segment ends towards higher bearings
    edge_start = np.concatenate(([out_lo > UNKNOWN_GAP - 1.0], ~near | unk))  # segment starts towards lower ones
    u = np.concatenate(([0.0], np.where(jump, 1.0, c + 1e-9).cumsum()))
    seg_len = u[ends] - u[starts]
    m = np.where(seg_len > 1e-6, np.ceil(seg_len / h).astype(np.intp) + 1, 1)
    nseg = m.shape[0]
    sid = np.repeat(np.arange(nseg), m)
    first = m.cumsum() - m
    j = np.arange(sid.shape[0]) - first[sid]
    last_j = (m - 1)[sid]
    uq = u[starts][sid] + j * (seg_len / np.maximum(m - 1, 1))[sid]
    X = np.interp(uq, u, x)
    Y = np.interp(uq, u, y)
    outline = _Outline(X, Y)
    # no wall end where the surface goes on beyond the jump (a wall seen ever more obliquely, or beyond
    # max_range + 2 d): the scan's next return ahead on the line of the surface's last chord (CONTINUES_*)
    n_all = r_all.shape[0]
    e_last = first + m - 1
    ke, ks = kept[ends], kept[starts]
    nxt, prv = np.minimum(ke + 1, n_all - 1), np.maximum(ks - 1, 0)
    wx, wy = scan.x[nxt] - scan.x[ke], scan.y[nxt] - scan.y[ke]
    ax, ay = X[e_last] - X[np.maximum(e_last - 1, first)], Y[e_last] - Y[np.maximum(e_last - 1, first)]
    al = np.sqrt(ax * ax + ay * ay)
    # a surface of one return (a wall seen at grazing incidence: every chord a depth jump): its line is the chord
    # from the scan's previous return (the walk's; the offsets keep the measured behaviour)
    walk = cfg.method == "walk"
    lone = (al <= 1e-9) & (ke > 0) if walk else None
    if lone is not None and lone.any():
        pk = np.maximum(ke - 1, 0)
        ax = np.where(lone, scan.x[ke] - scan.x[pk], ax)
        ay = np.where(lone, scan.y[ke] - scan.y[pk], ay)
        al = np.sqrt(ax * ax + ay * ay)
    edge_end &= ~((ke + 1 < n_all) & (al > 1e-9) & _continues(ax, ay, al, wx, wy))
    wx, wy = scan.x[prv] - scan.x[ks], scan.y[prv] - scan.y[ks]
    bx, by = X[first] - X[np.minimum(first + 1, e_last)], Y[first] - Y[np.minimum(first + 1, e_last)]
    bl = np.sqrt(bx * bx + by * by)
    lone = (bl <= 1e-9) & (ks + 1 < n_all) if walk else None
    if lone is not None and lone.any():
        nk = np.minimum(ks + 1, n_all - 1)
        bx = np.where(lone, scan.x[ks] - scan.x[nk], bx)
        by = np.where(lone, scan.y[ks] - scan.y[nk], by)
        bl = np.sqrt(bx * bx + by * by)
    edge_start &= ~((ks > 0) & (bl > 1e-9) & _continues(bx, by, bl, wx, wy))

    # -- 2. offsets along the local normal, fans around wall ends ------------------------------------------------
    rho2 = X * X + Y * Y
    bearing = np.arctan2(Y, X)
    sb = side * bearing
    source = (sb >= -cfg.ahead_angle) & (sb <= cfg.sector_max) & (rho2 <= cfg.max_range ** 2)
    ob_s = np.zeros(0, dtype=bool)  # per outline sample: an obstacle's
    if obstacles is not None and not walk:
        ob = np.asarray(obstacles)
        if ob.shape == r_all.shape and ob.dtype == bool and ob.any():
            # a sample takes the kind of the return nearest to it along its surface (u jumps between surfaces)
            lo_r = np.clip(np.searchsorted(u, uq, "right") - 1, 0, n - 1)
            hi_r = np.minimum(lo_r + 1, n - 1)
            near_r = np.where(uq - u[lo_r] <= u[hi_r] - uq, lo_r, hi_r)
            ob_s = ob[kept][near_r]
            source &= ~ob_s  # (marked returns may all lie beyond max_range + 2 d: none kept)
    idx = np.flatnonzero(source)
    if idx.shape[0] == 0:
        return invalid_path("no_wall")
    if side > 0:
        idx = idx[::-1]  # path order: descending bearing on the left
    cs = sid[idx]
    seg_first = first[cs]
    seg_last = seg_first + m[cs] - 1
    k = cfg.normal_points
    jf = np.minimum(idx + k, seg_last)
    jb = np.maximum(idx - k, seg_first)
    tx = X[jf] - X[jb]
    ty = Y[jf] - Y[jb]
    tn = np.sqrt(tx * tx + ty * ty)
    px, py = X[idx], Y[idx]
    pr = np.sqrt(rho2[idx])
    iso = tn < 1e-9
    if iso.any():  # an isolated return: the tangent is perpendicular to its beam
        tn = np.where(iso, pr, tn)
        tx = np.where(iso, -py, tx)
        ty = np.where(iso, px, ty)
    tx = tx / np.maximum(tn, 1e-12)
    ty = ty / np.maximum(tn, 1e-12)
    if side > 0:
        tx, ty = -tx, -ty  # tangent in path order
    nx, ny = -ty, tx
    dot = nx * px + ny * py
    flip = np.where(dot > 0.0, -1.0, 1.0)
    nx, ny = nx * flip, ny * flip
    facing = np.abs(dot) >= AMBIGUOUS_FACING * pr
    nc = idx.shape[0]
    is_first = j[idx] == 0
    is_last = j[idx] == last_j[idx]
    ee, es = edge_end[cs], edge_start[cs]
    fwd_edge, bwd_edge = (is_last & ee, is_first & es) if side < 0 else (is_first & es, is_last & ee)
    fwd_edge &= facing
    bwd_edge &= facing
    # a gap in the followed wall up to bridge_gap wide, with the wall going on beyond it, is bridged by a
    # straight virtual wall: the path goes on past doorways and side openings instead of into them
    skip = np.zeros(nc, dtype=bool)
    vx = vy = np.zeros(0)
    vorder = np.zeros(0)
    vsrc = np.zeros(0, dtype=np.intp)
    if cfg.bridge_gap > 0.0 and nc > 2:
        bx_l, by_l, bo_l, bs_l = [], [], [], []
        # where the wall stops: a wall end, or a convex corner where it turns away from the free space (by more
        # than 45 deg between the chords to the samples normal_points before and after, on one surface)
        away = np.zeros(nc, dtype=bool)
        if nc > 2 * k:
            ix, iy = px[k:nc - k] - px[:nc - 2 * k], py[k:nc - k] - py[:nc - 2 * k]
            ox_, oy_ = px[2 * k:] - px[k:nc - k], py[2 * k:] - py[k:nc - k]
            turn_away = side * (ix * oy_ - iy * ox_) > CORNER_SIN * np.sqrt((ix * ix + iy * iy) * (ox_ * ox_ + oy_ * oy_))
            cc = np.flatnonzero(turn_away) + k
            if cc.shape[0]:
                away[cc[(cs[cc - k] == cs[cc]) & (cs[cc + k] == cs[cc]) & facing[cc]]] = True
        for c1 in np.flatnonzero(fwd_edge | away) if (fwd_edge.any() or away.any()) else ():
            c1 = int(c1)
            if skip[c1] or c1 + 1 >= nc:
                continue
            later = np.arange(c1 + 1, nc)
            gx, gy = px[later] - px[c1], py[later] - py[c1]
            gl = np.sqrt(gx * gx + gy * gy)
            t1x, t1y = float(tx[c1]), float(ty[c1])
            if away[c1]:  # at a corner: the direction of the wall before it
                t1x, t1y = float(px[c1] - px[c1 - k]), float(py[c1] - py[c1 - k])
                t1l = math.hypot(t1x, t1y)
                t1x, t1y = t1x / t1l, t1y / t1l
            # the wall goes on: a sample within reach, the gap and the wall after it running within 35 deg of
            # the wall before it (a corner's far wall does not)
            ok = (gl <= cfg.bridge_gap) & (gl > h) & (gx * t1x + gy * t1y >= BRIDGE_COS * gl) & \
                (gx * tx[later] + gy * ty[later] >= BRIDGE_COS * gl) & \
                (tx[later] * t1x + ty[later] * t1y >= BRIDGE_COS)
            c2 = -1
            for k2 in np.flatnonzero(ok)[:MAX_BRIDGE_TRIES]:
                k2 = int(k2)
                if k2 == 0 and not bwd_edge[later[0]]:
                    break  # the next sample goes on along the wall: no gap
                if cs[later[k2]] == cs[c1] and not (fwd_edge[c1] or away[c1]):
                    break
                # ... with nothing in the gap reaching into the free space in front of the virtual wall
                ex, ey = gx[k2] / gl[k2], gy[k2] / gl[k2]
                front = (ex * gy[:k2] - ey * gx[:k2]) * -side
                if not np.any(front > h):
                    c2 = int(later[k2])
                    break
            if c2 < 0:
                continue
            ex, ey = px[c2] - px[c1], py[c2] - py[c1]
            skip[c1 + 1:c2] = True
            fwd_edge[c1] = False
            bwd_edge[c2] = False
            # the wall after the gap starts at c2: its first normals from its own samples only
            for c in range(c2, min(c2 + k + 1, nc)):
                cf, cb = min(c + k, nc - 1), max(c - k, c2)
                wx, wy = px[cf] - px[cb], py[cf] - py[cb]
                wl = math.hypot(wx, wy)
                if wl > 1e-9 and cs[cf] == cs[c] and cs[cb] == cs[c]:
                    tx[c], ty[c] = wx / wl, wy / wl
                    sgn = -1.0 if -ty[c] * px[c] + tx[c] * py[c] > 0.0 else 1.0
                    nx[c], ny[c] = -ty[c] * sgn, tx[c] * sgn
            nb = max(1, int(math.ceil(float(gl[k2]) / h)))
            f = np.arange(1, nb) / nb
            bx_l.append(px[c1] + f * ex)
            by_l.append(py[c1] + f * ey)
            bo_l.append(c1 + f * (c2 - c1))
            bs_l.append(np.full(f.shape[0], c1, dtype=np.intp))
        info["bridges"] = len(bx_l)
        if bx_l:
            vx, vy = np.concatenate(bx_l), np.concatenate(by_l)
            vorder, vsrc = np.concatenate(bo_l), np.concatenate(bs_l)
            outline = _Outline(np.concatenate((X, vx)), np.concatenate((Y, vy)))
    if cfg.method == "walk":
        rsid = np.repeat(np.arange(starts.shape[0]), ends - starts + 1)
        return _walk_path(x, y, u, rsid, sid, idx, sb, ~unk, edge_start, edge_end, vx, vy, outline, side, d,
                          clear, body, vehicle, cfg, model, v_cap)
    if skip.any():
        keep_c = np.flatnonzero(~skip)
        ox, oy = [px[keep_c] + d * nx[keep_c]], [py[keep_c] + d * ny[keep_c]]
        ux, uy, thr = [nx[keep_c]], [ny[keep_c]], [(px * nx + py * ny + d)[keep_c]]
    else:
        keep_c = np.arange(nc)
        ox, oy = [px + d * nx], [py + d * ny]
        ux, uy, thr = [nx], [ny], [px * nx + py * ny + d]
    order, src = [keep_c.astype(float)], [keep_c]
    fan = [np.zeros(keep_c.shape[0], dtype=bool)]
    if vx.shape[0]:
        # the virtual wall's offsets: its normal towards the sensor
        gx, gy = vx - px[vsrc], vy - py[vsrc]
        gl = np.maximum(np.sqrt(gx * gx + gy * gy), 1e-9)
        bnx, bny = -gy / gl, gx / gl
        bflip = np.where(bnx * vx + bny * vy > 0.0, -1.0, 1.0)
        bnx, bny = bnx * bflip, bny * bflip
        ox.append(vx + d * bnx)
        oy.append(vy + d * bny)
        ux.append(bnx)
        uy.append(bny)
        thr.append(vx * bnx + vy * bny + d)
        order.append(vorder)
        src.append(vsrc)
        fan.append(np.zeros(vx.shape[0], dtype=bool))
    # around a convex bend of one surface the normals turn: fill the offset's arc between neighbours
    if nc > 1:
        qx0, qy0 = px + d * nx, py + d * ny
        dnx, dny = nx[1:] - nx[:-1], ny[1:] - ny[:-1]
        turn = np.sqrt(dnx * dnx + dny * dny)
        bend = np.flatnonzero((d * turn > h) & (cs[1:] == cs[:-1]) & (np.abs(idx[1:] - idx[:-1]) == 1)
                              & ((qx0[1:] - qx0[:-1]) * dnx + (qy0[1:] - qy0[:-1]) * dny > 0.0)
                              & ~skip[1:] & ~skip[:-1])
        if bend.shape[0]:
            cnt = np.ceil(d * turn[bend] / h).astype(np.intp) - 1
            cnt = np.minimum(cnt, 64)
            bb = np.repeat(bend, cnt)
            t = (np.arange(bb.shape[0]) - np.repeat(cnt.cumsum() - cnt, cnt) + 1.0) / np.repeat(cnt + 1.0, cnt)
            mx = nx[bb] + t * (nx[bb + 1] - nx[bb])
            my = ny[bb] + t * (ny[bb + 1] - ny[bb])
            ml = np.maximum(np.sqrt(mx * mx + my * my), 1e-9)
            ux.append(mx / ml)
            uy.append(my / ml)
            bx, by = px[bb] + t * (px[bb + 1] - px[bb]), py[bb] + t * (py[bb + 1] - py[bb])
            thr.append(bx * ux[-1] + by * uy[-1] + d)
            ox.append(bx + d * ux[-1])
            oy.append(by + d * uy[-1])
            order.append(bb + t)
            src.append(bb)
            fan.append(np.zeros(bb.shape[0], dtype=bool))
    if cfg.fan_angle > 0.0:
        mf = max(1, int(math.ceil(d * cfg.fan_angle / h)))
        steps = (np.arange(mf) + 1.0) / mf
        cphi, sphi = np.cos(cfg.fan_angle * steps), np.sin(cfg.fan_angle * steps)
        for edges, sign in ((fwd_edge, 1.0), (bwd_edge, -1.0)):
            e = np.flatnonzero(edges)
            if e.shape[0] == 0:
                continue
            fx = (cphi * nx[e, None] + sign * sphi * tx[e, None]).ravel()
            fy = (cphi * ny[e, None] + sign * sphi * ty[e, None]).ravel()
            ux.append(np.repeat(nx[e], mf))  # the surface's normal at the end (its side of the free space)
            uy.append(np.repeat(ny[e], mf))
            thr.append(np.repeat(px[e] * nx[e] + py[e] * ny[e] + d, mf))
            ox.append(np.repeat(px[e], mf) + d * fx)
            oy.append(np.repeat(py[e], mf) + d * fy)
            order.append((e[:, None] + sign * 0.45 * steps).ravel())
            src.append(np.repeat(e, mf))
            fan.append(np.ones(e.shape[0] * mf, dtype=bool))
    ox_a, oy_a = np.concatenate(ox), np.concatenate(oy)
    ux_a, uy_a, thr_a = np.concatenate(ux), np.concatenate(uy), np.concatenate(thr)
    order_a, src_a, fan_a = np.concatenate(order), np.concatenate(src), np.concatenate(fan)

    # -- 3. clearance: drop offsets closer than d - tol to a return on their side, or than `body` to any ------
    d_own, d_any = outline.clearance(ox_a, oy_a, ux_a, uy_a, thr_a, clear)
    o = np.argsort(order_a, kind="stable")
    ok_any = (d_any >= body) & facing[src_a]
    alive = ((d_own >= clear) & ok_any)[o]
    strong = np.concatenate(([0], np.cumsum(~alive & ~((d_own >= weak) & ok_any)[o])))
    pos = np.flatnonzero(alive)
    if pos.shape[0] == 0:
        return invalid_path("no_offset")
    so = o[pos]
    Px, Py = ox_a[so], oy_a[so]
    s_src = src_a[so]
    from_side = sb[idx[s_src]] >= 0.0
    if not from_side.any():
        return invalid_path("no_offset")

    # -- 4. order: links, runs, joins ----------------------------------------------------------------------------
    lx, ly = Px[1:] - Px[:-1], Py[1:] - Py[:-1]
    link = np.sqrt(lx * lx + ly * ly)
    # neighbours on one surface: nothing between them, or only offsets just inside d - tol (a jagged wall)
    same = (strong[pos[1:]] == strong[pos[:-1] + 1]) & (cs[s_src[1:]] == cs[s_src[:-1]])
    reach = max(cfg.link_distance, LINK_SPACINGS * h)
    # ... or a few samples apart on one surface (a small feature of the wall, thinned by the resampling)
    near_src = (np.abs(s_src[1:] - s_src[:-1]) <= SOURCE_GAP) & (cs[s_src[1:]] == cs[s_src[:-1]])
    conn = same | (link <= reach) | (near_src & (link <= NEAR_SPACINGS * h))
    if link.shape[0] > 1:
        back = (lx[1:] * lx[:-1] + ly[1:] * ly[:-1] < -TURN_BACK * link[1:] * link[:-1]) & (link[1:] >= 1.5 * h)
        conn[1:] &= same[1:] | ~back
    breaks = np.flatnonzero(~conn)
    run_start = np.concatenate(([0], breaks + 1))
    run_end = np.concatenate((breaks, [Px.shape[0] - 1]))
    rx, ry = -vehicle.lidar_x, -vehicle.lidar_y
    # the path leads forward from where it starts: a survivor whose run goes on backwards there (the offsets of
    # a wall the car is heading into at an angle, crossing to the followed side ahead) is no start
    run_of = np.searchsorted(run_start, np.arange(Px.shape[0]), "right") - 1
    ahead_i = np.minimum(np.arange(Px.shape[0]) + 1, run_end[run_of])
    behind_i = np.maximum(np.arange(Px.shape[0]) - 1, run_start[run_of])
    forward = Px[ahead_i] - Px[behind_i] > 0.0  # (a run of one survivor leads nowhere: no start while others do)
    cand = np.flatnonzero(from_side & forward)
    if cand.shape[0] == 0:
        cand = np.flatnonzero(from_side)
    k0 = int(cand[np.argmin((Px[cand] - rx) ** 2 + (Py[cand] - ry) ** 2)])
    run = int(run_of[k0])
    pieces = [(k0, int(run_end[run]))]
    for _ in range(MAX_JOINS):
        if run + 1 >= run_start.shape[0]:
            break
        end = int(run_end[run])
        later = np.arange(run + 1, run_start.shape[0])
        fs = run_start[later]
        wx, wy = Px[fs] - Px[end], Py[fs] - Py[end]
        wl = np.sqrt(wx * wx + wy * wy)
        ok = wl <= reach
        if not ok.any():
            break
        if end > pieces[-1][0]:  # the previous step: no join that turns back
            ex, ey = Px[end] - Px[end - 1], Py[end] - Py[end - 1]
            el = math.hypot(ex, ey)
            ok &= (wl < 1.5 * h) | (wx * ex + wy * ey >= -TURN_BACK * wl * el)
            nxt = np.minimum(fs + 1, run_end[later])
            vx, vy = Px[nxt] - Px[fs], Py[nxt] - Py[fs]
            ok &= vx * ex + vy * ey >= -0.5 * np.sqrt(vx * vx + vy * vy) * el
            if not ok.any():
                break
        pick = int(np.flatnonzero(ok)[np.argmin(wl[ok])])
        run = int(later[pick])
        pieces.append((int(run_start[run]), int(run_end[run])))
    chain = np.concatenate([np.arange(p0, p1 + 1) for p0, p1 in pieces]) if len(pieces) > 1 else \
        np.arange(pieces[0][0], pieces[0][1] + 1)
    cx, cy = Px[chain], Py[chain]
    tail = so[chain[-1]]
    tail_src = src_a[tail]
    # a path cut by max_range (not by the scene) ends where we stopped looking, not at a stop
    open_end = not fan_a[tail] and pr[tail_src] >= cfg.max_range - 2.0 * h
    # a path that ends before an obstacle ends at it: a stop to wait at, even where the car stands (the obstacle
    # will move), not a path too short to drive on. Before it: of the outline's samples ahead of the path's end
    # (within d + h along its last step, within `body` across its line: in the car's way) the nearest is one of
    # the obstacle's. A path that ends for another reason (a wall across it, a dead end) is not held, also with a
    # person beside it
    held = False
    if ob_s.any() and cx.shape[0] >= 2:
        ex, ey = cx[-1] - cx[-2], cy[-1] - cy[-2]
        el = math.hypot(ex, ey)
        if el > 1e-9:
            ox_, oy_ = outline.x - cx[-1], outline.y - cy[-1]
            along = (ox_ * ex + oy_ * ey) / el
            across = np.abs(ox_ * ey - oy_ * ex) / el
            way = np.flatnonzero((along > 0.0) & (along <= d + h) & (across < body))
            if way.shape[0]:
                marked = np.concatenate((ob_s, np.zeros(outline.x.shape[0] - ob_s.shape[0], dtype=bool)))
                held = bool(marked[way[np.argmin(along[way])]])

    return _finish(cx, cy, open_end, outline, side, clear, body, vehicle, cfg, model, v_cap, held)


def _finish(cx: np.ndarray, cy: np.ndarray, open_end: bool, outline: _Outline, side: int, clear: float, body: float,
            vehicle: VehicleParams, cfg: ReferenceConfig, model: StoppingDistance, v_cap: float,
            held: bool = False) -> ReferencePath:
    """Stages 5-6 (module docstring) of the chain (cx, cy) [m]: resample, smooth, limit the curvature, push out,
    speed profile. held: the chain ends at an obstacle (`reference_path`'s obstacles): a stop the car waits at,
    also where it stands (never "too_short" for that); the path is held only where its end is a stop (within
    reliable_range)."""
    # -- 5. resample, smooth, limit the curvature -----------------------------------------------------------------
    L = _arc_length(cx, cy) + np.arange(cx.shape[0]) * 1e-12
    total = min(float(L[-1]), cfg.max_length)
    if total < cfg.min_length:
        return invalid_path("too_short")
    if L[-1] > cfg.max_length:
        open_end = True
    ns = max(2, int(round(total / cfg.spacing)) + 1)
    sq = np.arange(ns) * (total / (ns - 1))
    qx, qy = _gauss_smooth(np.interp(sq, L, cx), np.interp(sq, L, cy), cfg.smoothing / cfg.spacing)
    r_min = vehicle.min_turning_radius
    k_lim = 1.0 / r_min
    sig_c = CORNER_SIGMA * r_min / cfg.spacing
    blend = _blend_kernel(max(1, int(math.ceil(3.0 * sig_c))))
    kappa = curvature(qx, qy)
    moved = np.zeros(ns, dtype=bool)
    for _ in range(cfg.curvature_passes):
        over = np.abs(kappa) > k_lim
        if not over.any():
            break
        w = np.minimum(np.convolve(over.astype(float), blend, "same"), 1.0)[:ns] if ns >= blend.shape[0] \
            else np.ones(ns)
        sx, sy = _gauss_smooth(qx, qy, sig_c)
        qx, qy = qx + w * (sx - qx), qy + w * (sy - qy)
        moved |= w > 0.0
        kappa = curvature(qx, qy)
    # the wide smoothing pulls a bend towards its centre: push points it brought within `clear` of a return on
    # the followed side (or within `body` of any) back out (the noise smoothing moves a point by ~sigma^2 /
    # (2 radius): not checked)
    close = np.zeros(0, dtype=np.intp)
    for _ in range(PUSH_PASSES if moved.any() else 0):
        mv = np.flatnonzero(moved)
        # only points the smoothing brought within `clear` of some return can need a push
        mv = mv[outline.min_dist(qx[mv], qy[mv]) < clear]
        if mv.shape[0] == 0:
            break
        nb_hi, nb_lo = np.minimum(mv + 1, ns - 1), np.maximum(mv - 1, 0)
        tx_p, ty_p = qx[nb_hi] - qx[nb_lo], qy[nb_hi] - qy[nb_lo]
        tl = np.maximum(np.sqrt(tx_p * tx_p + ty_p * ty_p), 1e-12)
        ds, i_s, da, i_a = outline.nearest_on_side(qx[mv], qy[mv], -side * ty_p / tl, side * tx_p / tl)
        use_side = ds < clear
        dist = np.where(use_side, ds, da)
        ni = np.where(use_side, i_s, i_a)
        need = np.maximum(np.where(use_side, clear, body) - dist, 0.0)
        if need.any():
            # the push a point needs (its nearest return's distance short of the target), spread along the path
            # (a Gaussian of sigma_c / 2, never less than each point needs) so that it leaves no kink
            full = np.zeros(ns)
            full[mv] = need
            half = min(int(math.ceil(1.5 * sig_c)), ns - 1)
            if half >= 1:
                full = np.maximum(full, np.convolve(full, _gauss_kernel(round(0.5 * sig_c, 6), half), "same")[:ns])
            push = full[mv]
            # along the path's normal away from the followed side: one smooth direction field
            awx, awy = side * ty_p / tl, -side * tx_p / tl
            dd = np.maximum(dist, 1e-9)
            cos_t = (awx * (qx[mv] - outline.x[ni]) + awy * (qy[mv] - outline.y[ni])) / dd
            push = push / np.maximum(cos_t, 0.5)
            qx, qy = qx.copy(), qy.copy()
            qx[mv] += push * awx
            qy[mv] += push * awy
            close = np.union1d(close, mv[push > 0.0])
            kappa = curvature(qx, qy)
    s = _arc_length(qx, qy)

    # -- 6. speed profile ----------------------------------------------------------------------------------------
    stop_s = math.inf
    if close.shape[0]:
        blocked = close[outline.min_dist(qx[close], qy[close]) < 0.99 * body]
        if blocked.shape[0]:
            stop_s = float(s[blocked[0]])
    bumper = vehicle.front_overhang
    if not math.isfinite(stop_s) and not open_end and qx[-1] ** 2 + qy[-1] ** 2 < cfg.reliable_range ** 2:
        stop_s = float(s[-1])
        # where the car stands on it: the rear axle's station (the path is the LiDAR's, lidar_x ahead of it)
        s_car = _station(qx, qy, s, -vehicle.lidar_x, -vehicle.lidar_y)
        if not held and float(stop_speed(model, np.array([stop_s - s_car - bumper]))[0]) < MIN_PATH_SPEED:
            return invalid_path("too_short")  # it ends where the car stands: no path to drive on
    v = np.minimum(v_cap, np.sqrt(cfg.lateral_accel / np.maximum(np.abs(kappa), 1e-9)))
    if math.isfinite(stop_s):
        v = np.minimum(v, stop_speed(model, stop_s - s - bumper))
        v[s >= stop_s] = 0.0
    w2 = v * v + 2.0 * cfg.decel * s
    v = np.sqrt(np.maximum(np.minimum.accumulate(w2[::-1])[::-1] - 2.0 * cfg.decel * s, 0.0))
    return ReferencePath(np.column_stack((qx, qy)), s, kappa, v, True, "ok", stop_s, held and math.isfinite(stop_s))


def _walk_path(x: np.ndarray, y: np.ndarray, u: np.ndarray, rsid: np.ndarray, sid: np.ndarray, idx: np.ndarray,
               sb: np.ndarray, seen_jump: np.ndarray, edge_start: np.ndarray, edge_end: np.ndarray, vx: np.ndarray,
               vy: np.ndarray, outline: _Outline,
               side: int, d: float, clear: float, body: float, vehicle: VehicleParams, cfg: ReferenceConfig,
               model: StoppingDistance, v_cap: float) -> ReferencePath:
    """Stages 2-4 of the method "walk" (module docstring), then `_finish`: the walk over the scan's returns
    (x, y) [m] (arc parameter u of stage 1, surface rsid) joined by chords, and the virtual walls' samples
    (vx, vy) [m]; the start from the resampled outline (samples of surface sid, followed-side indices idx, side *
    bearing sb)."""
    n_real = x.shape[0]
    rx, ry = -vehicle.lidar_x, -vehicle.lidar_y
    ox, oy = np.concatenate((x, vx)), np.concatenate((y, vy))
    # consecutive returns of one surface are joined by chords (the virtual walls' samples are not: straight,
    # h apart, their level set within ~1 cm of the line) ...
    chord = np.zeros(max(ox.shape[0] - 1, 0), dtype=bool)
    chord[:n_real - 1] = rsid[1:] == rsid[:-1]
    # ... and across a depth jump (rsid steps by one at each, in order) where the nearer surface goes on (its far
    # side lies on its line ahead: a wall seen at grazing incidence), not where it ends (a wall end, rounded at d)
    chord[np.flatnonzero(rsid[1:] != rsid[:-1])] = seen_jump & ~edge_end[:-1] & ~edge_start[1:]
    # the walk leads forward from its start: the surface's tangent there (from the resampled outline's
    # neighbours on one surface, h apart: the returns' own neighbours are within the range noise; an isolated
    # sample: across the direction to the rear axle), oriented with the wall on `side`, has x > 0. A wall the car
    # heads into at an angle, crossing to the followed side ahead, is walked backwards: no start
    cand = idx[sb[idx] >= 0.0]
    if cand.shape[0] == 0:
        return invalid_path("no_offset")
    n_s = sid.shape[0]
    hi = np.minimum(cand + 1, n_s - 1)
    lo = np.maximum(cand - 1, 0)
    hi = np.where(sid[hi] == sid[cand], hi, cand)
    lo = np.where(sid[lo] == sid[cand], lo, cand)
    sx, sy = outline.x, outline.y
    tx, ty = sx[hi] - sx[lo], sy[hi] - sy[lo]
    gx, gy = rx - sx[cand], ry - sy[cand]
    lone = tx * tx + ty * ty < 1e-18
    tx, ty = np.where(lone, -gy, tx), np.where(lone, gx, ty)
    # oriented: the wall on `side` of the direction of travel, i.e. the rear axle on the other side
    flip = side * (tx * gy - ty * gx) > 0.0
    tx = np.where(flip, -tx, tx)
    forward = cand[tx > 0.0]
    pool = forward if forward.shape[0] else cand
    start = int(pool[np.argmin((sx[pool] - rx) ** 2 + (sy[pool] - ry) ** 2)])
    # a surface's end that is no wall end (the surface goes on beyond the scan's view, or beyond beams without a
    # return) is a limit of what the scan tells: the walk stops there, it does not round it
    first = np.r_[True, rsid[1:] != rsid[:-1]]
    last = np.r_[rsid[1:] != rsid[:-1], True]
    limit = (first & ~edge_start[rsid]) | (last & ~edge_end[rsid])
    limit[:-1] &= ~(last[:-1] & chord[:n_real - 1])
    limit[1:] &= ~(first[1:] & chord[:n_real - 1])
    # each return's facing: its surface's normal (the chord between the points FACING_BASE either side along the
    # surface; a lone return: its beam, backwards), towards the sensor. The virtual walls' samples face the walk
    u0 = u[np.flatnonzero(first)][rsid]
    u1 = u[np.flatnonzero(last)][rsid]
    ua, ub = np.clip(u - FACING_BASE, u0, u1), np.clip(u + FACING_BASE, u0, u1)
    fx_, fy_ = np.interp(ub, u, x) - np.interp(ua, u, x), np.interp(ub, u, y) - np.interp(ua, u, y)
    fl = np.sqrt(fx_ * fx_ + fy_ * fy_)
    rr = np.maximum(np.sqrt(x * x + y * y), 1e-9)
    nx_ = np.where(fl > 1e-9, -fy_ / np.maximum(fl, 1e-12), -x / rr)
    ny_ = np.where(fl > 1e-9, fx_ / np.maximum(fl, 1e-12), -y / rr)
    sgn = np.where(nx_ * x + ny_ * y > 0.0, -1.0, 1.0)
    face_x = np.concatenate((nx_ * sgn, np.full(vx.shape[0], np.nan)))
    face_y = np.concatenate((ny_ * sgn, np.full(vx.shape[0], np.nan)))
    points = _Outline(ox, oy)  # the returns themselves (the resampled outline cuts a sharp corner by up to h / 2)
    cx, cy, open_end = _level_walk(ox, oy, chord, limit, face_x, face_y, (float(sx[start]), float(sy[start])),
                                   (rx, ry), side, d, cfg.spacing, cfg.max_length, cfg.fan_angle, cfg.max_range)
    if cx.shape[0] >= 2:
        blocked = np.flatnonzero(points.min_dist(cx, cy) < body)
        if blocked.shape[0]:
            cx, cy, open_end = cx[:blocked[0]], cy[:blocked[0]], False
    if cx.shape[0] < 2:
        return invalid_path("no_offset")
    return _finish(cx, cy, open_end, points, side, clear, body, vehicle, cfg, model, v_cap)
