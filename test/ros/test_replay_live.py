"""Multi-process: a run tuned and reset while it runs replays exactly from its log.

The three real executables run in lock-step; this process changes a gain through
rclpy's AsyncParameterClient (the path `ros2 param set` uses) and resets the
estimates through std_srvs/Trigger, mid-run. The log must then say which values
took effect at which sample, and replay must reproduce every command and estimate.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from precision_stage_ros.analysis.replay import replay_controller  # noqa: E402
from precision_stage_ros.analysis.report import analyze  # noqa: E402
from precision_stage_ros.evaluate.simulation import simulate  # noqa: E402
from precision_stage_ros.io.mcap_log import read_log  # noqa: E402
from precision_stage_ros.params.config import load_scenario  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

TUNED_KS = 70.0


class Tuner:
    """A node of this process's own, in a private context."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(
            context=self.context,
            domain_id=domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.node = rclpy.create_node("tuner", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.parameters = AsyncParameterClient(self.node, "controller")
        self.reset = self.node.create_client(Trigger, "controller/reset_estimates")

    def wait(self, future) -> object:
        self.executor.spin_until_future_complete(future, timeout_sec=30.0)
        assert future.done(), "no answer within 30 s"
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_a_run_tuned_and_reset_while_running_replays_exactly(tmp_path, nodes, capsys):
    log = tmp_path / "tuned.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)})
    nodes.start("controller", "controller")
    tuner = Tuner(nodes.lease.domain_id)
    try:
        # Discovery first, so that the change lands early in the run.
        assert tuner.parameters.wait_for_services(timeout_sec=30.0)
        assert tuner.reset.wait_for_service(timeout_sec=30.0)
        stage = nodes.start("stage", "stage", {"duration_s": 3.0}, stdout=subprocess.PIPE)
        nodes.progress()
        results = tuner.wait(
            tuner.parameters.set_parameters(
                [Parameter("ks_n_s_per_m", Parameter.Type.DOUBLE, TUNED_KS)]
            )
        )
        assert all(r.successful for r in results.results)
        assert tuner.wait(tuner.reset.call_async(Trigger.Request())).success
    finally:
        tuner.close()
    lines = [json.loads(line) for line in stage.stdout]
    assert stage.wait(timeout=120) == 0
    for name in ("controller", "logger"):
        assert nodes.procs[name].wait(timeout=60) == 0
    assert lines[-1]["summary"]["missed_samples"] == 0

    run = read_log(log)
    samples = 30_000
    assert run.counts["/controller/command"] == samples
    events = analyze(log).interventions
    # The gain took effect at one sample, the reset at a later one (it was asked for later).
    assert [c.values for c in events.change_list] == [{"ks_n_s_per_m": TUNED_KS}]
    changed_at = events.change_list[0].sample
    (reset_at,) = events.estimates_reset_at
    assert 0 < changed_at <= reset_at < samples
    status = run.joint_states("/controller/status")
    last_change = status.column("last_change_sample")
    assert last_change[changed_at] == changed_at and last_change[-1] == reset_at
    assert run.counts["/parameter_events"] > 0  # rclpy's own record of the change

    # The change mattered: up to it the run is the core's closed loop, after it not.
    scenario = load_scenario()
    core = simulate(replace(scenario.stage, duration_s=3.0), scenario.controller)
    logged = run.joint_states("/controller/command").effort[:, 0]
    core_force = np.asarray(core.force_n)
    assert np.abs(logged[:changed_at] - core_force[:changed_at]).max() < 1e-12
    assert np.abs(logged[changed_at:] - core_force[changed_at:]).max() > 1e-3

    # analyze lists them, and marks them on the figure's time plots.
    from precision_stage_ros.app.cli import main

    figure = tmp_path / "tuned.png"
    assert main(["analyze", str(log), "--plot", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "  during the run, before sample:\n" in out
    assert f"    {changed_at:>8d}  ks_n_s_per_m = {TUNED_KS}\n" in out
    assert f"    {reset_at:>8d}  estimates reset to the initial estimates" in out
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    replay = replay_controller(run)
    assert (replay.parameter_changes, replay.resets, replay.controller_starts) == (1, 1, 1)
    assert replay.samples == samples
    assert replay.max_command_difference_n == 0.0
    assert replay.max_estimate_difference == 0.0
