"""The analysis of one log (``analyze``) and of several (``compare``): the
figures, the text, the CSV."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..io.files import open_output
from ..io.mcap_log import JointStateSeries, LoggedRun
from ..io.mcap_reader import McapReader
from ..io.topics import COMMAND, ENCODER, ESTIMATES, STATE, STATUS
from ..model.metrics import DEFAULT_SETTLING_TIME_S
from ..params.config import Scenario
from ..params.modes import ControlMode
from . import logs
from .acceptance import FigureTotals, Options, line_labels, line_metric, pinned_estimates
from .accumulate import ErrorSpectrum
from .identifiability import Identifiability
from .logs import (
    Interventions,
    WindowedLog,
    cut_short,
    logged_interventions,
    logged_scenario,
    open_run,
    status_flags,
)
from .signals import at_stamp, pair_by_stamp, true_error
from .timing import TimingReport, TimingTotals, format_timing

PHASE_BINS = 36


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
            "namespace": self.namespace,
            "mode": self.mode,
            "samples": self.samples,
            "expected_samples": self.expected_samples,
            "stage_samples": self.stage_samples,
            "complete": not self.cut_short,
            "cut_short": self.cut_short,
            "damage": self.damage,
            "settling_time_s": self.settling_time_s,
            "true_error_samples": self.true_error_samples,
            "measured_error_samples": self.measured_error_samples,
            "unanswered_samples": self.unanswered_samples,
            "rejected_samples": self.rejected_samples,
            "missed_samples": self.missed_samples,
            "unlogged_answers": self.unlogged_answers,
            "faulted_samples": self.faulted_samples,
            "rms_error_um": self.rms_error_um,
            "peak_error_um": self.peak_error_um,
            "true_rms_error_um": self.true_rms_error_um,
            "true_peak_error_um": self.true_peak_error_um,
            "max_force_n": self.max_force_n,
            "saturated_samples": self.saturated_samples,
            "saturation_duty": self.saturation_duty,
            "frozen_samples": self.frozen_samples,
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


class _Totals:
    """What the figures of a run need, added a window at a time in time order."""

    def __init__(
        self, scenario: Scenario, settling_time_s: float, options: Options, *, keep_arrays: bool
    ):
        self.scenario, self.settling_time_s, self.options = scenario, settling_time_s, options
        ctrl, stage = scenario.controller, scenario.stage
        self.keep_arrays = keep_arrays
        self.arrays: dict[str, list[np.ndarray]] = {}
        self.figures = FigureTotals(stage, ctrl, options)
        self.spectrum = ErrorSpectrum(ctrl.dt_s)
        self.phase_sums = np.zeros(PHASE_BINS)
        self.phase_counts = np.zeros(PHASE_BINS, dtype=np.int64)
        self.timing = TimingTotals(ctrl.sample_rate_hz)
        self.counts = {
            name: 0
            for name in (
                "samples",
                "stage_samples",
                "true_samples",
                "measured_samples",
                "unanswered",
                "rejected",
                "missed",
                "unlogged",
                "faulted",
            )
        }
        self.flags: dict[str, set[int]] = {}
        self.first_encoder_ns: int | None = None
        self.final: tuple[float, ...] = ()
        self.names: tuple[str, ...] = ()
        self.undecodable: dict[str, int] = {}
        self.windows = 1
        self.last_sample_s = math.nan
        from .identifiability import EstimateTrack, InformationSums, LoggedRegressor

        self.information = InformationSums(ctrl.estimate_count, ctrl.dt_s)
        self.diagnostics: dict[str, int] = {}
        self.diagnostic_notes: dict[str, int] = {}
        """WARN, ERROR and STALE reports, by node and message, with their counts."""
        self.track = EstimateTrack(ctrl.sample_rate_hz)
        self._y = LoggedRegressor(ctrl)

    def keep(self, **arrays: np.ndarray) -> None:
        if self.keep_arrays:
            for name, array in arrays.items():
                self.arrays.setdefault(name, []).append(array)

    def array(self, name: str, empty: np.ndarray | None = None) -> np.ndarray:
        parts = self.arrays.get(name)
        if not parts:
            return np.zeros(0) if empty is None else empty
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _add_diagnostics(self, run: LoggedRun) -> None:
        from ..io.cdr import DIAGNOSTIC_LEVELS

        for report in run.diagnostics:
            level = DIAGNOSTIC_LEVELS.get(report.level, f"level {report.level}")
            self.diagnostics[level] = self.diagnostics.get(level, 0) + 1
            if report.level != 0:
                note = f"{level} {report.name}: {report.message}"
                self.diagnostic_notes[note] = self.diagnostic_notes.get(note, 0) + 1
        if run.undecodable_diagnostics:
            self.diagnostics["undecodable"] = (
                self.diagnostics.get("undecodable", 0) + run.undecodable_diagnostics
            )

    def add(self, run: LoggedRun, events: Interventions) -> None:
        """One window of the run (the whole run, for a log read whole)."""
        self._add_diagnostics(run)
        for topic, series in run.series.items():
            if series.undecodable:
                self.undecodable[topic] = self.undecodable.get(topic, 0) + len(series.undecodable)
        self.timing.add(run)
        encoder = run.series.get(ENCODER) or JointStateSeries.empty()
        if len(encoder) and self.first_encoder_ns is None:
            self.first_encoder_ns = int(encoder.stamp_ns[0])
        # controller/status is the record of every answered sample; the other topics
        # are paired with it by stamp.
        status = run.series.get(STATUS) or None
        a = self._answered(status, run.series.get(ESTIMATES))
        t, e = a["t"], a["e"]
        if t.size:
            self.last_sample_s = float(t[-1])
        state = run.series.get(STATE)
        # Per answered sample, the true error beside the measured one (the CSV's rows).
        if self.keep_arrays:
            true_e = np.full(t.size, math.nan)
            if state is not None and status is not None:
                at, same = at_stamp(state, status.stamp_ns)
                true_e[same] = state.position[at[same], 0] - status.column("reference_m")[same]
            self.keep(true_error_m=true_e)
        settled_status = t >= self.settling_time_s
        if status is not None and len(status):
            self.information.add(self._regressor_rows(status, t, e))
        self.counts["rejected"] += int(np.count_nonzero(settled_status & ~np.isfinite(e)))
        self.counts["faulted"] += int(np.count_nonzero(a["faulted"]))
        self.counts["measured_samples"] += int(np.count_nonzero(settled_status & np.isfinite(e)))
        if state is not None and len(state):
            self._add_stage(run, state, status, events)
        self.keep(time_s=t, error_m=e, force_n=a["u"], faulted_mask=a["faulted"])
        # Samples the supervisor rejected carry no error; they are left out, as in the metrics.
        mask = settled_status & np.isfinite(e)
        # Spectrum of the settled measured error: one-sided, rectangular window, so that
        # the cumulative amplitude spectrum ends at the RMS (Parseval).
        self.spectrum.add(e[mask])
        # Error against the encoder's spatial phase over the ripple pitch.
        # Paired by stamp: a log cut short can hold fewer encoder samples than
        # answered ones, and a missed sample shifts the two sequences.
        measured = np.full(t.size, math.nan)
        if len(encoder):
            at_status, at_encoder = pair_by_stamp(a["stamps"], encoder.stamp_ns)
            measured[at_status] = encoder.position[at_encoder, 0]
        phased = mask & np.isfinite(measured)
        pitch_m = self.scenario.controller.ripple_pitch_m
        phase = np.mod(measured[phased], pitch_m) / pitch_m
        bins = np.minimum((phase * PHASE_BINS).astype(int), PHASE_BINS - 1)
        self.phase_sums += np.bincount(bins, weights=e[phased], minlength=PHASE_BINS)
        self.phase_counts += np.bincount(bins, minlength=PHASE_BINS)
        self.figures.add(
            time_s=t, error_m=e, force_n=a["u"], saturated=a["saturated"], measured_m=measured
        )

    def _regressor_rows(self, status: JointStateSeries, t: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Y at each answered sample (NaN where the sample was rejected: no error)."""
        vhat = status.column("velocity_estimate_m_per_s")
        reference = status.column("reference_m")
        rows = np.full((t.size, self.scenario.controller.estimate_count), math.nan)
        for k in np.flatnonzero(np.isfinite(e) & np.isfinite(vhat)).tolist():
            rows[k] = self._y.row(float(t[k]), float(e[k]), float(vhat[k]), float(reference[k]))
        return rows

    def _answered(
        self, status: JointStateSeries | None, estimates: JointStateSeries | None
    ) -> dict[str, np.ndarray]:
        """The answered samples' columns (none when the window has no status)."""
        if status is None:
            none = np.zeros(0)
            no = np.zeros(0, dtype=bool)
            return {"t": none, "e": none, "u": none, "saturated": no, "faulted": no,
                    "stamps": np.zeros(0, dtype=np.int64)}  # fmt: skip
        for name, ks in status_flags(status).items():
            self.flags.setdefault(name, set()).update(ks)
        n = len(status)
        self.counts["samples"] += n
        if estimates is not None and len(estimates):
            self.final = tuple(float(v) for v in estimates.position[-1])
            self.names = estimates.names
            history = np.full((n, estimates.position.shape[1]), math.nan)
            at_status, at_estimates = pair_by_stamp(status.stamp_ns, estimates.stamp_ns)
            history[at_status] = estimates.position[at_estimates]
            self.keep(estimate_history=history)
            self.track.add(status.column("sample_index").astype(np.int64), history)
        return {
            "t": status.column("sample_index") * self.scenario.controller.dt_s,
            "e": status.column("error_m"),
            "u": status.column("force_n"),
            "saturated": status.column("saturated") > 0.5,
            "faulted": status.column("fault") != 0,
            "stamps": status.stamp_ns,
        }

    def _add_stage(
        self,
        run: LoggedRun,
        state: JointStateSeries,
        status: JointStateSeries | None,
        events: Interventions,
    ) -> None:
        """The true-error figures cover every sample the stage ran, answered or not:
        a stalled controller's samples count (at 0 N they are the worst ones)."""
        settling_time_s = self.settling_time_s
        empty = JointStateSeries.empty() if status is None else status
        answer, answered = at_stamp(empty, state.stamp_ns)
        stage_t, stage_e = true_error(run, self.scenario, state, empty, answer, answered, events)
        applied = state.effort[:, 0]
        self.figures.add_true(stage_t, stage_e)
        command = run.series.get(COMMAND) or JointStateSeries.empty()
        commanded, has_command = at_stamp(command, state.stamp_ns)
        sent = command.effort[commanded, 0] if len(command) else np.full(applied.size, math.nan)
        unlogged = ~has_command & (applied != 0.0)
        missed = (~has_command & ~unlogged) | (has_command & (sent != applied))
        settled_stage = stage_t >= settling_time_s
        self.counts["unanswered"] += int(np.count_nonzero(settled_stage & ~answered & ~unlogged))
        self.counts["true_samples"] += int(np.count_nonzero(settled_stage & np.isfinite(stage_e)))
        self.counts["stage_samples"] += int(stage_t.size)
        self.counts["missed"] += int(np.count_nonzero(missed))
        self.counts["unlogged"] += int(np.count_nonzero(unlogged))
        self.keep(stage_time_s=stage_t, stage_true_error_m=stage_e, missed_mask=missed)


