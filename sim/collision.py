"""Footprint collision and clearance against the world.

Footprint (rear-axle frame, x forward, y left): the rectangle
    -rear_overhang <= x <= length - rear_overhang,   |y| <= width / 2      [m]

Segment worlds: segments are moved into the body frame, p_b = R(-theta) (p - x_rear),
and clipped against the box (Liang-Barsky): segment a + u (b - a), u in [0, 1],
overlaps the box iff the intersection of the slab intervals is non-empty. The
clearance of a disjoint segment is attained at a segment end (point-to-box
distance) or at a box corner (point-to-segment distance).

Fast path (`Footprint.clearance`): every segment's distance to the box is at
least its distance d_i to the box centre minus the box's circumradius R and at
most d_i, so only segments with d_i <= min_j d_j + R can hold the minimum; those
few get the exact test above in scalar arithmetic. `Footprint.clearance_reference`
is the all-segment numpy version (tests compare the two).

Occupancy grids: the box is sampled on a res/2 lattice (collision = any sample in
an occupied or unknown cell); the clearance is min over the outline samples of
D - res/2 (distance transform, accurate to about one cell).

Both run as numba kernels (`_segment_clearance_nb`, `_grid_clearance_nb`,
@njit(cache=True) via sim.lidar.jit_kernel) with the arithmetic of the numpy / scalar
Python versions (`Footprint._clearance_numpy`, used without numba, and
`Footprint._grid_clearance`): the cull's two passes over the segments and the box
test run in one compiled call, ~1-5 us per step for 8-500 segments instead of 20-130 us.
"""

from __future__ import annotations

import math

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.sim import lidar as _lidar
from mpc_wall.sim.lidar import jit_kernel
from mpc_wall.sim.world import Scene, point_segment_distance


def footprint_box(vehicle: VehicleParams) -> tuple[float, float, float]:
    """(x_back, x_front, half_width) of the body in the rear-axle frame [m]."""
    return -vehicle.rear_overhang, vehicle.front_overhang, 0.5 * vehicle.width


