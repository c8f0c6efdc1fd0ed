"""``precision-stage benchmark``: the closed loop over ROS 2, three processes per mode; metrics
read back from the MCAP logs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...errors import ConfigError
from ...io.progress import ProgressLine, bar
from ...params.config import Scenario, load_scenario, read_params_file
from ...params.modes import ControlMode
from ...params.schema import TELEMETRY_BATCH
from .common import (
    EXIT_OK,
    MODE_CHOICES,
    add_allow_infeasible,
    add_settling_time,
    condition_reference,
    mode_label,
    modes_for,
    print_figures,
    print_json,
    require_rclpy,
    scenario_settling_time,
    signals_end_the_run,
)

if TYPE_CHECKING:
    from ...analysis.figures import RunFigures
    from ...analysis.timing import TimingReport


def run(args: argparse.Namespace) -> int:
    from ...params.config import default_params_file
    from ..ros_env import DomainLease, placement

    params_file = Path(args.params_file) if args.params_file else default_params_file()
    scenario = load_scenario(params_file)  # fail fast, before any process starts
    condition_reference(scenario, args)
    estimate_the_run(scenario, Path(args.output_dir), modes=len(modes_for(args.mode)))
    TELEMETRY_BATCH.check(args.telemetry_batch)  # ConfigError names the bounds
    placement(args.cpus)  # ConfigError names a CPU that is not there
    require_rclpy("benchmark runs the ROS 2 nodes")
    settling_time_s = scenario_settling_time(args, scenario)
    output_dir = Path(args.output_dir)
    with DomainLease(args.domain_id) as lease, signals_end_the_run():
        return _benchmark(args, params_file, scenario, settling_time_s, output_dir, lease.domain_id)


def _benchmark(
    args: argparse.Namespace,
    params_file: Path,
    scenario: Scenario,
    settling_time_s: float,
    output_dir: Path,
    domain_id: int,
) -> int:
    from ...analysis.timing import format_timing, timing_report
    from ..pipeline import describe_placement, read_result, run_pipeline, with_telemetry_batch
    from ..ros_env import placement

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


# Measured on these machines (2026-12-21): a benchmark log is 321 bytes a sample
# (6.42 MB for 20,000, every topic with timing), and the run about 1 ms a sample of
# wall time as fast as it goes (0.7-1.6 ms over the week, with the machine's load).
LOG_BYTES_PER_SAMPLE = 330


WALL_S_PER_SAMPLE = 1e-3


LONG_RUN_SAMPLES = 200_000


def add_parser(sub: Any) -> None:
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
    bench.set_defaults(func=run)