def _identifiability(totals: _Totals) -> Identifiability | None:
    from .identifiability import assess, encoder_force_noise_n

    ctrl, stage = totals.scenario.controller, totals.scenario.stage
    alpha = math.exp(-2.0 * math.pi * ctrl.velocity_filter_cutoff_hz * ctrl.dt_s)
    track = totals.track.history()
    time_s, history = track if track is not None else (None, None)
    return assess(
        totals.information,
        ctrl.estimate_names,
        [g * ctrl.adaptation_gain_scale for g in ctrl.adaptation_gains],
        ctrl.ks_n_s_per_m,
        encoder_force_noise_n(stage.encoder_resolution_m, ctrl.dt_s, alpha, ctrl.ks_n_s_per_m),
        totals.final or ctrl.initial_estimates,
        (ctrl.lower_bounds, ctrl.upper_bounds),
        history,
        time_s,
    )


def _finish(summary: LoggedRun, totals: _Totals, events: Interventions) -> Analysis:
    scenario, options = totals.scenario, totals.options
    ctrl, stage = scenario.controller, scenario.stage
    n = totals.counts["samples"]
    figures = totals.figures.figures(totals.final)
    spectrum = totals.spectrum.result()
    with np.errstate(invalid="ignore", divide="ignore"):
        phase_error = 1e6 * totals.phase_sums / totals.phase_counts
    ripple = totals.figures.ripple
    names = totals.names
    true_values = dict(zip(ctrl.estimate_names, stage.true_estimates()))
    unlogged = totals.counts["unlogged"]
    return Analysis(
        path=summary.path,
        namespace=summary.namespace,
        mode=ctrl.mode.value,
        sample_rate_hz=ctrl.sample_rate_hz,
        samples=n,
        complete=summary.complete,
        problem=summary.problem,
        settling_time_s=totals.settling_time_s,
        rms_error_um=figures["measured_rms_error_um"],
        peak_error_um=figures["measured_peak_error_um"],
        # Without a stage in the log these are NaN and 0: nothing was added.
        true_rms_error_um=totals.figures.true.rms_um,
        true_peak_error_um=totals.figures.true.peak_um,
        max_force_n=figures["max_force_n"],
        saturated_samples=totals.figures.saturated,
        saturation_duty=totals.figures.saturated / n if n else math.nan,
        frozen_samples=totals.figures.saturated if ctrl.mode is ControlMode.ADAPTIVE else 0,
        estimates=dict(zip(names, totals.final)),
        true_values={name: float(true_values.get(name, math.nan)) for name in names},
        cas_total_um=1e6 * math.sqrt(spectrum.total)
        if spectrum.total == spectrum.total
        else math.nan,
        cas_50_hz=spectrum.cas_50_hz,
        cas_90_hz=spectrum.cas_90_hz,
        spectrum_method=spectrum.method,
        ripple_residual_um=figures.get(line_metric("ripple"), math.nan),
        pitch_coverage=ripple.coverage if ripple is not None else 0.0,
        options=options,
        figures=figures,
        pinned=pinned_estimates(totals.final, ctrl),
        timing=totals.timing.report(),
        lines=[
            Line(label=label, frequency_hz=f_hz, amplitude_um=figures[line_metric(label)])
            for label, f_hz in line_labels(stage, ctrl)
        ],
        interventions=events,
        expected_samples=stage.samples,
        cut_short=cut_short(summary, stage.samples) + _unlogged(unlogged, bool(summary.damage)),
        stage_samples=totals.counts["stage_samples"],
        true_error_samples=totals.counts["true_samples"],
        measured_error_samples=totals.counts["measured_samples"],
        unanswered_samples=totals.counts["unanswered"],
        rejected_samples=totals.counts["rejected"],
        missed_samples=totals.counts["missed"],
        unlogged_answers=unlogged,
        faulted_samples=totals.counts["faulted"],
        windows=totals.windows,
        last_sample_s=totals.last_sample_s,
        stage_time_s=totals.array("stage_time_s"),
        stage_true_error_m=totals.array("stage_true_error_m"),
        missed_mask=totals.array("missed_mask", np.zeros(0, dtype=bool)),
        faulted_mask=totals.array("faulted_mask", np.zeros(0, dtype=bool)),
        undecodable=dict(totals.undecodable),
        damage=[d.describe() for d in summary.damage],
        time_s=totals.array("time_s"),
        error_m=totals.array("error_m"),
        true_error_m=totals.array("true_error_m"),
        force_n=totals.array("force_n"),
        estimate_history=totals.array("estimate_history", np.zeros((0, len(names)))),
        frequency_hz=spectrum.frequency_hz,
        amplitude_um=spectrum.amplitude_um,
        cas_um=spectrum.cas_um,
        scenario=scenario,
        identifiability=_identifiability(totals),
        diagnostics=dict(totals.diagnostics),
        diagnostic_notes=dict(totals.diagnostic_notes),
        phase_centres=(np.arange(PHASE_BINS) + 0.5) / PHASE_BINS,
        phase_error_um=phase_error,
    )


