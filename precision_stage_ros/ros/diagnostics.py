"""Standard ROS health reporting: ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``)
at 1 Hz of wall time from the stage and the controller, as ROS drivers publish it,
so that rqt_runtime_monitor, diagnostic_aggregator or Foxglove show the loop's
timing, missed samples and fault state beside everything else.

A node adds each sample's timing to a :class:`Window` (a histogram in whole µs:
one increment per sample, no sorting in the loop) and, when :meth:`Diagnostics.due`,
publishes the window's median, p99 and max with its counters, then starts a new
window.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

DIAGNOSTICS_TOPIC = "/diagnostics"
PERIOD_S = 1.0
HISTOGRAM_US = 5000
"""Bins of 1 µs; a value past the last (5 ms) counts in it, and the max is kept apart."""

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class Window:
    """One figure's values over the current window, as a histogram of whole µs."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.counts = [0] * HISTOGRAM_US
        self.samples = 0
        self.max_us = 0.0

    def add(self, value_us: float) -> None:
        i = int(value_us)
        self.counts[i if i < HISTOGRAM_US else HISTOGRAM_US - 1] += 1
        self.samples += 1
        if value_us > self.max_us:
            self.max_us = value_us

    def percentile_us(self, q: float) -> float:
        """The upper edge of the bin that holds the q-quantile (NaN with no values)."""
        if not self.samples:
            return float("nan")
        rank = q * self.samples
        seen = 0
        for i, count in enumerate(self.counts):
            seen += count
            if seen >= rank:
                return float(i + 1)
        return self.max_us

    def summary(self, name: str) -> dict[str, str]:
        return {
            f"{name} median (us)": f"{self.percentile_us(0.5):.0f}",
            f"{name} p99 (us)": f"{self.percentile_us(0.99):.0f}",
            f"{name} max (us)": f"{self.max_us:.1f}",
        }


class Diagnostics:
    """A node's ``/diagnostics`` publisher and the 1 Hz schedule."""

    def __init__(self, node: Node, name: str):
        self.node = node
        self.name = f"precision_stage: {name} ({node.get_fully_qualified_name()})"
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.next_s = time.monotonic() + PERIOD_S

    def due(self) -> bool:
        now = time.monotonic()
        if now < self.next_s:
            return False
        self.next_s = now + PERIOD_S
        return True

    def publish(self, level: bytes, message: str, values: Mapping[str, object]) -> None:
        status = DiagnosticStatus(
            level=level,
            name=self.name,
            message=message,
            hardware_id="precision_stage",
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(array)
