r"""Moving objects: clusters of returns tracked from scan to scan, with a velocity where the scan shows one.

What it is for. Seen as a still picture, each scan makes a person who walks towards the path the car is about to
take a constraint where they stand now, not where they will be. The MPC predicts its own body over a 2 s horizon;
this module gives it the objects' motion to predict theirs, and the safety monitor the same to stop before a
moving object could meet the car (safety.monitor, "Moving objects")
(mpc_wall.corridor_mpc: a moving object's points are kept where they are AND added at their predicted place at
every stage, so a prediction only ever adds constraints).

Frames. The rear-axle frame of the current scan (x forward, y left) [m]; an odometry-like frame O integrated from
the car's motion (the signed arc length ds [m] on the arc of curvature kappa [1/m] since the previous scan: the
same dead reckoning as safety.rear) holds the tracks and the recent scans. Velocities are the objects' own, in O,
returned rotated into the current rear-axle frame [m/s] (the car's motion taken out: a wall has none).

Per scan (`MovingObjects.update`):

0. The car's motion. Dead reckoning from the commanded steering is off by the wheels' lag and the tyres' slip
   (0.1 rad of steering at 2 m/s turns the car 0.12 rad more or less in 0.2 s: a box 3 m away would seem to
   move at 1.8 m/s), so the motion since the previous scan is registered on the scan (match_motion): the
   surface returns (clusters longer than MAX_SIZE: what may move does not tell the car's motion) onto the
   previous scan's, point to line (each previous return's normal across the chord of NORMAL_SPAN along its
   cluster), Gauss-Newton with the dead reckoning as a prior. The prior is tight on the distance driven (a
   measured speed is good to a few %; MATCH_PRIOR_T_ESTIMATED when the speed is estimated from the commands) and
   loose on the turn; a wall that shows no feature along itself does not tell the distance, and then the prior
   holds it.
1. Clusters. Consecutive valid returns (ascending beam angle) belong to one cluster when they are within
   LINK_GAP + LINK_BEAMS r Delta_i of each other (r the range, Delta_i the angle between the two beams: the
   spacing of returns on a surface seen head on, LINK_BEAMS of them so a dropout does not break it).
   A cluster is an object candidate when it has >= MIN_POINTS returns, its extent (the diagonal of its
   points' bounding box, >= the largest distance between two of them) is <= MAX_SIZE (a person, a chair, a small robot) and both its ends are its own
   silhouette: the return on the beam next to an end (within OCCLUDER_BEAMS beam spacings) is not nearer than
   the end, and the end is not on the field of view's first or last beam. A piece of a surface that is cut by
   something in front of it (or by the field of view) has an end that slides as the car moves: its centroid
   moves, the surface does not. Longer clusters are surfaces and never move; so is everything with fewer
   returns (too few to tell motion from the beams' sampling: a surface seen obliquely breaks into single
   returns).
2. Association. Each candidate's centroid c (in O) goes to the nearest live track whose predicted centroid
   (last centroid + velocity x elapsed) is within GATE + MAX_SPEED x elapsed, one candidate per track, nearest
   pairs first; the rest start tracks. Tracks not seen for TRACK_TIMEOUT are dropped.
3. Velocity. A track's velocity is its displacement over the baseline, u = D / (t - t_b), with t_b the time of
   the track's latest sample at least BASELINE old (none within BASELINE_MAX: no velocity). D registers the
   cluster's returns onto the surface of the scan at t_b (its linked returns as a polyline; translation-only ICP,
   point to surface: REGISTER_STEPS rounds of nearest surface points within REGISTER_MATCH, D the mean offset of
   the pairs), started from the centroids' displacement c - c_b and from 0, the better fit (median distance) of
   the two: the centroid of a box shifts by up to half its size when another face turns into view (and a track
   may have taken another face of it), its faces do not. Over BASELINE = 0.2 s a person at 1 m/s moves 0.2 m,
   ten times the worst range noise (2 cm).
4. Moving or not. A velocity is believed only when the motion explains the returns better than standing
   still: with D(d) the median over the cluster's returns p of the distance from p - d to the surface of the scan
   at t_b (in O),

       moving  iff  MIN_SPEED <= |u| <= MAX_SPEED,  |D| >= SAMPLING r Delta,
                    n / n_b in [1 / COUNT_RATIO, COUNT_RATIO],  EXPLAIN_RATIO D(D) + EXPLAIN_FLOOR <= D(0)

   (n, n_b: the cluster's returns now and at t_b; r Delta the spacing of the beams (Delta: the scan's angle
   increment) at the cluster's nearest range r: a shift smaller than that is what the beams' sampling of a
   surface can fake -- ~2 cm at 4 m for a Hokuyo, 0.19 m for a 100-beam LiDAR, whose objects must move
   >= 0.95 m/s at 4 m, 0.48 m/s at 2 m to count).
   A surface whose visible part slides or grows has its returns on the old surface (D(0) small, and the
   registration from 0 stays there) or changes its count; a person who walks is where the old scan had nothing,
   and moved back by D they land on their old surface. EXPLAIN_RATIO = 2: the motion must halve the misfit;
   EXPLAIN_FLOOR = 5 mm: and gain more than that (a noise-free return of a standing object lies on its old surface,
   and its centroid's drift along a flat face, which the registration cannot see, must not count as motion).

5. Predicted on. A track last seen moving (its velocity believed) less than COAST_TIME ago that is not seen moving
   on this scan -- it left the field of view (a person walking into the car's flank from behind a 270 deg LiDAR),
   is occluded, its cluster merged or its velocity failed step 4 -- is predicted on: its last moving returns moved
   at its last velocity, into the current frame (`Motion.ghost_*`). It is dropped when the scan sees through it:
   more than half of its predicted points lie on beams (within the field of view, a return within one beam
   spacing of their bearing from the LiDAR; given the whole scan's `beams`, a beam without a return sees through
   too) whose return is more than SEEN_THROUGH beyond them. A person walks on for a second; one who stopped in
   view is seen through once most of the prediction has walked off their own silhouette (~0.2-0.4 s at 1 m/s).

6. A person who stops is still a person. Each return of a track's cluster carries the time since the track was
   last seen moving (step 4; `Motion.stood` [s], inf: never), once it has been seen moving on MOVER_SCANS scans
   in a row (one false velocity on something that stands -- a box driven past, seen by a 100-beam LiDAR -- does
   not make it a mover; a walker is seen moving on every scan): a person who stops in the lane may walk on any
   moment, and is no piece of the wall to follow round (the corridor MPC's reference path takes them for an
   obstacle to wait for: mpc_wall.reference, `obstacles`). `Motion.movers`: seen moving within MOVER_MEMORY;
   `Motion.standing`: a mover not moving now and not seen moving for STAND_AFTER (a walker whose velocity fails
   step 4 on one scan is not standing). After MOVER_MEMORY without motion the object is part of the scene again:
   a false velocity on something that stands (a few scans in a thousand with a 100-beam LiDAR driving past boxes)
   must not hold the car for ever, and the car waits for a standing person at most that long. The mark is the
   track's: on a scan where its cluster is no candidate (an end occluded, too few returns) the returns carry none,
   and a track that is lost (not seen for TRACK_TIMEOUT), or a tracker that starts again, takes it with it. Only
   what the tracker sees moving gets it: a person who walked in while too far away for their cluster to be
   tracked (>= MIN_POINTS returns: ~3 m for a 100-beam LiDAR on a 0.4 m person) stands like any other object.

Everything else returns velocity 0 (static: the behaviour without this module). A gap in the scans (> MAX_GAP), a
scan without returns (the car's motion across it is not seen), a stamp that does not advance, or a motion that is
not finite or larger than MAX_STEP starts again from this scan (no velocities until BASELINE has passed).

Not modelled: objects that merge with a wall (within the link gap of it) move with it (not at all); an object
that changes direction is predicted straight on (also out of sight: one that turns behind the car is not seen); occlusion of one object by another. Without odometry, an error of
the speed estimate along walls that show nothing along themselves is not seen: small objects then seem to move
at that error (the MPC keeps clear of where they would be: more room taken, never less clearance).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from mpc_wall.safety.rear import arc_motion

#: consecutive returns within LINK_GAP + LINK_BEAMS r Delta of each other belong to one cluster [m], [-]
LINK_GAP = 0.1
LINK_BEAMS = 2.0
#: a cluster with at least this many returns ... [-]
MIN_POINTS = 3
#: ... and at most this extent is an object that may move [m]
MAX_SIZE = 1.0
#: a return this many beam spacings or fewer beside a cluster's end, nearer than it, occludes that end [-]
OCCLUDER_BEAMS = 2.5
#: a track takes a candidate within this + MAX_SPEED x the time since it was seen [m]
GATE = 0.15
#: speeds outside [MIN_SPEED, MAX_SPEED] are not believed [m/s] (standing, noise / a wrong association)
MIN_SPEED = 0.3
MAX_SPEED = 4.0
#: the velocity is the displacement over at least BASELINE, at most BASELINE_MAX [s]
BASELINE = 0.2
BASELINE_MAX = 0.5
#: a displacement over the baseline must be at least this share of the beam spacing at the object's range [-]
SAMPLING = 1.0
#: the returns' count may change by at most this factor over the baseline [-]
COUNT_RATIO = 1.5
#: the motion must bring the returns this many times nearer the old surface than standing still does [-], and
#: standing still must misfit by at least this more [m] (a noise-free return on its old surface misfits by ~0)
EXPLAIN_RATIO = 2.0
EXPLAIN_FLOOR = 0.005
#: the registration: steps, and the largest distance of a matched pair [m]
REGISTER_STEPS = 8
REGISTER_MATCH = 0.1
REGISTER_SAME = 0.02  # [m] a centroids' shift this small starts only from 0
#: the car's motion registered from the scan (step 0): at most this many returns, at least this many pairs,
#: Gauss-Newton steps, the pairs' largest distance [m], the returns' noise [m], the dead reckoning's standard
#: deviations (translation [m] and rotation [rad], a constant and a part per metre driven)
MATCH_POINTS = 200
MATCH_MIN = 20
MATCH_STEPS = 6
MATCH_RADIUS = 0.2
MATCH_NOISE = 0.02
MATCH_PRIOR_T = 0.002
MATCH_PRIOR_T_PER_M = 0.05
MATCH_PRIOR_T_ESTIMATED = 0.3
MATCH_PRIOR_R = 0.005
MATCH_PRIOR_R_PER_M = 0.3
#: a return's normal is the direction across the chord of its cluster over this length [m]
NORMAL_SPAN = 0.2
#: a track not seen for this long is dropped [s]
TRACK_TIMEOUT = 0.3
#: a scan more than this after the previous one starts again [s]; a larger motion per scan is no estimate [m]
MAX_GAP = 0.5
MAX_STEP = 1.0
#: a moving object no longer seen moving is predicted on at its last velocity for this long [s] (step 5) ...
COAST_TIME = 1.0
#: ... until the scan sees this far beyond it [m] on the beams of most of its points
SEEN_THROUGH = 0.1
#: an object seen moving is a mover for this long after [s], standing once not seen moving for STAND_AFTER [s]
#: (step 6)
MOVER_MEMORY = 10.0
STAND_AFTER = BASELINE
#: ... once seen moving on this many scans in a row [-]
MOVER_SCANS = 3


@dataclass
class _Track:
    """One object: its centroids in O over time, and the returns' counts."""

    samples: deque = field(default_factory=deque)  # (t, cx, cy, n)
    u: tuple[float, float] = (0.0, 0.0)
    #: the last time it was seen moving: its returns (X, Y) in O [m], its velocity in O [m/s] and the time [s]
    moved: tuple[np.ndarray, np.ndarray, tuple[float, float], float] | None = None
    #: the last time it was seen moving [s] once a mover (step 6; -inf: none), and the scans in a row it was
    moving_at: float = -math.inf
    streak: int = 0

    @property
    def last(self) -> tuple[float, float, float, int]:
        return self.samples[-1]


