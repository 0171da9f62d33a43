import math

import numpy as np
import pytest

from mpc_wall.models.lidar import Scan, ScanError, parse_scan
from mpc_wall.perception import (
    PerceptionConfig,
    detect_front_wall,
    fit_side_wall,
    weighted_line_lstsq,
)
from tests.scans import beam_angles, corner_scan, ray_to_line, wall_scan

ROBUST = PerceptionConfig()
SEED = PerceptionConfig(method="lstsq")


def scan_of(ranges, a0, inc, **kw):
    return parse_scan(ranges, a0, inc, **kw)


@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("config", [ROBUST, SEED], ids=["robust", "lstsq"])
@pytest.mark.parametrize(("distance", "wall_angle_deg"), [(0.5, 0.0), (1.0, 10.0), (0.8, -15.0)])
def test_straight_wall_recovered_with_noise(n, side, config, distance, wall_angle_deg):
    rng = np.random.default_rng(n + side)
    angles, a0, inc = beam_angles(n)
    r = wall_scan(angles, distance, math.radians(wall_angle_deg), side)
    r = r + rng.normal(0.0, 0.01, n)
    est = fit_side_wall(scan_of(r, a0, inc), side, desired_distance=distance, config=config)
    assert est.valid
    assert est.distance == pytest.approx(distance, abs=0.01)
    # the wall direction is rotated by +a (counter-clockwise) on either side
    assert math.degrees(est.angle) == pytest.approx(wall_angle_deg, abs=0.5)


def test_geometry_is_the_physics_not_the_report_slip():
    # y = m x + b with m = 0.5, b = -1: distance |b| / sqrt(1 + m^2); the report's m^2 - 1 would give 1/0.75
    angles, a0, inc = beam_angles(1081)
    m, b = 0.5, -1.0
    r = ray_to_line(angles, -m / math.hypot(m, 1), 1 / math.hypot(m, 1), b / math.hypot(m, 1))
    est = fit_side_wall(scan_of(r, a0, inc), -1, desired_distance=1.0, config=SEED)
    assert est.slope == pytest.approx(m, abs=1e-9)
    assert est.intercept == pytest.approx(b, abs=1e-9)
    assert est.distance == pytest.approx(1.0 / math.sqrt(1.25), abs=1e-9)
    assert est.angle == pytest.approx(math.atan(0.5))
    # a right wall with positive slope comes closer as the car drives forward
    assert est.distance_rate(2.0) == pytest.approx(-2.0 * 0.5 / math.sqrt(1.25))


def test_distance_rate_matches_finite_difference():
    angles, a0, inc = beam_angles(1081)
    for side in (-1, 1):
        r0 = wall_scan(angles, 1.0, math.radians(8.0), side)
        est = fit_side_wall(scan_of(r0, a0, inc), side, 1.0, SEED)
        v, dt = 1.5, 1e-3
        # drive straight for dt: distance to the line changes by the rate
        ahead = est.signed_distance(np.array([v * dt]), np.array([0.0]))[0]
        assert (ahead - est.distance) / dt == pytest.approx(est.distance_rate(v), rel=1e-6)


def test_weighted_lstsq_equals_numpy_polyfit():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 2, 50)
    y = 0.3 * x - 0.7 + rng.normal(0, 0.05, 50)
    w = rng.uniform(0.2, 2.0, 50)
    m, b = weighted_line_lstsq(x, y, w)
    mp, bp = np.polyfit(x, y, 1, w=w)
    assert (m, b) == pytest.approx((mp, bp), rel=1e-10)


def test_outliers_do_not_move_the_robust_fit():
    """A person (a cluster 0.4 m off the wall) and a doorway gap beside a right wall at 1 m."""
    angles, a0, inc = beam_angles(1081)
    r = wall_scan(angles, 1.0, 0.0, -1)
    finite = np.where(np.isfinite(r), r, 0.0)
    x, y = finite * np.cos(angles), finite * np.sin(angles)
    person = (x > 0.2) & (x < 0.6) & (y < 0)
    r = r.copy()
    r[person] = np.hypot(x[person], 0.6)  # points at y = -0.6
    door = (x > -0.8) & (x < -0.3) & (y < 0)
    r[door] = np.inf
    scan = scan_of(r, a0, inc)
    robust = fit_side_wall(scan, -1, 1.0, ROBUST)
    seed = fit_side_wall(scan, -1, 1.0, SEED)
    assert robust.valid
    assert robust.distance == pytest.approx(1.0, abs=0.005)
    assert robust.angle == pytest.approx(0.0, abs=math.radians(0.5))
    assert abs(seed.distance - 1.0) > 5 * abs(robust.distance - 1.0)  # the plain fit is bent


