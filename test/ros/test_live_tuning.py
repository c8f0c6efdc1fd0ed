"""Multi-process: a real controller_node, driven sample by sample from this process.

Parameters go through rclpy's AsyncParameterClient, the path `ros2 param set`
uses; resets through std_srvs/Trigger clients; bad encoder samples are
injected on stage/encoder. A local SupervisedController with the same
parameters and the same changes at the same samples is the expected answer.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from dataclasses import replace

import pytest

rclpy = pytest.importorskip("rclpy")
from rcl_interfaces.msg import ParameterEvent  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from precision_stage_ros.app.pipeline import node_command  # noqa: E402
from precision_stage_ros.app.ros_env import loopback_env  # noqa: E402
from precision_stage_ros.io.cdr import JointStateEncoder, decode_joint_state  # noqa: E402
from precision_stage_ros.io.messages import STATUS_FIELDS  # noqa: E402
from precision_stage_ros.io.topics import PARAMETERS_TOPIC, sample_time_ns  # noqa: E402
from precision_stage_ros.model.safety import Fault, SupervisedController  # noqa: E402
from precision_stage_ros.params.config import default_params_file, load_scenario  # noqa: E402
from precision_stage_ros.params.schema import STAGE_SCHEMA  # noqa: E402
from precision_stage_ros.ros.parameters import (  # noqa: E402
    SNAPSHOT_QOS,
    declare_schema,
    publish_snapshot,
)
from precision_stage_ros.ros.qos import DATA_QOS  # noqa: E402

from ..analysis_helpers import analyze_both_ways, replay_both_ways  # noqa: E402
from .conftest import fastdds_shm_files  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

LATCH = 3
# A CLI command is a new DDS participant; on a loaded machine discovery is slow.
PATIENT = ("--timeout", "30")
FIELD = {name: i for i, name in enumerate(STATUS_FIELDS)}


class Harness:
    def __init__(self, log_path) -> None:
        self.before = fastdds_shm_files()
        env = loopback_env(int(os.environ["ROS_DOMAIN_ID"]))
        # A logger records everything below, for the replay test at the end.
        self.log_path = log_path
        # This process is the stage, and it pauses between samples as long as a test
        # needs (a real stage sends one at least every command_timeout_s): the
        # controller and the logger must not take a pause for a lost stage.
        patient = {"peer_timeout_s": 600.0}
        self.logger = subprocess.Popen(
            node_command(
                "logger", default_params_file(), {"output_path": str(log_path), **patient}
            ),
            env=env,
            stderr=subprocess.PIPE,
        )
        self.proc = subprocess.Popen(
            node_command(
                "controller",
                default_params_file(),
                {
                    # This process and the logger: the controller subscribes to the encoder
                    # only when both get its answers, so the log holds every one.
                    "command_subscribers": 2,
                    "telemetry_subscribers": 2,
                    "fault_latch_count": LATCH,
                    **patient,
                },
            ),
            env=env,
            stderr=subprocess.PIPE,
        )
        self.context = rclpy.context.Context()
        rclpy.init(
            context=self.context,
            domain_id=int(os.environ["ROS_DOMAIN_ID"]),
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.node = rclpy.create_node("test_driver", context=self.context)
        # This process is the stage: its parameters go into the log, as the real one's.
        self.stage = rclpy.create_node("stage", context=self.context)
        declare_schema(self.stage, STAGE_SCHEMA)
        self.stage_snapshot = publish_snapshot(self.stage)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.commands: dict[int, float] = {}
        self.status: dict[int, tuple[float, ...]] = {}
        self.estimates: dict[int, tuple[float, ...]] = {}
        self.node.create_subscription(
            JointState, "controller/command", self._on_command, DATA_QOS, raw=True
        )
        self.node.create_subscription(
            JointState, "controller/status", self._on_status, DATA_QOS, raw=True
        )
        self.node.create_subscription(
            JointState, "controller/estimates", self._on_estimates, DATA_QOS, raw=True
        )
        self.parameter_events: list = []
        self.node.create_subscription(
            ParameterEvent, "/parameter_events", self.parameter_events.append, 100
        )
        self.applied: list = []
        self.node.create_subscription(
            ParameterEvent, PARAMETERS_TOPIC, self.applied.append, SNAPSHOT_QOS
        )
        self.encoder_pub = self.node.create_publisher(JointState, "stage/encoder", DATA_QOS)
        self.encode = JointStateEncoder(name=["stage_x"], positions=1).encode
        self.params = AsyncParameterClient(self.node, "controller")
        self.reset_fault = self.node.create_client(Trigger, "controller/reset_fault")
        self.reset_estimates = self.node.create_client(Trigger, "controller/reset_estimates")
        self.scenario = load_scenario()
        self.mirror = SupervisedController(
            replace(self.scenario.controller, fault_latch_count=LATCH)
        )
        self.k = 0
        # What the tests did, for the replay test at the end.
        self.changes_made = self.fault_resets_made = self.unreadable_sent = 0
        # The controller and the logger.
        self.spin_until(lambda: self.encoder_pub.get_subscription_count() >= 2, 60.0)

    def _on_command(self, data: bytes) -> None:
        rec = decode_joint_state(data)
        self.commands[rec.stamp_ns] = rec.effort[0]

    def _on_status(self, data: bytes) -> None:
        rec = decode_joint_state(data)
        self.status[rec.stamp_ns] = rec.position

    def _on_estimates(self, data: bytes) -> None:
        rec = decode_joint_state(data)
        self.estimates[rec.stamp_ns] = rec.position

    def spin_until(self, predicate, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, "timed out"
            assert self.proc.poll() is None, self.proc.stderr.read().decode()[-1000:]
            self.executor.spin_once(timeout_sec=0.01)

    def send(self, k: int, q: float):
        """One encoder sample; returns (command, status) and the mirror's answer."""
        t_ns = sample_time_ns(k, 10_000.0)
        self.encoder_pub.publish(self.encode(t_ns, (q,)))
        self.spin_until(
            lambda: t_ns in self.commands and t_ns in self.status and t_ns in self.estimates
        )
        expected = self.mirror.step(k, q)
        estimates = self.estimates.pop(t_ns)
        # θ̂ after every sample is the core's, bit for bit.
        assert list(estimates) == self.mirror.controller.estimates, (k, q)
        return self.commands.pop(t_ns), self.status.pop(t_ns), estimates, expected

    def good(self, count: int = 1):
        """Plausible samples continuing the sequence."""
        result = None
        for _ in range(count):
            result = self.send(self.k, 1e-7 * self.k)
            self.k += 1
        return result

    def set(self, *parameters: Parameter):
        future = self.params.set_parameters(list(parameters))
        self.spin_until(future.done)
        results = future.result().results
        self.changes_made += any(r.successful for r in results)
        return results

    def call(self, client):
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done)
        return future.result()

    def stop_logger(self) -> int:
        if self.logger.poll() is None:
            self.logger.send_signal(signal.SIGINT)  # finishes the file
        return self.logger.wait(timeout=30)

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=30)
        self.stop_logger()
        self.executor.shutdown()
        self.stage.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    h = Harness(tmp_path_factory.mktemp("harness") / "harness.mcap")
    yield h
    h.close()
    assert h.proc.returncode == 0
    assert fastdds_shm_files() - h.before == set()


