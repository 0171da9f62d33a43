"""The dynamic single-track plant (models.single_track, DynamicsConfig(plant="single_track")).

Against the kinematic plant at low speed, the linear bicycle model's steady-state cornering, hand-written
CommonRoad / f1tenth_gym expressions and finite differences; validation of the parameters and the plant name.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from mpc_wall.models import VehicleParams, f1tenth, mit_racecar
from mpc_wall.models.single_track import (
    SingleTrackParams,
    derivatives,
    kinematic_slip,
    rk4_step,
    single_track_params,
)
from mpc_wall.sim.dynamics import Car, CarState, DynamicsConfig

ST = DynamicsConfig(plant="single_track")
KIN = DynamicsConfig()
LIDAR_DT = 0.025


def _run(car: Car, steering: float, speed: float, seconds: float) -> list[CarState]:
    return [car.step(steering, speed, LIDAR_DT) for _ in range(round(seconds / LIDAR_DT))]


# -- parameters ------------------------------------------------------------------------------------------
def test_f1tenth_defaults():
    p = SingleTrackParams()
    assert (p.mu, p.C_Sf, p.C_Sr, p.lf, p.lr, p.h, p.m, p.I, p.g) == (
        1.0489, 4.718, 5.4562, 0.15875, 0.17145, 0.074, 3.74, 0.04712, 9.81)
    assert 0.0 < p.v_switch <= 0.5
    assert single_track_params(f1tenth()) == p  # the F1TENTH car gets the F1TENTH numbers exactly


def test_params_scaled_to_the_wheelbase():
    p = single_track_params(mit_racecar())
    assert p.lf + p.lr == pytest.approx(0.325, abs=1e-15)
    assert p.lf / p.lr == pytest.approx(0.15875 / 0.17145, rel=1e-12)
    assert (p.mu, p.C_Sf, p.C_Sr, p.m, p.I, p.h) == (1.0489, 4.718, 5.4562, 3.74, 0.04712, 0.074)


# -- (c) validation ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(("field", "value"), [
    ("mu", 0.0), ("mu", -1.0), ("C_Sf", 0.0), ("C_Sr", -5.0), ("lf", 0.0), ("lr", -0.1), ("m", math.nan),
    ("I", math.inf), ("I", 0.0), ("g", True), ("g", "9.81"), ("h", -0.01), ("h", None), ("v_switch", 0.0),
    ("v_switch", -0.5),
])
def test_single_track_params_validation(field, value):
    with pytest.raises(ValueError, match=rf"^SingleTrackParams\.{field} must be "):
        SingleTrackParams(**{field: value})


def test_single_track_params_boundaries():
    assert SingleTrackParams(h=0.0).h == 0.0  # no load transfer is allowed


@pytest.mark.parametrize(("field", "value"), [
    ("plant", "dynamic"), ("plant", "Kinematic"), ("plant", ""), ("plant", None), ("plant", 1),
    ("single_track", "f1tenth"), ("single_track", VehicleParams()),
])
def test_dynamics_config_plant_validation(field, value):
    with pytest.raises(ValueError, match=rf"^DynamicsConfig\.{field} must be "):
        DynamicsConfig(**{field: value})


def test_single_track_wheelbase_must_match_the_vehicle():
    cfg = DynamicsConfig(plant="single_track", single_track=SingleTrackParams())  # 0.3302 m
    with pytest.raises(ValueError, match=r"^DynamicsConfig\.single_track: lf \+ lr"):
        Car(mit_racecar(), cfg)                                                  # 0.325 m
    Car(f1tenth(), cfg)


# -- (a) low speed: the kinematic plant -------------------------------------------------------------------
@pytest.mark.parametrize(("speed", "steering"), [(0.3, 0.34), (0.4, 0.25), (0.45, -0.15), (0.45, 0.0)])
def test_low_speed_matches_the_kinematic_plant(speed, steering):
    """At constant steering below v_switch both plants drive the same rear-axle arc at the same speed."""
    veh = mit_racecar()
    start = CarState(1.0, 2.0, 0.3, speed=speed, steering=steering)
    kin, st = Car(veh, KIN, start), Car(veh, ST, start)
    assert speed / math.cos(kinematic_slip(steering, st.single_track)) < st.single_track.v_switch  # kinematic
    for a, b in zip(_run(kin, steering, speed, 4.0), _run(st, steering, speed, 4.0), strict=True):
        assert (b.x, b.y, b.theta, b.speed, b.steering) == (
            pytest.approx(a.x, abs=1e-9), pytest.approx(a.y, abs=1e-9), pytest.approx(a.theta, abs=1e-9),
            pytest.approx(a.speed, abs=1e-12), pytest.approx(a.steering, abs=1e-12))
        assert b.yaw_rate == pytest.approx(a.yaw_rate, abs=1e-9)
        assert b.slip == pytest.approx(a.slip, abs=1e-12)
    assert abs(b.theta - 0.3) > 0.5 or steering == 0.0  # it really turned


def test_low_speed_from_rest_with_varying_steering():
    """From rest, the servo and speed loop active, steering swept: the paths agree to a fraction of a mm."""
    veh = mit_racecar()
    kin, st = Car(veh, KIN), Car(veh, ST)
    for i in range(160):
        delta = 0.3 * math.sin(0.05 * i)
        a, b = kin.step(delta, 0.45, LIDAR_DT), st.step(delta, 0.45, LIDAR_DT)
        assert math.hypot(b.x - a.x, b.y - a.y) < 2e-4
        assert b.theta == pytest.approx(a.theta, abs=2e-4)
        assert b.speed == pytest.approx(a.speed, abs=1e-3)
    assert a.x > 1.5


# -- (b) steady-state cornering ---------------------------------------------------------------------------
@pytest.mark.parametrize("speed", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("steering", [0.1, -0.2])
def test_steady_state_cornering_matches_the_linear_bicycle(speed, steering):
    """Steady state (a = 0, v and delta constant) of the linear single-track model:

        delta = (L + K_us v^2) r / v,    r = v delta / (L + K_us v^2),
        K_us = m / L (lr / C_af - lf / C_ar)  [rad s^2 / m]

    with the axle cornering stiffnesses [N/rad] of the model's linear tyres F_y = mu C_S F_z alpha at the
    static loads F_zf = m g lr / L, F_zr = m g lf / L:  C_af = mu C_Sf m g lr / L, C_ar = mu C_Sr m g lf / L,
    so that K_us = (1 / C_Sf - 1 / C_Sr) / (mu g). Derivation: with r' = beta' = 0, lf F_yf = lr F_yr and
    F_yf + F_yr = m v r, so F_yf = m v r lr / L, F_yr = m v r lf / L; and alpha_f - alpha_r = delta - L r / v.
    v is the CoG speed (CarState.speed / cos(slip)); the CoG path is a circle of radius v / r.
    """
    veh = mit_racecar()
    car = Car(veh, ST, CarState(0.0, 0.0, 0.0, speed=speed, steering=steering))
    p = car.single_track
    L = p.lf + p.lr
    c_af, c_ar = p.mu * p.C_Sf * p.m * p.g * p.lr / L, p.mu * p.C_Sr * p.m * p.g * p.lf / L
    k_us = p.m / L * (p.lr / c_af - p.lf / c_ar)
    assert k_us == pytest.approx(p.understeer_gradient, rel=1e-12)
    assert k_us > 0.0  # the F1TENTH car understeers (C_Sr > C_Sf)

    tail = _run(car, steering, speed, 3.0)[-40:]  # the last second
    s = tail[-1]
    v_cog = s.speed / math.cos(s.slip)
    r_ss = v_cog * steering / (L + k_us * v_cog ** 2)
    assert s.speed == pytest.approx(speed, rel=1e-9)
    assert all(q.yaw_rate == pytest.approx(r_ss, rel=1e-8) for q in tail)
    # the understeer is visible: well below the neutral-steer yaw rate v delta / L at 2-3 m/s
    assert abs(s.yaw_rate) < abs(v_cog * steering / L) * (1.0 - 0.4 * k_us * speed ** 2 / L)

    # path curvature: circumradius of three CoG points one second apart on the circle
    cog = [(q.x + p.lr * math.cos(q.theta), q.y + p.lr * math.sin(q.theta)) for q in (tail[0], tail[19], tail[-1])]
    (ax, ay), (bx, by), (cx, cy) = cog
    ab, bc, ca = math.dist(cog[0], cog[1]), math.dist(cog[1], cog[2]), math.dist(cog[2], cog[0])
    area2 = abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))
    assert ab * bc * ca / (2.0 * area2) == pytest.approx(v_cog / abs(r_ss), rel=1e-6)


# -- (d) straight line --------------------------------------------------------------------------------------
@pytest.mark.parametrize("heading", [0.0, math.pi / 4])
def test_straight_line_stays_straight(heading):
    car = Car(mit_racecar(), ST, CarState(0.0, 0.0, heading, speed=2.0))
    for s in _run(car, 0.0, 2.0, 5.0):
        assert (s.yaw_rate, s.slip, s.theta, s.speed) == (0.0, 0.0, heading, 2.0)
    assert (s.x, s.y) == (pytest.approx(10.0 * math.cos(heading), abs=1e-9),
                          pytest.approx(10.0 * math.sin(heading), abs=1e-9))


def test_straight_from_rest_through_the_switch():
    car = Car(mit_racecar(), ST, CarState(0.0, 0.0, 0.0))
    states = _run(car, 0.0, 3.0, 2.0)
    assert states[-1].speed == pytest.approx(3.0) and states[-1].x > 3.0
    assert all(s.y == 0.0 and s.theta == 0.0 and s.yaw_rate == 0.0 for s in states)


# -- (e) the derivative -----------------------------------------------------------------------------------
def _gym_st(s, sr, a, p):
    """f1tenth_gym vehicle_dynamics_st (dynamic branch), written out as in the gym / CommonRoad."""
    x, y, d, v, psi, r, b = s
    mu, C_Sf, C_Sr, lf, lr, h, m, I, g = p.mu, p.C_Sf, p.C_Sr, p.lf, p.lr, p.h, p.m, p.I, p.g  # noqa: E741
    return (
        v * math.cos(b + psi), v * math.sin(b + psi), sr, a, r,
        -mu * m / (v * I * (lr + lf)) * (lf ** 2 * C_Sf * (g * lr - a * h) + lr ** 2 * C_Sr * (g * lf + a * h)) * r
        + mu * m / (I * (lr + lf)) * (lr * C_Sr * (g * lf + a * h) - lf * C_Sf * (g * lr - a * h)) * b
        + mu * m / (I * (lr + lf)) * lf * C_Sf * (g * lr - a * h) * d,
        (mu / (v ** 2 * (lr + lf)) * (C_Sr * (g * lf + a * h) * lr - C_Sf * (g * lr - a * h) * lf) - 1) * r
        - mu / (v * (lr + lf)) * (C_Sr * (g * lf + a * h) + C_Sf * (g * lr - a * h)) * b
        + mu / (v * (lr + lf)) * (C_Sf * (g * lr - a * h)) * d,
    )


STATE = (1.0, -0.5, 0.2, 2.0, 0.7, 0.9, -0.03)  # x, y, delta, v, psi, r, beta


@pytest.mark.parametrize("accel", [0.0, 1.5, -3.0])
def test_dynamic_derivative_against_the_gym_expressions(accel):
    p = SingleTrackParams()
    assert derivatives(STATE, 0.4, accel, p) == pytest.approx(_gym_st(STATE, 0.4, accel, p), rel=1e-12, abs=1e-12)


def test_dynamic_derivative_by_hand():
    """One state by hand: delta = 0.2, v = 2, r = 0.9, beta = -0.03, a = 0, F1TENTH numbers."""
    p = SingleTrackParams()
    L = 0.3302
    alpha_f = 0.2 + 0.03 - 0.15875 * 0.9 / 2.0       # 0.15856...
    alpha_r = 0.03 + 0.17145 * 0.9 / 2.0             # 0.10715...
    ayf = 1.0489 * 4.718 * 9.81 * 0.17145 / L * alpha_f   # F_yf / m [m/s^2]
    ayr = 1.0489 * 5.4562 * 9.81 * 0.15875 / L * alpha_r
    f = derivatives(STATE, 0.0, 0.0, p)
    assert f[5] == pytest.approx(3.74 / 0.04712 * (0.15875 * ayf - 0.17145 * ayr), rel=1e-12)
    assert f[6] == pytest.approx((ayf + ayr) / 2.0 - 0.9, rel=1e-12)
    assert f[:5] == pytest.approx((2.0 * math.cos(0.67), 2.0 * math.sin(0.67), 0.0, 0.0, 0.9), rel=1e-12)


def test_kinematic_derivative_against_finite_differences():
    """Below v_switch r and beta follow the kinematic relations; their derivatives are the chain rule's."""
    p = SingleTrackParams()
    L, eps = p.lf + p.lr, 1e-6
    d, v, sr, a = 0.3, 0.3, 1.7, 2.0

    def beta_k(t):
        return math.atan(p.lr * math.tan(d + sr * t) / L)

    def yaw_rate(t):
        return (v + a * t) * math.cos(beta_k(t)) * math.tan(d + sr * t) / L

    s = (0.0, 0.0, d, v, 0.4, yaw_rate(0.0), beta_k(0.0))
    f = derivatives(s, sr, a, p)
    assert f[6] == pytest.approx((beta_k(eps) - beta_k(-eps)) / (2 * eps), rel=1e-8)
    assert f[5] == pytest.approx((yaw_rate(eps) - yaw_rate(-eps)) / (2 * eps), rel=1e-8)
    assert f[4] == pytest.approx(v * math.sin(beta_k(0.0)) / p.lr, rel=1e-12)
    assert f[:2] == pytest.approx((v * math.cos(0.4 + beta_k(0.0)), v * math.sin(0.4 + beta_k(0.0))), rel=1e-12)


