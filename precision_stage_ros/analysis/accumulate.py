"""The figures of a run as sums over its samples, added a part at a time (ROS-free).

A long log is analysed a window at a time (``analyze``, ``check``, ``compare``): each
figure is written here once as an accumulator that takes consecutive parts of the
run and gives the figure at the end. Fed the whole run as one part, each gives the
figure exactly as computed over the whole array (the same numpy reductions, the
same order), so a log that fits in memory keeps its figures to the last digit; fed
many parts, the sums are added part by part (rounding differs in the last bits).

- :class:`ErrorMoments` (model.metrics's): RMS and peak |e|, ``tracking_metrics``'s.
- :class:`SettlingTracker`: the first time from which |e| stays in a band.
- :class:`MovingRms`: the largest RMS over a moving window, across part boundaries.
- :class:`LineFit`: a sinusoid's least-squares amplitude by its normal equations,
  which add over parts exactly.
- :class:`ErrorSpectrum`: the one-sided amplitude spectrum: of the whole record
  while it fits (WHOLE_SPECTRUM_SAMPLES), else Welch's average of periodograms of
  WELCH_SAMPLES consecutive samples (rectangular window, no overlap: the cumulative
  amplitude still ends at the RMS of the samples it covers, by Parseval).
- :class:`Quantiles`: percentiles of a long series in bounded memory (a histogram
  with a relative resolution of 1e-4), exact max and where it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.metrics import ErrorMoments as ErrorMoments  # beside the figures below

WHOLE_SPECTRUM_SAMPLES = 1 << 21
"""Up to this many settled samples (210 s at 10 kHz) the spectrum is the whole record's:
its frequency resolution is 1/T; its FFT needs 50 MB."""
WELCH_SAMPLES = 1 << 16
"""Welch's segment beyond that: 6.6 s at 10 kHz, 0.15 Hz resolution, far below the
lowest line of the benchmark (2 Hz)."""


@dataclass
class MaxAbs:
    value: float = -math.inf
    count: int = 0

    def add(self, x: np.ndarray) -> None:
        if x.size:
            self.count += int(x.size)
            self.value = max(self.value, float(np.max(np.abs(x))))

    @property
    def result(self) -> float:
        return self.value if self.count else math.nan


@dataclass
class SettlingTracker:
    """acceptance.settling_time over parts: the first t from which |e| <= band for
    every later sample (NaN counts as outside); inf when the last sample is outside."""

    band_m: float
    first_t: float | None = None
    settled_from: float = math.inf
    outside_seen: bool = False
    pending: bool = False
    """The last sample outside was the last of its part: the next sample settles."""

    def add(self, t: np.ndarray, e: np.ndarray) -> None:
        if t.size == 0:
            return
        if self.first_t is None:
            self.first_t = float(t[0])
        if self.pending:
            self.settled_from, self.pending = float(t[0]), False
        outside = ~(np.abs(e) <= self.band_m)
        if outside.any():
            self.outside_seen = True
            last = int(np.flatnonzero(outside)[-1])
            if last + 1 < t.size:
                self.settled_from = float(t[last + 1])
            else:
                self.pending = True

    @property
    def result(self) -> float:
        if not self.outside_seen:
            return self.first_t if self.first_t is not None else math.inf
        return math.inf if self.pending else self.settled_from


@dataclass
class MovingRms:
    """The largest RMS of the force over ``window`` consecutive samples, the window
    running across part boundaries. A run shorter than the window cannot say what the
    force does over it: NaN, which fails its limit (issue 25: a 100 s window on a 2 s
    run passed with the whole run's RMS)."""

    window: int
    count: int = 0
    best: float = -math.inf
    tail: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def add(self, u: np.ndarray) -> None:
        u2 = np.asarray(u, dtype=float) ** 2
        self.count += int(u2.size)
        joined = np.concatenate([self.tail, u2]) if self.tail.size else u2
        w = max(1, self.window)
        if joined.size >= w:
            sums = np.concatenate([[0.0], np.cumsum(joined)])
            self.best = max(self.best, float(np.max((sums[w:] - sums[:-w]) / w)))
            self.tail = joined[joined.size - (w - 1) :] if w > 1 else np.zeros(0)
        else:
            self.tail = joined

    @property
    def result(self) -> float:
        if self.count == 0:
            return math.nan
        if self.count < max(1, self.window):  # shorter than the window: not measured
            return math.nan
        return float(math.sqrt(max(self.best, 0.0)))


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    # Not a @ b: BLAS would start its threads in each of a sweep's workers, and
    # two workers' threads on two cores made a sweep 3x slower (measured).
    return float(np.add.reduce(a * b))


@dataclass
class LineFit:
    """e ≈ a sin(ωt) + b cos(ωt) + c at exactly f_hz (no leakage, no scalloping),
    by its normal equations (a 3×3 system, which adds over parts; a tenth of the
    time of an SVD over the samples, which a sweep pays per line and scenario).
    The amplitude is hypot(a, b)."""

    f_hz: float
    gram: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    rhs: np.ndarray = field(default_factory=lambda: np.zeros(3))
    count: int = 0
    parts: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    """The one part given, kept (by reference) for the least-squares fallback."""
    keep_basis: bool = True
    """The instants are time, which a sweep's runs share (see :func:`_basis`)."""

    def add(self, t: np.ndarray, e: np.ndarray) -> None:
        if e.size == 0:
            return
        sin, cos, gram = _basis(self.f_hz, t, keep=self.keep_basis)
        self.gram += gram
        self.rhs += np.array([_dot(sin, e), _dot(cos, e), float(np.add.reduce(e))])
        self.count += int(e.size)
        self.parts = [(t, e)] if not self.parts and self.count == e.size else []

    @property
    def amplitude(self) -> float:
        if self.count < 3:
            return math.nan
        try:
            coef = np.linalg.solve(self.gram, self.rhs)
        except np.linalg.LinAlgError:  # f = 0 or a window too short to tell sin from 1
            if not self.parts:
                return math.nan
            t, e = self.parts[0]
            w = 2.0 * math.pi * self.f_hz * t
            design = np.column_stack([np.sin(w), np.cos(w), np.ones_like(t)])
            coef, *_ = np.linalg.lstsq(design, e, rcond=None)
        return float(math.hypot(coef[0], coef[1]))


_Basis = tuple[np.ndarray, np.ndarray, np.ndarray]
_BASES: dict[tuple[float, int, float, float], tuple[np.ndarray, _Basis]] = {}
_BASES_KEPT = 16


def _basis(f_hz: float, t: np.ndarray, *, keep: bool) -> _Basis:
    """sin(ωt), cos(ωt) and their part of the normal equations, for these instants. The
    same for every run of a sweep with these sample times (its runs share them): kept, a
    few at a time, and used again only for instants equal to these, element by element
    (a 20,000-sample comparison costs a tenth of the sines). Measured: the lines' fits
    were 70 % of a sweep run's figures, 2 of its 7 ms (2026-12-22). ``keep``: False for
    instants no other run has (the ripple's encoder phase)."""
    key = (f_hz, t.size, float(t[0]), float(t[-1])) if keep and t.size else None
    kept = _BASES.pop(key, None) if key is not None else None
    if kept is not None and key is not None and np.array_equal(kept[0], t):
        _BASES[key] = kept  # the most recently used, last
        return kept[1]
    w = 2.0 * math.pi * f_hz * t
    sin, cos = np.sin(w), np.cos(w)
    s_sum, c_sum = float(np.add.reduce(sin)), float(np.add.reduce(cos))
    gram = np.array(
        [
            [_dot(sin, sin), _dot(sin, cos), s_sum],
            [_dot(sin, cos), _dot(cos, cos), c_sum],
            [s_sum, c_sum, float(t.size)],
        ]
    )
    if key is not None:
        if len(_BASES) >= _BASES_KEPT:
            del _BASES[next(iter(_BASES))]  # the least recently used
        _BASES[key] = (t.copy(), (sin, cos, gram))
    return sin, cos, gram


def line_amplitude(t: np.ndarray, e: np.ndarray, f_hz: float) -> float:
    """The least-squares amplitude of a sinusoid at exactly f_hz in e(t)."""
    fit = LineFit(f_hz)
    fit.add(t, e)
    return fit.amplitude


@dataclass
class RippleFit:
    """The first spatial harmonic of e against the encoder's phase over the pitch,
    and how many pitches the samples sweep: NaN when less than one whole pitch (over
    less, the harmonic is confounded with the tracking error)."""

    pitch_m: float
    fit: LineFit = field(default_factory=lambda: LineFit(1.0, keep_basis=False))
    lowest: float = math.inf
    highest: float = -math.inf

    def add(self, q_m: np.ndarray, e_m: np.ndarray) -> None:
        if q_m.size == 0:
            return
        self.lowest = min(self.lowest, float(np.min(q_m)))
        self.highest = max(self.highest, float(np.max(q_m)))
        self.fit.add(np.mod(q_m, self.pitch_m) / self.pitch_m, e_m)

    @property
    def coverage(self) -> float:
        return (self.highest - self.lowest) / self.pitch_m if self.fit.count else 0.0

    @property
    def amplitude(self) -> float:
        if self.fit.count < 3 or self.coverage < 1.0:
            return math.nan
        return self.fit.amplitude


@dataclass(frozen=True)
class Spectrum:
    frequency_hz: np.ndarray
    amplitude_um: np.ndarray
    """One-sided RMS amplitude of each bin."""
    cas_um: np.ndarray
    """The cumulative amplitude spectrum; its last value is the RMS (Parseval)."""
    total: float
    """Mean square of the samples covered (m²)."""
    cas_50_hz: float
    cas_90_hz: float
    method: str
    """'whole record' or 'Welch, N segments of M samples'."""


def _one_sided_power(x: np.ndarray) -> np.ndarray:
    m = x.size
    power: np.ndarray = np.abs(np.fft.rfft(x)) ** 2 / m**2
    power[1 : (m + 1) // 2] *= 2.0
    return power


@dataclass
class ErrorSpectrum:
    """The spectrum of the settled error, given in time order a part at a time."""

    dt_s: float
    whole_limit: int = WHOLE_SPECTRUM_SAMPLES
    segment: int = WELCH_SAMPLES
    count: int = 0
    kept: list[np.ndarray] | None = field(default_factory=list)
    """The samples so far, while they fit the whole-record spectrum."""
    pending: np.ndarray = field(default_factory=lambda: np.zeros(0))
    power_sum: np.ndarray | None = None
    segments: int = 0

    def add(self, e: np.ndarray) -> None:
        if e.size == 0:
            return
        self.count += int(e.size)
        if self.kept is not None:
            self.kept.append(e)
            if self.count > self.whole_limit:
                self.kept = None
        # Welch's segments as they complete (cheap beside reading the log).
        joined = np.concatenate([self.pending, e]) if self.pending.size else e
        whole = joined.size // self.segment
        for i in range(whole):
            power = _one_sided_power(joined[i * self.segment : (i + 1) * self.segment])
            self.power_sum = power if self.power_sum is None else self.power_sum + power
        self.segments += whole
        self.pending = joined[whole * self.segment :].copy()

    def result(self) -> Spectrum:
        if self.kept is not None:
            x = self.kept[0] if len(self.kept) == 1 else np.concatenate([np.zeros(0), *self.kept])
            if x.size < 2:
                empty = np.zeros(0)
                return Spectrum(empty, empty, empty, math.nan, math.nan, math.nan, "none")
            power = _one_sided_power(x)
            freq = np.fft.rfftfreq(x.size, d=self.dt_s)
            method = "whole record"
        else:
            assert self.power_sum is not None
            power = self.power_sum / self.segments
            freq = np.fft.rfftfreq(self.segment, d=self.dt_s)
            method = f"Welch, {self.segments} segments of {self.segment} samples"
        cumulative = np.cumsum(power)
        total = float(cumulative[-1])

        def at(share: float) -> float:
            """The frequency below which ``share`` of the mean square lies."""
            return float(freq[np.searchsorted(cumulative, share * total)]) if total > 0 else 0.0

        return Spectrum(
            frequency_hz=freq,
            amplitude_um=1e6 * np.sqrt(power),
            cas_um=1e6 * np.sqrt(cumulative),
            total=total,
            cas_50_hz=at(0.5),
            cas_90_hz=at(0.9),
            method=method,
        )


QUANTILE_RESOLUTION = 1e-4
_LOWEST_US = 1e-3
_BINS = int(math.ceil(math.log(1e7 / _LOWEST_US) / math.log1p(QUANTILE_RESOLUTION))) + 1


@dataclass
class Quantiles:
    """Percentiles of a long series of positive durations (µs) in bounded memory:
    a histogram of log-spaced bins of relative width QUANTILE_RESOLUTION from 1 ns to
    10 s (1.6 MB whatever the length); the max, and the sample it was at, exact."""

    counts: np.ndarray = field(default_factory=lambda: np.zeros(_BINS, dtype=np.int64))
    count: int = 0
    over: int = 0
    max_value: float = -math.inf
    max_at: int = -1

    def add(self, k: np.ndarray, values: np.ndarray, period_us: float) -> None:
        finite = np.isfinite(values)
        k, values = k[finite], values[finite]
        if values.size == 0:
            return
        self.count += int(values.size)
        self.over += int(np.count_nonzero(values > period_us))
        worst = int(np.argmax(values))
        if float(values[worst]) > self.max_value:
            self.max_value, self.max_at = float(values[worst]), int(k[worst])
        scaled = np.maximum(values, _LOWEST_US) / _LOWEST_US
        bins = (np.log(scaled) / math.log1p(QUANTILE_RESOLUTION)).astype(np.int64)
        bins = np.minimum(bins, _BINS - 1)
        self.counts += np.bincount(bins, minlength=_BINS)

    def percentile(self, q: float) -> float:
        """The q-th percentile (the geometric centre of its bin)."""
        if self.count == 0:
            return math.nan
        rank = q / 100.0 * (self.count - 1)
        index = int(np.searchsorted(np.cumsum(self.counts), math.floor(rank) + 1))
        return _LOWEST_US * math.exp((index + 0.5) * math.log1p(QUANTILE_RESOLUTION))
