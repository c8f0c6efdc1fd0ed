"""The QoS of the nodes' topics: the lock-step data, the end-of-run marker, the
latest-value topics, and the logger's readers of /rosout and /diagnostics."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..io.topics import DATA_DEPTH

# Reliable, keep-last with a deep history. Measured here, keep-all costs
# ~490 µs per round trip against ~110-190 µs for keep-last, so keep-all would
# cap the loop far below real time. The lock-step topics never have more than
# one sample in flight; only the logger could fall behind, and it would have
# to lag by DATA_DEPTH samples to lose one. It counts what it gets.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=DATA_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# The end-of-run marker is latched, so a late or busy reader still sees it.
DONE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Flow control: only the latest value matters; latched, so a late reader has it.
LATEST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# The logger's reader of /rosout, as rcl publishes it (depth 1000, reliable, transient local).
ROSOUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# The logger's reader of /diagnostics, as ros/diagnostics.py publishes them (reliable,
# volatile), deeper than the writer's 10.
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
