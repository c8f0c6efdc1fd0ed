"""rclpy's private API is used in ``ros/rclpy_private.py`` alone, and written nowhere.

Those are the names that change between distros (the suite runs on Jazzy and Kilted):
read as the AST, so a docstring or a comment that names one does not count.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import precision_stage_ros

pytest.importorskip("rclpy")

from precision_stage_ros.ros import rclpy_private

PACKAGE = Path(precision_stage_ros.__file__).parent
REPO = PACKAGE.parent
THE_MODULE = PACKAGE / "ros" / "rclpy_private.py"

PRIVATE_ATTRIBUTES = {
    "_rclpy",
    "rclpy_implementation",
    "_parameter_overrides",
    "_parameters",
    "_time_source",
    # The subscription's, publisher's, service's (and clock's, context's, guard
    # condition's) C handle.
    "handle",
}
# As bare names (an alias of the C extension); a local function may be named
# ``_parameters`` (io/cdr.py has one), so attributes alone count for the rest.
PRIVATE_NAMES = {"_rclpy", "rclpy_implementation"}
PRIVATE_MODULES = {"rclpy.impl.implementation_singleton", "rclpy.impl"}
# As strings (getattr, import_module): "handle" alone is too common a word to count.
PRIVATE_STRINGS = (PRIVATE_ATTRIBUTES - {"handle"}) | PRIVATE_MODULES


def uses(path: Path) -> list[str]:
    """Each private name ``path`` reads or writes, as ``line: name`` (``=`` when written)."""
    tree = ast.parse(path.read_text(), str(path))
    found = []
    for node in ast.walk(tree):
        name = None
        if isinstance(node, ast.Attribute) and node.attr in PRIVATE_ATTRIBUTES:
            name = node.attr + ("=" if isinstance(node.ctx, ast.Store) else "")
        elif isinstance(node, ast.Name) and node.id in PRIVATE_NAMES:
            name = node.id
        elif isinstance(node, ast.ImportFrom) and node.module in PRIVATE_MODULES:
            name = node.module
        elif isinstance(node, ast.Constant) and node.value in PRIVATE_STRINGS:
            # getattr(node, "_time_source") or importlib.import_module("rclpy.impl...")
            name = f"'{node.value}'"
        if name:
            found.append(f"{path.relative_to(REPO)}:{node.lineno}: {name}")
    return found


def python_files() -> list[Path]:
    return sorted(
        p
        for top in ("precision_stage_ros", "test", "benchmarks")
        for p in (REPO / top).rglob("*.py")
        if p != THE_MODULE and p != Path(__file__)
    )


def test_no_file_but_the_one_module_uses_private_rclpy():
    assert [use for path in python_files() for use in uses(path)] == []


def test_the_one_module_reads_private_state_and_writes_none():
    found = uses(THE_MODULE)
    assert found, "the scan finds nothing in the module that holds the private API"
    assert [use for use in found if use.endswith("=")] == []


def test_the_finder_sees_a_read_a_write_and_an_import(tmp_path):
    # The scan above proves nothing if it cannot see a use: shown on a file made for it.
    probe = REPO / "test" / "ros" / "_probe_private.py"
    probe.write_text(
        "from rclpy.impl.implementation_singleton import rclpy_implementation\n"
        "x = node._parameters\n"
        "node._parameter_overrides = {}\n"
        "sub.handle.take_message\n"
    )
    try:
        names = [use.split(": ")[1] for use in uses(probe)]
    finally:
        probe.unlink()
    assert names == [
        "rclpy.impl.implementation_singleton",
        "_parameters",
        "_parameter_overrides=",
        "handle",
    ]


def test_this_rclpy_has_every_fast_path():
    # The distros tested (Jazzy, Kilted) have all of them; a fallback is for others.
    assert rclpy_private.MISSING == ()
