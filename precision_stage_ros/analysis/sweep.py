"""A sweep's work and its results: scenarios in chunks through the batch loop, the
acceptance figures of each, the table and the summary.

The work is cut into :class:`Chunk` s that :func:`run_chunk` evaluates wherever
it is sent (this process, a forked worker, a Dask worker): it needs only the
chunk. Each scenario of the sweep is a point (the varied values) in one mode;
both modes of a point share its ``pair`` number, so the adaptive improvement is
measured scenario by scenario.
"""

from __future__ import annotations

import csv
import math
from array import array
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..evaluate.batch import sample_times, shared_columns, simulate_batch
from ..io.files import open_output
from ..params.values import ControllerParams, StageParams
from .acceptance import FIXED_METRICS, Options, Spec, judge
from .proportion import Share

CHUNK_SCENARIOS = 32
"""Scenarios per chunk: about 0.2 s of work for the 2 s benchmark, small enough to
balance two workers and to show progress, large enough that sending one costs
nothing beside it."""
CHUNK_BYTES = 512 << 20
"""The most a chunk's runs hold at once: the batch keeps each run's signals whole (the
error, force, measured and true position, reference and saturation flag, and the true
error made from them: BYTES_PER_SAMPLE a sample). 32 runs of 10 minutes at 10 kHz would
need 9.4 GB per worker; a chunk of long runs is made smaller instead (chunk_runs)."""
BYTES_PER_SAMPLE = 6 * 8 + 1


def chunk_runs(samples: int) -> int:
    """How many runs of ``samples`` samples one chunk takes: CHUNK_SCENARIOS, or as many
    as fit CHUNK_BYTES (one at least)."""
    fit = CHUNK_BYTES // (BYTES_PER_SAMPLE * max(1, samples))
    return max(1, min(CHUNK_SCENARIOS, fit))


PERCENTILES = (5, 50, 95)


@dataclass(frozen=True)
class Job:
    index: int
    pair: int
    mode: str
    stage: StageParams
    controller: ControllerParams


@dataclass(frozen=True)
class Chunk:
    jobs: tuple[Job, ...]
    options: Options
    shared: frozenset[str] | None = None
    """The columns whose terms each batch may compute once (``batch.shared_columns``
    of the sweep's first chunk: every chunk runs the same kernel)."""


class Figures(Mapping[str, float]):
    """A run's figures, compact: the names (and their index) shared by every run that has
    them, the values packed doubles: a third of a dict of Python floats (20 figures: 328
    B against 944 B), which made the rows of a 100,000-scenario Monte Carlo most of the
    sweep's memory (650 MB in all on 2 local workers, 2026-12-22)."""

    __slots__ = ("_index", "_values")
    _SHARED: dict[tuple[str, ...], dict[str, int]] = {}

    def __init__(self, figures: Mapping[str, float]):
        self._index = self._shared(tuple(figures))
        self._values = array("d", (float(v) for v in figures.values()))

    @classmethod
    def _shared(cls, names: tuple[str, ...]) -> dict[str, int]:
        index = cls._SHARED.get(names)
        if index is None:
            index = cls._SHARED[names] = {name: i for i, name in enumerate(names)}
        return index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def __iter__(self) -> Iterator[str]:
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def __reduce__(self) -> tuple[Any, ...]:
        # Sent from a worker: the names are shared again where the row lands.
        return (_figures, (tuple(self._index), self._values.tobytes()))


def _figures(names: tuple[str, ...], packed: bytes) -> Figures:
    out = Figures.__new__(Figures)
    out._index = Figures._shared(names)
    out._values = array("d")
    out._values.frombytes(packed)
    return out


@dataclass(frozen=True, slots=True)
class Row:
    index: int
    pair: int
    mode: str
    figures: Mapping[str, float]
    supervised: bool
    diverged: bool = False
    """The run left the floating-point range: every figure NaN, every criterion failed."""


