"""How ``verify`` measures: the excitation's lines and period, dense where the loop's answer
is hard (each lightly damped pole or zero of the analytic loops, each crossover and |S|
peak), the constant-velocity ramp that fits the travel and the force budget, and the
measurement's own settings (``Measurement``, the resulting ``Plan``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..model.excitation import excitation_bins, reference_fundamental_bin
from ..params.config import Scenario
from ..params.values import (
    ControllerParams,
    StageParams,
    as_values,
    controller_params_from_values,
    stage_params_from_values,
)
from .margins import RationalLoop, exact_margins

OPERATING_POINTS = ("constant-velocity", "standstill", "reference")
# Lines: ±4 half-power widths around a lightly damped pole or zero (ζ below 0.1),
# ±3 % (at least 3 bins) around a crossover or an |S| peak; a period long enough
# for 5 lines within ±1 width (f_r(1 ± ζ)) of the sharpest mode, from 0.5 to 5 s.
LIGHT_DAMPING = 0.1
MODE_WIDTHS = 4.0
FEATURE_SPAN = 0.03
LINES_PER_MODE_BAND = 5
MIN_PERIOD_S, MAX_PERIOD_S = 0.5, 5.0
# A ramp may use this much of the force limit (the spring over the travel, the
# damping at v, friction, ripple, the disturbance and the excitation's peak).
FORCE_BUDGET_SHARE = 0.8


@dataclass(frozen=True)
class Measurement:
    """How verify excites and where: what :func:`plan` chose."""

    operating_point: str = "constant-velocity"
    ramp_velocity_m_per_s: float = 0.01
    travel_m: tuple[float, float] | None = None
    realizations: int = 4
    steady_periods: int = 2
    transient_periods: int = 1


@dataclass
class Plan:
    stage: StageParams
    controller: ControllerParams
    """The scenario's controller with the measurement's excitation and reference."""
    velocity_m_per_s: float
    travel_m: tuple[float, float]
    period_samples: int
    features: list[str]
    warnings: list[str]


def with_controller(ctrl: ControllerParams, **changes: object) -> ControllerParams:
    return controller_params_from_values({**as_values(ctrl), **changes})


def _loops(scenario: Scenario, estimate_sets: Sequence[Sequence[float]]) -> list[RationalLoop]:
    from . import linear_model

    return [RationalLoop.of(linear_model.loop(scenario, tuple(th))) for th in estimate_sets]


def _dense_lines(
    scenario: Scenario, estimate_sets: Sequence[Sequence[float]], lo_hz: float, hi_hz: float
) -> tuple[set[float], list[float], list[str], list[str]]:
    """Where the model's loops (at each set of estimates) are sharp: the lines wanted
    there, the half-power widths of their lightly damped poles and zeros, what they
    are (in the band), and what lies outside the band."""
    features: list[str] = []
    lines_hz: set[float] = set()
    widths: list[float] = []
    outside: list[str] = []
    for loop in _loops(scenario, estimate_sets):
        for f, width in loop.resonances_hz():
            if not width < LIGHT_DAMPING * f:
                continue
            name = f"a lightly damped pole or zero at {f:.1f} Hz (ζ ≈ {width / f:.3f})"
            if lo_hz <= f <= hi_hz:
                widths.append(width)
                features.append(name)
                span = MODE_WIDTHS * width
                lines_hz.update(float(x) for x in np.linspace(f - span, f + span, 41))
            else:
                outside.append(name)
        margins = exact_margins(loop, f_min_hz=max(lo_hz / 10.0, 1e-3))
        if margins.instability is not None:
            continue
        named = [
            *(
                (c.frequency_hz, f"a phase crossover at {c.frequency_hz:.1f} Hz")
                for c in margins.phase_crossovers
            ),
            *(
                (c.frequency_hz, f"a gain crossover at {c.frequency_hz:.1f} Hz")
                for c in margins.gain_crossovers
            ),
            (margins.sensitivity_peak_hz, f"the |S| peak at {margins.sensitivity_peak_hz:.1f} Hz"),
        ]
        for f, name in named:
            if lo_hz <= f <= hi_hz:
                features.append(name)
                lines_hz.update(
                    float(x)
                    for x in np.linspace(f * (1 - FEATURE_SPAN), f * (1 + FEATURE_SPAN), 13)
                )
            else:
                outside.append(name)
    return lines_hz, widths, _distinct(features), outside


def _distinct(names: list[str]) -> list[str]:
    """The features once each: the loops at θ₀ and θ̂ have nearly the same (within 1 %)."""
    import re

    kept: list[str] = []
    seen: list[tuple[str, float]] = []
    for name in names:
        number = re.search(r"at ([0-9.]+) Hz", name)
        kind = name.split(" at ")[0]
        f = float(number.group(1)) if number else math.nan
        if any(k == kind and abs(f - g) <= 0.01 * g for k, g in seen):
            continue
        seen.append((kind, f))
        kept.append(name)
    return kept


def plan(scenario: Scenario, estimate_sets: Sequence[Sequence[float]], how: Measurement) -> Plan:
    """The measurement's excitation, reference and run (module docstring)."""
    stage, ctrl = scenario.stage, scenario.controller
    if how.operating_point not in OPERATING_POINTS:
        choices = ", ".join(OPERATING_POINTS)
        raise ConfigError(f"--operating-point: {how.operating_point!r} is not one of {choices}")
    if how.realizations < 2:
        raise ConfigError(
            f"--realizations: value {how.realizations} must be at least 2 (4 or more is "
            "advised): one realization cannot tell nonlinear distortion from the response"
        )
    if how.steady_periods < 2:
        raise ConfigError(
            f"--periods: value {how.steady_periods} must be at least 2: the noise is the "
            "spread between a realization's periods"
        )
    if how.transient_periods < 1:
        raise ConfigError(
            f"--transient-periods: value {how.transient_periods} must be at least 1: each "
            "realization starts with a transient"
        )
    fs = stage.sample_rate_hz
    lo_hz, hi_hz = ctrl.excitation_min_hz, ctrl.excitation_max_hz
    lines_hz, widths, features, outside = _dense_lines(scenario, estimate_sets, lo_hz, hi_hz)
    warnings: list[str] = []
    if outside:
        warnings.append(
            f"the excitation band {lo_hz:g}-{hi_hz:g} Hz leaves out what the model predicts: "
            + "; ".join(sorted(set(outside)))
        )
    # The grid: LINES_PER_MODE_BAND lines inside ±1 width of the sharpest mode.
    spacing = min([2.0 * w / (LINES_PER_MODE_BAND - 1) for w in widths], default=1.0 / MIN_PERIOD_S)
    period_s = min(max(1.0 / spacing, MIN_PERIOD_S), MAX_PERIOD_S)
    if 1.0 / spacing > MAX_PERIOD_S:
        warnings.append(
            f"the sharpest mode needs a {1.0 / spacing:.1f} s period for "
            f"{LINES_PER_MODE_BAND} lines in its half-power band; {MAX_PERIOD_S:g} s is used"
        )
    n = math.ceil(period_s * fs)
    if how.operating_point == "reference":
        # Tracking the reference, its harmonics are not excited: a whole number of 3 of
        # its fundamental periods leaves two lines in three free (model/excitation.py).
        fundamental = reference_fundamental_bin(ctrl)
        if fundamental is not None:
            base = round(3.0 * fs / (float(fundamental) * ctrl.excitation_grid_hz))
            n = math.ceil(n / base) * base
    grid_hz = fs / n
    # Lines closer than the grid fall on one bin (excitation_bins keeps each once).
    extra = sorted({round(f / grid_hz) * grid_hz for f in lines_hz if 0 < f < fs / 2})
    cycle = n * how.realizations * (how.steady_periods + how.transient_periods)
    duration_s = cycle / fs
    changes: dict[str, object] = {
        "excitation_period_samples": n,
        "excitation_realizations": how.realizations,
        "excitation_realization_periods": how.steady_periods + how.transient_periods,
        "excitation_extra_lines_hz": extra or [0.0],
        "excitation_min_hz": max(lo_hz, grid_hz),
    }
    stage_changes: dict[str, object] = {"duration_s": duration_s}
    velocity = 0.0
    start = stage.initial_position_m
    if how.operating_point == "constant-velocity":
        velocity, start = _ramp(stage, ctrl, how, grid_hz, duration_s)
        changes.update(
            reference_amplitudes_m=[0.0] * len(ctrl.reference_amplitudes_m),
            reference_velocity_m_per_s=velocity,
            reference_ramp_start_m=start,
        )
        stage_changes.update(initial_position_m=start, initial_velocity_m_per_s=velocity)
    elif how.operating_point == "standstill":
        changes.update(
            reference_amplitudes_m=[0.0] * len(ctrl.reference_amplitudes_m),
            reference_velocity_m_per_s=0.0,
        )
    measured_ctrl = with_controller(ctrl, **changes)
    measured_stage = stage_params_from_values({**as_values(stage), **stage_changes})
    if not excitation_bins(measured_ctrl):
        raise ConfigError("the excitation has no line left")
    travel = (min(start, start + velocity * duration_s), max(start, start + velocity * duration_s))
    return Plan(measured_stage, measured_ctrl, velocity, travel, n, features, warnings)


