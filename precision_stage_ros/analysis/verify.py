"""Does adaptation erode the margins? The frequency response of one scenario with
adaptation frozen and live (offline, from the ROS-free core), each figure beside
the exact model's, and a verdict only from figures that are trusted.

Four runs of the scenario, each with its excitation: the law frozen at θ₀, frozen
at the θ̂ an adaptive run of the scenario ends with (or the one a log ends with),
and adapting at the configured gain and at a reduced one (``adaptation_gain_scale``,
the commissioning sequence's "enable adaptation at low gain").

How it is measured (:func:`plan`):

- **The operating point.** By default at constant velocity, as motion engineers
  measure a stage: a ramp centred on the start position (or on the travel range
  given), so friction is a constant force and the loop is linear but for the
  ripple's small position-dependent term. The velocity is rounded so that the
  ripple's frequency v/p is on the excitation's grid (its lines are then left
  out). Standstill and the scenario's own tracking reference are options, reported
  as such: there friction reverses, and the lines are a best linear approximation.
- **The lines.** The scenario's log-spaced lines, plus every bin within ±4
  half-power widths of each lightly damped pole or zero of the model's loops (θ₀
  and θ̂), and within ±3 % of every crossover and |S| peak they have; the period is
  long enough for 5 lines inside every such mode's f_r(1 ± ζ).
- **Realizations.** M random-phase realizations of P steady periods each (and one
  transient): the BLA with its noise and nonlinear distortion per line
  (:mod:`.frf`).

For each frozen case the model's margins are exact (:mod:`.margins`), and each
measured figure is given where the trusted lines resolve it. For the live cases,
the model is the loop frozen at each θ̂(t) the run passes through (decimated): the
minimum of those margins and when it occurs. A figure that is not known is
"unknown" with its reason, never a pass and never a fail.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..evaluate.simulation import simulate
from ..model.excitation import excitation_bins, reference_fundamental_bin
from ..model.metrics import DEFAULT_SETTLING_TIME_S
from ..params.config import Scenario
from ..params.modes import ControlMode
from ..params.values import (
    ControllerParams,
    StageParams,
    as_values,
    controller_params_from_values,
    stage_params_from_values,
)
from .frf import FrequencyResponse, estimate_frf, figure_text, finite
from .margins import LoopMargins, RationalLoop, exact_margins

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
TRAJECTORY_POINTS = 40


@dataclass(frozen=True)
class Limits:
    min_gain_margin_db: float = 6.0
    min_phase_margin_deg: float = 30.0
    max_sensitivity_peak_db: float = 6.0

    def checks(self) -> tuple[tuple[str, str, float, str, str, str], ...]:
        """(title, figure, limit, the failing comparison, unit, the figure's frequency)."""
        return (
            (
                "gain margin",
                "gain_margin_db",
                self.min_gain_margin_db,
                "<",
                "dB",
                "phase_crossover_hz",
            ),
            (
                "phase margin",
                "phase_margin_deg",
                self.min_phase_margin_deg,
                "<",
                "deg",
                "gain_crossover_hz",
            ),
            (
                "|S|max",
                "sensitivity_peak_db",
                self.max_sensitivity_peak_db,
                ">",
                "dB",
                "sensitivity_peak_hz",
            ),
        )

    def failures(self, m: LoopMargins, where: str) -> list[str]:
        """Each figure of ``m`` beyond its limit, with its value and frequency (an
        unstable loop: its instability)."""
        if m.instability:
            return [f"{where}: {m.instability}"]
        out = []
        for title, name, limit, bad, unit, at in self.checks():
            value = getattr(m, name)
            if (value < limit) if bad == "<" else (value > limit):
                out.append(
                    f"{where}: {title} {value:.2f} {unit} {bad} {limit:g} {unit} at "
                    f"{getattr(m, at):.1f} Hz"
                )
        return out


def read_limits(path: Path, given: Limits) -> Limits:
    """An acceptance file (YAML: any of Limits' fields) over ``given``; a name it does
    not know, or a value that is not a finite number, is a ConfigError naming it."""
    import yaml

    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"acceptance file {str(path)!r}: {exc}") from None
    if not isinstance(document, dict):
        raise ConfigError(f"acceptance file {str(path)!r} is not a mapping of limits")
    known = {f.name for f in fields(Limits)}
    values: dict[str, float] = {}
    for name, value in document.items():
        if name not in known:
            raise ConfigError(
                f"acceptance file {str(path)!r}: unknown limit {name!r} (one of "
                f"{', '.join(sorted(known))})"
            )
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ConfigError(f"acceptance file {str(path)!r}: {name}: {value!r} is not a number")
        values[name] = float(value)
    return replace(given, **values)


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


