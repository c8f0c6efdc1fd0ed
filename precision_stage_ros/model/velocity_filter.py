"""Quantisation-aware velocity estimate: a first-order low-pass on the
differentiated encoder (:data:`.equations.VELOCITY_FILTER`).

Raw one-sample differencing turns a single 10 nm count into 0.1 mm/s of
velocity noise at 10 kHz; the low-pass keeps the reference band and drops it.
"""

from __future__ import annotations

from . import codegen
from .equations import VELOCITY_FILTER, smoothing_factor

__all__ = ["VelocityFilter", "smoothing_factor"]


class VelocityFilter:
    __slots__ = ("alpha", "dt_s", "estimate_m_per_s", "previous_position_m", "_step")

    def __init__(self, *, cutoff_hz: float, dt_s: float):
        self.estimate_m_per_s = 0.0
        self.previous_position_m: float | None = None
        self.retune(cutoff_hz=cutoff_hz, dt_s=dt_s)

    def retune(self, *, cutoff_hz: float, dt_s: float) -> None:
        """New cut-off or period; the state carries over."""
        self.alpha = smoothing_factor(cutoff_hz, dt_s)
        self.dt_s = dt_s
        self._step = codegen.function(
            "velocity_filter",
            ("vhat", "previous_qm", "qm"),
            [VELOCITY_FILTER],
            "vhat",
            constants={"alpha": self.alpha, "cdt": dt_s},
            sizes={},
        )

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
        previous = self.previous_position_m
        if previous is None:
            previous = measured_position_m
        # The step is generated code (model/codegen.py), typed Any for the checker.
        estimate: float = self._step(self.estimate_m_per_s, previous, measured_position_m)
        self.estimate_m_per_s = estimate
        self.previous_position_m = measured_position_m
        return estimate
