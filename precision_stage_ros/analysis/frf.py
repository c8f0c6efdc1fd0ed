"""Closed-loop frequency response from a log with a multisine excitation.

With d added at the plant input (u = u_c + d, ``model/excitation.py``) and the loop
periodic in d's period N, each steady period p gives, at every excited line, the
DFTs D_p, U_p, U_c,p and Y_p (y: the measured position). From their means over the
periods:

    S = U / D          the input sensitivity 1/(1 + L)
    PS = Y / D         the plant times S
    P = Y / U          the plant (= PS / S)
    C = −U_c / Y       the controller, as the loop sees it (u_c = −C y)
    L = −U_c / U       the loop gain at the plant input (= C P)

The spread is the standard deviation of the per-period estimates over √periods
(the uncertainty of the mean); the coherence of y with d, |Σ Y_p D_p*|² /
(Σ |Y_p|² Σ |D_p|²), is 1 for a loop that is linear, time-invariant and quiet, and
falls with noise, nonlinearity and a time-varying (adapting) loop. The margins are
python-control's (``control.frd``, ``stability_margins``) on the measured L.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, LogError
from ..io.mcap_log import LoggedRun
from ..io.mcap_reader import McapReader
from ..io.topics import COMMAND, ENCODER, STATUS
from ..model.excitation import excitation_bins, reference_fundamental_bin
from ..params.config import Scenario
from ..params.values import ControllerParams
from .logs import WindowedLog, logged_scenario, open_run

RESPONSES = ("S", "PS", "P", "C", "L")
# A line whose neighbouring free bins carry more than 1 % of its power (−20 dB) is
# measured with an error of up to ±10 % in |·| from what lies there.
DISTORTION_LIMIT_DB = -20.0


def finite(x: float) -> float | None:
    """A figure for JSON and CSV: None where it was not measured (nan) or is unbounded."""
    return float(x) if math.isfinite(x) else None


@dataclass
class Margins:
    gain_margin_db: float
    """inf when the phase never crosses −180° over the lines."""
    gain_crossover_hz: float
    """Where the phase crosses −180° (the gain margin's frequency)."""
    phase_margin_deg: float
    crossover_hz: float
    """Where |L| = 1 (the phase margin's frequency)."""
    sensitivity_peak_db: float
    """max |S| over the lines (its inverse is the modulus margin)."""
    sensitivity_peak_hz: float
    modulus_margin: float
    bandwidth_hz: float
    """The first line above which |T| = |1 − S| stays below −3 dB (nan: never)."""


@dataclass
class FrequencyResponse:
    path: Path
    frequencies_hz: np.ndarray
    responses: dict[str, np.ndarray]
    """S, PS, P, C and L (complex) at each line."""
    spread: dict[str, np.ndarray]
    """The uncertainty of each, as an absolute value per line."""
    coherence: np.ndarray
    """Of y with d, per line."""
    distortion_db: np.ndarray
    """Per line: the power of y at the bins around it that are not excited (and not the
    reference's harmonics), against the line's own, in dB; nan where no such bin is
    near. Noise, and nonlinear distortion that repeats with the periods (which the
    coherence cannot show), both land there."""
    periods: int
    transient_periods: int
    margins: Margins
    model: dict[str, np.ndarray] | None = None
    """The analytic model's P, C, L and S at the lines (analysis/linear_model.py: the
    linear part, the controller at θ₀), where the log's scenario gives one."""
    model_margins: Margins | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "log": str(self.path),
            "periods": self.periods,
            "transient_periods": self.transient_periods,
            "margins": {k: finite(v) for k, v in vars(self.margins).items()},
            "model_margins": None
            if self.model_margins is None
            else {k: finite(v) for k, v in vars(self.model_margins).items()},
            "lines": [
                {
                    "frequency_hz": float(f),
                    "coherence": float(self.coherence[i]),
                    "distortion_db": finite(float(self.distortion_db[i])),
                    **{
                        f"{name}_{part}": value
                        for name in RESPONSES
                        for part, value in (
                            ("db", float(20 * np.log10(abs(self.responses[name][i])))),
                            ("deg", float(np.degrees(np.angle(self.responses[name][i])))),
                            ("spread", float(self.spread[name][i])),
                        )
                    },
                }
                for i, f in enumerate(self.frequencies_hz)
            ],
        }


