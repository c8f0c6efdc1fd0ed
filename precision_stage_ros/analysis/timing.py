"""Execution time and jitter of every sample, from a log's timing topics.

The stage and the controller time each sample with the wall clock
(``time.perf_counter_ns``) and log it on stage/timing and controller/timing
(:mod:`..io.messages`' timing records): the stage's round trip (its encoder
sample's publish call to the command taken) and its integration, the controller's
compute (encoder message taken to command ready) and its DDS write, apart. A log
from ``simulate`` has none: nothing ran against a clock.

Each figure is given as median, p99, p99.9 and max, with the share of samples over
the sample period (a sample that took longer than its period could not keep a
real-time loop at that rate, whatever the mean).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import LogError
from ..io.mcap_log import LoggedRun
from ..io.messages import CONTROLLER_TIMING_FIELDS, STAGE_TIMING_FIELDS
from ..io.topics import CONTROLLER_TIMING, STAGE_TIMING
from .accumulate import Quantiles
from .json_fields import own_fields

SERIES = (
    (STAGE_TIMING, "round_trip_us", "stage round trip"),
    (STAGE_TIMING, "integration_us", "stage integration"),
    (CONTROLLER_TIMING, "compute_us", "controller compute"),
    (CONTROLLER_TIMING, "write_us", "controller write"),
)
assert {f for t, f, _ in SERIES if t == STAGE_TIMING} <= set(STAGE_TIMING_FIELDS)
assert {f for t, f, _ in SERIES if t == CONTROLLER_TIMING} <= set(CONTROLLER_TIMING_FIELDS)


@dataclass(frozen=True, kw_only=True)
class TimingFigure:
    label: str
    name: str
    samples: int
    median_us: float
    p99_us: float
    p999_us: float
    max_us: float
    over_period: float
    """Share of the samples that took longer than the sample period."""
    worst_sample: int
    """Where the max was (its sample index)."""
    sample_index: np.ndarray = field(repr=False)
    values_us: np.ndarray = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {
            **own_fields(self, "label", "samples", "median_us", "p99_us"),
            "p99_9_us": self.p999_us,
            **own_fields(self, "max_us", "over_period", "worst_sample"),
        }


@dataclass(frozen=True, kw_only=True)
class DelayReport:
    """A paced run's effective delay: per sample, how many samples old the command
    applied over it was (stage/timing's ``applied_sample``)."""

    samples: int
    by_delay: dict[int, int]
    """Samples per delay 0, 1, 2 and 3 (3: three or more)."""
    none: int
    """Samples with no command applied (before the first, or late_command_policy zero)."""
    release_late: TimingFigure
    """How late each sample was released against t₀ + k·dt."""

    @property
    def deadline_misses(self) -> int:
        return self.samples - self.by_delay.get(0, 0)

    def as_dict(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "delay_samples": {("3+" if d == 3 else str(d)): c for d, c in self.by_delay.items()},
            "no_command": self.none,
            "deadline_misses": self.deadline_misses,
            "release_late": self.release_late.as_dict(),
        }


@dataclass(frozen=True)
class TimingReport:
    period_us: float
    figures: dict[str, TimingFigure]
    """By field name (round_trip_us, integration_us, compute_us, write_us)."""
    delay: DelayReport | None = None
    """pacing realtime only."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "period_us": self.period_us,
            **{name: figure.as_dict() for name, figure in self.figures.items()},
            "effective_delay": None if self.delay is None else self.delay.as_dict(),
        }


def figure(
    label: str, name: str, k: np.ndarray, values: np.ndarray, period_us: float
) -> TimingFigure:
    finite = np.isfinite(values)
    k, values = k[finite], values[finite]
    if values.size == 0:
        nan = math.nan
        return TimingFigure(
            label=label,
            name=name,
            samples=0,
            median_us=nan,
            p99_us=nan,
            p999_us=nan,
            max_us=nan,
            over_period=nan,
            worst_sample=-1,
            sample_index=k,
            values_us=values,
        )
    p50, p99, p999 = np.percentile(values, [50.0, 99.0, 99.9])
    worst = int(np.argmax(values))
    return TimingFigure(
        label=label,
        name=name,
        samples=int(values.size),
        median_us=float(p50),
        p99_us=float(p99),
        p999_us=float(p999),
        max_us=float(values[worst]),
        over_period=float(np.mean(values > period_us)),
        worst_sample=int(k[worst]),
        sample_index=k,
        values_us=values,
    )


EXACT_TIMING_SAMPLES = 2_000_000
"""Up to this many samples per figure, the percentiles are exact (every value kept);
beyond, they come from :class:`.accumulate.Quantiles` (relative resolution 1e-4)."""


class _FigureTotals:
    """One figure's samples, a window at a time."""

    def __init__(self, label: str, name: str, period_us: float):
        self.label, self.name, self.period_us = label, name, period_us
        self.parts: list[tuple[np.ndarray, np.ndarray]] | None = []
        self.count = 0
        self.quantiles = Quantiles()

    def add(self, k: np.ndarray, values: np.ndarray) -> None:
        self.count += int(values.size)
        if self.parts is None:
            self.quantiles.add(k, values, self.period_us)
            return
        self.parts.append((k, values))
        if self.count > EXACT_TIMING_SAMPLES:
            # Too many to keep: the histogram from here on, from every part so far.
            for kept_k, kept in self.parts:
                self.quantiles.add(kept_k, kept, self.period_us)
            self.parts = None

    def figure(self) -> TimingFigure:
        if self.parts is not None:
            if len(self.parts) == 1:
                k, v = self.parts[0]
            else:
                k = np.concatenate([p[0] for p in self.parts])
                v = np.concatenate([p[1] for p in self.parts])
            return figure(self.label, self.name, k, v, self.period_us)
        q = self.quantiles
        empty = np.zeros(0)
        return TimingFigure(
            label=self.label,
            name=self.name,
            samples=q.count,
            median_us=q.percentile(50.0),
            p99_us=q.percentile(99.0),
            p999_us=q.percentile(99.9),
            max_us=q.max_value if q.count else math.nan,
            over_period=q.over / q.count if q.count else math.nan,
            worst_sample=q.max_at,
            sample_index=empty,
            values_us=empty,
        )


class TimingTotals:
    """The timing figures of a log given a window at a time (the whole log as one
    window: :func:`timing_report`)."""

    def __init__(self, sample_rate_hz: float):
        self.period_us = 1e6 / sample_rate_hz
        self.figures: dict[str, _FigureTotals] = {}
        self.delays: dict[int, int] = {0: 0, 1: 0, 2: 0, 3: 0}
        self.no_command = 0
        self.delayed = 0
        self.late: _FigureTotals | None = None

    def add(self, run: LoggedRun) -> None:
        for topic, name, label in SERIES:
            series = run.series.get(topic)
            if series is None or not len(series):
                continue
            try:
                values = series.column(name)
                k = series.column("sample_index").astype(np.int64)
            except LogError:  # a timing record of another layout: left out, not guessed
                continue
            if name not in self.figures:
                self.figures[name] = _FigureTotals(label, name, self.period_us)
            self.figures[name].add(k, values)
        stage = run.series.get(STAGE_TIMING)
        if stage is not None and len(stage) and "release_late_us" in stage.names:
            late = stage.column("release_late_us")
            if np.isfinite(late).any():  # a schedule: pacing realtime
                k = stage.column("sample_index").astype(np.int64)
                applied = stage.column("applied_sample").astype(np.int64)
                delay, has = k - applied, applied >= 0
                for d in (0, 1, 2):
                    self.delays[d] += int(np.count_nonzero(has & (delay == d)))
                self.delays[3] += int(np.count_nonzero(has & (delay >= 3)))
                self.no_command += int(np.count_nonzero(~has))
                self.delayed += int(k.size)
                if self.late is None:
                    self.late = _FigureTotals("released late", "release_late_us", math.inf)
                self.late.add(k, late)

    def report(self) -> TimingReport | None:
        if not self.figures:
            return None
        delay = None
        if self.late is not None:
            delay = DelayReport(
                samples=self.delayed,
                by_delay=dict(self.delays),
                none=self.no_command,
                release_late=self.late.figure(),
            )
        figures = {name: totals.figure() for name, totals in self.figures.items()}
        return TimingReport(self.period_us, figures, delay)


def timing_report(run: LoggedRun, sample_rate_hz: float) -> TimingReport | None:
    """The timing figures of a log; None when it has no timing topic (``simulate``)."""
    totals = TimingTotals(sample_rate_hz)
    totals.add(run)
    return totals.report()


def format_timing(report: TimingReport) -> list[str]:
    out = [
        f"  execution time per sample (us; period {report.period_us:g} us):",
        f"    {'':<20s} {'median':>8s} {'p99':>8s} {'p99.9':>8s} {'max':>9s}  over period",
    ]
    for f in report.figures.values():
        out.append(
            f"    {f.label:<20s} {f.median_us:8.1f} {f.p99_us:8.1f} {f.p999_us:8.1f} "
            f"{f.max_us:9.1f}  {100 * f.over_period:6.2f} % (worst at sample {f.worst_sample}, "
            f"{f.samples} samples)"
        )
    d = report.delay
    if d is not None:
        share = {k: 100.0 * v / d.samples for k, v in d.by_delay.items()}
        late = d.release_late
        out += [
            f"  effective delay (pacing realtime, {d.samples} samples): on time "
            f"{share[0]:.2f} %, 1 sample {share[1]:.2f} %, 2 {share[2]:.2f} %, 3 or more "
            f"{share[3]:.2f} %, no command {100.0 * d.none / d.samples:.2f} %; "
            f"{d.deadline_misses} deadline misses",
            f"    released late: median {late.median_us:.1f} us, p99 {late.p99_us:.1f} us, "
            f"max {late.max_us:.1f} us (at sample {late.worst_sample})",
        ]
    return out
