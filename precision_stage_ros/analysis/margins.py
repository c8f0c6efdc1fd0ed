"""Stability margins, exactly from a loop's transfer function and honestly from
measured lines.

**Exact** (:func:`exact_margins`): L(z) = N(z)/D(z) is a rational function, so it can
be evaluated at any frequency. The closed loop's poles are the roots of D + N; when
one lies on or outside the unit circle the loop is unstable and it has no margins.
Otherwise every crossing is found on a grid that is log-spaced over the band and
dense around every pole and zero near the unit circle (within ±12 half-power widths
of each, where a lightly damped mode turns), then solved to 1e-9 relative with
Brent's method on the rational function itself:

- a phase crossover is where Im L = 0 with Re L < 0 (the gain margin there is
  −20 log₁₀|L|);
- a gain crossover is where |L| = 1 (the phase margin there is 180° − |∠L|, and
  the delay margin at most PM/ω);
- |S| = 1/|1 + L| is maximised around the grid's largest value (the modulus margin
  is its inverse).

**Measured** (:func:`.measured_margins.measured_margins`): lines are samples, and a
margin between two lines is an interpolation. A crossing is given a number only where the lines
resolve it: both neighbours trusted, and, where a model is known, the model
interpolated between the same two lines gives its own exact figure to within the
tolerance (0.5 dB, 2°) and has the same crossings between them as the measurement.
Anything else is "not resolved", with the lines it fell between: a figure the
lines cannot support is not given.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# The grid: this many log-spaced points over the band, and around each pole and zero
# within 0.5 of the unit circle (|p| > 0.5), points over ±12 of its half-power widths.
BASE_POINTS = 4000
NEAR_POINTS = 241
NEAR_WIDTHS = 12.0
STABLE_MODULUS = 1.0 - 1e-9


@dataclass(frozen=True)
class Crossing:
    frequency_hz: float
    margin: float
    """The gain margin (dB) at a phase crossover, the phase margin (deg) at a gain one."""


@dataclass
class LoopMargins:
    """Margins of one loop, each a number or NaN with the reason in ``unknown``."""

    stable: bool | None
    """The closed loop's stability (None: not known, e.g. measured lines only)."""
    gain_margin_db: float = math.nan
    """The smallest −20 log|L| over the phase crossovers with |L| < 1 (inf: none)."""
    phase_crossover_hz: float = math.nan
    phase_margin_deg: float = math.nan
    """The smallest 180° − |∠L| over the gain crossovers (inf: |L| never crosses 1)."""
    gain_crossover_hz: float = math.nan
    sensitivity_peak_db: float = math.nan
    sensitivity_peak_hz: float = math.nan
    modulus_margin: float = math.nan
    delay_margin_s: float = math.nan
    """The smallest PM/ω over the gain crossovers: the extra loop delay that destabilises."""
    phase_crossovers: list[Crossing] = field(default_factory=list)
    gain_crossovers: list[Crossing] = field(default_factory=list)
    unknown: dict[str, str] = field(default_factory=dict)
    """Figure name → why it is not given (not resolved, unstable, ...)."""
    notes: list[str] = field(default_factory=list)
    """Crossings the lines do not resolve that do not decide a figure (why not)."""
    instability: str | None = None
    """Why there are no margins at all (an unstable or saturating loop), else None."""

    FIGURES = (
        "gain_margin_db",
        "phase_margin_deg",
        "sensitivity_peak_db",
        "modulus_margin",
        "delay_margin_s",
    )

    def known(self, name: str) -> bool:
        return self.instability is None and name not in self.unknown

    def as_dict(self) -> dict[str, Any]:
        def number(x: float) -> float | str | None:
            if math.isnan(x):
                return None
            return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")

        return {
            "stable": self.stable,
            "instability": self.instability,
            **{
                name: number(getattr(self, name))
                for name in (
                    "gain_margin_db",
                    "phase_crossover_hz",
                    "phase_margin_deg",
                    "gain_crossover_hz",
                    "sensitivity_peak_db",
                    "sensitivity_peak_hz",
                    "modulus_margin",
                    "delay_margin_s",
                )
            },
            "phase_crossovers": [
                {"frequency_hz": c.frequency_hz, "gain_margin_db": number(c.margin)}
                for c in self.phase_crossovers
            ],
            "gain_crossovers": [
                {"frequency_hz": c.frequency_hz, "phase_margin_deg": c.margin}
                for c in self.gain_crossovers
            ],
            "unknown": dict(self.unknown),
            "notes": list(self.notes),
        }


def wrap_deg(angle_deg: float) -> float:
    """The angle in (−180°, 180°]."""
    wrapped = math.fmod(angle_deg + 180.0, 360.0)
    if wrapped <= 0.0:
        wrapped += 360.0
    return wrapped - 180.0


def phase_margin_of(angle_deg: float) -> float:
    """The phase margin at a gain crossover where ∠L = angle: the least rotation of L
    that puts it on −1, 180° − |∠L| with ∠L in (−180°, 180°] (a crossover whose phase
    has wrapped past 0°, as a non-collocated mode's can, is 180° − ∠L away, not
    −(180° + ∠L))."""
    return 180.0 - abs(wrap_deg(angle_deg))


