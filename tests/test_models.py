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
