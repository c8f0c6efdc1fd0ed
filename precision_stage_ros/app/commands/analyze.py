"""``precision-stage analyze``: metrics, spectra and estimates from an MCAP log."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .common import (
    add_overwrite,
    add_settling_time,
    add_skip_damaged,
    check_log_settling,
    check_plot_destination,
    emit,
    given_settling_time,
    warn_damage,
)


def run(args: argparse.Namespace) -> int:
    from ...analysis.render import plot_analysis
    from ...analysis.report import analyze, whole_read_bytes
    from ...analysis.report_text import format_analysis, write_analysis_csv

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


def add_parser(sub: Any) -> None:
    ana = sub.add_parser("analyze", help="metrics, spectra and estimates from an MCAP log")
    ana.add_argument("log", metavar="LOG.mcap")
    add_skip_damaged(ana)
    add_settling_time(ana, "RMS/peak/spectrum")
    ana.add_argument("--json", action="store_true")
    ana.add_argument("--csv", metavar="F", help="write the per-sample series to a CSV file")
    ana.add_argument("--plot", metavar="F.png", help="draw the summary figure (needs matplotlib)")
    add_overwrite(ana)
    ana.set_defaults(func=run)
