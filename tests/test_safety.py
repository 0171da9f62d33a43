import math

import numpy as np
import pytest

from mpc_wall.models import VehicleParams
from mpc_wall.safety import SafetyConfig, SafetyMonitor, StoppingDistance, check_scan
from tests.scans import beam_angles, ray_to_line

CAR = VehicleParams()
BUMPER_FROM_LIDAR = CAR.front_overhang - CAR.lidar_x  # 0.175 m


@pytest.mark.parametrize(("v", "expected"), [(0.0, 0.3), (0.3, 0.3), (0.6, 0.3), (1.0, 0.5), (2.0, 1.0), (4.0, 2.0)])
def test_seed_stopping_distance(v, expected):
    assert StoppingDistance(model="seed").distance(v) == pytest.approx(expected)


def test_default_is_the_physics_model_close_to_the_seed_where_it_was_measured():
    default, seed = StoppingDistance(), StoppingDistance(model="seed")
    assert default.model == "physics"
    for v in (0.5, 1.0, 2.0):
        assert abs(default.distance(v) - seed.distance(v)) <= 0.2
    # beyond the report's speeds the seed's line is shorter than reacting (0.045 s) + braking at 4 m/s^2
    need = 0.045 * 4.0 + 4.0**2 / (2 * CAR.max_decel)
    assert seed.distance(4.0) < need < default.distance(4.0)


@pytest.mark.parametrize("v", [0.0, 0.5, 1.0, 2.0, 4.0])
def test_physics_stopping_distance(v):
    m = StoppingDistance(model="physics", d0=0.1, reaction_time=0.2, brake_decel=2.5)
    assert m.distance(v) == pytest.approx(0.1 + 0.2 * v + v * v / 5.0)
    h = 1e-6
    assert m.slope(v + 1.0) == pytest.approx((m.distance(v + 1.0 + h) - m.distance(v + 1.0 - h)) / (2 * h), rel=1e-5)


