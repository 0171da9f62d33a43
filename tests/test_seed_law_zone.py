"""Issue 13: the seed's law and the safety monitor's front zone (mpc_wall.controllers module docstring), and a scan
gap keeping the side memories of before a stop (safety.monitor)."""

import math

import numpy as np
import pytest

from mpc_wall import FollowerConfig, FrontTurnConfig
from mpc_wall.controllers import free_speed, seed_law
from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import parse_scan
from mpc_wall.perception import fit_side_wall
from mpc_wall.safety import SafetyConfig, SafetyMonitor
from mpc_wall.safety.monitor import zone_clearance
from tests.scans import beam_angles, corner_scan, ray_to_line

CAR = VehicleParams()


def _scan(side_distance, front_distance, side=-1, n=1081):
    angles, a0, inc = beam_angles(n)
    return parse_scan(corner_scan(angles, side_distance, front_distance, side), a0, inc), angles


def test_the_law_is_capped_so_that_the_monitor_releases_it_at_rest():
    """A car held 0.59 m before a wall, asked for 1 m/s (d(1) + release_margin = 0.617 m): the seed's law commanded
    1 m/s and was held for ever; capped, it asks for a speed the monitor releases at rest."""
    cfg = FollowerConfig(side=-1, velocity=1.0, desired_distance=0.25, controller="pd",
                         front_turn=FrontTurnConfig(enabled=False))
    front = CAR.front_overhang - CAR.lidar_x + 0.59  # LiDAR range to the wall ahead: bumper clearance 0.59 m
    scan, angles = _scan(0.25, front)
    wall = fit_side_wall(scan, -1, 0.25, cfg.perception)
    delta, v, source = seed_law(scan, wall, 0.0, cfg)
    assert source == "pd"
    sc = cfg.safety
    x, y = scan.rear_axle_points(CAR.lidar_x, CAR.lidar_y)
    c = zone_clearance(x, y, CAR, sc, delta)
    assert c == pytest.approx(0.59, abs=0.01)
    assert 0.5 < v < 1.0
    assert sc.stopping.distance(v) + sc.release_margin <= c
    # the monitor, held by a front stop at rest, releases for this command and would not for the velocity
    ranges = corner_scan(angles, 0.25, front, -1)
    for cmd_speed, released in ((v, True), (1.0, False)):
        mon = SafetyMonitor(CAR, sc)
        mon.check(ranges, angles, 2.0, 0.0, steering=delta)  # stopped at speed: a front stop
        assert mon.stopped
        verdicts = [mon.check(ranges, angles, 0.0, 0.025 * k, steering=delta, command_speed=cmd_speed, scan_time=0.025)
                    for k in range(1, 20)]
        assert (not verdicts[-1].stop) is released


def test_without_anything_ahead_the_law_is_not_capped():
    cfg = FollowerConfig(side=-1, velocity=2.0, desired_distance=1.0, controller="pd")
    angles, a0, inc = beam_angles(1081)
    scan = parse_scan(ray_to_line(angles, 0.0, -1.0, 1.0), a0, inc)
    assert free_speed(scan, 0.0, cfg) == math.inf
    wall = fit_side_wall(scan, -1, 1.0, cfg.perception)
    _, v, source = seed_law(scan, wall, 2.0, cfg)
    assert (v, source) == (2.0, "pd")


