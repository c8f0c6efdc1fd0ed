"""``precision-stage check``: a log against an acceptance file: each criterion PASS/FAIL; exit
1 when any fails.
"""

from __future__ import annotations

import argparse
from typing import Any

from .common import (
    EXIT_FAILURE,
    EXIT_OK,
    add_skip_damaged,
    print_json,
    warn_damage,
)


def run(args: argparse.Namespace) -> int:
    from ...analysis.acceptance import Verdict, format_verdicts, judge, read_spec
    from ...analysis.report import analyze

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
        from ...model.conditioning import reference_figures, violations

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


def add_parser(sub: Any) -> None:
    chk = sub.add_parser(
        "check",
        help="a log against an acceptance file: each criterion PASS/FAIL; exit 1 when any fails",
    )
    chk.add_argument("log", metavar="LOG.mcap")
    chk.add_argument("--spec", metavar="F.yaml", required=True, help="the acceptance file (limits)")
    add_skip_damaged(chk)
    chk.add_argument("--json", action="store_true")
    chk.set_defaults(func=run)