def analyze_run(
    run: LoggedRun,
    *,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
    options: Options | None = None,
) -> Analysis:
    """The figures of a log read whole; ``options`` measure the acceptance figures
    (the window start is ``settling_time_s`` either way)."""
    options = replace(options or Options(), window_start_s=settling_time_s)
    scenario = logged_scenario(run)
    run.joint_states(STATUS)  # a log without it is an error, named
    run.joint_states(ESTIMATES)
    events = logged_interventions(run, sample_rate_hz=scenario.controller.sample_rate_hz)
    totals = _Totals(scenario, settling_time_s, options, keep_arrays=True)
    totals.add(run, events)
    return _finish(run, totals, events)


def analyze_windows(
    log: WindowedLog,
    *,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
    options: Options | None = None,
    each: Callable[[LoggedRun], None] | None = None,
) -> Analysis:
    """The figures of a long log read a window of log time at a time, in bounded
    memory: each window's arrays go into the running totals and are dropped.
    ``each`` is given every window first (what else is made of the same pass)."""
    options = replace(options or Options(), window_start_s=settling_time_s)
    totals: _Totals | None = None
    for part in log:
        if each is not None:
            each(part)
        if totals is None:
            totals = _Totals(logged_scenario(part), settling_time_s, options, keep_arrays=False)
        rate = totals.scenario.controller.sample_rate_hz
        totals.add(part, logged_interventions(part, sample_rate_hz=rate))
    assert totals is not None
    summary = log.whole()
    totals.windows = len(log.windows)
    events = logged_interventions(
        summary,
        sample_rate_hz=totals.scenario.controller.sample_rate_hz,
        flags=totals.flags,
        first_encoder_ns=totals.first_encoder_ns,
    )
    return _finish(summary, totals, events)


