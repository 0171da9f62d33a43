"""Test scenarios from the seed lab report (sections 3.1 and 3.3), as data.

World frame x/y [m]; start poses are rear-axle poses (x, y, theta [rad]); the
desired distance is LiDAR -> followed wall [m]. Unless stated, the car follows
its RIGHT wall (side = -1) and starts heading +x.

* straight       a 30 m wall, start 1.8 m from it (desired 1.0) heading 0.2 rad away
                 from it: the report's PD tuning set-up (3.1).
* step           the wall sticks out 0.4 m towards the car for 4 m, then returns: the
                 report's step-response test (3.1).
* inside_corner  the followed wall meets a wall ahead (90 deg, concave): the car must
                 turn away from its wall (left) and follow the wall that was ahead.
* outside_corner the followed wall turns away (90 deg, convex, a corridor bending
                 right): the car must turn towards its wall, around the corner.
* irregular      a jittered wall (+-3 cm, 0.5 m pieces) with three 0.9 m doorways into
                 rooms; 2 cm range noise and 3 % NaN dropouts.
* loop_right     a rectangular hallway loop (16 x 10 m, 2.5 m wide) driven
                 counter-clockwise following the outer wall: four inside corners.
* loop_left      the same loop and direction following the inner wall (side +1):
                 four outside corners.
* obstacle       a corridor; a person (0.4 x 0.4 m) steps out in front of the car, stands
                 in its lane for 2 s, then walks off into a doorway: the safety stop
                 must fire, no collision, and the car must go on afterwards.
* stata          a route in the MIT Stata basement map (occupancy grid, rotated origin),
                 in the MIT RSS test form (start, end area, time limit): the long top
                 corridor, its outside corner, 6 m up the north corridor (about 42 m).
* grid_dX_vY     the report's proposed front-turn test (3.3): start with the LiDAR
                 3 m before the wall ahead of an inside corner, at the desired distance
                 X from the followed wall, at speed Y.

The seed calls the grid's corner a "right-hand turn" with the car "the desired
distance away from the right wall", but its front-turn law turns away from the
followed wall, which makes the turn a left one for a right wall. We build the
inside corner for the followed side (right wall, left turn); the mirror image
(left wall, right turn) gives the same results up to reflection.

Corners (and the step's edges) carry a gate: a segment from the corner along the
bisector into the free space; crossing it starts the "post-corner" window of the
metrics. A run is complete when the car crosses the finish gate (or enters the end area,
`finish_area`) after travelling at least min_travel [m] (or, with neither, survives max_time).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.sim.lidar import LIDAR_PRESETS, LidarConfig
from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld

GRID_DISTANCES = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
GRID_SPEEDS = (0.5, 1.0, 1.5, 2.0)
LIDAR_X = VehicleParams().lidar_x  # MIT racecar mount [m]; the grid start puts the LiDAR 3 m from the wall


@dataclass(frozen=True)
class Scenario:
    """One closed-loop test.

    Attributes:
        name, description: identification.
        scene: the world.
        start: rear-axle start pose (x [m], y [m], theta [rad]).
        side: followed side, -1 right / +1 left.
        desired_distance: LiDAR -> wall distance to hold [m].
        velocity: commanded speed [m/s].
        followed_wall: segments of the followed wall (ground truth); None = nearest
            obstacle on the followed side (a dense noise-free fan).
        gates: corner gates (n, 4) [m].
        finish: finish gate (x0, y0, x1, y1) [m] or None.
        finish_area: end area (x, y, radius) [m] or None: the run finishes when the rear axle enters the
            circle (from outside it: a start inside the area must leave it first), as the MIT RSS tests'
            end area; with a finish gate too, whichever comes first.
        min_travel: distance before the finish gate (or the end area) counts [m].
        max_time: time limit [s].
        lidar: sensor configuration.
        expect_stop: the safety stop is expected to fire (obstacle scenario).
        seed: random seed of the sensor noise.
        group: "suite" or "grid" (or a generated world's family, sim.generator).
        start_speed: initial speed [m/s] (>= 0).
        start_steering: initial front-wheel angle [rad].
    """

    name: str
    description: str
    scene: Scene
    start: tuple[float, float, float]
    side: int = -1
    desired_distance: float = 1.0
    velocity: float = 1.5
    followed_wall: SegmentWorld | None = None
    gates: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    finish: tuple[float, float, float, float] | None = None
    min_travel: float = 0.0
    max_time: float = 40.0
    lidar: LidarConfig = LIDAR_PRESETS["mit_sim"]
    expect_stop: bool = False
    seed: int = 0
    group: str = "suite"
    start_speed: float = 0.0
    start_steering: float = 0.0
    finish_area: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.side not in (-1, 1):
            raise ValueError(f"Scenario.side must be -1 or +1, got {self.side!r}")
        for name in ("desired_distance", "velocity", "max_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Scenario.{name} must be > 0, got {v!r}")
        if len(self.start) != 3:
            raise ValueError("Scenario.start must be (x, y, theta)")
        for name in ("start_speed", "start_steering"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"Scenario.{name} must be a finite number, got {v!r}")
        if self.start_speed < 0.0:
            raise ValueError(f"Scenario.start_speed must be >= 0, got {self.start_speed!r}")
        object.__setattr__(self, "gates", np.asarray(self.gates, dtype=float).reshape(-1, 4))
        if self.finish_area is not None:
            area = self.finish_area
            if (not isinstance(area, (tuple, list)) or len(area) != 3
                    or not all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
                               for v in area)):
                raise ValueError(f"Scenario.finish_area must be (x, y, radius) [m] or None, got {area!r}")
            if area[2] <= 0.0:
                raise ValueError(f"Scenario.finish_area radius must be > 0 [m], got {area[2]!r}")
            object.__setattr__(self, "finish_area", tuple(float(v) for v in area))


def _gate(corner: tuple[float, float], direction: tuple[float, float], length: float) -> list[float]:
    n = math.hypot(*direction)
    return [corner[0], corner[1], corner[0] + direction[0] / n * length, corner[1] + direction[1] / n * length]


def _line(*pts: tuple[float, float]) -> list[tuple[float, float]]:
    return list(pts)


# -- builders --------------------------------------------------------------------
def straight(velocity: float = 1.5, desired_distance: float = 1.0, **kw) -> Scenario:
    wall = SegmentWorld.from_polylines([_line((-3, 0), (30, 0))])
    other = SegmentWorld.from_polylines([_line((-3, 4.0), (30, 4.0))])
    return Scenario("straight", "straight wall; start 1.8 m off (desired 1.0) heading 0.2 rad away",
                    Scene(wall + other), (0.0, 1.8, 0.2), -1, desired_distance, velocity, wall,
                    finish=(25.0, 0.0, 25.0, 4.0), max_time=40.0, **kw)


def step(velocity: float = 1.5, desired_distance: float = 1.0, **kw) -> Scenario:
    wall = SegmentWorld.from_polylines([_line((-3, 0), (8, 0), (8, 0.4), (12, 0.4), (12, 0), (30, 0))])
    other = SegmentWorld.from_polylines([_line((-3, 4.0), (30, 4.0))])
    gates = [[8.0, 0.4, 8.0, 4.0], [12.0, 0.4, 12.0, 4.0]]
    return Scenario("step", "wall steps 0.4 m towards the car for 4 m, then back",
                    Scene(wall + other), (0.0, desired_distance, 0.0), -1, desired_distance, velocity, wall,
                    gates=np.array(gates), finish=(25.0, 0.0, 25.0, 4.0), max_time=40.0, **kw)


def _inside_corner_world(desired_distance: float, x_corner: float = 0.0):
    width = max(3.0, 2.0 * desired_distance + 1.0)
    wall = SegmentWorld.from_polylines([_line((x_corner - 12, 0), (x_corner, 0), (x_corner, 14))])
    other = SegmentWorld.from_polylines([_line((x_corner - 12, width), (x_corner - width, width),
                                               (x_corner - width, 14))])
    gate = _gate((x_corner, 0.0), (-1.0, 1.0), width * math.sqrt(2.0))
    return wall, other, width, gate


def inside_corner(velocity: float = 1.5, desired_distance: float = 1.0, **kw) -> Scenario:
    wall, other, width, gate = _inside_corner_world(desired_distance)
    return Scenario("inside_corner", "90 deg inside corner: wall ahead, turn away from the followed wall",
                    Scene(wall + other), (-8.0 - LIDAR_X, desired_distance, 0.0), -1, desired_distance, velocity,
                    wall, gates=np.array([gate]), finish=(-width, 8.0, 0.0, 8.0), max_time=40.0, **kw)


def outside_corner(velocity: float = 1.5, desired_distance: float = 1.0, **kw) -> Scenario:
    width = 3.0
    wall = SegmentWorld.from_polylines([_line((-12, 0), (0, 0), (0, -14))])
    other = SegmentWorld.from_polylines([_line((-12, width), (width, width), (width, -14))])
    gate = _gate((0.0, 0.0), (1.0, 1.0), width * math.sqrt(2.0))
    return Scenario("outside_corner", "90 deg outside corner: the followed wall turns away (corridor bends right)",
                    Scene(wall + other), (-8.0 - LIDAR_X, desired_distance, 0.0), -1, desired_distance, velocity,
                    wall, gates=np.array([gate]), finish=(0.0, -8.0, width, -8.0), max_time=40.0, **kw)


def irregular(velocity: float = 1.5, desired_distance: float = 1.0, seed: int = 0, **kw) -> Scenario:
    rng = np.random.default_rng(1234)  # the geometry is fixed; `seed` drives the sensor noise
    doors = (6.0, 13.0, 21.0)
    door_w = 0.9
    jambs = [x for d in doors for x in (d, d + door_w)]
    xs = np.unique(np.concatenate([np.arange(-3.0, 30.0 + 1e-9, 0.5), jambs]))
    ys = rng.normal(0.0, 0.03, xs.shape[0])
    segs = np.column_stack([xs[:-1], ys[:-1], xs[1:], ys[1:]])
    mid = 0.5 * (segs[:, 0] + segs[:, 2])
    in_door = np.zeros(mid.shape[0], dtype=bool)
    for d in doors:
        in_door |= (mid > d) & (mid < d + door_w)
    wall = SegmentWorld(segs[~in_door])
    rooms = [_line((d - 1.0, 0.0), (d - 1.0, -3.0), (d + door_w + 2.0, -3.0), (d + door_w + 2.0, 0.0)) for d in doors]
    other = SegmentWorld.from_polylines([_line((-3, 3.5), (30, 3.5))] + rooms)
    lidar = replace(LIDAR_PRESETS["mit_sim"], noise_std=0.02, dropout_prob=0.03, dropout_value="nan")
    gates = [[d + 0.5 * door_w, 0.0, d + 0.5 * door_w, 3.5] for d in doors]
    return Scenario("irregular", "jittered wall with three 0.9 m doorways, 2 cm noise, 3 % NaN dropouts",
                    Scene(wall + other), (0.0, desired_distance, 0.0), -1, desired_distance, velocity, wall,
                    gates=np.array(gates), finish=(27.0, 0.0, 27.0, 3.5), max_time=40.0, lidar=lidar, seed=seed, **kw)


def _loop(side: int, velocity: float, desired_distance: float, **kw) -> Scenario:
    w, h, c = 16.0, 10.0, 2.5
    outer = SegmentWorld.from_polylines([[(0, 0), (w, 0), (w, h), (0, h)]], closed=True)
    inner = SegmentWorld.from_polylines([[(c, c), (w - c, c), (w - c, h - c), (c, h - c)]], closed=True)
    gates = np.array([[w, 0, w - c, c], [w, h, w - c, h - c], [0, h, c, h - c], [0, 0, c, c]], dtype=float)
    y0 = desired_distance if side == -1 else c - desired_distance
    perimeter = 2.0 * ((w - c) + (h - c))
    name = "loop_right" if side == -1 else "loop_left"
    desc = ("hallway loop counter-clockwise following the outer wall (4 inside corners)" if side == -1 else
            "hallway loop counter-clockwise following the inner wall (4 outside corners)")
    return Scenario(name, desc, Scene(outer + inner), (4.0, y0, 0.0), side, desired_distance, velocity,
                    outer if side == -1 else inner, gates=gates, finish=(5.0, 0.0, 5.0, c),
                    min_travel=0.7 * perimeter, max_time=75.0, **kw)


def loop_right(velocity: float = 1.5, desired_distance: float = 1.0, **kw) -> Scenario:
    return _loop(-1, velocity, desired_distance, **kw)


def loop_left(velocity: float = 1.5, desired_distance: float = 1.0, **kw) -> Scenario:
    return _loop(1, velocity, desired_distance, **kw)


def obstacle(velocity: float = 1.5, desired_distance: float = 1.0, **kw) -> Scenario:
    wall = SegmentWorld.from_polylines([_line((-3, 0), (12.0, 0)), _line((13.0, 0), (30, 0))])
    room = SegmentWorld.from_polylines([_line((12.0, 0), (12.0, -2.0), (13.0, -2.0), (13.0, 0))])
    other = SegmentWorld.from_polylines([_line((-3, 3.0), (30, 3.0))])
    # steps out from the left wall, stands in the car's lane for 2 s, then leaves into the doorway
    person = MovingBox(path=((6.0, 12.5, 2.7), (7.0, 12.5, 1.0), (9.0, 12.5, 1.0), (10.3, 12.5, -0.6)),
                       size=(0.4, 0.4))
    return Scenario("obstacle", "a person walks across 1-2 m ahead into a doorway: the car stops (safety stop or "
                    "a planned stop), no collision",
                    Scene(wall + room + other, (person,)), (0.0, desired_distance, 0.0), -1, desired_distance,
                    velocity, wall, finish=(25.0, 0.0, 25.0, 3.0), max_time=40.0, expect_stop=True, **kw)


def stata(velocity: float = 1.5, desired_distance: float = 1.0, duration: float = 60.0, **kw) -> Scenario:
    """A route in the MIT Stata basement map, in the form of the MIT RSS wall-follower tests
    (mit-rss/wall_follower_sim: start pose, end area, time limit; a test is scored only if the car
    gets there). Right wall, from the east end of the long top corridor (image east = map -x, the
    map's origin yaw is 3.14): 36 m west past an alcove and two doorways, around the outside corner
    at the corridor's end into the north corridor, finish 6 m up it (about 42 m). Beyond the finish
    the corridor opens into a junction with a free-standing box where "the right wall" is no longer
    a corridor wall (see the README)."""
    from mpc_wall.sim.occupancy import builtin_map

    grid = builtin_map("stata_basement")
    rows, _ = grid.shape
    # image pixel (column 150, row 320): the long top corridor; heading = image east
    x0, y0 = grid.cell_center(150, rows - 1 - 320)
    theta = grid.origin[2]
    return Scenario("stata", "MIT Stata basement route (occupancy map, origin yaw 3.14): long corridor, "
                    "outside corner, north corridor", Scene(grid), (float(x0), float(y0), theta), -1,
                    desired_distance, velocity, None, finish=(-20.9, 6.0, -17.3, 6.0), min_travel=30.0,
                    max_time=duration, **kw)


def grid_cell(desired_distance: float, velocity: float, **kw) -> Scenario:
    wall, other, width, gate = _inside_corner_world(desired_distance)
    name = grid_name(desired_distance, velocity)
    return Scenario(name, f"front-turn grid: d = {desired_distance} m, v = {velocity} m/s, LiDAR 3 m before the wall",
                    Scene(wall + other), (-3.0 - LIDAR_X, desired_distance, 0.0), -1, desired_distance, velocity,
                    wall, gates=np.array([gate]), finish=(-width, 5.0, 0.0, 5.0), max_time=6.0 + 14.0 / velocity,
                    group="grid", **kw)


SUITE: dict[str, Callable[..., Scenario]] = {
    "straight": straight,
    "step": step,
    "inside_corner": inside_corner,
    "outside_corner": outside_corner,
    "irregular": irregular,
    "loop_right": loop_right,
    "loop_left": loop_left,
    "obstacle": obstacle,
    "stata": stata,
}
QUICK_SUITE = ("straight", "step", "inside_corner", "outside_corner", "irregular", "obstacle", "loop_right")


def grid_name(desired_distance: float, velocity: float) -> str:
    """Name of the grid cell at desired distance [m] and speed [m/s]: grid_d<d:.2f>_v<v:.1f>."""
    return f"grid_d{desired_distance:.2f}_v{velocity:.1f}"


def grid_names(distances=GRID_DISTANCES, speeds=GRID_SPEEDS) -> list[str]:
    return [grid_name(d, v) for d in distances for v in speeds]


def scenario_names() -> list[str]:
    return list(SUITE) + grid_names()


def make_scenario(name: str, **overrides) -> Scenario:
    """Build a scenario by name (suite names or grid_dX.XX_vY.Y)."""
    if name in SUITE:
        return SUITE[name](**overrides)
    if name.startswith("grid_d") and "_v" in name:
        try:
            d_str, v_str = name[len("grid_d"):].split("_v")
            return grid_cell(float(d_str), float(v_str), **overrides)
        except ValueError:
            pass
    raise ValueError(f"unknown scenario {name!r}; choose one of {list(SUITE)} or grid_d<d>_v<v>")
