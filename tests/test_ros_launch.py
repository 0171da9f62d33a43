"""config/params.yaml and the launch files (launch_ros is not installable here: they are compiled and
checked statically; the params file is checked against the nodes' declarations)."""

from __future__ import annotations

import ast
import math

import pytest
import yaml

from tests.ros_helpers import (
    NOT_IN_PARAMS_YAML,
    PARAMS_YAML,
    ROOT,
    current_params_yaml_text,
    declared_parameters,
    flatten_yaml,
    no_traceback,
    node_classes,
    wait_for,
)

pytestmark = pytest.mark.ros

LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.py"))


def test_launch_files_exist():
    assert {p.name for p in LAUNCH_FILES} == {"car.launch.py", "sim.launch.py"}


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_compiles_and_starts_our_executables(path):
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    compile(tree, str(path), "exec")
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    executables = {kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
                   for kw in n.keywords if kw.arg == "executable" and isinstance(kw.value, ast.Constant)}
    expected = {"wall_follower", "safety_controller", "drive_mux"} | ({"sim_bridge"} if "sim" in path.name else set())
    assert executables == expected
    assert "config/params.yaml" in source


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-12)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def test_params_yaml_matches_the_declared_names_and_defaults(rclpy_session):
    data = yaml.safe_load(PARAMS_YAML.read_text())
    classes = node_classes()
    assert set(data) == {"wall_follower", "safety_controller", "drive_mux", "sim_bridge"}
    for cls in classes:
        node = cls()
        try:
            name = node.get_name()
            declared = declared_parameters(node)
        finally:
            node.destroy_node()
        in_file = flatten_yaml(data[name]["ros__parameters"])
        assert set(in_file) == set(declared), (name, set(in_file) ^ set(declared))
        wrong = {k: (v, declared[k][0]) for k, v in in_file.items() if not _same(v, declared[k][0])}
        assert not wrong, (f"{name}: params.yaml differs from the defaults (file, declared); regenerate "
                           "with .venv/bin/python -m tests.ros_helpers --write-params", wrong)
    assert not NOT_IN_PARAMS_YAML & set(flatten_yaml(data))


def test_params_yaml_is_the_generated_text(rclpy_session):
    assert PARAMS_YAML.read_text() == current_params_yaml_text()


@pytest.mark.parametrize("executable", ["wall_follower", "safety_controller", "drive_mux", "sim_bridge"])
def test_node_starts_from_the_shipped_params_file(start_node, executable):
    """rcl's YAML parser accepts the file and every value passes the node's declarations."""
    node = start_node(executable, params_file=PARAMS_YAML)
    assert wait_for(lambda: f"[{executable}]" in node.output() or not node.alive(), 30.0)
    assert node.alive(), node.output()
    assert node.interrupt() == 0, node.output()
    assert no_traceback(node.stderr()), node.stderr()
    assert "error" not in node.stderr().lower(), node.stderr()