def test_no_wall_on_the_followed_side_is_invalid():
    angles, a0, inc = beam_angles(1081)
    r = wall_scan(angles, 1.0, 0.0, +1)  # wall on the left only
    est = fit_side_wall(scan_of(r, a0, inc), -1, 1.0, ROBUST)
    assert not est.valid
    assert math.isnan(est.distance)


def test_front_wall_detected_in_a_corner():
    angles, a0, inc = beam_angles(1081)
    r = corner_scan(angles, side_distance=0.5, front_distance=2.0, side=-1)
    front = detect_front_wall(scan_of(r, a0, inc), ROBUST)
    assert front.valid
    assert front.distance_ahead == pytest.approx(2.0, abs=0.01)
    assert front.normal_x == pytest.approx(1.0, abs=1e-3)
    # the side wall alone is not a wall ahead
    r_side = wall_scan(angles, 0.5, 0.0, -1)
    assert not detect_front_wall(scan_of(r_side, a0, inc), ROBUST).valid


def test_oblique_front_wall_distance_along_heading():
    angles, a0, inc = beam_angles(1081)
    phi = math.radians(20.0)
    r = ray_to_line(angles, math.cos(phi), math.sin(phi), 1.5)
    front = detect_front_wall(scan_of(r, a0, inc), ROBUST)
    assert front.valid
    assert front.distance_ahead == pytest.approx(1.5 / math.cos(phi), abs=1e-6)


@pytest.mark.parametrize("n", [100, 1080, 1081])
def test_both_increment_conventions_give_the_same_points(n):
    angles, a0, inc = beam_angles(n)
    r = wall_scan(angles, 0.7, 0.1, -1)
    fwd = scan_of(r, a0, inc, angle_max=a0 + inc * (n - 1))
    alt = scan_of(r, a0, inc, angle_max=a0 + inc * n)  # angle_max = angle_min + n * increment
    rev = scan_of(r[::-1], a0 + inc * (n - 1), -inc)  # clockwise scanner
    for s in (alt, rev):
        est = fit_side_wall(s, -1, 0.7, ROBUST)
        ref = fit_side_wall(fwd, -1, 0.7, ROBUST)
        assert est.distance == pytest.approx(ref.distance, abs=1e-9)
        assert est.angle == pytest.approx(ref.angle, abs=1e-9)


def test_invalid_beams_dropped():
    r = np.array([np.nan, np.inf, -np.inf, 0.0, -1.0, 1.0, 50.0, 2.0, 5e-324, 1e-4])
    s = parse_scan(r, -0.5, 0.1, range_max=30.0)
    assert s.n_beams == 10  # denormal and sub-millimetre ranges are dropouts too
    assert s.ranges.tolist() == [1.0, 2.0]
    assert s.angles == pytest.approx([0.0, 0.2])
    assert s.x == pytest.approx([1.0, 2 * math.cos(0.2)])


