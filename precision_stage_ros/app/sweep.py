"""``precision-stage sweep``: the plan, where the work runs, progress and outputs.

The plan (every scenario, the spec, the outputs' place) is checked whole before
any work starts. The chunks (:mod:`..analysis.sweep`) then run in this process,
on ``--workers`` forked processes (the default: one per usable core), or on a
Dask distributed cluster (``--scheduler ADDRESS``). Forked workers inherit the
batch kernels compiled here first; a Dask worker compiles its own once. A chunk's
figures do not depend on where it ran, so a cluster gives the local run's
results bit for bit.

Ctrl-C stops the workers and keeps the rows finished: the table and the summary
are written with them and say the sweep was interrupted (exit 130; SIGTERM and SIGHUP
likewise, exit 143 and 129).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import shlex
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from ..errors import ConfigError, OutputError
from ..io.files import open_output, replaced_whole
from ..io.progress import ProgressLine, bar
from ..params.config import Scenario, load_scenario, parse_overrides
from ..params.modes import ControlMode
from .forked import usable_cpus
from .sweep_workers import LocalRunner, connect, run_dask

if TYPE_CHECKING:  # numpy's: imported when a sweep runs (simulate's start-up has no numpy)
    from ..analysis.acceptance import Options, Spec
    from ..analysis.sweep import Chunk, Job, Row, SweepResult
    from ..params.sweep import Target

PARQUET_ROWS = 16_384
OUTPUTS = ("scenarios.csv", "scenarios.parquet", "summary.json", "sweep.png")
LOCK_NAME = ".sweep.lock"
"""Held (flock) by the sweep writing to the directory, for as long as it runs."""


@dataclass
class Plan:
    base: Scenario
    targets: dict[str, Target]
    points: list[dict[str, Any]]
    kind: str
    modes: tuple[str, ...]
    spec: Spec | None
    options: Options
    until_ci: float | None = None
    """--until-ci: stop once every mode's share failing has a 95 % interval this narrow."""
    longest_samples: int = 0
    """The samples of the sweep's longest run (how many runs a chunk can hold)."""

    @property
    def runs(self) -> int:
        return len(self.points) * len(self.modes)

    def jobs(self, pairs: range) -> list[Job]:
        """The runs of these points, made when they are about to run (a million
        scenarios' parameters held at once would take gigabytes)."""
        from ..analysis.sweep import Job
        from ..params.sweep import apply_point

        out = []
        for pair in pairs:
            scenario = apply_point(self.base, self.points[pair], self.targets)
            for m, mode in enumerate(self.modes):
                run = scenario.with_mode(ControlMode(mode))
                index = pair * len(self.modes) + m
                out.append(Job(index, pair, mode, run.stage, run.controller))
        return out


PLANNING_NOTE = 100_000
CONDITIONING = {
    "controller": (
        "reference_",
        "lower_bounds",
        "upper_bounds",
        "force_limit_n",
        "max_",
        "travel_",
        "sample_rate_hz",
    ),
    "stage": ("duration_s", "sample_rate_hz"),
}


def _conditions(node: str, name: str) -> bool:
    """Whether a parameter can change the reference's figures, its limits or its budget."""
    return any(name.startswith(prefix) for prefix in CONDITIONING.get(node, ()))


def _conditioned(scenario: Scenario, point: dict[str, Any], allow: bool) -> int:
    """1 when the scenario breaks its reference's limits (and ``allow``), 0 when not; a
    ConfigError naming the scenario when it breaks them and not ``allow``."""
    from ..model.conditioning import check_reference

    try:
        _figures, found = check_reference(scenario.stage, scenario.controller, allow=allow)
    except ConfigError as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in point.items())
        raise ConfigError(f"the scenario {shown}: {exc}" if shown else str(exc)) from None
    return 1 if found else 0


