"""``precision-stage sweep``: many scenarios (a grid or Monte Carlo), both modes paired;
the work is :mod:`precision_stage_ros.app.sweep`'s."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import MODE_CHOICES, add_set_option


def run(args: argparse.Namespace) -> int:
    from ..sweep import build_plan, check_outputs, sweep

    plan = build_plan(args)
    out = Path(args.out)
    with check_outputs(out, args.overwrite):
        return sweep(args, plan, out)


def add_parser(sub: Any) -> None:
    sw = sub.add_parser(
        "sweep",
        help="many scenarios (a grid or Monte Carlo), both modes paired: a table, a "
        "summary, plots, the share passing an acceptance file",
    )
    sw.add_argument("--params-file", metavar="F", help="the base scenario (default: benchmark)")
    add_set_option(sw, "a parameter of the base scenario (repeatable)")
    sw.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NODE.NAME=A:B:N|V1,V2,...",
        help="a grid axis (repeatable): N points from A to B, or the values listed; "
        "an array element as NODE.NAME[i]",
    )
    sw.add_argument(
        "--distribution",
        action="append",
        default=[],
        metavar="NODE.NAME=KIND(ARGS)",
        help="Monte Carlo: normal(mean,sd), uniform(low,high), lognormal(mu,sigma), "
        "choice(a,b,...) (repeatable)",
    )
    sw.add_argument("--samples", type=int, metavar="N", help="Monte Carlo draws (default 1000)")
    sw.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")
    sw.add_argument("--mode", choices=list(MODE_CHOICES), default="both")
    sw.add_argument("--spec", metavar="F.yaml", help="an acceptance file: count passes")
    sw.add_argument(
        "--until-ci",
        type=float,
        metavar="W",
        help="Monte Carlo with --spec: draw in rounds until every mode's 95 %% interval "
        "of the share failing is narrower than W (0 < W < 1), at most --samples",
    )
    sw.add_argument("--out", metavar="DIR", default="sweep", help="output directory (./sweep)")
    sw.add_argument("--overwrite", action="store_true", help="replace the outputs in --out")
    sw.add_argument("--workers", type=int, metavar="N", help="local processes (default: cores)")
    sw.add_argument(
        "--scheduler", metavar="ADDRESS", help="a Dask distributed scheduler, tcp://HOST:PORT"
    )
    sw.add_argument("--no-plot", action="store_true", help="no sweep.png")
    sw.add_argument(
        "--progress",
        action="store_true",
        help="a progress line per chunk even when stderr is not a terminal",
    )
    sw.add_argument("--json", action="store_true", help="print the summary as JSON")
    sw.add_argument(
        "--allow-infeasible-reference",
        action="store_true",
        help="run scenarios whose reference breaks its limits or the force budget (counted)",
    )
    sw.set_defaults(func=run)
