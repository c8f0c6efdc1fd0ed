"""The ``precision-stage`` command.

Every sub-command returns an exit code. A user mistake (bad file, bad value)
prints one ``error: ...`` line and exits 2, without a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import faulthandler
import importlib.util
import json
import math
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, DamagedLog, OutputError, PipelineError, PrecisionStageError
from ..evaluate.simulation import SimulationTrace, simulate
from ..io.files import open_output
from ..io.progress import ProgressLine, bar
from ..model.metrics import (
    DEFAULT_SETTLING_TIME_S,
    TrackingMetrics,
    check_settling_time,
    format_metrics_line,
    tracking_metrics,
)
from ..params.config import Scenario, load_scenario, read_params_file
from ..params.modes import ControlMode
from ..params.schema import SCHEMAS, TELEMETRY_BATCH, markdown_table
from .arrayprint import array_str
from .forked import map_forked

if TYPE_CHECKING:
    from ..analysis.figures import RunFigures
    from ..analysis.report import Analysis
    from ..analysis.timing import TimingReport

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
# verify: nothing failed, but a figure could not be measured (not a pass).
EXIT_UNKNOWN = 3

MODE_CHOICES = ("fixed", "adaptive", "both")


def modes_for(choice: str) -> tuple[ControlMode, ...]:
    if choice == "both":
        return (ControlMode.FIXED, ControlMode.ADAPTIVE)
    return (ControlMode(choice),)


def mode_label(mode: ControlMode) -> str:
    return mode.value.capitalize()


def result_dict(
    metrics: TrackingMetrics, names: Sequence[str], final_estimates: Sequence[float]
) -> dict[str, object]:
    """One mode's part of ``--json``; ``benchmark`` and ``analyze`` extend it."""
    out: dict[str, object] = dict(metrics.as_dict())
    out["final_estimates"] = {name: float(v) for name, v in zip(names, final_estimates)}
    return out


def print_table(
    rows: Sequence[tuple[ControlMode, TrackingMetrics]], final_adaptive: Sequence[float] | None
) -> None:
    for mode, metrics in rows:
        print(format_metrics_line(mode_label(mode), metrics))
    if final_adaptive is not None:
        # As the lesson prints it: numpy's array text (written without numpy).
        print("Final adaptive parameter estimate:", array_str(final_adaptive))


def print_figures(rows: Sequence[tuple[ControlMode, RunFigures]]) -> None:
    """The reference table (the measured error, the lesson's definition), its final
    estimate, and under it each run's true error and what the table left out."""
    final = next((f.final_estimates for mode, f in rows if mode is ControlMode.ADAPTIVE), None)
    print_table([(mode, f.metrics) for mode, f in rows], final)
    for mode, f in rows:
        print(f.summary(mode_label(mode)))


# The CSV's columns: signals of the trace (as reprs), then its two flags (0/1).
CSV_SIGNALS = (
    "time_s",
    "reference_m",
    "measured_position_m",
    "true_position_m",
    "true_velocity_m_per_s",
    "error_m",
    "force_n",
    "unsaturated_force_n",
    "sliding_error_m_per_s",
)
CSV_FLAGS = ("saturated", "adaptation_active")


def write_trace_csv(path: Path, traces: Sequence[tuple[ControlMode, SimulationTrace]]) -> None:
    """Long-format CSV: one row per mode and sample."""
    names = traces[0][1].estimate_names
    with open_output(path, "CSV") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ["mode", "sample", *CSV_SIGNALS, *CSV_FLAGS] + [f"estimate_{n}" for n in names]
        )
        for mode, tr in traces:
            assert tr.estimates is not None
            cols = zip(*(getattr(tr, name) for name in CSV_SIGNALS))
            flags = zip(*(getattr(tr, name) for name in CSV_FLAGS))
            for k, (row, (sat, act), est) in enumerate(zip(cols, flags, tr.estimates)):
                writer.writerow(
                    [
                        mode.value,
                        k,
                        *(repr(float(v)) for v in row),
                        int(sat),
                        int(act),
                        *(repr(float(v)) for v in est),
                    ]
                )


def _json_safe(value: object) -> object:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def print_json(document: object) -> None:
    """Standard JSON (what jq and JavaScript read): a value that was not measured
    (NaN) or is infinite is null, never the bare NaN token Python would write."""
    print(json.dumps(_json_safe(document), indent=2, allow_nan=False))


def resolve_settling_time(args: argparse.Namespace, *, last_sample_s: float, source: str) -> float:
    """--settling-time, checked against the run it measures. An explicit value after
    the last sample is a mistake; the default may leave nothing settled (a short or
    cut-off run), and then the user is told so."""
    if args.settling_time is None:
        if last_sample_s < DEFAULT_SETTLING_TIME_S:
            print(
                f"note: {source} ends at {last_sample_s:g} s, before the default settling "
                f"time {DEFAULT_SETTLING_TIME_S:g} s, so RMS and peak error are not measured "
                "(set --settling-time)",
                file=sys.stderr,
            )
        return DEFAULT_SETTLING_TIME_S
    value = float(args.settling_time)
    check_settling_time(value, last_sample_s=last_sample_s, source=source)
    return value


def scenario_settling_time(args: argparse.Namespace, scenario: Scenario) -> float:
    stage = scenario.stage
    return resolve_settling_time(
        args,
        last_sample_s=(stage.samples - 1) * stage.dt_s,
        source=f"the scenario ({stage.duration_s:g} s)",
    )


def given_settling_time(args: argparse.Namespace) -> float:
    """The settling time to analyse a log with, before its length is known."""
    return DEFAULT_SETTLING_TIME_S if args.settling_time is None else float(args.settling_time)


def settling_time_arg(text: str) -> float:
    """argparse type of --settling-time: a finite number of seconds >= 0."""
    try:
        value = float(text)
        check_settling_time(value)
    except (ValueError, PrecisionStageError):
        raise argparse.ArgumentTypeError(
            f"value {text!r} is not a finite number of seconds >= 0"
        ) from None
    return value


