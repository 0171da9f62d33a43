"""The corridor MPC (controller "mpc"): its geometry (footprint, swept zone, safe corridor, path projection), the QP
against an LQR oracle, the supervisor's fallback chain, and closed loops that must not loop or hit walls."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from benchmarks.scenarios import SCENARIOS, closed_loop
from mpc_wall.config import FollowerConfig
from mpc_wall.corridor_mpc import CorridorMPC, project_on_path, safe_corridor
from mpc_wall.follower import WallFollower
from mpc_wall.models import VehicleParams
from mpc_wall.mpc_config import CorridorConfig, MPCConfig
from mpc_wall.qp import IDL, ITH, IV
from mpc_wall.safety.footprint import Footprint
from mpc_wall.safety.monitor import front_clearance, swept_clearances
from tests.backends import FailingBackend

GENEROUS = MPCConfig(time_limit=1.0)


# -- geometry ------------------------------------------------------------------------------------------------
def test_footprint_distances_beside_ahead_inside():
    fp = Footprint.of(VehicleParams())
    qx = np.array([0.0, 1.0, 0.2, fp.x_max + 0.3])
    qy = np.array([0.5, 0.0, 0.0, fp.half_width + 0.4])
    d, bx, by = fp.nearest(qx, qy, np.array([0.0]), np.array([0.0]), np.array([0.0]))
    np.testing.assert_allclose(d[0], [0.5 - fp.half_width, 1.0 - fp.x_max, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose([bx[0, 0], by[0, 0]], [0.0, fp.half_width])
    # the same point seen from a pose turned by 90 deg: the point ahead is now beside
    d90, _, _ = fp.nearest(np.array([0.0]), np.array([1.0]), np.array([0.0]), np.array([0.0]),
                           np.array([math.pi / 2]))
    assert d90[0, 0] == pytest.approx(1.0 - fp.x_max)


@pytest.mark.parametrize("bad", [dict(x_min=0.2, x_max=0.1, half_width=0.1),
                                 dict(x_min=-0.1, x_max=0.4, half_width=0.0),
                                 dict(x_min=math.nan, x_max=0.4, half_width=0.1)])
def test_footprint_validates(bad):
    with pytest.raises(ValueError, match="Footprint"):
        Footprint(**bad)


def test_swept_clearances_equal_the_monitors_front_clearance():
    rng = np.random.default_rng(3)
    q = rng.uniform(-3.0, 5.0, (400, 2))
    k = 60
    x, y, th = rng.uniform(-1, 1, k), rng.uniform(-1, 1, k), rng.uniform(-3, 3, k)
    kap = rng.uniform(-3.0, 3.0, k)
    kap[:10] = rng.uniform(-5e-4, 5e-4, 10)  # the straight band
    got = swept_clearances(q[:, 0], q[:, 1], x, y, th, kap, 0.45, 0.2)
    for i in range(k):
        c, s = math.cos(th[i]), math.sin(th[i])
        dx, dy = q[:, 0] - x[i], q[:, 1] - y[i]
        want = front_clearance(c * dx + s * dy, -s * dx + c * dy, kap[i], 0.45, 0.2)
        assert (math.isinf(want) and math.isinf(got[i])) or got[i] == pytest.approx(want, abs=1e-9)


def test_safe_corridor_of_a_wall_and_a_corner():
    fp = Footprint.of(VehicleParams())
    # a wall y = -0.5 (dense points) and, for the second pose, a wall ahead x = 2
    wx = np.linspace(-2.0, 4.0, 601)
    qx = np.concatenate((wx, np.full(200, 2.0)))
    qy = np.concatenate((np.full(601, -0.5), np.linspace(-0.5, 1.5, 200)))
    side_only = qx < 1.9  # first pose: only the side wall
    cor = safe_corridor(qx[side_only], qy[side_only], np.array([0.0]), np.array([0.0]), np.array([0.0]), fp,
                        4, 1.0, 0.07)
    assert cor.used[0].sum() == 1  # one half-plane covers a straight wall (every other point lies beyond it)
    assert cor.ax[0, 0] == pytest.approx(0.0, abs=1e-12) and cor.ay[0, 0] == pytest.approx(1.0)
    assert cor.b[0, 0] == pytest.approx(-0.5 + 0.07)
    assert cor.cw[0, 0] == pytest.approx(-fp.half_width)  # the corner on the wall's side
    # near the corner: the side wall and the wall ahead, each a half-plane facing the body
    cor = safe_corridor(qx, qy, np.array([1.2]), np.array([0.0]), np.array([0.0]), fp, 4, 1.0, 0.07)
    normals = {(round(a, 3), round(b, 3)) for a, b, u in zip(cor.ax[0], cor.ay[0], cor.used[0], strict=True) if u}
    assert (0.0, 1.0) in normals and (-1.0, 0.0) in normals
    # the body at the pose lies on the free side of each half-plane's boundary through its point (b - clearance),
    # and every scan point lies on the other side of some half-plane or farther than reach from the body
    corners = fp.corners + np.array([1.2, 0.0])
    used = np.flatnonzero(cor.used[0])
    for j in used:
        assert np.all(cor.ax[0, j] * corners[:, 0] + cor.ay[0, j] * corners[:, 1] >= cor.b[0, j] - 0.07 - 1e-9)
    dist, _, _ = fp.nearest(qx, qy, np.array([1.2]), np.array([0.0]), np.array([0.0]))
    near = dist[0] <= 1.0
    cut = np.zeros(qx.shape[0], dtype=bool)
    for j in used:
        cut |= cor.ax[0, j] * qx + cor.ay[0, j] * qy <= cor.b[0, j] - 0.07 + 1e-9
    assert np.all(cut[near])


def test_path_projection_unwraps_the_heading_over_a_full_turn():
    # a circle of radius 1 run 1.5 times: the tangent angle goes on past 2 pi, never modulo 2 pi
    t = np.linspace(0.0, 3.0 * math.pi, 300)
    xy = np.column_stack((np.sin(t), 1.0 - np.cos(t)))
    d = np.diff(xy, axis=0)
    phi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    s = np.concatenate(([0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))))
    assert phi[-1] > 2.5 * math.pi
    sk, rx, ry, ph, _ = project_on_path(xy, phi, s, np.array([0.0, 1.0]), np.array([-0.1, 1.0]))
    assert sk[0] == pytest.approx(0.0, abs=0.01) and ry[0] == pytest.approx(0.0, abs=0.01)
    assert ph[0] == pytest.approx(0.0, abs=0.05)


def test_corridor_config_validates():
    for bad in (dict(halfplanes=0), dict(reach=0.0), dict(margin=-0.1), dict(guess="straight"),
                dict(halfplanes=True), dict(predict_time=-0.5), dict(predict_time=math.inf),
                dict(predict_time="1")):
        with pytest.raises(ValueError, match="CorridorConfig"):
            CorridorConfig(**bad)


# -- closed loops --------------------------------------------------------------------------------------------
def _cfg(**kw) -> FollowerConfig:
    return FollowerConfig(controller="mpc", mpc=GENEROUS, **kw)


@pytest.mark.parametrize("name", ["straight", "inside_corner", "outside_corner"])
def test_limits_clearance_and_tracking_closed_loop(name):
    cfg = _cfg(velocity=2.0)
    veh = cfg.vehicle
    run = closed_loop(cfg, SCENARIOS[name](), n_beams=271)
    delta = np.array([c.steering_angle for c in run.commands])
    speed = np.array([c.speed for c in run.commands])
    assert np.all(np.abs(delta) <= veh.max_steering_angle + 1e-12)
    assert np.all((speed >= 0.0) & (speed <= cfg.velocity + 1e-12))
    assert min(run.clearance) > 0.0
    sources = {c.source for c in run.commands}
    assert "mpc" in sources and "stop" not in sources


def test_follows_a_straight_wall_at_the_desired_distance():
    cfg = _cfg(velocity=2.0, desired_distance=0.8)
    run = closed_loop(cfg, SCENARIOS["straight"](), n_beams=271)
    err = np.array([c.distance_error for c in run.commands])
    late = err[len(err) // 2:]
    assert np.nanmax(np.abs(late)) < 0.05
    assert all(c.source == "mpc" for c in run.commands[len(err) // 2:])


def test_first_command_steers_back_symmetrically_from_either_side_of_the_path():
    """0.1 m too close to / too far from a straight wall: the MPC steers back towards the path, and by about the
    same amount from either side (the lateral problem is symmetric about the path)."""
    from tests.scans import beam_angles, wall_scan

    angles, a0, inc = beam_angles(721)
    out = []
    for d in (0.9, 1.1):  # wall 0.1 m too close / too far (desired 1.0)
        cfg = _cfg(velocity=2.0, desired_distance=1.0, side=-1)
        f = WallFollower(cfg)
        cmd = None
        for k in range(3):  # the same scan again: the steering state catches up, the answer converges
            cmd = f.step(wall_scan(angles, d, 0.0, -1), a0, inc, stamp=0.025 * k, speed=2.0)
        out.append(cmd.steering_angle)
        assert cmd.source == "mpc"
    # too close to the right wall: steer left (positive); too far: right
    assert out[0] > 0.0 > out[1]
    assert abs(out[0] + out[1]) < 0.3 * abs(out[0] - out[1])  # about symmetric


def test_failed_solves_walk_the_fallback_chain_and_recover():
    cfg = FollowerConfig(controller="mpc", mpc=MPCConfig(max_shifted_steps=2, max_pd_steps=3, time_limit=1.0))
    backend = FailingBackend()
    follower = WallFollower(cfg, mpc_backend=backend)
    assert isinstance(follower._mpc, CorridorMPC)

    def hook(f, t):
        backend.fail = 0.25 <= t < 0.25 + 8 * 0.025 - 1e-9

    run = closed_loop(cfg, SCENARIOS["straight"](), n_beams=271, follower=follower, step_hook=hook)
    sources = [c.source for c in run.commands]
    i = next(k for k, t in enumerate(run.t) if t >= 0.25 - 1e-9)
    assert sources[i:i + 8] == ["mpc_shifted"] * 2 + ["pd_fallback"] * 3 + ["stop"] * 3
    assert all(c.speed == 0.0 for c in run.commands[i + 5:i + 8])
    assert "mpc" in sources[i + 8:i + 12]  # recovers when the solver works again


def test_reconfigure_keeps_an_injected_backend():
    backend = FailingBackend()
    f = WallFollower(_cfg(velocity=1.5), mpc_backend=backend)
    f.reconfigure(_cfg(velocity=1.0))
    assert f._mpc.qp.backend is backend


def test_a_lost_path_keeps_the_plan_then_seeks_and_does_not_reset_the_solver_failures():
    """No path for a scan: the last plan, shifted; for longer: the seed's law. A solver that keeps failing reaches
    "stop" however often the path comes and goes (the two counts are apart)."""
    from tests.scans import beam_angles, wall_scan

    cfg = FollowerConfig(controller="mpc", mpc=MPCConfig(max_shifted_steps=2, max_pd_steps=2, time_limit=1.0))
    f = WallFollower(cfg)
    angles, a0, inc = beam_angles(271)
    wall = wall_scan(angles, 1.0, 0.0, -1)
    empty_right = np.where(angles < 0.0, np.inf, wall_scan(angles, 1.0, 0.0, 1))  # a wall on the left only
    t = iter(0.025 * k for k in range(100))
    assert f.step(wall, a0, inc, stamp=next(t), speed=1.0).source == "mpc"
    lost = [f.step(empty_right, a0, inc, stamp=next(t), speed=1.0).source for _ in range(4)]
    assert lost[:2] == ["mpc_shifted", "mpc_shifted"] and lost[2] == "no_wall"
    assert f.step(wall, a0, inc, stamp=next(t), speed=1.0).source == "mpc"  # the path back: a plan again
    f._mpc.fail_next(100)
    seen = [f.step(wall, a0, inc, stamp=next(t), speed=1.0).source for _ in range(5)]
    assert seen == ["mpc_shifted", "mpc_shifted", "pd_fallback", "pd_fallback", "stop"]
    f.step(empty_right, a0, inc, stamp=next(t), speed=1.0)  # the path lost for a scan ...
    cmd = f.step(wall, a0, inc, stamp=next(t), speed=1.0)
    assert cmd.source == "stop" and cmd.speed == 0.0  # ... does not restart the solver's fallback budget


def test_a_crashing_solver_is_a_failed_solve_not_an_exception():
    cfg = FollowerConfig(controller="mpc", mpc=MPCConfig(max_shifted_steps=1, max_pd_steps=1, time_limit=1.0))
    backend = FailingBackend(raise_error=True)
    follower = WallFollower(cfg, mpc_backend=backend)
    from tests.scans import beam_angles, wall_scan

    angles, a0, inc = beam_angles(271)
    scan = wall_scan(angles, 1.0, 0.0, -1)
    assert follower.step(scan, a0, inc, stamp=0.0, speed=1.0).source == "mpc"
    backend.fail = True
    seen = [follower.step(scan, a0, inc, stamp=0.025 * k, speed=1.0).source for k in range(1, 4)]
    assert seen == ["mpc_shifted", "pd_fallback", "stop"]


@pytest.mark.parametrize("heading", [-1.2, 1.2])
def test_a_start_across_the_wall_turns_onto_the_path_without_looping(heading):
    """Started at +-69 deg to the wall: the car turns onto the path and follows it; its heading stays within
    pi of the wall's direction (no 360 deg loop), and nothing is hit."""
    from dataclasses import replace

    from mpc_wall.sim.env import SimConfig, run_episode
    from mpc_wall.sim.scenarios import straight

    sc = straight()
    x0, y0, _ = sc.start
    scenario = replace(sc, start=(x0 + 2.0, y0, heading), max_time=12.0)
    log = run_episode(scenario, "mpc", SimConfig())
    assert not log.collided
    th = np.unwrap(log.theta)
    assert np.max(np.abs(th)) < math.pi  # it turns back towards the wall, never round (a loop is 2 pi)
    assert abs(th[-1]) < 0.05  # and ends along the wall (heading 0)
    err = log.true_distance[log.t > 6.0] - scenario.desired_distance
    assert np.max(np.abs(err)) < 0.05


