"""``precision-stage play LOG --drive controller``: a logged run as a running
controller's bench, through ROS itself (the publishing side).

The driver takes the stage's place: it publishes the logged ``stage/encoder``
samples one at a time, byte for byte, waits for the controller's command (and
estimates and status) of each, and only then sends the next, as the lock-step
stage does. It also publishes the stage's shared parameters as a start snapshot,
so a controller that disagrees on the sample rate refuses as it would with the
stage, and ``stage/done`` at the end. The comparison is
:func:`precision_stage_ros.analysis.bench.compare_answers`.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterEvent
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt64

from ..analysis.bench import Answers
from ..errors import PipelineError
from ..io.cdr import decode_joint_state
from ..io.mcap_log import LoggedRun
from ..io.messages import STATUS_FIELDS
from ..io.topics import (
    COMMAND_TOPIC,
    CONTROLLER_TELEMETRY_TOPIC,
    DONE_TOPIC,
    ENCODER_TOPIC,
    ESTIMATES_TOPIC,
    PARAMETERS_TOPIC,
    PLAYER_NODE,
    STATUS_TOPIC,
)
from ..params.values import SHARED_PARAMETERS
from .lifecycle import leaving_after
from .parameters import SNAPSHOT_QOS
from .qos import DATA_QOS, DONE_QOS
from .rclpy_private import raw_publish, take


class Driver:
    def __init__(self, run: LoggedRun, encoder: list[bytes], *, namespace: str = ""):
        self.run = run
        self.encoder = encoder
        self.context = Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(PLAYER_NODE, namespace=namespace or None, context=self.context)
        node = self.node
        self.encoder_pub = node.create_publisher(JointState, ENCODER_TOPIC, DATA_QOS)
        self.done_pub = node.create_publisher(UInt64, DONE_TOPIC, DONE_QOS)
        self.snapshot_pub = node.create_publisher(ParameterEvent, PARAMETERS_TOPIC, SNAPSHOT_QOS)
        self.subs = {
            topic: node.create_subscription(JointState, topic, lambda _m: None, DATA_QOS, raw=True)
            for topic in (COMMAND_TOPIC, ESTIMATES_TOPIC, STATUS_TOPIC)
        }
        self._publish_stage_snapshot()

    def _publish_stage_snapshot(self) -> None:
        """The logged stage's shared values, as the stage's start snapshot says them."""
        values = self.run.parameters("stage")
        event = ParameterEvent()
        event.node = self.node.get_fully_qualified_name()
        event.new_parameters = [
            Parameter(name, value=float(values[name])).to_parameter_msg()  # type: ignore[arg-type]
            for name in SHARED_PARAMETERS
            if name in values
        ]
        self.snapshot_pub.publish(event)

    def wait_for_controller(self, timeout_s: float) -> None:
        """Until a controller subscribes to the encoder (it does last, once its own
        readers are there) and publishes commands."""
        deadline = time.monotonic() + timeout_s
        batches = self.node.resolve_topic_name(CONTROLLER_TELEMETRY_TOPIC)
        status = self.subs[STATUS_TOPIC].topic_name
        count = self.node.count_publishers
        batching_since: float | None = None
        while time.monotonic() < deadline:
            # Its timing goes on its batch topic always; its status there only when it
            # batches its estimates and status too. Judged over half a second, as
            # discovery may show one of its publishers before the other.
            if count(batches) > 0 and count(status) == 0:
                batching_since = batching_since or time.monotonic()
                if time.monotonic() - batching_since > 0.5:
                    raise PipelineError(
                        f"the controller publishes {batches}: it batches its estimates and "
                        "status (telemetry_batch_samples > 1), and --drive compares them "
                        "sample by sample; start it with -p telemetry_batch_samples:=1"
                    )
            else:
                batching_since = None
            if (
                self.encoder_pub.get_subscription_count() > 0
                and self.subs[COMMAND_TOPIC].get_publisher_count() > 0
            ):
                return
            time.sleep(0.02)
        raise PipelineError(
            f"no controller answered on {self.subs[COMMAND_TOPIC].topic_name} within "
            f"{timeout_s:g} s (start controller_node with -p command_subscribers:=1, or "
            "with a logger too)"
        )

    def drive(self, *, sample_timeout_s: float) -> Answers:
        encoder = self.encoder
        names = tuple(self.run.joint_states(ESTIMATES_ABS).names)
        n = len(encoder)
        stamps = np.zeros(n, dtype=np.int64)
        force = np.zeros(n)
        theta = np.zeros((n, len(names)))
        error = np.zeros(n)
        saturated = np.zeros(n, dtype=bool)
        err_at, sat_at = STATUS_FIELDS.index("error_m"), STATUS_FIELDS.index("saturated")
        publish_encoder = raw_publish(self.encoder_pub)
        for k, data in enumerate(encoder):
            stamp = decode_joint_state(data).stamp_ns
            publish_encoder(data)
            got = self._answers(stamp, sample_timeout_s, k)
            stamps[k] = stamp
            force[k] = got[COMMAND_TOPIC].effort[0]
            theta[k] = got[ESTIMATES_TOPIC].position
            error[k] = got[STATUS_TOPIC].position[err_at]
            saturated[k] = got[STATUS_TOPIC].position[sat_at] > 0.5
        self.done_pub.publish(UInt64(data=n))
        # The end marker must reach the controller before we leave (it is latched,
        # but only while we are there to hold it).
        self.done_pub.wait_for_all_acked(Duration(seconds=sample_timeout_s))
        return Answers(
            stamp_ns=stamps,
            force_n=force,
            estimates=theta,
            estimate_names=names,
            error_m=error,
            saturated=saturated,
        )

    def _answers(self, stamp: int, timeout_s: float, k: int) -> dict[str, Any]:
        """The command, estimates and status the controller sent for ``stamp``."""
        got: dict[str, Any] = {}
        deadline = time.monotonic() + timeout_s
        while len(got) < len(self.subs):
            idle = True
            for topic, sub in self.subs.items():
                if topic in got:
                    continue
                data = take(sub)
                if data is None:
                    continue
                idle = False
                record = decode_joint_state(data)
                if record.stamp_ns == stamp:
                    got[topic] = record
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(set(self.subs) - set(got)))
                raise PipelineError(
                    f"the controller did not answer logged sample {k} within "
                    f"{timeout_s:g} s (no {missing})"
                )
            if idle:
                time.sleep(0.0001)
        return got


ESTIMATES_ABS = "/" + ESTIMATES_TOPIC


@contextmanager
def driving(
    run: LoggedRun,
    encoder: list[bytes],
    *,
    namespace: str,
    controller_timeout_s: float,
) -> Iterator[Driver]:
    """A driver whose controller is there; ``encoder``: the logged stage/encoder
    messages, in order, as recorded. The caller reports what it drove before the
    block ends: leaving the graph can hang in Fast DDS (``leaving_after``), and what
    was measured is out by then."""
    driver = Driver(run, encoder, namespace=namespace)
    with leaving_after(driver.node, driver.context):
        driver.wait_for_controller(controller_timeout_s)
        yield driver
