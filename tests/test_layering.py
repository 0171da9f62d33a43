"""Hygiene: dependencies point one way (models <- safety <- mpc_wall <- nodes; sim uses all but nodes),
and only nodes/ imports rclpy or ROS message packages."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
ALLOWED = {
    "models": {"models"},
    "safety": {"models", "safety"},
    "mpc_wall": {"models", "safety", "mpc_wall"},
    "sim": {"models", "safety", "mpc_wall", "sim"},
    "nodes": {"models", "safety", "mpc_wall", "sim", "nodes"},
}
ROS_MODULES = {"rclpy", "ackermann_msgs", "sensor_msgs", "std_msgs", "geometry_msgs", "nav_msgs",
               "visualization_msgs", "diagnostic_msgs", "rcl_interfaces", "builtin_interfaces",
               "ament_index_python", "rosbags"}


def imported_top_levels(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_dependencies_point_one_way(package):
    first_party = set(ALLOWED)
    for path in sorted((ROOT / package).rglob("*.py")):
        used = imported_top_levels(path) & first_party
        bad = used - ALLOWED[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


@pytest.mark.parametrize("package", ["models", "safety", "mpc_wall"])
def test_core_never_imports_ros(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        ros = imported_top_levels(path) & ROS_MODULES
        assert not ros, f"{path.relative_to(ROOT)} imports ROS modules {sorted(ros)}"


def test_sim_imports_no_ros_runtime():
    # sim may write rosbag2 files with the pure-Python `rosbags` library, never rclpy
    for path in sorted((ROOT / "sim").rglob("*.py")):
        ros = imported_top_levels(path) & (ROS_MODULES - {"rosbags"})
        assert not ros, f"{path.relative_to(ROOT)} imports ROS modules {sorted(ros)}"
