"""Helpers and fixtures for the ROS 2 tests (tests/test_ros_*.py only).

Isolation: importing this module (before any rclpy.init) gives this test run its own
ROS_DOMAIN_ID (from the pid, 1..100, inside Fast DDS's port range) and localhost-only
discovery; every node process started from here inherits both.

Packaging: the session fixture `ros_install` installs the package into a temporary
prefix exactly as colcon's ament_python build does (`setup.py egg_info build install
--prefix <install> --single-version-externally-managed`, honouring setup.cfg's
install_scripts=$base/lib/mpc_wall), and `executable_path` resolves an executable the
way `ros2 run` does (ros2run.api.get_executable_path): the package prefix from the
ament index (AMENT_PREFIX_PATH = <install>:<venv>), then the executable file named
<exe> under <prefix>/lib/mpc_wall. `NodeProcess` runs it as a process.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import sysconfig
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "mpc_wall"
EXECUTABLES = ("wall_follower", "safety_controller", "drive_mux", "sim_bridge")
VENV_PREFIX = Path(sys.prefix)

DOMAIN_ID = 1 + os.getpid() % 100
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range above replaces it


def wait_for(predicate: Callable[[], Any], timeout: float, spin: Callable[[float], None] | None = None,
             period: float = 0.02) -> Any:
    """Poll predicate (spinning the test node between polls) until truthy; returns its value or None."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            return None
        if spin is not None:
            spin(period)
        else:
            time.sleep(period)


# -- packaging: a colcon-layout install and ros2-run resolution -------------------------
def site_packages(prefix: Path) -> Path:
    """The purelib directory of an install prefix (where colcon puts the package's modules)."""
    return Path(sysconfig.get_path("purelib", vars={"base": str(prefix), "platbase": str(prefix)}))


def colcon_install(prefix: Path, build: Path) -> subprocess.CompletedProcess:
    """Install the package into prefix the way colcon-core's Python build task does."""
    site = site_packages(prefix)
    site.mkdir(parents=True, exist_ok=True)
    build.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(site) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "setup.py",
           "egg_info", "--egg-base", str(build),
           "build", "--build-base", str(build / "build"),
           "install", "--prefix", str(prefix), "--record", str(build / "install.log"),
           "--single-version-externally-managed"]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


