"""Standard ROS health reporting: ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``)
at 1 Hz of wall time from the stage and the controller, as ROS drivers publish it,
so that rqt_runtime_monitor, diagnostic_aggregator or Foxglove show the loop's
timing, missed samples and fault state beside everything else.

A node adds each sample's timing to a :class:`Window` (one list append per
sample) and, when :meth:`Diagnostics.due`, publishes the window's median, p99 and
max with its counters, then starts a new window.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from ..io.topics import DIAGNOSTICS

DIAGNOSTICS_TOPIC = DIAGNOSTICS
PERIOD_S = 1.0

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class Window:
    """One figure's values over the current window.

    ``add`` is the list's own ``append`` (bound once; ``reset`` empties the same
    list): 0.04 µs a value, against 0.36 µs for a histogram bin's increment in a
    method, measured here. The percentiles are computed only when the window is
    reported (once a second: a sort of the second's values, ~0.2 ms at the loop's
    rates here), the same way ``analyze`` computes them (``numpy.percentile``).
    """

    __slots__ = ("values", "add")

    def __init__(self) -> None:
        self.values: list[float] = []
        self.add = self.values.append

    def reset(self) -> None:
        self.values.clear()

    @property
    def samples(self) -> int:
        return len(self.values)

    @property
    def max_us(self) -> float:
        return max(self.values, default=0.0)

    def percentile_us(self, q: float) -> float:
        """The q-quantile (0 ≤ q ≤ 1) of the window's values (NaN with none)."""
        if not self.values:
            return float("nan")
        return float(np.percentile(self.values, 100.0 * q))

    def summary(self, name: str) -> dict[str, str]:
        return {
            f"{name} median (us)": f"{self.percentile_us(0.5):.1f}",
            f"{name} p99 (us)": f"{self.percentile_us(0.99):.1f}",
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
