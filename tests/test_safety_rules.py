"""Issue 13: objects have a size, one memory per side, the release state machine, scan periods, and the front
release of a car at rest against the speed it will now be driven at."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mpc_wall.command import DriveCommand
from mpc_wall.models import VehicleParams
from mpc_wall.safety import SafetyConfig, SafetyMonitor, check_scan
from mpc_wall.safety.monitor import (
    PATIENCE_PERIODS,
    SIDE_PATIENCE,
    beam_spacing,
    beam_support,
    required_beams,
)
from tests.scans import beam_angles, ray_to_line

CAR = VehicleParams()
HOKUYO = beam_angles(1081)[0]  # 0.25 deg
MIT = np.linspace(-4.71 / 2, 4.71 / 2, 100)  # the MIT simulator's 100 beams (2.7 deg)
CFG = SafetyConfig(release_time=0.2)


def _free(angles):
    return np.full(angles.shape, np.inf)


def _pole(angles, rng, bearing=0.0, width=0.02, scan=None):
    """A round pole of diameter `width` [m], its front `rng` [m] from the LiDAR at `bearing` [rad]: exact
    ray-circle intersections (the narrowest silhouette an object that wide has)."""
    out = _free(angles) if scan is None else scan.copy()
    rho = 0.5 * width
    c = rng + rho  # centre distance
    off = np.sin(angles - bearing) * c
    hit = (np.abs(off) <= rho) & (np.cos(angles - bearing) > 0.0)
    out[hit] = c * np.cos(angles[hit] - bearing) - np.sqrt(rho * rho - off[hit] ** 2)
    return out


def _spike(angles, rng, bearing=0.0, scan=None):
    out = _free(angles) if scan is None else scan.copy()
    out[int(np.argmin(np.abs(angles - bearing)))] = rng
    return out


def _primed(config=CFG, angles=HOKUYO, t=0.0, speed=2.0, background=None):
    """A monitor that has seen one clear scan at t (so the next one has a history)."""
    mon = SafetyMonitor(CAR, config)
    assert not mon.check(_free(angles) if background is None else background, angles, speed, t).stop
    return mon


# ------------------------------------------------------------------ the size rule's math
def test_required_beams_is_the_floor_of_the_angle_a_min_width_object_subtends():
    d = beam_spacing(HOKUYO)
    assert d == pytest.approx(math.radians(0.25), rel=1e-6)
    r = np.array([0.5, 1.0, 2.0, 2.2, 2.35, 8.0])
    n = required_beams(r, d, 0.02)
    assert n.tolist() == [8, 4, 2, 2, 1, 1]
    for ri, ni in zip(r, n, strict=True):  # the bound: floor(alpha / Delta), alpha = 2 asin(w / (2r + w))
        assert ni == max(1, math.floor(2 * math.asin(0.02 / (2 * ri + 0.02)) / d))
    assert required_beams(np.array([0.2, 0.5]), beam_spacing(MIT), 0.02).tolist() == [2, 1]
    assert required_beams(np.array([0.5]), d, 0.0).tolist() == [1]  # w = 0: every return counts
    assert required_beams(np.array([0.5]), math.inf, 0.02).tolist() == [1]  # one beam
    assert beam_spacing(np.array([0.3])) == math.inf


def test_support_counts_the_chain_of_consistent_neighbours_and_bridges_short_dropouts():
    r = np.array([np.inf, 1.0, 1.01, 0.99, np.inf, 3.0, 0.4, 3.0, 1.0, np.nan, np.nan, 1.0, np.nan, np.nan, np.nan,
                  1.0])
    usable = np.isfinite(r) & (r > 0)
    s = beam_support(r, usable, math.radians(0.25))
    assert s[1:4].tolist() == [3, 3, 3]  # one object over three beams
    assert s[6] == 1  # a spike between two returns 2.6 m behind it
    assert s[8] == 4 and s[11] == 4  # two NaN beams bridged (and counted)
    assert s[15] == 1  # three are not
    assert s[0] == 0 and s[9] == 0


# ------------------------------------------------------------------ spike vs pole
@pytest.mark.parametrize("angles", [HOKUYO, MIT], ids=["1081_beams", "100_beams"])
@pytest.mark.parametrize("v", [0.5, 1.0, 2.0, 3.0, 4.0])
def test_a_single_beam_spike_stops_only_where_a_real_object_covers_one_beam(angles, v):
    # at every range inside the front zone at this speed: a one-beam spike (with a history: the monitor) does not
    # stop the car where n(r) >= 2 beams, and does where n(r) = 1 (beyond 2.29 m on the Hokuyo, nearly everywhere
    # on the MIT simulator's LiDAR)
    d = CFG.stopping.distance(v)
    lidar_to_bumper = CAR.front_overhang - CAR.lidar_x
    spacing = beam_spacing(angles)
    for rng in np.linspace(lidar_to_bumper + 0.05, lidar_to_bumper + d - 0.05, 7):
        mon = _primed(speed=v, angles=angles)
        verdict = mon.check(_spike(angles, rng), angles, v, 0.025)
        n = int(required_beams(np.array([rng]), spacing, CFG.min_object_width)[0])
        assert verdict.stop == (n == 1), (rng, n, verdict)


@pytest.mark.parametrize("angles", [HOKUYO, MIT], ids=["1081_beams", "100_beams"])
@pytest.mark.parametrize("v", [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0])
def test_a_2cm_pole_at_the_stopping_distance_stops_the_car_at_once(angles, v):
    d = CFG.stopping.distance(v)
    rng = CAR.front_overhang - CAR.lidar_x + d - 0.01
    pole = _pole(angles, rng)
    mon = _primed(speed=v, angles=angles)
    if np.isinf(pole).all():
        # the pole falls between two beams (the MIT simulator's LiDAR): only where it is narrower than r Delta, and
        # then no rule on returns can see it
        assert 0.02 < rng * beam_spacing(angles)
        assert not mon.check(pole, angles, v, 0.025).stop
        return
    verdict = mon.check(pole, angles, v, 0.025)
    assert verdict.stop and verdict.reason == "front"
    assert verdict.front_clearance == pytest.approx(d - 0.01, abs=1e-3)  # r cos(beam angle)


@pytest.mark.parametrize("v", [0.5, 1.0, 2.0, 3.0, 4.0])
def test_a_round_2cm_pole_at_the_stopping_distance_stops_the_car_at_every_placement_on_the_beam_grid(v):
    # the round pole is the narrowest silhouette of a 2 cm object (the bound n(r) is derived for it): at the end of
    # the front zone, wherever it falls on the Hokuyo's beam grid, its returns are supported and the car stops
    rng = CAR.front_overhang - CAR.lidar_x + CFG.stopping.distance(v) - 0.02
    for offset in np.linspace(0.0, beam_spacing(HOKUYO), 9):
        pole = _pole(HOKUYO, rng, bearing=offset)
        assert np.isfinite(pole).sum() >= 1
        verdict = SafetyMonitor(CAR, CFG).check(pole, HOKUYO, v, 0.0)
        assert verdict.stop and verdict.reason == "front", (v, offset)


def test_a_pole_with_a_dropout_inside_still_stops_and_a_pole_with_a_broken_chain_stops_a_scan_later():
    rng = 1.0  # n = 4 beams on the Hokuyo, the pole covers 4-5
    pole = _pole(HOKUYO, rng)
    hit = np.flatnonzero(np.isfinite(pole))
    nan_inside = pole.copy()
    nan_inside[hit[1]] = np.nan
    assert _primed().check(nan_inside, HOKUYO, 2.0, 0.025).stop
    broken = pole.copy()
    broken[hit[1]] = 0.5  # a range jump (> LINK_TOL) inside the pole: its chain breaks into pieces of < 4 beams
    mon = _primed()
    assert not mon.check(broken, HOKUYO, 2.0, 0.025).stop
    mon.check(pole, HOKUYO, 0.5, 0.05)  # the whole pole seen once (outside the zone at 0.5 m/s: no stop) ...
    assert mon.check(broken, HOKUYO, 2.0, 0.075).stop  # ... then its broken pieces persist: a stop


def test_an_obstacle_whose_chain_breaks_still_counts_but_two_spikes_in_a_row_do_not():
    # a 2 cm pole 1.0 m ahead (n = 4 beams), outside the zone at 0.5 m/s: an obstacle point, no stop. The next scan
    # (the car at 2 m/s: inside d(2) = 1.17 m) only one of its beams returns (the others dropped out): it continues
    # the previous scan's obstacle, the car stops
    pole = _pole(HOKUYO, 1.0)
    mon = _primed(speed=0.5)
    assert not mon.check(pole, HOKUYO, 0.5, 0.025).stop
    hit = np.flatnonzero(np.isfinite(pole))
    broken = _free(HOKUYO)
    broken[hit[1]] = 1.0 - 0.0125  # 0.5 m/s x 25 ms nearer
    assert required_beams(np.array([1.0]), beam_spacing(HOKUYO), 0.02)[0] == 4
    assert mon.check(broken, HOKUYO, 2.0, 0.05).reason == "front"
    # the same single return after a clear scan is a spike: no stop; and again on the next scan: still none
    mon = _primed(speed=2.0)
    assert not mon.check(broken, HOKUYO, 2.0, 0.025).stop
    assert not mon.check(broken, HOKUYO, 2.0, 0.05).stop


def test_without_a_history_every_return_counts():
    # the first scan, the pure check without `previous`, after a gap: in doubt, stop
    spike = _spike(HOKUYO, 0.6)
    assert check_scan(spike, HOKUYO, 1.0, CAR, CFG).stop
    assert not check_scan(spike, HOKUYO, 1.0, CAR, CFG, previous=(np.zeros(0), np.zeros(0))).stop
    assert check_scan(spike, HOKUYO, 1.0, CAR, CFG, previous="garbage").stop  # unusable history: none
    assert SafetyMonitor(CAR, CFG).check(spike, HOKUYO, 1.0, 0.0).stop
    mon = _primed(speed=1.0)
    assert mon.check(spike, HOKUYO, 1.0, 1.0).stop  # 1 s without scans
    assert SafetyConfig(min_object_width=0.0).min_object_width == 0.0
    assert _primed(config=SafetyConfig(min_object_width=0.0), speed=1.0).check(spike, HOKUYO, 1.0, 0.025).stop


@pytest.mark.parametrize("width", [-0.01, math.nan, 1.5, "0.02", True])
def test_bad_min_object_width(width):
    with pytest.raises(ValueError, match="min_object_width"):
        SafetyConfig(min_object_width=width)


def test_spikes_in_noise_do_not_stop_a_car_in_an_empty_corridor():
    # the campaign's 0.5 % spikes (half of them short) on 1081 beams, 1 cm noise, a corridor 1 m to each side,
    # 1 m/s: no stop in 400 scans (10 s); the same spikes without the size rule stop it many times
    rng = np.random.default_rng(7)
    base = np.minimum(ray_to_line(HOKUYO, 0.0, -1.0, 1.0), ray_to_line(HOKUYO, 0.0, 1.0, 1.0))
    with_rule, without = SafetyMonitor(CAR, CFG), SafetyMonitor(CAR, SafetyConfig(min_object_width=0.0))
    stops = {"rule": 0, "none": 0}
    for k in range(400):
        r = base + rng.normal(0.0, 0.01, base.shape)
        spike = (rng.random(r.size) < 0.0025)
        r[spike] = 0.06 + rng.random(np.count_nonzero(spike)) * (r[spike] - 0.06)
        stops["rule"] += with_rule.check(r, HOKUYO, 1.0, 0.025 * k).stop
        stops["none"] += without.check(r, HOKUYO, 1.0, 0.025 * k).stop
    assert stops["rule"] == 0
    assert stops["none"] >= 10


# ------------------------------------------------------------------ one memory per side
def _right_wall(angles, clearance):
    return ray_to_line(angles, 0.0, -1.0, CAR.width / 2 + clearance - CAR.lidar_y)


def _person(angles, clearance, side):
    """A 0.4 m person beside the body on `side` (+1 left, -1 right), `clearance` [m] from it."""
    r = ray_to_line(angles, 0.0, float(side), CAR.width / 2 + clearance)
    x_rear = CAR.lidar_x + np.where(np.isfinite(r), r, 0.0) * np.cos(angles)
    r[(x_rear > CAR.front_overhang) | (x_rear < CAR.front_overhang - 0.4)] = np.inf
    return r


def _hold_time(mon, scan, angles, t0, dt=0.025, limit=5.0, **kw):
    t = t0
    while t - t0 <= limit:
        if not mon.check(scan, angles, 0.0, t, **kw).stop:
            return t - t0
        t += dt
    return math.inf


def test_a_person_on_the_left_is_not_judged_against_the_wall_on_the_right():
    # following a wall 0.10 m from the body on the right for 1 s; a person walks up on the left and stops the car
    # at 0.03 m. The right side's memory (0.10 m) would let the car go with them 0.09 m away; the left's (nothing
    # there before) asks for 0.15 m
    mon = SafetyMonitor(CAR, CFG)
    wall = _right_wall(HOKUYO, 0.10)
    t = 0.0
    for _ in range(40):
        assert not mon.check(wall, HOKUYO, 1.0, t).stop
        t += 0.025
    c = 0.30
    while not mon.check(np.minimum(wall, _person(HOKUYO, c, +1)), HOKUYO, 1.0, t).stop:
        t, c = t + 0.025, c - 0.025
    assert mon.causes == {"left"} and mon.state == "stopped-side"
    assert _hold_time(mon, np.minimum(wall, _person(HOKUYO, 0.09, +1)), HOKUYO, t + 0.025, limit=4.0) == math.inf
    assert _hold_time(mon, np.minimum(wall, _person(HOKUYO, 0.16, +1)), HOKUYO, t + 4.1) == pytest.approx(0.2, abs=0.03)


def test_a_wall_the_car_drove_close_to_itself_releases_after_the_patience_but_a_person_there_does_not():
    # converging on a wall in the last second (0.15 -> 0.10 m), then a 2 cm object stops the car on that side:
    # the bar (~0.105 m) is above the 0.10 m it has. The wall is a wall (it runs along the body and ahead):
    # released after SIDE_PATIENCE (+ release_time). A person standing at 0.10 m in its place: held
    def run(near):
        mon = SafetyMonitor(CAR, CFG)
        t = 0.0
        for k in range(41):
            assert not mon.check(_right_wall(HOKUYO, 0.15 - 0.05 * k / 40), HOKUYO, 1.0, t).stop
            t += 0.025
        assert mon.check(_pole(HOKUYO, CAR.width / 2 + 0.02, bearing=-math.pi / 2, scan=near), HOKUYO, 1.0,
                         t).reason == "side"
        return _hold_time(mon, near, HOKUYO, t + 0.025)

    assert SIDE_PATIENCE + 0.2 - 1e-6 <= run(_right_wall(HOKUYO, 0.10)) <= SIDE_PATIENCE + 0.3
    assert run(_person(HOKUYO, 0.10, -1)) == math.inf


# ------------------------------------------------------------------ the state machine
def test_the_release_states():
    mon = SafetyMonitor(CAR, CFG)
    assert mon.state == "clear" and not mon.stopped
    close = _pole(HOKUYO, 0.5, width=0.3)
    far = _pole(HOKUYO, 3.0, width=0.3)
    assert mon.check(close, HOKUYO, 1.0, 0.0).stop
    assert mon.state == "stopped-front" and mon.causes == {"front"}
    assert mon.check(close, HOKUYO, 0.0, 0.025).reason == "hold" and mon.state == "stopped-front"
    assert mon.check(far, HOKUYO, 0.0, 0.05).stop and mon.state == "releasing"
    assert mon.check(far, HOKUYO, 0.0, 0.075).stop and mon.state == "releasing"
    assert mon.check(close, HOKUYO, 0.0, 0.1).stop and mon.state == "stopped-front"  # not released: back
    for k in range(5, 13):
        assert mon.check(far, HOKUYO, 0.0, 0.025 * k).stop and mon.state == "releasing"
    assert not mon.check(far, HOKUYO, 0.0, 0.325).stop and mon.state == "clear" and mon.causes == frozenset()
    # a side stop
    person = _person(HOKUYO, 0.03, -1)
    assert mon.check(person, HOKUYO, 0.5, 0.35).reason == "side" and mon.state == "stopped-side"
    assert mon.causes == {"right"}
    # a front stop with someone beside: both
    mon.reset()
    assert mon.check(np.minimum(close, person), HOKUYO, 1.0, 0.4).reason == "front"
    assert mon.state == "stopped-front" and mon.causes == {"front", "right"}


@pytest.mark.parametrize("hz", [5.0, 40.0])
@pytest.mark.parametrize("give_scan_time", [True, False])
def test_a_5hz_and_a_40hz_lidar_both_release(hz, give_scan_time):
    period = 1.0 / hz
    kw = {"scan_time": period} if give_scan_time else {}
    mon = SafetyMonitor(CAR, CFG)
    close, far = _pole(HOKUYO, 0.5, width=0.3), _pole(HOKUYO, 3.0, width=0.3)
    t = 0.0
    for _ in range(3):
        assert not mon.check(far, HOKUYO, 1.0, t, **kw).stop
        t += period
    assert mon.check(close, HOKUYO, 1.0, t, **kw).stop
    held = _hold_time(mon, far, HOKUYO, t + period, dt=period, **kw)
    assert held == pytest.approx(max(CFG.release_time, period), abs=1e-6)  # 0.2 s: 9 scans at 40 Hz, 2 at 5 Hz
    assert mon.scan_period == pytest.approx(period)
    # a lost scan or two is not a gap; GAP_PERIODS scan periods without a scan are
    t += 1.0
    assert mon.check(close, HOKUYO, 1.0, t, **kw).stop
    assert mon.check(far, HOKUYO, 0.0, t + period, **kw).stop and mon.state == "releasing"  # the timer starts
    if hz == 5.0:
        assert not mon.check(far, HOKUYO, 0.0, t + 3 * period, **kw).stop  # one lost: 0.4 s clear, 2 scans
    else:
        assert mon.check(far, HOKUYO, 0.0, t + 3 * period, **kw).stop  # two lost: not a gap, the timer runs on
        assert _hold_time(mon, far, HOKUYO, t + 4 * period, dt=period, **kw) == pytest.approx(
            CFG.release_time - 3 * period, abs=1e-6)
        t += 2.0
        assert mon.check(close, HOKUYO, 1.0, t, **kw).stop
        assert mon.check(far, HOKUYO, 0.0, t + period, **kw).stop
        assert mon.check(far, HOKUYO, 0.0, t + 7 * period, **kw).stop  # a gap (6 periods): the timer restarts here
        assert _hold_time(mon, far, HOKUYO, t + 8 * period, dt=period, **kw) == pytest.approx(
            CFG.release_time - period, abs=1e-6)


def test_the_patience_at_5hz_is_ten_scans_or_two_seconds():
    period = 0.2
    assert max(SIDE_PATIENCE, PATIENCE_PERIODS * period) == 2.0
    mon = SafetyMonitor(CAR, CFG)
    t = 0.0
    for k in range(6):
        assert not mon.check(_right_wall(HOKUYO, 0.15 - 0.01 * k), HOKUYO, 0.2, t, scan_time=period).stop
        t += period
    wall = _right_wall(HOKUYO, 0.10)
    assert mon.check(_pole(HOKUYO, CAR.width / 2 + 0.02, bearing=-math.pi / 2, scan=wall), HOKUYO, 0.2, t,
                     scan_time=period).stop
    held = _hold_time(mon, wall, HOKUYO, t + period, dt=period, scan_time=period)
    assert SIDE_PATIENCE <= held <= SIDE_PATIENCE + 0.2 + 2 * period


@pytest.mark.parametrize("scan_time", [math.nan, -0.1, 0.0, "fast", None, math.inf])
def test_a_bad_scan_time_falls_back_to_the_stamps(scan_time):
    mon = SafetyMonitor(CAR, CFG)
    for k in range(5):
        mon.check(_free(HOKUYO), HOKUYO, 1.0, 0.2 * k, scan_time=scan_time)
    assert mon.scan_period == pytest.approx(0.2)


# ------------------------------------------------------------------ the front release of a car at rest
def _wall_ahead(clearance):
    return ray_to_line(HOKUYO, 1.0, 0.0, CAR.front_overhang - CAR.lidar_x + clearance)


def _stopped_at(speed, clearance, t=0.0):
    mon = SafetyMonitor(CAR, CFG)
    assert mon.check(_wall_ahead(clearance), HOKUYO, speed, t).reason == "front"
    return mon


def test_a_car_stopped_at_speed_near_a_wall_releases_once_at_rest_for_a_slow_command():
    # stopped at 2.3 m/s, now 1 m from the wall: d(2.3) + 0.1 = 1.73 m is never free, d(0.5) + 0.1 = 0.42 m is
    wall = _wall_ahead(1.0)
    assert _hold_time(_stopped_at(2.3, 1.0), wall, HOKUYO, 0.025, limit=3.0) == math.inf  # without the command
    assert _hold_time(_stopped_at(2.3, 1.0), wall, HOKUYO, 0.025, limit=3.0, command_speed=2.3) == math.inf
    assert _hold_time(_stopped_at(2.3, 1.0), wall, HOKUYO, 0.025, command_speed=0.5) == pytest.approx(0.2, abs=0.03)
    # the fastest command released: d(v) + release_margin = 1.0 m -> v = 1.648 m/s
    assert _hold_time(_stopped_at(2.3, 1.0), wall, HOKUYO, 0.025, command_speed=1.6) == pytest.approx(0.2, abs=0.03)
    assert _hold_time(_stopped_at(2.3, 1.0), wall, HOKUYO, 0.025, limit=3.0, command_speed=1.7) == math.inf
    # still rolling (0.5 m/s > REST_SPEED): the rule of the stop's speed
    mon = _stopped_at(2.3, 1.0)
    for k in range(1, 40):
        assert mon.check(wall, HOKUYO, 0.5, 0.025 * k, command_speed=0.3).stop
    # a command that is not a number is no command
    for bad in (math.nan, "slow", math.inf, None):
        assert _hold_time(_stopped_at(2.3, 1.0), wall, HOKUYO, 0.025, limit=1.0, command_speed=bad) == math.inf


class _Commander:
    """A follower double for sim.env.run_episode: straight ahead at speed_for(driving: bool) [m/s]."""

    def __init__(self, moving_speed, stopped_speed):
        self.config = SimpleNamespace(safety=SafetyConfig())
        self.moving, self.stopped = moving_speed, stopped_speed
        self.last = 0.0

    def applied(self, drive_speed, drive_steering=None):
        self.last = drive_speed

    def step(self, ranges, angle_min, angle_inc, t, range_min=0.0, range_max=None, speed=None):
        v = self.moving if self.last > 0.0 else self.stopped
        return DriveCommand(0.0, v, "pd", t)


def _wall_run(moving_speed, stopped_speed, start_gap=3.0, seconds=20.0):
    """The car from rest, 3 m before a wall across the lane; returns (log, the body's smallest clearance)."""
    from mpc_wall.sim.campaign import _stop_scenario
    from mpc_wall.sim.collision import Footprint
    from mpc_wall.sim.env import SimConfig, run_episode
    from mpc_wall.sim.world import Scene, SegmentWorld

    scen = _stop_scenario(1.0, CAR.front_overhang + start_gap, 0.0, seconds)
    log = run_episode(scen, "pd", SimConfig(seed=0), follower=_Commander(moving_speed, stopped_speed),
                      max_time=seconds)
    box = Scene(SegmentWorld(scen.scene.movers[0].segments_at(0.0)))
    fp = Footprint(CAR)
    gaps = [fp.clearance(np.array([log.x[k], log.y[k], log.theta[k]]), box, 0.0) for k in range(log.t.size)]
    return log, float(np.min(gaps))


def test_a_controller_commanding_too_fast_for_the_clearance_is_never_released_into_the_wall():
    log, gap = _wall_run(2.5, 2.5)
    assert not log.collided and gap > 0.2
    first = int(np.argmax(log.safety_stop))
    assert log.safety_stop[first:].all()  # stopped once, held for good: d(2.5) + 0.1 never free
    # adversarial: slow while stopped (released), fast once driving: stop-go, never closer than ~d0
    log, gap = _wall_run(3.0, 0.4)
    assert not log.collided and gap > 0.15
    assert np.count_nonzero(np.diff(log.safety_stop.astype(int)) == 1) >= 2  # it was released and stopped again


def test_a_controller_commanding_a_safe_speed_is_released_and_stops_short_of_the_wall():
    log, gap = _wall_run(2.5, 0.3)
    assert not log.collided
    releases = np.count_nonzero(np.diff(log.safety_stop.astype(int)) == -1)
    assert releases >= 1
    d0 = SafetyConfig().stopping.d0
    assert d0 - 0.05 < gap < SafetyConfig().stopping.distance(0.3) + SafetyConfig().release_margin
