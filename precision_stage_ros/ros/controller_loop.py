"""The controller's loop (``answer_samples``): each encoder sample taken as it comes, checked
by the supervisor, answered with its command, then the estimates and the status, until the
stage says the run is done. A function of a :class:`.controller_node.ControllerNode`."""

from __future__ import annotations

import math
import os
import time
from typing import TYPE_CHECKING

from ..errors import LogError, PipelineError
from ..io.cdr import make_record
from ..io.messages import ControllerTimingRecord, StatusRecord, message_shapes
from ..io.topics import CONTROLLER_TIMING_TOPIC as TIMING_TOPIC
from ..io.topics import (
    ESTIMATES_TOPIC,
    STATUS_TOPIC,
    sample_index,
)
from ..model.safety import Fault
from ..params.schema import as_float
from .diagnostics import Window
from .peers import DISCOVERY_GRACE_S
from .rclpy_private import entity_id, raw_publish, sim_time_follower, take, taker
from .waitset import SERVICE_POLL_SAMPLES

if TYPE_CHECKING:
    from .controller_node import ControllerNode

IDLE_WAIT_NS = 100_000_000
"""The longest wait between samples (ns), so that a stop or a stalled stage is seen."""


def watchdog_reason(*, silent_s: float, own_gap_s: float, queued: bool, timeout_s: float) -> str:
    """Why the watchdog latches, from what the loop saw on waking: the encoder silent for
    ``silent_s``, the loop itself not run for ``own_gap_s``, a sample ``queued`` or not.

    - A sample waited in our queue: the stall was ours alone.
    - Nothing queued after a gap of our own past the timeout: the encoder was silent too,
      and which began it cannot be told from here (our DDS threads did not run either).
      Both facts, never only ours: a stage stopped while a busy machine starved the
      controller was reported as the controller's stall alone (fresh-clone CI beside
      busy_suite, 2026-12-22).
    - Otherwise the encoder's silence."""
    own = f"the controller itself did not run for {own_gap_s:.3g} s (stopped, or starved of CPU)"
    if queued:
        return own
    if own_gap_s > timeout_s:
        return (
            f"no encoder sample for {silent_s:.3g} s, {own_gap_s:.3g} s of it while "
            f"the controller itself did not run (stopped, or starved of CPU)"
        )
    return f"no encoder sample for {silent_s:.3g} s"


