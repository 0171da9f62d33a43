"""Vehicle parameters and named presets.

All lengths are in metres [m], angles in radians [rad], rates per second.
The reference point of every model in this package is the centre of the rear
axle ("rear-axle frame": x forward, y left, z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from mpc_wall.models.validation import require_number


@dataclass(frozen=True)
class VehicleParams:
    """Geometry and actuator limits of an Ackermann car (defaults: MIT RSS racecar).

    Attributes:
        wheelbase: distance rear axle -> front axle [m].
        max_steering_angle: steering limit |delta| <= max_steering_angle [rad].
        max_steering_rate: servo slew limit |d delta/dt| [rad/s].
        max_speed: top speed of the drive [m/s].
        max_accel: acceleration limit of the drive [m/s^2].
        max_decel: braking (deceleration) limit, positive [m/s^2].
        lidar_x: LiDAR position ahead of the rear axle [m].
        lidar_y: LiDAR lateral offset (left positive) [m].
        width: body width [m].
        length: body length [m].
        rear_overhang: body extent behind the rear axle [m].
        steering_time_constant: first-order steering servo lag [s] (0 = ideal).
    """

    wheelbase: float = 0.325
    max_steering_angle: float = 0.34
    max_steering_rate: float = 3.2
    max_speed: float = 4.0
    max_accel: float = 3.0
    max_decel: float = 4.0
    lidar_x: float = 0.275
    lidar_y: float = 0.0
    width: float = 0.30
    length: float = 0.55
    rear_overhang: float = 0.10
    steering_time_constant: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            require_number("VehicleParams", f.name, getattr(self, f.name))
        positive = ("wheelbase", "max_steering_angle", "max_steering_rate", "max_speed",
                    "max_accel", "max_decel", "width", "length")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"VehicleParams.{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_steering_angle >= math.pi / 2:
            raise ValueError("VehicleParams.max_steering_angle must be < pi/2 rad")
        if self.rear_overhang < 0.0 or self.rear_overhang >= self.length:
            raise ValueError("VehicleParams.rear_overhang must be in [0, length)")
        if self.steering_time_constant < 0.0:
            raise ValueError("VehicleParams.steering_time_constant must be >= 0")

    @property
    def min_turning_radius(self) -> float:
        """Smallest turning radius of the rear-axle centre, L / tan(delta_max) [m]."""
        return self.wheelbase / math.tan(self.max_steering_angle)

    @property
    def front_overhang(self) -> float:
        """Body extent ahead of the rear axle [m]."""
        return self.length - self.rear_overhang


def mit_racecar() -> VehicleParams:
    """The MIT RSS racecar (Traxxas chassis, Hokuyo LiDAR 0.275 m ahead of the rear axle)."""
    return VehicleParams()


def f1tenth() -> VehicleParams:
    """The F1TENTH car (f1tenth_gym parameters: lf + lr = 0.3302 m, s_max 0.4189 rad)."""
    return VehicleParams(
        wheelbase=0.3302,
        max_steering_angle=0.4189,
        max_steering_rate=3.2,
        max_speed=4.0,
        max_accel=3.0,
        max_decel=4.0,
        lidar_x=0.27,
        width=0.31,
        length=0.58,
        rear_overhang=0.11,
    )


PRESETS = {"mit_racecar": mit_racecar, "f1tenth": f1tenth}


def preset(name: str) -> VehicleParams:
    """Look up a named preset ("mit_racecar" or "f1tenth")."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown vehicle preset {name!r}; choose one of {sorted(PRESETS)}") from None
