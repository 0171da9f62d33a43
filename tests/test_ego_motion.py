"""The speed without odometry: scan-to-scan motion (point-to-line ICP) and its fusion with the drive model."""

import math

import numpy as np
import pytest

from mpc_wall import FollowerConfig, WallFollower
from mpc_wall.ego_motion import (
    NO_MOTION,
    PROCESS_NOISE,
    START_STD,
    ScanMotion,
    ScanPoints,
    SpeedFilter,
    match_scans,
)
from mpc_wall.models import mit_racecar
from mpc_wall.models.bicycle import arc_step
from mpc_wall.models.lidar import parse_scan
from tests.scans import beam_angles, box_segments, segments_scan

VEH = mit_racecar()

#: a corridor 2.5 m wide with a wall across it 6 m ahead, a pillar and a door recess: features along x
ROOM = np.vstack([
    [[-5.0, -1.0, 3.0, -1.0], [3.6, -1.0, 8.0, -1.0], [3.0, -1.0, 3.0, -1.4], [3.0, -1.4, 3.6, -1.4],
     [3.6, -1.4, 3.6, -1.0], [-5.0, 1.5, 8.0, 1.5], [6.0, -1.0, 6.0, 1.5]],
    box_segments(2.0, 0.6, 0.3),
])
#: a straight corridor: nothing tells the motion along it
CORRIDOR = np.array([[-50.0, -1.0, 50.0, -1.0], [-50.0, 1.5, 50.0, 1.5]])


def _points(world, pose, n=1081, noise=0.0, rng=None):
    """ScanPoints of a LiDAR on a car whose rear axle is at pose (x, y, heading) [m, m, rad]."""
    angles, a0, inc = beam_angles(n)
    x, y, th = pose
    lidar = (x + VEH.lidar_x * math.cos(th), y + VEH.lidar_x * math.sin(th), th)
    r = segments_scan(angles, world, lidar)
    if noise > 0.0:
        r = r + rng.normal(0.0, noise, r.shape)
    return ScanPoints.of(parse_scan(r, a0, inc, range_max=30.0), inc, VEH), (r, a0, inc)


def _true_motion(p0, p1):
    """(tx, ty, phi) of pose p1 in the frame of pose p0."""
    c, s = math.cos(p0[2]), math.sin(p0[2])
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    return c * dx + s * dy, -s * dx + c * dy, p1[2] - p0[2]


@pytest.mark.parametrize("n_beams, noise", [(1081, 0.0), (1081, 0.01), (100, 0.0), (100, 0.01)])
def test_the_match_recovers_a_known_motion_from_a_guess_at_rest(n_beams, noise):
    """A car at 3 m/s on a bend (0.075 m and 0.02 rad in one 25 ms scan), matched from the guess "at rest": the
    forward displacement within a few of its own standard deviations, both LiDARs."""
    rng = np.random.default_rng(1)
    p0 = (0.0, 0.0, 0.05)
    p1 = tuple(arc_step(np.array(p0), 3.0, 0.1, 0.025, VEH.wheelbase))
    a, _ = _points(ROOM, p0, n_beams, noise, rng)
    b, _ = _points(ROOM, p1, n_beams, noise, rng)
    m = match_scans(a, b, (0.0, 0.0, 0.0))
    tx, ty, phi = _true_motion(p0, p1)
    assert m.valid
    assert abs(m.tx - tx) <= 4.0 * math.sqrt(m.var_tx)
    assert abs(m.tx - tx) <= (0.004 if n_beams == 1081 else 0.03)
    assert abs(m.phi - phi) <= 0.01
    # the room's features tell the motion (a 100-beam LiDAR's sparse segments much less well: TX_STD_PER_RAD)
    assert math.sqrt(m.var_tx) < (0.25 if n_beams == 1081 else 0.5) * tx


def test_a_straight_corridor_leaves_the_forward_motion_unobserved():
    a, _ = _points(CORRIDOR, (0.0, 0.0, 0.0))
    b, _ = _points(CORRIDOR, (0.08, 0.0, 0.0))
    m = match_scans(a, b, (0.0, 0.0, 0.0))
    assert m.valid  # the walls do tell ty and phi ...
    assert abs(m.ty) < 1e-3 and abs(m.phi) < 1e-3
    assert math.sqrt(m.var_tx) > 1.0  # ... but nothing of tx: its variance is the (weak) prior's


def test_unusable_inputs_give_no_motion():
    a, _ = _points(ROOM, (0.0, 0.0, 0.0))
    few = ScanPoints(a.x[:10], a.y[:10], a.angles[:10], a.increment, a.lidar_x, a.lidar_y)
    assert not match_scans(a, few, (0.0, 0.0, 0.0)).valid
    assert not match_scans(few, a, (0.0, 0.0, 0.0)).valid
    assert not match_scans(a, a, (math.nan, 0.0, 0.0)).valid
    flat = ScanPoints(a.x, a.y, a.angles, 0.0, a.lidar_x, a.lidar_y)
    assert not match_scans(flat, a, (0.0, 0.0, 0.0)).valid
    # returns that have nothing to do with the last scan's (another place altogether): no match kept
    far = ScanPoints(a.x + 20.0, a.y + 20.0, a.angles, a.increment, a.lidar_x, a.lidar_y)
    assert not match_scans(a, far, (0.0, 0.0, 0.0)).valid
    assert not NO_MOTION.valid


