"""The controller node: the adaptive law as a thin adapter over the core.

For every stage/encoder sample it takes the sample index from the stamp,
runs :meth:`SupervisedController.step` (measurement checks, then the law),
and publishes controller/command (stamp copied from the encoder sample),
then controller/estimates and controller/status. Parameter changes and the
reset services are validated or queued when requested and applied before the
next sample, never within one. A watchdog latches a fault when samples stop.
"""

from __future__ import annotations

if __name__ == "__main__":  # a node process: no stop signal lost during the imports
    from precision_stage_ros.ros import early_stop

    early_stop.hold()

import sys
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, UInt64
from std_srvs.srv import Trigger

from ..errors import PipelineError
from ..io.topics import (
    COMMAND_TOPIC,
    CONTROLLER_TELEMETRY_TOPIC,
    DONE_TOPIC,
    ENCODER_TOPIC,
    ESTIMATES_TOPIC,
    STAGE_PAUSED_TOPIC,
    STATUS_TOPIC,
)
from ..io.topics import CONTROLLER_TIMING_TOPIC as TIMING_TOPIC
from ..model.safety import SupervisedController
from ..params.schema import CONTROLLER_SCHEMA, ParamValue, as_bool, as_float, as_int
from ..params.values import controller_params_from_values
from .controller_loop import answer_samples
from .diagnostics import ERROR, OK, WARN, Diagnostics, Window
from .lifecycle import drive_clock_from_samples, place_threads, run_node
from .parameters import (
    applied_changes,
    declare_schema,
    make_validator,
    publish_snapshot,
    publishers_of,
)
from .peers import PeerWatch, check_shared_parameters
from .qos import DATA_QOS, DONE_QOS, LATEST_QOS
from .rclpy_private import take
from .telemetry import STOP_FLUSH_S, Telemetry
from .waitset import SampleWaitSet, wait_until


class BoundaryEvents(NamedTuple):
    """What ``apply_pending`` did before one sample (reported in controller/status)."""

    started: bool = False
    """The first sample this controller process answers."""
    estimates_reset: bool = False
    fault_reset: bool = False
    watchdog_expired: bool = False
    changed: tuple[str, ...] = ()
    """The parameters whose new values took effect."""


NOTHING_HAPPENED = BoundaryEvents()


