"""The analysis of one log (``analyze``) and of several (``compare``): the
figures, the text, the CSV."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..io.files import open_output
from ..io.mcap_log import LoggedRun
from ..io.topics import COMMAND, ENCODER, ESTIMATES, STATE, STATUS
from ..model.metrics import DEFAULT_SETTLING_TIME_S, tracking_metrics
from ..params.modes import ControlMode
from .acceptance import (
    Options,
    line_labels,
    line_metric,
    pinned_estimates,
    ripple_residual,
    run_figures,
)
from .logs import Interventions, cut_short, logged_interventions, logged_scenario, open_run
from .signals import at_stamp, logged_result, pair_by_stamp, true_error
from .timing import TimingReport, format_timing, timing_report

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


def analyze_run(
    run: LoggedRun,
    *,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
    options: Options | None = None,
) -> Analysis:
    """The figures of a log; ``options`` measure the acceptance figures (the window
    start is ``settling_time_s`` either way)."""
    options = replace(options or Options(), window_start_s=settling_time_s)
    scenario = logged_scenario(run)
    ctrl, stage = scenario.controller, scenario.stage
    # controller/status is the record of every answered sample; the other topics
    # are paired with it by stamp.
    status = run.joint_states(STATUS)
    estimates = run.joint_states(ESTIMATES)
    n = len(status)
    t = status.column("sample_index") * ctrl.dt_s
    e = status.column("error_m")
    u = status.column("force_n")
    saturated = status.column("saturated") > 0.5
    metrics = logged_result(run, settling_time_s=settling_time_s).metrics
    estimate_history = np.full((n, estimates.position.shape[1]), math.nan)
    at_status, at_estimates = pair_by_stamp(status.stamp_ns, estimates.stamp_ns)
    estimate_history[at_status] = estimates.position[at_estimates]
    # Per answered sample, the true error beside the measured one (the CSV's rows).
    stamps = status.stamp_ns
    true_e = np.full(n, math.nan)
    state = run.series.get(STATE)
    if state is not None:
        at, same = at_stamp(state, stamps)
        true_e[same] = state.position[at[same], 0] - status.column("reference_m")[same]
    # The true-error figures cover every sample the stage ran, answered or not: a
    # stalled controller's samples count (at 0 N they are the worst ones).
    events = logged_interventions(run, sample_rate_hz=ctrl.sample_rate_hz)
    faulted = status.column("fault") != 0
    settled_status = t >= settling_time_s
    rejected = int(np.count_nonzero(settled_status & ~np.isfinite(e)))
    if state is not None and len(state):
        answer, answered = at_stamp(status, state.stamp_ns)
        stage_t, stage_e = true_error(run, scenario, state, status, answer, answered, events)
        applied = state.effort[:, 0]
        true = tracking_metrics(
            time_s=stage_t,
            error_m=stage_e,
            force_n=applied,
            saturated=np.zeros(stage_t.size, dtype=bool),
            settling_time_s=settling_time_s,
        )
        command = run.joint_states(COMMAND)
        commanded, has_command = at_stamp(command, state.stamp_ns)
        unlogged = ~has_command & (applied != 0.0)
        missed = (~has_command & ~unlogged) | (
            has_command & (command.effort[commanded, 0] != applied)
        )
        settled_stage = stage_t >= settling_time_s
        unanswered = int(np.count_nonzero(settled_stage & ~answered & ~unlogged))
        true_samples = int(np.count_nonzero(settled_stage & np.isfinite(stage_e)))
    else:  # no stage in the log (a controller driven by hand): the answered samples
        stage_t = stage_e = np.zeros(0)
        true = tracking_metrics(
            time_s=t,
            error_m=true_e,
            force_n=u,
            saturated=saturated,
            settling_time_s=settling_time_s,
        )
        missed = unlogged = np.zeros(0, dtype=bool)
        unanswered = 0
        true_samples = int(np.count_nonzero(settled_status & np.isfinite(true_e)))
    # Samples the supervisor rejected carry no error; they are left out, as in the metrics.
    mask = (t >= settling_time_s) & np.isfinite(e)
    frozen = int(np.count_nonzero(saturated)) if ctrl.mode is ControlMode.ADAPTIVE else 0

    # Spectrum of the settled measured error: one-sided, rectangular window, so that
    # the cumulative amplitude spectrum ends at the RMS (Parseval).
    settled = e[mask]
    m = settled.size
    if m >= 2:
        spectrum = np.fft.rfft(settled)
        power = np.abs(spectrum) ** 2 / m**2
        power[1 : (m + 1) // 2] *= 2.0
        freq = np.fft.rfftfreq(m, d=ctrl.dt_s)
        amplitude = 1e6 * np.sqrt(power)  # one-sided RMS amplitude of each bin
        cumulative = np.cumsum(power)
        cas = 1e6 * np.sqrt(cumulative)
        total = float(cumulative[-1])
        cas_50 = float(freq[np.searchsorted(cumulative, 0.5 * total)]) if total > 0 else 0.0
        cas_90 = float(freq[np.searchsorted(cumulative, 0.9 * total)]) if total > 0 else 0.0
    else:
        freq = amplitude = cas = np.zeros(0)
        total, cas_50, cas_90 = math.nan, math.nan, math.nan
    # Error against the encoder's spatial phase over the ripple pitch.
    # Paired by stamp: a log cut short can hold fewer encoder samples than
    # answered ones, and a missed sample shifts the two sequences.
    encoder = run.joint_states(ENCODER)
    at_status, at_encoder = pair_by_stamp(stamps, encoder.stamp_ns)
    measured = np.full(n, math.nan)
    measured[at_status] = encoder.position[at_encoder, 0]
    phased = mask & np.isfinite(measured)
    q = measured[phased]
    settled_phased = e[phased]
    phase = np.mod(q, ctrl.ripple_pitch_m) / ctrl.ripple_pitch_m
    bins = np.minimum((phase * PHASE_BINS).astype(int), PHASE_BINS - 1)
    sums = np.bincount(bins, weights=settled_phased, minlength=PHASE_BINS)
    counts = np.bincount(bins, minlength=PHASE_BINS)
    with np.errstate(invalid="ignore", divide="ignore"):
        phase_error = 1e6 * sums / counts
    centres = (np.arange(PHASE_BINS) + 0.5) / PHASE_BINS
    ripple_m, coverage = ripple_residual(q, settled_phased, ctrl.ripple_pitch_m)
    ripple = 1e6 * ripple_m

    names = estimates.names
    true_values = dict(zip(ctrl.estimate_names, stage.true_estimates()))
    final = tuple(float(v) for v in estimates.position[-1])
    figures = run_figures(
        time_s=t,
        error_m=e,
        force_n=u,
        saturated=saturated,
        measured_m=measured,
        final_estimates=final,
        stage=stage,
        ctrl=ctrl,
        options=options,
    )
    return Analysis(
        path=run.path,
        namespace=run.namespace,
        mode=ctrl.mode.value,
        sample_rate_hz=ctrl.sample_rate_hz,
        samples=n,
        complete=run.complete,
        problem=run.problem,
        settling_time_s=settling_time_s,
        rms_error_um=metrics.rms_error_um,
        peak_error_um=metrics.peak_error_um,
        true_rms_error_um=true.rms_error_um,
        true_peak_error_um=true.peak_error_um,
        max_force_n=metrics.max_force_n,
        saturated_samples=metrics.saturated_samples,
        saturation_duty=metrics.saturated_samples / n if n else math.nan,
        frozen_samples=frozen,
        estimates=dict(zip(names, final)),
        true_values={name: float(true_values.get(name, math.nan)) for name in names},
        cas_total_um=1e6 * math.sqrt(total) if total == total else math.nan,
        cas_50_hz=cas_50,
        cas_90_hz=cas_90,
        ripple_residual_um=ripple,
        pitch_coverage=coverage,
        options=options,
        figures=figures,
        pinned=pinned_estimates(final, ctrl),
        timing=timing_report(run, ctrl.sample_rate_hz),
        lines=[
            Line(label=label, frequency_hz=f_hz, amplitude_um=figures[line_metric(label)])
            for label, f_hz in line_labels(stage, ctrl)
        ],
        interventions=events,
        expected_samples=stage.samples,
        cut_short=cut_short(run, stage.samples) + _unlogged(int(np.count_nonzero(unlogged))),
        stage_samples=int(stage_t.size),
        true_error_samples=true_samples,
        measured_error_samples=int(np.count_nonzero(settled_status & np.isfinite(e))),
        unanswered_samples=unanswered,
        rejected_samples=rejected,
        missed_samples=int(np.count_nonzero(missed)),
        unlogged_answers=int(np.count_nonzero(unlogged)),
        faulted_samples=int(np.count_nonzero(faulted)),
        stage_time_s=stage_t,
        stage_true_error_m=stage_e,
        missed_mask=missed,
        faulted_mask=faulted,
        undecodable={
            topic: len(series.undecodable)
            for topic, series in run.series.items()
            if series.undecodable
        },
        damage=[d.describe() for d in run.damage],
        time_s=t,
        error_m=e,
        true_error_m=true_e,
        force_n=u,
        estimate_history=estimate_history,
        frequency_hz=freq,
        amplitude_um=amplitude,
        cas_um=cas,
        phase_centres=centres,
        phase_error_um=phase_error,
    )


def _unlogged(count: int) -> list[str]:
    if not count:
        return []
    return [
        f"{count} answers the stage applied are missing from the log (lost in transit to "
        "the logger, e.g. from a controller killed while the logger was behind)"
    ]


def analyze(
    path: str | Path,
    *,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
    allow_damage: bool = False,
    options: Options | None = None,
) -> Analysis:
    return analyze_run(
        open_run(path, allow_damage=allow_damage),
        settling_time_s=settling_time_s,
        options=options,
    )


def format_analysis(a: Analysis) -> str:
    where = f"nodes in {a.namespace}, " if a.namespace else ""
    out = [f"{a.path} ({where}{a.mode}, {a.samples} samples, settled from {a.settling_time_s:g} s)"]
    for damage in a.damage:
        out.append(f"  warning: damaged: {damage}")
    for reason in a.cut_short:
        out.append(f"  note: the run was cut short: {reason}")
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
