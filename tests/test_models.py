import math

import numpy as np
import pytest

from mpc_wall.models import VehicleParams, arc_step, f1tenth, mit_racecar, preset, rk4_step, turning_radius


def test_presets_match_published_values():
    mit = mit_racecar()
    assert (mit.wheelbase, mit.max_steering_angle, mit.max_steering_rate, mit.max_speed) == (0.325, 0.34, 3.2, 4.0)
    assert (mit.lidar_x, mit.width, mit.length) == (0.275, 0.30, 0.55)
    f1 = f1tenth()
    assert (f1.wheelbase, f1.max_steering_angle, f1.width, f1.length) == (0.3302, 0.4189, 0.31, 0.58)
    assert preset("f1tenth") == f1
    with pytest.raises(ValueError, match="unknown vehicle preset"):
        preset("go-kart")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("wheelbase", 0.0, "wheelbase"),
        ("wheelbase", -1.0, "wheelbase"),
        ("max_steering_angle", math.nan, "max_steering_angle"),
        ("max_steering_angle", 1.6, "max_steering_angle"),
        ("max_speed", math.inf, "max_speed"),
        ("width", "wide", "width"),
        ("rear_overhang", 1.0, "rear_overhang"),
        ("steering_time_constant", -0.1, "steering_time_constant"),
        ("lidar_x", True, "lidar_x"),
    ],
)
def test_bad_vehicle_params_rejected(field, value, match):
    with pytest.raises(ValueError, match=match):
        VehicleParams(**{field: value})


def test_vehicle_params_frozen():
    p = VehicleParams()
    with pytest.raises(AttributeError):
        p.wheelbase = 1.0  # type: ignore[misc]


def test_straight_line_hand_computed():
    s = arc_step(np.array([1.0, 2.0, math.pi / 4]), 2.0, 0.0, 0.5, 0.325)
    assert s == pytest.approx([1.0 + math.sqrt(0.5), 2.0 + math.sqrt(0.5), math.pi / 4])


def test_quarter_circle_hand_computed():
    L, delta, v = 0.325, 0.3, 1.5
    R = L / math.tan(delta)
    dt = (math.pi / 2) * R / v  # a quarter turn
    s = arc_step(np.zeros(3), v, delta, dt, L)
    assert s == pytest.approx([R, R, math.pi / 2], abs=1e-12)
    s_right = arc_step(np.zeros(3), v, -delta, dt, L)
    assert s_right == pytest.approx([R, -R, -math.pi / 2], abs=1e-12)
    assert turning_radius(delta, L) == pytest.approx(R)


@pytest.mark.parametrize("integrator", [arc_step, rk4_step])
def test_full_circle_closes_with_radius_L_over_tan_delta(integrator):
    L, delta, v = 0.325, 0.34, 2.0
    R = L / math.tan(delta)
    steps = 400
    dt = 2 * math.pi * R / v / steps
    s = np.zeros(3)
    pts = []
    for _ in range(steps):
        s = integrator(s, v, delta, dt, L)
        pts.append(s[:2].copy())
    pts = np.array(pts)
    assert s[:2] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert s[2] == pytest.approx(2 * math.pi, abs=1e-6)
    # every point on the circle centred at (0, R)
    assert np.hypot(pts[:, 0], pts[:, 1] - R) == pytest.approx(np.full(steps, R), abs=1e-6)


def test_rk4_matches_exact_arc():
    s0 = np.array([0.3, -0.2, 0.7])
    a = arc_step(s0, 3.0, -0.25, 0.05, 0.325)
    b = rk4_step(s0, 3.0, -0.25, 0.05, 0.325)
    assert a == pytest.approx(b, abs=1e-8)


# -- the drive's speed loop (models.drive) ------------------------------------------------
def test_drive_speed_limits_speed_up_at_max_accel_and_brake_at_max_decel_either_way():
    from mpc_wall.models.drive import speed_after, speed_limits

    veh = mit_racecar()  # max_accel 3, max_decel 4 [m/s^2]
    assert speed_limits(1.0, 2.0, veh) == (-4.0, 3.0)
    assert speed_limits(-1.0, -2.0, veh) == (-3.0, 4.0)   # backwards: speeding up (more negative) at max_accel
    assert speed_limits(0.0, -1.0, veh) == (-3.0, 4.0)    # at rest towards a reverse command
    assert speed_after(1.0, 2.0, 0.1, veh) == pytest.approx(1.3)
    assert speed_after(1.0, 0.0, 0.1, veh) == pytest.approx(0.6)
    assert speed_after(-1.0, 0.0, 0.1, veh) == pytest.approx(-0.6)  # braking backwards at max_decel
    assert speed_after(1.0, 1.05, 0.1, veh) == pytest.approx(1.05)  # reaches the command, no overshoot
    assert speed_after(3.9, 10.0, 1.0, veh) == veh.max_speed


