import math

import numpy as np
import pytest

from mpc_wall import DriveCommand, FollowerConfig, FrontTurnConfig, PDGains, SeekConfig, WallFollower
from mpc_wall.models import VehicleParams
from tests.scans import beam_angles, corner_scan, ray_to_line, wall_scan

MAX_STEER = VehicleParams().max_steering_angle


def pd_follower(side, velocity=1.0, desired=1.0, **kw):
    return WallFollower(FollowerConfig(side=side, velocity=velocity, desired_distance=desired, controller="pd", **kw))


def step_wall(follower, distance, wall_angle=0.0, n=1081):
    """One scan of a straight wall, the car driving at its configured velocity (measured speed given)."""
    angles, a0, inc = beam_angles(n)
    r = wall_scan(angles, distance, wall_angle, follower.config.side)
    return follower.step(r, a0, inc, 0.0, speed=follower.config.velocity)


def test_library_api_as_documented():
    cfg = FollowerConfig(side=-1, velocity=2.0, desired_distance=1.0, controller="pd", vehicle=VehicleParams())
    cmd = WallFollower(cfg).step(*_straight(-1, 1.0), 0.0)
    assert isinstance(cmd, DriveCommand)
    assert cmd.source == "pd"
    assert cmd.speed == 2.0
    assert cmd.distance_error == pytest.approx(0.0, abs=1e-9)
    assert cmd.steering_angle == pytest.approx(0.0, abs=1e-9)


def _straight(side, d, n=1081):
    angles, a0, inc = beam_angles(n)
    return wall_scan(angles, d, 0.0, side), a0, inc


@pytest.mark.parametrize("side", [-1, 1])
def test_pd_steers_toward_a_far_wall_and_away_from_a_near_one(side):
    f = pd_follower(side)
    far = step_wall(f, 1.2)
    near = step_wall(f, 0.8)
    # positive steering turns left; the wall is on the left for side +1
    assert np.sign(far.steering_angle) == side
    assert np.sign(near.steering_angle) == -side
    # proportional part, hand computed: kp * e = 2 * 0.2 = 0.4 -> clipped to the limit
    assert abs(far.steering_angle) == pytest.approx(min(0.4, MAX_STEER))
    small = step_wall(f, 1.05)
    assert small.steering_angle == pytest.approx(side * 2.0 * 0.05, abs=1e-6)


@pytest.mark.parametrize("side", [-1, 1])
def test_pd_derivative_damps_approach(side):
    """Parallel at the right distance but heading towards the wall: the D term steers away."""
    f = pd_follower(side, velocity=1.0)
    # the wall direction rotated by -side * 5 deg converges on the car's path
    cmd = step_wall(f, 1.0, wall_angle=-side * math.radians(5.0))
    est = cmd.wall
    assert est.distance_rate(1.0) < 0.0
    expected = side * (2.0 * 0.0 + 1.0 * est.distance_rate(1.0))
    assert cmd.steering_angle == pytest.approx(expected, abs=1e-6)
    assert np.sign(cmd.steering_angle) == -side


def test_pd_gains_scale_the_law():
    f = WallFollower(FollowerConfig(side=-1, velocity=1.0, desired_distance=1.0, controller="pd",
                                    pd=PDGains(kp=1.0, kd=0.0)))
    cmd = step_wall(f, 1.1)
    assert cmd.steering_angle == pytest.approx(-0.1, abs=1e-6)


@pytest.mark.parametrize("side", [-1, 1])
def test_front_turn_triggers_at_the_documented_distance(side):
    v, d = 1.0, 0.5
    ft = FrontTurnConfig()
    trigger = ft.c_v * v + ft.c_d * d  # 1.45 m
    f = pd_follower(side, velocity=v, desired=d)
    angles, a0, inc = beam_angles(1081)
    just_inside = corner_scan(angles, d, trigger - 0.02, side)
    just_outside = corner_scan(angles, d, trigger + 0.02, side)
    cmd_in = f.step(just_inside, a0, inc, 0.0, speed=v)
    cmd_out = f.step(just_outside, a0, inc, 0.0, speed=v)
    assert cmd_in.source == "front_turn"
    assert cmd_in.steering_angle == pytest.approx(-side * MAX_STEER)  # away from the followed wall
    assert cmd_out.source == "pd"