def measure_frf(path: str | Path, *, transient_periods: int = 1) -> FrequencyResponse:
    """The loop's frequency response from the steady periods of an excited log."""
    with McapReader(Path(path)) as reader:
        long_log = WindowedLog.open(path, reader)
        # A log read whole uses the same reader: its data CRC is checked once.
        parts: Iterator[LoggedRun] = (
            iter(long_log) if long_log is not None else iter([open_run(path, reader=reader)])
        )
        lines: PeriodLines | None = None
        next_k = 0
        for part in parts:
            if lines is None:
                scenario = logged_scenario(part)
                ctrl = scenario.controller
                if ctrl.excitation == "none":
                    raise LogError(
                        f"{str(path)!r} has no excitation (the controller ran with excitation: "
                        "none); record one with -p excitation:=multisine"
                    )
                lines = PeriodLines(ctrl, transient_periods=transient_periods)
            d, u, y = _signals(part, ctrl.sample_rate_hz, first_k=next_k)
            next_k += d.size
            lines.add(d, u, y)
        if long_log is not None:
            long_log.whole()
    assert lines is not None
    result = lines.estimate(Path(path))
    add_model(result, scenario)
    return result


def add_model(result: FrequencyResponse, scenario: Scenario) -> None:
    """The analytic model at the measured lines, and its margins on the same lines."""
    from . import linear_model

    dt = scenario.stage.dt_s
    f = result.frequencies_hz
    p = linear_model.frequency_response(linear_model.plant(scenario.stage), f, dt)
    c = linear_model.frequency_response(linear_model.controller(scenario.controller), f, dt)
    loop = c * p
    result.model = {"P": p, "C": c, "L": loop, "S": 1.0 / (1.0 + loop)}
    result.model_margins = margins(f, loop, result.model["S"])


class PeriodLines:
    """The excited lines of d, u and y, period by period: each whole period's FFT at
    the excited bins, and the sum of y's spectra (for the distortion), fed the
    samples in order from sample 0 a part at a time (a long log's windows), keeping
    only what the estimate needs (a few numbers per period)."""

    def __init__(self, ctrl: ControllerParams, *, transient_periods: int = 1):
        if transient_periods < 0:
            raise ConfigError(f"--transient-periods: value {transient_periods} must be >= 0")
        self.ctrl = ctrl
        self.n = ctrl.excitation_period_samples
        self.bins = np.array(excitation_bins(ctrl))
        self.transient_periods = transient_periods
        self.whole_periods = 0
        self.pending: list[np.ndarray] = [np.zeros(0), np.zeros(0), np.zeros(0)]
        self.lines: list[list[np.ndarray]] = [[], [], []]
        self.spectrum_y_sum: np.ndarray | None = None

    def add(self, d: np.ndarray, u: np.ndarray, y: np.ndarray) -> None:
        joined = [
            np.concatenate([p, np.asarray(x, dtype=float)]) if p.size else np.asarray(x, float)
            for p, x in zip(self.pending, (d, u, y))
        ]
        n = self.n
        whole = joined[0].size // n
        first = self.whole_periods
        steady = max(0, self.transient_periods - first)  # periods of this part to drop
        if whole > steady:
            for i, signal in enumerate(joined):
                spectra = np.fft.rfft(signal[steady * n : whole * n].reshape(-1, n), axis=1)
                self.lines[i].append(spectra[:, self.bins])
                if i == 2:
                    total = spectra.sum(0)
                    self.spectrum_y_sum = (
                        total if self.spectrum_y_sum is None else self.spectrum_y_sum + total
                    )
        self.whole_periods += whole
        self.pending = [x[whole * n :].copy() for x in joined]

    def estimate(self, source: Path) -> FrequencyResponse:
        ctrl, n, bins = self.ctrl, self.n, self.bins
        periods = self.whole_periods - self.transient_periods
        if periods < 2 or self.spectrum_y_sum is None:
            raise LogError(
                f"{str(source)!r} holds {self.whole_periods} whole periods of {n} samples; "
                f"with {self.transient_periods} transient period(s) dropped that leaves "
                f"{max(periods, 0)}, and a spread needs at least 2 steady periods"
            )
        D, U, Y = (np.concatenate(parts) for parts in self.lines)
        Uc = U - D
        per_period = {"S": U / D, "PS": Y / D, "P": Y / U, "C": -Uc / Y, "L": -Uc / U}
        mean_d, mean_u, mean_y, mean_uc = D.mean(0), U.mean(0), Y.mean(0), Uc.mean(0)
        responses = {
            "S": mean_u / mean_d,
            "PS": mean_y / mean_d,
            "P": mean_y / mean_u,
            "C": -mean_uc / mean_y,
            "L": -mean_uc / mean_u,
        }
        spread = {
            name: np.abs(values - values.mean(0)).std(0, ddof=1) / math.sqrt(periods)
            for name, values in per_period.items()
        }
        spectrum_y = self.spectrum_y_sum / periods
        distortion = distortion_db(spectrum_y, bins, reference_fundamental_bin(ctrl))
        cross = np.abs((Y * D.conj()).sum(0)) ** 2
        coherence = cross / ((np.abs(Y) ** 2).sum(0) * (np.abs(D) ** 2).sum(0))
        frequencies = bins * ctrl.excitation_grid_hz
        return FrequencyResponse(
            path=source,
            frequencies_hz=frequencies,
            responses=responses,
            spread=spread,
            coherence=coherence,
            distortion_db=distortion,
            periods=periods,
            transient_periods=self.transient_periods,
            margins=margins(frequencies, responses["L"], responses["S"]),
        )