def test_a_scan_knows_its_field_of_view_and_how_many_beams_lie_beyond_its_returns():
    r = np.array([1.0, 2.0, np.nan, 3.0, 4.0])
    s = parse_scan(r, -0.2, 0.1, range_max=30.0)
    assert (s.first_angle, s.last_angle) == pytest.approx((-0.2, 0.2))
    assert s.beams_outside(s.angles[0], s.angles[-1]) == pytest.approx((0.0, 0.0))
    s = parse_scan(r[::-1], 0.2, -0.1, range_max=30.0)  # clockwise: the same field of view, ascending
    assert (s.first_angle, s.last_angle) == pytest.approx((-0.2, 0.2))
    assert s.beams_outside(s.angles[0], s.angles[-1]) == pytest.approx((0.0, 0.0))
    # beams without a return beyond the first (last) return, counted in beam increments
    s = parse_scan([np.inf, np.nan, 3.0, 4.0, 5.0], -0.2, 0.1)
    assert s.beams_outside(s.angles[0], s.angles[-1]) == pytest.approx((2.0, 0.0))
    s = parse_scan([1.0, 2.0, 3.0, 4.0, 99.0], -0.2, 0.1, range_max=30.0)
    assert s.beams_outside(s.angles[0], s.angles[-1]) == pytest.approx((0.0, 1.0))
    one = parse_scan([1.0], 0.3, 0.1)
    assert one.beams_outside(one.angles[0], one.angles[-1]) == (0.0, 0.0)
    # a Scan built without its field of view: no return is taken to lie at a limit of it
    bare = Scan(ranges=np.array([1.0]), angles=np.array([0.0]), x=np.array([1.0]), y=np.array([0.0]), n_beams=1)
    assert bare.beams_outside(0.0, 0.0) == (math.inf, math.inf)


@pytest.mark.parametrize("range_max", [0.0, math.nan, math.inf, -1.0, None, "x", 10 ** 400])
def test_a_scan_without_a_range_limit_keeps_no_return_beams_out(range_max):
    # a driver that leaves range_max at 0 (the message's default) or NaN sets no limit: a beam without a return
    # (+inf) is still no point (it was one at infinity, which reset the moving-object tracker on every scan)
    from mpc_wall.models.lidar import MIN_RANGE, sensor_limits

    s = parse_scan([1.0, math.inf, 2.0, 500.0], 0.0, 0.1, range_max=range_max, range_min=None)
    assert s.ranges.tolist() == [1.0, 2.0, 500.0]
    assert sensor_limits(None, range_max) == (MIN_RANGE, math.inf)
    assert sensor_limits(0.2, 12.5) == (0.2, 12.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(ranges=[10 ** 400, 1.0], angle_min=0.0, angle_increment=0.01), "numbers"),
        (dict(ranges=[1.0, 1.0], angle_min=10 ** 400, angle_increment=0.01), "angle_min"),
        (dict(ranges=[], angle_min=0.0, angle_increment=0.01), "empty"),
        (dict(ranges=[1.0, 1.0], angle_min=0.0, angle_increment=0.0), "non-zero"),
        (dict(ranges=[1.0, 1.0], angle_min=math.nan, angle_increment=0.01), "angle_min"),
        (dict(ranges=[1.0, 1.0], angle_min=0.0, angle_increment=math.inf), "angle_increment"),
        (dict(ranges=[1.0] * 100, angle_min=0.0, angle_increment=0.1), "full turn"),
        (dict(ranges=[1.0] * 10, angle_min=0.0, angle_increment=0.1, angle_max=3.0), "inconsistent"),
        (dict(ranges=[[1.0, 2.0]], angle_min=0.0, angle_increment=0.1), "1-D"),
        (dict(ranges=["a", "b"], angle_min=0.0, angle_increment=0.1), "numbers"),
        (dict(ranges=[1.0, 2.0], angle_min="x", angle_increment=0.1), "angle_min"),
    ],
)
def test_bad_scan_fields_raise_scan_error(kwargs, match):
    with pytest.raises(ScanError, match=match):
        parse_scan(**kwargs)


@pytest.mark.parametrize(
    ("field", "value"),
    [("method", "svd"), ("sector_min", 2.5), ("min_points", 1), ("inlier_threshold", 0.0),
     ("front_half_angle", 2.0), ("range_max", math.nan), ("max_residual", -1.0), ("track_wall", 1),
     ("track_gate", 0.0), ("track_max_angle", 2.0), ("track_max_age", -0.1), ("track_range", 0.0)],
)
def test_bad_perception_config(field, value):
    with pytest.raises(ValueError, match=field):
        PerceptionConfig(**{field: value})