def test_front_turn_can_be_disabled():
    f = pd_follower(-1, velocity=1.0, desired=0.5, front_turn=FrontTurnConfig(enabled=False))
    angles, a0, inc = beam_angles(1081)
    cmd = f.step(corner_scan(angles, 0.5, 0.8, -1), a0, inc, 0.0)
    assert cmd.source == "pd"


@pytest.mark.parametrize("side", [-1, 1])
def test_no_wall_seeks_toward_the_followed_side_slowly(side):
    f = pd_follower(side, velocity=2.0)
    angles, a0, inc = beam_angles(1081)
    r = wall_scan(angles, 1.0, 0.0, -side)  # only the opposite wall is visible
    cmd = f.step(r, a0, inc, 0.0)
    assert cmd.source == "no_wall"
    assert np.sign(cmd.steering_angle) == side
    kappa = SeekConfig().curvature
    assert cmd.steering_angle == pytest.approx(side * math.atan(0.325 * kappa))
    assert cmd.speed == pytest.approx(2.0 * SeekConfig().speed_factor)


def _bad_scans():
    n = 100
    angles, a0, inc = beam_angles(n)
    good = wall_scan(angles, 1.0, 0.0, -1)
    return [
        ("empty", [], a0, inc, "invalid_scan"),
        ("all_nan", np.full(n, np.nan), a0, inc, "no_returns"),
        ("all_inf", np.full(n, np.inf), a0, inc, "no_returns"),
        ("all_neg_inf", np.full(n, -np.inf), a0, inc, "no_returns"),
        ("all_zero", np.zeros(n), a0, inc, "no_returns"),
        ("nan_angle_min", good, math.nan, inc, "invalid_scan"),
        ("zero_increment", good, a0, 0.0, "invalid_scan"),
        ("inf_increment", good, a0, math.inf, "invalid_scan"),
        ("too_wide", good, a0, 0.5, "invalid_scan"),
        ("strings", ["x"] * n, a0, inc, "invalid_scan"),
        ("2d", np.ones((10, 10)), a0, inc, "invalid_scan"),
        ("none", None, a0, inc, "invalid_scan"),
    ]


@pytest.mark.parametrize(("name", "ranges", "a0", "inc", "source"), _bad_scans(), ids=[b[0] for b in _bad_scans()])
@pytest.mark.parametrize("side", [-1, 1])
def test_bad_scans_give_a_finite_stop(name, ranges, a0, inc, source, side):
    f = pd_follower(side, velocity=2.0)
    f.step(*_straight(side, 1.2), 0.0)  # a previous steering command
    cmd = f.step(ranges, a0, inc, 1.0)
    assert cmd.source == source
    assert cmd.speed == 0.0
    assert math.isfinite(cmd.steering_angle)
    assert abs(cmd.steering_angle) <= MAX_STEER


def test_inconsistent_angle_max_is_rejected():
    f = pd_follower(-1)
    r, a0, inc = _straight(-1, 1.0)
    cmd = f.step(r, a0, inc, 0.0, angle_max=a0 + inc * (len(r) - 1) + 0.3)
    assert (cmd.source, cmd.speed) == ("invalid_scan", 0.0)


def test_nan_stamp_and_partial_dropouts_still_follow():
    f = pd_follower(-1)
    r, a0, inc = _straight(-1, 1.0)
    r = r.copy()
    r[::3] = np.nan
    r[1::7] = -np.inf
    cmd = f.step(r, a0, inc, math.nan)
    assert cmd.source == "pd"
    assert cmd.stamp == 0.0
    assert cmd.distance_error == pytest.approx(0.0, abs=1e-6)


def test_float32_ranges_accepted():
    f = pd_follower(1)
    r, a0, inc = _straight(1, 0.9)
    cmd = f.step(r.astype(np.float32), np.float32(a0), np.float32(inc), 0.0)
    assert cmd.source == "pd"
    assert cmd.distance_error == pytest.approx(-0.1, abs=1e-3)


