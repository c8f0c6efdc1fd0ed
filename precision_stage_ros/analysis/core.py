"""Replay MCAP logs into the figures a motion engineer asks for (ROS-free).

Works on logs from the ROS logger and from ``simulate --mcap`` alike.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, LogError, OutputError
from ..io.files import open_output
from ..io.mcap_log import JointStateSeries, LoggedRun, read_log
from ..io.topics import COMMAND, ENCODER, ESTIMATES, STATE, STATUS, TYPES, sample_index
from ..model.metrics import DEFAULT_SETTLING_TIME_S, TrackingMetrics, tracking_metrics
from ..model.safety import SupervisedController
from ..params.config import Scenario
from ..params.modes import ControlMode
from ..params.schema import CONTROLLER_SCHEMA, STAGE_SCHEMA, ParamSpec, spec_by_name
from ..params.values import (
    ControllerParams,
    StageParams,
    check_consistent,
    controller_params_from_values,
    stage_params_from_values,
)

PHASE_BINS = 36


def open_run(path: str | Path, *, allow_damage: bool = False) -> LoggedRun:
    """Read a log and check that it is one of ours, with a clear error if not.
    A damaged log is refused (:class:`DamagedLog`) unless ``allow_damage``; then
    its damaged parts are left out and ``damage`` names them."""
    run = read_log(path, allow_damage=allow_damage)
    if ENCODER not in run.topics or run.counts.get(ENCODER, 0) == 0:
        ours = set(TYPES)
        foreign = sorted(
            t for t in run.topics if t not in ours and t not in ("/parameter_events", "/rosout")
        )
        if foreign:
            shown = ", ".join(foreign[:5]) + (" …" if len(foreign) > 5 else "")
            raise LogError(
                f"{str(path)!r} has no {ENCODER} messages and unknown topics "
                f"({shown}): it was not written by precision_stage_ros"
            )
        raise LogError(f"{str(path)!r} has no {ENCODER} messages")
    for topic in (ENCODER, STATUS, COMMAND, ESTIMATES):
        if run.counts.get(topic, 0) == 0:
            raise LogError(f"{str(path)!r} has no {topic} messages")
        if topic in run.series and not len(run.series[topic]):
            raise LogError(
                f"{str(path)!r}: none of the {run.counts[topic]} messages on "
                f"{topic} decodes as a JointState"
            )
    return run


def _known(schema: Sequence[ParamSpec], values: Mapping[str, object]) -> dict[str, object]:
    names = spec_by_name(schema)
    return {name: value for name, value in values.items() if name in names}


def logged_scenario(run: LoggedRun) -> Scenario:
    """The stage and controller parameters the log records."""
    try:
        stage_values = run.parameters("stage")
        controller_values = run.parameters("controller")
        # A log from an older version may lack parameters added since; they take
        # their defaults, which never change the behaviour of older runs.
        stage = stage_params_from_values(_known(STAGE_SCHEMA, stage_values))
        controller = controller_params_from_values(_known(CONTROLLER_SCHEMA, controller_values))
    except ConfigError as exc:
        raise LogError(f"log {str(run.path)!r}: recorded parameters are invalid: {exc}") from None
    check_consistent(stage, controller)
    return Scenario(stage=stage, controller=controller, source=str(run.path))


def cut_short(run: LoggedRun, expected_samples: int) -> list[str]:
    """Why this log is not the whole run of its scenario (empty when it is): parts
    of it are damaged and left out, the file ends early, its writer says the run
    did not end well, or the stage's
    per-sample topics hold another count than the scenario's samples."""
    reasons = []
    lost = sum(1 for d in run.damage if d.lost)
    if lost:
        reasons.append(f"{lost} part(s) of the file are damaged (see the warnings)")
    if not run.complete:
        reasons.append(f"{run.problem}; read by scanning, up to the last whole chunk")
    record = run.run_record
    if record is not None and not record.complete:
        reasons.append(
            f"the logger says: {record.outcome.replace('_', ' ')}"
            + (f" ({record.reason})" if record.reason else "")
        )
    for topic in (ENCODER, STATE):
        count = run.counts.get(topic, 0)
        if topic == STATE and count == 0:
            continue  # a log of a controller driven without a stage
        if count < expected_samples:
            reasons.append(f"{topic} holds {count} of the scenario's {expected_samples} samples")
        elif count > expected_samples:
            reasons.append(
                f"{topic} holds {count} messages, more than the scenario's "
                f"{expected_samples} samples: messages of another run, or a "
                "log of two"
            )
    return reasons


