"""Reference conditioning (the lesson's §15): is the reference one the stage can follow?

Before a run, the reference q_d(t) = q_0 + v t + Σ A_i sin(ω_i t) is evaluated at every
sample instant of the run (of its first and last common period, where the sines repeat
on the samples), from its closed-form derivatives (q̇_d = v + Σ A_i ω_i
cos, q̈_d = −Σ A_i ω_i² sin, q⃛_d = −Σ A_i ω_i³ cos): its peak velocity, acceleration
and jerk, and its travel, are then those the controller will be given, exactly. They
are checked against the controller's limits (``max_velocity_m_per_s``,
``max_acceleration_m_per_s2``, ``max_jerk_m_per_s3``, ``travel_min_m``/``travel_max_m``;
off, infinite, by default).

The force budget is the force the worst plant the projection bounds allow needs to
follow it: m_max |q̈_d| + b_max |q̇_d| + k_max |q_d| + f_c,max + Σ_j ripple_j,max, the
largest over the samples, against ``force_limit_n``. Plain Python: ``simulate`` runs
it before every run and needs no numpy.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass

from ..errors import ConfigError
from ..params.values import ControllerParams, StageParams

BUDGET_TERMS = ("mass", "damping", "stiffness", "friction", "ripple")


@dataclass(frozen=True)
class ReferenceFigures:
    peak_velocity_m_per_s: float
    peak_acceleration_m_per_s2: float
    peak_jerk_m_per_s3: float
    min_position_m: float
    max_position_m: float
    force_budget_n: float
    """The worst plant's force to follow the reference, at its peak over the run."""
    force_budget_at_s: float
    budget_terms_n: dict[str, float]
    """Each term of the budget at that instant."""
    force_limit_n: float

    @property
    def force_margin(self) -> float:
        """1 − budget/limit: the share of the force limit left (negative: over it)."""
        return 1.0 - self.force_budget_n / self.force_limit_n

    def as_dict(self) -> dict[str, object]:
        return {
            "peak_velocity_m_per_s": self.peak_velocity_m_per_s,
            "peak_acceleration_m_per_s2": self.peak_acceleration_m_per_s2,
            "peak_jerk_m_per_s3": self.peak_jerk_m_per_s3,
            "min_position_m": self.min_position_m,
            "max_position_m": self.max_position_m,
            "force_budget_n": self.force_budget_n,
            "force_budget_at_s": self.force_budget_at_s,
            "budget_terms_n": dict(self.budget_terms_n),
            "force_limit_n": self.force_limit_n,
            "force_margin": self.force_margin,
        }

    def describe(self) -> str:
        dominant = max(self.budget_terms_n, key=lambda k: self.budget_terms_n[k])
        return (
            f"reference: peak velocity {self.peak_velocity_m_per_s:.4g} m/s, acceleration "
            f"{self.peak_acceleration_m_per_s2:.4g} m/s², jerk {self.peak_jerk_m_per_s3:.4g} "
            f"m/s³, travel {self.min_position_m:.4g} to {self.max_position_m:.4g} m; force "
            f"budget {self.force_budget_n:.3f} N of {self.force_limit_n:g} N "
            f"({100 * self.force_margin:.0f} % left; {dominant} dominates)"
        )


def _abs_bound(ctrl: ControllerParams, i: int) -> float:
    return max(abs(ctrl.lower_bounds[i]), abs(ctrl.upper_bounds[i]))


