"""Packaging for colcon / `ros2 run`: the install layout and each executable as a process."""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import tomllib

from tests.ros_helpers import (
    EXECUTABLES,
    PACKAGE,
    ROOT,
    CarVenv,
    NodeProcess,
    colcon_setup_information,
    no_traceback,
    site_packages,
    wait_for,
)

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


# -- the car's recipe on Ubuntu 24.04 (README, "ROS 2 nodes"), as far as this machine can run it --------------
@pytest.fixture(scope="module")
def car_venv(tmp_path_factory) -> CarVenv:
    return CarVenv(tmp_path_factory.mktemp("car"))


@pytest.fixture(scope="module")
def car_install(car_venv, tmp_path_factory):
    ws = tmp_path_factory.mktemp("ros2_ws")
    return car_venv.install(ws / "install" / PACKAGE, ws / "build" / PACKAGE)


def test_venv_with_system_site_packages_sees_every_layer(car_venv):
    cfg = (car_venv.prefix / "pyvenv.cfg").read_text()
    assert re.search(r"^include-system-site-packages = true$", cfg, re.M), cfg
    out = car_venv.run("import sys, json, casadi, piqp, osqp, numba, rclpy, sensor_msgs.msg, ackermann_msgs.msg\n"
                       "print(json.dumps([sys.prefix, sys.path, casadi.__file__, piqp.__path__[0], osqp.__file__,"
                       " numba.__file__, rclpy.__file__]))")
    assert out.returncode == 0, out.stderr
    prefix, path, casadi, piqp, osqp, numba, rclpy = json.loads(out.stdout)
    assert Path(prefix) == car_venv.prefix  # the venv's own interpreter
    system_site = str(site_packages(Path(sys.base_prefix)))  # apt's dist-packages on the car
    assert system_site in path and str(car_venv.site) in path, path
    assert path.index(str(car_venv.ros_layer)) < path.index(str(car_venv.site))  # setup.bash's PYTHONPATH first
    for f in (casadi, piqp, osqp, numba):  # pip-installed into the venv
        assert f.startswith(str(car_venv.site)), f
    assert rclpy.startswith(str(car_venv.ros_layer)), rclpy  # from "/opt/ros/jazzy"
    # without the venv (the system interpreter, where Ubuntu 24.04's pip refuses to install: PEP 668) the MPC's
    # solvers are missing: the venv is what provides them
    base_has = car_venv.run("import importlib.util as u; "
                            "print(bool(u.find_spec('casadi') or u.find_spec('piqp') or u.find_spec('osqp')))",
                            python=sys._base_executable)
    if base_has.stdout.strip() == "False":
        bare = car_venv.run("import rclpy, casadi", python=sys._base_executable)
        assert bare.returncode != 0 and "No module named 'casadi'" in bare.stderr, bare.stderr


def test_venv_build_puts_the_venv_interpreter_in_the_executables(car_venv, car_install):
    assert "ignored" not in car_install.log.lower(), car_install.log[-3000:]
    for exe in EXECUTABLES:
        path = Path(car_install.executable_path(exe))  # through the ament index, as `ros2 run` resolves it
        assert path == car_install.prefix / "lib" / PACKAGE / exe
        assert path.read_text().splitlines()[0] == f"#!{car_venv.python}", exe  # not /usr/bin/python3
    # the executables' interpreter imports the installed package, the venv's solvers and ROS from setup.bash
    out = car_venv.run("import mpc_wall, mpc_wall.nodes.wall_follower, casadi, piqp, osqp; "
                       "print(mpc_wall.__file__, casadi.__file__, piqp.__path__[0], osqp.__file__)", env=car_install.env)
    assert out.returncode == 0, out.stderr
    pkg, casadi, piqp, osqp = out.stdout.split()
    assert pkg.startswith(str(car_install.site)) and casadi.startswith(str(car_venv.site)), out.stdout
    assert piqp.startswith(str(car_venv.site)) and osqp.startswith(str(car_venv.site)), out.stdout


def test_venv_built_wall_follower_runs_the_mpc(car_install, tmp_path):
    # `ros2 run mpc_wall wall_follower` without the venv activated (no VIRTUAL_ENV, no venv on PATH): the
    # executable's shebang selects the interpreter
    assert "VIRTUAL_ENV" not in car_install.env
    node = NodeProcess(car_install, "wall_follower", tmp_path, params={"controller": "mpc"})
    try:
        assert wait_for(lambda: "[wall_follower]" in node.output() or not node.alive(), 30.0), node.output()
        assert node.alive(), node.output()  # it built its MPC (casadi + osqp from the venv) before logging
        assert node.interrupt() == 0, node.output()
        assert no_traceback(node.stderr()), node.stderr()
    finally:
        node.kill()