def _unlogged(count: int, damaged: bool) -> list[str]:
    if not count:
        return []
    # In a damaged log an answer whose state survived may have been in a lost part.
    where = (
        "in the damaged part(s) of the file, or lost in transit to the logger"
        if damaged
        else "lost in transit to the logger, e.g. from a controller killed while the "
        "logger was behind"
    )
    return [f"{count} answers the stage applied are missing from the log ({where})"]


def analyze(
    path: str | Path,
    *,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
    allow_damage: bool = False,
    options: Options | None = None,
    arrays: bool = False,
    window_messages: int | None = None,
) -> Analysis:
    """A log's figures: read whole when it fits (three windows' worth), else a window
    of about ``window_messages`` (default WINDOW_MESSAGES) at a time (memory bounded
    by the window, not the log). ``arrays``: the per-sample arrays are wanted
    (--plot, --csv), so the log is read whole whatever its length (the caller says
    what that costs)."""
    with McapReader(Path(path)) as reader:
        log = None if arrays else WindowedLog.open(path, reader, window_messages)
        if log is not None:
            return analyze_windows(log, settling_time_s=settling_time_s, options=options)
        # The same reader: its summary and data CRC are read and checked once.
        return analyze_run(
            open_run(path, allow_damage=allow_damage, reader=reader),
            settling_time_s=settling_time_s,
            options=options,
        )