def _parameters_at(
    run: LoggedRun, base: ControllerParams, changes: Sequence[ParameterChange]
) -> ControllerParams:
    """The controller's parameters after ``changes`` (live changes, in sample order)
    took effect on top of its start values ``base``."""
    if not changes:
        return base
    from ..params.values import as_values

    values: dict[str, object] = dict(as_values(base))
    for change in changes:
        values.update(change.values)
    return _controller_params(run, values)


def true_error(
    run: LoggedRun,
    scenario: Scenario,
    state: JointStateSeries,
    status: JointStateSeries,
    answer: np.ndarray,
    answered: np.ndarray,
    events: Interventions,
) -> tuple[np.ndarray, np.ndarray]:
    """(t_k, x_k − q_d(t_k)) for every stage sample of ``state``.

    ``answer``/``answered``: for each stage sample, its controller/status message
    (:func:`_at_stamp`). The reference is what the controller used where it
    answered with one (reference_m); elsewhere (a missed or rejected sample, a
    stalled or restarted controller), q_d(t_k) with the parameters in effect at k. So the true
    error covers every sample the stage ran, answered or not.
    """
    dt_s = scenario.controller.dt_s
    ks = np.rint(state.stamp_ns * scenario.controller.sample_rate_hz / 1e9).astype(np.int64)
    reference = np.full(len(state), math.nan)
    reference[answered] = status.column("reference_m")[answer[answered]]
    from ..model.reference import MultisineReference

    changes = events.change_list
    change_samples = [c.sample for c in changes]
    # One reference per set of changes in effect (keyed by how many there are).
    evaluators: dict[int, Any] = {}
    # Also where it answered without one: a rejected or latched sample carries NaN.
    for i in np.flatnonzero(~np.isfinite(reference)).tolist():
        k = int(ks[i])
        in_effect = bisect.bisect_right(change_samples, k)
        evaluate = evaluators.get(in_effect)
        if evaluate is None:
            params = _parameters_at(run, scenario.controller, changes[:in_effect])
            evaluate = evaluators[in_effect] = MultisineReference(
                amplitudes_m=params.reference_amplitudes_m,
                frequencies_hz=params.reference_frequencies_hz,
            ).evaluate
        reference[i] = evaluate(k * dt_s)[0]
    return ks * dt_s, state.position[:, 0] - reference


def spans(time_s: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """The [start, end] times of each run of consecutive True samples."""
    if not mask.any():
        return []
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(time_s[a]), float(time_s[b])) for a, b in zip(starts, ends)]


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


