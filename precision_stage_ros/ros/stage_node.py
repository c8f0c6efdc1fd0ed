"""The stage node: the simulated stage, driving the lock-step loop.

Per sample k, with t_k = k / sample_rate_hz:

1. publish stage/encoder (the quantised position, stamped t_k), then, while the
   controller works, stage/state of sample k-1 and /clock = t_k (or add them to
   the batch on stage/telemetry, with telemetry_batch_samples > 1);
2. wait for controller/command stamped t_k (wall-clock ``command_timeout_s``;
   past it, apply 0 N and count a missed sample);
3. integrate the plant to k+1 with that force.

Every LAG_CHECK_SAMPLES it also holds, at the sample boundary, while the logger
is more than ``max_logger_lag_samples`` behind (back-pressure).

At the end it publishes the last stage/state and stage/done (the number of
samples), waits until the controller and the logger have left (they leave
only once they have everything), prints a one-line JSON summary on stdout
and exits 0.
"""

from __future__ import annotations

if __name__ == "__main__":  # a node process: no stop signal lost during the imports
    from precision_stage_ros.ros import early_stop

    early_stop.hold()

import json
import math
import sys
import time
from collections.abc import Sequence
from functools import partial
from typing import Any

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, UInt64

from ..errors import PipelineError
from ..evaluate.simulation import make_encoder
from ..io.messages import message_shapes
from ..io.topics import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    DONE_TOPIC,
    ENCODER_TOPIC,
    LOGGER_PROGRESS_TOPIC,
    STAGE_PAUSED_TOPIC,
    STAGE_TELEMETRY_TOPIC,
    STATE_TOPIC,
)
from ..io.topics import STAGE_TIMING_TOPIC as TIMING_TOPIC
from ..model.plant import Plant
from ..params.schema import STAGE_SCHEMA, as_bool, as_float, as_int, as_str
from ..params.values import StageParams, stage_params_from_values
from .diagnostics import OK, WARN, Diagnostics, Window
from .durations import RunDurations
from .lifecycle import drive_clock_from_samples, place_threads, run_node
from .parameters import declare_schema, make_validator, publish_snapshot
from .peers import PeerWatch, check_shared_parameters, refuse_other_publishers
from .qos import DATA_QOS, DONE_QOS, LATEST_QOS
from .rclpy_private import take, taker
from .stage_lockstep import loop_lockstep
from .stage_paced import loop_paced
from .telemetry import STOP_FLUSH_S, Telemetry
from .waitset import SERVICE_POLL_SAMPLES, SampleWaitSet, wait_until

LAG_CHECK_SAMPLES = 256