def whole_read_bytes(path: str | Path) -> int | None:
    """About what reading a log whole costs in memory (None: not known, or small)."""
    with McapReader(Path(path)) as reader:
        messages = reader.message_count()
    if messages <= 3 * logs.WINDOW_MESSAGES:
        return None
    return messages * WHOLE_READ_BYTES_PER_MESSAGE


WHOLE_READ_BYTES_PER_MESSAGE = 300
"""Measured: 711-740 MB of resident memory for a 30 s log of 2.1 million messages."""


def _format_diagnostics(a: Analysis) -> list[str]:
    """/diagnostics's counts by level, and its five most frequent WARN/ERROR reports."""
    if not a.diagnostics:
        return []
    counts = ", ".join(f"{n} {level}" for level, n in sorted(a.diagnostics.items()))
    top = sorted(a.diagnostic_notes.items(), key=lambda kv: -kv[1])[:5]
    return [f"  /diagnostics: {counts}", *(f"    {n} x {note}" for note, n in top)]


def format_analysis(a: Analysis) -> str:
    where = f"nodes in {a.namespace}, " if a.namespace else ""
    out = [f"{a.path} ({where}{a.mode}, {a.samples} samples, settled from {a.settling_time_s:g} s)"]
    for damage in a.damage:
        out.append(f"  warning: damaged: {damage}")
    for reason in a.cut_short:
        out.append(f"  note: the run was cut short: {reason}")
    if a.windows > 1:
        out.append(
            f"  note: a long log, read in {a.windows} windows; spectrum: {a.spectrum_method}"
        )
    for topic, count in sorted(a.undecodable.items()):
        out.append(f"  note: {count} message(s) on {topic} do not decode as a JointState; left out")
    out += [
        f"  measured error: RMS {a.rms_error_um:8.3f} um, peak {a.peak_error_um:8.3f} um"
        + _coverage(a),
        f"  true error:     RMS {a.true_rms_error_um:8.3f} um, peak "
        f"{a.true_peak_error_um:8.3f} um (every settled sample of the stage: "
        f"{a.true_error_samples})",
        f"  max |u| = {a.max_force_n:.3f} N, saturated {a.saturated_samples} samples "
        f"({100 * a.saturation_duty:.2f} %), frozen by the gate {a.frozen_samples}",
        f"  settling time {_settling(a.figures['settling_time_s'])} (|e| stays within "
        f"{a.options.settling_band_um:g} um), RMS force {a.figures['rms_force_n']:.3f} N "
        f"(largest over {1e3 * a.options.rms_force_window_s:g} ms)",
    ]
    if a.missed_samples or a.faulted_samples:
        why = (
            "its command came after the sample's period: the stage applied an earlier "
            "one, or the late-command policy's"
            if a.timing is not None and a.timing.delay is not None
            else "the stage applied 0 N, not the command: none came in time"
        )
        out.append(
            f"  samples the controller did not steer: {a.missed_samples} missed ({why}), "
            f"{a.faulted_samples} faulted (rejected, or held at the safe force)"
        )
    out.append("  estimate                 final          true")
    for name, value in a.estimates.items():
        pinned = "  (at a projection bound)" if name in a.pinned else ""
        out.append(f"    {name:<22s} {value:12.6g}  {a.true_values[name]:12.6g}{pinned}")
    if a.identifiability is not None:
        lines = a.identifiability.lines()
        if a.mode != "adaptive":
            lines[0] += " (had it adapted: the run is fixed)"
        out += ["  " + line for line in lines]
    out.append("  spectral lines of the measured error:")
    for ln in a.lines:
        out.append(f"    {ln.label:<12s} {ln.frequency_hz:8.3f} Hz  {ln.amplitude_um:8.3f} um")
    out.append(
        f"  cumulative amplitude: {a.cas_total_um:.3f} um in all; 50 % below "
        f"{a.cas_50_hz:.2f} Hz, 90 % below {a.cas_90_hz:.2f} Hz"
    )
    if math.isnan(a.ripple_residual_um):
        out.append(
            f"  residual ripple: not identifiable, the run sweeps "
            f"{100 * a.pitch_coverage:.1f} % of one ripple pitch (error against "
            f"encoder phase is in --json)"
        )
    else:
        out.append(
            f"  residual ripple (1st spatial harmonic of error vs encoder phase): "
            f"{a.ripple_residual_um:.3f} um over {a.pitch_coverage:.1f} pitches"
        )
    if a.timing is not None:
        out += format_timing(a.timing)
    out += _format_diagnostics(a)
    out += _format_interventions(a.interventions)
    return "\n".join(out)


