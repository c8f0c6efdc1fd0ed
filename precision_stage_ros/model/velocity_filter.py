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

    def __init__(self, *, cutoff_hz: float, dt_s: float):
        self.alpha = smoothing_factor(cutoff_hz, dt_s)
        self.dt_s = dt_s
        self.estimate_m_per_s = 0.0
        self.previous_position_m: float | None = None

    def reprime(self) -> None:
        """Forget the past: the next sample starts from zero velocity.

        The first sample has no predecessor; differencing it against 0 would
        turn the stage's absolute position into a velocity spike (think of a
        controller restarted mid-run). For the benchmark, whose first
        measurement is 0, this is the same as the reference program.
        """
        self.estimate_m_per_s = 0.0
        self.previous_position_m = None

    def update(self, measured_position_m: float) -> float:
        if self.previous_position_m is None:
            self.previous_position_m = measured_position_m
        raw = (measured_position_m - self.previous_position_m) / self.dt_s
        alpha = self.alpha
        self.estimate_m_per_s = alpha * self.estimate_m_per_s + (1.0 - alpha) * raw
        self.previous_position_m = measured_position_m
        return self.estimate_m_per_s
