"""The simulated car: kinematic bicycle with actuator limits and control latency.

State (rear-axle frame, see models.bicycle): x, y [m], theta [rad], speed v [m/s],
actual steering angle delta [rad]. Input: a command (delta_c [rad], v_c [m/s]).

* Latency: a command issued at t takes effect at t + latency [s] (a FIFO queue,
  resolved on the physics sub-step grid).
* Steering (per sub-step h [s]): first-order servo lag towards the clipped
  command, delta* = delta_c + (delta - delta_c) exp(-h / tau)  (tau =
  vehicle.steering_time_constant; tau = 0: delta* = delta_c), then the slew
  limit |delta+ - delta| <= max_steering_rate h.
* Speed: v+ = v + clip(v_c - v, -max_decel h, max_accel h), 0 <= v <= max_speed.
* Pose: models.bicycle.arc_step_xy (arc_step on scalars), the exact circular arc for the sub-step with v
  and delta held at their sub-step means (exact when they are constant).

One LiDAR period dt is split into ceil(dt / physics_dt) equal sub-steps.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.models.bicycle import arc_step_xy
from mpc_wall.models.validation import require_number


@dataclass(frozen=True)
class DynamicsConfig:
    """Actuator and integration settings.

    Attributes:
        latency: command -> actuator delay [s] (>= 0).
        physics_dt: largest integration sub-step [s] (> 0).
        steering_lag: apply vehicle.steering_time_constant (False = ideal servo, rate limit only).
    """

    latency: float = 0.02
    physics_dt: float = 0.005
    steering_lag: bool = True

    def __post_init__(self) -> None:
        require_number("DynamicsConfig", "latency", self.latency, minimum=0.0)
        require_number("DynamicsConfig", "physics_dt", self.physics_dt, minimum=0.0, strict=True)
        if not isinstance(self.steering_lag, bool):
            raise ValueError(f"DynamicsConfig.steering_lag must be a bool, got {self.steering_lag!r}")


@dataclass(frozen=True)
class CarState:
    """Ground truth of the car.

    Attributes:
        x, y: rear-axle centre [m]. theta: heading [rad].
        speed: forward speed [m/s]. steering: actual front-wheel angle [rad].
        t: time [s].
    """

    x: float
    y: float
    theta: float
    speed: float = 0.0
    steering: float = 0.0
    t: float = 0.0

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta])


class Car:
    """The plant (one verb: `step`)."""

    def __init__(self, vehicle: VehicleParams, config: DynamicsConfig | None = None,
                 state: CarState | None = None) -> None:
        self.vehicle = vehicle
        self.config = config if config is not None else DynamicsConfig()
        self.reset(state if state is not None else CarState(0.0, 0.0, 0.0))

    def reset(self, state: CarState) -> None:
        self._x, self._y, self._th = float(state.x), float(state.y), float(state.theta)
        self._v = float(state.speed)
        self._delta = float(state.steering)
        self._t = float(state.t)
        self._target = (self._delta, self._v)
        self._queue: deque[tuple[float, float, float]] = deque()

    @property
    def state(self) -> CarState:
        return CarState(self._x, self._y, self._th, self._v, self._delta, self._t)

    def step(self, steering: float | None, speed: float | None, dt: float) -> CarState:
        """Issue a command (steering [rad], speed [m/s]; None = none) now and advance dt [s]."""
        veh, cfg = self.vehicle, self.config
        if steering is not None and speed is not None:
            delta_c = max(-veh.max_steering_angle, min(veh.max_steering_angle, float(steering)))
            v_c = max(0.0, min(veh.max_speed, float(speed)))
            self._queue.append((self._t + cfg.latency, delta_c, v_c))
        n = max(1, math.ceil(dt / cfg.physics_dt - 1e-9))
        h = dt / n
        tau = veh.steering_time_constant if cfg.steering_lag else 0.0
        lag = math.exp(-h / tau) if tau > 0.0 else 0.0
        max_dd = veh.max_steering_rate * h
        dv_lo, dv_hi = -veh.max_decel * h, veh.max_accel * h
        v_max, wheelbase = veh.max_speed, veh.wheelbase
        queue = self._queue
        x, y, th, v, delta, t = self._x, self._y, self._th, self._v, self._delta, self._t
        dc, vc = self._target
        for _ in range(n):
            while queue and queue[0][0] <= t + 1e-9:
                _, dc, vc = queue.popleft()
            d_star = dc + (delta - dc) * lag
            d_new = delta + max(-max_dd, min(max_dd, d_star - delta))
            v_new = v + max(dv_lo, min(dv_hi, vc - v))
            v_new = max(0.0, min(v_max, v_new))
            x, y, th = arc_step_xy(x, y, th, 0.5 * (v + v_new), 0.5 * (delta + d_new), h, wheelbase)
            delta, v = d_new, v_new
            t += h
        self._target = (dc, vc)
        self._x, self._y, self._th, self._v, self._delta, self._t = x, y, th, v, delta, t
        return self.state
