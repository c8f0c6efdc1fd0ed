"""``precision-stage compare``: several logs side by side."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import (
    EXIT_OK,
    add_overwrite,
    add_settling_time,
    add_skip_damaged,
    check_log_settling,
    check_plot_destination,
    given_settling_time,
    plot_or_say_why,
    print_json,
    warn_damage,
)


def run(args: argparse.Namespace) -> int:
    from ...analysis.render import plot_compare
    from ...analysis.report import analyze
    from ...analysis.report_text import format_compare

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


def add_parser(sub: Any) -> None:
    cmp_ = sub.add_parser("compare", help="several logs side by side")
    cmp_.add_argument("logs", metavar="LOG.mcap", nargs="+")
    add_skip_damaged(cmp_)
    add_settling_time(cmp_, "RMS/peak")
    cmp_.add_argument("--json", action="store_true")
    cmp_.add_argument("--plot", metavar="F.png", help="overlay plot (needs matplotlib)")
    add_overwrite(cmp_)
    cmp_.set_defaults(func=run)