class RosInstall:
    """An install prefix with the package, and the environment that sees it first."""

    def __init__(self, prefix: Path, log: str = "") -> None:
        self.prefix = prefix
        self.log = log  # what the install printed (stdout + stderr)
        self.site = site_packages(prefix)
        self.env = dict(os.environ)
        self.env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), str(VENV_PREFIX)])
        self.env["PYTHONPATH"] = os.pathsep.join([str(self.site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        self.env["PYTHONUNBUFFERED"] = "1"
        self.env["RCUTILS_COLORIZED_OUTPUT"] = "0"

    def executable_path(self, executable: str) -> str:
        """Resolve like `ros2 run mpc_wall <executable>` (ros2run.api.get_executable_path)."""
        code = (
            "import os, sys\n"
            "from ament_index_python.packages import get_package_prefix\n"
            f"base = os.path.join(get_package_prefix({PACKAGE!r}), 'lib', {PACKAGE!r})\n"
            "hits = [os.path.join(d, f) for d, _, fs in os.walk(base) for f in fs\n"
            f"        if f == {executable!r} and os.access(os.path.join(d, f), os.X_OK)]\n"
            "assert len(hits) == 1, hits\n"
            "print(hits[0])\n"
        )
        out = subprocess.run([sys.executable, "-c", code], env=self.env, capture_output=True, text=True, timeout=60)
        if out.returncode != 0:
            raise RuntimeError(f"cannot resolve {PACKAGE} {executable}: {out.stderr}")
        return out.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="session")
def ros_install(tmp_path_factory) -> RosInstall:
    base = tmp_path_factory.mktemp("colcon")
    result = colcon_install(base / "install", base / "build")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return RosInstall(base / "install", result.stdout + result.stderr)


# -- the car's recipe (README, "ROS 2 nodes"): a venv with system site packages ------------------
#: what the recipe pip-installs into the venv (numba with its llvmlite); the rest comes from apt and ROS
PIP_ONLY = ("casadi", "piqp", "osqp", "numba", "llvmlite")


def _pip_only(entry: str) -> bool:
    """Is a site-packages entry (package, module, dist-info, .libs) one of PIP_ONLY's?"""
    name = entry.split("-")[0].split(".")[0].lower()
    return name in PIP_ONLY


class CarVenv:
    """The recipe's layers on this machine, in place of Ubuntu 24.04's:

    * the system interpreter's site-packages (apt's python3-numpy, -scipy, -yaml on the car) = the base
      interpreter of the project venv (sys.base_prefix), seen by a venv made with --system-site-packages;
    * /opt/ros/jazzy (rclpy, the message packages; PYTHONPATH, AMENT_PREFIX_PATH and LD_LIBRARY_PATH once
      setup.bash is sourced) = `ros_layer`: the project venv's site-packages without PIP_ONLY, without .pth files
      and without the editable mpc_wall, put on PYTHONPATH, with the project venv as the ament prefix;
    * `python -m venv --system-site-packages` + `pip install casadi piqp osqp numba` = `python` and `site`: a venv of
      the same base interpreter whose site-packages holds PIP_ONLY (linked from the project venv: the files pip
      would put there, without a download).
    """

    def __init__(self, base: Path) -> None:
        self.prefix = base / "mpc_wall_venv"
        subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(self.prefix)],
                       check=True, capture_output=True, timeout=120)
        (self.prefix / "COLCON_IGNORE").touch()
        self.python = self.prefix / "bin" / "python"
        self.site = site_packages(self.prefix)
        self.ros_layer = base / "opt_ros_jazzy" / "site-packages"
        self.ros_layer.mkdir(parents=True)
        project_site = site_packages(VENV_PREFIX)
        for entry in sorted(project_site.iterdir()):
            name = entry.name
            if _pip_only(name):
                (self.site / name).symlink_to(entry)  # "pip install casadi piqp osqp numba" into the venv
            elif not (name.endswith(".pth") or name.startswith(("__editable__", "mpc_wall"))):
                (self.ros_layer / name).symlink_to(entry)
        libs = [str(VENV_PREFIX / "lib")] + sorted(str(p) for p in project_site.glob("ros_*.libs"))
        #: the environment `source /opt/ros/jazzy/setup.bash` gives (before the workspace's setup.bash)
        self.env = dict(os.environ)
        self.env["PYTHONPATH"] = str(self.ros_layer)
        self.env["AMENT_PREFIX_PATH"] = str(VENV_PREFIX)
        self.env["LD_LIBRARY_PATH"] = os.pathsep.join(libs + [p for p in os.environ.get("LD_LIBRARY_PATH", "")
                                                              .split(os.pathsep) if p and p not in libs])
        self.env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"  # the ROS wheels' re-exec: its work is done above
        self.env["PYTHONUNBUFFERED"] = "1"
        self.env["RCUTILS_COLORIZED_OUTPUT"] = "0"
        self.env.pop("VIRTUAL_ENV", None)

    def run(self, code: str, python: Path | str | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
        """python -c code with this venv's interpreter (or `python`) in the ROS environment (or `env`)."""
        return subprocess.run([str(python or self.python), "-c", code], env=env or self.env, capture_output=True,
                              text=True, timeout=120, cwd=self.prefix)

    def install(self, prefix: Path, build: Path) -> RosInstall:
        """`python -m colcon build` from this venv: colcon's ament_python task runs setup.py with the interpreter
        colcon runs in (colcon-core's python build task uses sys.executable), so the executables' shebang is this
        venv's python. -> the install, its environment = the ROS one + `source install/setup.bash`."""
        result = colcon_install_with(self.python, prefix, build, self.env)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        install = RosInstall(prefix, result.stdout + result.stderr)
        install.env = dict(self.env)
        install.env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), self.env["AMENT_PREFIX_PATH"]])
        install.env["PYTHONPATH"] = os.pathsep.join([str(install.site), self.env["PYTHONPATH"]])
        return install


def colcon_install_with(python: Path | str, prefix: Path, build: Path, env: dict) -> subprocess.CompletedProcess:
    """colcon_install run by another interpreter (`python`) in the environment env."""
    site = site_packages(prefix)
    site.mkdir(parents=True, exist_ok=True)
    build.mkdir(parents=True, exist_ok=True)
    env = dict(env, PYTHONPATH=os.pathsep.join(p for p in (str(site), env.get("PYTHONPATH", "")) if p))
    cmd = [str(python), "setup.py",
           "egg_info", "--egg-base", str(build),
           "build", "--build-base", str(build / "build"),
           "install", "--prefix", str(prefix), "--record", str(build / "install.log"),
           "--single-version-externally-managed"]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


