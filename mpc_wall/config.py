"""Configuration of the wall follower: frozen, validated dataclasses built once.

Every bad value raises ValueError naming the field (never assert: asserts vanish
under python -O).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mpc_wall.models import VehicleParams
from mpc_wall.models.validation import require_number
from mpc_wall.mpc_config import CorridorConfig, MPCConfig
from mpc_wall.perception import PerceptionConfig
from mpc_wall.safety import SafetyConfig

CONTROLLERS = ("pd", "mpc", "pp")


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


#: ReferenceConfig.method's choices
REFERENCE_METHODS = ("walk", "offsets")


@dataclass(frozen=True)
class ReferenceConfig:
    """The reference path at the desired distance from the followed wall (mpc_wall.reference).

    Attributes:
        sector_max: the followed side's points are taken from the heading up to this angle towards the side
            (> pi/2 looks behind the LiDAR) [rad].
        ahead_angle: ... and also from the heading up to this angle towards the other side: the wall ahead at an
            inside corner bends the path [rad].
        max_range: points farther from the LiDAR than this are not offset [m].
        reliable_range: a path end nearer to the LiDAR than this is a stop point (the car cannot see on);
            beyond it the end is unknown, not an obstacle [m].
        point_spacing: the scan outline is resampled at most this far apart before offsetting (closer when d is
            small: h = min(point_spacing, sqrt(8 (d - tol) 0.01 m)), the outline then within 1 cm of the scan) [m].
        normal_points: the local normal of a point is taken from the outline points this many samples either
            side (within one surface) [-].
        jump_distance: consecutive returns farther apart than this, on a line within 90 deg - max_incidence of
            the beam or across missing beams, are a depth jump: not one surface [m].
        max_incidence: a chord between consecutive returns more oblique to the surface normal than this
            (seen from the LiDAR) is a depth jump, not a surface [rad].
        clearance_tolerance: an offset point closer than desired_distance - this to any return is dropped [m].
        bridge_gap: a gap in the followed wall up to this wide, with the wall going on beyond it (a doorway, a
            side opening), is bridged by a straight virtual wall: the path goes on past it (0: never) [m].
        fan_angle: around a visible wall end the offset turns by this angle about the end (arc of radius d) [rad].
        link_distance: offset points this close continue the path across dropped points or from one surface
            to another [m].
        spacing: the path is resampled at this spacing [m].
        smoothing: Gaussian smoothing of the path (noise) [m].
        curvature_passes: passes of a wider smoothing where the path bends more sharply than 1 / R_min [-].
        min_length: a shorter path is not valid [m].
        max_length: the path is cut at this length [m].
        lateral_accel: the speed profile keeps v^2 |kappa| <= this [m/s^2].
        decel: the speed profile slows down at most this hard towards a slower stretch [m/s^2].
        body_margin: a path point closer to a return than half the body width plus this is an obstacle on the
            path [m].
        method: how the path at distance d is traced (mpc_wall.reference): "offsets" (the default), each
            outline sample moved by d along its normal, cut, linked and joined; "walk", the level set at d from
            the followed wall's returns, walked from beside the car (measured on the generalisation suite, not
            yet the default: README).
    """

    sector_max: float = math.radians(135.0)
    ahead_angle: float = math.radians(45.0)
    max_range: float = 6.0
    reliable_range: float = 4.0
    point_spacing: float = 0.25
    normal_points: int = 2
    jump_distance: float = 0.3
    max_incidence: float = math.radians(85.0)
    clearance_tolerance: float = 0.05
    bridge_gap: float = 4.0
    fan_angle: float = math.radians(90.0)
    link_distance: float = 0.3
    spacing: float = 0.1
    smoothing: float = 0.15
    curvature_passes: int = 2
    min_length: float = 0.3
    max_length: float = 8.0
    lateral_accel: float = 3.0
    decel: float = 2.0
    body_margin: float = 0.05
    method: str = "offsets"

    def __post_init__(self) -> None:
        if self.method not in REFERENCE_METHODS:
            raise ValueError(f"ReferenceConfig.method must be one of {REFERENCE_METHODS}, got {self.method!r}")
        for name in ("sector_max", "ahead_angle", "max_range", "reliable_range", "point_spacing", "jump_distance",
                     "max_incidence", "clearance_tolerance", "bridge_gap", "fan_angle", "link_distance", "spacing", "smoothing",
                     "min_length", "max_length", "lateral_accel", "decel", "body_margin"):
            require_number("ReferenceConfig", name, getattr(self, name), minimum=0.0)
        for name in ("max_range", "point_spacing", "jump_distance", "max_incidence", "link_distance", "spacing",
                     "max_length", "lateral_accel", "decel"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"ReferenceConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 < self.sector_max <= math.pi:
            raise ValueError(f"ReferenceConfig.sector_max must be in (0, pi], got {self.sector_max!r}")
        if not self.ahead_angle < math.pi / 2:
            raise ValueError(f"ReferenceConfig.ahead_angle must be < pi/2, got {self.ahead_angle!r}")
        if not self.max_incidence < math.pi / 2:
            raise ValueError(f"ReferenceConfig.max_incidence must be < pi/2, got {self.max_incidence!r}")
        if not self.fan_angle <= math.pi:
            raise ValueError(f"ReferenceConfig.fan_angle must be <= pi, got {self.fan_angle!r}")
        if self.max_length <= self.min_length:
            raise ValueError(f"ReferenceConfig.max_length must be > min_length ({self.min_length}), "
                             f"got {self.max_length!r}")
        for name, low in (("normal_points", 1), ("curvature_passes", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"ReferenceConfig.{name} must be an int >= {low}, got {v!r}")


@dataclass(frozen=True)
class PursuitConfig:
    """Pure pursuit on the reference path (mpc_wall.pursuit): lookahead L_d = clip(k_v v + L_min, L_min, L_max).

    Attributes:
        lookahead_gain: k_v, lookahead per measured speed [s].
        lookahead_min: L_min, shortest lookahead [m].
        lookahead_max: L_max, longest lookahead [m].
    """

    lookahead_gain: float = 0.5
    lookahead_min: float = 0.6
    lookahead_max: float = 2.5

    def __post_init__(self) -> None:
        require_number("PursuitConfig", "lookahead_gain", self.lookahead_gain, minimum=0.0)
        require_number("PursuitConfig", "lookahead_min", self.lookahead_min, minimum=0.0, strict=True)
        require_number("PursuitConfig", "lookahead_max", self.lookahead_max, minimum=0.0, strict=True)
        if self.lookahead_max < self.lookahead_min:
            raise ValueError(f"PursuitConfig.lookahead_max must be >= lookahead_min ({self.lookahead_min}), "
                             f"got {self.lookahead_max!r}")


@dataclass(frozen=True)
class FollowerConfig:
    """Everything the wall follower needs (defaults as the MIT RSS wall follower).

    Attributes:
        side: followed side, +1 left / -1 right.
        velocity: commanded speed [m/s], 0 <= velocity <= vehicle.max_speed.
        desired_distance: LiDAR-to-wall distance to hold [m] (> 0).
        controller: "mpc" (default: the corridor MPC, mpc_wall.corridor_mpc), "pd" (the seed) or "pp" (pure
            pursuit on the reference path).
        vehicle: vehicle geometry and limits.
        pd: PD gains (also the MPC's fallback law).
        front_turn: the seed's sharp-corner heuristic.
        seek: wall seeking.
        perception: wall fits.
        safety: safety zones and stopping distance (also the MPC's constraint).
        mpc: MPC settings (mpc_wall.mpc_config.MPCConfig); None = the defaults.
        reference: the reference path at the desired distance from the wall (controller "pp").
        pursuit: pure pursuit on that path (controller "pp").
        corridor: the corridor MPC's own settings (controller "mpc"; it also uses mpc and reference).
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
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    pursuit: PursuitConfig = field(default_factory=PursuitConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)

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
                           ("perception", PerceptionConfig), ("safety", SafetyConfig),
                           ("reference", ReferenceConfig), ("pursuit", PursuitConfig),
                           ("corridor", CorridorConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"FollowerConfig.{name} must be a {kind.__name__}")
        if self.mpc is None:
            object.__setattr__(self, "mpc", MPCConfig())
        elif not isinstance(self.mpc, MPCConfig):
            raise ValueError("FollowerConfig.mpc must be an MPCConfig (or None for the defaults)")
