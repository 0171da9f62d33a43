"""The real car: wall_follower + safety_controller (+ drive_mux for a car without its own mux).

    ros2 launch mpc_wall car.launch.py controller:=mpc side:=-1 velocity:=1.0 desired_distance:=0.7

On the MIT RSS racecar (its own ackermann mux on /vesc), the defaults wire:
  /scan -> wall_follower -> /vesc/high_level/input/nav_0 (navigation input of the car's mux)
  /scan + /vesc/low_level/ackermann_cmd (what goes to the motors) -> safety_controller
        -> /vesc/low_level/input/safety (the car's safety input, above navigation)
On a car without a mux: use_mux:=true drive_topic:=/drive runs drive_mux
(teleop > safety > navigation(/drive)) publishing /vesc/low_level/ackermann_cmd.
"""

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = "mpc_wall"
ARGUMENTS = {
    "params_file": ("", "parameters file (default: the package's config/params.yaml)"),
    "controller": ("mpc", "wall_follower law: mpc (PD fallback inside), pd or pp"),
    "side": ("-1", "followed side: -1 right, +1 left"),
    "velocity": ("1.0", "commanded speed [m/s]"),
    "desired_distance": ("1.0", "LiDAR-to-wall distance [m]"),
    "scan_topic": ("/scan", "LaserScan topic"),
    "odom_topic": ("/vesc/odom", "Odometry topic: the measured speed for the follower and the safety controller (the VESC's on the MIT car)"),
    "drive_topic": ("/vesc/high_level/input/nav_0", "wall_follower output (the mux's navigation input)"),
    "command_topic": ("/vesc/low_level/ackermann_cmd", "the command going to the motors (safety speed)"),
    "safety_topic": ("/vesc/low_level/input/safety", "the mux's safety input"),
    "use_mux": ("false", "run drive_mux (for cars without a mux): true or false"),
}


def _nodes(context):
    arg = {name: context.launch_configurations[name] for name in ARGUMENTS}
    params_file = arg["params_file"] or f"{get_package_share_directory(PACKAGE)}/config/params.yaml"
    follower = {
        "controller": arg["controller"],
        "side": int(arg["side"]),
        "velocity": float(arg["velocity"]),
        "desired_distance": float(arg["desired_distance"]),
        "scan_topic": arg["scan_topic"],
        "odom_topic": arg["odom_topic"],
        "drive_topic": arg["drive_topic"],
        "applied_topic": arg["command_topic"],  # what the motors got: the speed estimate without odometry
    }
    safety = {
        "scan_topic": arg["scan_topic"],
        "command_topic": arg["command_topic"],
        "autonomy_topic": arg["drive_topic"],
        "safety_topic": arg["safety_topic"],
        "odom_topic": arg["odom_topic"],  # the measured speed (else the motors' command bounded by braking)
    }
    nodes = [
        Node(package=PACKAGE, executable="wall_follower", name="wall_follower", output="screen",
             parameters=[params_file, follower]),
        Node(package=PACKAGE, executable="safety_controller", name="safety_controller", output="screen",
             parameters=[params_file, safety]),
    ]
    if arg["use_mux"].strip().lower() in ("true", "1", "yes"):
        mux = {
            "input_topics": ["/vesc/low_level/input/teleop", arg["safety_topic"], arg["drive_topic"]],
            "output_topic": arg["command_topic"],
        }
        nodes.append(Node(package=PACKAGE, executable="drive_mux", name="drive_mux", output="screen",
                          parameters=[params_file, mux]))
    return nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_nodes)]
    )
