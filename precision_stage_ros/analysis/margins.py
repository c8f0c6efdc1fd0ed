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

**Measured** (:func:`measured_margins`): lines are samples, and a margin between two
lines is an interpolation. A crossing is given a number only where the lines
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

GAIN_TOLERANCE_DB = 0.5
PHASE_TOLERANCE_DEG = 2.0
# A crossing the lines' noise could put anywhere over several lines: its figure may
# vary over them by this much (the worst is given, so the error is one-sided).
REGION_TOLERANCE_DB = 1.0
REGION_TOLERANCE_DEG = 3.0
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
    return _summarise(True, phase, gain, peak, peak_hz)


def _summarise(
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


FIGURE_FREQUENCY = {
    "gain_margin_db": "phase_crossover_hz",
    "phase_margin_deg": "gain_crossover_hz",
    "sensitivity_peak_db": "sensitivity_peak_hz",
}


def measured_margins(
    frequencies_hz: np.ndarray,
    loop: np.ndarray,
    trusted: np.ndarray,
    *,
    model: RationalLoop | None = None,
    model_margins: LoopMargins | None = None,
    relative_uncertainty: np.ndarray | None = None,
) -> LoopMargins:
    """The margins of measured lines (L at each; ``trusted`` per line; the standard
    deviation of each relative to |L|), each only where the lines resolve it (module
    docstring); with the model, judged against it."""
    # Only the trusted lines: an untrusted one says nothing, so a crossing is looked
    # for between trusted neighbours (and one the model has there must be resolved).
    keep = np.asarray(trusted, dtype=bool)
    f = np.asarray(frequencies_hz, dtype=float)[keep]
    values = np.asarray(loop, dtype=complex)[keep]
    spread = (
        np.zeros(len(f))
        if relative_uncertainty is None
        else np.nan_to_num(np.asarray(relative_uncertainty, dtype=float)[keep])
    )
    trusted = np.ones(len(f), dtype=bool)
    if len(f) < 2:
        return LoopMargins(
            stable=None, unknown={name: f"{len(f)} trusted line(s)" for name in LoopMargins.FIGURES}
        )
    if model is None or model_margins is None or model_margins.instability is not None:
        model, model_margins = None, None
    phase, phase_bad = _crossings(f, values, trusted, "phase", model, model_margins, spread)
    gain, gain_bad = _crossings(f, values, trusted, "gain", model, model_margins, spread)
    if model_margins is not None:
        phase_bad += _missed(f, "phase", model_margins.phase_crossovers, phase, phase_bad)
        gain_bad += _missed(f, "gain", model_margins.gain_crossovers, gain, gain_bad)
    s = np.abs(1.0 / (1.0 + values))
    peak_i = int(np.argmax(s))
    margins = _summarise(None, phase, gain, float(s[peak_i]), float(f[peak_i]))
    notes: list[str] = []
    if model_margins is not None:
        phase_bad = _deciding(
            phase_bad,
            model_margins.phase_crossovers,
            margins.gain_margin_db,
            DECIDES_DB,
            "dB",
            notes,
        )
        gain_bad = _deciding(
            gain_bad,
            model_margins.gain_crossovers,
            margins.phase_margin_deg,
            DECIDES_DEG,
            "deg",
            notes,
        )
    unknown: dict[str, str] = {}
    if phase_bad:
        unknown["gain_margin_db"] = "not resolved: " + "; ".join(r for _, r in phase_bad)
    if gain_bad:
        reason = "not resolved: " + "; ".join(r for _, r in gain_bad)
        unknown["phase_margin_deg"] = unknown["delay_margin_s"] = reason
    peak_reason = _peak_unresolved(f, s, trusted, peak_i, model, model_margins)
    if peak_reason:
        unknown["sensitivity_peak_db"] = unknown["modulus_margin"] = peak_reason
    for name in unknown:
        setattr(margins, name, math.nan)
        if name in FIGURE_FREQUENCY:
            setattr(margins, FIGURE_FREQUENCY[name], math.nan)
    margins.unknown = unknown
    margins.notes = notes
    return margins


# An unresolved crossing does not decide a margin (the least over the crossings)
# where the model puts its figure this far above the least one the lines resolve.
DECIDES_DB = 6.0
DECIDES_DEG = 20.0


def _deciding(
    unresolved: list[tuple[float, str]],
    model_crossings: list[Crossing],
    least: float,
    far: float,
    unit: str,
    notes: list[str],
) -> list[tuple[float, str]]:
    """The unresolved crossings that could decide the margin: those where the model
    has no crossing near (within 10 %), or has one whose figure is within ``far`` of
    the least resolved one. The others go to ``notes``."""
    out = []
    for x, reason in unresolved:
        near = [c for c in model_crossings if abs(c.frequency_hz - x) <= 0.1 * x]
        if math.isfinite(least) and near and all(c.margin > least + far for c in near):
            notes.append(
                f"{reason}; the model's figure there ({min(c.margin for c in near):.1f} {unit}) "
                f"is far above the least the lines resolve ({least:.1f} {unit}), so it does "
                "not decide the margin"
            )
            continue
        out.append((x, reason))
    return out


def _missed(
    f: np.ndarray,
    kind: str,
    model_crossings: list[Crossing],
    found: list[Crossing],
    unresolved: list[tuple[float, str]],
) -> list[tuple[float, str]]:
    """The model's crossings that the lines show nowhere near (within 10 %)."""
    near = [c.frequency_hz for c in found] + [x for x, _ in unresolved]
    out = []
    for c in model_crossings:
        if any(abs(x - c.frequency_hz) <= 0.1 * c.frequency_hz for x in near):
            continue
        i = int(np.searchsorted(f, c.frequency_hz))
        if i == 0:
            where = f"below the lowest trusted line ({f[0]:g} Hz)"
        elif i >= len(f):
            where = f"above the highest trusted line ({f[-1]:g} Hz)"
        else:
            where = f"between the trusted lines at {f[i - 1]:g} and {f[i]:g} Hz"
        out.append(
            (
                c.frequency_hz,
                f"the model's {kind} crossover at {c.frequency_hz:.1f} Hz is {where}, "
                "which do not show it",
            )
        )
    return out


# Crossings this many lines apart or closer are one crossing, jittered by the noise
# (the phase that hovers at −180° over a flat |L|, or |L| at 1 over a flat phase).
CLUSTER_LINES = 3


def _crossings(
    f: np.ndarray,
    values: np.ndarray,
    trusted: np.ndarray,
    kind: str,
    model: RationalLoop | None,
    model_margins: LoopMargins | None,
    uncertainty: np.ndarray,
) -> tuple[list[Crossing], list[tuple[float, str]]]:
    """Crossings between adjacent lines, interpolated (log f; dB and the phase along
    the shorter arc), and those that the lines do not resolve, each with its reason.

    Crossings within CLUSTER_LINES lines of each other are one, jittered by the
    noise: it is resolved where the figure it gives (|L| at a phase crossover, ∠L at
    a gain crossover) varies by less than the tolerance over its lines, and the
    model, where known, crosses there too; its margin is the worst of them."""
    magnitude_db = 20.0 * np.log10(np.abs(values))
    phase_deg = np.degrees(np.angle(values))
    model_values = model(f) if model is not None and model_margins is not None else None
    raw = []
    for i in range(len(f) - 1):
        t = _crossing_fraction(kind, magnitude_db, phase_deg, i)
        if t is not None:
            x = float(np.exp(np.log(f[i]) + t * (np.log(f[i + 1]) - np.log(f[i]))))
            raw.append((i, x, _interpolated_margin(kind, magnitude_db, phase_deg, i, t)))
    groups: list[list[tuple[int, float, float]]] = []
    for item in raw:
        if groups and item[0] - groups[-1][-1][0] <= CLUSTER_LINES:
            groups[-1].append(item)
        else:
            groups.append([item])
    good: list[Crossing] = []
    bad: list[tuple[float, str]] = []
    # How far each line is from the crossing's condition, and how far its noise could
    # move it: 3 standard deviations, at least 1° (0.1 dB).
    if kind == "phase":
        distance = np.abs(np.abs(phase_deg) - 180.0)
        slack = np.maximum(3.0 * np.degrees(uncertainty), 1.0)
        figure_all = -magnitude_db
    else:
        distance = np.abs(magnitude_db)
        slack = np.maximum(3.0 * 20.0 * np.log10(1.0 + uncertainty), 0.1)
        figure_all = np.array([phase_margin_of(float(a)) for a in phase_deg])
    for group in groups:
        first, last = group[0][0], group[-1][0] + 1
        x = float(np.mean([g[1] for g in group]))
        where = f"between the trusted lines at {f[first]:g} and {f[last]:g} Hz"
        lo, hi = _noise_region(first, last, distance, slack)
        reason = None
        if len(group) == 1:
            # One crossing: read between its two lines, where the model (if known)
            # agrees that they resolve it.
            if model_values is not None and model_margins is not None:
                reason = _unresolved_on_model(kind, f, model_values, model_margins, first, x, where)
            if not reason:
                good.append(Crossing(x, group[0][2]))
                continue
            if (lo, hi) == (first, last):
                bad.append((x, reason))
                continue
        # Several crossings close together, or one the noise could have moved from the
        # model's between-lines: the figure over the lines where it could lie.
        judged = _region(kind, f, figure_all, lo, hi, x, model_margins)
        if isinstance(judged, str):
            bad.append((x, judged))
        else:
            good.append(judged)
    return good, bad


def _noise_region(
    first: int, last: int, distance: np.ndarray, slack: np.ndarray
) -> tuple[int, int]:
    """The lines around [first, last] where the noise could put the crossing as well."""
    lo, hi = first, last
    while lo > 0 and distance[lo - 1] <= slack[lo - 1]:
        lo -= 1
    while hi < len(distance) - 1 and distance[hi + 1] <= slack[hi + 1]:
        hi += 1
    return lo, hi


def _region(
    kind: str,
    f: np.ndarray,
    figure_all: np.ndarray,
    lo: int,
    hi: int,
    x: float,
    model_margins: LoopMargins | None,
) -> Crossing | str:
    """A crossing the noise could move over lines lo … hi: the worst of its figure
    there, where that varies by less than the region's tolerance (and the model
    crosses there too); else why not."""
    unit = "dB" if kind == "phase" else "deg"
    figure = figure_all[lo : hi + 1]
    spread = float(np.max(figure) - np.min(figure))
    where = f"between the trusted lines at {f[lo]:g} and {f[hi]:g} Hz"
    if not spread <= (REGION_TOLERANCE_DB if kind == "phase" else REGION_TOLERANCE_DEG):
        return (
            f"the {kind} crossover near {x:.1f} Hz could lie anywhere {where} (the lines' "
            f"noise), over which its figure varies by {spread:.2f} {unit}"
        )
    if model_margins is not None:
        crossings = (
            model_margins.phase_crossovers if kind == "phase" else model_margins.gain_crossovers
        )
        span = (f[max(lo - 1, 0)], f[min(hi + 1, len(f) - 1)])
        if not any(span[0] <= c.frequency_hz <= span[1] for c in crossings):
            return f"the {kind} crossover near {x:.1f} Hz is {where}, where the model has none"
    return Crossing(x, float(np.min(figure)))


def _crossing_fraction(
    kind: str, magnitude_db: np.ndarray, phase_deg: np.ndarray, i: int
) -> float | None:
    """Where between lines i and i + 1 (0 … 1) the crossing lies, None: no crossing."""
    if kind == "gain":
        a, b = float(magnitude_db[i]), float(magnitude_db[i + 1])
        if (a >= 0.0) == (b >= 0.0):
            return None
        return a / (a - b)
    start = float(phase_deg[i])
    step = wrap_deg(float(phase_deg[i + 1]) - start)
    end = start + step
    if not (end > 180.0 or end <= -180.0):
        return None
    return ((180.0 if step > 0 else -180.0) - start) / step


def _unresolved_on_model(
    kind: str,
    f: np.ndarray,
    model_values: np.ndarray,
    model_margins: LoopMargins,
    i: int,
    x: float,
    where: str,
) -> str | None:
    """Why lines i and i + 1 do not resolve the crossing (None: they do): the model
    has not exactly one crossing between them, or the same interpolation on the
    model's values there misses its exact figure by more than the tolerance."""
    crossings = model_margins.phase_crossovers if kind == "phase" else model_margins.gain_crossovers
    # A hundredth of the spacing either side: a crossing on a line (to its rounding) is
    # between it and either neighbour.
    slack = 0.01 * (f[i + 1] - f[i])
    inside = [c for c in crossings if f[i] - slack <= c.frequency_hz <= f[i + 1] + slack]
    if len(inside) != 1:
        return f"the {kind} crossover near {x:.1f} Hz is {where}, where the model has {len(inside)}"
    # The model's own crossing between these lines, or (on a line) the next pair's.
    for j in (i, i - 1, i + 1):
        if not 0 <= j < len(f) - 1:
            continue
        m_db = 20.0 * np.log10(np.abs(model_values[j : j + 2]))
        m_deg = np.degrees(np.angle(model_values[j : j + 2]))
        t = _crossing_fraction(kind, m_db, m_deg, 0)
        if t is not None:
            break
    if t is None:
        return f"the {kind} crossover near {x:.1f} Hz is {where}, which on the model show none"
    interpolated = _interpolated_margin(kind, m_db, m_deg, 0, t)
    tolerance = GAIN_TOLERANCE_DB if kind == "phase" else PHASE_TOLERANCE_DEG
    if abs(interpolated - inside[0].margin) <= tolerance:
        return None
    unit = "dB" if kind == "phase" else "deg"
    return (
        f"the {kind} crossover near {x:.1f} Hz is {where}, too far apart: on the model "
        f"they give {interpolated:.1f} {unit} against its exact {inside[0].margin:.1f} {unit}"
    )


def _interpolated_margin(
    kind: str, magnitude_db: np.ndarray, phase_deg: np.ndarray, i: int, t: float
) -> float:
    if kind == "phase":
        return float(-(magnitude_db[i] + t * (magnitude_db[i + 1] - magnitude_db[i])))
    step = wrap_deg(float(phase_deg[i + 1] - phase_deg[i]))
    return phase_margin_of(float(phase_deg[i]) + t * step)


def _peak_unresolved(
    f: np.ndarray,
    s: np.ndarray,
    trusted: np.ndarray,
    peak_i: int,
    model: RationalLoop | None,
    model_margins: LoopMargins | None,
) -> str | None:
    if peak_i < 0:
        return "no trusted line"
    if model is not None and model_margins is not None and model_margins.instability is None:
        sampled = 20.0 * np.log10(np.abs(1.0 / (1.0 + model(f[trusted]))))
        if not model_margins.sensitivity_peak_db - float(np.max(sampled)) <= GAIN_TOLERANCE_DB:
            x = model_margins.sensitivity_peak_hz
            i = int(np.searchsorted(f, x))
            near = (
                f"between the trusted lines at {f[i - 1]:g} and {f[i]:g} Hz"
                if 0 < i < len(f)
                else "outside the trusted lines"
            )
            return (
                f"not resolved: the model's |S| peak of {model_margins.sensitivity_peak_db:.2f} "
                f"dB at {x:.1f} Hz is {near}; the trusted lines reach "
                f"{float(np.max(sampled)):.2f} dB of it"
            )
        return None
    # Without a model: the peak's neighbours must be lines, trusted, within 1 dB of it.
    if peak_i in (0, len(f) - 1):
        return f"not resolved: the largest |S| is at the edge of the lines ({f[peak_i]:g} Hz)"
    neighbours = (peak_i - 1, peak_i + 1)
    peak_db = 20.0 * math.log10(s[peak_i])
    if not all(trusted[j] and peak_db - 20.0 * math.log10(s[j]) <= 1.0 for j in neighbours):
        return (
            f"not resolved: the largest |S| ({peak_db:.2f} dB at {f[peak_i]:g} Hz) is more "
            "than 1 dB above a neighbouring line, or a neighbour is not trusted"
        )
    return None
