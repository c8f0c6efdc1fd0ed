"""The margins read from a measured frequency response (``measured_margins``): each crossing
the trusted lines resolve, with its figure; what they do not resolve, named, with the
analytic loop's figure beside it where the model can say whether it decides the margin."""

from __future__ import annotations

import math

import numpy as np

from .margins import Crossing, LoopMargins, RationalLoop, phase_margin_of, summarise, wrap_deg

GAIN_TOLERANCE_DB = 0.5
PHASE_TOLERANCE_DEG = 2.0
# A crossing the lines' noise could put anywhere over several lines: its figure may
# vary over them by this much (the worst is given, so the error is one-sided).
REGION_TOLERANCE_DB = 1.0
REGION_TOLERANCE_DEG = 3.0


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
    margins = summarise(None, phase, gain, float(s[peak_i]), float(f[peak_i]))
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
