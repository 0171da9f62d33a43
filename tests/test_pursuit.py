"""Pure pursuit on the reference path (mpc_wall.pursuit) and the follower's controller "pp"."""

import math

import numpy as np
import pytest

from mpc_wall import SOURCES, FollowerConfig, WallFollower
from mpc_wall.config import PursuitConfig
from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import parse_scan
from mpc_wall.pursuit import lookahead_distance, pursue
from mpc_wall.reference import ReferencePath, invalid_path, reference_path
from tests.scans import beam_angles, corner_scan, wall_scan

VEH = VehicleParams()
L = VEH.wheelbase


def pp_config(side=-1, velocity=1.5, desired=1.0, **kw):
    return FollowerConfig(side=side, velocity=velocity, desired_distance=desired, controller="pp", **kw)


def line_path(y, x0=-0.3, x1=6.0, v=4.0, ds=0.1):
    """A straight path y = const in the laser frame with a flat speed profile v [m/s]."""
    x = np.arange(x0, x1 + 1e-9, ds)
    xy = np.column_stack((x, np.full(x.shape, y)))
    return ReferencePath(xy, x - x0, np.zeros(x.shape), np.full(x.shape, v), True, "ok")


# -- the law ---------------------------------------------------------------------------------------------------
def test_lookahead_is_clipped_linear_in_speed():
    cfg = pp_config(pursuit=PursuitConfig(lookahead_gain=0.5, lookahead_min=0.6, lookahead_max=2.0))
    assert lookahead_distance(0.0, cfg) == 0.6
    assert lookahead_distance(1.0, cfg) == pytest.approx(1.1)
    assert lookahead_distance(10.0, cfg) == 2.0
    assert lookahead_distance(math.nan, cfg) == 0.6 and lookahead_distance(-3.0, cfg) == 0.6


def test_on_the_path_steering_is_zero():
    pc = pursue(line_path(0.0), 1.5, pp_config())
    assert pc.steering_angle == pytest.approx(0.0, abs=1e-12)
    assert pc.speed == 1.5
    # the goal is on the path at the lookahead distance from the rear axle
    assert math.hypot(pc.goal_x + VEH.lidar_x, pc.goal_y) == pytest.approx(pc.lookahead, abs=1e-9)


@pytest.mark.parametrize("offset", [-0.3, -0.1, 0.1, 0.3])
def test_off_the_path_steers_towards_it_by_the_pursuit_formula(offset):
    cfg = pp_config()
    pc = pursue(line_path(offset), 1.0, cfg)
    assert np.sign(pc.steering_angle) == np.sign(offset)
    ld = lookahead_distance(1.0, cfg)
    # goal at distance L_d from the rear axle on the line y = offset: alpha = asin(offset / L_d)
    alpha = math.asin(offset / ld)
    assert pc.steering_angle == pytest.approx(math.atan(2.0 * L * math.sin(alpha) / ld), abs=1e-9)


def test_steering_is_clipped_and_limits_the_speed():
    cfg = pp_config(velocity=3.0)
    pc = pursue(line_path(0.5), 0.0, cfg)  # 0.5 m to the left, lookahead 0.6 m: alpha = 56 deg
    assert math.atan(2.0 * L * 0.5 / 0.6 / 0.6) > VEH.max_steering_angle
    assert pc.steering_angle == VEH.max_steering_angle
    assert pc.speed == pytest.approx(math.sqrt(cfg.reference.lateral_accel * L / math.tan(VEH.max_steering_angle)))


def test_speed_is_the_profile_where_the_car_is():
    path = line_path(0.0)
    v = np.linspace(1.2, 0.2, path.s.shape[0])
    path = ReferencePath(path.xy, path.s, path.kappa, v, True, "ok")
    pc = pursue(path, 1.5, pp_config(velocity=2.0))
    i0 = int(np.argmin(np.hypot(path.xy[:, 0] + VEH.lidar_x, path.xy[:, 1])))
    assert pc.speed == pytest.approx(v[i0])
    assert pc.nearest_s == pytest.approx(path.s[i0])
    assert pursue(line_path(0.0, v=4.0), 1.5, pp_config(velocity=2.0)).speed == 2.0