@dataclass
class Trajectory:
    """The frozen-time margins of the linear part at θ̂(t) along a live run."""

    times_s: list[float]
    margins: list[LoopMargins]

    def worst(self, name: str) -> tuple[float, float]:
        """(value, time) of the worst of a figure: the least margin, the largest |S|."""
        values = [
            (getattr(m, name) if m.instability is None else -math.inf, t)
            for m, t in zip(self.margins, self.times_s)
        ]
        if name == "sensitivity_peak_db":
            values = [(math.inf if v == -math.inf else v, t) for v, t in values]
            return max(values)
        return min(values)


@dataclass
class Case:
    name: str
    response: FrequencyResponse
    rms_error_um: float
    peak_error_um: float
    max_force_n: float
    trajectory: Trajectory | None = None
    failures: list[str] = field(default_factory=list)
    unknowns: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        if self.failures:
            return "FAIL"
        return "unknown" if self.unknowns else "ok"

    def as_dict(self) -> dict[str, Any]:
        r = self.response
        out: dict[str, Any] = {
            "case": self.name,
            "verdict": self.verdict,
            "failures": self.failures,
            "unknowns": self.unknowns,
            "instability": r.instability,
            "operating_point": r.operating_point.describe(),
            "margins": r.margins.as_dict(),
            "model": r.model_label,
            "model_margins": None if r.model_margins is None else r.model_margins.as_dict(),
            "lines": len(r.frequencies_hz),
            "trusted_lines": int(r.trusted.sum()),
            "rms_error_um": finite(self.rms_error_um),
            "peak_error_um": finite(self.peak_error_um),
            "max_force_n": finite(self.max_force_n),
        }
        if self.trajectory is not None:
            out["frozen_time"] = {
                name: {"worst": finite(v), "at_s": t}
                for name in ("gain_margin_db", "phase_margin_deg", "sensitivity_peak_db")
                for v, t in [self.trajectory.worst(name)]
            }
        return out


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


def verify(
    scenario: Scenario,
    *,
    estimates: Sequence[float] | None = None,
    reduced_gain_scale: float = 0.1,
    limits: Limits = Limits(),
    how: Measurement = Measurement(),
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
    logs_dir: Path | None = None,
) -> tuple[list[Case], Plan]:
    """The four cases (module docstring), each measured as :func:`plan` says; with
    ``logs_dir``, each case's run is written there as an MCAP log (``frf`` reads it)."""
    ctrl = scenario.controller
    if ctrl.excitation == "none":
        raise ConfigError(
            "verify measures the loop with an excitation, and the scenario has none: set the "
            "controller's excitation: multisine (and its band, period and amplitude)"
        )
    if not 0.0 < reduced_gain_scale < 1.0:
        raise ConfigError(f"--reduced-gain-scale: value {reduced_gain_scale!r} is not in (0, 1)")
    if estimates is None:
        # The θ̂ an adaptive run of the scenario ends with, without the excitation.
        plain = with_controller(ctrl, mode=ControlMode.ADAPTIVE.value, excitation="none")
        estimates = simulate(scenario.stage, plain).final_estimates
    if len(estimates) != ctrl.estimate_count:
        raise ConfigError(
            f"--estimates-from: the log has {len(estimates)} estimates, the scenario "
            f"{ctrl.estimate_count}"
        )
    clipped = tuple(
        min(max(th, lo), hi) for th, lo, hi in zip(estimates, ctrl.lower_bounds, ctrl.upper_bounds)
    )
    the_plan = plan(scenario, [ctrl.initial_estimates, clipped], how)
    measured = Scenario(
        stage=the_plan.stage, controller=the_plan.controller, source=scenario.source
    )
    m_ctrl = the_plan.controller
    runs = [
        ("frozen at θ₀", with_controller(m_ctrl, mode=ControlMode.FIXED.value)),
        (
            "frozen at θ̂",
            with_controller(m_ctrl, mode=ControlMode.FIXED.value, initial_estimates=list(clipped)),
        ),
        (
            f"adapting, Γ × {ctrl.adaptation_gain_scale:g}",
            with_controller(m_ctrl, mode=ControlMode.ADAPTIVE.value),
        ),
        (
            f"adapting, Γ × {ctrl.adaptation_gain_scale * reduced_gain_scale:g}",
            with_controller(
                m_ctrl,
                mode=ControlMode.ADAPTIVE.value,
                adaptation_gain_scale=ctrl.adaptation_gain_scale * reduced_gain_scale,
            ),
        ),
    ]
    cases = [
        _case(
            name,
            replace(measured, controller=params),
            limits,
            how,
            settling_time_s,
            None if logs_dir is None else logs_dir / f"{LOG_NAMES[i]}.mcap",
        )
        for i, (name, params) in enumerate(runs)
    ]
    return cases, the_plan


