"""The stage against the wall clock (``pacing: realtime``): sample k released at
t₀ + k·dt, the newest command that has come by the end of its period applied over it
(``choose``), deadline misses counted. Functions of a :class:`.stage_node.StageNode`,
whose lock-step loop is untouched beside them."""

from __future__ import annotations

import math
import os
import time
from typing import TYPE_CHECKING, Any

from ..io.cdr import encode_time_only, make_record
from ..io.messages import StageTimingRecord
from ..io.topics import (
    CLOCK_TOPIC,
    STATE_TOPIC,
    sample_index,
    sample_time_ns,
)
from ..io.topics import STAGE_TIMING_TOPIC as TIMING_TOPIC
from ..model.plant import Plant
from .rclpy_private import raw_publish, sim_time_follower

if TYPE_CHECKING:
    from .stage_node import StageNode

PROGRESS_STEPS = 10
"""How many times a run says how far it is (the lock-step loop too)."""


SPIN_BEFORE_RELEASE_NS = 200_000
"""Sleep until this long before a release, then look at the clock until it: a sleep's
wake-up here is late by 50-100 µs (a timer's slack and the wake-up of a halted vCPU)."""


def sleep_until(release_ns: int) -> None:
    now = time.perf_counter_ns()
    if release_ns - now > SPIN_BEFORE_RELEASE_NS:
        time.sleep((release_ns - now - SPIN_BEFORE_RELEASE_NS) / 1e9)
    while time.perf_counter_ns() < release_ns:
        pass


def not_recorded(_message: bytes) -> None:
    """record_timing false: the timing goes nowhere (and is not made)."""


def loop_paced(
    stage: StageNode, n: int, dt: float, rate: float, plant: Plant, encoder: Any, latency_ns: Any
) -> tuple[bytes, bytes] | None:
    """The samples against the wall clock: sample k released at t₀ + k·dt, the
    newest command that has come by the end of its period applied over it."""
    encoder_cdr, state_cdr = stage.shapes.encoder, stage.shapes.state
    timing_cdr = stage.shapes.stage_timing
    timing_pub = stage.telemetry.send.get(TIMING_TOPIC, not_recorded)
    encoder_pub = raw_publish(stage.encoder_pub)
    clock_pub, state_pub = stage.telemetry.send[CLOCK_TOPIC], stage.telemetry.send[STATE_TOPIC]
    follow_sim_time = sim_time_follower(stage.node)
    clock_ns = time.perf_counter_ns
    period_ns = round(1e9 / rate)
    progress_every = max(1, n // PROGRESS_STEPS)
    lag_every = stage._lag_every()
    previous: tuple[bytes, bytes] | None = None
    applied_sample, applied_force = -1, 0.0
    stage.newest = (-1, 0.0)
    start_ns = clock_ns()  # the clock starts with the run, never before
    for k in range(n):
        if k % lag_every == 0:
            # A hold for the logger stops the clock: the schedule resumes after it.
            start_ns += hold_paced(stage, k)
            if stage.waiter.interrupted or stage.peer_lost:
                break
        release_ns = start_ns + k * period_ns
        sleep_until(release_ns)
        late_ns = clock_ns() - release_ns
        stage.release_late.add(late_ns)
        t_ns = sample_time_ns(k, rate)
        t = k * dt
        x, v = plant.position_m, plant.velocity_m_per_s
        sent = clock_ns()
        encoder_pub(encoder_cdr(t_ns, (encoder.measure(x, t),)))
        if previous is not None:
            state_pub(previous[0])
            timing_pub(previous[1])
        clock_pub(encode_time_only(t_ns))
        follow_sim_time(t_ns)
        arrived_ns = commands_until(stage, release_ns + period_ns, k, rate)
        if stage.waiter.stop_requested() or stage.peer_lost:
            break
        round_trip_ns = arrived_ns - sent if arrived_ns is not None else -1
        if round_trip_ns >= 0:
            latency_ns.add(round_trip_ns)
        else:
            stage.missed_samples += 1  # a deadline miss
        applied_sample, applied_force = choose(stage, (applied_sample, applied_force))
        stage._watch_controller(stage.newest[0] >= k - 1, k, n)
        state = state_cdr(t_ns, (x,), (v,), (applied_force,))
        stepping = clock_ns()
        plant.step(applied_force, t, dt)
        integration_ns = clock_ns() - stepping
        if round_trip_ns >= 0:
            stage.round_trips.add(round_trip_ns / 1e3)
        stage.integrations.add(integration_ns / 1e3)
        timing = timing_cdr(
            t_ns,
            make_record(
                StageTimingRecord,
                (
                    k,
                    round_trip_ns / 1e3 if round_trip_ns >= 0 else math.nan,
                    integration_ns / 1e3,
                    late_ns / 1e3,
                    applied_sample,
                ),
            ).vector(),
        )
        previous = (state, timing)
        if stage._sample_done(k, n, progress_every):
            break
    return previous


def hold_paced(stage: StageNode, k: int) -> int:
    """The hold for the logger, if one is due; how long it took (ns)."""
    held_s = stage.logger_hold_s
    stage._hold_for_logger(k)
    return round((stage.logger_hold_s - held_s) * 1e9)


def choose(stage: StageNode, applied: tuple[int, float]) -> tuple[int, float]:
    """(sample, force) applied over this sample: the newest command if it is new
    (from this sample on), else late_command_policy's."""
    if stage.newest[0] > applied[0]:
        return stage.newest
    return applied if stage.hold_late else (-1, 0.0)


def commands_until(stage: StageNode, deadline_ns: int, k: int, rate: float) -> int | None:
    """Take the commands that come until ``deadline_ns`` (at least those already
    here); keep the newest in ``stage.newest``. Returns when sample k's own command
    came (perf_counter ns), or None when it did not come in time."""
    take_command, waiter = stage.take_command, stage.waiter
    arrived: int | None = None
    # As in lock-step, command_spin_us: look (take, yield) this long before blocking.
    spin_until = time.perf_counter_ns() + stage.command_spin_ns
    while True:
        data = take_command()
        while data is not None:
            command = stage.shapes.read_command(data)
            j = sample_index(command.stamp_ns, rate)
            force = command.effort[0] if command.effort else math.nan
            if not math.isfinite(force):
                stage.invalid_commands += 1
                force = 0.0
            if j > stage.newest[0]:
                stage.newest = (j, float(force))
            else:
                stage.stale_commands += 1
            if j == k and arrived is None:
                arrived = time.perf_counter_ns()
            data = take_command()
        now = time.perf_counter_ns()
        if now >= deadline_ns or arrived is not None and stage.newest[0] >= k:
            # Sample k has its command: nothing newer can come in its period.
            return arrived
        if now < spin_until:
            if waiter.stop_requested():
                return arrived
            os.sched_yield()
            continue
        waiter.wait(deadline_ns - now, with_services=False)
        if waiter.interrupted:
            return arrived
