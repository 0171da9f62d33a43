"""Procedural worlds (sim.generator) and the route oracle (sim.oracle).

The drivability proof: for every family the oracle (pure pursuit + the SafetyMonitor, closed loop through
the simulator) finishes every tested route at 1 m/s without touching anything, on the vector world and on
its rasterised map.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mpc_wall.models import f1tenth, mit_racecar
from mpc_wall.sim.collision import Footprint
from mpc_wall.sim.generator import (
    FAMILIES,
    PARAM_RANGES,
    PATH_STEP,
    ROUTE_LENGTH,
    START_DISTANCE,
    START_HEADING,
    START_ZONE,
    GenWorld,
    generate_world,
    make_run,
    max_desired_distance,
    rasterise,
    sample_start,
    time_limit,
)
from mpc_wall.sim.occupancy import OccupancyMap
from mpc_wall.sim.oracle import OracleResult, PurePursuit, run_oracle
from mpc_wall.sim.scenarios import Scenario
from mpc_wall.sim.world import Scene, SegmentWorld, point_segment_distance

VEHICLE = mit_racecar()
VECTOR_FAMILIES = tuple(f for f in FAMILIES if f != "stata")
ORACLE_SEEDS = range(10)


def _loose_ends(segments: np.ndarray) -> np.ndarray:
    """End points (k, 2) [m] that no other segment of the wall continues from."""
    ends = np.round(np.vstack([segments[:, :2], segments[:, 2:]]), 6)
    _, inverse, counts = np.unique(ends, axis=0, return_inverse=True, return_counts=True)
    return ends[counts[inverse.ravel()] == 1]


def _gaps(segments: np.ndarray) -> list[float]:
    """For each loose end of a wall: the distance [m] to the nearest other loose end (a wall's opening)."""
    loose = _loose_ends(segments)
    d = np.hypot(loose[:, None, 0] - loose[None, :, 0], loose[:, None, 1] - loose[None, :, 1])
    np.fill_diagonal(d, np.inf)
    return sorted(d.min(axis=1).tolist()) if len(loose) > 1 else []


# -- generation -----------------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
def test_generation_is_deterministic(family):
    a, b = generate_world(family, 7), generate_world(family, 7)
    assert a.name == f"{family}-0007" and a.family == family and a.seed == 7
    np.testing.assert_array_equal(a.static.segments, b.static.segments)
    np.testing.assert_array_equal(a.path, b.path)
    assert a.finish == b.finish and a.side == b.side and a.params == b.params
    assert a.route_length == b.route_length and a.min_width == b.min_width
    assert [m.path for m in a.movers] == [m.path for m in b.movers]
    c = generate_world(family, 8)
    assert not np.array_equal(a.path, c.path) or a.params != c.params


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_generates_routes_of_the_documented_shape(family):
    for seed in range(12):
        w = generate_world(family, seed)
        assert ROUTE_LENGTH[0] <= w.route_length <= ROUTE_LENGTH[1]
        steps = np.hypot(*np.diff(w.path, axis=0).T)
        assert steps.max() <= PATH_STEP + 1e-6 and abs(steps.sum() - w.route_length) < 1e-6
        assert w.min_width > VEHICLE.width + 2 * 0.2
        assert max_desired_distance(w, VEHICLE) == pytest.approx(w.min_width - 0.5 * VEHICLE.width - 0.2)
        gate = np.array(w.finish)
        # the gate crosses the lane at the path's end and spans it (wall to wall, >= the narrowest width)
        assert point_segment_distance(w.path[-1:], gate[None, :])[0] < 1e-6
        assert np.hypot(gate[2] - gate[0], gate[3] - gate[1]) >= w.min_width - 1e-6
        if family == "stata":
            assert isinstance(w.grid, OccupancyMap) and w.followed_wall is None and w.static.segments.shape == (0, 4)
        else:
            assert w.grid is None and w.followed_wall.segments.shape[0] > 0
        assert (len(w.movers) > 0) == (family == "people")


@pytest.mark.parametrize("family", FAMILIES)
def test_parameters_are_within_the_documented_ranges(family):
    seen: set[str] = set()
    for seed in range(25):
        params = generate_world(family, seed).params
        assert params["side"] in (-1, 1)
        for key, (lo, hi) in PARAM_RANGES[family].items():
            if key not in params:
                continue
            seen.add(key)
            values = params[key] if isinstance(params[key], list) else [params[key]]
            for v in values:
                assert lo - 1e-3 <= v <= hi + 1e-3, (family, seed, key, v)
    # wide enough to surprise: most documented parameters actually occur in 25 worlds
    assert len(seen) >= 0.7 * len(PARAM_RANGES[family])


def test_families_cover_their_features():
    corridor = [generate_world("corridor", s).params for s in range(30)]
    assert any(p["topology"] == "loop" for p in corridor) and any(p["topology"] == "open" for p in corridor)
    assert any(p.get("t_junctions", 0) for p in corridor)
    assert any(p.get("branch_length") for p in corridor)
    assert any(p["corners_inside"] for p in corridor) and any(p["corners_outside"] for p in corridor)
    corners = [c for p in corridor for c in p.get("corner_deg", [])]
    assert min(corners) < 50.0 and max(corners) > 120.0
    texture = [generate_world("texture", s).params for s in range(20)]
    kinds = set().union(*(p.get("features", {}) for p in texture))
    assert kinds == {"doorway", "alcove", "pillar", "free_pillar", "glass", "clutter"}
    track = [generate_world("track", s).params for s in range(20)]
    assert {p["followed"] for p in track} == {"inner", "outer"} and {p["direction"] for p in track} == {"ccw", "cw"}
    assert min(p["width"][0] for p in track) < 2.0
    stata = {generate_world("stata", s).params["route"] for s in range(30)}
    assert len(stata) >= 4


def test_tracks_admit_the_minimum_turning_radius():
    r_turn = VEHICLE.min_turning_radius
    styles = set()
    for seed in range(12):
        p = generate_world("track", seed).params
        styles.add(p["style"])
        # the inner edge of the lane keeps the minimum turning radius plus the 0.3 m margin (5 cm: sampling)
        assert p["min_inner_radius"] >= r_turn + 0.3 - 0.05, (seed, p)
    assert styles == {"polar", "polygon"}


@pytest.mark.parametrize("family", FAMILIES)
def test_params_are_json(family):
    for seed in range(3):
        params = generate_world(family, seed).params
        assert json.loads(json.dumps(params)) == params


@pytest.mark.parametrize("family", ("corridor", "people", "texture"))
def test_openings_wider_than_a_doorway_are_never_in_the_followed_wall(family):
    for seed in range(15):
        w = generate_world(family, seed)
        loose = _loose_ends(w.followed_wall.segments)
        if family == "texture":  # doorways only (glass panes stay in the ground truth); the 2 corridor ends
            gaps = _gaps(w.followed_wall.segments)
            assert sum(g > 1.5 + 1e-6 for g in gaps) <= 2, (seed, gaps)
        else:  # one unbroken wall: open at its two ends, or a closed loop
            assert len(loose) in (0, 2), (seed, loose)


def test_glass_is_ground_truth_only():
    for seed in range(20):
        w = generate_world("texture", seed)
        if w.params.get("features", {}).get("glass"):
            break
    else:
        pytest.fail("no glass in 20 texture worlds")
    static = {tuple(np.round(s, 9)) for s in w.static.segments}
    panes = [s for s in w.followed_wall.segments if tuple(np.round(s, 9)) not in static]
    lengths = [float(np.hypot(s[2] - s[0], s[3] - s[1])) for s in panes]
    assert any(2.0 - 1e-6 <= v <= 5.0 + 1e-6 for v in lengths)


def test_genworld_validation():
    w = generate_world("corridor", 0)
    fields = dict(w.__dict__)
    for change, match in (({"family": "maze"}, "family"), ({"side": 0}, "side"), ({"path": np.zeros((1, 2))}, "path"),
                          ({"route_length": -1.0}, "route_length"), ({"followed_wall": None}, "followed_wall"),
                          ({"grid": rasterise(w.static)}, "grid"), ({"finish": (0.0, 1.0)}, "finish"),
                          ({"seed": 1.5}, "seed")):
        with pytest.raises(ValueError, match=match):
            GenWorld(**{**fields, **change})
    with pytest.raises(ValueError, match="unknown family"):
        generate_world("maze", 0)
    with pytest.raises(ValueError, match="seed"):
        generate_world("corridor", -1)


# -- occupancy maps ---------------------------------------------------------------------
@pytest.mark.parametrize("family", ("corridor", "texture", "track"))
def test_rasterise_matches_the_segments(family):
    w = generate_world(family, 2)
    grid = rasterise(w.static, resolution=0.05, margin=1.0)
    assert grid.resolution == 0.05 and grid.origin[2] == 0.0
    seg = w.static.segments
    rng = np.random.default_rng(0)
    u = rng.uniform(0.0, 1.0, (seg.shape[0], 5))
    on = np.column_stack([(seg[:, :1] + u * (seg[:, 2:3] - seg[:, :1])).ravel(),
                          (seg[:, 1:2] + u * (seg[:, 3:4] - seg[:, 1:2])).ravel()])
    assert grid.is_occupied(on[:, 0], on[:, 1]).all()
    # points around the path at least 0.3 m from every wall are free
    offsets = rng.uniform(-2.0, 2.0, (w.path.shape[0], 2))
    pts = w.path + offsets
    inside = ((pts[:, 0] > seg[:, [0, 2]].min()) & (pts[:, 0] < seg[:, [0, 2]].max())
              & (pts[:, 1] > seg[:, [1, 3]].min()) & (pts[:, 1] < seg[:, [1, 3]].max()))  # beyond the margin: occupied
    far = inside & (point_segment_distance(pts, seg).min(axis=1) >= 0.3)
    assert far.sum() > 50 and not grid.is_occupied(pts[far, 0], pts[far, 1]).any()
    # the map is cached and rejects bad input
    assert rasterise(w.static) is grid
    with pytest.raises(ValueError, match="resolution"):
        rasterise(w.static, resolution=0.0)
    with pytest.raises(ValueError, match="no segments"):
        rasterise(SegmentWorld(np.zeros((0, 4))))


def test_rasterised_walls_do_not_leak():
    # a diagonal wall: the grid LiDAR (ray marching) sees it where the vector LiDAR does
    from mpc_wall.sim.lidar import Lidar, LidarConfig

    wall = SegmentWorld(np.array([[0.0, 0.0, 10.0, 7.0], [0.0, 0.0, 10.0, -3.0]]))
    grid = rasterise(wall, resolution=0.05)
    lidar = Lidar(LidarConfig(n_beams=361, fov=2 * math.pi - 0.01))
    pose = np.array([5.0, 1.5, 0.3])
    vec = lidar.true_ranges(pose, Scene(wall), 0.0)
    ras = lidar.true_ranges(pose, Scene(grid), 0.0)
    hit = np.isfinite(vec)
    assert hit.sum() > 100 and np.all(ras[hit] <= vec[hit] + 0.02)  # never behind the wall
    ox, oy = lidar.origin(pose)
    phi = pose[2] + lidar.angles[hit]
    ends = np.column_stack([ox + ras[hit] * np.cos(phi), oy + ras[hit] * np.sin(phi)])
    assert point_segment_distance(ends, wall.segments).min(axis=1).max() < 1.5 * 0.05  # at the thickened wall


# -- runs ----------------------------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
def test_random_starts_are_collision_free_and_within_the_ranges(family):
    speeds, distances, headings = set(), [], []
    for seed in range(3):
        w = generate_world(family, seed)
        phys = w.grid if w.grid is not None else w.static + w.followed_wall
        scene = Scene(phys, w.movers)
        fp = Footprint(VEHICLE)
        s_path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(w.path, axis=0).T))])
        tangent = np.gradient(w.path, axis=0)
        for k in range(12):
            rng = np.random.default_rng(k)
            (x, y, th), v0, delta = sample_start(w, rng, 1.0, 2.0, VEHICLE)
            assert fp.clearance(np.array([x, y, th]), scene, 0.0) > 0.05
            assert v0 in (0.0, 2.0) and abs(delta) <= VEHICLE.max_steering_angle
            speeds.add(v0)
            lx, ly = x + VEHICLE.lidar_x * math.cos(th), y + VEHICLE.lidar_x * math.sin(th)
            i = int(np.argmin(np.hypot(w.path[:, 0] - lx, w.path[:, 1] - ly)))
            assert s_path[i] <= START_ZONE + 1.0
            rel = math.remainder(th - math.atan2(tangent[i, 1], tangent[i, 0]), 2 * math.pi)
            headings.append(rel)
            assert abs(rel) <= START_HEADING + 0.05
            if w.followed_wall is not None:
                d = float(point_segment_distance(np.array([[lx, ly]]), w.followed_wall.segments).min())
                distances.append(d)
                assert START_DISTANCE[0] - 0.05 <= d <= START_DISTANCE[1] + 0.05
    assert speeds == {0.0, 2.0}
    assert max(headings) > 0.5 and min(headings) < -0.5
    if distances:
        assert min(distances) < 0.8 and max(distances) > 1.2


