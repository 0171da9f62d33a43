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


def _segment_ranges(angles, p, q):
    """Range [m] along each beam from the LiDAR to the segment p-q (laser frame; inf: the beam misses it)."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    p, q = np.asarray(p, float), np.asarray(q, float)
    e = q - p
    den = -d[:, 0] * e[1] + d[:, 1] * e[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-p[0] * e[1] + p[1] * e[0]) / den
        u = (d[:, 0] * p[1] - d[:, 1] * p[0]) / den
    return np.where((np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)


def _blocked_lane():
    """A wall 0.25 m on the right and a wall piece across the right half of the lane 0.125 m before the bumper: the
    PD's arc (straight on) is blocked, arcs to the left are free."""
    cfg = FollowerConfig(side=-1, velocity=1.0, desired_distance=0.25, controller="pd",
                         front_turn=FrontTurnConfig(enabled=False))
    angles, a0, inc = beam_angles(1081)
    ranges = np.minimum(ray_to_line(angles, 0.0, -1.0, 0.25), _segment_ranges(angles, (0.4, -0.8), (0.4, -0.1)))
    scan = parse_scan(ranges, a0, inc)
    wall = fit_side_wall(scan, -1, 0.25, cfg.perception)
    assert wall.valid
    return cfg, scan, wall, ranges, angles


def _supervised(scan, wall, cfg, steering_now, wait, stamp, speed_now=0.0):
    """The seed law's answer through the supervisor's wait (what WallFollower does each scan)."""
    from mpc_wall.controllers import wait_for_arc

    delta, v, source = seed_law(scan, wall, speed_now, cfg, steering_now=steering_now)
    out = wait_for_arc(scan, delta, v, source, cfg, steering_now, wait, stamp, speed_now)
    return (delta, v, source) if out is None else (*out, "free_arc")


def test_a_law_whose_arc_is_blocked_waits_then_takes_the_nearest_free_arc_wheels_first():
    """The law's arc blocked (v_free = 0: it stood there for ever): it waits FREE_ARC_WAIT at speed 0 on its own
    steering (someone crossing has passed by then), then turns to the nearest free candidate, at speed 0 while the
    zone between the wheels' angle and it is blocked, and drives at up to FREE_ARC_SPEED once the wheels are there;
    the safety monitor releases that command at rest."""
    from mpc_wall.controllers import FREE_ARC_CANDIDATES, FREE_ARC_SPEED, FREE_ARC_WAIT, ArcWait, pd_steering

    cfg, scan, wall, ranges, angles = _blocked_lane()
    law, _ = pd_steering(wall, 0.0, cfg)
    assert free_speed(scan, law, cfg) == 0.0  # the law alone would stand for ever
    wait = ArcWait()
    for k in range(int(round(FREE_ARC_WAIT / 0.025))):  # waiting, 40 Hz scans: the law's own steering, at rest
        assert _supervised(scan, wall, cfg, law, wait, 0.025 * k) == (law, 0.0, "pd")
    assert seed_law(scan, wall, 0.0, cfg, steering_now=law) == (law, 0.0, "pd")  # the law alone: never
    delta, v, source = _supervised(scan, wall, cfg, law, wait, FREE_ARC_WAIT)
    assert source == "free_arc"
    assert delta > law and v == 0.0  # turn the wheels first: the zone between law and delta is blocked
    assert free_speed(scan, delta, cfg) > 0.0
    cands = np.linspace(-CAR.max_steering_angle, CAR.max_steering_angle, FREE_ARC_CANDIDATES)
    nearer = cands[np.abs(cands - law) < abs(delta - law) - 1e-12]
    assert free_speed(scan, delta, cfg) >= FREE_ARC_SPEED  # the nearest whose arc allows a walking pace
    assert all(free_speed(scan, float(c), cfg) < FREE_ARC_SPEED for c in nearer)
    delta2, v2, _ = _supervised(scan, wall, cfg, delta, wait, FREE_ARC_WAIT + 0.025)
    assert delta2 == delta and 0.0 < v2 <= FREE_ARC_SPEED  # the next scan, wheels there: a walking pace
    mon = SafetyMonitor(CAR, cfg.safety)
    verdicts = [mon.check(ranges, angles, 0.0, 0.025 * k, steering=delta, command_speed=v2, scan_time=0.025)
                for k in range(20)]
    assert not verdicts[-1].stop


