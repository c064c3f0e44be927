"""The layers of flycam (docs/DESIGN.md, "Layers"): who may import whom, and no import cycles.

Every import of every module under src/ is read from its source (module-level and function-level
alike, so a lazy import does not hide a dependency), resolved to a flycam module, and checked
against the layer table below. The test fails when an import crosses a layer the wrong way or two
modules import each other through any chain.
"""

from __future__ import annotations

import ast
import pathlib
import re

import pytest

from flycam_agent.common import contract

SRC = pathlib.Path(__file__).resolve().parents[2] / "src"
PACKAGES = ("flycam_agent", "flycam_world", "flycam_tools", "flycam_px4")

# layer name -> module name pattern (first match wins)
LAYERS: list[tuple[str, str]] = [
    ("common", r"flycam_agent\.common(\..*)?"),
    ("agent-core", r"flycam_agent\.core(\..*)?"),
    ("ros-edge", r"flycam_agent\.ros\.(ros_io|cdr)"),
    ("agent-node", r"flycam_agent\.ros(\..*)?"),
    ("world-core", r"flycam_world\.core(\..*)?"),
    ("world-pybullet", r"flycam_world\.pybullet(\..*)?"),
    ("world-kinematic", r"flycam_world\.kinematic(\..*)?"),
    ("world-backends", r"flycam_world\.backends"),
    ("world-node", r"flycam_world\.ros(\..*)?"),
    ("tools", r"flycam_tools(\..*)?"),
    ("px4-core", r"flycam_px4\.core(\..*)?"),
    ("px4-cli", r"flycam_px4\.cli"),
    ("px4-node", r"flycam_px4\.ros(\..*)?"),
    ("package", r"flycam_(agent|world|tools|px4)"),
]
# layer -> the layers it may import (besides itself)
ALLOWED: dict[str, set[str]] = {
    "common": set(),
    "agent-core": {"common"},
    "ros-edge": {"common"},
    "agent-node": {"common", "agent-core", "ros-edge"},
    "world-core": {"common"},
    "world-pybullet": {"common", "world-core"},
    "world-kinematic": {"common", "world-core"},
    "world-backends": {"common", "world-core", "world-pybullet", "world-kinematic"},
    "world-node": {"common", "world-core", "world-backends", "ros-edge"},
    "tools": {"common", "agent-core", "ros-edge", "world-core", "world-backends"},
    # the PX4 bridge is a drone-side "world": it uses the contract, the ROS edge and the pure world core
    # (goals, mount, odometry types); its scene node hosts a world through the world node, by backend
    "px4-core": {"common", "world-core"},
    "px4-cli": {"common", "px4-core"},
    "px4-node": {"common", "ros-edge", "world-core", "world-backends", "world-node", "px4-core"},
    "package": set(),
}
# The world implementations are hosted by name (world-backends): neither the world node nor the tools
# (the reference loop, the sweeps) import them.


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)[1:]  # drop the ament package folder
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for package in PACKAGES:
        for path in (SRC / package / package).rglob("*.py"):
            out[_module_name(path)] = path
    return out


def _layer(module: str) -> str:
    for name, pattern in LAYERS:
        if re.fullmatch(pattern, module):
            return name
    raise AssertionError(f"module {module} is in no layer: add it to LAYERS")


def _imports(path: pathlib.Path, module: str, known: set[str]) -> set[str]:
    """The flycam modules ``module`` imports (resolved to the longest known module name)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, base]) if base else ".".join(anchor)
            for alias in node.names:  # "from pkg import module" imports the module, "from mod import x" mod
                candidate = f"{base}.{alias.name}"
                names.add(candidate if candidate in known else base)
    out = set()
    for name in names:
        while name and name not in known:
            name = name.rpartition(".")[0]
        if name and name != module:
            out.add(name)
    return out


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    return {module: _imports(path, module, known) for module, path in modules.items()}


def test_every_import_goes_down_the_layers(graph: dict[str, set[str]]) -> None:
    wrong = []
    for module, imported in sorted(graph.items()):
        layer = _layer(module)
        for other in sorted(imported):
            target = _layer(other)
            if target == "package" or target == layer:
                continue
            if target not in ALLOWED[layer]:
                wrong.append(f"{module} ({layer}) imports {other} ({target})")
    assert not wrong, "\n".join(wrong)


def test_there_is_no_import_cycle(graph: dict[str, set[str]]) -> None:
    state: dict[str, int] = {}  # 1 visiting, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt):], nxt]
            if state.get(nxt) is None:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for module in sorted(graph):
        if state.get(module) is None:
            cycle = visit(module)
            assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_checker_sees_a_wrong_import(tmp_path: pathlib.Path) -> None:
    """The import reader resolves relative and lazy imports (so the layer test can fail)."""
    path = tmp_path / "mod.py"
    path.write_text("def f():\n    from flycam_world.pybullet.world import World\n    from .scene import x\n")
    known = {"flycam_world.pybullet.world", "flycam_world.pybullet.scene", "flycam_world.core.world"}
    found = _imports(path, "flycam_world.core.fake", known)
    assert found == {"flycam_world.pybullet.world"}  # .scene resolves to flycam_world.core.scene: not a module
    assert _layer("flycam_world.pybullet.world") not in ALLOWED["world-core"]


def test_a_bridge_imports_the_contract_without_pybullet_or_the_control_law() -> None:
    import subprocess
    import sys

    code = ("import sys, flycam_agent.common.contract, flycam_agent.common.scenario, flycam_agent.ros.ros_io; "
            "bad = [m for m in sys.modules if m.split('.')[0] == 'pybullet' or m.startswith('flycam_agent.core') "
            "or m.startswith('flycam_world')]; print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout + result.stderr


def _msg_constants(name: str) -> dict[str, int]:
    text = (SRC / "flycam_msgs" / "msg" / f"{name}.msg").read_text(encoding="utf-8")
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^uint8 ([A-Z_]+)=(\d+)", text, re.M)}


@pytest.mark.parametrize(("msg", "codes"), [
    ("Detection", contract.DetectionStatus),
    ("Goal", contract.GoalBranch),
    ("VelocityShare", contract.ShareKind),
])
def test_contract_codes_are_the_msg_constants(msg: str, codes: type) -> None:
    constants = _msg_constants(msg)
    assert constants, f"no constants read from {msg}.msg"
    assert {code.name: int(code.value) for code in codes} == constants  # type: ignore[attr-defined]
    assert contract.MISSING_DETECTION not in _msg_constants("Detection").values()


def _all_import_roots(path: pathlib.Path) -> set[str]:
    """The top-level names of every module ``path`` imports (flycam or not, module- and function-level)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            roots.add(node.module.split(".")[0])
    return roots


def test_the_agent_imports_nothing_of_px4() -> None:
    """The agents fly PX4 unchanged: no module of flycam_agent imports px4_msgs or flycam_px4, and loading
    the agent node pulls in neither."""
    import subprocess
    import sys

    wrong = sorted(f"{path.relative_to(SRC)} imports {root}" for path in (SRC / "flycam_agent").rglob("*.py")
                   for root in _all_import_roots(path) & {"px4_msgs", "flycam_px4"})
    assert not wrong, "\n".join(wrong)
    code = ("import sys, flycam_agent.ros.node, flycam_agent.core.scheduler, flycam_agent.core.agent; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('px4_msgs', 'flycam_px4')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_px4_check_sees_a_px4_import(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "mod.py"
    path.write_text("def f():\n    from px4_msgs.msg import VehicleOdometry\n    import flycam_px4.core.frames\n")
    assert _all_import_roots(path) == {"px4_msgs", "flycam_px4"}
