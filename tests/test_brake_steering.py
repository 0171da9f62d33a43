"""Braking steering (safety.monitor, "Braking steering"): a stop while the car still rolls brakes with the
command's steering when its braking path comes to rest short of every obstacle point, else with the steering
nearest the command whose braking path does (none: the one that travels farthest before contact)."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from mpc_wall.command import DriveCommand
from mpc_wall.models import VehicleParams
from mpc_wall.safety import SafetyConfig, SafetyMonitor
from mpc_wall.safety import monitor as monitor_mod
from mpc_wall.safety.monitor import brake_steering

CAR = VehicleParams()
CFG = SafetyConfig()
FULL = CAR.max_steering_angle


def _box_points(x0, x1, y0, y1, step=0.01):
    """The outline of an axis-aligned box [m] in the rear-axle frame, sampled every `step` [m]."""
    xs = np.arange(x0, x1 + 1e-9, step)
    ys = np.arange(y0, y1 + 1e-9, step)
    x = np.concatenate([xs, xs, np.full(ys.size, x0), np.full(ys.size, x1)])
    y = np.concatenate([np.full(xs.size, y0), np.full(xs.size, y1), ys, ys])
    return x, y


def _first_contact(x, y, v, now, target, heading_for=None, dt=1e-3):
    """An independent check of a braking path: explicit Euler at 1 ms (not the monitor's exact arcs), the speed v
    [m/s] for reaction_time then brake_decel to rest, the wheels (first-order lag under the slew limit) heading
    from `now` for `heading_for` (None: `now`) for BRAKE_LATENCY, then for `target` [rad]; returns the distance
    [m] travelled when the (real, not grown) body first holds a point, inf when it never does."""
    st = CFG.stopping
    px = py = th = t = s = 0.0
    delta = now
    first = now if heading_for is None else heading_for
    body = monitor_mod.Footprint.of(CAR)
    lag = 1.0 - math.exp(-dt / CAR.steering_time_constant)
    while v > 0.0:
        aim = first if t < monitor_mod.BRAKE_LATENCY else target
        delta += max(-CAR.max_steering_rate * dt, min(CAR.max_steering_rate * dt, (aim - delta) * lag))
        if t >= st.reaction_time:
            v = max(0.0, v - st.brake_decel * dt)
        px += v * math.cos(th) * dt
        py += v * math.sin(th) * dt
        th += v * math.tan(delta) / CAR.wheelbase * dt
        s += v * dt
        t += dt
        c, sn = math.cos(th), math.sin(th)
        u, w = c * (x - px) + sn * (y - py), -sn * (x - px) + c * (y - py)
        if body.contains(u, w).any():
            return s
    return math.inf


# a box ahead-left on the full-lock-left circle; the straight lane (|y| <= 0.2 m) passes it
LEFT_BOX = (0.6, 1.0, 0.5, 1.2)


def test_a_command_that_brakes_into_an_obstacle_holds_the_free_angle_nearest_it():
    x, y = _box_points(*LEFT_BOX)
    v = 3.0
    # the safety node's case (the default): the servo already has the command, the wheels head for it until the
    # stop reaches them
    assert math.isfinite(_first_contact(x, y, v, 0.0, FULL, heading_for=FULL))  # braking on the command: contact
    held = brake_steering(x, y, v, FULL, 0.0, CAR, CFG)
    assert held is not None and -FULL <= held < FULL
    assert _first_contact(x, y, v, 0.0, held, heading_for=FULL) == math.inf  # on the held angle it comes to rest
    # nearest the command among the monitor's targets: the next one towards the command brakes into the box
    targets = np.linspace(-FULL, FULL, monitor_mod.BRAKE_CANDIDATES)
    nearer = targets[(targets > held + 1e-9)]
    assert nearer.size and math.isfinite(_first_contact(x, y, v, 0.0, float(nearer.min()), heading_for=FULL))


def test_a_command_that_stops_short_is_kept_even_where_the_front_zone_stops_the_car():
    # the same box, a full-lock-left command: the zone between the wheels (0) and the command crosses the box
    # (the front zone stops the car) but the braking path of the command itself curls inside it: nothing changes
    x, y = _box_points(1.45, 1.95, 0.25, 1.5)
    assert monitor_mod.zone_clearance(x, y, CAR, CFG, FULL, 0.0) < CFG.stopping.distance(3.0)
    assert _first_contact(x, y, 3.0, 0.0, FULL, heading_for=FULL) == math.inf
    assert brake_steering(x, y, 3.0, FULL, 0.0, CAR, CFG) is None
    # a wall 2.1 m ahead, the command straight: the front zone stops at 3 m/s (d(3) = 2.15 m), the braking travel
    # (0.45 m + 1.5 m) ends short of it
    x, y = _box_points(CAR.front_overhang + 2.1, CAR.front_overhang + 2.6, -1.0, 1.0)
    assert brake_steering(x, y, 3.0, 0.0, 0.0, CAR, CFG) is None


def test_nothing_free_holds_the_angle_that_travels_farthest():
    # a wall across 0.9 m ahead of the bumper, a box ahead-left: the command (full lock left; the wheels
    # straight, the servo not yet given it: heading_for 0) meets the box first, every other angle the wall later
    b = CAR.front_overhang
    x1, y1 = _box_points(b + 0.9, b + 1.1, -3.0, 3.0)
    x2, y2 = _box_points(b + 0.2, b + 0.9, 0.3, 0.9)
    x, y = np.concatenate([x1, x2]), np.concatenate([y1, y2])
    held = brake_steering(x, y, 3.0, FULL, 0.0, CAR, CFG, heading_for=0.0)
    assert held is not None and held < FULL
    cmd = _first_contact(x, y, 3.0, 0.0, FULL, heading_for=0.0)
    got = _first_contact(x, y, 3.0, 0.0, held, heading_for=0.0)
    assert math.isfinite(cmd) and math.isfinite(got) and got > cmd + 0.3  # a later contact: a slower one


@pytest.mark.parametrize("speed", [0.0, 0.05, -1.0, math.nan, math.inf, None, "fast"])
def test_at_rest_backwards_or_without_a_speed_the_command_is_kept(speed, monkeypatch):
    def never(*a, **k):
        raise AssertionError("no braking path for a car that does not roll forwards")

    monkeypatch.setattr(monitor_mod, "braking_paths", never)
    x, y = _box_points(*LEFT_BOX)
    assert brake_steering(x, y, speed, FULL, 0.0, CAR, CFG) is None


def test_without_the_wheels_angle_or_points_the_command_is_kept():
    x, y = _box_points(*LEFT_BOX)
    assert brake_steering(x, y, 3.0, FULL, None, CAR, CFG) is None
    assert brake_steering(np.array([np.nan]), np.array([1.0]), 3.0, FULL, 0.0, CAR, CFG) is None  # no points
    assert brake_steering(x + 20.0, y, 3.0, FULL, 0.0, CAR, CFG) is None  # nothing within reach


def test_braking_paths_travel_the_stopping_models_distance():
    st = CFG.stopping
    for v in (0.5, 2.0, 4.0):
        s, px, py, pt = monitor_mod.braking_paths(v, 0.0, np.array([0.0, FULL]), CAR, st)
        travel = v * st.reaction_time + v * v / (2.0 * st.brake_decel)
        assert s[-1] == pytest.approx(travel, abs=v * monitor_mod.BRAKE_DT + 1e-9)
        assert px[0, -1] == pytest.approx(s[-1], rel=1e-9) and np.allclose(py[0], 0.0)  # straight
        # full lock: once the wheels are there (slew 0.11 s, then the lag), the heading turns at tan(delta) / L per metre
        assert (pt[1, -1] - pt[1, -2]) / (s[-1] - s[-2]) == pytest.approx(math.tan(FULL) / CAR.wheelbase, rel=1e-2)
        assert np.all(np.diff(pt[1]) >= 0.0) and np.allclose(pt[0], 0.0)
        # the wheels at full lock all along: exactly on the circle of radius L / tan(delta) about (0, R)
        s, px, py, pt = monitor_mod.braking_paths(v, FULL, np.array([FULL]), CAR, st, heading_for=FULL)
        r = CAR.wheelbase / math.tan(FULL)
        assert np.allclose(np.hypot(px[0], py[0] - r), r, atol=1e-9)
        assert np.allclose(pt[0], s / r, atol=1e-9)


def _fine_path(v, now, target, heading_for, dt=1e-4):
    """The braking path's end pose by a fine midpoint integration (an independent reference)."""
    st = CFG.stopping
    x = y = th = t = 0.0
    rate = CAR.max_steering_rate
    lag = 1.0 - math.exp(-0.5 * dt / CAR.steering_time_constant)
    delta = now

    while v > 0.0:
        for half in (0.25, 0.75):  # the servo on half steps; the angle at the step's middle turns it
            aim = heading_for if t + half * dt < monitor_mod.BRAKE_LATENCY else target
            delta += max(-rate * 0.5 * dt, min(rate * 0.5 * dt, (aim - delta) * lag))
            if half == 0.25:
                dm = delta
        vm = v if t + 0.5 * dt < st.reaction_time else max(0.0, v - 0.5 * st.brake_decel * dt)
        km = math.tan(dm) / CAR.wheelbase
        thm = th + 0.5 * vm * dt * km
        x += vm * dt * math.cos(thm)
        y += vm * dt * math.sin(thm)
        th += vm * dt * km
        if t + dt > st.reaction_time:
            v = max(0.0, v - st.brake_decel * dt)
        t += dt
    return x, y, th


@pytest.mark.parametrize("v, now, target, heading_for", [(3.0, 0.1, 0.0, FULL), (4.0, -FULL, FULL, -FULL),
                                                         (2.0, 0.0, -0.2, 0.3), (1.0, 0.2, 0.2, 0.2)])
def test_braking_paths_match_a_fine_integration(v, now, target, heading_for):
    s, px, py, pt = monitor_mod.braking_paths(v, now, np.array([target]), CAR, CFG.stopping, heading_for=heading_for)
    fx, fy, fth = _fine_path(v, now, target, heading_for)
    assert math.hypot(px[0, -1] - fx, py[0, -1] - fy) < 0.01  # [m] against a 5 cm margin
    assert abs(pt[0, -1] - fth) < 0.01


def test_a_huge_or_unusable_speed_never_raises_and_stays_cheap():
    import time

    s, px, py, pt = monitor_mod.braking_paths(math.nan, 0.0, np.array([0.0]), CAR, CFG.stopping)
    assert s[-1] == pytest.approx(CAR.max_speed * CFG.stopping.reaction_time
                                  + CAR.max_speed ** 2 / (2 * CFG.stopping.brake_decel), abs=0.05)
    for bad in (math.inf, 1e300, "x", None):
        monitor_mod.braking_paths(bad, 0.0, np.array([0.0]), CAR, CFG.stopping)
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    ranges = _scan_of_box(angles, *LEFT_BOX)
    mon = SafetyMonitor(CAR, CFG)
    mon.set_wheels(0.0)
    w0 = time.perf_counter()
    for k, v in enumerate((1e8, 1e300, 1e5)):
        verdict = mon.check(ranges, angles, v, 0.025 * k, steering=FULL)
        assert verdict.stop
    assert time.perf_counter() - w0 < 5.0  # (it took seconds per scan and then ran out of memory)


def test_a_command_stream_not_seen_does_not_make_the_wheels_known():
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    ranges = np.full(angles.shape, np.inf)
    mon = SafetyMonitor(CAR, CFG)
    for k in range(20):  # half a second of scans, no command seen (the node before any motors' message)
        mon.check(ranges, angles, 0.0, 0.025 * k, steering=None)
    assert not mon.wheels_known
    for k in range(20, 40):
        mon.check(ranges, angles, 0.0, 0.025 * k, steering=0.1)
    assert mon.wheels_known


def _scan_of_box(angles, x0, x1, y0, y1):
    """Exact ranges from the LiDAR (at CAR.lidar_x on the rear-axle frame's x axis) to an axis-aligned box [m]."""
    ox = CAR.lidar_x
    c, s = np.cos(angles), np.sin(angles)
    best = np.full(angles.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for xe in (x0, x1):
            t = (xe - ox) / c
            yy = t * s
            hit = (t > 0) & (yy >= y0) & (yy <= y1)
            best = np.where(hit, np.minimum(best, t), best)
        for ye in (y0, y1):
            t = ye / s
            xx = ox + t * c
            hit = (t > 0) & (xx >= x0) & (xx <= x1)
            best = np.where(hit, np.minimum(best, t), best)
    return best


def test_the_monitor_reports_the_held_angle_and_its_wheel_estimate_follows_it():
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    ranges = _scan_of_box(angles, *LEFT_BOX)
    mon = SafetyMonitor(CAR, CFG)
    for k in range(10):  # straight at 3 m/s for 0.25 s: the wheel estimate has followed the commands
        v = mon.check(ranges, angles, 3.0, 0.025 * k, steering=0.0)
        assert not v.stop and v.brake_steering is None and v.drive_steering(0.1) == 0.1
    assert mon.wheels_known
    v = mon.check(ranges, angles, 3.0, 0.25, steering=FULL)  # the law flips to full lock left at 3 m/s
    assert v.stop and v.brake_steering is not None and v.brake_steering < FULL
    assert v.drive_steering(FULL) == v.brake_steering
    held = v.brake_steering
    # the wheels were given the held angle, not the command: the estimate moves towards it by one slew step
    before = mon.wheels
    v = mon.check(ranges, angles, 2.9, 0.275, steering=FULL)
    assert v.stop and v.brake_steering is not None
    step = CAR.max_steering_rate * 0.025
    assert mon.wheels == pytest.approx(before + max(-step, min(step, held - before)))
    helds = [held, v.brake_steering]
    for k, speed in enumerate((2.8, 2.7, 2.6)):  # on towards the held angles, never on to the command's full lock
        v = mon.check(ranges, angles, speed, 0.3 + 0.025 * k, steering=FULL)
        assert v.stop and v.brake_steering is not None
        helds.append(v.brake_steering)
    assert max(helds) < FULL - 0.05 and mon.wheels <= max(helds) + 1e-9
    # at rest the command's steering again (the release decides the rest)
    v = mon.check(ranges, angles, 0.0, 0.4, steering=FULL)
    assert v.stop and v.brake_steering is None and v.drive_steering(FULL) == FULL


def test_before_the_wheels_angle_is_known_the_command_is_kept():
    """A car may start with its wheels turned: until the estimate has followed the commands for the servo's
    lock-to-lock time (0.21 s) its 0 is a guess, and a stop keeps the command's steering."""
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    ranges = _scan_of_box(angles, *LEFT_BOX)
    lock_to_lock = 2.0 * CAR.max_steering_angle / CAR.max_steering_rate
    mon = SafetyMonitor(CAR, CFG)
    v = mon.check(ranges, angles, 3.0, 0.0, steering=FULL)  # the first scan: at speed, full lock into the box
    assert v.stop and v.brake_steering is None and not mon.wheels_known
    t = 0.025
    while t < lock_to_lock - 0.03:
        v = mon.check(ranges, angles, 3.0, t, steering=FULL)
        assert v.stop and v.brake_steering is None and not mon.wheels_known, t
        t += 0.025
    # known from the servo's lock-to-lock time on: a late flip to full lock into the box is braked off it
    mon2 = SafetyMonitor(CAR, CFG)
    for k in range(10):
        mon2.check(ranges, angles, 3.0, 0.025 * k, steering=0.0)
    assert mon2.wheels_known
    assert mon2.check(ranges, angles, 3.0, 0.25, steering=FULL).brake_steering is not None


def test_a_contact_or_an_unreadable_scan_keeps_the_command(monkeypatch):
    def never(*a, **k):
        raise AssertionError("brake_steering must not be asked")

    monkeypatch.setattr(monitor_mod, "brake_steering", never)
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    mon = SafetyMonitor(CAR, CFG)
    mon.set_wheels(0.0)  # the wheels known: only the verdict's kind keeps the command
    v = mon.check(np.full(3, 1.0), angles, 3.0, 0.0, steering=FULL)  # shapes differ: invalid
    assert v.stop and v.reason == "invalid_scan" and v.brake_steering is None
    ranges = _scan_of_box(angles, CAR.front_overhang - 0.1, CAR.front_overhang + 0.5, 0.05, 0.1)  # in the body
    v = mon.check(ranges, angles, 3.0, 0.025, steering=FULL)
    assert v.stop and v.reason == "contact" and v.brake_steering is None


class _LateTurn:
    """A follower double for sim.env.run_episode: straight ahead at `speed` [m/s], then from t_turn [s] on full
    lock left (a front turn begun late), never slowing: only the safety stop brakes."""

    def __init__(self, speed, t_turn):
        self.config = SimpleNamespace(safety=SafetyConfig())
        self.speed, self.t_turn = speed, t_turn
        self.given: list[tuple[float, float | None]] = []

    def applied(self, speed, steering=None):
        self.given.append((speed, steering))

    def step(self, ranges, angle_min, angle_inc, t, range_min=0.0, range_max=None, speed=None):
        return DriveCommand(FULL if t >= self.t_turn else 0.0, self.speed, "pd", t)


def _late_turn_run():
    """A 3 m wide corridor, the car in it at 3 m/s; a box fills the left of the lane ahead; the law turns full
    lock left into it with the box ~0.8 m beyond the bumper. Returns (log, follower double)."""
    from mpc_wall.sim.env import SimConfig, run_episode
    from mpc_wall.sim.lidar import LIDAR_PRESETS
    from mpc_wall.sim.scenarios import Scenario
    from mpc_wall.sim.world import Scene, SegmentWorld

    v, t_turn = 3.0, 0.5
    x_box = v * t_turn + CAR.front_overhang + 0.8  # the bumper's x at t_turn plus 0.8 m
    y_car = 1.5
    box = [(x_box, y_car + 0.3), (x_box + 0.5, y_car + 0.3), (x_box + 0.5, 2.95), (x_box, 2.95), (x_box, y_car + 0.3)]
    walls = SegmentWorld.from_polylines([[(-3.0, 0.0), (40.0, 0.0)], [(-3.0, 3.0), (40.0, 3.0)], box])
    right = SegmentWorld.from_polylines([[(-3.0, 0.0), (40.0, 0.0)]])
    scen = Scenario("late_turn", "a full-lock turn into a box at speed", Scene(walls), (0.0, y_car, 0.0), -1, 1.5,
                    v, right, max_time=3.0, lidar=replace(LIDAR_PRESETS["hokuyo_ust10lx"], noise_std=0.0),
                    start_speed=v)
    follower = _LateTurn(v, t_turn)
    return run_episode(scen, "pd", SimConfig(seed=0), follower=follower, max_time=3.0), follower


def test_closed_loop_a_late_full_lock_turn_at_speed_brakes_straight_and_stops_short(monkeypatch):
    log, follower = _late_turn_run()
    assert not log.collided and np.min(log.clearance) > 0.05
    stopped = np.flatnonzero(log.safety_stop)
    assert stopped.size and log.speed[-1] < 0.1  # it stopped, and came to rest
    # the wheels stayed off full lock while braking, and the follower was told the steering the drive got
    k0 = int(stopped[0])
    rolling = np.arange(log.t.size) >= k0
    rolling &= log.speed > 0.1
    assert rolling.sum() >= 10 and np.max(log.steering[rolling]) < FULL - 0.05
    assert any(s is not None and s < FULL - 0.05 for _, s in follower.given[k0:])
    # the same run braking on the command's steering (the mechanism removed) drives into the box
    monkeypatch.setattr(monitor_mod, "brake_steering", lambda *a, **k: None)
    log_cmd, _ = _late_turn_run()
    assert log_cmd.collided and log_cmd.contact_speed > 1.0


def test_wheels_set_at_a_handover_are_known_and_followed():
    angles = np.linspace(-0.75 * math.pi, 0.75 * math.pi, 1081)
    ranges = _scan_of_box(angles, *LEFT_BOX)
    mon = SafetyMonitor(CAR, CFG)
    for bad in (math.nan, math.inf, "x", None, True):
        mon.set_wheels(bad)  # ignored
        assert not mon.wheels_known
    mon.set_wheels(-5.0)  # clipped: full lock right
    assert mon.wheels_known and mon.wheels == -FULL
    mon.set_wheels(0.0)
    v = mon.check(ranges, angles, 3.0, 0.0, steering=FULL)  # handed over at 3 m/s, the law turns into the box
    assert v.stop and v.brake_steering is not None and v.brake_steering < FULL  # the first scan already


def test_speed_bound_falls_no_faster_than_braking_and_takes_a_faster_command_at_once():
    from mpc_wall.safety.stopping import speed_bound

    dec = CAR.max_decel
    assert speed_bound(3.0, 0.0, 0.1, dec) == pytest.approx(3.0 - 0.1 * dec)  # the node's own stop: still rolling
    assert speed_bound(3.0, 0.0, 10.0, dec) == 0.0
    assert speed_bound(3.0, 2.9, 0.1, dec) == pytest.approx(2.9)  # not below the command
    assert speed_bound(1.0, 3.0, 0.0, dec) == 3.0  # faster: at once (in doubt, fast)
    assert speed_bound(2.0, -0.5, 0.1, dec) == pytest.approx(1.6)  # reversing: it must stop first
    assert speed_bound(0.0, -0.5, 0.1, dec) == -0.5
    assert speed_bound(-1.0, 0.0, 0.1, dec) == pytest.approx(-0.6)
    assert speed_bound(2.0, math.nan, 0.1, dec) == 2.0 and speed_bound(math.nan, 1.0, 0.1, dec) == 1.0
    assert speed_bound(math.nan, math.nan, 0.1, dec) == 0.0 and speed_bound(2.0, 0.0, -1.0, dec) == 0.0
    assert speed_bound("x", 1.0, None, dec) == 1.0