def test_drive_queue_applies_each_command_latency_after_it_was_issued():
    from mpc_wall.models.drive import DriveQueue

    veh = mit_racecar()
    q = DriveQueue(0.02)
    q.issue(2.0)
    v = q.advance(0.0, 0.025, veh)  # 0.02 s of the old command (rest), then 0.005 s at max_accel
    assert v == pytest.approx(3.0 * 0.005)
    q.issue(0.0)
    v = q.advance(v, 0.025, veh)  # 0.02 s more speeding up, then braking for 0.005 s
    assert v == pytest.approx(max(0.0, 3.0 * 0.025 - 4.0 * 0.005))
    # two commands issued within one span (a span longer than the latency): each acts its share
    q = DriveQueue(0.02)
    q.issue(1.0)
    v = q.advance(0.0, 0.01, veh)  # not acting yet
    assert v == 0.0
    q.issue(0.5)
    v = q.advance(v, 0.3, veh)  # 1.0 acts over [0.02, 0.03], 0.5 from 0.03 (reached by then)
    assert v == pytest.approx(0.5)
    assert q.acting == 0.5
    q.reset()
    assert q.acting == 0.0 and q.advance(0.0, 1.0, veh) == 0.0
    z = DriveQueue(0.0)  # no latency: acts at once
    z.issue(1.0)
    assert z.advance(0.0, 0.1, veh) == pytest.approx(0.3)
    assert z.advance(0.3, math.nan, veh) == 0.3  # a span that is not a number: no motion
    for bad in (-0.01, math.nan, "x", True):
        with pytest.raises(ValueError):
            DriveQueue(bad)
    for bad in (math.nan, math.inf, "x", True, None, 10**400):
        with pytest.raises(ValueError):
            z.issue(bad)
    assert z.acting == 1.0  # a bad command changes nothing
    z.issue(np.float32(0.5))  # numpy's reals are speeds (a law's output computed from float32 LaserScan ranges)
    assert z.acting == 0.5 and type(z.acting) is float


def test_a_copied_drive_queue_is_its_own():
    """copy_from takes the pending commands by value: the two queues then advance apart."""
    from mpc_wall.models.drive import DriveQueue

    veh = mit_racecar()
    a = DriveQueue(0.06)
    for cmd in (1.0, 2.0):
        a.issue(cmd)
        a.advance(0.0, 0.025, veh)
    b = DriveQueue(0.06)
    b.copy_from(a)
    va = a.advance(0.0, 0.05, veh)   # the 1.0 command acts from 0.01 s, the 2.0 one from 0.035 s
    assert va == pytest.approx(3.0 * 0.04)
    vb = b.advance(0.0, 0.05, veh)   # untouched by a's advance
    assert vb == va
    # a shorter latency: a command issued now is due before the ones still in flight, and supersedes them
    c = DriveQueue(0.06)
    c.issue(0.0)
    c.advance(2.0, 0.025, veh)  # (2.0 m/s acting; the stop 0.035 s from acting)
    d = DriveQueue(0.01)
    d.copy_from(c)
    d.acting = 2.0
    d.issue(1.0)
    v = d.advance(2.0, 0.5, veh)  # 1.0 acts from 0.01 s; the stop, issued before it, never does (the car
    assert d.acting == 1.0         # settles at 1 m/s, not at rest)
    assert v == pytest.approx(1.0)


@pytest.mark.parametrize("latency", [0.0, 0.02, 0.06])
def test_drive_queue_reproduces_the_simulated_drive(latency):
    """Oracle: the simulated car (sim.dynamics, its own FIFO on the physics sub-steps) with the same latency and
    commands reaches the same speeds at every scan (forwards: across zero the simulator's 5 ms sub-steps and
    speed_after's one span each approximate the switch from braking to speeding up)."""
    from mpc_wall.models.drive import DriveQueue
    from mpc_wall.sim.dynamics import Car, CarState, DynamicsConfig

    veh = mit_racecar()
    car = Car(veh, DynamicsConfig(latency=latency))
    car.reset(CarState(0.0, 0.0, 0.0, speed=0.0, steering=0.0))
    q = DriveQueue(latency)
    rng = np.random.default_rng(3)
    v = 0.0
    for _ in range(200):
        cmd = float(rng.choice([0.0, 0.5, 2.0, 3.5]))
        car.step(0.0, cmd, 0.025)
        q.issue(cmd)
        v = q.advance(v, 0.025, veh)
        assert v == pytest.approx(car.state.speed, abs=1e-9)
