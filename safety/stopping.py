"""Velocity-dependent stopping distance.

Two models, both giving the distance d(v) [m] that must stay free ahead of the
front bumper at speed v [m/s]:

* "seed" (the RSS lab 3 report, fitted to its stopping experiments):
      d(v) = max(d_min, k v),            d_min = 0.3 m, k = 0.5 s
* "physics" (reaction time, then constant braking):
      d(v) = d0 + v t_react + v^2 / (2 a_brake)

`slope(v)` = dd/dv [s] is what the MPC needs to linearise the constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MODELS = ("seed", "physics")


@dataclass(frozen=True)
class StoppingDistance:
    """Stopping-distance model and its parameters.

    Attributes:
        model: "seed" or "physics".
        min_distance: seed floor d_min [m] (0.3 in the report).
        time_gain: seed slope k [s] (0.5 in the report).
        d0: physics standstill margin [m].
        reaction_time: physics reaction (detection + actuation) time [s].
        brake_decel: physics braking deceleration, positive [m/s^2].
    """

    model: str = "seed"
    min_distance: float = 0.3
    time_gain: float = 0.5
    d0: float = 0.15
    reaction_time: float = 0.15
    brake_decel: float = 3.0

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"StoppingDistance.model must be one of {MODELS}, got {self.model!r}")
        for name in ("min_distance", "time_gain", "d0", "reaction_time", "brake_decel"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"StoppingDistance.{name} must be a finite number, got {value!r}")
            if value < 0.0:
                raise ValueError(f"StoppingDistance.{name} must be >= 0, got {value!r}")
        if self.brake_decel <= 0.0:
            raise ValueError("StoppingDistance.brake_decel must be > 0")

    def distance(self, speed: float) -> float:
        """Free distance needed ahead at speed [m/s] -> [m]. Negative speeds count as |v|."""
        v = abs(float(speed)) if math.isfinite(speed) else 0.0
        if self.model == "seed":
            return max(self.min_distance, self.time_gain * v)
        return self.d0 + v * self.reaction_time + v * v / (2.0 * self.brake_decel)

    def slope(self, speed: float) -> float:
        """d distance / d speed at speed [m/s] -> [s] (one-sided at the seed's kink)."""
        v = abs(float(speed)) if math.isfinite(speed) else 0.0
        if self.model == "seed":
            return self.time_gain if self.time_gain * v > self.min_distance else 0.0
        return self.reaction_time + v / self.brake_decel