LOG_NAMES = ("frozen-theta0", "frozen-theta-hat", "adapting", "adapting-reduced")


def _case(
    name: str,
    scenario: Scenario,
    limits: Limits,
    how: Measurement,
    settling_time_s: float,
    log: Path | None = None,
) -> Case:
    from ..errors import DivergedError

    params = scenario.controller
    live = params.mode is ControlMode.ADAPTIVE
    try:
        trace = simulate(scenario.stage, params, record_estimates=live or log is not None)
    except DivergedError as exc:
        raise ConfigError(f"verify: the case {name!r} diverged: {exc}") from None
    if log is not None:
        from ..io.offline_log import write_simulation_log

        write_simulation_log(log, scenario, trace, overwrite=True)
    theta = trace.estimates if live else None
    response = estimate_frf(
        trace.excitation_n,
        trace.force_n,
        trace.measured_position_m,
        params,
        transient_periods=how.transient_periods,
        scenario=scenario,
        estimates=theta,
    )
    metrics = trace.metrics(settling_time_s)
    case = Case(
        name=name,
        response=response,
        rms_error_um=metrics.rms_error_um,
        peak_error_um=metrics.peak_error_um,
        max_force_n=metrics.max_force_n,
    )
    if theta is not None:
        case.trajectory = _trajectory(scenario, theta)
    _judge(case, limits)
    return case


def _trajectory(scenario: Scenario, theta: np.ndarray) -> Trajectory:
    from . import linear_model

    dt = scenario.stage.dt_s
    picks = np.unique(np.linspace(0, len(theta) - 1, TRAJECTORY_POINTS).round().astype(int))
    lowest = max(scenario.controller.excitation_min_hz / 10.0, 1e-3)
    margins = [
        exact_margins(
            RationalLoop.of(linear_model.loop(scenario, tuple(float(x) for x in theta[k]))),
            f_min_hz=lowest,
        )
        for k in picks
    ]
    return Trajectory([float(k) * dt for k in picks], margins)


def _judge(case: Case, limits: Limits) -> None:
    r = case.response
    if r.instability:
        case.failures.append(r.instability)
        return
    m = r.margins
    for title, name, limit, bad, unit, _at in limits.checks():
        value = getattr(m, name)
        known = m.known(name) and not math.isnan(value)
        if known and ((value < limit) if bad == "<" else (value > limit)):
            case.failures.append(f"{title} {value:.2f} {unit} {bad} {limit:g} {unit} (measured)")
        if case.trajectory is not None:
            # An adapting loop changes within the run: its lines vary between the
            # realizations, and the exact frozen-time model at every θ̂ it passes
            # through is what is judged (the measured figure too, where known).
            worst, at_s = case.trajectory.worst(name)
            if (worst < limit) if bad == "<" else (worst > limit):
                case.failures.append(
                    f"{title} {worst:.2f} {unit} {bad} {limit:g} {unit} (frozen-time model at "
                    f"t = {at_s:.2f} s)"
                )
        elif not known:
            case.unknowns.append(f"{title} {m.unknown.get(name, 'not measured')}")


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
            from .frf import format_margins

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


__all__ = [
    "Case",
    "Limits",
    "Measurement",
    "Plan",
    "figure_text",
    "format_verify",
    "plan",
    "read_limits",
    "verify",
]