def answer_samples(controller: ControllerNode) -> bool:
    """The loop; False when a stop signal ended it."""
    assert controller.waiter is not None
    waiter, encoder_sub, node = controller.waiter, controller.encoder_sub, controller.node
    follow_sim_time = sim_time_follower(node)
    shapes = message_shapes(controller.params.estimate_names)
    command_cdr, estimates_cdr, status_cdr = shapes.command, shapes.estimates, shapes.status
    timing_cdr = shapes.controller_timing
    read_encoder = shapes.read_encoder
    publish_command = raw_publish(controller.command_pub)
    publish_estimates = controller.telemetry.send[ESTIMATES_TOPIC]
    publish_status = controller.telemetry.send[STATUS_TOPIC]
    publish_timing = controller.telemetry.send.get(TIMING_TOPIC)
    clock_ns = time.perf_counter_ns
    computes, writes = Window(), Window()
    add_compute, add_write = computes.add, writes.add  # bound once: reset keeps them
    from ..analysis.identifiability import LiveExcitation

    excitation = controller.excitation = LiveExcitation(controller.params)
    faults_before = 0
    rate = controller.params.sample_rate_hz
    done = False
    idle = True
    last_sample_at: float | None = None
    last_ran_at = time.monotonic()
    encoder_ready, done_ready = entity_id(encoder_sub), entity_id(controller.done_sub)
    take_encoder = taker(encoder_sub)
    spin_ns = int(as_float(controller.values, "encoder_spin_us") * 1000)
    yield_cpu = os.sched_yield
    while not done:
        data = None
        if spin_ns and not idle:
            # Mid-run, look for the next sample first (encoder_spin_us): the
            # CPU stays awake for it instead of halting and being woken.
            spin_until = clock_ns() + spin_ns
            data = take_encoder()
            while data is None and clock_ns() < spin_until:
                if waiter.stop_requested():
                    return False
                yield_cpu()
                data = take_encoder()
        if data is None:
            # Mid-run, samples arrive every few hundred µs and services are
            # polled every SERVICE_POLL_SAMPLES; when idle, the wait serves them.
            # In lock-step one sample is queued at a time, so the loop waits, then
            # takes what the wait says is there: no take that finds nothing
            # (~3 µs each) on the way from the encoder sample to the command.
            ready = waiter.wait(IDLE_WAIT_NS, with_services=idle)
            if waiter.interrupted:
                return False
            if done_ready in ready and take(controller.done_sub) is not None:
                done = True  # answer whatever is still queued, then stop
            data = take_encoder() if done or encoder_ready in ready else None
        taken_ns = clock_ns()
        now = time.monotonic()
        # How long this loop itself did not run (SIGSTOP, a starved CPU): a gap
        # that is ours, not the encoder's, and the watchdog says so.
        own_gap_s, last_ran_at = now - last_ran_at, now
        # The stage sends a sample at least every command_timeout_s, unless it
        # announced a hold: silence past peer_timeout_s means it is gone.
        if data is None and controller.stage_watch.lost(controller._stage_present()):
            if not controller.samples:
                raise PipelineError(
                    f"controller: the stage left before the run began (stage/encoder "
                    f"has had no publisher for {controller.stage_watch.timeout_s:g} s); leaving"
                )
            raise PipelineError(
                f"controller: the stage stopped mid-run after {controller.samples} samples "
                f"without ending the run (no encoder sample for "
                f"{controller.stage_watch.timeout_s:g} s); leaving"
            )
        if (
            last_sample_at is not None
            and now - last_sample_at > controller.encoder_timeout_s
            and (data is None or own_gap_s > controller.encoder_timeout_s)
        ):
            if controller._stage_holding():
                last_sample_at = now  # not a stall: see stage/paused
                continue
            reason = watchdog_reason(
                silent_s=now - last_sample_at,
                own_gap_s=own_gap_s,
                queued=data is not None,
                timeout_s=controller.encoder_timeout_s,
            )
            controller._latch_watchdog(reason)
            last_sample_at = None  # reported once per stall
        idle = True
        while data is not None:
            try:
                sample = read_encoder(data)
            except LogError as exc:
                # No stamp, so no answer: the stage's timeout applies 0 N.
                controller.supervisor.reject_unreadable()
                node.get_logger().warning(
                    f"unreadable encoder message: {exc}", throttle_duration_sec=1.0
                )
                data = take_encoder() if done else None
                taken_ns = clock_ns()
                continue
            t_ns = sample.stamp_ns
            k = sample_index(t_ns, rate)
            now = time.monotonic()
            if now - last_ran_at > controller.encoder_timeout_s and controller.samples:
                # This sample waited in our queue while we did not run: our stall.
                controller._latch_watchdog(
                    f"the controller itself did not run for "
                    f"{now - last_ran_at:.3g} s (stopped, or starved "
                    f"of CPU)"
                )
            last_ran_at = now
            events = controller.apply_pending(k)
            position = sample.position[0] if sample.position else math.nan
            out, fault, fault_count, latched = controller.supervisor.step(k, position)
            command = command_cdr(t_ns, (), (), (out.force_n,))
            ready_ns = clock_ns()
            publish_command(command)
            written_ns = clock_ns()
            follow_sim_time(t_ns)
            publish_estimates(estimates_cdr(t_ns, controller.core.estimates))
            publish_status(
                status_cdr(
                    t_ns,
                    StatusRecord(
                        sample_index=k,
                        error_m=out.error_m,
                        sliding_error_m_per_s=out.sliding_error_m_per_s,
                        unsaturated_force_n=out.unsaturated_force_n,
                        force_n=out.force_n,
                        reference_m=out.reference_m,
                        velocity_estimate_m_per_s=out.velocity_estimate_m_per_s,
                        saturated=out.saturated,
                        adaptation_active=out.adaptation_active,
                        fault=fault,
                        fault_count=fault_count,
                        fault_latched=latched,
                        last_change_sample=controller.last_change_sample,
                        controller_started=events.started,
                        estimates_reset=events.estimates_reset,
                        fault_reset=events.fault_reset,
                        watchdog_expired=events.watchdog_expired,
                        excitation_n=out.excitation_n,
                    ).vector(),
                )
            )
            excitation.add(k, out.error_m, out.velocity_estimate_m_per_s, out.reference_m)
            compute_us, write_us = (ready_ns - taken_ns) / 1e3, (written_ns - ready_ns) / 1e3
            add_compute(compute_us)
            add_write(write_us)
            if publish_timing is not None:
                publish_timing(
                    timing_cdr(
                        t_ns,
                        make_record(ControllerTimingRecord, (k, compute_us, write_us)).vector(),
                    )
                )
            if events.changed:
                controller.record_applied_changes(t_ns, events.changed)
            if fault:  # Fault.NONE is 0: nearly every sample, one test
                if fault in (Fault.DUPLICATE_SAMPLE, Fault.OUT_OF_ORDER_SAMPLE):
                    if controller.repeated_sample is None:
                        controller.repeated_sample = k
                    controller._refuse_second_stage()
                if fault is not Fault.LATCHED:
                    node.get_logger().warning(
                        f"sample {k} rejected ({fault.name}), holding {out.force_n:g} N",
                        throttle_duration_sec=1.0,
                    )
            controller.samples += 1
            controller.stage_watch.lost(True)
            last_sample_at = now
            idle = False
            if k % SERVICE_POLL_SAMPLES == 0:
                if controller.repeated_sample is not None:
                    controller._refuse_second_stage()
                waiter.poll_services()
                if controller.diagnostics.due():
                    controller._report(computes, writes, fault_count - faults_before, latched)
                    computes.reset()
                    writes.reset()
                    faults_before = fault_count
            # A backlog (after a stall) or the end: the wait would say so too.
            data = take_encoder() if done else None
            taken_ns = clock_ns()
    if controller.repeated_sample is not None:
        # The graph may show a second stage only now (seen on fresh-clone CI: a
        # second stage whose discovery took over 2 s ran 257 samples beside the
        # first, and every check while they came showed one publisher; the run then
        # ended with a stage/done and the controller left with 0).
        controller._refuse_second_stage(wait_s=DISCOVERY_GRACE_S)
    return True