def test_seed_slope_is_zero_on_the_floor():
    m = StoppingDistance(model="seed")
    assert m.slope(0.2) == 0.0
    assert m.slope(2.0) == 0.5


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [(dict(model="magic"), "model"), (dict(min_distance=-0.1), "min_distance"), (dict(time_gain=math.nan), "time_gain"),
     (dict(brake_decel=0.0), "brake_decel"), (dict(reaction_time="1"), "reaction_time")],
)
def test_bad_stopping_config(kwargs, field):
    with pytest.raises(ValueError, match=field):
        StoppingDistance(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [(dict(side_distance=-1.0), "side_distance"), (dict(blind_fraction=0.0), "blind_fraction"),
     (dict(release_time=math.inf), "release_time"), (dict(stopping=1.0), "stopping")],
)
def test_bad_safety_config(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SafetyConfig(**kwargs)


def obstacle_ahead(clearance, n=1081):
    """A wall across the path, `clearance` [m] ahead of the front bumper."""
    angles, _, _ = beam_angles(n)
    return ray_to_line(angles, 1.0, 0.0, BUMPER_FROM_LIDAR + clearance), angles


def test_velocity_dependent_same_obstacle():
    """0.7 m ahead: inside the 2 m/s stopping distance (1.17 m), outside the 0.3 m/s one (0.26 m)."""
    r, a = obstacle_ahead(0.7)
    fast = check_scan(r, a, 2.0, CAR, SafetyConfig())
    slow = check_scan(r, a, 0.3, CAR, SafetyConfig())
    assert fast.stop and fast.reason == "front"
    assert fast.front_clearance == pytest.approx(0.7)
    assert fast.stopping_distance == pytest.approx(0.2 + 0.15 * 2.0 + 4.0 / 6.0)
    assert not slow.stop and slow.reason == "clear"


@pytest.mark.parametrize("v", [0.5, 1.0, 2.0, 3.0, 4.0])
def test_front_stop_threshold_at_each_speed(v):
    d = SafetyConfig().stopping.distance(v)
    r_in, a = obstacle_ahead(d - 0.01)
    r_out, _ = obstacle_ahead(d + 0.01)
    assert check_scan(r_in, a, v, CAR, SafetyConfig()).stop
    assert not check_scan(r_out, a, v, CAR, SafetyConfig()).stop


def test_obstacle_beside_the_path_does_not_stop_but_side_intrusion_does():
    angles, _, _ = beam_angles(1081)
    # a post 0.3 m to the right of the centre line, 0.5 m ahead of the LiDAR: outside the front zone
    r = np.full(angles.shape, np.inf)
    post = np.abs(angles - math.atan2(-0.3, 0.5)) < 0.01
    r[post] = math.hypot(0.5, 0.3)
    v = check_scan(r, angles, 2.0, CAR, SafetyConfig())
    assert not v.stop
    # someone beside the car, 3 cm from the body
    r2 = ray_to_line(angles, 0.0, 1.0, CAR.width / 2 + 0.03)
    x_rear = CAR.lidar_x + np.where(np.isfinite(r2), r2, 0.0) * np.cos(angles)
    r2[(x_rear > CAR.front_overhang) | (x_rear < 0.0)] = np.inf  # a person 0.45 m long, beside the body
    side = check_scan(r2, angles, 0.5, CAR, SafetyConfig())
    assert side.stop and side.reason == "side"
    assert side.side_clearance == pytest.approx(0.03, abs=1e-9)


def test_following_a_wall_at_the_desired_distance_is_clear():
    angles, _, _ = beam_angles(1081)
    r = ray_to_line(angles, 0.0, -1.0, 0.5)
    assert not check_scan(r, angles, 2.0, CAR, SafetyConfig()).stop


def test_rep117_semantics():
    angles, _, _ = beam_angles(1081)
    free = np.full(angles.shape, np.inf)
    assert not check_scan(free, angles, 2.0, CAR, SafetyConfig()).stop  # +inf: nothing there
    too_close = free.copy()
    too_close[540] = -np.inf  # straight ahead, closer than range_min
    assert check_scan(too_close, angles, 0.5, CAR, SafetyConfig()).reason == "too_close"
    blind = np.full(angles.shape, np.nan)
    assert check_scan(blind, angles, 0.5, CAR, SafetyConfig()).reason == "blind"


@pytest.mark.parametrize(
    ("ranges", "angles"),
    [([], []), ([1.0, 2.0], [0.0]), ([1.0], [math.nan]), ("abc", [0.0, 1.0, 2.0]), (None, None)],
)
def test_invalid_scan_stops(ranges, angles):
    v = check_scan(ranges, angles, 1.0, CAR, SafetyConfig())
    assert v.stop and v.reason == "invalid_scan"


def test_nan_speed_is_treated_as_top_speed():
    r, a = obstacle_ahead(1.5)  # clear at 2 m/s (1.17 m), not at 4 m/s (3.47 m)
    assert not check_scan(r, a, 2.0, CAR, SafetyConfig()).stop
    assert check_scan(r, a, math.nan, CAR, SafetyConfig()).stop


def test_contact_inside_footprint():
    angles, _, _ = beam_angles(1081)
    r = np.full(angles.shape, np.inf)
    r[540] = 0.1  # 0.1 m ahead of the LiDAR, still over the body
    assert check_scan(r, angles, 0.0, CAR, SafetyConfig()).reason == "contact"


def test_monitor_hysteresis_releases_only_after_clear_for_release_time():
    mon = SafetyMonitor(CAR, SafetyConfig(stopping=StoppingDistance(model="seed"), release_margin=0.1,
                                          release_time=0.2))
    close, a = obstacle_ahead(0.8)
    v = mon.check(close, a, 2.0, 0.0)
    assert v.stop and mon.stopped
    # car now stopped: 0.8 m is clear at 0 m/s, but the stop holds (needs d(2 m/s) + 0.1 = 1.1 m)
    held = mon.check(close, a, 0.0, 0.1)
    assert held.stop and held.reason == "hold"
    far, _ = obstacle_ahead(1.2)
    assert mon.check(far, a, 0.0, 0.2).stop  # clear since 0.2
    assert mon.check(far, a, 0.0, 0.3).stop  # 0.1 s clear
    released = mon.check(far, a, 0.0, 0.45)  # 0.25 s clear
    assert not released.stop and not mon.stopped


def _right_wall(angles, body_clearance):
    """A wall along the right side, `body_clearance` [m] from the body."""
    return ray_to_line(angles, 0.0, -1.0, CAR.width / 2 + body_clearance - CAR.lidar_y)


def test_a_front_stop_beside_a_close_wall_releases_without_the_side_margin():
    # following a wall 0.10 m from the body (d = 0.25 m): inside side_distance + release_margin (0.15 m) but
    # outside side_distance (0.05 m). A front stop (a noise spike, a person crossing) must release once the
    # front is clear: the side zone did not trigger it (the car stood there for good before).
    cfg = SafetyConfig(release_time=0.2)
    mon = SafetyMonitor(CAR, cfg)
    close, a = obstacle_ahead(0.5)
    wall = _right_wall(a, 0.10)
    assert not check_scan(wall, a, 1.0, CAR, cfg).stop
    assert mon.check(np.minimum(close, wall), a, 1.0, 0.0).reason == "front"
    assert mon.check(wall, a, 0.0, 0.1).stop  # clear since 0.1: held for release_time
    assert mon.check(wall, a, 0.0, 0.2).stop
    assert not mon.check(wall, a, 0.0, 0.35).stop and not mon.stopped


def _beside(angles, body_clearance):
    """Someone standing beside the body (only along it, not ahead), `body_clearance` [m] from it."""
    r = _right_wall(angles, body_clearance)
    x_rear = CAR.lidar_x + np.where(np.isfinite(r), r, 0.0) * np.cos(angles)
    r[(x_rear > CAR.front_overhang) | (x_rear < 0.0)] = np.inf
    return r


@pytest.mark.parametrize("approach_speed", [0.2, 0.5, 1.0])
def test_a_side_stop_needs_the_side_margin_to_release(approach_speed):
    # someone walks up to the side of the car (40 Hz scans) and stops the car at 0.05 m from the body; a moment
    # before they were farther away, so the release needs side_distance + release_margin (0.15 m), not the
    # clearance of the last clear scan (just above 0.05 m)
    cfg = SafetyConfig(release_time=0.2)
    mon = SafetyMonitor(CAR, cfg)
    a = beam_angles(1081)[0]
    t, c = 0.0, 0.30
    while not mon.check(_beside(a, c), a, 0.5, t).stop:
        t, c = t + 0.025, c - approach_speed * 0.025
    assert mon.check(_beside(a, c), a, 0.5, t).reason in ("side", "hold")
    for clearance in (0.06, 0.10, 0.13):  # clear of side_distance, not of side_distance + release_margin
        assert not check_scan(_beside(a, clearance), a, 0.0, CAR, cfg).stop
        for _ in range(12):
            t += 0.025
            assert mon.check(_beside(a, clearance), a, 0.0, t).reason == "hold", (clearance, t)
    assert _hold_time(mon, _beside(a, 0.16), a, t + 0.025) == pytest.approx(0.2, abs=0.03)


def test_a_side_only_stop_needs_no_front_margin():
    # a side stop with a wall 0.6 m ahead: d(0.5 m/s) + release_margin would be 0.42 m, but the front zone did not
    # stop the car: once the side is clear the car may go (the front is checked on every scan anyway)
    cfg = SafetyConfig(release_time=0.2)
    mon = SafetyMonitor(CAR, cfg)
    ahead, a = obstacle_ahead(0.35)
    assert not check_scan(ahead, a, 0.0, CAR, cfg).stop
    assert mon.check(np.minimum(ahead, _beside(a, 0.03)), a, 0.5, 0.0).reason == "side"
    assert mon.check(ahead, a, 0.0, 0.1).stop
    assert not mon.check(ahead, a, 0.0, 0.35).stop


def _object_at(scan, angles, bearing, rng, width=0.02):
    """`scan` with an object `width` [m] wide at range `rng` [m] and `bearing` [rad] from the LiDAR: every beam
    within atan(width / (2 rng)) of the bearing returns rng (a real object, as wide as the issue's pole)."""
    out = scan.copy()
    out[np.abs(angles - bearing) <= math.atan(width / (2.0 * rng))] = rng
    return out


def test_a_short_intrusion_beside_the_body_does_not_hold_a_car_that_follows_a_wall_closely():
    # d = 0.25 m: the body is 0.10 m from the wall. A 2 cm object for one scan inside the footprint (contact) or
    # beside it stops the car; the wall is where it was, so the stop releases after release_time (a stopped car
    # cannot gain side clearance: a fixed 0.15 m release clearance held it for good).
    cfg = SafetyConfig(release_time=0.2)
    a = beam_angles(1081)[0]
    wall = _right_wall(a, 0.10)
    for obj_range, reason in ((0.05, "contact"), (CAR.width / 2 + 0.02, "side")):
        mon = SafetyMonitor(CAR, cfg)
        assert not mon.check(wall, a, 1.0, 0.0).stop
        spiked = _object_at(wall, a, -math.pi / 2, obj_range)
        assert mon.check(spiked, a, 1.0, 0.025).reason == reason
        held = _hold_time(mon, wall, a, 0.05)
        assert held == pytest.approx(cfg.release_time, abs=0.03) and not mon.stopped
        # again on the next scan after the release: released again (the release scan saw the wall)
        t = 0.05 + held + 0.025
        assert mon.check(spiked, a, 0.0, t).stop
        assert _hold_time(mon, wall, a, t + 0.025) == pytest.approx(cfg.release_time, abs=0.03)
        # a person standing closer than the wall was stays a stop
        t += 1.0
        mon.check(spiked, a, 0.0, t)
        assert _hold_time(mon, _beside(a, 0.07), a, t + 0.025, limit=3.0) == math.inf


def _spike_beside(scan, angles):
    """A 2 cm object 0.02 m from the body's right side, beside the LiDAR (it stops the car at once)."""
    return _object_at(scan, angles, -math.pi / 2, CAR.width / 2 + 0.02)


def _hold_time(mon, scan, angles, t0, dt=0.025, limit=5.0):
    """Feed `scan` from t0 [s] every dt until the stop releases -> how long it was held [s] (inf: > limit)."""
    t = t0
    while t - t0 <= limit:
        if not mon.check(scan, angles, 0.0, t).stop:
            return t - t0
        t += dt
    return math.inf


@pytest.mark.parametrize("stamp_type", [float, np.float32, np.float64])
def test_only_the_last_second_before_a_stop_sets_the_side_bar(stamp_type):
    # open space beside the car (a doorway) 1.5 s before, then the wall at 0.10 m for 1.2 s, then a spike:
    # the doorway is older than SIDE_MEMORY, the bar is the wall's 0.10 m less SIDE_NOISE: released at once
    cfg = SafetyConfig(release_time=0.2)
    mon = SafetyMonitor(CAR, cfg)
    a = beam_angles(1081)[0]
    wall, door = _right_wall(a, 0.10), _right_wall(a, 1.0)
    t = 0.0
    for scan, duration in ((door, 0.3), (wall, 1.2)):
        for _ in range(int(round(duration / 0.025))):
            assert not mon.check(scan, a, 1.0, stamp_type(t)).stop
            t += 0.025
    assert mon.check(_spike_beside(wall, a), a, 1.0, stamp_type(t)).reason == "side"
    assert _hold_time(mon, wall, a, t + 0.025) == pytest.approx(cfg.release_time, abs=0.03)


def _drive(mon, scans_durations, angles, t=0.0, speed=1.0, noise=0.0, rng=None):
    """Feed clear scans (scan, duration [s]) at 40 Hz from t, optionally with Gaussian range noise [m] -> t."""
    for scan, duration in scans_durations:
        for _ in range(int(round(duration / 0.025))):
            assert not mon.check(_noisy(scan, noise, rng), angles, speed, t).stop
            t += 0.025
    return t


def _noisy(scan, noise, rng):
    return scan if noise == 0.0 else scan + rng.normal(0.0, noise, scan.shape)


def test_a_doorway_just_passed_does_not_set_the_side_bar():
    # the doorway is 0.3 s of the last second before the spike: the median is the wall's 0.10 m
    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.2))
    a = beam_angles(1081)[0]
    wall, door = _right_wall(a, 0.10), _right_wall(a, 1.0)
    t = _drive(mon, ((wall, 1.0), (door, 0.3), (wall, 0.5)), a)
    assert mon.check(_spike_beside(wall, a), a, 1.0, t).reason == "side"
    assert _hold_time(mon, wall, a, t + 0.025) == pytest.approx(0.2, abs=0.03)