def test_reconfigure_keeps_the_warm_start_and_speed_estimate():
    from tests.scans import beam_angles, wall_scan

    angles, a0, inc = beam_angles(271)
    f = WallFollower(_cfg(velocity=1.5))
    for k in range(10):
        f.step(wall_scan(angles, 1.0, 0.0, -1), a0, inc, stamp=0.025 * k)
    v = f.speed_estimate
    assert v > 0.0
    law = f._mpc
    f.reconfigure(_cfg(velocity=1.5))  # the same settings: the same law, its plan kept
    assert f._mpc is law and law.mem.plan is not None
    steering = law.mem.steering
    f.reconfigure(_cfg(velocity=1.0, corridor=CorridorConfig(halfplanes=3)))
    assert f._mpc is not law and isinstance(f._mpc, CorridorMPC)
    assert f._mpc.mem.plan is not None  # the warm start carried over (same horizon)
    assert f._mpc.mem.steering == steering  # and the wheels' command
    assert f.speed_estimate == v and f.config.velocity == 1.0
    # a setting the law reads (the pursuit guess's lookahead) rebuilds it; another horizon keeps the steering only
    from mpc_wall.config import PursuitConfig

    law = f._mpc
    f.reconfigure(_cfg(velocity=1.0, corridor=CorridorConfig(halfplanes=3), pursuit=PursuitConfig(lookahead_min=1.5)))
    assert f._mpc is not law and f._mpc.cfg.pursuit.lookahead_min == 1.5
    f.reconfigure(FollowerConfig(controller="mpc", mpc=MPCConfig(horizon_steps=10, time_limit=1.0)))
    assert f._mpc.mem.plan is None and f._mpc.mem.steering == steering
    with pytest.raises(ValueError, match="FollowerConfig"):
        f.reconfigure("fast")  # type: ignore[arg-type]
    f.reconfigure(FollowerConfig(controller="pd"))
    assert f._mpc is None and f.speed_estimate == v


