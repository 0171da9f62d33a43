"""Car dynamics against hand-computed arcs; actuator limits, lag and latency; collision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_wall.models import VehicleParams
from mpc_wall.sim.collision import Footprint, footprint_corners
from mpc_wall.sim.dynamics import Car, CarState, DynamicsConfig
from mpc_wall.sim.occupancy import OccupancyMap
from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld

IDEAL = VehicleParams(steering_time_constant=0.0, max_steering_rate=1e6, max_accel=1e6, max_decel=1e6)
NO_DELAY = DynamicsConfig(latency=0.0)


def test_constant_arc_matches_circle():
    delta, v, T = 0.25, 1.2, 1.7
    car = Car(IDEAL, NO_DELAY, CarState(1.0, -2.0, 0.3, speed=v, steering=delta))
    for _ in range(10):
        st = car.step(delta, v, T / 10)
    R = IDEAL.wheelbase / math.tan(delta)
    dth = v * T / R
    # centre of the circle is R to the left of the start heading
    cx, cy = 1.0 - R * math.sin(0.3), -2.0 + R * math.cos(0.3)
    ex, ey = cx + R * math.sin(0.3 + dth), cy - R * math.cos(0.3 + dth)
    assert (st.x, st.y, st.theta) == (pytest.approx(ex, abs=1e-9), pytest.approx(ey, abs=1e-9),
                                      pytest.approx(0.3 + dth, abs=1e-12))


def test_straight_line():
    car = Car(IDEAL, NO_DELAY, CarState(0.0, 0.0, math.pi / 4, speed=2.0))
    st = car.step(0.0, 2.0, 0.5)
    assert (st.x, st.y) == (pytest.approx(math.sqrt(0.5)), pytest.approx(math.sqrt(0.5)))


def test_steering_rate_limit():
    veh = VehicleParams(steering_time_constant=0.0, max_steering_rate=2.0)
    car = Car(veh, NO_DELAY, CarState(0.0, 0.0, 0.0))
    assert car.step(0.34, 0.0, 0.05).steering == pytest.approx(0.1)
    assert car.step(0.34, 0.0, 0.05).steering == pytest.approx(0.2)
    assert car.step(0.34, 0.0, 0.5).steering == pytest.approx(0.34)  # clipped at the limit
    assert car.step(5.0, 0.0, 0.5).steering == pytest.approx(0.34)   # commands are clipped too


def test_first_order_lag():
    tau = 0.05
    veh = VehicleParams(steering_time_constant=tau, max_steering_rate=1e6)
    car = Car(veh, DynamicsConfig(latency=0.0, physics_dt=0.001), CarState(0.0, 0.0, 0.0))
    st = car.step(0.2, 0.0, 0.05)
    assert st.steering == pytest.approx(0.2 * (1 - math.exp(-1.0)), rel=1e-9)


def test_latency_and_accel_limit():
    veh = VehicleParams(max_accel=3.0)
    car = Car(veh, DynamicsConfig(latency=0.05, physics_dt=0.005), CarState(0.0, 0.0, 0.0))
    assert car.step(0.0, 2.0, 0.05).speed == 0.0            # not applied yet
    assert car.step(None, None, 0.1).speed == pytest.approx(0.3)  # 0.1 s at 3 m/s^2
    assert car.step(None, None, 1.0).speed == pytest.approx(2.0)


@pytest.mark.parametrize(("field", "value"), [
    ("latency", -0.1), ("latency", math.nan), ("latency", math.inf), ("latency", True), ("latency", "0.02"),
    ("physics_dt", 0.0), ("physics_dt", -0.005), ("physics_dt", math.nan), ("physics_dt", None),
    ("steering_lag", 1),
])
def test_dynamics_config_validation(field, value):
    with pytest.raises(ValueError, match=rf"^DynamicsConfig\.{field} must be "):
        DynamicsConfig(**{field: value})


def test_dynamics_config_accepts_its_boundaries():
    cfg = DynamicsConfig(latency=0.0, physics_dt=1e-6, steering_lag=False)
    assert (cfg.latency, cfg.physics_dt, cfg.steering_lag) == (0.0, 1e-6, False)


# -- collision --------------------------------------------------------------------
VEH = VehicleParams()  # body x in [-0.10, 0.45], |y| <= 0.15


def _clear(segments, pose=(0.0, 0.0, 0.0), t=0.0, movers=()):
    return Footprint(VEH).clearance(np.array(pose), Scene(SegmentWorld(np.array(segments)), movers), t)


def test_footprint_corners():
    c = footprint_corners(np.array([1.0, 1.0, math.pi / 2]), VEH)
    np.testing.assert_allclose(c[0], [1.15, 0.9])
    np.testing.assert_allclose(c[2], [0.85, 1.45])


def test_clearance_and_collision_segments():
    assert _clear([[-1, 0.5, 1, 0.5]]) == pytest.approx(0.35)            # wall beside the body
    assert _clear([[0.75, -1, 0.75, 1]]) == pytest.approx(0.30)          # wall ahead of the bumper
    assert _clear([[1.0, 1.0, 2.0, 2.0]]) == pytest.approx(math.hypot(0.55, 0.85))  # corner to an end point
    assert _clear([[0.2, -1, 0.2, 1]]) == 0.0                            # crosses the body
    assert _clear([[0.0, -0.05, 0.1, 0.05]]) == 0.0                      # entirely inside
    assert _clear([[-1, 0.3, 1, 0.3]], pose=(0, 0, math.pi / 2)) == 0.0  # rotated into the wall


def test_moving_box_collision():
    person = MovingBox(path=((0.0, 2.0, 0.0), (1.0, 0.2, 0.0)), size=(0.4, 0.4))
    far = [[-50, 5, -49, 5]]
    assert _clear(far, movers=(person,), t=0.0) == pytest.approx(1.35)
    assert _clear(far, movers=(person,), t=0.9) == 0.0
    assert _clear(far, movers=(person,), t=2.0) > 40.0  # gone: only the far wall is left


def test_collision_grid():
    res = 0.05
    occ = np.zeros((100, 100), dtype=bool)
    occ[:, 60:] = True  # x >= 3.0 occupied
    scene = Scene(OccupancyMap(occ, res, (0.0, 0.0, 0.0)))
    fp = Footprint(VEH)
    assert fp.clearance(np.array([2.0, 2.5, 0.0]), scene, 0.0) == pytest.approx(0.55, abs=res)
    assert fp.collides(np.array([2.7, 2.5, 0.0]), scene, 0.0)
    assert fp.collides(np.array([-1.0, 2.5, 0.0]), scene, 0.0)  # outside the map