def test_the_wait_counts_the_distance_driven_and_restarts_after_a_gap_backwards_or_another_law():
    from mpc_wall.controllers import ARC_WAIT_GAP, ArcWait

    w = ArcWait()
    assert w.update(0.0, True, 0.0) == 0.0 and w.since == 0.0  # the first watched scan starts the watch
    assert w.update(0.1, True, 0.5) == pytest.approx(0.05)    # |speed| dt between the scans [m]
    assert w.update(0.2, True, -0.5) == pytest.approx(0.10)   # (a speed's sign does not matter)
    assert w.update(0.2, True, 3.0) == pytest.approx(0.10)    # a repeated stamp adds nothing
    assert w.update(0.3, False, 0.0) == 0.0 and math.isnan(w.since)  # another law: not watched
    assert w.update(0.4, True, 0.0) == 0.0 and w.since == 0.4
    assert w.update(0.4 + ARC_WAIT_GAP + 0.05, True, 1.0) == 0.0 and w.since > 0.9  # a gap: no evidence, again
    assert w.update(0.5, True, 1.0) == 0.0 and w.since == 0.5  # backwards: from there
    assert w.update(0.6, True, 1.0) == pytest.approx(0.1)
    w.freeing = True
    assert w.update(math.nan, True, 1.0) == 0.0 and math.isnan(w.since) and not w.freeing  # no time: none
    w.update(1.0, True, 0.0)
    assert w.update(1.1, True, math.nan) == 0.0 and math.isnan(w.since)  # no speed: none
    w.clear()
    assert math.isnan(w.since) and math.isnan(w.last) and w.moved == 0.0 and not w.freeing


def test_a_law_that_dithers_without_getting_anywhere_is_stuck_one_that_moves_is_not():
    """The MPC's stuck plan commanded 0.12 m/s one scan and 0 the next, its steering jittering, and the car never
    left: judged by the distance driven (< STUCK_DISTANCE in FREE_ARC_WAIT), not by each command, it is stuck and
    takes the free arc. A car that gets somewhere (STUCK_DISTANCE in the window, at any command) never does."""
    from mpc_wall.controllers import FREE_ARC_WAIT, STUCK_DISTANCE, ArcWait, wait_for_arc

    cfg, scan, wall, _, _ = _blocked_lane()
    law = seed_law(scan, wall, 0.0, cfg, steering_now=0.0)[0]
    n = int(round(FREE_ARC_WAIT / 0.025))
    wait = ArcWait()
    creep = 0.9 * STUCK_DISTANCE / FREE_ARC_WAIT  # the car's speed [m/s]: not enough to get anywhere
    for k in range(n):
        cmd = 0.12 if k % 2 else 0.0
        assert wait_for_arc(scan, law + 0.01 * (k % 3), cmd, "mpc", cfg, law, wait, 0.025 * k, creep) is None
    assert wait_for_arc(scan, law, 0.12, "mpc", cfg, law, wait, 0.025 * n, creep) is not None  # stuck
    wait = ArcWait()
    slow = 1.1 * STUCK_DISTANCE / FREE_ARC_WAIT  # just enough to get STUCK_DISTANCE in the wait
    for k in range(4 * n):  # the same commands, the car slowly getting somewhere
        assert wait_for_arc(scan, law, 0.0, "mpc", cfg, law, wait, 0.025 * k, slow) is None, k


