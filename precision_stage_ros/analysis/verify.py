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
from ..model.metrics import DEFAULT_SETTLING_TIME_S
from ..params.config import Scenario
from ..params.modes import ControlMode
from .frf import estimate_frf
from .frf_result import FrequencyResponse, finite
from .margins import LoopMargins, RationalLoop, exact_margins
from .verify_plan import Measurement, Plan, plan, with_controller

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


__all__ = [
    "Case",
    "Limits",
    "read_limits",
    "verify",
]