def test_a_car_that_closed_on_the_wall_itself_is_released_after_the_patience_time():
    # converging on the wall at 0.05 m/s (0.15 -> 0.10 m in the last second): the bar is ~0.105 m, above the
    # 0.10 m it now has; nothing closes in while it stands: released after SIDE_PATIENCE (+ release_time)
    from mpc_wall.safety.monitor import SIDE_PATIENCE

    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.2))
    a = beam_angles(1081)[0]
    t = 0.0
    for k in range(41):
        assert not mon.check(_right_wall(a, 0.15 - 0.05 * k / 40), a, 1.0, t).stop
        t += 0.025
    wall = _right_wall(a, 0.10)
    assert mon.check(_spike_beside(wall, a), a, 1.0, t).reason == "side"
    held = _hold_time(mon, wall, a, t + 0.025)
    assert SIDE_PATIENCE + 0.2 - 1e-6 <= held <= SIDE_PATIENCE + 0.2 + 0.1


@pytest.mark.parametrize("noise", [0.01, 0.02])
def test_side_releases_work_with_range_noise(noise):
    # the real sensor: 1 cm noise on 1081 beams spreads the side clearance (a minimum over many beams) by ~2 cm
    # from scan to scan; the bar and the patience compare medians, so both releases still happen
    from mpc_wall.safety.monitor import SIDE_PATIENCE

    rng = np.random.default_rng(3)
    cfg = SafetyConfig(release_time=0.2)
    a = beam_angles(1081)[0]
    wall = _right_wall(a, 0.13)  # the noisy minimum stays above side_distance
    mon = SafetyMonitor(CAR, cfg)
    t = _drive(mon, ((wall, 1.0),), a, noise=noise, rng=rng)
    assert mon.check(_spike_beside(wall, a), a, 1.0, t).reason == "side"
    held = 0.0
    while mon.check(_noisy(wall, noise, rng), a, 0.0, t + held + 0.025).stop:
        held += 0.025
        assert held < 1.0, "the bar (the median before the stop) is not met in noise"
    # converging before the stop: only the patience releases it
    mon = SafetyMonitor(CAR, cfg)
    t = 0.0
    for k in range(41):
        assert not mon.check(_noisy(_right_wall(a, 0.18 - 0.05 * k / 40), noise, rng), a, 1.0, t).stop
        t += 0.025
    assert mon.check(_spike_beside(wall, a), a, 1.0, t).reason == "side"
    held = 0.0
    while mon.check(_noisy(wall, noise, rng), a, 0.0, t + held + 0.025).stop:
        held += 0.025
        assert held < SIDE_PATIENCE + 1.0, "the patience does not release in noise"
    assert held >= SIDE_PATIENCE


