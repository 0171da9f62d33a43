"""Kinematic bicycle model, rear-axle reference.

State   s = (x [m], y [m], theta [rad])   pose of the rear-axle centre
Input   u = (v [m/s], delta [rad])        rear-axle speed and front steering angle

Continuous dynamics (no slip):

    x'     = v cos(theta)
    y'     = v sin(theta)
    theta' = v tan(delta) / L             (L = wheelbase [m])

With v and delta constant over a step dt the path is a circular arc of radius
R = L / tan(delta) (a straight line when delta = 0), which `arc_step` integrates
exactly (`arc_step_xy`: the same on scalars):

    kappa = tan(delta) / L,   dtheta = v kappa dt
    x+ = x + (sin(theta + dtheta) - sin(theta)) / kappa
    y+ = y - (cos(theta + dtheta) - cos(theta)) / kappa

`rk4_step` is the classical Runge-Kutta integrator of the same ODE, used as a
cross-check and by generic code.
"""

from __future__ import annotations

import math

import numpy as np

# Below this |kappa dt v| the arc formula is replaced by its 2nd-order series
# to avoid 0/0 (straight-line limit).
_SMALL_TURN = 1e-9


def derivatives(state: np.ndarray, v: float, delta: float, wheelbase: float) -> np.ndarray:
    """Continuous-time state derivative (x', y', theta') [m/s, m/s, rad/s]."""
    theta = state[2]
    return np.array([v * math.cos(theta), v * math.sin(theta), v * math.tan(delta) / wheelbase])


def arc_step_xy(x: float, y: float, theta: float, v: float, delta: float, dt: float,
                wheelbase: float) -> tuple[float, float, float]:
    """`arc_step` on scalars: (x, y, theta) after dt [s] at constant v [m/s] and delta [rad] (no array)."""
    kappa = math.tan(delta) / wheelbase
    dtheta = v * kappa * dt
    if abs(dtheta) < _SMALL_TURN:
        # chord of a nearly straight arc: heading at the midpoint
        mid = theta + 0.5 * dtheta
        ds = v * dt
        return x + ds * math.cos(mid), y + ds * math.sin(mid), theta + dtheta
    return (x + (math.sin(theta + dtheta) - math.sin(theta)) / kappa,
            y - (math.cos(theta + dtheta) - math.cos(theta)) / kappa,
            theta + dtheta)


def arc_step(state: np.ndarray, v: float, delta: float, dt: float, wheelbase: float) -> np.ndarray:
    """Exact integration over dt [s] at constant speed v [m/s] and steering delta [rad]."""
    return np.array(arc_step_xy(float(state[0]), float(state[1]), float(state[2]), v, delta, dt, wheelbase))


def rk4_step(state: np.ndarray, v: float, delta: float, dt: float, wheelbase: float) -> np.ndarray:
    """Classical 4th-order Runge-Kutta step of the same dynamics."""
    s = np.asarray(state, dtype=float)
    k1 = derivatives(s, v, delta, wheelbase)
    k2 = derivatives(s + 0.5 * dt * k1, v, delta, wheelbase)
    k3 = derivatives(s + 0.5 * dt * k2, v, delta, wheelbase)
    k4 = derivatives(s + dt * k3, v, delta, wheelbase)
    return s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def turning_radius(delta: float, wheelbase: float) -> float:
    """Radius of the rear-axle path at steering delta [rad]: L / tan(delta) [m] (inf if straight)."""
    t = math.tan(delta)
    return math.inf if t == 0.0 else wheelbase / abs(t)


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