@pytest.mark.parametrize("family", FAMILIES)
def test_make_run_builds_a_valid_scenario(family):
    w = generate_world(family, 1)
    sc = make_run(w, desired_distance=0.8, velocity=2.0, vehicle=VEHICLE, start_seed=3)
    assert isinstance(sc, Scenario) and sc.group == family and sc.name.startswith(f"{w.name}/")
    assert sc.side == w.side and sc.desired_distance == 0.8 and sc.velocity == 2.0
    assert sc.finish == w.finish and sc.followed_wall is w.followed_wall
    assert 0.5 * w.route_length < sc.min_travel < w.route_length
    assert sc.max_time > w.route_length / 2.0 + 5.0
    assert sc.max_time <= time_limit(w, 2.0) + 1e-9
    assert sc.start_speed in (0.0, 2.0) and sc.seed == 3
    again = make_run(w, desired_distance=0.8, velocity=2.0, vehicle=VEHICLE, start_seed=3)
    assert again.start == sc.start and again.start_steering == sc.start_steering
    if family == "stata":
        assert sc.scene.static is w.grid
    else:
        assert sc.scene.static is w.static
        mapped = make_run(w, desired_distance=0.8, velocity=2.0, vehicle=VEHICLE, start_seed=3, use_map=True)
        assert isinstance(mapped.scene.static, OccupancyMap) and mapped.scene.is_grid
        assert mapped.name.endswith("-map") and mapped.start == sc.start
    fixed = make_run(w, desired_distance=0.8, velocity=2.0, vehicle=VEHICLE, start_seed=3, random_start=False)
    assert fixed.start_speed == 0.0 and fixed.start_steering == 0.0
    with pytest.raises(ValueError, match="velocity"):
        make_run(w, desired_distance=0.8, velocity=0.0, vehicle=VEHICLE, start_seed=0)
    with pytest.raises(ValueError, match="start_seed"):
        make_run(w, desired_distance=0.8, velocity=1.0, vehicle=VEHICLE, start_seed=-2)


