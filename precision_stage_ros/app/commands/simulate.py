"""``precision-stage simulate``: ROS-free closed-loop run of a scenario."""

from __future__ import annotations

import argparse
import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ...errors import OutputError
from ...evaluate.simulation import SimulationTrace, simulate
from ...io.files import open_output
from ...params.config import Scenario, load_scenario
from ...params.modes import ControlMode
from ..forked import map_forked
from .common import (
    EXIT_OK,
    MODE_CHOICES,
    add_allow_infeasible,
    add_set_option,
    add_settling_time,
    condition_reference,
    modes_for,
    print_figures,
    print_json,
    scenario_settling_time,
)


def run(args: argparse.Namespace) -> int:
    from ...params.config import parse_overrides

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
        from ...io.offline_log import write_simulation_log

        for mode, trace in traces:
            write_simulation_log(
                mcap_target(mode), scenario.with_mode(mode), trace, overwrite=args.overwrite
            )
    if args.csv is not None:
        write_trace_csv(Path(args.csv), traces)
    from ...analysis.figures import figures_of_trace

    figures = [
        (mode, figures_of_trace(tr, scenario.with_mode(mode).controller, settling_time_s))
        for mode, tr in traces
    ]
    if args.json:
        print_json({mode.value: f.as_dict() for mode, f in figures})
        return EXIT_OK
    print_figures(figures)
    return EXIT_OK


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


def add_parser(sub: Any) -> None:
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
    sim.set_defaults(func=run)