def run_chunk(chunk: Chunk) -> list[Row]:
    """Every job of the chunk through the batch loop, and its acceptance figures."""
    from .acceptance import run_figures

    results = simulate_batch(
        [(job.stage, job.controller) for job in chunk.jobs], shared=chunk.shared
    )
    rows = []
    for job, result in zip(chunk.jobs, results):
        figures = run_figures(
            time_s=sample_times(job.stage),
            error_m=result.error_m,
            force_n=result.force_n,
            saturated=result.saturated,
            measured_m=result.measured_m,
            true_error_m=result.true_error_m,
            final_estimates=result.final_estimates,
            stage=job.stage,
            ctrl=job.controller,
            options=chunk.options,
        )
        if result.diverged:
            figures = {name: math.nan for name in figures}
        rows.append(
            Row(
                job.index,
                job.pair,
                job.mode,
                Figures(figures),
                result.supervised,
                result.diverged,
            )
        )
    return rows


SHARED_PROBES = 64
"""How many of a sweep's runs, spread over the whole sweep (as a grid's outer values
are), judge which columns it shares."""


def shared_hint(probes: Sequence[Job]) -> frozenset[str]:
    """The columns the sweep's scenarios agree on (judged on ``probes``): shared by every
    chunk, the last and smallest too, whose own agreement would ask for a kernel of its
    own. A chunk whose rows disagree after all computes those terms per scenario
    (batch._group checks): a hint, never trusted."""
    return shared_columns([(job.stage, job.controller) for job in probes])


class FailingTally:
    """Per mode, the runs so far and those failing the spec (--until-ci's stop)."""

    def __init__(self, modes: Sequence[str]):
        self.failing = dict.fromkeys(modes, 0)
        self.runs = dict.fromkeys(modes, 0)

    def add(self, result: SweepResult, rows: Sequence[Row]) -> None:
        for row in rows:
            self.runs[row.mode] += 1
            self.failing[row.mode] += bool(result.verdicts(row))

    def widths(self) -> dict[str, float]:
        """Each mode's 95 % interval width of the share failing (NaN: no runs yet)."""
        out = {}
        for mode, runs in self.runs.items():
            low, high = Share(self.failing[mode], runs).interval()
            out[mode] = high - low
        return out

    def narrower_than(self, width: float) -> bool:
        return all(w < width for w in self.widths().values())


@dataclass
class SweepResult:
    """The rows a sweep finished (all of them unless it was interrupted)."""

    labels: tuple[str, ...]
    """The varied parameters, by target label."""
    points: list[dict[str, Any]]
    """Per pair, its varied values."""
    modes: tuple[str, ...]
    kind: str
    """``grid`` or ``monte carlo``."""
    rows: list[Row] = field(default_factory=list)
    expected: int = 0
    spec: Spec | None = None
    interrupted: bool = False

    def sorted_rows(self) -> list[Row]:
        return sorted(self.rows, key=lambda r: r.index)

    def metrics(self) -> list[str]:
        names: list[str] = []
        for row in self.rows:
            names += [k for k in row.figures if k not in names]
        order = list(FIXED_METRICS)
        return sorted(names, key=lambda n: (order.index(n) if n in order else len(order), n))

    def verdicts(self, row: Row) -> list[str] | None:
        """The criteria the row fails (empty: it passes); None without a spec."""
        if self.spec is None:
            return None
        failed = [v.metric for v in judge(self.spec, row.figures) if not v.passed]
        return ["diverged", *failed] if row.diverged else failed

    def column(self, mode: str, metric: str) -> np.ndarray:
        """Per pair (in pair order), the metric of that pair's run in ``mode``
        (NaN for a pair whose run did not finish)."""
        out = np.full(len(self.points), math.nan)
        for row in self.rows:
            if row.mode == mode:
                out[row.pair] = row.figures.get(metric, math.nan)
        return out