def _empty() -> np.ndarray:
    return np.zeros(0)


@dataclass(frozen=True)
class Motion:
    """Per return of the scan given to `update`: the velocity [m/s] in the scan's rear-axle frame (0 for a
    static return) and whether it belongs to a moving object; and the points of moving objects the scan no
    longer shows moving, where they are predicted to be now (ghost_x, ghost_y [m], rear-axle frame), with the
    velocity they were last seen at (ghost_vx, ghost_vy [m/s]; step 5). `stood`: per return, the time [s] since
    its object was last seen moving (step 6; 0 moving now, inf never or no tracked object; None: 0 for the moving
    returns, inf for the rest); `movers` and `standing` read it."""

    vx: np.ndarray
    vy: np.ndarray
    moving: np.ndarray
    ghost_x: np.ndarray = field(default_factory=_empty)
    ghost_y: np.ndarray = field(default_factory=_empty)
    ghost_vx: np.ndarray = field(default_factory=_empty)
    ghost_vy: np.ndarray = field(default_factory=_empty)
    stood: np.ndarray | None = None

    @staticmethod
    def still(n: int) -> Motion:
        return Motion(np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool))

    @property
    def movers(self) -> np.ndarray:
        """Per return: it belongs to an object seen moving within MOVER_MEMORY, moving now or standing (step 6)."""
        return self.moving if self.stood is None else self.moving | (self.stood <= MOVER_MEMORY)

    @property
    def standing(self) -> np.ndarray:
        """Per return: it belongs to an object seen moving within MOVER_MEMORY, not for STAND_AFTER (step 6: a
        person who stopped)."""
        if self.stood is None:
            return np.zeros(self.moving.shape, dtype=bool)
        return ~self.moving & (self.stood >= STAND_AFTER) & (self.stood <= MOVER_MEMORY)

    @property
    def any(self) -> bool:
        """Whether anything moves: a moving return or a predicted one."""
        return bool(self.moving.any()) or self.ghost_x.shape[0] > 0

    def points(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The moving points now (x, y [m], vx, vy [m/s]): the moving ones of the returns (x, y) this Motion is of,
        then the predicted ones."""
        k = self.moving
        return (np.concatenate((x[k], self.ghost_x)), np.concatenate((y[k], self.ghost_y)),
                np.concatenate((self.vx[k], self.ghost_vx)), np.concatenate((self.vy[k], self.ghost_vy)))


def _links(x: np.ndarray, y: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Whether each pair of consecutive returns is linked (step 1): within LINK_GAP + LINK_BEAMS r Delta -> (n-1,)."""
    gap = np.hypot(np.diff(x), np.diff(y))
    r = np.minimum(ranges[:-1], ranges[1:])
    return gap <= LINK_GAP + LINK_BEAMS * r * np.abs(np.diff(angles))


def clusters(x: np.ndarray, y: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> list[np.ndarray]:
    """Indices of the clusters of step 1 (module docstring), in beam order: consecutive returns (x, y) [m] at
    `ranges` [m] and beam `angles` [rad] linked within LINK_GAP + LINK_BEAMS r Delta."""
    if x.shape[0] == 0:
        return []
    return np.split(np.arange(x.shape[0]), np.flatnonzero(~_links(x, y, ranges, angles)) + 1)


def _occluded(idx: np.ndarray, ranges: np.ndarray, angles: np.ndarray, spacing: float, lo: float, hi: float
              ) -> bool:
    """Whether an end of the cluster idx is not its own silhouette (step 1): on the field of view's first or
    last beam (lo, hi [rad]), or a nearer return within OCCLUDER_BEAMS beam spacings beside it."""
    i0, i1 = int(idx[0]), int(idx[-1])
    edge = 0.5 * spacing
    if angles[i0] <= lo + edge or angles[i1] >= hi - edge:
        return True
    limit = OCCLUDER_BEAMS * spacing
    for end, nb in ((i0, i0 - 1), (i1, i1 + 1)):
        if 0 <= nb < ranges.shape[0] and abs(angles[nb] - angles[end]) <= limit and ranges[nb] < ranges[end]:
            return True
    return False


def _surface(X: np.ndarray, Y: np.ndarray, link: np.ndarray) -> np.ndarray:
    """An old scan's surface in O: the segments (S, 4) between linked consecutive returns, and each return with
    no linked neighbour as a segment of length 0."""
    k = np.flatnonzero(link)
    seg = np.stack((X[k], Y[k], X[k + 1], Y[k + 1]), axis=1)
    alone = np.ones(X.shape[0], dtype=bool)
    alone[k] = False
    alone[k + 1] = False
    pts = np.stack((X[alone], Y[alone], X[alone], Y[alone]), axis=1)
    return np.concatenate((seg, pts))


def _nearest_on(px: np.ndarray, py: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each point p the nearest point on the segments (S, 4) -> (distance [m], x, y) (P,)."""
    ax, ay = seg[:, 0][None, :], seg[:, 1][None, :]
    ex, ey = seg[:, 2][None, :] - ax, seg[:, 3][None, :] - ay
    ll = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(ll > 0.0, ((px[:, None] - ax) * ex + (py[:, None] - ay) * ey) / ll, 0.0)
    u = np.clip(u, 0.0, 1.0)
    qx, qy = ax + u * ex, ay + u * ey
    d2 = (px[:, None] - qx) ** 2 + (py[:, None] - qy) ** 2
    j = d2.argmin(axis=1)
    r = np.arange(px.shape[0])
    return np.sqrt(d2[r, j]), qx[r, j], qy[r, j]


def _number(value: object) -> float:
    """A float of any real number (numpy scalars included); NaN for anything else (text included)."""
    if isinstance(value, (bool, str, bytes)) or value is None:
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _register(px: np.ndarray, py: np.ndarray, seg: np.ndarray, dx: float, dy: float) -> tuple[float, float]:
    """The translation (dx, dy) [m] that brings the points p back onto the old surface `seg`, from the given
    start: REGISTER_STEPS rounds of matching each p - d to its nearest surface point q and taking d = the mean
    p - q over the pairs closer than REGISTER_MATCH (a translation-only ICP, point to surface: along a flat face
    only the face's ends pull, so the start's drift along it mostly stays; the acceptance test of step 4 judges
    the result)."""
    for _ in range(REGISTER_STEPS):
        dist, qx, qy = _nearest_on(px - dx, py - dy, seg)
        close = dist <= REGISTER_MATCH
        if not close.any():
            break
        ndx, ndy = float(np.mean(px[close] - qx[close])), float(np.mean(py[close] - qy[close]))
        done = math.hypot(ndx - dx, ndy - dy) < 1e-4
        dx, dy = ndx, ndy
        if done:
            break
    return dx, dy


@dataclass(frozen=True)
class _Reference:
    """A scan to register the next one on: its returns (x, y) [m] in its rear-axle frame, their unit normals
    (nx, ny) (NaN for a return alone in its cluster) and a k-d tree of the returns."""

    x: np.ndarray
    y: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    tree: cKDTree

    @staticmethod
    def of(x: np.ndarray, y: np.ndarray, parts: list[np.ndarray]) -> _Reference:
        """The reference of a scan's returns and its clusters: each return's normal from the chord between the
        returns about NORMAL_SPAN apart along its cluster (K_i = NORMAL_SPAN / (2 d_i) returns either side, d_i
        the distance to the next return, within the cluster: adjacent returns of a Hokuyo are 5 mm apart at 1 m,
        less than the range noise, and their chord's direction is noise)."""
        n = x.shape[0]
        nx, ny = np.full(n, np.nan), np.full(n, np.nan)
        if n > 1:
            first = np.repeat([int(p[0]) for p in parts], [p.shape[0] for p in parts])
            last = np.repeat([int(p[-1]) for p in parts], [p.shape[0] for p in parts])
            gap = np.hypot(np.diff(x), np.diff(y))
            gap = np.concatenate((gap, gap[-1:]))
            k = np.clip(np.rint(0.5 * NORMAL_SPAN / np.maximum(gap, 1e-6)), 1, n).astype(int)
            i = np.arange(n)
            hi_, lo_ = np.minimum(i + k, last), np.maximum(i - k, first)
            tx, ty = x[hi_] - x[lo_], y[hi_] - y[lo_]
            ln = np.hypot(tx, ty)
            good = ln > 0.0
            nx[good], ny[good] = -ty[good] / ln[good], tx[good] / ln[good]
        return _Reference(x, y, nx, ny, cKDTree(np.column_stack((x, y))) if n else cKDTree(np.zeros((1, 2))))


def match_motion(px: np.ndarray, py: np.ndarray, prev: _Reference, guess: tuple[float, float, float], ds: float,
                 measured: bool = True) -> tuple[float, float, float]:
    """Step 0: the car's motion (dx, dy [m], dpsi [rad]: the current rear-axle frame in the previous one) that
    registers the current scan's surface returns p (rear-axle frame) onto the previous scan's, point to line
    (Gauss-Newton on sum w_i (n_j . (R p_i + d - o_j))^2 / MATCH_NOISE^2 + the dead reckoning `guess` as a prior,
    standard deviations MATCH_PRIOR_T + MATCH_PRIOR_T_PER_M |ds| [m] (MATCH_PRIOR_T_ESTIMATED per m when the
    speed is not `measured` but estimated from the commands) and MATCH_PRIOR_R + MATCH_PRIOR_R_PER_M |ds| [rad];
    nearest previous return o_j within MATCH_RADIUS, Cauchy weights w_i). Where the walls do not tell a
    direction (a straight corridor along itself) the prior holds it; with fewer than MATCH_MIN pairs the guess is
    the answer."""
    if px.shape[0] > MATCH_POINTS:
        k = np.linspace(0, px.shape[0] - 1, MATCH_POINTS).astype(int)
        px, py = px[k], py[k]
    g = np.array(guess, dtype=float)
    if px.shape[0] < MATCH_MIN or prev.x.shape[0] < MATCH_MIN:
        return guess
    per_m = MATCH_PRIOR_T_PER_M if measured else MATCH_PRIOR_T_ESTIMATED
    prior = np.array([MATCH_PRIOR_T + per_m * abs(ds)] * 2
                     + [MATCH_PRIOR_R + MATCH_PRIOR_R_PER_M * abs(ds)]) ** -2
    z = g.copy()
    for _ in range(MATCH_STEPS):
        c, s = math.cos(z[2]), math.sin(z[2])
        qx, qy = c * px - s * py + z[0], s * px + c * py + z[1]
        dist, j = prev.tree.query(np.column_stack((qx, qy)), distance_upper_bound=MATCH_RADIUS)
        ok = np.isfinite(dist)
        ok[ok] = np.isfinite(prev.nx[j[ok]])
        if int(ok.sum()) < MATCH_MIN:
            return guess
        jj = j[ok]
        nx, ny = prev.nx[jj], prev.ny[jj]
        r = nx * (qx[ok] - prev.x[jj]) + ny * (qy[ok] - prev.y[jj])
        jt = nx * (-s * px[ok] - c * py[ok]) + ny * (c * px[ok] - s * py[ok])
        J = np.column_stack((nx, ny, jt))
        w = 1.0 / (1.0 + (r / MATCH_NOISE) ** 2) / MATCH_NOISE ** 2
        H = J.T @ (J * w[:, None]) + np.diag(prior)
        b = J.T @ (w * r) + prior * (z - g)
        step = np.linalg.solve(H, -b)
        z += step
        if abs(step[0]) + abs(step[1]) < 1e-4 and abs(step[2]) < 1e-5:
            break
    return float(z[0]), float(z[1]), float(z[2])


class MovingObjects:
    """The tracker of the module docstring: `update(...)` once per scan -> Motion of its returns."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything (the next scan starts again)."""
        self._stamp = math.nan
        self._since = math.nan  # the stamp of the first scan since the tracker started again
        self._pose = (0.0, 0.0, 0.0)  # the current rear-axle frame in O
        self._scans: deque = deque()  # (t, surface (S, 4)) the recent scans' surfaces in O
        self._tracks: list[_Track] = []
        self._coasting: list[_Track] = []  # tracks dropped (not seen for TRACK_TIMEOUT) still predicted (step 5)
        self._prev: tuple | None = None  # the previous scan (x, y, clusters), for the motion's registration

    @property
    def since(self) -> float:
        """The stamp [s] of the first scan since the tracker last started again (nan: none yet): no velocity comes
        before BASELINE after it."""
        return self._since

    @property
    def tracks(self) -> int:
        """The number of live tracks."""
        return len(self._tracks)

    def update(self, stamp: float, ds: float, curvature: float, x: np.ndarray, y: np.ndarray,
               ranges: np.ndarray, angles: np.ndarray, fov: tuple[float, float] | None = None,
               measured: bool = True, increment: float | None = None,
               beams: tuple[np.ndarray, np.ndarray] | None = None) -> Motion:
        """A new scan at `stamp` [s] after the car drove ds [m] (signed) on an arc of `curvature` [1/m]: its
        valid returns (x, y) [m] in the rear-axle frame, their `ranges` [m] and beam `angles` [rad] (ascending),
        the field of view (first, last beam angle) [rad] (None: the first and last return's); `measured`: ds
        comes from a measured speed (odometry), not one estimated from the commands; `increment`: the scan's
        beam spacing [rad] (None: the median angle between the valid returns); `beams`: the whole scan's beam
        angles [rad] and ranges [m] (inf: no return, free; NaN: unknown), which step 5 looks through (None: the
        returns only, so a beam without a return is no evidence).
        Never raises on bad values: they start the tracker again (every return static)."""
        try:
            x, y = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
            ranges, angles = np.asarray(ranges, dtype=float).ravel(), np.asarray(angles, dtype=float).ravel()
        except (TypeError, ValueError):
            self.reset()
            return Motion.still(0)
        n = x.shape[0]
        if n == 0 or not (y.shape[0] == ranges.shape[0] == angles.shape[0] == n) or not (
                np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(ranges))
                and np.all(np.isfinite(angles))):
            self.reset()
            return Motion.still(n)
        t, ds, curvature = _number(stamp), _number(ds), _number(curvature)
        dt = t - self._stamp
        inc = abs(_number(increment))
        spacing = inc if inc > 0.0 else (float(np.median(np.abs(np.diff(angles)))) if n > 1 else 0.0)
        lo, hi = float(angles[0]), float(angles[-1])
        try:
            f0, f1 = (_number(v) for v in fov) if fov is not None else (math.nan, math.nan)
        except (TypeError, ValueError):
            f0 = f1 = math.nan
        if math.isfinite(f0) and math.isfinite(f1):
            lo, hi = min(f0, f1), max(f0, f1)
        link = _links(x, y, ranges, angles)
        parts = np.split(np.arange(n), np.flatnonzero(~link) + 1)
        objects, surface = [], np.ones(n, dtype=bool)
        for idx in parts:
            ext = math.hypot(np.ptp(x[idx]), np.ptp(y[idx]))
            if ext <= MAX_SIZE:
                surface[idx] = False  # what may move does not tell the car's motion
                if idx.shape[0] >= MIN_POINTS and not _occluded(idx, ranges, angles, spacing, lo, hi):
                    objects.append(idx)
        ok = (math.isfinite(t) and 0.0 < dt <= MAX_GAP and math.isfinite(ds) and abs(ds) <= MAX_STEP
              and math.isfinite(curvature))
        if not ok:
            self.reset()
            if not math.isfinite(t):
                return Motion.still(n)
            self._since = t
        else:
            guess = arc_motion(ds, curvature)
            dx, dy, dpsi = guess
            if self._prev is not None and (objects or self._tracks):
                # only motion within a track's life is ever compared: with nothing to track, dead reckoning
                dx, dy, dpsi = match_motion(x[surface], y[surface], _Reference.of(*self._prev), guess, ds,
                                            bool(measured))
            px, py, pth = self._pose
            c, s = math.cos(pth), math.sin(pth)
            self._pose = (px + c * dx - s * dy, py + s * dx + c * dy, pth + dpsi)
        self._stamp = t
        px, py, pth = self._pose
        c, s = math.cos(pth), math.sin(pth)
        X, Y = px + c * x - s * y, py + s * x + c * y
        while self._scans and t - self._scans[0][0] > BASELINE_MAX:
            self._scans.popleft()
        live = [tr for tr in self._tracks if t - tr.last[0] <= TRACK_TIMEOUT]
        self._coasting = [tr for tr in self._coasting + [tr for tr in self._tracks if t - tr.last[0] > TRACK_TIMEOUT]
                          if tr.moved is not None and t - tr.moved[3] <= COAST_TIME]
        self._tracks = live
        cands = [(idx, float(X[idx].mean()), float(Y[idx].mean())) for idx in objects]
        assigned = self._associate(cands, t)
        vx, vy, moving, stood = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool), np.full(n, math.inf)
        for (idx, cx, cy), tr in zip(cands, assigned, strict=True):
            tr.samples.append((t, cx, cy, idx.shape[0]))
            while t - tr.samples[0][0] > BASELINE_MAX:
                tr.samples.popleft()
            u = self._velocity(tr, X[idx], Y[idx], float(ranges[idx].min()) * spacing)
            tr.u = u if u is not None else (0.0, 0.0)
            if u is not None:
                # O -> the current rear-axle frame
                vx[idx] = c * u[0] + s * u[1]
                vy[idx] = -s * u[0] + c * u[1]
                moving[idx] = True
                tr.moved = (X[idx].copy(), Y[idx].copy(), u, t)
                tr.streak += 1
                if tr.streak >= MOVER_SCANS or math.isfinite(tr.moving_at):
                    tr.moving_at = t
            else:
                tr.streak = 0
            stood[idx] = t - tr.moving_at
        self._scans.append((t, _surface(X, Y, link)))
        self._prev = (x, y, parts)  # the reference for the next scan's registration, built when it is needed
        ghosts = self._coast(t, x, y, ranges, angles, spacing, lo, hi, beams)
        if ghosts is None:
            return Motion(vx, vy, moving, stood=stood)
        return Motion(vx, vy, moving, *ghosts, stood=stood)

    def _coast(self, t: float, x: np.ndarray, y: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
               spacing: float, lo: float, hi: float, beams: object = None) -> tuple[np.ndarray, ...] | None:
        """Step 5: the tracks last seen moving within COAST_TIME but not on this scan, their last moving returns
        moved on at their velocity, in the current rear-axle frame -> (x, y, vx, vy) or None. A track whose
        predicted points lie, for the most part, where this scan's beams (within the field of view lo..hi [rad],
        a return within one beam `spacing` of the point's bearing; with `beams`, the scan's beam nearest the
        bearing, a beam without a return seeing through) see more than SEEN_THROUGH beyond them is dropped: it is
        not there."""
        if not (self._tracks or self._coasting):
            return None
        out = []
        px, py, pth = self._pose
        c, s = math.cos(pth), math.sin(pth)
        # the LiDAR in the rear-axle frame (each return is r (cos a, sin a) from it)
        lx = float(np.median(x - ranges * np.cos(angles)))
        ly = float(np.median(y - ranges * np.sin(angles)))
        look_a, look_r = angles, ranges
        try:
            ba, br = (np.asarray(b, dtype=float).ravel() for b in beams) if beams is not None else (None, None)
        except (TypeError, ValueError):
            ba = br = None
        if ba is not None and ba.shape == br.shape and ba.shape[0] > 0 and np.all(np.isfinite(ba)):
            order = np.argsort(ba, kind="stable")
            look_a = ba[order]
            look_r = np.where(br[order] > 0.0, br[order], np.nan)  # <= 0, NaN: unknown; +inf: free
        for tr in self._tracks + self._coasting:
            if tr.moved is None or tr.moved[3] >= t:
                continue
            X, Y, u, t0 = tr.moved
            if t - t0 > COAST_TIME:
                tr.moved = None
                continue
            gx, gy = X + u[0] * (t - t0) - px, Y + u[1] * (t - t0) - py
            qx, qy = c * gx + s * gy, -s * gx + c * gy
            bearing = lo + np.mod(np.arctan2(qy - ly, qx - lx) - lo, 2.0 * math.pi)  # (a 0..2 pi scan too)
            rho = np.hypot(qx - lx, qy - ly)
            na = look_a.shape[0]
            j = np.clip(np.searchsorted(look_a, bearing), 1, na - 1) if na > 1 else np.zeros(bearing.shape[0], int)
            if na > 1:
                j = np.where(np.abs(look_a[j - 1] - bearing) < np.abs(look_a[j] - bearing), j - 1, j)
            seen = (bearing >= lo) & (bearing <= hi) & (np.abs(look_a[j] - bearing) <= spacing)
            with np.errstate(invalid="ignore"):
                through = seen & (look_r[j] > rho + SEEN_THROUGH)  # (NaN: unknown, never through)
            if 2 * int(through.sum()) > qx.shape[0]:
                tr.moved = None
                continue
            out.append((qx, qy, np.full(qx.shape[0], c * u[0] + s * u[1]), np.full(qx.shape[0], -s * u[0] + c * u[1])))
        if not out:
            return None
        return tuple(np.concatenate([o[i] for o in out]) for i in range(4))

    def _associate(self, cands: list, t: float) -> list[_Track]:
        """Step 2: a track for every candidate (existing or new)."""
        out: list[_Track | None] = [None] * len(cands)
        if self._tracks and cands:
            pairs = []
            for j, tr in enumerate(self._tracks):
                t0, tx, ty, _ = tr.last
                el = t - t0
                gx, gy = tx + tr.u[0] * el, ty + tr.u[1] * el
                gate = GATE + MAX_SPEED * el
                for i, (_, cx, cy) in enumerate(cands):
                    d = math.hypot(cx - gx, cy - gy)
                    if d <= gate:
                        pairs.append((d, i, j))
            pairs.sort()
            taken: set[int] = set()
            for _, i, j in pairs:
                if out[i] is None and j not in taken:
                    out[i] = self._tracks[j]
                    taken.add(j)
        for i in range(len(cands)):
            if out[i] is None:
                tr = _Track()
                self._tracks.append(tr)
                out[i] = tr
        return out  # type: ignore[return-value]

    def _velocity(self, tr: _Track, X: np.ndarray, Y: np.ndarray, sampled: float) -> tuple[float, float] | None:
        """Steps 3-4: the track's velocity in O [m/s] when the motion explains its returns (X, Y in O, the beam
        spacing at their range `sampled` [m]), else None."""
        t, cx, cy, n = tr.last
        base = None
        for sample in reversed(tr.samples):
            if t - sample[0] >= BASELINE:
                base = sample
                break
        if base is None:
            return None
        tb, bx, by, nb = base
        el = t - tb
        if not 1.0 / COUNT_RATIO <= n / nb <= COUNT_RATIO:
            return None
        old = next((sc for sc in self._scans if sc[0] == tb), None)
        if old is None:
            return None
        # the old surface where the returns can match: around them, and around them moved back by c - c_b
        seg = old[1]
        grow = REGISTER_MATCH + 0.02
        x0, x1 = float(X.min()) - grow, float(X.max()) + grow
        y0, y1 = float(Y.min()) - grow, float(Y.max()) + grow
        sx0, sx1 = np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2])
        sy0, sy1 = np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])
        ddx, ddy = cx - bx, cy - by
        near = ((sx0 <= max(x1, x1 - ddx)) & (sx1 >= min(x0, x0 - ddx))
                & (sy0 <= max(y1, y1 - ddy)) & (sy1 >= min(y0, y0 - ddy)))
        seg = seg[near]
        if seg.shape[0] == 0:
            return None
        static = float(np.median(_nearest_on(X, Y, seg)[0]))
        if static < EXPLAIN_FLOOR:  # on its old surface: no motion can pass step 4's test
            return None
        # the displacement: registering the returns onto the old scan's surface, from the centroids' shift and
        # from standing still; the better fit of the two
        fits = []
        starts = [(0.0, 0.0)] if math.hypot(cx - bx, cy - by) < REGISTER_SAME else [(cx - bx, cy - by), (0.0, 0.0)]
        for start in starts:
            dx, dy = _register(X, Y, seg, *start)
            fits.append((float(np.median(_nearest_on(X - dx, Y - dy, seg)[0])), dx, dy))
        moved, dx, dy = min(fits)
        u = (dx / el, dy / el)
        if not MIN_SPEED <= math.hypot(*u) <= MAX_SPEED or math.hypot(dx, dy) < SAMPLING * sampled:
            return None
        return u if EXPLAIN_RATIO * moved + EXPLAIN_FLOOR <= static else None