def add_settling_time(parser: argparse.ArgumentParser, window: str) -> None:
    parser.add_argument(
        "--settling-time",
        type=settling_time_arg,
        default=None,
        metavar="S",
        help=f"start of the {window} window (default {DEFAULT_SETTLING_TIME_S:g} s)",
    )


# Measured on these machines (2026-12-21): a benchmark log is 321 bytes a sample
# (6.42 MB for 20,000, every topic with timing), and the run about 1 ms a sample of
# wall time as fast as it goes (0.7-1.6 ms over the week, with the machine's load).
LOG_BYTES_PER_SAMPLE = 330
WALL_S_PER_SAMPLE = 1e-3
LONG_RUN_SAMPLES = 200_000


def estimate_the_run(scenario: Scenario, output_dir: Path, *, modes: int) -> None:
    """A long benchmark says first how long it will take and how much it will write,
    and one the disk cannot hold is refused (issue 25: a 2000 s run, 9 h and 7 GB,
    started with no word)."""
    import shutil

    samples = scenario.stage.samples
    if samples < LONG_RUN_SAMPLES:
        return
    size_b = LOG_BYTES_PER_SAMPLE * samples * modes
    wall_s = WALL_S_PER_SAMPLE * samples * modes
    where = output_dir if output_dir.exists() else output_dir.resolve().parent
    while not where.exists():
        where = where.parent
    free_b = shutil.disk_usage(where).free
    if size_b > free_b:
        raise ConfigError(
            f"the run's {modes} log(s) of {samples:,} samples need about {size_b / 1e9:.1f} GB, "
            f"and {where} has {free_b / 1e9:.1f} GB free"
        )
    print(
        f"note: {modes} run(s) of {samples:,} samples: about {wall_s / 3600:.1f} h and "
        f"{size_b / 1e9:.1f} GB of log ({free_b / 1e9:.0f} GB free), at "
        f"{WALL_S_PER_SAMPLE * 1e3:g} ms and {LOG_BYTES_PER_SAMPLE} bytes a sample as "
        "measured here",
        file=sys.stderr,
    )


def condition_reference(scenario: Scenario, args: argparse.Namespace) -> None:
    """The reference checked against its limits and the force budget before a run
    (model/conditioning.py): a violation is one error line, or with
    --allow-infeasible-reference a warning each."""
    from ..model.conditioning import check_reference

    allow = bool(getattr(args, "allow_infeasible_reference", False))
    _figures, found = check_reference(scenario.stage, scenario.controller, allow=allow)
    for violation in found:
        print(f"warning: {violation}", file=sys.stderr)


