"""A frequency response as text and CSV (``frf``), and the margins' lines that ``frf`` and
``verify`` print."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .frf_result import FrequencyResponse
from .margins import LoopMargins


def figure_text(margins: LoopMargins, name: str) -> str:
    """One figure as printed: its value and frequency, or why there is none."""
    if margins.instability is not None:
        return "none (" + margins.instability + ")"
    if name in margins.unknown:
        return "unknown"
    value = getattr(margins, name)
    formats = {
        "gain_margin_db": ("{:.2f} dB", "phase_crossover_hz", "no phase crossover"),
        "phase_margin_deg": ("{:.2f} deg", "gain_crossover_hz", "|L| never crosses 1"),
        "sensitivity_peak_db": ("{:.2f} dB", "sensitivity_peak_hz", ""),
        "modulus_margin": ("{:.3f}", "", ""),
        "delay_margin_s": ("{:.3g} s", "", "|L| never crosses 1"),
    }
    fmt, at, none = formats[name]
    if math.isnan(value):
        return "unknown"
    if math.isinf(value):
        return f"inf ({none})"
    text = fmt.format(value)
    if at and math.isfinite(getattr(margins, at)):
        text += f" at {getattr(margins, at):.1f} Hz"
    return text


MARGIN_NAMES = (
    ("gain margin", "gain_margin_db"),
    ("phase margin", "phase_margin_deg"),
    ("delay margin", "delay_margin_s"),
    ("|S| peak", "sensitivity_peak_db"),
    ("modulus margin", "modulus_margin"),
)


def format_margins(measured: LoopMargins, model: LoopMargins | None, label: str) -> list[str]:
    """The measured figures beside the model's exact ones, then every crossover and
    every reason a figure is not given."""
    lines = [f"  {'':16s} {'measured':34s} {'model (exact; ' + label + ')' if model else ''}"]
    for title, name in MARGIN_NAMES:
        lines.append(
            f"  {title:16s} {figure_text(measured, name):34s} "
            f"{figure_text(model, name) if model is not None else ''}"
        )
    if model is not None and model.instability is None:
        lines.append(
            "  model's gain crossovers:  "
            + (
                ", ".join(
                    f"{c.frequency_hz:.1f} Hz (PM {c.margin:.1f} deg)"
                    for c in model.gain_crossovers
                )
                or "none"
            )
        )
        lines.append(
            "  model's phase crossovers: "
            + (
                ", ".join(
                    f"{c.frequency_hz:.1f} Hz (GM {c.margin:.1f} dB)"
                    for c in model.phase_crossovers
                )
                or "none"
            )
        )
    seen: set[str] = set()
    for title, name in MARGIN_NAMES:
        reason = measured.unknown.get(name)
        if reason and reason not in seen:
            seen.add(reason)
            lines.append(f"  {title}: {reason}")
    lines += [f"  note: {note}" for note in measured.notes]
    return lines


def format_frf(result: FrequencyResponse) -> str:
    trusted = int(result.trusted.sum())
    lines = [
        f"{result.path}: {len(result.frequencies_hz)} lines ({trusted} trusted), "
        f"{result.realizations} realization(s), {result.periods} steady periods, "
        f"{result.transient_periods} transient dropped"
        + (" per realization" if result.realizations > 1 else ""),
        f"  operating point: {result.operating_point.describe()}",
    ]
    if result.instability:
        lines.append(f"  no margins: {result.instability}")
    else:
        lines += format_margins(result.margins, result.model_margins, result.model_label)
    lines.append(
        f"  {'line Hz':>9s} {'|L| dB':>7s} {'∠L deg':>7s} {'model dB':>8s} {'model deg':>9s} "
        f"{'|S| dB':>7s} {'noise dB':>8s} {'nonlin dB':>9s} {'coh':>7s}  trusted"
    )
    for i, f in enumerate(result.frequencies_hz):
        loop, s = result.responses["L"][i], result.responses["S"][i]
        model = result.model["L"][i] if result.model is not None else complex("nan")
        lines.append(
            f"  {f:9.2f} {20 * math.log10(abs(loop)):7.2f} {math.degrees(np.angle(loop)):7.1f} "
            f"{20 * math.log10(abs(model)) if model == model else math.nan:8.2f} "
            f"{math.degrees(np.angle(model)) if model == model else math.nan:9.1f} "
            f"{20 * math.log10(abs(s)):7.2f} {result.noise_db[i]:8.1f} "
            f"{result.nonlinear_db[i]:9.1f} {result.coherence[i]:7.4f}  "
            + ("yes" if result.trusted[i] else "no: " + result.why_untrusted[i])
        )
    if result.realizations < 2:
        lines.append(
            "  note: one realization: nonlinear distortion cannot be told from the response "
            "(record with excitation_realizations >= 4)"
        )
    return "\n".join(lines)


def write_frf_csv(path: Path, result: FrequencyResponse) -> None:
    import csv

    from ..io.files import open_output

    rows = result.as_dict()["lines"]
    with open_output(path, "CSV") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
