"""Configuration of the wall follower: frozen, validated dataclasses built once.

Every bad value raises ValueError naming the field (never assert: asserts vanish
under python -O).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mpc_wall.models import VehicleParams
from mpc_wall.models.validation import require_number
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.perception import PerceptionConfig
from mpc_wall.safety import SafetyConfig

CONTROLLERS = ("pd", "mpc")


@dataclass(frozen=True)
class PDGains:
    """The seed's PD steering law, steering = side (kp e + kd e_dot).

    Attributes:
        kp: proportional gain [rad/m] (2.0 in the report).
        kd: derivative gain [rad s/m] (1.0 in the report).
    """

    kp: float = 2.0
    kd: float = 1.0

    def __post_init__(self) -> None:
        require_number("PDGains", "kp", self.kp, minimum=0.0)
        require_number("PDGains", "kd", self.kd, minimum=0.0)


@dataclass(frozen=True)
class FrontTurnConfig:
    """The seed's front-turn heuristic: any point within +-half_angle ahead closer
    than c_v v + c_d d commands full steering away from the followed wall.

    Attributes:
        enabled: use the heuristic.
        half_angle: half-width of the forward cone [rad] (2.5 deg in the report).
        c_v: speed coefficient [s]. The report does not give it; 0.7 s makes the
            trigger distance at 1 m/s and d = 0.5 m equal 1.45 m, about the MIT
            car's minimum turning radius (0.92 m) plus d: a full-lock turn started
            there ends near the desired distance from the wall that was ahead.
        c_d: desired-distance coefficient [-] (1.5 in the report).
    """

    enabled: bool = True
    half_angle: float = math.radians(2.5)
    c_v: float = 0.7
    c_d: float = 1.5

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"FrontTurnConfig.enabled must be a bool, got {self.enabled!r}")
        require_number("FrontTurnConfig", "half_angle", self.half_angle, minimum=0.0, strict=True)
        require_number("FrontTurnConfig", "c_v", self.c_v, minimum=0.0)
        require_number("FrontTurnConfig", "c_d", self.c_d, minimum=0.0)

    def trigger_distance(self, speed: float, desired_distance: float) -> float:
        """Range below which a point ahead triggers the turn [m]."""
        return self.c_v * speed + self.c_d * desired_distance


@dataclass(frozen=True)
class SeekConfig:
    """Wall seeking when no trustworthy wall is on the followed side.

    Attributes:
        curvature: path curvature towards the followed side [1/m] (bounded by the steering limit).
        speed_factor: fraction of the configured velocity while seeking [-].
    """

    curvature: float = 0.6
    speed_factor: float = 0.5

    def __post_init__(self) -> None:
        require_number("SeekConfig", "curvature", self.curvature, minimum=0.0)
        require_number("SeekConfig", "speed_factor", self.speed_factor, minimum=0.0)
        if self.speed_factor > 1.0:
            raise ValueError(f"SeekConfig.speed_factor must be <= 1, got {self.speed_factor!r}")


@dataclass(frozen=True)
class FollowerConfig:
    """Everything the wall follower needs (defaults as the MIT RSS wall follower).

    Attributes:
        side: followed side, +1 left / -1 right.
        velocity: commanded speed [m/s], 0 <= velocity <= vehicle.max_speed.
        desired_distance: LiDAR-to-wall distance to hold [m] (> 0).
        controller: "mpc" (default, mpc_wall.mpc) or "pd" (the seed).
        vehicle: vehicle geometry and limits.
        pd: PD gains (also the MPC's fallback law).
        front_turn: the seed's sharp-corner heuristic.
        seek: wall seeking.
        perception: wall fits.
        safety: safety zones and stopping distance (also the MPC's constraint).
        mpc: MPC settings (mpc_wall.mpc_config.MPCConfig); None = the defaults.
    """

    side: int = -1
    velocity: float = 1.0
    desired_distance: float = 1.0
    controller: str = "mpc"
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    pd: PDGains = field(default_factory=PDGains)
    front_turn: FrontTurnConfig = field(default_factory=FrontTurnConfig)
    seek: SeekConfig = field(default_factory=SeekConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    mpc: MPCConfig | None = None

    def __post_init__(self) -> None:
        if isinstance(self.side, bool) or self.side not in (-1, 1):
            raise ValueError(f"FollowerConfig.side must be -1 (right) or +1 (left), got {self.side!r}")
        object.__setattr__(self, "side", int(self.side))
        if not isinstance(self.vehicle, VehicleParams):
            raise ValueError("FollowerConfig.vehicle must be a VehicleParams")
        require_number("FollowerConfig", "velocity", self.velocity, minimum=0.0)
        if self.velocity > self.vehicle.max_speed:
            raise ValueError(
                f"FollowerConfig.velocity must be <= vehicle.max_speed ({self.vehicle.max_speed}), got {self.velocity!r}"
            )
        require_number("FollowerConfig", "desired_distance", self.desired_distance, minimum=0.0, strict=True)
        if self.controller not in CONTROLLERS:
            raise ValueError(f"FollowerConfig.controller must be one of {CONTROLLERS}, got {self.controller!r}")
        for name, kind in (("pd", PDGains), ("front_turn", FrontTurnConfig), ("seek", SeekConfig),
                           ("perception", PerceptionConfig), ("safety", SafetyConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"FollowerConfig.{name} must be a {kind.__name__}")
        if self.mpc is None:
            object.__setattr__(self, "mpc", MPCConfig())
        elif not isinstance(self.mpc, MPCConfig):
            raise ValueError("FollowerConfig.mpc must be an MPCConfig (or None for the defaults)")
