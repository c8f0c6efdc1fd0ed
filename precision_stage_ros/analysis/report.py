"""The analysis of one log (``analyze``): its figures, computed window by window
(:class:`_Totals`), into an :class:`.result.Analysis`; :mod:`.report_text` formats it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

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
from .result import Analysis, Line
from .signals import at_stamp, pair_by_stamp, true_error
from .timing import TimingTotals

PHASE_BINS = 36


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
