"""Backing up: the memory behind the car (safety.rear), the monitor's rear zone, the plants in reverse and the
supervisor's back-up (mpc_wall.controllers.wait_for_arc)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_wall import FollowerConfig, FrontTurnConfig, WallFollower
from mpc_wall.controllers import (
    FREE_ARC_WAIT,
    REVERSE_DISTANCE,
    REVERSE_SPEED,
    ArcWait,
    bounded,
    rear_speed,
    seed_law,
    wait_for_arc,
)
from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import parse_scan
from mpc_wall.perception import fit_side_wall
from mpc_wall.safety import SafetyMonitor
from mpc_wall.safety.footprint import front_clearance
from mpc_wall.safety.monitor import check_scan, travel_zones
from mpc_wall.safety.rear import FOV_MARGIN, MEMORY_RADIUS, RearMemory, rear_clearance
from mpc_wall.sim.dynamics import Car, CarState, DynamicsConfig
from tests.scans import beam_angles, ray_to_line

CAR = VehicleParams()
FOV = math.radians(270.0)
DT = 0.025


def _box_scan(angles, left, right, ahead, behind, origin_x):
    """Ranges [m] from a LiDAR at (origin_x, 0) (the rear-axle frame's x of the LiDAR, the box in that frame) to a
    box |y| <= left / right, x <= ahead, x >= -behind (rear-axle frame)."""
    o = (origin_x, 0.0)
    return np.minimum.reduce([ray_to_line(angles, 0.0, 1.0, left, o), ray_to_line(angles, 0.0, -1.0, right, o),
                              ray_to_line(angles, 1.0, 0.0, ahead, o), ray_to_line(angles, -1.0, 0.0, behind, o)])


def _drive_into_dead_end(memory_or_monitor, start_gap, end_gap, speed=0.5, behind=5.0):
    """Drive straight into a dead end 0.6 m wide (walls 0.3 m either side of the rear axle's line) whose end
    wall is `start_gap` ahead of the bumper at the start, until it is `end_gap` ahead; the wall behind is
    `behind` from the rear axle at the start (out of the 270 deg field of view). Returns the scans' ranges, angles
    and the last stamp; the rear-axle frame moves with the car (the box moves back)."""
    angles, _, _ = beam_angles(1081, FOV)
    x = 0.0
    t = 0.0
    front0 = CAR.front_overhang + start_gap
    ranges = None
    while True:
        ranges = _box_scan(angles, 0.3, 0.3, front0 - x, behind + x, CAR.lidar_x)
        if isinstance(memory_or_monitor, SafetyMonitor):
            memory_or_monitor.check(ranges, angles, speed, t, steering=0.0, command_speed=speed, scan_time=DT)
        else:
            r_ok = np.isfinite(ranges)
            px = CAR.lidar_x + ranges[r_ok] * np.cos(angles[r_ok])
            py = ranges[r_ok] * np.sin(angles[r_ok])
            memory_or_monitor.advance(t, speed * DT if t > 0 else 0.0, 0.0, angles[0], angles[-1])
            memory_or_monitor.remember(px, py)
        if front0 - x - CAR.front_overhang <= end_gap:
            return ranges, angles, t, x
        x += speed * DT
        t += DT


def test_the_rear_zone_is_the_front_zone_mirrored():
    """Backing up straight: a point 0.4 m behind the rear bumper has 0.4 m of clearance; at full lock the arc
    length about the turning centre, as the front zone's of the mirrored point."""
    zone_w = 0.5 * CAR.width + 0.05
    x = np.array([-CAR.rear_overhang - 0.4])
    y = np.array([0.0])
    assert rear_clearance(x, y, CAR, zone_w, (0.0,)) == pytest.approx(0.4)
    d = CAR.max_steering_angle
    px, py = np.array([-0.8]), np.array([0.3])
    assert rear_clearance(px, py, CAR, zone_w, (d,)) == pytest.approx(
        front_clearance(-px, py, math.tan(d) / CAR.wheelbase, CAR.rear_overhang, zone_w))
    assert rear_clearance(np.array([1.0]), np.array([0.0]), CAR, zone_w, (0.0,)) == math.inf  # ahead: not behind


def test_the_memory_keeps_what_the_lidar_no_longer_sees_and_how_far_back_it_has_seen():
    mem = RearMemory(CAR)
    _, _, t, x = _drive_into_dead_end(mem, 1.5, 0.3, behind=1.0)  # (the wall behind: blind all the way)
    mx, my = mem.points
    assert mx.size > 0
    bearing = np.arctan2(my, mx - CAR.lidar_x)
    assert np.all(np.abs(bearing) > 0.5 * FOV - FOV_MARGIN)  # only the blind wedge (and the edge beams)
    assert mem.trail == pytest.approx(min(MEMORY_RADIUS, x), abs=1e-9)
    # the wall behind (1 m behind the rear axle at the start, never seen: out of the field of view and beyond the
    # trail) is unknown: the clearance behind is capped by the trail
    zone_w = 0.5 * CAR.width + 0.05
    c = mem.clearance(np.zeros(0), np.zeros(0), zone_w, (0.0,))
    assert c == pytest.approx(mem.trail - CAR.lidar_x - CAR.rear_overhang, abs=0.03)
    # backing up shortens it; a gap in the scans forgets it all
    mem.advance(t + DT, -0.2, 0.0, -0.5 * FOV, 0.5 * FOV)
    assert mem.trail == pytest.approx(x - 0.2, abs=1e-9)
    mem.advance(t + 2.0, 0.0, 0.0, -0.5 * FOV, 0.5 * FOV)
    assert mem.trail == 0.0 and mem.points[0].size == 0
    assert mem.clearance(np.zeros(0), np.zeros(0), zone_w, (0.0,)) == 0.0


@pytest.mark.parametrize("bad", [dict(stamp=math.nan), dict(ds=math.nan), dict(ds=5.0), dict(curvature=math.inf),
                                 dict(angle_min=math.nan), dict(dt=-DT), dict(dt=0.0, ds=0.01), dict(dt=1.0)])
def test_bad_motion_or_stamps_forget_the_memory(bad):
    """A stamp that is not finite, backwards, repeated with a motion, or after a gap; a motion that is not finite or
    too long for one scan; a field of view that is not finite: the rear is unknown again."""
    mem = RearMemory(CAR)
    _drive_into_dead_end(mem, 1.5, 0.3)
    assert mem.trail > 0.5 and mem.points[0].size > 0
    bad = dict(bad)
    args = dict(stamp=mem._stamp + bad.pop("dt", DT), ds=0.0, curvature=0.0, angle_min=-0.5 * FOV,
                angle_max=0.5 * FOV)
    mem.advance(**{**args, **bad})
    assert mem.trail == 0.0 and mem.points[0].size == 0
    ok = RearMemory(CAR)  # the same motion with a good stamp keeps it
    _drive_into_dead_end(ok, 1.5, 0.3)
    ok.advance(ok._stamp + DT, 0.0, 0.0, -0.5 * FOV, 0.5 * FOV)
    assert ok.trail > 0.5


def test_remember_ignores_points_of_mismatched_shapes():
    mem = RearMemory(CAR)
    mem.advance(0.0, 0.0, 0.0, -0.5 * FOV, 0.5 * FOV)
    mem.remember(np.array([-1.0, -1.2]), np.array([0.1, 0.2]))
    mem.remember(np.array([1.0, 2.0]), np.array([0.0]))  # mismatched: ignored, the last good ones stay
    mem.advance(DT, 0.0, 0.0, -0.5 * FOV, 0.5 * FOV)
    assert sorted(mem.points[0].tolist()) == pytest.approx([-1.2, -1.0])


def test_a_full_circle_lidar_needs_no_memory():
    mem = RearMemory(CAR)
    mem.advance(0.0, 0.0, 0.0, -math.pi, math.pi)
    assert mem.trail == math.inf
    assert mem.clearance(np.zeros(0), np.zeros(0), 0.2, (0.0,)) == math.inf


def test_backing_up_on_a_turn_the_front_corner_swings_out_over_what_is_beside_the_front():
    """Independent of the zone's formula: back the kinematic plant up at full left lock and see whether a post 7 cm
    beside the right side just behind the rear axle (outside the 5 cm side zone) ends up inside the body: it does (the front
    corner swings out over it), and the rear zone says 0 for that arc; backing straight it stays clear and the zone
    says so; 15 cm beside it is missed (with the lateral margin) and the zone lets the car back up."""
    from mpc_wall.safety.footprint import Footprint

    body = Footprint.of(CAR)
    zone_w = 0.5 * CAR.width + 0.05
    for gap, delta, hit_expected in ((0.07, CAR.max_steering_angle, True), (0.07, 0.0, False),
                                     (0.15, CAR.max_steering_angle, False)):
        post = np.array([-0.05, -(0.5 * CAR.width + gap)])
        car = Car(CAR, DynamicsConfig(plant="kinematic", latency=0.0, steering_lag=False),
                  CarState(0.0, 0.0, 0.0, steering=delta))  # wheels already there (the zone is checked per arc)
        hit = False
        for _ in range(60):  # 0.6 m back at 0.4 m/s
            st = car.step(delta, -0.4, DT)
            c, s = math.cos(st.theta), math.sin(st.theta)
            u = c * (post[0] - st.x) + s * (post[1] - st.y)
            w = -s * (post[0] - st.x) + c * (post[1] - st.y)
            hit |= bool(body.contains(np.array([u]), np.array([w]))[0])
        assert hit == hit_expected
        c_r = rear_clearance(post[:1], post[1:], CAR, zone_w, (delta,))
        assert (c_r == 0.0) == hit_expected


def test_which_zones_a_motion_sweeps():
    assert travel_zones(1.0, 1.0) == (True, False)
    assert travel_zones(0.0, None) == (True, False)
    assert travel_zones(0.0, -0.3) == (False, True)     # backing up from rest: only behind
    assert travel_zones(-0.5, -0.3) == (False, True)
    assert travel_zones(0.5, -0.3) == (True, True)      # still rolling forwards, commanded back: both
    assert travel_zones(-0.5, 0.5) == (True, True)      # rolling backwards, commanded forwards: both
    assert travel_zones(-0.05, None) == (True, True)    # no command (the node: the motors' speed): a creep back
    assert travel_zones(-0.05, 0.0) == (True, False)    # (a measured speed's noise at rest)
    assert travel_zones(math.nan, -0.3) == (True, True)  # no speed: in doubt both
    assert travel_zones(math.nan, 0.5) == (True, False)


def test_the_monitor_stops_a_reverse_command_it_knows_nothing_behind_for():
    """A fresh monitor (no memory) and a 270 deg LiDAR: nothing is known behind the car, backing up is stopped."""
    angles, _, _ = beam_angles(1081, FOV)
    ranges = _box_scan(angles, 0.5, 0.5, 0.5, 5.0, CAR.lidar_x)
    v = check_scan(ranges, angles, 0.0, CAR, FollowerConfig().safety, command_speed=-0.3)
    assert v.stop and v.reason == "rear" and v.rear_clearance == 0.0
    mon = SafetyMonitor(CAR)
    assert mon.check(ranges, angles, 0.0, 0.0, command_speed=-0.3, scan_time=DT).reason == "rear"
    # forwards it would be judged on the front zone as always
    assert check_scan(ranges, angles, 0.0, CAR, FollowerConfig().safety, command_speed=0.3).rear_clearance == math.inf


def test_a_car_stopped_nose_in_is_released_backwards_as_far_as_it_has_seen():
    """Drive into a dead end until the front stop; a reverse command is released (the rear was seen on the way in:
    the trail) and stopped where the trail runs out (the wall behind was never in view: unknown, not free)."""
    mon = SafetyMonitor(CAR)
    ranges, angles, t, x = _drive_into_dead_end(mon, 1.2, 0.05, speed=0.3, behind=0.9)
    assert mon.stopped and "front" in mon.causes  # nose-in: the front zone stopped it
    for k in range(1, 20):  # at rest, a forward command stays held ...
        v = mon.check(ranges, angles, 0.0, t + k * DT, steering=0.0, command_speed=0.3, scan_time=DT)
    assert v.stop
    for k in range(20, 40):  # ... a reverse one is released for the rear zone
        v = mon.check(ranges, angles, 0.0, t + k * DT, steering=0.0, command_speed=-0.3, scan_time=DT)
    assert not v.stop and v.reason == "clear"
    cap = x - CAR.lidar_x - CAR.rear_overhang  # the trail: driven x forwards
    assert v.rear_clearance == pytest.approx(cap, abs=0.02)
    b, tk = 0.0, t + 40 * DT
    while v.reason != "rear" and b < 2.0:  # back up straight: the trail shortens until it is the stopping distance
        b += 0.3 * DT
        tk += DT
        r = _box_scan(angles, 0.3, 0.3, CAR.front_overhang + 0.05 + b, 0.9 + x - b, CAR.lidar_x)
        v = mon.check(r, angles, -0.3, tk, steering=0.0, command_speed=-0.3, scan_time=DT)
    assert v.reason == "rear"
    assert b == pytest.approx(cap - v.stopping_distance, abs=0.03)
    assert b < 0.9 + x - CAR.rear_overhang  # well before the wall behind


def test_backing_up_at_full_lock_the_remembered_wall_beside_counts():
    """Backing up at full left lock the rear swings across the left wall's line behind the car, a wall the LiDAR
    saw on the way in and no longer sees: the memory's points limit the rear zone (less than the trail)."""
    mon = SafetyMonitor(CAR)
    ranges, angles, t, x = _drive_into_dead_end(mon, 2.5, 0.05, speed=0.5, behind=5.0)
    mx, my = mon._rear.points
    assert np.any((my > 0.25) & (mx < -CAR.rear_overhang))  # the left wall behind the body, remembered
    for k in range(1, 20):
        v = mon.check(ranges, angles, 0.0, t + k * DT, steering=CAR.max_steering_angle, command_speed=-0.3,
                      scan_time=DT)
    zone_w = 0.5 * CAR.width + mon.config.lateral_margin
    wall_x = np.linspace(-3.0, -CAR.rear_overhang, 400)
    truth = rear_clearance(wall_x, np.full_like(wall_x, 0.3), CAR, zone_w, (CAR.max_steering_angle,))
    assert v.rear_clearance == pytest.approx(truth, abs=0.03)
    assert v.rear_clearance < x - CAR.lidar_x - CAR.rear_overhang - 0.1


def test_the_plants_back_up():
    for plant in ("kinematic", "single_track"):
        car = Car(CAR, DynamicsConfig(plant=plant, latency=0.0))
        for _ in range(80):
            st = car.step(0.0, -0.4, DT)
        assert st.speed == pytest.approx(-0.4, abs=1e-3)
        assert st.x < -0.5 and abs(st.y) < 1e-6
        for _ in range(40):  # backing up at full left lock turns the nose right (yaw rate v tan(delta) / L < 0)
            st = car.step(CAR.max_steering_angle, -0.4, DT)
        assert st.theta < -0.1
        for _ in range(40):
            st = car.step(0.0, -100.0, DT)
        assert st.speed >= -CAR.max_speed


def test_bounded_allows_a_negative_speed_only_for_the_back_up():
    cfg = FollowerConfig(velocity=2.0)
    assert bounded(0.0, -1.0, cfg) == (0.0, 0.0)
    assert bounded(0.0, -1.0, cfg, reverse=True) == (0.0, -REVERSE_SPEED)
    assert bounded(0.0, 1.0, cfg, reverse=True) == (0.0, 0.0)


def _nose_in(open_side):
    """A dead end 0.35 m ahead of the bumper with the side walls 0.3 m away, the corridor behind; the follower's
    rear memory built by driving in. A gap in the left wall (open_side = +1) or right (-1) just ahead of the
    bumper is where the way out is."""
    cfg = FollowerConfig(side=-1, velocity=1.0, desired_distance=0.3, controller="pd",
                         front_turn=FrontTurnConfig(enabled=False))
    mem = RearMemory(CAR)
    ranges, angles, t, _ = _drive_into_dead_end(mem, 1.2, 0.1, speed=0.3, behind=3.0)
    _, a0, inc = beam_angles(1081, FOV)
    scan = parse_scan(ranges, a0, inc)
    wall = fit_side_wall(scan, -1, 0.3, cfg.perception)
    return cfg, mem, scan, wall, ranges, angles, t


def test_stuck_nose_in_with_no_forward_arc_it_backs_up_then_drives_on():
    """No forward arc free at a walking pace: after the wait the supervisor backs up (negative speed, at most
    REVERSE_SPEED, the rear zone free), for REVERSE_DISTANCE, then the law / free arc answers again."""
    cfg, mem, scan, wall, ranges, angles, t = _nose_in(+1)
    delta, v, source = seed_law(scan, wall, 0.0, cfg, steering_now=0.0)
    assert v == 0.0  # blocked
    wait = ArcWait()
    out = None
    k = 0
    while out is None and k * DT <= FREE_ARC_WAIT + 0.1:
        out = wait_for_arc(scan, delta, v, source, cfg, delta, wait, t + k * DT, 0.0, mem)
        k += 1
    assert out is not None and wait.backing
    d_back, v_back = out
    assert -REVERSE_SPEED <= v_back < 0.0
    assert rear_speed(scan, mem, d_back, cfg) > 0.0
    # without the memory (nothing known behind): no back-up, the law stands as before
    wait2 = ArcWait()
    outs = [wait_for_arc(scan, delta, v, source, cfg, delta, wait2, t + j * DT, 0.0, RearMemory(CAR))
            for j in range(int(FREE_ARC_WAIT / DT) + 3)]
    assert all(o is None or o[1] >= 0.0 for o in outs)
    # backing: it goes on until REVERSE_DISTANCE, then ends; here nothing ahead is free either (the same scan: the
    # car has not really moved): the law answers again (None) and the wait starts afresh
    moved = 0.0
    tk = t + k * DT
    while wait.backing and moved < 2 * REVERSE_DISTANCE:
        tk += DT
        moved += REVERSE_SPEED * DT
        out = wait_for_arc(scan, delta, v, source, cfg, d_back, wait, tk, REVERSE_SPEED, mem)
        if wait.backing:
            assert out is not None and out[1] < 0.0
    assert not wait.backing and not wait.freeing and out is None
    assert moved == pytest.approx(REVERSE_DISTANCE, abs=2 * REVERSE_SPEED * DT)


def _backing(cfg, mem, scan, wall, t):
    """Run the wait until it backs up; returns (wait, stamp, law's (delta, v, source), back-up steering)."""
    delta, v, source = seed_law(scan, wall, 0.0, cfg, steering_now=0.0)
    wait = ArcWait()
    k = 0
    while not wait.backing:
        out = wait_for_arc(scan, delta, v, source, cfg, delta, wait, t + k * DT, 0.0, mem)
        k += 1
        assert k * DT < FREE_ARC_WAIT + 0.2
    return wait, t + k * DT, (delta, v, source), out[0]


def test_a_back_up_held_where_it_stands_ends_after_reverse_time():
    from mpc_wall.controllers import REVERSE_TIME

    cfg, mem, scan, wall, _, _, t = _nose_in(+1)
    wait, tk, (delta, v, source), d_back = _backing(cfg, mem, scan, wall, t)
    n = 0
    while wait.backing:
        out = wait_for_arc(scan, delta, v, source, cfg, d_back, wait, tk + n * DT, 0.0, mem)  # held: speed 0
        assert out is None or out[1] <= 0.0 or not wait.backing
        n += 1
        assert n * DT <= REVERSE_TIME + 2 * DT
    assert n * DT == pytest.approx(REVERSE_TIME, abs=2 * DT)


def test_a_back_up_ends_when_the_rear_closes_and_when_the_law_stops_waiting():
    cfg, mem, scan, wall, ranges, angles, t = _nose_in(+1)
    wait, tk, (delta, v, source), d_back = _backing(cfg, mem, scan, wall, t)
    # the rear becomes unknown (a memory that knows nothing behind)
    closed = RearMemory(CAR)
    closed.advance(0.0, 0.0, 0.0, -0.5 * FOV, 0.5 * FOV)
    assert rear_speed(scan, closed, d_back, cfg) == 0.0  # nothing seen behind: no speed
    out = wait_for_arc(scan, delta, v, source, cfg, d_back, wait, tk, 0.0, closed)
    assert not wait.backing and (out is None or out[1] >= 0.0)  # ended: never a reverse speed into the unknown
    # another law (seeking) takes over while backing: the back-up ends at once
    wait, tk, (delta, v, source), d_back = _backing(cfg, mem, scan, wall, t)
    assert wait_for_arc(scan, delta, v, "no_wall", cfg, d_back, wait, tk, 0.0, mem) is None
    assert not wait.backing


def test_the_follower_reports_the_back_up_and_bounds_it():
    """Through WallFollower: the scan of a dead end, the car driven in, then standing: it backs up ("reverse",
    -REVERSE_SPEED <= speed < 0). After an invalid scan its memory is gone: it does not back up at once again."""
    cfg = FollowerConfig(side=-1, velocity=1.0, desired_distance=0.3, controller="pd",
                         front_turn=FrontTurnConfig(enabled=False))
    f = WallFollower(cfg)
    angles, a0, inc = beam_angles(1081, FOV)
    x, t, speed = 0.0, 0.0, 0.3
    front0 = CAR.front_overhang + 1.2
    seen = []
    for _ in range(400):
        r = _box_scan(angles, 0.3, 0.3, front0 - x, 3.0 + x, CAR.lidar_x)
        cmd = f.step(r, a0, inc, t, speed=speed)
        seen.append(cmd.source)
        speed = cmd.speed  # a perfect drive (no monitor here)
        x += speed * DT
        t += DT
        if cmd.source == "reverse":
            break
    assert cmd.source == "reverse", seen[-5:]
    assert -REVERSE_SPEED <= cmd.speed < 0.0
    assert f._rear.trail > 0.5
    assert f.step([math.nan] * 3, a0, math.nan, t).source == "invalid_scan"
    assert f._rear.trail == 0.0  # forgotten: nothing known behind until the car has driven forwards again


def test_the_monitor_forgets_the_rear_after_a_speed_that_is_not_finite():
    mon = SafetyMonitor(CAR)
    ranges, angles, t, x = _drive_into_dead_end(mon, 2.0, 0.3, speed=0.3, behind=5.0)
    assert mon._rear.trail > 1.0
    mon.check(ranges, angles, math.nan, t + DT, command_speed=0.0, scan_time=DT)
    assert mon._rear.trail == 0.0
    v = mon.check(ranges, angles, 0.0, t + 2 * DT, command_speed=-0.3, scan_time=DT)
    assert v.stop and v.reason == "rear"


def test_a_lidar_that_sees_all_round_checks_its_rear_beams_like_the_front_cone():
    """A 360 deg LiDAR needs no memory, but beams behind that are unusable (blind) or -inf (too close) stop a car
    that backs up; usable ones free of obstacles let it."""
    angles = np.linspace(-math.pi, math.pi, 1441)[:-1]
    clear = _box_scan(angles, 0.5, 0.5, 3.0, 3.0, CAR.lidar_x)
    cfg = FollowerConfig().safety
    ok = check_scan(clear, angles, 0.0, CAR, cfg, command_speed=-0.3, rear=_full_circle_memory())
    assert not ok.stop and math.isfinite(ok.rear_clearance) and ok.rear_clearance > 2.0
    behind = np.abs(np.abs(angles) - math.pi) < math.radians(20.0)
    for bad, reason in ((math.nan, "blind"), (-math.inf, "too_close")):
        r = clear.copy()
        r[behind] = bad
        v = check_scan(r, angles, 0.0, CAR, cfg, command_speed=-0.3, rear=_full_circle_memory())
        assert v.stop and v.reason == reason
        assert not check_scan(r, angles, 0.0, CAR, cfg, command_speed=0.3).stop  # forwards: not the rear beams


def _full_circle_memory():
    m = RearMemory(CAR)
    m.advance(0.0, 0.0, 0.0, -math.pi, math.pi - 1e-3)
    return m


def test_the_fault_campaign_counts_a_negative_speed_as_unsafe_unless_it_is_the_back_up():
    from types import SimpleNamespace

    from mpc_wall.sim.campaign import unsafe_commands

    def log(speed, source):
        return SimpleNamespace(cmd_steering=[0.0], cmd_speed=[speed], drive_speed=[speed], source=[source])

    assert unsafe_commands(log(-0.3, "reverse"), 2.0) == 0
    assert unsafe_commands(log(-0.3, "pd"), 2.0) == 1
    assert unsafe_commands(log(-REVERSE_SPEED - 0.1, "reverse"), 2.0) == 1  # faster than the back-up's pace
    assert unsafe_commands(log(0.3, "reverse"), 2.0) == 1  # a back-up that drives forwards


@pytest.mark.parametrize("key", ["texture-0006/single_track/0", "corridor-0015/kinematic/0"])
def test_the_mpc_backs_out_of_where_it_stood_and_finishes(key):
    """Generalisation-suite runs where the car stands where no forward arc is free: it backs up and finishes.
    (people-0023/kinematic/0 and people-0033/kinematic/0, used before, finish without a back-up since the
    reference path no longer rounds the end of the field of view as a wall end; before them
    texture-0006/kinematic/0 and people-0023/single_track/0 since the corridor MPC retimes its guess and joins the
    path along its lead-in, corridor-0015/single_track/1 with a fresh bootstrap's wheels at 0564871, and
    corridor-0015/single_track/0 since a bridge that leads back gives way to the path round the corner.)"""
    from mpc_wall.sim import generalise as gen

    spec = next(s for s in gen.plan(80, 0, controllers=("mpc",)) if s.key == key)
    row = gen.run_spec(spec)
    assert row["outcome"] == "finished", row["outcome"]
    assert row["sources"].get("reverse", 0) > 0
    assert row["min_clearance_m"] > 0.0


def test_seeking_never_backs_up():
    """Seeking stuck nose-in stands (as it takes no free arc): backing up and seeking again in turn drove the PD in
    circles on the generalisation suite."""
    from mpc_wall.controllers import seek_command
    from mpc_wall.perception import WallEstimate

    cfg, mem, scan, _, _, _, t = _nose_in(+1)
    seek, _ = seek_command(cfg)
    no_wall = WallEstimate(valid=False, side=-1)
    wait = ArcWait()
    for k in range(int(round(2 * FREE_ARC_WAIT / DT)) + 1):
        delta, v, source = seed_law(scan, no_wall, 0.0, cfg, steering_now=seek)
        assert source == "no_wall" and v == 0.0
        assert wait_for_arc(scan, delta, v, source, cfg, seek, wait, t + k * DT, 0.0, mem) is None


def test_the_monitor_sees_the_swing_over_what_its_scan_shows_beside_the_body():
    """A post 7 cm beside the right side (outside the 5 cm side zone), in view of the LiDAR: backing up at full left
    lock the front corner swings over it, so the monitor stops the reverse command ("rear"); straight back it does
    not (the rear known for 1 m: a trail built by driving forwards)."""
    angles, _, _ = beam_angles(1081, FOV)
    post = (0.10, -(0.5 * CAR.width + 0.07))  # rear-axle frame
    ranges = np.full(angles.shape, np.inf)
    k = int(np.argmin(np.abs(angles - math.atan2(post[1], post[0] - CAR.lidar_x))))
    ranges[k] = math.hypot(post[0] - CAR.lidar_x, post[1])
    cfg = FollowerConfig().safety
    for delta, stop in ((CAR.max_steering_angle, True), (0.0, False)):
        mem = RearMemory(CAR)
        for j in range(3):
            mem.advance(j * DT, 0.5 if j else 0.0, 0.0, -0.5 * FOV, 0.5 * FOV)
        assert mem.trail == pytest.approx(1.0)
        v = check_scan(ranges, angles, 0.0, CAR, cfg, steering=delta, steering_now=delta, command_speed=-0.3,
                       rear=mem)
        assert v.stop == stop and (v.reason == "rear") == stop
        assert v.side_clearance > cfg.side_distance  # the side zone alone would not stop it


def test_without_a_command_a_reverse_speed_is_judged_behind_and_ahead():
    """The safety node without an autonomy topic: its speed is the motors' command, which may switch from forwards to
    reverse while the car still rolls forwards: both zones."""
    assert travel_zones(-0.4, None) == (True, True)  # (the motors' command switched back: it may still roll on)
    assert travel_zones(0.4, None) == (True, False)


def test_the_plants_brake_from_reverse_at_max_decel_and_speed_up_backwards_at_max_accel():
    for plant in ("kinematic", "single_track"):
        car = Car(CAR, DynamicsConfig(plant=plant, latency=0.0))
        st = car.step(0.0, -1.0, DT)
        assert st.speed == pytest.approx(-CAR.max_accel * DT, rel=0.05)
        for _ in range(40):
            st = car.step(0.0, -1.0, DT)
        v0 = st.speed
        st = car.step(0.0, 0.0, DT)
        assert st.speed - v0 == pytest.approx(CAR.max_decel * DT, rel=0.05)


def test_behind_the_body_the_band_reaches_the_swing_on_the_outer_side_only():
    """Full left lock: a point behind the car on the outer (right) side beyond the rear bumper's own band but within
    the front corner's swing has a finite clearance (the rear bumper's arc; the band alone said inf); one in the
    strip just behind the bumper's outer corner is blocked (0); on the inner side the band keeps its radius."""
    d = CAR.max_steering_angle
    kappa = math.tan(d) / CAR.wheelbase
    R = 1.0 / kappa
    zone_w = 0.5 * CAR.width + 0.05
    swing = math.hypot(CAR.front_overhang, R + 0.5 * CAR.width) + 0.05
    r_band = math.hypot(CAR.rear_overhang, R + zone_w)
    # behind, outer side, between the band and the swing, well ahead of the bumper's ray
    rho, phi = 0.5 * (r_band + swing), 0.6  # polar about C = (0, R), measured from the downward ray
    p = np.array([[-rho * math.sin(phi)], [R - rho * math.cos(phi)]])
    assert p[1, 0] < 0.0 and p[0, 0] < -CAR.rear_overhang
    assert front_clearance(-p[0], p[1], kappa, CAR.rear_overhang, zone_w) == math.inf  # the band alone misses it
    c = rear_clearance(p[0], p[1], CAR, zone_w, (d,))
    assert 0.0 < c < math.inf
    strip = np.array([[-CAR.rear_overhang - 0.005], [-(0.5 * CAR.width + 0.06)]])
    assert rear_clearance(strip[0], strip[1], CAR, zone_w, (d,)) == 0.0
    inner = np.array([[-0.3], [0.35]])
    assert rear_clearance(inner[0], inner[1], CAR, zone_w, (d,)) == pytest.approx(
        front_clearance(-inner[0], inner[1], kappa, CAR.rear_overhang, zone_w))


def test_the_followers_memory_trail_follows_the_signed_odometry():
    cfg = FollowerConfig(side=-1, velocity=1.0, desired_distance=0.3, controller="pd")
    f = WallFollower(cfg)
    angles, a0, inc = beam_angles(1081, FOV)
    r = _box_scan(angles, 0.3, 0.3, 20.0, 20.0, CAR.lidar_x)
    for k in range(40):  # 1 s forwards at 1 m/s (odometry)
        f.step(r, a0, inc, k * DT, speed=1.0)
    forward = f._rear.trail
    assert forward == pytest.approx(39 * DT * 1.0, abs=1e-6)
    for k in range(40, 60):  # 0.5 s backwards at 0.4 m/s
        f.step(r, a0, inc, k * DT, speed=-0.4)
    assert f._rear.trail == pytest.approx(forward - 20 * DT * 0.4, abs=1e-6)
