"""Tracking metrics, as the reference benchmark defines them.

RMS and peak error use the *measured* error over samples with t ≥ the
settling time; max |u| is over the whole run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from ..errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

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
    """The benchmark's figures. Written once; the primitives it stands on come in
    two forms with the same results to the last bit: numpy's, for the arrays of a
    log, and plain Python's, for a simulated run (so ``simulate`` needs no numpy)."""
    ops: _Primitives = _NUMPY if _is_numpy(error_m) else _PYTHON
    # Samples rejected by the safety checks carry no error (NaN); they are left out.
    errors = ErrorMoments()
    errors.add(ops.settled(time_s, error_m, settling_time_s))
    return TrackingMetrics(
        rms_error_um=errors.rms_um,
        peak_error_um=errors.peak_um,
        max_force_n=ops.max_abs(force_n) if ops.size(force_n) else float("nan"),
        saturated_samples=ops.count_true(saturated),
        samples=ops.size(error_m),
    )


@dataclass
class ErrorMoments:
    """RMS and peak of the errors given (those already chosen: settled, finite), a
    part at a time (a long log's windows; ``analysis.accumulate``). Given the run as
    one part, the reference program's expressions: RMS = sqrt(mean(e²)), with numpy's
    pairwise summation, so the last digit is the same."""

    count: int = 0
    sum_of_squares: float = 0.0
    peak: float = -math.inf

    def add(self, settled: Any) -> None:
        ops: _Primitives = _NUMPY if _is_numpy(settled) else _PYTHON
        size = ops.size(settled)
        if size:
            self.count += size
            self.sum_of_squares += ops.sum_of_squares(settled)
            self.peak = max(self.peak, ops.max_abs(settled))

    @property
    def rms_um(self) -> float:
        return 1.0e6 * math.sqrt(self.sum_of_squares / self.count) if self.count else math.nan

    @property
    def peak_um(self) -> float:
        return 1.0e6 * self.peak if self.count else math.nan


class _Primitives(Protocol):
    def settled(self, time_s: Any, error_m: Any, settling_time_s: float) -> Any: ...
    def size(self, values: Any) -> int: ...
    def sum_of_squares(self, values: Any) -> float: ...
    def max_abs(self, values: Any) -> float: ...
    def count_true(self, flags: Any) -> int: ...


def _is_numpy(values: object) -> bool:
    return type(values).__module__ == "numpy"


class _NumpyPrimitives:
    @staticmethod
    def settled(time_s: Any, error_m: Any, settling_time_s: float) -> Any:
        import numpy as np

        t = np.asarray(time_s, dtype=float)
        e = np.asarray(error_m, dtype=float)
        return e[(t >= settling_time_s) & np.isfinite(e)]

    @staticmethod
    def size(values: Any) -> int:
        return len(values)

    @staticmethod
    def sum_of_squares(values: Any) -> float:
        import numpy as np

        return float(np.add.reduce(np.asarray(values, dtype=float) ** 2))

    @staticmethod
    def max_abs(values: Any) -> float:
        import numpy as np

        return float(np.max(np.abs(np.asarray(values, dtype=float))))

    @staticmethod
    def count_true(flags: Any) -> int:
        import numpy as np

        return int(np.count_nonzero(np.asarray(flags, dtype=bool)))


class _PythonPrimitives:
    @staticmethod
    def settled(time_s: Any, error_m: Any, settling_time_s: float) -> Any:
        return [e for t, e in zip(time_s, error_m) if t >= settling_time_s and math.isfinite(e)]

    @staticmethod
    def size(values: Any) -> int:
        return len(values)

    @staticmethod
    def sum_of_squares(values: Any) -> float:
        return pairwise_sum([v * v for v in values])

    @staticmethod
    def max_abs(values: Any) -> float:
        # np.max propagates NaN; Python's max would depend on where it stands.
        magnitudes = [abs(v) for v in values]
        return math.nan if any(map(math.isnan, magnitudes)) else max(magnitudes)

    @staticmethod
    def count_true(flags: Any) -> int:
        return sum(1 for flag in flags if flag)


_NUMPY = _NumpyPrimitives()
_PYTHON = _PythonPrimitives()

# numpy's pairwise summation (umath loops_utils: pairwise_sum): eight running sums in
# blocks of at most 128 values, and halves (at multiples of 8) above that.
_PAIRWISE_BLOCK = 128
_UNROLL = 8


def pairwise_sum(values: Sequence[float], start: int = 0, count: int | None = None) -> float:
    """The sum of ``values[start:start + count]`` as numpy's ``np.add.reduce`` adds a
    contiguous float64 array, to the last bit (checked against numpy in the tests)."""
    n = len(values) - start if count is None else count
    if n < _UNROLL:
        total = 0.0
        for i in range(start, start + n):
            total += values[i]
        return total
    if n <= _PAIRWISE_BLOCK:
        r = list(values[start : start + _UNROLL])
        end = start + n - n % _UNROLL
        for i in range(start + _UNROLL, end, _UNROLL):
            for j in range(_UNROLL):
                r[j] += values[i + j]
        total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for i in range(end, start + n):
            total += values[i]
        return total
    half = n // 2
    half -= half % _UNROLL
    return pairwise_sum(values, start, half) + pairwise_sum(values, start + half, n - half)


def format_metrics_line(label: str, metrics: TrackingMetrics) -> str:
    """One line of the reference table, in its exact format."""
    return (
        f"{label:>8s}: RMS error = {metrics.rms_error_um:8.3f} um, "
        f"peak error = {metrics.peak_error_um:8.3f} um, "
        f"max |u| = {metrics.max_force_n:6.3f} N"
    )
