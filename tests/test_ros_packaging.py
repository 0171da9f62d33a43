"""Packaging for colcon / `ros2 run`: the install layout and each executable as a process."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
import tomllib

from tests.ros_helpers import EXECUTABLES, PACKAGE, ROOT, no_traceback, wait_for

pytestmark = pytest.mark.ros

EXEC_DEPENDS = {"rclpy", "sensor_msgs", "ackermann_msgs", "std_msgs", "visualization_msgs", "diagnostic_msgs",
                "nav_msgs", "geometry_msgs", "python3-numpy", "python3-scipy"}


def test_colcon_layout(ros_install):
    prefix = ros_install.prefix
    assert (prefix / "share/ament_index/resource_index/packages" / PACKAGE).is_file()
    assert (prefix / "share" / PACKAGE / "package.xml").is_file()
    assert (prefix / "share" / PACKAGE / "config/params.yaml").is_file()
    for launch_file in ("car.launch.py", "sim.launch.py"):
        assert (prefix / "share" / PACKAGE / "launch" / launch_file).is_file()
    for exe in EXECUTABLES:
        path = prefix / "lib" / PACKAGE / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    for pkg in ("models", "safety", "nodes", "sim"):
        assert (ros_install.site / PACKAGE / pkg / "__init__.py").is_file(), pkg
        assert not (ros_install.site / pkg).exists(), f"generic top-level name {pkg!r} installed"
    assert (ros_install.site / PACKAGE / "__init__.py").is_file()
    assert (ros_install.site / PACKAGE / "sim" / "maps" / "stata_basement.yaml").is_file()  # package data


def test_colcon_install_warns_of_nothing_ignored(ros_install):
    # setup.py and pyproject.toml each say a thing once: no "would be ignored" / overwritten configuration
    assert "ignored" not in ros_install.log.lower(), ros_install.log[-3000:]


def test_ros2_run_resolution_uses_the_install_prefix(ros_install):
    for exe in EXECUTABLES:
        assert ros_install.executable_path(exe) == str(ros_install.prefix / "lib" / PACKAGE / exe)
    # the installed executables import the installed packages, not the source tree
    out = subprocess.run([sys.executable, "-c", "import mpc_wall.nodes, mpc_wall.models as m, mpc_wall; "
                          "print(mpc_wall.nodes.__file__, m.__file__, mpc_wall.__file__)"],
                         env=ros_install.env, capture_output=True, text=True, timeout=60, cwd=ros_install.prefix)
    assert out.returncode == 0, out.stderr
    assert all(path.startswith(str(ros_install.site)) for path in out.stdout.split()), out.stdout


def test_entry_points_have_one_source():
    tree = ast.parse((ROOT / "setup.py").read_text())
    (call,) = [node for node in ast.walk(tree) if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "setup"]
    assert {kw.arg for kw in call.keywords} == {"data_files"}  # name, packages, entry points: pyproject only
    with (ROOT / "pyproject.toml").open("rb") as f:
        from_pyproject = tomllib.load(f)["project"]["scripts"]
    for exe in EXECUTABLES:
        assert from_pyproject[exe] == f"mpc_wall.nodes.{exe}:main"


def test_package_xml():
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    with (ROOT / "pyproject.toml").open("rb") as f:
        assert root.findtext("version") == tomllib.load(f)["project"]["version"]
    assert EXEC_DEPENDS <= {e.text for e in root.findall("exec_depend")}
    assert root.find("export/build_type").text == "ament_python"
    assert (ROOT / "resource" / PACKAGE).is_file() and (ROOT / "resource" / PACKAGE).read_bytes() == b""


@pytest.mark.parametrize("executable", EXECUTABLES)
def test_executable_starts_logs_and_exits_cleanly_on_sigint(start_node, executable):
    node = start_node(executable)
    assert wait_for(lambda: f"[{executable}]" in node.output() or not node.alive(), 30.0)
    assert node.alive(), node.output()
    assert node.interrupt() == 0, node.output()
    assert no_traceback(node.stderr()), node.stderr()
