"""Offline simulator for the wall follower (no ROS): worlds, LiDAR, car, scenarios, metrics, report.

Split like f1tenth_gym: sim.world / sim.occupancy / sim.world_file (worlds; one's own
map_server map or vector world file), sim.lidar (ray casting),
sim.dynamics (the car), sim.collision (footprint), sim.env (`Simulator.step` and the
closed loop), sim.scenarios, sim.metrics, sim.report, sim.cli (`mpc-wall`).
"""

from mpc_wall.sim.dynamics import Car, CarState, DynamicsConfig
from mpc_wall.sim.env import Observation, RunSettings, SimConfig, Simulator, run_episode
from mpc_wall.sim.lidar import LIDAR_PRESETS, Lidar, LidarConfig, lidar_preset
from mpc_wall.sim.occupancy import OccupancyMap, builtin_map, load_map
from mpc_wall.sim.scenarios import Scenario, make_scenario, scenario_names
from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld
from mpc_wall.sim.world_file import WorldFile, load_world

__all__ = [
    "LIDAR_PRESETS",
    "Car",
    "CarState",
    "DynamicsConfig",
    "Lidar",
    "LidarConfig",
    "MovingBox",
    "Observation",
    "OccupancyMap",
    "RunSettings",
    "Scenario",
    "Scene",
    "SegmentWorld",
    "SimConfig",
    "Simulator",
    "WorldFile",
    "builtin_map",
    "lidar_preset",
    "load_map",
    "load_world",
    "make_scenario",
    "run_episode",
    "scenario_names",
]
