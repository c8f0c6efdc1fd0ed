"""The plant beyond the rigid body, and the excitation, run the same through ROS as
offline: a stage with a delay, a current loop and a flexible mode (encoder on the
load), driven by a controller that adds a multisine, gives message for message the
log `simulate --mcap` writes for the same scenario, and replay re-runs it exactly."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from mcap.reader import make_reader

from precision_stage_ros.analysis.logs import open_run
from precision_stage_ros.analysis.replay import replay_controller
from precision_stage_ros.app.pipeline import run_pipeline
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.params.config import default_params_file, load_scenario
from precision_stage_ros.params.modes import ControlMode

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

FEATURES = {
    "duration_s": 0.05,
    "actuator_delay_samples": 1,
    "current_loop_bandwidth_hz": 2000.0,
    "flexible_mode_frequency_hz": 700.0,
    "flexible_mode_damping_ratio": 0.05,
    "encoder_location": "load",
}


def messages(path, topic):
    with open(path, "rb") as handle:
        return [
            message.data
            for _, channel, message in make_reader(handle).iter_messages(log_time_order=False)
            if channel.topic == topic
        ]


EXCITATION = {
    "excitation": "multisine",
    "excitation_amplitude_n": 0.2,
    "excitation_min_hz": 100.0,
    "excitation_max_hz": 3000.0,
    "excitation_lines": 12,
    "excitation_period_samples": 100,
    # The reference's 1 Hz harmonics would take every line of a 100 Hz grid.
    "reference_amplitudes_m": [0.0, 0.0],
}


def test_a_flexible_stage_with_an_actuator_runs_the_same_through_ros(tmp_path, nodes):
    ros_log, offline_log = tmp_path / "ros.mcap", tmp_path / "offline.mcap"
    run_pipeline(
        params_file=default_params_file(),
        mode=ControlMode.ADAPTIVE,
        mcap_path=ros_log,
        domain_id=nodes.lease.domain_id,
        overrides={"stage": FEATURES, "controller": EXCITATION},
    )
    scenario = load_scenario(overrides={"stage": FEATURES, "controller": EXCITATION}).with_mode(
        ControlMode.ADAPTIVE
    )
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    write_simulation_log(offline_log, scenario, trace)
    topics = ("/stage/encoder", "/stage/state", "/controller/command", "/controller/estimates")
    for topic in (*topics, "/controller/status"):
        ros, offline = messages(ros_log, topic), messages(offline_log, topic)
        assert len(ros) == 500
        assert ros == offline, topic
    # And the features are there to see: the rigid stage's run is another one.
    rigid = load_scenario(overrides={"stage": {"duration_s": 0.05}}).with_mode(ControlMode.ADAPTIVE)
    rigid_trace = simulate(rigid.stage, rigid.controller)
    assert list(rigid_trace.true_position_m) != list(trace.true_position_m)
    # The log holds d for every sample, and force = u_c + d.
    run = open_run(ros_log)
    status = run.joint_states("/controller/status")
    d = status.column("excitation_n")
    assert list(d) == list(trace.excitation_n) and max(abs(d)) == pytest.approx(0.2)
    # replay re-runs the controller, excitation and all, on the logged samples: exact.
    assert replay_controller(run).max_command_difference_n == 0.0