def write_table_csv(path: Path, result: SweepResult) -> None:
    metrics = result.metrics()
    with open_output(path, "sweep table") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "index",
                "pair",
                "mode",
                *result.labels,
                *metrics,
                "supervised",
                "diverged",
                "passed",
                "failed",
                "sweep_interrupted",
            ]
        )
        for row in result.sorted_rows():
            failed = result.verdicts(row)
            writer.writerow(
                [
                    row.index,
                    row.pair,
                    row.mode,
                    *(_cell(result.points[row.pair][label]) for label in result.labels),
                    *(repr(row.figures.get(m, math.nan)) for m in metrics),
                    int(row.supervised),
                    int(row.diverged),
                    "" if failed is None else int(not failed),
                    "" if failed is None else " ".join(failed),
                    # On every row: a table read alone says that it is not the whole sweep.
                    int(result.interrupted),
                ]
            )


def _cell(value: object) -> object:
    return repr(value) if isinstance(value, float) else value


def table_columns(
    result: SweepResult, rows: Sequence[Row] | None = None, metrics: Sequence[str] | None = None
) -> dict[str, list[Any]]:
    """The table as columns (for Parquet): of ``rows`` (default: all, in index order)."""
    metrics = result.metrics() if metrics is None else metrics
    rows = result.sorted_rows() if rows is None else rows
    columns: dict[str, list[Any]] = {
        "index": [r.index for r in rows],
        "pair": [r.pair for r in rows],
        "mode": [r.mode for r in rows],
    }
    for label in result.labels:
        columns[label] = [result.points[r.pair][label] for r in rows]
    for m in metrics:
        columns[m] = [r.figures.get(m, math.nan) for r in rows]
    columns["supervised"] = [r.supervised for r in rows]
    columns["diverged"] = [r.diverged for r in rows]
    if result.spec is not None:
        columns["passed"] = [not result.verdicts(r) for r in rows]
    columns["sweep_interrupted"] = [result.interrupted for r in rows]
    return columns


def summarise(result: SweepResult, reproduce: Callable[[Row], str]) -> dict[str, Any]:
    """Percentiles per mode and metric, the worst case (the largest RMS error) with
    its parameters and the command that re-runs it (``reproduce``: per row index),
    the share passing the spec, and the adaptive improvement per pair."""
    summary: dict[str, Any] = {
        "kind": result.kind,
        "varied": list(result.labels),
        "scenarios": result.expected,
        "finished": len(result.rows),
        "interrupted": result.interrupted,
        "supervised": sum(r.supervised for r in result.rows),
        "diverged": sum(r.diverged for r in result.rows),
        "modes": {},
    }
    if result.spec is not None:
        summary["spec"] = result.spec.source
    for mode in result.modes:
        rows = [r for r in result.rows if r.mode == mode]
        if not rows:
            continue
        per_metric = {}
        for metric in result.metrics():
            values = np.array([r.figures.get(metric, math.nan) for r in rows])
            finite = values[np.isfinite(values)]
            per_metric[metric] = {
                **{
                    f"p{p}": float(np.percentile(finite, p)) if finite.size else math.nan
                    for p in PERCENTILES
                },
                "max": float(finite.max()) if finite.size else math.nan,
                "not_finite": int(values.size - finite.size),
            }
        worst = max(rows, key=lambda r: _nan_last(r.figures["rms_error_um"]))
        entry: dict[str, Any] = {
            "runs": len(rows),
            "metrics": per_metric,
            "worst": {
                "by": "rms_error_um",
                "index": worst.index,
                "parameters": result.points[worst.pair],
                "figures": dict(worst.figures),
                "command": reproduce(worst),
            },
        }
        if result.spec is not None:
            failed = [result.verdicts(r) or [] for r in rows]
            passed = sum(not f for f in failed)
            entry["passing"] = passed / len(rows)
            entry["passed"] = passed
            # The share failing, with its 95 % interval: overall, and per criterion (a
            # diverged run fails every one).
            entry["failing"] = Share(len(rows) - passed, len(rows)).as_dict()
            entry["criteria"] = {
                name: Share(sum(name in f or "diverged" in f for f in failed), len(rows)).as_dict()
                for name in result.spec.limits
            }
        summary["modes"][mode] = entry
    improvement = adaptive_improvement(result)
    if improvement.size:
        summary["adaptive_improvement_percent"] = {
            **{f"p{p}": float(np.percentile(improvement, p)) for p in PERCENTILES},
            "min": float(improvement.min()),
            "pairs": int(improvement.size),
            "share_improved": float(np.mean(improvement > 0.0)),
        }
    return summary


