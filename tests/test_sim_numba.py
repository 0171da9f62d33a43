"""The simulator's numba kernels against the numpy implementations and the slow references (values only)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import mpc_wall.sim.collision as collision_mod
import mpc_wall.sim.lidar as lidar_mod
from mpc_wall.models import VehicleParams
from mpc_wall.sim.collision import Footprint
from mpc_wall.sim.dynamics import CarState
from mpc_wall.sim.env import SimConfig, Simulator
from mpc_wall.sim.lidar import (
    LIDAR_PRESETS,
    Lidar,
    LidarConfig,
    SegmentSet,
    cast_fan,
    cast_grid,
    cast_grid_reference,
    cast_grid_rotated,
    cast_rotated,
    cast_segments_reference,
)
from mpc_wall.sim.occupancy import OccupancyMap, builtin_map
from mpc_wall.sim.scenarios import make_scenario
from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld


def _random_world(rng: np.random.Generator, n: int, span: float = 20.0, length: float = 3.0) -> np.ndarray:
    a = rng.uniform(-span, span, (n, 2))
    ang = rng.uniform(-math.pi, math.pi, n)
    ln = rng.uniform(0.01, length, n)
    return np.column_stack([a, a + ln[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])])


def _jittered_polyline(rng: np.random.Generator, n: int) -> np.ndarray:
    """A wavy wall of n short segments (consecutive segments share their end points exactly)."""
    x = np.linspace(-25.0, 25.0, n + 1)
    y = 1.5 * np.sin(x / 4.0) + rng.normal(0.0, 0.03, n + 1)
    return SegmentWorld.from_polylines([np.column_stack([x, y])]).segments


def _fan(cfg: LidarConfig) -> np.ndarray:
    a = cfg.angles()
    return np.vstack([np.cos(a), np.sin(a)])


def _assert_same_ranges(got: np.ndarray, ref: np.ndarray, atol: float = 1e-9) -> None:
    assert np.array_equal(np.isfinite(got), np.isfinite(ref))
    np.testing.assert_allclose(got[np.isfinite(ref)], ref[np.isfinite(ref)], rtol=0, atol=atol)


def _numpy_cast(ox, oy, theta, cs, seg, rmax):
    return lidar_mod._cast_rotated_numpy(ox, oy, theta, cs, SegmentSet(seg), rmax)


def test_numba_kernels_are_in_use_and_cached():
    assert lidar_mod.USE_NUMBA, "numba (the `sim` extra) is not installed: the numpy fallback runs"
    for kernel in (lidar_mod._cast_segments_kernel, lidar_mod._cast_grid_kernel, lidar_mod._measure_kernel,
                   collision_mod._segment_clearance_nb, collision_mod._grid_clearance_nb):
        assert type(kernel._cache).__name__ == "FunctionCache"  # njit(cache=True)


# -- vector worlds --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n_seg", [1, 5, 60, 500, 1500])
def test_segment_kernels_match_numpy_and_reference_on_random_worlds(n_seg):
    rng = np.random.default_rng(100 + n_seg)
    for trial in range(8):
        seg = _random_world(rng, n_seg) if trial % 2 else _jittered_polyline(rng, n_seg)
        ox, oy = rng.uniform(-12, 12, 2)
        theta = float(rng.choice([rng.uniform(-math.pi, math.pi), rng.uniform(-60.0, 60.0)]))  # also many turns
        n_beams = int(rng.choice([2, 3, int(rng.integers(4, 1200 if n_seg <= 500 else 400))]))
        cfg = LidarConfig(n_beams=n_beams, fov=float(rng.choice([rng.uniform(0.05, 2 * math.pi), 2 * math.pi])))
        rmax = float(rng.choice([0.5, 3.0, 10.0, 30.0, math.inf]))
        cs = _fan(cfg)
        ss = SegmentSet(seg)
        ref = cast_segments_reference(ox, oy, theta + cfg.angles(), seg, rmax)
        numpy_path = _numpy_cast(ox, oy, theta, cs, seg, rmax)
        all_pairs = cast_rotated(ox, oy, theta, cs, ss, rmax)
        fan = cast_fan(ox, oy, theta, cs, cfg.angle_min, cfg.angle_increment, ss, rmax)
        _assert_same_ranges(all_pairs, ref)
        _assert_same_ranges(fan, ref)
        _assert_same_ranges(all_pairs, numpy_path, atol=1e-12)
        np.testing.assert_array_equal(fan, all_pairs)  # the arc cull drops only pairs that cannot hit


def test_fan_cull_across_the_wrap_and_behind_the_car():
    # full-circle fans (beam n-1 = beam 0 + 2 pi) and fans that start anywhere: segments straddling the cut
    rng = np.random.default_rng(7)
    for _ in range(40):
        seg = _random_world(rng, 80, span=6.0, length=4.0)
        cfg = LidarConfig(n_beams=int(rng.integers(2, 800)), fov=float(rng.choice([2 * math.pi, 6.0, 4.71])))
        theta = float(rng.uniform(-10, 10))
        cs = _fan(cfg)
        fan = cast_fan(0.3, -0.2, theta, cs, cfg.angle_min, cfg.angle_increment, SegmentSet(seg), 30.0)
        np.testing.assert_array_equal(fan, cast_rotated(0.3, -0.2, theta, cs, SegmentSet(seg), 30.0))
        _assert_same_ranges(fan, cast_segments_reference(0.3, -0.2, theta + cfg.angles(), seg, 30.0))


def test_beams_parallel_to_segments():
    cfg = LidarConfig(n_beams=73, fov=2 * math.pi)  # beams every 5 deg, beam 0 at -180 deg
    cs = _fan(cfg)
    a = cfg.angles()
    rows = []
    for k in range(0, 73, 3):  # a segment along every third beam direction, offset sideways, ahead and behind
        d = np.array([math.cos(a[k]), math.sin(a[k])])
        nrm = np.array([-d[1], d[0]])
        for off, start, ln in ((0.7, 1.0, 2.0), (-1.3, -4.0, 3.0), (1e-7, 2.0, 1.0)):
            p0 = off * nrm + start * d
            rows.append([*p0, *(p0 + ln * d)])
    # axis-aligned segments on the beams' own lines (exact zeros: d x e = 0 and q x e = 0)
    rows += [[2.0, 0.0, 3.0, 0.0], [0.0, 2.0, 0.0, 5.0], [-1.0, 0.0, -2.5, 0.0]]
    seg = np.array(rows)
    for theta in (0.0, 0.3, -2.0):
        for rmax in (4.0, 30.0):
            ss = SegmentSet(seg)
            fan = cast_fan(0.0, 0.0, theta, cs, cfg.angle_min, cfg.angle_increment, ss, rmax)
            all_pairs = cast_rotated(0.0, 0.0, theta, cs, ss, rmax)
            np.testing.assert_array_equal(fan, all_pairs)
            if theta == 0.0:  # exact directions on the axes: every implementation sees d x e == 0 exactly
                _assert_same_ranges(fan, _numpy_cast(0.0, 0.0, theta, cs, seg, rmax), atol=1e-12)
    # no beam is parallel to the segments it hits: the parallel ones contribute nothing
    only_parallel = np.array([[0.7, 1.0, 0.7, 3.0]])  # along +y, 0.7 m to the right of beam "90 deg"
    r = cast_fan(0.0, 0.0, 0.0, cs, cfg.angle_min, cfg.angle_increment, SegmentSet(only_parallel), 30.0)
    ref = cast_segments_reference(0.0, 0.0, cfg.angles(), only_parallel, 30.0)
    _assert_same_ranges(r, ref)


def test_rays_from_exactly_on_segment_ends_and_on_segments():
    rng = np.random.default_rng(3)
    seg = _jittered_polyline(rng, 200)
    cfg = LidarConfig(n_beams=541, fov=2 * math.pi)
    cs = _fan(cfg)
    ss = SegmentSet(seg)
    for k in (0, 57, 120, 199):
        for ox, oy in ((seg[k, 0], seg[k, 1]), (seg[k, 2], seg[k, 3])):  # a vertex (shared by two segments)
            for theta in (0.0, 1.1):
                fan = cast_fan(float(ox), float(oy), theta, cs, cfg.angle_min, cfg.angle_increment, ss, 30.0)
                np.testing.assert_array_equal(fan, cast_rotated(float(ox), float(oy), theta, cs, ss, 30.0))
                _assert_same_ranges(fan, cast_segments_reference(float(ox), float(oy), theta + cfg.angles(), seg,
                                                                 30.0))
    # on an axis-aligned segment's interior: the segment itself gives t = 0 (no return), the walls around do
    box = np.array([[-2.0, 0.0, 2.0, 0.0], [2.0, 0.0, 2.0, 3.0], [2.0, 3.0, -2.0, 3.0], [-2.0, 3.0, -2.0, 0.0]])
    for theta in (0.0, 0.4):
        fan = cast_fan(0.5, 0.0, theta, cs, cfg.angle_min, cfg.angle_increment, SegmentSet(box), 30.0)
        np.testing.assert_array_equal(fan, cast_rotated(0.5, 0.0, theta, cs, SegmentSet(box), 30.0))
        ref = cast_segments_reference(0.5, 0.0, theta + cfg.angles(), box, 30.0)
        ok = np.isfinite(ref) & np.isfinite(fan)
        assert np.mean(np.isfinite(ref) == np.isfinite(fan)) >= 0.99  # beams along the wall itself: degenerate
        np.testing.assert_allclose(fan[ok], ref[ok], atol=1e-9)


def test_empty_and_degenerate_worlds():
    cfg = LidarConfig(n_beams=50)
    cs = _fan(cfg)
    for seg in (np.zeros((0, 4)), np.array([[1.0, 1.0, 1.0, 1.0]])):  # nothing / a zero-length segment
        assert np.all(cast_rotated(0.0, 0.0, 0.2, cs, SegmentSet(seg), 30.0) == math.inf)
        assert np.all(cast_fan(0.0, 0.0, 0.2, cs, cfg.angle_min, cfg.angle_increment, seg, 30.0) == math.inf)
        assert np.all(_numpy_cast(0.0, 0.0, 0.2, cs, seg, 30.0) == math.inf)
    lid = Lidar(cfg)
    assert np.all(lid.true_ranges(np.zeros(3), Scene(SegmentWorld(np.zeros((0, 4)))), 0.0) == math.inf)
    with pytest.raises(ValueError, match="angle_increment"):
        cast_fan(0.0, 0.0, 0.0, cs, 0.0, 0.0, SegmentSet(np.zeros((0, 4))), 1.0)


def test_range_max_cut_off_is_inclusive_and_exact():
    # beam 0 hits the wall x = 5 at exactly t = 5: kept at range_max = 5, gone just below (as in numpy)
    seg = np.array([[5.0, -1.0, 5.0, 1.0], [0.0, 7.0, 1.0, 7.0]])
    cfg = LidarConfig(n_beams=2, fov=math.pi / 2)  # beams at -45 and +45 deg
    cs = np.array([[1.0, 0.0], [0.0, 1.0]])  # arbitrary directions for cast_rotated: +x and +y
    for rmax, expect in ((5.0, 5.0), (math.nextafter(5.0, 0.0), math.inf), (math.inf, 5.0)):
        assert cast_rotated(0.0, 0.0, 0.0, cs, SegmentSet(seg), rmax)[0] == expect
        assert _numpy_cast(0.0, 0.0, 0.0, cs, seg, rmax)[0] == expect
    assert cast_rotated(0.0, 0.0, 0.0, cs, SegmentSet(seg), 6.99)[1] == math.inf
    assert cast_rotated(0.0, 0.0, 0.0, cs, SegmentSet(seg), 7.0)[1] == 7.0
    # many segments straddling the range circle (the kernel's distance cull and the numpy box cull)
    rng = np.random.default_rng(5)
    for _ in range(12):
        seg = _random_world(rng, 300, span=9.0, length=5.0)
        ox, oy = rng.uniform(-2, 2, 2)
        rmax = float(rng.uniform(1.0, 8.0))
        fan = cast_fan(ox, oy, 0.0, _fan(cfg := LidarConfig(n_beams=360, fov=2 * math.pi)), cfg.angle_min,
                       cfg.angle_increment, SegmentSet(seg), rmax)
        _assert_same_ranges(fan, cast_segments_reference(ox, oy, cfg.angles(), seg, rmax))
        assert np.all(fan[np.isfinite(fan)] <= rmax)


def test_fan_out_lowers_earlier_ranges():
    rng = np.random.default_rng(9)
    cfg = LidarConfig(n_beams=300, fov=4.71)
    cs = _fan(cfg)
    a, b = _random_world(rng, 40, span=8.0), _random_world(rng, 6, span=3.0)
    ra = cast_fan(0.0, 0.0, 0.5, cs, cfg.angle_min, cfg.angle_increment, a, 10.0)
    rb = cast_fan(0.0, 0.0, 0.5, cs, cfg.angle_min, cfg.angle_increment, b, 10.0)
    both = cast_fan(0.0, 0.0, 0.5, cs, cfg.angle_min, cfg.angle_increment, b, 10.0, out=ra.copy())
    np.testing.assert_array_equal(both, np.minimum(ra, rb))


def test_lidar_in_a_big_world_with_movers_matches_reference():
    rng = np.random.default_rng(21)
    world = SegmentWorld(np.vstack([_jittered_polyline(rng, 400), _random_world(rng, 100, span=15.0)]))
    box = MovingBox(path=((0.0, -3.0, 0.0), (10.0, 3.0, 0.5)), size=(0.5, 0.4))
    scene = Scene(world, (box,))
    for preset in ("mit_sim", "hokuyo_ust10lx"):
        lid = Lidar(LIDAR_PRESETS[preset], 0.275, 0.05)
        for _ in range(3):
            pose = np.array([*rng.uniform(-4, 4, 2), rng.uniform(-math.pi, math.pi)])
            t = float(rng.uniform(0, 10))
            ox, oy = lid.origin(pose)
            ref = cast_segments_reference(ox, oy, pose[2] + lid.angles, scene.segments_at(t), lid.config.range_max)
            _assert_same_ranges(lid.true_ranges(pose, scene, t), ref)


# -- occupancy grids ------------------------------------------------------------------------------------------
def _stata_poses(rng: np.random.Generator, grid: OccupancyMap, n: int) -> list[tuple[float, float]]:
    free_j, free_i = np.nonzero(grid.distance > 0.3)
    out = []
    for k in rng.integers(free_i.shape[0], size=n):
        x, y = grid.cell_center(free_i[k] + rng.uniform(-0.5, 0.5), free_j[k] + rng.uniform(-0.5, 0.5))
        out.append((float(x), float(y)))
    return out


@pytest.mark.parametrize("rmax", [2.0, 10.0, 30.0])
def test_grid_kernel_is_bit_identical_to_the_numpy_march(rmax):
    grid = builtin_map("stata_basement")
    rng = np.random.default_rng(int(rmax))
    for ox, oy in _stata_poses(rng, grid, 12):
        phi = rng.uniform(-math.pi, math.pi) + np.linspace(-math.pi, math.pi, 1081, endpoint=False)
        np.testing.assert_array_equal(cast_grid(ox, oy, phi, grid, rmax),
                                      lidar_mod._cast_grid_numpy(ox, oy, phi, grid, rmax))


def test_grid_kernel_on_small_maps_rotated_frames_and_the_map_edge():
    rng = np.random.default_rng(4)
    for _ in range(12):
        occ = rng.random((40, 60)) < 0.04
        occ[0, :] = occ[-1, :] = False  # let some rays leave the map (the padding ring counts as occupied)
        grid = OccupancyMap(occ, float(rng.choice([0.05, 0.1])), (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)),
                                                                 float(rng.uniform(-math.pi, math.pi))))
        free_j, free_i = np.nonzero(~occ)
        k = int(rng.integers(free_i.shape[0]))
        ox, oy = (float(v) for v in grid.cell_center(free_i[k], free_j[k]))
        phi = np.linspace(-math.pi, math.pi, 361)
        fast = cast_grid(ox, oy, phi, grid, 30.0)
        np.testing.assert_array_equal(fast, lidar_mod._cast_grid_numpy(ox, oy, phi, grid, 30.0))
        ref = cast_grid_reference(ox, oy, phi, grid, 30.0)
        assert np.array_equal(np.isfinite(fast), np.isfinite(ref))
        assert np.median(np.abs(fast - ref)) <= 0.25 * grid.resolution
    # from inside an occupied cell or from outside the map: all ranges 0 (both paths)
    grid = OccupancyMap(np.ones((10, 10), dtype=bool) ^ np.eye(10, dtype=bool), 0.1)
    for ox, oy in ((0.15, 0.55), (-1.0, 0.5), (5.0, 5.0)):
        assert np.all(cast_grid(ox, oy, np.array([0.0, 2.0]), grid) == 0.0)
        assert np.all(lidar_mod._cast_grid_numpy(ox, oy, np.array([0.0, 2.0]), grid) == 0.0)
    # a map with no free cell at all
    assert np.all(cast_grid(0.05, 0.05, np.array([0.0]), OccupancyMap(np.ones((3, 3), dtype=bool), 0.1)) == 0.0)


def test_grid_rotated_fan_matches_world_directions_and_reference():
    grid = builtin_map("stata_basement")
    rng = np.random.default_rng(8)
    cfg = LIDAR_PRESETS["hokuyo_ust10lx"]
    cs = _fan(cfg)
    same = []
    for ox, oy in _stata_poses(rng, grid, 8):
        theta = float(rng.uniform(-math.pi, math.pi))
        rot = cast_grid_rotated(ox, oy, theta, cs, grid, cfg.range_max)
        direct = cast_grid(ox, oy, theta + cfg.angles(), grid, cfg.range_max)
        same.append(np.mean(np.isclose(rot, direct, rtol=0, atol=1e-9) | (rot == direct)))
        ref = cast_grid_reference(ox, oy, theta + cfg.angles(), grid, cfg.range_max)
        both = np.isfinite(rot) & np.isfinite(ref)
        assert np.mean(np.isfinite(rot) == np.isfinite(ref)) >= 0.99
        assert np.mean(np.abs(rot[both] - ref[both]) <= grid.resolution) >= 0.97
    assert np.mean(same) >= 0.99  # the directions differ by rounding only


# -- clearance ------------------------------------------------------------------------------------------------
def test_clearance_kernel_matches_numpy_and_reference_in_big_worlds():
    fp = Footprint(VehicleParams())
    rng = np.random.default_rng(12)
    for trial in range(60):
        n = int(rng.choice([1, 3, 40, 500]))
        seg = _random_world(rng, n, span=3.0, length=2.0) if trial % 2 else _jittered_polyline(rng, n) * 0.2
        box = MovingBox(path=((0.0, *rng.uniform(-2, 2, 2)), (10.0, *rng.uniform(-2, 2, 2))), size=(0.4, 0.3))
        for scene in (Scene(SegmentWorld(seg)), Scene(SegmentWorld(seg), (box,))):
            for _ in range(4):
                pose = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi)])
                t = float(rng.uniform(0, 10))
                fast, ref = fp.clearance(pose, scene, t), fp.clearance_reference(pose, scene, t)
                assert (fast == 0.0) == (ref == 0.0)
                assert fast == pytest.approx(ref, abs=1e-12)
                assert fast == pytest.approx(fp._clearance_numpy(pose, scene, t), abs=1e-12)


def test_grid_clearance_kernel_equals_numpy():
    fp = Footprint(VehicleParams())
    grid = builtin_map("stata_basement")
    rng = np.random.default_rng(13)
    poses = [(x, y) for x, y in _stata_poses(rng, grid, 40)]
    poses += [(x + 0.3, y) for x, y in _stata_poses(rng, grid, 20)]  # some touching walls
    poses += [(1e4, 1e4), (grid.origin[0] + 1e-3, grid.origin[1] + 1e-3)]  # off the map, at its corner
    zero = 0
    for x, y in poses:
        pose = np.array([x, y, rng.uniform(-math.pi, math.pi)])
        fast = fp.clearance(pose, Scene(grid), 0.0)
        assert fast == fp._grid_clearance(pose, grid)  # the same arithmetic: equal, not just close
        zero += fast == 0.0
    assert 0 < zero < len(poses)


# -- measurement model and the plant --------------------------------------------------------------------------
@pytest.mark.parametrize("cfg", [
    LidarConfig(n_beams=400, noise_std=0.05, dropout_prob=0.1, dropout_value="nan", range_min=0.5, range_max=6.0),
    LidarConfig(n_beams=100, dropout_prob=0.3, dropout_value="inf"),
    LidarConfig(n_beams=100),
])
def test_measure_kernel_draws_and_applies_like_numpy(cfg, monkeypatch):
    rng = np.random.default_rng(0)
    true = rng.uniform(0.0, 8.0, cfg.n_beams)
    true[::7] = math.inf
    true[::11] = 0.01
    lid = Lidar(cfg)
    fast = lid.measure(true, np.random.default_rng(42))
    monkeypatch.setattr(lidar_mod, "USE_NUMBA", False)
    slow = lid.measure(true, np.random.default_rng(42))
    np.testing.assert_array_equal(fast, slow)  # NaN == NaN here


@pytest.mark.parametrize("name", ["obstacle", "stata", "irregular"])
def test_plant_with_and_without_numba_agree(name, monkeypatch):
    sc = make_scenario(name)
    commands = [(0.1 * math.sin(0.05 * k), 1.0) for k in range(120)]

    def run() -> tuple[np.ndarray, np.ndarray]:
        sim = Simulator(sc.scene, CarState(*sc.start), SimConfig(lidar=LIDAR_PRESETS["hokuyo_ust10lx"], seed=3))
        sim.reset()
        obs = [sim.step(*c) for c in commands]
        return np.array([o.true_ranges for o in obs]), np.array([o.clearance for o in obs])

    fast_r, fast_c = run()
    monkeypatch.setattr(lidar_mod, "USE_NUMBA", False)
    slow_r, slow_c = run()
    assert np.array_equal(np.isfinite(fast_r), np.isfinite(slow_r))
    ok = np.isfinite(slow_r)
    if name == "stata":  # cast_grid_rotated vs cos/sin(theta + a): the directions differ by rounding
        assert np.mean(np.abs(fast_r[ok] - slow_r[ok]) <= 1e-9) >= 0.99
        assert np.max(np.abs(fast_r[ok] - slow_r[ok])) <= 0.25 * sc.scene.static.resolution
    else:
        np.testing.assert_allclose(fast_r[ok], slow_r[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast_c, slow_c, rtol=0, atol=1e-12)


# -- numba's cache ----------------------------------------------------------------------------------------------
_CACHE_PROBE = """
import json, numpy as np
import mpc_wall.sim.collision as c, mpc_wall.sim.lidar as l
from mpc_wall.sim.env import SimConfig, Simulator
from mpc_wall.sim.dynamics import CarState
from mpc_wall.sim.scenarios import make_scenario
for name in ("obstacle", "stata"):
    sc = make_scenario(name)
    sim = Simulator(sc.scene, CarState(*sc.start), SimConfig(lidar=l.LIDAR_PRESETS["hokuyo_ust10lx"]))
    sim.reset(); sim.step(0.0, 1.0)
kernels = (l._cast_segments_kernel, l._cast_grid_kernel, l._measure_kernel, l._count_finite,
           c._segment_clearance_nb, c._grid_clearance_nb)
print(json.dumps({k.__name__: [sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values())]
                  for k in kernels}))
"""


def test_a_new_process_loads_the_kernels_from_the_cache():
    # the forkserver workers of the suites each import the module: the second process must not compile
    runs = [json.loads(subprocess.run([sys.executable, "-c", _CACHE_PROBE], check=True, capture_output=True,
                                      text=True, timeout=600).stdout.strip().splitlines()[-1]) for _ in range(2)]
    for name, (hits, misses) in runs[1].items():
        assert misses == 0 and hits >= 1, (name, runs)
