"""Closed-loop frequency response from a log with a multisine excitation.

With d added at the plant input (u = u_c + d, ``model/excitation.py``) and the loop
periodic in d's period N, each steady period p gives, at every excited line, the
DFTs D_p, U_p, U_c,p and Y_p (y: the measured position). Per realization (a set of
random phases, held for several periods) their means give

    S = U / D          the input sensitivity 1/(1 + L)
    PS = Y / D         the plant times S
    P = Y / U          the plant (= PS / S)
    C = −U_c / Y       the controller, as the loop sees it (u_c = −C y)
    L = −U_c / U       the loop gain at the plant input (= C P)

and the best linear approximation (BLA) is their mean over the realizations
(Pintelon & Schoukens' robust method). Its variance has two parts, each reported
per line relative to |L|: the **noise** (the spread between a realization's periods,
over their count) and the **nonlinear distortion** (what the spread between
realizations adds: friction, quantisation and ripple through a loop that is not
linear give each realization's phases a different error, while every period of one
realization repeats it exactly, so that the coherence cannot show it). With one
realization the distortion cannot be separated, and only the bins between the lines
(``distortion_db``) hint at it.

A constant-velocity ramp (``reference_velocity_m_per_s``) puts a ramp in y and u; its
slope is read exactly from the periods' means (a periodic signal has the same mean
every period) and its DFT, the same in every period, is taken out.

A line is trusted where the uncertainty of L is below 3.5 % of |L| (0.3 dB, 2°), y
is coherent with d, the bins beside it are quiet, and no known disturbance of the
stage (its sine, its sensor's sines, the ripple at the ramp's velocity) sits on it.
The margins are :mod:`.margins`': exactly from the analytic model, and from the
trusted lines only where they resolve each crossing. The result type is
:mod:`.frf_result`'s, its text and CSV :mod:`.frf_text`'s.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, LogError
from ..io.mcap_log import LoggedRun
from ..io.mcap_reader import McapReader
from ..io.topics import COMMAND, ENCODER, ESTIMATES, STATUS
from ..model.excitation import excitation_bins, reference_fundamental_bin
from ..params.config import Scenario
from ..params.modes import ControlMode
from ..params.values import ControllerParams, StageParams
from .frf_result import (
    DISTORTION_LIMIT_DB,
    FRICTION_CONSTANT_SCALES,
    MAX_RELATIVE_UNCERTAINTY,
    MIN_COHERENCE,
    RESPONSES,
    FrequencyResponse,
    OperatingPoint,
    add_model,
    known_disturbance_bins,
)
from .logs import WindowedLog, logged_scenario, open_run
from .measured_margins import measured_margins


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
                lines = PeriodLines(ctrl, transient_periods=transient_periods, stage=scenario.stage)
            d, u, y, estimates = _signals(part, ctrl.sample_rate_hz, first_k=next_k)
            next_k += d.size
            lines.add(d, u, y, estimates)
        if long_log is not None:
            long_log.whole()
    assert lines is not None
    return lines.estimate(Path(path), scenario)


class PeriodLines:
    """The excited lines of d, u and y, period by period: each whole period's FFT at
    the excited bins, its mean (for a ramp's slope) and the sum of y's spectra (for
    the distortion), fed the samples in order from sample 0 a part at a time (a long
    log's windows), keeping only what the estimate needs (a few numbers per period)."""

    def __init__(
        self,
        ctrl: ControllerParams,
        *,
        transient_periods: int = 1,
        stage: StageParams | None = None,
    ):
        if transient_periods < 0:
            raise ConfigError(f"--transient-periods: value {transient_periods} must be >= 0")
        self.ctrl = ctrl
        self.stage = stage
        self.n = ctrl.excitation_period_samples
        self.bins = np.array(excitation_bins(ctrl))
        self.realizations = ctrl.excitation_realizations
        self.per_realization = ctrl.excitation_realization_periods if self.realizations > 1 else 0
        if self.per_realization and transient_periods >= self.per_realization - 1:
            raise ConfigError(
                f"--transient-periods: value {transient_periods} leaves fewer than 2 steady "
                f"periods of each realization's {self.per_realization}"
            )
        self.transient_periods = transient_periods
        self.whole_periods = 0
        self.pending: list[np.ndarray] = [np.zeros(0), np.zeros(0), np.zeros(0)]
        self.lines: list[list[np.ndarray]] = [[], [], []]
        self.means: list[list[np.ndarray]] = [[], []]  # of u and y, per period
        self.spectrum_y_sum: np.ndarray | None = None
        self.kept: list[int] = []  # the global index of each period kept
        self.samples = 0
        self.saturated = 0
        self.velocity_range = [math.inf, -math.inf]
        self.estimates_sum: np.ndarray | None = None
        self.estimates_count = 0

    def _steady(self, period: Any) -> Any:
        """Whether each period (an int or an array of them) is a steady one."""
        if self.per_realization:
            return (period % self.per_realization >= self.transient_periods) & (
                period >= self.transient_periods
            )
        return period >= self.transient_periods

    def add(
        self, d: np.ndarray, u: np.ndarray, y: np.ndarray, estimates: np.ndarray | None = None
    ) -> None:
        d, u, y = (np.asarray(x, dtype=float) for x in (d, u, y))
        limit = self.ctrl.force_limit_n
        if estimates is not None and len(estimates):
            # θ̂ over the steady periods (the model of an adapting loop is at its mean).
            period_of = (self.samples + np.arange(len(estimates))) // self.n
            rows = np.asarray(estimates, dtype=float)[self._steady(period_of)]
            if rows.size:
                total = rows.sum(0)
                self.estimates_sum = (
                    total if self.estimates_sum is None else self.estimates_sum + total
                )
                self.estimates_count += len(rows)
        self.samples += d.size
        # The law clips u_c to ±limit exactly: at the limit, the loop is open.
        self.saturated += int(np.count_nonzero(np.abs(u - d) >= limit))
        joined = [np.concatenate([p, x]) if p.size else x for p, x in zip(self.pending, (d, u, y))]
        n = self.n
        whole = joined[0].size // n
        first = self.whole_periods
        keep = [p for p in range(whole) if bool(self._steady(first + p))]
        if keep:
            index = np.array(keep)
            for i, signal in enumerate(joined):
                periods = signal[: whole * n].reshape(-1, n)[index]
                spectra = np.fft.rfft(periods, axis=1)
                self.lines[i].append(spectra[:, self.bins])
                if i:
                    self.means[i - 1].append(periods.mean(1))
                if i == 2:
                    total = spectra.sum(0)
                    self.spectrum_y_sum = (
                        total if self.spectrum_y_sum is None else self.spectrum_y_sum + total
                    )
                    self._velocity(periods)
            self.kept += [first + p for p in keep]
        self.whole_periods += whole
        self.pending = [x[whole * n :].copy() for x in joined]

    def _velocity(self, periods: np.ndarray) -> None:
        """The range of the velocity over 1 ms (y's quantisation averages out)."""
        span = max(1, round(1e-3 * self.ctrl.sample_rate_hz))
        if periods.shape[1] > span:  # within each period: the kept ones need not adjoin
            v = (periods[:, span:] - periods[:, :-span]) / (span * self.ctrl.dt_s)
            self.velocity_range = [
                min(self.velocity_range[0], float(v.min())),
                max(self.velocity_range[1], float(v.max())),
            ]

    def estimate(self, source: Path, scenario: Scenario | None = None) -> FrequencyResponse:
        ctrl, n, bins = self.ctrl, self.n, self.bins
        kept = np.array(self.kept, dtype=int)
        if self.per_realization:
            realization = (kept // self.per_realization) % self.realizations
        else:
            realization = np.zeros(len(kept), dtype=int)
        groups = [np.nonzero(realization == r)[0] for r in np.unique(realization)]
        groups = [g for g in groups if len(g) >= 2]
        if not groups or self.spectrum_y_sum is None:
            raise LogError(
                f"{str(source)!r} holds {self.whole_periods} whole periods of {n} samples; "
                f"with {self.transient_periods} transient period(s) dropped that leaves "
                f"{len(kept)}, and a spread needs at least 2 steady periods"
            )
        D, U, Y = (np.concatenate(parts) for parts in self.lines)
        if ctrl.reference_velocity_m_per_s != 0.0:
            U, Y = self._without_ramp(kept, realization, U, Y)
        Uc = U - D
        responses, spread, noise_var, nonlinear_var = _robust(D, U, Y, Uc, groups)
        spectrum_y = self.spectrum_y_sum / len(kept)
        fundamental = reference_fundamental_bin(ctrl)
        known = known_disturbance_bins(ctrl, self.stage)
        distortion = distortion_db(spectrum_y, bins, fundamental, known)
        cross = np.abs((Y * D.conj()).sum(0)) ** 2
        coherence = cross / ((np.abs(Y) ** 2).sum(0) * (np.abs(D) ** 2).sum(0))
        frequencies = bins * ctrl.excitation_grid_hz
        magnitude_l = np.abs(responses["L"])
        relative = spread["L"] / magnitude_l
        why = []
        for i, b in enumerate(bins):
            reasons = []
            if int(b) in known:
                reasons.append("a known disturbance of the stage is on this line")
            if not relative[i] <= MAX_RELATIVE_UNCERTAINTY:
                reasons.append(f"L uncertain by {100 * relative[i]:.1f} %")
            if not coherence[i] >= MIN_COHERENCE:
                reasons.append(f"coherence {coherence[i]:.3f}")
            # With one realization, the bins beside a line are the only sign of a
            # distortion on it; with several, their spread measures it on the line.
            if len(groups) < 2 and distortion[i] > DISTORTION_LIMIT_DB:
                reasons.append(f"the bins beside it at {distortion[i]:.0f} dB")
            why.append("; ".join(reasons))
        trusted = np.array([not w for w in why], dtype=bool)
        with np.errstate(divide="ignore"):
            noise_db = 10.0 * np.log10(noise_var / magnitude_l**2)
            nonlinear_db = 10.0 * np.log10(nonlinear_var / magnitude_l**2)
        result = FrequencyResponse(
            path=source,
            frequencies_hz=frequencies,
            responses=responses,
            spread=spread,
            noise_db=noise_db,
            nonlinear_db=nonlinear_db,
            coherence=coherence,
            distortion_db=distortion,
            trusted=trusted,
            why_untrusted=why,
            periods=len(kept),
            transient_periods=self.transient_periods,
            realizations=len(groups),
            operating_point=self._operating_point(),
            samples=self.samples,
            saturated_samples=self.saturated,
            margins=measured_margins(
                frequencies, responses["L"], trusted, relative_uncertainty=relative
            ),
        )
        if scenario is not None:
            estimates, label = self._model_estimates(scenario.controller)
            add_model(result, scenario, estimates, label)
        return result

    def _without_ramp(
        self, kept: np.ndarray, realization: np.ndarray, U: np.ndarray, Y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """U and Y less the ramp's DFT: x_k = s_k + a k + c with s periodic has the same
        mean every period but for a N, so a is the mean step between the periods'
        means (of consecutive periods of one realization: each has its own s); a k
        contributes a Σ k w^k = a N/(w − 1), w = e^(−j2πn/N), at bin n."""
        n = self.n
        pairs = np.nonzero((np.diff(kept) == 1) & (np.diff(realization) == 0))[0]
        w = np.exp(-2j * np.pi * self.bins / n)
        ramp_dft = n / (w - 1.0)
        out = []
        for spectra, means in zip((U, Y), self.means):
            m = np.concatenate(means)
            slope = float(np.mean(m[pairs + 1] - m[pairs])) / n if pairs.size else 0.0
            out.append(spectra - slope * ramp_dft)
            if spectra is Y and self.spectrum_y_sum is not None:
                every = np.arange(len(self.spectrum_y_sum))
                with np.errstate(divide="ignore", invalid="ignore"):
                    whole = n / (np.exp(-2j * np.pi * every / n) - 1.0)
                whole[0] = 0.0
                self.spectrum_y_sum = self.spectrum_y_sum - len(kept) * slope * whole
        return out[0], out[1]

    def _operating_point(self) -> OperatingPoint:
        ctrl = self.ctrl
        if ctrl.reference_velocity_m_per_s != 0.0 and not any(ctrl.reference_amplitudes_m):
            kind = "constant velocity"
        elif any(a != 0.0 for a in ctrl.reference_amplitudes_m):
            kind = "tracking reference"
        else:
            kind = "standstill"
        lo, hi = self.velocity_range
        scale = ctrl.friction_velocity_scale_m_per_s
        if self.stage is not None:
            scale = max(scale, self.stage.friction_velocity_scale_m_per_s)
        constant = (lo > FRICTION_CONSTANT_SCALES * scale) or (
            hi < -FRICTION_CONSTANT_SCALES * scale
        )
        return OperatingPoint(kind, lo, hi, bool(constant))

    def _model_estimates(self, ctrl: ControllerParams) -> tuple[tuple[float, ...], str]:
        if ctrl.mode is ControlMode.ADAPTIVE and self.estimates_count:
            assert self.estimates_sum is not None
            mean = self.estimates_sum / self.estimates_count
            return tuple(
                float(x) for x in mean
            ), "linear part, controller at the mean θ̂ of the steady periods"
        if ctrl.mode is ControlMode.ADAPTIVE:
            return (
                ctrl.initial_estimates,
                "linear part, controller at θ₀ (the log has no estimates)",
            )
        return ctrl.initial_estimates, "linear part, controller at its fixed θ"


def _robust(
    D: np.ndarray, U: np.ndarray, Y: np.ndarray, Uc: np.ndarray, groups: list[np.ndarray]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The BLA of every response, its uncertainty, and L's noise and nonlinear
    variances (of the BLA's mean and of one realization), from the periods grouped
    by realization."""

    def responses_of(d: Any, u: Any, y: Any, uc: Any) -> dict[str, np.ndarray]:
        return {"S": u / d, "PS": y / d, "P": y / u, "C": -uc / y, "L": -uc / u}

    per_realization = []
    noise = {name: [] for name in RESPONSES}  # type: dict[str, list[np.ndarray]]
    for g in groups:
        periods = len(g)
        per_realization.append(
            responses_of(D[g].mean(0), U[g].mean(0), Y[g].mean(0), Uc[g].mean(0))
        )
        each = responses_of(D[g], U[g], Y[g], Uc[g])
        for name in RESPONSES:
            # The variance of this realization's mean over its periods.
            noise[name].append(np.var(each[name], axis=0, ddof=1) / periods)
    m = len(groups)
    responses = {name: np.mean([r[name] for r in per_realization], axis=0) for name in RESPONSES}
    noise_var = {name: np.mean(noise[name], axis=0) / m for name in RESPONSES}
    if m >= 2:
        total_var = {
            name: np.var([r[name] for r in per_realization], axis=0, ddof=1) / m
            for name in RESPONSES
        }
        # Both of the BLA (the mean over the realizations).
        nonlinear = np.maximum(total_var["L"] - noise_var["L"], 0.0)
    else:
        total_var = noise_var
        nonlinear = np.full(D.shape[1], np.nan)
    spread = {name: np.sqrt(np.maximum(total_var[name], noise_var[name])) for name in RESPONSES}
    return responses, spread, noise_var["L"], nonlinear


def estimate_frf(
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    ctrl: ControllerParams,
    *,
    transient_periods: int = 1,
    source: Path = Path("-"),
    scenario: Scenario | None = None,
    estimates: np.ndarray | None = None,
) -> FrequencyResponse:
    """The frequency response from d, u (= u_c + d) and y per sample, from sample 0
    (and, with the scenario, the model and the margins judged against it)."""
    lines = PeriodLines(
        ctrl,
        transient_periods=transient_periods,
        stage=None if scenario is None else scenario.stage,
    )
    lines.add(d, u, y, estimates)
    return lines.estimate(source, scenario)


def distortion_db(
    spectrum: np.ndarray,
    bins: np.ndarray,
    fundamental: Fraction | None,
    known: set[int] | frozenset[int] = frozenset(),
) -> np.ndarray:
    """For each excited bin, mean |Y|² over the free bins within ±max(3, 10 %) of it
    (neither excited, nor DC, nor a multiple of the reference's fundamental, nor a
    known disturbance's) over |Y|² at the bin, in dB."""
    free = np.ones(len(spectrum), dtype=bool)
    free[0] = False
    free[bins] = False
    free[[b for b in known if 0 <= b < len(spectrum)]] = False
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
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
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
    estimates = run.joint_states(ESTIMATES)
    theta = (
        estimates.position[:count]
        if len(estimates) >= count and np.array_equal(estimates.stamp_ns[:count], status.stamp_ns)
        else None
    )
    return d, command.effort[:count, 0], encoder.position[:count, 0], theta
