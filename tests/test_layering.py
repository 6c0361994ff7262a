"""Each stage installs and runs alone: no node package imports another, the core has no rclpy.

A node package imports the core library (``s3``, where generation, retargeting and the rollout
live), ``s3_ros`` and the interfaces. The evaluation tool ``s3_eval`` composes the stages
in-process through the core alone (and ROS, for ``--graph``); nothing imports it: not a node
package, not the core (``./s3 eval`` runs it in a subprocess).
"""

import ast
from pathlib import Path

import pytest

from conftest import ROOT

NODE_PACKAGES = ("s3_generator", "s3_retarget", "s3_verifier", "s3_selector", "s3_bridge_g1",
                 "s3_recorder")
TOOL_PACKAGE = "s3_eval"


def imported_modules(path: Path) -> set[str]:
    """Top-level names of every module ``path`` imports (lazy imports in functions included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def sources(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*.py"))


@pytest.mark.parametrize("package", NODE_PACKAGES)
def test_a_node_package_imports_no_other_node_package(package):
    offenders = []
    for path in sources(ROOT / package / package):
        others = imported_modules(path) & (set(NODE_PACKAGES) - {package} | {TOOL_PACKAGE})
        if others:
            offenders.append(f"{path.relative_to(ROOT)} imports {sorted(others)}")
    assert not offenders, "\n".join(offenders)


def test_the_core_library_imports_no_ros_and_no_node_package():
    forbidden = {"rclpy", "s3_ros", "s3_msgs", "unitree_hg", *NODE_PACKAGES, TOOL_PACKAGE}
    offenders = []
    for path in sources(ROOT / "src" / "s3"):
        bad = imported_modules(path) & forbidden
        if bad:
            offenders.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not offenders, "\n".join(offenders)


def test_package_manifests_declare_no_other_node_package():
    for package in NODE_PACKAGES:
        xml = (ROOT / package / "package.xml").read_text()
        for other in set(NODE_PACKAGES) - {package} | {TOOL_PACKAGE}:
            assert f">{other}<" not in xml, f"{package}/package.xml depends on {other}"


def test_the_eval_tool_imports_no_node_package():
    offenders = []
    for path in sources(ROOT / TOOL_PACKAGE):
        bad = imported_modules(path) & set(NODE_PACKAGES)
        if bad:
            offenders.append(f"{path.relative_to(ROOT)} imports {sorted(bad)}")
    assert not offenders, "\n".join(offenders)


def test_the_eval_tool_is_built_with_the_workspace():
    from s3.bootstrap import COLCON_PACKAGES
    assert TOOL_PACKAGE in COLCON_PACKAGES