def test_plan_states_are_within_limits_and_heading_is_continuous():
    from tests.scans import beam_angles, corner_scan

    angles, a0, inc = beam_angles(541)
    f = WallFollower(_cfg(velocity=2.0, desired_distance=0.8))
    cmd = None
    for k in range(5):
        cmd = f.step(corner_scan(angles, 0.8, 3.0, -1), a0, inc, stamp=0.025 * k, speed=2.0)
    plan = f._mpc.last_plan
    assert cmd.source == "mpc" and plan is not None
    veh = f.config.vehicle
    assert np.all(np.abs(plan.states[:, IDL]) <= veh.max_steering_angle + 1e-2)
    assert np.all(plan.states[:, IV] >= -1e-2)
    assert np.all(np.abs(np.diff(plan.states[:, ITH])) < 0.5)
    # an inside corner on the right at 3 m: the plan turns left, away from the wall ahead
    assert plan.states[-1, ITH] > 0.3


def test_the_speed_bound_is_the_inverse_stopping_distance_of_the_monitors_free_zone():
    """vbar_k for a guess driving straight at a wall ahead: min(velocity, the path's profile, v_stop(c_k - the
    margins)) with c_k the monitor's front-zone clearance at stage k, never below braking at the limit from v_0."""
    from mpc_wall.corridor_mpc import Reference
    from mpc_wall.reference import stop_speed

    cfg = _cfg(velocity=3.0)
    qp = CorridorMPC(cfg).qp
    n = qp.n
    S = np.zeros((n + 1, 5))
    S[:, 4] = 3.0
    S[:, 0] = 3.0 * qp.times  # straight at 3 m/s
    wall_x = 7.0  # beyond the guess's last stage (6 m): every stage sees it ahead
    qy = np.linspace(-1.0, 1.0, 201)
    ref = Reference(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([0.0, 10.0]), np.array([0.0]),
                    np.array([3.0, 3.0]), np.full(qy.shape, wall_x), qy)
    vbar = qp.speed_bound(S, ref, S[:, 0])
    bumper = cfg.vehicle.front_overhang
    c = wall_x - S[1:, 0] - bumper
    want = np.minimum(3.0, stop_speed(cfg.safety.stopping, c - qp.arc_margin))
    floor = 3.0 - qp.decel * qp.times[1:]
    np.testing.assert_allclose(vbar, np.maximum(np.maximum(want, floor), 0.0), atol=1e-9)
    assert vbar[-1] < 1.0 and np.all(np.diff(vbar[vbar > floor + 1e-9]) <= 1e-9)  # slower as the wall nears


def test_the_speed_bound_reads_the_profile_at_the_rear_axles_station():
    """The path's speed profile is the rear axle's (reference.py, 6.: the bumper front_overhang ahead of it), the
    stage projections are the LiDAR's: vbar_k reads the profile lidar_x behind the LiDAR's station, as the
    pursuit guess does (it reads the profile at the path point nearest the rear axle). Reading it at the LiDAR's
    station stopped the car lidar_x short of what the path allows, with the guess still moving: a deadlock."""
    from mpc_wall.corridor_mpc import Reference

    cfg = _cfg(velocity=3.0)
    qp = CorridorMPC(cfg).qp
    n = qp.n
    S = np.zeros((n + 1, 5))
    S[:, 4] = 1.0
    S[:, 0] = 1.0 * qp.times
    s_lidar = S[:, 0] + cfg.vehicle.lidar_x
    ref = Reference(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([0.0, 10.0]), np.array([0.0]),
                    np.array([0.0, 10.0]), np.zeros(0), np.zeros(0))  # a ramp v_max = s, no returns
    vbar = qp.speed_bound(S, ref, s_lidar)
    want = np.minimum(3.0, np.maximum(s_lidar[1:] - cfg.vehicle.lidar_x, 0.0))
    floor = 1.0 - qp.decel * qp.times[1:]
    np.testing.assert_allclose(vbar, np.maximum(want, floor), atol=1e-9)


def test_the_lead_in_joins_the_path_within_the_minimum_turning_radius():
    """ê(sigma) = e0 exp(-sigma / L), L = sqrt(|e0| R_min): it starts at the car's error, decays monotonically to the
    path, its second derivative at the car is 1 / R_min whatever e0 (its curvature at most that), its heading turns
    towards the path and follows its slope; no error, no lead-in."""
    from mpc_wall.corridor_mpc import lead_in

    r_min = 0.92
    sigma = np.linspace(0.0, 6.0, 6001)
    h = sigma[1]
    for e0 in (-2.0, -0.3, 0.05, 1.0, 2.5):
        e, psi = lead_in(e0, sigma, r_min)
        assert e[0] == pytest.approx(e0)
        assert np.all(np.diff(np.abs(e)) < 0.0) and abs(e[-1]) < 0.02 * abs(e0) + 1e-3
        curvature = (e[2] - 2.0 * e[1] + e[0]) / h ** 2
        assert abs(curvature) == pytest.approx(1.0 / r_min, rel=1e-2)
        assert np.all(np.sign(psi) == -np.sign(e0))
        np.testing.assert_allclose(np.tan(psi[1:-1]), np.gradient(e, h)[1:-1], atol=2e-3)
    e, psi = lead_in(0.0, sigma, r_min)
    assert not e.any() and not psi.any()


@pytest.mark.parametrize("velocity", [0.7, 2.0])
def test_a_start_far_from_the_path_is_planned_along_the_lead_in(velocity):
    """Two metres farther from the wall than desired, parallel to it: the first plan approaches the path no more
    steeply than the lead-in (atan(sqrt(e0 / R_min)) ~ 56 deg); measured to the path itself (no lead-in) it heads
    for it at 75 deg."""
    from mpc_wall import corridor_mpc as cm
    from tests.scans import beam_angles, wall_scan

    angles, a0, inc = beam_angles(1081)
    cfg = _cfg(velocity=velocity, desired_distance=1.0, side=-1)
    veh = cfg.vehicle
    r_min = veh.wheelbase / math.tan(veh.max_steering_angle)
    steepest = math.atan(math.sqrt(2.0 / r_min))

    def plan_heading(lead_in):
        saved = cm.lead_in
        try:
            cm.lead_in = lead_in
            cmd = WallFollower(cfg).step(wall_scan(angles, 3.0, 0.0, -1), a0, inc, stamp=0.0, speed=velocity)
        finally:
            cm.lead_in = saved
        assert cmd.source == "mpc"
        plan = cmd.predicted_path
        return np.abs(np.arctan2(np.diff(plan[:, 1]), np.diff(plan[:, 0]))).max()

    assert plan_heading(cm.lead_in) < steepest + 0.1
    assert plan_heading(lambda e0, sigma, r: (np.zeros(np.shape(sigma)), np.zeros(np.shape(sigma)))) > steepest + 0.2


