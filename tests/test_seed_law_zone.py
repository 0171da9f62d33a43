"""Issue 13: the seed's law and the safety monitor's front zone (mpc_wall.controllers module docstring), and a scan
gap keeping the side memories of before a stop (safety.monitor)."""

import math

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


def test_a_scan_gap_while_driving_forgets_the_side_memory():
    """A gap while the car drives clears the memories (it has moved on): a stop on the first scan after the gap is
    judged against the fixed bar (side_distance + release_margin), not against what was beside the car before."""
    angles, a0, inc = beam_angles(1081)
    half = 0.5 * CAR.width
    wall = ray_to_line(angles, 0.0, -1.0, half + 0.10)
    close = ray_to_line(angles, 0.0, -1.0, half + 0.02)
    near = ray_to_line(angles, 0.0, -1.0, half + 0.09)
    mon = SafetyMonitor(CAR, SafetyConfig())
    t = 0.0
    for _ in range(60):
        assert not mon.check(wall, angles, 1.0, t, scan_time=0.025).stop
        t += 0.025
    t += 0.5  # scans lost while driving
    assert mon.check(close, angles, 0.0, t, scan_time=0.025).stop
    verdicts = [mon.check(near, angles, 0.0, t + 0.025 * (k + 1), scan_time=0.025).stop for k in range(40)]
    assert all(verdicts)  # 0.09 m < 0.15 m: held (the wall rule's 2 s patience has not passed)
