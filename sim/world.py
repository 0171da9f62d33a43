"""Vector worlds: walls as line segments, plus moving boxes (people walking).

Geometry (world frame, x/y [m]):

* A segment i joins a_i = (x0, y0) and b_i = (x1, y1); e_i = b_i - a_i.
* Distance of a point p to segment i: u* = clip(((p - a_i) . e_i) / |e_i|^2, 0, 1),
  d_i(p) = |p - a_i - u* e_i|; the distance to the world is min_i d_i(p).
* A `MovingBox` is an axis-aligned rectangle (length along x, width along y [m])
  whose centre moves piecewise-linearly through timed waypoints (t_k, x_k, y_k);
  outside [t_0, t_last) it is absent. Its outline is four segments.

A `Scene` is the static world (a `SegmentWorld` or an `sim.occupancy.OccupancyMap`)
plus the moving boxes; the LiDAR and the collision check query it at a time t [s].
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpc_wall.models.validation import require_number

STATIC_BOX_LIFETIME = 1e9  # [s] of simulated time a MovingBox.static stands


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


def _rows(what: str, value: object, width: int, columns: str) -> np.ndarray:
    """`value` as a float array of shape (n, width) (rows `columns`); an empty input is (0, width). Raises
    ValueError naming `what` for anything else (a reshape would silently regroup, e.g. (2, 6) into (3, 4))."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be numbers of shape (n, {width}) (rows {columns}), got {value!r}") from None
    if a.size == 0:
        return np.zeros((0, width))
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{what} must have shape (n, {width}) (rows {columns}), got shape {a.shape}")
    return a


