"""The simulated car: a plant (kinematic bicycle or dynamic single-track) with actuator limits and latency.

State (rear-axle frame, see models.bicycle): x, y [m], theta [rad], speed v [m/s],
actual steering angle delta [rad]. Input: a command (delta_c [rad], v_c [m/s]).
The actuator model below is the same for both plants (DynamicsConfig.plant).

* Latency: a command issued at t takes effect at t + latency [s] (a FIFO queue,
  resolved on the physics sub-step grid).
* Steering (per sub-step h [s]): first-order servo lag towards the clipped
  command, delta* = delta_c + (delta - delta_c) exp(-h / tau)  (tau =
  vehicle.steering_time_constant; tau = 0: delta* = delta_c), then the slew
  limit |delta+ - delta| <= max_steering_rate h.
* Speed (models.drive, the model the follower's speed estimate assumes):
  v+ = v + clip(v_c - v, -max_decel h, max_accel h), -max_speed <= v <= max_speed (negative: backing
  up; the VESC's speed limits are symmetric by default). Backwards (v < 0, or at rest towards a reverse
  command) the limits are mirrored: speeding up backwards at max_accel, braking at max_decel.
* Pose: models.bicycle.arc_step_xy (arc_step on scalars), the exact circular arc for the sub-step with v
  and delta held at their sub-step means (exact when they are constant).

One LiDAR period dt is split into ceil(dt / physics_dt) equal sub-steps.

plant = "single_track": models.single_track (the CommonRoad ST model of f1tenth_gym; kinematic below
v_switch) replaces the arc. Per sub-step the servo output above gives the steering rate
sr = (delta+ - delta) / h (so delta follows the servo exactly) and the speed loop gives the longitudinal
acceleration a = clip((v_c - speed) / h, -max_decel, max_accel); (sr, a) are held over the RK4 sub-step.
The ST state lives at the CoG; CarState stays in the rear-axle frame:
  x, y = CoG - lr (cos theta, sin theta),  speed = v_cog cos(beta)  (the forward speed: the body-x velocity,
  the same at every point of the centre line, i.e. the rear axle's forward speed; in the kinematic regime the
  rear axle's speed, as for the kinematic plant),  yaw_rate = r,  slip = beta (at the CoG).
The speed loop thus acts on the forward speed (what wheel odometry measures and the controller's rear-axle
model means), with |speed| <= max_speed (backwards: the kinematic branch); as the ST model's v' = a is the CoG speed's, it reaches v_c in
one sub-step only up to a factor cos(beta), and converges at once. At constant steering in the kinematic regime
the two plants coincide (the same rear-axle arc at the same speed).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.models.bicycle import arc_step_xy
from mpc_wall.models.drive import speed_after, speed_limits
from mpc_wall.models.single_track import SingleTrackParams, rk4_scalars, single_track_params
from mpc_wall.models.validation import require_number

PLANTS = ("kinematic", "single_track")


@dataclass(frozen=True)
class DynamicsConfig:
    """Actuator and integration settings.

    Attributes:
        latency: command -> actuator delay [s] (>= 0).
        physics_dt: largest integration sub-step [s] (> 0).
        steering_lag: apply vehicle.steering_time_constant (False = ideal servo, rate limit only).
        plant: "kinematic" (kinematic bicycle, exact arcs) or "single_track" (dynamic CommonRoad ST model).
        single_track: parameters of the single-track plant (None = models.single_track.single_track_params
            of the vehicle; lf + lr must equal vehicle.wheelbase).
    """

    latency: float = 0.02
    physics_dt: float = 0.005
    steering_lag: bool = True
    plant: str = "kinematic"
    single_track: SingleTrackParams | None = None

    def __post_init__(self) -> None:
        require_number("DynamicsConfig", "latency", self.latency, minimum=0.0)
        require_number("DynamicsConfig", "physics_dt", self.physics_dt, minimum=0.0, strict=True)
        if not isinstance(self.steering_lag, bool):
            raise ValueError(f"DynamicsConfig.steering_lag must be a bool, got {self.steering_lag!r}")
        if not isinstance(self.plant, str) or self.plant not in PLANTS:
            raise ValueError(f"DynamicsConfig.plant must be one of {PLANTS}, got {self.plant!r}")
        if self.single_track is not None and not isinstance(self.single_track, SingleTrackParams):
            raise ValueError("DynamicsConfig.single_track must be a SingleTrackParams or None, "
                             f"got {self.single_track!r}")


@dataclass(frozen=True)
class CarState:
    """Ground truth of the car.

    Attributes:
        x, y: rear-axle centre [m]. theta: heading [rad].
        speed: forward speed [m/s]. steering: actual front-wheel angle [rad].
        t: time [s].
        yaw_rate: theta' [rad/s]; slip: slip angle of the CoG velocity [rad]. Car.state always fills both
            (kinematic plant: v tan(delta) / L and atan(lr tan(delta) / L)); None (the default) tells
            Car.reset to start them from these kinematic relations.
    """

    x: float
    y: float
    theta: float
    speed: float = 0.0
    steering: float = 0.0
    t: float = 0.0
    yaw_rate: float | None = None
    slip: float | None = None

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta])


class Car:
    """The plant (one verb: `step`)."""

    def __init__(self, vehicle: VehicleParams, config: DynamicsConfig | None = None,
                 state: CarState | None = None) -> None:
        self.vehicle = vehicle
        self.config = config if config is not None else DynamicsConfig()
        st = self.config.single_track if self.config.single_track is not None else single_track_params(vehicle)
        if self.config.plant == "single_track" and abs(st.wheelbase - vehicle.wheelbase) > 1e-9:
            raise ValueError(f"DynamicsConfig.single_track: lf + lr = {st.wheelbase!r} must equal "
                             f"vehicle.wheelbase = {vehicle.wheelbase!r}")
        self.single_track = st
        self._dynamic = self.config.plant == "single_track"
        self.reset(state if state is not None else CarState(0.0, 0.0, 0.0))

    def reset(self, state: CarState) -> None:
        """Start from a state; the single-track plant takes yaw_rate / slip from it, or (None) kinematic ones."""
        self._x, self._y, self._th = float(state.x), float(state.y), float(state.theta)
        self._v = float(state.speed)
        self._delta = float(state.steering)
        self._t = float(state.t)
        self._target = (self._delta, self._v)
        self._queue: deque[tuple[float, float, float]] = deque()
        if self._dynamic:
            st, L = self.single_track, self.vehicle.wheelbase
            b = float(state.slip) if state.slip is not None else math.atan(st.lr * math.tan(self._delta) / L)
            r = float(state.yaw_rate) if state.yaw_rate is not None else self._v * math.tan(self._delta) / L
            # ST state at the CoG: (x, y, delta, v_cog, psi, r, beta); speed = v_cog cos(beta)
            self._st = (self._x + st.lr * math.cos(self._th), self._y + st.lr * math.sin(self._th),
                        self._delta, self._v / math.cos(b), self._th, r, b)

    @property
    def state(self) -> CarState:
        if self._dynamic:
            x, y, d, v, psi, r, b = self._st
            lr = self.single_track.lr
            return CarState(x - lr * math.cos(psi), y - lr * math.sin(psi), psi, v * math.cos(b), d, self._t,
                            r, b)
        tan_d = math.tan(self._delta)
        L = self.vehicle.wheelbase
        return CarState(self._x, self._y, self._th, self._v, self._delta, self._t,
                        self._v * tan_d / L, math.atan(self.single_track.lr * tan_d / L))

    def step(self, steering: float | None, speed: float | None, dt: float) -> CarState:
        """Issue a command (steering [rad], speed [m/s]; None = none) now and advance dt [s]."""
        if self._dynamic:
            return self._step_single_track(steering, speed, dt)
        veh, cfg = self.vehicle, self.config
        if steering is not None and speed is not None:
            delta_c = max(-veh.max_steering_angle, min(veh.max_steering_angle, float(steering)))
            v_c = max(-veh.max_speed, min(veh.max_speed, float(speed)))
            self._queue.append((self._t + cfg.latency, delta_c, v_c))
        n = max(1, math.ceil(dt / cfg.physics_dt - 1e-9))
        h = dt / n
        tau = veh.steering_time_constant if cfg.steering_lag else 0.0
        lag = math.exp(-h / tau) if tau > 0.0 else 0.0
        max_dd = veh.max_steering_rate * h
        wheelbase = veh.wheelbase
        queue = self._queue
        x, y, th, v, delta, t = self._x, self._y, self._th, self._v, self._delta, self._t
        dc, vc = self._target
        for _ in range(n):
            while queue and queue[0][0] <= t + 1e-9:
                _, dc, vc = queue.popleft()
            d_star = dc + (delta - dc) * lag
            d_new = delta + max(-max_dd, min(max_dd, d_star - delta))
            v_new = speed_after(v, vc, h, veh)
            x, y, th = arc_step_xy(x, y, th, 0.5 * (v + v_new), 0.5 * (delta + d_new), h, wheelbase)
            delta, v = d_new, v_new
            t += h
        self._target = (dc, vc)
        self._x, self._y, self._th, self._v, self._delta, self._t = x, y, th, v, delta, t
        return self.state

    def _step_single_track(self, steering: float | None, speed: float | None, dt: float) -> CarState:
        """`step` of the single-track plant: the same actuator model, models.single_track RK4 for the motion."""
        veh, cfg = self.vehicle, self.config
        if steering is not None and speed is not None:
            delta_c = max(-veh.max_steering_angle, min(veh.max_steering_angle, float(steering)))
            v_c = max(-veh.max_speed, min(veh.max_speed, float(speed)))
            self._queue.append((self._t + cfg.latency, delta_c, v_c))
        n = max(1, math.ceil(dt / cfg.physics_dt - 1e-9))
        h = dt / n
        tau = veh.steering_time_constant if cfg.steering_lag else 0.0
        lag = math.exp(-h / tau) if tau > 0.0 else 0.0
        max_dd = veh.max_steering_rate * h
        v_max = veh.max_speed
        st = self.single_track
        k, n_rk = st.coefficients, st.substeps(h)
        queue = self._queue
        x, y, delta, v, psi, r, b = self._st
        t = self._t
        dc, vc = self._target
        for _ in range(n):
            while queue and queue[0][0] <= t + 1e-9:
                _, dc, vc = queue.popleft()
            d_star = dc + (delta - dc) * lag
            d_new = delta + max(-max_dd, min(max_dd, d_star - delta))
            a_lo, a_hi = speed_limits(v, vc, veh)
            a = max(a_lo, min(a_hi, (vc - v * math.cos(b)) / h))
            x, y, _, v, psi, r, b = rk4_scalars(k, n_rk, x, y, delta, v, psi, r, b, (d_new - delta) / h, a, h)
            delta = d_new
            cb = math.cos(b)
            if abs(v) < 1e-9:  # stopped (the speed loop's residual v (1 - cos(beta)) would decay to denormals)
                v, r = 0.0, 0.0
            elif abs(v * cb) > v_max:
                v = math.copysign(v_max / cb, v)
            t += h
        self._target = (dc, vc)
        self._st = (x, y, delta, v, psi, r, b)
        self._t = t
        return self.state
