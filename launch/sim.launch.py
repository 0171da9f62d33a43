"""Simulated car: sim_bridge + drive_mux + safety_controller + wall_follower.

    ros2 launch mpc_wall sim.launch.py controller:=mpc scenario:=inside_corner velocity:=1.5

Wiring (all defaults of config/params.yaml): wall_follower -> /drive -> drive_mux (navigation)
-> /vesc/low_level/ackermann_cmd -> sim_bridge; safety_controller reads /scan and the mux
output and publishes on /vesc/low_level/input/safety (a higher mux priority). Teleop can
publish on /vesc/low_level/input/teleop. RViz: /scan (frame laser), /wall_follower/markers.
"""

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = "mpc_wall"
ARGUMENTS = {
    "params_file": ("", "parameters file (default: the package's config/params.yaml)"),
    "scenario": ("loop_right", "sim.scenarios world: straight, step, inside_corner, outside_corner, irregular, "
                               "loop_right, loop_left, obstacle, stata, grid_d<d>_v<v>"),
    "controller": ("mpc", "wall_follower law: mpc (PD fallback inside) or pd"),
    "side": ("-1", "followed side: -1 right, +1 left"),
    "velocity": ("1.0", "commanded speed [m/s]"),
    "desired_distance": ("1.0", "LiDAR-to-wall distance [m]"),
    "time_scale": ("1.0", "simulated seconds per wall-clock second"),
}


def _nodes(context):
    arg = {name: context.launch_configurations[name] for name in ARGUMENTS}
    params_file = arg["params_file"] or f"{get_package_share_directory(PACKAGE)}/config/params.yaml"
    follower = {
        "controller": arg["controller"],
        "side": int(arg["side"]),
        "velocity": float(arg["velocity"]),
        "desired_distance": float(arg["desired_distance"]),
    }
    sim = {"scenario": arg["scenario"], "time_scale": float(arg["time_scale"])}
    return [
        Node(package=PACKAGE, executable="sim_bridge", name="sim_bridge", output="screen",
             parameters=[params_file, sim]),
        Node(package=PACKAGE, executable="drive_mux", name="drive_mux", output="screen",
             parameters=[params_file]),
        Node(package=PACKAGE, executable="safety_controller", name="safety_controller", output="screen",
             parameters=[params_file]),
        Node(package=PACKAGE, executable="wall_follower", name="wall_follower", output="screen",
             parameters=[params_file, follower]),
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_nodes)]
    )
