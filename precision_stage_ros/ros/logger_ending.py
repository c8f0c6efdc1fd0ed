"""How the logger ends a run: the measurements that come after the last sample, the
messages still in flight from peers on the graph, and the verdict written into the log
(complete, cut short, and why). Functions of a :class:`.logger_node.LoggerNode`."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from ..errors import PipelineError
from ..io.mcap_log import RunRecord
from ..io.topics import (
    COMMAND_TOPIC,
    CONTROLLER_TIMING_TOPIC,
    ENCODER_TOPIC,
    STAGE_TIMING_TOPIC,
    STATE_TOPIC,
    STATUS_TOPIC,
)
from .recorded import STAGE_SAMPLE_TOPICS
from .telemetry import STOP_COLLECT_S

if TYPE_CHECKING:
    from .logger_node import LoggerNode

BATCH_PAUSE_S = 0.005
MEASUREMENT_WAIT_S = 3.0


def collect_measurements(logger: LoggerNode) -> None:
    """The timing travels in batches of 100 samples, behind the data: wait (up to
    MEASUREMENT_WAIT_S) until each timing topic holds as many messages as the data it
    times, stage/timing the stage's samples and controller/timing the answers (seen:
    a run whose log lacked 900 of its 20 000 controller timings, the logger having
    left as soon as the data was whole)."""
    if not logger.timing_expected:
        return
    counts = logger.writer.message_counts
    pairs = [
        (logger.by_topic[timing].topic_name, logger.by_topic[data].topic_name)
        for timing, data in (
            (STAGE_TIMING_TOPIC, STATE_TOPIC),
            (CONTROLLER_TIMING_TOPIC, STATUS_TOPIC),
        )
    ]
    deadline = time.monotonic() + MEASUREMENT_WAIT_S
    while any(counts[t] < counts[d] for t, d in pairs) and time.monotonic() < deadline:
        logger.waiter.wait(20_000_000)
        if logger.waiter.interrupted:
            break
        logger._drain_all()


def collect_in_flight(logger: LoggerNode) -> None:
    """On a stop, the stage and the controller may still be sending: the messages
    of the sample the signal came in (seen: the state the stage published as the
    signal came reached us after our last drain), the batches they had not filled
    (io/batch.py), and what our shared-memory port had no room for, sent again
    only at their next heartbeat. They stay until we have acknowledged all of it
    (up to STOP_FLUSH_S), so we stay while they are on the graph, up to
    STOP_COLLECT_S, and record it all. Leaving when nothing had come for 0.5 s
    lost 311 encoder samples awaiting that repair (make test WORKERS=2)."""
    deadline = time.monotonic() + STOP_COLLECT_S
    topics = [sub.topic_name for sub in logger.batch_subs] + [
        logger.by_topic[topic].topic_name for topic in (ENCODER_TOPIC, COMMAND_TOPIC)
    ]
    while time.monotonic() < deadline and any(
        logger.node.count_publishers(topic) for topic in topics
    ):
        time.sleep(BATCH_PAUSE_S)
        logger._drain_all()
        logger._report_progress()
    logger._drain_all()


def conclude(logger: LoggerNode, lost: bool) -> None:
    """Say in the log how the run ended; a run that did not end well is an error."""
    if logger.waiter.interrupted:
        return  # a signal: the default outcome says so (the graph may be gone)
    counts = {topic: logger.writer.message_counts[topic] for topic in logger.per_sample_topics}
    expected = logger.expected_samples
    if logger.complete():
        logger.outcome = RunRecord(outcome="complete", expected_samples=expected)
        return
    if lost:
        reason = (
            f"the stage stopped mid-run without ending it (no encoder sample for "
            f"{logger.peer_timeout_s:g} s); recorded {counts}"
        )
        if logger.own_stall_s:
            reason = (
                f"the logger itself did not run for {logger.own_stall_s:.3g} s (stopped, or "
                f"starved of CPU), and after it ran again no encoder sample came for "
                f"{logger.peer_timeout_s:g} s: the run went on or ended without it; "
                f"recorded {counts}"
            )
        logger.outcome = RunRecord(outcome="stage_lost", expected_samples=None, reason=reason)
        raise PipelineError(f"logger: {logger.outcome.reason}; the log is marked as cut short")
    if expected is None:
        return
    missing = logger.missing_snapshots()
    stage_topics = [logger.by_topic[topic].topic_name for topic in STAGE_SAMPLE_TOPICS]
    if not missing and all(counts[topic] >= expected for topic in stage_topics):
        # Every sample of the stage is here. The controller's topics may hold
        # fewer: samples it did not answer in time (the stage applied 0 N and
        # counted them); the log holds every answer that was sent.
        answered = min(counts[topic] for topic in counts if topic not in stage_topics)
        logger.outcome = RunRecord(
            outcome="complete",
            expected_samples=expected,
            reason=f"the log holds {answered} answers of the controller for {expected} samples",
        )
        return
    logger.outcome = RunRecord(
        outcome="incomplete",
        expected_samples=expected,
        reason=f"after the end of the run ({expected} samples) the logger had "
        f"{counts}" + (f" and no parameter record of {', '.join(missing)}" if missing else ""),
    )
    raise PipelineError(f"logger: {logger.outcome.reason}")
