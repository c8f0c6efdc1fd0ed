"""``precision-stage commission``: the lesson's commissioning sequence offline, gate by gate,
stopping at the first that fails, and its report; the gates are
:mod:`precision_stage_ros.app.commission`'s."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..commission import DEFAULT_WIDEN, GATES, Gate, commission


def write_report(
    out: Path, gates: Sequence[Gate], seconds: float, args: argparse.Namespace
) -> Path:
    from ...io.files import open_output
    from .common import json_safe

    document = {
        "params_file": args.params_file,
        "spec": args.spec,
        "seconds": seconds,
        "passed": all(g.passed for g in gates if g.passed is not None)
        and any(g.passed is not None for g in gates),
        "gates": [
            {
                "gate": g.name,
                "verdict": g.verdict,
                "reasons": g.reasons,
                "figures": g.figures,
                "commands": g.commands,
                "seconds": g.seconds,
            }
            for g in gates
        ],
    }
    with open_output(out / "report.json", "commissioning report") as handle:
        handle.write(json.dumps(json_safe(document), indent=2, allow_nan=False) + "\n")
    lines = [
        "# Commissioning report",
        "",
        f"Scenario `{args.params_file or 'the bundled benchmark'}`, spec `{args.spec}`, "
        f"{seconds:.1f} s.",
        "",
        "| # | gate | verdict | why |",
        "|---|---|---|---|",
    ]
    for i, g in enumerate(gates, 1):
        why = (
            "; ".join(g.reasons)
            if g.reasons
            else ("" if g.passed is None else "every check passes")
        )
        lines.append(f"| {i} | {g.name} | {g.verdict} | {why} |")
    for i, g in enumerate(gates, 1):
        if g.passed is None:
            continue
        lines += ["", f"## {i}. {g.name}: {g.verdict} ({g.seconds:.1f} s)", ""]
        for reason in g.reasons:
            lines.append(f"- {reason}")
        for key, value in g.figures.items():
            if key in ("identifiability", "margins", "criteria", "plots"):
                continue
            lines.append(f"- {key}: {value}")
        margins = g.figures.get("margins")
        if margins:
            lines.append(
                "- the exact model's margins: "
                + (
                    margins["instability"]
                    or f"GM {margins['gain_margin_db']} dB at {margins['phase_crossover_hz']} Hz, "
                    f"PM {margins['phase_margin_deg']} deg at {margins['gain_crossover_hz']} Hz, "
                    f"|S|max {margins['sensitivity_peak_db']} dB"
                )
            )
        for plot in g.figures.get("plots", []):
            lines += ["", f"![{g.name}]({plot})"]
        ident = g.figures.get("identifiability")
        if ident:
            lines.append("- estimates:")
            for name, e in ident["estimates"].items():
                lines.append(
                    f"  - {name}: {e['verdict']} ({e['time_constants']:.3g} time constants)"
                )
        if g.commands:
            lines += ["", "Reproduce:", "", "```", *g.commands, "```"]
    with open_output(out / "report.md", "commissioning report") as handle:
        handle.write("\n".join(lines) + "\n")
    return out / "report.md"


def run(args: argparse.Namespace) -> int:
    gates, seconds = commission(args)
    report = write_report(Path(args.out), gates, seconds, args)
    for i, g in enumerate(gates, 1):
        why = ("; ".join(g.reasons)) if g.reasons else ""
        print(f"gate {i} {g.name:10s} {g.verdict:8s} {why}".rstrip())
    print(f"report: {report} ({seconds:.1f} s)")
    ran = [g for g in gates if g.passed is not None]
    if any(g.passed is False for g in ran):
        failed = next(g for g in ran if g.passed is False)
        print(f"stopped at gate {gates.index(failed) + 1} ({failed.name})", file=sys.stderr)
        return 1
    return 0


def add_parser(sub: Any) -> None:
    com = sub.add_parser(
        "commission",
        help="the commissioning sequence offline: fixed loop, low gain, estimates, full gain, "
        "envelope; stops at the first gate that fails; one report",
    )
    com.add_argument("--params-file", metavar="F", help="the scenario (default: the benchmark)")
    com.add_argument("--set", action="append", default=[], metavar="NODE.NAME=VALUE")
    com.add_argument("--spec", metavar="F.yaml", required=True, help="the acceptance file")
    com.add_argument(
        "--out", metavar="DIR", default="commission", help="logs and report (default commission/)"
    )
    com.add_argument("--low-gain-scale", type=float, default=0.1, metavar="X")
    com.add_argument(
        "--steps",
        type=int,
        default=3,
        metavar="N",
        help="envelope stages: ±5 %%, ±10 %%, ±20 %%, …",
    )
    com.add_argument(
        "--widen",
        nargs="+",
        default=list(DEFAULT_WIDEN),
        metavar="NODE.NAME",
        help="the envelope's parameters (default: mass and friction)",
    )
    com.add_argument("--gates", metavar="G,G", help=f"only these, in order: {', '.join(GATES)}")
    com.add_argument(
        "--overwrite", action="store_true", help="replace the report and logs in --out"
    )
    com.set_defaults(func=run)