def _bend_with_a_wall_across(cfg, radius: float = 3.0, wall_angle: float = 1.6):
    """A left bend of `radius` [m] as the path, a wall across it at `wall_angle` [rad] along it (4.8 m), and a
    guess that drives the bend at 3 m/s as if the wall were not there: (qp, x0, U, S, ref)."""
    from mpc_wall.corridor_mpc import Reference

    qp = CorridorMPC(cfg).qp
    a = np.linspace(0.0, 2.5, 400)
    xy = np.column_stack((radius * np.sin(a), radius * (1.0 - np.cos(a))))
    cx, cy = radius * math.sin(wall_angle), radius * (1.0 - math.cos(wall_angle))
    t = np.linspace(-1.0, 1.0, 101)
    ref = Reference(xy, radius * a, a[:-1] + 0.5 * np.diff(a), np.full(a.shape, 3.0),
                    cx + t * math.sin(wall_angle), cy - t * math.cos(wall_angle))
    x0 = np.array([0.0, 0.0, 0.0, math.atan(cfg.vehicle.wheelbase / radius), 3.0])
    U = np.zeros((qp.n, 2))
    S = qp.linearise(x0, U)[0]
    return qp, x0, U, S, ref


def test_a_guess_faster_than_its_speed_bound_is_driven_slower_along_its_own_track():
    """The guess drives through a wall its own speed bound stops for: retimed, it keeps to the bound of the
    positions it reaches (braking in time, never past the pose bound to rest) on exactly its own track (the
    bend's circle), and the speed bound of the poses it then reaches is met; a guess within its bound is left as
    it is."""
    cfg = _cfg(velocity=3.0)
    radius = 3.0
    qp, x0, U, S, ref = _bend_with_a_wall_across(cfg, radius)
    vbar = qp.arc_bounds(S, ref, qp.project(S, ref)[0], floor=False)[0]
    assert vbar.min() == 0.0 and np.any(S[1:, IV] > vbar + 1.0)  # the guess ignores its bound
    U2 = qp.retimed(S, U, vbar)
    assert U2 is not None
    S2 = qp.linearise(x0, U2)[0]
    np.testing.assert_allclose(np.hypot(S2[:, 0], S2[:, 1] - radius), radius, atol=2e-3)  # the same circle
    travelled = radius * S2[:, 2]
    stop = radius * S[1 + np.flatnonzero(vbar == 0.0)[0], 2]  # the first guess pose bound to rest
    assert travelled[-1] < stop
    assert np.all(np.diff(S2[:, IV]) <= 1e-9) and S2[-1, IV] < 1.0  # braking for it, not after it
    vbar2 = qp.arc_bounds(S2, ref, qp.project(S2, ref)[0])[0]
    # the poses driven keep their own speed bound: closely where it is well above rest, within the bound's
    # sampling (a pose every 0.1-0.3 s) near the stop
    fast = vbar2 >= 1.0
    assert fast.sum() >= 10 and np.all(S2[1:, IV][fast] <= vbar2[fast] + 0.05)
    assert np.all(S2[1:, IV] <= vbar2 + 0.5)
    within = S.copy()
    within[1:, IV] = vbar  # (its poses are the fast guess's: only the speeds are compared)
    assert qp.retimed(within, U, vbar) is None


def test_a_retimed_guess_keeps_to_its_track_waits_where_it_waited_and_brakes_at_the_limit():
    """Three guesses on the bend: one whose wheels sweep left and right (retimed, its poses stay on the guess's
    track: the steering is taken by arc length); one at rest that turns its wheels for 0.4 s before it drives off
    (retimed, it stands while the guess stands, with the guess's wheels at each time, then moves: at rest a
    position has no single bound); one with a pose bound to rest within its braking distance (it brakes at the
    limit from the first step on, where the bound with its braking floor would let it drive through)."""
    from mpc_wall.corridor_mpc import project_on_path
    from mpc_wall.qp import IACC, IRATE

    cfg = _cfg(velocity=3.0)
    qp, x0, _, _, ref = _bend_with_a_wall_across(cfg)
    n, t = qp.n, qp.times[:-1]
    dmax = cfg.vehicle.max_steering_rate

    x = x0.copy()
    x[IDL] = 0.0
    sweep = np.zeros((n, 2))
    sweep[:, IRATE] = np.clip(1.2 * np.cos(4.0 * t), -dmax, dmax)
    S = qp.linearise(x, sweep)[0]
    bound = np.full(n, 3.0)
    bound[12:] = 0.0  # at rest from the 12th pose on
    S2 = qp.linearise(x, qp.retimed(S, sweep, bound))[0]
    xy = S[:, :2]
    d = np.diff(xy, axis=0)
    sk, rx, ry, _, _ = project_on_path(xy, np.unwrap(np.arctan2(d[:, 1], d[:, 0])),
                                       np.concatenate(([0.0], np.cumsum(np.hypot(*d.T)))), S2[:, 0], S2[:, 1])
    assert np.hypot(S2[:, 0] - rx, S2[:, 1] - ry).max() < 0.01
    assert np.ptp(S2[:, IDL]) > 0.3 and S2[-1, IV] < 0.05

    x = x0.copy()
    x[IDL], x[IV] = 0.0, 0.0
    start = np.zeros((n, 2))
    standing = t < 0.4
    start[standing, IRATE] = 0.6  # the wheels turn at rest ...
    start[~standing, IACC] = 3.0  # ... then it drives off
    S = qp.linearise(x, start)[0]
    bound = np.full(n, 3.0)
    bound[0] = 0.0  # the wheels as they are: bound to rest
    bound[-4:] = 0.5
    U2 = qp.retimed(S, start, bound)
    assert U2 is not None
    S2 = qp.linearise(x, U2)[0]
    waits = np.flatnonzero(qp.times <= 0.4)
    np.testing.assert_allclose(S2[waits, IV], 0.0, atol=1e-12)
    np.testing.assert_allclose(S2[waits, IDL], S[waits, IDL], atol=1e-9)
    assert S2[-1, IV] == pytest.approx(0.5, abs=0.05) and np.hypot(*S2[-1, :2]) > 0.5  # drove off, to the bound
    for roundoff in (-5.6e-17, 5.6e-17, 1e-6):  # a guess "at rest" from a rollout: the same
        still = S.copy()
        still[waits, IV] = roundoff
        S3 = qp.linearise(x, qp.retimed(still, start, bound))[0]
        np.testing.assert_allclose(S3[waits, IDL], S[waits, IDL], atol=1e-9)
        assert S3[-1, IV] == pytest.approx(0.5, abs=0.05)
    # driving off at once into the pose its wheels bind to rest: retimed it would stand the whole horizon, with
    # the wheels it has now; no retimed guess then (the QP decides at the guess's own poses)
    at_once = np.zeros((n, 2))
    at_once[:, IACC] = 3.0
    at_once[:8, IRATE] = 0.6
    S = qp.linearise(x, at_once)[0]
    assert S[1, IV] > 0.05
    assert qp.retimed(S, at_once, np.full(n, 3.0) * (np.arange(n) > 0)) is None

    wall_near = _bend_with_a_wall_across(cfg, wall_angle=0.35)  # 1.05 m along the bend
    qp, x0, U, S, ref = wall_near
    bound = qp.arc_bounds(S, ref, qp.project(S, ref)[0], floor=False)[0]
    floored = qp.arc_bounds(S, ref, qp.project(S, ref)[0])[0]
    assert bound.min() == 0.0 and floored.min() > 0.0  # the floor hides the pose bound to rest
    U2 = qp.retimed(S, U, bound)
    np.testing.assert_allclose(U2[:12, IACC], -qp.decel)


