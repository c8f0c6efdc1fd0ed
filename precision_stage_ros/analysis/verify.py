"""Does adaptation erode the margins? The frequency response of one scenario with
adaptation frozen and live (offline, from the ROS-free core).

Four runs of the scenario, each with its excitation: the law frozen at θ₀, frozen at
the θ̂ an adaptive run ends with (or the one a log ends with), and adapting at the
configured gain and at a reduced one (``adaptation_gain_scale``, the commissioning
sequence's "enable adaptation at low gain"). For each, :func:`.frf.estimate_frf`
gives the margins; the RMS error is the run's, excitation included. A live case whose
loop changes within the run is not a linear time-invariant system: its coherence and
its spread between periods say so, and the case says it.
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
from ..params.values import ControllerParams, as_values, controller_params_from_values
from .frf import DISTORTION_LIMIT_DB, FrequencyResponse, estimate_frf, finite

# A linear estimate is trusted where y is coherent with d and the periods agree.
MIN_COHERENCE = 0.95
MAX_RELATIVE_SPREAD = 0.1


@dataclass(frozen=True)
class Limits:
    min_gain_margin_db: float = 6.0
    min_phase_margin_deg: float = 30.0
    max_sensitivity_peak_db: float = 6.0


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
class Case:
    name: str
    response: FrequencyResponse
    rms_error_um: float
    peak_error_um: float
    max_force_n: float
    coherence_at_crossover: float
    spread_at_crossover: float
    """The spread of L over the periods at the line nearest the crossover, relative to |L|."""
    distortion_at_crossover_db: float
    """frf's distortion at the nearest line to the crossover that has free bins near it."""
    failures: list[str] = field(default_factory=list)

    @property
    def linear(self) -> bool:
        return (
            self.coherence_at_crossover >= MIN_COHERENCE
            and self.spread_at_crossover <= MAX_RELATIVE_SPREAD
            and not self.distortion_at_crossover_db > DISTORTION_LIMIT_DB
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "case": self.name,
            "margins": {k: finite(v) for k, v in vars(self.response.margins).items()},
            "rms_error_um": finite(self.rms_error_um),
            "peak_error_um": finite(self.peak_error_um),
            "max_force_n": finite(self.max_force_n),
            "coherence_at_crossover": finite(self.coherence_at_crossover),
            "relative_spread_at_crossover": finite(self.spread_at_crossover),
            "distortion_at_crossover_db": finite(self.distortion_at_crossover_db),
            "linear_estimate_trusted": self.linear,
            "failures": self.failures,
        }


def with_controller(ctrl: ControllerParams, **changes: object) -> ControllerParams:
    return controller_params_from_values({**as_values(ctrl), **changes})


def verify(
    scenario: Scenario,
    *,
    estimates: Sequence[float] | None = None,
    reduced_gain_scale: float = 0.1,
    limits: Limits = Limits(),
    transient_periods: int = 1,
    settling_time_s: float = DEFAULT_SETTLING_TIME_S,
) -> list[Case]:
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
    clipped = [
        min(max(th, lo), hi) for th, lo, hi in zip(estimates, ctrl.lower_bounds, ctrl.upper_bounds)
    ]
    if len(clipped) != ctrl.estimate_count:
        raise ConfigError(
            f"--estimates-from: the log has {len(estimates)} estimates, the scenario "
            f"{ctrl.estimate_count}"
        )
    runs = [
        ("frozen at θ₀", with_controller(ctrl, mode=ControlMode.FIXED.value)),
        (
            "frozen at θ̂",
            with_controller(ctrl, mode=ControlMode.FIXED.value, initial_estimates=clipped),
        ),
        (
            f"adapting, Γ × {ctrl.adaptation_gain_scale:g}",
            with_controller(ctrl, mode=ControlMode.ADAPTIVE.value),
        ),
        (
            f"adapting, Γ × {ctrl.adaptation_gain_scale * reduced_gain_scale:g}",
            with_controller(
                ctrl,
                mode=ControlMode.ADAPTIVE.value,
                adaptation_gain_scale=ctrl.adaptation_gain_scale * reduced_gain_scale,
            ),
        ),
    ]
    return [
        _case(name, scenario, params, limits, transient_periods, settling_time_s)
        for name, params in runs
    ]