def _settling(t_s: float) -> str:
    return "never (the last sample is outside the band)" if math.isinf(t_s) else f"{t_s:.4f} s"


def _coverage(a: Analysis) -> str:
    """What the measured-error figures leave out, and why ("" when nothing)."""
    lacking = a.unanswered_samples + a.rejected_samples
    if not lacking:
        return ""
    parts = []
    if a.unanswered_samples:
        parts.append(f"{a.unanswered_samples} not answered by the controller")
    if a.rejected_samples:
        parts.append(f"{a.rejected_samples} rejected by the supervisor")
    return (
        f" (over {a.measured_error_samples} of "
        f"{a.measured_error_samples + lacking} settled samples; "
        f"{', '.join(parts)})"
    )


def intervention_lines(ev: Interventions) -> list[tuple[int, str]]:
    """(sample, what happened just before it), in sample order."""
    lines: list[tuple[int, str]] = [
        (c.sample, ", ".join(f"{name} = {value}" for name, value in sorted(c.values.items())))
        for c in ev.change_list
    ]
    if len(ev.started_at) > 1:
        lines += [(k, "controller (re)started") for k in sorted(ev.started_at)[1:]]
    lines += [(k, "estimates reset to the initial estimates") for k in ev.estimates_reset_at]
    lines += [(k, "latched fault reset") for k in ev.fault_reset_at]
    lines += [(k, "encoder watchdog latched a fault") for k in ev.watchdog_at]
    return sorted(lines)