def test_only_what_stands_still_retimes_the_guess():
    """A moving object whose predicted place bounds the guess's later stages (it will cross the lane there) bounds
    the QP's speed but does not retime the guess (when the retimed guess got there the object would be elsewhere);
    the same points standing still do."""
    from dataclasses import replace

    from mpc_wall.corridor_mpc import Reference

    cfg = _cfg(velocity=3.0)
    qp = CorridorMPC(cfg).qp
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 3.0])
    U = np.zeros((qp.n, 2))
    S = qp.linearise(x0, U)[0]
    wy = np.linspace(-0.4, 0.4, 9)
    # a wall segment across the lane 5 m ahead, moving at 1 m/s along +y: in 2 s it is 2 m to the left
    mx, my = np.full(wy.shape, 5.0), wy - 2.0
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    ref = Reference(path, np.array([0.0, 10.0]), np.array([0.0]), np.array([3.0, 3.0]), np.zeros(0), np.zeros(0),
                    mx, my, np.zeros(wy.shape), np.ones(wy.shape), None)
    res, _ = qp.solve(x0, U, ref, None)
    assert res.ok
    assert np.any(qp.last.v_bar < S[1:, IV] - 0.5)  # the prediction bounds the QP ...
    np.testing.assert_allclose(qp.last.guess, S)  # ... and the guess is not retimed for it
    standing = replace(ref, qx=np.full(wy.shape, 5.0), qy=wy, mx=np.zeros(0), my=np.zeros(0), mvx=np.zeros(0),
                       mvy=np.zeros(0))
    res, _ = qp.solve(x0, U, standing, None)
    assert res.ok and qp.last.guess[-1, IV] < S[-1, IV] - 1.0  # standing there, it is


def test_the_plan_of_a_guess_that_ignored_its_speed_bound_stays_on_the_path():
    """Linearised around the guess that drives through the wall, the plan (which must slow down for it) lags the
    stations it is measured against and cuts the bend by more than a metre; linearised around the retimed guess
    it stays within a few centimetres of the path while braking."""
    from mpc_wall import corridor_mpc as cm

    cfg = _cfg(velocity=3.0)
    radius = 3.0
    qp, x0, U, S, ref = _bend_with_a_wall_across(cfg, radius)

    def plan_offset(tol):
        saved = cm.RETIME_TOL
        try:
            cm.RETIME_TOL = tol
            res, plan = qp.solve(x0, U, ref, None)
        finally:
            cm.RETIME_TOL = saved
        assert res.ok, res.status
        st = plan.states
        lx = cfg.vehicle.lidar_x
        px, py = st[:, 0] + lx * np.cos(st[:, 2]), st[:, 1] + lx * np.sin(st[:, 2])
        return np.abs(np.hypot(px, py - radius) - radius).max(), st[:, IV]

    offset, speed = plan_offset(cm.RETIME_TOL)
    assert offset < 0.05 and speed[-1] < 0.5 * speed[0]
    offset_unretimed, _ = plan_offset(math.inf)
    assert offset_unretimed > 1.0


@pytest.mark.parametrize("ahead", [1.0, 1.4, 1.8, 2.2])
def test_at_rest_after_a_stop_the_mpc_commands_only_what_the_monitor_releases(ahead):
    """Stopped at rest in front of an obstacle (a box ahead on the lane, the wall on the right), the MPC's command
    is a speed the monitor's release at rest accepts (free arc >= d(v) + release_margin, the release judged for
    the command itself): never a command the monitor holds the car for, so a stop never ends in a deadlock."""
    from mpc_wall.safety.monitor import SafetyMonitor
    from tests.scans import beam_angles, ray_to_line, wall_scan

    cfg = _cfg(velocity=3.0, desired_distance=0.6)
    angles, a0, inc = beam_angles(1081)
    box = np.where(np.abs(np.tan(angles) * ahead) < 0.4, ray_to_line(angles, 1.0, 0.0, ahead), np.inf)
    r = np.minimum(wall_scan(angles, 0.6, 0.0, -1), box)
    fol = WallFollower(cfg)
    mon = SafetyMonitor(cfg.vehicle, cfg.safety)
    assert mon.check(r, angles, 3.0, 0.0).stop  # arriving at 3 m/s: stopped
    t, moved = 0.0, 0
    for _ in range(24):
        t += 0.025
        cmd = fol.step(r, a0, inc, t, speed=0.0)
        verdict = mon.check(r, angles, 0.0, t, steering=cmd.steering_angle, command_speed=cmd.speed)
        moved += cmd.speed > 0.01
    assert moved > 0  # room to go round the box: the MPC wants to move
    assert not verdict.stop  # ... and the monitor lets it


def test_a_start_at_speed_beside_a_wall_drives_on():
    """A generated world's random start at 2.3 m/s, 0.45 m from a wall it is heading past. Once the plan turned
    into the wall at once (its steering left the guess's, where its speed bound held), the monitor stopped the car,
    and judging the release at rest for the plan's fastest speed held it for ever, 1 m from its start (the release
    rule's own test: test_at_rest_after_a_stop_the_mpc_commands_only_what_the_monitor_releases). With the arc
    bound's steering box the plan no longer turns into the wall: no stop, and the car drives on."""
    from dataclasses import replace

    from mpc_wall.sim import generalise as gen
    from mpc_wall.sim.env import run_episode

    spec = next(s for s in gen.plan(80, 0, controllers=("mpc",)) if s.key == "texture-0011/kinematic/0")
    _, scenario, sim_config, fcfg = gen.build_run(spec)
    log = run_episode(replace(scenario, max_time=6.0), "mpc", sim_config, follower=WallFollower(fcfg),
                      measured_speed=True)
    assert not log.collided
    assert log.travelled > 6.0 and not log.safety_stop.any()  # without the box the monitor stops it at the start


def _turned_into_a_wall(cfg, side=1.0):
    """A guess at rest with the wheels turned left (0.30 rad, straightening at 0.6 rad/s) and a wall ahead-left
    that the left-turned arcs run into within 0.3 m, the straight one not: (qp, S, ref)."""
    from mpc_wall.corridor_mpc import Reference

    qp = CorridorMPC(cfg).qp
    S = np.zeros((qp.n + 1, 5))
    S[:, IDL] = side * np.maximum(0.30 - 0.6 * qp.times, 0.0)
    bumper = cfg.vehicle.front_overhang
    wx = np.linspace(bumper + 0.05, bumper + 2.0, 80)
    ref = Reference(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([0.0, 10.0]), np.array([0.0]),
                    np.array([3.0, 3.0]), wx, np.full(wx.shape, side * (0.5 * cfg.vehicle.width + 0.25)))
    return qp, S, ref


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_where_the_arc_bound_limits_a_stage_the_plan_may_not_steer_further_into_the_obstacle(side):
    """The speed bound's arcs are the guess's: a stage whose bound is set by the free arc keeps the guess's steering
    on the side that shortens that arc (a wall on the left: delta_k <= the guess's; mirrored: >=), and is free to
    the other side; the guess lies in the box."""
    cfg = _cfg(velocity=3.0)
    qp, S, ref = _turned_into_a_wall(cfg, side)
    vbar, lo, hi = qp.arc_bounds(S, ref, S[:, 0])
    assert np.all(lo <= hi) and np.all((lo <= S[1:, IDL] + 1e-12) & (S[1:, IDL] <= hi + 1e-12))
    if side < 0.0:  # the mirror image: the bounds mirror
        lo, hi = -hi, -lo
        S = S.copy()
        S[:, IDL] *= -1.0
        ref = type(ref)(ref.xy, ref.s, ref.phi, ref.v_max, ref.qx, -ref.qy)
    dmax = cfg.vehicle.max_steering_angle
    bumper, zw = cfg.vehicle.front_overhang, qp.zone_w
    kap = np.tan(S[1:, IDL]) / cfg.vehicle.wheelbase
    c = swept_clearances(ref.qx, ref.qy, S[1:, 0], S[1:, 1], S[1:, 2], kap, bumper, zw)
    limited = vbar < 3.0 - 1e-9
    assert limited[:3].all() and not limited.all()  # the turned wheels are blocked, the straightened ones free
    np.testing.assert_allclose(hi[limited], S[1:, IDL][limited])  # no further left than the guess ...
    assert np.all(hi[~limited] == dmax) and np.all(lo == -dmax)  # ... and nothing else is boxed
    assert np.all(np.isfinite(c[:3]))


