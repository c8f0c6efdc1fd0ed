"""Shared fixtures. Also pins every ROS process of this test run to loopback
and to a ROS domain of its own, so parallel runs on one machine never meet."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# One domain per test run, whatever the shell's ROS_DOMAIN_ID (it may be the one a
# real robot uses); 1..100 keeps Fast DDS's port arithmetic valid.
os.environ["ROS_DOMAIN_ID"] = os.environ.get(
    "PRECISION_STAGE_TEST_DOMAIN_ID", str(1 + os.getpid() % 100)
)


# A test run started in the background by a script (a CI runner, `make test &`)
# inherits SIGINT ignored, and so would every node it starts: a node then ignores
# a SIGINT until its own handlers are in (StopSignals.install, at the start of
# run_node), as rclpy's and rclcpp's nodes do before init. The tests that signal a
# node during its start-up assume a terminal's default, under which such a signal
# ends the interpreter (seen: 2 of 4 of those tests hung for 30 s in a background
# run, with the SIGINT lost). Python's own handler here means the nodes start with
# the default disposition (a handler is reset by exec; an ignored signal is not).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_configure(config: pytest.Config) -> None:
    # The ROS layers skip where rclpy is absent (a core-only checkout); where the
    # ROS wheels are meant to be installed (`make test`, CI), that is a failure,
    # never a green run with the ROS tests silently left out.
    if os.environ.get("PRECISION_STAGE_REQUIRE_ROS") == "1":
        try:
            import rclpy  # noqa: F401
        except ImportError as exc:
            raise pytest.UsageError(
                f"PRECISION_STAGE_REQUIRE_ROS=1 but rclpy does not import: {exc}"
            ) from None


REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
BENCHMARK_YAML = REPO / "config" / "benchmark.yaml"


@pytest.fixture(scope="session")
def reference_data() -> dict:
    return json.loads((DATA / "reference_benchmark.json").read_text())


@pytest.fixture(scope="session")
def benchmark_scenario():
    from precision_stage_ros.params.config import load_scenario

    return load_scenario(BENCHMARK_YAML)