def _case(
    name: str,
    scenario: Scenario,
    params: ControllerParams,
    limits: Limits,
    transient_periods: int,
    settling_time_s: float,
) -> Case:
    trace = simulate(scenario.stage, params)
    response = estimate_frf(
        trace.excitation_n,
        trace.force_n,
        trace.measured_position_m,
        params,
        transient_periods=transient_periods,
    )
    metrics = trace.metrics(settling_time_s)
    m = response.margins
    f = response.frequencies_hz
    at = int(np.argmin(np.abs(f - m.crossover_hz))) if math.isfinite(m.crossover_hz) else 0
    loop = response.responses["L"]
    measured = np.nonzero(np.isfinite(response.distortion_db))[0]
    near = measured[np.argmin(np.abs(measured - at))] if measured.size else None
    case = Case(
        name=name,
        response=response,
        rms_error_um=metrics.rms_error_um,
        peak_error_um=metrics.peak_error_um,
        max_force_n=metrics.max_force_n,
        coherence_at_crossover=float(response.coherence[at]),
        spread_at_crossover=float(response.spread["L"][at] / abs(loop[at])),
        distortion_at_crossover_db=math.nan
        if near is None
        else float(response.distortion_db[near]),
    )
    if m.gain_margin_db < limits.min_gain_margin_db:
        case.failures.append(
            f"gain margin {m.gain_margin_db:.1f} dB < {limits.min_gain_margin_db:g} dB"
        )
    if not m.phase_margin_deg >= limits.min_phase_margin_deg:
        case.failures.append(
            f"phase margin {m.phase_margin_deg:.1f} deg < {limits.min_phase_margin_deg:g} deg"
        )
    if m.sensitivity_peak_db > limits.max_sensitivity_peak_db:
        case.failures.append(
            f"|S|max {m.sensitivity_peak_db:.2f} dB > {limits.max_sensitivity_peak_db:g} dB"
        )
    return case


def format_verify(cases: Sequence[Case], limits: Limits) -> str:
    def num(value: float, fmt: str) -> str:
        return format(value, fmt) if math.isfinite(value) else "-"

    lines = [
        f"limits: gain margin >= {limits.min_gain_margin_db:g} dB, phase margin >= "
        f"{limits.min_phase_margin_deg:g} deg, |S|max <= {limits.max_sensitivity_peak_db:g} dB",
        f"{'case':24s} {'GM dB':>6s} {'at Hz':>7s} {'PM deg':>6s} {'at Hz':>6s} "
        f"{'|S|max dB':>9s} {'BW Hz':>6s} {'RMS um':>7s} {'coh':>6s}  verdict",
    ]
    for c in cases:
        m = c.response.margins
        verdict = "FAIL: " + "; ".join(c.failures) if c.failures else "ok"
        if not c.linear:
            verdict += (
                f" (not a linear estimate at the crossover: coherence "
                f"{c.coherence_at_crossover:.3f}, spread {100 * c.spread_at_crossover:.0f} % "
                f"between periods, distortion {c.distortion_at_crossover_db:.0f} dB: the loop "
                "changes within the run or is not linear there; read its margins with care)"
            )
        lines.append(
            f"{c.name:24s} {num(m.gain_margin_db, '6.1f')} {num(m.gain_crossover_hz, '7.1f')} "
            f"{num(m.phase_margin_deg, '6.1f')} {num(m.crossover_hz, '6.1f')} "
            f"{m.sensitivity_peak_db:9.2f} {num(m.bandwidth_hz, '6.1f')} "
            f"{c.rms_error_um:7.3f} {c.coherence_at_crossover:6.3f}  {verdict}"
        )
    return "\n".join(lines)