def test_path_ending_within_the_lookahead_pursues_its_end():
    pc = pursue(line_path(0.2, x0=-0.3, x1=0.4), 2.0, pp_config())
    assert (pc.goal_x, pc.goal_y) == pytest.approx((0.4, 0.2))


def test_the_free_arc_ahead_limits_the_speed():
    # a wall 1.2 m ahead across the lane: the straight arc has ~0.7 m free before the bumper
    angles, a0, inc = beam_angles(1081)
    scan = parse_scan(np.minimum(wall_scan(angles, 1.0, 0.0, -1), 1.2 / np.maximum(np.cos(angles), 1e-9)), a0, inc)
    cfg = pp_config(velocity=3.0)
    free = pursue(line_path(0.0), 3.0, cfg)
    limited = pursue(line_path(0.0), 3.0, cfg, scan)
    assert free.speed == 3.0
    gap = 1.2 + VEH.lidar_x - VEH.front_overhang
    # the margin: the monitor's release margin + arc_margin (a command the monitor's release at rest accepts)
    margin = cfg.safety.release_margin + cfg.corridor.arc_margin
    assert cfg.safety.stopping.distance(limited.speed) == pytest.approx(gap - margin, abs=0.02)
    assert limited.speed < 2.0
    # ... so a car held in front of this wall is released for what the pursuit commands
    from mpc_wall.safety.monitor import SafetyMonitor
    mon = SafetyMonitor(cfg.vehicle, cfg.safety)
    r = np.minimum(wall_scan(angles, 1.0, 0.0, -1), 1.2 / np.maximum(np.cos(angles), 1e-9))
    angs = a0 + inc * np.arange(r.size)
    assert mon.check(r, angs, 3.0, 0.0, steering=limited.steering_angle).stop  # too fast for 0.7 m: stopped
    t = 0.0
    for _ in range(20):
        t += 0.025
        v = mon.check(r, angs, 0.0, t, steering=limited.steering_angle, command_speed=limited.speed)
    assert not v.stop


def test_invalid_path_is_refused():
    with pytest.raises(ValueError, match="valid path"):
        pursue(invalid_path("no_wall"), 1.0, pp_config())


def test_pursuit_config_names_the_bad_field():
    with pytest.raises(ValueError, match="PursuitConfig.lookahead_min"):
        PursuitConfig(lookahead_min=0.0)
    with pytest.raises(ValueError, match="PursuitConfig.lookahead_max"):
        PursuitConfig(lookahead_min=1.0, lookahead_max=0.5)
    with pytest.raises(ValueError, match="PursuitConfig.lookahead_gain"):
        PursuitConfig(lookahead_gain=-1.0)


# -- the follower ------------------------------------------------------------------------------------------------
def step(follower, ranges, n, speed=None):
    angles, a0, inc = beam_angles(n)
    return follower.step(ranges, a0, inc, 0.0, speed=speed)


@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize("side", [-1, 1])
def test_follower_pp_tracks_the_path(n, side):
    f = WallFollower(pp_config(side=side))
    angles, _, _ = beam_angles(n)
    on = step(f, wall_scan(angles, 1.0, 0.0, side), n, speed=1.5)
    assert on.source == "pp" and on.steering_angle == pytest.approx(0.0, abs=1e-3) and on.speed == 1.5
    assert on.distance_error == pytest.approx(0.0, abs=0.01)
    assert on.predicted_path is not None and on.predicted_path.shape[1] == 2
    # the reference path is reported in the rear-axle frame: at lateral 0 beside the rear axle
    assert np.abs(on.predicted_path[:, 1]).max() < 0.01
    far = step(f, wall_scan(angles, 1.4, 0.0, side), n, speed=1.5)
    near = step(f, wall_scan(angles, 0.7, 0.0, side), n, speed=1.5)
    assert np.sign(far.steering_angle) == side and np.sign(near.steering_angle) == -side


