"""A run's durations in bounded memory (the stage's round trips and release delays)."""

from __future__ import annotations

import math


class RunDurations:
    """A whole run's durations for the summary in bounded memory, whatever the run's
    length (a 10-minute run is 6 million samples; they were kept and sorted once):
    a histogram of 1 µs bins up to 10 ms and 100 µs bins up to 1 s, the max exact.
    Pure Python per sample (one int() and one increment): no numpy call in the loop,
    whose stall would show as a late sample."""

    FINE_US = 10_000
    COARSE_US = 1_000_000
    COARSE_BIN_US = 100

    def __init__(self) -> None:
        self.fine = [0] * self.FINE_US
        self.coarse = [0] * (self.COARSE_US // self.COARSE_BIN_US)
        self.over = 0
        self.count = 0
        self.max_ns = -1

    def add(self, value_ns: int) -> None:
        self.count += 1
        if value_ns > self.max_ns:
            self.max_ns = value_ns
        us = value_ns // 1000
        if us < self.FINE_US:
            self.fine[us if us > 0 else 0] += 1
        elif us < self.COARSE_US:
            self.coarse[us // self.COARSE_BIN_US] += 1
        else:
            self.over += 1

    def percentile_us(self, q: float) -> float:
        """The upper edge of the bin that holds the q-th percentile (NaN: no values)."""
        if not self.count:
            return math.nan
        rank = min(self.count, int(q / 100.0 * self.count) + 1)
        seen = 0
        for i, n in enumerate(self.fine):
            seen += n
            if seen >= rank:
                return float(i + 1)
        for i, n in enumerate(self.coarse):
            seen += n
            if seen >= rank:
                return float((i + 1) * self.COARSE_BIN_US)
        return self.max_ns / 1000.0

    def max_us(self) -> float:
        return self.max_ns / 1000.0 if self.count else math.nan
