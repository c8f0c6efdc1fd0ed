"""``precision-stage verify``: margins with adaptation frozen (at θ₀, at θ̂) and live (full and
reduced gain), measured offline beside the exact model's; exit 1 when a case is below the
limits, 3 when a figure cannot be measured (unknown, with the reason).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from ...errors import ConfigError
from ...params.config import load_scenario
from ...params.modes import ControlMode
from .common import (
    EXIT_FAILURE,
    EXIT_OK,
    EXIT_UNKNOWN,
    add_overwrite,
    add_settling_time,
    check_plot_destination,
    need_python_control,
    plot_or_say_why,
    print_json,
    scenario_settling_time,
)


def run(args: argparse.Namespace) -> int:
    from ...analysis.render import plot_verify
    from ...analysis.verify import Limits, read_limits, verify
    from ...analysis.verify_plan import Measurement
    from ...analysis.verify_text import format_verify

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
        from ...analysis.verify_text import verify_document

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


def verify_logs_dir(args: argparse.Namespace) -> Path | None:
    """verify --logs: a directory, whose case logs are not replaced without --overwrite."""
    if not args.logs:
        return None
    logs_dir = Path(args.logs)
    if not logs_dir.is_dir():
        raise ConfigError(f"--logs: {args.logs!r} is not a directory")
    if not args.overwrite:
        from ...analysis.verify import LOG_NAMES

        taken = [n for n in LOG_NAMES if (logs_dir / f"{n}.mcap").exists()]
        if taken:
            raise ConfigError(
                f"--logs: {str(logs_dir / (taken[0] + '.mcap'))!r} exists; give another "
                "directory, or pass --overwrite to replace it"
            )
    return logs_dir


def logged_estimates(path: str) -> list[float]:
    """The final θ̂ of an adaptive run's log (verify --estimates-from)."""
    from ...analysis.report import analyze

    logged = analyze(path)
    if logged.mode != ControlMode.ADAPTIVE.value:
        # Its estimates never moved: they are θ₀, not what adaptation found.
        raise ConfigError(
            f"--estimates-from {path}: the log's controller ran in {logged.mode} mode, so "
            "its estimates are the initial ones; give the log of an adaptive run"
        )
    return list(logged.estimates.values())


def add_parser(sub: Any) -> None:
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
    ver.set_defaults(func=run)