def test_commands_equal_the_core(harness):
    first_k = harness.k
    started = []
    for _ in range(30):
        command, status, estimates, expected = harness.good()
        assert command == expected.output.force_n
        assert list(estimates) == harness.mirror.controller.estimates
        started.append(status[FIELD["controller_started"]])
    # The first sample this process answers says so; no other does.
    assert started == [float(first_k == 0)] + [0.0] * 29


@pytest.mark.parametrize(
    ("name", "type_", "value", "needle"),
    [
        ("ks_n_s_per_m", Parameter.Type.DOUBLE, -5.0, "-5.0"),
        ("lambda_per_s", Parameter.Type.DOUBLE, math.nan, "nan"),
        ("force_limit_n", Parameter.Type.DOUBLE, -1.0, "-1.0"),
        ("mode", Parameter.Type.STRING, "turbo", "turbo"),
        ("adaptation_gains", Parameter.Type.DOUBLE_ARRAY, [1.0, 2.0, 3.0], "3 elements"),
        ("lower_bounds", Parameter.Type.DOUBLE_ARRAY, [0.2, 0.0, 50.0, 2.0, -1.0, -1.0], "2.0"),
        (
            "initial_estimates",
            Parameter.Type.DOUBLE_ARRAY,
            [0.1, 10.0, 180.0, 0.2, 0.0, 0.0],
            "0.1",
        ),
    ],
)
def test_rejections_name_the_value(harness, name, type_, value, needle):
    (result,) = harness.set(Parameter(name, type_, value))
    assert not result.successful
    assert needle in result.reason
    command, _status, _est, expected = harness.good()
    assert command == expected.output.force_n  # the node kept its old values