def estimate_frf(
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    ctrl: ControllerParams,
    *,
    transient_periods: int = 1,
    source: Path = Path("-"),
) -> FrequencyResponse:
    """The frequency response from d, u (= u_c + d) and y per sample, from sample 0."""
    lines = PeriodLines(ctrl, transient_periods=transient_periods)
    lines.add(d, u, y)
    return lines.estimate(source)


def distortion_db(
    spectrum: np.ndarray, bins: np.ndarray, fundamental: Fraction | None
) -> np.ndarray:
    """For each excited bin, mean |Y|² over the free bins within ±max(3, 10 %) of it
    (neither excited, nor DC, nor a multiple of the reference's fundamental) over |Y|²
    at the bin, in dB."""
    free = np.ones(len(spectrum), dtype=bool)
    free[0] = False
    free[bins] = False
    if fundamental is not None:
        # Bin b is on a harmonic when b / (p/q) is whole: b·q divisible by p.
        p, q = fundamental.numerator, fundamental.denominator
        free[(np.arange(len(spectrum)) * q) % p == 0] = False
    power = np.abs(spectrum) ** 2
    out = np.full(len(bins), np.nan)
    for i, b in enumerate(bins):
        width = max(3, int(0.1 * b))
        lo, hi = max(1, b - width), min(len(spectrum), b + width + 1)
        near = power[lo:hi][free[lo:hi]]
        if near.size and power[b] > 0:
            out[i] = 10.0 * math.log10(max(float(near.mean()), 1e-300) / float(power[b]))
    return out


