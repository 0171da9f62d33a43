"""colcon / ament_python entry point (pip and pytest use pyproject.toml).

`colcon build` on the car runs `setup.py ... install --prefix <install>` with setup.cfg's
install_scripts=$base/lib/mpc_wall, so `ros2 run mpc_wall <executable>` finds the
executables below in <install>/lib/mpc_wall (ros2/examples minimal_publisher layout).
The console scripts are also listed in pyproject.toml's [project.scripts], which
setuptools prefers when both exist: keep the two lists equal (a test checks).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "mpc_wall"

CONSOLE_SCRIPTS = [
    "wall_follower = nodes.wall_follower:main",
    "safety_controller = nodes.safety_controller:main",
    "drive_mux = nodes.drive_mux:main",
    "sim_bridge = nodes.sim_bridge:main",
    "mpc-wall = sim.cli:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["models", "models.*", "safety", "safety.*", "mpc_wall", "mpc_wall.*",
                                    "nodes", "nodes.*", "sim", "sim.*"]),
    package_data={"sim": ["maps/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
    ],
    zip_safe=True,
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