def _format_interventions(ev: Interventions) -> list[str]:
    lines = intervention_lines(ev)
    if not lines:
        return []
    return ["  during the run, before sample:"] + [f"    {k:>8d}  {text}" for k, text in lines]


def write_analysis_csv(path: Path, a: Analysis) -> None:
    import csv

    names = list(a.estimates)
    with open_output(path, "CSV") as handle:
        w = csv.writer(handle)
        w.writerow(
            ["time_s", "error_m", "true_error_m", "force_n", *(f"estimate_{n}" for n in names)]
        )
        for row in zip(
            a.time_s.tolist(),
            a.error_m.tolist(),
            a.true_error_m.tolist(),
            a.force_n.tolist(),
            a.estimate_history.tolist(),
        ):
            w.writerow([repr(v) for v in row[:4]] + [repr(v) for v in row[4]])


def format_compare(analyses: Sequence[Analysis]) -> str:
    width = max(8, *(len(a.path.name) for a in analyses))
    out = [
        f"{'log':<{width}s}  {'mode':<8s} {'RMS um':>8s} {'peak um':>8s} "
        f"{'true RMS':>8s} {'max|u| N':>8s} {'sat %':>6s}"
    ]
    for a in analyses:
        out.append(
            f"{a.path.name:<{width}s}  {a.mode:<8s} {a.rms_error_um:8.3f} "
            f"{a.peak_error_um:8.3f} {a.true_rms_error_um:8.3f} {a.max_force_n:8.3f} "
            f"{100 * a.saturation_duty:6.2f}" + ("  cut short" if a.cut_short else "")
        )
    for a in analyses:
        for damage in a.damage:
            out.append(f"warning: {a.path.name} is damaged: {damage}")
        for reason in a.cut_short:
            out.append(f"note: {a.path.name} was cut short: {reason}")
        if a.missed_samples or a.faulted_samples:
            out.append(
                f"note: {a.path.name}: {a.missed_samples} samples missed, "
                f"{a.faulted_samples} faulted"
            )
    return "\n".join(out)