def test_the_steering_box_holds_in_the_solved_plan():
    """Solved from rest with the wheels turned into the wall and the path asking for a left turn (it bends left),
    the plan's steering stays at or below the guess's on every arc-limited stage, where without the box it turns
    further left (into the obstacle) than the guess whose arcs its speed bound was computed on."""
    from mpc_wall import corridor_mpc as cm
    from mpc_wall.corridor_mpc import Reference

    cfg = _cfg(velocity=3.0)
    qp, S, ref0 = _turned_into_a_wall(cfg)
    a = np.linspace(0.0, 1.2, 60)
    xy = np.column_stack((2.0 * np.sin(a), 2.0 * (1.0 - np.cos(a))))  # a left bend of radius 2 m
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    ref = Reference(xy, s, np.unwrap(np.arctan2(*np.diff(xy, axis=0).T[::-1])), np.full(s.shape, 3.0),
                    ref0.qx, ref0.qy)
    x0 = S[0].copy()
    U = np.zeros((qp.n, 2))
    U[:, 0] = np.diff(S[:, IDL]) / np.diff(qp.times)
    vbar, _, hi = qp.arc_bounds(S, ref, S[:, 0])
    limited = vbar < 3.0 - 1e-9

    def plan_delta():
        res, plan = qp.solve(x0, U, ref, None)
        assert res.ok, res.status
        return plan.states[1:, IDL]

    boxed = plan_delta()
    assert np.all(boxed[limited] <= hi[limited] + 1e-4)
    saved = cm.ARC_PROBE_TOL
    try:
        cm.ARC_PROBE_TOL = 1e9  # no box: the test's oracle that the box is what holds the plan back
        free = plan_delta()
    finally:
        cm.ARC_PROBE_TOL = saved
    assert np.any(free[limited] > S[1:, IDL][limited] + 1e-3)


@pytest.mark.slow
def test_a_car_at_rest_turned_towards_a_wall_does_not_wait_for_ever():
    """A generated draw (corridor-0050/kinematic/1, 3.4 m/s, d = 0.28 m) on which the car, at rest with its wheels
    turned towards the wall, planned "wait, then go" every scan: the plan kept the wheels turned (its speed bound
    is the guess's, the guess waited again) and it stood from t = 21.2 s to the end. With the steering box it
    drives on."""
    from dataclasses import replace

    from mpc_wall.sim import generalise as gen
    from mpc_wall.sim.env import run_episode

    spec = next(s for s in gen.plan(80, 0, controllers=("mpc",)) if s.key == "corridor-0050/kinematic/1")
    _, scenario, sim_config, fcfg = gen.build_run(spec)
    log = run_episode(replace(scenario, max_time=26.0), "mpc", sim_config, follower=WallFollower(fcfg),
                      measured_speed=True)
    assert not log.collided
    late = log.t >= 23.0
    assert log.end_reason == "finished" or float(np.max(log.speed[late])) > 0.5


def test_the_terminal_cost_is_the_lqr_cost_to_go_of_the_lateral_dynamics():
    """Oracle: the Riccati recursion P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA iterated to convergence (the
    infinite-horizon LQR's cost-to-go, computed here without a DARE solver) on the lateral dynamics (e, psi,
    delta) of the kinematic bicycle on a straight path (finite differences of the model's discrete step at the
    commanded velocity, the LiDAR's offset mapped through e = y + lidar_x sin(psi)), equals the corridor MPC's
    terminal cost P_T (scipy's DARE on the Jacobians mapped by a matrix)."""
    from mpc_wall.corridor_mpc import lateral_riccati

    cfg = _cfg(velocity=2.0)
    qp = CorridorMPC(cfg).qp
    dt = float(qp.dt[-1])
    P_T = lateral_riccati(qp.lin, cfg, dt)
    veh, m, cc = cfg.vehicle, cfg.mpc, cfg.corridor
    lx = veh.lidar_x

    def step(z, rate):  # z = (e, psi, delta): the LiDAR's lateral offset, heading, steering
        e, psi, delta = z
        s1 = np.asarray(qp.lin.step([0.0, e - lx * math.sin(psi), psi, delta, 2.0], [rate, 0.0], dt)).ravel()
        return np.array([s1[1] + lx * math.sin(s1[2]), s1[2], s1[3]])

    h = 1e-6
    A = np.column_stack([(step(h * np.eye(3)[i], 0.0) - step(-h * np.eye(3)[i], 0.0)) / (2 * h) for i in range(3)])
    B = ((step(np.zeros(3), h) - step(np.zeros(3), -h)) / (2 * h)).reshape(3, 1)
    Q = dt * np.diag([m.w_lateral, cc.w_heading, max(m.w_steering, 1e-9)])
    R = dt * np.array([[cc.w_steering_rate]])
    P = Q.copy()
    for _ in range(20000):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_new = Q + A.T @ P @ (A - B @ K)
        if np.max(np.abs(P_new - P)) < 1e-12 * np.max(np.abs(P_new)):
            P = P_new
            break
        P = P_new
    np.testing.assert_allclose(P_T, P, rtol=1e-4, atol=1e-8)


# -- moving objects (safety.movers) in the corridor -----------------------------------------------------------
def test_a_corridor_of_points_per_pose_is_the_corridor_of_each_pose_alone():
    fp = Footprint.of(VehicleParams())
    rng = np.random.default_rng(7)
    k, p = 12, 80
    x, y, th = rng.uniform(-0.5, 0.5, k), rng.uniform(-0.3, 0.3, k), rng.uniform(-0.6, 0.6, k)
    qx, qy = rng.uniform(-1.5, 2.0, (k, p)), rng.uniform(-1.2, 1.2, (k, p))
    together = safe_corridor(qx, qy, x, y, th, fp, 4, 1.0, 0.07)
    for i in range(k):
        alone = safe_corridor(qx[i], qy[i], x[i:i + 1], y[i:i + 1], th[i:i + 1], fp, 4, 1.0, 0.07)
        for name in ("ax", "ay", "b", "cu", "cw", "used"):
            np.testing.assert_array_equal(getattr(together, name)[i], getattr(alone, name)[0])
    # and the points shared by every pose are the (P,) call's
    shared = safe_corridor(qx[0], qy[0], x, y, th, fp, 4, 1.0, 0.07)
    tiled = safe_corridor(np.tile(qx[0], (k, 1)), np.tile(qy[0], (k, 1)), x, y, th, fp, 4, 1.0, 0.07)
    for name in ("ax", "ay", "b", "cu", "cw", "used"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(tiled, name))


