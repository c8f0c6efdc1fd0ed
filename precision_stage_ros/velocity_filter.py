"""Quantisation-aware velocity estimate: a first-order low-pass on the
differentiated encoder.

Raw one-sample differencing turns a single 10 nm count into 0.1 mm/s of
velocity noise at 10 kHz; the low-pass keeps the reference band and drops it.
"""

from __future__ import annotations

import math


def smoothing_factor(cutoff_hz: float, dt_s: float) -> float:
    """α = exp(-2π f_c dt) of v̂ ← α v̂ + (1-α) Δq/dt."""
    return math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


class VelocityFilter:
    __slots__ = ("alpha", "dt_s", "estimate_m_per_s", "previous_position_m")

    def __init__(self, *, cutoff_hz: float, dt_s: float,
                 initial_position_m: float = 0.0):
        self.alpha = smoothing_factor(cutoff_hz, dt_s)
        self.dt_s = dt_s
        self.estimate_m_per_s = 0.0
        self.previous_position_m = initial_position_m

    def update(self, measured_position_m: float) -> float:
        raw = (measured_position_m - self.previous_position_m) / self.dt_s
        alpha = self.alpha
        self.estimate_m_per_s = alpha * self.estimate_m_per_s + (1.0 - alpha) * raw
        self.previous_position_m = measured_position_m
        return self.estimate_m_per_s
