"""The five packages are valid ROS 2 packages and their entry points exist."""

from __future__ import annotations

import ast
import importlib.util
import pathlib

import pytest
from catkin_pkg.package import parse_package

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
PACKAGES = ["flycam_msgs", "flycam_agent", "flycam_world", "flycam_tools", "flycam_px4"]


@pytest.mark.parametrize("name", PACKAGES)
def test_package_xml_is_valid_format_3(name: str) -> None:
    warnings: list[str] = []
    package = parse_package(str(REPO_ROOT / "src" / name / "package.xml"), warnings=warnings)
    package.validate()
    assert package.name == name
    assert package.package_format == 3
    assert warnings == []


def _console_scripts(setup_py: pathlib.Path) -> list[str]:
    tree = ast.parse(setup_py.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    assert isinstance(value, ast.List)
                    return [elt.value for elt in value.elts if isinstance(elt, ast.Constant)]
    return []


@pytest.mark.parametrize("name", PACKAGES[1:])
def test_ament_python_skeleton_and_entry_points(name: str) -> None:
    pkg_dir = REPO_ROOT / "src" / name
    assert (pkg_dir / "resource" / name).is_file()
    assert "script_dir=$base/lib/" + name in (pkg_dir / "setup.cfg").read_text()
    scripts = _console_scripts(pkg_dir / "setup.py")
    assert scripts, f"{name} declares no console_scripts"
    for entry in scripts:
        script, target = (part.strip() for part in entry.split("="))
        module, func = target.split(":")
        spec = importlib.util.find_spec(module)
        assert spec is not None, f"{script}: module {module} does not exist"
        source = pathlib.Path(str(spec.origin)).read_text()
        assert f"def {func}(" in source, f"{script}: {module} has no function {func}"


def test_msgs_package_is_an_interface_package() -> None:
    package = parse_package(str(REPO_ROOT / "src" / "flycam_msgs" / "package.xml"))
    assert "rosidl_interface_packages" in [group.name for group in package.member_of_groups]
    cmake = (REPO_ROOT / "src" / "flycam_msgs" / "CMakeLists.txt").read_text()
    for msg in sorted((REPO_ROOT / "src" / "flycam_msgs" / "msg").glob("*.msg")):
        assert f'"msg/{msg.name}"' in cmake, f"{msg.name} is not in CMakeLists.txt"