def test_stage_points_add_the_movers_where_they_will_be():
    from mpc_wall.corridor_mpc import Reference

    cfg = _cfg(velocity=2.0, corridor=CorridorConfig(predict_time=0.8))
    qp = CorridorMPC(cfg).qp
    qx, qy = np.array([1.0, 2.0, 2.1]), np.array([-0.5, 0.3, 0.3])
    path = (np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([0.0, 10.0]), np.array([0.0]), np.array([2.0, 2.0]))
    still = Reference(*path, qx, qy)
    stages = np.arange(1, qp.n + 1)
    sx, sy = qp.stage_points(still, qx, qy, stages)
    assert sx is qx and sy is qy  # nothing moves: the scan's points, shared by every stage
    ref = Reference(*path, qx, qy, qx[1:], qy[1:], np.array([0.0, 0.0]), np.array([-1.0, -1.0]))
    sx, sy = qp.stage_points(ref, qx, qy, stages)
    assert sx.shape == sy.shape == (qp.n, 5)
    np.testing.assert_array_equal(sx[:, :3], np.tile(qx, (qp.n, 1)))  # what is there now stays
    np.testing.assert_array_equal(sy[:, :3], np.tile(qy, (qp.n, 1)))
    t = np.minimum(cfg.mpc.delay + qp.times[1:], 0.8)
    np.testing.assert_allclose(sy[:, 3], 0.3 - t)
    np.testing.assert_allclose(sx[:, 3:], np.tile(qx[1:], (qp.n, 1)))
    assert t[-1] == 0.8  # held where it is predicted at predict_time
    off = CorridorMPC(_cfg(velocity=2.0, corridor=CorridorConfig(predict_time=0.0))).qp
    assert off.stage_points(ref, qx, qy, stages)[0] is qx


def _walker_run(predict_time: float, walk=(-1.0, 0.0), start=(4.0, -0.1), duration: float = 0.6):
    """A car at 1.5 m/s following a wall on its left at 0.7 m; a 0.4 m box walks from `start` [m] (world frame,
    the car starts at the origin heading along x) at `walk` [m/s] (default: in the car's lane, towards it). The car drives the commands (a kinematic bicycle, the
    speed and steering taken at once); returns (the last command, the box's centre (x, y) [m] in the car's
    frame at the last scan, the follower's configuration)."""
    from mpc_wall.safety.rear import arc_motion
    from tests.scans import beam_angles, box_segments, segments_scan

    cfg = _cfg(velocity=1.5, desired_distance=0.7, side=1, corridor=CorridorConfig(predict_time=predict_time))
    veh = cfg.vehicle
    f = WallFollower(cfg)
    angles, a0, inc = beam_angles(1081)
    wall = np.array([[-5.0, 0.7 + 0.0, 40.0, 0.7]])
    start = np.asarray(start, dtype=float)
    pose = np.zeros(3)
    v, cmd, t, dt = 1.5, None, 0.0, 0.025
    while t <= duration + 1e-9:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        box = start + np.asarray(walk) * t
        r = segments_scan(angles, np.concatenate((wall, box_segments(box[0], box[1], 0.4))),
                          (pose[0] + c * veh.lidar_x, pose[1] + s * veh.lidar_x, pose[2]))
        cmd = f.step(r, a0, inc, stamp=t, speed=v)
        rel = (c * (box[0] - pose[0]) + s * (box[1] - pose[1]), -s * (box[0] - pose[0]) + c * (box[1] - pose[1]))
        v = cmd.speed
        dx, dy, dpsi = arc_motion(v * dt, math.tan(cmd.steering_angle) / veh.wheelbase)
        pose = np.array([pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, pose[2] + dpsi])
        t += dt
    return cmd, np.array(rel), cfg, walk


def _nearest_to_walker(cmd, rel, cfg, walk, horizon: float = 2.0):
    """The least distance [m] over the plan's stages of the body (the plan's poses) to the walking box (its
    centre, corners and mid-sides) where it will be then, up to `horizon` [s] (its velocity in the car's frame
    is walk's: the car drives straight)."""
    fp = Footprint.of(cfg.vehicle)
    plan = cmd.predicted_path
    times = CorridorMPC(cfg).qp.times
    heading = np.concatenate(([0.0], np.arctan2(np.diff(plan[:, 1]), np.diff(plan[:, 0]))))
    g = np.array([-0.2, 0.0, 0.2])
    ox, oy = (a.ravel() for a in np.meshgrid(g, g))
    best = math.inf
    for k in range(1, plan.shape[0]):
        cx, cy = rel + np.asarray(walk) * min(times[k] + cfg.mpc.delay, horizon)
        d, _, _ = fp.nearest(cx + ox, cy + oy, plan[k:k + 1, 0], plan[k:k + 1, 1], heading[k:k + 1])
        best = min(best, float(d.min()))
    return best


@pytest.mark.parametrize("duration", [0.4, 0.6])
def test_the_plan_keeps_clear_of_where_a_walker_will_be(duration):
    # a person walking down the car's lane towards it: with the prediction the plan keeps its body >= 0.3 m from
    # where they will be at every stage; without it, the plan of the same scene drives through that place (the
    # car sees the person only where they stand)
    with_it = _walker_run(2.0, duration=duration)
    without = _walker_run(0.0, duration=duration)
    assert with_it[0].source == "mpc" and without[0].source == "mpc"
    assert _nearest_to_walker(*with_it) >= 0.3
    assert _nearest_to_walker(*without) < 0.05


def test_only_the_corridor_mpc_tracks_movers_and_a_bad_scan_forgets_them():
    from tests.scans import beam_angles, box_segments, segments_scan

    angles, a0, inc = beam_angles(1081)
    seen = {}
    for controller, pt in (("mpc", 2.0), ("mpc", 0.0), ("pp", 2.0), ("pd", 2.0)):
        cfg = FollowerConfig(controller=controller, mpc=GENEROUS, corridor=CorridorConfig(predict_time=pt),
                             side=1, desired_distance=0.7, velocity=1.0)
        f = WallFollower(cfg)
        got = []
        orig = f._mpc.command if f._mpc is not None else None
        if orig is not None:
            def spy(p, orig=orig, got=got):
                got.append(p.motion)
                return orig(p)
            f._mpc.command = spy
        for k in range(16):
            t = 0.025 * k
            r = segments_scan(angles, np.concatenate((np.array([[-5.0, 0.7, 40.0, 0.7]]),
                                                      box_segments(3.0 - 1.0 * t, -0.1, 0.4))), (0.27, 0.0, 0.0))
            f.step(r, a0, inc, stamp=t, speed=0.0)
        seen[(controller, pt)] = (got, f._movers.tracks)
    got, tracks = seen[("mpc", 2.0)]
    assert got[-1] is not None and got[-1].any and tracks >= 1
    assert all(m is None for m in seen[("mpc", 0.0)][0])
    assert seen[("pp", 2.0)][1] == 0 and seen[("pd", 2.0)][1] == 0  # no tracker work for the other laws
    # a malformed scan starts the tracker again
    cfg = FollowerConfig(controller="mpc", mpc=GENEROUS, side=1, desired_distance=0.7, velocity=1.0)
    f = WallFollower(cfg)
    for k in range(5):
        f.step(segments_scan(angles, np.array([[-5.0, 0.7, 40.0, 0.7]]) if k < 4 else box_segments(2.0, 0.0, 0.4),
                             (0.27, 0.0, 0.0)), a0, inc, stamp=0.025 * k, speed=0.0)
    assert f._movers.tracks >= 1
    f.step([1.0, math.nan], a0, inc, stamp=0.15, angle_max=a0 + 5 * inc, speed=0.0)
    assert f._movers.tracks == 0


