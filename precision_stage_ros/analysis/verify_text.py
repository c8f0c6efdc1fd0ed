"""``verify``'s cases as text (``format_verify``: each case's figures, the limits they meet or
fail, what is unknown and why; the adaptation summary) and as the JSON document."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from .verify import Case, Limits
from .verify_plan import Plan

SUMMARY_FIGURES = (
    ("gain_margin_db", "GM", "dB", -1.0),
    ("phase_margin_deg", "PM", "deg", -1.0),
    ("sensitivity_peak_db", "|S|max", "dB", 1.0),
)
"""name, title, unit, and the sign that makes "worse" larger."""


def _candidates(cases: Sequence[Case], name: str) -> list[tuple[float, str]]:
    """Every exact figure of the adapted loops: frozen at θ̂, and along each live run."""
    out = []
    for case in cases[1:]:
        m = case.response.model_margins
        if case.trajectory is not None:
            value, t = case.trajectory.worst(name)
            out.append((value, f"{case.name} at t = {t:.2f} s"))
        elif m is not None and m.instability is None:
            out.append((getattr(m, name), case.name))
    return out


def adaptation_summary(cases: Sequence[Case]) -> str:
    """One line: did adaptation reduce GM or PM, or raise |S|max, against θ₀, and by
    how much (the exact frozen-time model: at θ̂ and along the live runs)."""
    base = cases[0].response.model_margins
    if base is None or base.instability is not None:
        return "adaptation: no comparison (the loop at θ₀ has no margins)"
    parts = []
    for name, title, unit, sign in SUMMARY_FIGURES:
        candidates = _candidates(cases, name)
        if not candidates:
            continue
        value, where = max(candidates, key=lambda c: sign * c[0])
        start = getattr(base, name)
        if not (math.isfinite(value) and math.isfinite(start)):
            parts.append(
                f"{title} {figure_number(start)} at θ₀, at worst {figure_number(value)} ({where})"
            )
        elif sign * (value - start) > 0:
            verb = "raised" if sign > 0 else "reduced"
            parts.append(
                f"{title} {verb} by {abs(value - start):.2f} {unit} ({start:.2f} at θ₀ to "
                f"{value:.2f}, {where})"
            )
        else:
            parts.append(f"{title} not worse ({start:.2f} {unit} at θ₀, at worst {value:.2f})")
    return "adaptation (exact frozen-time model of the linear part): " + "; ".join(parts)


def verify_document(
    cases: Sequence[Case], the_plan: Plan, limits: Limits, operating_point: str
) -> dict[str, Any]:
    """verify --json: the limits, how it measured, every case, and the summary."""
    ctrl = the_plan.controller
    return {
        "limits": vars(limits),
        "measurement": {
            "operating_point": operating_point,
            "velocity_m_per_s": the_plan.velocity_m_per_s,
            "travel_m": list(the_plan.travel_m),
            "period_samples": the_plan.period_samples,
            "realizations": ctrl.excitation_realizations,
            "periods_per_realization": ctrl.excitation_realization_periods,
            "dense_at": list(the_plan.features),
            "warnings": the_plan.warnings,
        },
        "cases": [case.as_dict() for case in cases],
        "adaptation": adaptation_summary(cases),
    }


def figure_number(x: float) -> str:
    return f"{x:.2f}" if math.isfinite(x) else ("inf" if x > 0 else "-inf" if x < 0 else "nan")


def format_verify(cases: Sequence[Case], limits: Limits, the_plan: Plan | None = None) -> str:
    lines = [
        f"limits: gain margin >= {limits.min_gain_margin_db:g} dB, phase margin >= "
        f"{limits.min_phase_margin_deg:g} deg, |S|max <= {limits.max_sensitivity_peak_db:g} dB",
    ]
    if the_plan is not None:
        ctrl = the_plan.controller
        where = cases[0].response.operating_point.kind
        if the_plan.velocity_m_per_s:
            lo, hi = the_plan.travel_m
            where += (
                f" {the_plan.velocity_m_per_s * 1e3:.2f} mm/s over {lo * 1e3:.1f} to "
                f"{hi * 1e3:.1f} mm"
            )
        lines.append(
            f"measured at {where}; {len(cases[0].response.frequencies_hz)} lines on a "
            f"{ctrl.excitation_grid_hz:.3g} Hz grid, {ctrl.excitation_realizations} "
            f"realizations of {ctrl.excitation_realization_periods} periods "
            f"({the_plan.stage.duration_s:g} s a case), dense at: " + ", ".join(the_plan.features)
        )
        lines += [f"warning: {w}" for w in the_plan.warnings]
    for c in cases:
        r = c.response
        lines.append("")
        lines.append(
            f"{c.name}: {c.verdict}; {len(r.frequencies_hz)} lines, {int(r.trusted.sum())} "
            f"trusted; {r.operating_point.describe()}; RMS error during the measurement "
            f"{c.rms_error_um:.3f} um"
        )
        if r.instability:
            lines.append(f"  no margins: {r.instability}")
        else:
            from .frf_text import format_margins

            lines += format_margins(r.margins, r.model_margins, r.model_label)
        if c.trajectory is not None:
            gm, gm_t = c.trajectory.worst("gain_margin_db")
            pm, pm_t = c.trajectory.worst("phase_margin_deg")
            sp, sp_t = c.trajectory.worst("sensitivity_peak_db")
            lines.append(
                f"  frozen-time model along the run ({len(c.trajectory.times_s)} θ̂): least GM "
                f"{figure_number(gm)} dB at {gm_t:.2f} s, least PM {figure_number(pm)} deg at "
                f"{pm_t:.2f} s, largest |S| {figure_number(sp)} dB at {sp_t:.2f} s"
            )
        for failure in c.failures:
            lines.append(f"  FAIL: {failure}")
        for unknown in c.unknowns:
            lines.append(f"  unknown: {unknown}")
    lines.append("")
    lines.append(adaptation_summary(cases))
    return "\n".join(lines)