def test_a_scan_gap_keeps_the_side_memory_of_before_the_stop():
    """A car 0.10 m from a wall (it drove there: its side clearance before the stop was 0.10 m) is side-stopped by
    a 0.02 m return; after a scan loss it is released against the memory of before (bar 0.08 m), as without one
    (the memory was cleared by the gap and the bar became 0.15 m, which the car never gets back)."""
    angles, a0, inc = beam_angles(1081)
    half = 0.5 * CAR.width
    wall = ray_to_line(angles, 0.0, -1.0, half + 0.10)  # right wall, 0.10 m from the body
    close = ray_to_line(angles, 0.0, -1.0, half + 0.02)
    for lost in (0.0, 0.5):
        mon = SafetyMonitor(CAR, SafetyConfig())
        t = 0.0
        for _ in range(60):
            assert not mon.check(wall, angles, 0.0, t, scan_time=0.025).stop
            t += 0.025
        assert mon.check(close, angles, 0.0, t, scan_time=0.025).stop
        t += 0.025 + lost
        released = None
        for k in range(40):
            if not mon.check(wall, angles, 0.0, t + 0.025 * k, scan_time=0.025).stop:
                released = k
                break
        assert released is not None and released <= 12, (lost, released)


def test_a_scan_gap_while_driving_keeps_the_side_memory_and_the_bar_never_below_side_distance():
    """A gap while the car drives 0.10 m from a wall keeps the memory (the wall's clearance): a side stop just after
    it releases once the wall is back at 0.09 m (bar 0.08 m); an intrusion closer than side_distance (0.04 m) is
    never released by the memory (the bar is never below the stop's own threshold)."""
    angles, a0, inc = beam_angles(1081)
    half = 0.5 * CAR.width
    wall = ray_to_line(angles, 0.0, -1.0, half + 0.10)
    close = ray_to_line(angles, 0.0, -1.0, half + 0.02)
    for after, released in ((half + 0.09, True), (half + 0.04, False)):
        mon = SafetyMonitor(CAR, SafetyConfig())
        t = 0.0
        for _ in range(60):
            assert not mon.check(wall, angles, 1.0, t, scan_time=0.025).stop
            t += 0.025
        t += 0.5  # scans lost while driving
        assert mon.check(close, angles, 0.0, t, scan_time=0.025).stop
        r = ray_to_line(angles, 0.0, -1.0, after)
        stops = [mon.check(r, angles, 0.0, t + 0.025 * (k + 1), scan_time=0.025).stop for k in range(40)]
        assert (not stops[-1]) is released, (after, stops)


def test_the_front_turn_starts_where_a_full_lock_turn_still_clears_the_zone():
    """D_out: a wall across the heading at the LiDAR range D_out is just outside the full-lock band; the trigger
    never falls below D_out + v t_steer, and is the seed's c_v v + c_d d where that is longer."""
    from mpc_wall.controllers import front_turn_distance, turn_out_distance

    cfg = FollowerConfig(side=-1, velocity=0.5, desired_distance=0.25, controller="pd")
    d_out = turn_out_distance(cfg)
    r_min = CAR.wheelbase / math.tan(CAR.max_steering_angle)
    assert d_out == pytest.approx(math.hypot(CAR.front_overhang, r_min + 0.5 * CAR.width + 0.05) - CAR.lidar_x)
    # the band of a full-lock left turn just misses a wall (along y) at x = lidar_x + d_out, hits one 5 cm closer
    ys = np.linspace(-3.0, 3.0, 2001)
    sc = SafetyConfig()
    full = CAR.max_steering_angle
    assert zone_clearance(ys * 0 + CAR.lidar_x + d_out + 0.01, ys, CAR, sc, full) == math.inf
    assert zone_clearance(ys * 0 + CAR.lidar_x + d_out - 0.05, ys, CAR, sc, full) < 2.0
    ft = cfg.front_turn
    assert front_turn_distance(0.5, cfg) >= d_out > ft.trigger_distance(0.5, 0.25)
    big = FollowerConfig(side=-1, velocity=2.0, desired_distance=1.0, controller="pd")
    assert front_turn_distance(2.0, big) == pytest.approx(ft.trigger_distance(2.0, 1.0))
    # at 0.5 m/s, 0.9 m before the wall ahead (the seed's trigger: 0.725 m) the turn has begun
    scan, _ = _scan(0.25, 0.9)
    wall = fit_side_wall(scan, -1, 0.25, cfg.perception)
    _, _, source = seed_law(scan, wall, 0.5, cfg)
    assert source == "front_turn"