def _share_text(share: Mapping[str, Any]) -> str:
    return Share(int(share["count"]), int(share["runs"])).describe()


def _nan_last(value: float) -> float:
    # A run with no figure (NaN: nothing settled, a fault) is the worst of all.
    return math.inf if math.isnan(value) else value


def adaptive_improvement(result: SweepResult) -> np.ndarray:
    """Per pair with both runs finished: 100 (1 − RMS adaptive / RMS fixed), in %."""
    if not {"fixed", "adaptive"} <= set(result.modes):
        return np.zeros(0)
    fixed = result.column("fixed", "rms_error_um")
    adaptive = result.column("adaptive", "rms_error_um")
    both = np.isfinite(fixed) & np.isfinite(adaptive) & (fixed > 0)
    return np.asarray(100.0 * (1.0 - adaptive[both] / fixed[both]))


def format_summary(summary: Mapping[str, Any]) -> str:
    out = [
        f"sweep ({summary['kind']}, varied: {', '.join(summary['varied'])}): "
        f"{summary['finished']} of {summary['scenarios']} runs"
        + (" (interrupted: the rows finished are kept)" if summary["interrupted"] else "")
    ]
    for mode, entry in summary["modes"].items():
        m = entry["metrics"]
        line = (
            f"  {mode:>8s}: RMS error p50 {m['rms_error_um']['p50']:8.3f} um, p95 "
            f"{m['rms_error_um']['p95']:8.3f} um, max {m['rms_error_um']['max']:8.3f} um; "
            f"max |u| p95 {m['max_force_n']['p95']:.3f} N"
        )
        if "passing" in entry:
            line += f"; passing {entry['passed']}/{entry['runs']} ({100 * entry['passing']:.1f} %)"
        out.append(line)
        if "criteria" in entry:
            out.append(f"            failing any criterion: {_share_text(entry['failing'])}")
            for name, share in entry["criteria"].items():
                out.append(f"              {name:<26s} {_share_text(share)}")
        worst = entry["worst"]
        shown = ", ".join(f"{k}={v!r}" for k, v in worst["parameters"].items())
        out.append(f"            worst: RMS {worst['figures']['rms_error_um']:.3f} um at {shown}")
        if worst["command"]:
            out.append(f"            re-run: {worst['command']}")
    until = summary.get("until_ci")
    if until:
        widths = ", ".join(f"{mode} {100 * w:.2f} %" for mode, w in until["widths"].items())
        if until["reached"]:
            out.append(
                f"  --until-ci {until['width']:g}: every interval narrower after "
                f"{until['scenarios']} of at most {until['max_scenarios']} scenarios "
                f"(widths: {widths})"
            )
        else:
            out.append(
                f"  WARNING: --until-ci {until['width']:g} not reached: "
                f"{until['scenarios']} scenarios (the most --samples allows, or stopped) "
                f"leave intervals {widths} wide; the shares above are that uncertain"
            )
    imp = summary.get("adaptive_improvement_percent")
    if imp:
        out.append(
            f"  adaptive vs fixed, per scenario: RMS improvement p5 {imp['p5']:.1f} %, "
            f"p50 {imp['p50']:.1f} %, p95 {imp['p95']:.1f} %, worst {imp['min']:.1f} %; "
            f"better in {100 * imp['share_improved']:.1f} % of {imp['pairs']}"
        )
    if summary["supervised"]:
        out.append(
            f"  note: {summary['supervised']} run(s) needed the safety supervisor "
            "(run by simulate's objects)"
        )
    if summary["diverged"]:
        out.append(
            f"  WARNING: {summary['diverged']} run(s) diverged (the loop is unstable there): "
            "marked 'diverged' in the table, every figure NaN, every criterion failed"
        )
    return "\n".join(out)
