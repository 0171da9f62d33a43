r"""Behind the car: what the LiDAR does not see, remembered; the rear zone of a car that backs up.

Frame: the rear-axle frame (x forward, y left) [m]; the LiDAR at (lidar_x, lidar_y) sees the bearings
[angle_min, angle_max] of its scan (a 270 deg Hokuyo: +-135 deg). Behind it a wedge is blind, and a car that backs
up drives into that wedge. One module for the safety monitor and the follower's recovery, so that the follower
never backs up where the monitor would stop it.

Memory (`RearMemory`). Each scan the car's motion since the previous one (signed arc length ds [m] on the arc of
curvature kappa = tan(delta) / L [1/m]: dead reckoning) moves the remembered points and the previous scan's points
into this scan's frame; of them, those now outside the field of view (bearing from the LiDAR outside
[angle_min + FOV_MARGIN, angle_max - FOV_MARGIN]) and within MEMORY_RADIUS of the rear axle are kept, one per
MEMORY_GRID cell. What the LiDAR sees now supersedes the memory inside its field of view. People who walk into the
blind wedge are not seen: the recovery that uses it backs up at a walking pace (mpc_wall.controllers), as far as
the memory reaches.

Observed trail D [m]: the distance driven forward since the memory began, less what was driven backwards (0 <= D <=
MEMORY_RADIUS). A car that drove D forward saw, from its earlier positions, what now lies behind it within about D
of its LiDAR along its axis (exactly so on a straight drive, nearly on an arc); farther back is unknown. The memory
starts from nothing (D = 0) on the first scan, after a gap in the scans (> MAX_GAP), a stamp backwards, or a motion
that is not finite, a motion with a repeated stamp: then the rear is unknown, and a car at rest with its nose in
a wall must not back up.

Rear zone. Backing up at steering delta, the rear axle runs backwards on the arc of curvature kappa; mirrored
(x -> -x, the turning centre (0, 1 / kappa) on the mirror axis) that is a forward drive on the same curvature, so
the band swept by the rear bumper (half-width zone_w) is the front zone of the mirrored points with bumper =
rear_overhang (safety.footprint.front_clearance):

    c_r = min( front_clearance(-x, y, kappa, rear_overhang, zone_w) over this scan's and the memory's points,
               D - lidar_x - rear_overhang )   [m]   (0 when D does not reach past the rear bumper).

Front swing. Backing up at steering delta (|kappa| >= the straight threshold) the body turns about C = (0, 1 / kappa)
whose outer side reaches out to r_s = hypot(front_overhang, R + width / 2) from C at its front corner (R = 1 / |kappa|).
In the car's frame what stands beside that side circles C towards the front, at its own distance from C, so it
meets the body when that distance is below r_s (up to 0.09 m beyond the body's side at full lock on the MIT car:
more than the side zone's 0.05 m). A point beside the body (-rear_overhang <= x <= front_overhang, on the outer
side) within r_s + lateral_margin of C blocks the back-up: c_r = 0; behind the body on the outer side the band
reaches out to r_s + lateral_margin too (its clearance the rear bumper's arc length to the point; 0 for a point
within that radius not yet ahead of the rear bumper's ray, a strip just behind the bumper's outer corner). Beside
the inner side the body's rear corner swings in by rear_overhang^2 / (2 (R - width / 2)), ~7 mm at full lock on
the MIT car: within the side zone's margin, not checked here.

A LiDAR whose field of view is the full circle has no blind wedge: no memory, and no cap by D (the monitor checks
its rear beams as it does the front cone: unusable or -inf ones stop a car that backs up).
"""

from __future__ import annotations

import math

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.safety.footprint import STRAIGHT_CURVATURE, Footprint, front_clearance

#: points farther than this from the rear axle are forgotten; the observed trail D is at most this [m]
MEMORY_RADIUS = 3.0
#: one remembered point per grid cell of this size [m] (the range noise; bounds the memory to ~ a thousand points)
MEMORY_GRID = 0.02
#: bearings within this of the field of view's edges count as blind (the edge beams graze the body) [rad]
FOV_MARGIN = math.radians(2.0)
#: a scan more than this after the previous one starts the memory again [s]
MAX_GAP = 0.5
#: the longest distance one update may move the memory: a larger step is no motion estimate [m]
MAX_STEP = 1.0