def _ramp(
    stage: StageParams, ctrl: ControllerParams, how: Measurement, grid_hz: float, duration_s: float
) -> tuple[float, float]:
    """The ramp's velocity (the ripple's v/p a whole number of grid steps) and start."""
    wanted = how.ramp_velocity_m_per_s
    if not (math.isfinite(wanted) and wanted > 0.0):
        raise ConfigError(f"--ramp-velocity-m-per-s: value {wanted!r} must be above 0")
    step = ctrl.ripple_pitch_m * grid_hz
    velocity = max(1, round(wanted / step)) * step
    length = velocity * duration_s
    if how.travel_m is not None:
        lo, hi = how.travel_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(f"--travel-m: {lo!r} {hi!r} is not a range (MIN < MAX)")
        if length > hi - lo:
            raise ConfigError(
                f"--travel-m: the ramp at {velocity * 1e3:.2f} mm/s over {duration_s:g} s needs "
                f"{length * 1e3:.1f} mm of travel, more than the {(hi - lo) * 1e3:.1f} mm of "
                f"{lo:g} to {hi:g} m: lower --ramp-velocity-m-per-s or --realizations"
            )
        start = 0.5 * (lo + hi) - 0.5 * length
    else:
        start = stage.initial_position_m - 0.5 * length
    # The worst force the run asks for: the spring at the ends, damping, friction,
    # ripple, the disturbance and the excitation's peak.
    spring = stage.stiffness_n_per_m * max(abs(start), abs(start + length))
    need = (
        spring
        + stage.damping_n_s_per_m * velocity
        + stage.coulomb_friction_n
        + sum(math.hypot(s, c) for s, c in zip(stage.ripple_sin_n, stage.ripple_cos_n))
        + abs(stage.disturbance_amplitude_n)
        + ctrl.excitation_amplitude_n
    )
    if need > FORCE_BUDGET_SHARE * ctrl.force_limit_n:
        raise ConfigError(
            f"--ramp-velocity-m-per-s: the ramp at {velocity * 1e3:.2f} mm/s over "
            f"{length * 1e3:.1f} mm needs up to {need:.1f} N (the spring alone {spring:.1f} N), "
            f"more than {FORCE_BUDGET_SHARE:.0%} of force_limit_n {ctrl.force_limit_n:g} N: "
            "lower the velocity or measure at --operating-point standstill"
        )
    return velocity, start
