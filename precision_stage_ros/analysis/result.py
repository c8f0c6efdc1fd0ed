"""The result of analysing a log (``analyze``): :class:`Analysis`, its figures and
notes, as :mod:`.report` computes them and :mod:`.report_text` prints them."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..params.config import Scenario
from .acceptance import Options
from .identifiability import Identifiability
from .json_fields import own_fields
from .logs import (
    Interventions,
)
from .timing import TimingReport


@dataclass(frozen=True, kw_only=True)
class Line:
    label: str
    frequency_hz: float
    amplitude_um: float


@dataclass(kw_only=True)
class Analysis:
    path: Path
    namespace: str
    mode: str
    sample_rate_hz: float
    samples: int
    complete: bool
    problem: str
    settling_time_s: float
    rms_error_um: float
    peak_error_um: float
    true_rms_error_um: float
    true_peak_error_um: float
    max_force_n: float
    saturated_samples: int
    saturation_duty: float
    frozen_samples: int
    estimates: dict[str, float]
    true_values: dict[str, float]
    lines: list[Line]
    cas_total_um: float
    cas_50_hz: float
    cas_90_hz: float
    spectrum_method: str
    """'whole record', or Welch's averaging for a long log (analysis/accumulate.py)."""
    ripple_residual_um: float
    pitch_coverage: float
    """How many ripple pitches the settled run swept."""
    options: Options
    """How the acceptance figures were measured."""
    figures: dict[str, float]
    """The acceptance figures (:func:`.acceptance.run_figures`), by metric name."""
    pinned: list[str]
    """The estimates that end at a projection bound."""
    timing: TimingReport | None
    """Execution time per sample (None: the log has no timing, e.g. ``simulate``'s)."""
    interventions: Interventions
    expected_samples: int
    """The scenario's sample count."""
    cut_short: list[str]
    """Why the log is not the whole run (empty when it is)."""
    stage_samples: int
    """Samples the stage ran, as stage/state records them (every one, answered or not)."""
    true_error_samples: int
    """Settled stage samples the true-error figures cover."""
    measured_error_samples: int
    """Settled stage samples with a finite measured error (the measured figures)."""
    unanswered_samples: int
    """Settled stage samples the controller did not answer (no controller/status)."""
    rejected_samples: int
    """Settled answered samples without a finite measured error (rejected by the
    supervisor: a bad encoder sample, a latched fault)."""
    missed_samples: int
    """Stage samples whose applied force is not the controller's command for them:
    no command came in time and the stage applied 0 N (where the late command was
    0 N too, the log cannot tell, and the sample is not counted)."""
    faulted_samples: int
    """Answered samples with a fault flagged (rejected, or held at the safe force)."""
    unlogged_answers: int
    """Stage samples whose applied force is not 0 N and has no command in the log: the
    controller answered, and the log lost the answer (in transit to the logger, e.g.
    from a controller that was killed while the logger was behind)."""
    undecodable: dict[str, int]
    """Messages per topic that do not decode, left out of the figures."""
    damage: list[str]
    """Parts of the file that fail their checksum, left out of the figures."""
    windows: int
    """1: the log was read whole; more: a window at a time (a long log), and the
    per-sample arrays below are empty."""
    last_sample_s: float
    """t of the last answered sample."""
    # Arrays for plots and CSV.
    time_s: np.ndarray = field(repr=False)
    error_m: np.ndarray = field(repr=False)
    stage_time_s: np.ndarray = field(repr=False)
    stage_true_error_m: np.ndarray = field(repr=False)
    missed_mask: np.ndarray = field(repr=False)
    """Per stage sample: the applied force was not the controller's command."""
    faulted_mask: np.ndarray = field(repr=False)
    """Per answered sample: a fault was flagged."""
    true_error_m: np.ndarray = field(repr=False)
    force_n: np.ndarray = field(repr=False)
    estimate_history: np.ndarray = field(repr=False)
    frequency_hz: np.ndarray = field(repr=False)
    amplitude_um: np.ndarray = field(repr=False)
    cas_um: np.ndarray = field(repr=False)
    phase_centres: np.ndarray = field(repr=False)
    phase_error_um: np.ndarray = field(repr=False)
    scenario: Scenario | None = field(default=None, repr=False)
    """The logged scenario (its start parameters)."""
    identifiability: Identifiability | None = None
    """Which estimates the run identified (analysis/identifiability.py)."""
    diagnostics: dict[str, int] = field(default_factory=dict)
    """/diagnostics reports by level (OK, WARN, ERROR, STALE): the nodes' own health."""
    diagnostic_notes: dict[str, int] = field(default_factory=dict)
    """Each WARN/ERROR/STALE report's node and message, with how often it came."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "log": str(self.path),
            **own_fields(self, "namespace", "mode", "samples", "expected_samples", "stage_samples"),
            "complete": not self.cut_short,
            **own_fields(
                self,
                "cut_short",
                "damage",
                "settling_time_s",
                "true_error_samples",
                "measured_error_samples",
                "unanswered_samples",
                "rejected_samples",
                "missed_samples",
                "unlogged_answers",
                "faulted_samples",
                "rms_error_um",
                "peak_error_um",
                "true_rms_error_um",
                "true_peak_error_um",
                "max_force_n",
                "saturated_samples",
                "saturation_duty",
                "frozen_samples",
            ),
            "final_estimates": self.estimates,
            "true_values": self.true_values,
            "identifiability": None
            if self.identifiability is None
            else self.identifiability.as_dict(),
            "diagnostics": dict(self.diagnostics),
            "diagnostic_notes": dict(self.diagnostic_notes),
            "spectral_lines": [
                {
                    "label": ln.label,
                    "frequency_hz": ln.frequency_hz,
                    "amplitude_um": ln.amplitude_um,
                }
                for ln in self.lines
            ],
            "cumulative_amplitude_um": self.cas_total_um,
            "cumulative_50_percent_hz": self.cas_50_hz,
            "cumulative_90_percent_hz": self.cas_90_hz,
            "spectrum_method": self.spectrum_method,
            "read_in_windows": self.windows,
            "ripple_residual_um": self.ripple_residual_um,
            "settling_band_um": self.options.settling_band_um,
            "band_settling_time_s": self.figures["settling_time_s"],
            "rms_force_window_s": self.options.rms_force_window_s,
            "rms_force_n": self.figures["rms_force_n"],
            "pinned_estimates": self.pinned,
            "acceptance_figures": self.figures,
            "timing": None if self.timing is None else self.timing.as_dict(),
            "parameter_changes": [
                {"sample": c.sample, "values": c.values} for c in self.interventions.change_list
            ],
            "controller_starts": sorted(self.interventions.started_at),
            "estimate_resets": sorted(self.interventions.estimates_reset_at),
            "fault_resets": sorted(self.interventions.fault_reset_at),
            "watchdog_latches": sorted(self.interventions.watchdog_at),
            "undecodable_messages": self.undecodable,
            "pitch_coverage": self.pitch_coverage,
            "error_vs_phase": {
                "phase": self.phase_centres.tolist(),
                "mean_error_um": self.phase_error_um.tolist(),
            },
        }