def reference_figures(stage: StageParams, ctrl: ControllerParams) -> ReferenceFigures:
    """The reference's figures at every sample instant of the run (module docstring)."""
    components = [
        (a, 2.0 * math.pi * f)
        for a, f in zip(ctrl.reference_amplitudes_m, ctrl.reference_frequencies_hz)
        if a != 0.0
    ]
    ramp = ctrl.reference_velocity_m_per_s != 0.0
    q0 = ctrl.reference_ramp_start_m if ramp else 0.0
    v0 = ctrl.reference_velocity_m_per_s if ramp else 0.0
    m_max = max(ctrl.upper_bounds[0], 0.0)
    b_max, k_max, f_max = (_abs_bound(ctrl, i) for i in (1, 2, 3))
    ripple_max = sum(
        math.hypot(_abs_bound(ctrl, 4 + 2 * j), _abs_bound(ctrl, 5 + 2 * j))
        for j in range(ctrl.ripple_harmonics)
    )
    dt = stage.dt_s
    peak_v = peak_a = peak_j = 0.0
    lo = hi = None
    best, best_k, best_terms = -math.inf, 0, (0.0, 0.0, 0.0)
    for k in _instants(stage, components):
        t = k * dt
        q, v, a, j = q0 + v0 * t, v0, 0.0, 0.0
        for amplitude, w in components:
            sine, cosine = math.sin(w * t), math.cos(w * t)
            q += amplitude * sine
            v += amplitude * w * cosine
            a -= amplitude * w * w * sine
            j -= amplitude * w * w * w * cosine
        peak_v, peak_a, peak_j = max(peak_v, abs(v)), max(peak_a, abs(a)), max(peak_j, abs(j))
        lo = q if lo is None or q < lo else lo
        hi = q if hi is None or q > hi else hi
        terms = (m_max * abs(a), b_max * abs(v), k_max * abs(q))
        total = terms[0] + terms[1] + terms[2]
        if total > best:
            best, best_k, best_terms = total, k, terms
    budget = best + f_max + ripple_max
    return ReferenceFigures(
        peak_velocity_m_per_s=peak_v,
        peak_acceleration_m_per_s2=peak_a,
        peak_jerk_m_per_s3=peak_j,
        min_position_m=0.0 if lo is None else lo,
        max_position_m=0.0 if hi is None else hi,
        force_budget_n=budget,
        force_budget_at_s=best_k * dt,
        budget_terms_n=dict(zip(BUDGET_TERMS, (*best_terms, f_max, ripple_max))),
        force_limit_n=ctrl.force_limit_n,
    )


def _instants(stage: StageParams, components: list[tuple[float, float]]) -> Iterable[int]:
    """The sample instants to evaluate: every one, or, where the sines repeat every N₀
    samples (their common period a whole number of samples), the first and the last N₀.
    The sines' figures are the same in every period, and with a ramp the travel and the
    budget's spring term are largest at one end; a 2000 s run is then 2 s of samples,
    not 20 million."""
    from fractions import Fraction

    from .excitation import fraction_gcd

    samples = stage.samples
    if not components:
        return (0, samples - 1) if samples > 1 else (0,)
    frequencies = [Fraction(w / (2.0 * math.pi)).limit_denominator(1000) for _, w in components]
    fundamental = functools.reduce(fraction_gcd, frequencies)
    period = Fraction(stage.sample_rate_hz).limit_denominator(1000) / fundamental
    if fundamental == 0 or period.denominator != 1 or 2 * period.numerator >= samples:
        return range(samples)
    n0 = period.numerator
    return itertools.chain(range(n0), range(samples - n0, samples))


def violations(figures: ReferenceFigures, ctrl: ControllerParams) -> list[str]:
    """One text per limit the reference breaks, naming the limit and the value."""
    out = []
    for name, value, limit in (
        ("max_velocity_m_per_s", figures.peak_velocity_m_per_s, ctrl.max_velocity_m_per_s),
        (
            "max_acceleration_m_per_s2",
            figures.peak_acceleration_m_per_s2,
            ctrl.max_acceleration_m_per_s2,
        ),
        ("max_jerk_m_per_s3", figures.peak_jerk_m_per_s3, ctrl.max_jerk_m_per_s3),
    ):
        if value > limit:
            out.append(f"the reference's peak is {value:.6g}, above {name} {limit:g}")
    if figures.min_position_m < ctrl.travel_min_m:
        out.append(
            f"the reference goes down to {figures.min_position_m:.6g} m, below travel_min_m "
            f"{ctrl.travel_min_m:g}"
        )
    if figures.max_position_m > ctrl.travel_max_m:
        out.append(
            f"the reference goes up to {figures.max_position_m:.6g} m, above travel_max_m "
            f"{ctrl.travel_max_m:g}"
        )
    if figures.force_budget_n > figures.force_limit_n:
        terms = figures.budget_terms_n
        dominant = max(terms, key=lambda k: terms[k])
        out.append(
            f"the reference needs up to {figures.force_budget_n:.3f} N at t = "
            f"{figures.force_budget_at_s:.4f} s from the worst plant the bounds allow, above "
            f"force_limit_n {figures.force_limit_n:g} N; the {dominant} term dominates "
            f"({terms[dominant]:.3f} N)"
        )
    return out


def check_reference(
    stage: StageParams, ctrl: ControllerParams, *, allow: bool = False
) -> tuple[ReferenceFigures, list[str]]:
    """The figures, and the violations as warnings when ``allow``; else the first
    violation is a ConfigError (with the others after it)."""
    figures = reference_figures(stage, ctrl)
    found = violations(figures, ctrl)
    if found and not allow:
        raise ConfigError("; ".join(found) + " (--allow-infeasible-reference runs it all the same)")
    return figures, found