def footprint_corners(pose: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """World corners (4, 2) [m] of the body at rear-axle pose (x, y, theta)."""
    xb, xf, hw = footprint_box(vehicle)
    local = np.array([[xb, -hw], [xf, -hw], [xf, hw], [xb, hw]])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack([pose[0] + c * local[:, 0] - s * local[:, 1], pose[1] + s * local[:, 0] + c * local[:, 1]])


def _to_body(pose: np.ndarray, segments: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx0 = segments[:, 0] - pose[0]
    dy0 = segments[:, 1] - pose[1]
    dx1 = segments[:, 2] - pose[0]
    dy1 = segments[:, 3] - pose[1]
    return np.column_stack([c * dx0 + s * dy0, -s * dx0 + c * dy0, c * dx1 + s * dy1, -s * dx1 + c * dy1])


def segments_hit_box(seg_body: np.ndarray, xb: float, xf: float, hw: float) -> np.ndarray:
    """Liang-Barsky: which body-frame segments overlap the box [xb, xf] x [-hw, hw]."""
    x0, y0 = seg_body[:, 0], seg_body[:, 1]
    dx, dy = seg_body[:, 2] - x0, seg_body[:, 3] - y0
    lo = np.zeros(x0.shape[0])
    hi = np.ones(x0.shape[0])
    ok = np.ones(x0.shape[0], dtype=bool)
    for p0, d, a, b in ((x0, dx, xb, xf), (y0, dy, -hw, hw)):
        par = np.abs(d) < 1e-15
        ok &= ~par | ((p0 >= a) & (p0 <= b))
        with np.errstate(divide="ignore", invalid="ignore"):
            ua = (a - p0) / d
            ub = (b - p0) / d
        u_in = np.where(par, -np.inf, np.minimum(ua, ub))
        u_out = np.where(par, np.inf, np.maximum(ua, ub))
        lo = np.maximum(lo, u_in)
        hi = np.minimum(hi, u_out)
    return ok & (lo <= hi)


def _box_segment_clearance(seg_body: np.ndarray, xb: float, xf: float, hw: float) -> float:
    if seg_body.shape[0] == 0:
        return math.inf
    if segments_hit_box(seg_body, xb, xf, hw).any():
        return 0.0
    ends = np.vstack([seg_body[:, :2], seg_body[:, 2:]])
    ddx = np.maximum(np.maximum(xb - ends[:, 0], ends[:, 0] - xf), 0.0)
    ddy = np.maximum(np.abs(ends[:, 1]) - hw, 0.0)
    d_ends = float(np.min(np.hypot(ddx, ddy)))
    corners = np.array([[xb, -hw], [xf, -hw], [xf, hw], [xb, hw]])
    d_corners = float(point_segment_distance(corners, seg_body).min())
    return min(d_ends, d_corners)


def _box_segment_distance(x0: float, y0: float, x1: float, y1: float, xb: float, xf: float, hw: float) -> float:
    """Exact distance [m] of one body-frame segment to the box [xb, xf] x [-hw, hw] (0 = overlap), scalar."""
    dx, dy = x1 - x0, y1 - y0
    lo, hi = 0.0, 1.0
    hit = True
    for p0, d, a, b in ((x0, dx, xb, xf), (y0, dy, -hw, hw)):
        if abs(d) < 1e-15:
            if p0 < a or p0 > b:
                hit = False
                break
        else:
            ua, ub = (a - p0) / d, (b - p0) / d
            if ua > ub:
                ua, ub = ub, ua
            lo = max(lo, ua)
            hi = min(hi, ub)
    if hit and lo <= hi:
        return 0.0
    best = math.inf
    for x, y in ((x0, y0), (x1, y1)):
        best = min(best, math.hypot(max(xb - x, x - xf, 0.0), max(abs(y) - hw, 0.0)))
    ee = dx * dx + dy * dy
    inv = 1.0 / ee if ee > 0.0 else 1.0
    for cx, cy in ((xb, -hw), (xf, -hw), (xf, hw), (xb, hw)):
        qx, qy = cx - x0, cy - y0
        u = min(max((qx * dx + qy * dy) * inv, 0.0), 1.0)
        best = min(best, math.hypot(qx - u * dx, qy - u * dy))
    return best


@jit_kernel
def _box_segment_distance_nb(x0: float, y0: float, x1: float, y1: float, xb: float, xf: float, hw: float) -> float:
    """`_box_segment_distance` in numba (the same arithmetic, the two slabs unrolled)."""
    dx = x1 - x0
    dy = y1 - y0
    lo = 0.0
    hi = 1.0
    hit = True
    if abs(dx) < 1e-15:
        if x0 < xb or x0 > xf:
            hit = False
    else:
        ua = (xb - x0) / dx
        ub = (xf - x0) / dx
        if ua > ub:
            ua, ub = ub, ua
        lo = max(lo, ua)
        hi = min(hi, ub)
    if hit:
        if abs(dy) < 1e-15:
            if y0 < -hw or y0 > hw:
                hit = False
        else:
            ua = (-hw - y0) / dy
            ub = (hw - y0) / dy
            if ua > ub:
                ua, ub = ub, ua
            lo = max(lo, ua)
            hi = min(hi, ub)
    if hit and lo <= hi:
        return 0.0
    best = min(math.hypot(max(xb - x0, x0 - xf, 0.0), max(abs(y0) - hw, 0.0)),
               math.hypot(max(xb - x1, x1 - xf, 0.0), max(abs(y1) - hw, 0.0)))
    ee = dx * dx + dy * dy
    inv = 1.0 / ee if ee > 0.0 else 1.0
    for k in range(4):
        cx = xb if k == 0 or k == 3 else xf
        cy = -hw if k < 2 else hw
        qx = cx - x0
        qy = cy - y0
        u = min(max((qx * dx + qy * dy) * inv, 0.0), 1.0)
        best = min(best, math.hypot(qx - u * dx, qy - u * dy))
    return best


@jit_kernel
def _segment_clearance_nb(x: float, y: float, c: float, s: float, centre_x: float, radius: float, xb: float,
                          xf: float, hw: float, seg: np.ndarray) -> float:
    """`Footprint._segment_clearance` in numba: rear-axle pose (x, y), heading (c, s) = (cos, sin theta), body
    box [xb, xf] x [-hw, hw] with centre (centre_x, 0) and circumradius radius, segments seg (m, 4)."""
    m = seg.shape[0]
    if m == 0:
        return math.inf
    px = x + c * centre_x
    py = y + s * centre_x
    d2min = math.inf
    for k in range(m):                                  # box centre -> segment distances (squared)
        ex = seg[k, 2] - seg[k, 0]
        ey = seg[k, 3] - seg[k, 1]
        ee = ex * ex + ey * ey
        inv_ee = 1.0 / ee if ee > 0.0 else 1.0
        qx = px - seg[k, 0]
        qy = py - seg[k, 1]
        u = min(max((qx * ex + qy * ey) * inv_ee, 0.0), 1.0)
        d2 = (qx - u * ex) ** 2 + (qy - u * ey) ** 2
        d2min = min(d2min, d2)
    lim = math.sqrt(d2min) + radius + 1e-9
    lim2 = lim * lim
    best = math.inf
    for k in range(m):
        ex = seg[k, 2] - seg[k, 0]
        ey = seg[k, 3] - seg[k, 1]
        ee = ex * ex + ey * ey
        inv_ee = 1.0 / ee if ee > 0.0 else 1.0
        qx = px - seg[k, 0]
        qy = py - seg[k, 1]
        u = min(max((qx * ex + qy * ey) * inv_ee, 0.0), 1.0)
        if (qx - u * ex) ** 2 + (qy - u * ey) ** 2 > lim2:
            continue
        dx0 = seg[k, 0] - x
        dy0 = seg[k, 1] - y
        dx1 = seg[k, 2] - x
        dy1 = seg[k, 3] - y
        d = _box_segment_distance_nb(c * dx0 + s * dy0, -s * dx0 + c * dy0, c * dx1 + s * dy1, -s * dx1 + c * dy1,
                                     xb, xf, hw)
        if d < best:
            best = d
            if d == 0.0:
                break
    return best


@jit_kernel
def _grid_clearance_nb(x: float, y: float, c: float, s: float, area: np.ndarray, edge: np.ndarray,
                       occupied: np.ndarray, distance: np.ndarray, origin_x: float, origin_y: float, cg: float,
                       sg: float, res: float) -> float:
    """`Footprint._grid_clearance` in numba: body samples area (k, 2) / edge (l, 2) at pose (x, y, (c, s)), the
    map's cells as in OccupancyMap.is_occupied / distance_at (outside the map: occupied, distance 0)."""
    rows, cols = occupied.shape
    for k in range(area.shape[0]):
        ax = x + c * area[k, 0] - s * area[k, 1]
        ay = y + s * area[k, 0] + c * area[k, 1]
        dx = ax - origin_x
        dy = ay - origin_y
        i = math.floor((cg * dx + sg * dy) / res)
        j = math.floor((-sg * dx + cg * dy) / res)
        if i < 0 or i >= cols or j < 0 or j >= rows or occupied[j, i]:
            return 0.0
    dmin = math.inf
    for k in range(edge.shape[0]):
        ax = x + c * edge[k, 0] - s * edge[k, 1]
        ay = y + s * edge[k, 0] + c * edge[k, 1]
        dx = ax - origin_x
        dy = ay - origin_y
        i = math.floor((cg * dx + sg * dy) / res)
        j = math.floor((-sg * dx + cg * dy) / res)
        d = distance[j, i] if 0 <= i < cols and 0 <= j < rows else 0.0
        dmin = min(dmin, d)
    return max(dmin - 0.5 * res, 0.0)


class _SegmentTable:
    """Per-world constants of the clearance cull (computed once per segment array)."""

    __slots__ = ("segments", "rows", "ax", "ay", "ex", "ey", "inv_ee")

    def __init__(self, segments: np.ndarray) -> None:
        s = np.asarray(segments, dtype=float).reshape(-1, 4)
        self.segments = segments
        self.rows = s.tolist()
        self.ax, self.ay = s[:, 0].copy(), s[:, 1].copy()
        self.ex, self.ey = s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]
        ee = self.ex * self.ex + self.ey * self.ey
        self.inv_ee = 1.0 / np.where(ee > 0.0, ee, 1.0)


class Footprint:
    """Collision and clearance of the car body (one verb: `clearance`; 0 = collision)."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self.box = footprint_box(vehicle)
        self._grid_cache: tuple[float, np.ndarray, np.ndarray] | None = None
        xb, xf, hw = self.box
        self._centre_x = 0.5 * (xb + xf)                   # box centre, body frame (on the x axis)
        self._radius = math.hypot(0.5 * (xf - xb), hw)    # circumradius [m]
        self._static: _SegmentTable | None = None
        self._static_nb: tuple[np.ndarray, np.ndarray] | None = None

    def _segment_clearance(self, pose: np.ndarray, table: _SegmentTable) -> float:
        """Exact min distance [m] of the box to the table's segments (inf if none)."""
        if table.ax.shape[0] == 0:
            return math.inf
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(th), math.sin(th)
        px, py = x + c * self._centre_x, y + s * self._centre_x
        qx = px - table.ax
        qy = py - table.ay
        u = np.clip((qx * table.ex + qy * table.ey) * table.inv_ee, 0.0, 1.0)
        d2 = np.square(qx - u * table.ex) + np.square(qy - u * table.ey)
        # d_i - R <= dist(box, seg_i) <= d_i: only d_i <= min d + R can be the nearest (1e-9 m slack)
        lim = math.sqrt(float(d2.min())) + self._radius + 1e-9
        xb, xf, hw = self.box
        best = math.inf
        for k in np.flatnonzero(d2 <= lim * lim):
            x0, y0, x1, y1 = table.rows[k]
            dx0, dy0, dx1, dy1 = x0 - x, y0 - y, x1 - x, y1 - y
            d = _box_segment_distance(c * dx0 + s * dy0, -s * dx0 + c * dy0, c * dx1 + s * dy1,
                                      -s * dx1 + c * dy1, xb, xf, hw)
            if d < best:
                best = d
                if d == 0.0:
                    break
        return best

    def _samples(self, res: float) -> tuple[np.ndarray, np.ndarray]:
        if self._grid_cache is None or self._grid_cache[0] != res:
            xb, xf, hw = self.box
            step = 0.5 * res
            xs = np.linspace(xb, xf, max(2, math.ceil((xf - xb) / step) + 1))
            ys = np.linspace(-hw, hw, max(2, math.ceil(2 * hw / step) + 1))
            gx, gy = np.meshgrid(xs, ys)
            area = np.column_stack([gx.ravel(), gy.ravel()])
            edge = (np.isclose(area[:, 0], xb) | np.isclose(area[:, 0], xf) | np.isclose(np.abs(area[:, 1]), hw))
            self._grid_cache = (res, np.ascontiguousarray(area), np.ascontiguousarray(area[edge]))
        return self._grid_cache[1], self._grid_cache[2]

    def clearance(self, pose: np.ndarray, scene: Scene, t: float) -> float:
        """Distance [m] from the body to the nearest obstacle at time t [s]; 0 when touching."""
        if not _lidar.USE_NUMBA:
            return self._clearance_numpy(pose, scene, t)
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(th), math.sin(th)
        xb, xf, hw = self.box
        d_seg = math.inf
        if not scene.is_grid:
            segs = scene.static.segments
            if self._static_nb is None or self._static_nb[0] is not segs:
                self._static_nb = (segs, np.array(segs, dtype=float).reshape(-1, 4))  # a writable C copy
            d_seg = _segment_clearance_nb(x, y, c, s, self._centre_x, self._radius, xb, xf, hw, self._static_nb[1])
        if scene.movers and d_seg > 0.0:
            movers = scene.mover_segments(t)
            if movers.shape[0]:
                d_seg = min(d_seg, _segment_clearance_nb(x, y, c, s, self._centre_x, self._radius, xb, xf, hw,
                                                         np.array(movers, dtype=float).reshape(-1, 4)))
        if not scene.is_grid or d_seg == 0.0:
            return d_seg
        grid = scene.static
        area, edge = self._samples(grid.resolution)
        return min(d_seg, _grid_clearance_nb(x, y, c, s, area, edge, grid.occupied, grid.distance, grid.origin[0],
                                             grid.origin[1], grid._cos, grid._sin, float(grid.resolution)))

    def _clearance_numpy(self, pose: np.ndarray, scene: Scene, t: float) -> float:
        """`clearance` in numpy (the path without numba): the centre-distance cull in numpy, the exact test of the
        few candidates in scalar Python."""
        d_seg = math.inf
        if not scene.is_grid:
            segs = scene.static.segments
            if self._static is None or self._static.segments is not segs:
                self._static = _SegmentTable(segs)
            d_seg = self._segment_clearance(pose, self._static)
        if scene.movers and d_seg > 0.0:
            movers = scene.mover_segments(t)
            if movers.shape[0]:
                d_seg = min(d_seg, self._segment_clearance(pose, _SegmentTable(movers)))
        if not scene.is_grid or d_seg == 0.0:
            return d_seg
        return min(d_seg, self._grid_clearance(pose, scene.static))

    def clearance_reference(self, pose: np.ndarray, scene: Scene, t: float) -> float:
        """`clearance` with every segment through the numpy box test (slow reference)."""
        xb, xf, hw = self.box
        segs = scene.segments_at(t)
        d_seg = _box_segment_clearance(_to_body(pose, segs), xb, xf, hw) if segs.shape[0] else math.inf
        if not scene.is_grid or d_seg == 0.0:
            return d_seg
        return min(d_seg, self._grid_clearance(pose, scene.static))

    def _grid_clearance(self, pose: np.ndarray, grid) -> float:
        """Clearance [m] of the body against an occupancy grid (0 = a sample in an occupied cell)."""
        area, edge = self._samples(grid.resolution)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        ax = pose[0] + c * area[:, 0] - s * area[:, 1]
        ay = pose[1] + s * area[:, 0] + c * area[:, 1]
        if grid.is_occupied(ax, ay).any():
            return 0.0
        ex = pose[0] + c * edge[:, 0] - s * edge[:, 1]
        ey = pose[1] + s * edge[:, 0] + c * edge[:, 1]
        return max(float(grid.distance_at(ex, ey).min()) - 0.5 * grid.resolution, 0.0)

    def collides(self, pose: np.ndarray, scene: Scene, t: float) -> bool:
        """True when the body touches an obstacle at time t [s]."""
        return self.clearance(pose, scene, t) <= 0.0
