"""Procedural worlds with drivable routes, for `mpc-wall generalise`; deterministic in (family, seed).

Families (`FAMILIES`; the drawn ranges are `PARAM_RANGES`):

* corridor  corridors and hallway loops: straight runs, gentle bends (arcs), sharp inside / outside
            corners, T-junctions, side corridors and dead-end stubs.
* texture   corridors whose followed wall has doorways into rooms, alcoves, pillars, glass, clutter,
            a few cm of jitter, and arc bends.
* track     race-track loops: a smooth random closed curve with a random width profile.
* people    corridors with people (`MovingBox`) stepping out of doorways in the other wall into the
            lane ahead of the car, standing, then leaving; and static boxes (wall segments, so they are
            in the rasterised map too) standing against the followed wall, partly blocking its lane.
* stata     routes along the walls of the shipped MIT Stata basement map (`builtin_map`).

Geometry (world frame x / y [m], angles [rad], "left" = counter-clockwise, left(d) = (-d_y, d_x)):

Corridors. A corridor is a centreline polyline C_0 .. C_n of width w [m]. A wall is the miter offset
of C by a signed distance off = +-w/2 (left positive): at a vertex with incoming / outgoing unit
directions a, b (turn angle phi = angle(a, b)) the wall vertex is

    W = C + m off / cos(phi / 2),     m = (left(a) + left(b)) / |left(a) + left(b)|,

so corners are sharp, as in buildings. On leg k (C_k -> C_k+1, direction d_k) a wall is described in
leg coordinates (u, v): u [m] along d_k from C_k, v [m] outward from the wall line (v < 0 = into the
corridor):

    P(u, v) = C_k + u d_k + (w/2 + v) m_k,      m_k = that wall's outward normal.

Wall features (doorways with rooms, alcoves, pillars, glass, branches) are detours or gaps of the wall
line in these coordinates. The followed wall (side -1: the right wall, +1: the left) is at
off = side w/2; n_away = -side left(t) is the path normal pointing away from it (t = path tangent).

Corner classes (a wall follower keeps its wall): an INSIDE corner turns away from the followed wall (the
followed wall meets a wall ahead: concave), an OUTSIDE corner turns towards it (the followed wall turns
away: convex). Openings wider than a doorway (side corridors, dead-end stubs, the stub of a T-junction)
are cut into the NON-followed wall only. At a T-junction the route turns towards the followed side, into
the branch a follower takes; the other branch is a stub straight ahead, closed after 1-3 m. Its outer
wall replaces the miter vertex by E1, E2, Q: Q = the incoming followed-wall line meets the outgoing
other-wall line, E2 = Q + L_stub a, E1 = E2 moved across to the incoming other-wall line.

Route. The reference path is the centreline with every vertex rounded by a circular arc of radius
R_path = vehicle.min_turning_radius + 0.25 m (tangent length R_path tan(|phi|/2), which must fit in
the legs), shifted away from the followed wall by half the protrusion of whatever stands against it
(pillars, clutter, boxes): the centre of the free lane; resampled every PATH_STEP. A sharp corner of
turn phi keeps the arc R_path - (R_path - w/2) / cos(phi/2) from the inner wall vertex; requiring at
least c_path = body half-width + PATH_MARGIN gives the sharpest corner a width admits,

    phi_max(w) = 2 acos((R_path - w/2) / (R_path - c_path))      (any angle when R_path <= w/2),

so narrow corridors (1.2 m: about 90 deg) get milder corners than wide ones (>= 2 m: up to 150 deg).
The path starts START_BEHIND after the corridor's closed start and ends at the finish gate, END_AHEAD
before the corridor's open end; on loops it covers 85-95 % of the loop and the gate is just behind the
start.

Tracks (two styles, 50/50; walls at +-w/2 along the centre's normals, w = a random width profile).
"polar": a closed curve r(theta) = R0 (1 + lambda sum_k a_k cos(k theta + psi_k)) (k = 2..4, x scaled by
s_x); lambda is drawn as a fraction (0.5-1) of the largest amplitude that keeps the curvature radius
rho >= R_turn + w/2 + 0.3 m everywhere (bisection). "polygon": straights between 4-7 random vertices
(concave ones too), each rounded by an arc of radius rho_min .. 2 rho_min, rho_min = R_turn + w_max/2 +
0.3 m. Either way the inner edge of the lane keeps the car's minimum turning radius plus 0.3 m: the
tightest turns are hairpins at that limit.

Glass. The simulated LiDAR has no per-segment visibility, so a pane that stops the car but returns
nothing cannot be modelled. A glass run is modelled for the sensor: the followed wall is absent over
2-5 m and the LiDAR sees through to the room behind it (its back wall 1.5-4 m behind). The pane
stays in `followed_wall` (the ground truth is where the glass is, so a follower that steers through
it shows a true wall distance going to 0 and then growing) and in every drivability check, but NOT
in `static`: a car driving through the pane records no collision there (it does at the room's walls).

Drivability (every vector world; a failed check redraws all parameters from the same generator, so the
result stays deterministic): no two wall segments cross or touch (except at shared vertices); the path's
curvature radius >= R_turn + 0.05 m; every path point >= c_path from every wall (panes included); the
body placed on the path every 0.3 m has a clearance > 0.1 m (sim.collision.Footprint); route length in
ROUTE_LENGTH. `sim.oracle.run_oracle` then drives every route closed loop (the tests prove them).

Runs (`make_run`). A random start (`sample_start`) is drawn near the path's start: LiDAR -> followed wall
0.3-3.2 m (clipped to the lane), heading within +-80 deg of the path, speed 0 or v, any steering; it must
be collision free, able to brake on its current arc, and able to drive away forward. People are re-timed
for each run (`_people_movers`): a person has finished stepping into the run's lane when the car, driving
from its start at full acceleration without slowing, would be d_stop(v) + lead from them; slower cars
meet them standing, later or not at all, never stepping in beside them. The time limit is
max_time = TIME_BASE + TIME_FACTOR L / v + sum over people (standing + walking in and out + PERSON_SLACK)
(`time_limit`: 10 s covers starting from rest and the finish, the factor 1.5 an average of 2/3 v through
corners; L = route length left from the start).

Occupancy maps (`rasterise`): ROS convention like sim.occupancy (origin = lower-left corner, row 0 at
the bottom, yaw 0); a cell is occupied when its centre lies within 0.75 cells of a segment, so walls are
about 1.5 cells thick and 4-connected (no ray leaks through a diagonal wall). The thickening moves the
surfaces ~0.75 res towards the car.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mpc_wall.models import VehicleParams, mit_racecar
from mpc_wall.safety.stopping import StoppingDistance
from mpc_wall.sim.collision import Footprint
from mpc_wall.sim.lidar import LIDAR_PRESETS, LidarConfig
from mpc_wall.sim.occupancy import OccupancyMap, builtin_map
from mpc_wall.sim.scenarios import Scenario
from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld, point_segment_distance

FAMILIES = ("corridor", "texture", "track", "people", "stata")

PATH_STEP = 0.1  # [m] spacing of GenWorld.path
PATH_MARGIN = 0.2  # [m] path -> wall clearance beyond the body half-width (c_path)
FILLET_EXTRA = 0.25  # [m] R_path = min turning radius + FILLET_EXTRA
BODY_CLEARANCE = 0.1  # [m] the body on the path keeps this from every wall
ROUTE_LENGTH = (20.0, 80.0)  # [m] accepted route lengths
START_BEHIND = 3.0  # [m] of corridor behind the path start (closed by a wall)
END_AHEAD = 6.0  # [m] of open corridor beyond the finish gate
START_ZONE = 5.0  # [m] sample_start draws the start station in [0, min(START_ZONE, 0.15 L)]
FEATURE_FREE = START_BEHIND + START_ZONE + 1.0  # [m] centreline station before which walls are plain
MAX_ATTEMPTS = 300  # parameter redraws before generate_world gives up
START_DISTANCE = (0.3, 3.2)  # [m] LiDAR -> followed wall at a random start (the fit's range cut is ~3 m)
START_HEADING = math.radians(80.0)  # [rad] |heading - wall direction| at a random start
# [m] body clearance of a random start: outside the safety monitor's side zone with its release margin
# (SafetyConfig side_distance 0.05 + release_margin 0.10): a car placed inside its own stop zone cannot move at
# all (the monitor never releases a standing car there), which measures the placement, not the controller
START_CLEARANCE = 0.15
START_PLACES = 40  # sample_start: (station, distance) draws ...
START_POSES = 10  # ... and (heading, steering) draws at each
ESCAPE_ARCS = 9  # steering targets tried by _escapable
ESCAPE_LENGTH = 2.0  # [m] a start must have a free forward arc this long (+ the stopping distance)
ESCAPE_CLEARANCE = 0.1  # [m] body clearance along that arc
TIME_BASE = 10.0  # [s] max_time = TIME_BASE + TIME_FACTOR L / v + people allowance
TIME_FACTOR = 1.5  # [-]
PERSON_SLACK = 2.0  # [s] per person on top of its standing and walking time
D_MARGIN = 0.2  # [m] max_desired_distance: far wall >= body half-width + D_MARGIN from the LiDAR
RASTER_BAND = 0.75  # [cells] rasterise: occupied when the cell centre is within this of a segment

#: documented ranges of the drawn parameters, per family: key -> (low, high) (GenWorld.params lists).
PARAM_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "corridor": {"width": (1.2, 4.0), "leg_length": (3.0, 14.0), "corner_deg": (30.0, 150.0),
                 "bend_radius": (3.0, 12.0), "bend_deg": (20.0, 90.0), "branch_width": (0.8, 3.0),
                 "branch_length": (1.0, 8.0), "stub_length": (1.0, 3.0), "loop_size": (7.0, 18.0)},
    "texture": {"width": (1.6, 3.5), "leg_length": (6.0, 15.0), "corner_deg": (30.0, 90.0),
                "bend_radius": (3.0, 12.0), "bend_deg": (20.0, 90.0), "doorway_width": (0.6, 1.5),
                "room_depth": (1.0, 3.0), "alcove_depth": (0.1, 1.0), "alcove_length": (0.5, 3.0),
                "pillar_protrusion": (0.1, 0.3), "pillar_width": (0.2, 0.5), "glass_length": (2.0, 5.0),
                "glass_depth": (1.5, 4.0), "clutter_size": (0.1, 0.3), "jitter_std": (0.005, 0.03),
                "pillar_gap": (0.1, 0.3)},
    "track": {"width": (1.5, 4.0), "radius": (4.0, 10.0), "stretch": (0.8, 1.25), "amplitude_fraction": (0.5, 1.0),
              "finish_gap": (1.5, 3.0), "vertices": (4, 7)},
    "people": {"width": (1.8, 3.5), "leg_length": (8.0, 16.0), "corner_deg": (30.0, 100.0),
               "person_size": (0.3, 0.5), "stand_time": (1.0, 4.0), "walk_speed": (0.8, 1.4),
               "doorway_width": (0.9, 1.3), "box_size": (0.3, 0.8), "lead": (0.3, 1.5)},
    "stata": {},
}

#: hand-made routes in the Stata basement map: side, centre-line waypoints as image pixels (column, row
#: from the top) of sim/maps/stata_basement.png; image east = map -x (origin yaw 3.14). The long top
#: corridor is ~4.2 m wide (rows 270-355), the east corridor ~4.3 m (columns 1552-1640), the branch
#: south of the top corridor 3-4.5 m (columns 858-960).
STATA_ROUTES: dict[str, tuple[int, tuple[tuple[float, float], ...]]] = {
    # sim.scenarios.stata's route: east along the top corridor's south wall, right into the branch
    "top_east_branch": (-1, ((80.0, 314.0), (895.0, 314.0), (892.0, 470.0))),
    # the same corridor westwards along its south wall (alcoves, doorway recesses)
    "top_west_south_wall": (1, ((830.0, 316.0), (120.0, 316.0))),
    # ... along its north wall (diagonal benches standing out of it)
    "top_west_north_wall": (-1, ((830.0, 314.0), (220.0, 314.0))),
    # east along the top corridor (a wall step), right around the outside corner, down the east corridor
    "east_then_south": (-1, ((1000.0, 318.0), (1598.0, 318.0), (1597.0, 950.0))),
    # up the east corridor along its west wall (clutter), left around the corner, west along the top corridor
    "north_then_west": (1, ((1597.0, 950.0), (1597.0, 318.0), (1030.0, 318.0))),
}


# -- the world ----------------------------------------------------------------------
@dataclass(frozen=True)
class GenWorld:
    """A generated world and its route.

    Attributes:
        name: "<family>-<seed:04d>".
        family: one of FAMILIES.
        seed: the seed it was generated from.
        static: the vector world (walls, rooms, boxes; for "stata" an empty SegmentWorld).
        grid: the shipped occupancy map for "stata", else None.
        movers: people (MovingBox) on their nominal schedule (a car on the path from rest at 1 m/s;
            make_run re-times them for each run).
        side: followed side, -1 right wall / +1 left wall.
        followed_wall: ground truth of the followed wall (glass panes included); None only for "stata".
        path: (n, 2) [m] the route's reference line (the centre of the free lane) from the start area to
            the finish gate, every PATH_STEP.
        finish: gate (x0, y0, x1, y1) [m] across the lane at the path's end, followed wall -> other wall.
        route_length: length of `path` [m].
        min_width: narrowest free width across the path [m] (walls, pillars, clutter, boxes).
        params: the drawn parameters (JSON-able).
    """

    name: str
    family: str
    seed: int
    static: SegmentWorld
    grid: OccupancyMap | None
    movers: tuple[MovingBox, ...]
    side: int
    followed_wall: SegmentWorld | None
    path: np.ndarray
    finish: tuple[float, float, float, float]
    route_length: float
    min_width: float
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"GenWorld.family must be one of {FAMILIES}, got {self.family!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"GenWorld.seed must be an int, got {self.seed!r}")
        if not isinstance(self.static, SegmentWorld):
            raise ValueError("GenWorld.static must be a SegmentWorld (empty for a grid world)")
        if self.grid is not None and not isinstance(self.grid, OccupancyMap):
            raise ValueError("GenWorld.grid must be an OccupancyMap or None")
        if (self.family == "stata") != (self.grid is not None):
            raise ValueError("GenWorld.grid is the map of a 'stata' world and None otherwise")
        if self.followed_wall is None and self.grid is None:
            raise ValueError("GenWorld.followed_wall may be None only for a grid ('stata') world")
        if self.followed_wall is not None and not isinstance(self.followed_wall, SegmentWorld):
            raise ValueError("GenWorld.followed_wall must be a SegmentWorld or None")
        if self.side not in (-1, 1):
            raise ValueError(f"GenWorld.side must be -1 or +1, got {self.side!r}")
        object.__setattr__(self, "movers", tuple(self.movers))
        if not all(isinstance(m, MovingBox) for m in self.movers):
            raise ValueError("GenWorld.movers must be MovingBox instances")
        path = np.asarray(self.path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 2 or not np.all(np.isfinite(path)):
            raise ValueError(f"GenWorld.path must be finite with shape (n >= 2, 2), got {path.shape}")
        path = np.ascontiguousarray(path)
        path.setflags(write=False)
        object.__setattr__(self, "path", path)
        if len(self.finish) != 4 or not all(math.isfinite(float(v)) for v in self.finish):
            raise ValueError(f"GenWorld.finish must be 4 finite numbers (x0, y0, x1, y1), got {self.finish!r}")
        object.__setattr__(self, "finish", tuple(float(v) for v in self.finish))
        for name in ("route_length", "min_width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0:
                raise ValueError(f"GenWorld.{name} must be a number > 0, got {v!r}")
        if not isinstance(self.params, dict):
            raise ValueError("GenWorld.params must be a dict")


# -- small geometry ---------------------------------------------------------------------
def _left(d: np.ndarray) -> np.ndarray:
    """Left normal(s) of direction(s) d (..., 2)."""
    d = np.asarray(d, dtype=float)
    return np.stack([-d[..., 1], d[..., 0]], axis=-1)


def _unit(d: np.ndarray) -> np.ndarray:
    d = np.asarray(d, dtype=float)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _turn(a: np.ndarray, b: np.ndarray) -> float:
    """Signed angle [rad] from direction a to direction b (left positive)."""
    return math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])


def _stations(p: np.ndarray) -> np.ndarray:
    """Arc length [m] at each vertex of polyline p (n, 2)."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])