def test_someone_standing_beside_the_car_keeps_it_stopped():
    # a person runs up to the car's side and stops it; then they stay inside the release band (closer than
    # side_distance + release_margin = 0.15 m), first creeping closer at 1 cm/s, then standing still: held for as
    # long as they stand there (8 s; the patience is for walls only); they step back to 0.16 m: released
    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.2))
    a = beam_angles(1081)[0]
    t, c = 0.0, 0.60
    while not mon.check(_beside(a, c), a, 0.5, t).stop:
        t, c = t + 0.025, c - 1.0 * 0.025
    c = 0.14
    for k in range(320):  # 8 s
        t = t + 0.025
        c = c - 0.01 * 0.025 if k < 160 else c
        assert mon.check(_beside(a, c), a, 0.0, t).reason == "hold", (t, c)
    # the person who runs up is a moving object on a course to meet the car before it could stop: the stop comes
    # first from that ("mover"), with the side they are on; standing, they hold it by the side's rule
    assert mon.state == "stopped-side" and mon.causes == {"mover", "right"}
    assert _hold_time(mon, _beside(a, 0.16), a, t + 0.025) == pytest.approx(0.2, abs=0.03)


def test_a_side_intrusion_behind_a_front_stop_needs_the_side_margin():
    # check_scan names the front first; someone 0.02 m from the body while the front is blocked is a side stop too
    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.2))
    close, a = obstacle_ahead(0.3)
    v = mon.check(np.minimum(close, _beside(a, 0.02)), a, 1.0, 0.0)
    assert v.reason == "front" and v.side_clearance < 0.05
    far, _ = obstacle_ahead(3.0)
    scan = np.minimum(far, _beside(a, 0.06))  # front clear, the person 0.06 m away
    for k in range(1, 40):
        assert mon.check(scan, a, 0.0, 0.025 * k).stop