def test_wall_at_an_angle_ahead_is_a_wall_for_the_robust_fit():
    """A step wall seen from before the step: the dominant line is the near section."""
    f = pd_follower(-1, desired=0.8)
    angles, a0, inc = beam_angles(1081)
    near = ray_to_line(angles, 0.0, -1.0, 0.8)
    r = near.copy()
    x = np.where(np.isfinite(near), near, 0.0) * np.cos(angles)
    ahead = x > 1.0
    r[ahead] = ray_to_line(angles[ahead], 0.0, -1.0, 0.5)  # section sticking out ahead
    cmd = f.step(r, a0, inc, 0.0)
    assert cmd.wall.valid
    assert cmd.wall.distance == pytest.approx(0.8, abs=0.01)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(side=0), "side"),
        (dict(side=2), "side"),
        (dict(side=True), "side"),
        (dict(side="left"), "side"),
        (dict(velocity=-0.1), "velocity"),
        (dict(velocity=4.5), "velocity"),
        (dict(velocity=math.nan), "velocity"),
        (dict(desired_distance=0.0), "desired_distance"),
        (dict(desired_distance=-1.0), "desired_distance"),
        (dict(desired_distance=math.inf), "desired_distance"),
        (dict(controller="lqr"), "controller"),
        (dict(vehicle="mit"), "vehicle"),
        (dict(pd="fast"), "pd"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FollowerConfig(**kwargs)


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: PDGains(kp=math.nan), "kp"),
        (lambda: PDGains(kd=math.inf), "kd"),
        (lambda: PDGains(kp=-1.0), "kp"),
        (lambda: FrontTurnConfig(c_v=math.nan), "c_v"),
        (lambda: FrontTurnConfig(half_angle=0.0), "half_angle"),
        (lambda: FrontTurnConfig(enabled=1), "enabled"),
        (lambda: SeekConfig(speed_factor=1.5), "speed_factor"),
        (lambda: SeekConfig(curvature=-1.0), "curvature"),
    ],
)
def test_bad_sub_configs(factory, field):
    with pytest.raises(ValueError, match=field):
        factory()


def test_config_is_frozen():
    cfg = FollowerConfig()
    with pytest.raises(AttributeError):
        cfg.velocity = 3.0  # type: ignore[misc]


@pytest.mark.parametrize("side", [-1, 1])
def test_outside_corner_curves_towards_the_lost_wall_not_away(side):
    """The followed wall has ended (a corridor bending towards the followed side) and the far wall of
    the new corridor is straight ahead, inside the front-turn distance: seek towards the side."""
    f = pd_follower(side, velocity=1.0, desired=0.5)
    angles, a0, inc = beam_angles(1081)
    r = ray_to_line(angles, 1.0, 0.0, 1.0)  # wall 1 m ahead, nothing on the followed side
    r = np.minimum(r, ray_to_line(angles, 0.0, -float(side), 1.5))  # the opposite wall
    cmd = f.step(r, a0, inc, 0.0)
    assert cmd.source == "no_wall"
    assert np.sign(cmd.steering_angle) == side


# -- the speed estimate without odometry -------------------------------------------------
def _corridor_scan(n: int = 100):
    from tests.scans import beam_angles, wall_scan

    angles, a0, inc = beam_angles(n)
    return np.minimum(wall_scan(angles, 1.0, 0.0, -1), wall_scan(angles, 1.5, 0.0, 1)), a0, inc