def _resample(p: np.ndarray, step: float) -> np.ndarray:
    """Polyline p resampled at equal spacing <= step [m] (ends kept)."""
    p = np.asarray(p, dtype=float)
    keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-9])
    p = p[keep]
    s = _stations(p)
    n = max(2, int(math.ceil(s[-1] / step - 1e-9)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])


def _frame(path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stations [m] and unit tangents (n, 2) of a path (central differences)."""
    s = _stations(path)
    t = np.gradient(path, axis=0)
    return s, _unit(t)


def _curvature(path: np.ndarray, half_window: float = 0.3) -> np.ndarray:
    """|curvature| [1/m] at each path vertex: heading change over +-half_window [m] / the arc between."""
    s, t = _frame(path)
    heading = np.unwrap(np.arctan2(t[:, 1], t[:, 0]))
    lo = np.searchsorted(s, s - half_window)
    hi = np.minimum(np.searchsorted(s, s + half_window), len(s) - 1)
    ds = np.maximum(s[hi] - s[lo], 1e-9)
    return np.abs(heading[hi] - heading[lo]) / ds


def _sub_path(p: np.ndarray, s0: float, s1: float, step: float = PATH_STEP) -> np.ndarray:
    """The part of polyline p between stations s0 < s1 [m], resampled."""
    s = _stations(p)
    inner = (s > s0) & (s < s1)
    ends = [np.array([np.interp(v, s, p[:, 0]), np.interp(v, s, p[:, 1])]) for v in (s0, s1)]
    return _resample(np.vstack([ends[0], p[inner], ends[1]]), step)


def _miter_point(c: np.ndarray, i: int, off: float, closed: bool) -> np.ndarray:
    """Vertex i of the miter offset of polyline c by `off` [m] (left positive)."""
    n = len(c)
    if not closed and i == 0:
        return c[0] + off * _left(_unit(c[1] - c[0]))
    if not closed and i == n - 1:
        return c[-1] + off * _left(_unit(c[-1] - c[-2]))
    a = _unit(c[i] - c[i - 1])
    b = _unit(c[(i + 1) % n] - c[i])
    m = _left(a) + _left(b)
    m = m / np.linalg.norm(m)
    return c[i] + m * off / float(np.dot(m, _left(a)))


def _fillet(c: np.ndarray, radius: float | np.ndarray, closed: bool) -> np.ndarray | None:
    """Polyline c with every interior vertex rounded by an arc of `radius` [m] (one, or one per vertex),
    resampled every PATH_STEP; None when the tangent lengths radius tan(|phi|/2) of two vertices do not fit
    in their segment."""
    n = len(c)
    radii = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
    n_seg = n if closed else n - 1
    d = np.array([c[(i + 1) % n] - c[i] for i in range(n_seg)])
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / length[:, None]
    phi = np.zeros(n)
    for i in range(n):
        if closed or 0 < i < n - 1:
            phi[i] = _turn(u[i - 1], u[i % n_seg])
    t = radii * np.tan(np.abs(phi) / 2.0)
    for i in range(n_seg):
        if t[i] + t[(i + 1) % n] > length[i] + 1e-9:
            return None
    pts: list[np.ndarray] = []
    for i in range(n_seg):
        j = (i + 1) % n
        start = c[i] + t[i] * u[i]
        end = c[j] - t[j] * u[i]
        pts += [start, end]
        if abs(phi[j]) > 1e-12:
            centre = end + math.copysign(radii[j], phi[j]) * _left(u[i])
            r0 = end - centre
            k = max(2, int(math.ceil(abs(phi[j]) * radii[j] / 0.05)))
            for q in range(1, k):
                a = phi[j] * q / k
                ca, sa = math.cos(a), math.sin(a)
                pts.append(centre + np.array([ca * r0[0] - sa * r0[1], sa * r0[0] + ca * r0[1]]))
    if closed:
        pts.append(pts[0])
    return _resample(np.array(pts), PATH_STEP)


def _cast(origins: np.ndarray, dirs: np.ndarray, segments: np.ndarray, max_range: float = 20.0) -> np.ndarray:
    """Ranges [m] of rays origins + t dirs (k, 2 each, unit dirs) to segments (n, 4); max_range if none."""
    o = np.atleast_2d(np.asarray(origins, dtype=float))
    d = np.atleast_2d(np.asarray(dirs, dtype=float))
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    if seg.shape[0] == 0:
        return np.full(o.shape[0], max_range)
    ax, ay = seg[:, 0][None, :], seg[:, 1][None, :]
    ex, ey = (seg[:, 2] - seg[:, 0])[None, :], (seg[:, 3] - seg[:, 1])[None, :]
    qx, qy = ax - o[:, :1], ay - o[:, 1:]
    dx, dy = d[:, :1], d[:, 1:]
    den = dx * ey - dy * ex
    ok = np.abs(den) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * ey - qy * ex) / den
        u = (qx * dy - qy * dx) / den
    hit = ok & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    return np.minimum(np.where(hit, t, np.inf).min(axis=1), max_range)


def _cast_grid(grid: OccupancyMap, origins: np.ndarray, dirs: np.ndarray, max_range: float = 20.0) -> np.ndarray:
    """Ranges [m] of rays to the first occupied cell of an occupancy map (sampled every res / 2)."""
    o = np.atleast_2d(np.asarray(origins, dtype=float))
    d = np.atleast_2d(np.asarray(dirs, dtype=float))
    ts = np.arange(0.5 * grid.resolution, max_range, 0.5 * grid.resolution)
    px = o[:, :1] + ts[None, :] * d[:, :1]
    py = o[:, 1:] + ts[None, :] * d[:, 1:]
    occ = grid.is_occupied(px, py)
    first = np.argmax(occ, axis=1)
    return np.where(occ.any(axis=1), ts[first], max_range)


def _walls_cross(segments: np.ndarray, tol: float = 1e-7) -> bool:
    """True when two segments cross or touch anywhere but at a shared end point."""
    s = np.asarray(segments, dtype=float).reshape(-1, 4)
    n = s.shape[0]
    if n < 2:
        return False
    a, b = s[:, None, :2], s[:, None, 2:]
    c, d = s[None, :, :2], s[None, :, 2:]

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    def near(p, q):
        return np.hypot(p[..., 0] - q[..., 0], p[..., 1] - q[..., 1]) < tol

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    shared = near(a, c) | near(a, d) | near(b, c) | near(b, d)
    proper = (o1 * o2 < 0.0) & (o3 * o4 < 0.0)
    len_ab = np.hypot(*(s[:, 2:] - s[:, :2]).T)[:, None]
    len_cd = len_ab.T

    def on(o, p, q, r, length):  # r on segment p-q (within tol of the line, strictly inside)
        along = ((r[..., 0] - p[..., 0]) * (q[..., 0] - p[..., 0]) + (r[..., 1] - p[..., 1]) * (q[..., 1] - p[..., 1]))
        return (np.abs(o) < tol * length) & (along > tol * length) & (along < length * length - tol * length)

    touch = on(o1, a, b, c, len_ab) | on(o2, a, b, d, len_ab) | on(o3, c, d, a, len_cd) | on(o4, c, d, b, len_cd)
    bad = (proper | touch) & ~shared
    return bool(np.any(np.triu(bad, 1)))


# -- corridor layouts -----------------------------------------------------------------
@dataclass
class _Event:
    """A wall feature on a leg, in leg coordinates (u along the leg [m], v outward [m]).

    wall: replacement of the wall line over [lo, hi]: polylines, the first starting at (lo, 0), the last
        ending at (hi, 0); a gap between consecutive ones (a one-point polyline is just a break).
    extra: attached (starting / ending at wall vertices) or free polylines.
    panes: glass panes (followed wall, ground truth only).
    bump: protrusion into the corridor [m] (the path moves away by half of it).
    span: (lo, hi) extent along u including anything that reaches beyond [lo, hi].
    """

    lo: float
    hi: float
    wall: list
    extra: list = field(default_factory=list)
    panes: list = field(default_factory=list)
    bump: float = 0.0
    span: tuple[float, float] | None = None
    person: dict | None = None
    meta: list = field(default_factory=list)  # (params key, drawn value) recorded once the event is placed
    kind: str = ""


class _Layout:
    """A corridor under construction: centreline, width, side, the features of both walls."""

    def __init__(self, centre: np.ndarray, width: float, side: int, closed: bool, corners: dict[int, float],
                 legs: list[int]) -> None:
        self.c = np.asarray(centre, dtype=float)
        self.w = width
        self.side = side
        self.closed = closed
        self.corners = corners  # vertex index -> turn angle [rad] of the sharp corners
        self.legs = legs  # segment indices of the straight legs (features go there)
        n = len(self.c)
        self.n_seg = n if closed else n - 1
        self.s = np.concatenate([[0.0], np.cumsum([np.linalg.norm(self.c[(i + 1) % n] - self.c[i])
                                                   for i in range(self.n_seg)])])
        self.events: dict[int, dict[int, list[_Event]]] = {1: {}, -1: {}}  # wall (+1 left / -1 right) -> seg
        self.junction: dict[int, dict[int, list[np.ndarray]]] = {1: {}, -1: {}}
        self.jitter = {1: 0.0, -1: 0.0}
        self.piece = 0.5

    def direction(self, i: int) -> np.ndarray:
        n = len(self.c)
        return _unit(self.c[(i + 1) % n] - self.c[i])

    def offset(self, wall: int) -> float:
        return wall * 0.5 * self.w

    def junction_points(self, wall: int, i: int) -> list[np.ndarray]:
        if i in self.junction[wall]:
            return self.junction[wall][i]
        return [_miter_point(self.c, i % len(self.c), self.offset(wall), self.closed)]

    def u_range(self, wall: int, seg: int) -> tuple[float, float]:
        """[u_a, u_b] of the wall line on segment seg (from the junction points)."""
        n = len(self.c)
        d = self.direction(seg)
        ua = float(np.dot(self.junction_points(wall, seg)[-1] - self.c[seg], d))
        ub = float(np.dot(self.junction_points(wall, (seg + 1) % n if self.closed else seg + 1)[0] - self.c[seg], d))
        return ua, ub

    def to_world(self, wall: int, seg: int, pts) -> np.ndarray:
        """Leg coordinates (u, v) of `wall` on segment seg -> world points."""
        p = np.asarray(pts, dtype=float).reshape(-1, 2)
        d = self.direction(seg)
        m = wall * _left(d)  # outward normal of that wall
        return self.c[seg] + p[:, :1] * d + (0.5 * self.w + p[:, 1:]) * m

    def t_stub(self, i: int, stub: float) -> bool:
        """Make the sharp corner at vertex i a T-junction (other wall: a stub straight ahead); False if the
        geometry does not fit (Q behind the vertex)."""
        n = len(self.c)
        a = _unit(self.c[i] - self.c[i - 1])
        b = _unit(self.c[(i + 1) % n] - self.c[i])
        other = -self.side
        off_o, off_f = self.offset(other), self.offset(self.side)
        # incoming followed line: C + s a + off_f left(a); outgoing other line: C + r b + off_o left(b)
        p1 = self.c[i] + off_f * _left(a)
        p2 = self.c[i] + off_o * _left(b)
        mat = np.column_stack([a, -b])
        if abs(np.linalg.det(mat)) < 1e-6:
            return False
        s, r = np.linalg.solve(mat, p2 - p1)
        q = p1 + s * a
        if s <= 0.0 or r <= 0.0:
            return False
        e2 = q + stub * a
        e1 = e2 + (off_o - off_f) * _left(a)
        self.junction[other][i] = [e1, e2, q]
        return True

    def _run(self, wall: int, seg: int, rng: np.random.Generator) -> tuple[list, list, list]:
        """Pieces (world polylines), extras, panes of `wall` on segment seg."""
        ua, ub = self.u_range(wall, seg)
        sigma = self.jitter[wall] if seg in self.legs else 0.0
        pieces: list[list] = [[(ua, 0.0)]]
        cur = [ua]

        def line_to(u: float) -> None:
            if sigma > 0.0 and u - cur[0] > 1.5 * self.piece:
                k = int((u - cur[0]) / self.piece)
                for q in range(1, k):
                    pieces[-1].append((cur[0] + (u - cur[0]) * q / k,
                                       float(np.clip(rng.normal(0.0, sigma), -2.0 * sigma, 2.0 * sigma))))
            pieces[-1].append((u, 0.0))
            cur[0] = u

        extras, panes = [], []
        for ev in sorted(self.events[wall].get(seg, []), key=lambda e: e.lo):
            line_to(ev.lo)
            pieces[-1] += [tuple(p) for p in ev.wall[0][1:]]
            for poly in ev.wall[1:]:
                pieces.append([tuple(p) for p in poly])
            cur[0] = ev.hi
            extras += [self.to_world(wall, seg, e) for e in ev.extra]
            panes += [self.to_world(wall, seg, e) for e in ev.panes]
        line_to(ub)
        return [self.to_world(wall, seg, p) for p in pieces], extras, panes

    def walls(self, rng: np.random.Generator) -> tuple[dict[int, list[np.ndarray]], list, list]:
        """Wall polylines per wall, extras (rooms, branches, boxes, caps), panes."""
        out: dict[int, list[np.ndarray]] = {}
        extras, panes = [], []
        for wall in (1, -1):
            polys: list[np.ndarray] = []
            cur: np.ndarray | None = None
            for seg in range(self.n_seg):
                pieces, ex, pa = self._run(wall, seg, rng)
                extras += ex
                panes += pa
                for j, pc in enumerate(pieces):
                    if j == 0 and cur is not None:
                        mid = self.junction_points(wall, seg)[1:]
                        cur = np.vstack([cur] + [np.atleast_2d(m) for m in mid] + [pc[1:]])
                    else:
                        if cur is not None:
                            polys.append(cur)
                        cur = pc
            if self.closed:
                mid = self.junction_points(wall, 0)[1:]
                if polys:
                    polys[0] = np.vstack([cur] + [np.atleast_2d(m) for m in mid] + [polys[0][1:]])
                else:  # no gap: one ring, closed through the junction points of vertex 0
                    polys.append(np.vstack([cur] + [np.atleast_2d(m) for m in mid]))
            else:
                polys.append(cur)
            out[wall] = polys
        if not self.closed:  # the closed start behind the car
            extras.append(np.vstack([self.junction_points(1, 0)[-1], self.junction_points(-1, 0)[-1]]))
        return out, extras, panes

    def add(self, wall: int, seg: int, ev: _Event) -> None:
        self.events[wall].setdefault(seg, []).append(ev)

    def free_interval(self, wall: int, seg: int, edge: float = 1.0) -> tuple[float, float]:
        """u interval of segment seg where features may go on `wall` (away from its ends and the start area)."""
        ua, ub = self.u_range(wall, seg)
        lo = max(max(ua, 0.0) + edge, FEATURE_FREE - self.s[seg])
        hi = min(ub, self.s[seg + 1] - self.s[seg]) - edge
        if not self.closed:
            hi = min(hi, self.s[-1] - END_AHEAD - self.s[seg])
        return lo, hi


def _phi_max(width: float, r_path: float, c_path: float) -> float:
    """Sharpest corner turn [rad] a corridor of width [m] admits with the path arc r_path (module doc)."""
    if r_path <= 0.5 * width:
        return math.pi
    ratio = (r_path - 0.5 * width) / (r_path - c_path)
    return 2.0 * math.acos(min(1.0, ratio))


def _open_centreline(rng: np.random.Generator, n_legs: int, leg_range: tuple[float, float],
                     corner_range: tuple[float, float], bend_prob: float, width: float,
                     params: dict, r_path: float, c_path: float) -> tuple[np.ndarray, dict[int, float], list[int]]:
    """A random open centreline: straight legs joined by sharp corners or arc bends."""
    heading = rng.uniform(-math.pi, math.pi)
    pts = [np.zeros(2)]
    corners: dict[int, float] = {}
    legs: list[int] = []
    phi_hi = min(corner_range[1], math.degrees(_phi_max(width, r_path, c_path)))
    for k in range(n_legs):
        length = rng.uniform(*leg_range)
        params.setdefault("leg_length", []).append(round(length, 3))
        if k == 0:
            length += START_BEHIND + START_ZONE
        if k == n_legs - 1:
            length += END_AHEAD
        legs.append(len(pts) - 1)
        pts.append(pts[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
        if k == n_legs - 1:
            break
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if rng.random() < bend_prob:
            radius = rng.uniform(max(3.0, 0.5 * width + r_path + 0.3), 12.0)
            sweep = math.radians(rng.uniform(20.0, 90.0))
            params.setdefault("bend_radius", []).append(round(radius, 3))
            params.setdefault("bend_deg", []).append(round(math.degrees(sweep), 2))
            centre = pts[-1] + sign * radius * np.array([-math.sin(heading), math.cos(heading)])
            r0 = pts[-1] - centre
            n_ch = max(2, int(math.ceil(sweep * radius / 0.5)))
            for q in range(1, n_ch + 1):
                a = sign * sweep * q / n_ch
                ca, sa = math.cos(a), math.sin(a)
                pts.append(centre + np.array([ca * r0[0] - sa * r0[1], sa * r0[0] + ca * r0[1]]))
            heading += sign * sweep
        else:
            phi = math.radians(rng.uniform(corner_range[0], max(corner_range[0], phi_hi)))
            params.setdefault("corner_deg", []).append(round(math.degrees(phi), 2))
            corners[len(pts) - 1] = sign * phi
            heading += sign * phi
    return np.array(pts), corners, legs


def _loop_centreline(rng: np.random.Generator, params: dict) -> tuple[np.ndarray, dict[int, float], list[int]]:
    """A hallway loop: a W x H rectangle with some corners chamfered (45 deg turns), either direction."""
    w_loop, h_loop = rng.uniform(9.0, 18.0), rng.uniform(7.0, 12.0)
    params["loop_size"] = [round(w_loop, 3), round(h_loop, 3)]
    rect = [(0.0, 0.0), (w_loop, 0.0), (w_loop, h_loop), (0.0, h_loop)]
    pts = []
    for i, p in enumerate(rect):
        if rng.random() < 0.35:
            cut = rng.uniform(1.5, 3.0)
            prev, nxt = np.array(rect[i - 1]), np.array(rect[(i + 1) % 4])
            pc = np.array(p)
            pts += [pc + cut * _unit(prev - pc), pc + cut * _unit(nxt - pc)]
        else:
            pts.append(np.array(p))
    c = np.array(pts)
    if rng.random() < 0.5:
        c = c[::-1]
    c = c - c.mean(axis=0)
    ang = rng.uniform(-math.pi, math.pi)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    c = c @ rot.T
    n = len(c)
    corners = {i: _turn(_unit(c[i] - c[i - 1]), _unit(c[(i + 1) % n] - c[i])) for i in range(n)}
    legs = [i for i in range(n) if np.linalg.norm(c[(i + 1) % n] - c[i]) >= 4.0]
    return c, corners, legs


def _room_event(u: float, door: float, depth: float, m1: float, m2: float) -> _Event:
    """A doorway [u + m1, u + m1 + door] into a room [u, u + m1 + door + m2] x [0, depth] behind the wall."""
    lo, a, b = u, u + m1, u + m1 + door
    hi = b + m2
    return _Event(lo, hi, wall=[[(lo, 0.0), (a, 0.0)], [(b, 0.0), (hi, 0.0)]],
                  extra=[[(lo, 0.0), (lo, depth), (hi, depth), (hi, 0.0)]])


def _box_event(u: float, length: float, depth: float, gap: float, angle: float) -> _Event:
    """A free box (length along the wall, depth across [m]) standing gap [m] off the wall, rotated by angle."""
    ca, sa = math.cos(angle), math.sin(angle)
    corners = np.array([[-0.5 * length, -0.5 * depth], [0.5 * length, -0.5 * depth],
                        [0.5 * length, 0.5 * depth], [-0.5 * length, 0.5 * depth]])
    rot = corners @ np.array([[ca, sa], [-sa, ca]])
    h_u = float(np.max(np.abs(rot[:, 0])))
    h_v = float(np.max(np.abs(rot[:, 1])))
    centre = np.array([u + h_u, -(gap + h_v)])
    poly = rot + centre
    poly = np.vstack([poly, poly[:1]])
    return _Event(u, u + 2.0 * h_u, wall=[[(u, 0.0), (u + 2.0 * h_u, 0.0)]], extra=[poly.tolist()],
                  bump=gap + 2.0 * h_v)


def _branch_event(u: float, opening: float, beta: float, length: float) -> _Event:
    """A branch (side corridor / dead-end stub) through an opening of `opening` [m] at angle beta [rad] from
    the leg direction, `length` [m] long, closed at its end."""
    du, dv = length * math.cos(beta), length * math.sin(beta)
    lo = u - min(0.0, du)
    hi = lo + opening
    poly = [(lo, 0.0), (lo + du, dv), (hi + du, dv), (hi, 0.0)]
    return _Event(lo, hi, wall=[[(lo, 0.0)], [(hi, 0.0)]], extra=[poly],
                  span=(min(lo, lo + du), max(hi, hi + du)))


def _record(params: dict, ev: _Event) -> None:
    """Record a placed event's drawn values in params (lists per key)."""
    for key, value in ev.meta:
        params.setdefault(key, []).append(round(float(value), 4))
    if ev.kind:
        counts = params.setdefault("features", {})
        counts[ev.kind] = counts.get(ev.kind, 0) + 1


def _place(rng: np.random.Generator, lo: float, hi: float, make, gap: tuple[float, float]) -> list[_Event]:
    """Events from `make(u) -> _Event | None` placed along [lo, hi] with random gaps [m] between spans."""
    out: list[_Event] = []
    u = lo + rng.uniform(0.0, gap[1])
    while u < hi:
        ev = make(u)
        if ev is None:
            break
        span = ev.span or (ev.lo, ev.hi)
        if span[0] < lo or span[1] > hi:
            break
        out.append(ev)
        u = span[1] + rng.uniform(*gap)
    return out


# -- route extraction and checks --------------------------------------------------------
def _nudge(path: np.ndarray, side: int, obstacles: list[tuple[np.ndarray, np.ndarray, float]]) -> np.ndarray:
    """Shift the path away from the followed wall by half the protrusion of each obstacle against it, with
    2 m cosine ramps (the centre of the free lane)."""
    if not obstacles:
        return path
    s, t = _frame(path)
    away = -side * _left(t)
    shift = np.zeros(len(s))
    ramp = 2.0
    for p_lo, p_hi, bump in obstacles:
        i_lo = int(np.argmin(np.hypot(*(path - p_lo).T)))
        i_hi = int(np.argmin(np.hypot(*(path - p_hi).T)))
        a, b = sorted((s[i_lo], s[i_hi]))
        a, b = a - 0.3, b + 0.3
        x = np.where(s < a, (a - s) / ramp, np.where(s > b, (s - b) / ramp, 0.0))
        prof = np.where(x < 1.0, 0.5 * (1.0 + np.cos(math.pi * np.minimum(x, 1.0))), 0.0)
        shift = np.maximum(shift, 0.5 * bump * prof)
    return _resample(path + shift[:, None] * away, PATH_STEP)


def _route_ok(phys: SegmentWorld, path: np.ndarray, vehicle: VehicleParams, r_min: float) -> bool:
    """Drivability checks of a vector route (module doc)."""
    seg = phys.segments
    if _walls_cross(seg):
        return False
    length = float(_stations(path)[-1])
    if not ROUTE_LENGTH[0] <= length <= ROUTE_LENGTH[1]:
        return False
    if np.max(_curvature(path)) > 1.0 / (r_min + 0.05):
        return False
    c_path = 0.5 * vehicle.width + PATH_MARGIN
    if float(point_segment_distance(path, seg).min()) < c_path:
        return False
    return _body_ok(Scene(phys), path, vehicle)


def _body_ok(scene: Scene, path: np.ndarray, vehicle: VehicleParams) -> bool:
    """The body placed on the path (rear axle on it, heading along it) every 0.3 m keeps BODY_CLEARANCE."""
    _, t = _frame(path)
    fp = Footprint(vehicle)
    for i in range(0, len(path), 3):
        pose = np.array([path[i, 0], path[i, 1], math.atan2(t[i, 1], t[i, 0])])
        if fp.clearance(pose, scene, 0.0) <= BODY_CLEARANCE:
            return False
    return True


def _lane_rays(world_phys: SegmentWorld | OccupancyMap, followed: SegmentWorld | OccupancyMap, side: int,
               points: np.ndarray, tangents: np.ndarray, max_range: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the followed wall, distance to the other side) [m] across the path at points."""
    away = -side * _left(tangents)

    def cast(target, o, d):
        if isinstance(target, OccupancyMap):
            return _cast_grid(target, o, d, max_range)
        return _cast(o, d, target.segments, max_range)

    return cast(followed, points, -away), cast(world_phys, points, away)


def _physical(world: GenWorld) -> SegmentWorld | OccupancyMap:
    """What stops the car: the grid, or the static segments plus the followed wall (glass panes)."""
    if world.grid is not None:
        return world.grid
    return world.static + world.followed_wall


def _widths(world_phys, side: int, path: np.ndarray, step: int = 2) -> np.ndarray:
    """Free width [m] across the path (both sides against everything static), every `step` vertices."""
    _, t = _frame(path)
    idx = np.arange(0, len(path), step)
    f, o = _lane_rays(world_phys, world_phys, side, path[idx], t[idx])
    return f + o


def _finish_gate(world_phys, followed, side: int, path: np.ndarray) -> tuple[float, float, float, float]:
    """Gate across the lane at the path's end: followed wall -> other wall."""
    _, t = _frame(path)
    f, o = _lane_rays(world_phys, followed, side, path[-1:], t[-1:])
    away = -side * _left(t[-1])
    a = path[-1] - f[0] * away
    b = path[-1] + o[0] * away
    return (float(a[0]), float(a[1]), float(b[0]), float(b[1]))


def _finish(family: str, seed: int, static: SegmentWorld, followed: SegmentWorld, path: np.ndarray, side: int,
            params: dict, people: list[dict] | None = None) -> GenWorld:
    phys = static + followed
    widths = _widths(phys, side, path)
    world = GenWorld(name=f"{family}-{seed:04d}", family=family, seed=seed, static=static, grid=None, movers=(),
                     side=side, followed_wall=followed, path=path,
                     finish=_finish_gate(phys, followed, side, path), route_length=float(_stations(path)[-1]),
                     min_width=float(widths.min()), params=params)
    if people:
        params["people"] = people
        movers = _people_movers(world, None, 1.0, 0.0, 0.0, mit_racecar())
        world = GenWorld(**{**world.__dict__, "movers": movers})
    return world


def _corridor_world(layout: _Layout, rng: np.random.Generator, vehicle: VehicleParams, r_path: float,
                    route: tuple[float, float] | None = None) -> tuple[SegmentWorld, SegmentWorld, np.ndarray] | None:
    """Walls and route of a layout; None when a drivability check fails. route = (s0, fraction) of a loop."""
    walls, extras, panes = layout.walls(rng)
    followed = SegmentWorld.from_polylines(walls[layout.side] + panes)
    other = SegmentWorld.from_polylines(walls[-layout.side] + extras)
    static = SegmentWorld.from_polylines(walls[layout.side]) + other
    dense = _fillet(layout.c, r_path, layout.closed)
    if dense is None:
        return None
    if layout.closed:
        s0, frac = route
        total = float(_stations(dense)[-1])
        twice = np.vstack([dense, dense[1:]])
        path = _sub_path(twice, s0 * total, (s0 + frac) * total)
    else:
        path = _sub_path(dense, START_BEHIND, float(_stations(dense)[-1]) - END_AHEAD)
    obstacles = []
    for wall in (1, -1):
        for seg, evs in layout.events[wall].items():
            for ev in evs:
                if ev.bump > 0.0 and wall == layout.side:
                    p = layout.to_world(wall, seg, [(ev.lo, 0.0), (ev.hi, 0.0)])
                    obstacles.append((p[0], p[1], ev.bump))
    path = _nudge(path, layout.side, obstacles)
    if not _route_ok(static + followed, path, vehicle, vehicle.min_turning_radius):
        return None
    return static, followed, path


# -- families ---------------------------------------------------------------------------
def _gen_corridor(rng: np.random.Generator, seed: int, vehicle: VehicleParams) -> GenWorld | None:
    r_path = vehicle.min_turning_radius + FILLET_EXTRA
    c_path = 0.5 * vehicle.width + PATH_MARGIN
    side = 1 if rng.random() < 0.5 else -1
    width = rng.uniform(1.2, 4.0)
    params: dict = {"side": side, "width": round(width, 3)}
    loop = rng.random() < 0.3
    params["topology"] = "loop" if loop else "open"
    if loop:
        c, corners, legs = _loop_centreline(rng, params)
        if max(abs(v) for v in corners.values()) > _phi_max(width, r_path, c_path):
            return None
    else:
        c, corners, legs = _open_centreline(rng, int(rng.integers(2, 6)), (3.0, 14.0), (30.0, 150.0), 0.3, width,
                                            params, r_path, c_path)
    layout = _Layout(c, width, side, loop, corners, legs)
    other = -side
    # T-junctions: a turn towards the followed side, the other branch a stub straight ahead
    for i, phi in corners.items():
        if math.copysign(1.0, phi) == side and math.radians(60.0) <= abs(phi) <= math.radians(120.0) \
                and rng.random() < 0.4:
            stub = rng.uniform(1.0, 3.0)
            if layout.t_stub(i, stub):
                params.setdefault("stub_length", []).append(round(stub, 3))
                params["t_junctions"] = params.get("t_junctions", 0) + 1
    # side corridors and dead-end stubs in the other wall

    def make_branch(u: float) -> _Event | None:
        if rng.random() < 0.5:
            return None
        opening = rng.uniform(1.0, 3.0)
        beta = math.radians(rng.uniform(50.0, 130.0))
        if opening * math.sin(beta) < 0.8:
            beta = math.pi / 2
        length = rng.uniform(1.0, 2.0) if rng.random() < 0.5 else rng.uniform(3.0, 8.0)
        ev = _branch_event(u, opening, beta, length)
        ev.meta = [("branch_width", opening * math.sin(beta)), ("branch_length", length)]
        return ev

    for seg in legs:
        lo, hi = layout.free_interval(other, seg, edge=1.0 + 0.5 * width)
        for ev in _place(rng, lo, hi, make_branch, (1.5, 6.0)):
            _record(params, ev)
            layout.add(other, seg, ev)
    route = (float(rng.uniform(0.0, 1.0)), float(rng.uniform(0.85, 0.95))) if loop else None
    built = _corridor_world(layout, rng, vehicle, r_path, route)
    if built is None:
        return None
    static, followed, path = built
    params["corners_inside"] = sum(1 for v in corners.values() if math.copysign(1.0, v) != side)
    params["corners_outside"] = sum(1 for v in corners.values() if math.copysign(1.0, v) == side)
    return _finish("corridor", seed, static, followed, path, side, params)


def _gen_texture(rng: np.random.Generator, seed: int, vehicle: VehicleParams) -> GenWorld | None:
    r_path = vehicle.min_turning_radius + FILLET_EXTRA
    c_path = 0.5 * vehicle.width + PATH_MARGIN
    side = 1 if rng.random() < 0.5 else -1
    width = rng.uniform(1.6, 3.5)
    params: dict = {"side": side, "width": round(width, 3)}
    c, corners, legs = _open_centreline(rng, int(rng.integers(2, 5)), (6.0, 15.0), (30.0, 90.0), 0.6, width,
                                        params, r_path, c_path)
    layout = _Layout(c, width, side, False, corners, legs)
    sigma = rng.uniform(0.005, 0.03)
    params["jitter_std"] = round(sigma, 4)
    layout.jitter[side] = sigma
    layout.jitter[-side] = 0.5 * sigma
    layout.piece = rng.uniform(0.3, 0.8)
    # the free-lane shift of a bump must leave the path c_path from the other wall
    max_bump = max(0.0, width - 2.0 * c_path - 0.1)
    kinds = ("doorway", "alcove", "pillar", "free_pillar", "glass", "clutter")
    weights = np.array([0.25, 0.2, 0.15, 0.1, 0.1, 0.2])

    def make(u: float) -> _Event | None:
        kind = kinds[int(rng.choice(len(kinds), p=weights))]
        if kind == "doorway":
            door, depth = rng.uniform(0.6, 1.5), rng.uniform(1.0, 3.0)
            ev = _room_event(u, door, depth, rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0))
            ev.meta = [("doorway_width", door), ("room_depth", depth)]
        elif kind == "alcove":
            length, depth = rng.uniform(0.5, 3.0), rng.uniform(0.1, 1.0)
            ev = _Event(u, u + length, wall=[[(u, 0.0), (u, depth), (u + length, depth), (u + length, 0.0)]])
            ev.meta = [("alcove_length", length), ("alcove_depth", depth)]
        elif kind == "pillar":
            wp, p = rng.uniform(0.2, 0.5), rng.uniform(0.1, 0.3)
            ev = _Event(u, u + wp, wall=[[(u, 0.0), (u, -p), (u + wp, -p), (u + wp, 0.0)]], bump=p)
            ev.meta = [("pillar_width", wp), ("pillar_protrusion", p)]
        elif kind == "free_pillar":
            size, gap = rng.uniform(0.2, 0.4), rng.uniform(0.1, 0.3)
            ev = _box_event(u, size, size, gap, 0.0)
            ev.meta = [("pillar_width", size), ("pillar_gap", gap)]
        elif kind == "glass":
            length, depth = rng.uniform(2.0, 5.0), rng.uniform(1.5, 4.0)
            ev = _Event(u, u + length, wall=[[(u, 0.0)], [(u + length, 0.0)]],
                        extra=[[(u, 0.0), (u, depth), (u + length, depth), (u + length, 0.0)]],
                        panes=[[(u, 0.0), (u + length, 0.0)]])
            ev.meta = [("glass_length", length), ("glass_depth", depth)]
        else:
            size, gap = rng.uniform(0.1, 0.3), rng.uniform(0.02, 0.1)
            ev = _box_event(u, size, size, gap, math.radians(rng.uniform(-20.0, 20.0)))
            ev.meta = [("clutter_size", size)]
        if ev.bump > max_bump:  # never with width >= 1.6 m; kept as the rule
            return _Event(u, u + 0.3, wall=[[(u, 0.0), (u + 0.3, 0.0)]])
        ev.kind = kind
        return ev

    for seg in legs:
        lo, hi = layout.free_interval(side, seg, edge=1.0)
        for ev in _place(rng, lo, hi, make, (0.4, 2.5)):
            _record(params, ev)
            layout.add(side, seg, ev)
    built = _corridor_world(layout, rng, vehicle, r_path)
    if built is None:
        return None
    static, followed, path = built
    return _finish("texture", seed, static, followed, path, side, params)


