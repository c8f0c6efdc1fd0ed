"""Node layer: the nodes in a private rclpy Context, without the lock-step loop."""

from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

from precision_stage_ros.errors import ConfigError  # noqa: E402
from precision_stage_ros.params.modes import ControlMode  # noqa: E402
from precision_stage_ros.params.schema import CONTROLLER_SCHEMA, STAGE_SCHEMA  # noqa: E402
from precision_stage_ros.ros.controller_node import ControllerNode  # noqa: E402
from precision_stage_ros.ros.stage_node import StageNode  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 node processes


@pytest.fixture
def make_context():
    contexts = []

    def make(*ros_args: str):
        ctx = rclpy.context.Context()
        rclpy.init(
            args=["test", "--ros-args", *ros_args] if ros_args else [],
            context=ctx,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        contexts.append(ctx)
        return ctx

    yield make
    for ctx in contexts:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def controller(make_context):
    node = ControllerNode(context=make_context())
    yield node
    node.close()
    node.node.destroy_node()


def test_every_schema_parameter_is_declared_with_its_descriptor(controller, make_context):
    for spec in CONTROLLER_SCHEMA:
        assert controller.node.has_parameter(spec.name)
        descriptor = controller.node.describe_parameter(spec.name)
        assert descriptor.read_only == spec.read_only
        assert spec.description.split()[0] in descriptor.description
    stage = StageNode(context=make_context())
    try:
        assert all(stage.node.has_parameter(s.name) for s in STAGE_SCHEMA)
        assert stage.node.describe_parameter("mass_kg").floating_point_range[0].from_value == 0.0
    finally:
        stage.close()
        stage.node.destroy_node()


def test_params_from_the_command_line_reach_the_core(make_context):
    node = ControllerNode(context=make_context("-p", "mode:=fixed", "-p", "ks_n_s_per_m:=70"))
    try:
        assert node.params.mode is ControlMode.FIXED
        assert node.params.ks_n_s_per_m == 70.0  # an integer on the command line is accepted
    finally:
        node.close()
        node.node.destroy_node()


def test_unknown_parameter_stops_the_node_at_start(make_context):
    with pytest.raises(ConfigError, match="unknown parameter 'ks_n_s_per_mm'"):
        ControllerNode(context=make_context("-p", "ks_n_s_per_mm:=70.0"))


def test_unknown_parameters_can_be_allowed(make_context):
    node = ControllerNode(context=make_context("-p", "ks_n_s_per_mm:=70.0"), allow_unknown=True)
    try:
        assert node.params.ks_n_s_per_m == 55.0
    finally:
        node.close()
        node.node.destroy_node()


def test_node_executable_help_needs_no_ros(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "precision_stage_ros.ros.stage_node", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0 and "--allow-unknown-parameters" in proc.stdout


@pytest.mark.parametrize(
    ("name", "type_", "value", "needle"),
    [
        ("ks_n_s_per_m", Parameter.Type.DOUBLE, -1.0, "-1.0"),
        ("lambda_per_s", Parameter.Type.DOUBLE, math.inf, "inf"),
        ("force_limit_n", Parameter.Type.DOUBLE, 0.0, "0.0"),
        ("mode", Parameter.Type.STRING, "turbo", "turbo"),
        ("adaptation_gains", Parameter.Type.DOUBLE_ARRAY, [1.0, 2.0], "2 elements"),
        ("lower_bounds", Parameter.Type.DOUBLE_ARRAY, [0.2, 0.0, 50.0, 0.0, -1.0, 5.0], "5.0"),
        (
            "initial_estimates",
            Parameter.Type.DOUBLE_ARRAY,
            [9.0, 10.0, 180.0, 0.2, 0.0, 0.0],
            "9.0",
        ),
    ],
)
def test_bad_changes_are_rejected_with_the_value(controller, name, type_, value, needle):
    before = controller.node.get_parameter(name).value
    result = controller.node.set_parameters([Parameter(name, type_, value)])[0]
    assert not result.successful
    assert needle in result.reason
    after = controller.node.get_parameter(name).value
    assert after == before or list(after) == list(before)


def test_read_only_parameters_cannot_change(controller):
    result = controller.node.set_parameters(
        [Parameter("sample_rate_hz", Parameter.Type.DOUBLE, 5000.0)]
    )[0]
    assert not result.successful


def test_accepted_change_waits_for_the_sample_boundary(controller):
    result = controller.node.set_parameters(
        [
            Parameter("ks_n_s_per_m", Parameter.Type.DOUBLE, 80.0),
            Parameter("mode", Parameter.Type.STRING, "fixed"),
        ]
    )
    assert all(r.successful for r in result)
    assert controller.params.ks_n_s_per_m == 55.0  # not yet: no sample boundary so far
    controller.apply_pending(k=17)
    assert controller.params.ks_n_s_per_m == 80.0
    assert controller.core.params.mode is ControlMode.FIXED
    assert controller.last_change_sample == 17
