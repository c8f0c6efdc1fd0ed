"""``precision-stage call``: call a running controller's reset service (what `ros2 service
call` does).
"""

from __future__ import annotations

import argparse
from typing import Any

from .common import (
    EXIT_OK,
    ros_tool,
)


def run(args: argparse.Namespace) -> int:
    for line in ros_tool().call_trigger(args.node, args.service, timeout_s=args.timeout):
        print(line, flush=True)  # out before the session leaves the graph
    return EXIT_OK


def add_parser(sub: Any) -> None:
    call = sub.add_parser(
        "call", help="call a running controller's reset service (what `ros2 service call` does)"
    )
    call.add_argument("node", metavar="NODE", help="e.g. controller or /axis1/controller")
    call.add_argument("service", choices=("reset_estimates", "reset_fault"))
    call.add_argument("--timeout", type=float, default=5.0, metavar="S")
    call.set_defaults(func=run)