def _line_amplitude(t: np.ndarray, e: np.ndarray, f_hz: float) -> float:
    """Least-squares amplitude of a sinusoid at exactly f_hz (no leakage, no scalloping)."""
    if e.size < 3:
        return math.nan
    w = 2.0 * math.pi * f_hz * t
    basis = np.column_stack([np.sin(w), np.cos(w), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, e, rcond=None)
    return float(math.hypot(coef[0], coef[1]))


def _at_stamp(series: JointStateSeries, stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each stamp, the index of the first message of ``series`` with that stamp,
    and whether there is one: a lookup (stage/state: the true state at t_k, however
    often t_k was answered; controller/status: the answer to t_k, if any). One-to-
    one pairing of messages is :func:`pair_by_stamp`."""
    if not len(series):
        return (np.zeros(stamps_ns.size, dtype=np.intp), np.zeros(stamps_ns.size, dtype=bool))
    keys = series.stamp_ns
    if keys.size > 1 and not (np.diff(keys) > 0).all():
        # Stamps repeat or go back (a duplicated, out-of-order or re-answered sample).
        keys, first = np.unique(keys, return_index=True)
    else:
        first = np.arange(keys.size, dtype=np.intp)
    at = np.minimum(np.searchsorted(keys, stamps_ns), keys.size - 1)
    return first[at], keys[at] == stamps_ns


def pair_by_stamp(a_ns: np.ndarray, b_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j): the j-th message of b carries the stamp of the i-th of a,
    occurrence for occurrence (the second message of a stamp pairs with the second).

    Two topics of one node are not aligned by position: a node killed between two
    publishes leaves one more message on one of them, and a duplicated or out-of-
    order sample is answered too, so stamps may repeat or go back.
    """
    if a_ns.size == b_ns.size and np.array_equal(a_ns, b_ns):
        index = np.arange(a_ns.size, dtype=np.intp)
        return index, index

    def keyed(stamps: np.ndarray) -> dict[tuple[int, int], int]:
        seen: dict[int, int] = {}
        out = {}
        for i, stamp in enumerate(stamps.tolist()):
            j = seen.get(stamp, 0)
            seen[stamp] = j + 1
            out[(stamp, j)] = i
        return out

    b = keyed(b_ns)
    pairs = [(i, b[key]) for key, i in keyed(a_ns).items() if key in b]
    if not pairs:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    ia, ib = zip(*pairs)
    return np.asarray(ia, dtype=np.intp), np.asarray(ib, dtype=np.intp)


def status_metrics(
    status: JointStateSeries, *, dt_s: float, settling_time_s: float
) -> TrackingMetrics:
    """simulate's metrics from controller/status alone (it carries the force too).

    t_k = k·dt exactly as the controller computed it: from the logged sample index.
    """
    return tracking_metrics(
        time_s=status.column("sample_index") * dt_s,
        error_m=status.column("error_m"),
        force_n=status.column("force_n"),
        saturated=status.column("saturated") > 0.5,
        settling_time_s=settling_time_s,
    )


def analyze_run(run: LoggedRun, *, settling_time_s: float = DEFAULT_SETTLING_TIME_S) -> Analysis:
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
    metrics = status_metrics(status, dt_s=ctrl.dt_s, settling_time_s=settling_time_s)
    estimate_history = np.full((n, estimates.position.shape[1]), math.nan)
    at_status, at_estimates = pair_by_stamp(status.stamp_ns, estimates.stamp_ns)
    estimate_history[at_status] = estimates.position[at_estimates]
    # Per answered sample, the true error beside the measured one (the CSV's rows).
    stamps = status.stamp_ns
    true_e = np.full(n, math.nan)
    state = run.series.get(STATE)
    if state is not None:
        at, same = _at_stamp(state, stamps)
        true_e[same] = state.position[at[same], 0] - status.column("reference_m")[same]
    # The true-error figures cover every sample the stage ran, answered or not: a
    # stalled controller's samples count (at 0 N they are the worst ones).
    events = logged_interventions(run, sample_rate_hz=ctrl.sample_rate_hz)
    faulted = status.column("fault") != 0
    settled_status = t >= settling_time_s
    rejected = int(np.count_nonzero(settled_status & ~np.isfinite(e)))
    if state is not None and len(state):
        answer, answered = _at_stamp(status, state.stamp_ns)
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
        commanded, has_command = _at_stamp(command, state.stamp_ns)
        missed = ~has_command | (command.effort[commanded, 0] != applied)
        settled_stage = stage_t >= settling_time_s
        unanswered = int(np.count_nonzero(settled_stage & ~answered))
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
        missed = np.zeros(0, dtype=bool)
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
    lines = [
        Line(
            label="disturbance",
            frequency_hz=stage.disturbance_frequency_hz,
            amplitude_um=1e6 * _line_amplitude(t[mask], settled, stage.disturbance_frequency_hz),
        )
    ]
    for i, f in enumerate(ctrl.reference_frequencies_hz, start=1):
        lines.append(
            Line(
                label=f"reference {i}",
                frequency_hz=f,
                amplitude_um=1e6 * _line_amplitude(t[mask], settled, f),
            )
        )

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
    # The first spatial harmonic of the error is identifiable only when the run
    # sweeps a whole pitch; over less, it is confounded with the tracking error.
    coverage = float(np.ptp(q)) / ctrl.ripple_pitch_m if q.size else 0.0
    ripple = math.nan
    if q.size >= 3 and coverage >= 1.0:
        ripple = 1e6 * _line_amplitude(phase, settled_phased, 1.0)

    names = estimates.names
    true_values = dict(zip(ctrl.estimate_names, stage.true_estimates()))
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
        estimates={name: float(v) for name, v in zip(names, estimates.position[-1])},
        true_values={name: float(true_values.get(name, math.nan)) for name in names},
        lines=lines,
        cas_total_um=1e6 * math.sqrt(total) if total == total else math.nan,
        cas_50_hz=cas_50,
        cas_90_hz=cas_90,
        ripple_residual_um=ripple,
        pitch_coverage=coverage,
        interventions=events,
        expected_samples=stage.samples,
        cut_short=cut_short(run, stage.samples),
        stage_samples=int(stage_t.size),
        true_error_samples=true_samples,
        measured_error_samples=int(np.count_nonzero(settled_status & np.isfinite(e))),
        unanswered_samples=unanswered,
        rejected_samples=rejected,
        missed_samples=int(np.count_nonzero(missed)),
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


def analyze(
    path: str | Path,
    *,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
    allow_damage: bool = False,
) -> Analysis:
    return analyze_run(open_run(path, allow_damage=allow_damage), settling_time_s=settling_time_s)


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
    ]
    if a.missed_samples or a.faulted_samples:
        out.append(
            f"  samples the controller did not steer: {a.missed_samples} missed (the "
            f"stage applied 0 N, not the command: none came in time), "
            f"{a.faulted_samples} faulted (rejected, or held at the safe force)"
        )
    out.append("  estimate                 final          true")
    for name, value in a.estimates.items():
        out.append(f"    {name:<22s} {value:12.6g}  {a.true_values[name]:12.6g}")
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
    out += _format_interventions(a.interventions)
    return "\n".join(out)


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


def _intervention_lines(ev: Interventions) -> list[tuple[int, str]]:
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
    lines = _intervention_lines(ev)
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


def plot_analysis(path: Path, a: Analysis) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    ax = axes[0][0]
    ax.plot(a.time_s, 1e6 * a.error_m, lw=0.7, label="measured")
    if a.stage_time_s.size:
        ax.plot(a.stage_time_s, 1e6 * a.stage_true_error_m, lw=0.7, label="true")
    else:
        ax.plot(a.time_s, 1e6 * a.true_error_m, lw=0.7, label="true")
    # Where the controller did not steer: shaded, so a figure never hides it.
    shaded = [
        (spans(a.stage_time_s, a.missed_mask), "tab:red", "missed (0 N applied)"),
        (spans(a.time_s, a.faulted_mask), "tab:orange", "faulted (safe force)"),
    ]
    for runs, colour, label in shaded:
        for i, (t0, t1) in enumerate(runs):
            for axis in (axes[0][0], axes[0][1]):
                axis.axvspan(
                    t0,
                    t1 + 1.0 / a.sample_rate_hz,
                    color=colour,
                    alpha=0.25,
                    lw=0,
                    label=label if i == 0 and axis is ax else None,
                )
    ax.set(xlabel="time (s)", ylabel="tracking error (um)", title="Tracking error")
    ax.legend(loc="upper right")
    ax = axes[0][1]
    ax.plot(a.time_s, a.force_n, lw=0.7)
    ax.set(xlabel="time (s)", ylabel="force (N)", title="Force")
    ax = axes[1][0]
    names = list(a.estimates)
    for i, name in enumerate(names):
        true = a.true_values[name]
        scale = abs(true) if true else 1.0
        (line,) = ax.plot(a.time_s, a.estimate_history[:, i] / scale, lw=0.8, label=name)
        ax.axhline(true / scale, color=line.get_color(), ls="--", lw=0.6)
    ax.set(
        xlabel="time (s)",
        ylabel="estimate / |true| (dashed: true)",
        title="Estimates against true values",
    )
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1][1]
    ax.semilogx(a.frequency_hz[1:], a.cas_um[1:])
    for ln in a.lines:
        ax.axvline(ln.frequency_hz, ls=":", lw=0.8)
        ax.text(
            ln.frequency_hz,
            0.03,
            f" {ln.label}",
            rotation=90,
            fontsize=7,
            va="bottom",
            transform=ax.get_xaxis_transform(),
        )
    ax.set(
        xlabel="frequency (Hz)",
        ylabel="cumulative amplitude (um)",
        title="Cumulative amplitude spectrum",
    )
    # Live changes, resets and restarts, where they took effect: numbered marks
    # (staggered, as they often come close together) and a list of what they were.
    events = _intervention_lines(a.interventions)
    for i, (k, _text) in enumerate(events, start=1):
        t = k / a.sample_rate_hz
        for ax in (axes[0][0], axes[0][1], axes[1][0]):
            ax.axvline(t, color="0.4", ls=":", lw=0.8)
        axes[0][0].text(
            t,
            0.97 - 0.06 * ((i - 1) % 4),
            f" {i}",
            fontsize=7,
            va="top",
            transform=axes[0][0].get_xaxis_transform(),
        )
    if events:
        axes[0][0].text(
            0.99,
            0.03,
            "\n".join(f"{i}: sample {k}: {text}" for i, (k, text) in enumerate(events, start=1)),
            fontsize=7,
            ha="right",
            va="bottom",
            transform=axes[0][0].transAxes,
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8},
        )
    title = f"{a.path.name}: {a.mode}"
    if a.cut_short:
        title += " (cut short: " + "; ".join(a.cut_short)[:120] + ")"
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def plot_compare(path: Path, analyses: Sequence[Analysis]) -> None:
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7))
    for a in analyses:
        top.plot(a.time_s, 1e6 * a.error_m, lw=0.7, label=f"{a.path.name} ({a.mode})")
        bottom.semilogx(a.frequency_hz[1:], a.cas_um[1:], label=a.path.name)
    top.set(xlabel="time (s)", ylabel="measured error (um)")
    bottom.set(xlabel="frequency (Hz)", ylabel="cumulative amplitude (um)")
    top.legend(loc="upper right")
    fig.tight_layout()
    _save(fig, path)


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise MissingPlotting() from None
    return plt