def arc_motion(ds: float, curvature: float) -> tuple[float, float, float]:
    """Rear-axle displacement (dx, dy [m], dpsi [rad]) after driving ds [m] (signed: negative backwards) on an
    arc of curvature [1/m]."""
    dpsi = ds * curvature
    if abs(dpsi) < 1e-9:
        return ds, 0.0, dpsi
    return math.sin(dpsi) / curvature, (1.0 - math.cos(dpsi)) / curvature, dpsi


def move_points(x: np.ndarray, y: np.ndarray, ds: float, curvature: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (x, y) of the previous rear-axle frame [m] in the frame after driving ds [m] on the arc."""
    dx, dy, dpsi = arc_motion(ds, curvature)
    c, s = math.cos(dpsi), math.sin(dpsi)
    qx, qy = x - dx, y - dy
    return c * qx + s * qy, -s * qx + c * qy


def rear_clearance(x: np.ndarray, y: np.ndarray, vehicle: VehicleParams, zone_w: float,
                   steerings: tuple[float, ...]) -> float:
    """The least clearance [m] behind the rear bumper of rear-axle-frame points (x, y) in the band the rear bumper
    (half-width zone_w [m]) sweeps backing up on the arcs of `steerings` [rad] (inf: none in the band), 0 when a
    point beside the front half on the outside of a turn is within the front corner's swing (module docstring);
    the other points beside the body are the side zones'."""
    xs, ys = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    ok = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = xs[ok], ys[ok]
    beside = Footprint.of(vehicle).alongside(xs)
    bx, by = xs[beside], ys[beside]
    xs, ys = -xs[~beside], ys[~beside]  # mirrored: backing up is a forward drive on the same curvature
    half_w = 0.5 * vehicle.width
    best = math.inf
    rb = vehicle.rear_overhang
    for d in steerings:
        kappa = math.tan(d) / vehicle.wheelbase
        best = min(best, front_clearance(xs, ys, kappa, rb, zone_w))
        if abs(kappa) < STRAIGHT_CURVATURE:
            continue
        radius = 1.0 / abs(kappa)
        side = math.copysign(1.0, kappa)  # the turning centre's side; the outer side is the other one
        swing = math.hypot(vehicle.front_overhang, radius + half_w) + (zone_w - half_w)
        rho_b = np.hypot(bx, by - side * radius)
        if np.any((by * side < 0.0) & (rho_b <= swing)):
            return 0.0  # beside the outer side, within the front corner's swing
        # behind the body on the outer side out to the swing: the band widened there only (the inner side keeps
        # its radius); within the swing but not ahead of the rear bumper's ray (a strip just behind the bumper
        # the rear band does not reach): 0
        outer = (ys * side < 0.0) & (xs >= rb)  # behind the body (mirrored x; y unchanged), on the outer side
        ox, oy = xs[outer], ys[outer]
        if ox.size:
            rho = np.hypot(ox, oy - side * radius)
            near = rho <= swing
            if np.any(near & (ox <= rb * rho / math.hypot(rb, radius))):
                return 0.0
            wide = math.sqrt(max(swing * swing - rb * rb, 0.0)) - radius
            best = min(best, front_clearance(ox[near], oy[near], kappa, rb, max(zone_w, wide)))
    return best


class RearMemory:
    """The points behind the car that its LiDAR no longer sees, and how far back it has seen (module docstring).

    Per scan: `advance(stamp, ds, curvature, angle_min, angle_max)` (the motion since the previous scan), then
    `clearance` of this scan's points with the memory, then `remember` this scan's points.
    """

    def __init__(self, vehicle: VehicleParams) -> None:
        if not isinstance(vehicle, VehicleParams):
            raise ValueError("RearMemory needs a VehicleParams")
        self.vehicle = vehicle
        self.clear()

    def clear(self) -> None:
        """Forget everything: the rear is unknown (D = 0)."""
        self._mx = np.zeros(0)
        self._my = np.zeros(0)
        self._px = np.zeros(0)  # the last scan's points, to be moved on the next update
        self._py = np.zeros(0)
        self._stamp = math.nan
        self._trail = 0.0
        self._full_circle = False

    @property
    def trail(self) -> float:
        """D [m]: how far behind the LiDAR, along the car, the car has seen (module docstring); inf for a LiDAR
        that sees all round."""
        return math.inf if self._full_circle else self._trail

    @property
    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """The remembered points (x, y) [m] in the rear-axle frame of the last `advance` (outside the field of
        view)."""
        return self._mx, self._my

    def advance(self, stamp: float, ds: float, curvature: float, angle_min: float, angle_max: float) -> None:
        """A new scan at `stamp` [s]: the car drove ds [m] (signed) on an arc of `curvature` [1/m] since the
        previous one; its field of view is [angle_min, angle_max] [rad]. Moves the memory and the previous scan's
        points (`remember`) into this scan's frame and keeps those it does not see. Never raises on bad values:
        they start the memory again (the rear unknown)."""
        t = float(stamp) if isinstance(stamp, (int, float)) and not isinstance(stamp, bool) else math.nan
        dt = t - self._stamp
        fov_ok = math.isfinite(angle_min) and math.isfinite(angle_max) and angle_max > angle_min
        moved_in_no_time = dt == 0.0 and ds != 0.0  # a repeated stamp with a motion: no consistent estimate
        if not (math.isfinite(t) and 0.0 <= dt <= MAX_GAP and math.isfinite(ds) and abs(ds) <= MAX_STEP
                and math.isfinite(curvature) and fov_ok) or moved_in_no_time:
            self.clear()
        else:
            qx = np.concatenate([self._mx, self._px])
            qy = np.concatenate([self._my, self._py])
            qx, qy = move_points(qx, qy, ds, curvature)
            keep = self._blind(qx, qy, angle_min, angle_max) & (np.hypot(qx, qy) <= MEMORY_RADIUS)
            self._mx, self._my = _thinned(qx[keep], qy[keep])
            self._trail = min(MEMORY_RADIUS, max(0.0, self._trail + ds))
        self._px, self._py = np.zeros(0), np.zeros(0)
        self._full_circle = fov_ok and angle_max - angle_min >= 2.0 * math.pi - 2.0 * FOV_MARGIN
        self._stamp = t

    def remember(self, x: np.ndarray, y: np.ndarray) -> None:
        """This scan's points (x, y) [m] (rear-axle frame; the monitor gives its obstacle points), moved and
        sifted by the next `advance`."""
        px, py = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
        if px.shape != py.shape:
            return
        ok = np.isfinite(px) & np.isfinite(py)
        self._px, self._py = px[ok], py[ok]

    def _blind(self, x: np.ndarray, y: np.ndarray, angle_min: float, angle_max: float) -> np.ndarray:
        """Points whose bearing from the LiDAR lies outside the field of view (less FOV_MARGIN at each edge)."""
        veh = self.vehicle
        bearing = np.arctan2(y - veh.lidar_y, x - veh.lidar_x)
        lo, hi = angle_min + FOV_MARGIN, angle_max - FOV_MARGIN
        # the field of view may be given in any 2 pi window: compare the bearing's offset from its start
        off = np.mod(bearing - lo, 2.0 * math.pi)
        return off > hi - lo

    def clearance(self, x: np.ndarray, y: np.ndarray, zone_w: float, steerings: tuple[float, ...]) -> float:
        """c_r [m] (module docstring): the rear zone's clearance over the points (x, y) of this scan (rear-axle
        frame) and the memory, on the arcs of `steerings` [rad], capped by the observed trail."""
        veh = self.vehicle
        qx = np.concatenate([np.asarray(x, dtype=float).ravel(), self._mx])
        qy = np.concatenate([np.asarray(y, dtype=float).ravel(), self._my])
        c = rear_clearance(qx, qy, veh, zone_w, steerings)
        return min(c, max(0.0, self.trail - veh.lidar_x - veh.rear_overhang))


def _thinned(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One point per MEMORY_GRID cell (the first of each)."""
    if x.size == 0:
        return x, y
    cells = np.stack([np.floor(x / MEMORY_GRID), np.floor(y / MEMORY_GRID)], axis=1)
    _, first = np.unique(cells, axis=0, return_index=True)
    first.sort()
    return x[first], y[first]
