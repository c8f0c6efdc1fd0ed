"""A measured frequency response (``FrequencyResponse``: S, PS, P, C and L at the excited lines,
their uncertainty, coherence and distortion), the operating point it was measured at, and
the analytic loop beside it (``add_model``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..model.excitation import ramp_ripple_bins
from ..params.config import Scenario
from ..params.values import ControllerParams, StageParams
from .json_fields import own_fields
from .margins import LoopMargins, RationalLoop, exact_margins
from .measured_margins import measured_margins

RESPONSES = ("S", "PS", "P", "C", "L")
# A line whose neighbouring free bins carry more than 1 % of its power (−20 dB) is
# measured with an error of up to ±10 % in |·| from what lies there.
DISTORTION_LIMIT_DB = -20.0
# The uncertainty of L a trusted line may have: 3.5 % is 0.3 dB and 2°, so that
# margins read between two such lines are within the 1 dB and 3° a sign-off needs.
MAX_RELATIVE_UNCERTAINTY = 0.035
MIN_COHERENCE = 0.95
# Friction is a constant force where |v| stays above this many velocity scales:
# tanh(20) is 1 − 8e-18, 1.0 in a double.
FRICTION_CONSTANT_SCALES = 20.0


def finite(x: float) -> float | None:
    """A figure for JSON and CSV: None where it was not measured (nan) or is unbounded."""
    return float(x) if math.isfinite(x) else None


@dataclass
class OperatingPoint:
    """Where the loop was measured: at rest, at constant velocity or while tracking."""

    kind: str
    """``standstill``, ``constant velocity`` or ``tracking reference``."""
    velocity_min_m_per_s: float
    velocity_max_m_per_s: float
    """The stage's velocity over the steady periods (from y, over 1 ms)."""
    friction_constant: bool
    """|v| stayed above 20 velocity scales: friction was a constant force."""

    def describe(self) -> str:
        text = (
            f"{self.kind}; velocity {self.velocity_min_m_per_s * 1e3:.2f} to "
            f"{self.velocity_max_m_per_s * 1e3:.2f} mm/s"
        )
        if self.friction_constant:
            return text + ", friction a constant force"
        return text + (
            ", friction not constant (the velocity comes near zero): the lines are a "
            "best linear approximation of a loop with a relay in it"
        )


@dataclass
class FrequencyResponse:
    path: Path
    frequencies_hz: np.ndarray
    responses: dict[str, np.ndarray]
    """S, PS, P, C and L (complex, the BLA) at each line."""
    spread: dict[str, np.ndarray]
    """The uncertainty (standard deviation) of each, absolute, per line: noise and
    nonlinear distortion together."""
    noise_db: np.ndarray
    """Per line: the noise part of L's uncertainty (a standard deviation of the BLA),
    relative to |L|, in dB."""
    nonlinear_db: np.ndarray
    """Per line: the nonlinear distortion's part of it, relative to |L|, in dB; nan
    with one realization (-inf: none measurable)."""
    coherence: np.ndarray
    """Of y with d, per line."""
    distortion_db: np.ndarray
    """Per line: the power of y at the bins around it that are neither excited nor
    known (the reference's harmonics, the stage's disturbances), against the line's
    own, in dB; nan where no such bin is near."""
    trusted: np.ndarray
    """Per line: whether its L is trusted (module docstring)."""
    why_untrusted: list[str]
    """Per line: "" where trusted, else why not."""
    periods: int
    transient_periods: int
    realizations: int
    operating_point: OperatingPoint
    samples: int
    saturated_samples: int
    margins: LoopMargins
    """From the trusted lines, each figure only where they resolve it."""
    model: dict[str, np.ndarray] | None = None
    """The analytic model's P, C, L and S at the lines (analysis/linear_model.py: the
    linear part; the controller at the estimates of ``model_label``)."""
    model_margins: LoopMargins | None = None
    """The model's, exact (analysis/margins.py)."""
    model_label: str = ""
    model_dense: dict[str, np.ndarray] | None = None
    """The model on a dense grid (``f`` and P, C, L, S there): the curve the lines
    are drawn against, resolved around every lightly damped pole and zero."""
    estimates: dict[str, float] = field(default_factory=dict)
    """The estimates the model's controller holds."""

    @property
    def instability(self) -> str | None:
        """Why the run has no margins at all: an unstable model or a saturated force."""
        reasons = []
        if self.model_margins is not None and self.model_margins.instability:
            reasons.append(f"{self.model_margins.instability} (the model, {self.model_label})")
        if self.saturated_samples:
            reasons.append(
                f"the force saturated in {self.saturated_samples:,} of {self.samples:,} samples"
            )
        return "; ".join(reasons) or None

    def as_dict(self) -> dict[str, Any]:
        return {
            "log": str(self.path),
            **own_fields(self, "periods", "transient_periods", "realizations"),
            "operating_point": {
                **vars(self.operating_point),
                "description": self.operating_point.describe(),
            },
            **own_fields(self, "samples", "saturated_samples", "instability"),
            "margins": self.margins.as_dict(),
            "model": self.model_label or None,
            "model_estimates": self.estimates,
            "model_margins": None if self.model_margins is None else self.model_margins.as_dict(),
            "lines": [
                {
                    "frequency_hz": float(f),
                    "trusted": bool(self.trusted[i]),
                    "why_untrusted": self.why_untrusted[i],
                    "coherence": float(self.coherence[i]),
                    "distortion_db": finite(float(self.distortion_db[i])),
                    "noise_db": finite(float(self.noise_db[i])),
                    "nonlinear_db": finite(float(self.nonlinear_db[i])),
                    **{
                        f"{name}_{part}": value
                        for name in RESPONSES
                        for part, value in (
                            ("db", float(20 * np.log10(abs(self.responses[name][i])))),
                            ("deg", float(np.degrees(np.angle(self.responses[name][i])))),
                            ("spread", float(self.spread[name][i])),
                        )
                    },
                    **(
                        {
                            f"model_{name}_{part}": value
                            for name in ("L", "S")
                            for part, value in (
                                ("db", float(20 * np.log10(abs(self.model[name][i])))),
                                ("deg", float(np.degrees(np.angle(self.model[name][i])))),
                            )
                        }
                        if self.model is not None
                        else {}
                    ),
                }
                for i, f in enumerate(self.frequencies_hz)
            ],
        }