def _signals(
    run: LoggedRun, rate_hz: float, *, first_k: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """d, u and y per sample, from sample ``first_k`` on (0: the first of the run;
    more: a long log's next window), for the samples the log holds in order."""
    status = run.joint_states(STATUS)
    encoder = run.joint_states(ENCODER)
    command = run.joint_states(COMMAND)
    k = np.rint(status.stamp_ns * rate_hz / 1e9).astype(np.int64)
    count = len(k)
    if not (
        np.array_equal(k, np.arange(first_k, first_k + count))
        and len(encoder) >= count
        and len(command) >= count
        and np.array_equal(command.stamp_ns[:count], status.stamp_ns)
        and np.array_equal(encoder.stamp_ns[:count], status.stamp_ns)
    ):
        raise LogError(
            f"{str(run.path)!r}: the controller did not answer every sample from the first "
            "in order (missed or rejected samples), so its periods are not whole"
        )
    try:
        d = status.column("excitation_n")
    except LogError:
        raise LogError(f"{str(run.path)!r} has no excitation_n in controller/status") from None
    return d, command.effort[:count, 0], encoder.position[:count, 0]


def margins(frequencies_hz: np.ndarray, loop: np.ndarray, sensitivity: np.ndarray) -> Margins:
    import control

    w = 2.0 * np.pi * frequencies_hz
    gm, pm, _sm, w_pc, w_gc, _w_sm = control.stability_margins(control.frd(loop, w))
    magnitude_s = np.abs(sensitivity)
    peak = int(np.argmax(magnitude_s))
    t = np.abs(1.0 - sensitivity)
    below = t < math.sqrt(0.5)
    # The first line from which |T| stays below −3 dB to the top of the band.
    above = np.nonzero(~below)[0]
    first = int(above[-1]) + 1 if above.size else 0
    bandwidth = float(frequencies_hz[first]) if first < len(frequencies_hz) else math.nan

    def hz(w_rad: float) -> float:
        return float(w_rad) / (2.0 * math.pi) if math.isfinite(w_rad) else math.nan

    return Margins(
        gain_margin_db=20.0 * math.log10(gm) if gm > 0 and math.isfinite(gm) else math.inf,
        gain_crossover_hz=hz(w_pc),
        phase_margin_deg=float(pm),
        crossover_hz=hz(w_gc),
        sensitivity_peak_db=float(20.0 * np.log10(magnitude_s[peak])),
        sensitivity_peak_hz=float(frequencies_hz[peak]),
        modulus_margin=float(1.0 / magnitude_s[peak]),
        bandwidth_hz=bandwidth,
    )


def format_frf(result: FrequencyResponse) -> str:
    m = result.margins

    def num(value: float, unit: str, fmt: str = ".1f") -> str:
        return f"{value:{fmt}} {unit}" if math.isfinite(value) else "none over the lines"

    lines = [
        f"{result.path} ({len(result.frequencies_hz)} lines, {result.periods} steady periods, "
        f"{result.transient_periods} dropped)",
        f"  gain margin   {num(m.gain_margin_db, 'dB')}"
        + (f" at {m.gain_crossover_hz:.1f} Hz" if math.isfinite(m.gain_crossover_hz) else ""),
        f"  phase margin  {num(m.phase_margin_deg, 'deg')}"
        + (f" at {m.crossover_hz:.1f} Hz (crossover)" if math.isfinite(m.crossover_hz) else ""),
        f"  |S| peak      {m.sensitivity_peak_db:.2f} dB at {m.sensitivity_peak_hz:.1f} Hz "
        f"(modulus margin {m.modulus_margin:.3f})",
        f"  bandwidth     {num(m.bandwidth_hz, 'Hz')} (|T| below -3 dB from there on)",
        *(
            [
                f"  the analytic model (linear part, controller at θ₀) on the same lines: "
                f"gain margin {num(result.model_margins.gain_margin_db, 'dB')}, phase margin "
                f"{num(result.model_margins.phase_margin_deg, 'deg')}, |S| peak "
                f"{result.model_margins.sensitivity_peak_db:.2f} dB"
            ]
            if result.model_margins is not None
            else []
        ),
        f"  {'line Hz':>9s} {'|P| dB':>8s} {'∠P deg':>7s} {'|L| dB':>7s} {'∠L deg':>7s} "
        f"{'|S| dB':>7s} {'coherence':>9s} {'dist dB':>8s}",
    ]
    for i, f in enumerate(result.frequencies_hz):
        p, loop, s = (result.responses[name][i] for name in ("P", "L", "S"))
        lines.append(
            f"  {f:9.1f} {20 * math.log10(abs(p)):8.2f} {math.degrees(np.angle(p)):7.1f} "
            f"{20 * math.log10(abs(loop)):7.2f} {math.degrees(np.angle(loop)):7.1f} "
            f"{20 * math.log10(abs(s)):7.2f} {result.coherence[i]:9.5f} "
            f"{result.distortion_db[i]:8.1f}"
        )
    distorted = result.distortion_db > DISTORTION_LIMIT_DB
    if distorted.any():
        at = result.frequencies_hz[distorted]
        lines.append(
            f"  note: noise or nonlinear distortion within {-DISTORTION_LIMIT_DB:g} dB of the "
            f"excitation at {int(distorted.sum())} lines ({at[0]:g}-{at[-1]:g} Hz): there "
            "the estimate is a best linear approximation, not the loop's response"
        )
    if np.min(result.coherence) < 0.9:
        low = result.frequencies_hz[result.coherence < 0.9]
        lines.append(
            f"  note: coherence below 0.9 at {len(low)} lines ({low[0]:g}-{low[-1]:g} Hz): "
            "noise, quantisation, nonlinearity or adaptation; read those lines with care"
        )
    return "\n".join(lines)


def write_frf_csv(path: Path, result: FrequencyResponse) -> None:
    import csv

    from ..io.files import open_output

    rows = result.as_dict()["lines"]
    with open_output(path, "CSV") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
