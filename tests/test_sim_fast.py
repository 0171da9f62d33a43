"""The simulator's fast paths against their slow references (values only, no wall-clock assertions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mpc_wall.sim.dynamics as dynamics_mod
import mpc_wall.sim.lidar as lidar_mod
from mpc_wall.models import VehicleParams
from mpc_wall.models.bicycle import arc_step_xy, rk4_step
from mpc_wall.sim.collision import Footprint
from mpc_wall.sim.env import (
    SimConfig,
    _crossed,
    _crossed_many,
    grader_distance,
    grader_distances,
    run_episode,
    true_wall_distance,
    true_wall_distances,
)
from mpc_wall.sim.lidar import (
    CULL_MIN_SEGMENTS,
    LIDAR_PRESETS,
    Lidar,
    LidarConfig,
    SegmentSet,
    cast_grid,
    cast_grid_reference,
    cast_rotated,
    cast_segments,
    cast_segments_reference,
)
from mpc_wall.sim.occupancy import builtin_map
from mpc_wall.sim.scenarios import make_scenario
from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld


def _random_world(rng: np.random.Generator, n: int, span: float = 20.0, length: float = 3.0) -> np.ndarray:
    a = rng.uniform(-span, span, (n, 2))
    ang = rng.uniform(-math.pi, math.pi, n)
    ln = rng.uniform(0.05, length, n)
    return np.column_stack([a, a + ln[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])])


@pytest.mark.parametrize("n_seg", [1, 7, CULL_MIN_SEGMENTS + 1, 300])
def test_rotated_caster_matches_reference_on_random_worlds(n_seg):
    rng = np.random.default_rng(n_seg)
    for trial in range(6):
        seg = _random_world(rng, n_seg)
        ox, oy = rng.uniform(-15, 15, 2)
        theta = rng.uniform(-math.pi, math.pi)
        cfg = LidarConfig(n_beams=int(rng.integers(2, 400)), fov=float(rng.uniform(0.5, 2 * math.pi)))
        rmax = float(rng.choice([3.0, 8.0, 30.0, math.inf]))
        cs = np.vstack([np.cos(cfg.angles()), np.sin(cfg.angles())])
        fast = cast_rotated(ox, oy, theta, cs, SegmentSet(seg), rmax)
        ref = cast_segments_reference(ox, oy, theta + cfg.angles(), seg, rmax)
        assert np.array_equal(np.isfinite(fast), np.isfinite(ref)), trial
        np.testing.assert_allclose(fast[np.isfinite(ref)], ref[np.isfinite(ref)], rtol=0, atol=1e-9)


def test_range_cull_never_drops_a_reachable_segment():
    # many segments, some straddling the range_max circle / square, a full-circle fan of beams
    rng = np.random.default_rng(11)
    rmax = 5.0
    for _ in range(20):
        seg = _random_world(rng, 200, span=12.0, length=6.0)
        ox, oy = rng.uniform(-3, 3, 2)
        ss = SegmentSet(seg)
        sel = ss.near(ox, oy, rmax)
        assert sel is not None
        dropped = np.setdiff1d(np.arange(seg.shape[0]), sel)
        if dropped.size:
            from mpc_wall.sim.world import point_segment_distance
            assert point_segment_distance(np.array([[ox, oy]]), seg[dropped]).min() > rmax
        phi = np.linspace(-math.pi, math.pi, 720, endpoint=False)
        fast = cast_segments(ox, oy, phi, ss, rmax)
        ref = cast_segments_reference(ox, oy, phi, seg, rmax)
        assert np.array_equal(np.isfinite(fast), np.isfinite(ref))
        np.testing.assert_allclose(fast[np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-9)


def test_lidar_with_movers_matches_combined_reference():
    sc = make_scenario("obstacle")
    lid = Lidar(LIDAR_PRESETS["hokuyo_ust10lx"], 0.275, 0.0)
    for t in (0.0, 6.5, 8.0, 10.0):
        for pose in (np.array([11.0, 1.0, 0.05]), np.array([12.3, -0.5, 1.4])):
            ox, oy = lid.origin(pose)
            ref = cast_segments_reference(ox, oy, pose[2] + lid.angles, sc.scene.segments_at(t),
                                          lid.config.range_max)
            got = lid.true_ranges(pose, sc.scene, t)
            assert np.array_equal(np.isfinite(got), np.isfinite(ref))
            np.testing.assert_allclose(got[np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-9)


@pytest.mark.parametrize(("seed", "rmax"), [(0, 30.0), (1, 10.0), (2, 30.0), (3, 10.0)])
def test_fast_grid_matches_reference_on_basement(seed, rmax):
    grid = builtin_map("stata_basement")
    rng = np.random.default_rng(seed)
    free_j, free_i = np.nonzero(grid.distance > 0.4)        # cells at least 0.4 m from any obstacle
    k = int(rng.integers(free_i.shape[0]))
    x0, y0 = grid.cell_center(free_i[k] + rng.uniform(-0.5, 0.5), free_j[k] + rng.uniform(-0.5, 0.5))
    phi = rng.uniform(-math.pi, math.pi) + np.linspace(-math.pi, math.pi, 360, endpoint=False)
    fast = cast_grid(float(x0), float(y0), phi, grid, rmax)
    ref = cast_grid_reference(float(x0), float(y0), phi, grid, rmax)
    both = np.isfinite(fast) & np.isfinite(ref)
    assert np.mean(np.isfinite(fast) == np.isfinite(ref)) >= 0.99
    diff = np.abs(fast[both] - ref[both])
    assert np.mean(diff <= grid.resolution) >= 0.97
    assert np.median(diff) <= 0.25 * grid.resolution


def test_grid_scalar_tail_is_the_vectorised_march(monkeypatch):
    # numpy path: the one-beam-at-a-time tail must give bit-identical ranges to marching every beam with numpy,
    # and the numba kernel (one beam at a time, in batches) the same again
    grid = builtin_map("stata_basement")
    x0, y0 = grid.cell_center(150, grid.shape[0] - 1 - 320)
    phi = np.linspace(-math.pi, math.pi, 500, endpoint=False)
    for rmax in (10.0, 30.0):
        with_tail = lidar_mod._cast_grid_numpy(float(x0), float(y0), phi, grid, rmax)
        monkeypatch.setattr(lidar_mod, "_SCALAR_TAIL", 0)
        numpy_only = lidar_mod._cast_grid_numpy(float(x0), float(y0), phi, grid, rmax)
        monkeypatch.setattr(lidar_mod, "_SCALAR_TAIL", 10**9)
        scalar_only = lidar_mod._cast_grid_numpy(float(x0), float(y0), phi, grid, rmax)
        monkeypatch.undo()
        np.testing.assert_array_equal(with_tail, numpy_only)
        np.testing.assert_array_equal(scalar_only, numpy_only)
        np.testing.assert_array_equal(cast_grid(float(x0), float(y0), phi, grid, rmax), numpy_only)


def test_fast_clearance_matches_reference():
    fp = Footprint(VehicleParams())
    rng = np.random.default_rng(5)
    for _ in range(150):
        seg = _random_world(rng, int(rng.integers(1, 60)), span=3.0, length=2.0)
        box = MovingBox(path=((0.0, *rng.uniform(-2, 2, 2)), (10.0, *rng.uniform(-2, 2, 2))), size=(0.4, 0.3))
        for scene in (Scene(SegmentWorld(seg)), Scene(SegmentWorld(seg), (box,))):
            for _ in range(4):
                pose = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi)])
                t = float(rng.uniform(0, 10))
                fast, ref = fp.clearance(pose, scene, t), fp.clearance_reference(pose, scene, t)
                assert (fast == 0.0) == (ref == 0.0)
                assert fast == pytest.approx(ref, abs=1e-12)


def test_fast_clearance_on_grid_matches_reference():
    fp = Footprint(VehicleParams())
    sc = make_scenario("stata")
    grid = sc.scene.static
    rng = np.random.default_rng(2)
    for _ in range(40):
        pose = np.array([sc.start[0] + rng.uniform(-3, 3), sc.start[1] + rng.uniform(-1, 1), rng.uniform(-3, 3)])
        box = MovingBox(path=((0.0, pose[0] + 0.8, pose[1]), (1.0, pose[0] + 0.8, pose[1])))
        for scene in (Scene(grid), Scene(grid, (box,))):
            assert fp.clearance(pose, scene, 0.5) == pytest.approx(fp.clearance_reference(pose, scene, 0.5), abs=1e-12)


WHEELBASE = VehicleParams().wheelbase  # [m]


def _rk4_reference(x: float, y: float, th: float, v: float, delta: float, dt: float, n_sub: int) -> np.ndarray:
    """(x, y, theta) after dt [s] by n_sub classical RK4 sub-steps of the bicycle ODE (an independent oracle)."""
    s = np.array([x, y, th])
    for _ in range(n_sub):
        s = rk4_step(s, v, delta, dt / n_sub, WHEELBASE)
    return s


@pytest.mark.parametrize("branch", ["straight", "near_straight", "turning"])
def test_scalar_arc_matches_fine_rk4_integration(branch):
    assert dynamics_mod.arc_step_xy is arc_step_xy  # the car integrates with the scalar form
    rng = np.random.default_rng({"straight": 0, "near_straight": 1, "turning": 2}[branch])
    # straight: RK4 is exact up to rounding; turning: 200 sub-steps of <= 2.5 ms leave an RK4 error ~1e-12 m
    atol = 1e-12 if branch != "turning" else 1e-10
    for _ in range(120):
        x, y, th = rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-4, 4)
        v = rng.uniform(0, 4)
        delta = {"straight": 0.0, "near_straight": float(rng.choice([1e-12, -1e-12])),
                 "turning": rng.uniform(-0.34, 0.34)}[branch]
        dt = rng.uniform(1e-4, 0.5)  # up to 20 LiDAR periods: up to ~2 rad of turn
        got = np.array(arc_step_xy(x, y, th, v, delta, dt, WHEELBASE))
        np.testing.assert_allclose(got, _rk4_reference(x, y, th, v, delta, dt, 200), rtol=0, atol=atol)


@pytest.mark.parametrize("dtheta", [0.5e-9, 0.99e-9, 1.01e-9, 2e-9, 1e-7, 1e-4])
def test_scalar_arc_across_the_straight_line_switch(dtheta):
    # the series branch holds below |dtheta| = 1e-9 rad; just above it the closed form
    # (sin(theta + dtheta) - sin(theta)) / kappa cancels: its error is ~ eps v dt / dtheta (1e-8 m here)
    v, dt, th = 2.0, 0.05, 1.3
    delta = math.atan(dtheta * WHEELBASE / (v * dt))
    got = np.array(arc_step_xy(3.0, -2.0, th, v, delta, dt, WHEELBASE))
    ref = _rk4_reference(3.0, -2.0, th, v, delta, dt, 50)
    assert got[2] == pytest.approx(th + dtheta, rel=0, abs=1e-15)
    series = dtheta < 1e-9
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 if series else 8 * np.finfo(float).eps * v * dt / dtheta)


def test_batched_ground_truth_equals_per_step():
    for name, preset in (("loop_right", "mit_sim"), ("stata", "hokuyo_ust10lx"), ("irregular", "mit_sim")):
        sc = make_scenario(name)
        lid = Lidar(LIDAR_PRESETS[preset], 0.275, 0.0)
        log = run_episode(sc, "pd", SimConfig(seed=1, lidar=LIDAR_PRESETS[preset]), max_time=3.0)
        scans = np.array([lid.true_ranges(np.array([x, y, th]), sc.scene, t)
                          for x, y, th, t in zip(log.x, log.y, log.theta, log.t, strict=True)])
        origins = [lid.origin(np.array([x, y, th])) for x, y, th in zip(log.x, log.y, log.theta, strict=True)]
        per_step_true = np.array([true_wall_distance(sc, o, r, lid.angles) for o, r in zip(origins, scans, strict=True)])
        per_step_grader = np.array([grader_distance(r, lid.angles, sc.side) for r in scans])
        lx, ly = np.array(origins).T
        np.testing.assert_array_equal(true_wall_distances(sc, lx, ly, scans, lid.angles), per_step_true)
        np.testing.assert_array_equal(log.true_distance, per_step_true)
        np.testing.assert_allclose(grader_distances(scans, lid.angles, sc.side), per_step_grader, rtol=1e-13)
        np.testing.assert_allclose(log.grader_distance, per_step_grader, rtol=1e-13)


def test_batched_gate_crossing_equals_scalar():
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.normal(0, 0.3, 400))
    y = np.cumsum(rng.normal(0, 0.3, 400))
    for gate in rng.uniform(-5, 5, (20, 4)):
        many = _crossed_many(x, y, gate)
        one = [_crossed((x[k], y[k]), (x[k + 1], y[k + 1]), gate) for k in range(x.shape[0] - 1)]
        np.testing.assert_array_equal(many, one)
    # the loop's corner gates are all crossed in order on a full lap
    sc = make_scenario("loop_right")
    log = run_episode(sc, "pd")
    assert log.end_reason == "finished" and np.all(np.isfinite(log.gate_times))
    assert np.all(np.diff(log.gate_times) > 0)