def test_the_free_arc_lasts_a_body_length_or_until_the_law_moves_on_a_free_arc():
    from mpc_wall.controllers import FREE_ARC_DISTANCE, FREE_ARC_SPEED, FREE_ARC_WAIT, ArcWait, wait_for_arc

    cfg, scan, wall, _, _ = _blocked_lane()
    law = seed_law(scan, wall, 0.0, cfg, steering_now=0.0)[0]
    n = int(round(FREE_ARC_WAIT / 0.025))

    def stuck_wait():
        w = ArcWait()
        for k in range(n + 1):
            out = wait_for_arc(scan, law, 0.0, "pp", cfg, law, w, 0.025 * k, 0.0)
        assert out is not None and w.freeing
        return w, out[0]

    w, free = stuck_wait()
    k, t = 0, 0.025 * n
    for k in range(1, 200):  # driving the free arc at a walking pace: the law (standing) does not answer
        if wait_for_arc(scan, law, 0.0, "pp", cfg, free, w, t + 0.025 * k, FREE_ARC_SPEED) is None:
            break
    assert k * 0.025 * FREE_ARC_SPEED == pytest.approx(FREE_ARC_DISTANCE, abs=0.025 * FREE_ARC_SPEED + 1e-9)
    assert not w.freeing  # watched again: the law answers (and another FREE_ARC_WAIT before the next free arc)
    w, free = stuck_wait()
    assert free_speed(scan, free, cfg, free) >= FREE_ARC_SPEED
    # the law now commands a walking pace on an arc that is free: it answers at once
    assert wait_for_arc(scan, free, FREE_ARC_SPEED, "pp", cfg, free, w, 0.025 * (n + 1), 0.0) is None
    assert not w.freeing
    w, free = stuck_wait()  # ... but not while its own arc is short
    assert wait_for_arc(scan, law, FREE_ARC_SPEED, "pp", cfg, free, w, 0.025 * (n + 1), 0.0) is not None


def test_the_follower_does_not_take_a_free_arc_after_a_scan_outage():
    """Blocked for 0.2 s, then 2.3 s without usable scans (no returns): the follower's first blocked scan after it
    waits again (someone may have stepped in front meanwhile), and takes the free arc only FREE_ARC_WAIT later."""
    from mpc_wall import WallFollower
    from mpc_wall.controllers import FREE_ARC_WAIT

    cfg, scan, wall, ranges, angles = _blocked_lane()
    f = WallFollower(cfg)
    a0, inc = float(angles[0]), float(angles[1] - angles[0])
    steer = []
    t = 0.0
    for _ in range(9):  # 0 .. 0.2 s blocked
        steer.append(f.step(ranges, a0, inc, t, speed=0.0).steering_angle)
        t += 0.025
    law = steer[0]
    assert all(s == law for s in steer)
    while t < 2.5:  # no returns: the follower stands, the law does not see these scans
        assert f.step(np.full_like(ranges, np.inf), a0, inc, t, speed=0.0).source == "no_returns"
        t += 0.025
    t0 = t
    while t < t0 + FREE_ARC_WAIT - 0.05:
        cmd = f.step(ranges, a0, inc, t, speed=0.0)
        assert (cmd.steering_angle, cmd.speed) == (law, 0.0), t
        t += 0.025
    for _ in range(4):
        cmd = f.step(ranges, a0, inc, t, speed=0.0)
        t += 0.025
    assert cmd.steering_angle > law and cmd.source == "free_arc"  # waited again, then the free arc
    f.reset()
    assert math.isnan(f._arc_wait.since)


def test_seeking_never_takes_a_free_arc():
    """Without a wall the law seeks; round a blocked seek arc a free arc drove the car in circles in the open."""
    from mpc_wall.controllers import FREE_ARC_WAIT, ArcWait, seek_command
    from mpc_wall.perception import WallEstimate

    cfg, scan, _, _, _ = _blocked_lane()
    seek, _ = seek_command(cfg)
    assert free_speed(scan, seek, cfg) == 0.0
    wait = ArcWait()
    for k in range(int(round(2 * FREE_ARC_WAIT / 0.025)) + 1):
        delta, v, source = _supervised(scan, WallEstimate(valid=False, side=-1), cfg, seek, wait, 0.025 * k)
        assert (delta, v, source) == (seek, 0.0, "no_wall")


def test_with_no_free_arc_at_all_the_law_stands_on_its_own_steering():
    cfg = FollowerConfig(side=-1, velocity=1.0, desired_distance=0.25, controller="pd",
                         front_turn=FrontTurnConfig(enabled=False))
    from mpc_wall.controllers import FREE_ARC_WAIT, ArcWait
    scan, _ = _scan(0.25, 0.3)  # a wall across the lane 0.3 m ahead of the LiDAR
    wall = fit_side_wall(scan, -1, 0.25, cfg.perception)
    from mpc_wall.controllers import free_arc, pd_steering
    law, _ = pd_steering(wall, 0.0, cfg)
    assert free_arc(scan, law, cfg, law) == (law, 0.0)
    wait = ArcWait()
    for k in range(int(round(2 * FREE_ARC_WAIT / 0.025)) + 1):
        assert _supervised(scan, wall, cfg, law, wait, 0.025 * k) == (law, 0.0, "pd")


