"""``precision-stage frf``: closed-loop frequency response (S, PS, P, C, L), margins and
coherence from a log with an excitation.
"""

from __future__ import annotations

import argparse
from typing import Any

from .common import (
    add_overwrite,
    check_plot_destination,
    emit,
    need_python_control,
)


def run(args: argparse.Namespace) -> int:
    from ...analysis.frf import measure_frf
    from ...analysis.frf_text import format_frf, write_frf_csv
    from ...analysis.render import plot_frf

    check_plot_destination(args.plot)
    need_python_control("frf")
    result = measure_frf(args.log, transient_periods=args.transient_periods)
    return emit(args, result, write_frf_csv, format_frf, plot_frf)


def add_parser(sub: Any) -> None:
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
    frf.set_defaults(func=run)