def test_the_start_on_the_path_holds_the_desired_distance():
    w = generate_world("corridor", 4)
    for d in (0.4, 1.0):
        sc = make_run(w, desired_distance=d, velocity=1.0, vehicle=VEHICLE, start_seed=0, random_start=False)
        x, y, th = sc.start
        lidar = np.array([[x + VEHICLE.lidar_x * math.cos(th), y + VEHICLE.lidar_x * math.sin(th)]])
        assert point_segment_distance(lidar, w.followed_wall.segments).min() == pytest.approx(d, abs=1e-6)


def test_people_are_retimed_for_each_run():
    w = generate_world("people", 3)
    fp = Footprint(VEHICLE)
    for v in (0.5, 1.0, 3.0):
        sc = make_run(w, desired_distance=0.7, velocity=v, vehicle=VEHICLE, start_seed=1)
        assert len(sc.scene.movers) == len(w.params["people"])
        assert fp.clearance(np.array(sc.start), sc.scene, 0.0) > 0.05
        for person, spec in zip(sc.scene.movers, w.params["people"], strict=True):
            standing = [p for p in person.path if abs(p[0] - person.path[-1][0]) > 0.0][-3]
            # stands in the run's lane: 0.7 m from the followed wall (clipped to its own size)
            d = point_segment_distance(np.array([standing[1:]]), w.followed_wall.segments).min()
            assert d == pytest.approx(max(0.7, 0.5 * spec["size"] + 0.1), abs=0.05)
    fast = make_run(w, desired_distance=0.7, velocity=3.0, vehicle=VEHICLE, start_seed=1).scene.movers[0]
    slow = make_run(w, desired_distance=0.7, velocity=0.5, vehicle=VEHICLE, start_seed=1).scene.movers[0]
    assert slow.t_vanish > fast.t_vanish