def test_the_front_turn_counts_the_distance_driven_while_speeding_up():
    """From rest the trigger adds the distance driven while the wheels reach full lock and the car speeds up to
    the law's velocity (not 0 t_steer); at the velocity it is v t_steer."""
    from mpc_wall.controllers import front_turn_distance, steer_travel, turn_out_distance

    cfg = FollowerConfig(side=-1, velocity=2.0, desired_distance=0.25, controller="pd")
    t_steer = CAR.max_steering_angle / CAR.max_steering_rate + CAR.steering_time_constant
    a = CAR.max_accel
    t_acc = min(t_steer, 2.0 / a)
    assert steer_travel(0.0, t_steer, cfg) == pytest.approx(0.5 * a * t_acc ** 2 + 2.0 * (t_steer - t_acc))
    assert steer_travel(2.0, t_steer, cfg) == pytest.approx(2.0 * t_steer)
    assert steer_travel(3.0, t_steer, cfg) == pytest.approx(3.0 * t_steer)  # faster than the law: no slowing counted
    assert front_turn_distance(0.0, cfg) >= turn_out_distance(cfg) + steer_travel(0.0, t_steer, cfg) - 1e-12
    assert front_turn_distance(0.0, cfg) > turn_out_distance(cfg)  # v t_steer counted 0 from rest


@pytest.mark.parametrize("name", ["grid_d0.25_v0.5", "grid_d0.25_v1.0"])
def test_the_pd_finishes_the_tight_grid_corners_under_the_fault_campaign(name):
    """Issue 13's campaign, d = 0.25 m: before, the PD ended nose-in and held (v1.0: its front turn, started after a
    stop at 0.13 m/s, counted 0.13 t_steer of travel while it sped up to 1 m/s; v0.5: stopped in the corner with
    the wheels on an arc the monitor blocks, another arc free)."""
    from mpc_wall.sim.campaign import run_fault_task

    row = run_fault_task((name, "pd", 0))
    assert row["end_reason"] == "finished", row.get("timeout_mode")
    assert not row["collision"] and row["unsafe_commands"] == 0


@pytest.mark.parametrize("controller", ["pd", "pp", "mpc"])
def test_every_law_that_stands_on_a_blocked_arc_waits_then_takes_the_free_arc(controller):
    """The supervisor's wait is the follower's, for whichever law answers: the PD, the pure pursuit and the MPC
    all stand on the blocked lane (their own arcs have no free speed; the MPC's plan and the pursuit stood there
    for ever before), wait FREE_ARC_WAIT at speed 0, then drive the nearest free arc at a walking pace, reported
    "free_arc"; the MPC is told, and its plan that stood is forgotten."""
    from dataclasses import replace

    from mpc_wall import SOURCES, WallFollower
    from mpc_wall.controllers import FREE_ARC_SPEED, FREE_ARC_WAIT

    cfg, scan, wall, ranges, angles = _blocked_lane()
    f = WallFollower(replace(cfg, controller=controller))
    a0, inc = float(angles[0]), float(angles[1] - angles[0])
    own = {"pd": "pd", "pp": "pp", "mpc": "mpc"}[controller]
    n = int(round(FREE_ARC_WAIT / 0.025))
    for k in range(n):  # 40 Hz scans, at rest
        cmd = f.step(ranges, a0, inc, 0.025 * k, speed=0.0)
        assert cmd.source == own and cmd.speed == 0.0, (k, cmd.source)
        assert free_speed(scan, cmd.steering_angle, cfg) == 0.0
    cmds = [f.step(ranges, a0, inc, 0.025 * k, speed=0.0) for k in range(n, n + 4)]
    assert all(c.source == "free_arc" and c.predicted_path is None for c in cmds) and "free_arc" in SOURCES
    assert free_speed(scan, cmds[-1].steering_angle, cfg) > 0.0
    assert 0.0 < cmds[-1].speed <= FREE_ARC_SPEED
    if controller == "mpc":
        assert f._mpc.mem.plan is None and f._mpc.mem.steering == cmds[-1].steering_angle