def test_a_wall_across_the_path_is_not_a_side_wall():
    """Past an outside corner only the far wall of the new corridor is on the followed side, ahead:
    its fit is steep (here 75 deg) and must not be followed."""
    angles, a0, inc = beam_angles(1081)
    r = wall_scan(angles, 0.9, math.radians(75.0), -1)
    est = fit_side_wall(scan_of(r, a0, inc), -1, 1.0, ROBUST)
    assert not est.valid
    assert math.degrees(est.angle) == pytest.approx(75.0, abs=0.5)


@pytest.mark.parametrize("heading_deg", [19.0, 27.0])
def test_the_followed_wall_is_found_behind_a_close_wall_ahead(heading_deg):
    """Close to an inside corner, turned towards the turn: the wall ahead (x = 0) dominates the side sector
    (more and nearer points) and is too steep to follow; the followed wall (y = 0, ending at the corner) is
    the rest of the sector and is fitted (a fault-campaign deadlock: the car sought the wall, towards the
    wall ahead, and the safety stop held it there)."""
    corner = [[-12.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 14.0]]
    heading = math.radians(heading_deg)
    lidar = (-0.48, 1.36, heading)
    est = fit_side_wall(_scan_at(lidar, corner, 1081), -1, 1.0, ROBUST)
    assert est.valid
    assert est.distance == pytest.approx(1.36, abs=0.01)  # LiDAR -> y = 0
    assert est.angle == pytest.approx(-heading, abs=0.01)


def test_the_old_wall_behind_the_car_is_not_refitted_past_an_outside_corner():
    """sim's loop_left (inner wall on the left) past its corner at (2.5, 7.5): the inner wall's continuation
    (x = 2.5, going down) dominates the side sector and is too steep; what is left is the tail of the wall just
    passed (y = 7.5), behind the car. It must not be followed again: no wall."""
    inner = [[2.5, 2.5, 13.5, 2.5], [13.5, 2.5, 13.5, 7.5], [13.5, 7.5, 2.5, 7.5], [2.5, 7.5, 2.5, 2.5]]
    outer = [[0.0, 0.0, 16.0, 0.0], [16.0, 0.0, 16.0, 10.0], [16.0, 10.0, 0.0, 10.0], [0.0, 10.0, 0.0, 0.0]]
    est = fit_side_wall(_scan_at((1.74, 8.28, math.radians(200.0)), inner + outer, 1081), 1, 1.0, ROBUST)
    assert not est.valid


@pytest.mark.parametrize("side", [-1, 1])
def test_the_old_wall_behind_the_car_is_not_refitted_at_a_t_junction(side):
    """A T-junction: the followed wall (y = 0) ends at x = 0, a far wall x = 1 runs across both ways, the
    corridor goes on to both sides. The far wall dominates the side sector, on the car's side of the old wall's
    line, but it goes on beyond it: not an inside corner, and the old wall's tail behind the LiDAR must not be
    followed again. (Mirrored for the left wall.)"""
    f = float(-side)  # +1: the followed wall on the right, below the car
    junction = [[-12.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, -f * 12.0], [1.0, -12.0, 1.0, 12.0],
                [-12.0, f * 2.0, 0.0, f * 2.0], [0.0, f * 2.0, 0.0, f * 12.0]]
    lidar = (0.3, f * 1.0, f * math.radians(15.0))
    est = fit_side_wall(_scan_at(lidar, junction, 1081), side, 1.0, ROBUST)
    assert not est.valid


def test_rear_axle_frame_is_the_laser_frame_shifted_by_the_mount():
    s = parse_scan([1.0, 2.0], 0.0, math.pi / 2)
    x, y = s.rear_axle_points(0.275, 0.01)
    assert x == pytest.approx([1.275, 0.275])
    assert y == pytest.approx([0.01, 2.01])


# -- wall tracking: the previous scan's wall as the prior of the side fit ---------------------------------------
def _scan_at(pose, segments, n=100):
    from benchmarks.scenarios import scan_segments

    r, a0, inc = scan_segments(pose, np.asarray(segments, dtype=float), n_beams=n)
    return scan_of(r, a0, inc)


