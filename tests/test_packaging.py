"""The wheel installs everything under the project's namespace (no generic top-level names)."""

from __future__ import annotations

import subprocess
import sys
import zipfile

from tests.ros_helpers import ROOT


def test_wheel_has_only_the_mpc_wall_namespace(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    (wheel,) = tmp_path.glob("mpc_wall-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    assert top == {"mpc_wall", "mpc_wall-0.1.0.dist-info", "mpc_wall-0.1.0.data"}, top
    for sub in ("models", "safety", "sim", "nodes"):
        assert f"mpc_wall/{sub}/__init__.py" in names, sub
    assert "mpc_wall/sim/maps/stata_basement.yaml" in names
    entry_points = zipfile.ZipFile(wheel).read("mpc_wall-0.1.0.dist-info/entry_points.txt").decode()
    assert "wall_follower = mpc_wall.nodes.wall_follower:main" in entry_points
    assert "mpc-wall = mpc_wall.sim.cli:main" in entry_points
