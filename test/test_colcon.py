"""`ros2 run` works: colcon builds the ament_python package, the ament index
finds it, and an executable runs from <prefix>/lib/<package>/, which is what
`ros2 run precision_stage_ros stage_node` resolves."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "precision_stage_ros"
IGNORED = shutil.ignore_patterns(
    ".git",
    ".venv",
    "build",
    "install",
    "log",
    "__pycache__",
    "*.egg-info",
    ".mypy_cache",
    ".pytest_cache",
    ".hypothesis",
    "benchmark-logs",
    "*.mcap",
)


def _colcon() -> str:
    exe = Path(sys.executable).with_name("colcon")
    if not exe.exists():
        pytest.fail("colcon is not installed in this environment (requirements/dev.in)")
    return str(exe)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(REPO, ws / "src" / PACKAGE, ignore=IGNORED, symlinks=True)
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    proc = subprocess.run(
        [_colcon(), "build", "--base-paths", "src"],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws


def _sourced(ws: Path, command: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return subprocess.run(
        ["bash", "-c", f". install/setup.sh && {command}"],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_install_layout(workspace):
    prefix = workspace / "install" / PACKAGE
    for exe in ("stage_node", "controller_node", "logger_node", "precision-stage"):
        path = prefix / "lib" / PACKAGE / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (prefix / "share" / PACKAGE / "package.xml").is_file()
    assert (prefix / "share" / PACKAGE / "config" / "benchmark.yaml").is_file()


def test_ament_index_resolves_and_an_executable_runs(workspace):
    found = _sourced(
        workspace,
        f'{sys.executable} -c "from ament_index_python.packages '
        f"import get_package_prefix; print(get_package_prefix('{PACKAGE}'))\"",
    )
    assert found.returncode == 0, found.stderr
    prefix = Path(found.stdout.strip())
    assert prefix == workspace / "install" / PACKAGE
    # What `ros2 run precision_stage_ros stage_node --ros-args ...` executes: a short
    # run with nobody listening, so every sample times out and counts as missed.
    exe = prefix / "lib" / PACKAGE / "stage_node"
    params = prefix / "share" / PACKAGE / "config" / "benchmark.yaml"
    run = _sourced(
        workspace,
        f"{exe} --ros-args --params-file {params} "
        "-p duration_s:=0.001 -p wait_for_subscribers:=false "
        "-p command_timeout_s:=0.001",
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])["summary"]
    assert summary["samples"] == 10 and summary["missed_samples"] == 10


def test_launch_file_names_what_is_installed(workspace, monkeypatch):
    """The `launch` package is not on these machines, so it is stood in for by
    recording classes; what is checked is the launch file's content: the
    executables it starts are installed, the params file it resolves through the
    ament index exists, and every parameter it sets is declared by the node."""
    import runpy
    import types

    from precision_stage_ros.params.schema import ROS_BUILTIN_PARAMETERS, SCHEMAS

    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    fakes = {
        "launch": {"LaunchDescription": Recorded},
        "launch.actions": {
            "DeclareLaunchArgument": Recorded,
            "RegisterEventHandler": Recorded,
            "Shutdown": Recorded,
        },
        "launch.event_handlers": {"OnProcessExit": Recorded},
        "launch.substitutions": {"LaunchConfiguration": Recorded},
        "launch_ros": {},
        "launch_ros.actions": {"Node": Recorded},
    }
    for name, attrs in fakes.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)
    prefix = workspace / "install" / PACKAGE
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    launch_file = prefix / "share" / PACKAGE / "launch" / "benchmark.launch.py"
    description = runpy.run_path(str(launch_file))["generate_launch_description"]()

    nodes = [a for a in description.args[0] if "executable" in a.kwargs]
    assert sorted(n.kwargs["name"] for n in nodes) == ["controller", "logger", "stage"]
    for node in nodes:
        assert node.kwargs["package"] == PACKAGE
        assert (prefix / "lib" / PACKAGE / node.kwargs["executable"]).is_file()
        params_file, *overrides = node.kwargs["parameters"]
        assert Path(params_file).is_file()
        declared = {spec.name for spec in SCHEMAS[node.kwargs["name"]]}
        for override in overrides:
            assert set(override) <= declared | ROS_BUILTIN_PARAMETERS, override
