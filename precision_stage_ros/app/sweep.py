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
import os
import shlex
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from ..errors import ConfigError, OutputError, PipelineError
from ..io.files import open_output, replaced_whole
from ..io.progress import ProgressLine, bar
from ..params.config import Scenario, load_scenario, parse_overrides
from ..params.modes import ControlMode
from .forked import usable_cpus

if TYPE_CHECKING:  # numpy's: imported when a sweep runs (simulate's start-up has no numpy)
    from ..analysis.acceptance import Options, Spec
    from ..analysis.sweep import Chunk, Job, Row, SweepResult
    from ..params.sweep import Target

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
    jobs: list[Job]
    spec: Spec | None
    options: Options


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
    from ..analysis.sweep import Job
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
    jobs: list[Job] = []
    # Reference conditioning (model/conditioning.py): the base, and each scenario whose
    # varied values can change the reference's figures or its limits.
    allow = bool(args.allow_infeasible_reference)
    infeasible = _conditioned(base, {}, allow)
    conditioned = any(_conditions(t.node, t.name) for t in targets.values())
    # Planning is about 0.1 ms a scenario (measured 2026-12-21): a million take two
    # minutes, which a user must see going (--progress, or a terminal).
    tell = len(points) >= PLANNING_NOTE and (args.progress or sys.stderr.isatty())
    step = max(1, len(points) // 10)
    for pair, point in enumerate(points):
        if tell and pair % step == 0:
            print(f"sweep: planning {pair}/{len(points)} scenarios", file=sys.stderr, flush=True)
        scenario = apply_point(base, point, targets)
        if conditioned:
            infeasible += _conditioned(scenario, point, allow)
        for mode in modes:
            run = scenario.with_mode(ControlMode(mode))
            jobs.append(Job(len(jobs), pair, mode, run.stage, run.controller))
    if infeasible:
        print(
            f"warning: {infeasible} scenario(s) break the reference's limits or the force "
            "budget (--allow-infeasible-reference)",
            file=sys.stderr,
        )
    spec = read_spec(args.spec) if args.spec else None
    options = spec.options if spec is not None else Options()
    if spec is not None:
        check_lines_exist(spec, scenario_metrics(base.stage, base.controller))
    return Plan(base, targets, points, kind, modes, jobs, spec, options)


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


def _warm(chunk_list: Sequence[Chunk]) -> None:
    """Compile each structure's kernel here, before workers are forked (they inherit it)."""
    from ..evaluate.batch import kernel, kernel_structures, needs_compile, numba_available
    from ..evaluate.kernel_cache import cache_directory

    if not numba_available():
        return
    seen = set()
    for chunk in chunk_list:
        jobs = [(job.stage, job.controller) for job in chunk.jobs]
        for structure in kernel_structures(jobs, chunk.shared):
            if structure not in seen:
                seen.add(structure)
                if needs_compile(structure):
                    # A cold start: said, once per structure (a warm one says nothing).
                    print(
                        "sweep: compiling the batch kernel (once: numba keeps it in "
                        f"{cache_directory()} for the next sweep)",
                        file=sys.stderr,
                        flush=True,
                    )
                kernel(structure)


def _quiet_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    # A worker is forked with the parent's handlers, which turn SIGTERM into an
    # exception (cli.signals_end_the_run); the pool stops its workers with SIGTERM, and
    # a worker that caught it would never end (seen: the sweep hung after Ctrl-C).
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_DFL)


def run_local(
    chunk_list: Sequence[Chunk], workers: int, on_rows: Callable[[list[Row]], None]
) -> None:
    from ..analysis.sweep import run_chunk

    _warm(chunk_list)
    if workers <= 1 or len(chunk_list) < 2 or not hasattr(os, "fork"):
        for chunk in chunk_list:
            on_rows(run_chunk(chunk))
        return
    import multiprocessing

    pool = multiprocessing.get_context("fork").Pool(
        min(workers, len(chunk_list)), initializer=_quiet_worker
    )
    try:
        for rows in pool.imap_unordered(run_chunk, chunk_list):
            on_rows(rows)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


