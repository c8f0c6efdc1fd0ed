"""What the commands share: exit codes, options, settling times, output."""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...errors import ConfigError, PipelineError, PrecisionStageError
from ...model.metrics import (
    DEFAULT_SETTLING_TIME_S,
    TrackingMetrics,
    check_settling_time,
    format_metrics_line,
)
from ...params.config import Scenario
from ...params.modes import ControlMode
from ..arrayprint import array_str

if TYPE_CHECKING:
    from ...analysis.figures import RunFigures
    from ...analysis.result import Analysis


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


def json_safe(value: object) -> object:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def print_json(document: object) -> None:
    """Standard JSON (what jq and JavaScript read): a value that was not measured
    (NaN) or is infinite is null, never the bare NaN token Python would write."""
    print(json.dumps(json_safe(document), indent=2, allow_nan=False))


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


def condition_reference(scenario: Scenario, args: argparse.Namespace) -> None:
    """The reference checked against its limits and the force budget before a run
    (model/conditioning.py): a violation is one error line, or with
    --allow-infeasible-reference a warning each."""
    from ...model.conditioning import check_reference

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


def importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ImportError:  # a broken installation, or a parent package that will not load
        return False


def need_python_control(command: str) -> None:
    if not importable("control"):
        raise PipelineError(
            f"{command} computes the margins with python-control, which is not installed "
            "here: pip install control (or the package's frf extra)"
        )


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


def check_log_settling(args: argparse.Namespace, result: Analysis) -> None:
    resolve_settling_time(
        args, last_sample_s=result.last_sample_s, source=f"log {str(result.path)!r}"
    )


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
    from ...analysis.render import MissingPlotting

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
    from ...analysis.render import MissingPlotting, plot_format

    if target:
        with contextlib.suppress(MissingPlotting):  # said when the plot would be drawn
            plot_format(Path(target))


def require_rclpy(what: str) -> None:
    """PipelineError where rclpy is not importable, saying what to install."""
    if not importable("rclpy"):
        raise PipelineError(
            f"{what}, and rclpy is not installed here: source a ROS 2 Jazzy or Kilted "
            "environment, or pip install -r requirements/ros-jazzy.in (make demo does it)"
        )


def ros_tool() -> Any:
    require_rclpy("this command talks to running ROS 2 nodes")
    from ...ros import param_tool

    return param_tool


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
