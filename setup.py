"""colcon / ament_python entry point; everything else (name, packages, entry points) is in pyproject.toml.

`colcon build` on the car runs `setup.py ... install --prefix <install>` with setup.cfg's
install_scripts=$base/lib/mpc_wall, so `ros2 run mpc_wall <executable>` finds the executables
of pyproject's [project.scripts] in <install>/lib/mpc_wall (ros2/examples minimal_publisher layout).
This file only adds what pyproject.toml cannot say: the ament index marker, package.xml, the launch
and config files under share/mpc_wall. Listing packages or entry points here as well would make
setuptools warn that pyproject's configuration is ignored; there is one source for each.
"""

from glob import glob

from setuptools import setup

PACKAGE = "mpc_wall"

setup(
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
    ],
)