def connect(address: str) -> Any:
    """A Dask client of the scheduler at ``address``, or a PipelineError saying why not."""
    try:
        from distributed import Client
    except ImportError:
        raise PipelineError(
            "--scheduler needs Dask distributed, which is not installed here: "
            "pip install 'dask[distributed]' (the package's cluster extra)"
        ) from None
    _probe(address)
    try:
        return Client(address, timeout="5s", set_as_default=False)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        raise PipelineError(f"--scheduler {address}: cannot reach the scheduler ({exc})") from None


DASK_SCHEDULER_PORT = 8786


def _probe(address: str) -> None:
    """PipelineError unless something listens at a tcp:// ``address``. A Client whose
    connection fails is left half made, and its ``__del__`` then printed a TimeoutError
    traceback at exit after the error line (issue 25, R6); a plain socket leaves
    nothing behind."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme != "tcp":
        return  # another transport (tls://, inproc://): the Client says what is wrong
    try:
        host, port = parts.hostname, parts.port or DASK_SCHEDULER_PORT
    except ValueError as exc:
        raise PipelineError(f"--scheduler {address}: not an address ({exc})") from None
    if not host:
        raise PipelineError(f"--scheduler {address}: no host in the address")
    try:
        socket.create_connection((host, port), timeout=5.0).close()
    except OSError as exc:
        raise PipelineError(
            f"--scheduler {address}: cannot reach the scheduler at {host}:{port} "
            f"({exc.strerror or exc})"
        ) from None


def run_dask(
    client: Any, chunk_list: Sequence[Chunk], on_rows: Callable[[list[Row]], None]
) -> None:
    from distributed import as_completed

    from ..analysis.sweep import run_chunk

    futures = client.map(run_chunk, chunk_list, pure=False)
    try:
        for future in as_completed(futures, loop=client.loop):  # type: ignore[no-untyped-call]
            on_rows(future.result())
    except BaseException:
        client.cancel(futures)
        raise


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

        with replaced_whole(out / "scenarios.parquet", "Parquet table") as target:
            pq.write_table(pa.table(table_columns(result)), target)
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


def sweep(args: argparse.Namespace, plan: Plan, out: Path) -> int:
    from ..analysis.sweep import SweepResult, chunks, format_summary, summarise

    workers = args.workers if args.workers is not None else usable_cpus()
    if workers < 1:
        raise ConfigError(f"--workers: {workers} must be at least 1")
    client = connect(args.scheduler) if args.scheduler else None
    result = SweepResult(
        labels=tuple(plan.targets),
        points=plan.points,
        modes=plan.modes,
        kind=plan.kind,
        expected=len(plan.jobs),
        spec=plan.spec,
    )
    progress = Progress(len(plan.jobs), always=args.progress)

    def on_rows(rows: list[Row]) -> None:
        result.rows.extend(rows)
        progress.advance(len(rows))

    from .commands.common import Terminated, signals_end_the_run

    chunk_list = chunks(plan.jobs, plan.options)
    code = 0
    try:
        # SIGTERM (and SIGHUP) as Ctrl-C: the workers are stopped and the rows finished
        # are written, marked (before, SIGTERM lost every row, exit 143).
        with signals_end_the_run():
            if client is not None:
                run_dask(client, chunk_list, on_rows)
            else:
                run_local(chunk_list, workers, on_rows)
    except (KeyboardInterrupt, Terminated) as exc:
        result.interrupted = True
        code = 128 + exc.signum if isinstance(exc, Terminated) else 130
        progress.progress.end()
    finally:
        if client is not None:
            client.close()
    summary = summarise(result, reproduce_command(plan, args))
    notes = write_outputs(out, result, summary, plot=not args.no_plot)
    if args.json:
        from .commands.common import print_json

        print_json(summary)
    else:
        print(format_summary(summary))
        print(f"  written to {out}/: {', '.join(n for n in OUTPUTS if (out / n).exists())}")
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    if result.interrupted:
        print("error: interrupted; the rows finished are kept", file=sys.stderr)
    return code