class ControllerNode:
    def __init__(
        self, *, context: Any = None, node_name: str = "controller", allow_unknown: bool = False
    ):
        self.node = Node(node_name, context=context)
        drive_clock_from_samples(self.node)
        node = self.node
        self.values: dict[str, ParamValue] = declare_schema(
            node, CONTROLLER_SCHEMA, allow_unknown=allow_unknown
        )
        place_threads("controller", self.values)
        self.params = controller_params_from_values(self.values)
        self.supervisor = SupervisedController(self.params)
        self.core = self.supervisor.controller
        self._pending: dict[str, ParamValue] = {}
        self._reset_estimates = False
        self._reset_fault = False
        self.encoder_timeout_s = as_float(self.values, "encoder_timeout_s")
        node.add_on_set_parameters_callback(
            make_validator(
                CONTROLLER_SCHEMA,
                lambda: {**self.values, **self._pending},
                controller_params_from_values,
                self._pending.update,
            )
        )
        self.command_pub = node.create_publisher(JointState, COMMAND_TOPIC, DATA_QOS)
        # Estimates and status: only the logger reads them (per sample, or batched).
        self.telemetry = Telemetry(
            node,
            {ESTIMATES_TOPIC: JointState, STATUS_TOPIC: JointState},
            batch_samples=as_int(self.values, "telemetry_batch_samples"),
            batch_topic=CONTROLLER_TELEMETRY_TOPIC,
            measurements=(TIMING_TOPIC,) if as_bool(self.values, "record_timing") else (),
        )
        node.create_service(Trigger, "controller/reset_estimates", self._on_reset_estimates)
        node.create_service(Trigger, "controller/reset_fault", self._on_reset_fault)
        self.snapshot_pub = publish_snapshot(node)
        self.diagnostics = Diagnostics(node, "controller")
        self.excitation: Any = None
        """The loop's excitation (analysis/identifiability.LiveExcitation), once it runs."""
        # Not in the per-sample wait: read only when the encoder watchdog is due.
        self.paused_sub = node.create_subscription(
            Bool, STAGE_PAUSED_TOPIC, lambda _msg: None, LATEST_QOS
        )
        self.stage_paused = False
        self.encoder_sub: Any = None
        self.done_sub: Any = None
        self.waiter: SampleWaitSet | None = None
        self.samples = 0
        self.repeated_sample: int | None = None
        """The first sample that came again or out of order while stage/encoder showed one
        publisher: a second stage the graph has not shown yet, or a restarted stage."""
        self.stage_watch = PeerWatch(as_float(self.values, "peer_timeout_s"))
        self.last_change_sample = -1
        # What happened between samples, reported with the next one (StatusRecord).
        self._watchdog_expired = False

    def _on_reset_estimates(self, _request: Any, response: Any) -> Any:
        self._reset_estimates = True
        response.success = True
        response.message = "θ̂ returns to initial_estimates at the next sample"
        return response

    def _on_reset_fault(self, _request: Any, response: Any) -> Any:
        self._reset_fault = True
        response.success = True
        response.message = (
            "fault cleared at the next sample" if self.supervisor.latched else "no fault is latched"
        )
        return response

    def apply_pending(self, k: int) -> BoundaryEvents:
        """Adopt accepted changes and resets: called at a sample boundary only.

        Returns what it did, for controller/status and the applied-change record.
        """
        if not (
            self._pending
            or self._reset_fault
            or self._reset_estimates
            or self._watchdog_expired
            or self.samples == 0
        ):
            return NOTHING_HAPPENED  # nearly every sample: no allocation
        fault_reset = estimates_reset = False
        if self._reset_fault:
            self._reset_fault = False
            fault_reset = self.supervisor.reset_fault()
            if fault_reset:
                self.node.get_logger().info(f"fault reset before sample {k}")
        if self._reset_estimates:
            self._reset_estimates = False
            self.core.reset_estimates()
            self.last_change_sample = k
            estimates_reset = True
        changed: tuple[str, ...] = ()
        if self._pending:
            changed = tuple(sorted(self._pending))
            self.values.update(self._pending)
            self._pending.clear()
            self.params = controller_params_from_values(self.values)
            self.supervisor.configure(self.params)
            self.encoder_timeout_s = as_float(self.values, "encoder_timeout_s")
            self.last_change_sample = k
        events = BoundaryEvents(
            started=self.samples == 0,
            estimates_reset=estimates_reset,
            fault_reset=fault_reset,
            watchdog_expired=self._watchdog_expired,
            changed=changed,
        )
        self._watchdog_expired = False
        return events

    def _latch_watchdog(self, late: str) -> None:
        """The watchdog fired: latch the fault (reported with the next sample) and say
        what was late, the encoder or this controller itself."""
        self.supervisor.watchdog_expired()
        self._watchdog_expired = True
        self.node.get_logger().error(
            f"watchdog ({self.encoder_timeout_s:g} s) after sample {self.samples}: {late}; "
            "fault latched, safe force until controller/reset_fault"
        )

    def _stage_present(self) -> bool:
        """Whether the stage is there while no encoder sample comes.

        Before the first sample its encoder publisher in the graph: a stage that
        appeared and then left without starting (it refused this controller's
        parameters, it was killed) is noticed, instead of being waited for forever
        (seen on fresh-clone CI: the stage refused, this controller had already
        subscribed and waited). Mid-run, its announced hold (stage/paused).
        """
        on_graph = self.node.count_publishers(self.encoder_sub.topic_name) >= 1
        if not self.samples:
            return on_graph
        # The hold's notice is latched: a stage that left while holding holds no more.
        return self._stage_holding() and on_graph

    def _stage_holding(self) -> bool:
        """Whether the stage announced that it holds the run for the logger (back-
        pressure); looked at only when the watchdog would otherwise fire."""
        while (notice := take(self.paused_sub)) is not None:
            self.stage_paused = bool(notice.data)
        return self.stage_paused

    def record_applied_changes(self, t_ns: int, names: tuple[str, ...]) -> None:
        """Publish the values that took effect at the sample stamped ``t_ns``, so that a
        log holds every value the law ran with, and from which sample."""
        self.snapshot_pub.publish(applied_changes(self.node, t_ns, names))

    def wait_for_subscribers(self) -> bool:
        """Wait for our readers, then subscribe to the encoder.

        Subscribing last means the stage, which waits for the encoder's
        subscribers, cannot start before our answers have somewhere to go.
        """
        waiter = SampleWaitSet(self.node, [])
        try:
            if as_bool(self.values, "wait_for_subscribers"):
                need_cmd = as_int(self.values, "command_subscribers")
                need_tel = as_int(self.values, "telemetry_subscribers")
                timeout = as_float(self.values, "subscriber_timeout_s")
                deadline = time.monotonic() + timeout

                def ready() -> bool:
                    return (
                        self.command_pub.get_subscription_count() >= need_cmd
                        and self.telemetry.readers() >= need_tel
                    )

                encoder = self.node.resolve_topic_name(ENCODER_TOPIC)
                # The stage first, to agree on the shared parameters before we go on
                # (a stage that disagrees refuses before it subscribes).
                if wait_until(
                    lambda: ready() or self.node.count_publishers(encoder) >= 1, timeout, waiter
                ):
                    # A stage seen here is one to notice leaving, even before the run.
                    self.stage_watch.seen = check_shared_parameters(
                        self.node,
                        waiter,
                        own="controller",
                        own_values=self.values,
                        peer="stage",
                        peer_topic=ENCODER_TOPIC,
                        timeout_s=timeout,
                    )
                if not wait_until(ready, max(0.0, deadline - time.monotonic()), waiter):
                    if waiter.interrupted:
                        return False
                    raise PipelineError(
                        f"controller: subscribers did not appear within {timeout} s "
                        f"(controller/command has {self.command_pub.get_subscription_count()}"
                        f" of {need_cmd})"
                    )
            if waiter.interrupted:
                return False
        finally:
            waiter.destroy()
        # Raw, like the stage: CDR is read and written by cdr.py.
        self.encoder_sub = self.node.create_subscription(
            JointState, ENCODER_TOPIC, lambda _msg: None, DATA_QOS, raw=True
        )
        self.done_sub = self.node.create_subscription(
            UInt64, DONE_TOPIC, lambda _msg: None, DONE_QOS
        )
        self.waiter = SampleWaitSet(self.node, [self.encoder_sub, self.done_sub])
        return True

    def run(self) -> None:
        """Answer encoder samples until the stage says the run is done; then wait
        until every answer is delivered."""
        answered = False
        try:
            answered = answer_samples(self)
        finally:
            # A batch not yet full goes out however the run ends: what was sent is
            # logged, as per sample (after a middleware error there is no one to send to).
            if self.node.context.ok():
                self.telemetry.flush(
                    acked_within_s=0.0 if answered else STOP_FLUSH_S, also=(self.command_pub,)
                )
        if answered:
            self._finish()

    def _refuse_second_stage(self, wait_s: float = 0.0) -> None:
        """PipelineError when stage/encoder has more than one publisher, after a sample
        came again or out of order (waiting up to ``wait_s`` for the graph to show one)."""
        assert self.waiter is not None
        deadline = time.monotonic() + wait_s
        while len(stages := publishers_of(self.node, ENCODER_TOPIC)) <= 1:
            if time.monotonic() >= deadline or self.waiter.interrupted:
                return
            self.waiter.wait(20_000_000, with_services=False)
        raise PipelineError(
            f"controller: sample {self.repeated_sample} came again or out of order, and "
            f"stage/encoder has {len(stages)} publishers ({', '.join(stages)}): another "
            "stage shares this topic; leaving"
        )

    def _report(self, computes: Window, writes: Window, new_faults: int, latched: bool) -> None:
        """/diagnostics: the last second's timing and the fault state."""
        if latched:
            level, message = ERROR, "fault latched: safe force until controller/reset_fault"
        elif new_faults:
            level, message = WARN, f"{new_faults} samples rejected in the last second"
        else:
            level, message = OK, f"{self.samples} samples answered"
        self.diagnostics.publish(
            level,
            message,
            {
                "samples answered": self.samples,
                "mode": self.params.mode.value,
                "fault latched": latched,
                "faults": self.supervisor.fault_count,
                # The least eigenvalue of the normalised information matrix over the last
                # 0.5 s, and over the run (analysis/identifiability.py): near 0, some
                # estimate's direction is not excited.
                **(
                    {
                        "excitation least eigenvalue (0.5 s)": f"{self.excitation.last_window:.3g}",
                        "excitation least eigenvalue (run)": f"{self.excitation.least:.3g}",
                    }
                    if self.excitation is not None
                    else {}
                ),
                **computes.summary("compute"),
                **writes.summary("command write"),
            },
        )

    def _finish(self) -> None:
        assert self.waiter is not None
        # Every answer delivered (acknowledged by each reliable reader: the stage
        # and the logger), then the logger gone: it leaves once it has every
        # message, and our writers must live until then, or the last samples
        # could be lost in flight.
        finish_s = as_float(self.values, "finish_timeout_s")
        for publisher in (self.command_pub, *self.telemetry.publishers):
            publisher.wait_for_all_acked(Duration(nanoseconds=int(finish_s * 1e9)))
        # Gone from every one of our topics, the timing batches' too: a participant
        # deleted while a reader's departure is still being discovered is the Fast DDS
        # deadlock of ros/lifecycle.shutdown (seen again on fresh-clone CI once only the
        # data topics were waited for here).
        wait_until(lambda: self.telemetry.all_readers() == 0, finish_s, self.waiter)
        self._let_the_stage_leave_first()

    def _let_the_stage_leave_first(self) -> None:
        """Drop our encoder subscription, which is what the stage waits for to leave,
        and wait (up to STAGE_LEAVES_FIRST_S) until it has: then nothing leaves while
        our participant is deleted. Deleting it while the stage left (the stage went
        the moment our encoder reader did) is the Fast DDS deadlock of
        ros/lifecycle.shutdown, seen twice on fresh-clone CI; the order is now logger,
        stage, controller, each leaving while the others are idle."""
        assert self.waiter is not None
        self.waiter.destroy()
        self.node.destroy_subscription(self.encoder_sub)
        self.waiter = SampleWaitSet(self.node, [self.done_sub])
        wait_until(
            lambda: self.command_pub.get_subscription_count() == 0,
            STAGE_LEAVES_FIRST_S,
            self.waiter,
        )

    def close(self) -> None:
        if self.waiter is not None:
            self.waiter.destroy()