def test_rk4_step_against_the_derivative():
    """Central difference of the RK4 step over +-eps reproduces the derivative (dynamic branch)."""
    p, eps = SingleTrackParams(), 1e-5
    fwd, bwd = rk4_step(STATE, 0.4, 1.5, eps, p), rk4_step(STATE, 0.4, 1.5, -eps, p)
    fd = [(u - w) / (2 * eps) for u, w in zip(fwd, bwd, strict=True)]
    assert fd == pytest.approx(derivatives(STATE, 0.4, 1.5, p), rel=1e-6, abs=1e-6)


def test_rk4_substeps_keep_a_low_switch_speed_stable():
    p = dataclasses.replace(SingleTrackParams(), v_switch=0.05)
    assert p.substeps(0.005) > 1 and SingleTrackParams().substeps(0.005) == 1
    car = Car(f1tenth(), DynamicsConfig(plant="single_track", single_track=p))
    s = _run(car, 0.3, 2.0, 2.0)[-1]
    assert math.isfinite(s.yaw_rate) and abs(s.slip) < 0.2 and s.speed == pytest.approx(2.0)


# -- reset ---------------------------------------------------------------------------------------------------
def test_reset_starts_at_speed_without_a_jolt():
    """A CarState without yaw_rate / slip starts from the kinematic relations: no jump, only the small
    approach to the dynamic steady state (at 2 m/s, delta = 0.2)."""
    veh = mit_racecar()
    car = Car(veh, ST, CarState(0.0, 0.0, 0.0, speed=2.0, steering=0.2))
    s0 = car.state
    assert s0.yaw_rate == pytest.approx(2.0 * math.tan(0.2) / veh.wheelbase)
    assert s0.slip == pytest.approx(kinematic_slip(0.2, car.single_track))
    states = _run(car, 0.2, 2.0, 1.0)
    assert all(abs(q.yaw_rate - s0.yaw_rate) < 0.08 * s0.yaw_rate for q in states)
    assert all(q.speed == pytest.approx(2.0, abs=1e-3) for q in states)


def test_reset_with_a_full_state_restores_it():
    veh = mit_racecar()
    a = Car(veh, ST, CarState(0.0, 0.0, 0.0))
    _run(a, 0.25, 2.5, 1.5)
    b = Car(veh, ST, a.state)
    for _ in range(20):
        sb, sa = b.step(-0.1, 2.0, LIDAR_DT), a.step(-0.1, 2.0, LIDAR_DT)
        assert dataclasses.astuple(sb) == pytest.approx(dataclasses.astuple(sa), rel=1e-9, abs=1e-10)
