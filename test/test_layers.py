"""The layers: each imports only those below it, and all but ros/ run without rclpy."""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import precision_stage_ros

PACKAGE = Path(precision_stage_ros.__file__).parent

# Bottom to top. A module may import its own layer and those before it; the
# applications reach the ROS adapters only lazily (inside a function).
LAYERS = ("errors", "params", "model", "evaluate", "io", "analysis", "ros", "app")

CORE_MODULES = sorted(
    m.name
    for m in pkgutil.walk_packages(precision_stage_ros.__path__, "precision_stage_ros.")
    if not m.name.startswith("precision_stage_ros.ros") and m.name != "precision_stage_ros.__main__"
)


def layer_of(module: str) -> str:
    """``precision_stage_ros.model.plant`` → ``model``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imports(path: Path, module: str) -> list[tuple[str, bool]]:
    """(imported module, at module level) for every import of this package in ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    package = module.rsplit(".", 1)[0] if path.name != "__init__.py" else module
    top_level = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found += [(name, id(node) in top_level) for name in names]
    return found


def modules() -> list[tuple[str, Path]]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append((".".join(parts), path))
    return out


def violations(found: list[tuple[str, str, bool]]) -> list[str]:
    """Imports that reach a higher layer (or rclpy outside ros/)."""
    bad = []
    for module, target, at_top in found:
        own = layer_of(module)
        if own in ("", "__main__") or own not in LAYERS:
            continue
        if (
            target.split(".")[0]
            in (
                "rclpy",
                "rosidl_runtime_py",
                "sensor_msgs",
                "std_msgs",
                "rosgraph_msgs",
                "rcl_interfaces",
            )
            and own != "ros"
        ):
            bad.append(f"{module} imports {target}: only the ros layer may")
        if not target.startswith("precision_stage_ros."):
            continue
        theirs = layer_of(target)
        if theirs in LAYERS and LAYERS.index(theirs) > LAYERS.index(own):
            if own == "app" or (theirs == "ros" and not at_top):
                continue
            bad.append(f"{module} ({own}) imports {target} ({theirs})")
    return bad


def test_every_layer_imports_only_those_below_it():
    found = [
        (module, target, top) for module, path in modules() for target, top in imports(path, module)
    ]
    assert len(found) > 100
    assert violations(found) == []


@pytest.mark.parametrize(
    "module, target",
    [
        ("precision_stage_ros.model.plant", "precision_stage_ros.io.topics"),
        ("precision_stage_ros.io.mcap_log", "precision_stage_ros.analysis.report"),
        ("precision_stage_ros.params.values", "precision_stage_ros.model.plant"),
        ("precision_stage_ros.analysis.report", "rclpy.node"),
    ],
)
def test_a_forbidden_import_is_caught(module, target):
    assert violations([(module, target, True)]) != []


def test_every_module_is_in_a_layer():
    for module, _ in modules():
        assert layer_of(module) in (*LAYERS, "", "__main__"), module


PROBE = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {'rclpy', 'rosidl_runtime_py', 'sensor_msgs', 'rosgraph_msgs'}:
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
import importlib
for name in sys.argv[1:]:
    importlib.import_module(name)
from precision_stage_ros.app.cli import main
sys.exit(main(['simulate', '--mode', 'fixed']))
"""


def test_core_module_list_is_not_empty():
    assert "precision_stage_ros.model.controller" in CORE_MODULES
    assert "precision_stage_ros.model.plant" in CORE_MODULES


def test_core_imports_without_rclpy():
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, *CORE_MODULES], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("   Fixed: RMS error =   21.877 um")


def test_benchmark_without_rclpy_says_what_to_install(tmp_path):
    probe = PROBE.replace(
        "sys.exit(main(['simulate', '--mode', 'fixed']))",
        f"sys.exit(main(['benchmark', '--output-dir', {str(tmp_path)!r}]))",
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.endswith(
        "error: benchmark runs the ROS 2 nodes, and rclpy is not installed here: "
        "source a ROS 2 Jazzy or Kilted environment, or pip install -r "
        "requirements/ros-jazzy.in (make demo does it)\n"
    )
