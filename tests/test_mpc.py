"""MPC tests against oracles (LQR, ipopt NMPC, geometry), fault injection and config validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from benchmarks.scenarios import SCENARIOS, closed_loop, inside_corner
from mpc_wall.config import FollowerConfig
from mpc_wall.follower import WallFollower
from mpc_wall.mpc import (
    IDL,
    IRATE,
    ITH,
    IV,
    IX,
    IY,
    FrontConstraint,
    MPCLaw,
    MPCProblem,
    WallGeometry,
    stopping_distance_vec,
)
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.nmpc_reference import NMPCReference
from mpc_wall.safety.stopping import StoppingDistance
from tests.backends import FailingBackend

#: every MPC built in a test gets a generous wall-clock cap (max_iter still bounds each solve): a cold solve on a
#: loaded CI machine must not hit the car's 10 ms limit. Only tests about the time limit itself may lower it.
GENEROUS = MPCConfig(time_limit=1.0)


def right_wall(distance: float) -> WallGeometry:
    """Right wall y = -distance (rear-axle frame) as D(p) = y + distance."""
    return WallGeometry(-1, 0.0, 1.0, -distance)


# (a) unconstrained linear case: Riccati terminal cost -> the LQR gain
def test_riccati_terminal_reproduces_lqr_gain():
    dt, v, n = 0.05, 1.0, 10
    mcfg = MPCConfig(time_steps=(dt,) * n, speed_modulation=False, terminal="riccati", delay=0.0,
                     eps_abs=1e-10, eps_rel=1e-10, max_iter=20000, time_limit=1.0)
    cfg = FollowerConfig(controller="mpc_v1", velocity=v, mpc=mcfg)
    veh = cfg.vehicle
    L, lx, s = veh.wheelbase, veh.lidar_x, cfg.side
    # oracle: exact ZOH discretisation of (e, psi, delta) with input steering rate
    Ac = np.array([[0.0, -s * v, -s * lx * v / L], [0.0, 0.0, v / L], [0.0, 0.0, 0.0]])
    Bc = np.array([[0.0], [0.0], [1.0]])
    M = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 4))]]) * dt)
    Ad, Bd = M[:3, :3], M[:3, 3:]
    Q = dt * np.diag([mcfg.w_lateral, mcfg.w_heading, mcfg.w_steering])
    R = dt * np.array([[mcfg.w_steering_rate]])
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    d = cfg.desired_distance
    eps = 1e-4
    gains = []
    for i in range(3):
        law = MPCLaw(cfg)
        z = np.zeros(3)
        z[i] = eps
        e0, psi0, delta0 = z
        # e = -s (y + lx sin theta) for the wall y = -d on the right: choose y0 for the requested e0
        y0 = e0 - lx * math.sin(psi0)
        prob = MPCProblem(np.array([0.0, y0, psi0, delta0, v]), right_wall(d), None, v)
        for _ in range(3):  # re-linearise at the solution (the problem is only nearly linear)
            plan = law.solve(prob)
            assert plan is not None
        gains.append(-plan.inputs[0, IRATE] / eps)
    np.testing.assert_allclose(np.array(gains), K.ravel(), rtol=2e-3, atol=1e-3)


# (b) the QP (iterated RTI) matches the ipopt NMPC on the same instance
@pytest.mark.parametrize("with_corner", [False, True])
def test_qp_matches_ipopt_nmpc(with_corner):
    cfg = FollowerConfig(controller="mpc_v1", velocity=2.0, mpc=MPCConfig(eps_abs=1e-6, eps_rel=1e-6, max_iter=20000,
                                                                       time_limit=1.0))
    if with_corner:
        wall = WallGeometry(-1, 0.0, 1.0, -1.0, turn_normal_x=1.0, turn_normal_y=0.0, turn_offset=3.5)
        front = FrontConstraint(1.0, 0.0, 3.5)
    else:
        wall, front = right_wall(1.0), None
    prob = MPCProblem(np.array([0.0, 0.15, 0.05, 0.0, 2.0]), wall, front, 2.0)
    law = MPCLaw(cfg)
    for _ in range(10):
        plan = law.solve(prob)
        assert plan is not None, law.last_result
    res, ref = NMPCReference(cfg).solve(prob, np.zeros((law.n, 2)))
    assert res.ok and ref is not None
    assert abs(plan.states[1, IDL] - ref.states[1, IDL]) < 2e-3
    assert np.max(np.abs(plan.states[:, IDL] - ref.states[:, IDL])) < 1e-2
    assert np.max(np.hypot(*(plan.states[:, :2] - ref.states[:, :2]).T)) < 2e-2


# (c) hard limits over closed loops
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_limits_never_exceeded(name):
    cfg = FollowerConfig(controller="mpc_v1", velocity=2.0, mpc=GENEROUS)
    veh = cfg.vehicle
    run = closed_loop(cfg, SCENARIOS[name](), n_beams=271)
    delta = np.array([c.steering_angle for c in run.commands])
    speed = np.array([c.speed for c in run.commands])
    assert np.all(np.abs(delta) <= veh.max_steering_angle + 1e-12)
    assert np.all((speed >= 0.0) & (speed <= cfg.velocity + 1e-12))
    dt = np.diff(run.t)
    mpc = np.array([c.source == "mpc" for c in run.commands])
    both = mpc[1:] & mpc[:-1]
    rate = np.abs(np.diff(delta)) / dt
    # commanded steering may move max_rate x (first step + elapsed) per scan; the plan itself at most max_rate
    assert np.all(rate[both] <= veh.max_steering_rate * (1.0 + cfg.mpc.steps[0] / dt[0]) + 1e-9)
    for c in run.commands:
        assert c.predicted_path is None or c.predicted_path.shape == (cfg.mpc.n_steps + 1, 2)
    assert min(run.clearance) > 0.0


def test_plan_respects_rate_limit():
    cfg = FollowerConfig(controller="mpc_v1", velocity=2.0, mpc=GENEROUS)
    law = MPCLaw(cfg)
    plan = law.solve(MPCProblem(np.array([0.0, 0.6, 0.3, 0.0, 2.0]), right_wall(1.0), None, 2.0))
    assert plan is not None, law.last_result
    # the plan holds the limits to the OSQP tolerance (commands are clipped exactly, see the closed-loop test)
    rate = np.diff(plan.states[:, IDL]) / cfg.mpc.steps
    assert np.all(np.abs(rate) <= cfg.vehicle.max_steering_rate * 1.01)
    assert np.all(np.abs(plan.states[:, IDL]) <= cfg.vehicle.max_steering_angle + 1e-2)


# (d) corner instance: the predicted path keeps the clearance to the wall ahead
def test_predicted_path_keeps_corner_clearance():
    cfg = FollowerConfig(controller="mpc_v1", velocity=2.0, mpc=GENEROUS)
    veh = cfg.vehicle
    wall = WallGeometry(-1, 0.0, 1.0, -1.0, turn_normal_x=1.0, turn_normal_y=0.0, turn_offset=4.0)
    prob = MPCProblem(np.array([0.0, 0.0, 0.0, 0.0, 2.0]), wall, FrontConstraint(1.0, 0.0, 4.0), 2.0)
    law = MPCLaw(cfg)
    for _ in range(3):
        plan = law.solve(prob)
        assert plan is not None, law.last_result
    assert plan.slack < 1e-3
    margin = 0.5 * veh.width + cfg.safety.side_distance
    x, y, th, v = plan.states[:, IX], plan.states[:, IY], plan.states[:, ITH], plan.states[:, IV]
    ds, _ = stopping_distance_vec(cfg.safety.stopping, v)
    stop_x = x + (veh.front_overhang + ds) * np.cos(th)
    assert np.all(stop_x[1:] <= 4.0 - margin + 1e-2)
    assert np.all(y[1:] + 1.0 >= margin - 1e-2)
    assert th[-1] > 0.5  # it turns left, away from the followed wall, before the corner


def test_stopping_distance_vectorised_matches_scalar():
    for model in (StoppingDistance(model="seed"), StoppingDistance(model="physics")):
        v = np.linspace(0.0, 4.0, 41)
        d, s = stopping_distance_vec(model, v)
        np.testing.assert_allclose(d, [model.distance(x) for x in v])
        np.testing.assert_allclose(s, [model.slope(x) for x in v])


# (e) fault injection walks the chain in order
@pytest.mark.parametrize("raise_error", [False, True])
def test_injected_failure_walks_fallback_chain(raise_error):
    # a generous time limit: only the injected failures may fail (the wall clock of a loaded CI must not)
    cfg = FollowerConfig(controller="mpc_v1", mpc=MPCConfig(max_shifted_steps=2, max_pd_steps=3, time_limit=1.0))
    backend = FailingBackend(raise_error)
    follower = WallFollower(cfg)
    follower._mpc = MPCLaw(cfg, backend=backend)

    def hook(f, t):
        backend.fail = t >= 0.25

    run = closed_loop(cfg, SCENARIOS["straight"](), n_beams=271, follower=follower, step_hook=hook)
    sources = [c.source for c in run.commands]
    first_fail = next(i for i, c in enumerate(run.commands) if run.t[i] >= 0.25)
    assert set(sources[:first_fail]) <= {"mpc", "mpc_shifted"}
    assert sources[first_fail:first_fail + 8] == ["mpc_shifted"] * 2 + ["pd_fallback"] * 3 + ["stop"] * 3
    assert all(c.speed == 0.0 for c in run.commands[first_fail + 5:])


def test_fail_next_seam_and_recovery():
    cfg = FollowerConfig(controller="mpc_v1", mpc=MPCConfig(max_shifted_steps=1, max_pd_steps=1, time_limit=1.0))
    follower = WallFollower(cfg)

    def hook(f, t):
        if abs(t - 0.25) < 1e-9:
            f._mpc.fail_next(3)

    run = closed_loop(cfg, SCENARIOS["straight"](), n_beams=271, follower=follower, step_hook=hook)
    seen = [c.source for c in run.commands]
    i = next(k for k, t in enumerate(run.t) if t >= 0.25 - 1e-9)
    assert seen[i:i + 3] == ["mpc_shifted", "pd_fallback", "stop"]
    assert "mpc" in seen[i + 3:i + 10]  # recovers once the solver works again (cold start)


# (f) speed drops before a sharp corner and recovers after it
def test_speed_drops_before_corner_and_recovers():
    cfg = FollowerConfig(controller="mpc_v1", velocity=3.5, mpc=GENEROUS)
    run = closed_loop(cfg, inside_corner(), n_beams=271)
    speed = np.array(run.speed)
    pose = np.array(run.pose)
    k_min = int(np.argmin(speed))
    assert speed[k_min] < 0.9 * cfg.velocity
    assert pose[k_min, 0] < 8.0 and pose[k_min, 1] < 2.5  # at the corner, before the new leg
    assert speed[-1] > 0.95 * cfg.velocity
    assert min(run.clearance) > 0.0
    assert {c.source for c in run.commands} <= {"mpc", "mpc_shifted"}


def test_outside_corner_is_followed_around():
    cfg = FollowerConfig(controller="mpc_v1", velocity=1.0, mpc=GENEROUS)
    run = closed_loop(cfg, SCENARIOS["outside_corner"](), n_beams=1081)
    x, y, th = run.pose[-1]
    assert abs(th + math.pi / 2) < 0.15  # heading down the new wall
    assert abs(x - 7.0) < 0.15  # at the desired distance from it (wall x = 6)
    assert np.mean(np.abs(run.error)) < 0.05


# (g) bad MPCConfig values
@pytest.mark.parametrize("field,value", [
    ("horizon_steps", 1), ("horizon_steps", 2.5), ("horizon_time", 0.0), ("horizon_time", math.nan),
    ("dt_ratio", 0.5), ("time_steps", (0.1,)), ("time_steps", (0.1, -0.1)), ("w_lateral", -1.0),
    ("w_steering_rate", 0.0), ("terminal", "lqr"), ("slack_l1", math.inf), ("speed_modulation", 1),
    ("max_decel", -1.0), ("delay", 1.0), ("max_iter", 0), ("time_limit", 0.0), ("max_shifted_steps", -1),
    ("integrator_substeps", 0), ("eps_abs", 0.0),
])
def test_bad_mpc_config_names_field(field, value):
    with pytest.raises(ValueError, match=f"MPCConfig.{field}"):
        MPCConfig(**{field: value})


def test_follower_config_mpc_default_and_type():
    assert isinstance(FollowerConfig().mpc, MPCConfig)
    with pytest.raises(ValueError, match="FollowerConfig.mpc"):
        FollowerConfig(mpc={"horizon_steps": 10})


def test_default_horizon_covers_corner_at_top_speed():
    m = MPCConfig()
    stop = StoppingDistance()
    arc = 0.5 * math.pi * FollowerConfig().vehicle.min_turning_radius
    assert float(np.sum(m.steps)) * 4.0 >= stop.distance(4.0) + arc
    assert float(np.sum(m.steps)) * 1.0 >= stop.distance(1.0) + arc - 1e-9
    assert m.steps[0] < m.steps[-1]


def test_law_returns_commands_for_no_wall():
    cfg = FollowerConfig(controller="mpc_v1", mpc=GENEROUS)
    f = WallFollower(cfg)
    cmd = f.step(np.full(271, np.inf), -2.35, 4.7 / 270)
    assert cmd.source in ("no_returns", "no_wall")
    cmd = f.step(np.full(271, 20.0), -2.35, 4.7 / 270)
    assert cmd.source == "no_wall" and math.isfinite(cmd.steering_angle)


# (h) behaviours fixed after the first closed-loop comparison (sim/ scenarios and analytic worlds)
def _sim_run(name: str, max_time: float | None = None, **follower_overrides):
    """The MPC closed loop on a simulator scenario, with the generous solver cap."""
    from mpc_wall.sim.env import SimConfig, follower_config, run_episode
    from mpc_wall.sim.scenarios import make_scenario

    sc = make_scenario(name)
    cfg = SimConfig(seed=sc.seed)
    follower = WallFollower(follower_config(sc, "mpc_v1", cfg.vehicle, mpc=GENEROUS, **follower_overrides))
    return run_episode(sc, "mpc_v1", cfg, follower=follower, max_time=max_time)


@pytest.mark.parametrize("velocity", [0.5, 2.0])
def test_tight_inside_corner_turns_without_stopping(velocity):
    # d = 0.25 m: the body edge is 0.10 m from the wall. Slowing to 0 is never the answer when a turn is
    # feasible (a stopped kinematic car cannot turn), and steering towards the wall must keep the safety
    # monitor's front zone free of it.
    log = _sim_run(f"grid_d0.25_v{velocity:.1f}")
    assert log.end_reason == "finished"
    assert not log.safety_stop.any()
    assert not log.collided
    assert {"stop", "pd_fallback"}.isdisjoint(set(log.source))


def _doorway_world():
    # right wall y = -1 with a 0.9 m doorway at x = 3.0 .. 3.9 and a room behind it
    wall = np.array([[-5.0, -1.0, 3.0, -1.0], [3.9, -1.0, 30.0, -1.0]])
    room = np.array([[2.0, -1.0, 2.0, -4.0], [2.0, -4.0, 5.0, -4.0], [5.0, -4.0, 5.0, -1.0]])
    return wall, room


def test_doorway_gap_is_not_a_wall_end_but_a_real_end_is():
    from benchmarks.scenarios import scan_segments
    from mpc_wall.models.lidar import parse_scan
    from mpc_wall.mpc import find_wall_end
    from mpc_wall.perception import PerceptionConfig, fit_side_wall

    wall, room = _doorway_world()
    pc = PerceptionConfig()
    for x_lidar in (1.5, 2.5, 3.2):
        r, a0, inc = scan_segments((x_lidar, 0.0, 0.0), np.vstack([wall, room]))
        scan = parse_scan(r, a0, inc)
        est = fit_side_wall(scan, -1, 1.0, pc)
        assert est.valid
        assert find_wall_end(scan, est, 0.15, 0.3) is None  # the same line continues beyond the gap
    # the wall really ends at x = 3 (nothing collinear beyond it): an end
    r, a0, inc = scan_segments((1.5, 0.0, 0.0), np.vstack([wall[:1], room]))
    scan = parse_scan(r, a0, inc)
    end = find_wall_end(scan, fit_side_wall(scan, -1, 1.0, pc), 0.15, 0.3)
    assert end is not None and abs(end[0] - (3.0 - 1.5)) < 0.1 and abs(end[1] + 1.0) < 0.1


def test_doorway_is_passed_closed_loop():
    from benchmarks.scenarios import Scenario

    wall, room = _doorway_world()
    sc = Scenario("doorway", np.vstack([wall, room]), wall, (0.0, 0.0, 0.0), 6.0)
    cfg = FollowerConfig(controller="mpc_v1", velocity=1.5, mpc=GENEROUS)
    run = closed_loop(cfg, sc, n_beams=1081)
    pose = np.array(run.pose)
    assert pose[-1, 0] > 7.0  # drove past the doorway
    assert np.max(np.abs(pose[:, 1])) < 0.1  # did not turn into it
    assert np.mean(np.abs(run.error)) < 0.03
    assert {c.source for c in run.commands} <= {"mpc", "mpc_shifted"}


def test_outside_corner_followed_around_in_sim():
    log = _sim_run("outside_corner")
    assert log.end_reason == "finished"
    assert not log.safety_stop.any() and not log.collided
    err = np.abs(log.true_distance - 1.0)
    assert np.nanmean(err) < 0.15
    assert np.mean(np.array(log.source) == "no_wall") < 0.05


def test_no_solver_failure_over_loop_closed_loop():
    log = _sim_run("loop_right")
    assert log.end_reason == "finished"
    assert set(log.source) <= {"mpc"}


def test_wall_end_is_a_rounded_90_degree_corner_not_a_u_turn():
    # right wall y = -1 ending at (2, -1): beyond the end a quarter circle of the end's distance on the car's
    # side, then the wall turned by 90 deg (the line x = 2 going down), with its heading reference
    g = WallGeometry(-1, 0.0, 1.0, -1.0, end_x=2.0, end_y=-1.0)
    px = np.array([0.0, 2.0, 3.0, 3.0, 3.5])
    py = np.array([0.0, 0.0, -1.0, -3.0, -5.0])
    d, gx, gy = g.distance(px, py)
    np.testing.assert_allclose(d, [1.0, 1.0, 1.0, 1.0, 1.5])
    np.testing.assert_allclose(gx, [0.0, 0.0, 1.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(gy, [1.0, 1.0, 0.0, 0.0, 0.0], atol=1e-12)
    ref = g.heading_reference(px, py, np.zeros(5))
    np.testing.assert_allclose(ref[[0, 1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(ref[2:], -0.5 * math.pi, atol=1e-12)  # heading down the turned wall, not back
    # continuous across the circle / line seam
    d2, _, _ = g.distance(np.array([3.0, 3.0]), np.array([-1.0 + 1e-9, -1.0 - 1e-9]))
    assert abs(d2[0] - d2[1]) < 1e-6


def test_outside_corner_plan_turns_90_degrees_not_back():
    # at an outside corner the plan follows the new wall down instead of circling the end (a U-turn)
    cfg = FollowerConfig(controller="mpc_v1", velocity=1.5, mpc=GENEROUS)
    wall = WallGeometry(-1, 0.0, 1.0, -1.0, end_x=0.3, end_y=-1.0)
    prob = MPCProblem(np.array([-1.0, 0.0, 0.0, 0.0, 1.5]), wall, None, 1.5)
    law = MPCLaw(cfg)
    for _ in range(5):  # iterate the real-time iteration to convergence
        plan = law.solve(prob)
        assert plan is not None, law.last_result
    th = plan.states[:, ITH]
    assert abs(th[-1] + 0.5 * math.pi) < 0.15  # heading down the turned wall ...
    assert np.min(th) > -0.5 * math.pi - 0.15  # ... without turning on past it (the circle's U-turn)
    assert abs(plan.states[-1, IX] + cfg.vehicle.lidar_x * math.cos(th[-1]) - 1.3) < 0.1  # d_des from it
    assert plan.slack < 1e-3


# (i) a person in the lane is waited for; a car stuck in a corner turns out of it
def test_front_face_tells_a_person_from_a_wall():
    from benchmarks.scenarios import scan_segments
    from mpc_wall.models.lidar import parse_scan
    from mpc_wall.mpc import front_face
    from mpc_wall.perception import PerceptionConfig, detect_front_wall

    right = np.array([[-5.0, -1.0, 30.0, -1.0]])
    left = np.array([[-5.0, 2.0, 30.0, 2.0]])
    person = np.array([[2.0, -0.2, 2.0, 0.2], [2.0, 0.2, 2.4, 0.2], [2.4, 0.2, 2.4, -0.2], [2.4, -0.2, 2.0, -0.2]])
    wall_ahead = np.array([[3.0, -1.0, 3.0, 2.0]])
    pc = PerceptionConfig()
    widths = {}
    for name, segs in (("person", person), ("wall", wall_ahead)):
        r, a0, inc = scan_segments((0.0, 0.0, 0.0), np.vstack([right, left, segs, [[6.0, -1.0, 6.0, 2.0]]]))
        scan = parse_scan(r, a0, inc)
        front = detect_front_wall(scan, pc)
        assert front.valid
        widths[name] = front_face(scan, front, 0.1)
    assert widths["person"][0] < 0.5 and abs(widths["person"][1] - 2.0) < 0.05
    assert widths["wall"][0] > 2.0


def test_person_in_lane_is_waited_for_not_swerved_around():
    # obstacle scenario: a person stands 2 s in the lane. The car stops behind it in its lane and goes on when
    # the lane is free; it does not swerve around the person's side (the old inside-corner answer).
    log = _sim_run("obstacle")
    assert log.end_reason == "finished" and not log.collided
    ahead = log.x < 12.5
    assert np.max(np.abs(log.y[ahead] - 1.0)) < 0.05  # stayed in its lane
    assert np.min(log.speed[(log.x > 9.0) & ahead]) < 0.2  # and waited
    assert {"stop", "pd_fallback", "front_turn"}.isdisjoint(set(log.source))


def test_stata_corner_deadlock_is_left():
    # stata: ~7.5 s in, a safety stop holds the car 0.48 m from a wall (the alcove's far side) that the
    # wall-ahead detector does not report; the plan kept asking for 0.12 m/s straight on, and a stopped kinematic
    # car cannot turn: it never moved again. Stuck (stalled with something close ahead), the law turns out of the
    # corner at full lock away from the followed wall (the commanded arc the safety stop releases along).
    # (Without wall tracking: with it, the side fit does not switch to the alcove's back wall and the car
    # never drives into it; see the next test.)
    from mpc_wall.perception import PerceptionConfig

    log = _sim_run("stata", 14.0, perception=PerceptionConfig(track_wall=False))
    assert not log.collided
    assert "front_turn" in set(log.source)  # it did get stuck and turned out
    assert log.x[-1] < 6.0  # past the alcove at x = 7.7 .. 9.2, going on westwards
    assert np.sum(log.speed < 0.01) * log.dt < 1.5  # stood still for less than 1.5 s


def test_stata_alcove_is_driven_past_with_wall_tracking():
    # The same stretch with the default perception: the previous scan's wall is the prior of the side fit,
    # so beside the alcove (x = 7.7 .. 9.2) the car keeps following the corridor wall: no safety stop, no
    # swerve into the alcove: the car stays in its lane (y of the lane before it, within 0.1 m).
    log = _sim_run("stata", 14.0)
    assert not log.collided and not log.safety_stop.any()
    before = (log.x > 10.5) & (log.x < 12.0)
    beside = (log.x > 6.5) & (log.x < 10.5)
    assert before.any() and beside.any()
    assert np.max(np.abs(log.y[beside] - np.mean(log.y[before]))) < 0.1
    assert set(log.source) == {"mpc"}


def test_wall_lost_without_end_is_followed_around_its_last_seen_point():
    # A wall end the occlusion-edge test misses (a noisy map): when the wall is lost, its farthest seen point
    # is the end, followed around for lost_wall_time (stata's west corner: the seek law made a 3 m detour).
    from benchmarks.scenarios import scan_segments
    from mpc_wall.models.lidar import parse_scan
    from mpc_wall.mpc import wall_tip
    from mpc_wall.perception import PerceptionConfig, fit_side_wall

    wall = np.array([[-5.0, -1.0, 2.0, -1.0]])  # right wall ending at x = 2, nothing beyond
    r, a0, inc = scan_segments((0.0, 0.0, 0.0), wall)
    scan = parse_scan(r, a0, inc)
    est = fit_side_wall(scan, -1, 1.0, PerceptionConfig())
    assert est.valid
    tip = wall_tip(scan, est, 0.15)
    assert tip is not None and abs(tip[0] - 2.0) < 0.05 and abs(tip[1] + 1.0) < 0.05
    # closed loop in the law: wall seen, then lost -> a remembered wall with an end at the tip
    cfg = FollowerConfig(controller="mpc_v1", velocity=1.0, mpc=GENEROUS)
    follower = WallFollower(cfg)
    lx = cfg.vehicle.lidar_x
    r, a0, inc = scan_segments((lx, 0.0, 0.0), wall + np.array([lx, 0.0, lx, 0.0]))
    follower.step(r, a0, inc, 0.0, speed=1.0)
    far, _, _ = scan_segments((lx, 0.0, 0.0), np.array([[25.0, -30.0, 25.0, 30.0]]))  # only a far wall ahead
    cmd = follower.step(far, a0, inc, 0.025, speed=1.0)
    law = follower._mpc
    assert cmd.source == "mpc" and law.mem.wall is not None and law.mem.wall.has_end
    assert abs(law.mem.wall.end_x - (2.0 + lx - 0.025)) < 0.1


def test_public_backend_seam_injects_failures():
    backend = FailingBackend()
    follower = WallFollower(FollowerConfig(controller="mpc_v1", mpc=GENEROUS), mpc_backend=backend)
    angles = np.linspace(-2.35, 2.35, 271)
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(angles) < -1e-3, 1.0 / np.abs(np.sin(angles)), np.inf)
    assert follower.step(r, -2.35, 4.7 / 270, 0.0).source == "mpc"
    backend.fail = True
    assert follower.step(r, -2.35, 4.7 / 270, 0.025).source == "mpc_shifted"
    with pytest.raises(ValueError, match="mpc_backend"):
        WallFollower(FollowerConfig(controller="pd"), mpc_backend=backend)


def test_buffered_call_equals_the_casadi_function_call():
    import casadi as ca

    from mpc_wall.mpc import BufferedCall, build_linearisation

    lin = build_linearisation(0.325, 1, np.linspace(0.04, 0.16, 20))
    fast = BufferedCall(lin.rollout_and_jacobians)
    rng = np.random.default_rng(3)
    for _ in range(3):
        arg = np.concatenate(([0.0, 0.0, 0.1, 0.05, 1.5], rng.uniform(-1.0, 1.0, 40)))
        out = fast(arg)
        ref = np.asarray(lin.rollout_and_jacobians(arg)).ravel()
        assert np.array_equal(out, ref)
        fast(arg + 0.1)  # a later call must not change an earlier result (plans keep views of it)
        assert np.array_equal(out, ref)
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    with pytest.raises(ValueError, match="one input and one output"):
        BufferedCall(ca.Function("f", [x, y], [x * y]))
