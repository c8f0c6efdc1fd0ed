"""Every test that imports rclpy carries the ``ros`` or the ``rclpy`` marker, so that the
Kilted job (``make test-kilted``: ``-m "ros or rclpy"``) runs it again: rclpy is what
differs between the distros. Read from the tests' syntax trees (module-level imports and
``importorskip``, and each test function's own)."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).parent
KILTED_MARKERS = {"ros", "rclpy"}


def _uses_rclpy(node: ast.AST) -> bool:
    for n in ast.walk(node):
        if isinstance(n, ast.Import) and any(a.name.split(".")[0] == "rclpy" for a in n.names):
            return True
        if isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] == "rclpy":
            return True
        if (
            isinstance(n, ast.Call)
            and getattr(n.func, "attr", "") == "importorskip"
            and n.args
            and isinstance(n.args[0], ast.Constant)
            and str(n.args[0].value).split(".")[0] == "rclpy"
        ):
            return True
    return False


def _marks(nodes: list[ast.expr]) -> set[str]:
    """The names X of every ``pytest.mark.X`` in ``nodes``."""
    return {
        n.attr
        for node in nodes
        for n in ast.walk(node)
        if isinstance(n, ast.Attribute)
        and isinstance(n.value, ast.Attribute)
        and n.value.attr == "mark"
    }


def unmarked(path: Path) -> list[str]:
    """The tests of ``path`` that use rclpy and that the Kilted job would not run."""
    tree = ast.parse(path.read_text(), str(path))
    top = [s for s in tree.body if not isinstance(s, (ast.FunctionDef, ast.ClassDef))]
    module_uses = any(_uses_rclpy(s) for s in top)
    assigned = [s for s in top if isinstance(s, ast.Assign)]
    module_marks = _marks(
        [s.value for s in assigned if any(getattr(t, "id", "") == "pytestmark" for t in s.targets)]
    )
    return [
        f"{path.relative_to(TESTS.parent)}::{s.name}"
        for s in tree.body
        if isinstance(s, ast.FunctionDef)
        and s.name.startswith("test")
        and (module_uses or _uses_rclpy(s))
        and not (module_marks | _marks(list(s.decorator_list))) & KILTED_MARKERS
    ]


def test_every_test_that_uses_rclpy_runs_on_kilted_too():
    found = [name for path in sorted(TESTS.rglob("test_*.py")) for name in unmarked(path)]
    assert found == []


def test_the_finder_sees_an_unmarked_use_and_a_marked_one(tmp_path):
    # The check above proves nothing if it cannot see a use: shown on files made for it.
    probe = TESTS / "_probe_markers.py"
    probe.write_text(
        "import pytest\n"
        "def test_imports():\n    import rclpy\n"
        "def test_skips():\n    pytest.importorskip('rclpy.serialization')\n"
        "@pytest.mark.rclpy\ndef test_marked():\n    import rclpy\n"
        "def test_plain():\n    pass\n"
    )
    try:
        names = [name.rsplit("::", 1)[1] for name in unmarked(probe)]
    finally:
        probe.unlink()
    assert names == ["test_imports", "test_skips"]