@pytest.mark.parametrize("controller", ["pd", "mpc"])
def test_without_measured_speed_the_estimate_follows_the_commands_through_the_actuator_limits(controller):
    cfg = FollowerConfig(controller=controller, velocity=2.0, side=-1)
    f = WallFollower(cfg)
    r, a0, inc = _corridor_scan()
    veh = cfg.vehicle
    prev_v, prev_cmd = 0.0, 0.0
    for k in range(60):  # 1.5 s at 40 Hz
        cmd = f.step(r, a0, inc, 10.0 + 0.025 * k)
        v = f.speed_estimate
        if k == 0:
            assert v == 0.0  # a car starts at rest, never at the configured velocity
        else:
            assert v - prev_v <= veh.max_accel * 0.025 + 1e-12  # never faster than the drive can accelerate
            assert v <= max(prev_cmd, prev_v) + 1e-12  # ... nor beyond what was commanded
        prev_v, prev_cmd = v, cmd.speed
    assert prev_v == pytest.approx(min(2.0, prev_cmd), abs=0.05)  # caught up with the commands
    # scans stop being usable: the commands are 0. Each command acts MPCConfig.delay after its scan (the drive's
    # latency): over the scan period after the first stop, the last drive command acts for the delay, the stop
    # for the rest; from the next scan on the estimate brakes at max_decel over the whole period
    f.step(np.full(100, np.nan), a0, inc, 10.0 + 0.025 * 60)
    prev_v = f.speed_estimate
    delay = cfg.mpc.delay
    assert 0.0 < delay < 0.025
    rate = veh.max_accel if prev_cmd >= prev_v else -veh.max_decel
    v_delay = min(prev_cmd, prev_v + rate * delay) if rate > 0 else max(prev_cmd, prev_v + rate * delay)
    f.step(np.full(100, np.nan), a0, inc, 10.0 + 0.025 * 61)
    assert f.speed_estimate == pytest.approx(max(0.0, v_delay - veh.max_decel * (0.025 - delay)), abs=1e-9)
    prev_v = f.speed_estimate
    for k in range(62, 65):
        f.step(np.full(100, np.nan), a0, inc, 10.0 + 0.025 * k)
        assert f.speed_estimate == pytest.approx(max(0.0, prev_v - veh.max_decel * 0.025), abs=1e-9)
        prev_v = f.speed_estimate


def test_a_measured_speed_overrides_the_estimate_and_missing_stamps_use_the_nominal_period():
    f = WallFollower(FollowerConfig(controller="pd", velocity=2.0))
    r, a0, inc = _corridor_scan()
    f.step(r, a0, inc, 0.0, speed=1.3)
    assert f.speed_estimate == pytest.approx(1.3)
    f.step(r, a0, inc, 0.0, speed=np.float32(0.7))
    assert f.speed_estimate == pytest.approx(0.7)
    for bad in (math.nan, "fast", True):
        before = f.speed_estimate
        f.step(r, a0, inc, 0.0, speed=bad)  # not a speed: the estimate goes on, from the commands
        assert abs(f.speed_estimate - before) <= f.config.vehicle.max_accel * 0.025 + 1e-12
    g = WallFollower(FollowerConfig(controller="pd", velocity=2.0))
    for _ in range(3):  # the same stamp every scan (a caller that passes none): one nominal period each
        g.step(r, a0, inc)
    assert g.speed_estimate > 0.0
    g.reset()
    assert g.speed_estimate == 0.0
    g.step(r, a0, inc)  # nothing of the commands before the reset is still on its way to the drive
    assert g.speed_estimate == 0.0


def test_the_estimate_follows_the_applied_speed_and_survives_a_rebuild():
    cfg = FollowerConfig(controller="pd", velocity=2.0)
    f = WallFollower(cfg)
    r, a0, inc = _corridor_scan()
    for k in range(40):  # ramp up to ~2 m/s from its own commands
        f.step(r, a0, inc, 0.025 * k)
    assert f.speed_estimate == pytest.approx(2.0, abs=1e-6)
    for k in range(40, 80):  # a safety stop holds the drive at 0: the estimate brakes although the law asks for 2
        f.step(r, a0, inc, 0.025 * k)
        f.applied(0.0)
    assert f.speed_estimate == 0.0
    for bad in (math.nan, "x", True):
        f.applied(bad)  # ignored
    f.step(r, a0, inc, 0.025 * 80)
    assert f.speed_estimate == 0.0
    for k in range(81, 121):  # its own commands again: back up to 2 m/s
        f.step(r, a0, inc, 0.025 * k)
    assert f.speed_estimate == pytest.approx(2.0, abs=1e-6)
    for k in range(121, 161):  # teleop backs the car up: the estimate follows the drive backwards (signed)
        f.step(r, a0, inc, 0.025 * k)
        f.applied(-1.0)
    assert f.speed_estimate == pytest.approx(-1.0)
    f.applied(1.0)
    for k in range(161, 201):  # and forwards again
        f.step(r, a0, inc, 0.025 * k)
        f.applied(1.0)
    assert f.speed_estimate == pytest.approx(1.0)
    g = WallFollower(cfg)
    f.applied(1.0)
    f.step(r, a0, inc, 0.025 * 201)
    g.inherit_speed(f)  # a follower rebuilt for new parameters keeps the moving car's speed
    assert g.speed_estimate == f.speed_estimate > 0.0


