"""``precision-stage replay``: re-run the controller on a log; what-if re-runs."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...evaluate.simulation import simulate
from ...model.metrics import (
    TrackingMetrics,
    format_metrics_line,
    tracking_metrics,
)
from .common import (
    EXIT_OK,
    add_set_option,
    add_settling_time,
    add_skip_damaged,
    print_json,
    result_dict,
    scenario_settling_time,
    warn_damage,
)

if TYPE_CHECKING:
    from ...analysis.figures import RunFigures


def run(args: argparse.Namespace) -> int:
    from ...analysis.figures import figures_of
    from ...analysis.logs import WindowedLog, cut_short, logged_scenario, open_run
    from ...analysis.replay import (
        replay_and_analyze_windows,
        replay_controller,
        replay_windows,
        what_if,
    )
    from ...io.mcap_reader import McapReader
    from ...params.config import parse_overrides

    overrides = parse_overrides(args.set) if args.set else None
    scenario = settling_time_s = None
    long_logged: RunFigures | None = None
    with McapReader(Path(args.log)) as reader:
        long_log = WindowedLog.open(args.log, reader)
        if long_log is not None and overrides is not None:
            # Replayed and scored in one pass over the windows: the what-if's
            # settling time comes from the log's parameters, read first.
            scenario = what_if(long_log.head(), overrides)
            settling_time_s = scenario_settling_time(args, scenario)
            replay, analysis = replay_and_analyze_windows(long_log, settling_time_s)
            long_logged = figures_of(analysis)
            run = long_log.whole()
        elif long_log is not None:  # a window at a time, in bounded memory
            replay = replay_windows(long_log)
            run = long_log.whole()
    if long_log is None:
        run = open_run(args.log, allow_damage=args.skip_damaged)
        replay = replay_controller(run)
    damage = [d.describe() for d in run.damage]
    warn_damage(run.path, damage)
    short = cut_short(run, logged_scenario(run).stage.samples)
    out: dict[str, object] = {
        "damage": damage,
        "cut_short": short,
        "samples": replay.samples,
        "max_command_difference_n": replay.max_command_difference_n,
        "max_estimate_difference": replay.max_estimate_difference,
        "controller_starts": replay.controller_starts,
        "parameter_changes": replay.parameter_changes,
        "resets": replay.resets,
    }
    rows = []
    logged: RunFigures | None = None
    if overrides is not None:
        from ...analysis.figures import figures_of
        from ...analysis.report import analyze_run

        if long_logged is None:
            scenario = what_if(run, overrides)
            settling_time_s = scenario_settling_time(args, scenario)
            logged = figures_of(analyze_run(run, settling_time_s=settling_time_s))
        else:
            logged = long_logged
        last_k = logged.last_sample
        assert scenario is not None and settling_time_s is not None
        trace = simulate(scenario.stage, scenario.controller)
        # Over the same window as the logged figures: a log cut short ends early,
        # and the what-if run must not be scored over samples the log never had.
        window = slice(0, last_k + 1)
        what_if_metrics = tracking_metrics(
            time_s=trace.time_s[window],
            error_m=trace.error_m[window],
            force_n=trace.force_n[window],
            saturated=trace.saturated[window],
            settling_time_s=settling_time_s,
        )
        out["logged"] = logged.as_dict()
        out["what_if"] = result_dict(what_if_metrics, trace.estimate_names, trace.final_estimates)
        rows = [("logged", logged.metrics), ("what-if", what_if_metrics)]
    if args.json:
        print_json(out)
    else:
        _print_replay(replay, short, rows, logged)
    return EXIT_OK


def _print_replay(
    replay: Any,
    short: Sequence[str],
    rows: Sequence[tuple[str, TrackingMetrics]],
    logged: RunFigures | None,
) -> None:
    applied = []
    if replay.parameter_changes:
        applied.append(f"{replay.parameter_changes} live parameter change(s)")
    if replay.resets:
        applied.append(f"{replay.resets} reset(s)")
    if replay.controller_starts > 1:
        applied.append(f"{replay.controller_starts - 1} controller restart(s)")
    for reason in short:
        print(f"note: the run was cut short: {reason}")
    print(
        f"replayed {replay.samples} samples with the logged controller parameters"
        f"{' and ' + ', '.join(applied) if applied else ''}: "
        f"max |du| = {replay.max_command_difference_n:.3g} N, "
        f"max |d theta| = {replay.max_estimate_difference:.3g}"
    )
    for label, metrics in rows:
        print(format_metrics_line(label, metrics))
    if logged is not None:
        print(logged.summary("logged"))


def add_parser(sub: Any) -> None:
    rep = sub.add_parser("replay", help="re-run the controller on a log; what-if re-runs")
    rep.add_argument("log", metavar="LOG.mcap")
    add_skip_damaged(rep)
    add_set_option(
        rep,
        "re-run the closed loop from the logged scenario with this change "
        "(repeatable), e.g. --set controller.ks_n_s_per_m=70.0",
    )
    add_settling_time(rep, "RMS/peak")
    rep.add_argument("--json", action="store_true")
    rep.set_defaults(func=run)