def test_follower_pp_turns_away_at_an_inside_corner():
    f = WallFollower(pp_config(side=-1, velocity=1.0))
    angles, _, _ = beam_angles(1081)
    cmd = step(f, corner_scan(angles, 1.0, 2.2, -1), 1081, speed=1.0)
    assert cmd.source == "pp" and cmd.steering_angle > 0.05  # left, away from the followed (right) wall


def test_follower_pp_without_a_path_uses_the_seed_law(monkeypatch):
    f = WallFollower(pp_config(side=-1))
    angles, _, _ = beam_angles(1081)
    nothing = step(f, wall_scan(angles, 1.0, 0.0, 1), 1081)  # a wall on the left only
    assert nothing.source == "no_wall" and nothing.speed == pytest.approx(1.5 * 0.5)
    # a wall the PD can fit but no path (forced here): the seed's PD, reported as "pp_no_path"
    import mpc_wall.follower as follower_module

    monkeypatch.setattr(follower_module, "reference_path", lambda *a, **k: invalid_path("too_short"))
    cmd = step(f, wall_scan(angles, 1.2, 0.0, -1), 1081)
    assert cmd.source == "pp_no_path"
    assert cmd.steering_angle == pytest.approx(max(-0.34, -2.0 * 0.2), abs=1e-6)
    assert {"pp", "pp_no_path"} <= set(SOURCES)


def test_follower_pp_never_raises_and_stays_bounded():
    rng = np.random.default_rng(11)
    for side in (-1, 1):
        f = WallFollower(pp_config(side=side, velocity=2.0))
        for k in range(150):
            n = int(rng.integers(1, 1200))
            r = rng.uniform(0.0, 8.0, n)
            r[rng.random(n) < 0.3] = rng.choice([np.nan, np.inf, -np.inf, 0.0, -2.0])
            angles, a0, inc = beam_angles(max(n, 2))
            cmd = f.step(r, a0, inc if rng.random() < 0.5 else -inc, k * 0.025, speed=float(rng.uniform(-1, 4)))
            assert cmd.source in SOURCES
            assert math.isfinite(cmd.steering_angle) and abs(cmd.steering_angle) <= VEH.max_steering_angle
            assert 0.0 <= cmd.speed <= 2.0


def test_reference_uses_the_followers_safety_stopping_distance():
    # a dead end 2.5 m ahead: a longer stopping distance gives a slower profile
    angles, a0, inc = beam_angles(1081)
    scan = parse_scan(np.minimum(corner_scan(angles, 1.0, 3.0, -1), 1.9 / np.maximum(np.sin(angles), 1e-9)), a0, inc)
    from mpc_wall.safety import SafetyConfig, StoppingDistance

    slow = SafetyConfig(stopping=StoppingDistance(brake_decel=1.0))
    cfg_a, cfg_b = pp_config(velocity=3.0), pp_config(velocity=3.0, safety=slow)
    pa = reference_path(scan, -1, 1.0, VEH, cfg_a.reference, stopping=cfg_a.safety.stopping, velocity=3.0)
    pb = reference_path(scan, -1, 1.0, VEH, cfg_b.reference, stopping=cfg_b.safety.stopping, velocity=3.0)
    assert pa.valid and pb.valid and math.isfinite(pa.stop_s)
    assert np.all(pb.v_max <= pa.v_max + 1e-12) and pb.v_max[0] < pa.v_max[0]


# -- closed loop -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["straight", "inside_corner", "outside_corner", "loop_right", "loop_left"])
def test_closed_loop_pp_finishes_without_collision(name):
    from mpc_wall.sim.env import run_episode
    from mpc_wall.sim.scenarios import make_scenario

    scenario = make_scenario(name)
    log = run_episode(scenario, "pp")
    assert log.end_reason == "finished", log.end_reason
    assert not log.collided
    assert not log.safety_stop.any()
    assert set(log.source) <= set(SOURCES)
    # it tracks: most scans follow the path, and the distance error settles
    assert np.mean(np.asarray(log.source) == "pp") > 0.95
    settled = log.t > 5.0
    err = np.abs(log.true_distance[settled] - scenario.desired_distance)
    assert np.nanmedian(err) < 0.1
