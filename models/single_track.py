"""Dynamic single-track ("bicycle") model: the CommonRoad ST model, as f1tenth_gym simulates it.

Sources: M. Althoff, M. Koschi, S. Manzinger, "CommonRoad: Vehicle Models", TU Munich (the ST model, sec. 6 of
vehicleModels_commonRoad.pdf; gitlab.lrz.de/tum-cps/commonroad-vehicle-models, vehicle_dynamics_st.py and
vehicle_dynamics_ks_cog.py) and f1tenth_gym `vehicle_dynamics_st` (gym/f110_gym/envs/dynamic_models.py), whose
F1TENTH parameters are the defaults of `SingleTrackParams`.

Reference point: the centre of gravity (CoG), lr ahead of the rear axle and lf behind the front axle
(lf + lr = L, the wheelbase). The rest of the package uses the rear-axle frame; the
conversion is  CoG = rear axle + lr (cos psi, sin psi)  (sim.dynamics.Car does it).

State  s = (x, y, delta, v, psi, r, beta)
    x, y   [m]     CoG position (world frame)
    delta  [rad]   front-wheel steering angle
    v      [m/s]   CoG speed |velocity| (negative: backing up, in the kinematic branch)
    psi    [rad]   yaw (heading of the body x axis)
    r      [rad/s] yaw rate psi'
    beta   [rad]   slip angle at the CoG: angle from the body x axis to the CoG velocity
Input  u = (sr, a)
    sr     [rad/s] steering rate delta'
    a      [m/s^2] longitudinal acceleration (CommonRoad: v' = a)

Parameters (SingleTrackParams): mu [-] friction coefficient, C_Sf, C_Sr [1/rad] cornering stiffness
coefficients (lateral force per unit normal force and unit slip angle), lf, lr [m] CoG -> front / rear axle,
h [m] CoG height, m [kg] mass, I [kg m^2] yaw inertia, g [m/s^2] gravity, v_switch [m/s] kinematic switch.

Dynamic branch (v >= v_switch). Normal loads with longitudinal load transfer, linear tyres:

    F_zf = m (g lr - a h) / L,          F_zr = m (g lf + a h) / L
    alpha_f = delta - beta - lf r / v,  alpha_r = -beta + lr r / v          (small-angle tyre slip)
    F_yf = mu C_Sf F_zf alpha_f,        F_yr = mu C_Sr F_zr alpha_r

    x'    = v cos(psi + beta)           y' = v sin(psi + beta)
    delta' = sr                         v' = a
    psi'  = r
    r'    = (lf F_yf - lr F_yr) / I
    beta' = (F_yf + F_yr) / (m v) - r

(expanded, these are exactly CommonRoad's / the gym's expressions: e.g. the delta term of r' is
mu m / (I L) lf C_Sf (g lr - a h) delta.)

Kinematic branch (v < v_switch, backing up included: the tyre terms divide by v, and the linear tyre model is
not meant for reversing; f1tenth_gym too runs the kinematic model below its switch speed): the CommonRoad
kinematic single-track model with
the CoG reference (vehicle_dynamics_ks_cog), which is consistent with the dynamic branch's state:

    beta_k = atan(lr tan(delta) / L)
    x' = v cos(psi + beta_k)            y' = v sin(psi + beta_k)
    delta' = sr      v' = a             psi' = v cos(beta_k) tan(delta) / L     (= v sin(beta_k) / lr)
    beta' = d beta_k / dt = (lr / L) sr (1 + tan^2 delta) / (1 + (lr tan(delta) / L)^2)
    r'    = d psi' / dt = (a cos(beta_k) tan(delta) - v sin(beta_k) beta' tan(delta)
                           + v cos(beta_k) sr (1 + tan^2 delta)) / L

(CommonRoad's d_beta has (tan^2(delta) lr / L)^2 in the denominator, a typo for the derivative of beta_k;
this module uses the true derivative. f1tenth_gym's kinematic branch instead integrates the REAR-axle kinematic
model on the CoG state and freezes beta, which makes the reference point jump at the switch; not done here.)

Switching: a hard switch at v_switch (as the gym and CommonRoad do), no blend. The state is continuous across
the switch; in the kinematic branch r and beta are algebraic: `rk4_step` sets them to the kinematic relations
(r = v cos(beta_k) tan(delta) / L, beta = beta_k) at the end of every step that ends below v_switch, so a car
that slows down sheds its dynamic slip and one that speeds up enters the dynamic branch from the kinematic state
(no stale slip, no jolt). Only psi' changes discontinuously at the switch, from v cos(beta_k) tan(delta) / L to
its dynamic value near v delta / L (the dynamic branch's small-angle tyre slip): by <= 3.5 % at delta = 0.42 rad,
decaying with the yaw mode (~ 5 ms at v_switch).

Steady state of the dynamic branch (a = 0, v and delta constant) is exactly the linear bicycle model's:

    r = v delta / (L + K_us v^2),  K_us = m / L (lr / C_af - lf / C_ar) = (1 / C_Sf - 1 / C_Sr) / (mu g)
    with the axle cornering stiffnesses C_af = mu C_Sf m g lr / L, C_ar = mu C_Sr m g lf / L  [N/rad].

Integration: classical RK4 with the inputs held constant over the step (`rk4_step`). The yaw / slip modes are
stiff at low speed (eigenvalues ~ 1 / v, about -230 1/s at v = 0.5 m/s for the F1TENTH car); `rk4_step` splits
a step into as many equal RK4 sub-steps as keep h |lambda| <= 2 (RK4 is stable up to 2.78) at v_switch, which
is one sub-step for the defaults at h = 5 ms.

Plain Python floats and the math module only: it runs at every 5 ms physics sub-step of the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from mpc_wall.models.params import VehicleParams
from mpc_wall.models.validation import require_number

State = tuple[float, float, float, float, float, float, float]

# F1TENTH (f1tenth_gym) CoG position: lf + lr = 0.3302 m
F1TENTH_LF = 0.15875
F1TENTH_LR = 0.17145

# largest h |lambda| of one RK4 step (RK4's real-axis stability limit is 2.785)
_RK4_STABLE = 2.0


@dataclass(frozen=True)
class SingleTrackParams:
    """Parameters of the CommonRoad single-track model (defaults: the F1TENTH car of f1tenth_gym).

    Attributes:
        mu: tyre-road friction coefficient [-].
        C_Sf, C_Sr: front / rear cornering stiffness coefficients [1/rad] (F_y = mu C_S F_z alpha).
        lf, lr: CoG -> front axle / rear axle [m] (lf + lr = wheelbase).
        h: CoG height [m] (longitudinal load transfer; 0 = none).
        m: mass [kg]. I: yaw moment of inertia about the CoG [kg m^2]. g: gravity [m/s^2].
        v_switch: below this CoG speed the kinematic model is used (hard switch) [m/s].

    `coefficients` (set on construction, not a field) holds the derived constants `rk4_scalars` takes.
    """

    mu: float = 1.0489
    C_Sf: float = 4.718
    C_Sr: float = 5.4562
    lf: float = F1TENTH_LF
    lr: float = F1TENTH_LR
    h: float = 0.074
    m: float = 3.74
    I: float = 0.04712  # noqa: E741 (the model's symbol)
    g: float = 9.81
    v_switch: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "h":
                require_number("SingleTrackParams", f.name, getattr(self, f.name), minimum=0.0)
            else:
                require_number("SingleTrackParams", f.name, getattr(self, f.name), minimum=0.0, strict=True)
        # derived constants of the hot path (not fields: eq / repr / replace see only the parameters)
        L = self.lf + self.lr
        kf, kr = self.mu * self.C_Sf / L, self.mu * self.C_Sr / L
        object.__setattr__(self, "coefficients", (L, self.lf, self.lr, self.lr / L, kf, kr, self.g * self.lr,
                                                  self.g * self.lf, self.h, self.m / self.I, self.v_switch))
        # Gershgorin bound of the (r, beta) Jacobian at v = v_switch, a = 0 (its eigenvalues grow as 1 / v)
        v = self.v_switch
        cf, cr = kf * self.g * self.lr, kr * self.g * self.lf
        mi = self.m / self.I
        row_r = mi * (self.lf ** 2 * cf + self.lr ** 2 * cr) / v + mi * abs(self.lr * cr - self.lf * cf)
        row_b = abs((self.lr * cr - self.lf * cf) / v ** 2 - 1.0) + (cf + cr) / v
        object.__setattr__(self, "_lambda", max(row_r, row_b))

    @property
    def wheelbase(self) -> float:
        """lf + lr [m]."""
        return self.lf + self.lr

    @property
    def understeer_gradient(self) -> float:
        """K_us = (1 / C_Sf - 1 / C_Sr) / (mu g) [rad s^2/m] (steady state: delta = (L + K_us v^2) r / v)."""
        return (1.0 / self.C_Sf - 1.0 / self.C_Sr) / (self.mu * self.g)

    def substeps(self, h: float) -> int:
        """RK4 sub-steps `rk4_step` uses for a step of h [s] (stability of the yaw / slip modes at v_switch)."""
        return max(1, math.ceil(abs(h) * self._lambda / _RK4_STABLE - 1e-12))


def single_track_params(vehicle: VehicleParams) -> SingleTrackParams:
    """Single-track parameters for a vehicle: the F1TENTH numbers, lf / lr scaled to lf + lr = vehicle.wheelbase.

    The F1TENTH lf : lr ratio (0.15875 : 0.17145) is kept; mass, inertia, tyres and CoG height are the F1TENTH
    car's (the MIT racecar is the same Traxxas class of chassis, 0.325 m vs 0.3302 m wheelbase).
    """
    base = F1TENTH_LF + F1TENTH_LR
    if abs(vehicle.wheelbase - base) <= 1e-12:
        return SingleTrackParams()
    scale = vehicle.wheelbase / base
    return SingleTrackParams(lf=F1TENTH_LF * scale, lr=vehicle.wheelbase - F1TENTH_LF * scale)


def kinematic_slip(delta: float, params: SingleTrackParams) -> float:
    """Kinematic slip angle at the CoG, atan(lr tan(delta) / L) [rad]."""
    return math.atan(params.lr * math.tan(delta) / params.wheelbase)


def _f(k: tuple, x: float, y: float, d: float, v: float, psi: float, r: float, b: float,
       sr: float, a: float) -> State:
    """The derivative on scalars (k: SingleTrackParams.coefficients)."""
    L, lf, lr, lr_L, kf, kr, glr, glf, h, m_I, v_switch = k
    if v < v_switch:  # (and backwards: the kinematic model, as f1tenth_gym's below its switch speed)
        td = math.tan(d)
        kb = lr_L * td
        cb = 1.0 / math.sqrt(1.0 + kb * kb)   # cos(beta_k)
        sb = kb * cb                          # sin(beta_k)
        sec2 = 1.0 + td * td
        db = lr_L * sr * sec2 / (1.0 + kb * kb)
        dr = (a * cb * td - v * sb * db * td + v * cb * sr * sec2) / L
        course = psi + math.atan(kb)
        return (v * math.cos(course), v * math.sin(course), sr, a, v * cb * td / L, dr, db)
    cf = kf * (glr - a * h)   # mu C_Sf F_zf / (m)  [m/s^2 per rad]
    cr = kr * (glf + a * h)
    ayf = cf * (d - b - lf * r / v)   # F_yf / m
    ayr = cr * (lr * r / v - b)       # F_yr / m
    course = psi + b
    return (v * math.cos(course), v * math.sin(course), sr, a, r,
            m_I * (lf * ayf - lr * ayr), (ayf + ayr) / v - r)


def derivatives(state: Sequence[float], steer_rate: float, accel: float, params: SingleTrackParams) -> State:
    """s' = f(s, u) of the ST model (see the module docstring), s = (x, y, delta, v, psi, r, beta)."""
    x, y, d, v, psi, r, b = state
    return _f(params.coefficients, x, y, d, v, psi, r, b, steer_rate, accel)


