"""The logger node: every topic of the run, as raw CDR, into one MCAP file.

Messages are taken serialized (``raw=True``) and written unchanged, with
log_time = the simulated time they carry (their stamp; for a message without
one, the latest stamp seen), so a log replays in simulated time. ``stage/done``
(the run's sample count) is logged at its last sample's time, however far behind
the logger is when it comes: the same log time for the same run.
"""

from __future__ import annotations

if __name__ == "__main__":  # a node process: no stop signal lost during the imports
    from precision_stage_ros.ros import early_stop

    early_stop.hold()

import contextlib
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

from rclpy.node import Node
from std_msgs.msg import UInt8MultiArray, UInt64

from ..errors import LogError
from ..io.batch import BATCH_TOPICS, decode_batch
from ..io.cdr import decode_uint64, stamp_ns
from ..io.live_view import ViewedTopic
from ..io.mcap_log import RunRecord
from ..io.mcap_log_writer import McapLogWriter
from ..io.topics import (
    COMMAND_TOPIC,
    CONTROLLER_TELEMETRY_TOPIC,
    DONE_TOPIC,
    ENCODER_TOPIC,
    LOGGER_PROGRESS_TOPIC,
    PARAMETERS_TOPIC,
    PLAYER_NODE,
    STAGE_TELEMETRY_TOPIC,
    UINT8_MULTI_ARRAY,
    sample_index,
    sample_time_ns,
)
from ..params.schema import LOGGER_SCHEMA, as_bool, as_float, as_int, as_str
from .lifecycle import drive_clock_from_samples, place_threads, run_node
from .logger_ending import BATCH_PAUSE_S, collect_in_flight, collect_measurements, conclude
from .parameters import (
    declare_schema,
    publish_snapshot,
    qualified_name,
    snapshot_values,
)
from .peers import PeerWatch
from .qos import DATA_QOS, LATEST_QOS
from .rclpy_private import entity_id, taker
from .recorded import RECORDED, TIMING, Recorded, describe
from .viewer import Viewer
from .waitset import SampleWaitSet

# STOP_COLLECT_S (ros/telemetry.py): how long a stopped logger stays for what its peers
# still send while they are on the graph. 1 s was short once under the whole suite's
# load: the state the stage had published before the signal came was not yet read
# (encoder 5001, state 4999).
LOGGER_NICENESS = 10