def _gen_people(rng: np.random.Generator, seed: int, vehicle: VehicleParams) -> GenWorld | None:
    r_path = vehicle.min_turning_radius + FILLET_EXTRA
    c_path = 0.5 * vehicle.width + PATH_MARGIN
    side = 1 if rng.random() < 0.5 else -1
    width = rng.uniform(1.8, 3.5)
    params: dict = {"side": side, "width": round(width, 3)}
    c, corners, legs = _open_centreline(rng, int(rng.integers(2, 4)), (8.0, 16.0), (30.0, 100.0), 0.3, width,
                                        params, r_path, c_path)
    layout = _Layout(c, width, side, False, corners, legs)
    other = -side
    specs: list[dict] = []
    person_u: dict[int, list[float]] = {}
    for seg in legs:
        lo, hi = layout.free_interval(other, seg, edge=1.5)
        lo = max(lo, 16.0 - layout.s[seg])

        def make_person(u: float, seg: int = seg) -> _Event:
            door, depth = rng.uniform(0.9, 1.3), rng.uniform(1.2, 2.0)
            m1, m2 = rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.8)
            ev = _room_event(u, door, depth, m1, m2)
            uc = u + m1 + 0.5 * door
            door_pt, room_pt = layout.to_world(other, seg, [(uc, 0.0), (uc, 0.6 * depth)])
            ev.person = {"door": door_pt.round(4).tolist(), "room": room_pt.round(4).tolist(),
                         "size": round(rng.uniform(0.3, 0.5), 3), "stand": round(rng.uniform(1.0, 4.0), 3),
                         "walk": round(rng.uniform(0.8, 1.4), 3), "lead": round(rng.uniform(0.3, 1.5), 3),
                         "doorway_width": round(door, 3), "u": uc}
            return ev

        for ev in _place(rng, lo, hi, make_person, (3.0, 10.0)):
            if len(specs) < 3:
                person_u.setdefault(seg, []).append(ev.person.pop("u"))
                specs.append(ev.person)
                layout.add(other, seg, ev)
    if not specs:
        return None
    n_boxes = int(rng.integers(0, 3))
    for _ in range(n_boxes):
        seg = legs[int(rng.integers(0, len(legs)))]
        lo, hi = layout.free_interval(side, seg, edge=1.5)
        if hi - lo < 1.0:
            continue
        u = rng.uniform(lo, hi - 0.8)
        if any(abs(u - up) < 3.0 for up in person_u.get(seg, [])):
            continue
        if any(abs(u - e.lo) < 2.0 for e in layout.events[side].get(seg, [])):
            continue
        length, depth, gap = rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.8), rng.uniform(0.0, 0.15)
        depth = min(depth, max(0.3, width - gap - max(1.1, 0.5 * width)))
        if width - gap - depth < max(1.1, 0.5 * width):
            continue
        params.setdefault("box_size", []).extend([round(length, 3), round(depth, 3)])
        layout.add(side, seg, _box_event(u, length, depth, max(gap, 0.01), 0.0))
    built = _corridor_world(layout, rng, vehicle, r_path)
    if built is None:
        return None
    static, followed, path = built
    s_path, _ = _frame(path)
    for spec in specs:
        i = int(np.argmin(np.hypot(*(path - np.array(spec["door"])).T)))
        spec["s"] = round(float(s_path[i]), 3)
    params["person_size"] = [p["size"] for p in specs]
    params["stand_time"] = [p["stand"] for p in specs]
    params["walk_speed"] = [p["walk"] for p in specs]
    params["doorway_width"] = [p["doorway_width"] for p in specs]
    params["lead"] = [p["lead"] for p in specs]
    return _finish("people", seed, static, followed, path, side, params, specs)


