"""Vehicle models and parameters (no ROS, no controller code)."""

from mpc_wall.models.bicycle import arc_step, derivatives, rk4_step, turning_radius, wrap_angle
from mpc_wall.models.params import PRESETS, VehicleParams, f1tenth, mit_racecar, preset

__all__ = [
    "PRESETS",
    "VehicleParams",
    "arc_step",
    "derivatives",
    "f1tenth",
    "mit_racecar",
    "preset",
    "rk4_step",
    "turning_radius",
    "wrap_angle",
]
