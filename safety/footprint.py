r"""The car's footprint and the clearance of points to it: one geometry for the safety monitor and the MPC.

Body (rear-axle frame, x forward, y left): the rectangle

    B = [x_min, x_max] x [-h, h],  x_min = -rear_overhang,  x_max = front_overhang,  h = width / 2   [m].

At a pose (x, y, theta) a point q has body coordinates (u, w) = R(-theta) (q - p); its nearest body point
is (clip(u, x_min, x_max), clip(w, -h, h)) and its distance to the body [m] the distance to that point
(0 inside). A half-plane a . q >= b (|a| = 1) holds for the whole body iff it holds for the body's support
corner in the direction -a, the corner c minimising a . (p + R(theta) c).

The safety monitor (safety.monitor.check_scan) stops on a point inside B ("contact") and on a point beside
it (x_min <= u <= x_max) closer than side_distance to it; its front zone is the band that the bumper
(u = x_max, half-width h + lateral_margin) sweeps along the car's arc (front_clearance). The corridor MPC
(mpc_wall.corridor_mpc) keeps this body side_distance (plus a margin) from every scan point and bounds its
speed by the same front zone's free length, so the plan never drives where the monitor would stop it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.models import VehicleParams


@dataclass(frozen=True)
class Footprint:
    """The body rectangle in the rear-axle frame [m] (see the module docstring)."""

    x_min: float
    x_max: float
    half_width: float

    def __post_init__(self) -> None:
        for name in ("x_min", "x_max", "half_width"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
                raise ValueError(f"Footprint.{name} must be a finite number [m], got {v!r}")
        if not self.x_min < self.x_max:
            raise ValueError(f"Footprint: x_min ({self.x_min}) must be < x_max ({self.x_max}) [m]")
        if self.half_width <= 0.0:
            raise ValueError(f"Footprint.half_width must be > 0 [m], got {self.half_width!r}")

    @staticmethod
    def of(vehicle: VehicleParams) -> Footprint:
        """The footprint of a vehicle: from its rear overhang to its bumper, its width."""
        if not isinstance(vehicle, VehicleParams):
            raise ValueError("Footprint.of needs a VehicleParams")
        return Footprint(-vehicle.rear_overhang, vehicle.front_overhang, 0.5 * vehicle.width)

    @property
    def corners(self) -> np.ndarray:
        """The four corners (u, w) in the body frame [m], shape (4, 2)."""
        h = self.half_width
        return np.array([[self.x_min, -h], [self.x_max, -h], [self.x_max, h], [self.x_min, h]])

    def alongside(self, u: np.ndarray) -> np.ndarray:
        """Body-frame points whose u lies within the body's length (beside it, or inside)."""
        return (u >= self.x_min) & (u <= self.x_max)

    def contains(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Body-frame points inside the body (boundary included)."""
        return self.alongside(u) & (np.abs(w) <= self.half_width)

    def nearest(self, qx: np.ndarray, qy: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distances [m] of points q (P,) -- or (K, P): each pose its own points -- to the body at poses (K,) and
        the nearest body points, in the world frame of the poses -> (dist (K, P), bx (K, P), by (K, P)); 0 and
        the point itself inside."""
        x, y, th = (np.asarray(a, dtype=float).reshape(-1, 1) for a in (x, y, theta))
        c, s = np.cos(th), np.sin(th)
        dx, dy = _per_pose(qx) - x, _per_pose(qy) - y
        u, w = c * dx + s * dy, -s * dx + c * dy
        cu = np.clip(u, self.x_min, self.x_max)
        cw = np.clip(w, -self.half_width, self.half_width)
        dist = np.hypot(u - cu, w - cw)
        return dist, x + c * cu - s * cw, y + s * cu + c * cw


def _per_pose(q: np.ndarray) -> np.ndarray:
    """Points (P,) shared by every pose -> (1, P); (K, P), one row per pose, as they are."""
    q = np.asarray(q, dtype=float)
    return q[None, :] if q.ndim == 1 else q


#: below this path curvature [1/m] the zone is the straight rectangle
STRAIGHT_CURVATURE = 1e-3


def front_clearance(x: np.ndarray, y: np.ndarray, curvature: float, bumper: float, zone_w: float) -> float:
    """Smallest clearance [m] of rear-axle-frame points in the zone swept by the bumper on a path of
    curvature [1/m] (positive = left turn); inf when none is in the zone."""
    if abs(curvature) < STRAIGHT_CURVATURE:
        front = (x > bumper) & (np.abs(y) <= zone_w)
        return float(np.min(x[front]) - bumper) if front.any() else math.inf
    radius = 1.0 / abs(curvature)
    yl = y if curvature > 0.0 else -y  # mirror a right turn into a left turn
    dy = yl - radius
    rho = np.hypot(x, dy)
    r_in = max(radius - zone_w, 0.0)
    r_out = math.hypot(bumper, radius + zone_w)
    in_band = (rho >= r_in) & (rho <= r_out)
    if not in_band.any():
        return math.inf
    # angle about C travelled from the bumper centre to the point (counter-clockwise)
    bumper_angle = math.atan2(-radius, bumper)
    ahead = np.mod(np.arctan2(dy[in_band], x[in_band]) - bumper_angle, 2.0 * math.pi)
    forward = ahead < math.pi
    if not forward.any():
        return math.inf
    return float(np.min(ahead[forward]) * math.hypot(bumper, radius))


def swept_clearances(qx: np.ndarray, qy: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
                     curvature: np.ndarray, bumper: float, zone_w: float) -> np.ndarray:
    """front_clearance of the points q (P,) (a common frame; or (K, P): each pose its own points) for the car at K
    poses (x, y, theta) on arcs of the given curvatures [1/m], vectorised -> (K,) [m] (inf where nothing is in a
    zone); equal to K calls of front_clearance on the points moved into each pose's rear-axle frame."""
    x, y, th, kap = (np.asarray(a, dtype=float).reshape(-1, 1) for a in (x, y, theta, curvature))
    c, s = np.cos(th), np.sin(th)
    dx, dy = _per_pose(qx) - x, _per_pose(qy) - y
    u, w = c * dx + s * dy, -s * dx + c * dy
    out = np.full(x.shape[0], math.inf)
    if u.shape[1] == 0:
        return out
    straight = np.abs(kap[:, 0]) < STRAIGHT_CURVATURE
    if straight.any():
        us, ws = u[straight], w[straight]
        front = (us > bumper) & (np.abs(ws) <= zone_w)
        out[straight] = np.min(np.where(front, us - bumper, math.inf), axis=1)
    turn = ~straight
    if turn.any():
        k = kap[turn]
        radius = 1.0 / np.abs(k)
        wl = np.where(k > 0.0, w[turn], -w[turn])
        dyc = wl - radius
        rho = np.hypot(u[turn], dyc)
        r_in = np.maximum(radius - zone_w, 0.0)
        r_out = np.hypot(bumper, radius + zone_w)
        in_band = (rho >= r_in) & (rho <= r_out)
        ahead = np.mod(np.arctan2(dyc, u[turn]) - np.arctan2(-radius, bumper), 2.0 * math.pi)
        ok = in_band & (ahead < math.pi)
        out[turn] = np.min(np.where(ok, ahead, math.inf), axis=1) * np.hypot(bumper, radius[:, 0])
    return out