class RationalLoop:
    """L(z) = N(z)/D(z) of a SISO discrete transfer function, evaluated at any f."""

    def __init__(self, num: Any, den: Any, dt_s: float):
        self.num = np.atleast_1d(np.asarray(num, dtype=float))
        self.den = np.atleast_1d(np.asarray(den, dtype=float))
        self.dt_s = dt_s
        self.nyquist_hz = 0.5 / dt_s

    @classmethod
    def of(cls, system: Any) -> RationalLoop:
        """From a python-control discrete transfer function (its dt)."""
        return cls(system.num[0][0], system.den[0][0], float(system.dt))

    def __call__(self, frequencies_hz: Any) -> Any:
        z = np.exp(2j * np.pi * np.asarray(frequencies_hz, dtype=float) * self.dt_s)
        return np.polyval(self.num, z) / np.polyval(self.den, z)

    def closed_loop_poles(self) -> np.ndarray:
        return np.roots(np.polyadd(self.den, self.num))

    def resonances_hz(self) -> list[tuple[float, float]]:
        """(frequency, half-power half-width) of each pole and zero of L and of the
        closed loop near the unit circle, in the band (0, Nyquist)."""
        out = []
        for roots in (np.roots(self.den), np.roots(self.num), self.closed_loop_poles()):
            for r in roots:
                modulus = abs(r)
                if not modulus > 0.5:
                    continue
                f = abs(float(np.angle(r))) / (2.0 * math.pi * self.dt_s)
                width = max(abs(math.log(modulus)) / (2.0 * math.pi * self.dt_s), 1e-6 * f)
                if 0.0 < f < self.nyquist_hz:
                    out.append((f, width))
        return out

    def grid(self, f_min_hz: float, f_max_hz: float) -> np.ndarray:
        parts = [np.geomspace(f_min_hz, f_max_hz, BASE_POINTS)]
        for f, width in self.resonances_hz():
            near = f + np.linspace(-NEAR_WIDTHS, NEAR_WIDTHS, NEAR_POINTS) * width
            parts.append(near[(near > f_min_hz) & (near < f_max_hz)])
        return np.unique(np.concatenate(parts))


def exact_margins(
    loop: RationalLoop, *, f_min_hz: float = 0.1, f_max_hz: float | None = None
) -> LoopMargins:
    """Every margin of L(z) over [f_min, f_max] (default: to just below Nyquist)."""
    from scipy.optimize import brentq, minimize_scalar

    dt_s = loop.dt_s
    top = f_max_hz if f_max_hz is not None else loop.nyquist_hz * (1.0 - 1e-9)
    poles = loop.closed_loop_poles()
    worst = int(np.argmax(np.abs(poles))) if poles.size else -1
    if poles.size and abs(poles[worst]) >= STABLE_MODULUS:
        p = poles[worst]
        pole_hz = abs(float(np.angle(p))) / (2.0 * math.pi * dt_s)
        return LoopMargins(
            stable=False,
            instability=f"unstable: a closed-loop pole at |z| = {abs(p):.4f} ({pole_hz:.1f} Hz)",
        )
    f = loop.grid(f_min_hz, top)
    values = loop(f)

    def solve(g: Callable[[float], float], i: int) -> float:
        return float(brentq(g, f[i], f[i + 1], xtol=1e-12, rtol=1e-9))

    def magnitude_minus_one(x: float) -> float:
        return float(abs(loop(x)) - 1.0)

    def imaginary(x: float) -> float:
        return float(loop(x).imag)

    phase: list[Crossing] = []
    imag = values.imag
    for j in np.nonzero(np.signbit(imag[:-1]) != np.signbit(imag[1:]))[0]:
        x = solve(imaginary, int(j))
        value = complex(loop(x))
        if value.real < 0.0 and math.isfinite(abs(value)):
            phase.append(Crossing(x, -20.0 * math.log10(abs(value))))
    gain: list[Crossing] = []
    excess = np.abs(values) - 1.0
    for j in np.nonzero(np.signbit(excess[:-1]) != np.signbit(excess[1:]))[0]:
        x = solve(magnitude_minus_one, int(j))
        value = complex(loop(x))
        gain.append(Crossing(x, phase_margin_of(math.degrees(math.atan2(value.imag, value.real)))))
    sensitivity = np.abs(1.0 / (1.0 + values))
    top_i = int(np.argmax(sensitivity))
    lo, hi = float(f[max(top_i - 1, 0)]), float(f[min(top_i + 1, len(f) - 1)])
    peak_hz, peak = float(f[top_i]), float(sensitivity[top_i])
    if hi > lo:
        best = minimize_scalar(
            lambda x: -abs(1.0 / (1.0 + loop(x))),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-9 * hi},
        )
        if -best.fun > peak:
            peak_hz, peak = float(best.x), float(-best.fun)
    return summarise(True, phase, gain, peak, peak_hz)


def summarise(
    stable: bool | None,
    phase: list[Crossing],
    gain: list[Crossing],
    sensitivity_peak: float,
    sensitivity_peak_hz: float,
) -> LoopMargins:
    margins = LoopMargins(stable=stable, phase_crossovers=phase, gain_crossovers=gain)
    below = [c for c in phase if c.margin > 0.0]
    if below:
        best = min(below, key=lambda c: c.margin)
        margins.gain_margin_db, margins.phase_crossover_hz = best.margin, best.frequency_hz
    else:
        margins.gain_margin_db = math.inf
    if gain:
        best = min(gain, key=lambda c: c.margin)
        margins.phase_margin_deg, margins.gain_crossover_hz = best.margin, best.frequency_hz
        margins.delay_margin_s = min(
            math.radians(c.margin) / (2.0 * math.pi * c.frequency_hz) for c in gain
        )
    else:
        margins.phase_margin_deg = margins.delay_margin_s = math.inf
    margins.sensitivity_peak_db = 20.0 * math.log10(sensitivity_peak)
    margins.sensitivity_peak_hz = sensitivity_peak_hz
    margins.modulus_margin = 1.0 / sensitivity_peak
    return margins