def test_a_frozen_stamp_does_not_grow_the_side_memory():
    mon = SafetyMonitor(CAR)
    a = beam_angles(100)[0]
    wall = _right_wall(a, 0.3)
    for _ in range(5000):
        mon.check(wall, a, 1.0, 12.5)
    assert len(mon._before["right"]._t) == 1
    for k in range(5000):
        mon.check(wall, a, 1.0, 12.5 + 0.025 * k)
    assert 40 <= len(mon._before["right"]._t) <= 42  # SIDE_MEMORY at 40 Hz


def _front_stop_clear_since_0_05():
    """A monitor (release_time 0.2 s) stopped at t = 0 by a wall 0.5 m ahead, clear since t = 0.05 s
    -> (monitor, the clear scan, beam angles)."""
    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.2))
    close, a = obstacle_ahead(0.5)
    far, _ = obstacle_ahead(3.0)
    assert mon.check(close, a, 1.0, 0.0).stop
    assert mon.check(close, a, 0.0, 0.025).stop
    assert mon.check(far, a, 0.0, 0.05).stop  # clear since 0.05
    return mon, far, a


def _feed(mon, scan, angles, t0, t1, dt=0.025):
    """Feed `scan` at 40 Hz from t0 to t1 [s] (inclusive) -> the last verdict."""
    verdict = None
    for t in np.arange(t0, t1 + 1e-9, dt):
        verdict = mon.check(scan, angles, 0.0, float(t))
    return verdict