@dataclass(frozen=True)
class SegmentWorld:
    """Static walls as segments.

    Attributes:
        segments: shape (n, 4), rows (x0, y0, x1, y1) [m]; zero-length rows are dropped.
    """

    segments: np.ndarray

    def __post_init__(self) -> None:
        seg = _rows("SegmentWorld.segments", self.segments, 4, "x0, y0, x1, y1")
        if not np.all(np.isfinite(seg)):
            raise ValueError("SegmentWorld.segments must be finite")
        keep = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > 1e-12
        object.__setattr__(self, "segments", _readonly(seg[keep]))

    @classmethod
    def from_polylines(cls, polylines: Iterable[Sequence[Sequence[float]]], closed: bool = False) -> SegmentWorld:
        """Segments joining consecutive vertices of each polyline [(x, y), ...] [m]."""
        rows = []
        for line in polylines:
            p = _rows("SegmentWorld.from_polylines: a polyline", line, 2, "x, y")
            if closed and p.shape[0] > 2:
                p = np.vstack([p, p[:1]])
            if p.shape[0] >= 2:
                rows.append(np.hstack([p[:-1], p[1:]]))
        return cls(np.vstack(rows) if rows else np.zeros((0, 4)))

    def __add__(self, other: SegmentWorld) -> SegmentWorld:
        return SegmentWorld(np.vstack([self.segments, other.segments]))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance [m] of each point (shape (k, 2)) to the nearest segment (inf if none)."""
        return point_segment_distance(points, self.segments).min(axis=1, initial=math.inf)


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distances [m], shape (k, n), of k points (shape (k, 2)) to n segments (shape (n, 4), rows x0, y0, x1, y1)."""
    p = np.asarray(points, dtype=float)
    s = np.asarray(segments, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"point_segment_distance: points must have shape (k, 2), got shape {p.shape}")
    if s.ndim != 2 or s.shape[1] != 4:
        raise ValueError(f"point_segment_distance: segments must have shape (n, 4) (rows x0, y0, x1, y1), "
                         f"got shape {s.shape}")
    ax, ay = s[:, 0], s[:, 1]
    ex, ey = s[:, 2] - ax, s[:, 3] - ay
    qx = p[:, :1] - ax
    qy = p[:, 1:2] - ay
    ee = ex * ex + ey * ey
    u = np.clip((qx * ex + qy * ey) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
    return np.hypot(qx - u * ex, qy - u * ey)


@dataclass(frozen=True)
class MovingBox:
    """An axis-aligned box moving along timed waypoints (a person walking).

    The centre moves piecewise-linearly through path = ((t0, x0, y0), (t1, x1, y1), ...)
    [s, m, m] (t strictly increasing); the box exists while t0 <= t < t_last.

    Attributes:
        path: timed waypoints of the centre, at least two.
        size: (length along x, width along y) [m], both > 0.
    """

    path: tuple[tuple[float, float, float], ...]
    size: tuple[float, float] = (0.4, 0.4)

    def __post_init__(self) -> None:
        p = _rows("MovingBox.path", self.path, 3, "t, x, y")
        if p.shape[0] < 2 or not np.all(np.isfinite(p)) or not np.all(np.diff(p[:, 0]) > 0):
            raise ValueError("MovingBox.path needs >= 2 finite waypoints with increasing times")
        try:
            n_size = len(self.size)
        except TypeError:
            n_size = -1
        if n_size != 2:
            raise ValueError(f"MovingBox.size must be two numbers > 0, got {self.size!r}")
        for k, v in enumerate(self.size):
            require_number("MovingBox", f"size[{k}]", v, minimum=0.0, strict=True)
        object.__setattr__(self, "path", tuple(tuple(float(v) for v in row) for row in p))
        object.__setattr__(self, "_p", p)

    @classmethod
    def static(cls, x: float, y: float, size: tuple[float, float] = (0.4, 0.4)) -> MovingBox:
        """A box that stands at (x, y) [m] from t = 0 for the whole session (STATIC_BOX_LIFETIME of simulated
        time): a static obstacle that works on vector and occupancy-map worlds alike."""
        return cls(path=((0.0, x, y), (STATIC_BOX_LIFETIME, x, y)), size=size)

    @property
    def t_appear(self) -> float:
        return self.path[0][0]

    @property
    def t_vanish(self) -> float:
        return self.path[-1][0]

    def active(self, t: float) -> bool:
        return self.t_appear <= t < self.t_vanish

    def center_at(self, t: float) -> tuple[float, float]:
        p = self._p  # type: ignore[attr-defined]
        return float(np.interp(t, p[:, 0], p[:, 1])), float(np.interp(t, p[:, 0], p[:, 2]))

    def segments_at(self, t: float) -> np.ndarray:
        """Outline at time t [s], shape (4, 4) (or (0, 4) when absent)."""
        if not self.active(t):
            return np.zeros((0, 4))
        cx, cy = self.center_at(t)
        hx, hy = 0.5 * self.size[0], 0.5 * self.size[1]
        c = np.array([[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy]])
        return np.hstack([c, np.roll(c, -1, axis=0)])


@dataclass(frozen=True)
class Scene:
    """Static world plus moving boxes.

    Attributes:
        static: a SegmentWorld or an OccupancyMap.
        movers: moving boxes (people).
    """

    static: Any
    movers: tuple[MovingBox, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        from mpc_wall.sim.occupancy import OccupancyMap

        if not isinstance(self.static, (SegmentWorld, OccupancyMap)):
            raise ValueError("Scene.static must be a SegmentWorld or an OccupancyMap")
        object.__setattr__(self, "movers", tuple(self.movers))
        if not all(isinstance(m, MovingBox) for m in self.movers):
            raise ValueError("Scene.movers must be MovingBox instances")

    @property
    def is_grid(self) -> bool:
        return not isinstance(self.static, SegmentWorld)

    def mover_segments(self, t: float) -> np.ndarray:
        """Outlines of the movers present at t [s], shape (k, 4)."""
        parts = [m.segments_at(t) for m in self.movers if m.active(t)]
        return np.vstack(parts) if parts else np.zeros((0, 4))

    def segments_at(self, t: float) -> np.ndarray:
        """All segments at t [s] (vector worlds: static + movers; grid worlds: movers only)."""
        movers = self.mover_segments(t)
        if self.is_grid:
            return movers
        if movers.shape[0] == 0:
            return self.static.segments
        return np.vstack([self.static.segments, movers])