def add_allow_infeasible(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--allow-infeasible-reference",
        action="store_true",
        help="run a reference that breaks its limits or the force budget (warned, not refused)",
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..params.config import parse_overrides

    scenario: Scenario = load_scenario(args.params_file, overrides=parse_overrides(args.set))
    settling_time_s = scenario_settling_time(args, scenario)
    condition_reference(scenario, args)

    def mcap_target(mode: ControlMode) -> Path:
        target = Path(args.mcap)
        if args.mode == "both":
            target = target.with_name(f"{target.stem}-{mode.value}{target.suffix}")
        return target

    if args.mcap is not None and not args.overwrite:
        for mode in modes_for(args.mode):  # refused before the work, not after it
            if mcap_target(mode).exists():
                raise OutputError(
                    f"log {str(mcap_target(mode))!r} already exists; choose "
                    "another name, or pass --overwrite to replace it"
                )
    record_estimates = args.csv is not None or args.mcap is not None

    def run(mode: ControlMode) -> SimulationTrace:
        controller = scenario.with_mode(mode).controller
        return simulate(scenario.stage, controller, record_estimates=record_estimates)

    modes = modes_for(args.mode)
    # The modes are independent runs: one per core (see app.forked).
    traces = list(zip(modes, map_forked(run, modes)))
    if args.mcap is not None:
        from ..io.offline_log import write_simulation_log

        for mode, trace in traces:
            write_simulation_log(
                mcap_target(mode), scenario.with_mode(mode), trace, overwrite=args.overwrite
            )
    if args.csv is not None:
        write_trace_csv(Path(args.csv), traces)
    from ..analysis.figures import figures_of_trace

    figures = [
        (mode, figures_of_trace(tr, scenario.with_mode(mode).controller, settling_time_s))
        for mode, tr in traces
    ]
    if args.json:
        print_json({mode.value: f.as_dict() for mode, f in figures})
        return EXIT_OK
    print_figures(figures)
    return EXIT_OK


class RunProgress:
    """Progress of one run on stderr (io/progress.py: in place on a terminal, every 25 %
    otherwise, so CI logs stay short)."""

    def __init__(self, label: str):
        self.label = label
        self.line = ProgressLine()

    def __call__(self, done: int, total: int) -> None:
        fraction = done / total if total else 1.0
        self.line.show(
            f"{self.label:>8s} {bar(fraction)} {done}/{total} samples",
            fraction,
            plain=f"{self.label:>8s}: {done}/{total} samples",
        )


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ImportError:  # a broken installation, or a parent package that will not load
        return False


def cmd_benchmark(args: argparse.Namespace) -> int:
    from ..params.config import default_params_file
    from .pipeline import DomainLease, placement

    params_file = Path(args.params_file) if args.params_file else default_params_file()
    scenario = load_scenario(params_file)  # fail fast, before any process starts
    condition_reference(scenario, args)
    estimate_the_run(scenario, Path(args.output_dir), modes=len(modes_for(args.mode)))
    TELEMETRY_BATCH.check(args.telemetry_batch)  # ConfigError names the bounds
    placement(args.cpus)  # ConfigError names a CPU that is not there
    _require_rclpy("benchmark runs the ROS 2 nodes")
    settling_time_s = scenario_settling_time(args, scenario)
    output_dir = Path(args.output_dir)
    with DomainLease(args.domain_id) as lease, signals_end_the_run():
        return _benchmark(args, params_file, scenario, settling_time_s, output_dir, lease.domain_id)


class Terminated(Exception):
    """SIGTERM or SIGHUP: the run is stopped like a Ctrl-C (every node by PID)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextmanager
def signals_end_the_run() -> Iterator[None]:
    """Turn SIGTERM/SIGHUP into an exception, so that every ``finally`` runs and the
    node processes are stopped (Python's default would exit at once, orphaning them)."""

    def raise_terminated(signum: int, _frame: object) -> None:
        raise Terminated(signum)

    previous = {
        sig: signal.signal(sig, raise_terminated) for sig in (signal.SIGTERM, signal.SIGHUP)
    }
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _benchmark(
    args: argparse.Namespace,
    params_file: Path,
    scenario: Scenario,
    settling_time_s: float,
    output_dir: Path,
    domain_id: int,
) -> int:
    from ..analysis.timing import format_timing, timing_report
    from .pipeline import (
        describe_placement,
        placement,
        read_result,
        run_pipeline,
        with_telemetry_batch,
    )

    # Where the nodes run best depends on who keeps time (see placement).
    paced = read_params_file(params_file)["stage"].get("pacing") == "realtime"
    overrides = with_telemetry_batch(placement(args.cpus, paced=paced), args.telemetry_batch)
    if args.viewer is not None:
        overrides.setdefault("logger", {}).update(viewer=True, viewer_port=args.viewer)
    if not args.json:
        print(
            f"ROS 2 benchmark: {scenario.stage.samples} samples per run, three processes "
            f"each ({describe_placement(overrides)}), ROS_DOMAIN_ID={domain_id}, logs in "
            f"{output_dir}/",
            file=sys.stderr,
        )
    parts: dict[str, dict[str, object]] = {}
    rows: list[tuple[ControlMode, RunFigures]] = []
    runs = []
    timings: list[TimingReport | None] = []
    for mode in modes_for(args.mode):
        run = run_pipeline(
            params_file=params_file,
            mode=mode,
            mcap_path=output_dir / f"{mode.value}.mcap",
            domain_id=domain_id,
            progress=None if args.json else RunProgress(mode_label(mode)),
            overrides=overrides,
        )
        logged, result = read_result(
            run.mcap, settling_time_s=settling_time_s, expected_samples=scenario.stage.samples
        )
        timing = timing_report(logged, scenario.stage.sample_rate_hz)
        timings.append(timing)
        summary = run.stage_summary
        part = result.as_dict()
        # missed_samples is analyze's, from the log (result): samples whose applied force
        # is not the controller's command. The stage's own count of commands that came
        # after its deadline is another figure, under its own name: a late command equal
        # to what the stage applied instead (a latched controller's 0 N) is late, but
        # the sample was steered as the controller said (issue 25: "4 against 0").
        part.update(
            realtime_factor=summary["realtime_factor"],
            mcap=str(run.mcap),
            late_commands=summary["missed_samples"],
            latency_median_us=summary["latency_median_us"],
            latency_p99_us=summary["latency_p99_us"],
            timing=None if timing is None else timing.as_dict(),
        )
        parts[mode.value] = part
        rows.append((mode, result))
        runs.append((mode, run))
    if args.json:
        print_json(parts)
        return EXIT_OK
    print_figures(rows)
    for (mode, run), (_mode, result), timing in zip(runs, rows, timings):
        s = run.stage_summary
        print(
            f"{mode_label(mode):>8s}: real-time factor {s['realtime_factor']:.3f}, "
            f"round trip median {s['latency_median_us']:.0f} us, "
            f"p99 {s['latency_p99_us']:.0f} us, commands late {s['missed_samples']}, "
            f"samples missed {result.missed_samples}, log {run.mcap}"
        )
        if timing is not None:
            # Each figure: median, p99, p99.9, max and the share over the sample period.
            print("\n".join("  " + line for line in format_timing(timing)))
    return EXIT_OK


def check_log_settling(args: argparse.Namespace, result: Analysis) -> None:
    resolve_settling_time(
        args, last_sample_s=result.last_sample_s, source=f"log {str(result.path)!r}"
    )


def cmd_analyze(args: argparse.Namespace) -> int:
    from ..analysis.render import plot_analysis
    from ..analysis.report import analyze, format_analysis, whole_read_bytes, write_analysis_csv

    check_plot_destination(args.plot)
    arrays = bool(args.plot or args.csv)
    if arrays:
        cost = whole_read_bytes(args.log)
        if cost is not None:
            print(
                f"note: --plot and --csv need every sample in memory: {args.log} is read "
                f"whole (about {cost / 1e9:.1f} GB); without them it is read in windows",
                file=sys.stderr,
            )
    result = analyze(
        args.log,
        settling_time_s=given_settling_time(args),
        allow_damage=args.skip_damaged,
        arrays=arrays,
    )
    warn_damage(result.path, result.damage)
    check_log_settling(args, result)
    return emit(args, result, write_analysis_csv, format_analysis, plot_analysis)


def emit(
    args: argparse.Namespace,
    result: Any,
    write_csv: Callable[[Path, Any], None],
    text: Callable[[Any], str],
    plot: Callable[[Path, Any], None],
) -> int:
    """A report's outputs as the options ask: --csv, then --json or the text, then --plot."""
    if args.csv:
        write_csv(Path(args.csv), result)
    if args.json:
        print_json(result.as_dict())
    else:
        print(text(result))
    if args.plot:
        plot_or_say_why(lambda: plot(Path(args.plot), result))
    return EXIT_OK


def need_python_control(command: str) -> None:
    if not _importable("control"):
        raise PipelineError(
            f"{command} computes the margins with python-control, which is not installed "
            "here: pip install control (or the package's frf extra)"
        )


def cmd_check(args: argparse.Namespace) -> int:
    from ..analysis.acceptance import Verdict, format_verdicts, judge, read_spec
    from ..analysis.report import analyze

    spec = read_spec(args.spec)
    result = analyze(
        args.log,
        settling_time_s=spec.options.window_start_s,
        allow_damage=args.skip_damaged,
        options=spec.options,
    )
    warn_damage(result.path, result.damage)
    verdicts = judge(spec, result.figures)
    # A run that is not whole is not accepted, whatever its figures: they cover
    # only part of it.
    whole = Verdict("cut_short", float(len(result.cut_short)), 0.0)
    verdicts.append(whole)
    reference = None
    if result.scenario is not None:  # the same figures simulate and benchmark check
        from ..model.conditioning import reference_figures, violations

        reference = reference_figures(result.scenario.stage, result.scenario.controller)
        broken = violations(reference, result.scenario.controller)
    if args.json:
        print_json(
            {
                "log": str(result.path),
                "mode": result.mode,
                "spec": str(args.spec),
                "passed": all(v.passed for v in verdicts),
                "cut_short": result.cut_short,
                "reference": None
                if reference is None
                else {**reference.as_dict(), "violations": broken},
                "criteria": [
                    {"metric": v.metric, "value": v.value, "limit": v.limit, "passed": v.passed}
                    for v in verdicts
                ],
            }
        )
    else:
        for reason in result.cut_short:
            print(f"note: the run was cut short: {reason}")
        if reference is not None:
            print(reference.describe())
            for violation in broken:
                print(f"note: {violation}")
        print(format_verdicts(verdicts, title=f"{result.path} ({result.mode}) against {args.spec}"))
    return EXIT_OK if all(v.passed for v in verdicts) else EXIT_FAILURE


def cmd_frf(args: argparse.Namespace) -> int:
    from ..analysis.frf import format_frf, measure_frf, write_frf_csv
    from ..analysis.render import plot_frf

    check_plot_destination(args.plot)
    need_python_control("frf")
    result = measure_frf(args.log, transient_periods=args.transient_periods)
    return emit(args, result, write_frf_csv, format_frf, plot_frf)


def verify_logs_dir(args: argparse.Namespace) -> Path | None:
    """verify --logs: a directory, whose case logs are not replaced without --overwrite."""
    if not args.logs:
        return None
    logs_dir = Path(args.logs)
    if not logs_dir.is_dir():
        raise ConfigError(f"--logs: {args.logs!r} is not a directory")
    if not args.overwrite:
        from ..analysis.verify import LOG_NAMES

        taken = [n for n in LOG_NAMES if (logs_dir / f"{n}.mcap").exists()]
        if taken:
            raise ConfigError(
                f"--logs: {str(logs_dir / (taken[0] + '.mcap'))!r} exists; give another "
                "directory, or pass --overwrite to replace it"
            )
    return logs_dir


def logged_estimates(path: str) -> list[float]:
    """The final θ̂ of an adaptive run's log (verify --estimates-from)."""
    from ..analysis.report import analyze

    logged = analyze(path)
    if logged.mode != ControlMode.ADAPTIVE.value:
        # Its estimates never moved: they are θ₀, not what adaptation found.
        raise ConfigError(
            f"--estimates-from {path}: the log's controller ran in {logged.mode} mode, so "
            "its estimates are the initial ones; give the log of an adaptive run"
        )
    return list(logged.estimates.values())


def cmd_verify(args: argparse.Namespace) -> int:
    from ..analysis.render import plot_verify
    from ..analysis.verify import Limits, Measurement, format_verify, read_limits, verify

    need_python_control("verify")
    scenario = load_scenario(Path(args.params_file) if args.params_file else None)
    for option, value in (
        ("--min-gain-margin-db", args.min_gain_margin_db),
        ("--min-phase-margin-deg", args.min_phase_margin_deg),
        ("--max-sensitivity-peak-db", args.max_sensitivity_peak_db),
    ):
        if not math.isfinite(value):  # a NaN limit judged nothing, and passed
            raise ConfigError(f"{option}: value {value!r} must be a finite number")
    estimates = logged_estimates(args.estimates_from) if args.estimates_from else None
    check_plot_destination(args.plot)
    limits = Limits(
        min_gain_margin_db=args.min_gain_margin_db,
        min_phase_margin_deg=args.min_phase_margin_deg,
        max_sensitivity_peak_db=args.max_sensitivity_peak_db,
    )
    if args.limits:
        limits = read_limits(Path(args.limits), limits)
    logs_dir = verify_logs_dir(args)
    how = Measurement(
        operating_point=args.operating_point,
        ramp_velocity_m_per_s=args.ramp_velocity_m_per_s,
        travel_m=tuple(args.travel_m) if args.travel_m else None,
        realizations=args.realizations,
        steady_periods=args.periods,
        transient_periods=args.transient_periods,
    )
    cases, the_plan = verify(
        scenario,
        estimates=estimates,
        reduced_gain_scale=args.reduced_gain_scale,
        limits=limits,
        how=how,
        settling_time_s=scenario_settling_time(args, scenario),
        logs_dir=logs_dir,
    )
    for warning in the_plan.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if args.json:
        from ..analysis.verify import verify_document

        print_json(verify_document(cases, the_plan, limits, args.operating_point))
    else:
        print(format_verify(cases, limits, the_plan))
    if args.plot:
        plot_or_say_why(
            lambda: plot_verify(Path(args.plot), cases, limit_db=limits.max_sensitivity_peak_db)
        )
    failed = [case.name for case in cases if case.failures]
    unknown = [case.name for case in cases if not case.failures and case.unknowns]
    if failed and not args.json:
        print(f"below the limits: {', '.join(failed)}", file=sys.stderr)
    if unknown and not args.json:
        print(f"not verified (a figure is unknown): {', '.join(unknown)}", file=sys.stderr)
    if failed:
        return EXIT_FAILURE
    return EXIT_UNKNOWN if unknown else EXIT_OK


def add_skip_damaged(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--skip-damaged",
        action="store_true",
        help="read a log some part of which fails its checksum, leaving "
        "that part out (named on stderr and in the report); without it "
        "such a log is refused",
    )


def warn_damage(path: Path, damage: Sequence[str]) -> None:
    """On stderr, whatever the output format: the damaged parts of a log."""
    for text in damage:
        print(f"warning: log {str(path)!r} is damaged: {text}", file=sys.stderr)


def plot_or_say_why(draw: Callable[[], None]) -> None:
    """Draw; without matplotlib (an optional extra), say so: the rest is printed."""
    from ..analysis.render import MissingPlotting

    try:
        draw()
    except MissingPlotting:
        print(
            "note: matplotlib is not installed (pip install "
            "'precision_stage_ros[plot]'); no plot written",
            file=sys.stderr,
        )


def check_plot_destination(target: str | None) -> None:
    """A bad --plot name is refused before the work, not after it."""
    from ..analysis.render import MissingPlotting, plot_format

    if target:
        with contextlib.suppress(MissingPlotting):  # said when the plot would be drawn
            plot_format(Path(target))


def cmd_compare(args: argparse.Namespace) -> int:
    from ..analysis.render import plot_compare
    from ..analysis.report import analyze, format_compare

    check_plot_destination(args.plot)
    results = [
        analyze(path, settling_time_s=given_settling_time(args), allow_damage=args.skip_damaged)
        for path in args.logs
    ]
    for result in results:
        warn_damage(result.path, result.damage)
        check_log_settling(args, result)
    if args.json:
        print_json([r.as_dict() for r in results])
    else:
        print(format_compare(results))
    if args.plot:
        plot_or_say_why(lambda: plot_compare(Path(args.plot), results))
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from ..analysis.figures import figures_of
    from ..analysis.logs import WindowedLog, cut_short, logged_scenario, open_run
    from ..analysis.replay import (
        replay_and_analyze_windows,
        replay_controller,
        replay_windows,
        what_if,
    )
    from ..io.mcap_reader import McapReader
    from ..params.config import parse_overrides

    overrides = parse_overrides(args.set) if args.set else None
    scenario = settling_time_s = None
    long_logged: RunFigures | None = None
    with McapReader(Path(args.log)) as reader:
        long_log = WindowedLog.open(args.log, reader)
        if long_log is not None and overrides is not None:
            # Replayed and scored in one pass over the windows: the what-if's
            # settling time comes from the log's parameters, read first.
            scenario = what_if(long_log.head(), overrides)
            settling_time_s = scenario_settling_time(args, scenario)
            replay, analysis = replay_and_analyze_windows(long_log, settling_time_s)
            long_logged = figures_of(analysis)
            run = long_log.whole()
        elif long_log is not None:  # a window at a time, in bounded memory
            replay = replay_windows(long_log)
            run = long_log.whole()
    if long_log is None:
        run = open_run(args.log, allow_damage=args.skip_damaged)
        replay = replay_controller(run)
    damage = [d.describe() for d in run.damage]
    warn_damage(run.path, damage)
    short = cut_short(run, logged_scenario(run).stage.samples)
    out: dict[str, object] = {
        "damage": damage,
        "cut_short": short,
        "samples": replay.samples,
        "max_command_difference_n": replay.max_command_difference_n,
        "max_estimate_difference": replay.max_estimate_difference,
        "controller_starts": replay.controller_starts,
        "parameter_changes": replay.parameter_changes,
        "resets": replay.resets,
    }
    rows = []
    logged: RunFigures | None = None
    if overrides is not None:
        from ..analysis.figures import figures_of
        from ..analysis.report import analyze_run

        if long_logged is None:
            scenario = what_if(run, overrides)
            settling_time_s = scenario_settling_time(args, scenario)
            logged = figures_of(analyze_run(run, settling_time_s=settling_time_s))
        else:
            logged = long_logged
        last_k = logged.last_sample
        assert scenario is not None and settling_time_s is not None
        trace = simulate(scenario.stage, scenario.controller)
        # Over the same window as the logged figures: a log cut short ends early,
        # and the what-if run must not be scored over samples the log never had.
        window = slice(0, last_k + 1)
        what_if_metrics = tracking_metrics(
            time_s=trace.time_s[window],
            error_m=trace.error_m[window],
            force_n=trace.force_n[window],
            saturated=trace.saturated[window],
            settling_time_s=settling_time_s,
        )
        out["logged"] = logged.as_dict()
        out["what_if"] = result_dict(what_if_metrics, trace.estimate_names, trace.final_estimates)
        rows = [("logged", logged.metrics), ("what-if", what_if_metrics)]
    if args.json:
        print_json(out)
    else:
        _print_replay(replay, short, rows, logged)
    return EXIT_OK


def _print_replay(
    replay: Any,
    short: Sequence[str],
    rows: Sequence[tuple[str, TrackingMetrics]],
    logged: RunFigures | None,
) -> None:
    applied = []
    if replay.parameter_changes:
        applied.append(f"{replay.parameter_changes} live parameter change(s)")
    if replay.resets:
        applied.append(f"{replay.resets} reset(s)")
    if replay.controller_starts > 1:
        applied.append(f"{replay.controller_starts - 1} controller restart(s)")
    for reason in short:
        print(f"note: the run was cut short: {reason}")
    print(
        f"replayed {replay.samples} samples with the logged controller parameters"
        f"{' and ' + ', '.join(applied) if applied else ''}: "
        f"max |du| = {replay.max_command_difference_n:.3g} N, "
        f"max |d theta| = {replay.max_estimate_difference:.3g}"
    )
    for label, metrics in rows:
        print(format_metrics_line(label, metrics))
    if logged is not None:
        print(logged.summary("logged"))


def cmd_layout(args: argparse.Namespace) -> int:
    from ..io.foxglove_layout import check_layout, layout_text, read_layout

    params_file = Path(args.params_file) if args.params_file else None
    names = load_scenario(params_file).controller.estimate_names
    if args.file is None:
        text = layout_text(names)
        if args.write:
            with open_output(Path(args.write), "layout") as out:
                out.write(text)
            print(f"wrote {args.write}")
        else:
            sys.stdout.write(text)
        return EXIT_OK
    problems = check_layout(read_layout(args.file), names)
    for problem in problems:
        print(f"FAIL {problem}")
    if problems:
        print(
            f"error: layout {args.file!r}: {len(problems)} path(s) name what no node publishes",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    print(f"PASS {args.file}: every topic and field it names exists")
    return EXIT_OK


def cmd_params(args: argparse.Namespace) -> int:
    nodes = [args.node] if args.node else list(SCHEMAS)
    print("\n\n".join(markdown_table(node, SCHEMAS[node]) for node in nodes))
    return EXIT_OK


def _require_rclpy(what: str) -> None:
    """PipelineError where rclpy is not importable, saying what to install."""
    if not _importable("rclpy"):
        raise PipelineError(
            f"{what}, and rclpy is not installed here: source a ROS 2 Jazzy or Kilted "
            "environment, or pip install -r requirements/ros-jazzy.in (make demo does it)"
        )


def _ros_tool() -> Any:
    _require_rclpy("this command talks to running ROS 2 nodes")
    from ..ros import param_tool

    return param_tool


def cmd_param(args: argparse.Namespace) -> int:
    for line in _ros_tool().param_command(
        args.action, args.node, args.name, args.value, timeout_s=args.timeout
    ):
        print(line, flush=True)  # out before the session leaves the graph
    return EXIT_OK


def cmd_call(args: argparse.Namespace) -> int:
    for line in _ros_tool().call_trigger(args.node, args.service, timeout_s=args.timeout):
        print(line, flush=True)  # out before the session leaves the graph
    return EXIT_OK


def cmd_play(args: argparse.Namespace) -> int:
    from ..io.playback import check_rate, load_playback, parse_remaps

    if args.drive:
        return _drive(args)
    rate = None if args.as_fast_as_possible else check_rate(args.rate)
    if args.wait_for_subscribers < 0:
        raise PipelineError(f"--wait-for-subscribers: value {args.wait_for_subscribers!r} < 0")
    playback = load_playback(
        args.log,
        topics=args.topics or (),
        exclude=args.exclude or (),
        remaps=parse_remaps(args.remap),
        namespace=args.namespace or "",
        start_offset_s=args.start_offset,
        duration_s=args.duration,
    )
    for damage in playback.damage:
        print(
            f"warning: log {str(playback.path)!r} is damaged; not played: {damage.describe()}",
            file=sys.stderr,
        )
    clock = args.clock if args.clock is not None else True
    _require_rclpy("play publishes on ROS 2 topics")
    from ..ros.player import play

    play(
        playback,
        rate=rate,
        loop=args.loop,
        clock=clock,
        wait_for_subscribers_s=args.wait_for_subscribers,
        progress=sys.stderr if sys.stderr.isatty() else None,
        report=lambda summary: print(summary.line(), flush=True),
    )
    return EXIT_OK


def _drive(args: argparse.Namespace) -> int:
    """play --drive controller: the log's samples through a running controller."""
    from ..analysis.bench import compare_answers, write_bench_csv
    from ..analysis.logs import open_run
    from ..io.playback import load_playback
    from ..io.topics import ENCODER

    run = open_run(args.log)
    encoder_topic = run.namespace + ENCODER
    playback = load_playback(args.log, topics=[encoder_topic])
    encoder = [data for _, _, data in playback.messages]
    _require_rclpy("play publishes on ROS 2 topics")
    from ..ros.driver import driving

    with driving(
        run,
        encoder,
        namespace=args.namespace or "",
        controller_timeout_s=args.wait_for_subscribers or 30.0,
    ) as driver:
        answers = driver.drive(sample_timeout_s=args.sample_timeout)
        result = compare_answers(run, answers, settling_time_s=given_settling_time(args))
        if args.csv:
            write_bench_csv(Path(args.csv), result)
        if args.json:
            print_json(result.as_dict())
        else:
            print("\n".join(result.lines()))
        sys.stdout.flush()  # out before the driver leaves the graph
    return EXIT_OK


def add_set_option(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--set NODE.NAME=VALUE`` (repeatable; :func:`..params.config.parse_overrides`)."""
    parser.add_argument(
        "--set", action="append", default=[], metavar="NODE.NAME=VALUE", help=help_text
    )


OUTPUT_OPTIONS = (("csv", "--csv"), ("plot", "--plot"), ("write", "--write"))


def add_overwrite(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (by default they are refused, as MCAP logs are)",
    )


def refuse_existing_outputs(args: argparse.Namespace) -> None:
    """An output file that exists is refused before any work unless --overwrite, as an
    MCAP log is: nothing is replaced silently (issue 25). Devices and pipes are written."""
    if getattr(args, "overwrite", False):
        return
    for attribute, option in OUTPUT_OPTIONS:
        target = getattr(args, attribute, None)
        if isinstance(target, str) and target and Path(target).is_file():
            raise ConfigError(
                f"{option}: {target!r} exists; give another name, or pass --overwrite to replace it"
            )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="precision-stage", description="Adaptive control of a high-precision motion stage."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="ROS-free closed-loop run of a scenario")
    sim.add_argument(
        "--params-file", metavar="F", help="ROS 2 params file (default: the bundled benchmark)"
    )
    sim.add_argument("--mode", choices=MODE_CHOICES, default="both")
    add_set_option(
        sim, "a parameter over the params file (repeatable), e.g. --set stage.mass_kg=0.8"
    )
    sim.add_argument("--json", action="store_true", help="print the metrics as JSON")
    sim.add_argument("--csv", metavar="F", help="write every sample to a CSV file")
    sim.add_argument(
        "--mcap",
        metavar="F",
        help="write the run as an MCAP log, like the ROS logger's (one mode only; "
        "with --mode both, F gets the mode inserted: F-fixed.mcap, …)",
    )
    sim.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing --mcap or --csv file (by default it is refused)",
    )
    add_settling_time(sim, "RMS/peak")
    add_allow_infeasible(sim)
    sim.set_defaults(func=cmd_simulate)

    bench = sub.add_parser(
        "benchmark",
        help="the closed loop over ROS 2, three processes "
        "per mode; metrics read back from the MCAP logs",
    )
    bench.add_argument(
        "--params-file", metavar="F", help="ROS 2 params file (default: the bundled benchmark)"
    )
    bench.add_argument(
        "--output-dir",
        metavar="DIR",
        default="benchmark-logs",
        help="where fixed.mcap and adaptive.mcap go (default: benchmark-logs)",
    )
    bench.add_argument("--mode", choices=MODE_CHOICES, default="both")
    bench.add_argument("--json", action="store_true", help="print the results as JSON")
    bench.add_argument(
        "--domain-id",
        type=int,
        metavar="N",
        default=None,
        help="the ROS_DOMAIN_ID of the run's nodes (default: a free one of "
        "140..232, held for the run, so that runs never hear each other)",
    )
    bench.add_argument(
        "--cpus",
        default="auto",
        metavar="auto|none|S/C/L",
        help="where the nodes run: auto (default), on two cores, gives the controller one "
        "and the stage and the logger the other (paced by the wall clock, the stage one "
        "and the controller and the logger the other); a core each when there are three "
        "or more; none leaves them to "
        "the scheduler (and to the params file's cpu_affinity); S/C/L gives the stage, "
        "the controller and the logger a CPU each, e.g. 0/1/0",
    )
    bench.add_argument(
        "--telemetry-batch",
        type=int,
        default=1,
        metavar="N",
        help="the lean profile: the stage's and the controller's logger-only messages "
        "go N samples at a time (telemetry_batch_samples; the log is the same). "
        "Default 1: every topic per sample",
    )
    bench.add_argument(
        "--viewer",
        type=int,
        metavar="PORT",
        default=None,
        help="serve the runs live to the Foxglove app on ws://127.0.0.1:PORT (the "
        "logger's viewer; needs the viewer extra); the logs are the same",
    )
    add_settling_time(bench, "RMS/peak")
    add_allow_infeasible(bench)
    bench.set_defaults(func=cmd_benchmark)

    ana = sub.add_parser("analyze", help="metrics, spectra and estimates from an MCAP log")
    ana.add_argument("log", metavar="LOG.mcap")
    add_skip_damaged(ana)
    add_settling_time(ana, "RMS/peak/spectrum")
    ana.add_argument("--json", action="store_true")
    ana.add_argument("--csv", metavar="F", help="write the per-sample series to a CSV file")
    ana.add_argument("--plot", metavar="F.png", help="draw the summary figure (needs matplotlib)")
    add_overwrite(ana)
    ana.set_defaults(func=cmd_analyze)

    from .sweep import add_parser as add_sweep

    add_sweep(sub, MODE_CHOICES)

    from .commission import add_parser as add_commission

    add_commission(sub)

    chk = sub.add_parser(
        "check",
        help="a log against an acceptance file: each criterion PASS/FAIL; exit 1 when any fails",
    )
    chk.add_argument("log", metavar="LOG.mcap")
    chk.add_argument("--spec", metavar="F.yaml", required=True, help="the acceptance file (limits)")
    add_skip_damaged(chk)
    chk.add_argument("--json", action="store_true")
    chk.set_defaults(func=cmd_check)

    frf = sub.add_parser(
        "frf",
        help="closed-loop frequency response (S, PS, P, C, L), margins and coherence "
        "from a log with an excitation",
    )
    frf.add_argument("log", metavar="LOG.mcap")
    frf.add_argument(
        "--transient-periods",
        type=int,
        default=1,
        metavar="P",
        help="excitation periods dropped at the start (default 1)",
    )
    frf.add_argument("--json", action="store_true")
    frf.add_argument("--csv", metavar="F", help="every line's responses, spreads and coherence")
    frf.add_argument("--plot", metavar="F.png", help="Bode, Nyquist and |S| (needs matplotlib)")
    add_overwrite(frf)
    frf.set_defaults(func=cmd_frf)

    ver = sub.add_parser(
        "verify",
        help="margins with adaptation frozen (at θ₀, at θ̂) and live (full and reduced "
        "gain), measured offline beside the exact model's; exit 1 when a case is below the "
        "limits, 3 when a figure cannot be measured (unknown, with the reason)",
    )
    ver.add_argument("--params-file", metavar="F", help="a scenario with an excitation")
    ver.add_argument("--estimates-from", metavar="LOG.mcap", help="freeze at this log's final θ̂")
    ver.add_argument("--reduced-gain-scale", type=float, default=0.1, metavar="X")
    ver.add_argument(
        "--operating-point",
        choices=("constant-velocity", "standstill", "reference"),
        default="constant-velocity",
        help="where the loop is measured: on a ramp at constant velocity (default: friction "
        "a constant force), at rest, or while tracking the scenario's reference",
    )
    ver.add_argument(
        "--ramp-velocity-m-per-s",
        type=float,
        default=0.01,
        metavar="V",
        help="the ramp's velocity (default 0.01; rounded so the ripple's v/p is on the grid)",
    )
    ver.add_argument(
        "--travel-m",
        type=float,
        nargs=2,
        metavar=("MIN", "MAX"),
        help="the travel the ramp must stay in (default: centred on the start position)",
    )
    ver.add_argument(
        "--realizations",
        type=int,
        default=4,
        metavar="M",
        help="random-phase realizations (default 4, at least 2)",
    )
    ver.add_argument(
        "--periods",
        type=int,
        default=2,
        metavar="P",
        help="steady periods per realization (default 2, at least 2)",
    )
    ver.add_argument(
        "--transient-periods",
        type=int,
        default=1,
        metavar="P",
        help="periods dropped at the start of each realization (default 1)",
    )
    ver.add_argument("--min-gain-margin-db", type=float, default=6.0, metavar="DB")
    ver.add_argument("--min-phase-margin-deg", type=float, default=30.0, metavar="DEG")
    ver.add_argument("--max-sensitivity-peak-db", type=float, default=6.0, metavar="DB")
    ver.add_argument(
        "--limits",
        metavar="F.yaml",
        help="an acceptance file: min_gain_margin_db, min_phase_margin_deg, "
        "max_sensitivity_peak_db (over the options above)",
    )
    ver.add_argument("--json", action="store_true")
    ver.add_argument(
        "--logs",
        metavar="DIR",
        help="write each case's measurement run there as an MCAP log (frozen-theta0.mcap, "
        "frozen-theta-hat.mcap, adapting.mcap, adapting-reduced.mcap), for frf",
    )
    ver.add_argument(
        "--plot",
        metavar="F.png",
        help="|L|, ∠L and |S| of every case, and the frozen-time margins along the live runs",
    )
    add_overwrite(ver)
    add_settling_time(ver, "RMS/peak")
    ver.set_defaults(func=cmd_verify)

    cmp_ = sub.add_parser("compare", help="several logs side by side")
    cmp_.add_argument("logs", metavar="LOG.mcap", nargs="+")
    add_skip_damaged(cmp_)
    add_settling_time(cmp_, "RMS/peak")
    cmp_.add_argument("--json", action="store_true")
    cmp_.add_argument("--plot", metavar="F.png", help="overlay plot (needs matplotlib)")
    add_overwrite(cmp_)
    cmp_.set_defaults(func=cmd_compare)

    rep = sub.add_parser("replay", help="re-run the controller on a log; what-if re-runs")
    rep.add_argument("log", metavar="LOG.mcap")
    add_skip_damaged(rep)
    add_set_option(
        rep,
        "re-run the closed loop from the logged scenario with this change "
        "(repeatable), e.g. --set controller.ks_n_s_per_m=70.0",
    )
    add_settling_time(rep, "RMS/peak")
    rep.add_argument("--json", action="store_true")
    rep.set_defaults(func=cmd_replay)

    lay = sub.add_parser(
        "layout",
        help="the Foxglove layout: print or --write it, or check a layout file against "
        "the topics and fields the nodes publish",
    )
    lay.add_argument("file", nargs="?", help="a layout to check (default: print the layout)")
    lay.add_argument("--write", metavar="F", help="write the layout to F")
    add_overwrite(lay)
    lay.add_argument(
        "--params-file",
        metavar="F",
        help="the scenario whose estimates it plots (default: the bundled benchmark)",
    )
    lay.set_defaults(func=cmd_layout)

    par = sub.add_parser("params", help="print the parameter tables (Markdown)")
    par.add_argument("node", nargs="?", choices=sorted(SCHEMAS))
    par.set_defaults(func=cmd_params)

    live = sub.add_parser(
        "param", help="list, get or set a running node's parameters (what `ros2 param` does)"
    )
    live.add_argument("action", choices=("list", "get", "set"))
    live.add_argument("node", metavar="NODE", help="e.g. controller or /axis1/controller")
    live.add_argument("name", metavar="NAME", nargs="?")
    live.add_argument(
        "value",
        metavar="VALUE",
        nargs="?",
        help="YAML, as for ros2 param set: 70, [0.5, 10.0, ...], fixed",
    )
    live.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="how long to wait for the node (default 5 s)",
    )
    live.set_defaults(func=cmd_param)

    call = sub.add_parser(
        "call", help="call a running controller's reset service (what `ros2 service call` does)"
    )
    call.add_argument("node", metavar="NODE", help="e.g. controller or /axis1/controller")
    call.add_argument("service", choices=("reset_estimates", "reset_fault"))
    call.add_argument("--timeout", type=float, default=5.0, metavar="S")
    call.set_defaults(func=cmd_call)

    pl = sub.add_parser(
        "play",
        help="publish a log's messages on their topics, paced by log time (ros2 bag play)",
    )
    pl.add_argument("log", metavar="LOG.mcap")
    speed = pl.add_mutually_exclusive_group()
    speed.add_argument(
        "--rate", type=float, default=1.0, metavar="R", help="log time per wall time (0.1-100)"
    )
    speed.add_argument("--as-fast-as-possible", action="store_true", help="no pacing")
    pl.add_argument(
        "--clock",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="publish /clock from log time when the log has none (default: on; a log "
        "with /clock plays its own)",
    )
    pl.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these recorded topics")
    pl.add_argument("--exclude", nargs="+", metavar="TOPIC", help="all but these")
    pl.add_argument("--start-offset", type=float, default=0.0, metavar="S")
    pl.add_argument("--duration", type=float, default=None, metavar="S")
    pl.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C")
    pl.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="FROM:=TO",
        help="publish the recorded topic FROM on TO (absolute names)",
    )
    pl.add_argument("--namespace", metavar="NS", help="put every topic but /clock under NS")
    pl.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="before the first message, wait up to S s until every topic has a subscriber",
    )
    pl.add_argument(
        "--drive",
        choices=("controller",),
        help="lock-step: feed the logged stage/encoder samples to a running controller_node "
        "(one sample, its answer, the next) and compare its answers with the logged ones",
    )
    pl.add_argument(
        "--sample-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="--drive: how long to wait for the answer to one sample",
    )
    pl.add_argument("--json", action="store_true", help="--drive: the comparison as JSON")
    pl.add_argument("--csv", metavar="F", help="--drive: logged and new answers, per sample")
    add_overwrite(pl)
    add_settling_time(pl, "--drive's RMS")
    pl.set_defaults(func=cmd_play)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # SIGUSR1 prints where every thread is, as the nodes do (ros.lifecycle.run_node): a
    # `play` or `benchmark` that seems stuck can be asked where (seen on fresh-clone
    # CI: a `play --drive` that did not end in 120 s, killed by the test's SIGUSR1,
    # which printed nothing). To the process's own stderr, file descriptor 2, as
    # ros.lifecycle.shutdown's watchdog: when main is called in a process that captures
    # sys.stderr, that has no file descriptor.
    faulthandler.register(signal.SIGUSR1, file=2, all_threads=True)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        refuse_existing_outputs(args)
        return int(args.func(args))
    except DamagedLog as exc:
        hint = (
            "; --skip-damaged reads the rest, leaving the damaged part out"
            if getattr(args, "skip_damaged", True) is False
            else ""
        )
        print(f"error: {exc}{hint}", file=sys.stderr)
        return EXIT_USAGE
    except PrecisionStageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"error: stopped by {exc}", file=sys.stderr)
        return 128 + exc.signum
    except BrokenPipeError:
        # `precision-stage ... | head`: the reader left; that is not an error.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