def plot_format(path: Path) -> str:
    """The image format ``path`` names by its extension, checked before any work:
    matplotlib would otherwise append ".png" to a name without one (writing
    somewhere else than asked) or fail late on an unknown one."""
    _pyplot()
    from matplotlib.backend_bases import FigureCanvasBase

    supported = FigureCanvasBase.get_supported_filetypes()
    fmt = path.suffix.lstrip(".").lower()
    if not fmt:
        raise OutputError(
            f"plot {str(path)!r} has no extension to name its format (e.g. .png, .pdf, .svg)"
        )
    if fmt not in supported:
        raise OutputError(
            f"plot {str(path)!r}: format {fmt!r} is not supported (one of "
            f"{', '.join(sorted(supported))})"
        )
    return fmt


def _save(fig: Any, path: Path) -> None:
    """Render in memory, then write: a full disk or a vanished directory is an
    OutputError naming the file, never an exit 0 with nothing written."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=120, format=plot_format(path))
    try:
        with path.open("wb") as handle:
            handle.write(buffer.getvalue())
    except OSError as exc:
        raise OutputError(f"cannot write plot {str(path)!r}: {exc.strerror or exc}") from None


class MissingPlotting(ImportError):
    """matplotlib (the ``plot`` extra) is not installed."""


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


# --------------------------------------------------------------------------- replay


@dataclass(frozen=True, kw_only=True)
class ParameterChange:
    """Controller parameters that took effect at one sample, as the log records them."""

    sample: int
    values: dict[str, object]


@dataclass(frozen=True, kw_only=True)
class Interventions:
    """What the log says happened to the controller between samples.

    ``starts`` holds the parameters of each controller process in order (a
    restart mid-run is a second start); the flags come from controller/status.
    """

    starts: list[dict[str, object]]
    changes: dict[int, dict[str, object]]
    started_at: frozenset[int]
    estimates_reset_at: frozenset[int]
    fault_reset_at: frozenset[int]
    watchdog_at: frozenset[int]

    @property
    def change_list(self) -> list[ParameterChange]:
        return [ParameterChange(sample=k, values=v) for k, v in sorted(self.changes.items())]


def _flagged(status: JointStateSeries, name: str) -> frozenset[int]:
    if name not in status.names:  # a log from before the flag existed
        return frozenset()
    ks = status.column("sample_index")[status.column(name) > 0.5]
    return frozenset(int(k) for k in np.rint(ks).astype(np.int64).tolist())


def logged_interventions(
    run: LoggedRun, *, sample_rate_hz: float, node: str = "controller"
) -> Interventions:
    """Parameter changes (with the sample they took effect at), resets, restarts."""
    starts: list[dict[str, object]] = []
    changes: dict[int, dict[str, object]] = {}
    for event in run.parameter_events:
        if event.node != run.node_name(node):
            continue
        if event.new_parameters:
            starts.append(dict(event.new_parameters))
        if event.changed_parameters:
            k = sample_index(event.stamp_ns, sample_rate_hz)
            changes.setdefault(k, {}).update(event.changed_parameters)
    status = run.joint_states(STATUS)
    started = _flagged(status, "controller_started")
    encoder = run.series.get(ENCODER)
    if not started and encoder is not None and len(encoder):
        # No start in the log (it began late, or predates the flag): the controller
        # is taken to have seen every logged encoder sample.
        started = frozenset([sample_index(int(encoder.stamp_ns[0]), sample_rate_hz)])
    return Interventions(
        starts=starts or [run.parameters(node)],
        changes=changes,
        started_at=started,
        estimates_reset_at=_flagged(status, "estimates_reset"),
        fault_reset_at=_flagged(status, "fault_reset"),
        watchdog_at=_flagged(status, "watchdog_expired"),
    )


@dataclass(frozen=True, kw_only=True)
class ReplayResult:
    samples: int
    max_command_difference_n: float
    max_estimate_difference: float
    controller_starts: int = 1
    parameter_changes: int = 0
    resets: int = 0


def replay_controller(run: LoggedRun) -> ReplayResult:
    """Re-run the control law on the logged encoder samples, with the logged parameters.

    The law steps through every encoder sample, as the controller did, with what
    happened between samples applied before the sample it preceded, in the node's
    order: the watchdog, a fault reset, an estimate reset, parameter changes; a
    controller restarted mid-run is a fresh law from its first answered sample,
    with its own start parameters; a message on the encoder topic that does not
    decode is the fault it was to the controller. Its output is compared with the
    logged command and estimates of the same stamp, wherever the log holds them
    (``samples`` counts those comparisons).
    """
    scenario = logged_scenario(run)
    encoder = run.joint_states(ENCODER)
    command = run.joint_states(COMMAND)
    estimates = run.joint_states(ESTIMATES)
    if not len(command):
        return ReplayResult(samples=0, max_command_difference_n=0.0, max_estimate_difference=0.0)
    rate = scenario.controller.sample_rate_hz
    events = logged_interventions(run, sample_rate_hz=rate)
    # Encoder samples after the last answered one cannot be compared with anything.
    n = int(np.searchsorted(encoder.stamp_ns, command.stamp_ns.max(), side="right"))
    ks = np.rint(encoder.stamp_ns[:n] * rate / 1e9).astype(np.int64).tolist()
    forces = np.full(n, math.nan)
    thetas = np.full((n, scenario.controller.estimate_count), math.nan)
    ctrl: SupervisedController | None = None
    values: dict[str, object] = {}
    starts = iter(events.starts)
    begun: set[int] = set()
    seen: set[int] = set()
    resets = changes = 0
    unreadable_before = Counter(encoder.undecodable)
    for i, (k, q) in enumerate(zip(ks, encoder.position[:n, 0].tolist())):
        if k in events.started_at and k not in begun:
            begun.add(k)
            # A restarted process reads the same params file as the first.
            values = dict(next(starts, events.starts[0]))
            ctrl = SupervisedController(_controller_params(run, values))
        if ctrl is None:
            continue  # no controller was running yet
        for _ in range(unreadable_before[i]):
            ctrl.reject_unreadable()
        if k not in seen:  # a duplicated sample follows what preceded its first copy
            seen.add(k)
            if k in events.watchdog_at:
                ctrl.watchdog_expired()
            if k in events.fault_reset_at:
                ctrl.reset_fault()
                resets += 1
            if k in events.estimates_reset_at:
                ctrl.controller.reset_estimates()
                resets += 1
            change = events.changes.get(k)
            if change is not None:
                values.update(change)
                ctrl.configure(_controller_params(run, values))
                changes += 1
        forces[i] = ctrl.step(k, q).output.force_n
        thetas[i] = ctrl.controller.estimates
    asked = encoder.stamp_ns[:n]
    replayed, logged = pair_by_stamp(asked, command.stamp_ns)
    du = np.abs(forces[replayed] - command.effort[logged, 0])
    replayed_e, logged_e = pair_by_stamp(asked, estimates.stamp_ns)
    dth = np.abs(thetas[replayed_e] - estimates.position[logged_e])
    return ReplayResult(
        samples=int(replayed.size),
        max_command_difference_n=float(du.max()) if du.size else 0.0,
        max_estimate_difference=float(dth.max()) if dth.size else 0.0,
        controller_starts=len(begun),
        parameter_changes=changes,
        resets=resets,
    )


def _controller_params(run: LoggedRun, values: Mapping[str, object]) -> ControllerParams:
    try:
        return controller_params_from_values(_known(CONTROLLER_SCHEMA, values))
    except ConfigError as exc:
        raise LogError(
            f"log {str(run.path)!r}: recorded controller parameters are invalid: {exc}"
        ) from None


def parse_overrides(items: Sequence[str]) -> dict[str, dict[str, object]]:
    """``controller.ks_n_s_per_m=70`` → {"controller": {"ks_n_s_per_m": 70.0}}."""
    import yaml

    from ..params.config import _RosYamlLoader

    out: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        node, dot, name = key.partition(".")
        if not sep or not dot or node not in ("stage", "controller") or not name:
            raise ConfigError(
                f"--set: {item!r} is not NODE.NAME=VALUE with NODE stage or controller"
            )
        try:
            value = yaml.load(text, Loader=_RosYamlLoader)
        except yaml.YAMLError:
            raise ConfigError(f"--set: value {text!r} of {key} is not valid YAML") from None
        out.setdefault(node, {})[name] = value
    return out


def what_if(run: LoggedRun, overrides: Mapping[str, Mapping[str, object]]) -> Scenario:
    """The logged scenario with overrides, checked like a params file."""
    base = logged_scenario(run)
    from ..params.values import as_values

    stage_values = {**as_values(base.stage), **overrides.get("stage", {})}
    controller_values = {**as_values(base.controller), **overrides.get("controller", {})}
    stage: StageParams = stage_params_from_values(stage_values)
    controller: ControllerParams = controller_params_from_values(controller_values)
    check_consistent(stage, controller)
    return Scenario(stage=stage, controller=controller, source=f"{run.path} with overrides")
