"""``precision-stage play``: publish a log's messages on their topics, paced by log time (ros2
bag play).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ...errors import PipelineError
from .common import (
    EXIT_OK,
    add_overwrite,
    add_settling_time,
    given_settling_time,
    print_json,
    require_rclpy,
)


def run(args: argparse.Namespace) -> int:
    from ...io.playback import check_rate, load_playback, parse_remaps

    if args.drive:
        return _drive(args)
    rate = None if args.as_fast_as_possible else check_rate(args.rate)
    if args.wait_for_subscribers < 0:
        raise PipelineError(f"--wait-for-subscribers: value {args.wait_for_subscribers!r} < 0")
    playback = load_playback(
        args.log,
        topics=args.topics or (),
        exclude=args.exclude or (),
        remaps=parse_remaps(args.remap),
        namespace=args.namespace or "",
        start_offset_s=args.start_offset,
        duration_s=args.duration,
    )
    for damage in playback.damage:
        print(
            f"warning: log {str(playback.path)!r} is damaged; not played: {damage.describe()}",
            file=sys.stderr,
        )
    clock = args.clock if args.clock is not None else True
    require_rclpy("play publishes on ROS 2 topics")
    from ...ros.player import play

    play(
        playback,
        rate=rate,
        loop=args.loop,
        clock=clock,
        wait_for_subscribers_s=args.wait_for_subscribers,
        progress=sys.stderr if sys.stderr.isatty() else None,
        report=lambda summary: print(summary.line(), flush=True),
    )
    return EXIT_OK


def _drive(args: argparse.Namespace) -> int:
    """play --drive controller: the log's samples through a running controller."""
    from ...analysis.bench import compare_answers, write_bench_csv
    from ...analysis.logs import open_run
    from ...io.playback import load_playback
    from ...io.topics import ENCODER

    run = open_run(args.log)
    encoder_topic = run.namespace + ENCODER
    playback = load_playback(args.log, topics=[encoder_topic])
    encoder = [data for _, _, data in playback.messages]
    require_rclpy("play publishes on ROS 2 topics")
    from ...ros.driver import driving

    with driving(
        run,
        encoder,
        namespace=args.namespace or "",
        controller_timeout_s=args.wait_for_subscribers or 30.0,
    ) as driver:
        answers = driver.drive(sample_timeout_s=args.sample_timeout)
        result = compare_answers(run, answers, settling_time_s=given_settling_time(args))
        if args.csv:
            write_bench_csv(Path(args.csv), result)
        if args.json:
            print_json(result.as_dict())
        else:
            print("\n".join(result.lines()))
        sys.stdout.flush()  # out before the driver leaves the graph
    return EXIT_OK


def add_parser(sub: Any) -> None:
    pl = sub.add_parser(
        "play",
        help="publish a log's messages on their topics, paced by log time (ros2 bag play)",
    )
    pl.add_argument("log", metavar="LOG.mcap")
    speed = pl.add_mutually_exclusive_group()
    speed.add_argument(
        "--rate", type=float, default=1.0, metavar="R", help="log time per wall time (0.1-100)"
    )
    speed.add_argument("--as-fast-as-possible", action="store_true", help="no pacing")
    pl.add_argument(
        "--clock",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="publish /clock from log time when the log has none (default: on; a log "
        "with /clock plays its own)",
    )
    pl.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these recorded topics")
    pl.add_argument("--exclude", nargs="+", metavar="TOPIC", help="all but these")
    pl.add_argument("--start-offset", type=float, default=0.0, metavar="S")
    pl.add_argument("--duration", type=float, default=None, metavar="S")
    pl.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C")
    pl.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="FROM:=TO",
        help="publish the recorded topic FROM on TO (absolute names)",
    )
    pl.add_argument("--namespace", metavar="NS", help="put every topic but /clock under NS")
    pl.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="before the first message, wait up to S s until every topic has a subscriber",
    )
    pl.add_argument(
        "--drive",
        choices=("controller",),
        help="lock-step: feed the logged stage/encoder samples to a running controller_node "
        "(one sample, its answer, the next) and compare its answers with the logged ones",
    )
    pl.add_argument(
        "--sample-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="--drive: how long to wait for the answer to one sample",
    )
    pl.add_argument("--json", action="store_true", help="--drive: the comparison as JSON")
    pl.add_argument("--csv", metavar="F", help="--drive: logged and new answers, per sample")
    add_overwrite(pl)
    add_settling_time(pl, "--drive's RMS")
    pl.set_defaults(func=run)
