"""The plant beyond the rigid body runs the same through ROS as offline: a stage with
a delay, a current loop and a flexible mode (encoder on the load) gives, message for
message, the log `simulate --mcap` writes for the same scenario."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from mcap.reader import make_reader

from precision_stage_ros.app.pipeline import run_pipeline
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.params.config import default_params_file, load_scenario
from precision_stage_ros.params.modes import ControlMode

from ..ros_helpers import Nodes

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

FEATURES = {
    "duration_s": 0.05,
    "actuator_delay_samples": 1,
    "current_loop_bandwidth_hz": 2000.0,
    "flexible_mode_frequency_hz": 700.0,
    "flexible_mode_damping_ratio": 0.05,
    "encoder_location": "load",
}


@pytest.fixture
def nodes():
    n = Nodes()
    yield n
    n.cleanup()


def messages(path, topic):
    with open(path, "rb") as handle:
        return [
            message.data
            for _, channel, message in make_reader(handle).iter_messages(log_time_order=False)
            if channel.topic == topic
        ]


def test_a_flexible_stage_with_an_actuator_runs_the_same_through_ros(tmp_path, nodes):
    ros_log, offline_log = tmp_path / "ros.mcap", tmp_path / "offline.mcap"
    run_pipeline(
        params_file=default_params_file(),
        mode=ControlMode.ADAPTIVE,
        mcap_path=ros_log,
        domain_id=nodes.lease.domain_id,
        overrides={"stage": FEATURES},
    )
    scenario = load_scenario(overrides={"stage": FEATURES}).with_mode(ControlMode.ADAPTIVE)
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    write_simulation_log(offline_log, scenario, trace)
    for topic in ("/stage/encoder", "/stage/state", "/controller/command", "/controller/estimates"):
        ros, offline = messages(ros_log, topic), messages(offline_log, topic)
        assert len(ros) == 500
        assert ros == offline, topic
    # And the features are there to see: the rigid stage's run is another one.
    rigid = load_scenario(overrides={"stage": {"duration_s": 0.05}}).with_mode(ControlMode.ADAPTIVE)
    rigid_trace = simulate(rigid.stage, rigid.controller)
    assert list(rigid_trace.true_position_m) != list(trace.true_position_m)