def rk4_scalars(k: tuple, n: int, x: float, y: float, d: float, v: float, psi: float, r: float, b: float,
         sr: float, a: float, dt: float) -> State:
    """`rk4_step` on scalars (the simulator's hot path): n RK4 sub-steps of dt / n, then the kinematic
    projection of (r, beta) below v_switch. k = params.coefficients, n = params.substeps(dt)."""
    h = dt / n
    hh, h6 = 0.5 * h, h / 6.0
    for _ in range(n):
        k1 = _f(k, x, y, d, v, psi, r, b, sr, a)
        k2 = _f(k, x + hh * k1[0], y + hh * k1[1], d + hh * k1[2], v + hh * k1[3], psi + hh * k1[4],
                r + hh * k1[5], b + hh * k1[6], sr, a)
        k3 = _f(k, x + hh * k2[0], y + hh * k2[1], d + hh * k2[2], v + hh * k2[3], psi + hh * k2[4],
                r + hh * k2[5], b + hh * k2[6], sr, a)
        k4 = _f(k, x + h * k3[0], y + h * k3[1], d + h * k3[2], v + h * k3[3], psi + h * k3[4],
                r + h * k3[5], b + h * k3[6], sr, a)
        x += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        y += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        d += h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
        v += h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
        psi += h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
        r += h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
        b += h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
    if v < k[10]:
        td = math.tan(d)
        kb = k[3] * td
        b = math.atan(kb)
        r = v * td / (k[0] * math.sqrt(1.0 + kb * kb))
    return x, y, d, v, psi, r, b


def rk4_step(state: Sequence[float], steer_rate: float, accel: float, dt: float,
             params: SingleTrackParams) -> State:
    """Advance s = (x, y, delta, v, psi, r, beta) by dt [s] with (steer_rate, accel) held constant.

    Classical RK4 in `params.substeps(dt)` equal sub-steps; if the speed ends below v_switch, (r, beta) are set
    to the kinematic relations (module docstring). No actuator limits here: sim.dynamics.Car applies them.
    """
    x, y, d, v, psi, r, b = state
    return rk4_scalars(params.coefficients, params.substeps(dt), x, y, d, v, psi, r, b, steer_rate, accel, dt)
