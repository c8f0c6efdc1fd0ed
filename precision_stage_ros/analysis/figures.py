"""A run's tracking figures, as every command prints them (one route: ``analyze``'s).

Two errors, both always given:

- the **measured** error e = q_m − q_d over the settled samples the controller
  accepted: the lesson's benchmark table is defined on it, so its digits stay the
  lesson's;
- the **true** error x − q_d over every settled sample the stage ran, answered or
  not: a stalled controller's samples (held at 0 N), the supervisor's rejected ones and
  the missed ones count, where the measured figure has no value for them.

A run with any such sample is *impaired*: every command says so on its summary line and
in its JSON (``impaired``, the counts, and the true figures), and ``check`` judges the
true figure (``rms_error_um``; the measured one is ``measured_rms_error_um``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..evaluate.simulation import true_errors
from ..model.metrics import ErrorMoments, TrackingMetrics
from ..params.values import ControllerParams

if TYPE_CHECKING:
    from ..evaluate.simulation import SimulationTrace
    from .result import Analysis


@dataclass(frozen=True, kw_only=True)
class RunFigures:
    metrics: TrackingMetrics
    """The measured error's figures (the reference table's), with max |u|."""
    true_rms_error_um: float
    true_peak_error_um: float
    true_error_samples: int
    """Settled stage samples the true figures cover (0: the stage's truth is unknown)."""
    measured_error_samples: int
    faulted_samples: int
    """Answered samples with a fault flagged: rejected, or held at the safe force."""
    rejected_samples: int
    """Settled answered samples without a measured error (the supervisor's)."""
    missed_samples: int
    """Stage samples at which no command came in time (0 N applied)."""
    unanswered_samples: int
    """Settled stage samples the controller never answered (it stalled or died)."""
    estimate_names: tuple[str, ...]
    final_estimates: tuple[float, ...]
    last_sample: int
    """The index of the last answered sample."""

    @property
    def impaired(self) -> bool:
        """Whether the measured figure leaves samples out (or counts faulted ones)."""
        return bool(
            self.faulted_samples
            or self.rejected_samples
            or self.missed_samples
            or self.unanswered_samples
        )

    def as_dict(self) -> dict[str, Any]:
        """``--json``'s part for the run: the measured figures under the reference
        table's names, the true ones and the counts beside them."""
        out: dict[str, Any] = dict(self.metrics.as_dict())
        out.update(
            measured_rms_error_um=self.metrics.rms_error_um,
            measured_peak_error_um=self.metrics.peak_error_um,
            true_rms_error_um=self.true_rms_error_um if self.true_error_samples else None,
            true_peak_error_um=self.true_peak_error_um if self.true_error_samples else None,
            true_error_samples=self.true_error_samples,
            measured_error_samples=self.measured_error_samples,
            impaired=self.impaired,
            faulted_samples=self.faulted_samples,
            rejected_samples=self.rejected_samples,
            missed_samples=self.missed_samples,
            unanswered_samples=self.unanswered_samples,
            final_estimates=dict(zip(self.estimate_names, self.final_estimates)),
        )
        return out

    def summary(self, label: str) -> str:
        """The line under the table: the true error, and what the measured one left out."""
        if not self.true_error_samples:
            truth = "true error unknown (the stage's state is not in the log)"
        else:
            truth = (
                f"true error: RMS {self.true_rms_error_um:8.3f} um, peak "
                f"{self.true_peak_error_um:8.3f} um over {self.true_error_samples} settled "
                "samples"
            )
        if not self.impaired:
            return f"{label:>8s}: {truth}; no sample faulted, rejected, missed or unanswered"
        left_out = ", ".join(
            f"{count} {what}"
            for count, what in (
                (self.faulted_samples, "faulted (rejected or held at the safe force)"),
                (self.rejected_samples, "rejected"),
                (self.missed_samples, "missed"),
                (self.unanswered_samples, "unanswered"),
            )
            if count
        )
        return (
            f"{label:>8s}: WARNING: impaired run ({left_out}): the measured error above "
            f"covers {self.measured_error_samples} samples only; {truth}"
        )


def figures_of(analysis: Analysis) -> RunFigures:
    """A log's figures, from its analysis (read whole or a window at a time)."""
    a = analysis
    return RunFigures(
        metrics=TrackingMetrics(
            rms_error_um=a.rms_error_um,
            peak_error_um=a.peak_error_um,
            max_force_n=a.max_force_n,
            saturated_samples=a.saturated_samples,
            samples=a.samples,
        ),
        true_rms_error_um=a.true_rms_error_um,
        true_peak_error_um=a.true_peak_error_um,
        true_error_samples=a.true_error_samples,
        measured_error_samples=a.measured_error_samples,
        faulted_samples=a.faulted_samples,
        rejected_samples=a.rejected_samples,
        missed_samples=a.missed_samples,
        unanswered_samples=a.unanswered_samples,
        estimate_names=tuple(a.estimates),
        final_estimates=tuple(a.estimates.values()),
        last_sample=round(a.last_sample_s * a.sample_rate_hz),
    )


def figures_of_trace(
    trace: SimulationTrace, controller: ControllerParams, settling_time_s: float
) -> RunFigures:
    """``simulate``'s figures, by the rules ``analyze`` applies to its log: the true
    error (``evaluate.simulation.true_errors``) over every settled sample. Plain Python
    over the loop's buffers, as ``trace.metrics`` is."""
    columns = trace.columns
    settled_true: list[float] = []
    rejected = measured = 0
    for t_s, true_e, e_m in zip(columns["time"], true_errors(trace, controller), columns["e"]):
        if t_s < settling_time_s:
            continue
        settled_true.append(true_e)
        if e_m == e_m:
            measured += 1
        else:
            rejected += 1
    true = ErrorMoments()
    true.add(settled_true)
    samples = len(columns["time"])
    return RunFigures(
        metrics=trace.metrics(settling_time_s),
        true_rms_error_um=true.rms_um,
        true_peak_error_um=true.peak_um,
        true_error_samples=len(settled_true),
        measured_error_samples=measured,
        # The trace keeps no fault flags: a rejected sample is the fault it shows.
        faulted_samples=0,
        rejected_samples=rejected,
        missed_samples=0,
        unanswered_samples=0,
        estimate_names=trace.estimate_names,
        final_estimates=trace.final_estimates,
        last_sample=samples - 1,
    )
