"""A node's logger-only topics (per sample or batched) and, on a stop, the wait until
every reader has acknowledged what was sent."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import UInt8MultiArray

from ..io.batch import Batcher
from .qos import DATA_QOS
from .rclpy_private import (
    raw_publish,
)

# On a stop, how long a node waits for its readers to acknowledge everything it has sent
# (the stage's and the controller's), and how long the logger stays to record it. A
# message the reader's shared-memory port had no room for (a logger behind, under
# load) is sent again only after the reader asks for it, and it asks when the next
# periodic heartbeat comes: Fast DDS's default period is 3 s (WriterTimes). 1 s lost
# 311 encoder samples and then 509 states of a run stopped by SIGTERM (make test
# WORKERS=2, and the stop test beside two CPU hogs, 2026-12-21). A wait ends at once
# when every reader has it all, so a stop is slow only when something is in repair.
STOP_FLUSH_S = 5.0
STOP_COLLECT_S = STOP_FLUSH_S + 2.0
"""How long, at most, a stopped logger stays while the stage's and the controller's
writers are on the graph (they leave as soon as it has acknowledged all they sent)."""

MEASUREMENT_BATCH_SAMPLES = 100
"""The timing topics' batch: 1 message per 100 samples (10 per second at 10 kHz)."""


class Telemetry:
    """A node's logger-only topics: published per sample, or batched (io/batch.py).

    ``send[topic]`` takes the place of that topic's ``publish`` in the loop, so the
    loop is the same either way. With ``batch_samples`` = 1 it is the publisher's
    own; otherwise the message joins the batch that goes out on ``batch_topic``.
    The ``measurements`` (the timing topics) go batched either way, at least
    MEASUREMENT_BATCH_SAMPLES at a time: two more messages per sample on these 2
    cores cost the loop a quarter of its speed (RTF 0.24-0.31 against 0.33-0.44,
    measured interleaved), and they are the logger's only.
    """

    def __init__(
        self,
        node: Node,
        topics: Mapping[str, Any],
        *,
        batch_samples: int,
        batch_topic: str,
        measurements: tuple[str, ...] = (),
    ):
        self.batch_samples = batch_samples
        self.batchers: list[Batcher] = []
        self.send: dict[str, Callable[[bytes], None]]
        self.publishers: list[Any] = []
        """Every publisher (acknowledgements are waited for on all of them)."""
        self.data_publishers: list[Any] = []
        """Those of ``topics``, whose readers the node waits for at start (the
        measurements' batches alone are for whoever records them)."""
        batch_pub = None
        if batch_samples > 1 or measurements:
            batch_pub = node.create_publisher(UInt8MultiArray, batch_topic, DATA_QOS)
            self.publishers.append(batch_pub)
        if batch_samples == 1:
            per_sample = [
                node.create_publisher(msg_type, topic, DATA_QOS)
                for topic, msg_type in topics.items()
            ]
            self.publishers += per_sample
            self.data_publishers = per_sample
            self.send = {
                topic: raw_publish(pub) for topic, pub in zip(topics, per_sample, strict=True)
            }
        else:
            assert batch_pub is not None
            self.data_publishers = [batch_pub]
            batcher = Batcher(batch_samples, tuple(topics), raw_publish(batch_pub))
            self.batchers.append(batcher)
            self.send = {topic: batcher.sender(topic) for topic in topics}
        if measurements:
            assert batch_pub is not None
            measured = Batcher(
                max(batch_samples, MEASUREMENT_BATCH_SAMPLES), measurements, raw_publish(batch_pub)
            )
            self.batchers.append(measured)
            self.send.update({topic: measured.sender(topic) for topic in measurements})

    def readers(self) -> int:
        """The fewest subscribers any of our data topics has."""
        return min(pub.get_subscription_count() for pub in self.data_publishers)

    def all_readers(self) -> int:
        """Subscribers on any of our topics, the measurements' included."""
        return sum(pub.get_subscription_count() for pub in self.publishers)

    def flush(self, *, acked_within_s: float = 0.0, also: Sequence[Any] = ()) -> None:
        """Publish what the batches hold. On a stop, with ``acked_within_s``, wait that
        long for the readers to have it, on these publishers and ``also`` (the node's
        lock-step ones): the node leaves next, and a writer destroyed with a message
        not yet acknowledged loses it."""
        for batcher in self.batchers:
            batcher.flush()
        # Every publisher, whether a batch went out now or not: the per-sample ones
        # may hold the message of the sample the stop came in (a fresh-clone CI run
        # lost the stage's last state so: encoder 5001, state 4999).
        if acked_within_s > 0:
            wait_all_acked([*self.publishers, *also], acked_within_s)

    def slack_samples(self) -> int:
        """Samples that may be sent yet unpublished here: a batch not yet full."""
        return self.batch_samples - 1


def wait_all_acked(publishers: Sequence[Any], within_s: float) -> list[Any]:
    """Wait until every reader has acknowledged everything these publishers sent, for at
    most ``within_s`` in all (not each); the publishers whose readers had not in time."""
    deadline = time.monotonic() + within_s
    unacked = []
    for pub in publishers:
        left_ns = max(0, int((deadline - time.monotonic()) * 1e9))
        if not pub.wait_for_all_acked(Duration(nanoseconds=left_ns)):
            unacked.append(pub)
    return unacked