def test_a_new_configuration_restarts_the_release_timer():
    mon, far, a = _front_stop_clear_since_0_05()
    assert _feed(mon, far, a, 0.075, 0.175).stop
    mon.configure(SafetyConfig(release_time=0.2, release_margin=0.2))
    assert mon.check(far, a, 0.0, 0.2).stop  # clear since 0.2 under the new configuration
    assert _feed(mon, far, a, 0.225, 0.3).stop  # 0.25 s after the old timer started, 0.1 s after the new one
    assert not _feed(mon, far, a, 0.325, 0.4).stop


def test_the_same_configuration_again_changes_nothing():
    # a node re-setting unchanged parameters periodically must not keep restarting the release timer
    mon, far, a = _front_stop_clear_since_0_05()
    assert _feed(mon, far, a, 0.075, 0.2).stop
    mon.configure(SafetyConfig(release_time=0.2))
    assert not _feed(mon, far, a, 0.225, 0.25).stop


def test_a_gap_in_the_scans_is_not_patience():
    # held by a side stop beside a wall 0.10 m away (below the bar: nothing was beside the car before), two scans
    # 0.5 s apart: no scans in between is no evidence that nothing closed in
    from mpc_wall.safety.monitor import SIDE_PATIENCE

    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.0))  # the patience alone decides
    a = beam_angles(1081)[0]
    near = _right_wall(a, 0.10)
    assert mon.check(_spike_beside(near, a), a, 0.5, 0.0).reason == "side"
    assert mon.check(near, a, 0.0, 0.025).stop
    t = 0.525  # a gap of 0.5 s: longer than the gap limit, well inside the patience window
    assert mon.check(near, a, 0.0, t).stop
    # the patience starts at the first scan after the gap: held for another SIDE_PATIENCE (not 1.5 s)
    assert SIDE_PATIENCE - 0.05 <= _hold_time(mon, near, a, t + 0.025) <= SIDE_PATIENCE + 0.1


def test_a_gap_in_the_scans_restarts_the_release_timer():
    mon, far, a = _front_stop_clear_since_0_05()
    assert mon.check(far, a, 0.0, 2.0).stop  # 2 s later: nothing seen in between, the timer restarts
    assert _feed(mon, far, a, 2.025, 2.175).stop
    assert not _feed(mon, far, a, 2.2, 2.2).stop


def test_a_new_configuration_keeps_a_held_stop():
    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.2))
    close, a = obstacle_ahead(0.5)
    assert mon.check(close, a, 2.0, 0.0).stop
    band, _ = obstacle_ahead(1.2)  # clear at 2 m/s (d = 1.17 m), inside the release margin (1.27 m)
    assert not check_scan(band, a, 2.0, CAR, mon.config).stop
    mon.configure(SafetyConfig(release_time=0.3))
    assert mon.stopped and mon.config.release_time == 0.3
    for k in range(1, 20):
        assert mon.check(band, a, 2.0, 0.05 * k).reason == "hold"
    with pytest.raises(ValueError, match="SafetyConfig"):
        mon.configure({"release_time": 0.3})


def test_monitor_nan_stamp_never_releases():
    mon = SafetyMonitor(CAR)
    close, a = obstacle_ahead(0.2)
    mon.check(close, a, 1.0, 0.0)
    far, _ = obstacle_ahead(3.0)
    for _ in range(5):
        assert mon.check(far, a, 0.0, math.nan).stop


