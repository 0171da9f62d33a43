"""Velocity-dependent stopping distance.

Two models, both giving the distance d(v) [m] that must stay free ahead of the
front bumper at speed v [m/s]:

* "seed" (the RSS lab 3 report, fitted to its stopping experiments):
      d(v) = max(d_min, k v),            d_min = 0.3 m, k = 0.5 s
* "physics" (reaction time, then constant braking):
      d(v) = d0 + v t_react + v^2 / (2 a_brake)

`slope(v)` = dd/dv [s] is what the MPC needs to linearise the constraint.

The default is "physics" with d0 = 0.2 m, t_react = 0.15 s (one 40 Hz scan period +
20 ms actuation latency + margin) and a_brake = 3.0 m/s^2 (below the car's 4 m/s^2):
it matches the report's measurements where they were taken (0.25 .. 2 m/s:
0.32 m / 0.52 m / 1.17 m at 0.5 / 1 / 2 m/s against the seed's 0.3 / 0.5 / 1.0 m) and
stays safe beyond them, where the seed's straight line does not: at 4 m/s the seed
gives 2.0 m, less than the 2.2 m the car needs to react and brake (v^2 / 8 + 0.045 v).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mpc_wall.models.validation import require_number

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

    model: str = "physics"
    min_distance: float = 0.3
    time_gain: float = 0.5
    d0: float = 0.2
    reaction_time: float = 0.15
    brake_decel: float = 3.0

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"StoppingDistance.model must be one of {MODELS}, got {self.model!r}")
        for name in ("min_distance", "time_gain", "d0", "reaction_time", "brake_decel"):
            require_number("StoppingDistance", name, getattr(self, name), minimum=0.0)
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


def speed_bound(previous: float, command: float, dt: float, decel: float) -> float:
    """A bound on the car's speed now [m/s, signed], from the bound `previous` [m/s] dt [s] ago and the speed
    `command` [m/s] the motors have: a command slower than the bound (or the other way: it must stop first) lowers
    it by decel dt towards it (the fastest the car can be going if it brakes at least at `decel` [m/s^2] over dt:
    the caller passes the stopping model's brake_decel, and a dt that leaves out its reaction time); a faster one
    in the same direction is taken at once (in doubt, fast). For a monitor that sees only the motors' command (no
    odometry): after its own stop that command reads 0 while the car still rolls. Non-finite inputs: the command
    (a non-finite command: `previous`; both: 0)."""
    vals = []
    for v in (previous, command, dt, decel):
        try:
            vals.append(float(v))
        except (TypeError, ValueError, OverflowError):
            vals.append(math.nan)
    prev, cmd, dt_, dec = vals
    if not math.isfinite(cmd):
        return prev if math.isfinite(prev) else 0.0
    if not (math.isfinite(prev) and math.isfinite(dt_) and math.isfinite(dec)) or dt_ < 0.0 or dec <= 0.0:
        return cmd
    if prev * cmd >= 0.0 and abs(cmd) >= abs(prev):
        return cmd  # speeding up (or the same): the command at once
    step = dec * dt_
    target = cmd if prev * cmd > 0.0 else 0.0  # the other way: it must come to rest first
    if prev > 0.0:
        return max(target, prev - step)
    return min(target, prev + step)

