"""The stage in lock-step (``pacing: lockstep``, the default): per sample, publish the
encoder sample, wait for its command (``await_command``), integrate. Functions of a
:class:`.stage_node.StageNode`; :mod:`.stage_paced` is the same against the wall clock."""

from __future__ import annotations

import math
import os
import time
from typing import TYPE_CHECKING, Any

from ..io.cdr import encode_time_only, make_record
from ..io.messages import StageTimingRecord
from ..io.topics import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    STATE_TOPIC,
    sample_time_ns,
)
from ..io.topics import STAGE_TIMING_TOPIC as TIMING_TOPIC
from ..model.plant import Plant
from .parameters import publishers_of
from .rclpy_private import raw_publish, sim_time_follower
from .stage_paced import PROGRESS_STEPS, not_recorded

if TYPE_CHECKING:
    from .stage_node import StageNode


def await_command(stage: StageNode, t_ns: int) -> tuple[float, bool]:
    """(force, answered) for sample t_ns."""
    started = time.perf_counter_ns()
    answer = take_command_for(stage, t_ns, started)
    if stage.command_spin_ns:
        # The CPU time spent looking (the summary's command_spin_s).
        stage.spin_ns += min(time.perf_counter_ns() - started, stage.command_spin_ns)
    return answer


def take_command_for(stage: StageNode, t_ns: int, started: int) -> tuple[float, bool]:
    deadline = started + int(stage.command_timeout_s * 1e9)
    # Look first (command_spin_us), then block: see the parameter's description.
    spin_until = started + stage.command_spin_ns
    take_command = stage.take_command
    waiter = stage.waiter
    while True:
        data = take_command()
        while data is not None:
            command = stage.shapes.read_command(data)
            if command.stamp_ns == stage.last_answered_ns:
                # A controller answers each sample once: a second answer to the
                # last one is a second controller (another run, or node set).
                stage.peer_lost = (
                    f"sample {t_ns} ns was answered twice: controller/command has the "
                    f"publishers {', '.join(publishers_of(stage.node, COMMAND_TOPIC))}; "
                    "another controller shares this topic, so the run ended"
                )
                return 0.0, False
            if command.stamp_ns == t_ns:
                stage.last_answered_ns = t_ns
                force = command.effort[0] if command.effort else math.nan
                if not math.isfinite(force):
                    stage.invalid_commands += 1
                    return 0.0, True
                return float(force), True
            stage.stale_commands += 1
            data = take_command()
        now = time.perf_counter_ns()
        if now >= deadline:
            return 0.0, False
        if now < spin_until:
            if waiter.stop_requested():
                return 0.0, False
            os.sched_yield()
            continue
        waiter.wait(deadline - now, with_services=False)
        if waiter.interrupted:
            return 0.0, False


def loop_lockstep(
    stage: StageNode, n: int, dt: float, rate: float, plant: Plant, encoder: Any, latency_ns: Any
) -> tuple[bytes, bytes] | None:
    """The samples; returns the last state and timing messages, not yet published."""
    encoder_cdr, state_cdr = stage.shapes.encoder, stage.shapes.state
    timing_cdr = stage.shapes.stage_timing
    recording = TIMING_TOPIC in stage.telemetry.send
    timing_pub = stage.telemetry.send.get(TIMING_TOPIC, not_recorded)
    clock_ns = time.perf_counter_ns
    progress_every = max(1, n // PROGRESS_STEPS)
    lag_every = stage._lag_every()
    encoder_pub = raw_publish(stage.encoder_pub)
    clock_pub, state_pub = stage.telemetry.send[CLOCK_TOPIC], stage.telemetry.send[STATE_TOPIC]
    follow_sim_time = sim_time_follower(stage.node)
    previous_state: bytes | None = None
    previous_timing = b""
    add_round_trip, add_integration = stage.round_trips.add, stage.integrations.add
    for k in range(n):
        if k % lag_every == 0:
            stage._hold_for_logger(k)
            if stage.waiter.interrupted or stage.peer_lost:
                break
        t_ns = sample_time_ns(k, rate)
        t = k * dt
        x, v = plant.position_m, plant.velocity_m_per_s
        measured = encoder.measure(x, t)
        sent = clock_ns()
        encoder_pub(encoder_cdr(t_ns, (measured,)))
        # The controller is at work now; what follows overlaps with it.
        if previous_state is not None:
            state_pub(previous_state)
            timing_pub(previous_timing)
        clock_pub(encode_time_only(t_ns))
        follow_sim_time(t_ns)
        force, answered = await_command(stage, t_ns)
        if stage.waiter.stop_requested() or stage.peer_lost:
            break
        round_trip_ns = clock_ns() - sent
        latency_ns.add(round_trip_ns)
        add_round_trip(round_trip_ns / 1e3)
        if not answered:
            stage.missed_samples += 1
        # Unanswered samples for peer_timeout_s (a restarted controller is back
        # well within it): the controller is gone, stopped or stuck.
        stage._watch_controller(answered, k, n)
        previous_state = state_cdr(t_ns, (x,), (v,), (force,))
        stepping = clock_ns()
        plant.step(force, t, dt)
        integration_us = (clock_ns() - stepping) / 1e3
        add_integration(integration_us)
        if recording:
            previous_timing = timing_cdr(
                t_ns,
                make_record(
                    StageTimingRecord,
                    (k, round_trip_ns / 1e3, integration_us, math.nan, k if answered else -1),
                ).vector(),
            )
        if stage._sample_done(k, n, progress_every):
            break
    return None if previous_state is None else (previous_state, previous_timing)
