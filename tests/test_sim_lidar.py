"""LiDAR ray casting against analytic oracles and the slow references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_wall.sim.lidar import (
    LIDAR_PRESETS,
    Lidar,
    LidarConfig,
    cast_grid,
    cast_grid_reference,
    cast_segments,
    cast_segments_reference,
    lidar_preset,
)
from mpc_wall.sim.occupancy import OccupancyMap, builtin_map
from mpc_wall.sim.world import Scene, SegmentWorld


def test_corridor_oracle_segments():
    # walls y = -d_r and y = +d_l; a beam at angle a hits at d / |sin a| (= d / cos(angle from the normal))
    d_r, d_l = 0.8, 1.7
    world = SegmentWorld(np.array([[-100, -d_r, 100, -d_r], [-100, d_l, 100, d_l]]))
    a = np.linspace(-2.3, 2.3, 181)
    a = a[np.abs(np.sin(a)) > 0.05]
    r = cast_segments(0.0, 0.0, a, world.segments)
    expect = np.where(np.sin(a) < 0, d_r / np.abs(np.sin(a)), d_l / np.sin(a))
    np.testing.assert_allclose(r, expect, rtol=0, atol=1e-9)


def test_segment_beyond_range_and_behind_is_inf():
    seg = np.array([[5.0, -1.0, 5.0, 1.0]])
    r = cast_segments(0.0, 0.0, np.array([0.0, math.pi]), seg, range_max=10.0)
    assert r[0] == pytest.approx(5.0) and r[1] == math.inf
    assert cast_segments(0.0, 0.0, np.array([0.0]), seg, range_max=4.0)[0] == math.inf


def test_fast_segments_match_reference():
    rng = np.random.default_rng(3)
    seg = rng.uniform(-5, 5, (25, 4))
    for _ in range(5):
        ox, oy = rng.uniform(-3, 3, 2)
        phi = rng.uniform(-math.pi, math.pi, 60)
        np.testing.assert_allclose(cast_segments(ox, oy, phi, seg, 20.0),
                                   cast_segments_reference(ox, oy, phi, seg, 20.0), atol=1e-9)


def _corridor_grid(res: float = 0.05, d_r: float = 0.8, d_l: float = 1.2) -> tuple[OccupancyMap, float, float]:
    """Rows of occupied cells below y = -d_r and above y = d_l; origin chosen so the boundaries are exact."""
    rows, cols = 200, 400
    y0 = -5.0
    occ = np.zeros((rows, cols), dtype=bool)
    y_lo = y0 + (np.arange(rows) + 1) * res  # top edge of each row
    y_hi = y0 + np.arange(rows) * res        # bottom edge
    occ[y_lo <= -d_r + 1e-9] = True
    occ[y_hi >= d_l - 1e-9] = True
    return OccupancyMap(occ, res, (-10.0, y0, 0.0)), d_r, d_l


def test_corridor_oracle_grid():
    grid, d_r, d_l = _corridor_grid()
    a = np.linspace(-2.3, 2.3, 121)
    a = a[np.abs(np.sin(a)) > 0.2]
    r = cast_grid(0.0, 0.0, a, grid, 30.0)
    expect = np.where(np.sin(a) < 0, d_r / np.abs(np.sin(a)), d_l / np.sin(a))
    # marching resolves the boundary to res / 2^5 along the ray
    np.testing.assert_allclose(r, expect, atol=0.01)


def test_grid_rotated_origin_matches_unrotated_world():
    # the same corridor, with the grid frame rotated by yaw = pi/2 about a shifted origin
    res = 0.05
    occ = np.zeros((100, 200), dtype=bool)
    occ[:, :20] = True   # grid x < 1.0 m -> occupied
    grid = OccupancyMap(occ, res, (2.0, -7.5, math.pi / 2))
    # grid x axis = map +y, grid y axis = map -x: map (0, 0) is grid (7.5, 2.0); grid x < 1 is map y < -6.5
    r = cast_grid(0.0, 0.0, np.array([-math.pi / 2]), grid, 30.0)
    assert r[0] == pytest.approx(6.5, abs=0.01)


def test_fast_grid_matches_reference_on_stata():
    grid = builtin_map("stata_basement")
    rows = grid.shape[0]
    x0, y0 = grid.cell_center(150, rows - 1 - 320)
    phi = np.linspace(-math.pi, math.pi, 240, endpoint=False)
    fast = cast_grid(float(x0), float(y0), phi, grid, 25.0)
    ref = cast_grid_reference(float(x0), float(y0), phi, grid, 25.0)
    both = np.isfinite(fast) & np.isfinite(ref)
    assert np.array_equal(np.isfinite(fast), np.isfinite(ref))
    diff = np.abs(fast[both] - ref[both])
    assert np.mean(diff <= grid.resolution) >= 0.97
    assert np.median(diff) <= 0.25 * grid.resolution


def test_occupancy_start_inside_wall_gives_zero():
    grid, _, _ = _corridor_grid()
    assert np.all(cast_grid(0.0, -2.0, np.array([0.0, 1.0]), grid) == 0.0)


def test_presets():
    mit = LIDAR_PRESETS["mit_sim"]
    assert mit.n_beams == 100 and mit.fov == pytest.approx(4.71)
    hok = lidar_preset("hokuyo_ust10lx")
    assert hok.n_beams == 1081 and hok.rate == 40.0
    assert hok.angle_increment == pytest.approx(math.radians(0.25))
    assert hok.angle_max == pytest.approx(math.radians(135.0))
    with pytest.raises(ValueError, match="unknown LiDAR preset"):
        lidar_preset("velodyne")


@pytest.mark.parametrize(("field", "value"), [
    ("n_beams", 1), ("n_beams", 2.5), ("fov", 0.0), ("fov", 7.0), ("fov", True), ("rate", 0.0), ("rate", math.nan),
    ("range_min", -0.01), ("range_min", 30.0), ("range_max", math.inf), ("range_max", "30"),
    ("noise_std", -0.1), ("dropout_prob", 1.5), ("dropout_prob", -0.1), ("dropout_value", "zero"),
])
def test_config_validation(field, value):
    with pytest.raises(ValueError, match=rf"^LidarConfig\.{field} must be "):
        LidarConfig(**{field: value})


def test_config_accepts_its_boundaries():
    cfg = LidarConfig(n_beams=2, fov=2.0 * math.pi, range_min=0.0, noise_std=0.0, dropout_prob=1.0)
    assert cfg.angle_increment == pytest.approx(2.0 * math.pi)
    assert LidarConfig(dropout_prob=0.0).dropout_prob == 0.0


def test_mount_offset_and_measurement_model():
    world = SegmentWorld(np.array([[3.0, -5, 3.0, 5]]))
    lid = Lidar(LidarConfig(n_beams=3, fov=math.pi / 2, range_max=5.0), mount_x=0.275)
    r = lid.true_ranges(np.array([0.0, 0.0, 0.0]), Scene(world), 0.0)
    assert r[1] == pytest.approx(3.0 - 0.275)
    assert r[0] == pytest.approx((3.0 - 0.275) * math.sqrt(2))
    short = Lidar(LidarConfig(n_beams=3, fov=math.pi / 2, range_min=2.8, range_max=3.5))
    meas = short.measure(r, np.random.default_rng(0))
    assert meas[0] == math.inf and meas[1] == -math.inf  # beyond range_max: no return; below range_min: -inf
    noisy = Lidar(LidarConfig(n_beams=50, noise_std=0.01, dropout_prob=0.2, dropout_value="nan"))
    base = np.full(50, 2.0)
    m1 = noisy.measure(base, np.random.default_rng(7))
    m2 = noisy.measure(base, np.random.default_rng(7))
    np.testing.assert_array_equal(m1, m2)  # deterministic with a seed
    assert np.isnan(m1).any() and np.nanstd(m1) > 0.0
    inf_drop = Lidar(LidarConfig(n_beams=50, dropout_prob=1.0, dropout_value="inf")).measure(base, np.random.default_rng(0))
    assert np.all(inf_drop == math.inf)