def test_commands_in_flight_survive_a_rebuild_and_a_new_delay():
    """A command acts MPCConfig.delay after its scan. With a delay longer than the scan period (0.06 s against
    0.025 s) commands are in flight across scans: a follower that inherits the speed inherits them, and a
    reconfigured delay keeps their times to act (it applies to the commands queued from then on)."""
    from dataclasses import replace

    cfg = FollowerConfig(controller="pd", velocity=2.0)
    cfg = replace(cfg, mpc=replace(cfg.mpc, delay=0.06))
    r, a0, inc = _corridor_scan()

    def ramped():
        f = WallFollower(cfg)
        for k in range(60):
            f.step(r, a0, inc, 0.025 * k)
        assert f.speed_estimate == pytest.approx(2.0, abs=1e-6)
        f.applied(0.0)  # a stop, given at stamp 59 x 0.025 s: it acts 0.06 s later
        return f

    f = ramped()
    f.step(r, a0, inc, 0.025 * 60)
    f.applied(0.0)
    g = WallFollower(cfg)
    g.inherit_speed(f)  # the stop is in flight (0.035 s to go), the next one about to be queued
    seen = []
    for k in range(61, 66):
        f.step(r, a0, inc, 0.025 * k)
        g.step(r, a0, inc, 0.025 * k)
        f.applied(0.0)
        g.applied(0.0)
        assert g.speed_estimate == f.speed_estimate
        seen.append(f.speed_estimate)
    # the stop acts from stamp 59 + 0.06 s: stamps 60 and 61 still at 2 m/s, stamp 62 braked for 0.015 s
    assert seen[0] == pytest.approx(2.0)
    assert seen[1] == pytest.approx(2.0 - 4.0 * 0.015)
    assert seen[2] == pytest.approx(2.0 - 4.0 * 0.04)
    h = ramped()
    h.step(r, a0, inc, 0.025 * 60)
    h.applied(0.0)
    h.reconfigure(replace(cfg, mpc=replace(cfg.mpc, delay=0.1)))  # a longer delay for the commands from now on
    h.step(r, a0, inc, 0.025 * 61)
    h.applied(0.0)
    assert h.speed_estimate == pytest.approx(2.0)
    h.step(r, a0, inc, 0.025 * 62)
    # the stop in flight keeps its time (stamp 59 + 0.06 s), not the new delay's (it would act at stamp 63)
    assert h.speed_estimate == pytest.approx(2.0 - 4.0 * 0.015)


def test_the_applied_steering_is_what_the_follower_holds_and_dead_reckons_with():
    """A safety stop may brake on another arc than the command's (SafetyVerdict.brake_steering): told so, the
    follower's "wheels now" is that angle (clipped to the limit); anything that is not a finite angle is ignored."""
    cfg = FollowerConfig(controller="pd", velocity=2.0)
    f = WallFollower(cfg)
    r, a0, inc = _corridor_scan()
    f.step(r, a0, inc, 0.0)
    f.applied(0.0, 0.2)
    assert f.step([], a0, inc, 0.025).steering_angle == pytest.approx(0.2)  # an unusable scan holds the wheels
    f.applied(0.0, 5.0)
    assert f.step([], a0, inc, 0.05).steering_angle == pytest.approx(cfg.vehicle.max_steering_angle)
    for bad in (math.nan, math.inf, "x", True, None):
        f.applied(0.0, bad)
        assert f.step([], a0, inc, 0.075).steering_angle == pytest.approx(cfg.vehicle.max_steering_angle), bad
    f.applied(0.0, -0.1)
    assert f.step([], a0, inc, 0.1).steering_angle == pytest.approx(-0.1)