class LoggerNode:
    def __init__(
        self, *, context: Any = None, node_name: str = "logger", allow_unknown: bool = False
    ):
        self.node = Node(node_name, context=context)
        drive_clock_from_samples(self.node)
        self.values = declare_schema(self.node, LOGGER_SCHEMA, allow_unknown=allow_unknown)
        place_threads("logger", self.values)
        # First: a viewer that cannot serve (its port in use) must not leave a log
        # file behind, which overwrite: false would then refuse to replace.
        self.viewer = (
            Viewer(self.node, self.values, self._viewed_topics())
            if as_bool(self.values, "viewer")
            else None
        )
        try:
            self.writer = McapLogWriter(
                as_str(self.values, "output_path"),
                compression=as_str(self.values, "compression"),
                chunk_size_bytes=as_int(self.values, "chunk_size_bytes"),
                overwrite=as_bool(self.values, "overwrite"),
            )
        except BaseException:
            if self.viewer is not None:
                self.viewer.close()
            raise
        self.viewed: dict[int, int] = {}
        """Writer channel → the live view's topic index."""
        self.subs: list[Any] = []
        self.channels: dict[int, tuple[int, Recorded, Any]] = {}
        for index, rec in enumerate(RECORDED):
            sub = self.node.create_subscription(
                rec.msg_type, rec.topic, lambda _m: None, rec.qos, raw=True
            )
            channel = self.writer.add_topic(sub.topic_name, rec.type_name, qos=describe(rec.qos))
            self.subs.append(sub)
            self.channels[entity_id(sub)] = (channel, rec, sub)
            if self.viewer is not None:
                self.viewed[channel] = index  # _viewed_topics is in RECORDED's order
        by_relative = {rec.topic: (channel, rec) for channel, rec, _ in self.channels.values()}
        # Batched telemetry: taken here, written to the topics its entries name.
        self.batch_subs = [
            self.node.create_subscription(
                UInt8MultiArray, topic, lambda _m: None, DATA_QOS, raw=True
            )
            for topic in (STAGE_TELEMETRY_TOPIC, CONTROLLER_TELEMETRY_TOPIC)
        ]
        self.batch_targets = {topic: by_relative[topic] for topic in BATCH_TOPICS}
        self.undecoded: dict[str, int] = {}
        self.waiter = SampleWaitSet(self.node, self.subs + self.batch_subs)
        self.latest_ns = 0
        self.first_sample_ns: int | None = None
        self.sample_rate_hz: float | None = None
        """From the stage's parameter snapshot: stage/done's log time is its last sample's."""
        self.last_log_ns: dict[int, int] = {}
        self.expected_samples: int | None = None
        self.recorded_nodes: set[str] = set()
        self.timing_expected = False
        """A node of the loop said record_timing: its timing batches are waited for."""
        self.snapshot_pub = publish_snapshot(self.node)
        # Back-pressure: the stage holds when we fall too far behind (stage_node).
        self.progress_pub = self.node.create_publisher(UInt64, LOGGER_PROGRESS_TOPIC, LATEST_QOS)
        self.per_sample_topics = [
            sub.topic_name for _, rec, sub in self.channels.values() if rec.per_sample
        ]
        self.reported = -1
        self.by_topic = {rec.topic: sub for _, rec, sub in self.channels.values()}
        self.peer_timeout_s = as_float(self.values, "peer_timeout_s")
        self.stage_watch = PeerWatch(self.peer_timeout_s)
        self.own_stall_s = 0.0
        """The longest the logger itself did not run (SIGSTOP, or starved of CPU), when
        longer than the peer timeout: the stage's silence then is not the stage's."""
        self.last_turn = time.monotonic()
        self.encoder_count_seen = 0
        # Until run() says otherwise: a signal or a failure before the end.
        self.outcome = RunRecord(
            outcome="interrupted",
            expected_samples=None,
            reason="the logger stopped before the stage ended the run",
        )

    def _viewed_topics(self) -> list[ViewedTopic]:
        """The live view's topics, all known before it serves (io/live_view.py says
        why): RECORDED's, under the names the subscriptions will have."""
        return [
            ViewedTopic(
                self.node.resolve_topic_name(rec.topic),
                rec.type_name,
                per_sample=rec.per_sample or rec.topic in TIMING,
                latched=rec.topic == PARAMETERS_TOPIC,
            )
            for rec in RECORDED
        ]

    def _drain(self, sub: Any, channel: int, rec: Recorded) -> None:
        take_one = taker(sub)
        while True:
            data = take_one()  # raw: the serialized bytes
            if data is None:
                return
            self._record(channel, rec, data)

    def _drain_batches(self, sub: Any) -> None:
        """Batched telemetry (io/batch.py): each entry to its own topic, as if it had
        come on its own. A batch that does not decode is kept as it came, on its
        own topic, rather than lost."""
        take_one = taker(sub)
        while True:
            data = take_one()
            if data is None:
                return
            try:
                entries = decode_batch(data)
            except LogError as exc:
                self.node.get_logger().warning(
                    f"a telemetry message on {sub.topic_name} is not a batch ({exc}); "
                    "recorded as it came",
                    throttle_duration_sec=1.0,
                )
                if sub.topic_name not in self.undecoded:
                    self.undecoded[sub.topic_name] = self.writer.add_topic(
                        sub.topic_name, UINT8_MULTI_ARRAY, qos=describe(DATA_QOS)
                    )
                self.writer.write(self.undecoded[sub.topic_name], self.latest_ns, data)
                continue
            for topic, message in entries:
                channel, rec = self.batch_targets[topic]
                self._record(channel, rec, message)

    def _record(self, channel: int, rec: Recorded, data: bytes) -> None:
        """Write one message, at log_time = its stamp (see the module docstring)."""
        if rec.stamped:
            t_ns = self._stamped_ns(channel, rec, data)
        elif rec.topic == DONE_TOPIC:
            t_ns = self._done_ns(data)
        else:
            t_ns = self.latest_ns
        self.writer.write(channel, t_ns, data)
        if self.viewed:
            self.viewer.view.offer(self.viewed[channel], t_ns, data)  # type: ignore[union-attr]
        try:
            if rec.topic == DONE_TOPIC:
                self.expected_samples = decode_uint64(data)
            elif rec.topic == PARAMETERS_TOPIC:
                self._snapshot(data)
        except LogError:
            self._malformed(rec.topic, len(data))

    def _stamped_ns(self, channel: int, rec: Recorded, data: bytes) -> int:
        try:
            t_ns = stamp_ns(data)
        except LogError:  # recorded all the same: the log keeps what was sent
            self._malformed(rec.topic, len(data))
            t_ns = self.latest_ns
        # Only a sample's stamp (simulated time) moves it: a node's first
        # parameter events carry its wall clock, and a fresh-clone CI run once
        # recorded one, so that stage/done got a wall-clock log time.
        if t_ns > self.latest_ns and (rec.per_sample or rec.topic in TIMING):
            self.latest_ns = t_ns
        if rec.per_sample and self.first_sample_ns is None:
            self.first_sample_ns = t_ns
        # log_time never goes back within a channel: a node started mid-run
        # stamps its first events with its clock before any sample (0).
        last = self.last_log_ns.get(channel, 0)
        if t_ns < last:
            return last
        self.last_log_ns[channel] = t_ns
        return t_ns

    def _snapshot(self, data: bytes) -> None:
        """A node's start snapshot is written at once, not at close: a log cut short by
        SIGKILL must still say how to re-run its scenario."""
        node, values = snapshot_values(data)
        if not values or node in self.recorded_nodes:
            return
        self.recorded_nodes.add(node)
        self.writer.add_parameters(node, values)
        rate = values.get("sample_rate_hz")
        if node.rsplit("/", 1)[-1] == "stage" and isinstance(rate, float) and rate > 0:
            self.sample_rate_hz = rate
        if values.get("record_timing") is True:
            self.timing_expected = True

    def _done_ns(self, data: bytes) -> int:
        """stage/done's log time: its last sample's, (count − 1) periods after the first
        (the latest stamp when that is not known, or is later). It was the latest stamp
        the logger had written when done came, which depended on how far behind it was
        (43.4 against 50.2 ms for one 503-sample run: fresh-clone CI, 2026-12-21)."""
        try:
            count = decode_uint64(data)
        except LogError:
            return self.latest_ns
        rate = self.sample_rate_hz
        if self.first_sample_ns is None or rate is None or count < 1:
            return self.latest_ns
        # As the offline writer puts it: t_k of the last sample (io/offline_log.py).
        last = sample_time_ns(sample_index(self.first_sample_ns, rate) + count - 1, rate)
        return max(self.latest_ns, last)

    def _malformed(self, topic: str, size: int) -> None:
        self.node.get_logger().warning(
            f"a {size}-byte message on {topic} does not decode; recorded as it came",
            throttle_duration_sec=1.0,
        )

    def _report_progress(self) -> None:
        counts = self.writer.message_counts
        recorded = min(counts[topic] for topic in self.per_sample_topics)
        if recorded != self.reported:
            self.reported = recorded
            self.progress_pub.publish(UInt64(data=recorded))

    def complete(self) -> bool:
        if self.expected_samples is None:
            return False
        counts = self.writer.message_counts
        return (
            all(
                counts[sub.topic_name] >= self.expected_samples
                for _, rec, sub in self.channels.values()
                if rec.per_sample
            )
            and not self.missing_snapshots()
        )

    def missing_snapshots(self) -> list[str]:
        """Nodes of the loop (publishers on stage/encoder or controller/command) that
        publish a parameter snapshot we have not recorded yet. The snapshot comes on
        a topic of its own and may be matched later than the data topics (seen here:
        a 0.3 s run ended before the controller's arrived); a log without it could
        not say how to re-run its scenario."""
        graph = self.node
        snapshotting = {
            qualified_name(info) for info in graph.get_publishers_info_by_topic(PARAMETERS_TOPIC)
        }
        loop = {
            qualified_name(info)
            for topic in (ENCODER_TOPIC, COMMAND_TOPIC)
            for info in graph.get_publishers_info_by_topic(self.by_topic[topic].topic_name)
        }
        return sorted(
            name
            for name in loop & snapshotting
            if name.lstrip("/") not in self.recorded_nodes
            # A log played back: its snapshots are those of the nodes that recorded it.
            and not (name.rsplit("/", 1)[-1] == PLAYER_NODE and self.recorded_nodes)
        )

    def _note_own_stall(self) -> None:
        """A turn of the loop comes at least every 0.1 s (its wait's timeout) plus its
        work: a gap longer than the peer timeout is ours (a 25 s SIGSTOP of the logger
        was reported as the stage's loss). What was silent then was silent to a logger
        that did not look: the stage's watch starts again."""
        now = time.monotonic()
        if now - self.last_turn > self.peer_timeout_s:
            self.own_stall_s = max(self.own_stall_s, now - self.last_turn)
            self.stage_watch.gone_since = None
        self.last_turn = now

    def _stage_lost(self, busy: bool) -> bool:
        """True once no encoder sample has come for peer_timeout_s mid-run (samples
        seen, no end-of-run marker). A stage holding for us is not silent to us: it
        holds while we are behind, and we are busy catching up then. ``busy``: the
        last wait found messages to take, so whatever we have not recorded yet may
        still be in our own queues (seen with all three nodes on one core: a starved
        logger spent over 5 s on one topic's backlog and called a live stage lost)."""
        count = self.writer.message_counts[self.by_topic[ENCODER_TOPIC].topic_name]
        flowing = count > self.encoder_count_seen or busy
        self.encoder_count_seen = count
        return self.stage_watch.lost(flowing)

    def run(self) -> None:
        self.last_turn = time.monotonic()
        drain_deadline: float | None = None
        recorded = -1
        lost = False
        while True:
            ready = self.waiter.wait(100_000_000)
            if self.waiter.interrupted:
                break
            self._note_own_stall()
            if ready:
                # Latency does not matter here, CPU does: every wake-up of a
                # wait set costs tens of µs, and the loop's two nodes share the
                # machine's two cores with us. So let messages accumulate
                # (the topics' history is DATA_DEPTH deep) and take them in batches.
                time.sleep(BATCH_PAUSE_S)
                self._drain_all()
                self._report_progress()
            if self.expected_samples is not None:
                if self.complete():
                    break
                # The timeout counts from the last message, not from the marker: on a
                # busy machine the logger can be ~1000 samples behind at the end (seen
                # under two CPU hogs: 19 077 of 20 000 /clock messages 1 s after the
                # marker), and a backlog that is still arriving is not lost data.
                now = sum(self.writer.message_counts.values())
                if now != recorded:
                    recorded = now
                    drain_deadline = time.monotonic() + as_float(self.values, "drain_timeout_s")
                elif drain_deadline is not None and time.monotonic() > drain_deadline:
                    break
            elif self._stage_lost(
                any(p not in self.channels or self.channels[p][1].per_sample for p in ready)
            ):
                lost = True
                break
        # Whatever already arrived goes into the file too.
        self._drain_all()
        if self.waiter.interrupted:
            collect_in_flight(self)
        elif not lost:
            collect_measurements(self)
        conclude(self, lost)

    def _drain_all(self) -> None:
        for channel, rec, sub in self.channels.values():
            self._drain(sub, channel, rec)
        for sub in self.batch_subs:
            self._drain_batches(sub)

    def close(self) -> None:
        if self.viewer is not None:
            self.viewer.close()
        self.waiter.destroy()
        try:
            self.writer.close(self.outcome)
        except LogError as exc:  # e.g. the disk filled up while finishing
            print(f"error: {exc}", file=sys.stderr, flush=True)


def _make(allow_unknown: bool) -> LoggerNode:
    # The loop's two nodes set the pace; the logger only has to keep up
    # on average, so on a contended machine it should yield the CPU first.
    with contextlib.suppress(OSError):
        os.nice(LOGGER_NICENESS)
    return LoggerNode(allow_unknown=allow_unknown)


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(argv, "logger node of precision_stage_ros", _make, LoggerNode.run)


if __name__ == "__main__":
    sys.exit(main())