#: colcon-python-setup-py's package identification (its _get_setup_information, 0.2.9): setup.py run up to the
#: configuration, the Distribution's attributes printed with repr and read back with ast.literal_eval. A value
#: whose repr is not a literal (for example setuptools' SpecifierSet of pyproject's requires-python) makes
#: `colcon build` fail with "invalid syntax" before it builds anything.
COLCON_SETUP_INFORMATION = "; ".join([
    "import sys",
    "from distutils.core import run_setup",
    "dist = run_setup('setup.py', script_args=('--dry-run',), stop_after='config')",
    "skip_keys = ('cmdclass', 'distclass', 'ext_modules', 'metadata')",
    "data = {key: value for key, value in dist.__dict__.items() if (not key.startswith('_') and not "
    "callable(value) and key not in skip_keys and key not in dist.display_option_names)}",
    "data['metadata'] = {k: v for k, v in dist.metadata.__dict__.items() if k not in ('license_files', "
    "'provides_extras')}",
    "sys.stdout.buffer.write(repr(data).encode('utf-8'))",
])


def colcon_setup_information(python: Path | str = sys.executable, env: dict | None = None) -> dict:
    """What colcon reads from setup.py to identify and build the package (raises what colcon would)."""
    import ast
    import re

    out = subprocess.run([str(python), "-c", COLCON_SETUP_INFORMATION], cwd=ROOT, env=env, capture_output=True,
                         timeout=120, check=True)
    text = out.stdout.decode("utf-8")
    try:
        return ast.literal_eval(text)
    except (SyntaxError, ValueError):
        bad = sorted(set(re.findall(r"'(\w+)': (<\w+\(.*?\)>)", text)))
        raise ValueError(f"colcon build cannot read setup.py's configuration (ast.literal_eval of its repr); "
                         f"not literals: {bad}") from None


# -- node processes -----------------------------------------------------------------
def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """Dotted parameter names -> the nested YAML form of a params file."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


class NodeProcess:
    """One of the package's executables, resolved via the ament index and run as a process."""

    def __init__(self, install: RosInstall, executable: str, tmp: Path, params: dict[str, Any] | None = None,
                 node_name: str | None = None, params_file: Path | None = None) -> None:
        self.executable = executable
        self.path = install.executable_path(executable)
        name = node_name or executable
        args = [self.path, "--ros-args"]
        if node_name:
            args += ["-r", f"__node:={node_name}"]
        if params_file is not None:
            args += ["--params-file", str(params_file)]
        if params:
            pfile = tmp / f"{name}_params.yaml"
            pfile.write_text(yaml.safe_dump({name: {"ros__parameters": nest(params)}}))
            args += ["--params-file", str(pfile)]
        self.stdout_path = tmp / f"{name}.out"
        self.stderr_path = tmp / f"{name}.err"
        self._out = self.stdout_path.open("w")
        self._err = self.stderr_path.open("w")
        self.proc = subprocess.Popen(args, env=install.env, stdout=self._out, stderr=self._err, cwd=tmp)

    def output(self) -> str:
        return self.stdout_path.read_text() + self.stderr_path.read_text()

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self, timeout: float = 15.0) -> int:
        """Ctrl-C (SIGINT) and wait; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout)
        finally:
            self._out.close()
            self._err.close()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._out.close()
        self._err.close()


@pytest.fixture
def start_node(ros_install, tmp_path):
    """Factory: start_node(executable, params=None, node_name=None, params_file=None) -> NodeProcess
    (params override params_file); all stopped at teardown."""
    procs: list[NodeProcess] = []

    def start(executable: str, params: dict[str, Any] | None = None, node_name: str | None = None,
              params_file: Path | None = None) -> NodeProcess:
        p = NodeProcess(ros_install, executable, tmp_path, params, node_name, params_file)
        procs.append(p)
        return p

    yield start
    for p in procs:  # every process is gone before the next test, even one that ignores Ctrl-C
        if p.alive():
            try:
                p.interrupt()
            except subprocess.TimeoutExpired:
                p.kill()
        else:
            p.kill()


# -- the test's own node ----------------------------------------------------------------
@pytest.fixture(scope="session")
def rclpy_session():
    import rclpy

    rclpy.init()
    yield rclpy
    rclpy.try_shutdown()


class Probe:
    """A test-side node: publishers, latest/all messages per topic, spinning, parameter services."""

    def __init__(self, rclpy_mod, name: str) -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy_mod.create_node(name)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.messages: dict[str, list] = {}

    def subscribe(self, msg_type, topic: str, qos=10) -> list:
        box = self.messages.setdefault(topic, [])

        def callback(msg) -> None:
            box.append(msg)

        self.node.create_subscription(msg_type, topic, callback, qos)
        return box

    def publisher(self, msg_type, topic: str, qos=10):
        return self.node.create_publisher(msg_type, topic, qos)

    def spin(self, duration: float) -> None:
        end = time.monotonic() + duration
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(left, 0.01))

    def spin_until(self, predicate: Callable[[], Any], timeout: float) -> Any:
        return wait_for(predicate, timeout, self.spin)

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout: float = 20.0):
        """Call <node>/set_parameters (rcl_interfaces/srv/SetParameters) -> list of SetParametersResult."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"/{node_name}/set_parameters")
        try:
            assert self.spin_until(lambda: client.service_is_ready(), timeout), f"no {node_name}/set_parameters"
            req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in
                                                    values.items()])
            future = client.call_async(req)
            assert self.spin_until(future.done, timeout), "set_parameters timed out"
            return future.result().results
        finally:
            self.node.destroy_client(client)

    def get_parameters(self, node_name: str, names: list[str], timeout: float = 20.0) -> dict[str, Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f"/{node_name}/get_parameters")
        try:
            assert self.spin_until(lambda: client.service_is_ready(), timeout), f"no {node_name}/get_parameters"
            future = client.call_async(GetParameters.Request(names=names))
            assert self.spin_until(future.done, timeout), "get_parameters timed out"
            return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values, strict=True)}
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def probe(rclpy_session, request):
    p = Probe(rclpy_session, "probe_" + "".join(c if c.isalnum() else "_" for c in request.node.name)[:40])
    yield p
    p.close()