def test_a_scan_without_returns_and_a_new_vehicle_start_the_tracker_again():
    from mpc_wall.models import f1tenth
    from tests.scans import beam_angles, box_segments, segments_scan

    angles, a0, inc = beam_angles(1081)
    cfg = FollowerConfig(controller="mpc", mpc=GENEROUS, side=1, desired_distance=0.7, velocity=1.0)

    def walked(f, k0=0):
        for k in range(k0, k0 + 16):
            t = 0.025 * k
            r = segments_scan(angles, np.concatenate((np.array([[-5.0, 0.7, 40.0, 0.7]]),
                                                      box_segments(3.0 - t, -0.3, 0.4))), (0.27, 0.0, 0.0))
            f.step(r, a0, inc, stamp=t, speed=0.0)
        return f._movers.tracks

    f = WallFollower(cfg)
    assert walked(f) >= 1
    f.step(np.full(1081, math.inf), a0, inc, stamp=0.4, speed=0.0)  # no returns: the car's motion is unseen
    assert f._movers.tracks == 0
    assert walked(f, 17) >= 1
    f.reconfigure(replace(cfg, vehicle=f1tenth()))  # its LiDAR sits elsewhere: the stored scans are stale
    assert f._movers.tracks == 0
    assert walked(f, 34) >= 1
    f.reconfigure(replace(cfg, vehicle=f1tenth(), velocity=1.3))  # other settings keep what is tracked
    assert f._movers.tracks >= 1


def test_nothing_moving_plans_exactly_as_without_the_prediction():
    # a static scene with boxes beside the path: the tracker runs and finds nothing that moves, so every command
    # equals the one of a follower that does not predict (the prediction costs nothing in a still world)
    from mpc_wall.safety.rear import arc_motion
    from tests.scans import beam_angles, box_segments, segments_scan

    angles, a0, inc = beam_angles(1081)
    world = np.concatenate((np.array([[-5.0, 0.7, 40.0, 0.7]]), box_segments(2.5, -0.5, 0.4),
                            box_segments(4.0, 0.45, 0.3)))
    cmds = []
    for pt in (2.0, 0.0):
        f = WallFollower(FollowerConfig(controller="mpc", mpc=GENEROUS, side=1, desired_distance=0.7,
                                        velocity=1.5, corridor=CorridorConfig(predict_time=pt)))
        pose, v, out = np.zeros(3), 1.0, []
        for k in range(40):
            c, s = math.cos(pose[2]), math.sin(pose[2])
            r = segments_scan(angles, world, (pose[0] + 0.27 * c, pose[1] + 0.27 * s, pose[2]))
            cmd = f.step(r, a0, inc, stamp=0.025 * k, speed=v)
            out.append((cmd.steering_angle, cmd.speed, cmd.source))
            v = cmd.speed
            dx, dy, dpsi = arc_motion(v * 0.025, math.tan(cmd.steering_angle) / 0.325)
            pose = np.array([pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, pose[2] + dpsi])
        cmds.append(out)
    assert cmds[0] == cmds[1]


def test_the_scans_points_take_the_corridors_half_planes_before_the_predicted_ones():
    fp = Footprint.of(VehicleParams())
    # one half-plane per pose: a wall point 0.4 m to the left, a predicted point 0.2 m to the right
    qx, qy = np.array([[0.1, 0.1]]), np.array([[0.4, -0.2]])
    one = (np.array([0.0]), np.array([0.0]), np.array([0.0]), fp, 1, 1.0, 0.07)
    nearest = safe_corridor(qx, qy, *one)
    assert nearest.ay[0, 0] == pytest.approx(1.0)  # nearest first: the predicted point (its normal points left)
    ranked = safe_corridor(qx, qy, *one, first=1)
    assert ranked.ay[0, 0] == pytest.approx(-1.0)  # the scan's point first: the wall keeps its half-plane
    two = safe_corridor(qx, qy, np.array([0.0]), np.array([0.0]), np.array([0.0]), fp, 2, 1.0, 0.07, first=1)
    assert two.used[0].all()  # a free slot still takes the prediction


@pytest.mark.parametrize("look_through", [True, False])
def test_the_followers_tracker_sees_through_a_walker_who_stopped_in_open_space(look_through, monkeypatch):
    # a person walks away from the wall into open space and stops: their prediction walks on where the beams
    # return nothing. Given the whole scan (follower._beams) the tracker drops it within ~0.5 s, so the plan does
    # not avoid a phantom; without the beams (the follower's tracker before) it lasted COAST_TIME
    import mpc_wall.follower as follower_module
    from mpc_wall.safety.movers import COAST_TIME
    from tests.scans import beam_angles, box_segments, segments_scan

    if not look_through:
        monkeypatch.setattr(follower_module, "_beams", lambda *a: None)
    angles, a0, inc = beam_angles(1081)
    f = WallFollower(FollowerConfig(controller="mpc", mpc=GENEROUS, side=1, desired_distance=0.7, velocity=1.0,
                                    corridor=CorridorConfig(predict_time=2.0)))
    ghosts = []
    orig = f._mpc.command

    def spy(p):
        ghosts.append((p.stamp, p.motion is not None and p.motion.ghost_x.shape[0] > 0))
        return orig(p)

    f._mpc.command = spy
    t = 0.0
    while t <= 1.8:
        k = min(t, 0.6)
        world = np.concatenate((np.array([[-5.0, 0.7, 40.0, 0.7]]), box_segments(2.0, -0.5 - 1.0 * k, 0.4)))
        f.step(segments_scan(angles, world, (0.27, 0.0, 0.0)), a0, inc, stamp=t, speed=0.0)
        t += 0.025
    predicted = [s for s, g in ghosts if g]
    assert predicted  # predicted on for a while after they stopped
    if look_through:
        assert max(predicted) <= 0.6 + 0.65, max(predicted)
    else:
        assert max(predicted) > 0.6 + COAST_TIME - 0.2, max(predicted)


def test_a_person_who_stops_in_the_lane_is_waited_for_not_driven_round():
    # a person steps out of the far wall's side into the car's lane (at d from the followed wall), stands 8 s and
    # walks back the way they came. Seen moving, they are a mover while they stand (safety.movers step 6) and the
    # reference path stops before them (mpc_wall.reference, `obstacles`): the car waits behind them ("mpc_wait":
    # the supervisor does not take it for stuck, no free arc after FREE_ARC_WAIT) and drives on when they have
    # gone. Taken for a piece of the wall, the path walked round them at d, on the far side, where they would walk
    # next (the car passed them while they stood)
    from mpc_wall.sim.env import run_episode
    from mpc_wall.sim.scenarios import make_scenario
    from mpc_wall.sim.world import MovingBox, Scene

    base = make_scenario("straight")  # followed wall y = 0 on the right, far wall y = 4, d = 1, 1.5 m/s
    xp, stand = 8.0, 8.0
    person = MovingBox(path=((0.0, xp, 3.8), (1.0, xp, 3.8), (3.8, xp, 1.0), (3.8 + stand, xp, 1.0),
                             (6.6 + stand, xp, 3.8)), size=(0.4, 0.4))
    scenario = replace(base, scene=Scene(base.scene.static, (person,)))
    log = run_episode(scenario, "mpc", max_time=12.0 + stand)
    assert not log.collided
    standing = (log.t >= 3.8) & (log.t <= 3.8 + stand)
    car = VehicleParams()
    assert np.max(log.x[standing]) + car.front_overhang < xp - 0.2  # the bumper stayed behind them
    assert np.max(log.y[log.t >= 3.0]) < 1.0 + 0.5  # never out round them (it starts at y = 1.8)
    src = set(np.asarray(log.source, dtype=object)[standing])
    assert "mpc_wait" in src and src <= {"mpc", "mpc_wait", "mpc_shifted"}, src
    assert log.x[-1] > xp + 4.0  # and on once they had gone
