"""Hygiene: dependencies point one way (models <- safety <- mpc_wall <- nodes; sim uses all but nodes),
only nodes/ imports rclpy or ROS message packages, and nothing imports the folders by their bare names.

The folders install under the project's namespace (models/ is `mpc_wall.models`, ...): an import is
mapped back to its layer by the folder it names (`mpc_wall.models.x` -> models, `mpc_wall.follower` ->
mpc_wall)."""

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


SUBPACKAGES = {"models", "safety", "sim", "nodes"}  # folders installed as mpc_wall.<name>


def imported_modules(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import (write the absolute mpc_wall.* name)"
            if node.module == "mpc_wall":  # from mpc_wall import models / WallFollower
                names.update(f"mpc_wall.{alias.name}" for alias in node.names)
            elif node.module:
                names.add(node.module)
    return names


def layer(module: str) -> str:
    """The design layer (folder) a module name belongs to; else its top-level name."""
    parts = module.split(".")
    if parts[0] == "mpc_wall":
        return parts[1] if len(parts) > 1 and parts[1] in SUBPACKAGES else "mpc_wall"
    return parts[0]


def imported_top_levels(path: pathlib.Path) -> set[str]:
    """Layers for first-party imports, top-level names for the rest."""
    return {layer(module) for module in imported_modules(path)}


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_dependencies_point_one_way(package):
    first_party = set(ALLOWED)
    for path in sorted((ROOT / package).rglob("*.py")):
        used = imported_top_levels(path) & first_party
        bad = used - ALLOWED[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_no_bare_folder_imports():
    # `import models` would work from the repo root only by accident and never once installed
    for path in sorted(p for folder in list(ALLOWED) + ["tests", "benchmarks", "launch"]
                       for p in (ROOT / folder).rglob("*.py")):
        bare = {m for m in imported_modules(path) if m.split(".")[0] in SUBPACKAGES}
        assert not bare, f"{path.relative_to(ROOT)} imports {sorted(bare)} (use mpc_wall.<name>)"


def test_layer_mapping():
    assert layer("mpc_wall.models.params") == "models"
    assert layer("mpc_wall.sim") == "sim"
    assert layer("mpc_wall.follower") == "mpc_wall"
    assert layer("mpc_wall") == "mpc_wall"
    assert layer("numpy.linalg") == "numpy"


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


def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts if parts[0] == "mpc_wall" else ["mpc_wall", *parts])


def _lazy_exports() -> dict[str, str]:
    """mpc_wall/__init__.py's _EXPORTS (name -> module), read from its source (importing it is not needed)."""
    tree = ast.parse((ROOT / "mpc_wall" / "__init__.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "_EXPORTS" for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("mpc_wall/__init__.py has no _EXPORTS")


LAZY = _lazy_exports()


def import_graph() -> dict[str, set[str]]:
    """First-party module -> the first-party modules it imports anywhere in its body (function-level imports
    included: a lazy import closes a circle as surely as a top-level one)."""
    files = {_module_name(p): p for folder in ALLOWED for p in sorted((ROOT / folder).rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        targets = set()
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names if alias.name in files)
            elif isinstance(node, ast.ImportFrom) and node.module:
                subs = [f"{node.module}.{alias.name}" for alias in node.names]
                if node.module == "mpc_wall":  # its public names load lazily from these modules (PEP 562)
                    subs = [LAZY.get(alias.name, sub) for alias, sub in zip(node.names, subs, strict=True)]
                found = [s for s in subs if s in files]
                # `from pkg import module, module2` counts the modules; `from pkg import name` the package
                targets.update(found if found else [node.module] if node.module in files else [])
        graph[name] = targets - {name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    graph = import_graph()
    assert "mpc_wall.follower" in graph["mpc_wall.sim.env"]  # through the lazy `from mpc_wall import WallFollower`
    assert "mpc_wall.command" in graph["mpc_wall.corridor_mpc"]
    assert cycles(graph) == []


def test_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