def test_accepted_change_takes_effect_at_the_next_sample(harness):
    (result,) = harness.set(Parameter("ks_n_s_per_m", Parameter.Type.DOUBLE, 80.0))
    assert result.successful
    harness.mirror.configure(replace(harness.mirror.params, ks_n_s_per_m=80.0))
    k = harness.k
    command, status, _est, expected = harness.good()
    assert command == expected.output.force_n
    assert status[FIELD["last_change_sample"]] == k
    # The controller records the value with the sample it took effect at...
    harness.spin_until(
        lambda: any(
            e.node == "/controller"
            and not e.new_parameters
            and e.stamp.sec * 10**9 + e.stamp.nanosec == sample_time_ns(k, 10_000.0)
            and [(p.name, p.value.double_value) for p in e.changed_parameters]
            == [("ks_n_s_per_m", 80.0)]
            for e in harness.applied
        )
    )
    # ...and it is on /parameter_events, which the logger records too.
    harness.spin_until(
        lambda: any(
            e.node == "/controller"
            and any(
                p.name == "ks_n_s_per_m" and p.value.double_value == 80.0
                for p in e.changed_parameters
            )
            for e in harness.parameter_events
        )
    )


@pytest.mark.parametrize(
    ("make", "fault"),
    [
        (lambda k: (k, math.nan), Fault.NON_FINITE_POSITION),
        (lambda k: (k, 0.25), Fault.POSITION_JUMP),
        (lambda k: (k - 1, 1e-7 * (k - 1)), Fault.DUPLICATE_SAMPLE),
        (lambda k: (k - 3, 1e-7 * (k - 3)), Fault.OUT_OF_ORDER_SAMPLE),
    ],
    ids=["nan", "jump", "duplicate", "out-of-order"],
)
def test_injected_bad_samples(harness, make, fault):
    before = harness.mirror.fault_count
    command, status, _est, expected = harness.send(*make(harness.k))
    assert command == 0.0 and math.isfinite(command)
    assert status[FIELD["fault"]] == fault.value
    assert status[FIELD["fault_count"]] == before + 1
    assert expected.fault is fault
    command, status, _est, expected = harness.good()
    assert command == expected.output.force_n and status[FIELD["fault"]] == 0


def test_latch_and_reset(harness):
    for i in range(LATCH):
        command, status, _est, _ = harness.send(harness.k + i, math.nan)
        assert command == 0.0
    harness.k += LATCH
    assert status[FIELD["fault_latched"]] == 1.0
    command, status, _est, _ = harness.good()
    assert command == 0.0 and status[FIELD["fault"]] == Fault.LATCHED.value
    assert status[FIELD["fault_reset"]] == 0.0
    assert harness.call(harness.reset_fault).success
    harness.fault_resets_made += 1
    harness.mirror.reset_fault()
    command, status, _est, expected = harness.good()
    assert status[FIELD["fault_latched"]] == 0.0 and status[FIELD["fault"]] == 0
    assert status[FIELD["fault_reset"]] == 1.0
    assert command == expected.output.force_n
    assert harness.good()[1][FIELD["fault_reset"]] == 0.0


def test_reset_estimates(harness):
    harness.good(20)
    assert harness.mirror.controller.estimates != list(
        harness.scenario.controller.initial_estimates
    )
    assert harness.call(harness.reset_estimates).success
    harness.mirror.controller.reset_estimates()
    k = harness.k
    command, status, estimates, expected = harness.good()
    assert list(estimates) == harness.mirror.controller.estimates
    assert command == expected.output.force_n
    assert status[FIELD["last_change_sample"]] == k
    assert status[FIELD["estimates_reset"]] == 1.0
    assert harness.good()[1][FIELD["estimates_reset"]] == 0.0