def test_the_scan_given_to_the_trackers_look_through_marks_free_and_unknown_beams():
    from mpc_wall.follower import _beams

    a, r = _beams([1.0, 40.0, math.inf, math.nan, 0.0, -math.inf, 0.05, 3.0], -1.0, 0.25, 0.1, 30.0)
    np.testing.assert_allclose(a, -1.0 + 0.25 * np.arange(8))
    assert r[0] == 1.0 and r[7] == 3.0
    assert r[1] == math.inf and r[2] == math.inf  # nothing within range_max: free, a beam that sees through
    assert np.all(np.isnan(r[3:7]))  # NaN, <= 0, below range_min: tells nothing
    assert _beams([1.0, 2.0], 0.0, 0.1, 0.0, math.inf)[1].tolist() == [1.0, 2.0]
    np.testing.assert_allclose(_beams([1.0, 2.0, 3.0], 1.0, -0.5, 0.0, math.inf)[0], [1.0, 0.5, 0.0])  # clockwise
    assert _beams([[1.0, "x"]], 0.0, 0.1, 0.0, math.inf) is None
    assert _beams([1.0], 0.0, 0.1, 0.0, 10 ** 400) is None


@pytest.mark.parametrize("limits", [dict(range_max=0.0), dict(range_max=math.nan), dict(range_max=None, range_min=None),
                                    dict(range_max=10 ** 400), dict(range_max="x", range_min="y")])
def test_a_scan_with_unset_or_bad_range_limits_is_followed_like_one_without(limits):
    # the LaserScan's range_max left at 0 (its default), NaN, huge or not a number: no limit but perception's; the
    # follower never raises and answers exactly as it does to the same scan without limits
    angles, a0, inc = beam_angles(1081)
    r = np.minimum(ray_to_line(angles, 0.0, 1.0, 0.8), 40.0)
    r[::7] = math.inf  # beams without a return
    cfg = FollowerConfig(controller="mpc", side=1, desired_distance=0.8, velocity=1.0)
    a, b = WallFollower(cfg), WallFollower(cfg)
    for k in range(4):
        ca = a.step(r, a0, inc, stamp=0.025 * k, speed=1.0, **limits)
        cb = b.step(r, a0, inc, stamp=0.025 * k, speed=1.0)
        assert (ca.steering_angle, ca.speed, ca.source) == (cb.steering_angle, cb.speed, cb.source)
    assert ca.source == "mpc"


def test_numpy_stamps_are_stamps_and_anything_else_is_none():
    """np.float32 / np.int64 stamps (a bag read with numpy) time the speed estimate as Python floats do; a bool, a
    string or a non-finite stamp counts as missing (the nominal period)."""
    from mpc_wall.follower import NOMINAL_SCAN_PERIOD, _stamp

    assert _stamp(np.float32(1.5)) == 1.5 and _stamp(np.int64(2)) == 2.0 and _stamp(3) == 3.0
    for bad in (True, "1.0", None, math.nan, math.inf, np.float64(-math.inf), 10**400, np.timedelta64(5, "s"),
                np.timedelta64(5, "ns"), np.datetime64("2026-12-25")):
        assert math.isnan(_stamp(bad)), bad
    r, a0, inc = _corridor_scan()
    speeds = {}
    for kind in (float, np.float32, lambda t: True):
        f = WallFollower(FollowerConfig(controller="pd", velocity=2.0, side=-1))
        for k in range(9):
            f.step(r, a0, inc, kind(0.25 * k))  # 0.25 s apart (exact in float32)
        speeds[kind] = f.speed_estimate
    vals = list(speeds.values())
    assert vals[0] == vals[1]  # numpy stamps: the same 0.25 s spans
    assert vals[2] < vals[0]   # no stamps: nominal 0.025 s spans, so less time to speed up in
    assert NOMINAL_SCAN_PERIOD < 0.25