def build_plan(args: argparse.Namespace) -> Plan:
    from ..analysis.acceptance import Options, check_lines_exist, read_spec, scenario_metrics
    from ..params.sweep import (
        apply_point,
        grid_points,
        monte_carlo_points,
        parse_distribution,
        parse_vary,
    )

    base = load_scenario(args.params_file, overrides=parse_overrides(args.set))
    if args.vary and args.distribution:
        raise ConfigError("a sweep is a grid (--vary) or Monte Carlo (--distribution), not both")
    if not args.vary and not args.distribution:
        raise ConfigError("an empty sweep: give --vary NODE.NAME=... or --distribution ...")
    if args.vary:
        if args.samples is not None:
            raise ConfigError("--samples is for Monte Carlo (--distribution), not a grid")
        axes = [parse_vary(item, base) for item in args.vary]
        points, kind = grid_points(axes), "grid"
        targets = {axis.target.label: axis.target for axis in axes}
    else:
        distributions = [parse_distribution(item, base) for item in args.distribution]
        samples = 1000 if args.samples is None else args.samples
        points = monte_carlo_points(distributions, samples, args.seed, base)
        kind = "monte carlo"
        targets = {d.target.label: d.target for d in distributions}
    modes = ("fixed", "adaptive") if args.mode == "both" else (args.mode,)
    spec = read_spec(args.spec) if args.spec else None
    until_ci = _until_ci(args, spec)
    # Reference conditioning (model/conditioning.py): the base, and each scenario whose
    # varied values can change the reference's figures or its limits. Every point is
    # made once here, so that a bad one is refused before any work starts.
    allow = bool(args.allow_infeasible_reference)
    infeasible = _conditioned(base, {}, allow)
    conditioned = any(_conditions(t.node, t.name) for t in targets.values())
    # Planning is about 0.1 ms a scenario (measured 2026-12-21): a million take two
    # minutes, which a user must see going (--progress, or a terminal).
    tell = len(points) >= PLANNING_NOTE and (args.progress or sys.stderr.isatty())
    step = max(1, len(points) // 10)
    longest = base.stage.samples
    for pair, point in enumerate(points):
        if tell and pair % step == 0:
            print(f"sweep: planning {pair}/{len(points)} scenarios", file=sys.stderr, flush=True)
        scenario = apply_point(base, point, targets)
        longest = max(longest, scenario.stage.samples)
        if conditioned:
            infeasible += _conditioned(scenario, point, allow)
    if infeasible:
        print(
            f"warning: {infeasible} scenario(s) break the reference's limits or the force "
            "budget (--allow-infeasible-reference)",
            file=sys.stderr,
        )
    options = spec.options if spec is not None else Options()
    if spec is not None:
        check_lines_exist(spec, scenario_metrics(base.stage, base.controller))
    return Plan(base, targets, points, kind, modes, spec, options, until_ci, longest)


def _until_ci(args: argparse.Namespace, spec: Spec | None) -> float | None:
    """--until-ci's width, checked: a ConfigError naming what is wrong."""
    width = getattr(args, "until_ci", None)
    if width is None:
        return None
    if spec is None:
        raise ConfigError(
            f"--until-ci {width:g}: needs --spec F.yaml (the share failing it is what narrows)"
        )
    if args.vary:
        raise ConfigError(
            f"--until-ci {width:g}: is for Monte Carlo (--distribution); a grid has its size"
        )
    if not (0.0 < width < 1.0):
        raise ConfigError(
            f"--until-ci {width:g}: the interval's width is a share, between 0 and 1 "
            "(exclusive); e.g. 0.02 for ±1 %"
        )
    return float(width)


def reproduce_command(plan: Plan, args: argparse.Namespace) -> Callable[[Row], str]:
    from ..params.sweep import set_arguments

    def command(row: Row) -> str:
        words = ["precision-stage", "simulate"]
        if args.params_file:
            words += ["--params-file", args.params_file]
        words += ["--mode", row.mode]
        for item in [*args.set, *set_arguments(plan.points[row.pair], plan.base, plan.targets)]:
            words += ["--set", item]
        return shlex.join(words)

    return command


class Progress:
    """Runs done, rate and ETA on stderr (io/progress.py: in place on a terminal; off
    one silent, a CI log getting the summary only, unless ``always``)."""

    def __init__(self, total: int, stream: Any = None, *, always: bool = False):
        self.total = total
        self.done = 0
        self.start = time.monotonic()
        self.progress = ProgressLine(stream, off_terminal="every" if always else "none")
        """always (--progress): a line per chunk even when stderr is not a terminal."""

    def line(self) -> str:
        elapsed = time.monotonic() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        share = self.done / self.total if self.total else 0.0
        return (
            f"sweep {bar(share)} {self.done}/{self.total} runs, {rate:.0f} runs/s, ETA {eta:.0f} s"
        )

    def advance(self, count: int) -> None:
        self.done += count
        self.progress.show(self.line(), self.done / self.total if self.total else 1.0)


def check_outputs(out: Path, overwrite: bool) -> IO[bytes]:
    """Make ``out`` and take its lock for the sweep (returned: held until closed); an
    OutputError when another running sweep holds it, or when it holds outputs and
    ``overwrite`` is not given."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {str(out)!r} is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = (out / LOCK_NAME).open("ab")
    except OSError as exc:
        raise OutputError(f"cannot make --out {str(out)!r}: {exc.strerror}") from None
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        # Two sweeps on one --out both said "written to", and one result was gone.
        raise OutputError(
            f"--out {str(out)!r} is in use by another running sweep; wait for it, or "
            "choose another directory"
        ) from None
    existing = [name for name in OUTPUTS if (out / name).exists()]
    if existing and not overwrite:
        lock.close()
        raise OutputError(
            f"--out {str(out)!r} already holds {', '.join(existing)}; choose another "
            "directory, or pass --overwrite to replace them"
        )
    return lock


def write_outputs(out: Path, result: SweepResult, summary: dict[str, Any], plot: bool) -> list[str]:
    """The table (CSV, and Parquet where pyarrow is), the summary, the plot; returns
    notes on what was not written and why."""
    from ..analysis.sweep import table_columns, write_table_csv
    from .commands.common import importable, json_safe

    notes = []
    # --overwrite replaces every output: one this sweep does not write (a plot with
    # --no-plot, the Parquet without pyarrow) must not stay beside the new table as if
    # it were this sweep's (it was listed under "written to").
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)
    write_table_csv(out / "scenarios.csv", result)
    if importable("pyarrow"):
        import pyarrow as pa
        import pyarrow.parquet as pq

        # In row groups of PARQUET_ROWS: the table is never held whole as columns (a
        # 100,000-scenario Monte Carlo's 200,000 rows as Python lists took 100s of MB).
        rows, metrics = result.sorted_rows(), result.metrics()
        with replaced_whole(out / "scenarios.parquet", "Parquet table") as target:
            writer = None
            for start in range(0, max(1, len(rows)), PARQUET_ROWS):
                table = pa.table(table_columns(result, rows[start : start + PARQUET_ROWS], metrics))
                if writer is None:
                    writer = pq.ParquetWriter(target, table.schema)
                writer.write_table(table.cast(writer.schema))
            if writer is not None:
                writer.close()
    else:
        notes.append("no Parquet table: pyarrow is not installed (pip install pyarrow)")
    text = json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"
    with open_output(out / "summary.json", "sweep summary") as handle:
        handle.write(text)
    if plot and result.rows:
        if importable("matplotlib"):
            from ..analysis.render import plot_sweep

            plot_sweep(out / "sweep.png", result)
        else:
            notes.append("no plot: matplotlib is not installed (pip install matplotlib)")
    return notes


ROUND_CHUNKS = 128
"""Chunks made and sent per round: 4,096 runs, their parameters a few tens of MB; a
million-scenario sweep never holds all of its runs' parameters at once."""
FIRST_ROUND_CHUNKS = 8
"""--until-ci's first round (256 runs); each next is twice the last, up to ROUND_CHUNKS:
the interval is looked at after each, so a sweep that narrows early stops early."""


def per_chunk(plan: Plan) -> int:
    """Points per chunk (``chunk_runs`` runs of the longest, both modes of a point in
    one chunk)."""
    from ..analysis.sweep import chunk_runs

    return max(1, chunk_runs(plan.longest_samples) // len(plan.modes))


def _round_chunks(plan: Plan, growing: bool) -> Iterator[tuple[range, list[Chunk]]]:
    """The sweep's points a round at a time, with the chunks of their runs."""
    from ..analysis.sweep import SHARED_PROBES, Chunk, shared_hint

    pairs, step = len(plan.points), per_chunk(plan)
    shared = shared_hint(plan.jobs(range(0, pairs, max(1, pairs // SHARED_PROBES))))
    start, chunks = 0, FIRST_ROUND_CHUNKS if growing else ROUND_CHUNKS
    while start < pairs:
        stop = min(pairs, start + chunks * step)
        yield (
            range(start, stop),
            [
                Chunk(tuple(plan.jobs(range(a, min(a + step, stop)))), plan.options, shared)
                for a in range(start, stop, step)
            ],
        )
        start, chunks = stop, min(ROUND_CHUNKS, 2 * chunks)


def sweep(args: argparse.Namespace, plan: Plan, out: Path) -> int:
    from ..analysis.sweep import FailingTally, SweepResult, summarise

    workers = args.workers if args.workers is not None else usable_cpus()
    if workers < 1:
        raise ConfigError(f"--workers: {workers} must be at least 1")
    client = connect(args.scheduler) if args.scheduler else None
    result = SweepResult(
        labels=tuple(plan.targets),
        points=plan.points,
        modes=plan.modes,
        kind=plan.kind,
        expected=plan.runs,
        spec=plan.spec,
    )
    progress = Progress(plan.runs, always=args.progress)
    tally = FailingTally(plan.modes) if plan.until_ci is not None else None

    def on_rows(rows: list[Row]) -> None:
        result.rows.extend(rows)
        progress.advance(len(rows))
        if tally is not None:
            tally.add(result, rows)

    from .commands.common import Terminated, signals_end_the_run

    pairs = len(plan.points)
    runner = None if client is not None else LocalRunner(min(workers, -(-pairs // per_chunk(plan))))
    code = 0
    done = 0
    try:
        # SIGTERM (and SIGHUP) as Ctrl-C: the workers are stopped and the rows finished
        # are written, marked (before, SIGTERM lost every row, exit 143).
        with signals_end_the_run():
            for part, chunk_list in _round_chunks(plan, tally is not None):
                if runner is not None:
                    runner.run(chunk_list, on_rows)
                else:
                    run_dask(client, chunk_list, on_rows)
                done = part.stop
                if tally is not None and tally.narrower_than(plan.until_ci or 0.0):
                    break
    except (KeyboardInterrupt, Terminated) as exc:
        result.interrupted = True
        code = 128 + exc.signum if isinstance(exc, Terminated) else 130
        progress.progress.end()
    finally:
        if runner is not None:
            runner.close(interrupted=result.interrupted)
        if client is not None:
            client.close()
    if tally is not None and not result.interrupted:
        # The sweep is the points it ran: a table and a summary of those, in full.
        result.points = plan.points[:done]
        result.expected = done * len(plan.modes)
    summary = summarise(result, reproduce_command(plan, args))
    if tally is not None and plan.until_ci is not None:
        summary["until_ci"] = {
            "width": plan.until_ci,
            "reached": tally.narrower_than(plan.until_ci),
            "scenarios": done,
            "max_scenarios": pairs,
            "widths": tally.widths(),
        }
    notes = write_outputs(out, result, summary, plot=not args.no_plot)
    _report(args, out, summary, notes, interrupted=result.interrupted)
    return code


def _report(
    args: argparse.Namespace,
    out: Path,
    summary: dict[str, Any],
    notes: list[str],
    *,
    interrupted: bool,
) -> None:
    from ..analysis.sweep import format_summary

    if args.json:
        from .commands.common import print_json

        print_json(summary)
    else:
        print(format_summary(summary))
        print(f"  written to {out}/: {', '.join(n for n in OUTPUTS if (out / n).exists())}")
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    if interrupted:
        print("error: interrupted; the rows finished are kept", file=sys.stderr)