def _track_curve(r0: float, sx: float, lam: float, amps: np.ndarray, phases: np.ndarray, w0: float, wa: float,
                 wm: int, wp: float, n: int = 2000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre points (n, 2), curvature radius (n,) [m] and width (n,) [m] of the polar track curve."""
    th = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    k = np.arange(2, 2 + len(amps))[:, None]
    r = r0 * (1.0 + lam * np.sum(amps[:, None] * np.cos(k * th + phases[:, None]), axis=0))
    dr = r0 * lam * np.sum(-k * amps[:, None] * np.sin(k * th + phases[:, None]), axis=0)
    ddr = r0 * lam * np.sum(-k * k * amps[:, None] * np.cos(k * th + phases[:, None]), axis=0)
    c, s = np.cos(th), np.sin(th)
    x, y = r * c, r * s
    dx, dy = dr * c - r * s, dr * s + r * c
    ddx = ddr * c - 2 * dr * s - r * c
    ddy = ddr * s + 2 * dr * c - r * s
    x, dx, ddx = sx * x, sx * dx, sx * ddx
    kappa = np.abs(dx * ddy - dy * ddx) / np.power(dx * dx + dy * dy, 1.5)
    width = np.clip(w0 + wa * np.sin(wm * th + wp), 1.5, 4.0)
    return np.column_stack([x, y]), 1.0 / np.maximum(kappa, 1e-9), width


def _polar_track(rng: np.random.Generator, r_turn: float, params: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """Closed centre (n, 2) and width (n,) [m] of a polar track (module doc), counter-clockwise."""
    r0 = rng.uniform(4.0, 10.0)
    sx = rng.uniform(0.8, 1.25)
    amps = rng.uniform(0.0, 1.0, 3) * np.array([1.0, 0.7, 0.5])
    amps /= max(float(np.sum(amps)), 1e-9)
    phases = rng.uniform(0.0, 2.0 * math.pi, 3)
    w0 = rng.uniform(1.5, 2.0) if rng.random() < 0.2 else rng.uniform(2.0, 3.5)
    wa, wm, wp = rng.uniform(0.0, 0.7), int(rng.integers(1, 4)), rng.uniform(0.0, 2.0 * math.pi)

    def slack(lam: float) -> float:
        _, rho, width = _track_curve(r0, sx, lam, amps, phases, w0, wa, wm, wp)
        return float(np.min(rho - (r_turn + 0.5 * width + 0.3)))

    if slack(0.0) < 0.0:
        return None
    lo, hi = 0.0, 0.6
    if slack(hi) < 0.0:
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if slack(mid) >= 0.0 else (lo, mid)
    frac = rng.uniform(0.5, 1.0)
    pts, rho, width = _track_curve(r0, sx, lo * frac, amps, phases, w0, wa, wm, wp)
    params.update({"radius": round(r0, 3), "stretch": round(sx, 3), "amplitude_fraction": round(frac, 3),
                   "amplitude": round(lo * frac, 4)})
    return pts, width


def _polygon_track(rng: np.random.Generator, r_turn: float, params: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """Closed centre (n, 2) and width (n,) [m] of a polygon track: 4-7 vertices around a circle of radius R0
    (each at 0.45-1.2 R0: concave ones make hairpins), every vertex rounded by an arc of radius in [1, 2]
    rho_min (shrunk where the tangents would take more than half a straight; rejected below rho_min),
    rho_min = R_turn + w_max/2 + 0.3 m; straights between. Counter-clockwise."""
    r0 = rng.uniform(6.0, 10.0)
    n = int(rng.integers(4, 8))
    th = np.sort((np.arange(n) + rng.uniform(-0.3, 0.3, n)) * 2.0 * math.pi / n)
    rad = r0 * rng.uniform(0.45, 1.2, n)
    c = np.column_stack([rad * np.cos(th), rad * np.sin(th)])
    w0 = rng.uniform(1.5, 2.0) if rng.random() < 0.2 else rng.uniform(2.0, 3.5)
    wa = rng.uniform(0.0, 0.5)
    w_max = min(4.0, w0 + wa)
    rho_min = r_turn + 0.5 * w_max + 0.3
    radii = rho_min * rng.uniform(1.0, 2.0, n)
    # shrink a radius whose tangent length would take more than half of an adjacent straight
    seg = np.roll(c, -1, axis=0) - c
    length = np.hypot(seg[:, 0], seg[:, 1])
    u = seg / length[:, None]
    phi = np.array([abs(_turn(u[i - 1], u[i])) for i in range(n)])
    room = 0.5 * np.minimum(length, np.roll(length, 1)) / np.maximum(np.tan(0.5 * phi), 1e-9)
    radii = np.minimum(radii, room)
    if float(radii.min()) < rho_min:
        return None
    dense = _fillet(c, radii, True)
    if dense is None:
        return None
    s = _stations(dense)
    width = np.clip(w0 + wa * np.sin(2.0 * math.pi * int(rng.integers(1, 4)) * s / s[-1] + rng.uniform(0, 6.3)),
                    1.5, 4.0)
    if float(np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1])) < 0.0:
        return None
    params.update({"radius": round(r0, 3), "vertices": n, "corner_radius": [round(float(r), 3) for r in radii]})
    return dense[:-1], width[:-1]


def _gen_track(rng: np.random.Generator, seed: int, vehicle: VehicleParams) -> GenWorld | None:
    r_turn = vehicle.min_turning_radius
    params: dict = {"style": "polar" if rng.random() < 0.5 else "polygon"}
    made = (_polar_track if params["style"] == "polar" else _polygon_track)(rng, r_turn, params)
    if made is None:
        return None
    pts, width = made
    ccw = rng.random() < 0.5
    side = 1 if rng.random() < 0.5 else -1
    if not ccw:
        pts, width = pts[::-1], width[::-1]
    closed_pts = np.vstack([pts, pts[:1]])
    closed_w = np.concatenate([width, width[:1]])
    s_dense = _stations(closed_pts)
    total = float(s_dense[-1])
    # walls every 0.4 m along the centre (chord error < 2 cm at the tightest radius)
    n_w = max(16, int(math.ceil(total / 0.4)))
    s_w = np.linspace(0.0, total, n_w, endpoint=False)
    cw = np.column_stack([np.interp(s_w, s_dense, closed_pts[:, 0]), np.interp(s_w, s_dense, closed_pts[:, 1])])
    ww = np.interp(s_w, s_dense, closed_w)
    tw = _unit(np.roll(cw, -1, axis=0) - np.roll(cw, 1, axis=0))
    left_wall = cw + 0.5 * ww[:, None] * _left(tw)
    right_wall = cw - 0.5 * ww[:, None] * _left(tw)
    followed_pts, other_pts = (left_wall, right_wall) if side == 1 else (right_wall, left_wall)
    followed = SegmentWorld.from_polylines([followed_pts], closed=True)
    static = followed + SegmentWorld.from_polylines([other_pts], closed=True)
    centre = _resample(closed_pts, PATH_STEP)
    # the tightest turn relative to the lane: curvature radius of the centre minus the half width there
    kappa = _curvature(centre, half_window=0.5)
    w_c = np.interp(_stations(centre), s_dense, closed_w)
    gap = rng.uniform(1.5, 3.0)
    s0 = rng.uniform(0.0, total)
    twice = np.vstack([centre, centre[1:]])
    path = _sub_path(twice, s0, s0 + total - gap)
    if not _route_ok(static, path, vehicle, r_turn):
        return None
    rho = 1.0 / np.maximum(kappa, 1e-9)
    params.update({"side": side, "direction": "ccw" if ccw else "cw",
                   "width": [round(float(width.min()), 3), round(float(width.max()), 3)],
                   "min_curvature_radius": round(float(rho.min()), 3),
                   "min_inner_radius": round(float(np.min(rho - 0.5 * w_c)), 3), "finish_gap": round(gap, 3),
                   "followed": "inner" if (side == 1) == ccw else "outer"})
    return _finish("track", seed, static, followed, path, side, params)


def _stata_route(name: str, vehicle: VehicleParams) -> tuple[int, np.ndarray]:
    """Side and full path [m] (map frame, filleted, resampled) of a hand-made Stata route."""
    grid = builtin_map("stata_basement")
    rows = grid.shape[0]
    side, pixels = STATA_ROUTES[name]
    px = np.array(pixels)
    x, y = grid.cell_center(px[:, 0], rows - 1 - px[:, 1])
    full = _fillet(np.column_stack([x, y]), vehicle.min_turning_radius + FILLET_EXTRA, False)
    return side, full


def _gen_stata(rng: np.random.Generator, seed: int, vehicle: VehicleParams) -> GenWorld | None:
    grid = builtin_map("stata_basement")
    names = sorted(STATA_ROUTES)
    name = names[int(rng.integers(0, len(names)))]
    side, full = _stata_route(name, vehicle)
    total = float(_stations(full)[-1])
    s0 = rng.uniform(0.0, 0.3 * total)
    s1 = rng.uniform(max(s0 + ROUTE_LENGTH[0], 0.7 * total), total)
    s1 = min(s1, s0 + ROUTE_LENGTH[1])
    if s1 - s0 < ROUTE_LENGTH[0]:
        return None
    path = _sub_path(full, s0, s1)
    c_path = 0.5 * vehicle.width + PATH_MARGIN
    if float(grid.distance_at(path[:, 0], path[:, 1]).min()) < c_path or not _body_ok(Scene(grid), path, vehicle):
        return None
    widths = _widths(grid, side, path)
    params = {"side": side, "route": name, "start_station": round(s0, 3), "end_station": round(s1, 3),
              "full_length": round(total, 3)}
    return GenWorld(name=f"stata-{seed:04d}", family="stata", seed=seed, static=SegmentWorld(np.zeros((0, 4))),
                    grid=grid, movers=(), side=side, followed_wall=None, path=path,
                    finish=_finish_gate(grid, grid, side, path), route_length=float(_stations(path)[-1]),
                    min_width=float(widths.min()), params=params)


_GENERATORS = {"corridor": _gen_corridor, "texture": _gen_texture, "track": _gen_track, "people": _gen_people,
               "stata": _gen_stata}


def generate_world(family: str, seed: int, vehicle: VehicleParams | None = None) -> GenWorld:
    """The world of `family` and `seed` (deterministic in family, seed and the vehicle's geometry: the
    route's arcs have the vehicle's minimum turning radius + FILLET_EXTRA; default the MIT racecar).

    Parameters are drawn from numpy.random.default_rng([family index, seed]); a world failing a drivability
    check is redrawn from the same generator (at most MAX_ATTEMPTS times)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; choose one of {FAMILIES}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    veh = vehicle if vehicle is not None else mit_racecar()
    if not isinstance(veh, VehicleParams):
        raise ValueError("vehicle must be a VehicleParams or None")
    rng = np.random.default_rng([FAMILIES.index(family), int(seed)])
    for attempt in range(MAX_ATTEMPTS):
        world = _GENERATORS[family](rng, int(seed), veh)
        if world is not None:
            world.params["attempts"] = attempt + 1
            return world
    raise RuntimeError(f"generate_world({family!r}, {seed}): no drivable world in {MAX_ATTEMPTS} draws")


# -- occupancy maps -----------------------------------------------------------------------
_RASTER_CACHE: dict[tuple, OccupancyMap] = {}


def rasterise(world: SegmentWorld, resolution: float = 0.05, margin: float = 1.0) -> OccupancyMap:
    """An occupancy map of a vector world (module doc): cells of `resolution` [m] over the segments' bounding
    box grown by `margin` [m]; occupied within RASTER_BAND cells of a segment, free elsewhere. Cached."""
    if not isinstance(world, SegmentWorld):
        raise ValueError("rasterise needs a SegmentWorld")
    for name, v in (("resolution", resolution), ("margin", margin)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0:
            raise ValueError(f"rasterise: {name} must be a number > 0, got {v!r}")
    seg = world.segments
    if seg.shape[0] == 0:
        raise ValueError("rasterise: the world has no segments")
    key = (seg.tobytes(), float(resolution), float(margin))
    if key in _RASTER_CACHE:
        return _RASTER_CACHE[key]
    xs, ys = seg[:, [0, 2]], seg[:, [1, 3]]
    x0, y0 = float(xs.min()) - margin, float(ys.min()) - margin
    cols = int(math.ceil((float(xs.max()) + margin - x0) / resolution))
    rows = int(math.ceil((float(ys.max()) + margin - y0) / resolution))
    occ = np.zeros((rows, cols), dtype=bool)
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    counts = np.maximum(2, np.ceil(length / (0.25 * resolution)).astype(int) + 1)
    idx = np.repeat(np.arange(seg.shape[0]), counts)
    frac = np.concatenate([np.linspace(0.0, 1.0, k) for k in counts])
    px = seg[idx, 0] + frac * (seg[idx, 2] - seg[idx, 0])
    py = seg[idx, 1] + frac * (seg[idx, 3] - seg[idx, 1])
    i0 = np.floor((px - x0) / resolution).astype(int)
    j0 = np.floor((py - y0) / resolution).astype(int)
    band = RASTER_BAND * resolution
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            i, j = i0 + di, j0 + dj
            cx = x0 + (i + 0.5) * resolution
            cy = y0 + (j + 0.5) * resolution
            hit = (np.hypot(cx - px, cy - py) <= band) & (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
            occ[j[hit], i[hit]] = True
    grid = OccupancyMap(occupied=occ, resolution=float(resolution), origin=(x0, y0, 0.0), name="rasterised")
    if len(_RASTER_CACHE) >= 32:
        _RASTER_CACHE.pop(next(iter(_RASTER_CACHE)))
    _RASTER_CACHE[key] = grid
    return grid


# -- runs ---------------------------------------------------------------------------------
def _lane(world: GenWorld, station: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """At path station [m]: point, unit tangent, n_away, distance to the followed wall, to the other side."""
    s, t = _frame(world.path)
    i = int(np.clip(np.searchsorted(s, station), 0, len(s) - 1))
    phys = _physical(world)
    followed = world.followed_wall if world.followed_wall is not None else world.grid
    f, o = _lane_rays(phys, followed, world.side, world.path[i:i + 1], t[i:i + 1])
    return world.path[i], t[i], -world.side * _left(t[i]), float(f[0]), float(o[0])


def _scene_for_checks(world: GenWorld) -> Scene:
    return Scene(_physical(world), world.movers)


def max_desired_distance(world: GenWorld, vehicle: VehicleParams) -> float:
    """Largest desired distance d [m] the route admits: the far side stays > body half-width + D_MARGIN from
    a LiDAR at d from the followed wall along the whole route, d_max = min_width - width/2 - D_MARGIN."""
    return max(0.0, world.min_width - 0.5 * vehicle.width - D_MARGIN)


def _pose_at(world: GenWorld, station: float, distance: float, heading_offset: float,
             vehicle: VehicleParams) -> tuple[float, float, float]:
    """Rear-axle pose whose LiDAR is `distance` [m] from the followed wall across the path at `station`, the
    heading rotated by heading_offset [rad] from the path's."""
    p, t, away, f, _ = _lane(world, station)
    theta = math.atan2(t[1], t[0]) + heading_offset
    lidar = p + (distance - f) * away
    c, s = math.cos(theta), math.sin(theta)
    x = lidar[0] - c * vehicle.lidar_x + s * vehicle.lidar_y
    y = lidar[1] - s * vehicle.lidar_x - c * vehicle.lidar_y
    return (float(x), float(y), float(theta))


def _arc_clear(scene: Scene, pose: tuple[float, float, float], delta0: float, target: float, length: float,
               vehicle: VehicleParams, fp: Footprint, clearance: float, speed: float = 0.5) -> bool:
    """Does the body keep `clearance` [m] over `length` [m] of the kinematic bicycle's path from pose, the wheels
    moving from delta0 towards target [rad] at the servo's rate limit at `speed` [m/s]? (checked every 0.1 m)"""
    ds = 0.1
    slew = vehicle.max_steering_rate * ds / max(speed, 0.1)
    x, y, th, delta = pose[0], pose[1], pose[2], delta0
    for _ in range(int(math.ceil(length / ds))):
        delta += max(-slew, min(slew, target - delta))
        th += ds * math.tan(delta) / vehicle.wheelbase
        x += ds * math.cos(th)
        y += ds * math.sin(th)
        if fp.clearance(np.array([x, y, th]), scene, 0.0) <= clearance:
            return False
    return True


def _escapable(scene: Scene, pose: tuple[float, float, float], v0: float, delta0: float, velocity: float,
               vehicle: VehicleParams, fp: Footprint) -> bool:
    """Can the car drive away from `pose` forward? True when for one of ESCAPE_ARCS steering targets the
    kinematic bicycle (the wheels moving from delta0 at the servo's rate limit, at speed max(v0, 0.5 m/s))
    keeps the body clearance > ESCAPE_CLEARANCE over ESCAPE_LENGTH + the stopping distance at `velocity`
    (so the safety monitor's front zone, the body's band + 5 cm, stays free: no start that only a reversing
    car could leave)."""
    length = ESCAPE_LENGTH + StoppingDistance().distance(velocity)
    lim = vehicle.max_steering_angle
    return any(_arc_clear(scene, pose, delta0, float(target), length, vehicle, fp, ESCAPE_CLEARANCE, max(v0, 0.5))
               for target in np.linspace(-lim, lim, ESCAPE_ARCS))


def sample_start(world: GenWorld, rng: np.random.Generator, desired_distance: float, velocity: float,
                 vehicle: VehicleParams) -> tuple[tuple[float, float, float], float, float]:
    """A random start: (rear-axle pose (x, y, theta) [m, m, rad], start speed [m/s], start steering [rad]).

    Speed 0 or `velocity` (50/50, drawn once). Station uniform in [0, min(START_ZONE, 0.15 L)] along the path
    and LiDAR -> followed wall distance uniform in START_DISTANCE, clipped to the lane (>= 0.3 m from the
    far side): START_PLACES draws; at each, heading within +-START_HEADING of the path's tangent (the wall's
    direction on straight walls) and steering uniform within the vehicle's limit: START_POSES draws (so the
    distances stay close to uniform: near a wall only the headings that fit are kept). A draw is kept
    (deterministically, from rng) when

    * the body has a clearance > START_CLEARANCE,
    * moving, the body stays clear along the current steering arc over the braking distance
      v^2 / (2 max_decel) + 0.1 v + 0.3 m (the wheels cannot turn at once), and
    * the car can drive away forward (`_escapable`).

    A start that cannot avoid a crash, or that only a reversing car could leave (the safety monitor would
    hold it for good), tests nothing. The draw does not depend on desired_distance (the start is usually
    off it). When no draw fits: on the path, parallel, at rest."""
    if not velocity > 0.0:
        raise ValueError(f"sample_start: velocity must be > 0, got {velocity!r}")
    del desired_distance  # part of the API; the start distance is drawn independently of it
    scene = _scene_for_checks(world)
    fp = Footprint(vehicle)
    hi_s = min(START_ZONE, 0.15 * world.route_length)
    v0 = float(velocity) if rng.random() < 0.5 else 0.0
    need = v0 * v0 / (2.0 * vehicle.max_decel) + 0.1 * v0 + 0.3
    for _ in range(START_PLACES):
        station = rng.uniform(0.0, hi_s)
        dist = rng.uniform(*START_DISTANCE)
        _, _, _, f, o = _lane(world, station)
        dist = float(np.clip(dist, START_DISTANCE[0], max(START_DISTANCE[0], f + o - 0.3)))
        for _ in range(START_POSES):
            psi = rng.uniform(-START_HEADING, START_HEADING)
            delta = float(rng.uniform(-vehicle.max_steering_angle, vehicle.max_steering_angle))
            pose = _pose_at(world, station, dist, psi, vehicle)
            if fp.clearance(np.array(pose), scene, 0.0) <= START_CLEARANCE:
                continue
            # moving: braking on the current arc (the wheels cannot turn at once) must end before a wall
            if v0 > 0.0 and not _arc_clear(scene, pose, delta, delta, need, vehicle, fp, START_CLEARANCE):
                continue
            if _escapable(scene, pose, v0, delta, velocity, vehicle, fp):
                return pose, v0, delta
    _, _, _, f, _ = _lane(world, 0.0)
    return _pose_at(world, 0.0, f, 0.0, vehicle), 0.0, 0.0


def _arrival_time(distance: float, v0: float, v: float, accel: float) -> float:
    """Earliest time [s] to cover distance [m] starting at v0, accelerating at accel up to v [m/s]."""
    if distance <= 0.0:
        return 0.0
    d_acc = max(0.0, (v * v - v0 * v0) / (2.0 * accel))
    if distance <= d_acc:
        return (-v0 + math.sqrt(v0 * v0 + 2.0 * accel * distance)) / accel
    return max(0.0, (v - v0) / accel) + (distance - d_acc) / v


def _people_movers(world: GenWorld, desired_distance: float | None, velocity: float, start_station: float,
                   start_speed: float, vehicle: VehicleParams) -> tuple[MovingBox, ...]:
    """People of world.params["people"] timed for a run.

    Person k stands at path station s_k, in the run's lane (desired_distance from the followed wall; None =
    on the path), for `stand` s. The car's earliest arrival (from start_station at start_speed, full
    acceleration to `velocity`, no slowing) at the point where its bumper is d_stop(v) + lead + size/2
    before the person fixes the moment the person has finished stepping in (0.3 s before it): the person
    walks from the room through the doorway to the standing point at `walk` m/s, stands, walks back and
    vanishes in the room. A car that is slower meets the person standing, or later, or not at all; it
    never meets one stepping in beside it. Schedules starting before t = 0 start at t = 0 mid-walk."""
    specs = world.params.get("people", [])
    stop = StoppingDistance()
    out = []
    for sp in specs:
        p, _, away, f, o = _lane(world, sp["s"])
        size = sp["size"]
        d = f if desired_distance is None else desired_distance
        d = float(np.clip(d, 0.5 * size + 0.1, max(0.5 * size + 0.1, f + o - 0.5 * size - 0.1)))
        stand_pt = p + (d - f) * away
        door, room = np.array(sp["door"]), np.array(sp["room"])
        gap = (sp["s"] - start_station) - (vehicle.front_overhang + 0.5 * size + stop.distance(velocity) + sp["lead"])
        t_in = _arrival_time(gap, start_speed, velocity, vehicle.max_accel) - 0.3
        walk = sp["walk"]
        d1 = float(np.linalg.norm(door - room)) / walk
        d2 = float(np.linalg.norm(stand_pt - door)) / walk
        times = [t_in - d2 - d1, t_in - d2, t_in, t_in + sp["stand"], t_in + sp["stand"] + d2,
                 t_in + sp["stand"] + d2 + d1]
        pts = [room, door, stand_pt, stand_pt, door, room]
        if times[0] < 0.0:
            tt = np.array(times)
            xy = np.array(pts)
            keep = tt > 0.0
            first = (float(np.interp(0.0, tt, xy[:, 0])), float(np.interp(0.0, tt, xy[:, 1])))
            times = [0.0] + tt[keep].tolist()
            pts = [np.array(first)] + [xy[i] for i in np.flatnonzero(keep)]
        path = tuple((float(t), float(q[0]), float(q[1])) for t, q in zip(times, pts, strict=True))
        out.append(MovingBox(path=path, size=(size, size)))
    return tuple(out)


def _people_allowance(world: GenWorld) -> float:
    """[s] a run may lose to the people: standing + walking in and out + PERSON_SLACK each."""
    total = 0.0
    for sp in world.params.get("people", []):
        walk = 2.0 * (float(np.linalg.norm(np.subtract(sp["door"], sp["room"]))) + 0.5 * world.min_width + 1.0)
        total += sp["stand"] + walk / sp["walk"] + PERSON_SLACK
    return total


def time_limit(world: GenWorld, velocity: float, distance: float | None = None) -> float:
    """max_time [s] of a run: TIME_BASE + TIME_FACTOR L / v + the people's allowance, L = the route length
    from the start [m] (default the whole route). TIME_BASE covers starting from rest (v / max_accel <=
    1.3 s) and the finish; the factor 1.5 a follower slowing to 2/3 of v on average in corners; the people
    allowance their standing time plus walking in and out plus PERSON_SLACK each."""
    length = world.route_length if distance is None else distance
    return TIME_BASE + TIME_FACTOR * length / velocity + _people_allowance(world)


def make_run(world: GenWorld, *, desired_distance: float, velocity: float, vehicle: VehicleParams, start_seed: int,
             use_map: bool = False, lidar: LidarConfig | None = None, random_start: bool = True) -> Scenario:
    """A Scenario on a generated world (group = family, name "<world>/d<d>-v<v>-s<start_seed>[-map]").

    scene: world.static (or rasterise(world.static) with use_map; the map for "stata") plus the movers, the
    people re-timed for this run (`_people_movers`); start: sample_start with
    numpy.random.default_rng([family index, world seed, start_seed]) or, with random_start=False, at the path's
    start, parallel to it, the LiDAR at desired_distance from the followed wall (clipped to the lane), at rest;
    finish: the world's gate after min_travel = 0.6 x the route length left; max_time = time_limit."""
    for name, v in (("desired_distance", desired_distance), ("velocity", velocity)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0:
            raise ValueError(f"make_run: {name} must be a number > 0, got {v!r}")
    if isinstance(start_seed, bool) or not isinstance(start_seed, (int, np.integer)) or start_seed < 0:
        raise ValueError(f"make_run: start_seed must be an int >= 0, got {start_seed!r}")
    if not isinstance(vehicle, VehicleParams):
        raise ValueError("make_run: vehicle must be a VehicleParams")
    if random_start:
        rng = np.random.default_rng([FAMILIES.index(world.family), world.seed, int(start_seed)])
        pose, v0, delta = sample_start(world, rng, desired_distance, velocity, vehicle)
    else:
        _, _, _, f, o = _lane(world, 0.0)
        d = float(np.clip(desired_distance, min(0.3, f), max(min(0.3, f), f + o - 0.3)))
        pose, v0, delta = _pose_at(world, 0.0, d, 0.0, vehicle), 0.0, 0.0
    s_path, _ = _frame(world.path)
    near = s_path <= START_ZONE + 1.0
    i0 = int(np.argmin(np.hypot(world.path[near, 0] - pose[0], world.path[near, 1] - pose[1])))
    start_station = float(s_path[i0])
    if world.grid is not None:
        static = world.grid
    else:
        static = rasterise(world.static) if use_map else world.static
    movers = world.movers
    if world.params.get("people"):
        movers = _people_movers(world, desired_distance, velocity, start_station, v0, vehicle)
    remaining = world.route_length - start_station
    tag = f"d{desired_distance:.2f}-v{velocity:.2f}-s{int(start_seed)}" + ("-map" if use_map else "")
    return Scenario(
        name=f"{world.name}/{tag}",
        description=f"generated {world.family} world (seed {world.seed}), route {world.route_length:.1f} m, "
                    f"narrowest {world.min_width:.2f} m, {'left' if world.side == 1 else 'right'} wall",
        scene=Scene(static, movers), start=pose, side=world.side, desired_distance=float(desired_distance),
        velocity=float(velocity), followed_wall=world.followed_wall, finish=world.finish,
        min_travel=0.6 * remaining, max_time=time_limit(world, velocity, remaining),
        lidar=lidar if lidar is not None else LIDAR_PRESETS["mit_sim"], seed=int(start_seed), group=world.family,
        start_speed=float(v0), start_steering=float(delta))