class StageNode:
    def __init__(
        self, *, context: Any = None, node_name: str = "stage", allow_unknown: bool = False
    ):
        self.node = Node(node_name, context=context)
        drive_clock_from_samples(self.node)
        values = declare_schema(self.node, STAGE_SCHEMA, allow_unknown=allow_unknown)
        place_threads("stage", values)
        self.values = values
        self.shapes = message_shapes(())
        self.params: StageParams = stage_params_from_values(values)
        self.command_timeout_s = as_float(values, "command_timeout_s")
        self.command_spin_ns = int(as_float(values, "command_spin_us") * 1000)
        self.pacing = as_str(values, "pacing")
        self.hold_late = as_str(values, "late_command_policy") == "hold"
        self.release_late = RunDurations()
        self.spin_ns = 0
        # Only command_timeout_s is dynamic; a float store is atomic, and the
        # loop reads it once per sample, so a change applies at a sample boundary.
        self.node.add_on_set_parameters_callback(
            make_validator(
                STAGE_SCHEMA, lambda: self.values, stage_params_from_values, self._accept
            )
        )
        node = self.node
        self.encoder_pub = node.create_publisher(JointState, ENCODER_TOPIC, DATA_QOS)
        # /clock and stage/state: only the logger reads them (per sample, or batched).
        self.telemetry = Telemetry(
            node,
            {CLOCK_TOPIC: Clock, STATE_TOPIC: JointState},
            batch_samples=as_int(values, "telemetry_batch_samples"),
            batch_topic=STAGE_TELEMETRY_TOPIC,
            measurements=(TIMING_TOPIC,) if as_bool(values, "record_timing") else (),
        )
        self.done_pub = node.create_publisher(UInt64, DONE_TOPIC, DONE_QOS)
        self.diagnostics = Diagnostics(node, "stage")
        self.round_trips, self.integrations = Window(), Window()
        self.missed_reported = 0
        # Raw: the loop reads and writes CDR itself (cdr.py), which is several
        # times cheaper than rclpy's conversion to and from Python messages.
        self.command_sub = node.create_subscription(
            JointState, COMMAND_TOPIC, lambda _msg: None, DATA_QOS, raw=True
        )
        self.take_command = taker(self.command_sub)
        self.snapshot_pub = publish_snapshot(node)
        self.waiter = SampleWaitSet(node, [self.command_sub])
        # Back-pressure from the logger (see _hold_for_logger).
        self.max_logger_lag = as_int(values, "max_logger_lag_samples")
        self.progress_sub = node.create_subscription(
            UInt64, LOGGER_PROGRESS_TOPIC, lambda _msg: None, LATEST_QOS
        )
        self.paused_pub = node.create_publisher(Bool, STAGE_PAUSED_TOPIC, LATEST_QOS)
        self.progress_waiter = SampleWaitSet(node, [self.progress_sub])
        self.logger_recorded = 0
        self.logger_holds = 0
        self.logger_hold_s = 0.0
        self.missed_samples = 0
        self.stale_commands = 0
        self.newest: tuple[int, float] = (-1, 0.0)
        """pacing: realtime: the newest command taken (its sample, its force)."""
        self.invalid_commands = 0
        self.samples_done = 0
        # Peers that vanish mid-run end it (after peer_timeout_s), rather than a run
        # going on for ever unanswered or unrecorded. Seen at start when we waited for
        # them: a controller that never answers one sample is lost too.
        waited = as_bool(values, "wait_for_subscribers")
        peer_timeout_s = as_float(values, "peer_timeout_s")
        self.controller_watch = PeerWatch(peer_timeout_s, seen=waited)
        self.logger_watch = PeerWatch(peer_timeout_s, seen=waited)
        self.needs_logger = waited and as_int(values, "state_subscribers") >= 1
        self.last_answered_ns = -1
        self.peer_lost = ""
        """Why the run ended early: a peer that left, or a second controller answering
        ("" when the run went to its end or was interrupted)."""

    def _accept(self, changes: dict[str, Any]) -> None:
        self.values = {**self.values, **changes}
        self.command_timeout_s = as_float(self.values, "command_timeout_s")

    # -- start-up ---------------------------------------------------------------

    def wait_for_subscribers(self) -> bool:
        """True once everyone listens; False on timeout or interruption."""
        if not as_bool(self.values, "wait_for_subscribers"):
            return True
        need_encoder = as_int(self.values, "encoder_subscribers")
        need_state = as_int(self.values, "state_subscribers")
        timeout_s = as_float(self.values, "subscriber_timeout_s")
        deadline = time.monotonic() + timeout_s
        # The controller first, to agree on the shared parameters before it
        # subscribes (a controller that disagrees refuses before it does).
        if wait_until(lambda: self.command_sub.get_publisher_count() >= 1, timeout_s, self.waiter):
            check_shared_parameters(
                self.node,
                self.waiter,
                own="stage",
                own_values=self.values,
                peer="controller",
                peer_topic=COMMAND_TOPIC,
                timeout_s=timeout_s,
            )
        if wait_until(
            lambda: (
                self.encoder_pub.get_subscription_count() >= need_encoder
                and self.telemetry.readers() >= need_state
                and self.command_sub.get_publisher_count() >= 1
            ),
            max(0.0, deadline - time.monotonic()),
            self.waiter,
        ):
            refuse_other_publishers(
                self.node,
                self.waiter,
                own="stage",
                topic=ENCODER_TOPIC,
                timeout_s=as_float(self.values, "peer_timeout_s"),
            )
            return not self.waiter.interrupted
        if self.waiter.interrupted:
            return False
        raise PipelineError(
            f"stage: subscribers did not appear within {self.values['subscriber_timeout_s']} s "
            f"(stage/encoder has {self.encoder_pub.get_subscription_count()} of "
            f"{need_encoder}, stage/state {self.telemetry.readers()} of "
            f"{need_state}, controller/command publishers "
            f"{self.command_sub.get_publisher_count()} of 1)"
        )

    # -- the loop -----------------------------------------------------------------

    def _read_progress(self) -> None:
        """The logger's latest count of samples recorded on every topic."""
        while (progress := take(self.progress_sub)) is not None:
            self.logger_recorded = int(progress.data)

    def _logger_lag(self, sent: int) -> int | None:
        """Samples sent but not yet recorded on every topic; None without a logger."""
        self._read_progress()
        present = self.progress_sub.get_publisher_count() > 0
        if self.needs_logger and self.logger_watch.lost(present):
            self.peer_lost = (
                f"the logger left mid-run (no publisher on logger/progress for "
                f"{self.logger_watch.timeout_s:g} s); the run ended at sample "
                f"{sent} of {self.params.samples}, unrecorded from there"
            )
        if not present:
            return None
        # Batched telemetry: up to a batch of ours and one of the controller's may be
        # sent yet unpublished, which the logger cannot have.
        return max(0, sent - self.logger_recorded - 2 * self.telemetry.slack_samples())

    def _hold_for_logger(self, sent: int) -> None:
        """Back-pressure, at a sample boundary: hold while the logger is more than
        max_logger_lag_samples behind, until it is within half of that.

        The data topics keep DATA_DEPTH samples for a reader that falls behind, so
        holding at half of that means the logger can never lose one (a disk that
        stalls, a machine that is busy). The hold is announced on stage/paused, so
        that the controller's encoder watchdog does not take it for a stall.
        """
        lag = self._logger_lag(sent)
        if lag is None or not self.max_logger_lag or lag <= self.max_logger_lag:
            return
        started = time.perf_counter()
        self.telemetry.flush()
        self.paused_pub.publish(Bool(data=True))
        try:
            while lag is not None and lag > self.max_logger_lag // 2:
                self.progress_waiter.wait(50_000_000)
                if self.progress_waiter.interrupted:
                    self.waiter.interrupted = True
                    return
                lag = self._logger_lag(sent)
        finally:
            self.paused_pub.publish(Bool(data=False))
            self.logger_holds += 1
            self.logger_hold_s += time.perf_counter() - started

    def run(self) -> dict[str, Any]:
        p = self.params
        plant = Plant(p)
        encoder = make_encoder(p)
        n, dt, rate = p.samples, p.dt_s, p.sample_rate_hz
        latency_ns = RunDurations()
        wall_start = time.perf_counter()
        loop = partial(loop_paced if self.pacing == "realtime" else loop_lockstep, self)
        last_state = loop(n, dt, rate, plant, encoder, latency_ns)
        wall_s = time.perf_counter() - wall_start
        if not self.waiter.interrupted:
            self._finish(last_state)
        else:  # what was sent is logged, as per sample
            # Leaving takes with us whatever a reader has not yet acknowledged: the
            # logger's share of the encoder too, which the controller has had. That
            # can take seconds (ros/telemetry.STOP_FLUSH_S), so the controller is told
            # that we hold, not stall: its watchdog would otherwise latch, and blame
            # us as gone after peer_timeout_s (seen once the wait was long enough).
            self.paused_pub.publish(Bool(data=True))
            self.telemetry.flush(acked_within_s=STOP_FLUSH_S, also=(self.encoder_pub,))
        return self.summary(wall_s, latency_ns)

    def _finish(self, last_state: tuple[bytes, bytes] | None) -> None:
        if last_state is not None:
            self.telemetry.send[STATE_TOPIC](last_state[0])
            if TIMING_TOPIC in self.telemetry.send:
                self.telemetry.send[TIMING_TOPIC](last_state[1])
        self.telemetry.flush()
        self.done_pub.publish(UInt64(data=self.samples_done))
        # Leave last: once the controller and the logger have gone, they have
        # everything; destroying our writers earlier could lose the tail. The
        # timeout counts from the logger's last progress: on a busy machine it can
        # still be recording seconds after the last sample (seen under two CPU
        # hogs), and leaving then takes the messages it has not read with us.
        timeout_s = as_float(self.values, "finish_timeout_s")
        deadline = time.monotonic() + timeout_s
        recorded = self.logger_recorded
        while self.encoder_pub.get_subscription_count() > 0 and not self.waiter.interrupted:
            self._read_progress()
            if self.logger_recorded != recorded:
                recorded = self.logger_recorded
                deadline = time.monotonic() + timeout_s
            elif time.monotonic() > deadline:
                break
            self.waiter.wait(5_000_000)

    def _lag_every(self) -> int:
        # Often enough that the lag cannot run far past the bound between two looks.
        # (Also where the stage looks whether the logger is still there.)
        if not self.max_logger_lag:
            return LAG_CHECK_SAMPLES
        return max(1, min(LAG_CHECK_SAMPLES, self.max_logger_lag // 4))

    def _sample_done(self, k: int, n: int, progress_every: int) -> bool:
        """Sample k is done: services, /diagnostics, progress. True when the run ends."""
        self.samples_done = k + 1
        if k % SERVICE_POLL_SAMPLES == 0:
            self._between_samples(k + 1, n)
        if (k + 1) % progress_every == 0 or k + 1 == n:
            print(json.dumps({"progress": k + 1, "samples": n}), flush=True)
        return bool(self.peer_lost)

    def _between_samples(self, done: int, n: int) -> None:
        """Every SERVICE_POLL_SAMPLES: the parameter services, and /diagnostics when due."""
        self.waiter.poll_services()
        if self.diagnostics.due():
            self._report(done, n)

    def _report(self, done: int, n: int) -> None:
        """/diagnostics: the last second's timing and what went wrong in it."""
        missed = self.missed_samples - self.missed_reported
        self.missed_reported = self.missed_samples
        level, message = (
            (WARN, f"{missed} samples without a command in time in the last second")
            if missed
            else (OK, f"sample {done} of {n}")
        )
        self.diagnostics.publish(
            level,
            message,
            {
                "samples": done,
                "expected samples": n,
                "commands late": self.missed_samples,
                "stale commands": self.stale_commands,
                "invalid commands": self.invalid_commands,
                "logger holds": self.logger_holds,
                **self.round_trips.summary("round trip"),
                **self.integrations.summary("integration"),
            },
        )
        self.round_trips.reset()
        self.integrations.reset()

    def _watch_controller(self, answering: bool, k: int, n: int) -> None:
        if self.controller_watch.lost(answering):
            self.peer_lost = (
                f"the controller stopped answering mid-run (no command for "
                f"{self.controller_watch.timeout_s:g} s); the run ended at sample "
                f"{k + 1} of {n}"
            )

    def summary(self, wall_s: float, latency_ns: RunDurations) -> dict[str, Any]:
        sim_s = self.samples_done * self.params.dt_s
        return {
            "samples": self.samples_done,
            "expected_samples": self.params.samples,
            "missed_samples": self.missed_samples,
            "stale_commands": self.stale_commands,
            "invalid_commands": self.invalid_commands,
            "wall_s": wall_s,
            "simulated_s": sim_s,
            "realtime_factor": sim_s / wall_s if wall_s > 0 else math.nan,
            "latency_median_us": latency_ns.percentile_us(50.0),
            "latency_p99_us": latency_ns.percentile_us(99.0),
            "logger_holds": self.logger_holds,
            "logger_hold_s": self.logger_hold_s,
            "command_spin_s": self.spin_ns / 1e9,
            "pacing": self.pacing,
            "deadline_misses": self.missed_samples if self.pacing == "realtime" else 0,
            "release_late_median_us": self.release_late.percentile_us(50.0),
            "release_late_max_us": self.release_late.max_us(),
            "interrupted": self.waiter.interrupted,
            "peer_lost": self.peer_lost,
        }

    def close(self) -> None:
        self.waiter.destroy()
        self.progress_waiter.destroy()


def _run(stage: StageNode) -> None:
    if stage.wait_for_subscribers():
        print(json.dumps({"summary": stage.run()}), flush=True)
        if stage.peer_lost:
            raise PipelineError(f"stage: {stage.peer_lost}")


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(
        argv,
        "stage node of precision_stage_ros",
        lambda allow: StageNode(allow_unknown=allow),
        _run,
    )


if __name__ == "__main__":
    sys.exit(main())