def add_model(
    result: FrequencyResponse, scenario: Scenario, estimates: tuple[float, ...], label: str
) -> None:
    """The analytic model at the measured lines, its exact margins, and the measured
    margins judged against it."""
    from . import linear_model

    dt = scenario.stage.dt_s
    f = result.frequencies_hz
    loop_tf = linear_model.loop(scenario, estimates)
    p = linear_model.frequency_response(linear_model.plant(scenario.stage), f, dt)
    c = linear_model.frequency_response(
        linear_model.controller(scenario.controller, estimates), f, dt
    )
    loop = c * p
    result.model = {"P": p, "C": c, "L": loop, "S": 1.0 / (1.0 + loop)}
    rational = RationalLoop.of(loop_tf)
    result.model_margins = exact_margins(rational, f_min_hz=max(float(f[0]) / 10.0, 1e-3))
    dense = rational.grid(max(float(f[0]) / 2.0, 1e-3), min(float(f[-1]) * 2.0, 0.499 / dt))
    dense_p = RationalLoop.of(linear_model.plant(scenario.stage))(dense)
    dense_c = RationalLoop.of(linear_model.controller(scenario.controller, estimates))(dense)
    dense_l = rational(dense)
    result.model_dense = {
        "f": dense,
        "P": dense_p,
        "C": dense_c,
        "L": dense_l,
        "S": 1 / (1 + dense_l),
    }
    result.model_label = label
    result.estimates = dict(zip(scenario.controller.estimate_names, estimates))
    result.margins = measured_margins(
        f,
        result.responses["L"],
        result.trusted,
        model=rational,
        model_margins=result.model_margins,
        relative_uncertainty=result.spread["L"] / np.abs(result.responses["L"]),
    )


def known_disturbance_bins(ctrl: ControllerParams, stage: StageParams | None) -> set[int]:
    """Bins where the stage puts a deterministic signal of its own: its disturbance's
    sine, its sensor's sines, and the ripple at the ramp's velocity."""
    grid = ctrl.excitation_grid_hz
    bins = set(ramp_ripple_bins(ctrl))
    if stage is not None:
        sines = [(stage.disturbance_amplitude_n, stage.disturbance_frequency_hz)]
        sines += list(zip(stage.noise_sin_amplitudes_m, stage.noise_sin_frequencies_hz))
        sines += list(zip(stage.noise_cos_amplitudes_m, stage.noise_cos_frequencies_hz))
        for amplitude, f in sines:
            if amplitude != 0.0 and 0.0 < f < ctrl.sample_rate_hz / 2.0:
                # Where it is not on the grid it leaks to the bins either side.
                bins |= {math.floor(f / grid), math.ceil(f / grid)}
    return bins
