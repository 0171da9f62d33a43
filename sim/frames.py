"""REP 105 frames of the simulator: map -> odom -> base_link (the rear axle) -> laser, shared by the recorder
(sim/record.py) and the sim_bridge node (no rosbags, no rclpy here)."""

from __future__ import annotations

import math

from mpc_wall.models.params import VehicleParams

#: REP 105 frame names of the simulator's recordings and of the sim_bridge node
MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
LASER_FRAME = "laser"


def laser_mount(vehicle: VehicleParams) -> tuple[float, float, float]:
    """base_link -> laser: (x [m], y [m], yaw [rad]) of the LiDAR from the rear axle (VehicleParams.lidar_x, lidar_y;
    the simulated LiDAR looks along the heading)."""
    return float(vehicle.lidar_x), float(vehicle.lidar_y), 0.0


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw [rad] about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)
