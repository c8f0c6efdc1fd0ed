"""Tracking metrics, as the reference benchmark defines them.

RMS and peak error use the *measured* error over samples with t ≥ the
settling time; max |u| is over the whole run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

DEFAULT_SETTLING_TIME_S = 0.2


def check_settling_time(
    settling_time_s: float, *, last_sample_s: float | None = None, source: str = "the run"
) -> None:
    """A settling time that leaves samples to measure: finite, >= 0 and, when
    ``last_sample_s`` is given, not after the last sample of ``source``."""
    if not math.isfinite(settling_time_s) or settling_time_s < 0.0:
        raise ConfigError(
            f"settling time: value {settling_time_s!r} must be a finite number of seconds >= 0"
        )
    if last_sample_s is not None and settling_time_s > last_sample_s:
        raise ConfigError(
            f"settling time: value {settling_time_s:g} s is after the last "
            f"sample of {source} ({last_sample_s:g} s), so no sample is "
            "settled"
        )


@dataclass(frozen=True, kw_only=True)
class TrackingMetrics:
    rms_error_um: float
    peak_error_um: float
    max_force_n: float
    saturated_samples: int
    samples: int

    def as_dict(self) -> dict[str, float | int]:
        return {
            "rms_error_um": self.rms_error_um,
            "peak_error_um": self.peak_error_um,
            "max_force_n": self.max_force_n,
            "saturated_samples": self.saturated_samples,
            "samples": self.samples,
        }


def tracking_metrics(
    *,
    time_s: Sequence[float] | np.ndarray,
    error_m: Sequence[float] | np.ndarray,
    force_n: Sequence[float] | np.ndarray,
    saturated: Sequence[bool] | np.ndarray,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
) -> TrackingMetrics:
    t = np.asarray(time_s, dtype=float)
    e = np.asarray(error_m, dtype=float)
    u = np.asarray(force_n, dtype=float)
    # Samples rejected by the safety checks carry no error (NaN); they are left out.
    mask = (t >= settling_time_s) & np.isfinite(e)
    settled = e[mask]
    if settled.size == 0:
        rms = peak = float("nan")
    else:
        # Same expressions as the reference program, so numpy's pairwise
        # summation gives the same last digit.
        rms = float(1.0e6 * np.sqrt(np.mean(settled**2)))
        peak = float(1.0e6 * np.max(np.abs(settled)))
    return TrackingMetrics(
        rms_error_um=rms,
        peak_error_um=peak,
        max_force_n=float(np.max(np.abs(u))) if u.size else float("nan"),
        saturated_samples=int(np.count_nonzero(np.asarray(saturated, dtype=bool))),
        samples=int(e.size),
    )


def format_metrics_line(label: str, metrics: TrackingMetrics) -> str:
    """One line of the reference table, in its exact format."""
    return (
        f"{label:>8s}: RMS error = {metrics.rms_error_um:8.3f} um, "
        f"peak error = {metrics.peak_error_um:8.3f} um, "
        f"max |u| = {metrics.max_force_n:6.3f} N"
    )