def test_pure_pursuit_validation():
    with pytest.raises(ValueError, match="speed"):
        PurePursuit(np.array([[0.0, 0.0], [1.0, 0.0]]), VEHICLE, 0.0)


# -- the drivability proof -----------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("seed", ORACLE_SEEDS)
def test_oracle_drives_every_route(family, seed):
    w = generate_world(family, seed)
    r = run_oracle(w, speed=1.0)
    assert isinstance(r, OracleResult)
    assert r.finished and not r.collided, (w.name, r)
    assert r.min_clearance > 0.05 and r.time < time_limit(w, 1.0)


@pytest.mark.parametrize("family", VECTOR_FAMILIES)
@pytest.mark.parametrize("seed", (0, 1))
def test_oracle_drives_the_rasterised_maps(family, seed):
    r = run_oracle(generate_world(family, seed), speed=1.0, use_map=True)
    assert r.finished and not r.collided and r.min_clearance > 0.0, r


def test_oracle_waits_for_people():
    stopped = [run_oracle(generate_world("people", s)).stopped_time for s in range(3, 8)]
    assert sum(t > 0.0 for t in stopped) >= 3


@pytest.mark.parametrize("family", ("corridor", "track"))
def test_oracle_drives_worlds_made_for_the_f1tenth(family):
    veh = f1tenth()
    for seed in (0, 1):
        r = run_oracle(generate_world(family, seed, vehicle=veh), speed=1.0, vehicle=veh)
        assert r.finished and not r.collided, r