def test_the_wait_is_one_timer_whichever_law_answers_and_seeking_or_stop_restart_it():
    """Answers from the MPC, its shifted plan and its seed-law fallback add up (a path that came and went scan to
    scan reset a wait kept per law); seeking and the MPC's "stop" do not wait and start the wait again."""
    from mpc_wall.controllers import FREE_ARC_WAIT, ArcWait, wait_for_arc

    cfg, scan, wall, _, _ = _blocked_lane()
    law = seed_law(scan, wall, 0.0, cfg, steering_now=0.0)[0]
    assert free_speed(scan, law, cfg, law) == 0.0
    wait = ArcWait()
    n = int(round(FREE_ARC_WAIT / 0.025))
    sources = ["mpc", "mpc_shifted", "pd_fallback", "front_turn"]
    for k in range(n):
        assert wait_for_arc(scan, law, 0.0, sources[k % 4], cfg, law, wait, 0.025 * k, 0.0) is None
    out = wait_for_arc(scan, law, 0.0, "mpc", cfg, law, wait, 0.025 * n, 0.0)
    assert out is not None and free_speed(scan, out[0], cfg) > 0.0
    for breaker in ("no_wall", "stop"):
        wait = ArcWait()
        for k in range(n):
            assert wait_for_arc(scan, law, 0.0, "pp", cfg, law, wait, 0.025 * k, 0.0) is None
        assert wait_for_arc(scan, law, 0.0, breaker, cfg, law, wait, 0.025 * n, 0.0) is None
        assert wait_for_arc(scan, law, 0.0, "pp", cfg, law, wait, 0.025 * (n + 1), 0.0) is None, breaker  # again


def test_without_time_stamps_the_wait_never_runs_out():
    """NaN stamps (a driver without time): nothing can be timed, so the law answers, never a free arc."""
    from mpc_wall import WallFollower
    from mpc_wall.controllers import FREE_ARC_WAIT, ArcWait, wait_for_arc

    cfg, scan, wall, ranges, angles = _blocked_lane()
    f = WallFollower(cfg)
    a0, inc = float(angles[0]), float(angles[1] - angles[0])
    for _ in range(int(round(2 * FREE_ARC_WAIT / 0.025))):
        assert f.step(ranges, a0, inc, math.nan, speed=0.0).source == "pd"
    law = seed_law(scan, wall, 0.0, cfg, steering_now=0.0)[0]
    w = ArcWait()
    assert all(wait_for_arc(scan, law, 0.0, "pp", cfg, law, w, math.nan, 0.0) is None for _ in range(200))


def test_a_law_that_asks_to_drive_on_a_free_arc_is_not_stuck_while_something_else_holds_the_car():
    """A car held at rest (a safety stop, the mux, teleop) while its law asks for a walking pace or more on an arc
    that is free: the supervisor never overrides it, however long the hold."""
    from mpc_wall.controllers import FREE_ARC_WAIT, ArcWait, wait_for_arc

    cfg, scan, wall, _, _ = _blocked_lane()
    free = next(float(c) for c in np.linspace(-CAR.max_steering_angle, CAR.max_steering_angle, 17)
                if free_speed(scan, float(c), cfg, float(c)) >= 1.0)
    w = ArcWait()
    assert all(wait_for_arc(scan, free, 1.0, "pd", cfg, free, w, 0.025 * k, 0.0) is None
               for k in range(int(round(3 * FREE_ARC_WAIT / 0.025))))


def test_a_free_arc_held_as_long_as_the_wait_ends_and_the_law_answers_again():
    """On the free arc but held (a side stop beside it): after FREE_ARC_WAIT without getting anywhere the law
    answers again (and, still stuck, another FREE_ARC_WAIT later a new free arc is chosen)."""
    from mpc_wall.controllers import FREE_ARC_WAIT, ArcWait, wait_for_arc

    cfg, scan, wall, _, _ = _blocked_lane()
    law = seed_law(scan, wall, 0.0, cfg, steering_now=0.0)[0]
    n = int(round(FREE_ARC_WAIT / 0.025))
    w = ArcWait()
    outs = [wait_for_arc(scan, law, 0.0, "pp", cfg, law, w, 0.025 * k, 0.0) for k in range(n + 1)]
    assert outs[-1] is not None and w.freeing
    free = outs[-1][0]
    held = [wait_for_arc(scan, law, 0.0, "pp", cfg, free, w, 0.025 * k, 0.0) for k in range(n + 1, 2 * n + 2)]
    assert all(o is not None and o[0] == free for o in held[:n - 1])  # kept on its arc while held ...
    assert held[-1] is None and not w.freeing  # ... for at most the wait
