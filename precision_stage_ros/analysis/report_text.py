"""An analysis as text (``analyze``, ``compare``) and as CSV."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from ..io.files import open_output
from .logs import Interventions
from .result import Analysis
from .timing import format_timing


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