def test_moved_wall_equals_the_fit_from_the_new_pose():
    wall = [[-10.0, -1.0, 10.0, -0.8]]  # right wall, slightly oblique
    first = fit_side_wall(_scan_at((0.0, 0.0, 0.0), wall, 1081), -1, 1.0, ROBUST)
    dx, dy, dth = 0.3, 0.05, 0.2
    second = fit_side_wall(_scan_at((dx, dy, dth), wall, 1081), -1, 1.0, ROBUST)
    moved = first.moved(dx, dy, dth)  # the LiDAR frame moved by (dx, dy) in the first frame, turned by dth
    assert moved.valid and second.valid
    assert moved.distance == pytest.approx(second.distance, abs=1e-3)
    assert moved.angle == pytest.approx(second.angle, abs=1e-3)
    assert not first.moved(0.0, -2.0, 0.0).valid  # moved past the wall: it is no longer on the right


# a right wall at y = -1 with an alcove: 2 m long, 0.75 m deep (the back wall at y = -1.75)
ALCOVE = [[-10.0, -1.0, 0.0, -1.0], [0.0, -1.0, 0.0, -1.75], [0.0, -1.75, 2.0, -1.75], [2.0, -1.75, 2.0, -1.0],
          [2.0, -1.0, 10.0, -1.0]]


@pytest.mark.parametrize("n", [100, 1081])
def test_an_alcove_does_not_switch_the_followed_wall(n):
    pose = (1.0, 0.0, 0.0)  # the LiDAR beside the alcove's middle
    scan = _scan_at(pose, ALCOVE, n)
    fresh = fit_side_wall(scan, -1, 1.0, ROBUST)
    assert fresh.valid and fresh.distance == pytest.approx(1.75, abs=0.02)  # alone, the back wall wins
    prior = fit_side_wall(_scan_at((-0.5, 0.0, 0.0), ALCOVE, n), -1, 1.0, ROBUST).moved(1.5, 0.0, 0.0)
    tracked = fit_side_wall(scan, -1, 1.0, ROBUST, prior=prior)
    assert tracked.valid and tracked.distance == pytest.approx(1.0, abs=0.05)  # the wall goes on ahead
    off = fit_side_wall(scan, -1, 1.0, PerceptionConfig(track_wall=False), prior=prior)
    assert off.distance == pytest.approx(1.75, abs=0.02)


@pytest.mark.parametrize("n", [100, 1081])
def test_a_wall_that_steps_away_is_followed_to_its_new_line(n):
    step_out = [[-10.0, -1.0, 0.0, -1.0], [0.0, -1.0, 0.0, -1.75], [0.0, -1.75, 10.0, -1.75]]
    prior = fit_side_wall(_scan_at((-0.5, 0.0, 0.0), step_out, n), -1, 1.0, ROBUST)
    assert prior.distance == pytest.approx(1.0, abs=0.02)
    tracked = fit_side_wall(_scan_at((0.6, 0.0, 0.0), step_out, n), -1, 1.0, ROBUST, prior=prior.moved(1.1, 0.0, 0.0))
    assert tracked.valid and tracked.distance == pytest.approx(1.75, abs=0.02)  # nothing of the old line ahead


def test_a_corner_wall_is_not_held_back_by_the_prior():
    # an inside corner seen from the turn: the fresh fit (the wall that was ahead) is not parallel to the prior
    corner = [[-10.0, -1.0, 1.0, -1.0], [1.0, -1.0, 1.0, 10.0]]
    prior = fit_side_wall(_scan_at((-1.0, 0.0, 0.0), corner, 1081), -1, 1.0, ROBUST)
    pose = (0.0, 0.3, math.radians(80.0))
    fresh = fit_side_wall(_scan_at(pose, corner, 1081), -1, 1.0, ROBUST)
    moved = prior.moved(1.0, 0.3, pose[2])  # the LiDAR's motion from (-1, 0, 0) in the prior's frame
    assert moved.valid and abs(moved.angle - fresh.angle) > ROBUST.track_max_angle
    tracked = fit_side_wall(_scan_at(pose, corner, 1081), -1, 1.0, ROBUST, prior=moved)
    assert tracked.distance == pytest.approx(fresh.distance, abs=1e-9)
    assert tracked.angle == pytest.approx(fresh.angle, abs=1e-9)