@pytest.mark.parametrize("turn", [1, -1])
def test_front_zone_follows_the_steering_arc(turn):
    """A post on the bumper's arc, 0.5 m of arc ahead, at full lock: the straight rectangle misses it
    (it is beside the path), the swept zone finds it at the hand-computed arc length."""
    delta = turn * CAR.max_steering_angle
    R = CAR.wheelbase / math.tan(abs(delta))
    b = CAR.front_overhang
    Rb = math.hypot(b, R)
    theta = math.atan2(-R, b) + 0.5 / Rb
    px, py = Rb * math.cos(theta), turn * (R + Rb * math.sin(theta))  # rear-axle frame
    assert abs(py) > CAR.width / 2 + SafetyConfig().lateral_margin  # outside the straight rectangle
    lx, ly = px - CAR.lidar_x, py
    angles, _, _ = beam_angles(1081)
    r = np.full(angles.shape, np.inf)
    beam = int(np.argmin(np.abs(angles - math.atan2(ly, lx))))
    r[beam] = math.hypot(lx, ly)
    straight = check_scan(r, angles, 2.0, CAR, SafetyConfig(), steering=0.0)
    turning = check_scan(r, angles, 2.0, CAR, SafetyConfig(), steering=delta)
    assert not straight.stop
    assert turning.stop and turning.reason == "front"
    assert turning.front_clearance == pytest.approx(0.5, abs=0.01)  # beam quantisation
    # turning the other way the post is not on the path
    assert not check_scan(r, angles, 2.0, CAR, SafetyConfig(), steering=-delta).stop


def test_arc_zone_reduces_to_the_rectangle_for_tiny_steering():
    r, a = obstacle_ahead(0.7)
    v0 = check_scan(r, a, 2.0, CAR, SafetyConfig(), steering=0.0)
    v1 = check_scan(r, a, 2.0, CAR, SafetyConfig(), steering=1e-3)  # R = 325 m: the arc branch
    assert v1.front_clearance == pytest.approx(v0.front_clearance, abs=1e-3)


def test_zone_covers_the_arcs_between_the_wheels_and_the_command():
    """Full lock commanded while the wheels are still straight: an obstacle straight ahead is still in the
    path for the next ~0.1 s, so the check with both angles stops; the command alone would not."""
    r, a = obstacle_ahead(0.9)  # a wall 0.9 m ahead across the lane; 2 m/s needs 1.17 m
    lock = CAR.max_steering_angle
    pole = np.where(np.abs(a) < 0.05, r, np.inf)  # only its middle: a post straight ahead
    assert not check_scan(pole, a, 2.0, CAR, SafetyConfig(), steering=lock).stop
    both = check_scan(pole, a, 2.0, CAR, SafetyConfig(), steering=lock, steering_now=0.0)
    assert both.stop and both.reason == "front"
    assert 0.8 < both.front_clearance <= 0.9 + 1e-9  # along the first arcs it is met a little sooner


def test_monitor_tracks_the_wheels_at_the_servo_rate():
    mon = SafetyMonitor(CAR, SafetyConfig())
    angles, _, _ = beam_angles(1081)
    free = np.full(angles.shape, np.inf)
    mon.check(free, angles, 1.0, 0.0, steering=CAR.max_steering_angle)
    assert mon._wheels == 0.0  # nothing has moved yet
    mon.check(free, angles, 1.0, 0.05, steering=CAR.max_steering_angle)
    assert mon._wheels == pytest.approx(CAR.max_steering_rate * 0.05)
    mon.check(free, angles, 1.0, 1.0, steering=0.0)
    assert mon._wheels == pytest.approx(CAR.max_steering_angle)  # reached the limit, no overshoot


def test_held_stop_releases_when_the_commanded_arc_is_clear():
    """Stopped 0.5 m before a post straight ahead; turning to full lock clears the path."""
    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.2))
    r, a = obstacle_ahead(0.5)
    post = np.where(np.abs(a) < 0.05, r, np.inf)
    assert mon.check(post, a, 1.0, 0.0, steering=0.0).stop
    t, verdict = 0.0, None
    for _ in range(20):
        t += 0.025
        verdict = mon.check(post, a, 0.0, t, steering=CAR.max_steering_angle)
    assert not verdict.stop and not mon.stopped
    # straight ahead again: the same post stops it at once
    assert mon.check(post, a, 1.0, t + 0.025, steering=0.0).stop