def no_traceback(text: str) -> bool:
    return "Traceback" not in text


# -- config/params.yaml --------------------------------------------------------------
PARAMS_YAML = ROOT / "config" / "params.yaml"
#: declared but not in params.yaml: rclpy's own, and sim_bridge's NaN start pose (= the scenario's)
NOT_IN_PARAMS_YAML = {"use_sim_time", "start_type_description_service", "start_x", "start_y", "start_yaw"}


def node_classes() -> list[type]:
    from mpc_wall.nodes.drive_mux import DriveMuxNode
    from mpc_wall.nodes.safety_controller import SafetyControllerNode
    from mpc_wall.nodes.sim_bridge import SimBridgeNode
    from mpc_wall.nodes.wall_follower import WallFollowerNode

    return [WallFollowerNode, SafetyControllerNode, DriveMuxNode, SimBridgeNode]


def declared_parameters(node) -> dict[str, tuple[Any, str]]:
    """name -> (default value, description) of a node's declared parameters (ours only)."""
    out = {}
    for name in node._parameters:  # rclpy keeps declaration order
        if name in NOT_IN_PARAMS_YAML:
            continue
        value = node.get_parameter(name).value
        out[name] = (list(value) if hasattr(value, "tolist") or isinstance(value, tuple) else value,
                     node.describe_parameter(name).description)
    return out


def flatten_yaml(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten_yaml(value, prefix + key + "."))
        else:
            out[prefix + key] = value
    return out


def params_yaml_text(declared: dict[str, dict[str, tuple[Any, str]]]) -> str:
    """The params file for {node name: declared_parameters(node)}, with descriptions as comments."""
    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v + '"'
        return "[" + ", ".join(fmt(x) for x in v) + "]"

    lines = [
        "# Parameters of the four mpc_wall nodes (ros__parameters form), equal to the built-in defaults.",
        "# Dotted library settings are nested maps (pd: {kp: ...} is the parameter pd.kp); units in the comments.",
        "# Used by launch/car.launch.py and launch/sim.launch.py. tests/test_ros_launch.py checks every name and",
        "# default against the nodes; after changing a default regenerate with",
        "#   .venv/bin/python -m tests.ros_helpers --write-params",
        "# sim_bridge also takes start_x / start_y / start_yaw [m, m, rad] (default NaN = the scenario's start).",
        "",
    ]
    for node_name, params in declared.items():
        lines += [f"{node_name}:", "  ros__parameters:"]
        _emit(nest({name: name for name in params}), 4, params, lines, fmt)
        lines.append("")
    return "\n".join(lines)


def _emit(d: dict[str, Any], indent: int, params: dict[str, tuple[Any, str]], lines: list[str], fmt) -> None:
    for key, val in d.items():
        if isinstance(val, dict):
            lines.append(" " * indent + f"{key}:")
            _emit(val, indent + 2, params, lines, fmt)
        else:
            value, desc = params[val]
            desc = " ".join(desc.split())
            desc = desc if len(desc) <= 100 else desc[:97] + "..."
            lines.append(" " * indent + f"{key}: {fmt(value)}  # {desc}")


def current_params_yaml_text() -> str:
    """Instantiate each node in-process (rclpy must be initialised) and render the params file."""
    declared = {}
    for cls in node_classes():
        node = cls()
        try:
            declared[node.get_name()] = declared_parameters(node)
        finally:
            node.destroy_node()
    return params_yaml_text(declared)


if __name__ == "__main__" and "--write-params" in sys.argv:
    import rclpy

    rclpy.init()
    try:
        PARAMS_YAML.write_text(current_params_yaml_text())
    finally:
        rclpy.try_shutdown()
    print(f"wrote {PARAMS_YAML}")