STAGE_LEAVES_FIRST_S = 10.0
"""A reader of our commands that stays longer (a test's driver, a second logger) only
delays our exit this much."""


def _run(ctrl: ControllerNode) -> None:
    _warn_of_the_reference(ctrl)
    if ctrl.wait_for_subscribers():
        ctrl.run()


def _warn_of_the_reference(ctrl: ControllerNode) -> None:
    """The reference against its limits and the force budget (model/conditioning.py),
    once at start, as the CLI checks it before a run. The node only warns: the stage's
    duration is the stage's, so the run's length is taken from the controller's own
    view of it (its start parameters, over 60 s of reference at most)."""
    from dataclasses import replace

    from ..model.conditioning import check_reference
    from ..params.values import StageParams, stage_params_from_values

    defaults: StageParams = stage_params_from_values({})
    seconds = min(60.0, max(defaults.duration_s, 1.0))
    stage = replace(defaults, sample_rate_hz=ctrl.params.sample_rate_hz, duration_s=seconds)
    try:
        _figures, found = check_reference(stage, ctrl.params, allow=True)
    except Exception as exc:  # a check must never stop the loop
        ctrl.node.get_logger().warning(f"reference conditioning not checked: {exc}")
        return
    for violation in found:
        ctrl.node.get_logger().warning(f"reference: {violation}")


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(
        argv,
        "controller node of precision_stage_ros",
        lambda allow: ControllerNode(allow_unknown=allow),
        _run,
    )


if __name__ == "__main__":
    sys.exit(main())