def test_colcon_can_identify_the_package():
    # colcon-python-setup-py reads setup.py's configuration through repr + ast.literal_eval before it builds
    # anything; a non-literal value (pyproject's requires-python becomes a SpecifierSet) fails every colcon build
    # ("invalid syntax", colcon-python-setup-py 0.2.9 with colcon-core 0.21.3, checked with a real colcon)
    info = colcon_setup_information()
    assert info["metadata"]["name"] == PACKAGE
    assert {"mpc_wall", "mpc_wall.nodes", "mpc_wall.models", "mpc_wall.safety", "mpc_wall.sim"} <= set(info["packages"])
    scripts = info["entry_points"]["console_scripts"]
    for exe in EXECUTABLES:
        assert f"{exe} = mpc_wall.nodes.{exe}:main" in scripts


#: Python libraries -> their rosdep key (None: no key; package.xml must name them in a comment)
THIRD_PARTY = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml", "PIL": "python3-pil",
               "casadi": "casadi-pip", "piqp": None, "osqp": None, "numba": None}


def _package_dirs() -> dict[str, str]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        return tomllib.load(f)["tool"]["setuptools"]["package-dir"]


def _module_file(name: str, dirs: dict[str, str]) -> Path | None:
    """The source file of first-party module `name` (pyproject's package-dir mapping), or None."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in dirs:
            base = ROOT / dirs[".".join(parts[:k])] / Path(*parts[k:])
            for f in ((base.with_suffix(".py"),) if parts[k:] else ()) + (base / "__init__.py",):
                if f.is_file():
                    return f
            return None
    return None


def _imports(f: Path, module: str) -> set[str]:
    """Every module name an import statement of f names (function-level ones too), relative ones resolved."""
    pkg = module if f.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(f.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out |= {mod} | {f"{mod}.{a.name}" for a in node.names}
    return out


def runtime_imports() -> dict[str, set[str]]:
    """Top-level non-stdlib, non-first-party module -> the modules importing it, over the nodes, the launch
    files and every first-party module the nodes import (transitively)."""
    import mpc_wall

    dirs = _package_dirs()
    # `from mpc_wall import WallFollower` loads mpc_wall.follower on first use (PEP 562): follow it too
    lazy = {f"{PACKAGE}.{name}": target for name, target in mpc_wall._EXPORTS.items()}
    found: dict[str, set[str]] = {}
    todo = [(f"mpc_wall.nodes.{p.stem}", p) for p in sorted((ROOT / "nodes").glob("*.py"))]
    todo += [(f"launch.{p.name}", p) for p in sorted((ROOT / "launch").glob("*.launch.py"))]
    seen: set[str] = set()
    while todo:
        module, f = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        names = _imports(f, module)
        for name in names | {lazy[n] for n in names if n in lazy}:
            top = name.split(".")[0]
            if top == PACKAGE:
                g = _module_file(name, dirs)
                if g is not None:
                    todo.append((name, g))
            elif top not in sys.stdlib_module_names and top != "__future__":
                found.setdefault(top, set()).add(module)
    return found


def test_every_package_the_nodes_import_is_a_dependency():
    root = ET.parse(ROOT / "package.xml").getroot()
    exec_depends = {e.text for e in root.findall("exec_depend")}
    comments = " ".join(re.findall(r"<!--(.*?)-->", (ROOT / "package.xml").read_text(), re.S))
    found = runtime_imports()
    assert {"rclpy", "sensor_msgs", "ackermann_msgs", "numpy", "casadi", "piqp", "osqp", "launch_ros"} <= set(found), found
    for module, users in sorted(found.items()):
        if module in THIRD_PARTY:
            key = THIRD_PARTY[module]
            if key is None:
                assert re.search(rf"\b{module}\b", comments), f"{module} (no rosdep key): say how in package.xml"
            else:
                assert key in exec_depends, f"{module} (imported by {sorted(users)}): exec_depend {key}"
        else:  # a ROS package: its Python module has the package's name
            assert module in exec_depends, f"{module} (imported by {sorted(users)}) is not an exec_depend"
    # and nothing listed that no node or launch file uses (the test dependencies aside)
    keys = {THIRD_PARTY.get(m, m) for m in found}
    assert exec_depends <= keys, f"exec_depends nothing imports: {sorted(exec_depends - keys)}"