def test_the_param_and_call_commands(harness, capsys):
    """`precision-stage param` / `call`: ros2 param and ros2 service call for machines
    without the ros2 CLI, through the same services."""
    from precision_stage_ros.app.cli import main

    # Each command is a new DDS participant, which takes a moment to discover: the
    # encoder watchdog must not fire meanwhile.
    (result,) = harness.set(Parameter("encoder_timeout_s", Parameter.Type.DOUBLE, 600.0))
    assert result.successful
    harness.good()
    assert main(["param", "set", "controller", "ks_n_s_per_m", "75", *PATIENT]) == 0
    assert capsys.readouterr().out == ("/controller: ks_n_s_per_m = 75.0, from its next sample\n")
    harness.mirror.configure(replace(harness.mirror.params, ks_n_s_per_m=75.0))
    command, _status, _est, expected = harness.good()
    assert command == expected.output.force_n
    assert main(["param", "get", "controller", "ks_n_s_per_m", *PATIENT]) == 0
    assert capsys.readouterr().out == "ks_n_s_per_m: 75.0\n"

    assert main(["param", "set", "controller", "ks_n_s_per_m", "-5", *PATIENT]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: /controller refused ks_n_s_per_m = -5: ") and "-5" in err
    assert main(["param", "set", "controller", "mode", "turbo", *PATIENT]) == 2
    assert "turbo" in capsys.readouterr().err
    assert main(["param", "get", "controller", "nosuch", *PATIENT]) == 2
    assert capsys.readouterr().err == "error: /controller has no parameter 'nosuch'\n"
    assert main(["param", "list", "controller", *PATIENT]) == 0
    assert "fault_latch_count: 3\n" in capsys.readouterr().out

    assert main(["call", "controller", "reset_estimates", *PATIENT]) == 0
    assert capsys.readouterr().out.startswith("/controller/reset_estimates: ")
    harness.mirror.controller.reset_estimates()
    command, status, estimates, expected = harness.good()
    assert status[FIELD["estimates_reset"]] == 1.0
    assert list(estimates) == harness.mirror.controller.estimates
    assert command == expected.output.force_n

    for argv, needle in (
        (["param", "get", "controller", "ks_n_s_per_m", "70"], "too many"),
        (["param", "list", "controller", "ks_n_s_per_m"], "too many"),
        (["param", "set", "controller", "ks_n_s_per_m"], "a value is needed"),
        (["param", "set", "controller", "ks_n_s_per_m", "[1, "], "not valid YAML"),
        (["param", "set", "controller", "ks_n_s_per_m", "fast"], "wrong type"),
    ):
        assert main(argv) == 2
        assert needle in capsys.readouterr().err, argv

    assert main(["param", "get", "nobody", "x", "--timeout", "0.5"]) == 2
    assert "node /nobody did not answer within 0.5 s" in capsys.readouterr().err


def test_encoder_watchdog_latches_a_fault(harness):
    (result,) = harness.set(Parameter("encoder_timeout_s", Parameter.Type.DOUBLE, 0.2))
    assert result.successful
    harness.good()  # the change takes effect at this sample
    time.sleep(0.8)  # no samples: the watchdog fires
    harness.mirror.watchdog_expired()
    command, status, _est, expected = harness.good()
    assert command == 0.0 and status[FIELD["fault_latched"]] == 1.0
    assert status[FIELD["watchdog_expired"]] == 1.0
    assert status[FIELD["fault"]] == Fault.LATCHED.value
    assert status[FIELD["fault_count"]] == expected.fault_count
    assert harness.call(harness.reset_fault).success
    harness.fault_resets_made += 1
    harness.mirror.reset_fault()
    command, status, _est, expected = harness.good()
    assert status[FIELD["fault_latched"]] == 0.0 and command == expected.output.force_n


def test_unreadable_encoder_message_is_a_counted_fault(harness):
    harness.encoder_pub.publish(b"\x00\x01\x00\x00\x07")  # a truncated JointState
    harness.unreadable_sent += 1
    harness.mirror.reject_unreadable()
    command, status, _est, expected = harness.good()
    assert harness.proc.poll() is None  # still running
    assert command == expected.output.force_n
    assert status[FIELD["fault_count"]] == harness.mirror.fault_count


def test_the_log_of_all_the_above_replays_exactly(harness):
    """Whatever this module did before (live changes, resets, injected NaN, jump,
    duplicate, out-of-order and unreadable samples, the watchdog), the logger
    recorded it, and replay re-runs it to the last bit."""
    from precision_stage_ros.analysis.replay import replay_controller
    from precision_stage_ros.analysis.report import analyze
    from precision_stage_ros.io.mcap_log import read_log

    harness.good(5)
    assert harness.stop_logger() == 0, harness.logger.stderr.read().decode()[-3000:]
    run = read_log(harness.log_path)
    assert run.complete
    replay = replay_controller(run)
    assert replay.samples == run.counts["/controller/command"] > 0
    assert replay.max_command_difference_n == 0.0
    assert replay.max_estimate_difference == 0.0
    # Every event the log holds was applied, and the log holds what this module did.
    events = analyze(harness.log_path).interventions
    assert replay.parameter_changes == len(events.changes) >= harness.changes_made
    assert replay.resets == len(events.estimates_reset_at) + len(events.fault_reset_at)
    assert len(events.fault_reset_at) >= harness.fault_resets_made
    assert len(run.joint_states("/stage/encoder").undecodable) == harness.unreadable_sent
    # Read a window at a time, as a long log is, it tells the same story: stamps that
    # went back (the duplicate and out-of-order samples), unreadable samples, changes,
    # resets and the watchdog, in whichever window they fell.
    from precision_stage_ros.io.mcap_reader import McapReader

    with McapReader(harness.log_path) as reader:
        window_messages = reader.message_count() // 8
    analyze_both_ways(harness.log_path, window_messages)
    assert replay_both_ways(harness.log_path, window_messages) == replay