def test_the_filter_takes_a_measurement_by_its_variance_and_weighs_outliers_down():
    f = SpeedFilter()
    assert f.speed == 0.0 and f.variance == START_STD**2  # at rest, but unsure of it
    good = ScanMotion(0.075, 0.0, 0.0, 0.003**2, 500)
    v = f.step(0.0, 0.0, 0.025, good, VEH)
    assert v == pytest.approx(3.0, abs=0.05) and f.corrected  # the start's doubt: the scans decide
    for _ in range(20):
        v = f.step(v, v * 0.025, 0.025, good, VEH)
    assert v == pytest.approx(3.0, abs=0.01) and f.variance < 0.1
    # sure by now: one match that claims 1 m/s more, as sure of itself, moves the speed little (Huber weight)
    p = f.variance + PROCESS_NOISE * 0.025
    plain = p / (p + 0.003**2 / 0.025**2) * 1.0  # what a plain Kalman update would move it by [m/s]
    v2 = f.step(v, v * 0.025, 0.025, ScanMotion(0.1, 0.0, 0.0, 0.003**2, 500), VEH)
    assert 0.0 < v2 - v < 0.5 * plain and f.corrected
    # an unobserved forward motion leaves the model's speed as it is
    v3 = f.step(2.9, 2.9 * 0.025, 0.025, ScanMotion(0.0, 0.0, 0.0, 10.0, 500), VEH)
    assert v3 == pytest.approx(2.9, abs=1e-3)
    v4 = f.step(2.9, 2.9 * 0.025, 0.025, NO_MOTION, VEH)
    assert v4 == 2.9 and not f.corrected
    f.measured(1.2)
    assert f.speed == 1.2 and f.variance == 0.0
    f.reset()
    assert f.speed == 0.0 and f.variance == START_STD**2


def test_a_model_wrong_for_good_is_pulled_back_by_the_scans():
    """Odometry said 2 m/s and stopped; the car really drives at 1 m/s (the drive holds its own speed, the model
    keeps 2). Every match disagrees by 1 m/s, far beyond the filter's doubt: the Huber weight still lets the scans
    pull the speed to theirs within half a second, where a hard gate would hold the model's for ever."""
    f = SpeedFilter()
    f.measured(2.0)
    v = 2.0
    at_1_m_s = ScanMotion(0.025, 0.0, 0.0, 0.003**2, 500)
    for _ in range(20):
        v = f.step(v, v * 0.025, 0.025, at_1_m_s, VEH)
    assert v == pytest.approx(1.0, abs=0.1)


def _drive_open_loop(world, speed, steps, *, odometry=False, n_beams=1081):
    """A car driven at a constant speed [m/s] straight along x by someone else (teleop: `applied` tells the
    follower), the follower started while it already moves. Returns the speed estimates."""
    f = WallFollower(FollowerConfig(controller="pd", velocity=2.0, side=-1))
    pose = np.array([-3.0, 0.0, 0.0])
    out = []
    for k in range(steps):
        _, (r, a0, inc) = _points(world, tuple(pose), n_beams)
        f.step(r, a0, inc, 0.025 * k, speed=speed if odometry else None)
        f.applied(speed, 0.0)
        out.append(f.speed_estimate)
        pose = arc_step(pose, speed, 0.0, 0.025, VEH.wheelbase)
    return np.array(out)


@pytest.mark.parametrize("n_beams", [1081, 100])
def test_a_follower_started_on_a_moving_car_finds_its_speed_from_the_scans(n_beams):
    """The drive model alone starts at rest and would need a second to reach 3 m/s at 3 m/s^2 (0.3 m/s after
    0.1 s); the scans tell the motion within a few scans, and the estimate holds it (1081 and 100 beams)."""
    v = _drive_open_loop(ROOM, 3.0, 40, n_beams=n_beams)
    assert v[0] == 0.0  # nothing to match yet: the model's rest
    settle = 5 if n_beams == 1081 else 15
    assert np.all(np.abs(v[settle:] - 3.0) < (0.1 if n_beams == 1081 else 0.5))


def test_in_a_straight_corridor_the_estimate_is_the_drive_model():
    """Nothing along x to match: the estimate follows the commands as the model does (0.075 m/s per scan)."""
    v = _drive_open_loop(CORRIDOR, 3.0, 10)
    expected = [0.0]
    for _ in range(9):
        expected.append(min(3.0, expected[-1] + VEH.max_accel * 0.025))
    # the first command acts one delay late; allow for that and for what little the scans add
    assert np.all(np.abs(v - np.array(expected)) <= VEH.max_accel * 0.025 + 0.02)


def test_with_odometry_the_scans_are_not_matched():
    v = _drive_open_loop(ROOM, 3.0, 5, odometry=True)
    np.testing.assert_array_equal(v, 3.0)


def test_stamps_too_close_to_tell_a_speed_are_not_matched():
    """Two scans 5e-324 s apart (a clock that repeats, a denormal): no division by the span, the model's speed."""
    f = SpeedFilter()
    good = ScanMotion(0.075, 0.0, 0.0, 0.003**2, 500)
    assert f.step(1.0, 0.0, 5e-324, good, VEH) == 1.0 and not f.corrected
    g = WallFollower(FollowerConfig(controller="pd", velocity=2.0, side=-1))
    _, (r, a0, inc) = _points(ROOM, (0.0, 0.0, 0.0))
    for t in (0.0, 5e-324, 1e-9, 0.025):
        cmd = g.step(r, a0, inc, t)
        assert math.isfinite(g.speed_estimate) and cmd.speed > 0.0
